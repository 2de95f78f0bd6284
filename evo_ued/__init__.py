"""evo-ued: Unsupervised Environment Design as evolutionary computation (ACCEL, Robust PLR, DR).

The notebook API (docs/api.md)::

    from evo_ued import make_config, train, load_metrics, evaluate_run, load_run, episode_gif

    cfg = make_config("dr", updates=3, num_envs=4, tracking_uri="sqlite:///runs/mlflow.db")
    result = train(cfg)
    df = load_metrics(result.run_id, tracking_uri=cfg.tracking_uri)

Names are imported on first use (PEP 562): ``import evo_ued`` and ``evo-ued --help`` stay fast and
load neither torch nor mlflow.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from evo_ued.common.version import __version__

# name -> the submodule that defines it
_EXPORTS = {
    "RunConfig": "config", "PPOConfig": "config.ppo", "ConfigError": "config", "PRESETS": "config",
    "preset_config": "config", "make_config": "api",
    "train": "api", "RunResult": "experiments.run",
    "evaluate_run": "api", "load_run": "api", "RunCheckpoint": "api", "load_metrics": "api",
    "list_runs": "api", "episode_gif": "api", "Episode": "experiments.episode",
    "Level": "levels.level", "LevelError": "levels.level", "CheckpointError": "common.errors",
}
__all__ = [  # spelled out (not list(_EXPORTS)) so that linters and IDEs read it; tests/test_api.py checks both agree
    "RunConfig", "PPOConfig", "ConfigError", "PRESETS", "preset_config", "make_config", "train", "RunResult",
    "evaluate_run", "load_run", "RunCheckpoint", "load_metrics", "list_runs", "episode_gif", "Episode",
    "Level", "LevelError", "CheckpointError", "__version__",
]

if TYPE_CHECKING:  # what type checkers and IDEs see; at run time __getattr__ imports on demand
    from evo_ued.api import (RunCheckpoint, episode_gif, evaluate_run, list_runs, load_metrics, load_run, make_config,
                             train)
    from evo_ued.common.errors import CheckpointError
    from evo_ued.config import PRESETS, ConfigError, RunConfig, preset_config
    from evo_ued.config.ppo import PPOConfig
    from evo_ued.experiments.episode import Episode
    from evo_ued.experiments.run import RunResult
    from evo_ued.levels.level import Level, LevelError


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'evo_ued' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
