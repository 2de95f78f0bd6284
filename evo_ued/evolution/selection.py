"""Selection: which stored levels the student replays (``--selection``) and which replayed levels
ACCEL edits (``--parents``); registries with a ``module:function`` hook, like operators and fitness.

Contracts (both return references, as DEAP's selections do: the loop clones before editing):

- replay selection ``fn(population, k, rng) -> list[individual]``: ``k`` stored individuals,
  repetition allowed. ``population.members`` is a sequence of the stored individuals whose
  ``fitness`` is their current score, so DEAP's own tools apply (``tools.selTournament(
  population.members, k, 3)``); ``population.sample_replay`` is Robust PLR's distribution.
- parent choice ``fn(played, scores, rollout, k) -> list[individual]``: ``k`` parents among
  ``played`` (the individuals of the replay rollout, ``rollout.levels`` order), given their fresh
  ``scores`` (fitness, ``-inf`` where no episode completed) and the rollout itself.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from evo_ued.common.plugins import Registry
from evo_ued.envs.rollout import Rollout
from evo_ued.evolution.population import Population
from evo_ued.levels.level import Level

SELECTIONS = Registry("selection")
PARENTS = Registry("parents")

# ACCEL edits copies of 4 replayed levels, tiled to a full batch (the paper's Table 6 / the original's).
NUM_PARENT_LEVELS = 4


@SELECTIONS.register("rank_staleness")
def sel_replay(population: Population, k: int, rng: np.random.Generator) -> list[Level]:
    """Robust PLR's replay distribution: rank prioritisation mixed with staleness (the default)."""
    return [population[s] for s in population.sample_replay(k, rng)]


def _tile(levels: Sequence[Level], k: int) -> list[Level]:
    return [levels[i % len(levels)] for i in range(k)]


def _lowest(played: Sequence[Level], ret: np.ndarray, value: np.ndarray, sign: float, k: int) -> list[Level]:
    """The NUM_PARENT_LEVELS played levels with the lowest ``sign * (ret - value)`` (levels where
    either is not finite last, ties by rollout order), tiled to ``k``."""
    ok = np.isfinite(value) & np.isfinite(ret)
    key = np.full(len(played), np.inf)
    key[ok] = sign * (ret[ok] - value[ok])
    order = np.argsort(key, kind="stable")[:NUM_PARENT_LEVELS]
    return _tile([played[i] for i in order], k)


@PARENTS.register("easy")
def parents_easy(played: Sequence[Level], scores: np.ndarray, rollout: Rollout, k: int) -> list[Level]:
    """The paper's "easy" levels: the 4 replayed levels with the highest return minus score."""
    return _lowest(played, rollout.level_returns(), scores, -1.0, k)


@PARENTS.register("original")
def parents_original(played: Sequence[Level], scores: np.ndarray, rollout: Rollout, k: int) -> list[Level]:
    """The original code's choice: the 4 with the *lowest* return minus L1 value loss (|advantage|
    clipped to [-1, 1]), i.e. the hardest."""
    l1 = np.clip(rollout.per_level_mean(np.abs(rollout.advantages)), -1.0, 1.0)
    return _lowest(played, rollout.level_returns(), l1, 1.0, k)


@PARENTS.register("published")
def parents_published(played: Sequence[Level], scores: np.ndarray, rollout: Rollout, k: int) -> list[Level]:
    """Every public version of the original code before 2023-09: all ``k`` children edit env 0's first
    replay level, i.e. one draw from the replay distribution (its argsort ran over a length-1 axis)."""
    return _tile(played[:1], k)


@PARENTS.register("batch")
def parents_batch(played: Sequence[Level], scores: np.ndarray, rollout: Rollout, k: int) -> list[Level]:
    """Every level the replay batch started with (the lava setting)."""
    return _tile(played[:k], k)


def get_selection(spec: str | Callable) -> Callable:
    return SELECTIONS.get(spec)


def get_parents(spec: str | Callable) -> Callable:
    return PARENTS.get(spec)
