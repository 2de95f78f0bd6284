"""The parity bench's table and figures: JaxUED's runs (``jaxued-*.jsonl`` from jaxued_driver.py) next
to evo-ued's (``evo-*.csv`` from evo_run.py), binned by gradient updates.

    python bench/parity/compare.py OUT_DIR [--bin 50] [--figures docs/img] [--csv docs/parity-table.csv]
                                   [--kept docs/parity-runs.json] [--keep docs/parity-runs.json]

``--keep`` writes every compared run, summarised per 10 updates (enough for every table and figure
here), and ``--kept`` pools such a file's runs with OUT's, so that seeds run in another session join
the comparison without their raw files.

The table (and its CSV) bins by 100 gradient updates, the figures by ``--bin``.

Runs are grouped by their file name: ``<side>-<algo>[-<variant>]-s<seed>``, e.g. ``jaxued-accel-s0``,
``evo-accel-s1``, ``evo-accel-draw-s0``. Per group and bin it prints the mean over seeds and the seeds'
range; ``agree`` says whether evo-ued's range overlaps JaxUED's for the same algorithm (the two
implementations' combined seed spread). Measures, all on the levels the student trained on (replay) or
was scored on (edited = JaxUED's mutate branch; new = generated):

- ``solved``: per episode, the fraction of complete episodes that reached the goal (biased towards
  easy levels, which complete many short episodes in a rollout);
- ``levels_solved``: per level, the fraction of the rollout's levels solved at least once;
- ``first_solved``: per level, the fraction of envs whose first episode reached the goal (JaxUED's DR:
  every episode, each a fresh level's only one). Every such episode completes inside its rollout, so
  this is the one rate free of the episode-length bias under every semantics;
- ``return``: mean return of complete episodes; ``walls`` and ``path`` (shortest path, solvable levels).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from evo_ued.levels.level import Level

NAME = re.compile(r"^(jaxued|evo)-([a-z]+)(?:-([a-z0-9_]+))?-s(\d+)\.(jsonl|csv)$")
# JaxUED branch -> evo-ued level chapter.
CHAPTER = {"replay": "replay", "mutate": "edited", "new": "new", "dr": "new"}
MEASURES = ("solved", "levels_solved", "first_solved", "return", "walls", "path")
TABLE_BIN = 100  # the yardstick: agreement at every 100-update bin
SHARED = {"SixteenRooms": "SixteenRooms", "Labyrinth": "Labyrinth", "StandardMaze": "Maze"}


def _level(code: str) -> Level:
    """A JaxUED level as recorded by the driver (13x13 interior bits | goal | agent) as a 15x15 Level."""
    bits, goal, agent = code.split("|")
    inner = np.unpackbits(np.frombuffer(bytes.fromhex(bits), dtype=np.uint8))[:169].reshape(13, 13).astype(bool)
    walls = np.ones((15, 15), dtype=bool)
    walls[1:-1, 1:-1] = inner
    gx, gy = (int(v) + 1 for v in goal.split(","))
    ax, ay = (int(v) + 1 for v in agent.split(","))
    walls[gy, gx] = walls[ay, ax] = False
    return Level(walls, (gx, gy), (ax, ay))


def _path_stats(codes: list[str]) -> tuple[float, float]:
    levels = [_level(c) for c in codes]
    paths = [lv.shortest_path() for lv in levels]
    solvable = [p for p in paths if p is not None]
    return float(np.mean([lv.num_walls() for lv in levels])), float(np.mean(solvable)) if solvable else math.nan


def read_jaxued(path: Path) -> dict:
    """Per cycle rows (chapter, gradient updates so far, measures), eval rows, seconds per update."""
    rows, evals, times = [], [], []
    grads = 0
    steps_to_grads: dict[int, int] = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        if r["kind"] == "rollout":
            if r["branch"] in ("replay", "dr"):
                grads += 1
            times.append((r["t"], grads))
            steps_to_grads[r["step"] + 1] = grads
            walls, sp = _path_stats(r["levels"])
            eps = r["episodes"]
            solved = r["solved_episodes"] / eps if eps else math.nan
            # maze_dr.py plays a fresh level per episode, so there a level is an episode, solved at
            # least once or at its first episode alike; elsewhere an env replays one level for the whole rollout.
            dr = r["branch"] == "dr"
            rows.append({"chapter": CHAPTER[r["branch"]], "updates": grads, "solved": solved,
                         "levels_solved": solved if dr else float(np.mean(r["env_any_solved"])),
                         "first_solved": solved if dr else float(np.mean(r["env_first_solved"])),
                         "return": r["return_sum"] / eps if eps else math.nan, "walls": walls, "path": sp})
        elif r["kind"] == "eval":
            at = steps_to_grads.get(int(r["num_updates"]), grads)
            for jname, ename in SHARED.items():
                if f"solve_rate/{jname}" in r:
                    evals.append({"updates": at, "maze": ename, "solved_rate": r[f"solve_rate/{jname}"]})
    return {"rows": rows, "evals": evals, "s_per_update": _s_per_update(times)}


def _s_per_update(times: list[tuple[float, int]]) -> float:
    """Wall seconds per gradient update over the rollouts, leaving out the gaps that hold an
    evaluation or the compilation (any gap above 5x the median gap)."""
    if len(times) < 3:
        return math.nan
    t = np.array([a for a, _ in times])
    g = np.array([b for _, b in times])
    gaps = np.diff(t)
    keep = gaps < 5 * np.median(gaps)
    done = g[-1] - g[0]
    return float(gaps[keep].sum() / done) if done else math.nan


def read_evo(path: Path) -> dict:
    rows, evals, finals = [], [], []
    seconds = 0.0
    with path.open() as fh:
        for r in csv.DictReader(fh):
            kind = r["kind"]
            if kind in ("new", "replay"):
                seconds += float(r["perf/cycle_seconds"])
                u = int(r["updates"])
                for chapter in (["replay", "edited"] if kind == "replay" else ["new"]):
                    if not r.get(f"student/{chapter}_solved"):
                        continue
                    rows.append({"chapter": chapter, "updates": u,
                                 **{m: _num(r.get(f"student/{chapter}_{m}")) for m in
                                    ("solved", "levels_solved", "first_solved", "return")},
                                 "walls": _num(r.get(f"levels/{chapter}/walls")),
                                 "path": _num(r.get(f"levels/{chapter}/shortest_path"))})
                last = u
            elif kind == "eval":
                evals.append({"updates": int(r["updates"]), "maze": r["maze"], "solved_rate": float(r["solved_rate"])})
            elif kind == "final":
                finals.append({"maze": r["maze"], "solved_rate": float(r["solved_rate"]), "episodes": int(r["episodes"])})
    return {"rows": rows, "evals": evals, "finals": finals, "s_per_update": seconds / last if rows else math.nan}


def _num(v) -> float:
    return float(v) if v not in (None, "") else math.nan


def load(out: Path, kept: Path | None = None) -> dict[tuple[str, str, str], dict[int, dict]]:
    """{(side, algo, variant): {seed: run}}: the runs in ``out``, and those of ``kept`` (a
    :func:`save_kept` file) that ``out`` does not hold."""
    runs: dict = defaultdict(dict)
    for f in sorted(out.iterdir()):
        m = NAME.match(f.name)
        if not m:
            continue
        side, algo, variant, seed, ext = m.groups()
        runs[(side, algo, variant or "")][int(seed)] = read_jaxued(f) if ext == "jsonl" else read_evo(f)
    if kept is not None:
        for key, seeds in json.loads(kept.read_text()).items():
            group = tuple(key.split("/"))
            for seed, run in seeds.items():
                runs[group].setdefault(int(seed), run)
    return runs


# Kept runs hold their cycles averaged per bin of this many updates, which divides the figures' and
# the table's bins, with the count of each mean: every table and figure here comes out as from the raw files.
KEPT_BIN = 10


def _bin(updates: int, width: int) -> int:
    """Bin b holds updates (b*width, (b+1)*width]; cycles before the first update go in bin 0."""
    return max(updates - 1, 0) // width


def summarise(run: dict) -> dict:
    """``run`` with its cycle rows reduced to one row per chapter and KEPT_BIN-update bin: per measure
    the mean of its finite values and their count (``n_<measure>``), which :func:`binned` weighs by."""
    acc: dict[tuple[str, int], dict[str, list[float]]] = defaultdict(lambda: defaultdict(lambda: [0.0, 0]))
    last: dict[tuple[str, int], int] = {}
    for r in run["rows"]:
        key = (r["chapter"], _bin(r["updates"], KEPT_BIN))
        last[key] = max(last.get(key, 0), int(r["updates"]))
        for m in MEASURES:
            if np.isfinite(r[m]):
                n = int(r.get(f"n_{m}", 1))
                acc[key][m][0] += r[m] * n
                acc[key][m][1] += n
    rows = []
    for key, cell in sorted(acc.items()):
        # The bin's last update: it falls in the same 50- and 100-update bins as every cycle it stands for.
        row: dict = {"chapter": key[0], "updates": last[key]}
        for m in MEASURES:
            total, n = cell[m] if m in cell else (0.0, 0)
            row[m] = round(total / n, 6) if n else math.nan
            row[f"n_{m}"] = n
        rows.append(row)
    return {**{k: v for k, v in run.items() if k != "rows"}, "rows": rows}


def save_kept(runs: dict, path: Path) -> None:
    """Every run summarised (:func:`summarise`) as JSON (~30 kB a run): what the tables and figures
    need, kept beside them so that a later comparison can pool new seeds with these."""
    data = {"/".join(group): {str(seed): summarise(run) for seed, run in sorted(seeds.items())}
            for group, seeds in sorted(runs.items())}
    path.write_text(json.dumps(data, separators=(",", ":"), allow_nan=True) + "\n")


def binned(run: dict, chapter: str, measure: str, width: int) -> dict[int, float]:
    """Mean of ``measure`` over the cycles of ``chapter`` per bin of gradient updates (:func:`_bin`).
    A kept run's row stands for ``n_<measure>`` cycles."""
    acc: dict[int, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for r in run["rows"]:
        if r["chapter"] == chapter and np.isfinite(r[measure]):
            n = r.get(f"n_{measure}", 1)
            cell = acc[_bin(r["updates"], width)]
            cell[0] += r[measure] * n
            cell[1] += n
    return {b: total / n for b, (total, n) in acc.items()}


def group_table(runs: dict, width: int) -> list[dict]:
    """One row per (group, chapter, measure, bin): mean, min and max over the group's seeds."""
    out = []
    for (side, algo, variant), seeds in sorted(runs.items()):
        for chapter in ("replay", "edited", "new"):
            for measure in MEASURES:
                per_seed = [binned(run, chapter, measure, width) for run in seeds.values()]
                bins = sorted(set().union(*per_seed))
                for b in bins:
                    vals = [p[b] for p in per_seed if b in p]
                    if len(vals) < len(per_seed):
                        continue  # a bin not every seed reached
                    out.append({"side": side, "algo": algo, "variant": variant, "chapter": chapter,
                                "measure": measure, "bin_end": (b + 1) * width, "seeds": len(vals),
                                "mean": float(np.mean(vals)), "min": float(np.min(vals)), "max": float(np.max(vals)),
                                "values": ";".join(f"{v:.6g}" for v in vals)})
    return out


def mark_agreement(rows: list[dict]) -> None:
    """``agree`` on evo-ued rows: its seeds' range overlaps JaxUED's for the same algorithm, chapter,
    measure and bin (variants are compared against JaxUED too)."""
    ref = {(r["algo"], r["chapter"], r["measure"], r["bin_end"]): r for r in rows if r["side"] == "jaxued"}
    for r in rows:
        j = ref.get((r["algo"], r["chapter"], r["measure"], r["bin_end"]))
        if r["side"] == "evo" and j is not None:
            r["agree"] = bool(r["min"] <= j["max"] and j["min"] <= r["max"])


def label(key: tuple[str, str, str]) -> str:
    side, algo, variant = key
    return f"{side} {algo}" + (f" ({variant})" if variant else "")


def print_tables(rows: list[dict], runs: dict, width: int) -> None:
    """Markdown: per algorithm the training measures per bin of ``width`` updates; then held-out and speed."""
    keep = {(r["side"], r["algo"], r["variant"], r["chapter"], r["measure"], r["bin_end"]): r for r in rows}
    for algo in sorted({k[1] for k in runs}):
        groups = [k for k in sorted(runs) if k[1] == algo]
        chapters = ["replay", "edited"] if algo != "dr" else ["new"]
        print(f"\n### {algo}: training measures (mean over seeds [min, max]), bins of {width} updates\n")
        print("| measure | updates | " + " | ".join(label(g) for g in groups) + " |")
        print("|---|---|" + "---|" * len(groups))
        for chapter in chapters:
            for measure in MEASURES:
                ends = sorted({r["bin_end"] for r in rows if r["algo"] == algo and r["chapter"] == chapter
                               and r["measure"] == measure})
                for e in ends:
                    cells = []
                    for g in groups:
                        r = keep.get((*g, chapter, measure, e))
                        if r is None:
                            cells.append("")
                            continue
                        mark = "" if "agree" not in r else (" ✓" if r["agree"] else " ✗")
                        cells.append(f"{r['mean']:.2f} [{r['min']:.2f}, {r['max']:.2f}]{mark}")
                    print(f"| {chapter} {measure} | {e} | " + " | ".join(cells) + " |")
    print("\n### held-out solved rate (SixteenRooms, Labyrinth, Maze = JaxUED's StandardMaze), speed\n")
    print("| run | seeds | updates | held-out mean per seed (3 mazes, last eval) | s / update |")
    print("|---|---|---|---|---|")
    for g in sorted(runs):
        seeds = runs[g]
        last = []
        for run in seeds.values():
            if run["evals"]:
                at = max(e["updates"] for e in run["evals"])
                last.append((at, np.mean([e["solved_rate"] for e in run["evals"] if e["updates"] == at])))
        ups = max((r["updates"] for run in seeds.values() for r in run["rows"]), default=0)
        spu = np.median([run["s_per_update"] for run in seeds.values()])
        print(f"| {label(g)} | {len(seeds)} | {ups} | " + ", ".join(f"{v:.3f} (@{a})" for a, v in last)
              + f" | {spu:.2f} |")
    finals = {g: seeds for g, seeds in runs.items() if any(run.get("finals") for run in seeds.values())}
    if finals:
        mazes = [f["maze"] for f in next(run["finals"] for run in next(iter(finals.values())).values())]
        print("\n### evo-ued transfer after the last update (solved rate, mean over seeds; 100 episodes a maze)\n")
        print("| maze | " + " | ".join(label(g) for g in finals) + " |")
        print("|---|" + "---|" * len(finals))
        for maze in mazes + ["mean"]:
            cells = []
            for g, seeds in finals.items():
                per_seed = []
                for run in seeds.values():
                    rates = {f["maze"]: f["solved_rate"] for f in run["finals"]}
                    per_seed.append(np.mean(list(rates.values())) if maze == "mean" else rates.get(maze, math.nan))
                cells.append(f"{np.mean(per_seed):.3f} ({', '.join(f'{v:.2f}' for v in per_seed)})")
            print(f"| {maze} | " + " | ".join(cells) + " |")


def band(ax, rows: list[dict], group: tuple[str, str, str], chapter: str, measure: str, colour: str,
         name: str) -> None:
    """One group's mean curve (solid for JaxUED, dashed for evo-ued) and its seeds' range as a band."""
    pts = sorted((r["bin_end"], r["mean"], r["min"], r["max"]) for r in rows
                 if (r["side"], r["algo"], r["variant"]) == group and r["chapter"] == chapter
                 and r["measure"] == measure)
    if not pts:
        return
    x, mean, lo, hi = map(np.array, zip(*pts))
    line, = ax.plot(x, mean, "-" if group[0] == "jaxued" else "--", label=name, color=colour)
    ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, linewidth=0)


def figures(rows: list[dict], runs: dict, folder: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for algo in sorted({k[1] for k in runs}):
        groups = [k for k in sorted(runs) if k[1] == algo]
        chapters = ["replay", "edited"] if algo != "dr" else ["new"]
        panels = [(c, m) for c in chapters for m in MEASURES]
        cols = len(MEASURES)
        fig, axes = plt.subplots(len(chapters), cols, figsize=(3.1 * cols, 2.6 * len(chapters)), squeeze=False)
        for ax, (chapter, measure) in zip(axes.ravel(), panels):
            for i, g in enumerate(groups):
                band(ax, rows, g, chapter, measure, f"C{i}", label(g))
            ax.set_title(f"{chapter}: {measure.replace('_', ' ')}", fontsize=9)
            ax.set_xlabel("gradient updates", fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0, 0].legend(fontsize=7)
        sides = " and ".join(n for side, n in (("jaxued", "JaxUED"), ("evo", "evo-ued")) if any(g[0] == side for g in groups))
        fig.suptitle(f"{algo}: {sides}, mean over seeds, band = seeds' range", fontsize=10)
        fig.tight_layout()
        path = folder / f"parity-{algo}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


# The runs that measure one remaining difference each (docs/parity.md), beside the presets' runs.
SEMANTICS = {"draw"}


def named_figure(rows: list[dict], runs: dict, folder: Path) -> Path | None:
    """ACCEL's per-level training measures: JaxUED, ``jaxued-accel`` and each named-difference variant
    (every evo-ued variant but the replay-semantics one), one panel per chapter and measure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [k for k in sorted(runs) if k[1] == "accel" and k[2] not in SEMANTICS]
    if not any(k[2] for k in groups):
        return None
    panels = [("replay", "levels_solved"), ("replay", "first_solved"), ("edited", "levels_solved")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (chapter, measure) in zip(axes[0], panels):
        for i, g in enumerate(groups):
            n = len(runs[g])
            band(ax, rows, g, chapter, measure, f"C{i}", f"{label(g)}, {n} seed{'s' if n > 1 else ''}")
        ax.set(title=f"{chapter}: {measure.replace('_', ' ')}", xlabel="gradient updates",
               ylabel="fraction of the rollout's levels")
        ax.set_ylim(0, 1)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("ACCEL per level: JaxUED, jaxued-accel and each remaining difference (mean, band = seeds' range)",
                 fontsize=10)
    fig.tight_layout()
    path = folder / "parity-accel-named.png"
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--bin", type=int, default=50, help="bin width of the figures (the table's is 100)")
    ap.add_argument("--figures", type=Path, default=None, help="folder for parity-<algo>.png (default: OUT)")
    ap.add_argument("--csv", type=Path, default=None, help="write every binned row here (default: OUT/parity-table.csv)")
    ap.add_argument("--kept", type=Path, default=None,
                    help="a runs file written by --keep: its runs that OUT lacks join the comparison")
    ap.add_argument("--keep", type=Path, default=None,
                    help="write every run compared (OUT's and --kept's), summarised per 10 updates, here as JSON")
    args = ap.parse_args()
    runs = load(args.out, args.kept)
    if not runs:
        sys.exit(f"compare.py: no jaxued-*.jsonl or evo-*.csv runs in {args.out}")
    rows = group_table(runs, TABLE_BIN)
    mark_agreement(rows)
    print_tables(rows, runs, TABLE_BIN)
    table = args.csv or args.out / "parity-table.csv"
    with table.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["side", "algo", "variant", "chapter", "measure", "bin_end", "seeds",
                                           "mean", "min", "max", "agree", "values"])
        w.writeheader()
        w.writerows(rows)
    binned_rows = group_table(runs, args.bin)
    for p in figures(binned_rows, runs, args.figures or args.out):
        print(f"figure: {p}", file=sys.stderr)
    named = named_figure(binned_rows, runs, args.figures or args.out)
    if named is not None:
        print(f"figure: {named}", file=sys.stderr)
    print(f"table: {table}", file=sys.stderr)
    if args.keep is not None:
        save_kept(runs, args.keep)
        print(f"runs kept: {args.keep}", file=sys.stderr)


if __name__ == "__main__":
    main()
