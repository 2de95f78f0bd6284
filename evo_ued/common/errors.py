"""Error types the CLI catches, in a module that imports nothing heavy (so `--help` stays fast)."""

from __future__ import annotations

import errno
import os


class CheckpointError(RuntimeError):
    """A missing, unreadable or incompatible checkpoint; one line."""


# torch's C++ writer reports a short write (a full disk) as a RuntimeError naming no errno, sqlite as
# "database or disk is full" (through MLflow's own exception).
_SHORT_WRITE = ("No space left", "file write failed", "unexpected pos", "database or disk is full")


def write_failure(exc: BaseException, folder: str | os.PathLike | None = None) -> str:
    """What a failed write means, in words: "disk full", "<folder> is on a read-only file system",
    "<folder> is not writable", else the error's own text; one line. ``folder`` (where the write
    went) is asked when the error itself does not say (a RuntimeError from torch)."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    where = folder if folder is not None else getattr(exc, "filename", None)
    if code is None and folder is not None:  # torch's short write is the same text on both causes
        found = _folder_state(folder)
        if found:
            return found
    if code in (errno.ENOSPC, errno.EDQUOT) or any(s in text for s in _SHORT_WRITE):
        return "disk full"
    if code == errno.EROFS:
        return f"{where} is on a read-only file system"
    if code in (errno.EACCES, errno.EPERM):
        return f"{where} is not writable"
    if getattr(exc, "strerror", None):
        return f"{exc.filename}: {exc.strerror}" if getattr(exc, "filename", None) else exc.strerror
    return text.strip().splitlines()[0][:200] if text.strip() else type(exc).__name__


def _folder_state(folder: str | os.PathLike) -> str | None:
    """"disk full" or read-only, read from the file system itself, else None."""
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    if st.f_flag & os.ST_RDONLY:
        return f"{folder} is on a read-only file system"
    if st.f_bavail == 0:
        return "disk full"
    return None
