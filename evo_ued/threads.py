"""Torch CPU thread counts set deliberately, per phase of the loop."""

from __future__ import annotations

import contextlib
from typing import Iterator

import torch


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``n`` intra-op threads, then restore the previous count.

    Acting on a 32-env batch is latency-bound: a second thread gains little on an idle machine and
    loses badly (waiting on a descheduled thread every step) on a busy one, while the PPO update's
    large GEMMs do use both cores.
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
