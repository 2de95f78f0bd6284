"""The one complete check of a training run, done before anything is trained or an MLflow run exists.

:func:`prepare` checks the config's values and names, the resume target (checkpoint, changed keys,
the store holding the run), the folders it will write, and dry-runs every configured generator,
operator, fitness, parent choice and replay selection on a small level and rollout. Every problem is a one-line ValueError or
CheckpointError; the CLI turns it into `evo-ued run: error: ...` and exit status 2.
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.algorithms.contract import settings
from evo_ued.algorithms.registry import CONTRACT, algorithm_class
from evo_ued.common.device import backend_for
from evo_ued.common.device import resolve as resolve_device
from evo_ued.common.precision import for_student
from evo_ued.config import RESUMABLE_KEYS, RunConfig, diff, from_dict, validate
from evo_ued.levels.plugin_checks import PluginError, PluginInterrupt
from evo_ued.tracking.locate import LoadedCheckpoint, load_checkpoint, resolve_locations
from evo_ued.tracking.lookup import resumable_run
from evo_ued.tracking.runlock import check_free
from evo_ued.tracking.store import StoreError, open_store
from evo_ued.tracking.uris import check_tracking_uri, given_uri, make_store_folder, sqlite_path


@dataclass
class Plan:
    """A checked run: its config, the checkpoint it resumes (or None) and where it is tracked."""

    cfg: RunConfig
    state: dict[str, Any] | None
    tracking_uri: str
    experiment: str
    notice: str | None = None
    """A line to print before the run starts (a resume in another precision)."""
    store_origin: str = "given"
    """Where the store came from (:func:`evo_ued.tracking.uris.given_uri`), for the banner."""


def prepare(cfg: RunConfig, resume: str | None = None) -> Plan:
    """Check everything about a run that can be checked before it starts (see the module docstring);
    the plan's config has its store, experiment, run name and checkpoint folder resolved. ``resume``: a
    checkpoint file or run id, or the :class:`~evo_ued.tracking.locate.LoadedCheckpoint` the run's parser
    found (not read again)."""
    state = None
    experiment_given = cfg.experiment
    store = given_uri(cfg.tracking_uri)  # the one lookup: cfg.tracking_uri is this store's absolute URI from here
    cfg = resolve_locations(cfg, store)
    check_tracking_uri(cfg.tracking_uri)  # a dead server or a missing driver: seconds, not minutes
    if isinstance(resume, LoadedCheckpoint):
        path, state = Path(resume), resume.state
    elif resume is not None:
        if Path(resume).is_file():  # its writer may rotate it away while it trains: say so first
            check_free(Path(resume).parent, Path(resume).parent.name)
        path, state = load_checkpoint(resume, cfg.tracking_uri, cfg.checkpoint_dir)  # the caller's folder
    if state is not None:
        check_free(path.parent, str(state.get("run_id", resume)))
        saved = from_dict(state["config"])
        if saved.experiment is None:
            # Runs from before the one default experiment live in evo-ued-<preset>; _check_resumable
            # below refuses an --experiment the run is not in.
            cfg = dataclasses.replace(cfg, experiment=experiment_given or f"evo-ued-{cfg.preset}")
            saved = dataclasses.replace(saved, experiment=cfg.experiment)
        changed = [k for k in diff(saved, cfg) if k.split(".")[0] not in RESUMABLE_KEYS]
        if changed:
            raise ckpt.CheckpointError(f"config differs from the checkpoint's in {', '.join(changed)}; "
                                       f"only {', '.join(sorted(RESUMABLE_KEYS))} may change on resume")
    validate(cfg)
    notice = resume_precision(cfg, saved, state) if state is not None else None
    dry_run(cfg)
    if state is not None:  # the run's store must exist already: nothing is created to find out
        _check_resumable(cfg.tracking_uri, state["run_id"], cfg.experiment)
    uri = cfg.tracking_uri
    make_store_folder(uri)
    _check_writable(sqlite_path(uri), "tracking store")
    _check_writable(str(Path(cfg.checkpoint_dir) / "x"), "checkpoint")
    return Plan(cfg, state, uri, cfg.experiment, notice, store.origin)


def resume_precision(cfg: RunConfig, saved: RunConfig, state: dict[str, Any]) -> str | None:
    """The line a resume in another precision prints; CheckpointError when the precision would change
    without being asked for (``auto`` resolving differently on this machine). A checkpoint from before
    precisions existed trained in fp32."""
    trained = state.get("precision", "fp32")
    device = resolve_device(cfg.device)
    now = for_student(cfg.precision, backend_for(cfg.backend, device), device)
    if now == trained:
        return None
    run = state.get("run_id", "?")
    if cfg.precision == saved.precision:
        raise ckpt.CheckpointError(f"run {run} trained in {trained}, but --precision {cfg.precision} is {now} on this "
                                   f"machine; resume with an explicit --precision {trained} or --precision {now}")
    return f"resuming run {run} in {now}: it trained in {trained} until this checkpoint"


def dry_run(cfg: RunConfig) -> None:
    """The algorithm's own settings checked (the one check of the ``algo`` section), then its dry run:
    every plugin the configuration names called once on a tiny batch, so a broken one fails now, by
    name (an unknown ``--algorithm`` is one line too)."""
    cls = algorithm_class(cfg, CONTRACT)
    settings(cls, cfg.algo)
    try:
        cls.dry_run(cfg)
    except PluginInterrupt as exc:  # a plugin that exits is broken: bad input, found before any run exists
        raise PluginError(f"{exc} in the dry run; a plugin returns its result or raises an error, it does not "
                          "exit") from None
    except SystemExit as exc:  # a user's algorithm class, which is not wrapped
        raise PluginError(f"algorithm {cfg.algorithm!r} raised SystemExit({exc.code!r}) in its dry run; an "
                          "algorithm returns or raises an error, it does not exit") from None


def _check_writable(path: str | None, what: str) -> None:
    """Create ``path``'s folder and write a probe file there (os.access says yes to root on any mode)."""
    if path is None:
        return
    folder = Path(path).parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        raise ValueError(f"{what} folder {folder} is not writable ({exc.strerror or exc}); "
                         "run from a writable folder or give another --tracking-uri") from None
    if Path(path).exists() and not _file_writable(Path(path)):
        raise ValueError(f"{what} {path} is read-only; make it writable or give another --tracking-uri")


def _file_writable(path: Path) -> bool:
    try:
        with open(path, "r+b"):
            return True
    except OSError:
        return False


def _check_resumable(uri: str, run_id: str, experiment: str) -> None:
    """The store must exist and hold the run in its experiment."""
    from mlflow.tracking import MlflowClient

    path = sqlite_path(uri)
    if path is not None and not Path(path).is_file():
        raise StoreError(f"cannot resume run {run_id!r}: tracking store {path} does not exist; give the store "
                         "the run was recorded in with --tracking-uri")
    open_store(uri)
    resumable_run(MlflowClient(tracking_uri=uri), uri, run_id, experiment)
