"""Single-tile mutation operators on a :class:`~evo_ued.levels.level.Level` (DEAP contract).

``op(individual, rng, **kw) -> (individual,)``: the level is changed in place and its fitness is never
touched (the caller invalidates it, as DEAP's ``varAnd`` does). The agent and goal cells are never
overwritten, the outer wall is never edited, and an operator with nothing to do (no free cell, no
wall, no lava) leaves the level unchanged.
"""

from __future__ import annotations

import numpy as np

from evo_ued.common.plugins import Registry
from evo_ued.levels.level import Level

OPERATORS = Registry("operator")


def _pick(mask: np.ndarray, rng: np.random.Generator) -> tuple[int, int] | None:
    """A uniformly random ``(x, y)`` among the True cells of a ``[y, x]`` mask; None if there is none."""
    cells = np.flatnonzero(mask)
    if cells.size == 0:
        return None
    # rng.random is several times cheaper than rng.integers for one draw; min() guards round-up.
    i = min(int(rng.random() * cells.size), cells.size - 1)
    y, x = divmod(int(cells[i]), mask.shape[1])
    return x, y


def _interior_cell(level: Level, rng: np.random.Generator) -> tuple[int, int]:
    """A uniformly random ``(x, y)`` inside the outer wall."""
    h, w = level.walls.shape
    i = min(int(rng.random() * (w - 2) * (h - 2)), (w - 2) * (h - 2) - 1)
    y, x = divmod(i, w - 2)
    return x + 1, y + 1


def _interior(mask: np.ndarray) -> np.ndarray:
    inner = np.zeros_like(mask)
    inner[1:-1, 1:-1] = mask[1:-1, 1:-1]
    return inner


@OPERATORS.register("add")
def add(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """A wall on a uniformly random free floor cell."""
    cell = _pick(individual.free_cells(), rng)
    if cell is not None:
        individual.walls[cell[1], cell[0]] = True
    return (individual,)


@OPERATORS.register("remove")
def remove(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """A uniformly random interior wall becomes floor."""
    cell = _pick(_interior(individual.walls), rng)
    if cell is not None:
        individual.walls[cell[1], cell[0]] = False
    return (individual,)


@OPERATORS.register("add_cell")
def add_cell(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """A uniformly random interior cell becomes a wall; nothing if it is a wall, lava, the agent or the goal.

    Unlike ``add`` the cell is drawn from the whole interior, so on a dense level most draws do nothing:
    paired with ``remove_cell`` the wall count drifts towards half the free interior (docs/editors.md).
    """
    x, y = _interior_cell(individual, rng)
    if individual.free_cells()[y, x]:
        individual.walls[y, x] = True
    return (individual,)


@OPERATORS.register("remove_cell")
def remove_cell(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """A uniformly random interior cell is cleared of its wall; nothing if it holds no wall."""
    x, y = _interior_cell(individual, rng)
    individual.walls[y, x] = False
    return (individual,)


@OPERATORS.register("move_goal")
def move_goal(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """The goal moves to a uniformly random free cell (its old cell becomes floor)."""
    cell = _pick(individual.free_cells(), rng)
    if cell is not None:
        individual.goal = cell
    return (individual,)


@OPERATORS.register("move_agent")
def move_agent(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """The agent start moves to a uniformly random free cell; its direction is kept."""
    cell = _pick(individual.free_cells(), rng)
    if cell is not None:
        individual.agent = cell
    return (individual,)


@OPERATORS.register("add_lava")
def add_lava(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """Lava on a uniformly random free floor cell."""
    cell = _pick(individual.free_cells(), rng)
    if cell is not None:
        individual.lava[cell[1], cell[0]] = True
    return (individual,)


@OPERATORS.register("remove_lava")
def remove_lava(individual: Level, rng: np.random.Generator, **kw) -> tuple[Level]:
    """A uniformly random lava cell becomes floor."""
    cell = _pick(individual.lava, rng)
    if cell is not None:
        individual.lava[cell[1], cell[0]] = False
    return (individual,)


def get_operator(spec):
    """A registered operator name, ``module:function``, or a callable."""
    return OPERATORS.get(spec)
