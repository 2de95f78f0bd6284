"""A real MiniGrid env of one evo-ued Level: the reference BatchedMaze is tested against, and a renderer."""

from __future__ import annotations

import os

import numpy as np
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Goal, Lava, Wall
from minigrid.minigrid_env import MiniGridEnv

from evo_ued.envs.gym_registration import ENV_ID, register_env  # noqa: F401 - re-exported
from evo_ued.levels.level import Level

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
        if isinstance(level, (str, os.PathLike)):
            from evo_ued.levels.heldout import resolve_maze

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


def to_minigrid(level: Level, view_size: int = 5, see_through_walls: bool = True, max_steps: int = 250,
                render_mode: str | None = None) -> LevelEnv:
    """A MiniGrid env of ``level`` (Gymnasium API; ``render_mode="rgb_array"`` renders RGB frames)."""
    return LevelEnv(level, view_size=view_size, see_through_walls=see_through_walls, max_steps=max_steps,
                    render_mode=render_mode)
