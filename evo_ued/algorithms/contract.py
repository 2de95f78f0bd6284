"""The contract every UED algorithm meets, so that `run`, the dry run, sweeps and reports talk to any of
them alike: the population loop (ACCEL, PLR, DR), the learned generators (PAIRED, Minimax) and a
user's ``module:Class``.

An algorithm is built from a valid :class:`evo_ued.config.RunConfig` and has:

- ``cycle() -> CycleStats``: one generation, at most one student update;
- ``updates``, ``cycles``, ``env_steps``: its counters; ``student``: the network being trained;
- ``state_dict()`` / ``load_state_dict(state)``: everything needed to continue bit for bit;
- ``top_levels(k)``: its k best levels (individuals with a fitness), for the image grids;
- ``final_artifacts() -> dict[str, str]``: the files a finished run stores (artifact path -> text);
- ``population`` and ``logbook``: its level population and DEAP logbook, or None without one;
- the class methods ``display_name(cfg)`` (the method's name in tags, the UI and reports) and
  ``dry_run(cfg)`` (call every plugin the configuration names on a tiny batch, so a broken one fails
  before any run exists).

Optional, with a default when absent:

- the class method ``describe(cfg) -> Description``: what a run of it is, for the run's tags, banner,
  progress and level images (default: its name and nothing more);
- the class attribute ``Settings``: a dataclass of the algorithm's own settings, which become
  ``--algo.NAME`` flags, an ``[algo]`` TOML table and ``algo.NAME`` params (read them with
  :func:`settings`).

An algorithm that cannot go on raises :class:`AlgorithmError` (one line): the run ends FAILED with it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from evo_ued.config import ConfigError, coerce_value


class AlgorithmError(RuntimeError):
    """The algorithm can make no progress; the message is one line naming the cause and a way out."""


@dataclass(frozen=True)
class Description:
    """What a run of an algorithm is, in the words of the run's tags, banner, progress and images."""

    name: str
    fitness: str = ""               # what scores its levels (a --fitness name); "" when --fitness is not read
    generator: str = ""             # what makes its new levels (a --generator name); "" when --generator is not read
    editor: str = ""                # what edits its levels (an --editor name); "" when it edits none
    operators: str = ""             # the operators its editor draws from; "" when it draws none
    warmup_levels: int | None = None  # levels it gathers before its first update (the progress shows the count)
    warmup_note: str = ""           # the banner's line on that wait, when there is one
    top_levels: str = "its {n} top levels"  # what top_levels(n) shows, as the level images' caption says it
    score: str = ""                 # the number ranking those levels: a fitness name, or "adversary"


@dataclass
class CycleStats:
    kind: str                      # "new", "replay" (the population loop) or "generated" (learned generators)
    trained: bool
    metrics: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Algorithm(Protocol):
    updates: int
    cycles: int
    env_steps: int
    student: Any
    population: Any
    logbook: Any

    def cycle(self) -> CycleStats: ...
    def state_dict(self) -> dict: ...
    def load_state_dict(self, state: dict) -> None: ...
    def top_levels(self, k: int) -> list: ...
    def final_artifacts(self) -> dict[str, str]: ...

    # Called on the class before any instance exists: the run's tags and banner, the preflight.
    @classmethod
    def display_name(cls, cfg: Any) -> str: ...
    @classmethod
    def dry_run(cls, cfg: Any) -> None: ...


def settings(cls: type, values: Mapping[str, Any]) -> Any:
    """``cls.Settings`` (a dataclass) from ``values`` (the run's ``algo`` section: what the flags, the
    TOML file or the API set), every other field at its default; ConfigError, one line, for a key the
    algorithm does not declare or a value of the wrong type. None for an algorithm without Settings."""
    declared = getattr(cls, "Settings", None)
    if declared is None:
        if values:
            raise ConfigError(f"unknown config key 'algo.{sorted(values)[0]}': algorithm {cls.__name__} declares "
                              "no settings of its own (a class attribute Settings, a dataclass)")
        return None
    if not dataclasses.is_dataclass(declared):
        raise ConfigError(f"algorithm {cls.__name__}'s Settings is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(declared)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"unknown config key 'algo.{unknown[0]}'; allowed: "
                          + (", ".join(f"algo.{n}" for n in fields) or f"none ({cls.__name__}.Settings is empty)"))
    defaults = declared()
    return dataclasses.replace(defaults, **{k: coerce_value(f"algo.{k}", getattr(defaults, k), v, "algo")
                                            for k, v in values.items()})
