"""Environments: the numba-batched maze and its MiniGrid twin.

Importing this package registers the Gymnasium id ``EvoUED-Level-v0``:
``gymnasium.make("evo_ued.envs:EvoUED-Level-v0", level="SixteenRooms")`` (a Level, a held-out maze name or a
level file; ``view_size``, ``see_through_walls``, ``max_steps`` as keywords).
"""

from evo_ued.envs.batched import OBSERVATIONS, REWARDS, BatchedMaze, centred_view_size
from evo_ued.envs.minigrid_adapter import ENV_ID, LevelEnv, register_env, to_minigrid

register_env()

__all__ = ["BatchedMaze", "centred_view_size", "LevelEnv", "to_minigrid", "ENV_ID", "OBSERVATIONS", "REWARDS", "register_env"]
