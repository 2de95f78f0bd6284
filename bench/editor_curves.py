"""The editor study of docs/editors.md: ACCEL at the paper's settings with each editor, same seed and budget.

    python bench/editor_curves.py launch --out /tmp/editors --updates 1000   # 2 runs at a time, 1 thread each
    python bench/editor_curves.py report --out /tmp/editors --csv docs/editors-curves.csv --figure docs/img/editors.png
    python bench/editor_curves.py figure --csv docs/editors-curves.csv --figure docs/img/editors.png
    python bench/editor_curves.py launch --study parents --out /tmp/parents --updates 500
    python bench/editor_curves.py launch --study parents --out /tmp/parents-s1 --updates 500 --seed 1
    python bench/editor_curves.py report --study parents --out /tmp/parents --out /tmp/parents-s1 --bin 100

``launch`` runs one ``evo-ued run`` per editor, ``--jobs`` at a time (default 2, each pinned to its own
core where the OS allows), each with its own MLflow sqlite store in ``OUT/<editor>`` (no shared store, so
nothing races on its creation), logging to ``OUT/<editor>/run.log``; it returns when the last run ends.
``report`` reads the stores (one launch folder per seed), prints a Markdown table binned by student
updates (with several seeds: the mean and the seeds' range), and can write the curves
(25-update means) as CSV and draw them; ``figure`` redraws the figure from that CSV, so a committed
study can be redrawn without its stores. Only the levels' metrics are compared, so this is a fidelity
study, not a speed benchmark.
"""

from __future__ import annotations

import argparse
import csv
import os
import sqlite3
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

EDITORS: dict[str, list[str]] = {
    "random_ops": ["--editor", "random_ops", "--operators", "add,remove,move_goal"],
    "cell_ops": ["--editor", "random_ops", "--operators", "add_cell,remove_cell,move_goal"],
    "original": ["--editor", "original"],
    "paper": ["--editor", "paper"],
}

# The parent-choice study (docs/editors.md): the paper editor with each parent choice, and JaxUED's scheme.
PARENTS: dict[str, list[str]] = {
    "easy": ["--editor", "paper", "--parents", "easy"],
    "published": ["--editor", "paper", "--parents", "published"],
    "original": ["--editor", "paper", "--parents", "original"],
    "batch": ["--editor", "paper", "--parents", "batch"],
    "batch-flip": ["--editor", "flip", "--parents", "batch"],
}
STUDIES = {"editors": EDITORS, "parents": PARENTS}

# (metric, column title, y-axis label with its unit) in table order; replayed levels are what the
# student trains on (Figure 5).
COLUMNS = [
    ("levels/replay/walls", "replayed walls", "interior walls (cells)"),
    ("levels/replay/shortest_path", "replayed shortest path", "shortest path (moves)"),
    ("levels/edited/walls", "children walls", "interior walls (cells)"),
    ("levels/edited/accepted", "children accepted", "accepted children (fraction)"),
    ("student/replay_solved", "replay solved", "solved rate (fraction of episodes)"),
    ("population/walls_mean", "population walls", "interior walls (cells)"),
]


def launch(out: Path, updates: int, seed: int, study: dict[str, list[str]], only: list[str] | None,
           jobs: int) -> None:
    unknown = sorted(set(only or []) - set(study))
    if unknown:
        sys.exit(f"editor_curves.py: unknown run {unknown[0]!r}; allowed: {', '.join(study)}")
    if jobs < 1:
        sys.exit(f"editor_curves.py: --jobs {jobs} must be at least 1")
    queue = [n for n in study if not only or n in only]
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    running: dict[str, tuple[subprocess.Popen, int | None]] = {}
    t0 = time.monotonic()
    while queue or running:
        free = [c for c in cores if c not in {core for _, core in running.values()}]
        while queue and len(running) < jobs:
            name = queue.pop(0)
            running[name] = (start_run(out, name, study[name], updates, seed), free.pop(0) if free else None)
            _, core = running[name]
            if core is not None:
                os.sched_setaffinity(running[name][0].pid, {core})
            print(f"[{time.monotonic() - t0:6.0f} s] started {name}" + (f" on core {core}" if core is not None else ""),
                  flush=True)
        time.sleep(5)
        for name, (proc, _) in list(running.items()):
            if proc.poll() is not None:
                del running[name]
                print(f"[{time.monotonic() - t0:6.0f} s] {name} ended with exit code {proc.returncode}; "
                      f"{len(queue)} waiting, {len(running)} running", flush=True)


def start_run(out: Path, name: str, flags: list[str], updates: int, seed: int) -> subprocess.Popen:
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [str(Path(sys.executable).with_name("evo-ued")), "run", "--preset", "accel", "--seed", str(seed),
           "--updates", str(updates), "--threads", "1", "--act-threads", "1", "--no-progress", *flags,
           "--tracking-uri", f"sqlite:///{(folder / 'mlflow.db').resolve()}", "--experiment", "editors",
           "--run-name", name]
    with open(folder / "run.log", "w") as log:
        return subprocess.Popen(cmd, cwd=folder, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def read_series(db: Path, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of one metric of the store's only run, in step order."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = con.execute("SELECT step, value FROM metrics WHERE key = ? ORDER BY step, timestamp", (key,)).fetchall()
    finally:
        con.close()
    if not rows:
        return np.zeros(0), np.zeros(0)
    a = np.asarray(rows, dtype=np.float64)
    return a[:, 0], a[:, 1]


def binned(steps: np.ndarray, values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of the finite values whose step lies in each [edges[i], edges[i+1])."""
    out = np.full(len(edges) - 1, np.nan)
    for i in range(len(edges) - 1):
        sel = (steps >= edges[i]) & (steps < edges[i + 1]) & np.isfinite(values)
        if sel.any():
            out[i] = values[sel].mean()
    return out


FINE = 25  # the figure's and the CSV's bin, in student updates

Curves = dict[str, dict[str, np.ndarray]]  # run -> metric -> [seeds, FINE-update bins] of means


def read_seed(db: Path) -> int:
    """The seed param of the store's only run."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        row = con.execute("SELECT value FROM params WHERE key = 'seed'").fetchone()
    finally:
        con.close()
    return int(row[0]) if row else 0


def _cell(values: np.ndarray) -> str:
    """A table cell: the value, or over several seeds the mean and the seeds' range."""
    v = values[np.isfinite(values)]
    if len(v) == 0:
        return "-"
    return f"{v[0]:.2f}" if len(values) == 1 else f"{v.mean():.2f} [{v.min():.2f}, {v.max():.2f}]"


def report(outs: list[Path], bin_size: int, figure: Path | None, csv_path: Path | None,
           study: dict[str, list[str]]) -> None:
    """``outs``: one launch folder per seed; a run is averaged over the folders that have it."""
    dbs = {n: [o / n / "mlflow.db" for o in outs if (o / n / "mlflow.db").exists()] for n in study}
    dbs = {n: found for n, found in dbs.items() if found}
    names = list(dbs)
    if not names:
        sys.exit(f"editor_curves.py: no run of the study under {', '.join(map(str, outs))} (expected "
                 f"<out>/<run>/mlflow.db for a run of: {', '.join(study)})")
    reached = {f"{n} s{read_seed(db)}": int(read_series(db, "student/value_loss")[0].max(initial=0))
               for n in names for db in dbs[n]}
    top = min(reached.values())
    edges = np.arange(0, top + 1, bin_size, dtype=np.float64)
    if len(edges) < 2:
        edges = np.array([0.0, float(top) + 1])
    seeds = {n: [read_seed(db) for db in dbs[n]] for n in names}
    print(f"updates reached: {reached}; table up to {int(edges[-1])} (the least any run reached)")
    if len(outs) > 1:
        print("a cell over several seeds is the mean [the seeds' range]")
    print("\n| run | seeds | updates | " + " | ".join(t for _, t, _ in COLUMNS) + " |")
    print("|---|---|---|" + "---|" * len(COLUMNS))
    fine_edges = np.arange(0, edges[-1] + 1, float(FINE))
    curves: Curves = {}
    for n in names:
        series = [{k: read_series(db, k) for k, _, _ in COLUMNS} for db in dbs[n]]
        curves[n] = {k: np.stack([binned(*ser[k], fine_edges) for ser in series]) for k, _, _ in COLUMNS}
        for i in range(len(edges) - 1):
            cells = [_cell(np.array([binned(*ser[k], edges[i:i + 2])[0] for ser in series])) for k, _, _ in COLUMNS]
            print(f"| {n} | {len(series)} | {int(edges[i])}-{int(edges[i + 1])} | " + " | ".join(cells) + " |")
    if csv_path is not None:
        write_curves(curves, csv_path, seeds)
    if figure is not None:
        plot(curves, figure)


def write_curves(curves: Curves, path: Path, seeds: dict[str, list[int]]) -> None:
    """The curves as long CSV: run, seed, metric, the bin's first and last+1 update, the mean in it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "seed", "metric", "update_from", "update_to", "mean"])
        for run, by_key in curves.items():
            for key, per_seed in by_key.items():
                for seed, means in zip(seeds[run], per_seed):
                    for i, m in enumerate(means):
                        w.writerow([run, seed, key, i * FINE, (i + 1) * FINE, "" if np.isnan(m) else f"{m:.6g}"])
    os.replace(tmp, path)
    print(f"wrote {path}")


def read_curves(path: Path) -> Curves:
    """The curves written by ``write_curves``; a missing value reads as NaN."""
    try:
        rows = list(csv.DictReader(open(path, newline="")))
    except FileNotFoundError:
        sys.exit(f"editor_curves.py: no curves file {path} (write one with: report --out OUT --csv {path})")
    cells: dict[str, dict[str, dict[int, dict[int, float]]]] = {}
    for row in rows:
        i = int(row["update_from"]) // FINE
        by_seed = cells.setdefault(row["run"], {}).setdefault(row["metric"], {})
        by_seed.setdefault(int(row["seed"]), {})[i] = float(row["mean"] or "nan")
    return {run: {key: np.array([[v[i] for i in range(max(v) + 1)] for _, v in sorted(by_seed.items())])
                  for key, by_seed in by_key.items()}
            for run, by_key in cells.items()}


def plot(curves: Curves, figure: Path):
    """The curves, a panel per column, each run in its fixed colour (evo_ued.common.palette.STUDY_COLOURS):
    the mean over seeds, and each seed thin beside it when there are several; written as ``figure`` (PNG
    at 300 dpi) and beside it as PDF. Returns the matplotlib Figure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from evo_ued.common.palette import study_colour

    n_seeds = sorted({len(per_seed) for by_key in curves.values() for per_seed in by_key.values()})
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    for ax, (key, title, ylabel) in zip(axes.flat, COLUMNS):
        for name, by_key in curves.items():
            per_seed = by_key[key]
            x = np.arange(per_seed.shape[1]) * FINE + FINE / 2
            with warnings.catch_warnings():  # a bin no seed has stays a gap
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(per_seed, axis=0) if len(per_seed) > 1 else per_seed[0]
            ax.plot(x, mean, label=name, color=study_colour(name), lw=1.6)
            if len(per_seed) > 1:
                for y in per_seed:
                    ax.plot(x, y, color=study_colour(name), lw=0.6, alpha=0.45)
        ax.set(title=title, xlabel="student updates (PPO updates)", ylabel=ylabel)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes.flat[0].legend()
    seeds = ("one seed" if n_seeds == [1] else
             f"mean of {'-'.join(map(str, (n_seeds[0], n_seeds[-1]) if len(n_seeds) > 1 else n_seeds))} seeds"
             " (thin: each seed)")
    fig.suptitle("ACCEL by " + " / ".join(curves) + f" (paper settings, {seeds}; means over {FINE}-update bins)")
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=300)
    fig.savefig(figure.with_suffix(".pdf"), metadata={"CreationDate": None})
    plt.close(fig)
    print(f"wrote {figure} and {figure.with_suffix('.pdf')}")
    return fig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("launch")
    a.add_argument("--out", type=Path, required=True)
    a.add_argument("--updates", type=int, default=1000)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--only", default="", help="comma-separated run names to start (default: all of the study)")
    a.add_argument("--jobs", type=int, default=2, help="runs at a time, one core each (default 2)")
    r = sub.add_parser("report")
    r.add_argument("--out", type=Path, action="append", required=True,
                   help="a launch folder; give one per seed (--out A --out B) for the mean and range over seeds")
    r.add_argument("--bin", type=int, default=250)
    r.add_argument("--figure", type=Path)
    r.add_argument("--csv", type=Path, help=f"write the curves ({FINE}-update means) here")
    for p in (a, r):
        p.add_argument("--study", choices=list(STUDIES), default="editors")
    f = sub.add_parser("figure", help="redraw the figure from a curves CSV written by report --csv")
    f.add_argument("--csv", type=Path, required=True)
    f.add_argument("--figure", type=Path, required=True)
    args = ap.parse_args()
    if args.cmd == "launch":
        launch(args.out, args.updates, args.seed, STUDIES[args.study], [n for n in args.only.split(",") if n] or None,
               args.jobs)
    elif args.cmd == "report":
        report(args.out, args.bin, args.figure, args.csv, STUDIES[args.study])
    else:
        plot(read_curves(args.csv), args.figure)


if __name__ == "__main__":
    main()
