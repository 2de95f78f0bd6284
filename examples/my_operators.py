"""A user mutation operator: two walls at once, next to each other.

Use it beside the built-ins (run from this folder, or with it on PYTHONPATH):

    PYTHONPATH=examples evo-ued run --operators add,remove,move_goal,my_operators:add_wall_pair

The contract is DEAP's: ``op(individual, rng, **kw) -> (individual,)``, editing the level in place and
never touching its fitness. Keep the outer wall, the agent cell and the goal cell as they are.
"""

from __future__ import annotations

import numpy as np

from evo_ued.levels.level import Level

# (dx, dy) of the four neighbours.
_STEPS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def add_wall_pair(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """A wall on a random free cell and another on a random free neighbour of it (if any)."""
    free = individual.free_cells()  # bool [y, x]: floor, not the agent, not the goal
    cells = np.argwhere(free)
    if len(cells) == 0:
        return (individual,)
    y, x = cells[rng.integers(len(cells))]
    individual.walls[y, x] = True
    h, w = individual.walls.shape
    neighbours = [(x + dx, y + dy) for dx, dy in _STEPS
                  if 0 < x + dx < w - 1 and 0 < y + dy < h - 1 and free[y + dy, x + dx]]
    if neighbours:
        nx, ny = neighbours[rng.integers(len(neighbours))]
        individual.walls[ny, nx] = True
    return (individual,)
