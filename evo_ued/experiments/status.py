"""What a run says while it runs: a start banner, then a progress bar or one-line status reports.

A terminal gets a tqdm bar whose postfix carries the same fields as a status line. Without a terminal
(output piped, nohup) or on a terminal that reports 0 columns (where tqdm draws nothing), a status
line goes to stderr every ``every`` seconds: updates, s/update, ETA, student return, the latest
held-out solved rate, and the mean walls (lava tiles in the lava setting) and shortest path of the levels
the student trains on.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import IO, Any, Mapping

from evo_ued.common.precision import describe
from evo_ued.config import changes, preset_config

# A location is shown on its own banner line, so it is not a "difference from the preset".
_LOCATION_KEYS = ("tracking_uri", "experiment", "run_name", "checkpoint_dir")


def terminal_columns(stream: IO) -> int:
    """Columns of the terminal behind ``stream``; 0 when it is not a terminal or reports no size."""
    try:
        if not stream.isatty():
            return 0
        return os.get_terminal_size(stream.fileno()).columns
    except (OSError, ValueError, AttributeError):
        return 0


def status_mode(progress: bool | None, stream: IO) -> str:
    """``"bar"`` or ``"lines"``: ``progress`` forces the choice; None picks the bar on a usable terminal."""
    if progress is not None:
        return "bar" if progress else "lines"
    return "bar" if terminal_columns(stream) > 0 else "lines"


def config_changes(cfg: Any) -> dict[str, Any]:
    """The config's values that differ from its preset's, locations left out."""
    return {k: v for k, v in changes(preset_config(cfg.preset), cfg).items() if k not in _LOCATION_KEYS}


def ui_url(experiment_id: str, run_id: str, port: int = 5000) -> str:
    return f"http://127.0.0.1:{port}/#/experiments/{experiment_id}/runs/{run_id}"


def banner(cfg: Any, run_id: str, experiment_id: str, checkpoints: str, resumed_at: int | None = None,
           student: Any = None, store_origin: str = "given", warmup_note: str = "") -> str:
    """The lines a run prints at its start: what it is, where it is recorded (and, for the default
    store, whether it was found above the current folder: ``store_origin``), how to look at it,
    (given the ``student``) where and in which precision it computes, and a new run's warm-up before
    its first update in the algorithm's words (``warmup_note``)."""
    diff = config_changes(cfg)
    shown = ", ".join(f"{k}={v}" for k, v in diff.items()) or "none"
    start = f"resumed at update {resumed_at}" if resumed_at is not None else "new run"
    lines = [
        f"evo-ued run {run_id} ({cfg.run_name}, {start}) in experiment '{cfg.experiment}'",
        f"  store        {cfg.tracking_uri}" + ("" if store_origin == "given" else f" ({store_origin})"),
        f"  checkpoints  {checkpoints}",
        f"  open in UI   evo-ued ui --tracking-uri '{cfg.tracking_uri}'  then  {ui_url(experiment_id, run_id)}",
        f"  config       preset {cfg.preset}, {cfg.updates} updates; differs from the preset in: {shown}",
    ]
    if student is not None:
        lines.append(f"  student      {student.backend} backend on {student.device}, precision "
                     f"{describe(student.precision, student.device)} (--precision {cfg.precision})")
    if resumed_at is None and warmup_note:
        lines.append(f"  warm-up      {warmup_note}")
    return "\n".join(lines)


def summary(run_id: str, status: str, updates: int, wall_s: float, held_out: tuple[int, float] | None,
            checkpoint: Any, tracking_uri: str, experiment_id: str, eval_interval: int = 0) -> str:
    """The lines a run prints at its end: how far it got, how the student transfers, where to look."""
    if held_out:
        ho = f"{held_out[1]:.3f} (mean over the training-time mazes, at update {held_out[0]})"
    elif eval_interval > 0:
        ho = (f"not measured (--eval-interval {eval_interval}: the run stopped at update {updates}, before the "
              f"first evaluation); evo-ued eval {run_id}")
    else:
        ho = "not measured (--eval-interval 0); evo-ued eval " + run_id
    return "\n".join([
        f"run {run_id}: {status.lower()} at {updates} updates in {_duration(wall_s)}",
        f"  held-out solved  {ho}",
        f"  checkpoint       {checkpoint}",
        f"  open in UI       evo-ued ui --tracking-uri '{tracking_uri}'  then  {ui_url(experiment_id, run_id)}",
    ])


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


def _num(values: Mapping[str, float], *keys: str, fmt: str = ".3f") -> str:
    for k in keys:
        v = values.get(k)
        if v is not None and math.isfinite(v):
            return format(v, fmt)
    return "-"


class UpdateRate:
    """Seconds per update from the end of this session's first update: the warm-up before it (filling
    the population, numba's compilation, a resume's loading) is not averaged into the rate."""

    def __init__(self, initial: int) -> None:
        self.u0 = initial
        self.base: tuple[float, int] | None = None

    def observe(self, updates: int) -> None:
        if self.base is None and updates > self.u0:
            self.base = (time.perf_counter(), updates)

    @property
    def warming_up(self) -> bool:
        return self.base is None

    def seconds_per_update(self, updates: int) -> float:
        """NaN until a second update has ended (the first one's time includes the warm-up)."""
        if self.base is None or updates <= self.base[1]:
            return math.nan
        return (time.perf_counter() - self.base[0]) / (updates - self.base[1])


class Status:
    """Progress of one run: a bar, or a line every ``every`` seconds (0: no lines). ``warmup``: the
    levels the population must hold before the first update (ACCEL, Robust PLR), shown until then.
    ``obstacle``: what the setting's levels are built of, ``wall`` or ``lava`` (config.block_tile)."""

    def __init__(self, total: int, initial: int, mode: str, every: float = 60.0, stream: IO | None = None,
                 warmup: int | None = None, obstacle: str = "wall") -> None:
        self.total, self.mode, self.every = total, mode, float(every)
        # The setting's own measure of a level: its walls on the maze, its lava tiles on lava (a lava
        # level has no interior wall, so "walls 0.0" would say nothing).
        self.obstacle = "lava" if obstacle == "lava" else "walls"
        self.stream = sys.stderr if stream is None else stream
        self.latest: dict[str, float] = {}
        self.eval_step: int | None = None
        self.rate = UpdateRate(initial)
        self.warmup = warmup
        self.updates = initial
        self.last_line = -math.inf
        self.bar = None
        if mode == "bar":
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="upd", dynamic_ncols=True, file=self.stream)

    def seconds_per_update(self) -> float:
        return self.rate.seconds_per_update(self.updates)

    def warmup_text(self) -> str | None:
        """``warm-up: 120/2000 levels, 4 cycles`` before the first update of a run that waits for its
        population; None after it."""
        if not (self.warmup and self.rate.warming_up and self.rate.u0 == 0):
            return None
        size = self.latest.get("population/size", 0.0)
        cycles = self.latest.get("loop/cycles", 0.0)
        return f"warm-up: {int(size)}/{self.warmup} levels, {int(cycles)} cycles"

    def fields(self) -> dict[str, str]:
        """The status values shown by both the bar (postfix) and the line."""
        m = self.latest
        solved = _num(m, "eval/mean/solved_rate", fmt=".2f")
        return {
            "return": _num(m, "student/replay_return", "student/new_return"),
            "held-out solved": solved if self.eval_step is None else f"{solved} (@{self.eval_step})",
            self.obstacle: _num(m, f"levels/train/{self.obstacle}", fmt=".1f"),
            "path": _num(m, "levels/train/shortest_path", fmt=".1f"),
        }

    def line(self) -> str:
        spu = self.seconds_per_update()
        eta = spu * (self.total - self.updates)
        warm = self.warmup_text()
        parts = [f"{self.updates}/{self.total} updates"]
        parts += [warm] if warm else [f"{_num({'s': spu}, 's', fmt='.2f')} s/update", f"ETA {_duration(eta)}"]
        parts += [f"{k} {v}" for k, v in self.fields().items()]
        return "[evo-ued] " + "  ".join(parts)

    def update(self, updates: int, metrics: Mapping[str, float], eval_step: int | None = None) -> None:
        """Record a cycle's (or an evaluation's) metrics; draw the bar or print a line when due."""
        self.updates = updates
        self.rate.observe(updates)
        self.latest.update(metrics)
        if eval_step is not None:
            self.eval_step = eval_step
        if self.bar is not None:
            self.bar.n = updates
            self.bar.set_description(self.warmup_text() or "", refresh=False)
            self.bar.set_postfix(self.fields(), refresh=True)
        elif self.every > 0 and time.perf_counter() - self.last_line >= self.every:
            self.last_line = time.perf_counter()
            print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self.every > 0 and self.last_line > -math.inf:
            print(self.line(), file=self.stream, flush=True)  # where the run ended
            self.every = 0.0
