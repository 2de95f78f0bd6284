"""Error types the CLI catches, in a module that imports nothing heavy (so `--help` stays fast)."""

from __future__ import annotations


class CheckpointError(RuntimeError):
    """A missing, unreadable or incompatible checkpoint; one line."""
