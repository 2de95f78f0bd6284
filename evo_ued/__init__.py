"""evo-ued: Unsupervised Environment Design as evolutionary computation (ACCEL, Robust PLR, DR)."""

from .gym_registration import register_env
from .level import Level, LevelError

register_env()  # gymnasium.make("evo_ued:EvoUED-Level-v0", level="SixteenRooms") needs only this import

__version__ = "0.1.0"
__all__ = ["Level", "LevelError", "__version__"]
