"""evo_ued.experiments.stats on hand-computed cases."""

import math

import numpy as np
import pytest

from evo_ued.experiments.stats import iqm, iqm_ci, mean_stderr, welch


def test_mean_stderr_hand_computed():
    # mean 2.5; squared deviations 2.25+0.25+0.25+2.25 = 5; var = 5/3; se = sqrt(5/3)/2
    m, se = mean_stderr([1, 2, 3, 4])
    assert m == 2.5
    assert se == pytest.approx(math.sqrt(5 / 3) / 2, rel=1e-12)
    # five runs of solved rates, as in the paper's tables
    m, se = mean_stderr(np.array([0.9, 0.8, 1.0, 0.7, 0.6]))
    assert m == pytest.approx(0.8)
    assert se == pytest.approx(math.sqrt(0.1 / 4) / math.sqrt(5))
    assert mean_stderr([0.42]) == (0.42, 0.0)


def test_mean_stderr_rejects_bad_input():
    with pytest.raises(ValueError, match="at least one value"):
        mean_stderr([])
    with pytest.raises(ValueError, match="finite"):
        mean_stderr([1.0, float("nan")])


def test_iqm_hand_computed():
    assert iqm(range(1, 9)) == 4.5  # n=8: cut 2 per end -> mean(3, 4, 5, 6)
    assert iqm(range(1, 11)) == 5.5  # n=10: cut int(2.5)=2 per end -> mean(3..8)
    assert iqm([0, 0, 0, 0, 10, 10, 10, 100]) == 5.0  # the outlier 100 is cut
    assert iqm([100, 0, 10, 0, 10, 0, 10, 0]) == 5.0  # order does not matter
    assert iqm([3.0]) == 3.0 and iqm([1.0, 2.0, 3.0]) == 2.0  # n<4: nothing cut
    assert iqm(np.array([[1, 2], [3, 4]])) == 2.5  # pooled over all entries


def test_iqm_ci_two_runs_one_task_exact_distribution():
    # Replicates of runs {0, 1}: (0,0) (0,1) (1,0) (1,1), IQM of 2 values = their mean
    # -> 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4.
    scores = np.array([[0.0], [1.0]])
    point, lo, hi = iqm_ci(scores, reps=4000, seed=1)
    assert (point, lo, hi) == (0.5, 0.0, 1.0)
    # A 40% interval is the 30th..70th percentile: both fall on 0.5 (P(0)=.25<.3, P(<=.5)=.75>.7).
    assert iqm_ci(scores, reps=4000, seed=1, confidence=0.4) == (0.5, 0.5, 0.5)


def test_iqm_ci_resamples_within_tasks():
    # Each task's runs agree, tasks differ: a stratified bootstrap has nothing to resample
    # (every replicate is the data itself), a pooled bootstrap over all cells would vary.
    scores = np.tile(np.array([0.0, 0.2, 0.5, 0.9, 1.0]), (5, 1))  # [5 runs, 5 tasks]
    point, lo, hi = iqm_ci(scores, reps=500)
    assert point == lo == hi == pytest.approx(iqm([0.2, 0.5, 0.9] * 5 + [0.0, 1.0] * 5))


def test_iqm_ci_single_run_is_degenerate_and_seeded():
    one = np.array([[0.1, 0.7, 0.3, 0.9]])
    assert iqm_ci(one) == (iqm(one), iqm(one), iqm(one))
    rng = np.random.default_rng(3)
    scores = rng.uniform(size=(5, 12))
    a, b = iqm_ci(scores, seed=7), iqm_ci(scores, seed=7)
    assert a == b
    point, lo, hi = a
    assert point == iqm(scores) and lo < point < hi
    assert iqm_ci(scores, seed=8)[1:] != a[1:]
    # a wider interval contains a narrower one
    _, lo50, hi50 = iqm_ci(scores, seed=7, confidence=0.5)
    assert lo <= lo50 <= hi50 <= hi


def test_iqm_ci_blocks_do_not_change_the_distribution():
    # reps above the 1000-replicate block: the two-point case must keep its exact quantiles.
    scores = np.array([[0.0], [1.0]])
    point, lo, hi = iqm_ci(scores, reps=2500, seed=0, confidence=0.4)
    assert (lo, hi) == (0.5, 0.5)


def test_iqm_ci_rejects_bad_input():
    with pytest.raises(ValueError, match=r"\[runs, tasks\]"):
        iqm_ci(np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="confidence"):
        iqm_ci(np.ones((2, 2)), confidence=1.5)
    with pytest.raises(ValueError, match="reps"):
        iqm_ci(np.ones((2, 2)), reps=0)
    with pytest.raises(ValueError, match="finite"):
        iqm_ci(np.array([[1.0, np.inf]]))


def test_mean_ci_resamples_whole_runs():
    from evo_ued.experiments.stats import mean_ci

    # Two runs, two points: a replicate is runs (0,0), (0,1), (1,0) or (1,1), the same draw for both
    # points, so the 95% interval spans each point's two values and the mean is the plain mean.
    v = np.array([[0.0, 10.0], [1.0, 20.0]])
    mean, lo, hi = mean_ci(v, reps=4000, seed=2)
    assert mean.tolist() == [0.5, 15.0] and lo.tolist() == [0.0, 10.0] and hi.tolist() == [1.0, 20.0]
    # A 40% interval: both percentiles fall on the middle replicate (P(low) = 1/4 < 0.3).
    _, lo, hi = mean_ci(v, reps=4000, seed=2, confidence=0.4)
    assert lo.tolist() == hi.tolist() == [0.5, 15.0]
    same = np.tile([0.2, 0.4], (5, 1))
    assert all(x.tolist() == pytest.approx([0.2, 0.4]) for x in mean_ci(same))
    with pytest.raises(ValueError, match="runs, points"):
        mean_ci(np.zeros(3))


def test_welch_hand_computed():
    # a: mean 2, variance 1; b: mean 7, variance 20/3. va/na + vb/nb = 1/3 + 5/3 = 2.
    t, df, p = welch([1, 2, 3], [4, 6, 8, 10])
    assert t == pytest.approx(-5 / math.sqrt(2))
    assert df == pytest.approx(4 / ((1 / 3) ** 2 / 2 + (5 / 3) ** 2 / 3))  # 216/53
    from scipy.stats import ttest_ind

    ref = ttest_ind([1, 2, 3], [4, 6, 8, 10], equal_var=False)
    assert p == pytest.approx(ref.pvalue) and 0.02 < p < 0.03


def test_welch_degenerate_and_bad_input():
    assert welch([0.5, 0.5], [0.5, 0.5]) == (0.0, math.inf, 1.0)
    t, _, p = welch([1.0, 1.0], [0.0, 0.0])
    assert t == math.inf and p == 0.0
    with pytest.raises(ValueError, match="at least 2 values"):
        welch([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        welch([1.0, math.nan], [1.0, 2.0])
