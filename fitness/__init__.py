"""Level fitness functions (installed as ``evo_ued.fitness``): regret estimates from a rollout.

``fn(rollout, ctx: FitnessContext) -> float64 [len(rollout.levels)]``, ``-inf`` = no complete episode.
Look one up by name or ``module:function`` with :func:`get_fitness`.
"""

from evo_ued.fitness.scores import FITNESS, FitnessContext, get_fitness, l1, learnability, maxmc, oracle_regret, pvl

__all__ = ["FITNESS", "FitnessContext", "get_fitness", "pvl", "maxmc", "l1", "learnability", "oracle_regret"]
