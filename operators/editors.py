"""Editors: several edits in one call, ``editor(individual, rng, num_edits=5, **kw) -> (individual,)``.

``random_ops`` (the default) applies ``num_edits`` operators drawn uniformly from an enabled set;
``paper`` is the editing process of the paper's appendix B.2 (five (cell, action) steps, the goal and agent
relocated in the final two); ``original`` is the paper authors' cell editor (dcd ``mutate_level``);
``flip`` is JaxUED's and minimax's mutator (no-op, wall flip or goal move per edit).
All change the level in place and never touch the fitness. Their expected drift in walls is derived and
measured in docs/editors.md.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from evo_ued.operators.mutation import get_operator

from evo_ued.common.plugins import Registry
from evo_ued.levels.level import Level

EDITORS = Registry("editor")

DEFAULT_OPERATORS = ("add", "remove", "move_goal", "move_agent")

# The original editor's cell actions, each with probability 1/3.
_WALL, _EMPTY, _GOAL = 0, 1, 2


def resolve_operators(operators: Sequence[str | Callable] | str | None) -> list[Callable]:
    """Operator callables from names, ``module:function`` specs, callables, or a comma-separated string."""
    if operators is None:
        operators = DEFAULT_OPERATORS
    if isinstance(operators, str):
        operators = [s for s in operators.split(",") if s.strip()]
    ops = [get_operator(op) for op in operators]
    if not ops:
        raise ValueError("the editor needs at least one operator")
    return ops


@EDITORS.register("random_ops")
def edit(individual: Level, rng: np.random.Generator,
         operators: Sequence[str | Callable] | str | None = None, num_edits: int = 5, **kw) -> tuple[Level]:
    """Apply ``num_edits`` operators, each drawn uniformly (with replacement) from ``operators``."""
    if num_edits < 0:
        raise ValueError(f"num_edits must be >= 0, got {num_edits}")
    ops = resolve_operators(operators)
    picks = np.minimum((rng.random(num_edits) * len(ops)).astype(np.intp), len(ops) - 1)
    for i in picks.tolist():
        ops[i](individual, rng)
    return (individual,)


@EDITORS.register("original")
def edit_original(individual: Level, rng: np.random.Generator, num_edits: int = 5, **kw) -> tuple[Level]:
    """The original's editor: ``num_edits`` interior cells with replacement, kept as a unique (sorted) set;
    each set to wall, empty or goal (prob. 1/3 each) in order, after clearing it (wall/lava removed,
    agent or goal on it forgotten); then a lost goal, then a lost agent, is re-placed on a uniformly
    random free cell. The start direction is kept. Unsolvable children are possible, as in the original.
    """
    if num_edits < 0:
        raise ValueError(f"num_edits must be >= 0, got {num_edits}")
    h, w = individual.walls.shape
    iw = w - 2
    locs = np.unique(rng.integers(iw * (h - 2), size=num_edits))
    actions = rng.integers(3, size=locs.size)
    walls, lava = individual.walls, individual.lava
    free = individual.free_cells()
    goal: tuple[int, int] | None = individual.goal
    agent: tuple[int, int] | None = individual.agent
    for loc, action in zip(locs.tolist(), actions.tolist()):
        cell = (loc % iw + 1, loc // iw + 1)
        x, y = cell
        walls[y, x] = lava[y, x] = False
        if cell == goal:
            goal = None
        if cell == agent:
            agent = None
        if action == _WALL:
            walls[y, x] = True
            free[y, x] = False
        elif action == _EMPTY:
            free[y, x] = True
        else:
            if goal is not None:
                free[goal[1], goal[0]] = True
            goal = cell
            free[y, x] = False
    if goal is None:
        goal = _place(free, walls, lava, agent, rng)
        free[goal[1], goal[0]] = False
    if agent is None:
        agent = _place(free, walls, lava, goal, rng)
    individual.goal, individual.agent = goal, agent
    return (individual,)


# What a paper-editor action puts on its cell: the setting's block (a wall; lava on lava levels), floor, the goal.
BLOCK, FLOOR, GOAL = _WALL, _EMPTY, _GOAL


def paper_step(walls: np.ndarray, lava: np.ndarray, goal: tuple[int, int] | None, agent: tuple[int, int] | None,
               cell: tuple[int, int], action: int, step: int, num_edits: int, rng: np.random.Generator,
               block: str = "wall") -> tuple[tuple[int, int] | None, tuple[int, int] | None]:
    """One step of the paper's editing process (appendix B.2) on ``walls`` / ``lava`` in place: put
    ``action`` (:data:`BLOCK`, :data:`FLOOR` or :data:`GOAL`) on ``cell`` at step ``step`` of
    ``num_edits``; returns the new (goal, agent), None for one that is lost. ``block`` is what BLOCK
    places: ``wall`` or ``lava``. The rules are :func:`edit_paper`'s; the learned editor
    (:mod:`evo_ued.operators.editor_env`) applies them to the cells and actions its policy chooses."""
    x, y = cell
    final = step >= num_edits - 2
    lost = (goal is None) + (agent is None)
    if final and lost:
        other = agent if goal is None else goal
        if walls[y, x] or lava[y, x] or cell == other:
            cell = _place_free(walls, lava, other, rng)
        return (cell, agent) if goal is None else (goal, cell)
    hits = [obj for obj in (goal, agent) if obj == cell]
    if action == _GOAL:
        hits = [] if cell == goal else hits
    if hits:
        relocations_left = min(2, num_edits - 1 - step)
        if (final and action == _EMPTY) or lost + len(hits) > relocations_left:
            return goal, agent  # void
    if action == _WALL:
        if block == "lava":
            lava[y, x], walls[y, x] = True, False
        else:
            walls[y, x], lava[y, x] = True, False
    else:
        walls[y, x] = lava[y, x] = False
    if cell == agent:
        agent = None
    if action == _GOAL:
        goal = cell
    elif cell == goal:
        goal = None
    return goal, agent


@EDITORS.register("paper")
def edit_paper(individual: Level, rng: np.random.Generator, num_edits: int = 5, **kw) -> tuple[Level]:
    """The paper's editor (appendix B.2): ``num_edits`` steps, each a uniformly random interior cell
    (drawn independently, with replacement) and an action, wall, floor or goal (prob. 1/3 each).

    - wall: the cell becomes a wall; a goal or agent on it is replaced (lost);
    - floor: a wall (or lava) on the cell is cleared; a goal or agent on it is removed (lost);
    - goal: the goal moves there, clearing a wall; an agent on it is replaced (lost).

    A lost goal or agent is relocated in the final two steps: while one is lost, each of those steps
    puts it (the goal first) on its own cell instead of acting, or on a uniformly random free cell when
    that cell is a wall, lava or the other object. In the final two steps floor on the goal or agent is
    void (the paper's rule), and so is any action that would lose one with no final step left to
    relocate it. The start direction is kept. No solvability check: unsolvable children are possible.
    """
    if num_edits < 0:
        raise ValueError(f"num_edits must be >= 0, got {num_edits}")
    h, w = individual.walls.shape
    iw = w - 2
    locs = rng.integers(iw * (h - 2), size=num_edits)
    actions = rng.integers(3, size=num_edits)
    goal: tuple[int, int] | None = individual.goal
    agent: tuple[int, int] | None = individual.agent
    for step, (loc, action) in enumerate(zip(locs.tolist(), actions.tolist())):
        goal, agent = paper_step(individual.walls, individual.lava, goal, agent, (loc % iw + 1, loc // iw + 1),
                                 action, step, num_edits, rng)
    # The void rule guarantees nothing is still lost: a loss needs a later final step to relocate it.
    individual.goal, individual.agent = goal, agent
    return (individual,)


@EDITORS.register("flip")
def edit_flip(individual: Level, rng: np.random.Generator, num_edits: int = 5, **kw) -> tuple[Level]:
    """JaxUED's (and minimax's ``move_goal_flip_walls``) mutator: each of ``num_edits`` steps is, with
    probability 1/3 each,

    - nothing (a no-op);
    - a wall flip: a uniformly random interior cell other than the agent's and the goal's toggles
      between wall and floor (lava on it is cleared);
    - a goal move: the goal goes to a uniformly random interior cell that is neither wall, lava, the
      agent nor the goal (no-op when there is none).

    The agent and its direction never change. No solvability check, as in JaxUED.
    """
    if num_edits < 0:
        raise ValueError(f"num_edits must be >= 0, got {num_edits}")
    walls, lava = individual.walls, individual.lava
    interior = np.zeros_like(walls)
    interior[1:-1, 1:-1] = True
    for kind in rng.integers(3, size=num_edits).tolist():
        if kind == 1:
            cells = interior.copy()
            for x, y in (individual.agent, individual.goal):
                cells[y, x] = False
            x, y = _random_xy(cells, rng)
            walls[y, x] = not walls[y, x]
            lava[y, x] = False
        elif kind == 2:
            cells = interior & ~walls & ~lava
            for x, y in (individual.agent, individual.goal):
                cells[y, x] = False
            if cells.any():
                individual.goal = _random_xy(cells, rng)
    return (individual,)


def _random_xy(mask: np.ndarray, rng: np.random.Generator) -> tuple[int, int]:
    y, x = divmod(int(np.flatnonzero(mask)[rng.integers(int(mask.sum()))]), mask.shape[1])
    return x, y


def _place_free(walls: np.ndarray, lava: np.ndarray, other: tuple[int, int] | None,
                rng: np.random.Generator) -> tuple[int, int]:
    free = ~(walls | lava)
    if other is not None:
        free[other[1], other[0]] = False
    return _place(free, walls, lava, other, rng)


def _place(free: np.ndarray, walls: np.ndarray, lava: np.ndarray, other: tuple[int, int] | None,
           rng: np.random.Generator) -> tuple[int, int]:
    """A uniformly random free cell; on a level with none left (only tiny grids), any interior cell but
    ``other``, cleared, so the result is always a valid level."""
    cells = np.flatnonzero(free)
    if cells.size == 0:
        interior = np.zeros_like(free)
        interior[1:-1, 1:-1] = True
        if other is not None:
            interior[other[1], other[0]] = False
        cells = np.flatnonzero(interior)
    y, x = divmod(int(cells[rng.integers(cells.size)]), free.shape[1])
    walls[y, x] = lava[y, x] = False
    return x, y


def get_editor(spec):
    """A registered editor name (``random_ops``, ``paper``, ``original``, ``flip``), ``module:function``, or a callable."""
    return EDITORS.get(spec)
