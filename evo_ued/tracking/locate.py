"""Where a run's files live, and how a run id alone finds its checkpoint from any directory.

Checkpoints sit beside the tracking store by default (``<store folder>/checkpoints/<run id>`` for an
sqlite store, ``runs/checkpoints/<run id>`` otherwise) or under ``--checkpoint-dir``. A run id is
looked up in the default store's checkpoint folder (:func:`evo_ued.tracking.uris.given_uri`), then in the store: the folder the
run logged as its ``checkpoint_dir`` param, the default folder beside the store, and last the run's
``checkpoints/`` artifacts (downloaded beside the store).

A logged ``checkpoint_dir`` is store data (docs/trust.md): it is followed only inside the store's
checkpoint root (:func:`default_checkpoint_root`) or inside a folder the user names
(``--checkpoint-dir``); anywhere else it is refused in one line.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from evo_ued.common.errors import CheckpointError
from evo_ued.common.paths import PathEscapeError, is_under, resolve_under
from evo_ued.config import ConfigError, variant
from evo_ued.tracking.artifacts import download_artifact
from evo_ued.tracking.uris import Store, check_tracking_uri, check_uri_form, given_uri, sqlite_path

if TYPE_CHECKING:
    from evo_ued.config import RunConfig

RUN_ID = re.compile(r"^[0-9a-f]{32}$")
_CKPT = re.compile(r"^ckpt-(\d+)\.pt$")
FALLBACK_ROOT = Path("runs") / "checkpoints"
DEFAULT_EXPERIMENT = "evo-ued"


def store_uri(cli_value: str | None = None) -> str:
    """The tracking URI a command means (:func:`evo_ued.tracking.uris.given_uri`: the flag, else
    $MLFLOW_TRACKING_URI, else the nearest ``runs/mlflow.db`` at or above the current folder), creating nothing."""
    return given_uri(cli_value).uri


def absolute_uri(uri: str) -> str:
    """An sqlite URI with its database path made absolute (other URIs unchanged): runs record where they went."""
    path = sqlite_path(uri)
    if path is None or Path(path).is_absolute():
        return uri
    query = uri.split("?", 1)[1] if "?" in uri else ""
    return "sqlite:///" + str(Path(path).resolve()) + (f"?{query}" if query else "")


def resolve_locations(cfg: "RunConfig", store: Store | None = None) -> "RunConfig":
    """``cfg`` with its store (absolute), experiment, run name and checkpoint folder filled in, never None.
    ``store``: ``given_uri(cfg.tracking_uri)`` where the caller has it already."""
    import dataclasses

    if cfg.experiment is not None and not cfg.experiment.strip():
        raise ValueError(f"experiment name {cfg.experiment!r} is empty; give a name, or leave --experiment out "
                         f"for {DEFAULT_EXPERIMENT!r}")
    store = given_uri(cfg.tracking_uri) if store is None else store
    uri = absolute_uri(check_uri_form(store.uri))  # nothing made before the checks
    folder = Path(cfg.checkpoint_dir).resolve() if cfg.checkpoint_dir else default_checkpoint_root(uri)
    return dataclasses.replace(cfg, tracking_uri=uri, experiment=cfg.experiment or DEFAULT_EXPERIMENT,
                               run_name=cfg.run_name or default_run_name(cfg), checkpoint_dir=str(folder))


def default_run_name(cfg: "RunConfig") -> str:
    """``<variant>-s<seed>`` (:func:`evo_ued.config.variant`), e.g. ``accel+fitness=maxmc-s0``: runs of
    different settings never share a name."""
    try:
        return f"{variant(cfg)}-s{cfg.seed}"
    except ConfigError:  # an unknown preset: validation names it next
        return f"{cfg.preset}-s{cfg.seed}"


def default_checkpoint_root(tracking_uri: str) -> Path:
    """``<store folder>/checkpoints`` for an sqlite store, else ``./runs/checkpoints`` (absolute)."""
    path = sqlite_path(tracking_uri)
    root = Path(path).parent / "checkpoints" if path is not None else FALLBACK_ROOT
    return root.resolve()


def load_checkpoint(spec: str, tracking_uri: str | None = None,
                    checkpoint_dir: str | os.PathLike | None = None) -> tuple[Path, dict[str, Any]]:
    """A checkpoint file, or the newest *readable* checkpoint of the MLflow run ``spec`` in the store
    ``tracking_uri`` (newer unreadable files are skipped with a warning): (path, state).
    ``checkpoint_dir``, a folder the user names, is searched first and may hold the run's logged one.

    Every "not found" answer comes before torch or mlflow is imported (together ~15 s on a busy
    2-core machine): an sqlite store is asked directly whether it holds the run."""
    p = Path(spec)
    if p.is_file():
        from evo_ued.algorithms import checkpoint as ckpt

        return p, ckpt.load(p)
    if not RUN_ID.match(spec):
        raise CheckpointError(f"no checkpoint for '{spec}': not a file, and not an MLflow run id (32 hex digits)")
    default_store = store_uri(None)  # looked up once: it is also the store asked when no --tracking-uri is given
    for local in [*([Path(checkpoint_dir) / spec] if checkpoint_dir is not None else []),
                  default_checkpoint_root(default_store) / spec]:  # the user's folder, the default store's folder
        if has_checkpoints(local):
            return _load_newest(local, spec)

    uri, missing = missing_runs(tracking_uri or default_store, [spec])
    if missing == "store":
        raise CheckpointError(f"no checkpoint for '{spec}': not a file, and the store {uri} does not exist "
                              "(give --tracking-uri)")
    if missing is not None:
        raise CheckpointError(f"no checkpoint for '{spec}': no such run in {uri} (give --tracking-uri)")
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    from evo_ued.algorithms import checkpoint as ckpt

    client = MlflowClient(tracking_uri=uri)
    try:
        run = client.get_run(spec)
    except MlflowException:
        raise CheckpointError(f"no checkpoint for '{spec}': no such run in {uri} (give --tracking-uri)") from None
    folders = [default_checkpoint_root(uri) / spec]
    logged = stored_checkpoint_dir(run.data.params, uri, spec, checkpoint_dir)
    if logged is not None:
        folders.insert(0, logged / spec)
    for folder in folders:
        if has_checkpoints(folder):
            return ckpt.load_newest(folder, spec)
    # Not on this machine's disk: the checkpoint the run logged as an artifact.
    names = [(int(m.group(1)), a.path) for a in client.list_artifacts(spec, "checkpoints")
             if (m := _CKPT.match(Path(a.path).name))]
    if not names:
        raise CheckpointError(f"no checkpoint for run '{spec}': none in {', '.join(map(str, folders))} "
                              "and none logged as an artifact")
    import tempfile

    dest = default_checkpoint_root(uri) / spec
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=dest) as tmp:
        got = download_artifact(client, spec, Path(max(names)[1]).name, tmp, f"run {spec}'s checkpoint artifact",
                                "checkpoints")
        target = dest / got.name
        os.replace(got, target)  # same folder tree: atomic, and a resumed run keeps rotating it
    state = ckpt.load(target)
    if state.get("run_id") not in (None, spec):
        raise CheckpointError(f"the checkpoint logged by run {spec} ({target}) is of run {state.get('run_id')}; "
                              "resume that run by its own id")
    return target, state


class LoadedCheckpoint(str):
    """A checkpoint file's path carrying the state read from it: the caller that found the checkpoint
    (`evo-ued run --resume`'s parser) hands it on, and the run's checks do not read the file again. It
    compares and prints as the path, and pickles as a plain path (the state stays in this process)."""

    state: dict[str, Any]

    def __new__(cls, path: str | os.PathLike, state: dict[str, Any]) -> "LoadedCheckpoint":
        self = super().__new__(cls, os.fspath(path))
        self.state = state
        return self

    def __reduce__(self) -> tuple[type, tuple[str]]:
        return str, (str(self),)


def stored_checkpoint_dir(params: dict[str, str], tracking_uri: str, run_id: str,
                          user_dir: str | os.PathLike | None = None) -> Path | None:
    """The run's logged ``checkpoint_dir`` param, resolved, if it lies inside the store's checkpoint
    root or inside ``user_dir`` (a folder the user named); None if it logged none; else PathEscapeError."""
    logged = params.get("checkpoint_dir")
    if not logged or logged == "None":
        return None
    roots = [default_checkpoint_root(tracking_uri), *([Path(user_dir)] if user_dir is not None else [])]
    for root in roots:
        if is_under(root, logged):
            return resolve_under(root, logged, "checkpoint_dir")
    raise PathEscapeError(f"run {run_id}'s stored checkpoint_dir {logged!r} is outside the store's checkpoint folder "
                          f"{roots[0]}; a store does not choose where a command reads: if that folder is yours, give "
                          f"--checkpoint-dir {logged} (the API: checkpoint_dir=) or the checkpoint file")


def has_checkpoints(folder: Path) -> bool:
    """Whether ``folder`` holds a ``ckpt-<updates>.pt`` file, without importing torch."""
    return folder.is_dir() and any(_CKPT.match(p.name) for p in folder.iterdir())


def _load_newest(folder: Path, run_id: str) -> tuple[Path, dict[str, Any]]:
    from evo_ued.algorithms import checkpoint as ckpt

    return ckpt.load_newest(folder, run_id)


def missing_runs(tracking_uri: str | None, run_ids: list[str]) -> tuple[str, str | None]:
    """(the checked store URI, what it lacks): ``"store"`` when an sqlite store's file does not exist,
    else the first of ``run_ids`` its file does not record, else None. Answered from the file without
    importing mlflow; other stores answer None (their client decides and explains)."""
    uri = check_tracking_uri(store_uri(tracking_uri))
    db = sqlite_path(uri)
    if db is None:
        return uri, None
    if not Path(db).is_file():
        return uri, "store"
    return uri, next((r for r in run_ids if sqlite_has_run(db, r) is False), None)


def sqlite_has_run(db: str | os.PathLike, run_id: str) -> bool | None:
    """Whether the MLflow sqlite database ``db`` records the run ``run_id`` (deleted runs included);
    None where the file cannot be read as one (MLflow's own client then decides and explains).

    Read-only and import-free: building MLflow's store imports mlflow and SQLAlchemy (~9 s on a busy
    2-core machine) just to say a run id is unknown."""
    import sqlite3
    from urllib.parse import quote

    try:
        con = sqlite3.connect(f"file:{quote(str(Path(db).resolve()))}?mode=ro", uri=True, timeout=5.0)
    except sqlite3.Error:
        return None
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if "runs" not in tables:
            return False if not tables else None  # an empty file holds no run; anything else: let MLflow say
        return con.execute("SELECT 1 FROM runs WHERE run_uuid = ?", (run_id,)).fetchone() is not None
    except sqlite3.Error:
        return None
    finally:
        con.close()
