"""Torch CPU thread counts set deliberately, per phase of the loop."""

from __future__ import annotations

import contextlib
from typing import Iterator

import torch


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` intra-op threads, then restore the previous count.

    Acting on a 32-env batch is latency-bound: a second thread gains ~25 % on a quiet 2-core machine
    (0.97 vs 1.26 ms per step) but loses badly on an oversubscribed one (a thread waits on a
    descheduled one every step), so acting has its own count, separate from the PPO update's.
    """
    before = torch.get_num_threads()
    if n == before:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
