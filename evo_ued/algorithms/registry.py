"""Which algorithm a configuration runs: the built-ins by name, a user's ``module:Class`` like every
other plugin. Everything above this layer (`run`, the dry run, sweeps, reports) builds and talks to
an algorithm only through :mod:`evo_ued.algorithms.contract`'s contract."""

from __future__ import annotations

from typing import Any

from evo_ued.algorithms.contract import Algorithm, Description, settings
from evo_ued.algorithms.loop import Loop
from evo_ued.algorithms.paired import PairedLoop
from evo_ued.common.plugins import Registry
from evo_ued.config import RunConfig

ALGORITHMS = Registry("algorithm")
# The population loop (ACCEL, Robust PLR, PLR, DR: one loop switched by config) and the learned
# generators (PAIRED, Minimax: the loop of an adversary and its students).
ALGORITHMS.register("population")(Loop)
ALGORITHMS.register("learned_generator")(PairedLoop)


def algorithm_class(cfg: RunConfig, needs: tuple[str, ...] = ("display_name",)) -> type:
    """The class ``cfg`` runs: ``auto`` is the population loop, or the learned generator when
    ``cfg.adversary`` names one; otherwise ``cfg.algorithm`` (a name above or ``module:Class``), which
    must be a class with the methods in ``needs`` (naming a run needs only ``display_name``; training,
    :data:`CONTRACT`). ValueError, one line, otherwise."""
    if cfg.algorithm == "auto":
        return ALGORITHMS.get("population" if cfg.adversary == "none" else "learned_generator")
    cls = ALGORITHMS.get(cfg.algorithm)
    if not isinstance(cls, type):
        raise ValueError(f"algorithm {cfg.algorithm!r} is a {type(cls).__name__}, not a class; --algorithm names a "
                         "class meeting evo_ued/algorithms/contract.py (e.g. a subclass of evo_ued.algorithms.loop.Loop)")
    missing = [m for m in needs if not callable(getattr(cls, m, None))]
    if missing:
        raise ValueError(f"algorithm {cfg.algorithm!r} has no {', '.join(missing)}; an algorithm meets "
                         "evo_ued/algorithms/contract.py (e.g. a subclass of evo_ued.algorithms.loop.Loop)")
    return cls


# What run, the dry run and reports call on an algorithm's class and its instances (the contract's methods).
CLASS_METHODS = ("display_name", "dry_run")
INSTANCE_METHODS = ("cycle", "state_dict", "load_state_dict", "top_levels", "final_artifacts")
CONTRACT = CLASS_METHODS + INSTANCE_METHODS


def make_algorithm(cfg: RunConfig) -> Algorithm:
    return algorithm_class(cfg, CONTRACT)(cfg)


def algorithm_name(cfg: RunConfig) -> str:
    """The method's name in tags, the UI and reports (ACCEL, PLR-robust, PLR, DR, PAIRED, Minimax, ...)."""
    return algorithm_class(cfg).display_name(cfg)


def describe(cfg: RunConfig) -> Description:
    """What a run of ``cfg`` is (the contract's optional ``describe``; without one, only its name)."""
    cls = algorithm_class(cfg)
    own = getattr(cls, "describe", None)
    return own(cfg) if callable(own) else Description(cls.display_name(cfg))


def algorithm_settings(cfg: RunConfig) -> Any:
    """The algorithm's own settings (its ``Settings`` dataclass) for ``cfg``'s ``algo`` values, checked;
    None for an algorithm that declares none (and ConfigError if ``cfg`` sets some)."""
    return settings(algorithm_class(cfg), cfg.algo)
