"""Retrying an MLflow call while SQLite reports the database locked, and saying who holds it when
the wait runs out."""

from __future__ import annotations

import os
import time
from pathlib import Path

from evo_ued.tracking.uris import STORE_WAIT_ENV, sqlite_path


class StoreBusyError(ValueError):
    """A store another process holds locked for longer than evo-ued waits; one line naming the holder."""


def is_locked(exc: BaseException) -> bool:
    return "database is locked" in str(exc).lower()


def with_retry(fn, *args, attempts: int = 8, **kwargs):
    """Call fn, retrying with backoff while SQLite reports 'database is locked'; the last refusal is a
    :class:`StoreBusyError` naming the store and its holder (``fn`` a bound MlflowClient method).

    MLflow already sets a 20 s busy timeout, but SQLite returns SQLITE_BUSY at once on a
    read->write lock upgrade conflict, which two writers to one file can hit.
    """
    delay = 0.05
    start = time.monotonic()
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as e:
            if not is_locked(e):
                raise
            if attempt == attempts - 1:
                uri = getattr(getattr(fn, "__self__", None), "tracking_uri", None)
                path = sqlite_path(uri) if isinstance(uri, str) else None
                if path is None:
                    raise
                raise busy(path, path, time.monotonic() - start) from None
            time.sleep(delay)
            delay = min(delay * 2, 2.0)
    raise AssertionError("unreachable")


def busy(path: str, locked: str, waited: float) -> StoreBusyError:
    """The one-line error of the store ``path`` another process holds locked (the file ``locked``:
    the database or its first-use lock), naming that process where this host's lock table shows it."""
    holders = [describe_process(pid) for pid in lock_holders(locked) if pid != os.getpid()]
    who = f": {', '.join(holders[:3])}" if holders else ""
    return StoreBusyError(f"tracking store {path} is busy (locked by another process{who}); waited {waited:.0f} s "
                          f"for it. Wait for that process to finish, or set {STORE_WAIT_ENV} to wait longer")


def lock_holders(path: str | os.PathLike) -> list[int]:
    """The pids holding a lock (flock or POSIX) on the file ``path``, read from this host's
    /proc/locks; [] where that table is missing or the file is not there."""
    try:
        st = os.stat(path)
        table = Path("/proc/locks").read_text()
    except OSError:
        return []
    key = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    pids: list[int] = []
    for line in table.splitlines():
        fields = line.split()
        if "->" in fields or len(fields) < 6:
            continue  # a process waiting for the lock, not holding it
        if fields[5] == key and fields[4].isdigit() and int(fields[4]) not in pids:
            pids.append(int(fields[4]))
    return pids


def describe_process(pid: int) -> str:
    """``pid N (its command line)`` for a message, shortened."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        cmd = ""
    cmd = " ".join(Path(w).name if i == 0 else w for i, w in enumerate(cmd.split()))
    return f"pid {pid}" + (f" ({cmd[:80]}{'...' if len(cmd) > 80 else ''})" if cmd else "")
