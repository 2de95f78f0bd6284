"""Level generators, ``gen(rng, size=..., **kw) -> Level``: the root of every lineage.

``empty`` and ``dr`` reproduce the original's uniformly random adversary on 15x15 mazes; ``jaxued`` is
JaxUED's maze generator (the parity bench's level distribution); the ``lava_*`` generators make 9x9
lava levels. Registry :data:`GENERATORS`; ``module:function`` plugs in
user generators.
"""

from __future__ import annotations

import numpy as np

from evo_ued.common.plugins import Registry
from evo_ued.levels.level import Level, LevelError

GENERATORS = Registry("generator")


def _check_size(size: int) -> None:
    if not (isinstance(size, (int, np.integer)) and 4 <= size <= 256):
        raise LevelError(f"generator size {size!r} out of range: must be an int in [4, 256]")


def _xy(loc: int, inner: int) -> tuple[int, int]:
    """Row-major interior index -> full-grid (x, y), as the original's adversary action."""
    return loc % inner + 1, loc // inner + 1


def _random_cell(mask: np.ndarray, rng: np.random.Generator) -> tuple[int, int]:
    cells = np.flatnonzero(mask)
    y, x = divmod(int(cells[rng.integers(cells.size)]), mask.shape[1])
    return x, y


def _goal_and_agent(size: int, rng: np.random.Generator) -> tuple[tuple[int, int], tuple[int, int]]:
    """Distinct uniform interior cells for the goal and the agent."""
    inner = size - 2
    g, a = rng.choice(inner * inner, size=2, replace=False)
    return _xy(int(g), inner), _xy(int(a), inner)


@GENERATORS.register("empty")
def empty(rng: np.random.Generator, size: int = 15, **kw) -> Level:
    """An empty room; goal and agent on distinct uniform interior cells; uniform start direction."""
    _check_size(size)
    goal, agent = _goal_and_agent(size, rng)
    return Level.empty(size, goal=goal, agent=agent, agent_dir=int(rng.integers(4)))


@GENERATORS.register("dr")
def dr(rng: np.random.Generator, size: int = 15, max_blocks: int = 60, **kw) -> Level:
    """The original's domain randomisation: a random adversary action sequence of ``max_blocks + 2``
    interior cells. The first action also sets the block count ``n = loc0 * max_blocks // cells``
    (0..59 for 15x15, each value from 2 or 3 of the 169 locations, so near-uniform); actions 0..n-1
    place walls (a repeat is a no-op), action n the goal (removing a wall there), action n+1 the agent
    (removing a wall; on the goal it goes to a uniformly random free cell). Uniform start direction.
    """
    _check_size(size)
    if max_blocks < 0:
        raise ValueError(f"max_blocks must be >= 0, got {max_blocks}")
    inner = size - 2
    cells = inner * inner
    locs = rng.integers(cells, size=max_blocks + 2)
    n = int(locs[0]) * max_blocks // cells
    level = Level.empty(size)
    level.walls[locs[:n] // inner + 1, locs[:n] % inner + 1] = True
    goal = _xy(int(locs[n]), inner)
    level.walls[goal[1], goal[0]] = False
    agent = _xy(int(locs[n + 1]), inner)
    level.walls[agent[1], agent[0]] = False
    if agent == goal:
        free = ~level.walls
        free[goal[1], goal[0]] = False
        agent = _random_cell(free, rng)
    level.goal, level.agent = goal, agent
    level.agent_dir = int(rng.integers(4))
    return level


@GENERATORS.register("jaxued")
def jaxued(rng: np.random.Generator, size: int = 15, placements: int = 25, **kw) -> Level:
    """JaxUED's maze generator: ``placements`` interior cells drawn uniformly with replacement become
    walls (25 on 15x15, i.e. its 13x13 maze: about 23.3 distinct walls), then the agent goes on a
    uniformly random free cell, then the goal on a uniformly random free cell other than the agent's;
    uniform start direction. Unsolvable levels are possible, as in JaxUED."""
    _check_size(size)
    if placements < 0:
        raise ValueError(f"placements must be >= 0, got {placements}")
    inner = size - 2
    level = Level.empty(size)
    locs = rng.integers(inner * inner, size=placements)
    level.walls[locs // inner + 1, locs % inner + 1] = True
    free = ~level.walls
    if not free.any():
        raise LevelError(f"{placements} wall placements left no free cell on a {size}x{size} grid")
    agent = _random_cell(free, rng)
    free[agent[1], agent[0]] = False
    if not free.any():
        raise LevelError(f"{placements} wall placements left one free cell on a {size}x{size} grid")
    level.agent, level.agent_dir = agent, int(rng.integers(4))
    level.goal = _random_cell(free, rng)
    return level


@GENERATORS.register("lava_empty")
def lava_empty(rng: np.random.Generator, size: int = 9, **kw) -> Level:
    """The lava setting's empty room (9x9 by default): no lava, random goal, agent and direction."""
    return empty(rng, size=size)


@GENERATORS.register("lava_binomial")
def lava_binomial(rng: np.random.Generator, size: int = 9, placements: int = 20, **kw) -> Level:
    """``placements`` uniform interior cells (with replacement), each lava with probability 1/2;
    cells of the goal and agent (placed first) are skipped."""
    level = empty(rng, size=size)
    inner = size - 2
    locs = rng.integers(inner * inner, size=placements)
    hit = locs[rng.random(placements) < 0.5]
    _set_lava(level, hit)
    return level


@GENERATORS.register("lava_uniform")
def lava_uniform(rng: np.random.Generator, size: int = 9, max_lava: int = 20, **kw) -> Level:
    """A number of lava tiles uniform in ``[0, max_lava]`` on distinct cells other than goal and agent."""
    level = empty(rng, size=size)
    free = np.flatnonzero(level.free_cells()[1:-1, 1:-1])
    k = min(int(rng.integers(max_lava + 1)), free.size)
    _set_lava(level, rng.choice(free, size=k, replace=False))
    return level


def _set_lava(level: Level, locs: np.ndarray) -> None:
    """Lava on interior row-major cells ``locs``, except under the goal and the agent."""
    inner = level.width - 2
    level.lava[locs // inner + 1, locs % inner + 1] = True
    for x, y in (level.goal, level.agent):
        level.lava[y, x] = False


def get_generator(spec):
    """A registered generator name, ``module:function``, or a callable."""
    return GENERATORS.get(spec)
