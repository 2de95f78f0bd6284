"""Level fitness (regret estimates) from a student rollout.

Every function is ``fn(rollout, ctx) -> float64 [len(rollout.levels)]``: per level, the mean over its
complete episodes of each episode's score, ``-inf`` for a level with no complete episode (never NaN).
Step-based scores use ``rollout.advantages`` (GAE, filled by :func:`evo_ued.envs.rollout.compute_gae`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evo_ued.common.plugins import Registry
from evo_ued.envs.rewards import optimal_return
from evo_ued.envs.rollout import Rollout

FITNESS = Registry("fitness")


@dataclass
class FitnessContext:
    """What a fitness function may need beyond the rollout.

    ``max_returns``: per rollout level, the highest undiscounted return ever seen on it, this rollout
    included (MaxMC's ``G_max``). ``reward``: the env's reward (``minigrid`` or ``lava_paper``).
    """

    gamma: float = 0.995
    lam: float = 0.95
    max_steps: int = 250
    max_returns: np.ndarray | None = None
    reward: str = "minigrid"


def _advantages(rollout: Rollout) -> np.ndarray:
    if rollout.advantages is None:
        raise ValueError("rollout.advantages is None: run evo_ued.envs.rollout.compute_gae before scoring")
    return rollout.advantages


@FITNESS.register("pvl")
def pvl(rollout: Rollout, ctx: FitnessContext) -> np.ndarray:
    """Positive value loss (paper Eq. 3): mean over the episode's steps of ``max(A_t, 0)``."""
    return rollout.per_level_mean(np.maximum(_advantages(rollout), 0.0))


@FITNESS.register("l1")
def l1(rollout: Rollout, ctx: FitnessContext) -> np.ndarray:
    """L1 value loss: mean over the episode's steps of ``|A_t|``."""
    return rollout.per_level_mean(np.abs(_advantages(rollout)))


@FITNESS.register("maxmc")
def maxmc(rollout: Rollout, ctx: FitnessContext) -> np.ndarray:
    """MaxMC: mean over the episode's steps of ``G_max - V(s_t)``, ``G_max`` = ``ctx.max_returns``."""
    n = len(rollout.levels)
    if ctx.max_returns is None or np.shape(ctx.max_returns) != (n,):
        raise ValueError(f"maxmc needs ctx.max_returns of shape ({n},) (one per rollout level), "
                         f"got {None if ctx.max_returns is None else np.shape(ctx.max_returns)}")
    g_max = np.asarray(ctx.max_returns, dtype=np.float64)
    # A level with no return yet has no complete episode, so it scores -inf anyway; a finite stand-in
    # keeps the per-env cumulative sums free of inf - inf = NaN for the other levels of that env.
    g_max = np.where(np.isfinite(g_max), g_max, 0.0)
    return rollout.per_level_mean(g_max[rollout.level_idx] - rollout.values.astype(np.float64))


@FITNESS.register("learnability")
def learnability(rollout: Rollout, ctx: FitnessContext) -> np.ndarray:
    """``p (1 - p)`` with ``p`` the level's success rate (return > 0) over its complete episodes."""
    p = rollout.level_success()
    return np.where(np.isnan(p), -np.inf, p * (1.0 - p))


@FITNESS.register("oracle_regret")
def oracle_regret(rollout: Rollout, ctx: FitnessContext) -> np.ndarray:
    """Exact regret: the level's optimal return ``evo_ued.envs.rewards.optimal_return(level, max_steps, reward)`` minus the
    mean return of its complete episodes."""
    mean_ret = rollout.level_returns()
    has = np.isfinite(mean_ret)
    best = np.array([optimal_return(lv, ctx.max_steps, ctx.reward) if h else 0.0 for lv, h in zip(rollout.levels, has)])
    return np.where(has, best - np.where(has, mean_ret, 0.0), -np.inf)


def get_fitness(spec):
    """A registered fitness name (``pvl``, ``maxmc``, ``l1``, ``learnability``, ``oracle_regret``),
    ``module:function``, or a callable."""
    return FITNESS.get(spec)
