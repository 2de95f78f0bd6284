"""The held-out (zero-shot) test mazes of the ACCEL paper's MiniGrid table.

Fixed mazes ship as level files in ``evo_ued/data``; SmallCorridor and LargeCorridor keep their goal
candidates in a ``goal_candidates: x,y ...`` header line (the map holds one default ``G``). SimpleCrossing
and FourRooms come from MiniGrid's own generators; PerfectMaze is a Kruskal spanning-tree maze.

Observation settings follow the original evaluation: every env uses the student's 5x5 view; the
MultiGrid mazes see through walls, the two MiniGrid envs (SimpleCrossing, FourRooms) are occluded.
Horizons are the originals' (2*size^2; 4*11^2 = 484 for SimpleCrossing; 100 for FourRooms).

The lava setting (paper section 4.1, Table 2) has its own sets, listed by ``names("lava")``:
LavaEmpty, Lava10Tiles and Lava20Tiles are 9x9 rooms (7x7 inside) with exactly 0 / 10 / 20 lava tiles
on distinct random cells, random goal, agent and direction, horizon 100 as the training preset; a draw
with no lava-free path to the goal is thrown away and redrawn whole (so each set is the uniform
distribution over *solvable* layouts). LavaCrossingS9N1 is MiniGrid's own generator (horizon 4*9^2 = 324).
The lava student sees the whole 9x9 grid, so every lava set is 9x9.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from importlib import resources

import numpy as np

from evo_ued.common.plugins import split_list
from evo_ued.levels.level import MAX_EPISODE_STEPS, Level, LevelError

__all__ = ["HeldoutMaze", "FileMaze", "resolve_maze", "TRAINING_EVAL", "LAVA_EVAL", "SETTINGS", "names", "eval_mazes", "get", "load_level", "perfect_maze",
           "lava_room", "level_from_minigrid", "goal_candidates"]

# The mazes evaluated periodically during training.
TRAINING_EVAL = ("SixteenRooms", "Maze", "Labyrinth")
# The lava setting's test sets (Table 2), in the table's order.
LAVA_EVAL = ("LavaEmpty", "Lava10Tiles", "Lava20Tiles", "LavaCrossingS9N1")
# Held-out suites: the maze setting (Table 3) and the lava setting (Table 2).
SETTINGS = ("maze", "lava")

_KINDS = ("fixed", "corridor", "minigrid", "perfect", "lava")
# Redraws allowed for one solvable lava room; 20 tiles in a 7x7 room fail well under half the time.
_LAVA_TRIES = 10_000


@dataclass(frozen=True)
class HeldoutMaze:
    """One held-out test environment: its episode settings and a seeded level source.

    ``kind`` is ``fixed`` (one level file), ``corridor`` (a level file with goal candidates),
    ``minigrid`` (``source`` is a MiniGrid env id), ``perfect`` (a ``size`` x ``size`` perfect maze) or
    ``lava`` (a ``size`` x ``size`` room with exactly ``num_lava`` lava tiles, solvable).
    ``setting`` is the suite it belongs to: ``maze`` or ``lava``.
    """

    name: str
    max_steps: int
    see_through_walls: bool
    view_size: int
    procedural: bool
    paper_name: str
    kind: str
    source: str
    size: int
    num_lava: int = 0
    setting: str = "maze"

    def levels(self, n: int, seed: int) -> list[Level]:
        """``n`` levels for ``n`` evaluation episodes (independent copies).

        Fixed mazes repeat one level; corridors draw a goal candidate per level; procedural mazes
        generate one level per episode. The result depends only on ``(n, seed)``, and
        ``levels(k, seed)`` is a prefix of ``levels(n, seed)`` for ``k <= n``.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be a non-negative int, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        n, seed = int(n), int(seed)
        if self.kind == "fixed":
            base = _fixed_level(self.source)
            return [base.copy() for _ in range(n)]
        if self.kind == "corridor":
            base = _fixed_level(self.source)
            cands = goal_candidates(base)
            picks = np.random.default_rng(seed).integers(len(cands), size=n)
            out = []
            for i in picks:
                lv = base.copy()
                lv.goal = cands[int(i)]
                out.append(lv.validate())
            return out
        if self.kind == "minigrid":
            return self._minigrid_levels(n, seed)
        if self.kind == "lava":
            rng = np.random.default_rng(seed)
            return [self._tag(lava_room(self.size, self.num_lava, rng), seed, i) for i in range(n)]
        rng = np.random.default_rng(seed)
        return [self._tag(perfect_maze(self.size, rng), seed, i) for i in range(n)]

    def _minigrid_levels(self, n: int, seed: int) -> list[Level]:
        import gymnasium
        import minigrid  # noqa: F401  (registers the MiniGrid-* ids with Gymnasium)

        env = gymnasium.make(self.source, agent_view_size=self.view_size, disable_env_checker=True)
        try:
            out = []
            for i in range(n):
                # One seeded reset, then the env's own generator runs on, as an eval worker's episodes do.
                env.reset(seed=seed if i == 0 else None)
                out.append(self._tag(level_from_minigrid(env.unwrapped), seed, i))
            return out
        finally:
            env.close()

    def _tag(self, level: Level, seed: int, index: int) -> Level:
        level.meta = {"name": self.name, "paper_name": self.paper_name, "max_steps": str(self.max_steps),
                      "seed": str(seed), "index": str(index)}
        return level


def _maze(name: str, paper: str, kind: str, source: str, size: int, max_steps: int,
          see_through_walls: bool = True, procedural: bool = False) -> HeldoutMaze:
    assert kind in _KINDS
    return HeldoutMaze(name=name, max_steps=max_steps, see_through_walls=see_through_walls, view_size=5,
                       procedural=procedural, paper_name=paper, kind=kind, source=source, size=size)


_MAZES: dict[str, HeldoutMaze] = {m.name: m for m in (
    _maze("SixteenRooms", "16Rooms", "fixed", "SixteenRooms", 15, 450),
    _maze("SixteenRooms2", "16Rooms2", "fixed", "SixteenRooms2", 15, 450),
    _maze("Labyrinth", "Labyrinth", "fixed", "Labyrinth", 15, 450),
    _maze("Labyrinth2", "Labyrinth2", "fixed", "Labyrinth2", 15, 450),
    _maze("Maze", "Maze", "fixed", "Maze", 15, 450),
    _maze("Maze2", "Maze2", "fixed", "Maze2", 15, 450),
    _maze("Maze3", "Maze3", "fixed", "Maze3", 15, 450),
    _maze("SmallCorridor", "SmallCorridor", "corridor", "SmallCorridor", 15, 450),
    _maze("LargeCorridor", "LargeCorridor", "corridor", "LargeCorridor", 21, 882),
    _maze("SimpleCrossingS11N5", "SimpleCrossing", "minigrid", "MiniGrid-SimpleCrossingS11N5-v0", 11, 484,
          see_through_walls=False, procedural=True),
    _maze("FourRooms", "FourRooms", "minigrid", "MiniGrid-FourRooms-v0", 19, 100,
          see_through_walls=False, procedural=True),
    _maze("PerfectMazeMedium", "PerfectMaze", "perfect", "", 21, 882, procedural=True),
    _maze("PerfectMazeLarge", "PerfectMaze51x51", "perfect", "", 51, 5202, procedural=True),
    _maze("PerfectMazeXL", "PerfectMaze101x101", "perfect", "", 101, 20402, procedural=True),
)}


def _lava(name: str, paper: str, kind: str, source: str, num_lava: int, max_steps: int) -> HeldoutMaze:
    # view_size is MiniGrid's make() argument only: the lava student sees the whole grid.
    return HeldoutMaze(name=name, max_steps=max_steps, see_through_walls=True, view_size=5, procedural=True,
                       paper_name=paper, kind=kind, source=source, size=9, num_lava=num_lava, setting="lava")


_LAVA_SETS: dict[str, HeldoutMaze] = {m.name: m for m in (
    _lava("LavaEmpty", "Empty", "lava", "", 0, 100),
    _lava("Lava10Tiles", "10 Tiles", "lava", "", 10, 100),
    _lava("Lava20Tiles", "20 Tiles", "lava", "", 20, 100),
    # MiniGrid's CrossingEnv horizon, 4 * size^2 (env.unwrapped.max_steps).
    _lava("LavaCrossingS9N1", "LavaCrossing S9N1", "minigrid", "MiniGrid-LavaCrossingS9N1-v0", 0, 324),
)}
_ALL: dict[str, HeldoutMaze] = {**_MAZES, **_LAVA_SETS}

# Extra spellings: the paper's and the original code's names (matched case-insensitively).
_ALIASES = {
    "16rooms": "SixteenRooms", "16rooms2": "SixteenRooms2", "sixteenroomsfewerdoors": "SixteenRooms2",
    "simplecrossing": "SimpleCrossingS11N5", "perfectmaze": "PerfectMazeMedium",
    "perfectmazem": "PerfectMazeMedium", "perfectmaze21": "PerfectMazeMedium",
    "perfectmazel": "PerfectMazeLarge", "perfectmaze51": "PerfectMazeLarge", "perfectmaze51x51": "PerfectMazeLarge",
    "perfectmaze101": "PerfectMazeXL", "perfectmaze101x101": "PerfectMazeXL",
    "lava0tiles": "LavaEmpty", "lava10": "Lava10Tiles", "10tiles": "Lava10Tiles", "lava20": "Lava20Tiles",
    "20tiles": "Lava20Tiles", "lavacrossing": "LavaCrossingS9N1",
}
_LOOKUP = {**{k.lower(): k for k in _ALL}, **_ALIASES}


def _canonical(name: str) -> str | None:
    key = name.strip().lower()
    # Accept the original Gymnasium ids too, e.g. MultiGrid-SixteenRooms-v0, MiniGrid-FourRooms-v0.
    for prefix in ("multigrid-", "minigrid-"):
        if key.startswith(prefix):
            key = key[len(prefix):]
    if key.endswith("-v0"):
        key = key[:-3]
    return _LOOKUP.get(key)


def names(setting: str = "maze") -> list[str]:
    """The canonical names of one setting's held-out sets, in the paper's table order: ``maze`` (the
    default; Table 3) or ``lava`` (Table 2)."""
    if setting == "maze":
        return list(_MAZES)
    if setting == "lava":
        return list(_LAVA_SETS)
    raise ValueError(f"unknown held-out setting {setting!r}; allowed: {', '.join(SETTINGS)}")


def eval_mazes(spec: str, observation: str = "view") -> list[str]:
    """The mazes a comma-separated ``spec`` names; ``all`` is the whole suite of the student's setting
    (the maze suite for the egocentric view, the lava sets for a whole-grid observation)."""
    if spec.strip().lower() == "all":
        return names("maze" if observation == "view" else "lava")
    return split_list(spec)


def get(name: str) -> HeldoutMaze:
    """The held-out set called ``name`` (canonical name, paper alias or original env id; any case), of
    either setting."""
    canon = _canonical(name) if isinstance(name, str) else None
    if canon is None:
        raise ValueError(f"unknown held-out maze {name!r}; known: {', '.join(names())} "
                         f"(aliases: 16Rooms, 16Rooms2, SimpleCrossing, PerfectMaze, PerfectMaze51, PerfectMaze101); "
                         f"lava setting: {', '.join(names('lava'))}")
    return _ALL[canon]


def load_level(spec: str) -> Level:
    """A held-out maze's first level for seed 0, or the level in the file at path ``spec``.

    A spec with a path separator or a ``.txt`` suffix is always a path; otherwise a held-out name wins.
    """
    looks_like_path = os.sep in spec or "/" in spec or spec.lower().endswith(".txt")
    if not looks_like_path:
        canon = _canonical(spec)
        if canon is not None:
            return _ALL[canon].levels(1, 0)[0]
    if os.path.isdir(spec):
        raise LevelError(f"{spec}: is a directory, not a level file")
    if not os.path.exists(spec):
        raise LevelError(f"{spec!r} is neither a held-out maze ({', '.join(names() + names('lava'))}) "
                         "nor an existing level file")
    return Level.from_file(spec)


@dataclass(frozen=True)
class FileMaze:
    """A user's level file evaluated like a held-out maze (horizon from its max_steps header, else 2*W*H)."""

    name: str
    level: Level
    max_steps: int
    see_through_walls: bool = True

    def levels(self, n: int, seed: int) -> list[Level]:
        return [self.level.copy() for _ in range(n)]


def resolve_maze(spec: str) -> "HeldoutMaze | FileMaze":
    """A held-out maze by name, or a level file; LevelError / ValueError name what is allowed."""
    try:
        return get(spec)
    except ValueError:
        pass
    level = load_level(spec)
    raw = level.meta.get("max_steps", str(2 * level.width * level.height))
    try:
        max_steps = int(raw)
    except ValueError:
        raise ValueError(f"{spec}: max_steps header {raw!r} is not an integer") from None
    if not 1 <= max_steps <= MAX_EPISODE_STEPS:
        raise ValueError(f"{spec}: max_steps header {max_steps} is out of range; allowed: 1 to {MAX_EPISODE_STEPS}")
    return FileMaze(level.meta.get("name", spec), level, max_steps)


# --------------------------------------------------------------------- level sources
@functools.lru_cache(maxsize=None)
def _fixed_level(stem: str) -> Level:
    text = resources.files("evo_ued.data").joinpath(f"{stem}.txt").read_text(encoding="utf-8")
    try:
        return Level.from_text(text)
    except LevelError as exc:
        raise LevelError(f"evo_ued/data/{stem}.txt: {exc}") from None


def goal_candidates(level: Level) -> list[tuple[int, int]]:
    """The ``goal_candidates: x,y x,y ...`` header of a level as cells (just its goal if there is none)."""
    raw = level.meta.get("goal_candidates")
    if raw is None:
        return [level.goal]
    cells = []
    for tok in raw.split():
        try:
            x, y = (int(v) for v in tok.split(","))
        except ValueError:
            raise LevelError(f"goal_candidates: {tok!r} is not an x,y pair of ints") from None
        cells.append((x, y))
    if not cells:
        raise LevelError("goal_candidates: empty list; expected x,y pairs separated by spaces")
    return cells


def perfect_maze(size: int, rng: np.random.Generator) -> Level:
    """A ``size`` x ``size`` perfect maze: Kruskal's spanning tree over the cells at odd coordinates.

    Start and goal are two distinct corners drawn from ``rng``; the agent faces east.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 5 or size % 2 == 0:
        raise ValueError(f"perfect maze size must be an odd int >= 5, got {size!r}")
    k = (size - 1) // 2  # cells per side, at x, y = 1, 3, ..., size - 2
    walls = np.ones((size, size), dtype=bool)
    walls[1:-1:2, 1:-1:2] = False
    # Edge e joins cell a = cy*k + cx with its east (horizontal) or south (vertical) neighbour.
    cy, cx = np.divmod(np.arange(k * k), k)
    east = cx < k - 1
    south = cy < k - 1
    a = np.concatenate([np.flatnonzero(east), np.flatnonzero(south)])
    b = np.concatenate([np.flatnonzero(east) + 1, np.flatnonzero(south) + k])
    parent = list(range(k * k))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for e in rng.permutation(len(a)):
        u, v = int(a[e]), int(b[e])
        ru, rv = find(u), find(v)
        if ru == rv:
            continue
        parent[ru] = rv
        (uy, ux), (vy, vx) = divmod(u, k), divmod(v, k)
        walls[uy + vy + 1, ux + vx + 1] = False  # the wall between cells (2ux+1, 2uy+1) and (2vx+1, 2vy+1)
    corners = [(1, 1), (size - 2, 1), (1, size - 2), (size - 2, size - 2)]
    start, goal = rng.choice(4, size=2, replace=False)
    return Level(walls, goal=corners[int(goal)], agent=corners[int(start)], agent_dir=0).validate()


def lava_room(size: int, num_lava: int, rng: np.random.Generator) -> Level:
    """A ``size`` x ``size`` walled room with exactly ``num_lava`` lava tiles on distinct interior cells,
    goal and agent on two other distinct cells, uniform direction, and a lava-free path to the goal.

    An unsolvable draw is discarded and the whole room redrawn from ``rng`` (rejection sampling), so
    the result is uniform over the solvable layouts.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 4:
        raise ValueError(f"lava room size must be an int >= 4, got {size!r}")
    cells = (size - 2) ** 2
    if isinstance(num_lava, bool) or not isinstance(num_lava, (int, np.integer)) or not 0 <= num_lava <= cells - 2:
        raise ValueError(f"num_lava must be an int in [0, {cells - 2}] for a {size}x{size} room, got {num_lava!r}")
    inner = size - 2
    for _ in range(_LAVA_TRIES):
        # Goal, agent, then the lava: num_lava + 2 distinct interior cells, row-major.
        picks = rng.choice(cells, size=num_lava + 2, replace=False)
        gy, gx = divmod(int(picks[0]), inner)
        ay, ax = divmod(int(picks[1]), inner)
        level = Level.empty(size, goal=(gx + 1, gy + 1), agent=(ax + 1, ay + 1), agent_dir=int(rng.integers(4)))
        lava = picks[2:]
        level.lava[lava // inner + 1, lava % inner + 1] = True
        if level.solvable():
            return level.validate()
    raise LevelError(f"no solvable {size}x{size} room with {num_lava} lava tiles in {_LAVA_TRIES} draws")


def level_from_minigrid(env) -> Level:
    """The current layout of a reset MiniGrid env (``env.unwrapped``) as a :class:`Level`.

    Only walls, lava and one goal are representable; any other object raises :class:`LevelError`.
    """
    grid = env.grid
    walls = np.zeros((grid.height, grid.width), dtype=bool)
    lava = np.zeros_like(walls)
    goals = []
    for y in range(grid.height):
        for x in range(grid.width):
            obj = grid.get(x, y)
            if obj is None:
                continue
            if obj.type == "wall":
                walls[y, x] = True
            elif obj.type == "lava":
                lava[y, x] = True
            elif obj.type == "goal":
                goals.append((x, y))
            else:
                raise LevelError(f"MiniGrid object {obj.type!r} at (x={x}, y={y}) has no Level equivalent (wall, lava, goal only)")
    if len(goals) != 1:
        raise LevelError(f"MiniGrid grid has {len(goals)} goals; a Level needs exactly one")
    ax, ay = (int(v) for v in env.agent_pos)
    return Level(walls, goal=goals[0], agent=(ax, ay), agent_dir=int(env.agent_dir), lava=lava).validate()
