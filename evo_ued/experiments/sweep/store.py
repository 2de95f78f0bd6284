"""A sweep's MLflow bookkeeping: the parent run (its spec, command and machine), its child runs and
the tags that tie a child to its cell."""

from __future__ import annotations

import json
import os
import platform
import socket
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from evo_ued.common.errors import CheckpointError
from evo_ued.config.trust import refuse_stored_plugins as refuse
from evo_ued.experiments.sweep.spec import Cell, SweepError, SweepSpec, check_run_args, check_stored, run_config, \
    run_ident, setting_flags
from evo_ued.tracking.catalog import SWEEP_TAG
from evo_ued.tracking.locate import load_checkpoint
from evo_ued.tracking.lookup import get_or_create_experiment
from evo_ued.tracking.retry import is_locked

SPEC_TAG = "sweep.spec"      # the grid and flags, JSON: what --resume rebuilds the cells from


def grid_text(spec: SweepSpec) -> str:
    axes = "".join(f" x {k} {','.join(v)}" for k, v in spec.grid)
    return f"{','.join(spec.presets)}{axes} x seeds {','.join(map(str, spec.seeds))}"


def create_parent(client, uri: str, experiment: str, spec: SweepSpec, command: str) -> tuple[str, str]:
    """(experiment id, parent run id): the sweep's experiment and its parent run, before any task."""
    from mlflow.entities import Param

    exp_id = get_or_create_experiment(client, uri, experiment)
    tags = {
        SWEEP_TAG: "true",
        SPEC_TAG: json.dumps(asdict(spec)),
        "sweep.command": command,
        "sweep.grid": grid_text(spec),
        "sweep.checkpoint_root": spec.checkpoint_root,
        "sweep.host": socket.gethostname(),
        "sweep.machine": machine_description(),
    }
    run = client.create_run(exp_id, run_name=f"sweep-{time.strftime('%Y%m%d-%H%M%S')}", tags=tags)
    pid = run.info.run_id
    params = [Param("presets", ",".join(spec.presets)), Param("seeds", ",".join(map(str, spec.seeds))),
              Param("run_args", " ".join(spec.run_args)[:6000]), Param("cpus_per_run", str(spec.cpus_per_run))]
    params += [Param(f"grid.{k}", ",".join(v)[:6000]) for k, v in spec.grid]
    client.log_batch(pid, params=params, synchronous=True)
    return exp_id, pid


def store_spec(client, sweep_id: str, spec: SweepSpec) -> None:
    """Record a resume's changes to the spec (resources, checkpoint root) on the parent run."""
    client.set_tag(sweep_id, SPEC_TAG, json.dumps(asdict(spec)))
    client.set_tag(sweep_id, "sweep.checkpoint_root", spec.checkpoint_root)


def load_sweep(client, sweep_id: str) -> tuple[Any, SweepSpec]:
    """The parent run and its spec; SweepError if ``sweep_id`` is not a sweep's parent run."""
    from mlflow.exceptions import MlflowException

    try:
        run = client.get_run(sweep_id)
    except MlflowException:
        raise SweepError(f"'{sweep_id}' is not a run in this store (see --tracking-uri)") from None
    if run.data.tags.get(SWEEP_TAG) != "true" or SPEC_TAG not in run.data.tags:
        raise SweepError(f"run '{sweep_id}' is not a sweep (no {SWEEP_TAG} tag); give the sweep's parent run id")
    try:
        spec = SweepSpec(**json.loads(run.data.tags[SPEC_TAG]))
    except (TypeError, ValueError) as exc:
        raise SweepError(f"sweep '{sweep_id}': its {SPEC_TAG} tag is not a sweep spec ({exc})") from None
    check_stored(spec, sweep_id, SPEC_TAG)
    return run, spec


def refuse_stored_plugins(spec: SweepSpec, sweep_id: str) -> None:
    """The spec is store data: a plugin its run options or grid values name is imported only with
    --trust-plugins (`evo-ued run --resume`'s rule, the same check). Building a config reads values and
    imports nothing."""
    check_run_args(spec.run_args)
    settings = [[]] + [setting_flags(k, v) for k, values in spec.grid for v in values]
    for preset in spec.presets:
        for flags in settings:  # a plugin comes from one key: each grid value alone names all of them
            cfg = run_config(["--preset", str(preset), *spec.run_args, *flags])
            refuse(cfg, f"sweep {sweep_id}'s stored run options ({SPEC_TAG} tag)", what="a sweep's store",
                   trusted=False)


def children(client, exp_id: str, sweep_id: str) -> list[Any]:
    """The sweep's active child runs (newest first)."""
    return client.search_runs([exp_id], filter_string=f"tags.mlflow.parentRunId = '{sweep_id}'",
                              max_results=5000, order_by=["attributes.start_time DESC"])


def poll_children(client, exp_id: str, sweep_id: str) -> list[Any] | None:
    """:func:`children` for the progress display, or None while the store is locked (a run holding
    sqlite's write lock past its timeout): the poll is skipped, the sweep goes on."""
    try:
        return children(client, exp_id, sweep_id)
    except Exception as exc:
        if is_locked(exc):
            return None
        raise


def cell_tags(sweep_id: str, cell: Cell) -> dict[str, str]:
    """A child run's tags: its parent, its cell, and each grid setting as its own tag (a column in the
    MLflow UI, and a key for `evo-ued report --group-by grid.KEY`)."""
    from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID

    tags = {MLFLOW_PARENT_RUN_ID: sweep_id, "sweep.id": sweep_id, "preset": cell.preset, "seed": str(cell.seed)}
    if cell.settings:
        tags["sweep.cell"] = cell.setting
        tags.update({f"grid.{k}": v for k, v in cell.settings})
    return tags


def find_child(client, exp_id: str, sweep_id: str, cell: Cell):
    runs = client.search_runs([exp_id], filter_string=(f"tags.mlflow.parentRunId = '{sweep_id}' and "
                                                       f"tags.preset = '{cell.preset}' and tags.seed = '{cell.seed}'"))
    # The grid's settings are matched here, not in the filter: a value may hold any character.
    return next((r for r in runs if run_ident(r.data.tags) == cell.ident()), None)


def newest_checkpoint(uri: str, run_id: str, checkpoint_root: str | None = None) -> Path | None:
    """The run's newest readable checkpoint (found through the store, else its downloaded artifact:
    a worker on another node than the one that wrote it); None if it has none. ``checkpoint_root``:
    the sweep's own folder, where the run's logged checkpoint_dir may lie (docs/trust.md)."""
    try:
        return load_checkpoint(run_id, uri, checkpoint_root)[0]
    except CheckpointError:
        return None


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{socket.gethostname()}: {os.cpu_count()} CPUs ({cpu}), {platform.system()} {platform.release()}, Python {platform.python_version()}"
