"""A real MiniGrid env of one evo-ued Level: the reference BatchedMaze is tested against, and a renderer."""

from __future__ import annotations

import numpy as np
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Goal, Lava, Wall
from minigrid.minigrid_env import MiniGridEnv

from ..level import Level

MISSION = "get to the green goal square"
ENV_ID = "EvoUED-Level-v0"


class LevelEnv(MiniGridEnv):
    """MiniGrid 3.2 ``MiniGridEnv`` playing one fixed Level (walls, goal, lava, agent start pose).

    Every ``reset`` rebuilds the same level; nothing is random.
    """

    def __init__(self, level: Level, view_size: int = 5, see_through_walls: bool = True,
                 max_steps: int = 250, render_mode: str | None = None, **kwargs) -> None:
        if not isinstance(level, Level):
            raise ValueError(f"level must be an evo_ued.level.Level, got {type(level).__name__}")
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


def register_env() -> None:
    """Register ``EvoUED-Level-v0`` with Gymnasium (idempotent): ``gymnasium.make(ENV_ID, level=...)``."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="evo_ued.envs.minigrid_adapter:LevelEnv")
