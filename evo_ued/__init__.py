"""evo-ued: Unsupervised Environment Design as evolutionary computation (ACCEL, Robust PLR, DR)."""

from evo_ued.levels.level import Level, LevelError

__version__ = "0.1.0"
__all__ = ["Level", "LevelError", "__version__"]
