"""bench/parity/compare.py: kept runs (summarised per 10 updates) give the tables and figures the raw
files give, and pool with new seeds."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import bench_module

MEASURES = ("solved", "levels_solved", "first_solved", "return")


@pytest.fixture(scope="module")
def compare():
    return bench_module("parity/compare.py")


def _evo_csv(path: Path, seed: int, updates: int = 230) -> None:
    """An evo_run.py CSV of an ACCEL run: 40 new cycles without an update, then replay cycles
    (replayed and edited levels) with irregular values, some missing, one eval and two final mazes."""
    rng = np.random.default_rng(seed)
    fields = ["kind", "updates", "perf/cycle_seconds", "maze", "solved_rate", "episodes"]
    for ch in ("replay", "edited", "new"):
        fields += [f"student/{ch}_{m}" for m in MEASURES] + [f"levels/{ch}/walls", f"levels/{ch}/shortest_path"]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()

        def values(ch):
            out = {f"student/{ch}_{m}": rng.random() for m in MEASURES}
            out.update({f"levels/{ch}/walls": rng.integers(20, 30), f"levels/{ch}/shortest_path": rng.random() * 9})
            if rng.random() < 0.2:
                out[f"levels/{ch}/shortest_path"] = ""  # no solvable level in the rollout
            return out

        for _ in range(40):
            w.writerow({"kind": "new", "updates": 0, "perf/cycle_seconds": 1.0, **values("new")})
        for u in range(1, updates + 1):
            w.writerow({"kind": "replay", "updates": u, "perf/cycle_seconds": 2.0, **values("replay"), **values("edited")})
            if rng.random() < 0.25:
                w.writerow({"kind": "new", "updates": u, "perf/cycle_seconds": 1.0, **values("new")})
        w.writerow({"kind": "eval", "updates": updates, "maze": "Maze", "solved_rate": 0.25})
        for maze, rate in (("Maze", 0.1), ("Labyrinth", 0.3)):
            w.writerow({"kind": "final", "updates": updates, "maze": maze, "solved_rate": rate, "episodes": 100})


def test_kept_runs_bin_as_the_raw_runs_and_pool_with_new_seeds(compare, tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    for seed in (0, 1):
        _evo_csv(raw / f"evo-accel-full-s{seed}.csv", seed)
    runs = compare.load(raw)
    kept = tmp_path / "kept.json"
    compare.save_kept(runs, kept)
    assert kept.stat().st_size < 40_000  # tens of kB a run, small enough to commit
    # A later session has only seed 2's raw file, and the kept file of seeds 0 and 1.
    later = tmp_path / "later"
    later.mkdir()
    _evo_csv(later / "evo-accel-full-s2.csv", 2)
    pooled = compare.load(later, kept)
    group = ("evo", "accel", "full")
    assert sorted(pooled[group]) == [0, 1, 2]
    for seed in (0, 1):
        a, b = runs[group][seed], pooled[group][seed]
        for width in (50, 100):
            for chapter in ("replay", "edited", "new"):
                for m in compare.MEASURES:
                    want, got = compare.binned(a, chapter, m, width), compare.binned(b, chapter, m, width)
                    assert sorted(want) == sorted(got), (chapter, m, width)
                    assert [got[k] for k in sorted(got)] == pytest.approx([want[k] for k in sorted(want)], abs=1e-6)
        assert b["finals"] == a["finals"] and b["evals"] == a["evals"]
        assert b["s_per_update"] == pytest.approx(a["s_per_update"])
    # The table of the pooled runs has three seeds per bin, and its mean is the three seeds' mean.
    rows = compare.group_table(pooled, 100)
    row = next(r for r in rows if r["chapter"] == "replay" and r["measure"] == "solved" and r["bin_end"] == 200)
    per_seed = [compare.binned(pooled[group][s], "replay", "solved", 100)[1] for s in (0, 1, 2)]
    assert row["seeds"] == 3 and row["mean"] == pytest.approx(np.mean(per_seed))
    assert math.isclose(row["min"], min(per_seed)) and math.isclose(row["max"], max(per_seed))
    # A raw file wins over the kept run of the same seed.
    _evo_csv(later / "evo-accel-full-s0.csv", 7)
    assert compare.load(later, kept)[group][0]["rows"] != pooled[group][0]["rows"]


@pytest.fixture(scope="module")
def pool():
    return bench_module("parity/pool.py")


def test_permutation_p_by_hand(pool):
    # {1, 2} against {3, 4}: of the 6 splits of four values into two pairs, only this one and its
    # mirror differ by 2 in mean.
    assert pool.permutation_p([1.0, 2.0], [3.0, 4.0]) == pytest.approx(2 / 6)
    assert pool.permutation_p([1.0, 3.0], [2.0, 4.0]) == pytest.approx(4 / 6)  # |2 - 3| = 1: 4 splits reach 1
    assert pool.permutation_p([0.5, 0.5], [0.5, 0.5]) == 1.0


def test_tables_pool_per_seed_and_refuse_what_they_cannot_recover(pool, tmp_path):
    fields = ["side", "algo", "variant", "chapter", "measure", "bin_end", "seeds", "mean", "min", "max", "agree"]
    old = tmp_path / "old.csv"
    with old.open("w", newline="") as fh:  # a table from before the values column
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerow(dict(side="jaxued", algo="accel", variant="", chapter="replay", measure="levels_solved",
                        bin_end=400, seeds=2, mean=0.865, min=0.86, max=0.87, agree=""))
        w.writerow(dict(side="evo", algo="accel", variant="full", chapter="replay", measure="levels_solved",
                        bin_end=400, seeds=1, mean=0.70, min=0.70, max=0.70, agree=""))
    new = tmp_path / "new.csv"
    with new.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields + ["values"])
        w.writeheader()
        w.writerow(dict(side="jaxued", algo="accel", variant="", chapter="replay", measure="levels_solved",
                        bin_end=400, seeds=1, mean=0.80, min=0.80, max=0.80, agree="", values="0.8"))
        w.writerow(dict(side="evo", algo="accel", variant="full", chapter="replay", measure="levels_solved",
                        bin_end=400, seeds=3, mean=0.8, min=0.75, max=0.85, agree="", values="0.75;0.8;0.85"))
    rows = pool.pool(pool.read_tables([old, new]))
    evo = next(r for r in rows if r["side"] == "evo")
    jax = next(r for r in rows if r["side"] == "jaxued")
    assert jax["seeds"] == 3 and jax["mean"] == pytest.approx((0.86 + 0.87 + 0.80) / 3)
    assert evo["seeds"] == 4 and (evo["min"], evo["max"]) == (0.70, 0.85)
    assert evo["agree"] and evo["p"] == pytest.approx(pool.permutation_p([0.70, 0.75, 0.8, 0.85], [0.86, 0.87, 0.80]))
    bad = tmp_path / "bad.csv"
    with bad.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerow(dict(side="evo", algo="accel", variant="", chapter="replay", measure="solved",
                        bin_end=100, seeds=3, mean=0.5, min=0.4, max=0.6, agree=""))
    with pytest.raises(ValueError, match="3-seed row without a values column"):
        pool.read_tables([bad])


def test_pool_tests_against_another_variant_when_asked(pool):
    key = ("accel", "replay", "levels_solved", 400)
    pooled = {("evo", "accel", "fp32", *key[1:]): [0.5, 0.6], ("evo", "accel", "bf16", *key[1:]): [0.7, 0.8],
              ("jaxued", "accel", "", *key[1:]): [0.1, 0.2]}
    rows = {r["variant"]: r for r in pool.pool(pooled, ("evo", "fp32"))}
    assert "p" not in rows["fp32"] and "p" not in rows[""]          # the baseline and JaxUED: no test
    assert rows["bf16"]["p"] == pytest.approx(pool.permutation_p([0.7, 0.8], [0.5, 0.6]))
    assert not rows["bf16"]["agree"]
    default = {r["variant"]: r for r in pool.pool(pooled)}
    assert default["bf16"]["p"] == pytest.approx(pool.permutation_p([0.7, 0.8], [0.1, 0.2]))


def test_precision_compares_two_variants_seed_by_seed(tmp_path, capsys, monkeypatch, pool):
    precision = bench_module("parity/precision.py")
    compare = bench_module("parity/compare.py")
    for seed in (0, 1):
        _evo_csv(tmp_path / f"evo-accel-bf16-s{seed}.csv", seed)
        _evo_csv(tmp_path / f"evo-accel-fp32-s{seed}.csv", 10 + seed)
    monkeypatch.setattr("sys.argv", ["precision.py", str(tmp_path)])
    precision.main()
    out = capsys.readouterr().out
    runs = compare.load(tmp_path)
    finals = {v: [float(np.mean([f["solved_rate"] for f in r["finals"]])) for r in runs[("evo", "accel", v)].values()]
              for v in ("bf16", "fp32")}
    row = next(ln for ln in out.splitlines() if ln.startswith("| all mazes |"))
    assert row.endswith(f"| {np.mean(finals['bf16']) - np.mean(finals['fp32']):+.3f} | "
                        f"{pool.permutation_p(finals['bf16'], finals['fp32']):.3f} |")
    bins = [compare.binned(r, "replay", "levels_solved", 100)[0] for r in runs[("evo", "accel", "bf16")].values()]
    assert f"| replay levels_solved, updates 1-100 | {np.mean(bins):.3f} " in out
    monkeypatch.setattr("sys.argv", ["precision.py", str(tmp_path), "--a", "fp16"])
    with pytest.raises(SystemExit, match="need runs of both evo-accel-fp16 and evo-accel-fp32"):
        precision.main()
