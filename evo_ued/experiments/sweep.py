"""`evo-ued sweep`: a presets x seeds grid of training runs, each a Ray task, each an MLflow child run.

Plain Ray tasks, not Ray Tune: every run already tracks itself in MLflow and checkpoints/resumes
itself (`evo_ued.experiments.run`), which is what Tune would add; Tune's restore is not coordinated with MLflow
(an interrupted trial gets a second MLflow run), and a grid needs no search algorithm or scheduler.

Fault tolerance comes from making a cell's task idempotent: under a file lock per cell (held by the
training process, so the OS releases it when that process dies however it dies) the task looks up its
child run by tags; a FINISHED run is skipped, an unfinished one continues from its newest checkpoint
in the same MLflow run, and one that died before its first checkpoint is deleted and started again.
Ray re-runs a task whose worker died (`--max-retries`); `--resume SWEEP_ID` re-submits every cell
that is not FINISHED after the driver itself stopped. A task orphaned by a killed driver still holds
its lock, so a resumed sweep waits for it instead of training the same cell twice.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import re
import shlex
import signal
import socket
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

from evo_ued import config as C
from evo_ued.tracking.locate import absolute_uri, default_checkpoint_root
from evo_ued.tracking.retry import is_locked, with_retry
from evo_ued.tracking.store import client_for
from evo_ued.tracking.uris import check_tracking_uri, resolve_tracking_uri

SWEEP_TAG = "evo_ued.sweep"  # "true" on a sweep's parent run
SPEC_TAG = "sweep.spec"      # the grid and flags, JSON: what --resume rebuilds the cells from
RUN_FLAGS_OWNED = ("--preset", "--seed", "--resume", "--experiment", "--tracking-uri")
MAX_CELLS = 10_000  # runs in one sweep: each is a training run and an MLflow child run


class SweepError(ValueError):
    """Bad sweep input (one line; exit status 2 before any work)."""


@dataclass(frozen=True)
class Cell:
    preset: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.preset}-s{self.seed}"


@dataclass
class SweepSpec:
    """Everything that defines a sweep's cells; stored on the parent run so --resume rebuilds them."""

    presets: list[str]
    seeds: list[int]
    run_args: list[str] = field(default_factory=list)
    cpus_per_run: int = 1
    gpus_per_run: float = 0.0
    max_retries: int = 3
    checkpoint_root: str = ""

    def cells(self) -> list[Cell]:
        """The grid; SweepError past :data:`MAX_CELLS` (a stored spec too: --resume reads it from the store)."""
        if len(self.presets) * len(self.seeds) > MAX_CELLS:
            raise SweepError(f"the grid has {len(self.presets)} presets x {len(self.seeds)} seeds = "
                             f"{len(self.presets) * len(self.seeds):,} runs; a sweep runs at most {MAX_CELLS:,}")
        return [Cell(p, s) for p in self.presets for s in self.seeds]


def parse_presets(text: str) -> list[str]:
    names = C.split_list(text)
    if not names:
        raise SweepError("--presets is empty; give e.g. accel,plr-robust,dr")
    for n in names:
        if n not in C.PRESETS:
            raise SweepError(f"unknown preset '{n}'; allowed: {', '.join(C.PRESETS)}")
    if len(set(names)) != len(names):
        raise SweepError(f"--presets names a preset twice: {text}")
    return names


_RANGE = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0..4], '0,3,7', '0-2,9'; ValueError on anything else, empty or descending."""
    seeds: list[int] = []
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p for p in parts):
        raise SweepError(f"--seeds {text!r} is empty or malformed; use e.g. 0-4 or 0,2,5")
    for part in parts:
        m = _RANGE.match(part)
        if m is None:
            raise SweepError(f"--seeds: {part!r} is not a seed or a range A-B of non-negative integers")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if hi < lo:
            raise SweepError(f"--seeds: range {part!r} is empty (end before start)")
        if hi > C.MAX_SEED:
            raise SweepError(f"--seeds: {part!r} goes past the largest seed, {C.MAX_SEED}")
        if len(seeds) + hi - lo + 1 > MAX_CELLS:  # counted before the list is built: 0-10**12 is instant
            raise SweepError(f"--seeds {text!r} names at least {len(seeds) + hi - lo + 1:,} seeds; a sweep runs at "
                             f"most {MAX_CELLS:,} runs")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds {text!r} names a seed twice")
    return seeds


def cell_config(spec: SweepSpec, cell: Cell, tracking_uri: str, experiment: str) -> C.RunConfig:
    """The cell's RunConfig, built exactly as `evo-ued run --preset P --seed S RUN_ARGS` builds it."""
    from evo_ued.experiments.run_args import parse_run_args

    cfg, _, _ = parse_run_args(["--preset", cell.preset, "--seed", str(cell.seed), *spec.run_args])
    threads: dict[str, Any] = {}
    # --cpus-per-run is both Ray's CPU request and the run's torch threads, unless set explicitly.
    if not any(a.split("=")[0] == "--threads" for a in spec.run_args):
        threads["threads"] = spec.cpus_per_run
    if not any(a.split("=")[0] == "--act-threads" for a in spec.run_args):
        threads["act_threads"] = spec.cpus_per_run
    cfg = C.apply_overrides(cfg, {**threads, "tracking_uri": tracking_uri, "experiment": experiment,
                                  "checkpoint_dir": spec.checkpoint_root}, "sweep")
    return C.validate(cfg)


def cell_configs(spec: SweepSpec, tracking_uri: str, experiment: str) -> dict[Cell, C.RunConfig]:
    """Every cell's config, checked: built and validated once per preset, since cells of one preset
    differ only in the seed (parse_seeds bounds it). Building each of 10,000 cells would take minutes."""
    import dataclasses

    first: dict[str, C.RunConfig] = {}
    out = {}
    for cell in spec.cells():
        if cell.preset not in first:
            first[cell.preset] = cell_config(spec, cell, tracking_uri, experiment)
        out[cell] = dataclasses.replace(first[cell.preset], seed=cell.seed)
    return out


def check_run_args(run_args: Sequence[str]) -> None:
    for a in run_args:
        if a.split("=")[0] in RUN_FLAGS_OWNED:
            raise SweepError(f"{a.split('=')[0]} is set by the sweep (use --presets, --seeds, --resume SWEEP_ID, "
                             "--experiment and --tracking-uri of `evo-ued sweep`)")


# ----------------------------------------------------------------------------------- the store
def create_parent(client, uri: str, experiment: str, spec: SweepSpec, command: str) -> tuple[str, str]:
    """(experiment id, parent run id): the sweep's experiment and its parent run, before any task."""
    from evo_ued.tracking.lookup import get_or_create_experiment

    exp_id = get_or_create_experiment(client, uri, experiment)
    tags = {
        SWEEP_TAG: "true",
        SPEC_TAG: json.dumps(asdict(spec)),
        "sweep.command": command,
        "sweep.grid": f"{','.join(spec.presets)} x seeds {','.join(map(str, spec.seeds))}",
        "sweep.checkpoint_root": spec.checkpoint_root,
        "sweep.host": socket.gethostname(),
        "sweep.machine": machine_description(),
    }
    run = client.create_run(exp_id, run_name=f"sweep-{time.strftime('%Y%m%d-%H%M%S')}", tags=tags)
    pid = run.info.run_id
    from mlflow.entities import Param

    client.log_batch(pid, params=[Param("presets", ",".join(spec.presets)), Param("seeds", ",".join(map(str, spec.seeds))),
                                  Param("run_args", " ".join(spec.run_args)[:6000]),
                                  Param("cpus_per_run", str(spec.cpus_per_run))], synchronous=True)
    return exp_id, pid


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
    if not (isinstance(spec.run_args, list) and all(isinstance(a, str) for a in spec.run_args)
            and isinstance(spec.presets, list) and isinstance(spec.seeds, list)):
        raise SweepError(f"sweep '{sweep_id}': its {SPEC_TAG} tag is not a sweep spec (presets, seeds and run_args "
                         "must be lists)")
    return run, spec


def refuse_stored_plugins(spec: SweepSpec, sweep_id: str) -> None:
    """The spec is store data: a plugin its run options name is imported only with --trust-plugins
    (`evo-ued run --resume`'s rule, the same check). Building a config reads values and imports nothing."""
    from evo_ued.config.trust import refuse_stored_plugins as refuse
    from evo_ued.experiments.run_args import parse_run_args

    check_run_args(spec.run_args)
    for preset in spec.presets:
        cfg, _, _ = parse_run_args(["--preset", str(preset), *spec.run_args])
        refuse(cfg, f"sweep {sweep_id}'s stored run options ({SPEC_TAG} tag)", what="a sweep's store", trusted=False)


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


def _stop_on_signals() -> dict:
    """SIGINT and SIGTERM stop the sweep as Ctrl-C does, even when it was started in the background
    (a shell starts background jobs with SIGINT ignored); returns the previous handlers."""
    def stop(signum, frame):
        raise KeyboardInterrupt

    return {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}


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


# ------------------------------------------------------------------------------------ the task
def cell_tags(sweep_id: str, cell: Cell) -> dict[str, str]:
    from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID

    return {MLFLOW_PARENT_RUN_ID: sweep_id, "sweep.id": sweep_id, "preset": cell.preset, "seed": str(cell.seed)}


def find_child(client, exp_id: str, sweep_id: str, cell: Cell):
    runs = client.search_runs([exp_id], filter_string=(f"tags.mlflow.parentRunId = '{sweep_id}' and "
                                                       f"tags.preset = '{cell.preset}' and tags.seed = '{cell.seed}'"))
    return runs[0] if runs else None


def newest_checkpoint(uri: str, run_id: str, checkpoint_root: str | None = None) -> Path | None:
    """The run's newest readable checkpoint (found through the store, else its downloaded artifact:
    a worker on another node than the one that wrote it); None if it has none. ``checkpoint_root``:
    the sweep's own folder, where the run's logged checkpoint_dir may lie (docs/trust.md)."""
    from evo_ued.common.errors import CheckpointError
    from evo_ued.tracking.locate import load_checkpoint

    try:
        return load_checkpoint(run_id, uri, checkpoint_root)[0]
    except CheckpointError:
        return None


def lock_dir(root: str | Path, sweep_id: str) -> Path:
    return Path(root) / "sweeps" / sweep_id


def train_cell(job: dict[str, Any]) -> dict[str, Any]:
    """One cell, in a Ray worker: skip if finished, else train (resuming its newest checkpoint)."""
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    import torch
    from filelock import FileLock

    from evo_ued.experiments.run import run

    # Ray reuses workers and an imported torch ignores OMP_NUM_THREADS set later: set it here.
    torch.set_num_threads(int(job["threads"]))
    cell, sweep_id, root = Cell(job["preset"], int(job["seed"])), job["sweep_id"], Path(job["checkpoint_root"])
    locks = lock_dir(root, sweep_id)
    locks.mkdir(parents=True, exist_ok=True)
    with FileLock(str(locks / f"{cell.key}.lock")):
        (locks / f"{cell.key}.worker").write_text(f"{os.getpid()} {socket.gethostname()}\n")
        client = client_for(job["tracking_uri"])
        child = find_child(client, job["experiment_id"], sweep_id, cell)
        resume = None
        if child is not None and child.info.status == "FINISHED":
            return {"run_id": child.info.run_id, "status": "FINISHED", "skipped": True}
        if child is not None:
            resume = newest_checkpoint(job["tracking_uri"], child.info.run_id, job["config"].get("checkpoint_dir"))
            if resume is None:  # died before its first checkpoint: nothing to continue
                client.set_tag(child.info.run_id, "sweep.discarded", "no checkpoint; the cell restarted")
                client.delete_run(child.info.run_id)
        result = run(C.from_dict(job["config"]), resume=None if resume is None else str(resume), progress=False,
                     extra_tags=cell_tags(sweep_id, cell))
        return {"run_id": result.run_id, "status": result.status, "skipped": False, "updates": result.updates}


# ---------------------------------------------------------------------------------------- Ray
def check_address(address: str) -> str:
    """Fail fast on an unreachable cluster: `ray.init` on a dead address retries for minutes."""
    if address == "auto":
        found = os.environ.get("RAY_ADDRESS") or _current_cluster()
        if not found:
            raise SweepError("--address auto: no running Ray cluster found on this machine (start one with "
                             "`ray start --head`, or give --address HOST:PORT)")
        _tcp_check(found, address)
        return address
    _tcp_check(address, address)
    return address


def _current_cluster() -> str | None:
    # Where `ray start --head` records the newest local cluster's address (what address="auto" reads).
    import tempfile

    path = Path(os.environ.get("RAY_TMPDIR", tempfile.gettempdir())) / "ray" / "ray_current_cluster"
    try:
        return path.read_text().strip() or None
    except OSError:
        return None


def _tcp_check(target: str, shown: str, timeout: float = 5.0) -> None:
    hostport = target.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        if target.startswith("ray://"):
            host, port = hostport, "10001"
        else:
            raise SweepError(f"--address {shown!r}: use auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise SweepError(f"--address {shown!r}: cannot reach a Ray cluster at {host}:{port} ({exc.strerror or exc})") from None


def start_ray(address: str | None, cpus: int | None = None) -> None:
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is not None:
        ray.init(address=address, **quiet)
        return
    # address="local": a private instance even while another cluster runs here (a plain ray.init()
    # would join the newest `ray start` cluster and refuse num_cpus).
    os.environ.setdefault("RAY_AUTH_MODE", "token")
    for attempt in range(3):
        try:
            ray.init(address="local", num_cpus=cpus, include_dashboard=False, **quiet)
            return
        except Exception:
            # Ray waits a fixed 30 s for its raylet; an overloaded machine can miss that: try again.
            ray.shutdown()
            if attempt == 2:
                raise


# ------------------------------------------------------------------------------------- driver
def run_sweep(client, uri: str, exp_id: str, sweep_id: str, experiment: str, spec: SweepSpec,
              address: str | None, poll: float = 10.0, stream=None, cpus: int | None = None) -> int:
    """Submit every cell that is not FINISHED, follow them, end the parent run; the exit status."""
    import ray

    from evo_ued.experiments.sweep_progress import SweepProgress

    stream = stream or sys.stderr
    cells = spec.cells()
    configs = cell_configs(spec, uri, experiment)
    done = {(r.data.tags.get("preset"), r.data.tags.get("seed")) for r in children(client, exp_id, sweep_id)
            if r.info.status == "FINISHED"}
    todo = [c for c in cells if (c.preset, str(c.seed)) not in done]
    progress = SweepProgress(cells, {c: configs[c].updates for c in cells}, stream)
    client.update_run(sweep_id, status="RUNNING")
    print(f"sweep {sweep_id}: {len(cells)} runs ({len(cells) - len(todo)} finished already) in experiment "
          f"'{experiment}' of {uri}", file=stream, flush=True)
    if not todo:
        progress.update(children(client, exp_id, sweep_id), {}, final=True)
        client.set_terminated(sweep_id, "FINISHED")
        print(f"sweep {sweep_id}: every run had finished already; nothing to train", file=stream)
        return 0
    t0 = time.perf_counter()
    try:
        start_ray(address, cpus)
    except Exception as exc:
        client.set_terminated(sweep_id, "FAILED")
        print(f"evo-ued sweep: error: cannot start Ray: {str(exc).strip().splitlines()[0][:300]}; retry with "
              f"evo-ued sweep --resume {sweep_id} --tracking-uri {shlex.quote(uri)}", file=stream)
        return 1
    client.set_tag(sweep_id, "sweep.ray_start_s", f"{time.perf_counter() - t0:.2f}")
    task = ray.remote(**task_options(spec))(train_cell)
    pending = {}
    for c in todo:
        job = {"preset": c.preset, "seed": c.seed, "sweep_id": sweep_id, "experiment_id": exp_id,
               "tracking_uri": uri, "checkpoint_root": spec.checkpoint_root, "threads": configs[c].threads,
               "config": C.to_dict(configs[c])}
        pending[task.remote(job)] = c
    failed: dict[Cell, str] = {}
    status = "FINISHED"
    previous = _stop_on_signals()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=poll)
            for ref in ready:
                c = pending.pop(ref)
                try:
                    res = ray.get(ref)
                    if res["status"] != "FINISHED":
                        failed[c] = f"ended {res['status']}"
                except Exception as exc:  # RayTaskError (a Python error) or WorkerCrashedError (retries spent)
                    failed[c] = str(exc).strip().splitlines()[-1][:300]
            runs = poll_children(client, exp_id, sweep_id)
            if runs is not None:
                progress.update(runs, failed)
    except KeyboardInterrupt:
        status = "KILLED"
        for ref in pending:
            ray.cancel(ref)  # KeyboardInterrupt in the task: the run ends KILLED, its checkpoints kept
        print("stopping: waiting up to 60 s for the runs to close (Ctrl-C again to leave them)", file=stream)
        ray.wait(list(pending), num_returns=len(pending), timeout=60)
    except BaseException:
        with_retry(client.set_terminated, sweep_id, "FAILED")
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        runs = poll_children(client, exp_id, sweep_id)
        if runs is not None:
            progress.update(runs, failed, final=True)
        ray.shutdown()
    if failed and status == "FINISHED":
        status = "FAILED"
        for c, why in failed.items():
            print(f"  {c.key}: {why}", file=stream)
    with_retry(client.set_terminated, sweep_id, status)
    if status != "FINISHED":
        print(f"sweep {sweep_id} {status.lower()}; continue with: evo-ued sweep --resume {sweep_id} "
              f"--tracking-uri {shlex.quote(uri)}", file=stream)
        return 130 if status == "KILLED" else 1
    print(f"sweep {sweep_id}: finished; report with: evo-ued report {sweep_id} --tracking-uri {shlex.quote(uri)} -o report",
          file=stream)
    return 0


# ---------------------------------------------------------------------------------------- CLI
def _parser():
    from evo_ued.experiments.run_args import Parser

    p = Parser(prog="evo-ued sweep", allow_abbrev=False, description=(
        "Run every (preset, seed) as its own training run (the code path of `evo-ued run`), each a Ray task "
        "and an MLflow child run of the sweep's parent run. Every other option is an `evo-ued run` option "
        "applied to every run (see evo-ued run --help)."))
    p.add_argument("--presets", help="comma-separated presets, e.g. accel,plr-robust,dr")
    p.add_argument("--seeds", help="seeds: 0-4, 0,2,5 or 0-2,7")
    p.add_argument("--cpus-per-run", type=int, default=None, metavar="N",
                   help="Ray CPUs per run, also the run's torch threads (default: 1)")
    p.add_argument("--gpus-per-run", type=float, default=None, metavar="F",
                   help="Ray GPUs per run; a fraction shares one GPU (0.2: five runs per GPU; default: 0, CPU runs)")
    p.add_argument("--cpus", type=int, default=None, metavar="N",
                   help="CPUs of the local Ray (default: all of this machine's); runs queue when they are taken")
    p.add_argument("--address", default=None, metavar="auto|HOST:PORT|ray://HOST:PORT",
                   help="an existing Ray cluster (default: start a private local Ray on this machine)")
    p.add_argument("--resume", metavar="SWEEP_ID", help="continue a stopped sweep (its parent run id)")
    p.add_argument("--trust-plugins", action="store_true",
                   help="with --resume: import the module:function plugins the sweep's stored run options name "
                        "(refused without it: the store is data, not code)")
    p.add_argument("--tracking-uri", default=None,
                   help="MLflow store shared by every worker (default: MLFLOW_TRACKING_URI, else sqlite:///runs/mlflow.db)")
    p.add_argument("--experiment", default=None, help="the sweep's MLflow experiment (default: evo-ued-sweep-<date-time>)")
    p.add_argument("--checkpoint-root", default=None, metavar="DIR",
                   help="checkpoints of every run, shared by every worker (default: <store folder>/checkpoints)")
    p.add_argument("--max-retries", type=int, default=None, metavar="N",
                   help="times Ray re-runs a run whose worker died; each continues from its checkpoint (default: 3)")
    p.add_argument("--poll", type=float, default=10.0, metavar="S", help="seconds between progress updates (default: 10)")
    return p


def main(argv: Sequence[str]) -> int:
    """`evo-ued sweep`; every bad input is one line and status 2 before Ray or any run starts."""
    from evo_ued.algorithms.checkpoint import CheckpointError
    from evo_ued.levels.level import LevelError

    ns, run_args = _parser().parse_known_args(list(argv))
    try:
        uri = check_tracking_uri(absolute_uri(resolve_tracking_uri(ns.tracking_uri)))
        if ns.cpus is not None and (ns.cpus < 1 or ns.address is not None):
            raise SweepError("--cpus (>= 1) sizes the local Ray; a cluster given by --address has its own CPUs")
        if ns.address is not None:
            check_address(ns.address)
        if ns.resume:
            if ns.presets or ns.seeds or run_args or ns.experiment or ns.checkpoint_root:
                raise SweepError("--resume takes only --address, --cpus, --tracking-uri, --cpus-per-run, --gpus-per-run, "
                                 "--max-retries, --poll and --trust-plugins: the grid and run options are the sweep's own")
            client = client_for(uri)
            parent, spec = load_sweep(client, ns.resume)
            if not ns.trust_plugins:
                refuse_stored_plugins(spec, ns.resume)
            if ns.cpus_per_run is not None or ns.max_retries is not None or ns.gpus_per_run is not None:
                spec.cpus_per_run = ns.cpus_per_run or spec.cpus_per_run
                spec.gpus_per_run = spec.gpus_per_run if ns.gpus_per_run is None else ns.gpus_per_run
                spec.max_retries = spec.max_retries if ns.max_retries is None else ns.max_retries
                client.set_tag(ns.resume, SPEC_TAG, json.dumps(asdict(spec)))
            exp_id, sweep_id = parent.info.experiment_id, ns.resume
            experiment = client.get_experiment(exp_id).name
            check_fits(spec, ns.cpus, ns.address)
            cell_configs(spec, uri, experiment)
        else:
            if not ns.presets or not ns.seeds:
                raise SweepError("give --presets and --seeds (or --resume SWEEP_ID)")
            check_run_args(run_args)
            spec = SweepSpec(parse_presets(ns.presets), parse_seeds(ns.seeds), list(run_args),
                             cpus_per_run=1 if ns.cpus_per_run is None else ns.cpus_per_run,
                             gpus_per_run=0.0 if ns.gpus_per_run is None else ns.gpus_per_run,
                             max_retries=3 if ns.max_retries is None else ns.max_retries,
                             checkpoint_root=str(Path(ns.checkpoint_root).resolve()) if ns.checkpoint_root
                             else str(default_checkpoint_root(uri)))
            if spec.cpus_per_run < 1 or spec.max_retries < 0:
                raise SweepError("--cpus-per-run must be >= 1 and --max-retries >= 0")
            experiment = ns.experiment or f"evo-ued-sweep-{time.strftime('%Y%m%d-%H%M%S')}"
            check_fits(spec, ns.cpus, ns.address)
            cell_configs(spec, uri, experiment)  # every cell's config is checked before anything is created
            client = client_for(uri)
            command = "evo-ued sweep " + " ".join(shlex.quote(a) for a in argv)
            exp_id, sweep_id = create_parent(client, uri, experiment, spec, command)
    except SystemExit as exc:  # argparse inside parse_run_args already printed its one line
        return int(exc.code or 2)
    except (SweepError, C.ConfigError, LevelError, ValueError, CheckpointError) as exc:
        print(f"evo-ued sweep: error: {exc}", file=sys.stderr)
        return 2
    return run_sweep(client, uri, exp_id, sweep_id, experiment, spec, ns.address, poll=ns.poll, cpus=ns.cpus)


def task_options(spec: SweepSpec) -> dict[str, Any]:
    """Ray's resource request of one run: ``--cpus-per-run`` CPUs and ``--gpus-per-run`` GPUs (a fraction
    shares a GPU: 0.2 puts five runs on each). Ray gives a run with GPUs its own CUDA_VISIBLE_DEVICES, so
    its ``--device auto`` is the GPU it was given; a run without GPUs sees none and trains on the CPU."""
    # max_calls=1: a fresh process per run (clean torch thread state; frees the worker's memory after).
    return {"num_cpus": spec.cpus_per_run, "num_gpus": spec.gpus_per_run, "max_retries": spec.max_retries,
            "retry_exceptions": False, "max_calls": 1}


def check_fits(spec: SweepSpec, cpus: int | None, address: str | None) -> None:
    """A run asking for more CPUs or GPUs than a local Ray has would wait forever: refuse it up front."""
    have = cpus or os.cpu_count() or 1
    g = spec.gpus_per_run
    if not (g >= 0) or (g > 1 and g != int(g)):  # Ray's rule: a fraction of one GPU or whole GPUs
        raise SweepError(f"--gpus-per-run {g}: give 0 (CPU runs), a fraction in (0, 1] to share a GPU, or a whole "
                         "number of GPUs")
    if address is None and spec.cpus_per_run > have:
        raise SweepError(f"--cpus-per-run {spec.cpus_per_run} is more than the local Ray's {have} CPUs")
    if address is None and spec.gpus_per_run > 0:
        import torch

        gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if spec.gpus_per_run > gpus:
            raise SweepError(f"--gpus-per-run {spec.gpus_per_run} needs a GPU; this machine has {gpus} for the "
                             "local Ray (give --address for a cluster with GPUs)")
