"""Learned generators: PAIRED (Dennis et al. 2020) and Minimax, as in the original code.

One update of :class:`PairedLoop`:
1. the adversary builds one level per env (:func:`evo_ued.student.adversary.collect_adversary_rollout`);
2. the protagonist (the student) plays ``num_steps`` steps on those levels, each env restarting its
   own level when an episode ends, and takes one PPO update;
3. PAIRED only: the antagonist (a second student) does the same on the same levels;
4. the adversary's reward per level: PAIRED ``max(0, max antagonist return - mean protagonist
   return)`` over the episodes completed inside each rollout (0 for a student without one), Minimax
   ``-max protagonist return``; then one PPO update of the adversary.

Budgets count protagonist updates, as for every other preset.
"""

from __future__ import annotations

import numpy as np

from .rollout import Rollout


def episode_max_mean(rollout: Rollout) -> tuple[np.ndarray, np.ndarray]:
    """Per rollout level, (max, mean) undiscounted return of its complete episodes; 0 where it has none
    (the original's convention: a level with no finished episode scores 0)."""
    rows = rollout.complete_episodes()
    lv, ret = rollout.ep_level[rows], rollout.ep_return[rows].astype(np.float64)
    n = len(rollout.levels)
    count = np.bincount(lv, minlength=n)
    mean = np.divide(np.bincount(lv, weights=ret, minlength=n), count, out=np.zeros(n), where=count > 0)
    best = np.full(n, -np.inf)
    np.maximum.at(best, lv, ret)
    return np.where(count > 0, best, 0.0), mean


def _same_levels(a: Rollout, b: Rollout) -> None:
    if a.level_tags is None or b.level_tags is None or not np.array_equal(a.level_tags, b.level_tags):
        raise ValueError("the two students' rollouts must be of the same levels, loaded with the same tags")


def paired_regret(protagonist: Rollout, antagonist: Rollout) -> np.ndarray:
    """PAIRED's regret per level: ``max(0, max antagonist return - mean protagonist return)``."""
    _same_levels(protagonist, antagonist)
    _, p_mean = episode_max_mean(protagonist)
    a_max, _ = episode_max_mean(antagonist)
    return np.maximum(0.0, a_max - p_mean)


def minimax_return(protagonist: Rollout) -> np.ndarray:
    """Minimax's adversary reward per level: minus the protagonist's best return (the original's max)."""
    p_max, _ = episode_max_mean(protagonist)
    return -p_max
