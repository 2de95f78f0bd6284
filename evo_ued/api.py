"""The Python API a notebook uses: configure, train, evaluate, load a run's metrics and checkpoint.

Everything here is re-exported lazily by ``evo_ued`` (``from evo_ued import train``); docs/api.md is
the guide. Errors are the CLI's: one-line ``ValueError`` (``ConfigError``, ``LevelError``) or
``CheckpointError`` messages naming what is allowed.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

from evo_ued.config import RunConfig, apply_overrides, check_reads, from_dict, preset_config
from evo_ued.config.trust import API_TRUST
from evo_ued.experiments.episode import write_episode_gif
from evo_ued.experiments.evaluation import check_checkpoint, check_episodes, check_seed, maze_list
from evo_ued.levels.heldout import resolve_maze
from evo_ued.levels.render import check_tile
from evo_ued.tracking.catalog import SWEEP_TAG, sweep_children
from evo_ued.tracking.catalog import list_runs as catalog_runs
from evo_ued.tracking.locate import RUN_ID, load_checkpoint, missing_runs, store_uri
from evo_ued.tracking.store import read_client

if TYPE_CHECKING:
    import pandas as pd

    from evo_ued.experiments.episode import Episode
    from evo_ued.experiments.run import RunResult
    from evo_ued.student import Student

__all__ = ["make_config", "train", "evaluate_run", "load_run", "RunCheckpoint", "load_metrics", "list_runs",
           "episode_gif"]


def make_config(preset: str = "accel", **values: Any) -> RunConfig:
    """A :class:`RunConfig`: the preset's settings with ``values`` on top, exactly like
    ``evo-ued run --preset PRESET --KEY VALUE``; PPO settings go in a dict: ``ppo={"lr": 1e-4}``.

    Unknown keys and wrong types are a one-line ``ConfigError`` naming the allowed keys.
    """
    if not isinstance(preset, str):
        raise ValueError(f"preset must be a preset name (str), got {type(preset).__name__}")
    cfg = apply_overrides(preset_config(preset), values, "make_config")
    check_reads(cfg, values)
    return cfg


def train(config: RunConfig, resume: str | None = None, progress: bool | None = False) -> "RunResult":
    """Train as configured, tracked in MLflow like ``evo-ued run``; returns the :class:`RunResult`
    (``run_id``, ``updates``, ``status``, ``checkpoint``, ``student``, ``population``, ``logbook``;
    ``summary()`` is the CLI's closing lines).

    ``resume`` is a run id or checkpoint file to continue. ``progress``: False (default) prints a
    status line every ``config.status_every`` s on stderr, True a progress bar.
    """
    _check_arg("config", config, RunConfig, "a RunConfig (make_config(...))")
    _check_arg("resume", resume, (str, os.PathLike, type(None)), "a run id or checkpoint path")
    _check_arg("progress", progress, (bool, type(None)), "True, False or None")
    from evo_ued.experiments.run import run

    return run(config, resume=None if resume is None else os.fspath(resume), progress=progress)


def _check_arg(name: str, value: Any, types: type | tuple[type, ...], allowed: str) -> None:
    """ValueError (one line naming the argument and what it takes) for a value of the wrong type."""
    allowed_types = types if isinstance(types, tuple) else (types,)
    if not isinstance(value, allowed_types) or (isinstance(value, bool) and bool not in allowed_types):  # bool is an int
        raise ValueError(f"{name} must be {allowed}, got {type(value).__name__} {value!r:.60}")


@dataclass
class RunCheckpoint:
    """A run's newest readable checkpoint: where it is, the run's config and raw state. ``trusted``:
    the user let the plugins its config names be imported (``load_run(..., trust_plugins=True)``)."""

    path: Path
    state: dict[str, Any]
    trusted: bool = False

    @property
    def run_id(self) -> str:
        return str(self.state.get("run_id", ""))

    @property
    def config(self) -> RunConfig:
        return from_dict(self.state["config"])

    @property
    def updates(self) -> int:
        return int(self.state["loop"]["counters"]["updates"])

    @functools.cached_property
    def student(self) -> "Student":
        """The trained student (a torch module in eval mode) on this machine's default device."""
        from evo_ued.experiments.evaluation import load_student

        return load_student(self.state)


def load_run(run: str, tracking_uri: str | None = None, trust_plugins: bool = False,
             checkpoint_dir: str | os.PathLike | None = None) -> RunCheckpoint:
    """The newest checkpoint of the MLflow run ``run`` (a run id, looked up in ``tracking_uri``'s store
    as ``evo-ued eval`` does), or of the checkpoint file ``run``.

    The checkpoint's config is stored data (docs/trust.md): one naming a ``module:function`` plugin is
    a ``ConfigError`` unless ``trust_plugins=True``. ``checkpoint_dir``: a folder of yours that holds
    the run's checkpoints (``<folder>/<run id>``), as ``--checkpoint-dir``."""
    _check_arg("run", run, (str, os.PathLike), "a run id or checkpoint path")
    _check_arg("tracking_uri", tracking_uri, (str, type(None)), "a tracking URI (str) or None")
    path, state = load_checkpoint(os.fspath(run), tracking_uri, checkpoint_dir)
    check_checkpoint(path, state, trust_plugins, opt_in=API_TRUST)
    return RunCheckpoint(Path(path), state, trusted=trust_plugins)


def _checked(run: str | RunCheckpoint, tracking_uri: str | None, trust_plugins: bool,
             checkpoint_dir: str | os.PathLike | None) -> RunCheckpoint:
    """``run`` loaded, or a given RunCheckpoint held to the same trust rule (unless it was loaded trusted)."""
    if not isinstance(run, RunCheckpoint):
        return load_run(run, tracking_uri, trust_plugins, checkpoint_dir)

    check_checkpoint(run.path, run.state, trust_plugins or run.trusted, opt_in=API_TRUST)
    return run


def evaluate_run(run: str | RunCheckpoint, mazes: str = "all", episodes: int = 100, seed: int = 0,
                 tracking_uri: str | None = None, trust_plugins: bool = False,
                 checkpoint_dir: str | os.PathLike | None = None) -> "pd.DataFrame":
    """Zero-shot evaluation with the paper's protocol, as ``evo-ued eval`` (nothing is logged back):
    one row per maze with ``maze``, ``solved_rate``, ``return``, ``episodes``, ``run_id``, ``method``.

    ``mazes``: all (the run's suite), comma-separated held-out names, or level files.
    ``trust_plugins``, ``checkpoint_dir``: as :func:`load_run`.
    """
    _check_arg("mazes", mazes, str, "all, comma-separated held-out names or level files (a str)")
    check_episodes(episodes, [], "episodes")  # the count now; its memory once the run's mazes are known
    check_seed(seed, "seed")
    import pandas as pd

    from evo_ued.algorithms.registry import algorithm_name
    from evo_ued.common.threads import torch_threads
    from evo_ued.student.evaluate import evaluate

    ckpt = _checked(run, tracking_uri, trust_plugins, checkpoint_dir)
    cfg = ckpt.config
    method = algorithm_name(cfg)  # before the evaluation: a plugin that cannot be imported fails first
    names = maze_list(mazes, "maze" if cfg.observation == "view" else "lava")
    check_episodes(episodes, names, "episodes")
    with torch_threads(cfg.act_threads):
        results = evaluate(ckpt.student, names, episodes, seed, reward=cfg.reward)
    return pd.DataFrame([{"maze": r.name, "solved_rate": r.solved_rate, "return": r.mean_return,
                          "episodes": r.episodes, "run_id": ckpt.run_id, "method": method}
                         for r in results])


_RUN_COLUMNS = ["run_id", "run_name", "algorithm", "preset", "seed", "key", "step", "value", "timestamp"]


def load_metrics(runs: str | Iterable[str], tracking_uri: str | None = None,
                 keys: str | Iterable[str] | None = None) -> "pd.DataFrame":
    """Every logged value of the runs' metrics as a long pandas DataFrame, one row per (run, key, step):
    ``run_id``, ``run_name``, ``algorithm``, ``preset``, ``seed``, ``key``, ``step`` (student updates),
    ``value``, ``timestamp`` (ms). ``keys`` keeps only those metrics (e.g. ``"eval/mean/solved_rate"``).
    A sweep's id stands for its child runs.

    A curve per run: ``df[df.key == K].pivot(index="step", columns="run_name", values="value")``.
    Unknown run ids and keys no run logged are a one-line ValueError.
    """
    run_ids = [runs] if isinstance(runs, str) else _str_list("runs", runs)
    wanted = None if keys is None else ([keys] if isinstance(keys, str) else _str_list("keys", keys))
    _check_arg("tracking_uri", tracking_uri, (str, type(None)), "a tracking URI (str) or None")
    import pandas as pd

    client, uri = _reader(tracking_uri, run_ids)
    run_ids = _expand_sweeps(client, run_ids)
    rows: list[dict[str, Any]] = []
    logged: set[str] = set()
    for run_id in run_ids:
        rows += _run_rows(client, run_id, wanted, logged)
    missing = sorted(set(wanted or []) - logged)
    if missing:
        raise ValueError(f"no run of {', '.join(run_ids)} logged the metric {missing[0]!r}; "
                         f"logged: {', '.join(sorted(logged)[:40])}")
    df = pd.DataFrame(rows, columns=_RUN_COLUMNS)
    return df.sort_values(["run_id", "key", "step"], ignore_index=True)


def list_runs(tracking_uri: str | None = None, experiment: str | None = None, sweep: str | None = None,
              state: str | None = None) -> list[dict[str, Any]]:
    """The runs of a store, newest first, as ``evo-ued runs`` lists them: one dict per run with
    ``run_id``, ``name``, ``variant``, ``state``, ``updates`` (None before the first), ``held_out_solved``
    (the final evaluation's mean solved rate, else the last training-time one; None if none ran),
    ``started`` (ISO local time), ``experiment``, ``sweep`` (the parent sweep's id, or "") and
    ``is_sweep``. Filters: ``experiment`` (a name), ``sweep`` (a sweep's id: its children), ``state``
    (running, finished, failed, killed). Reading creates nothing: a missing store is a ValueError.
    ``pd.DataFrame(list_runs())`` makes it a table."""
    for name, value in (("experiment", experiment), ("sweep", sweep), ("tracking_uri", tracking_uri)):
        if value is not None and (not isinstance(value, str) or not value.strip()):
            raise ValueError(f"{name} must be a non-empty string or None, got {value!r}")
    return catalog_runs(read_client(store_uri(tracking_uri)), experiment, sweep, state)


def _expand_sweeps(client: Any, run_ids: list[str]) -> list[str]:
    """``run_ids`` with each sweep's id replaced by its children's (a sweep's parent logs no metrics)."""
    out: list[str] = []
    for run_id in run_ids:
        try:
            is_sweep = client.get_run(run_id).data.tags.get(SWEEP_TAG) == "true"
        except Exception:  # noqa: BLE001 - _run_rows says "no run" in one line
            is_sweep = False
        if not is_sweep:
            out.append(run_id)
            continue
        children = sweep_children(client, run_id)
        if not children:
            raise ValueError(f"sweep {run_id} has no runs yet")
        out += [c for c in children if c not in out]
    return out


def _str_list(name: str, values: Any) -> list[str]:
    if not isinstance(values, Iterable) or isinstance(values, (bytes, dict)):
        raise ValueError(f"{name} must be a str or a list of str, got {type(values).__name__}")
    out = list(values)
    for v in out:
        _check_arg(name, v, str, "a str or a list of str")
    return out


def _reader(tracking_uri: str | None, run_ids: list[str]) -> tuple[Any, str]:
    """An MLflow client on the store, after checking that it exists and holds every run: reading
    creates nothing (no store, no migration, no stale-run marking)."""
    if not run_ids:
        raise ValueError("load_metrics needs at least one run id")
    for run_id in run_ids:
        if not isinstance(run_id, str) or not RUN_ID.match(run_id):
            raise ValueError(f"{run_id!r} is not an MLflow run id (32 hex digits)")
    uri, missing = missing_runs(tracking_uri, run_ids)
    if missing == "store":
        raise ValueError(f"tracking store {uri} does not exist; give the runs' store as tracking_uri")
    if missing is not None:
        raise ValueError(f"no run {missing} in {uri}; give the runs' store as tracking_uri")
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri), uri


def _run_rows(client: Any, run_id: str, wanted: list[str] | None, logged: set[str]) -> list[dict[str, Any]]:
    from mlflow.exceptions import MlflowException

    try:
        run = client.get_run(run_id)
    except MlflowException:
        raise ValueError(f"no run {run_id} in {client.tracking_uri}") from None
    tags, params = run.data.tags, run.data.params
    about = {"run_id": run_id, "run_name": run.info.run_name, "algorithm": tags.get("algorithm", ""),
             "preset": params.get("preset", ""), "seed": int(params["seed"]) if params.get("seed", "").isdigit() else -1}
    keys = sorted(run.data.metrics)
    logged.update(keys)
    rows = []
    for key in keys if wanted is None else [k for k in keys if k in wanted]:
        for m in client.get_metric_history(run_id, key):
            rows.append({**about, "key": key, "step": int(m.step), "value": float(m.value), "timestamp": int(m.timestamp)})
    return rows


def episode_gif(maze: str, run: str | RunCheckpoint, out: str | os.PathLike | None = None,
                tracking_uri: str | None = None, seed: int = 0, tile_size: int | None = None,
                trust_plugins: bool = False, checkpoint_dir: str | os.PathLike | None = None) -> tuple[Path, "Episode"]:
    """Play the run's student once on ``maze`` (a held-out name or level file) with evaluation's sampled
    actions and write an animated GIF, one frame per step plus the start; returns (path, episode).

    ``out`` defaults to ``<maze>-<run id's first 8>.gif`` in the current folder; it must end in .gif.
    ``trust_plugins``, ``checkpoint_dir``: as :func:`load_run`.
    """
    _check_arg("maze", maze, (str, os.PathLike), "a held-out maze name or a level file")
    _check_arg("out", out, (str, os.PathLike, type(None)), "a path ending in .gif, or None")
    check_seed(seed, "seed")
    if tile_size is not None:
        check_tile(tile_size)  # before the checkpoint is read and the episode played
    maze = os.fspath(maze)
    spec = resolve_maze(maze)  # a bad name or file is reported before any checkpoint is read
    if out is not None and not os.fspath(out).lower().endswith(".gif"):
        raise ValueError(f"{os.fspath(out)}: an episode is written as a GIF; give a path ending in .gif")
    ckpt = _checked(run, tracking_uri, trust_plugins, checkpoint_dir)
    path = Path(out) if out is not None else Path(f"{_safe(spec.name)}-{_safe(ckpt.run_id[:8]) if ckpt.run_id else 'checkpoint'}.gif")
    ep = write_episode_gif(ckpt.student, maze, path, seed=seed, reward=ckpt.config.reward, tile_size=tile_size)
    return path, ep


def _safe(name: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "maze"

