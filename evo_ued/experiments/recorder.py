"""Everything a training run records, in one object: its params and tags, metrics once per student
update, held-out evaluations, level images, episode GIFs, checkpoints, the progress it shows, how it
ends (finished, stopped, cut or failed) and its closing summary.

What it records about the algorithm comes from the algorithm's own description
(:class:`evo_ued.algorithms.contract.Description`): its name, what scores and makes its levels, its
warm-up and what its level images show. Tracking: params = the resolved config (experiment, run
name, store and checkpoint folder filled in) and the algorithm's settings; tags = algorithm /
preset / variant / operators / fitness / generator / editor / versions / git commit of the package
source; metrics at ``step`` = student gradient updates (cycles that do not update, e.g. a warm-up
that fills the population, are merged into the next update's point: the last value of each metric;
every cycle is in the DEAP logbook); held-out evaluation every ``eval_interval`` updates; an image
grid of the top levels every ``image_interval`` updates, at a quarter, half and three quarters of
the budget and at the end (none with ``image_interval`` 0); checkpoints every
``checkpoint_interval`` updates and at a clean stop; at the end the algorithm's final artifacts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import re
import shlex
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from mlflow.exceptions import MlflowException

from evo_ued.algorithms import checkpoint as ckpt
from evo_ued.algorithms.contract import Algorithm, AlgorithmError, CycleStats, Description
from evo_ued.algorithms.registry import algorithm_settings
from evo_ued.common.errors import write_failure
from evo_ued.common.threads import torch_threads
from evo_ued.config import RESUMABLE_KEYS, RunConfig, block_tile, changes, from_dict, to_dict, variant
from evo_ued.experiments.episode import write_episode_gif
from evo_ued.experiments.preflight import Plan
from evo_ued.experiments.report_figures import SCORE_NAMES
from evo_ued.experiments.status import Status, banner, status_mode, summary
from evo_ued.levels.heldout import eval_mazes
from evo_ued.levels.plugin_checks import PluginError, PluginInterrupt
from evo_ued.levels.render import render_grid
from evo_ued.student.evaluate import evaluate, results_metrics
from evo_ued.tracking import runlock
from evo_ued.tracking.retry import StoreBusyError
from evo_ued.tracking.tags import standard_tags
from evo_ued.tracking.tracker import Tracker, TrackingError
from evo_ued.tracking.uiview import ensure_saved_view, experiment_colours, run_color, variant_colour


@dataclass
class RunResult:
    """What a run returns: the trained student, the population and logbook, and where the run is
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


class StopRequest:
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
    def installed(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)


class Recorder:
    """One run's tracking, progress and checkpoints, from its start (:meth:`start`) through every cycle
    (:meth:`cycle`) and update (:meth:`update`) to its end (:meth:`finish`)."""

    def __init__(self, cfg: RunConfig, algo: Algorithm, desc: Description, tracker: Tracker,
                 pending: dict[str, Any] | None, bar: Status) -> None:
        self.cfg, self.algo, self.desc, self.tracker, self.bar = cfg, algo, desc, tracker, bar
        self.run_id = tracker.run_id
        self.folder = Path(cfg.checkpoint_dir) / self.run_id
        self.steps = _StepMetrics(tracker, pending)
        self.marks = {"eval": cfg.eval_interval, "image": cfg.image_interval, "ckpt": cfg.checkpoint_interval,
                      "archive": cfg.archive_every}
        self.due = {k: _next_mark(algo.updates, v) for k, v in self.marks.items()}
        self.image_at = image_marks(cfg.updates, cfg.image_interval)
        self.images_at = -1   # the update of the last level images: the end does not log them twice
        self.gifs_at = -1     # the update whose episode GIFs are logged: the end does not log them twice
        self.last_ckpt: Path | None = None
        self.held_out: tuple[int, float] | None = None
        self.aborted = False  # a second Ctrl-C or plugin code cut a cycle: its state is not checkpointed
        self.cut_by = ""      # the plugin code that ended the run by raising SystemExit
        self.t_start = time.perf_counter()

    # ----------------------------------------------------------------- the start
    @classmethod
    def start(cls, plan: Plan, algo: Algorithm, desc: Description, extra_tags: dict[str, str] | None,
              held: contextlib.ExitStack, progress: bool | None) -> Recorder:
        """Create (or reopen, resuming) the MLflow run, take the run lock of a new run, print the banner."""
        cfg, state = plan.cfg, plan.state
        tags = standard_tags(desc.name, desc.operators, desc.fitness, desc.generator)
        tags.update({"editor": desc.editor, "preset": cfg.preset, "variant": variant(cfg),  # report groups by it
                     "precision": algo.student.precision})  # what --precision resolved to here (params keep the flag)
        tags.update(extra_tags or {})
        params = _params(to_dict(cfg), cfg)
        if state is not None:
            # MLflow params are immutable: keep the original ones, record what the resume changed as tags.
            # The keys a resume may change are left out, or a second resume of a run whose budget a
            # first one raised would be refused (its checkpoint holds the raised budget).
            stored = from_dict(state["config"])
            params = {k: v for k, v in _params(state["config"], stored).items() if k not in RESUMABLE_KEYS}
            tags.update({f"resume.{k}": str(v) for k, v in changes(stored, cfg).items()})
        tracker = Tracker.start(plan.tracking_uri, plan.experiment, run_name=cfg.run_name, params=params, tags=tags,
                                resume_run_id=state["run_id"] if state is not None else None)
        if state is None:
            try:
                held.enter_context(runlock.acquire(Path(cfg.checkpoint_dir) / tracker.run_id, tracker.run_id))
            except BaseException:
                tracker.finish("FAILED")
                raise
            # The variant's colour, apart from every other variant's in the experiment (a resume keeps its own).
            taken = experiment_colours(tracker.client, tracker.experiment_id, skip_run=tracker.run_id)
            base = variant_colour(tags["variant"], desc.name, taken)
            tracker.set_tags({"mlflow.runColor": run_color(base, cfg.seed)})
            tracker.log_dict(to_dict(cfg), "config.json")
        ensure_saved_view(tracker.client, tracker.experiment_id, cfg.updates)
        if plan.notice:
            print(plan.notice, file=sys.stderr, flush=True)
        print(banner(cfg, tracker.run_id, tracker.experiment_id, str(Path(cfg.checkpoint_dir) / tracker.run_id),
                     algo.updates if state is not None else None, algo.student, plan.store_origin,
                     desc.warmup_note), file=sys.stderr, flush=True)
        bar = Status(cfg.updates, algo.updates, status_mode(progress, sys.stderr), cfg.status_every,
                     warmup=desc.warmup_levels, obstacle=block_tile(cfg))
        return cls(cfg, algo, desc, tracker, state.get("metrics_pending") if state is not None else None, bar)

    # ----------------------------------------------------------------- every cycle and update
    def cycle(self, stats: CycleStats, before: int) -> None:
        """The cycle's metrics (at the update it ended with: a cycle without one joins the next update's
        point, so nothing piles up at step 0) and the progress."""
        updates, m = self.algo.updates, stats.metrics
        m["perf/updates"] = float(updates)  # lets a sweep's driver read progress from the latest metrics
        # The bar's rate, which leaves the warm-up out, is the one perf/seconds_per_update logs.
        self.bar.rate.observe(updates)
        spu = self.bar.rate.seconds_per_update(updates)
        if math.isfinite(spu):
            m["perf/seconds_per_update"] = spu
        self.steps.add(m, updates if updates > before else updates + 1)
        self.bar.update(updates, m)

    def update(self) -> None:
        """After an update: the held-out evaluation, level images and checkpoints that are due."""
        cfg, updates, due = self.cfg, self.algo.updates, self.due
        if due["eval"] and updates >= due["eval"]:
            self._evaluate()
            if cfg.episode_gifs == "eval":
                self.gifs_at = self._log_episodes()
            due["eval"] = _next_mark(updates, self.marks["eval"])
        if (due["image"] and updates >= due["image"]) or updates in self.image_at:
            self._log_top_levels()
            due["image"] = _next_mark(updates, self.marks["image"])
        if due["ckpt"] and updates >= due["ckpt"]:
            self.last_ckpt = self._checkpoint()
            due["ckpt"] = _next_mark(updates, self.marks["ckpt"])
        if due["archive"] and updates >= due["archive"]:  # kept for good: rotate() skips it
            if self.last_ckpt is None or self.last_ckpt.name != f"ckpt-{updates}.pt":
                self.last_ckpt = self._checkpoint()
            due["archive"] = _next_mark(updates, self.marks["archive"])

    def _evaluate(self) -> None:
        cfg, updates = self.cfg, self.algo.updates
        with torch_threads(cfg.act_threads):
            res = evaluate(self.algo.student, eval_mazes(cfg.eval_mazes, cfg.observation), cfg.eval_episodes,
                           seed=cfg.seed + updates, reward=cfg.reward)
        em = results_metrics(res)
        self.held_out = (updates, em["eval/mean/solved_rate"])
        self.steps.add(em, updates)
        self.bar.update(updates, em, eval_step=updates)

    def _checkpoint(self) -> Path:
        self.tracker.flush()  # metrics up to the checkpoint are durable before it is
        algo = self.algo
        payload = {"config": to_dict(self.cfg), "run_id": self.run_id, "loop": algo.state_dict(),
                   "metrics_pending": self.steps.pending(), "precision": algo.student.precision}
        path = ckpt.save(payload, self.folder / f"ckpt-{algo.updates}.pt")
        removed = ckpt.rotate(self.folder, self.cfg.keep_checkpoints, self.cfg.archive_every)
        self.tracker.log_artifact(str(path), "checkpoints")
        self.tracker.delete_artifacts([f"checkpoints/{p.name}" for p in removed])  # the copies rotate too
        return path

    def _log_top_levels(self) -> None:
        """The image grid of the algorithm's top levels at its current update. It only reads the levels:
        training draws nothing more and goes on bit for bit as without images."""
        updates = self.images_at = self.algo.updates
        top = self.algo.top_levels(self.cfg.image_count)
        if not top:
            return
        labels = [f"{ind.fitness.values[0]:.3f}" if ind.fitness.valid else "" for ind in top]
        # The caption is in the picture: MLflow's image card shows no text of its own beside the image.
        grid = render_grid(top, labels=labels, caption=levels_caption(self.desc, updates, len(top)))
        self.tracker.log_image(grid, key="levels/top_fitness", step=updates)
        # MLflow names a series' files levels~top_fitness+step+N+timestamp+...: keep a copy under a plain name.
        self.tracker.log_image_file(grid, f"levels/top_fitness/step-{updates:06d}.png")

    def _log_episodes(self) -> int:
        """One episode GIF per training-time held-out maze, as artifacts episodes/update-<N>/<maze>.gif
        (the MLflow UI previews GIFs); returns the update. A GIF is a view of the run, not its data: a
        failure to draw or store one is a warning, never the end of the run."""
        cfg, updates = self.cfg, self.algo.updates
        mazes = eval_mazes(cfg.eval_mazes, cfg.observation) if cfg.eval_interval > 0 else []
        with tempfile.TemporaryDirectory() as tmp, torch_threads(cfg.act_threads):
            for maze in mazes:
                path = Path(tmp, re.sub(r"[^A-Za-z0-9_.-]", "_", Path(maze).stem) + ".gif")
                try:
                    write_episode_gif(self.algo.student, maze, path, seed=cfg.seed + updates, reward=cfg.reward)
                    self.tracker.log_artifact(str(path), f"episodes/update-{updates:06d}")
                except (OSError, ValueError) as exc:
                    print(f"warning: no episode GIF of {maze} at update {updates}: {' '.join(str(exc).split())[:300]}",
                          file=sys.stderr)
        return updates

    # ----------------------------------------------------------------- the end
    @contextlib.contextmanager
    def guarded(self) -> Iterator[None]:
        """Around the cycles: a Ctrl-C that cut a cycle (or plugin code's SystemExit) ends them for
        :meth:`finish`; a known failure marks the run FAILED and is one RuntimeError line naming the
        last good checkpoint; anything else (a bug) marks it FAILED and keeps its traceback."""
        try:
            yield
        except KeyboardInterrupt as exc:
            self.aborted = True
            if isinstance(exc, PluginInterrupt):
                self.cut_by = str(exc)
        except SystemExit as exc:  # from plugin code that is not wrapped (a user's algorithm): an interruption too
            self.aborted = True
            self.cut_by = f"the algorithm {self.cfg.algorithm!r} raised SystemExit({exc.code!r})"
        except BaseException as exc:
            self.bar.close()
            if not isinstance(exc, _failures()):
                _end_failed(self.tracker)
                raise
            raise self._failed(exc) from None

    def _failed(self, exc: BaseException) -> RuntimeError:
        # An OSError here is a write beside the checkpoint (rotation, artifact copies), an MLflow error a
        # store that refused a write (a full disk under it): say what it means.
        msg = (write_failure(exc) if isinstance(exc, (OSError, TrackingError)) or type(exc).__name__ == "MlflowException"
               else (str(exc).strip().splitlines() or [type(exc).__name__])[0])
        with contextlib.suppress(Exception):  # the store itself may be what failed
            self.steps.write(upto=self.algo.updates)
            self.tracker.set_tags({"evo_ued.failure": msg[:5000]})
        unrecorded = _end_failed(self.tracker)
        return RuntimeError(f"run {self.run_id} stopped: {msg}; the last good checkpoint is {self.last_ckpt or 'none'}"
                            + ("" if unrecorded is None else f"; the store could not record the run as FAILED "
                               f"({unrecorded}): it reads RUNNING until the next evo-ued start on the store marks it "
                               "KILLED"))

    def finish(self, stop: StopRequest) -> RunResult:
        """The end of a run that was not failed: the last checkpoint, level images, final artifacts and
        GIFs (none after a cut cycle), the open metrics step, and the run's state in the store."""
        cfg, algo, tracker = self.cfg, self.algo, self.tracker
        self.bar.close()
        status = "KILLED" if stop.requested or self.aborted else "FINISHED"
        try:
            # Cycles after the last update at a stop stay unlogged (kept in the logbook): one point per update.
            if not self.aborted:
                self.last_ckpt = self._checkpoint()
                if cfg.image_interval > 0 and self.images_at != algo.updates:
                    self._log_top_levels()  # the levels the run ended with, a stopped run's too
                _log_final(tracker, algo)
                if not stop.requested and cfg.episode_gifs != "off" and self.gifs_at != algo.updates:
                    self._log_episodes()  # a stop asked for is not kept waiting
            self.steps.write(upto=algo.updates)
            if status == "KILLED":  # MLflow has no "stopped" state: the tag and the note say it is not a failure
                how = f"by plugin code: {self.cut_by}" if self.cut_by else "on request, not failed"
                tracker.set_tags({"evo_ued.stopped": "resumable" if not self.aborted else "cut mid-cycle, resumable "
                                  "from the last checkpoint", "mlflow.note.content": f"Stopped at update {algo.updates} "
                                  f"{how}. Resume: `{resume_hint(self.run_id, cfg.tracking_uri)}`"})
        finally:
            tracker.finish(status)
        if status == "KILLED":
            why = f" ({self.cut_by}; the cycle it cut is not checkpointed)" if self.cut_by else ""
            print(f"stopped at update {algo.updates}{why}; resume with: {resume_hint(self.run_id, cfg.tracking_uri)}",
                  file=sys.stderr)
        return RunResult(algo.student, algo.population, algo.logbook, self.run_id, algo.updates, status,
                         self.last_ckpt, time.perf_counter() - self.t_start, self.held_out, tracker.experiment_id,
                         cfg.tracking_uri, cfg.eval_interval)


def _params(config: dict[str, Any], cfg: RunConfig) -> dict[str, Any]:
    """A run's params: its config as stored (``config``, :func:`evo_ued.config.to_dict` of ``cfg``) with
    the algorithm's settings in effect, defaults included, as ``algo``."""
    own = algorithm_settings(cfg)
    return {**config, "algo": dataclasses.asdict(own) if own is not None else {}}


def _failures() -> tuple[type[BaseException], ...]:
    """What ends a run as FAILED with one line (the rest, a bug, keeps its traceback)."""
    return (FloatingPointError, AlgorithmError, PluginError, ckpt.CheckpointError, TrackingError, OSError,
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


def command_name() -> str:
    """How to call evo-ued again from this shell: ``evo-ued`` where that name finds this program, else
    the path it was started by (a venv that is not activated)."""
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


def levels_caption(desc: Description, updates: int, n: int) -> str:
    """What the image grid of the top levels shows, and what the number above each level is, in the
    algorithm's own words (its description)."""
    shown = f"Update {updates}: {desc.top_levels.format(n=n)}."
    if not desc.score:
        return f"{shown} Number above each level: the score it is ranked by."
    short, long = SCORE_NAMES.get(desc.score, (desc.score, desc.score))
    return f"{shown} Number above each level: its {short} ({long}), the score it is ranked by."


def _log_final(tracker: Tracker, algo: Algorithm) -> None:
    """The files the algorithm stores at the end (its ``final_artifacts``), in one copy of their tree."""
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in algo.final_artifacts().items():
            path = Path(tmp, name)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        tracker.log_artifact(tmp)
