"""The level genome: a walled grid with walls, lava, a goal and an agent start.

Coordinates are MiniGrid's: ``x`` is the column, ``y`` the row, origin top-left, outer wall included.
Arrays are indexed ``[y, x]``. Directions: 0 east, 1 south, 2 west, 3 north.
"""

from __future__ import annotations

from collections import deque
from typing import Iterable

import numpy as np

from evo_ued.common.files import UserFileError, read_user_file

MIN_SIZE = 4
MAX_SIZE = 256
# The longest episode horizon accepted anywhere (config, level files): ~4x the largest grid's cells
# would already be absurd; beyond this an evaluation runs for days.
MAX_EPISODE_STEPS = 100_000
# The largest level's map is 256 x 257 characters: a level file past 1 MiB is not a level.
MAX_LEVEL_FILE_BYTES = 1 << 20

DIR_NAMES = ("east", "south", "west", "north")
DIR_ARROWS = (">", "v", "<", "^")
# (dx, dy) per direction, as MiniGrid's DIR_TO_VEC.
DIR_VEC = ((1, 0), (0, 1), (-1, 0), (0, -1))

_CELL_CHARS = "#.AGL" + "".join(DIR_ARROWS)


class LevelError(ValueError):
    """A malformed or invalid level; the message is one line naming the problem and the cell."""


def _parse_direction(value: str, where: str) -> int:
    v = value.strip().lower()
    if v in DIR_NAMES:
        return DIR_NAMES.index(v)
    if v in ("0", "1", "2", "3"):
        return int(v)
    raise LevelError(f"{where}: agent_dir {value!r} is not one of east, south, west, north or 0-3")


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _check_xy(what: str, xy: object) -> None:
    if (isinstance(xy, (str, bytes)) or not hasattr(xy, "__len__") or len(xy) != 2  # type: ignore[arg-type]
            or not all(_is_int(c) for c in xy)):  # type: ignore[union-attr]
        raise LevelError(f"{what} must be a tuple (x, y) of two ints, got {type(xy).__name__} {xy!r:.60}")


def _check_dir(agent_dir: object) -> None:
    if not _is_int(agent_dir):
        raise LevelError(f"agent_dir must be an int 0-3, got {type(agent_dir).__name__} {agent_dir!r:.60}")


class Level:
    """A W x H grid level. ``walls`` and ``lava`` are bool arrays ``[y, x]`` with the border included.

    Equality and hash are on content (walls, lava, goal, agent, direction); ``meta`` (the text
    format's header lines, such as ``name`` or ``max_steps``) travels along but is not content.
    """

    def __init__(
        self,
        walls: np.ndarray,
        goal: tuple[int, int],
        agent: tuple[int, int],
        agent_dir: int = 0,
        lava: np.ndarray | None = None,
        meta: dict[str, str] | None = None,
    ) -> None:
        _check_xy("goal", goal)  # int() below would truncate a goal of (2.5, 1) to (2, 1) without a word
        _check_xy("agent", agent)
        _check_dir(agent_dir)
        self.walls = np.array(walls, dtype=bool)
        self.lava = np.zeros_like(self.walls) if lava is None else np.array(lava, dtype=bool)
        self.goal = (int(goal[0]), int(goal[1]))
        self.agent = (int(agent[0]), int(agent[1]))
        self.agent_dir = int(agent_dir)
        self.meta = dict(meta) if meta else {}

    # ----------------------------------------------------------------- construction
    @classmethod
    def empty(cls, width: int, height: int | None = None, goal: tuple[int, int] | None = None,
              agent: tuple[int, int] = (1, 1), agent_dir: int = 0) -> "Level":
        """An empty walled room; the goal defaults to the bottom-right interior corner. LevelError
        (one line naming the argument) for a size, goal, agent or direction that makes no valid level."""
        height = width if height is None else height
        for what, n in (("width", width), ("height", height)):
            if not _is_int(n) or not MIN_SIZE <= n <= MAX_SIZE:
                raise LevelError(f"{what} must be an int in [{MIN_SIZE}, {MAX_SIZE}] (outer wall included), got {n!r:.60}")
        walls = np.zeros((height, width), dtype=bool)
        walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
        if goal is None:
            goal = (width - 2, height - 2)
        return cls(walls, goal, agent, agent_dir).validate()

    @classmethod
    def from_text(cls, text: str) -> "Level":
        """Parse the ASCII format (``#`` wall, ``.`` floor, ``A``/``> v < ^`` agent, ``G`` goal,
        ``L`` lava, optional ``key: value`` header lines). Raises :class:`LevelError`; never
        returns a half-built level."""
        meta: dict[str, str] = {}
        rows: list[str] = []
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = raw.rstrip("\r")
            if not line.strip():
                if rows:
                    raise LevelError(f"line {lineno}: blank line inside the map (one level per text)")
                continue
            if not rows and ":" in line:
                key, value = line.split(":", 1)
                key = key.strip()
                if not key or " " in key:
                    raise LevelError(f"line {lineno}: header key {key!r} must be one word")
                meta[key] = value.strip()
                continue
            rows.append(line)
        if not rows:
            raise LevelError("no map rows: expected lines of # . A G L > v < ^")
        width = len(rows[0])
        for y, row in enumerate(rows):
            if len(row) != width:
                raise LevelError(f"row {y}: length {len(row)} differs from the first row's {width} (rows must be rectangular)")
        height = len(rows)
        if not (MIN_SIZE <= width <= MAX_SIZE and MIN_SIZE <= height <= MAX_SIZE):
            raise LevelError(f"size {width}x{height} out of range: width and height must be in [{MIN_SIZE}, {MAX_SIZE}]")

        grid = np.array([list(r) for r in rows], dtype="<U1")
        bad = ~np.isin(grid, list(_CELL_CHARS))
        if bad.any():
            y, x = map(int, np.argwhere(bad)[0])
            raise LevelError(f"unknown character {str(grid[y, x])!r} at (x={x}, y={y}); allowed: {' '.join(_CELL_CHARS)}")
        goals = np.argwhere(grid == "G")
        agent_mask = np.isin(grid, ["A", *DIR_ARROWS])
        agents = np.argwhere(agent_mask)
        if len(goals) == 0:
            raise LevelError("no goal: the map needs exactly one G")
        if len(goals) > 1:
            (y0, x0), (y1, x1) = goals[0], goals[1]
            raise LevelError(f"several goals ({len(goals)}): at (x={x0}, y={y0}) and (x={x1}, y={y1}); exactly one G allowed")
        if len(agents) == 0:
            raise LevelError("no agent: the map needs exactly one of A > v < ^")
        if len(agents) > 1:
            (y0, x0), (y1, x1) = agents[0], agents[1]
            raise LevelError(f"several agents ({len(agents)}): at (x={x0}, y={y0}) and (x={x1}, y={y1})")
        ay, ax = map(int, agents[0])
        gy, gx = map(int, goals[0])
        ch = grid[ay, ax]
        if ch == "A":
            direction = _parse_direction(meta["agent_dir"], "header") if "agent_dir" in meta else 0
        else:
            direction = DIR_ARROWS.index(ch)
            if "agent_dir" in meta and _parse_direction(meta["agent_dir"], "header") != direction:
                raise LevelError(f"agent at (x={ax}, y={ay}) drawn as {ch!r} contradicts header agent_dir: {meta['agent_dir']}")
        level = cls(grid == "#", (gx, gy), (ax, ay), direction, lava=grid == "L", meta=meta)
        level.validate()
        return level

    @classmethod
    def from_file(cls, path: str) -> "Level":
        """Read one level file; errors name the file."""
        try:
            data = read_user_file(path, "level file", MAX_LEVEL_FILE_BYTES)
        except UserFileError as exc:
            raise LevelError(str(exc)) from None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise LevelError(f"{path}: not a text file (level files are UTF-8 ASCII maps)") from None
        try:
            return cls.from_text(text)
        except LevelError as exc:
            raise LevelError(f"{path}: {exc}") from None

    def to_text(self) -> str:
        """The ASCII format; ``Level.from_text(level.to_text()) == level``."""
        grid = np.full(self.walls.shape, ".", dtype="<U1")
        grid[self.walls] = "#"
        grid[self.lava] = "L"
        gx, gy = self.goal
        grid[gy, gx] = "G"
        ax, ay = self.agent
        header = []
        for key, value in self.meta.items():
            if key == "agent_dir":
                value = DIR_NAMES[self.agent_dir]
            header.append(f"{key}: {value}")
        grid[ay, ax] = "A" if "agent_dir" in self.meta else DIR_ARROWS[self.agent_dir]
        return "\n".join(header + ["".join(r) for r in grid]) + "\n"

    # ----------------------------------------------------------------- validity
    def validate(self) -> "Level":
        """Raise :class:`LevelError` (one line, naming the cell) if the level is not playable."""
        self._check_types()
        h, w = self.walls.shape if self.walls.ndim == 2 else (0, 0)
        if self.walls.ndim != 2 or not (MIN_SIZE <= w <= MAX_SIZE and MIN_SIZE <= h <= MAX_SIZE):
            raise LevelError(f"size {w}x{h} out of range: width and height must be in [{MIN_SIZE}, {MAX_SIZE}]")
        if self.lava.shape != self.walls.shape:
            raise LevelError(f"lava shape {self.lava.shape} differs from walls shape {self.walls.shape}")
        border = np.ones_like(self.walls)
        border[1:-1, 1:-1] = False
        missing = border & ~self.walls
        if missing.any():
            y, x = map(int, np.argwhere(missing)[0])
            raise LevelError(f"missing border: outer cell (x={x}, y={y}) is not a wall")
        both = self.walls & self.lava
        if both.any():
            y, x = map(int, np.argwhere(both)[0])
            raise LevelError(f"cell (x={x}, y={y}) is both wall and lava")
        for what, (x, y) in (("agent", self.agent), ("goal", self.goal)):
            if not (1 <= x <= w - 2 and 1 <= y <= h - 2):
                raise LevelError(f"{what} at (x={x}, y={y}) is outside the interior of a {w}x{h} grid")
            if self.walls[y, x]:
                raise LevelError(f"{what} on a wall at (x={x}, y={y})")
            if self.lava[y, x]:
                raise LevelError(f"{what} on lava at (x={x}, y={y})")
        if self.agent == self.goal:
            raise LevelError(f"agent and goal on the same cell (x={self.goal[0]}, y={self.goal[1]})")
        if self.agent_dir not in (0, 1, 2, 3):
            raise LevelError(f"agent_dir {self.agent_dir} is not 0 (east), 1 (south), 2 (west) or 3 (north)")
        return self

    def _check_types(self) -> None:
        """An operator edits the attributes in place: a float or str goal, or int walls, would index
        the grid wrongly far from here. Types only; :meth:`validate` checks the values."""
        for what in ("walls", "lava"):
            arr = getattr(self, what)
            if not isinstance(arr, np.ndarray) or arr.dtype != np.bool_:
                kind = f"an array of {arr.dtype}" if isinstance(arr, np.ndarray) else type(arr).__name__
                raise LevelError(f"{what} must be a bool array [y, x], got {kind}")
        _check_xy("goal", self.goal)
        _check_xy("agent", self.agent)
        _check_dir(self.agent_dir)

    # ----------------------------------------------------------------- value semantics
    @property
    def width(self) -> int:
        return int(self.walls.shape[1])

    @property
    def height(self) -> int:
        return int(self.walls.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    def key(self) -> bytes:
        """Content as bytes: the identity used for equality, hashing and de-duplication."""
        head = np.array([self.width, self.height, *self.goal, *self.agent, self.agent_dir], dtype=np.int32)
        return head.tobytes() + np.packbits(self.walls).tobytes() + np.packbits(self.lava).tobytes()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Level):
            return NotImplemented
        return (self.goal == other.goal and self.agent == other.agent and self.agent_dir == other.agent_dir
                and self.walls.shape == other.walls.shape and np.array_equal(self.walls, other.walls)
                and np.array_equal(self.lava, other.lava))

    def __ne__(self, other: object) -> bool:
        eq = self.__eq__(other)
        return eq if eq is NotImplemented else not eq

    def __hash__(self) -> int:
        return hash(self.key())

    def __repr__(self) -> str:
        name = f" {self.meta['name']!r}" if "name" in self.meta else ""
        return (f"<Level{name} {self.width}x{self.height} walls={self.num_walls()} lava={self.num_lava()} "
                f"goal={self.goal} agent={self.agent} dir={DIR_NAMES[self.agent_dir] if 0 <= self.agent_dir < 4 else self.agent_dir}>")

    def copy(self) -> "Level":
        """An independent copy (arrays copied); for DEAP individuals the extra attributes are deep-copied."""
        new = self.__class__.__new__(self.__class__)
        extra = {k: v for k, v in self.__dict__.items() if k not in _LEVEL_FIELDS}
        new.__dict__.update(_copy_extra(extra))
        new.walls = self.walls.copy()
        new.lava = self.lava.copy()
        new.goal, new.agent, new.agent_dir = self.goal, self.agent, self.agent_dir
        new.meta = dict(self.meta)
        return new

    def __deepcopy__(self, memo: dict) -> "Level":
        return self.copy()

    def __copy__(self) -> "Level":
        return self.copy()

    # ----------------------------------------------------------------- metrics
    def num_walls(self) -> int:
        """Interior wall cells."""
        return int(self.walls[1:-1, 1:-1].sum())

    def num_lava(self) -> int:
        return int(self.lava.sum())

    def free_cells(self) -> np.ndarray:
        """Bool ``[y, x]`` mask of interior floor cells that are neither agent nor goal."""
        free = ~(self.walls | self.lava)
        free[self.agent[1], self.agent[0]] = False
        free[self.goal[1], self.goal[0]] = False
        return free

    def shortest_path(self) -> int | None:
        """BFS moves from the agent to the goal on the 4-grid avoiding walls and lava; None if unsolvable."""
        passable = ~(self.walls | self.lava)
        w = self.width
        flat = passable.ravel()
        start = self.agent[1] * w + self.agent[0]
        target = self.goal[1] * w + self.goal[0]
        dist = {start: 0}
        queue = deque([start])
        while queue:
            cur = queue.popleft()
            if cur == target:
                return dist[cur]
            d = dist[cur] + 1
            for nxt in (cur + 1, cur - 1, cur + w, cur - w):
                if flat[nxt] and nxt not in dist:
                    dist[nxt] = d
                    queue.append(nxt)
        return None

    def solvable(self) -> bool:
        return self.shortest_path() is not None

    def optimal_steps(self) -> int | None:
        """Fewest MiniGrid actions (turns included) from the start pose to stepping onto the goal; None if unsolvable."""
        target = np.zeros_like(self.walls)
        target[self.goal[1], self.goal[0]] = True
        return self.fewest_actions_onto(target)

    def fewest_actions_onto(self, target: np.ndarray) -> int | None:
        """Fewest actions from the start pose until a forward step enters a ``target`` cell, walking
        only on cells that are neither wall nor lava; None if no target cell can be entered."""
        passable = ~(self.walls | self.lava)
        w = self.width
        flat = passable.ravel()
        hit = target.ravel()
        offsets = (1, w, -1, -w)  # east, south, west, north as flat offsets
        start = (self.agent[1] * w + self.agent[0]) * 4 + self.agent_dir
        seen = {start}
        frontier = [start]
        steps = 0
        while frontier:
            steps += 1
            nxt_frontier = []
            for state in frontier:
                cell, d = divmod(state, 4)
                fwd = cell + offsets[d]
                if hit[fwd]:
                    return steps
                cands = [cell * 4 + (d - 1) % 4, cell * 4 + (d + 1) % 4]
                if flat[fwd]:
                    cands.append(fwd * 4 + d)
                for s in cands:
                    if s not in seen:
                        seen.add(s)
                        nxt_frontier.append(s)
            frontier = nxt_frontier
        return None


_LEVEL_FIELDS = frozenset(("walls", "lava", "goal", "agent", "agent_dir", "meta"))


def _copy_extra(extra: dict) -> dict:
    import copy as _copy

    return {k: _copy.deepcopy(v) for k, v in extra.items()}


def stack_levels(levels: Iterable[Level]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batch arrays for a list of same-size levels: walls [N,H,W], lava [N,H,W], goal [N,2], agent [N,2], dir [N]."""
    levels = list(levels)
    shapes = {lv.walls.shape for lv in levels}
    if len(shapes) != 1:
        raise LevelError(f"one batch holds one grid size; got sizes {sorted((s[1], s[0]) for s in shapes)}")
    walls = np.stack([lv.walls for lv in levels])
    lava = np.stack([lv.lava for lv in levels])
    goal = np.array([lv.goal for lv in levels], dtype=np.int64)
    agent = np.array([lv.agent for lv in levels], dtype=np.int64)
    dirs = np.array([lv.agent_dir for lv in levels], dtype=np.int64)
    return walls, lava, goal, agent, dirs
