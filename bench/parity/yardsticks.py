"""Which cheap measure ranks runs as held-out transfer does: every training-time yardstick of the parity
bench's evo-ued runs against the run's final transfer (the held-out mazes, 100 episodes each, that the
training-time evaluation does not play: 11 of the 14).

    python bench/parity/yardsticks.py OUT_DIR [--bin 100] [--csv docs/yardsticks.csv]

A yardstick is one measure (``solved`` per episode, ``levels_solved`` and ``first_solved`` per level,
``return``) on one chapter of levels (``replay``: what ACCEL trained on; ``edited``: its children;
``new``: fresh generator levels, which every method plays), read as the mean over the last ``--bin``
gradient updates of the run, or the training-time held-out evaluation (``eval``: SixteenRooms, Labyrinth,
Maze, few episodes) at its last step. Each run (each seed of each variant) is one point. The table gives
Spearman's rank correlation with transfer over the ACCEL runs and over every run (DR included, for the
yardsticks DR has), with the number of runs and a permutation p-value. It is a ranking over the
variants measured at one budget, so it says which yardstick to read at this budget, not at 20k updates.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import binned, label, load  # noqa: E402  (the bench's own loader, beside this file)

MEASURES = ("solved", "levels_solved", "first_solved", "return")
CHAPTERS = ("replay", "edited", "new")
PERMUTATIONS = 20_000


def points(runs: dict, width: int) -> list[dict]:
    """One row per evo-ued run: its group, seed, transfer and every yardstick it has."""
    out = []
    for key, seeds in sorted(runs.items()):
        if key[0] != "evo":
            continue
        for seed, run in sorted(seeds.items()):
            if not run["finals"]:
                continue
            # Transfer on the mazes the training-time evaluation does not play, so that no yardstick
            # shares a maze with it.
            seen = {e["maze"] for e in run["evals"]}
            rest = [f["solved_rate"] for f in run["finals"] if f["maze"] not in seen]
            row = {"group": label(key), "algo": key[1], "seed": seed, "transfer": float(np.mean(rest)),
                   "mazes": len(rest)}
            for chapter in CHAPTERS:
                for measure in MEASURES:
                    bins = binned(run, chapter, measure, width)
                    if bins:
                        row[f"{chapter}/{measure}"] = bins[max(bins)]
            if run["evals"]:
                last = max(e["updates"] for e in run["evals"])
                row["eval/solved"] = float(np.mean([e["solved_rate"] for e in run["evals"] if e["updates"] == last]))
            out.append(row)
    return out


def spearman(x: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """Spearman's rho (ties ranked by their mean) and the two-sided permutation p-value."""
    from scipy.stats import rankdata

    rx, ry = rankdata(x), rankdata(y)
    if np.ptp(rx) == 0 or np.ptp(ry) == 0:
        return math.nan, math.nan
    rho = float(np.corrcoef(rx, ry)[0, 1])
    # Pearson on ranks for every permutation at once: the rank vectors' means and norms do not change.
    cx, cy = rx - rx.mean(), ry - ry.mean()
    shuffled = rng.permuted(np.tile(cy, (PERMUTATIONS, 1)), axis=1)
    perms = shuffled @ cx / (np.linalg.norm(cx) * np.linalg.norm(cy))
    return rho, float((np.sum(np.abs(perms) >= abs(rho) - 1e-12) + 1) / (PERMUTATIONS + 1))


def table(rows: list[dict], seed: int = 0) -> list[dict]:
    """Per yardstick: rho, p and n over the ACCEL runs, and over every run that has it."""
    rng = np.random.default_rng(seed)
    names = sorted({k for r in rows for k in r if "/" in k})
    out = []
    for name in names:
        entry = {"yardstick": name}
        for scope, keep in (("accel", lambda r: r["algo"] == "accel"), ("all", lambda r: True)):
            have = [r for r in rows if keep(r) and name in r and np.isfinite(r[name])]
            rho, p = (spearman(np.array([r[name] for r in have]), np.array([r["transfer"] for r in have]), rng)
                      if len(have) >= 4 else (math.nan, math.nan))
            entry.update({f"{scope}_rho": rho, f"{scope}_p": p, f"{scope}_n": len(have)})
        out.append(entry)
    return sorted(out, key=lambda e: -abs(e["accel_rho"]) if np.isfinite(e["accel_rho"]) else 0.0)


def _fmt(v: float, digits: int = 2) -> str:
    return "-" if not np.isfinite(v) else f"{v:+.{digits}f}" if digits == 2 else f"{v:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the parity bench's output folder (evo-*.csv)")
    ap.add_argument("--bin", type=int, default=100, help="read each yardstick over the run's last BIN updates")
    ap.add_argument("--csv", type=Path, help="write the per-run points here")
    args = ap.parse_args()
    if not args.out.is_dir():
        sys.exit(f"yardsticks.py: {args.out} is not a folder (the parity bench's OUT_DIR)")
    rows = points(load(args.out), args.bin)
    if len(rows) < 4:
        sys.exit(f"yardsticks.py: {len(rows)} evo-ued runs with a final transfer in {args.out}; at least 4 are needed")
    mazes = sorted({r["mazes"] for r in rows})
    print(f"{len(rows)} runs; transfer = mean solved rate at the end over the {'/'.join(map(str, mazes))} held-out "
          "mazes the training-time evaluation does not play\n")
    print("| run | seed | transfer | replay levels_solved | replay first_solved | new first_solved | eval solved |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        cells = [r.get(k, math.nan) for k in ("replay/levels_solved", "replay/first_solved", "new/first_solved",
                                             "eval/solved")]
        print(f"| {r['group']} | {r['seed']} | {r['transfer']:.3f} | " + " | ".join(_fmt(c, 3) for c in cells) + " |")
    print("\n| yardstick | ACCEL: Spearman rho | p | runs | all runs: rho | p | runs |")
    print("|---|---|---|---|---|---|---|")
    for e in table(rows):
        print(f"| {e['yardstick']} | {_fmt(e['accel_rho'])} | {_fmt(e['accel_p'], 3)} | {e['accel_n']} | "
              f"{_fmt(e['all_rho'])} | {_fmt(e['all_p'], 3)} | {e['all_n']} |")
    if args.csv:
        keys = ["group", "algo", "seed", "transfer", "mazes", *sorted({k for r in rows for k in r if "/" in k})]
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with args.csv.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
        print(f"\nwrote {args.csv}", file=sys.stderr)


if __name__ == "__main__":
    main()
