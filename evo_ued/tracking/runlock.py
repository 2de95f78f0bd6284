"""One writer per run: a lock file beside the run's checkpoints, ``<checkpoint folder>/<run id>/run.lock``.

The file names its writer (host, boot, pid and start time, as :data:`evo_ued.tracking.store.PROCESS_TAG`
does) and a heartbeat, rewritten every :data:`HEARTBEAT_S` seconds by a thread while the run trains.
A second ``run --resume`` of the run, or a second of two resumes started together, finds the lock
held and is refused in one line before it writes anything. A lock is taken over only when stale: its
process is gone (this host: the pid is not running, or is another process now) or, for a writer on
another host, whose process cannot be asked, its heartbeat is older than :data:`STALE_S` seconds. A
short guard lock (``.run.lock.guard``) makes the look-and-take one step between processes.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

from evo_ued.tracking.retry import describe_process
from evo_ued.tracking.store import process_gone, process_identity

LOCK_NAME = "run.lock"
HEARTBEAT_S = 15.0
STALE_S = 120.0   # a heartbeat this old from another host: its writer is gone (8 missed beats)
_GUARD_WAIT_S = 10.0


class RunLockedError(ValueError):
    """Another live process writes this run; one line naming it."""


class RunLock:
    """The held lock of one run; :meth:`release` (or leaving the ``with`` block) gives it back."""

    def __init__(self, folder: Path, run_id: str) -> None:
        self.path = Path(folder) / LOCK_NAME
        self.run_id = run_id
        self.identity = process_identity()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

    def _record(self) -> dict[str, Any]:
        return {"run_id": self.run_id, "process": self.identity, "pid": os.getpid(), "host": socket.gethostname(),
                "heartbeat": time.time()}

    def _write(self) -> None:
        tmp = self.path.with_name(f".{LOCK_NAME}.tmp-{os.getpid()}")
        tmp.write_text(json.dumps(self._record()))
        os.replace(tmp, self.path)  # readers see the old or the new record, never half of one

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            try:
                with _guard(self.path):
                    if _owner(read_lock(self.path)) == self.identity:
                        self._write()
            except OSError:
                pass  # a full disk or a guard held too long: the next beat tries again

    def release(self) -> None:
        """Stop the heartbeat and remove the lock if it is still this process's (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=HEARTBEAT_S)
        self._thread = None
        try:
            with _guard(self.path):
                if _owner(read_lock(self.path)) == self.identity:
                    self.path.unlink(missing_ok=True)
        except OSError:
            pass  # left behind, it is stale as soon as this process is gone


def acquire(folder: str | os.PathLike, run_id: str) -> RunLock:
    """Take the lock of run ``run_id`` in ``folder`` (created), or raise :class:`RunLockedError`
    naming the live writer. The heartbeat starts at once."""
    lock = RunLock(Path(folder), run_id)
    lock.path.parent.mkdir(parents=True, exist_ok=True)
    with _guard(lock.path):
        held = read_lock(lock.path)
        if held is not None and _owner(held) != lock.identity and not is_stale(held):
            raise RunLockedError(refusal(run_id, held, lock.path))
        lock._write()
    lock._thread = threading.Thread(target=lock._beat, name=f"evo-ued-runlock-{run_id[:8]}", daemon=True)
    lock._thread.start()
    return lock


def check_free(folder: str | os.PathLike, run_id: str) -> None:
    """RunLockedError if a live process other than this one holds the run lock in ``folder``: said at
    once, before a resume reads or checks anything more (:func:`acquire` is still the step that decides)."""
    path = Path(folder) / LOCK_NAME
    held = read_lock(path)
    if held is not None and _owner(held) != process_identity() and not is_stale(held):
        raise RunLockedError(refusal(run_id, held, path))


def read_lock(path: str | os.PathLike) -> dict[str, Any] | None:
    """The record of a lock file, None where there is none; an unreadable file (torn by a crash
    mid-write on an old version) counts as no lock."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def holder(folder: str | os.PathLike) -> str | None:
    """Who holds the run lock in ``folder`` (``pid N (command) on HOST``), None if no live writer does."""
    held = read_lock(Path(folder) / LOCK_NAME)
    if held is None or is_stale(held):
        return None
    return _who(held)


def is_stale(held: dict[str, Any]) -> bool:
    """Whether a lock's writer is gone: on this host, its process is not running; on another host,
    its heartbeat is older than :data:`STALE_S` (a heartbeat from the future is fresh: clocks differ)."""
    identity = _owner(held)
    if identity.split(":", 1)[0] == socket.gethostname():
        return process_gone(identity)
    try:
        beat = float(held.get("heartbeat", 0.0))
    except (TypeError, ValueError):
        return True
    return time.time() - beat > STALE_S


def refusal(run_id: str, held: dict[str, Any], path: Path) -> str:
    try:
        age = f"{max(0.0, time.time() - float(held.get('heartbeat', 0.0))):.0f} s ago"
    except (TypeError, ValueError):
        age = "at an unknown time"
    return (f"run {run_id} is being written by {_who(held)} (heartbeat {age}); one process writes a run at a "
            f"time: wait for it to end or stop it (Ctrl-C), then resume. The lock is {path}; it is taken over "
            f"once that process is gone, or {STALE_S:.0f} s after its last heartbeat from another host")


def _who(held: dict[str, Any]) -> str:
    identity = _owner(held)
    host = identity.split(":", 1)[0] or str(held.get("host", "?"))
    pid = held.get("pid")
    if host == socket.gethostname() and isinstance(pid, int):
        return f"{describe_process(pid)} on this host"
    return f"pid {pid} on host {host}"


def _owner(held: dict[str, Any] | None) -> str:
    return str((held or {}).get("process", ""))


def _guard(path: Path):
    import filelock

    return filelock.FileLock(str(path.with_name(f".{LOCK_NAME}.guard")), timeout=_GUARD_WAIT_S)
