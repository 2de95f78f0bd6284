"""The Gymnasium id of one evo-ued level, registered by ``import evo_ued.envs``.

Gymnasium 1.x has no entry-point plugin loader (0.26-0.29's ``gymnasium.envs`` entry points are
gone), so registration is an import side effect, as MiniGrid's: ``gymnasium.make("evo_ued.envs:EvoUED-Level-v0",
level="SixteenRooms")`` works right after ``import gymnasium``, in any import order, because Gymnasium
imports the module named before the colon. ``import evo_ued`` alone does not import Gymnasium (it
would slow every CLI start). The entry point is a string: MiniGrid loads only on ``make``.
"""

from __future__ import annotations

ENV_ID = "EvoUED-Level-v0"


def register_env() -> None:
    """Register ``EvoUED-Level-v0`` with Gymnasium (idempotent): ``gymnasium.make(ENV_ID, level=...)``."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="evo_ued.envs.minigrid_adapter:LevelEnv")
