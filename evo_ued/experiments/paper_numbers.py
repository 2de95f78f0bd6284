"""The ACCEL paper's published zero-shot numbers (Parker-Holder et al. 2022, appendix A.3), typed in.

- ``TABLE3``: MiniGrid mazes, solved rate after 20k student updates (PAIRED, Minimax: 30k), mean and
  standard error over 5 seeds, 100 episodes per maze. Columns: PAIRED, Minimax, DR and PLR (robust)
  on the 0-60-block generator (the paper's dagger), ACCEL from empty rooms (double dagger).
- ``TABLE2``: the lava setting, same statistics. DR and PLR appear twice: on the Binomial generator
  (20 placements, each lava or empty; the paper's dagger) and on the uniform count 0-20 (double dagger).

Our copy of Table 3 has a second ACCEL column, also marked as starting from empty rooms (mean 0.90):
it is kept in ``TABLE3_SECOND_ACCEL`` and not compared against, since nothing says which of our runs
it describes. Rows are keyed by our held-out names (:mod:`evo_ued.levels.heldout`); ``MEAN`` is the paper's
mean over its 12 mazes (Table 3 only: Table 2 prints no mean).
"""

from __future__ import annotations

MEAN = "mean"

# Table 3's rows, in its order, as our held-out names (16Rooms = SixteenRooms, PerfectMaze (M) = PerfectMazeMedium).
TABLE3_MAZES = ("SixteenRooms", "SixteenRooms2", "SimpleCrossingS11N5", "FourRooms", "SmallCorridor",
                "LargeCorridor", "Labyrinth", "Labyrinth2", "Maze", "Maze2", "Maze3", "PerfectMazeMedium")
TABLE2_SETS = ("LavaEmpty", "Lava10Tiles", "Lava20Tiles", "LavaCrossingS9N1")


def _columns(rows: tuple[str, ...], cols: tuple[str, ...], cells: list[list[tuple[float, float]]]
             ) -> dict[str, dict[str, tuple[float, float]]]:
    """column -> row -> (mean, se), from the table typed row by row as printed."""
    return {c: {r: cells[i][j] for i, r in enumerate(rows)} for j, c in enumerate(cols)}


_T3_COLS = ("PAIRED", "Minimax", "DR", "PLR-robust", "ACCEL", "ACCEL 2nd column")
_T3 = _columns(TABLE3_MAZES + (MEAN,), _T3_COLS, [
    [(0.63, 0.14), (0.01, 0.01), (0.87, 0.06), (0.95, 0.03), (1.0, 0.0), (1.0, 0.0)],       # 16Rooms
    [(0.53, 0.15), (0.0, 0.0), (0.53, 0.18), (0.49, 0.17), (0.62, 0.22), (0.92, 0.06)],      # 16Rooms2
    [(0.55, 0.11), (0.11, 0.04), (0.57, 0.15), (0.87, 0.05), (0.92, 0.08), (0.84, 0.16)],    # SimpleCrossing
    [(0.46, 0.06), (0.14, 0.03), (0.77, 0.1), (0.64, 0.04), (0.9, 0.08), (0.72, 0.07)],      # FourRooms
    [(0.37, 0.09), (0.14, 0.09), (1.0, 0.0), (0.89, 0.05), (0.88, 0.11), (1.0, 0.0)],        # SmallCorridor
    [(0.27, 0.08), (0.14, 0.09), (0.64, 0.05), (0.79, 0.13), (0.94, 0.05), (1.0, 0.0)],      # LargeCorridor
    [(0.45, 0.14), (0.0, 0.0), (0.45, 0.23), (0.55, 0.23), (0.97, 0.03), (0.86, 0.14)],      # Labyrinth
    [(0.38, 0.12), (0.0, 0.0), (0.54, 0.18), (0.66, 0.18), (1.0, 0.01), (1.0, 0.0)],         # Labyrinth2
    [(0.02, 0.01), (0.0, 0.0), (0.43, 0.23), (0.54, 0.19), (0.52, 0.26), (0.72, 0.24)],      # Maze
    [(0.37, 0.13), (0.0, 0.0), (0.49, 0.16), (0.74, 0.13), (0.93, 0.04), (1.0, 0.0)],        # Maze2
    [(0.3, 0.12), (0.0, 0.0), (0.69, 0.19), (0.75, 0.12), (0.94, 0.06), (0.8, 0.1)],         # Maze3
    [(0.32, 0.06), (0.01, 0.0), (0.45, 0.1), (0.62, 0.09), (0.88, 0.12), (0.93, 0.07)],      # PerfectMaze (M)
    [(0.39, 0.03), (0.05, 0.01), (0.62, 0.05), (0.71, 0.04), (0.88, 0.04), (0.9, 0.03)],     # Mean
])
TABLE3_SECOND_ACCEL = _T3.pop("ACCEL 2nd column")
TABLE3: dict[str, dict[str, tuple[float, float]]] = _T3

_T2_COLS = ("PAIRED", "Minimax", "DR binomial", "PLR binomial", "DR uniform", "PLR uniform", "ACCEL")
TABLE2: dict[str, dict[str, tuple[float, float]]] = _columns(TABLE2_SETS, _T2_COLS, [
    [(0.77, 0.03), (0.76, 0.02), (0.81, 0.03), (0.97, 0.03), (0.89, 0.05), (0.96, 0.04), (1.0, 0.0)],     # Empty
    [(0.12, 0.03), (0.05, 0.01), (0.12, 0.02), (0.35, 0.18), (0.33, 0.15), (0.3, 0.05), (0.49, 0.07)],    # 10 Tiles
    [(0.06, 0.01), (0.11, 0.04), (0.06, 0.01), (0.15, 0.09), (0.23, 0.12), (0.25, 0.06), (0.35, 0.08)],   # 20 Tiles
    [(0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.01, 0.01), (0.05, 0.05), (0.01, 0.0), (0.05, 0.04)],  # LavaCrossing S9N1
])

# (setting, method, generator) -> the paper's column; generator None: any generator.
_MAZE_COLUMNS = {("PAIRED", None): "PAIRED", ("Minimax", None): "Minimax", ("DR", "dr"): "DR",
                 ("PLR-robust", "dr"): "PLR-robust", ("ACCEL", "empty"): "ACCEL"}
_LAVA_COLUMNS = {("PAIRED", None): "PAIRED", ("Minimax", None): "Minimax", ("DR", "lava_binomial"): "DR binomial",
                 ("DR", "lava_uniform"): "DR uniform", ("PLR-robust", "lava_binomial"): "PLR binomial",
                 ("PLR-robust", "lava_uniform"): "PLR uniform", ("ACCEL", "lava_empty"): "ACCEL"}
# What each column trained on, as the tables' footnotes say.
DESCRIPTIONS = {("Table 3", "PAIRED"): "30k updates", ("Table 3", "Minimax"): "30k updates",
                ("Table 3", "DR"): "0-60 blocks", ("Table 3", "PLR-robust"): "0-60 blocks",
                ("Table 3", "ACCEL"): "from empty rooms",
                ("Table 2", "DR binomial"): "20 Binomial lava placements",
                ("Table 2", "PLR binomial"): "20 Binomial lava placements",
                ("Table 2", "DR uniform"): "0-20 lava tiles", ("Table 2", "PLR uniform"): "0-20 lava tiles",
                ("Table 2", "ACCEL"): "from empty rooms"}
SETTINGS = {"maze": ("Table 3", TABLE3, TABLE3_MAZES, _MAZE_COLUMNS),
            "lava": ("Table 2", TABLE2, TABLE2_SETS, _LAVA_COLUMNS)}


def setting_of(maze: str) -> str:
    """``lava`` for one of Table 2's sets, else ``maze``."""
    return "lava" if maze in TABLE2_SETS else "maze"


def column(setting: str, method: str, generator: str) -> str | None:
    """The paper's column for ``method`` trained on ``generator`` levels, or None where the paper has
    no matching column (e.g. PLR without the robust variant, or ACCEL on another generator)."""
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; allowed: {', '.join(SETTINGS)}")
    cols = SETTINGS[setting][3]
    return cols.get((method, generator)) or cols.get((method, None))


def published(setting: str, col: str, row: str) -> tuple[float, float] | None:
    """(mean, se) of ``row`` (a held-out name or MEAN) in the paper's ``col``, or None."""
    return SETTINGS[setting][1].get(col, {}).get(row)
