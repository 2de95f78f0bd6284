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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable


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
