"""The report's four figures, each saved as PDF (vector) and PNG (300 dpi), one colour per method.

1. `learning_curves`: held-out mean solved rate vs student updates, from the `eval/mean/solved_rate`
   metric logged in training.
2. `complexity_curves`: the training levels' mean walls, mean shortest path and fraction solvable vs
   updates (the paper's Figure 5a).
3. `per_maze_bars`: final solved rate per held-out maze (the paper's Figure 6), optionally with the
   paper's published means as markers.
4. `level_grid`: the fittest levels of each method's final population (Figure 5b), each tile titled
   with the score it is ranked by.

One uncertainty measure throughout: the mean over seeds with a 95% percentile bootstrap CI of that
mean (:func:`evo_ued.experiments.stats.mean_ci`), drawn only for n >= ``MIN_CI_RUNS`` seeds; with fewer seeds the
figures show each seed's own values instead, and say so. Every figure writes n on it.
Each function returns the saved matplotlib Figure (closed, still readable), so tests can read it back.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any, Collection, Mapping, Sequence

import numpy as np

from evo_ued.common.palette import METHOD_COLOURS, OTHER
from evo_ued.experiments.stats import MIN_CI_RUNS, mean_ci
from evo_ued.levels.render import render_level

PNG_DPI = 300
CONFIDENCE = 0.95
UPDATES = "student updates (PPO updates)"
SOLVED = "solved rate (fraction of episodes)"
# Colours for methods outside the palette (user algorithms), in order.
_SPARE = ["#000000", "#F0E442", "#8C564B"]

# (population metric, fallback for a method that never replays: its generated training levels,
#  panel title, y-axis label with its unit)
# (the training levels' metric; for a run recorded without it, the population's and the generated
# levels' metric), title, y label.
COMPLEXITY = (("levels/train/walls", "population/walls_mean", "levels/new/walls", "walls", "interior walls (cells)"),
              ("levels/train/shortest_path", "population/shortest_path_mean", "levels/new/shortest_path",
               "shortest path", "shortest path to the goal (moves)"),
              ("levels/train/solvable", "population/solvable_mean", "levels/new/solvable", "fraction solvable",
               "solvable levels (fraction)"))

# Fitness name -> (tile label, what it is): the score a population ranks its levels by.
SCORE_NAMES = {"pvl": ("PVL", "positive value loss"), "l1": ("L1", "L1 value loss"),
               "maxmc": ("MaxMC", "maximum Monte Carlo regret"), "learnability": ("learnability", "p(1 - p)"),
               "oracle_regret": ("regret", "oracle regret"), "adversary": ("adv. reward", "the adversary's reward")}


def colours(methods: Sequence[str]) -> dict[str, str]:
    """Each method's colour from :mod:`evo_ued.common.palette` (the UI's too); others get spare colours."""
    spare = iter(_SPARE)
    return {m: METHOD_COLOURS.get(m) or next(spare, OTHER) for m in methods}


def _figure(width_in: float, height_in: float, ncols: int = 1, nrows: int = 1):
    import matplotlib

    matplotlib.use("Agg", force=True)  # headless; before pyplot is imported
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=(width_in, height_in), squeeze=False)


def figure_paths(path: Path) -> tuple[Path, Path]:
    """(PDF, PNG) written for a figure named ``path`` (any suffix)."""
    return path.with_suffix(".pdf"), path.with_suffix(".png")


def _save(fig, path: Path):
    import matplotlib.pyplot as plt

    pdf, png = figure_paths(Path(path))
    # No creation date in the PDF: the same data gives the same file.
    fig.savefig(pdf, metadata={"CreationDate": None})
    fig.savefig(png, dpi=PNG_DPI)  # no bbox_inches="tight": the size stays what was asked for
    plt.close(fig)
    return fig


def _integer_updates(ax) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # updates are counts: no 3.5


def solved_ylim(values: Sequence[float]) -> tuple[float, float]:
    """A solved-rate y-range that shows small rates: [0, 1] once anything passes 0.6, else up to
    the next 0.05 above 1.15 x the largest value (at least 0.05)."""
    finite = [v for v in values if math.isfinite(v)]
    top = max(finite, default=1.0)
    if top > 0.6:
        hi = 1.0
    else:
        hi = max(0.05, math.ceil(top * 1.15 / 0.05 - 1e-9) * 0.05)
    return -0.02 * hi, hi * 1.02


def measure_note(ns: Collection[int]) -> str:
    """What the figure's spread is, for its title: the CI, the seeds, or both."""
    ci, few = any(n >= MIN_CI_RUNS for n in ns), any(n < MIN_CI_RUNS for n in ns)
    pct = f"{CONFIDENCE:.0%}"
    if ci and not few:
        return f"mean over seeds, {pct} bootstrap CI of the mean (seeds resampled)"
    if few and not ci:
        return f"mean over seeds and each seed (fewer than {MIN_CI_RUNS} seeds: no CI)"
    return f"mean over seeds; {pct} bootstrap CI where n >= {MIN_CI_RUNS} seeds, else each seed"


def _seeds_label(method: str, n: int) -> str:
    return f"{method} (n={n} seed{'s' if n != 1 else ''})"


def aligned(curves: Sequence[Mapping[int, float]], max_points: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values [runs, steps]) on the steps every run has, thinned to at most ``max_points``."""
    common = sorted(set.intersection(*(set(c) for c in curves))) if curves else []
    if len(common) > max_points:
        idx = np.unique(np.linspace(0, len(common) - 1, max_points).round().astype(int))
        common = [common[i] for i in idx]
    return np.asarray(common), np.asarray([[c[s] for s in common] for c in curves], dtype=np.float64)


_SEED_STYLE = dict(lw=0.8, alpha=0.6, ls="--", marker="o", ms=2.5)


def _curve(ax, steps: np.ndarray, vals: np.ndarray, colour: str, label: str, reps: int, seed: int) -> list[float]:
    """Draw one method's mean and its spread (CI band, or each seed's curve); the values drawn."""
    n = len(vals)
    if n >= MIN_CI_RUNS:
        mean, lo, hi = mean_ci(vals, reps, seed, CONFIDENCE)
        ax.fill_between(steps, lo, hi, color=colour, alpha=0.2, lw=0)
        drawn = [*lo, *hi]
    else:
        mean = vals.mean(axis=0)
        if n > 1:
            for v in vals:
                ax.plot(steps, v, color=colour, **_SEED_STYLE)
        drawn = list(vals.ravel())
    ax.plot(steps, mean, color=colour, lw=2, label=label)
    return drawn + list(mean)


def _curve_legend(ax, ns: Collection[int], loc: str) -> None:
    """The methods' entries, plus one for the seeds' own curves where some were drawn."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    if any(1 < n < MIN_CI_RUNS for n in ns):
        handles.append(Line2D([], [], color="grey", **_SEED_STYLE))
        labels.append("each seed")
    if any(n >= MIN_CI_RUNS for n in ns):
        from matplotlib.patches import Patch

        handles.append(Patch(color="grey", alpha=0.3))
        labels.append(f"{CONFIDENCE:.0%} bootstrap CI")
    ax.legend(handles, labels, loc=loc, fontsize=9)


def learning_curves(curves: Mapping[str, Sequence[Mapping[int, float]]], path: Path, reps: int = 2000,
                    seed: int = 0) -> Any:
    """``curves[method]`` = one step -> held-out mean solved rate mapping per run."""
    fig, ax = _figure(8, 4.5)
    ax = ax[0, 0]
    col = colours(list(curves))
    drawn: list[float] = []
    ns = []
    for method, runs in curves.items():
        steps, vals = aligned(runs)
        if not len(steps):
            continue
        ns.append(len(runs))
        drawn += _curve(ax, steps, vals, col[method], _seeds_label(method, len(runs)), reps, seed)
    ax.set(xlabel=UPDATES, ylabel=f"held-out mean {SOLVED}", ylim=solved_ylim(drawn))
    ax.set_title("Zero-shot solved rate during training\n" + measure_note(ns), fontsize=11)
    _integer_updates(ax)
    ax.grid(alpha=0.3)
    _curve_legend(ax, ns, "upper left")
    fig.tight_layout()
    return _save(fig, path)


def complexity_curves(curves: Mapping[str, Mapping[str, Sequence[Mapping[int, float]]]], path: Path,
                      generated: Collection[str] = (), reps: int = 2000, seed: int = 0,
                      panels: Sequence[tuple[str, str, str]] | None = None, what: str = "Complexity") -> Any:
    """``curves[method][metric]`` = one step -> value mapping per run, of the levels each run trains on
    (see ``report_cli.complexity``); ``generated``: the methods drawn from their generated levels.
    ``panels``: (metric, title, y label) per panel, COMPLEXITY's by default; ``what`` starts the title."""
    panels = [(key, title, ylabel) for key, _, _, title, ylabel in COMPLEXITY] if panels is None else panels
    fig, axes = _figure(5 * len(panels), 4.4, ncols=len(panels))
    col = colours(list(curves))
    ns: dict[str, int] = {}
    for ax, (key, title, ylabel) in zip(axes[0], panels):
        for method, by_key in curves.items():
            steps, vals = aligned(by_key.get(key, []))
            if not len(steps):
                continue
            ns[method] = len(vals)
            _curve(ax, steps, vals, col[method], _seeds_label(method, len(vals)), reps, seed)
        ax.set(xlabel=UPDATES, ylabel=ylabel, title=title)
        _integer_updates(ax)
        ax.grid(alpha=0.3)
    _curve_legend(axes[0, 0], list(ns.values()), "best")
    which = "population mean of the replayed levels"
    gen = [m for m in curves if m in generated]
    if gen:
        which += f"; {', '.join(gen)} (never replaying): generated levels"
    fig.suptitle(f"{what} of the training levels ({which})\n{measure_note(list(ns.values()))}", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def per_maze_bars(scores: Mapping[str, np.ndarray], mazes: Sequence[str], path: Path,
                  paper: Mapping[str, Mapping[str, float]] | None = None, paper_label: str = "paper",
                  reps: int = 2000, seed: int = 0) -> Any:
    """``scores[method]`` = solved rates [runs, mazes]; ``paper[method][maze]`` = a published mean,
    drawn as a marker on the method's bar."""
    fig, ax = _figure(max(9.0, 0.9 * len(mazes) + 2), 4.8)
    ax = ax[0, 0]
    col = colours(list(scores))
    width = 0.8 / max(1, len(scores))
    x = np.arange(len(mazes))
    drawn: list[float] = []
    seeds_shown = paper_shown = False
    for i, (method, s) in enumerate(scores.items()):
        pos = x + (i - (len(scores) - 1) / 2) * width
        if len(s) >= MIN_CI_RUNS:
            mean, lo, hi = mean_ci(s, reps, seed, CONFIDENCE)
            ax.bar(pos, mean, width, yerr=[mean - lo, hi - mean], capsize=3, color=col[method],
                   label=_seeds_label(method, len(s)))
            drawn += [*hi]
        else:
            mean = s.mean(axis=0)
            ax.bar(pos, mean, width, color=col[method], label=_seeds_label(method, len(s)))
            if len(s) > 1:
                for run in s:
                    ax.scatter(pos, run, s=12, color="black", zorder=3,
                               label=None if seeds_shown else "each seed")
                    seeds_shown = True
            drawn += list(s.ravel())
        marks = [(p, paper[method][m]) for p, m in zip(pos, mazes) if paper and m in paper.get(method, {})]
        if marks:
            ax.scatter(*zip(*marks), marker="D", s=36, facecolor=col[method], edgecolor="black", linewidth=1.2,
                       zorder=4, label=None if paper_shown else paper_label)
            paper_shown = True
            drawn += [1.0]  # published rates run to 1: show the whole range beside them
    ax.set_xticks(x, mazes, rotation=30, ha="right")
    ax.set(xlabel="held-out maze", ylabel=f"final {SOLVED}", ylim=(0, solved_ylim(drawn)[1]))
    ax.set_title("Zero-shot solved rate per held-out maze at the end of training\n"
                 + measure_note([len(s) for s in scores.values()]), fontsize=11)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def level_grid(levels: Mapping[str, Sequence[tuple[object, float]]], path: Path,
               scores: Mapping[str, str] | None = None, generated: Collection[str] = ()) -> Any:
    """``levels[method]`` = [(Level, score)], the fittest first; a row per method. ``scores[method]``
    is the fitness name its levels are ranked by (a key of SCORE_NAMES); ``generated``: the methods
    whose levels are a learned generator's last batch rather than a population."""
    from matplotlib.patches import Patch

    scores = scores or {}
    ncols = max(1, max((len(v) for v in levels.values()), default=1))
    nrows = max(1, len(levels))
    width = max(7.5, 1.6 * ncols + 0.4)  # room for the title and legend with few levels a row
    fig, axes = _figure(width, 1.9 * nrows + 1.2, ncols=ncols, nrows=nrows)
    col = colours(list(levels))
    for row, (method, items) in zip(axes, levels.items()):
        short = SCORE_NAMES.get(scores.get(method, ""), (scores.get(method) or "score",))[0]
        for j, ax in enumerate(row):
            ax.set_xticks([])
            ax.set_yticks([])
            for side in ax.spines.values():
                side.set_visible(False)
            if j < len(items):
                level, score = items[j]
                ax.imshow(render_level(level, tile_size=12))
                ax.set_title(f"{short} {score:.3f}", fontsize=8)
            elif j == 0:
                ax.text(0.05, 0.5, "no final population", transform=ax.transAxes, fontsize=9)
        row[0].set_ylabel(method, color=col[method], fontsize=12, fontweight="bold")
    used = sorted({scores[m] for m in levels if m in scores})
    key = "; ".join(f"{SCORE_NAMES.get(s, (s, s))[0]} = {SCORE_NAMES.get(s, (s, s))[1]}" for s in used)
    title = "Fittest levels of each method's final population, best first"
    gen = [m for m in levels if m in generated]
    if gen:
        title += f" ({', '.join(gen)}: the last generated batch)"
    chars = int(width * 10)  # ~10 characters of 10-pt text an inch
    text = textwrap.fill(title, chars) + (("\n" + textwrap.fill(f"tile titles: the level's score ({key})", chars))
                                          if key else "")
    fig.suptitle(text, fontsize=10)
    fig.legend(handles=[Patch(color=col[m], label=m) for m in levels], loc="lower center",
               ncol=max(1, len(levels)), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def score_by_edits(runs: Mapping[str, Sequence[Mapping[int, float]]], path: Path, score: str = "pvl") -> Any:
    """``runs[method]`` = one {edits from the generator's level: mean score of the buffer's levels}
    per run, at the end of training (the paper's Figure 4b); the mean over runs at each edit count,
    with each run's value as a dot (few seeds: no interval is drawn)."""
    fig, ax = _figure(7.5, 4.4)
    ax = ax[0, 0]
    col = colours(list(runs))
    short, long = SCORE_NAMES.get(score, (score, score))
    width = 0.8 / max(1, len(runs))
    edits = sorted({e for per_run in runs.values() for r in per_run for e in r})
    x = np.arange(len(edits))
    for i, (method, per_run) in enumerate(runs.items()):
        pos = x + (i - (len(runs) - 1) / 2) * width
        vals = np.array([[r.get(e, np.nan) for e in edits] for r in per_run], dtype=np.float64)
        have = np.isfinite(vals).any(axis=0)
        mean = np.full(len(edits), np.nan)
        mean[have] = np.nanmean(vals[:, have], axis=0)
        ax.bar(pos[have], mean[have], width, color=col[method], label=_seeds_label(method, len(per_run)))
        for run in vals:
            ok = np.isfinite(run)
            ax.scatter(pos[ok], run[ok], s=10, color="black", zorder=3)
    ax.set_xticks(x, [str(e) for e in edits])
    ax.set(xlabel="edits from the generated level", ylabel=f"mean {short} of the buffer's levels")
    ax.set_title(f"Replay buffer {short} ({long}) by number of edits, end of training\n"
                 "bars: mean over seeds; dots: each seed", fontsize=11)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
