"""The ACCEL paper's published zero-shot numbers (Parker-Holder et al. 2022, appendix A.3), read from
the package's data file ``paper_tables.json``, where they are typed in as printed.

- ``TABLE3``: MiniGrid mazes, solved rate after 20k student updates (30k for the learned generators),
  mean and standard error over 5 seeds, 100 episodes per maze; the baselines on the 0-60-block
  generator (the paper's dagger), the paper's method from empty rooms (double dagger).
- ``TABLE2``: the lava setting, same statistics. The baselines without a learned generator appear
  twice: on the Binomial generator (20 placements, each lava or empty; the paper's dagger) and on the
  uniform count 0-20 (double dagger).

Our copy of Table 3 has a second column of the paper's method, also marked as starting from empty
rooms (mean 0.90): it is kept in ``TABLE3_SECOND_ACCEL`` and not compared against, since nothing
says which of our runs it describes. Rows are keyed by our held-out names
(:mod:`evo_ued.levels.heldout`); ``MEAN`` is the paper's mean over its 12 mazes (Table 3 only:
Table 2 prints no mean). Which of our runs a column describes is data too (the file's ``match``):
the run's algorithm tag and generator, so this module names no method.
"""

from __future__ import annotations

import json
from importlib import resources

MEAN = "mean"

_DATA = json.loads(resources.files("evo_ued.data").joinpath("paper_tables.json").read_text(encoding="utf-8"))
PAPER_METHOD: str = _DATA["method"]
"""The paper's own method: the baseline of the report's probability of improvement."""


def _columns(table: dict) -> dict[str, dict[str, tuple[float, float]]]:
    """column -> row -> (mean, se)."""
    return {c: {r: (float(m), float(se)) for r, (m, se) in zip(table["rows"], cells)}
            for c, cells in table["columns"].items()}


TABLE3: dict[str, dict[str, tuple[float, float]]] = _columns(_DATA["maze"])
TABLE3_MAZES: tuple[str, ...] = tuple(r for r in _DATA["maze"]["rows"] if r != MEAN)
TABLE3_SECOND_ACCEL = {r: (float(m), float(se)) for r, (m, se) in zip(_DATA["maze"]["rows"], _DATA["maze"]["second_accel"])}
TABLE2: dict[str, dict[str, tuple[float, float]]] = _columns(_DATA["lava"])
TABLE2_SETS: tuple[str, ...] = tuple(_DATA["lava"]["rows"])
# What each column trained on, as the tables' footnotes say: (table, column) -> text.
DESCRIPTIONS = {(_DATA[s]["table"], c): text for s in ("maze", "lava") for c, text in _DATA[s]["notes"].items()}
# (method, generator) -> the paper's column; generator None: any generator.
_MATCH = {s: {(m, g): c for m, g, c in _DATA[s]["match"]} for s in ("maze", "lava")}
SETTINGS = {"maze": ("Table 3", TABLE3, TABLE3_MAZES, _MATCH["maze"]),
            "lava": ("Table 2", TABLE2, TABLE2_SETS, _MATCH["lava"])}
PLR_COLUMNS: dict[str, tuple[str, ...]] = {s: tuple(_DATA[s]["plr"]) for s in ("maze", "lava")}
"""The paper's PLR column(s) per setting, the first one we ran first: what Welch's test compares against."""


def setting_of(maze: str) -> str:
    """``lava`` for one of Table 2's sets, else ``maze``."""
    return "lava" if maze in TABLE2_SETS else "maze"


def column(setting: str, method: str, generator: str) -> str | None:
    """The paper's column for ``method`` trained on ``generator`` levels, or None where the paper has
    no matching column (e.g. PLR without the robust variant, or the paper's method on another generator)."""
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; allowed: {', '.join(SETTINGS)}")
    cols = SETTINGS[setting][3]
    return cols.get((method, generator)) or cols.get((method, None))


def published(setting: str, col: str, row: str) -> tuple[float, float] | None:
    """(mean, se) of ``row`` (a held-out name or MEAN) in the paper's ``col``, or None."""
    return SETTINGS[setting][1].get(col, {}).get(row)
