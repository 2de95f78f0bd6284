"""Reading a file the user names (a level, a maze file, a ``--config``): a regular file of bounded size.

``open()`` on a FIFO waits for a writer forever, ``/dev/zero`` never ends, and a multi-GB file is read
whole before any parser sees it. :func:`read_user_file` opens without blocking, asks the open file
itself (no race with a rename) what it is, and reads at most the bound.
"""

from __future__ import annotations

import os
import stat

# Text inputs: the largest level (256 x 256 plus headers) is ~70 KB, a config a few KB.
MAX_TEXT_BYTES = 8 * 1024 * 1024


class UserFileError(ValueError):
    """A user's file that is missing, not a regular file, too large or unreadable; one line naming it."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_user_file(path: str | os.PathLike, what: str, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of the regular file ``path`` (``what`` names it in errors, e.g. "level file"), at most
    ``max_bytes`` long; :class:`UserFileError` otherwise, before anything large is read."""
    name = os.fspath(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer returns at once instead of waiting for one.
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise UserFileError(f"{name}: cannot read {what} ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UserFileError(f"{name}: cannot read {what}: it is {_kind(st.st_mode)}; give a regular file")
        if st.st_size > max_bytes:
            raise UserFileError(f"{name}: {what} is {st.st_size:,} bytes; at most {max_bytes:,} are read")
        chunks, total = [], 0
        while total <= max_bytes:  # a file that grows while it is read is still bounded
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > max_bytes:
            raise UserFileError(f"{name}: {what} is over {max_bytes:,} bytes; at most {max_bytes:,} are read")
        return b"".join(chunks)
    except OSError as exc:
        raise UserFileError(f"{name}: cannot read {what} ({exc.strerror})") from None
    finally:
        os.close(fd)


def read_user_text(path: str | os.PathLike, what: str, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """:func:`read_user_file` decoded as UTF-8; a binary file is a :class:`UserFileError` naming the byte."""
    data = read_user_file(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserFileError(f"{os.fspath(path)}: {what} is not UTF-8 text (byte {exc.start} is "
                            f"{data[exc.start]:#04x})") from None
