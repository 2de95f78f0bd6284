"""A user replay selection: a tournament on regret, with DEAP's own ``tools.selTournament``.

Use it instead of Robust PLR's rank + staleness distribution (run from this folder, or with it on
PYTHONPATH):

    PYTHONPATH=examples evo-ued run --selection my_selection:regret_tournament

The contract: ``fn(population, k, rng) -> list`` of ``k`` stored individuals (references; repetition
allowed). ``population.members`` holds the stored individuals with their current regret estimate as
DEAP fitness, so DEAP's selection tools take it as is. DEAP draws with Python's ``random``, which the
loop seeds from ``--seed`` and saves in every checkpoint, so runs stay reproducible and resumable.
"""

from __future__ import annotations

import numpy as np
from deap import tools


def regret_tournament(population, k: int, rng: np.random.Generator, tournsize: int = 3) -> list:
    """``k`` tournaments among ``tournsize`` stored levels drawn uniformly; each one's winner is the
    level with the highest regret estimate."""
    return tools.selTournament(population.members, k, tournsize=tournsize)
