"""A real MiniGrid env of one evo-ued Level: the reference BatchedMaze is tested against, and a renderer."""

from __future__ import annotations

import inspect
import os

import numpy as np
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Goal, Lava, Wall
from minigrid.minigrid_env import MiniGridEnv

from evo_ued.envs.gym_registration import ENV_ID, register_env  # noqa: F401 - re-exported
from evo_ued.levels.heldout import resolve_maze
from evo_ued.levels.level import MAX_EPISODE_STEPS, MAX_SIZE, Level

MISSION = "get to the green goal square"


class LevelEnv(MiniGridEnv):
    """MiniGrid 3.2 ``MiniGridEnv`` playing one fixed Level (walls, goal, lava, agent start pose).

    ``level``: a :class:`Level`, a held-out maze name (``"SixteenRooms"``; a procedural maze's seed-0
    level) or a level file path. A name or file also sets the defaults of ``max_steps`` (the maze's own
    horizon, a file's ``max_steps`` header) and ``see_through_walls``; otherwise 250 and True.
    Every ``reset`` rebuilds the same level; nothing is random.
    """

    def __init__(self, level: Level | str | os.PathLike, view_size: int = 5, see_through_walls: bool | None = None,
                 max_steps: int | None = None, render_mode: str | None = None, **kwargs) -> None:
        _check_args(view_size, see_through_walls, max_steps, render_mode)
        unknown = sorted(set(kwargs) - _MINIGRID_KWARGS)
        if unknown:
            raise ValueError(f"unknown argument {unknown[0]!r}; allowed: level, view_size, see_through_walls, max_steps, "
                             f"render_mode, {', '.join(sorted(_MINIGRID_KWARGS))}")
        if isinstance(level, (str, os.PathLike)):
            maze = resolve_maze(os.fspath(level))
            level = maze.levels(1, 0)[0]
            max_steps = maze.max_steps if max_steps is None else max_steps
            see_through_walls = maze.see_through_walls if see_through_walls is None else see_through_walls
        if not isinstance(level, Level):
            raise ValueError(f"level must be an evo_ued.levels.level.Level, a held-out maze name or a level file, "
                             f"got {type(level).__name__}")
        max_steps = 250 if max_steps is None else max_steps
        see_through_walls = True if see_through_walls is None else see_through_walls
        self.level = level.copy().validate()
        super().__init__(
            mission_space=MissionSpace(mission_func=self._gen_mission),
            width=level.width,
            height=level.height,
            max_steps=int(max_steps),
            see_through_walls=bool(see_through_walls),
            agent_view_size=int(view_size),
            render_mode=render_mode,
            **kwargs,
        )

    @staticmethod
    def _gen_mission() -> str:
        return MISSION

    def _gen_grid(self, width: int, height: int) -> None:
        lv = self.level
        self.grid = Grid(width, height)
        for y, x in np.argwhere(lv.walls):
            self.grid.set(int(x), int(y), Wall())
        for y, x in np.argwhere(lv.lava):
            self.grid.set(int(x), int(y), Lava())
        self.put_obj(Goal(), *lv.goal)
        self.agent_pos = tuple(lv.agent)
        self.agent_dir = lv.agent_dir
        self.mission = MISSION


RENDER_MODES = (None, "human", "rgb_array")
# MiniGridEnv's own keyword arguments that LevelEnv passes through; the others it sets itself.
_MINIGRID_KWARGS = frozenset(inspect.signature(MiniGridEnv.__init__).parameters) - {
    "self", "mission_space", "grid_size", "width", "height", "max_steps", "see_through_walls", "agent_view_size",
    "render_mode", "kwargs", "args"}


def _check_args(view_size: object, see_through_walls: object, max_steps: object, render_mode: object) -> None:
    """One-line ValueErrors naming the argument, before MiniGrid's asserts and numpy's index errors."""
    def is_int(v: object) -> bool:
        return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))

    if not is_int(view_size) or view_size < 3 or view_size % 2 == 0 or view_size > 2 * MAX_SIZE - 1:  # type: ignore[operator]
        raise ValueError(f"view_size must be an odd int in [3, {2 * MAX_SIZE - 1}], got {view_size!r:.60}")
    if max_steps is not None and (not is_int(max_steps) or not 1 <= max_steps <= MAX_EPISODE_STEPS):  # type: ignore[operator]
        raise ValueError(f"max_steps must be None or an int in [1, {MAX_EPISODE_STEPS}], got {max_steps!r:.60}")
    if see_through_walls is not None and not isinstance(see_through_walls, (bool, np.bool_)):
        raise ValueError(f"see_through_walls must be None, True or False, got {see_through_walls!r:.60}")
    if render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {', '.join(map(str, RENDER_MODES))}, got {render_mode!r:.60}")


def to_minigrid(level: Level, view_size: int = 5, see_through_walls: bool = True, max_steps: int = 250,
                render_mode: str | None = None) -> LevelEnv:
    """A MiniGrid env of ``level`` (Gymnasium API; ``render_mode="rgb_array"`` renders RGB frames)."""
    return LevelEnv(level, view_size=view_size, see_through_walls=see_through_walls, max_steps=max_steps,
                    render_mode=render_mode)
