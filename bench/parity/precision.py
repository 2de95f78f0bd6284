"""Learning equivalence of two evo-ued variants, seed by seed: bf16 against fp32 (docs/precision.md).

    python bench/parity/precision.py OUT_DIR [--kept docs/precision-runs.json] [--algo accel]
                                     [--a bf16] [--b fp32] [--bin 100]

Reads evo_run.py's CSVs in OUT_DIR (``evo-<algo>-<variant>-s<seed>.csv``) and the kept runs of
compare.py ``--keep``. It prints three Markdown tables, each with both variants' mean over seeds
[min, max] (seeds) and the exact two-sided permutation p-value of the difference in means
(pool.py's, every split of the pooled seeds):
- the training measures per bin (replayed and edited levels);
- the training-time held-out evaluation (the mean over its mazes);
- the final transfer (the mean solved rate over every maze of the final evaluation), with its
  difference.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import binned, load  # noqa: E402  (the bench's own modules, beside this file)
from pool import permutation_p  # noqa: E402

MEASURES = (("replay", "levels_solved"), ("replay", "first_solved"), ("replay", "solved"), ("replay", "return"),
            ("edited", "levels_solved"), ("edited", "first_solved"), ("edited", "solved"), ("edited", "return"))


def cell(values: list[float]) -> str:
    if not values:
        return ""
    return f"{np.mean(values):.3f} [{min(values):.2f}, {max(values):.2f}] ({len(values)})"


def compare_row(name: str, a: list[float], b: list[float]) -> str:
    p = permutation_p(a, b) if a and b else float("nan")
    return f"| {name} | {cell(a)} | {cell(b)} | {np.mean(a) - np.mean(b):+.3f} | {p:.3f} |"


def held_out(run: dict) -> dict[int, float]:
    """updates -> the mean solved rate over the mazes of the training-time evaluation."""
    by: dict[int, list[float]] = {}
    for e in run.get("evals", []):
        by.setdefault(int(e["updates"]), []).append(float(e["solved_rate"]))
    return {u: float(np.mean(v)) for u, v in sorted(by.items())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--kept", type=Path, default=None)
    ap.add_argument("--algo", default="accel")
    ap.add_argument("--a", default="bf16", help="the variant tested (default bf16)")
    ap.add_argument("--b", default="fp32", help="the baseline variant (default fp32)")
    ap.add_argument("--bin", type=int, default=100)
    args = ap.parse_args()
    runs = load(args.out, args.kept)
    ga, gb = runs.get(("evo", args.algo, args.a), {}), runs.get(("evo", args.algo, args.b), {})
    if not ga or not gb:
        sys.exit(f"precision.py: need runs of both evo-{args.algo}-{args.a} and evo-{args.algo}-{args.b}; "
                 f"found seeds {sorted(ga)} and {sorted(gb)}")
    head = f"| | {args.a} | {args.b} | {args.a} - {args.b} | p |\n|---|---|---|---|---|"
    print(f"### {args.algo}: training measures, mean over seeds per {args.bin} updates [min, max] (seeds)\n")
    print(head)
    for chapter, measure in MEASURES:
        per_a = [binned(r, chapter, measure, args.bin) for r in ga.values()]
        per_b = [binned(r, chapter, measure, args.bin) for r in gb.values()]
        for b in sorted(set().union(*per_a, *per_b)):
            a_vals = [x[b] for x in per_a if b in x and np.isfinite(x[b])]
            b_vals = [x[b] for x in per_b if b in x and np.isfinite(x[b])]
            if a_vals and b_vals:
                print(compare_row(f"{chapter} {measure}, updates {b * args.bin + 1}-{(b + 1) * args.bin}",
                                  a_vals, b_vals))
    print("\n### training-time held-out evaluation (mean over its mazes)\n")
    print(head)
    ha, hb = [held_out(r) for r in ga.values()], [held_out(r) for r in gb.values()]
    for u in sorted(set().union(*ha, *hb)):
        print(compare_row(f"update {u}", [h[u] for h in ha if u in h], [h[u] for h in hb if u in h]))
    print("\n### transfer after the last update (mean solved rate over the final evaluation's mazes)\n")
    print(head)
    fa = [float(np.mean([f["solved_rate"] for f in r["finals"]])) for r in ga.values() if r.get("finals")]
    fb = [float(np.mean([f["solved_rate"] for f in r["finals"]])) for r in gb.values() if r.get("finals")]
    print(compare_row("all mazes", fa, fb))


if __name__ == "__main__":
    main()
