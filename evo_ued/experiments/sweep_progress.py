"""The sweep driver's progress display: one line per run and an overall bar, read from MLflow.

The driver learns progress from the child runs' latest metrics (``perf/updates``,
``perf/seconds_per_update``, ``eval/mean/solved_rate``), so it needs no channel to the workers and
works the same on a cluster. On a terminal the block is redrawn in place; otherwise (a log file, CI)
a run's line is printed when it changed, then the overall line.
"""

from __future__ import annotations

import math
import time
from typing import Any, Mapping, Sequence, TextIO

from evo_ued.experiments.sweep.spec import run_ident


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def _clock(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class SweepProgress:
    def __init__(self, cells: Sequence[Any], budgets: Mapping[Any, int], stream: TextIO,
                 tty: bool | None = None, width: int = 30) -> None:
        self.cells = list(cells)
        self.budgets = dict(budgets)
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.width = width
        self.t0 = time.monotonic()
        self._last: dict[Any, str] = {}
        self._drawn = 0
        self._base: tuple[int, float] | None = None   # updates reached at the first poll, and when

    def lines(self, runs: Sequence[Any], failed: Mapping[Any, str]) -> list[str]:
        """One line per cell, then the overall bar (pure: for tests and both display modes)."""
        by_cell = {}
        for r in runs:  # newest first: keep the newest run of a cell
            by_cell.setdefault(run_ident(r.data.tags), r)
        out, total, reached, finished = [], 0, 0, 0
        for c in self.cells:
            r = by_cell.get(c.ident())
            budget = self.budgets[c]
            total += budget
            m = r.data.metrics if r is not None else {}
            updates = int(m.get("perf/updates", 0))
            state = "queued" if r is None else r.info.status.lower()
            if c in failed:
                state = f"failed: {failed[c]}"
            if r is not None and r.info.status == "FINISHED":
                finished += 1
                updates = max(updates, budget)
            reached += min(updates, budget)
            out.append(f"{c.label:>12} s{c.seed:<3} {updates:>7}/{budget:<7} upd  "
                       f"{_fmt(m.get('perf/seconds_per_update'), '.2f'):>6} s/upd  "
                       f"held-out solved {_fmt(m.get('eval/mean/solved_rate'), '.2f'):>4}  {state}")
        frac = reached / total if total else 1.0
        filled = int(round(frac * self.width))
        now = time.monotonic()
        out.append(f"[{'#' * filled}{'.' * (self.width - filled)}] {finished}/{len(self.cells)} runs finished, "
                   f"{reached}/{total} updates ({100 * frac:.0f}%), {_clock(now - self.t0)}, "
                   f"ETA {self._eta(reached, total, now)}")
        return out

    def _eta(self, reached: int, total: int, now: float) -> str:
        """Time left at the rate since the first poll (a resumed sweep's earlier updates do not count)."""
        if self._base is None:
            self._base = (reached, now)
        done, dt = reached - self._base[0], now - self._base[1]
        if reached >= total:
            return "0:00:00"
        return _clock((total - reached) * dt / done) if done > 0 and dt > 0 else "-"

    def update(self, runs: Sequence[Any], failed: Mapping[Any, str], final: bool = False) -> None:
        lines = self.lines(runs, failed)
        if self.tty:
            # Move up over the previous block and redraw it (ANSI: cursor up, clear line).
            if self._drawn:
                self.stream.write(f"\x1b[{self._drawn}F")
            self.stream.write("".join(f"\x1b[2K{line}\n" for line in lines))
            self._drawn = len(lines)
        else:
            changed = [line for c, line in zip(self.cells, lines) if self._last.get(c) != line]
            self._last.update(zip(self.cells, lines))
            if changed or (final and self._last.get("overall") != lines[-1]):
                self.stream.write("".join(f"{line}\n" for line in [*changed, lines[-1]]))
            self._last["overall"] = lines[-1]
        self.stream.flush()
