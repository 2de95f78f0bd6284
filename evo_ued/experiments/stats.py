"""Statistics across runs for `evo-ued eval`, as the ACCEL paper reports them.

- `mean_stderr`: mean and standard error (sample std, ddof=1, over sqrt(n)): the tables' "mean (se)".
- `iqm`: interquartile mean, scipy's `trim_mean(x, 0.25)` as rliable's `aggregate_iqm`.
- `iqm_ci`: IQM with a percentile confidence interval from rliable's stratified bootstrap: runs are
  resampled with replacement independently within each task. Own numpy implementation: the
  `rliable` package would pull arch, statsmodels and seaborn for these few lines.
- `mean_ci`: the mean over runs of each column with a percentile bootstrap CI (runs resampled), the
  report figures' one uncertainty measure; `MIN_CI_RUNS` is the fewest runs it is drawn for.
- `welch`: Welch's unequal-variance t-test, two-sided, the test the paper marks its tables with.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from scipy.stats import t as student_t
from scipy.stats import trim_mean

# Bootstrap replicates computed per block, to bound memory at ~ block * runs * tasks floats.
_BLOCK = 1000
# With 2 runs a bootstrap has 3 distinct replicates of the mean: its "CI" is the runs' range, not an
# interval estimate. Below this many runs the figures show each run instead.
MIN_CI_RUNS = 3


def _finite_1d(values: Iterable[float] | np.ndarray, what: str) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        raise ValueError(f"{what}: need at least one value, got none")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what}: values must be finite, got {x[~np.isfinite(x)][:3].tolist()}")
    return x


def mean_stderr(values: Iterable[float] | np.ndarray) -> tuple[float, float]:
    """(mean, standard error); the standard error is 0 for a single value."""
    x = _finite_1d(values, "mean_stderr")
    if x.size == 1:
        return float(x[0]), 0.0
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size))


def welch(a: Iterable[float] | np.ndarray, b: Iterable[float] | np.ndarray) -> tuple[float, float, float]:
    """(t, degrees of freedom, two-sided p) of Welch's t-test of mean(a) = mean(b).

    t = (mean a - mean b) / sqrt(va/na + vb/nb) with sample variances (ddof=1), and the
    Welch-Satterthwaite degrees of freedom. Both groups equal and constant: t 0, p 1 (no evidence of a
    difference). Constant but different: t infinite, p 0."""
    x, y = _finite_1d(a, "welch"), _finite_1d(b, "welch")
    if x.size < 2 or y.size < 2:
        raise ValueError(f"welch: need at least 2 values a side, got {x.size} and {y.size}")
    qa, qb = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    diff = float(x.mean() - y.mean())
    if qa + qb == 0:
        return (0.0, math.inf, 1.0) if diff == 0 else (math.copysign(math.inf, diff), math.inf, 0.0)
    t = diff / math.sqrt(qa + qb)
    df = (qa + qb) ** 2 / (qa ** 2 / (x.size - 1) + qb ** 2 / (y.size - 1))
    return t, float(df), float(2 * student_t.sf(abs(t), df))


def iqm(values: Iterable[float] | np.ndarray) -> float:
    """Interquartile mean: the mean after cutting int(0.25 n) values from each end."""
    return float(trim_mean(_finite_1d(values, "iqm"), 0.25))


def iqm_ci(
    scores: np.ndarray, reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float, float]:
    """(IQM, lo, hi) of `scores` `[runs, tasks]`, with a stratified-bootstrap percentile CI.

    The IQM pools all runs x tasks scores. Each replicate draws `runs` run indices with replacement
    for every task separately (rliable's `StratifiedBootstrap`), and `lo`/`hi` are the
    (1 -/+ confidence)/2 percentiles of the replicates' IQMs.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or s.shape[0] < 1 or s.shape[1] < 1:
        raise ValueError(f"scores must be a [runs, tasks] array with runs, tasks >= 1, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("scores must be finite")
    _check_bootstrap(reps, confidence)
    runs, tasks = s.shape
    rng = np.random.default_rng(seed)
    boot = np.empty(int(reps))
    cols = np.arange(tasks)
    for start in range(0, int(reps), _BLOCK):
        n = min(_BLOCK, int(reps) - start)
        idx = rng.integers(0, runs, size=(n, runs, tasks))
        sample = s[idx, cols]  # [n, runs, tasks]: task t's column resampled from its own runs
        boot[start : start + n] = trim_mean(sample.reshape(n, -1), 0.25, axis=1)
    alpha = 1.0 - confidence
    lo, hi = np.percentile(boot, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return iqm(s), float(lo), float(hi)


def _check_bootstrap(reps: int, confidence: float) -> None:
    if int(reps) != reps or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def mean_ci(
    values: np.ndarray, reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, lo, hi) per column of ``values`` ``[runs, points]``: the mean over runs and the
    (1 -/+ confidence)/2 percentiles of the means of ``reps`` resamples of the runs (with replacement,
    the same draw for every column, since a run's points are one curve)."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or v.shape[0] < 1:
        raise ValueError(f"values must be a [runs, points] array with runs >= 1, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values must be finite")
    _check_bootstrap(reps, confidence)
    rng = np.random.default_rng(seed)
    boot = np.empty((int(reps), v.shape[1]))
    for start in range(0, int(reps), _BLOCK):
        n = min(_BLOCK, int(reps) - start)
        idx = rng.integers(0, v.shape[0], size=(n, v.shape[0]))
        boot[start : start + n] = v[idx].mean(axis=1)
    alpha = 1.0 - confidence
    lo, hi = np.percentile(boot, [100 * alpha / 2, 100 * (1 - alpha / 2)], axis=0)
    return v.mean(axis=0), lo, hi
