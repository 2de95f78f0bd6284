"""`evo_ued.experiments.run(config)`: a whole tracked training run (the CLI's `evo-ued run` wraps it).

Tracking: params = the resolved config (experiment, run name, store and checkpoint folder filled in),
tags = algorithm / preset / operators / fitness / generator / versions / git commit of the package
source, metrics once per student update at ``step`` = student gradient updates (cycles that do not
update, e.g. the warm-up that fills the population, are merged into the next update's point: the
last value of each metric; every cycle is in the DEAP logbook), held-out evaluation every
``eval_interval`` updates, an image grid of the fittest levels every ``image_interval`` updates, at a
quarter, half and three quarters of the budget and at the end (none with ``image_interval`` 0),
checkpoints every ``checkpoint_interval`` updates and at a clean stop, and at the end the population
(level files + lineage table) and the DEAP logbook.
"""

from __future__ import annotations

import contextlib
import math
import re
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.algorithms.contract import Algorithm
from evo_ued.algorithms.loop import LivelockError
from evo_ued.algorithms.registry import algorithm_name, make_algorithm
from evo_ued.common.errors import write_failure
from evo_ued.common.threads import torch_threads
from evo_ued.config import RESUMABLE_KEYS, RunConfig, block_tile, changes, from_dict, replay_needs, to_dict, variant
from evo_ued.experiments.preflight import Plan, prepare
from evo_ued.experiments.status import Status, banner, status_mode, summary
from evo_ued.levels.heldout import eval_mazes
from evo_ued.levels.plugin_checks import PluginError, PluginInterrupt
from evo_ued.student.evaluate import evaluate, results_metrics
from evo_ued.tracking import runlock
from evo_ued.tracking.tags import standard_tags
from evo_ued.tracking.tracker import Tracker, TrackingError
from evo_ued.tracking.uiview import ensure_saved_view, experiment_colours, run_color, variant_colour


@dataclass
class RunResult:
    """What :func:`run` returns: the trained student, the population and logbook, and where the run is
    recorded (``run_id`` in ``tracking_uri``; ``summary()`` is the CLI's closing lines)."""

    student: Any
    population: Any
    logbook: Any
    run_id: str
    updates: int
    status: str
    checkpoint: Path | None
    wall_s: float = float("nan")
    held_out: tuple[int, float] | None = None   # (update, mean solved rate) of the last training-time evaluation
    experiment_id: str = ""
    tracking_uri: str = ""
    eval_interval: int = 0

    def summary(self) -> str:
        return summary(self.run_id, self.status, self.updates, self.wall_s, self.held_out, self.checkpoint,
                       self.tracking_uri, self.experiment_id, self.eval_interval)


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
    with contextlib.ExitStack() as held:  # the run lock, released on every way out
        return _run(plan, progress, extra_tags, held, started)


def _run(plan: Plan, progress: bool | None, extra_tags: dict[str, str] | None,
         held: contextlib.ExitStack, started: float) -> RunResult:
    cfg, state = plan.cfg, plan.state
    run_id = state["run_id"] if state is not None else None
    if run_id is not None:  # one writer per run: before anything of the run is touched
        own = Path(cfg.checkpoint_dir) / run_id
        held.enter_context(runlock.acquire(own, run_id))
        if any(p.stat().st_mtime > started for p in ckpt.checkpoints(own)):
            raise runlock.RunLockedError(f"run {run_id} wrote a checkpoint while this resume was starting (its "
                                         "writer had just ended); resume again to continue from it")
    ckpt.remove_stale_temps(Path(cfg.checkpoint_dir))
    loop = make_algorithm(cfg)
    if state is not None:
        try:
            loop.load_state_dict(state["loop"])
        except (KeyError, IndexError, TypeError, ValueError, RuntimeError) as exc:  # a well-formed but foreign file
            first = (str(exc).strip().splitlines() or [""])[0][:200]
            raise ckpt.CheckpointError(f"the checkpoint of run {run_id} does not hold a complete evo-ued state "
                                       f"({type(exc).__name__}: {first})") from None

    # The operators tag names what edits: only random_ops draws from --operators; the other editors are their own.
    ops = cfg.operators if cfg.edit_levels and cfg.editor == "random_ops" else ""
    tags = standard_tags(algorithm_name(cfg), ops, cfg.fitness, cfg.generator)
    tags["editor"] = cfg.editor if cfg.edit_levels else ""
    tags["preset"] = cfg.preset
    tags["variant"] = variant(cfg)  # what the run is: report and eval group by it
    tags["precision"] = loop.student.precision  # what --precision resolved to here (params keep the flag)
    tags.update(extra_tags or {})
    params = to_dict(cfg)
    if state is not None:
        # MLflow params are immutable: keep the original ones, record what the resume changed as tags.
        # The keys a resume may change are left out of the check, or a second resume of a run whose
        # budget a first one raised would be refused (its checkpoint holds the raised budget).
        params = {k: v for k, v in state["config"].items() if k not in RESUMABLE_KEYS}
        tags.update({f"resume.{k}": str(v) for k, v in changes(from_dict(state["config"]), cfg).items()})
    tracker = Tracker.start(plan.tracking_uri, plan.experiment, run_name=cfg.run_name,
                            params=params, tags=tags, resume_run_id=run_id)
    if state is None:
        try:
            held.enter_context(runlock.acquire(Path(cfg.checkpoint_dir) / tracker.run_id, tracker.run_id))
        except BaseException:
            tracker.finish("FAILED")
            raise
    run_id = tracker.run_id
    if state is None:
        # The variant's colour, apart from every other variant's in the experiment (a resume keeps its own).
        taken = experiment_colours(tracker.client, tracker.experiment_id, skip_run=run_id)
        base = variant_colour(tags["variant"], algorithm_name(cfg), taken)
        tracker.set_tags({"mlflow.runColor": run_color(base, cfg.seed)})
    ensure_saved_view(tracker.client, tracker.experiment_id, cfg.updates)
    if state is None:
        tracker.log_dict(to_dict(cfg), "config.json")
    folder = Path(cfg.checkpoint_dir) / run_id
    steps = _StepMetrics(tracker, state.get("metrics_pending") if state is not None else None)
    if plan.notice:
        print(plan.notice, file=sys.stderr, flush=True)
    print(banner(cfg, run_id, tracker.experiment_id, str(folder), loop.updates if state is not None else None,
                 loop.student, plan.store_origin), file=sys.stderr, flush=True)
    waits = cfg.replay_prob > 0 and not cfg.train_on_new and cfg.adversary == "none"
    bar = Status(cfg.updates, loop.updates, status_mode(progress, sys.stderr), cfg.status_every,
                 warmup=replay_needs(cfg) if waits else None, obstacle=block_tile(cfg))
    last_ckpt: Path | None = None
    status = "FINISHED"
    marks = {"eval": cfg.eval_interval, "image": cfg.image_interval, "ckpt": cfg.checkpoint_interval,
             "archive": cfg.archive_every}
    due = {k: _next_mark(loop.updates, v) for k, v in marks.items()}
    image_at = image_marks(cfg.updates, cfg.image_interval)
    images_at = -1  # the update of the last level images: the end does not log them twice
    t_start = time.perf_counter()
    held_out: tuple[int, float] | None = None
    gifs_at = -1  # the update whose episode GIFs are logged: the end does not log them twice

    def write_checkpoint() -> Path:
        tracker.flush()  # metrics up to the checkpoint are durable before it is
        payload = {"config": to_dict(cfg), "run_id": run_id, "loop": loop.state_dict(),
                   "metrics_pending": steps.pending(), "precision": loop.student.precision}
        path = ckpt.save(payload, folder / f"ckpt-{loop.updates}.pt")
        removed = ckpt.rotate(folder, cfg.keep_checkpoints, cfg.archive_every)
        tracker.log_artifact(str(path), "checkpoints")
        tracker.delete_artifacts([f"checkpoints/{p.name}" for p in removed])  # the copies rotate too
        return path

    stop = _StopRequest()
    aborted = False
    cut_by = ""  # plugin code that ended the run by raising SystemExit
    try:
        with stop.installed():
            while loop.updates < cfg.updates and not stop.requested:
                before = loop.updates
                stats = loop.cycle()
                m = stats.metrics
                m["perf/updates"] = float(loop.updates)  # lets a sweep's driver read progress from the latest metrics
                # The bar's rate, which leaves the warm-up out, is the one perf/seconds_per_update logs.
                bar.rate.observe(loop.updates)
                spu = bar.rate.seconds_per_update(loop.updates)
                if math.isfinite(spu):
                    m["perf/seconds_per_update"] = spu
                # A cycle without an update joins the next update's point (no pile-up at step 0).
                steps.add(m, loop.updates if loop.updates > before else loop.updates + 1)
                bar.update(loop.updates, m)
                if loop.updates == before:
                    continue
                if due["eval"] and loop.updates >= due["eval"]:
                    with torch_threads(cfg.act_threads):
                        res = evaluate(loop.student, eval_mazes(cfg.eval_mazes, cfg.observation), cfg.eval_episodes,
                                       seed=cfg.seed + loop.updates, reward=cfg.reward)
                    em = results_metrics(res)
                    held_out = (loop.updates, em["eval/mean/solved_rate"])
                    steps.add(em, loop.updates)
                    bar.update(loop.updates, em, eval_step=loop.updates)
                    if cfg.episode_gifs == "eval":
                        gifs_at = _log_episodes(tracker, loop.student, cfg, loop.updates)
                    due["eval"] = _next_mark(loop.updates, marks["eval"])
                if (due["image"] and loop.updates >= due["image"]) or loop.updates in image_at:
                    images_at = _log_top_levels(tracker, loop, cfg)
                    due["image"] = _next_mark(loop.updates, marks["image"])
                if due["ckpt"] and loop.updates >= due["ckpt"]:
                    last_ckpt = write_checkpoint()
                    due["ckpt"] = _next_mark(loop.updates, marks["ckpt"])
                if due["archive"] and loop.updates >= due["archive"]:  # kept for good: rotate() skips it
                    if last_ckpt is None or last_ckpt.name != f"ckpt-{loop.updates}.pt":
                        last_ckpt = write_checkpoint()
                    due["archive"] = _next_mark(loop.updates, marks["archive"])
    except KeyboardInterrupt as exc:
        aborted = True  # a second Ctrl-C: the cycle was cut, so its state is not checkpointed
        if isinstance(exc, PluginInterrupt):
            cut_by = str(exc)
    except SystemExit as exc:  # from plugin code that is not wrapped (a user's algorithm): an interruption too
        aborted = True
        cut_by = f"the algorithm {cfg.algorithm!r} raised SystemExit({exc.code!r})"
    except BaseException as exc:
        bar.close()
        if not isinstance(exc, _failures()):
            _end_failed(tracker)
            raise
        # An OSError here is a write beside the checkpoint (rotation, artifact copies), an MLflow error a
        # store that refused a write (a full disk under it): say what it means.
        msg = (write_failure(exc) if isinstance(exc, (OSError, TrackingError)) or type(exc).__name__ == "MlflowException"
               else (str(exc).strip().splitlines() or [type(exc).__name__])[0])
        with contextlib.suppress(Exception):  # the store itself may be what failed
            steps.write(upto=loop.updates)
            tracker.set_tags({"evo_ued.failure": msg[:5000]})
        unrecorded = _end_failed(tracker)
        raise RuntimeError(f"run {run_id} stopped: {msg}; the last good checkpoint is {last_ckpt or 'none'}"
                           + ("" if unrecorded is None else f"; the store could not record the run as FAILED "
                              f"({unrecorded}): it reads RUNNING until the next evo-ued start on the store marks it "
                              "KILLED")) from None
    bar.close()
    if stop.requested or aborted:
        status = "KILLED"
    try:
        # Cycles after the last update at a stop stay unlogged (kept in the logbook): one point per update.
        if not aborted:
            last_ckpt = write_checkpoint()
            if cfg.image_interval > 0 and images_at != loop.updates:
                _log_top_levels(tracker, loop, cfg)  # the levels the run ended with, a stopped run's too
            _log_final(tracker, loop)
            if not stop.requested and cfg.episode_gifs != "off" and gifs_at != loop.updates:
                _log_episodes(tracker, loop.student, cfg, loop.updates)  # a stop asked for is not kept waiting
        steps.write(upto=loop.updates)
        if status == "KILLED":  # MLflow has no "stopped" state: the tag and the note say it is not a failure
            tracker.set_tags({"evo_ued.stopped": "resumable" if not aborted else "cut mid-cycle, resumable from "
                              "the last checkpoint", "mlflow.note.content": f"Stopped at update {loop.updates} "
                              f"{'by plugin code: ' + cut_by if cut_by else 'on request, not failed'}. "
                              f"Resume: `{resume_hint(run_id, cfg.tracking_uri)}`"})
    finally:
        tracker.finish(status)
    if status == "KILLED":
        why = f" ({cut_by}; the cycle it cut is not checkpointed)" if cut_by else ""
        print(f"stopped at update {loop.updates}{why}; resume with: {resume_hint(run_id, cfg.tracking_uri)}",
              file=sys.stderr)
    return RunResult(loop.student, loop.population, loop.logbook, run_id,
                     loop.updates, status, last_ckpt, time.perf_counter() - t_start, held_out,
                     tracker.experiment_id, cfg.tracking_uri, cfg.eval_interval)


def _failures() -> tuple[type[BaseException], ...]:
    """What ends a run as FAILED with one line (the rest, a bug, keeps its traceback)."""
    from mlflow.exceptions import MlflowException

    from evo_ued.tracking.retry import StoreBusyError

    return (FloatingPointError, LivelockError, PluginError, ckpt.CheckpointError, TrackingError, OSError,
            MlflowException, StoreBusyError)


def _end_failed(tracker: Tracker) -> str | None:
    """Mark the run FAILED; None if the store took it, else why not (a full disk under the store),
    said in the run's one line rather than raised over the failure that ended the run."""
    try:
        tracker.finish("FAILED")
    except Exception as exc:  # noqa: BLE001 - the store's own error, whatever its type
        return write_failure(exc)
    return None


class _StepMetrics:
    """Metrics written once per (key, step): the cycles assigned to one step (an update's own cycle and
    the cycles without an update before it) are merged, the last value of a key winning, and written
    when the step moves on. The open step travels in checkpoints, so a resumed run neither loses nor
    repeats it; with :attr:`Tracker.logged_steps` the replayed cycles after a kill -9 write nothing twice."""

    def __init__(self, tracker: Tracker, pending: dict[str, Any] | None = None) -> None:
        self.tracker = tracker
        self.step = int(pending["step"]) if pending else -1
        self.values: dict[str, float] = dict(pending["values"]) if pending else {}

    def add(self, metrics: dict[str, float], step: int) -> None:
        if step != self.step:
            self.write()
            self.step = step
        self.values.update(metrics)

    def write(self, upto: int | None = None) -> None:
        """Write the open step, unless it is past ``upto`` (cycles after the last update at a stop stay
        in the checkpoint for a resume, not in the run's curves)."""
        if self.values and (upto is None or self.step <= upto):
            self.tracker.log_metrics(self.values, step=self.step)
            self.values = {}

    def pending(self) -> dict[str, Any]:
        return {"step": self.step, "values": dict(self.values)}


class _StopRequest:
    """First Ctrl-C (or SIGTERM): finish the current cycle, checkpoint, mark the run KILLED.
    A second Ctrl-C aborts at once, keeping the last good checkpoint."""

    def __init__(self) -> None:
        self.requested = False

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\nstopping after this cycle (Ctrl-C again to abort without a final checkpoint)", file=sys.stderr)

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def command_name() -> str:
    """How to call evo-ued again from this shell: ``evo-ued`` where that name finds this program, else
    the path it was started by (a venv that is not activated)."""
    import shlex
    import shutil

    argv0 = sys.argv[0] if sys.argv else ""
    if Path(argv0).name != "evo-ued":
        return "evo-ued"  # the API or `python -m`: the installed command is the one to suggest
    found = shutil.which("evo-ued")
    return "evo-ued" if found and Path(found).resolve() == Path(argv0).resolve() else shlex.quote(argv0)


def resume_hint(run_id: str, tracking_uri: str) -> str:
    return f"{command_name()} run --resume {run_id} --tracking-uri '{tracking_uri}'"


def _next_mark(updates: int, interval: int) -> int:
    return 0 if interval <= 0 else (updates // interval + 1) * interval


IMAGE_FRACTIONS = (0.25, 0.5, 0.75)


def image_marks(budget: int, interval: int) -> frozenset[int]:
    """The updates at which a run logs its level images besides every ``interval`` updates: a quarter,
    half and three quarters of its ``budget`` (the end is logged by the run's end itself), so a run
    shorter than the interval shows its levels too; none when ``interval`` is 0 (images off)."""
    if interval <= 0:
        return frozenset()
    return frozenset(u for u in (round(budget * f) for f in IMAGE_FRACTIONS) if 0 < u < budget)


def top_levels_caption(algorithm: str, fitness: str, updates: int, n: int) -> str:
    """What the image grid of the fittest levels shows, and what the number above each level is."""
    from evo_ued.experiments.report_figures import SCORE_NAMES

    if algorithm in ("PAIRED", "Minimax"):
        short, long = SCORE_NAMES["adversary"]
        what = f"the {n} levels of the latest batch that the adversary scored highest"
    else:
        short, long = SCORE_NAMES.get(fitness, (fitness, fitness))
        what = f"the {n} fittest levels of the population"
        if algorithm == "DR":
            what += " (DR trains on new random levels, not on these)"
    return f"Update {updates}: {what}. Number above each level: its {short} ({long}), the score it is ranked by."


def _log_top_levels(tracker: Tracker, loop: Algorithm, cfg: RunConfig) -> int:
    """Log the image grid of the run's top levels at its current update; returns that update. It only
    reads the levels: training draws nothing more and goes on bit for bit as without images."""
    from evo_ued.levels.render import render_grid

    top = loop.top_levels(cfg.image_count)
    if top:
        labels = [f"{ind.fitness.values[0]:.3f}" if ind.fitness.valid else "" for ind in top]
        # The caption is in the picture: MLflow's image card shows no text of its own beside the image.
        caption = top_levels_caption(algorithm_name(cfg), cfg.fitness, loop.updates, len(top))
        grid = render_grid(top, labels=labels, caption=caption)
        tracker.log_image(grid, key="levels/top_fitness", step=loop.updates)
        # MLflow names a series' files levels~top_fitness+step+N+timestamp+...: keep a copy under a plain name.
        tracker.log_image_file(grid, f"levels/top_fitness/step-{loop.updates:06d}.png")
    return loop.updates


def _log_episodes(tracker: Tracker, student: Any, cfg: RunConfig, updates: int) -> int:
    """One episode GIF per training-time held-out maze, as artifacts episodes/update-<N>/<maze>.gif
    (the MLflow UI previews GIFs); returns ``updates``. A GIF is a view of the run, not its data: a
    failure to draw or store one is a warning, never the end of the run."""
    from evo_ued.experiments.episode import write_episode_gif

    mazes = eval_mazes(cfg.eval_mazes, cfg.observation) if cfg.eval_interval > 0 else []
    with tempfile.TemporaryDirectory() as tmp, torch_threads(cfg.act_threads):
        for maze in mazes:
            path = Path(tmp, re.sub(r"[^A-Za-z0-9_.-]", "_", Path(maze).stem) + ".gif")
            try:
                write_episode_gif(student, maze, path, seed=cfg.seed + updates, reward=cfg.reward)
                tracker.log_artifact(str(path), f"episodes/update-{updates:06d}")
            except (OSError, ValueError) as exc:
                print(f"warning: no episode GIF of {maze} at update {updates}: {' '.join(str(exc).split())[:300]}",
                      file=sys.stderr)
    return updates


def _log_final(tracker: Tracker, algo: Algorithm) -> None:
    """The files the algorithm stores at the end (its ``final_artifacts``), in one copy of their tree."""
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in algo.final_artifacts().items():
            path = Path(tmp, name)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        tracker.log_artifact(tmp)
