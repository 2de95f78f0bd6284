"""`evo-ued sweep`'s command line: every bad input is one line and status 2 before Ray or any run starts."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from evo_ued import config as C
from evo_ued.common.errors import CheckpointError
from evo_ued.experiments.run_args import Parser
from evo_ued.experiments.sweep.driver import run_sweep
from evo_ued.experiments.sweep.grid import check_grid, load_grid_file, parse_grid_flags
from evo_ued.experiments.sweep.ray_cluster import check_address, check_fits
from evo_ued.experiments.sweep.roots import resume_root
from evo_ued.experiments.sweep.spec import SweepError, SweepSpec, cell_configs, check_run_args, parse_presets, \
    parse_seeds
from evo_ued.experiments.sweep.store import create_parent, load_sweep, refuse_stored_plugins, store_spec
from evo_ued.levels.level import LevelError
from evo_ued.tracking.locate import absolute_uri, default_checkpoint_root
from evo_ued.tracking.store import client_for
from evo_ued.tracking.uris import check_tracking_uri, resolve_tracking_uri

RESUME_TAKES = ("--address", "--cpus", "--tracking-uri", "--checkpoint-root", "--accept-stored-root", "--cpus-per-run",
                "--gpus-per-run", "--max-retries", "--poll", "--trust-plugins")


def _parser():
    p = Parser(prog="evo-ued sweep", allow_abbrev=False, description=(
        "Run every (preset, grid setting, seed) as its own training run (the code path of `evo-ued run`), each a "
        "Ray task and an MLflow child run of the sweep's parent run, named and tagged by its variant. Every other "
        "option is an `evo-ued run` option applied to every run (see evo-ued run --help)."))
    p.add_argument("--presets", help="comma-separated presets, e.g. accel,plr-robust,dr")
    p.add_argument("--seeds", help="seeds: 0-4, 0,2,5 or 0-2,7")
    p.add_argument("--grid", action="append", metavar="KEY=V1,V2",
                   help="also vary a setting (a config key as in a TOML config: replay_prob, editor, ppo.lr, ...; "
                        "each value as its `evo-ued run` flag takes it, true/false for a switch); repeat it for a "
                        "product: --grid replay_prob=0.8,0.9 --grid capacity=4000,10000")
    p.add_argument("--grid-file", metavar="FILE.toml",
                   help="the grid as a TOML [grid] table (key = [values]; [grid.ppo] for PPO settings), e.g. for "
                        "values that hold commas: operators = [\"add,remove\", \"add_lava,remove_lava\"]")
    p.add_argument("--cpus-per-run", type=int, default=None, metavar="N",
                   help="Ray CPUs per run, also the run's torch threads (default: 1)")
    p.add_argument("--gpus-per-run", type=float, default=None, metavar="F",
                   help="Ray GPUs per run; a fraction shares one GPU (0.2: five runs per GPU; default: 0, CPU runs)")
    p.add_argument("--cpus", type=int, default=None, metavar="N",
                   help="CPUs of the local Ray (default: all of this machine's); runs queue when they are taken")
    p.add_argument("--address", default=None, metavar="auto|HOST:PORT|ray://HOST:PORT",
                   help="an existing Ray cluster (default: start a private local Ray on this machine, listening on "
                        "127.0.0.1 only)")
    p.add_argument("--resume", metavar="SWEEP_ID", help="continue a stopped sweep (its parent run id)")
    p.add_argument("--trust-plugins", action="store_true",
                   help="with --resume: import the module:function plugins the sweep's stored run options name "
                        "(refused without it: the store is data, not code)")
    p.add_argument("--tracking-uri", default=None,
                   help="MLflow store shared by every worker (default: MLFLOW_TRACKING_URI, else the nearest runs/mlflow.db "
                        "at or above the current folder)")
    p.add_argument("--experiment", default=None, help="the sweep's MLflow experiment (default: evo-ued-sweep-<date-time>)")
    p.add_argument("--checkpoint-root", default=None, metavar="DIR",
                   help="checkpoints of every run, shared by every worker (default: <store folder>/checkpoints); "
                        "with --resume, where the resumed runs write")
    p.add_argument("--accept-stored-root", action="store_true",
                   help="with --resume: write under the checkpoint root stored in the sweep even where it is not "
                        "the store's default (refused without it: the store is data, it does not choose folders)")
    p.add_argument("--max-retries", type=int, default=None, metavar="N",
                   help="times Ray re-runs a run whose worker died; each continues from its checkpoint (default: 3)")
    p.add_argument("--poll", type=float, default=10.0, metavar="S", help="seconds between progress updates (default: 10)")
    return p


def main(argv: Sequence[str]) -> int:
    """`evo-ued sweep`; every bad input is one line and status 2 before Ray or any run starts."""
    ns, run_args = _parser().parse_known_args(list(argv))
    try:
        uri = check_tracking_uri(absolute_uri(resolve_tracking_uri(ns.tracking_uri)))
        if ns.cpus is not None and (ns.cpus < 1 or ns.address is not None):
            raise SweepError("--cpus (>= 1) sizes the local Ray; a cluster given by --address has its own CPUs")
        if ns.address is not None:
            check_address(ns.address)
        if ns.resume:
            client, exp_id, sweep_id, experiment, spec = _resumed(ns, run_args, uri)
        else:
            client, exp_id, sweep_id, experiment, spec = _created(ns, run_args, uri, argv)
    except SystemExit as exc:  # argparse inside parse_run_args already printed its one line
        return int(exc.code or 2)
    except (SweepError, C.ConfigError, LevelError, ValueError, CheckpointError) as exc:
        print(f"evo-ued sweep: error: {exc}", file=sys.stderr)
        return 2
    return run_sweep(client, uri, exp_id, sweep_id, experiment, spec, ns.address, poll=ns.poll, cpus=ns.cpus)


def _resumed(ns: argparse.Namespace, run_args: list[str], uri: str) -> tuple[Any, str, str, str, SweepSpec]:
    """(client, experiment id, sweep id, experiment, spec) of ``--resume``: the stored spec, checked as
    store data (plugins, shape, where it may write), with this command's resources."""
    if ns.presets or ns.seeds or run_args or ns.experiment or ns.grid or ns.grid_file:
        raise SweepError(f"--resume takes only {', '.join(RESUME_TAKES)}: the grid and run options are the "
                         "sweep's own")
    client = client_for(uri)
    parent, spec = load_sweep(client, ns.resume)
    if not ns.trust_plugins:
        refuse_stored_plugins(spec, ns.resume)
    stored = (spec.cpus_per_run, spec.gpus_per_run, spec.max_retries, spec.checkpoint_root)
    spec.cpus_per_run = ns.cpus_per_run or spec.cpus_per_run
    spec.gpus_per_run = spec.gpus_per_run if ns.gpus_per_run is None else ns.gpus_per_run
    spec.max_retries = spec.max_retries if ns.max_retries is None else ns.max_retries
    exp_id, sweep_id = parent.info.experiment_id, ns.resume
    experiment = client.get_experiment(exp_id).name
    check_fits(spec, ns.cpus, ns.address)
    check_grid(spec.grid, spec.presets, spec.run_args)
    cell_configs(spec, uri, experiment)
    spec.checkpoint_root = resume_root(spec.checkpoint_root, ns.checkpoint_root, uri, ns.accept_stored_root, sweep_id)
    if (spec.cpus_per_run, spec.gpus_per_run, spec.max_retries, spec.checkpoint_root) != stored:
        store_spec(client, sweep_id, spec)
    return client, exp_id, sweep_id, experiment, spec


def _created(ns: argparse.Namespace, run_args: list[str], uri: str,
             argv: Sequence[str]) -> tuple[Any, str, str, str, SweepSpec]:
    """(client, experiment id, sweep id, experiment, spec) of a new sweep: every cell's config checked,
    then the experiment and the parent run created."""
    if not ns.presets or not ns.seeds:
        raise SweepError("give --presets and --seeds (or --resume SWEEP_ID)")
    if ns.accept_stored_root:
        raise SweepError("--accept-stored-root goes with --resume SWEEP_ID (a new sweep's root is --checkpoint-root)")
    check_run_args(run_args)
    presets = parse_presets(ns.presets)
    axes = parse_grid_flags(ns.grid or []) + (load_grid_file(ns.grid_file) if ns.grid_file else [])
    spec = SweepSpec(presets, parse_seeds(ns.seeds), list(run_args),
                     cpus_per_run=1 if ns.cpus_per_run is None else ns.cpus_per_run,
                     gpus_per_run=0.0 if ns.gpus_per_run is None else ns.gpus_per_run,
                     max_retries=3 if ns.max_retries is None else ns.max_retries,
                     checkpoint_root=str(Path(ns.checkpoint_root).resolve()) if ns.checkpoint_root
                     else str(default_checkpoint_root(uri)), grid=axes)
    spec.cells()  # the count first: it is instant, each grid value's parse is not
    spec.grid = check_grid(axes, presets, run_args)
    if spec.cpus_per_run < 1 or spec.max_retries < 0:
        raise SweepError("--cpus-per-run must be >= 1 and --max-retries >= 0")
    experiment = ns.experiment or f"evo-ued-sweep-{time.strftime('%Y%m%d-%H%M%S')}"
    check_fits(spec, ns.cpus, ns.address)
    cell_configs(spec, uri, experiment)  # every cell's config is checked before anything is created
    client = client_for(uri)
    command = "evo-ued sweep " + " ".join(shlex.quote(a) for a in argv)
    exp_id, sweep_id = create_parent(client, uri, experiment, spec, command)
    return client, exp_id, sweep_id, experiment, spec
