"""soar_core.report.stats against hand values and rliable's published definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from soar_core.report import stats

# ----------------------------------------------------------------------------- IQM


def test_trim_mean_hand_values() -> None:
    # n = 8: cut int(0.25 * 8) = 2 from each end -> mean(3, 4, 5, 6)
    assert stats.trim_mean(np.arange(1, 9), 0.25) == pytest.approx(4.5)
    # n = 10: cut int(2.5) = 2 -> mean(3..8)
    assert stats.trim_mean(np.arange(1, 11), 0.25) == pytest.approx(5.5)
    # outliers do not move it: n = 6, cut 1 -> mean(0, 1, 2, 3)
    assert stats.trim_mean([100, 0, 3, 2, 1, -50], 0.25) == pytest.approx(1.5)
    # n = 3: cut 0 -> plain mean
    assert stats.trim_mean([1, 2, 6], 0.25) == pytest.approx(3.0)


def test_trim_mean_matches_scipy() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(1)
    for n in (1, 2, 3, 4, 5, 7, 10, 13, 50):
        x = rng.standard_cauchy(n)
        assert stats.trim_mean(x, 0.25) == pytest.approx(scipy_stats.trim_mean(x, 0.25))
    m = rng.normal(size=(7, 4))
    assert stats.trim_mean(m, 0.25, axis=1) == pytest.approx(
        scipy_stats.trim_mean(m, 0.25, axis=1)
    )


def test_iqm_flattens_runs_by_tasks() -> None:
    # rliable: trim_mean(scores, 0.25, axis=None) on the (runs x tasks) matrix
    scores = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]])
    assert stats.iqm(scores) == pytest.approx(4.5)
    # a list of tasks with unequal numbers of runs is concatenated
    assert stats.iqm([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0, 7.0, 8.0]]) == pytest.approx(4.5)
    # NaN scores are missing runs
    assert stats.iqm([[1.0, np.nan, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]]) == pytest.approx(4.5)
    assert math.isnan(stats.iqm([[np.nan]]))


def test_aggregate_mean_weights_tasks_equally() -> None:
    assert stats.aggregate_mean([[0.0, 0.0, 0.0, 0.0], [1.0]]) == pytest.approx(0.5)


# ----------------------------------------------------------------------------- bootstrap


def test_stratified_bootstrap_stays_within_tasks() -> None:
    # task A: all 0, task B: all 1, 5 runs each. Resampling within tasks keeps 5 zeros and
    # 5 ones in every replicate, so the IQM is exactly 0.5 every time; pooling runs would not.
    tasks = [np.zeros(5), np.ones(5)]
    ci = stats.stratified_bootstrap_ci(tasks, "iqm", n_boot=500, seed=3)
    assert (ci.point, ci.low, ci.high) == (0.5, 0.5, 0.5)

    seen: list[tuple[int, int]] = []

    def check(resampled: list[np.ndarray]) -> float:
        assert [r.size for r in resampled] == [5, 5]
        assert np.all(resampled[0] == 0) and np.all(resampled[1] == 1)
        seen.append((resampled[0].size, resampled[1].size))
        return 0.0

    stats.stratified_bootstrap_ci(tasks, check, n_boot=50, seed=0)
    assert len(seen) == 51  # point estimate + 50 replicates


def test_bootstrap_vectorised_iqm_equals_callable() -> None:
    rng = np.random.default_rng(0)
    tasks = [rng.normal(size=5), rng.normal(2, size=7), rng.normal(-1, size=3)]
    a = stats.stratified_bootstrap_ci(tasks, "iqm", n_boot=300, seed=11)
    b = stats.stratified_bootstrap_ci(tasks, stats.iqm, n_boot=300, seed=11)
    assert a == b
    m1 = stats.stratified_bootstrap_ci(tasks, "mean", n_boot=300, seed=11)
    m2 = stats.stratified_bootstrap_ci(tasks, stats.aggregate_mean, n_boot=300, seed=11)
    assert m1.point == pytest.approx(m2.point)
    assert (m1.low, m1.high) == pytest.approx((m2.low, m2.high))


def test_bootstrap_interval_of_mean_matches_normal_theory() -> None:
    rng = np.random.default_rng(5)
    x = rng.normal(10.0, 2.0, size=400)
    ci = stats.stratified_bootstrap_ci([x], "mean", n_boot=4000, seed=1)
    half = 1.96 * x.std(ddof=1) / math.sqrt(x.size)
    assert ci.point == pytest.approx(x.mean())
    assert ci.low == pytest.approx(x.mean() - half, abs=0.05)
    assert ci.high == pytest.approx(x.mean() + half, abs=0.05)


def test_iqm_interval_hand_case() -> None:
    # one task, runs (0, 0, 0, 1): the IQM of a resample of 4 is the mean of its 2nd and 3rd
    # order statistics. With k ~ Binomial(4, 1/4) ones drawn: IQM = 0 for k <= 1, 0.5 for
    # k = 2 and 1 for k >= 3.
    ci = stats.stratified_bootstrap_ci([[0.0, 0.0, 0.0, 1.0]], "iqm", n_boot=20000, seed=2)
    assert ci.point == 0.0
    assert ci.low == 0.0
    # P(IQM = 1) = P(k >= 3) = 13/256 ~ 5.1% > 2.5%, so the 97.5% quantile is 1
    assert ci.high == 1.0


def test_percentile_interval_keeps_infinity() -> None:
    lo, hi = stats._percentile_interval(np.array([1.0] * 90 + [np.inf] * 10), 0.05)
    assert lo == 1.0 and math.isinf(hi)


def test_t_quantile() -> None:
    assert stats.t_quantile_975(4) == pytest.approx(2.776)
    assert stats.t_quantile_975(100) == pytest.approx(1.96)
    assert math.isnan(stats.t_quantile_975(0))


# ----------------------------------------------------------------------------- PoI


def test_probability_of_improvement_hand_values() -> None:
    assert stats.probability_of_improvement([[1.0, 1.0]], [[1.0, 1.0]]) == 0.5
    # (1 vs 1 tie 1/2) + (1 vs 3: 0) + (2 vs 1: 1) + (2 vs 3: 0) = 1.5 / 4
    assert stats.probability_of_improvement([[1.0, 2.0]], [[1.0, 3.0]]) == pytest.approx(0.375)
    # averaged over tasks: 1 in the first, 0 in the second
    assert stats.probability_of_improvement([[5.0], [0.0]], [[1.0], [9.0]]) == 0.5


def test_probability_of_improvement_matches_mann_whitney() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(4)
    x, y = rng.integers(0, 5, 9).astype(float), rng.integers(0, 5, 6).astype(float)
    u = scipy_stats.mannwhitneyu(x, y, alternative="greater").statistic
    assert stats.probability_of_improvement([x], [y]) == pytest.approx(u / (x.size * y.size))


def test_poi_identical_is_half_dominating_is_one() -> None:
    rng = np.random.default_rng(0)
    tasks = [rng.normal(size=10), rng.normal(size=10)]
    same = stats.probability_of_improvement_ci(tasks, tasks, n_boot=500, seed=0)
    assert same.point == 0.5
    assert same.low < 0.5 < same.high
    better = [t + 100 for t in tasks]
    dom = stats.probability_of_improvement_ci(better, tasks, n_boot=500, seed=0)
    assert (dom.point, dom.low, dom.high) == (1.0, 1.0, 1.0)
    worse = stats.probability_of_improvement_ci(tasks, better, n_boot=100, seed=0)
    assert worse.point == 0.0


# ----------------------------------------------------------------------------- steps to reach


def test_steps_to_reach_interpolates() -> None:
    steps, curve = [0, 10, 20, 30], [0.0, 0.2, 0.6, 1.0]
    assert stats.steps_to_reach(steps, curve, 0.4) == pytest.approx(15.0)
    assert stats.steps_to_reach(steps, curve, 0.4, interpolate=False) == 20.0
    assert stats.steps_to_reach(steps, curve, 0.6) == pytest.approx(20.0)
    assert stats.steps_to_reach(steps, curve, -1.0) == 0.0  # first evaluation already above
    assert math.isnan(stats.steps_to_reach(steps, curve, 1.5))  # never
    # non-monotone: the FIRST crossing counts
    assert stats.steps_to_reach([0, 10, 20, 30], [0, 1, 0, 1], 0.5) == pytest.approx(5.0)
    # NaN evaluations are "not reached" and never an interpolation end
    assert stats.steps_to_reach([0, 10, 20], [0.0, np.nan, 1.0], 0.5) == pytest.approx(20.0)


def test_steps_to_reach_batch_matches_scalar() -> None:
    rng = np.random.default_rng(2)
    steps = np.arange(0, 100, 10)
    curves = np.cumsum(rng.random((20, steps.size)), axis=1)
    targets = rng.random(20) * 6
    batch = stats.steps_to_reach_batch(steps, curves, targets)
    single = [stats.steps_to_reach(steps, c, t) for c, t in zip(curves, targets, strict=True)]
    np.testing.assert_allclose(batch, single)


def _linear_seeds(steps: np.ndarray, end: float, n: int, noise: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    base = np.minimum(1.0, steps / end)
    return base[None, :] + noise * rng.normal(size=(n, 1))


def test_sample_efficiency_half_shift_gives_half() -> None:
    steps = np.arange(0, 1001, 10, dtype=float)
    baseline = _linear_seeds(steps, 1000.0, 5)  # reaches its final 1.0 at step 1000
    method = _linear_seeds(steps, 500.0, 5)  # the same curve at half the steps
    res = stats.sample_efficiency_ratio([(steps, method)], [(steps, baseline)], n_boot=200)
    assert res.target == pytest.approx(1.0)
    assert res.steps_baseline == pytest.approx(1000.0)
    assert res.steps_method == pytest.approx(500.0)
    assert (res.ratio, res.ci_low, res.ci_high) == pytest.approx((0.5, 0.5, 0.5))


def test_sample_efficiency_interval_over_seeds() -> None:
    steps = np.arange(0, 1001, 10, dtype=float)
    base_curve = np.clip(steps / 1000.0, 0, 1) * 0.8
    rng = np.random.default_rng(0)
    baseline = base_curve + 0.01 * rng.normal(size=(8, 1))
    method = np.interp(2 * steps, steps, base_curve) + 0.01 * rng.normal(size=(8, 1))
    method = np.where(steps[None, :] <= 500, method, method[:, [50]] + 0.2 * (steps - 500) / 500)
    res = stats.sample_efficiency_ratio([(steps, method)], [(steps, baseline)], n_boot=500)
    assert 0.4 < res.ratio < 0.6
    assert res.ci_low <= res.ratio <= res.ci_high
    # several tasks: the across-task average curve is used
    two = stats.sample_efficiency_ratio(
        [(steps, method), (steps, method)], [(steps, baseline), (steps, baseline)], n_boot=100
    )
    assert two.ratio == pytest.approx(res.ratio)


def test_sample_efficiency_never_and_threshold() -> None:
    steps = np.arange(0, 101, 10, dtype=float)
    baseline = _linear_seeds(steps, 100.0, 3)
    flat = np.full((3, steps.size), 0.2)
    res = stats.sample_efficiency_ratio([(steps, flat)], [(steps, baseline)], n_boot=50)
    assert math.isnan(res.ratio) and math.isnan(res.steps_method)
    assert math.isinf(res.ci_high)
    th = stats.sample_efficiency_ratio(
        [(steps, _linear_seeds(steps, 50.0, 3))], [(steps, baseline)], target=0.9, n_boot=50
    )
    assert th.target == 0.9
    assert th.steps_baseline == pytest.approx(90.0)
    assert th.ratio == pytest.approx(0.5)


def test_bootstrap_mean_curves_are_means_of_seeds() -> None:
    m = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    boot = stats.bootstrap_mean_curves(m, 100, np.random.default_rng(0))
    assert boot.shape == (100, 2)
    # each replicate is the mean of three rows drawn from {0, 1, 2}: a multiple of 1/3
    np.testing.assert_allclose(boot * 3, np.round(boot * 3), atol=1e-12)
    assert boot.min() >= 0 and boot.max() <= 2
