"""First use of an MLflow store, safe when several processes start at once.

MLflow's sqlite tracking store checks for its tables and then creates and migrates them with no
inter-process lock: processes opening a fresh store together crash in the migration (about 5 of 6
here) and can leave the file half-migrated for good. :func:`open_store` serialises the first use
across processes with an OS file lock beside the database, refuses a store an earlier crash left
half-migrated (one line saying how to recover) instead of migrating it further, and then marks
runs whose process died without ending them (kill -9, power loss) as KILLED.
"""

from __future__ import annotations

import os
import socket
import sqlite3
from pathlib import Path

from evo_ued.tracking.retry import busy, with_retry
from evo_ued.tracking.uris import check_tracking_uri, make_store_folder, sqlite_path, store_wait

# Tag on every run evo-ued starts or resumes: which process writes it (host, boot, pid, start time).
PROCESS_TAG = "evo_ued.process"

_opened: set[str] = set()


class StoreError(ValueError):
    """A tracking store that cannot be used as it is; the message says how to recover."""


def open_store(uri: str) -> None:
    """Create or migrate the store at ``uri`` once across processes, then end stale RUNNING runs.

    Cheap after the first call in a process (MLflow caches the store object per URI)."""
    if uri in _opened:
        return
    check_tracking_uri(uri)
    path = sqlite_path(uri)
    if path is not None:
        import filelock

        make_store_folder(uri)  # the first write to a store makes its folder, and nothing before it does
        wait = store_wait()
        lock = filelock.FileLock(f"{path}.lock", timeout=wait)
        try:
            with lock:
                _refuse_half_migrated(path, uri, wait)
                _first_client_use(uri, path)
        except filelock.Timeout:
            raise busy(path, f"{path}.lock", wait) from None
    _opened.add(uri)
    mark_stale_runs(uri)


def client_for(uri: str):
    """An MlflowClient on ``uri`` after :func:`open_store` (the store created and migrated once)."""
    from mlflow.tracking import MlflowClient

    open_store(uri)
    return MlflowClient(tracking_uri=uri)


def read_client(uri: str):
    """An MlflowClient on the existing store ``uri`` for a command that only reads (``report``, ``runs``,
    ``eval --no-log``): a missing sqlite file is a StoreError, never a new store; nothing is migrated
    or marked."""
    from mlflow.tracking import MlflowClient

    check_tracking_uri(uri)
    path = sqlite_path(uri)
    if path is not None:
        if not Path(path).is_file():
            raise StoreError(f"tracking store {path} does not exist (a command that reads creates none); give the "
                             "store's path with --tracking-uri")
        _refuse_half_migrated(path, uri, store_wait())  # busy or damaged: said here, not by a traceback
    return MlflowClient(tracking_uri=uri)


def _first_client_use(uri: str, path: str) -> None:
    from mlflow.tracking import MlflowClient

    try:
        MlflowClient(tracking_uri=uri).search_experiments(max_results=1)  # creates + migrates if new
    except Exception as exc:  # noqa: BLE001 - MLflow/alembic/SQLAlchemy raise many types here
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        if "out-of-date database schema" in first:
            raise StoreError(f"tracking store {path} was made by an older MLflow: back it up, then run "
                             f"'mlflow db upgrade {uri}'") from None
        raise StoreError(f"tracking store {path} cannot be opened or migrated ({first}); back it up, then run "
                         f"'mlflow db upgrade {uri}', or if it holds no runs you need, delete it") from None


def _refuse_half_migrated(path: str, uri: str, wait: float) -> None:
    """An interrupted migration leaves alembic's temporary tables behind; migrating such a file again
    fails or corrupts it further, so it is refused with the way out. A file another process holds
    locked is waited for, up to ``wait`` seconds, then called busy (not damaged)."""
    if not Path(path).is_file() or Path(path).stat().st_size == 0:
        return
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=wait)
        try:
            rows = con.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND name LIKE '\\_alembic\\_tmp\\_%' "
                               "ESCAPE '\\'").fetchall()
        finally:
            con.close()
    except sqlite3.OperationalError as exc:
        if "locked" in str(exc).lower():
            raise busy(path, path, wait) from None
        raise StoreError(f"tracking store {path} cannot be read ({exc}); give another --tracking-uri") from None
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"tracking store {path} is not an sqlite database ({exc}); give another --tracking-uri "
                         "or move the file away") from None
    if rows:
        table = rows[0][0]
        raise StoreError(f"tracking store {path} is half-migrated (leftover table {table} from an interrupted "
                         f"MLflow migration): if it holds no runs you need, delete it; otherwise back it up, run "
                         f"sqlite3 {path} 'DROP TABLE {table}' and then 'mlflow db upgrade {uri}'")


# -- which process owns a RUNNING run ----------------------------------------------------------------

def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return "-"


def _start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (Linux), '-' where /proc is missing, None
    if there is no such process. Start time tells a reused pid from the original process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return None
    except OSError:
        return "-"
    return stat[stat.rfind(")") + 2:].split()[19]


def process_identity(pid: int | None = None) -> str:
    """``host:boot_id:pid:start_time`` of this process (the value of :data:`PROCESS_TAG`)."""
    pid = os.getpid() if pid is None else pid
    return f"{socket.gethostname()}:{_boot_id()}:{pid}:{_start_time(pid) or '-'}"


def process_gone(identity: str) -> bool:
    """True when the process named by ``identity`` is certainly not running; False if it may be (or
    it ran on another host, which cannot be checked from here)."""
    try:
        host, boot, pid_s, start = identity.rsplit(":", 3)
        pid = int(pid_s)
    except ValueError:
        return False
    if host != socket.gethostname():
        return False
    if boot != _boot_id():
        return True  # the machine rebooted since
    now = _start_time(pid)
    if now is None:
        return True
    if now == "-" or start == "-":
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False
    return now != start


def mark_stale_runs(uri: str) -> list[str]:
    """Set KILLED every RUNNING run of this host whose writing process is gone; returns their ids."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    exp_ids = [e.experiment_id for e in with_retry(client.search_experiments)]
    if not exp_ids:
        return []
    host = socket.gethostname().replace("'", "")
    runs = with_retry(client.search_runs, exp_ids, filter_string=f"attributes.status = 'RUNNING' and "
                                                                  f"tags.`{PROCESS_TAG}` LIKE '{host}:%'")
    stale = [r.info.run_id for r in runs if process_gone(r.data.tags.get(PROCESS_TAG, ""))]
    for run_id in stale:
        with_retry(client.set_tag, run_id, "evo_ued.stale", "its process ended without ending the run (killed); "
                                                             "marked KILLED by the next start against this store")
        with_retry(client.set_terminated, run_id, "KILLED")
    return stale
