"""The sweep's driver: submit every cell that is not FINISHED as a Ray task, follow the child runs in
MLflow, end the parent run.

Plain Ray tasks, not Ray Tune: every run already tracks itself in MLflow and checkpoints/resumes
itself (`evo_ued.experiments.run`), which is what Tune would add; Tune's restore is not coordinated
with MLflow (an interrupted trial gets a second MLflow run), and a grid needs no search algorithm or
scheduler. Ray re-runs a task whose worker died (`--max-retries`); `--resume SWEEP_ID` re-submits
every cell that is not FINISHED after the driver itself stopped (:mod:`.task` makes that safe).
"""

from __future__ import annotations

import shlex
import signal
import sys
import time
from pathlib import Path

from evo_ued.experiments.sweep.ray_cluster import start_ray, task_options
from evo_ued.experiments.sweep.spec import Cell, SweepSpec, cell_configs, run_ident
from evo_ued.experiments.sweep.store import children, poll_children
from evo_ued.experiments.sweep.task import task_job, train_cell
from evo_ued.experiments.sweep_progress import SweepProgress
from evo_ued.tracking.locate import default_checkpoint_root
from evo_ued.tracking.retry import with_retry


def _stop_on_signals() -> dict:
    """SIGINT and SIGTERM stop the sweep as Ctrl-C does, even when it was started in the background
    (a shell starts background jobs with SIGINT ignored); returns the previous handlers."""
    def stop(signum, frame):
        raise KeyboardInterrupt

    return {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}


def resume_command(sweep_id: str, uri: str, spec: SweepSpec) -> str:
    """The command that continues the sweep; it names a checkpoint root that is not the store's default,
    since a resume writes only where its command line says (:func:`.roots.resume_root`)."""
    root = "" if Path(spec.checkpoint_root) == default_checkpoint_root(uri) else \
        f" --checkpoint-root {shlex.quote(spec.checkpoint_root)}"
    return f"evo-ued sweep --resume {sweep_id} --tracking-uri {shlex.quote(uri)}{root}"


def run_sweep(client, uri: str, exp_id: str, sweep_id: str, experiment: str, spec: SweepSpec,
              address: str | None, poll: float = 10.0, stream=None, cpus: int | None = None) -> int:
    """Submit every cell that is not FINISHED, follow them, end the parent run; the exit status."""
    stream = stream or sys.stderr
    cells = spec.cells()
    configs = cell_configs(spec, uri, experiment)
    done = {run_ident(r.data.tags) for r in children(client, exp_id, sweep_id) if r.info.status == "FINISHED"}
    todo = [c for c in cells if c.ident() not in done]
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
              f"{resume_command(sweep_id, uri, spec)}", file=stream)
        return 1
    import ray  # after start_ray: the local Ray's loopback setting is read when ray is first imported

    client.set_tag(sweep_id, "sweep.ray_start_s", f"{time.perf_counter() - t0:.2f}")
    task = ray.remote(**task_options(spec))(train_cell)
    pending = {}
    for c in todo:
        pending[task.remote(task_job(c, configs[c], sweep_id, exp_id, uri))] = c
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
            print(f"  {c.label} s{c.seed}: {why}", file=stream)
    with_retry(client.set_terminated, sweep_id, status)
    if status != "FINISHED":
        print(f"sweep {sweep_id} {status.lower()}; continue with: {resume_command(sweep_id, uri, spec)}", file=stream)
        return 130 if status == "KILLED" else 1
    print(f"sweep {sweep_id}: finished; report with: evo-ued report {sweep_id} --tracking-uri {shlex.quote(uri)} -o report",
          file=stream)
    return 0
