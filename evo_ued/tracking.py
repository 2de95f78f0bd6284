"""Experiment tracking on MLflow: one `Tracker` per run, metrics written off the hot path.

The default store is `sqlite:///runs/mlflow.db` (relative to the current directory) with artifacts
under `runs/artifacts/<experiment>`. mlflow is imported lazily: `import mlflow` alone takes seconds.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import os
import queue
import re
import threading
import time
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_TRACKING_URI = "sqlite:///runs/mlflow.db"
DEFAULT_ARTIFACT_ROOT = "runs/artifacts"

# MLflow's own per-request limits (mlflow/utils/validation.py); exceeding them makes log_batch raise.
MAX_PARAMS_PER_BATCH = 100
MAX_METRICS_PER_BATCH = 1000
MAX_PARAM_VALUE_LENGTH = 6000
MAX_KEY_LENGTH = 250
_KEY_RE = re.compile(r"^[A-Za-z0-9_\-./ :]+$")
_IMAGE_KEY_RE = re.compile(r"^[A-Za-z0-9_\-./ ]+$")
RUN_STATUSES = ("FINISHED", "KILLED", "FAILED")


class TrackingError(RuntimeError):
    """A tracking write failed (raised at the next call after a background write failed)."""


def _disable_telemetry() -> None:
    # MLflow 3 reads this at import; respect an explicit user choice either way.
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")


_disable_telemetry()


def _sqlite_path(uri: str) -> str | None:
    """The database file path of an `sqlite:///` URI, None for in-memory or non-sqlite URIs."""
    if not uri.startswith("sqlite:///"):
        return None
    path = uri[len("sqlite:///") :].split("?", 1)[0]
    if path in ("", ":memory:"):
        return None
    return path


def resolve_tracking_uri(cli_value: str | None = None, create: bool = True) -> str:
    """The tracking URI to use: the flag, else $MLFLOW_TRACKING_URI, else `DEFAULT_TRACKING_URI`.

    For an sqlite store, the database's folder is created (ValueError if that is impossible), unless
    ``create`` is False (a store that must already exist).
    """
    uri = cli_value or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    uri = uri.strip()
    if uri.startswith("file:") or (":" not in uri and uri != "databricks"):
        if os.environ.get("MLFLOW_ALLOW_FILE_STORE", "").lower() not in ("true", "1"):
            raise ValueError(
                f"tracking URI {uri!r} is a file store, which MLflow >= 3.13 refuses; "
                "use an sqlite store such as 'sqlite:///runs/mlflow.db'"
            )
    path = _sqlite_path(uri)
    if path is not None and create:
        parent = Path(path).parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ValueError(
                f"tracking URI {uri!r}: cannot create its folder {str(parent)!r} ({e.strerror or e})"
            ) from None
        if not os.access(parent, os.W_OK):
            raise ValueError(f"tracking URI {uri!r}: folder {str(parent)!r} is not writable")
    return uri


CONNECT_TIMEOUT_ENV = "EVO_UED_CONNECT_TIMEOUT"
DEFAULT_CONNECT_TIMEOUT_S = 10.0
# The SQLAlchemy back-ends MLflow stores runs in, besides sqlite.
_DATABASE_SCHEMES = ("postgresql", "mysql", "mssql")
# Driver module -> the pip package that provides it (SQLAlchemy names the module, pip wants the package).
_DRIVER_PACKAGES = {"psycopg2": "psycopg2-binary", "psycopg": "psycopg[binary]", "pg8000": "pg8000",
                    "MySQLdb": "mysqlclient", "pymysql": "PyMySQL", "mysql": "mysql-connector-python",
                    "pyodbc": "pyodbc", "pymssql": "pymssql"}
_checked_uris: set[str] = set()


def connect_timeout() -> float:
    """Seconds a tracking server may take to answer the check before work ($EVO_UED_CONNECT_TIMEOUT, default 10)."""
    text = os.environ.get(CONNECT_TIMEOUT_ENV, "").strip()
    try:
        value = float(text) if text else DEFAULT_CONNECT_TIMEOUT_S
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{CONNECT_TIMEOUT_ENV}={text!r} must be a number of seconds > 0")
    return value


def check_tracking_uri(uri: str) -> str:
    """``uri`` if a store can be used there, else a one-line ValueError, in bounded time: an sqlite URI
    names a database file, a database URI has its driver installed and its server accepts a connection,
    an http(s) server answers within :func:`connect_timeout`. MLflow itself would retry a dead server
    for minutes and report a missing driver as a long traceback. Checked once per process and URI."""
    if uri in _checked_uris:
        return uri
    scheme = uri.split(":", 1)[0].lower()
    if scheme == "sqlite":
        _check_sqlite_uri(uri)
    elif scheme in ("http", "https"):
        _check_http_uri(uri, connect_timeout())
    elif scheme.split("+", 1)[0] in _DATABASE_SCHEMES:
        _check_database_uri(uri, connect_timeout())
    _checked_uris.add(uri)
    return uri


def _check_sqlite_uri(uri: str) -> None:
    path = uri[len("sqlite:///"):].split("?", 1)[0] if uri.startswith("sqlite:///") else ""
    if not path or path == ":memory:":
        raise ValueError(f"tracking URI {uri!r} names no database file; use sqlite:///PATH, "
                         "e.g. sqlite:///runs/mlflow.db (an in-memory store would lose every run)")
    if Path(path).is_dir():
        raise ValueError(f"tracking URI {uri!r} names a directory, not a database file; "
                         f"use e.g. sqlite:///{path.rstrip('/')}/mlflow.db")


def _check_database_uri(uri: str, timeout: float) -> None:
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError

    shown = _redact(uri)
    try:
        url = make_url(uri)
        dialect = url.get_dialect()
    except (ArgumentError, NoSuchModuleError, ValueError) as exc:
        raise ValueError(f"tracking URI {shown!r} is not a database URL SQLAlchemy knows ({exc})") from None
    try:
        (dialect.import_dbapi if hasattr(dialect, "import_dbapi") else dialect.dbapi)()
    except ImportError as exc:
        module = (exc.name or "").split(".")[0]
        package = _DRIVER_PACKAGES.get(module, module or "the database driver")
        raise ValueError(f"tracking URI {shown!r} needs the {url.drivername} driver, which is not installed: "
                         f"pip install '{package}'") from None
    if url.host:
        default_port = {"postgresql": 5432, "mysql": 3306, "mssql": 1433}.get(url.get_backend_name(), 0)
        _tcp_reachable(shown, url.host, url.port or default_port, timeout)


def _tcp_reachable(shown: str, host: str, port: int, timeout: float) -> None:
    import socket

    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise ValueError(f"tracking URI {shown!r}: cannot connect to {host}:{port} within {timeout:g} s "
                         f"({_reason(exc)}); start the server or give another --tracking-uri") from None


def _check_http_uri(uri: str, timeout: float) -> None:
    """Any HTTP answer (an error status or a login page included) shows a server is there."""
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(urllib.request.Request(uri, method="GET"), timeout=timeout):
            pass
    except urllib.error.HTTPError:
        return
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = exc.reason if isinstance(exc, urllib.error.URLError) else exc
        what = (f"no tracking server answered within {timeout:g} s" if isinstance(reason, TimeoutError)
                else f"cannot reach a tracking server ({_reason(reason)})")
        raise ValueError(f"tracking URI {uri!r}: {what}; start it (e.g. mlflow server), give another --tracking-uri, "
                         f"or set {CONNECT_TIMEOUT_ENV} to wait longer") from None


def _reason(exc: object) -> str:
    if isinstance(exc, TimeoutError):
        return "timed out"
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def _redact(uri: str) -> str:
    """``uri`` with its password hidden (a database URL may carry one)."""
    return re.sub(r"(//[^/:@]*:)[^/@]*@", r"\1***@", uri)


def default_artifact_location(tracking_uri: str, experiment: str) -> str | None:
    """Where an experiment's artifacts go: `<db folder>/artifacts/<experiment>` for an sqlite file store.

    For the default store that is `runs/artifacts/<experiment>`. None (MLflow's choice) otherwise.
    """
    path = _sqlite_path(tracking_uri)
    if path is None:
        return None
    safe = re.sub(r"[^A-Za-z0-9_.\-]+", "_", experiment).strip("._") or "experiment"
    return (Path(path).parent / "artifacts" / safe).resolve().as_uri()


def flatten_params(params: Mapping[str, Any] | Any, prefix: str = "") -> dict[str, str]:
    """Flatten a nested dict (or dataclass) to `{"ppo.lr": "0.0003", ...}` with string values.

    Flat lists/tuples of scalars become comma-separated ("add,remove,move_goal").
    """
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        params = dataclasses.asdict(params)
    if not isinstance(params, Mapping):
        raise ValueError(f"params must be a dict or dataclass, got {type(params).__name__}")
    out: dict[str, str] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            value = dataclasses.asdict(value)
        if isinstance(value, Mapping):
            out.update(flatten_params(value, prefix=f"{name}."))
        else:
            out[name] = _param_str(value)
    return out


def _param_str(value: Any) -> str:
    if isinstance(value, (list, tuple)) and all(
        isinstance(v, (str, int, float, bool)) or v is None for v in value
    ):
        return ",".join(str(v) for v in value)
    if isinstance(value, Path):
        return value.as_posix()
    return str(value)


def _check_key(kind: str, key: str) -> None:
    if not key or len(key) > MAX_KEY_LENGTH or not _KEY_RE.match(key):
        raise ValueError(
            f"invalid {kind} name {key!r}: use 1-{MAX_KEY_LENGTH} of letters, digits, "
            "'_', '-', '.', '/', ' ', ':'"
        )


def _chunks(items: list, size: int) -> Iterable[list]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


def _is_locked(exc: BaseException) -> bool:
    return "database is locked" in str(exc).lower()


def _with_retry(fn, *args, attempts: int = 8, **kwargs):
    """Call fn, retrying with backoff while SQLite reports 'database is locked'.

    MLflow already sets a 20 s busy timeout, but SQLite returns SQLITE_BUSY at once on a
    read->write lock upgrade conflict, which two writers to one file can hit.
    """
    delay = 0.05
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as e:
            if not _is_locked(e) or attempt == attempts - 1:
                raise
            time.sleep(delay)
            delay = min(delay * 2, 2.0)
    raise AssertionError("unreachable")


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def standard_tags(
    algorithm: str, operators: str | Iterable[str], fitness: str, generator: str
) -> dict[str, str]:
    """The tags every evo-ued run carries: what ran, and which code and library versions ran it."""
    from . import __version__
    from .provenance import source_revision

    ops = operators if isinstance(operators, str) else ",".join(operators)
    rev = source_revision()
    return {
        "algorithm": str(algorithm),
        "operators": ops,
        "fitness": str(fitness),
        "generator": str(generator),
        "evo_ued.version": __version__,
        "torch.version": _version("torch"),
        # The installed package's own checkout, wherever the run was started from.
        "git.commit": rev.commit,
        "git.dirty": rev.dirty,
        # MLflow's own source tag would name the commit of the entry point's folder; the UI shows this one.
        **({"mlflow.source.git.commit": rev.commit} if rev.commit != "unknown" else {}),
    }


class Tracker:
    """One MLflow run. Create with `Tracker.start(...)`; end with `finish(status)`.

    Metrics are queued and written by a background thread in batches, every `flush_interval`
    seconds or every `MAX_METRICS_PER_BATCH` values; `flush()` and `finish()` drain the queue. A
    failed background write is raised as `TrackingError` by the next `log_metrics`/`flush`/`finish`.
    Everything else is written synchronously. Usable as a context manager.
    """

    def __init__(self, client: Any, run_id: str, experiment_id: str, flush_interval: float = 2.0):
        self.client = client
        self.run_id = run_id
        self.experiment_id = experiment_id
        self.flush_interval = float(flush_interval)
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._error_raised = False
        self._finished = False
        # key -> highest step already in the store (set on resume): a resumed run replays the cycles
        # since its checkpoint bit-identically, and those values are not written a second time.
        self.logged_steps: dict[str, int] = {}
        self._thread = threading.Thread(target=self._writer, name=f"evo-ued-tracker-{run_id[:8]}", daemon=True)
        self._thread.start()

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def start(
        cls,
        tracking_uri: str,
        experiment: str,
        run_name: str | None = None,
        params: Mapping[str, Any] | Any | None = None,
        tags: Mapping[str, Any] | None = None,
        resume_run_id: str | None = None,
        flush_interval: float = 2.0,
    ) -> Tracker:
        """Start a run (or resume `resume_run_id`) in `experiment`, created if missing."""
        _disable_telemetry()
        if not experiment:
            raise ValueError("experiment name must be a non-empty string")
        flat = flatten_params(params or {})
        for key in flat:
            _check_key("param", key)
        tag_map = {str(k): str(v) for k, v in (tags or {}).items()}
        for key in tag_map:
            _check_key("tag", key)

        from mlflow.tracking import MlflowClient

        from .store import PROCESS_TAG, open_store, process_identity

        _refresh_telemetry()
        open_store(tracking_uri)  # creation and migration serialised across processes
        client = MlflowClient(tracking_uri=tracking_uri)

        if resume_run_id:
            run = resumable_run(client, tracking_uri, resume_run_id, experiment)
            exp_id = run.info.experiment_id
            old = run.data.params
            changed = sorted(k for k in flat if k in old and old[k] != _truncate(k, flat[k], warn=False))
            if changed:
                raise ValueError(
                    "cannot resume run with changed params (MLflow params are immutable): "
                    + ", ".join(f"{k}: {old[k]!r} -> {flat[k]!r}" for k in changed[:5])
                )
            flat = {k: v for k, v in flat.items() if k not in old}
            _with_retry(client.update_run, resume_run_id, status="RUNNING")
            tag_map[PROCESS_TAG] = process_identity()
            if run_name:
                tag_map["mlflow.runName"] = run_name
            run_id = resume_run_id
        else:
            exp_id = _get_or_create_experiment(client, tracking_uri, experiment)
            run_tags = {**tag_map, PROCESS_TAG: process_identity()}
            if run_name:
                run_tags["mlflow.runName"] = run_name
            try:
                from mlflow.tracking.context.registry import resolve_tags

                # Adds mlflow.user, mlflow.source.* (git commit of the entry point) like mlflow.start_run.
                run_tags = resolve_tags(run_tags)
            except Exception:
                pass
            run = _with_retry(client.create_run, exp_id, run_name=run_name, tags=run_tags)
            run_id = run.info.run_id
            tag_map = {}

        tracker = cls(client, run_id, exp_id, flush_interval=flush_interval)
        if resume_run_id:
            tracker.logged_steps = _latest_steps(client, run)
        try:
            tracker.log_params(flat)
            if tag_map:
                tracker.set_tags(tag_map)
        except BaseException:
            tracker.finish("FAILED")
            raise
        return tracker

    # -- synchronous writes -------------------------------------------------------------------
    def log_params(self, params: Mapping[str, Any] | Any) -> None:
        """Log (nested) params, flattened with dots, in batches of `MAX_PARAMS_PER_BATCH`."""
        from mlflow.entities import Param

        items = [Param(k, _truncate(k, v)) for k, v in flatten_params(params).items()]
        for p in items:
            _check_key("param", p.key)
        for chunk in _chunks(items, MAX_PARAMS_PER_BATCH):
            _with_retry(self.client.log_batch, self.run_id, params=chunk, synchronous=True)

    def set_tags(self, tags: Mapping[str, Any]) -> None:
        """Set run tags (values stringified)."""
        from mlflow.entities import RunTag

        items = [RunTag(str(k), str(v)) for k, v in tags.items()]
        for t in items:
            _check_key("tag", t.key)
        for chunk in _chunks(items, MAX_PARAMS_PER_BATCH):
            _with_retry(self.client.log_batch, self.run_id, tags=chunk, synchronous=True)

    def log_image(self, rgb: np.ndarray, key: str, step: int) -> None:
        """Log one image of the stepped series `key` (MLflow's image charts) at `step`.

        `rgb`: uint8 `[H, W, 3]` (or `[H, W]`, `[H, W, 4]`; floats in [0, 1] are also accepted).
        Stored as run artifacts `images/<key with / as ~>+step+<step>+timestamp+<ms>+<uuid>.png`
        plus a `+compressed.webp` thumbnail.
        """
        arr = np.asarray(rgb)
        if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (1, 3, 4)) or arr.size == 0:
            raise ValueError(f"image must be [H, W], [H, W, 3] or [H, W, 4], got shape {arr.shape}")
        if not _IMAGE_KEY_RE.match(key or ""):
            raise ValueError(f"invalid image key {key!r}: use letters, digits, '_', '-', '.', '/', ' '")
        self._check_error()
        _with_retry(self.client.log_image, self.run_id, arr, key=key, step=int(step), synchronous=True)

    def log_image_file(self, rgb: np.ndarray, artifact_file: str) -> None:
        """Store one image under a plain artifact name (e.g. "levels/top_fitness/step-001000.png")."""
        self._check_error()
        _with_retry(self.client.log_image, self.run_id, np.asarray(rgb), artifact_file=artifact_file)

    def log_text(self, text: str, artifact_file: str) -> None:
        """Write `text` to the run artifact `artifact_file` (e.g. "levels/best.txt")."""
        self.client.log_text(self.run_id, text, artifact_file)

    def log_dict(self, d: Mapping[str, Any], artifact_file: str) -> None:
        """Write a dict as JSON (".json") or YAML (".yaml"/".yml") run artifact."""
        self.client.log_dict(self.run_id, dict(d), artifact_file)

    def log_artifact(self, path: str | os.PathLike, artifact_path: str | None = None) -> None:
        """Copy a local file (or folder) into the run's artifacts, under `artifact_path` if given."""
        p = Path(path)
        if not p.exists():
            raise ValueError(f"artifact path {str(p)!r} does not exist")
        if p.is_dir():
            self.client.log_artifacts(self.run_id, str(p), artifact_path)
        else:
            self.client.log_artifact(self.run_id, str(p), artifact_path)

    def delete_artifacts(self, paths: Iterable[str]) -> None:
        """Delete run artifacts (checkpoint copies rotated out locally); stores that cannot delete keep them."""
        paths = list(paths)
        if not paths:
            return
        from mlflow.store.artifact.artifact_repository_registry import get_artifact_repository

        repo = get_artifact_repository(self.artifact_uri)
        for path in paths:
            repo.delete_artifacts(path)

    @property
    def artifact_uri(self) -> str:
        return self.client.get_run(self.run_id).info.artifact_uri

    # -- buffered metrics ---------------------------------------------------------------------
    def log_metrics(self, metrics: Mapping[str, float], step: int) -> None:
        """Queue `metrics` at `step`; written in the background (see the class docstring)."""
        from mlflow.entities import Metric

        self._check_error()
        if self._finished:
            raise TrackingError(f"run {self.run_id} is finished; cannot log metrics")
        ts = int(time.time() * 1000)
        batch = []
        for key, value in metrics.items():
            _check_key("metric", key)
            if step <= self.logged_steps.get(key, -1):
                continue
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"metric {key!r} must be a number, got {value!r}") from None
            batch.append(Metric(key, v, ts, int(step)))
        if batch:
            self._queue.put(("metrics", batch))

    def flush(self) -> None:
        """Block until every queued metric is written; raise `TrackingError` if a write failed."""
        self._check_error()
        if self._thread.is_alive():
            done = threading.Event()
            self._queue.put(("flush", done))
            done.wait()
        self._check_error()

    def finish(self, status: str = "FINISHED") -> None:
        """Drain the queue, stop the writer and end the run with `status`."""
        if status not in RUN_STATUSES:
            raise ValueError(f"unknown run status {status!r}; allowed: {', '.join(RUN_STATUSES)}")
        if self._finished:
            return
        self._finished = True
        if self._thread.is_alive():
            done = threading.Event()
            self._queue.put(("stop", done))
            done.wait()
            self._thread.join()
        try:
            _with_retry(self.client.set_terminated, self.run_id, status)
        finally:
            # A write failure nobody has seen yet must not vanish with the run.
            if self._error is not None and not self._error_raised:
                self._check_error()

    close = finish

    def __enter__(self) -> Tracker:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finish("FINISHED")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.finish("KILLED")
        else:
            self.finish("FAILED")

    def _check_error(self) -> None:
        if self._error is not None:
            self._error_raised = True
            raise TrackingError(
                f"background metric write for run {self.run_id} failed: "
                f"{type(self._error).__name__}: {self._error}"
            ) from self._error

    def _writer(self) -> None:
        pending: list = []
        deadline = math.inf
        while True:
            timeout = None if not pending else max(0.0, deadline - time.monotonic())
            try:
                kind, payload = self._queue.get(timeout=timeout)
            except queue.Empty:
                kind, payload = "tick", None
            if kind == "metrics":
                if not pending:
                    deadline = time.monotonic() + self.flush_interval
                pending.extend(payload)
            if pending and (
                kind in ("flush", "stop", "tick")
                or len(pending) >= MAX_METRICS_PER_BATCH
                or time.monotonic() >= deadline
            ):
                self._write(pending)
                pending = []
            if kind in ("flush", "stop"):
                payload.set()
                if kind == "stop":
                    return

    def _write(self, metrics: list) -> None:
        if self._error is not None:
            return  # the writer is broken; the first error is the one reported
        try:
            for chunk in _chunks(metrics, MAX_METRICS_PER_BATCH):
                _with_retry(self.client.log_batch, self.run_id, metrics=chunk, synchronous=True)
        except BaseException as e:  # noqa: BLE001 - surfaced at the next call
            self._error = e


def resumable_run(client: Any, tracking_uri: str, run_id: str, experiment: str) -> Any:
    """The run ``run_id`` of ``experiment``, or a one-line ValueError saying why it cannot be resumed."""
    from mlflow.exceptions import MlflowException

    try:
        run = _with_retry(client.get_run, run_id)
    except MlflowException:
        raise ValueError(f"cannot resume run {run_id!r}: no such run in {tracking_uri}; give the store it was "
                         "recorded in with --tracking-uri") from None
    if run.info.lifecycle_stage != "active":
        raise ValueError(f"cannot resume run {run_id!r}: it is deleted")
    name = _with_retry(client.get_experiment, run.info.experiment_id).name
    if name != experiment:
        raise ValueError(f"cannot resume run {run_id!r} in experiment {experiment!r}: it belongs to experiment {name!r}, and "
                         "MLflow runs cannot move between experiments")
    return run


def _latest_steps(client: Any, run: Any) -> dict[str, int]:
    """The highest logged step of each metric of ``run``. MLflow's run data holds each key's latest
    metric (highest step) with its step; the per-key history is the slow fallback."""
    latest = getattr(run.data, "_metric_objs", None)
    if latest is not None:
        return {m.key: int(m.step) for m in latest}
    return {key: max(m.step for m in _with_retry(client.get_metric_history, run.info.run_id, key))
            for key in run.data.metrics}


def _truncate(key: str, value: str, warn: bool = True) -> str:
    if len(value) <= MAX_PARAM_VALUE_LENGTH:
        return value
    if warn:
        warnings.warn(
            f"param {key!r} is {len(value)} chars; truncated to MLflow's {MAX_PARAM_VALUE_LENGTH}",
            stacklevel=3,
        )
    return value[:MAX_PARAM_VALUE_LENGTH]


def _refresh_telemetry() -> None:
    # If mlflow was imported before MLFLOW_DISABLE_TELEMETRY was set, re-check the opt-out now.
    try:
        from mlflow.telemetry.client import set_telemetry_client
        from mlflow.telemetry.utils import is_telemetry_disabled

        if is_telemetry_disabled():
            set_telemetry_client()
    except Exception:
        pass


def _get_or_create_experiment(client: Any, tracking_uri: str, name: str) -> str:
    from mlflow.exceptions import MlflowException

    exp = _with_retry(client.get_experiment_by_name, name)
    if exp is None:
        try:
            return _with_retry(
                client.create_experiment, name, artifact_location=default_artifact_location(tracking_uri, name)
            )
        except MlflowException as e:
            # Another process created it between our lookup and create.
            exp = _with_retry(client.get_experiment_by_name, name)
            if exp is None:
                raise ValueError(f"cannot create experiment {name!r} in {tracking_uri}: {e.message}") from None
    if exp.lifecycle_stage != "active":
        raise ValueError(
            f"experiment {name!r} is deleted in {tracking_uri}; restore it (mlflow experiments restore) "
            "or choose another name"
        )
    return exp.experiment_id
