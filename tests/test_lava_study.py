"""bench/lava_study.py: Table 2 and the figures are redrawn from the kept JSON alone.

The sample (tests/data/lava-study-sample.json) was kept by ``lava_study.py keep`` from six real
3-update runs (lava-accel, lava-plr and lava-dr at 4 envs x 32 steps, seeds 0 and 1, 5 episodes per
set): a pipeline sample, not a result."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import bench_module

SAMPLE = Path(__file__).parent / "data" / "lava-study-sample.json"


def test_table_and_figures_come_from_the_kept_runs_alone(tmp_path):
    study = bench_module("lava_study.py")
    from evo_ued.experiments.stats import mean_stderr, welch

    kept = json.loads(SAMPLE.read_text(encoding="utf-8"))
    md = study.table(kept, tmp_path, reps=20)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(study.FILES)
    runs = kept["runs"]
    by = {m: [r for r in runs if r["preset"] == m] for m in ("lava-accel", "lava-plr", "lava-dr")}
    # Our cell: mean ± s.e. over seeds, by hand from the JSON.
    for m, rs in by.items():
        mean, se = mean_stderr([r["final"]["Lava10Tiles"] for r in rs])
        assert f"{mean:.2f} ± {se:.2f}" in md
    # The paper's numbers beside ours: ACCEL's, PLR uniform's and DR binomial's columns of Table 2.
    assert "1.00 ± 0.00" in md and "0.30 ± 0.05" in md and "0.12 ± 0.02" in md
    # Welch's p against our PLR (lava-plr, the paper's PLR uniform column), in the CSV.
    rows = {(r["method"], r["row"]): r for r in csv.DictReader((tmp_path / "table2.csv").open(encoding="utf-8"))}
    for m in ("lava-accel", "lava-dr"):
        a = [r["final"]["LavaEmpty"] for r in by[m]]
        b = [r["final"]["LavaEmpty"] for r in by["lava-plr"]]
        want = welch(a, b)[2]
        got = rows[(m, "LavaEmpty")]["welch_p_vs_plr"]
        assert (got == "" and not math.isfinite(want)) or float(got) == pytest.approx(want, rel=1e-5)
    assert rows[("lava-plr", "LavaEmpty")]["welch_p_vs_plr"] == ""  # PLR is not tested against itself
    assert "against PLR, here lava-plr (Table 2 PLR uniform)" in md


def test_keep_helpers_bin_curves_and_count_edits():
    study = bench_module("lava_study.py")
    # Bins of 10 updates keyed by their last update; NaN (a cycle with no finished episode) skipped.
    assert study.binned({1: 1.0, 10: 3.0, 11: 5.0, 12: math.nan, 20: 7.0}, 10) == {10: 2.0, 20: 6.0}
    lineage = ("slot,uid,parent,generation,born,score\n0,1,,0,0,0.5\n1,2,1,1,3,0.25\n2,3,2,2,5,0.75\n"
               "3,4,,0,0,0.1\n4,5,,0,0,nan\n")
    assert study.buffer_by_edits(lineage, 5) == {0: pytest.approx(0.3), 5: 0.25, 10: 0.75}
    assert study.seeds("0-2,5") == [0, 1, 2, 5]
    with pytest.raises(SystemExit, match="not like 0-4"):
        study.seeds("a-b")


def test_plan_lists_every_column_and_seed_in_the_issue_order(capsys, tmp_path):
    study = bench_module("lava_study.py")
    study.main(["plan", "--seeds", "0-1", "--store", str(tmp_path)])
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("evo-ued run")]
    assert len(lines) == 2 * len(study.STUDY_ORDER)
    order = [ln.split("--preset ")[1].split()[0] for ln in lines[::2]]
    assert order[:4] == ["lava-accel", "lava-accel-random", "lava-plr", "lava-dr"]
    assert all(str(tmp_path) in ln and "--updates 1000" in ln for ln in lines)
    assert np.all(["keep --experiment lava-study" in ln for ln in lines])
