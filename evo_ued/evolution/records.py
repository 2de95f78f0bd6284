"""What one cycle records: the DEAP statistics (the source) and their MLflow metric names (the sink).

A cycle's record has one chapter per thing measured, each a flat or nested dict of floats:

- ``new`` / ``replay`` / ``edited``: the levels of that rollout (:func:`level_record`): interior
  walls, shortest path, solvable, lava, fitness score, return and solved rate of the episodes that
  completed, the fraction of levels solved at least once and the first episode's solved rate, and
  (new, edited) the fraction the population accepted;
- ``student``: the PPO update's losses and statistics (on cycles that train);
- ``population``: :func:`population_statistics` compiled over the stored individuals, plus size and
  mean staleness.

The loop writes the record to its ``tools.Logbook`` (chapters) and :func:`metrics` flattens it into
the metric names the tracking store and the UI show (``levels/replay/walls``, ``student/replay_return``,
``population/walls_mean``, ...).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from deap import tools

from evo_ued.envs.rollout import Rollout
from evo_ued.levels.level import Level

LEVEL_CHAPTERS = ("new", "replay", "edited")
# How the student did on a chapter's levels (logged under student/<chapter>_<key>): per episode
# (return, solved) and per level (levels_solved, first_solved).
STUDENT_KEYS = ("return", "solved", "levels_solved", "first_solved")
# What every method's training levels are summarised by, under levels/train/ (the progress line, the UI
# view and the report read these whatever the method: replayed levels for ACCEL and PLR, generated
# ones for DR, PAIRED and Minimax). Lava tiles are the lava setting's obstacles, as walls the maze's.
TRAINING_KEYS = ("walls", "shortest_path", "solvable", "lava")


class LevelMetrics(NamedTuple):
    """What a level is, measured once at birth and cached on its individual (``ind.metrics``)."""

    walls: int               # interior walls
    shortest_path: float     # moves from the agent to the goal, NaN if unsolvable
    solvable: bool
    lava: int                # lava tiles


def level_metrics(level: Level) -> LevelMetrics:
    sp = level.shortest_path()
    return LevelMetrics(level.num_walls(), float("nan") if sp is None else float(sp), sp is not None,
                        level.num_lava())


def finite_mean(values) -> float:
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def finite_max(values) -> float:
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else float("nan")


def population_statistics() -> tools.MultiStatistics:
    """DEAP statistics of the stored individuals: fitness and each cached level metric."""
    ms = tools.MultiStatistics(
        fitness=tools.Statistics(lambda ind: ind.fitness.values[0] if ind.fitness.valid else np.nan),
        walls=tools.Statistics(lambda ind: ind.metrics.walls),
        shortest_path=tools.Statistics(lambda ind: ind.metrics.shortest_path),
        solvable=tools.Statistics(lambda ind: float(ind.metrics.solvable)),
        lava=tools.Statistics(lambda ind: ind.metrics.lava),
        generation=tools.Statistics(lambda ind: ind.generation),
    )
    ms.register("mean", finite_mean)
    ms.register("max", finite_max)
    return ms


def level_record(rollout: Rollout, played: Sequence[Level], scores: np.ndarray,
                 accepted: np.ndarray | None = None) -> dict[str, float]:
    """Statistics of a rollout's levels (``played``, in ``rollout.levels`` order) and their scores."""
    # Episodes that completed inside the rollout, the usual RL logging window: short episodes
    # complete more often than time-outs, so these read higher than whole-episode play (the
    # eval/ metrics) while the student is poor; compare students on eval/, not on these.
    rets = rollout.ep_return[rollout.complete_episodes()]
    # Per-level yardsticks, unbiased by episode length: a level counts once whether the rollout
    # restarted it fifty times or played it once. The first episode of every env is the one that
    # started at step 0 (one per env); a cut one counts as unsolved.
    won = rollout.ep_complete & (rollout.ep_return > 0)
    level_won = np.zeros(len(rollout.levels), dtype=bool)
    level_won[rollout.ep_level[won]] = True
    first = rollout.ep_start == 0
    m = LevelMetrics(*np.array([ind.metrics for ind in played], dtype=np.float64).T)
    out = {
        "walls": float(m.walls.mean()),
        "shortest_path": finite_mean(m.shortest_path),
        "solvable": float(m.solvable.mean()),
        "lava": float(m.lava.mean()),
        "score": finite_mean(scores),
        "return": float(rets.mean()) if len(rets) else float("nan"),
        "solved": float((rets > 0).mean()) if len(rets) else float("nan"),
        "levels_solved": float(level_won.mean()),
        "first_solved": float(won[first].mean()),
    }
    if accepted is not None:
        out["accepted"] = float(accepted.mean())
    return out


def population_record(stats: tools.MultiStatistics, members: Sequence[Level],
                      staleness_mean: float) -> dict:
    """The population chapter: its size and, when not empty, the compiled statistics and staleness."""
    out: dict = {"size": float(len(members))}
    if members:
        out.update(stats.compile(members))
        out["staleness_mean"] = float(staleness_mean)
    return out


def cycle_records(logbook: tools.Logbook) -> list[dict]:
    """Each cycle's whole record from a logbook with chapters (the chapters nested back in), in order."""
    out = [dict(r) for r in logbook]
    by_gen = {r["gen"]: r for r in out if "gen" in r}
    for name, chapter in logbook.chapters.items():
        for sub in cycle_records(chapter):
            top = by_gen[sub["gen"]]
            # A chapter's records repeat its parent's plain entries (DEAP's apply-to-all): drop them.
            top[name] = {k: v for k, v in sub.items() if k not in top}
    return out


def flat_records(logbook: tools.Logbook) -> list[dict]:
    """Per cycle: its number, updates, kind and the level and population metrics ('/' written '_'):
    one flat row each, the layout of ``logbook.txt`` (DEAP prints chapters only when every cycle
    records every one). The ``levels/train/`` copies are left out: each row has its chapters."""
    # Rows without "gen" come from a checkpoint written before chapters: already flat.
    return [r if "gen" not in r else
            {"cycle": r["gen"], "updates": r["updates"], "kind": r["kind"],
             **{k.replace("/", "_"): v for k, v in metrics(r).items()
                if k.startswith(("population/", "levels/")) and not k.startswith("levels/train/")}}
            for r in cycle_records(logbook)]


def training_levels(metrics: dict[str, float], chapter: str) -> dict[str, float]:
    """The ``levels/<chapter>/`` statistics of the levels the student trained on, as ``levels/train/``."""
    return {f"levels/train/{k}": metrics[f"levels/{chapter}/{k}"] for k in TRAINING_KEYS
            if f"levels/{chapter}/{k}" in metrics}


def metrics(record: dict) -> dict[str, float]:
    """A cycle's record as MLflow metric names."""
    out: dict[str, float] = {}
    for kind in LEVEL_CHAPTERS:
        for k, v in record.get(kind, {}).items():
            name = f"student/{kind}_{k}" if k in STUDENT_KEYS else f"levels/{kind}/{k}"
            out[name] = float(v)
    for k, v in record.get("student", {}).items():
        out[f"student/{k}"] = float(v)
    for k, v in record.get("editor", {}).items():   # the learned editor's PPO update and reward
        out[f"editor/{k}"] = float(v)
    if "student" in record:
        out.update(training_levels(out, "replay" if "replay" in record else "new"))
    for k, v in record.get("population", {}).items():
        if isinstance(v, dict):
            for stat, x in v.items():
                out[f"population/{k}_{stat}"] = float(x)
        else:
            out[f"population/{k}"] = float(v)
    return out
