"""Environments: the numba-batched maze and its MiniGrid twin.

Importing this package registers the Gymnasium id ``EvoUED-Level-v0``
(``gymnasium.make("EvoUED-Level-v0", level=lv, view_size=5, see_through_walls=True, max_steps=250)``).
"""

from .batched import OBSERVATIONS, REWARDS, BatchedMaze, centred_view_size
from .minigrid_adapter import ENV_ID, LevelEnv, register_env, to_minigrid

register_env()

__all__ = ["BatchedMaze", "centred_view_size", "LevelEnv", "to_minigrid", "ENV_ID", "OBSERVATIONS", "REWARDS", "register_env"]
