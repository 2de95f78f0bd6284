"""The report's four figures (matplotlib, Agg, fixed size in pixels, one colour per method throughout).

1. `learning_curves`: held-out mean solved rate vs student updates, mean and a 95% stratified
   bootstrap CI band over seeds (rliable), from the `eval/mean/solved_rate` metric logged in training.
2. `complexity_curves`: the population's mean walls, mean shortest path and fraction solvable vs
   updates, mean and standard error over seeds (the paper's Figure 5a).
3. `per_maze_bars`: final solved rate per held-out maze, mean and standard-error bars (Figure 6).
4. `level_grid`: the fittest levels of each method's final population (Figure 5b).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from evo_ued.common.palette import METHOD_COLOURS, OTHER

DPI = 100
# Colours for methods outside the palette (user algorithms), in order.
_SPARE = ["#000000", "#F0E442", "#8C564B"]

# (population metric, fallback for a method without a population (DR): its generated training levels, label)
COMPLEXITY = (("population/walls_mean", "levels/new/walls", "walls"),
              ("population/shortest_path_mean", "levels/new/shortest_path", "shortest path"),
              ("population/solvable_mean", "levels/new/solvable", "fraction solvable"))


def colours(methods: Sequence[str]) -> dict[str, str]:
    """Each method's colour from :mod:`evo_ued.common.palette` (the UI's too); others get spare colours."""
    spare = iter(_SPARE)
    return {m: METHOD_COLOURS.get(m) or next(spare, OTHER) for m in methods}


def _figure(width_px: int, height_px: int, ncols: int = 1, nrows: int = 1):
    import matplotlib

    matplotlib.use("Agg", force=True)  # headless; before pyplot is imported
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=(width_px / DPI, height_px / DPI), dpi=DPI, squeeze=False)


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=DPI)  # no bbox_inches="tight": the pixel size stays what was asked for
    plt.close(fig)
    return path


def aligned(curves: Sequence[Mapping[int, float]], max_points: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values [runs, steps]) on the steps every run has, thinned to at most ``max_points``."""
    common = sorted(set.intersection(*(set(c) for c in curves))) if curves else []
    if len(common) > max_points:
        idx = np.unique(np.linspace(0, len(common) - 1, max_points).round().astype(int))
        common = [common[i] for i in idx]
    return np.asarray(common), np.asarray([[c[s] for s in common] for c in curves], dtype=np.float64)


def learning_curves(curves: Mapping[str, Sequence[Mapping[int, float]]], path: Path, reps: int = 2000,
                    seed: int = 0) -> Path:
    from rliable import library as rly
    from rliable import metrics

    fig, ax = _figure(800, 450)
    ax = ax[0, 0]
    col = colours(list(curves))
    for method, runs in curves.items():
        steps, vals = aligned(runs)
        if not len(steps):
            continue
        scores = vals[:, None, :]  # rliable's (runs, tasks, points)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            np.random.seed(seed)
            point, ci = rly.get_interval_estimates(
                {method: scores}, lambda s: np.array([metrics.aggregate_mean(s[..., j]) for j in range(s.shape[-1])]),
                reps=reps)
        ax.plot(steps, point[method], color=col[method], label=f"{method} (n={len(runs)})", lw=2)
        ax.fill_between(steps, ci[method][0], ci[method][1], color=col[method], alpha=0.2, lw=0)
    ax.set(xlabel="student updates", ylabel="held-out mean solved rate", ylim=(-0.02, 1.02),
           title="Zero-shot solved rate during training (mean, 95% bootstrap CI over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    fig.tight_layout()
    return _save(fig, path)


def _mean_se(vals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    se = vals.std(axis=0, ddof=1) / np.sqrt(len(vals)) if len(vals) > 1 else np.zeros(vals.shape[1])
    return vals.mean(axis=0), se


def complexity_curves(curves: Mapping[str, Mapping[str, Sequence[Mapping[int, float]]]], path: Path) -> Path:
    """``curves[method][metric]`` = one step -> value mapping per run (of the levels each run trains
    on: see ``report_cli.complexity``)."""
    fig, axes = _figure(1500, 420, ncols=len(COMPLEXITY))
    col = colours(list(curves))
    for ax, (key, _, label) in zip(axes[0], COMPLEXITY):
        for method, by_key in curves.items():
            steps, vals = aligned(by_key.get(key, []))
            if not len(steps):
                continue
            mean, se = _mean_se(vals)
            ax.plot(steps, mean, color=col[method], label=method, lw=2)
            ax.fill_between(steps, mean - se, mean + se, color=col[method], alpha=0.2, lw=0)
        ax.set(xlabel="student updates", title=label)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper left")
    fig.suptitle("Training levels' complexity: population mean (never replaying: generated levels), "
                 "mean ± s.e. over seeds")
    fig.tight_layout()
    return _save(fig, path)


def per_maze_bars(scores: Mapping[str, np.ndarray], mazes: Sequence[str], path: Path) -> Path:
    """``scores[method]`` = solved rates [runs, mazes]."""
    fig, ax = _figure(max(900, 90 * len(mazes) + 200), 480)
    ax = ax[0, 0]
    col = colours(list(scores))
    width = 0.8 / max(1, len(scores))
    x = np.arange(len(mazes))
    for i, (method, s) in enumerate(scores.items()):
        mean, se = _mean_se(s)
        ax.bar(x + (i - (len(scores) - 1) / 2) * width, mean, width, yerr=se, capsize=3, color=col[method],
               label=f"{method} (n={len(s)})")
    ax.set_xticks(x, mazes, rotation=30, ha="right")
    ax.set(ylabel="solved rate", ylim=(0, 1.05), title="Zero-shot solved rate per held-out maze (mean ± standard error)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def level_grid(levels: Mapping[str, Sequence[tuple[object, float]]], path: Path) -> Path:
    """``levels[method]`` = [(Level, score)], the fittest first; a row per method."""
    from evo_ued.levels.render import render_level

    ncols = max(1, max((len(v) for v in levels.values()), default=1))
    fig, axes = _figure(160 * ncols + 40, 190 * max(1, len(levels)), ncols=ncols, nrows=max(1, len(levels)))
    col = colours(list(levels))
    for row, (method, items) in zip(axes, levels.items()):
        for j, ax in enumerate(row):
            ax.set_xticks([])
            ax.set_yticks([])
            for side in ax.spines.values():
                side.set_visible(False)
            if j < len(items):
                level, score = items[j]
                ax.imshow(render_level(level, tile_size=12))
                ax.set_title(f"score {score:.3f}", fontsize=9)
            elif j == 0:
                ax.text(0.05, 0.5, "no final population", transform=ax.transAxes, fontsize=9)
        row[0].set_ylabel(method, color=col[method], fontsize=12, fontweight="bold")
    fig.suptitle("Fittest levels of each method's final population (PAIRED, Minimax: last generated batch)")
    fig.tight_layout()
    return _save(fig, path)
