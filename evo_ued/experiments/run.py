"""`evo_ued.experiments.run(config)`: a whole tracked training run (the CLI's `evo-ued run` wraps it).

The outer loop of the paper's Algorithm 1: check everything, build (or restore) the algorithm, then
cycle until the budget of student updates is spent or a stop is asked for. What the run records, and
how it ends, is its :class:`evo_ued.experiments.recorder.Recorder`'s.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.algorithms.contract import Algorithm
from evo_ued.algorithms.registry import describe, make_algorithm
from evo_ued.config import RunConfig
from evo_ued.experiments.preflight import Plan, prepare
from evo_ued.experiments.recorder import Recorder, RunResult, StopRequest, command_name, resume_hint
from evo_ued.tracking import runlock

__all__ = ["run", "RunResult", "command_name", "resume_hint"]


def run(cfg: RunConfig, resume: str | None = None, progress: bool | None = None,
        extra_tags: dict[str, str] | None = None) -> RunResult:
    """Train as configured; returns the student, the population and the DEAP logbook.

    Everything is checked (:func:`evo_ued.experiments.preflight.prepare`) before the MLflow run is created: a bad
    value, plugin, store or resume target is a one-line ValueError / CheckpointError with nothing written.
    A failure after the start marks the run FAILED and is a one-line RuntimeError.
    ``progress``: True a bar, False status lines (every ``cfg.status_every`` s), None (default) a bar
    on a terminal with a width, else lines. ``extra_tags`` join the run's tags (`evo-ued sweep` passes
    ``mlflow.parentRunId``, preset and seed)."""
    started = time.time()
    plan = prepare(cfg, resume)
    cfg = plan.cfg
    with contextlib.ExitStack() as held:  # the run lock, released on every way out
        algo = _restored(plan, held, started)
        rec = Recorder.start(plan, algo, describe(cfg), extra_tags, held, progress)
        stop = StopRequest()
        with rec.guarded(), stop.installed():
            while algo.updates < cfg.updates and not stop.requested:
                before = algo.updates
                rec.cycle(algo.cycle(), before)
                if algo.updates > before:
                    rec.update()  # held-out evaluation, level images and checkpoints, when due
        return rec.finish(stop)


def _restored(plan: Plan, held: contextlib.ExitStack, started: float) -> Algorithm:
    """The algorithm, from its checkpoint when resuming (under the run's lock, taken before anything
    of the run is touched: one writer per run)."""
    cfg, state = plan.cfg, plan.state
    if state is not None:
        run_id = state["run_id"]
        own = Path(cfg.checkpoint_dir) / run_id
        held.enter_context(runlock.acquire(own, run_id))
        if any(p.stat().st_mtime > started for p in ckpt.checkpoints(own)):
            raise runlock.RunLockedError(f"run {run_id} wrote a checkpoint while this resume was starting (its "
                                         "writer had just ended); resume again to continue from it")
    ckpt.remove_stale_temps(Path(cfg.checkpoint_dir))
    algo = make_algorithm(cfg)
    if state is not None:
        try:
            algo.load_state_dict(state["loop"])
        except (KeyError, IndexError, TypeError, ValueError, RuntimeError) as exc:  # a well-formed but foreign file
            first = (str(exc).strip().splitlines() or [""])[0][:200]
            raise ckpt.CheckpointError(f"the checkpoint of run {state['run_id']} does not hold a complete evo-ued "
                                       f"state ({type(exc).__name__}: {first})") from None
    return algo
