"""The editor study of docs/editors.md: ACCEL at the paper's settings with each editor, same seed and budget.

    python bench/editor_curves.py launch --out /tmp/editors --updates 1000   # 4 runs in parallel, 1 thread each
    python bench/editor_curves.py report --out /tmp/editors --figure docs/img/editors.png
    python bench/editor_curves.py launch --study parents --only easy,published --out /tmp/parents --updates 500

``launch`` starts one ``evo-ued run`` per editor, each with its own MLflow sqlite store in ``OUT/<editor>``
(no shared store, so nothing races on its creation), and returns; the runs log to ``OUT/<editor>/run.log``.
``report`` reads the stores, prints a Markdown table binned by student updates and draws the curves.
Only the levels' metrics are compared, so this is a fidelity study, not a speed benchmark.
"""

from __future__ import annotations

import argparse
import sqlite3
import subprocess
import sys
import time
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


def launch(out: Path, updates: int, seed: int, study: dict[str, list[str]], only: list[str] | None) -> None:
    unknown = sorted(set(only or []) - set(study))
    if unknown:
        sys.exit(f"editor_curves.py: unknown run {unknown[0]!r}; allowed: {', '.join(study)}")
    for name, flags in study.items():
        if only and name not in only:
            continue
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        cmd = [str(Path(sys.executable).with_name("evo-ued")), "run", "--preset", "accel", "--seed", str(seed),
               "--updates", str(updates), "--threads", "1", "--act-threads", "1", "--no-progress", *flags,
               "--tracking-uri", f"sqlite:///{(folder / 'mlflow.db').resolve()}", "--experiment", "editors",
               "--run-name", name]
        with open(folder / "run.log", "w") as log:
            subprocess.Popen(cmd, cwd=folder, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        print(f"started {name}: {' '.join(cmd)}")
        time.sleep(2)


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


def report(out: Path, bin_size: int, figure: Path | None, study: dict[str, list[str]]) -> None:
    names = [n for n in study if (out / n / "mlflow.db").exists()]
    reached = {n: int(read_series(out / n / "mlflow.db", "student/value_loss")[0].max(initial=0)) for n in names}
    top = min(reached.values())
    edges = np.arange(0, top + 1, bin_size, dtype=np.float64)
    if len(edges) < 2:
        edges = np.array([0.0, float(top) + 1])
    print(f"updates reached: {reached}; table up to {int(edges[-1])} (the least any run reached)\n")
    print("| editor | updates | " + " | ".join(t for _, t, _ in COLUMNS) + " |")
    print("|---|---|" + "---|" * len(COLUMNS))
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for n in names:
        curves[n] = {k: read_series(out / n / "mlflow.db", k) for k, _, _ in COLUMNS}
        for i in range(len(edges) - 1):
            cells = [binned(*curves[n][k], edges[i:i + 2])[0] for k, _, _ in COLUMNS]
            print(f"| {n} | {int(edges[i])}-{int(edges[i + 1])} | " + " | ".join(f"{c:.2f}" for c in cells) + " |")
    if figure is not None:
        plot(curves, edges, figure)


def plot(curves: dict, edges: np.ndarray, figure: Path):
    """The curves, a panel per column, each run in its fixed colour (evo_ued.common.palette.STUDY_COLOURS);
    written as ``figure`` (PNG at 300 dpi) and beside it as PDF. Returns the matplotlib Figure."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from evo_ued.common.palette import study_colour

    fine = np.arange(0, edges[-1] + 1, 25.0)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    for ax, (key, title, ylabel) in zip(axes.flat, COLUMNS):
        for name, series in curves.items():
            y = binned(*series[key], fine)
            ax.plot(fine[:-1] + 12.5, y, label=name, color=study_colour(name), lw=1.6)
        ax.set(title=title, xlabel="student updates (PPO updates)", ylabel=ylabel)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes.flat[0].legend()
    fig.suptitle("ACCEL by " + " / ".join(curves) + " (paper settings, one seed; means over 25-update bins)")
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=300)
    fig.savefig(figure.with_suffix(".pdf"), metadata={"CreationDate": None})
    plt.close(fig)
    print(f"\nwrote {figure} and {figure.with_suffix('.pdf')}")
    return fig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("launch")
    a.add_argument("--out", type=Path, required=True)
    a.add_argument("--updates", type=int, default=1000)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--only", default="", help="comma-separated run names to start (default: all of the study)")
    r = sub.add_parser("report")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--bin", type=int, default=250)
    r.add_argument("--figure", type=Path)
    for p in (a, r):
        p.add_argument("--study", choices=list(STUDIES), default="editors")
    args = ap.parse_args()
    study = STUDIES[args.study]
    if args.cmd == "launch":
        launch(args.out, args.updates, args.seed, study, [n for n in args.only.split(",") if n] or None)
    else:
        report(args.out, args.bin, args.figure, study)


if __name__ == "__main__":
    main()
