"""Pool parity tables from separate benches: each group's seeds from every table, per bin, and JaxUED
against each evo-ued group with an exact permutation test.

    python bench/parity/pool.py docs/parity-table.csv docs/parity-table-2.csv \\
        [--measure accel:replay:levels_solved] [--csv pooled.csv] [--figure pooled.png]
        [--baseline evo:fp32]

The tables are compare.py's ``--csv`` output. A row's per-seed values are its ``values`` column; a
table written before that column existed holds them only for groups of one or two seeds (the mean,
or min and max), and a larger group without it is refused. Each table must be a different set of
runs (different seeds): pooling the same run twice would count it twice.

Per evo-ued group and bin it prints the mean over every seed [min, max], the seeds, whether the range
overlaps JaxUED's pooled range (the two implementations' combined seed spread), and the two-sided
p-value of the difference in means under an exact permutation test (every split of the pooled seeds).
``--baseline SIDE:VARIANT`` tests against another group instead of JaxUED (e.g. ``evo:fp32``, the
bf16 equivalence runs of docs/precision.md).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import band  # noqa: E402  (the bench's own plot, beside this file)

Key = tuple[str, str, str, str, str, int]  # side, algo, variant, chapter, measure, bin_end


def seed_values(row: dict) -> list[float]:
    """The per-seed values a table row holds (see the module docstring)."""
    if row.get("values"):
        return [float(v) for v in row["values"].split(";")]
    n = int(row["seeds"])
    if n == 1:
        return [float(row["mean"])]
    if n == 2:
        return [float(row["min"]), float(row["max"])]
    raise ValueError(f"a {n}-seed row without a values column cannot be pooled: {row['side']} {row['algo']} "
                     f"{row['variant']} {row['chapter']} {row['measure']} {row['bin_end']}")


def read_tables(paths: list[Path]) -> dict[Key, list[float]]:
    pooled: dict[Key, list[float]] = defaultdict(list)
    for path in paths:
        with path.open() as fh:
            for row in csv.DictReader(fh):
                key = (row["side"], row["algo"], row["variant"], row["chapter"], row["measure"], int(row["bin_end"]))
                pooled[key].extend(seed_values(row))
    return pooled


def permutation_p(a: list[float], b: list[float]) -> float:
    """Two-sided exact permutation p-value of mean(a) - mean(b): the share of all splits of the pooled
    values into groups of len(a) and len(b) whose difference is at least as large in magnitude."""
    if not a or not b:
        return math.nan
    allv = np.array(a + b, dtype=np.float64)
    n, total = len(a), allv.sum()
    observed = abs(np.mean(a) - np.mean(b))
    hits = count = 0
    for idx in itertools.combinations(range(len(allv)), n):
        s = allv[list(idx)].sum()
        diff = abs(s / n - (total - s) / len(b))
        hits += diff >= observed - 1e-12
        count += 1
    return hits / count


def pool(pooled: dict[Key, list[float]], baseline: tuple[str, str] = ("jaxued", "")) -> list[dict]:
    """One row per group and bin: mean, min, max, seeds; evo-ued rows other than the baseline's also
    ``agree`` and ``p`` against the ``baseline`` group's (side, variant; JaxUED's preset by default)
    pooled seeds of the same algorithm, chapter, measure and bin."""
    rows = []
    for key, vals in sorted(pooled.items()):
        side, algo, variant, chapter, measure, end = key
        row = {"side": side, "algo": algo, "variant": variant, "chapter": chapter, "measure": measure,
               "bin_end": end, "seeds": len(vals), "mean": float(np.mean(vals)), "min": min(vals), "max": max(vals)}
        ref = pooled.get((*baseline[:1], algo, baseline[1], chapter, measure, end))
        if side == "evo" and ref and (side, variant) != baseline:
            row["agree"] = bool(row["min"] <= max(ref) and min(ref) <= row["max"])
            row["p"] = permutation_p(vals, ref)
        rows.append(row)
    return rows


def print_measure(rows: list[dict], algo: str, chapter: str, measure: str) -> None:
    mine = [r for r in rows if r["algo"] == algo and r["chapter"] == chapter and r["measure"] == measure]
    groups = sorted({(r["side"], r["algo"], r["variant"]) for r in mine})
    ends = sorted({r["bin_end"] for r in mine})
    keep = {(r["side"], r["algo"], r["variant"], r["bin_end"]): r for r in mine}
    print(f"\n### {algo}, {chapter} {measure}: mean [min, max] (seeds), agreement, permutation p against the "
          "baseline\n")
    print("| run | " + " | ".join(f"update {e}" for e in ends) + " |")
    print("|---|" + "---|" * len(ends))
    for g in groups:
        cells = []
        for e in ends:
            r = keep.get((*g, e))
            if r is None:
                cells.append("")
                continue
            cell = f"{r['mean']:.2f} [{r['min']:.2f}, {r['max']:.2f}] ({r['seeds']})"
            if "agree" in r:
                cell += f" {'✓' if r['agree'] else '✗'} p {r['p']:.3f}"
            cells.append(cell)
        name = f"{g[0]} {g[1]}" + (f" ({g[2]})" if g[2] else "")
        print(f"| {name} | " + " | ".join(cells) + " |")


def figure(rows: list[dict], specs: list[tuple[str, str, str]], path: Path) -> None:
    """One panel per ``(algo, chapter, measure)``: each group's pooled mean per bin and its seeds'
    range as a band (compare.py's :func:`band`), the seeds in the legend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(specs), figsize=(4.4 * len(specs), 3.6), squeeze=False)
    for ax, (algo, chapter, measure) in zip(axes[0], specs):
        mine = [r for r in rows if r["algo"] == algo and r["chapter"] == chapter and r["measure"] == measure]
        for i, g in enumerate(sorted({(r["side"], r["algo"], r["variant"]) for r in mine})):
            n = sorted({r["seeds"] for r in mine if (r["side"], r["algo"], r["variant"]) == g})
            seeds = f"{n[0]}" if len(n) == 1 else f"{n[0]}-{n[-1]}"
            band(ax, mine, g, chapter, measure, f"C{i}", f"{g[0]} {algo}" + (f" ({g[2]})" if g[2] else "")
                 + f", {seeds} seeds")
        ax.set(title=f"{algo}, {chapter}: {measure.replace('_', ' ')}", xlabel="gradient updates (bin end)",
               ylabel="fraction", ylim=(0, 1))
        ax.legend(fontsize=6)
    fig.suptitle("Pooled benches: mean over seeds per 100 updates, band = the seeds' range", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", type=Path, nargs="+")
    ap.add_argument("--measure", action="append", default=None,
                    help="algo:chapter:measure to print (repeatable; default accel:replay:levels_solved, "
                         "accel:replay:first_solved, accel:edited:levels_solved, dr:new:solved, dr:new:levels_solved)")
    ap.add_argument("--csv", type=Path, default=None, help="write every pooled row here")
    ap.add_argument("--figure", type=Path, default=None, help="draw the printed measures here (PNG)")
    ap.add_argument("--variants", default=None,
                    help="comma-separated evo-ued variants to show ('' = the preset itself, e.g. ',full,relu'; "
                         "default every one); JaxUED is always shown")
    ap.add_argument("--baseline", default="jaxued:",
                    help="SIDE:VARIANT every evo-ued group is tested against (default jaxued:, JaxUED's preset; "
                         "e.g. evo:fp32)")
    args = ap.parse_args()
    side, sep, variant = args.baseline.partition(":")
    if not sep or side not in ("jaxued", "evo"):
        sys.exit(f"pool.py: --baseline {args.baseline!r} is not SIDE:VARIANT with SIDE jaxued or evo (e.g. evo:fp32)")
    try:
        rows = pool(read_tables(args.tables), (side, variant))
    except (OSError, ValueError, KeyError) as exc:
        sys.exit(f"pool.py: {exc}")
    if args.variants is not None:
        shown = set(args.variants.split(","))
        rows = [r for r in rows if r["side"] == "jaxued" or r["variant"] in shown]
    specs = args.measure or ["accel:replay:levels_solved", "accel:replay:first_solved", "accel:edited:levels_solved",
                             "dr:new:solved", "dr:new:levels_solved"]
    parsed = []
    for spec in specs:
        parts = spec.split(":")
        if len(parts) != 3:
            sys.exit(f"pool.py: --measure {spec!r} is not algo:chapter:measure (e.g. accel:replay:levels_solved)")
        parsed.append((parts[0], parts[1], parts[2]))
        print_measure(rows, *parts)
    if args.figure is not None:
        figure(rows, parsed, args.figure)
    if args.csv is not None:
        with args.csv.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=["side", "algo", "variant", "chapter", "measure", "bin_end", "seeds",
                                               "mean", "min", "max", "agree", "p"])
            w.writeheader()
            w.writerows(rows)


if __name__ == "__main__":
    main()
