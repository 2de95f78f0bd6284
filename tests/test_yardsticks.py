"""bench/parity/yardsticks.py: which training-time measure ranks runs as transfer does."""

import csv
from pathlib import Path

import numpy as np
import pytest
from conftest import bench_module

FIELDS = ["kind", "updates", "perf/cycle_seconds", "student/replay_solved", "student/replay_levels_solved",
          "student/replay_first_solved", "student/replay_return", "student/new_solved", "student/new_levels_solved",
          "student/new_first_solved", "student/new_return", "levels/replay/walls", "levels/new/walls",
          "maze", "solved_rate", "episodes"]


@pytest.fixture(scope="module")
def yardsticks():
    return bench_module("parity/yardsticks.py")


def _run(path: Path, transfer: float, new_first: float, replay_solved: float | None) -> None:
    """An evo_run.py CSV: 200 updates of new cycles, each followed by a replay cycle unless
    ``replay_solved`` is None (DR), one eval, 14 final mazes."""
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for u in range(1, 201):
            early = u <= 100  # the first bin reads the opposite way: only the last bin may count
            w.writerow({"kind": "new", "updates": u, "perf/cycle_seconds": 1.0,
                        "student/new_solved": 0.5, "student/new_levels_solved": 0.5,
                        "student/new_first_solved": 1 - new_first if early else new_first, "student/new_return": 0.4})
            if replay_solved is None:
                continue
            w.writerow({"kind": "replay", "updates": u, "perf/cycle_seconds": 1.0,
                        "student/replay_solved": 1 - replay_solved if early else replay_solved,
                        "student/replay_levels_solved": 0.5, "student/replay_first_solved": 0.5,
                        "student/replay_return": 0.4})
        w.writerow({"kind": "eval", "updates": 200, "maze": "M0", "solved_rate": transfer})
        for i in range(14):
            w.writerow({"kind": "final", "updates": 200, "maze": f"M{i}", "solved_rate": transfer + (i - 6.5) * 1e-3,
                        "episodes": 100})


def test_rank_correlation_with_transfer_by_hand(yardsticks, tmp_path):
    # Five ACCEL runs: fresh-level first-episode solving rises with transfer, replay solving falls.
    transfer = [0.02, 0.05, 0.03, 0.09, 0.07]
    for seed, t in enumerate(transfer):
        _run(tmp_path / f"evo-accel-s{seed}.csv", t, new_first=10 * t, replay_solved=1 - 10 * t)
    _run(tmp_path / "evo-dr-s0.csv", 0.04, new_first=0.1, replay_solved=None)
    rows = yardsticks.points(yardsticks.load(tmp_path), 100)
    assert len(rows) == 6
    accel = [r for r in rows if r["algo"] == "accel"]
    # The mean over the 13 final mazes the evaluation did not play (M0 is its SixteenRooms here).
    assert [r["transfer"] for r in accel] == pytest.approx([t + 0.5e-3 for t in transfer])
    assert {r["mazes"] for r in rows} == {13}
    assert [r["new/first_solved"] for r in accel] == pytest.approx([10 * t for t in transfer])  # last bin only
    by = {e["yardstick"]: e for e in yardsticks.table(rows)}
    assert by["new/first_solved"]["accel_rho"] == pytest.approx(1.0)
    assert by["replay/solved"]["accel_rho"] == pytest.approx(-1.0)
    assert by["new/solved"]["accel_rho"] != by["new/solved"]["accel_rho"]  # constant: no correlation (nan)
    # Over every run, the DR point (transfer 0.04, new/first_solved 0.1) drops rho from 1.
    from scipy.stats import spearmanr

    xs = [r["new/first_solved"] for r in rows]
    ys = [r["transfer"] for r in rows]
    assert by["new/first_solved"]["all_rho"] == pytest.approx(spearmanr(xs, ys).statistic)
    assert by["new/first_solved"]["all_n"] == 6 and by["replay/solved"]["all_n"] == 5
    # With 5 points a perfect ranking has permutation p = 2/120 (either direction).
    assert by["new/first_solved"]["accel_p"] == pytest.approx(2 / 120, abs=0.005)


def test_spearman_p_value_is_large_without_association(yardsticks):
    rng = np.random.default_rng(1)
    x = rng.normal(size=30)
    rho, p = yardsticks.spearman(x, rng.normal(size=30), np.random.default_rng(0))
    assert abs(rho) < 0.4 and p > 0.05
