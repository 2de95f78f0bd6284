"""One `Tracker` per run: metrics, params, tags and artifacts written to MLflow off the hot path."""

from __future__ import annotations

import math
import os
import queue
import threading
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from evo_ued.tracking.lookup import get_or_create_experiment, latest_steps, resumable_run
from evo_ued.tracking.params import (
    IMAGE_KEY_RE,
    MAX_METRICS_PER_BATCH,
    MAX_PARAMS_PER_BATCH,
    check_key,
    flatten_params,
    truncate_param,
)
from evo_ued.tracking.retry import with_retry
from evo_ued.tracking.store import PROCESS_TAG, open_store, process_identity

RUN_STATUSES = ("FINISHED", "KILLED", "FAILED")


class TrackingError(RuntimeError):
    """A tracking write failed (raised at the next call after a background write failed)."""


def _chunks(items: list, size: int) -> Iterable[list]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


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
        if not experiment:
            raise ValueError("experiment name must be a non-empty string")
        flat = flatten_params(params or {})
        for key in flat:
            check_key("param", key)
        tag_map = {str(k): str(v) for k, v in (tags or {}).items()}
        for key in tag_map:
            check_key("tag", key)

        from mlflow.tracking import MlflowClient

        _refresh_telemetry()
        open_store(tracking_uri)  # creation and migration serialised across processes
        client = MlflowClient(tracking_uri=tracking_uri)

        if resume_run_id:
            run = resumable_run(client, tracking_uri, resume_run_id, experiment)
            exp_id = run.info.experiment_id
            old = run.data.params
            changed = sorted(k for k in flat if k in old and old[k] != truncate_param(k, flat[k], warn=False))
            if changed:
                raise ValueError(
                    "cannot resume run with changed params (MLflow params are immutable): "
                    + ", ".join(f"{k}: {old[k]!r} -> {flat[k]!r}" for k in changed[:5])
                )
            flat = {k: v for k, v in flat.items() if k not in old}
            with_retry(client.update_run, resume_run_id, status="RUNNING")
            tag_map[PROCESS_TAG] = process_identity()
            if run_name:
                tag_map["mlflow.runName"] = run_name
            run_id = resume_run_id
        else:
            exp_id = get_or_create_experiment(client, tracking_uri, experiment)
            run_tags = {**tag_map, PROCESS_TAG: process_identity()}
            if run_name:
                run_tags["mlflow.runName"] = run_name
            try:
                from mlflow.tracking.context.registry import resolve_tags

                # Adds mlflow.user, mlflow.source.* (git commit of the entry point) like mlflow.start_run.
                run_tags = resolve_tags(run_tags)
            except Exception:
                pass
            run = with_retry(client.create_run, exp_id, run_name=run_name, tags=run_tags)
            run_id = run.info.run_id
            tag_map = {}

        tracker = cls(client, run_id, exp_id, flush_interval=flush_interval)
        if resume_run_id:
            tracker.logged_steps = latest_steps(client, run)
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

        items = [Param(k, truncate_param(k, v)) for k, v in flatten_params(params).items()]
        for p in items:
            check_key("param", p.key)
        for chunk in _chunks(items, MAX_PARAMS_PER_BATCH):
            with_retry(self.client.log_batch, self.run_id, params=chunk, synchronous=True)

    def set_tags(self, tags: Mapping[str, Any]) -> None:
        """Set run tags (values stringified)."""
        from mlflow.entities import RunTag

        items = [RunTag(str(k), str(v)) for k, v in tags.items()]
        for t in items:
            check_key("tag", t.key)
        for chunk in _chunks(items, MAX_PARAMS_PER_BATCH):
            with_retry(self.client.log_batch, self.run_id, tags=chunk, synchronous=True)

    def log_image(self, rgb: np.ndarray, key: str, step: int) -> None:
        """Log one image of the stepped series `key` (MLflow's image charts) at `step`.

        `rgb`: uint8 `[H, W, 3]` (or `[H, W]`, `[H, W, 4]`; floats in [0, 1] are also accepted).
        Stored as run artifacts `images/<key with / as ~>+step+<step>+timestamp+<ms>+<uuid>.png`
        plus a `+compressed.webp` thumbnail.
        """
        arr = np.asarray(rgb)
        if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (1, 3, 4)) or arr.size == 0:
            raise ValueError(f"image must be [H, W], [H, W, 3] or [H, W, 4], got shape {arr.shape}")
        if not IMAGE_KEY_RE.match(key or ""):
            raise ValueError(f"invalid image key {key!r}: use letters, digits, '_', '-', '.', '/', ' '")
        self._check_error()
        with_retry(self.client.log_image, self.run_id, arr, key=key, step=int(step), synchronous=True)

    def log_image_file(self, rgb: np.ndarray, artifact_file: str) -> None:
        """Store one image under a plain artifact name (e.g. "levels/top_fitness/step-001000.png")."""
        self._check_error()
        with_retry(self.client.log_image, self.run_id, np.asarray(rgb), artifact_file=artifact_file)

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
            check_key("metric", key)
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
            with_retry(self.client.set_terminated, self.run_id, status)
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
                with_retry(self.client.log_batch, self.run_id, metrics=chunk, synchronous=True)
        except BaseException as e:  # noqa: BLE001 - surfaced at the next call
            self._error = e


def _refresh_telemetry() -> None:
    # If mlflow was imported before MLFLOW_DISABLE_TELEMETRY was set, re-check the opt-out now.
    try:
        from mlflow.telemetry.client import set_telemetry_client
        from mlflow.telemetry.utils import is_telemetry_disabled

        if is_telemetry_disabled():
            set_telemetry_client()
    except Exception:
        pass
