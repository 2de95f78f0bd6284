"""Retrying an MLflow call while SQLite reports the database locked."""

from __future__ import annotations

import time


def is_locked(exc: BaseException) -> bool:
    return "database is locked" in str(exc).lower()


def with_retry(fn, *args, attempts: int = 8, **kwargs):
    """Call fn, retrying with backoff while SQLite reports 'database is locked'.

    MLflow already sets a 20 s busy timeout, but SQLite returns SQLITE_BUSY at once on a
    read->write lock upgrade conflict, which two writers to one file can hit.
    """
    delay = 0.05
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as e:
            if not is_locked(e) or attempt == attempts - 1:
                raise
            time.sleep(delay)
            delay = min(delay * 2, 2.0)
    raise AssertionError("unreachable")
