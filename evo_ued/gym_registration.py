"""The Gymnasium id of one evo-ued level, registered on ``import evo_ued`` without importing MiniGrid.

Gymnasium 1.x has no entry-point plugin loader (0.26-0.29's ``gymnasium.envs`` entry points are
gone), so registration is an import side effect, as MiniGrid's: ``gymnasium.make("evo_ued:EvoUED-Level-v0",
level="SixteenRooms")`` works right after ``import gymnasium``, because Gymnasium imports the module
named before the colon. The entry point is a string, so MiniGrid and numba load only on ``make``.
"""

from __future__ import annotations

ENV_ID = "EvoUED-Level-v0"


def register_env() -> None:
    """Register ``EvoUED-Level-v0`` with Gymnasium (idempotent): ``gymnasium.make(ENV_ID, level=...)``."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="evo_ued.envs.minigrid_adapter:LevelEnv")
