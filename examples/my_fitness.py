"""A user fitness function: positive value loss, weighted towards levels the student half-solves.

    PYTHONPATH=examples evo-ued run --fitness my_fitness:pvl_times_uncertainty

The contract: ``fn(rollout, ctx) -> float64 [len(rollout.levels)]``, one score per level played in
the rollout, ``-inf`` for a level with no complete episode (it then gets no score).
"""

from __future__ import annotations

import numpy as np

from evo_ued.fitness import FitnessContext, pvl
from evo_ued.envs.rollout import Rollout


def pvl_times_uncertainty(rollout: Rollout, ctx: FitnessContext) -> np.ndarray:
    """PVL x (0.5 + p(1 - p)), p = the level's solved fraction in this rollout: a mild learnability bonus."""
    score = pvl(rollout, ctx)
    p = rollout.level_success()  # NaN where there is no complete episode; PVL is -inf there anyway
    bonus = 0.5 + np.where(np.isfinite(p), p * (1.0 - p), 0.0)
    return np.where(np.isfinite(score), score * bonus, -np.inf)
