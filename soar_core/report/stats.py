"""Aggregate statistics for learning curves: IQM, stratified bootstrap, probability of
improvement and steps-to-reach / sample-efficiency ratios.

The definitions follow rliable (Agarwal et al., 2021, "Deep RL at the edge of the statistical
precipice") without depending on it (rliable does not import with pandas 3):

* IQM = ``scipy.stats.trim_mean(scores, 0.25, axis=None)`` on the flattened runs x tasks scores,
  i.e. drop ``int(0.25 * N)`` values from each end of the sorted scores and average the rest.
* Stratified bootstrap: resample the runs of every task independently, with replacement, keeping
  each task's number of runs; the 95% interval is the percentile interval of the statistic.
* Probability of improvement P(X > Y): per task, the Mann-Whitney U statistic divided by n * m
  (ties count 1/2), averaged over tasks; its interval resamples X and Y independently within
  each task.

Only numpy is needed here; scipy is used by the tests as a reference when it is installed.
Scores given per task may contain NaN: they are dropped (a NaN final score is a missing run).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

ArrayLike = np.ndarray | Sequence[float]
PerTask = Sequence[ArrayLike]

__all__ = [
    "Interval",
    "t_quantile_975",
    "trim_mean",
    "iqm",
    "aggregate_mean",
    "as_tasks",
    "bootstrap_indices",
    "stratified_bootstrap_ci",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "steps_to_reach",
    "steps_to_reach_batch",
    "bootstrap_mean_curves",
    "sample_efficiency_ratio",
    "SampleEfficiency",
]


@dataclass(frozen=True)
class Interval:
    """A point estimate with a (1 - alpha) percentile interval."""

    point: float
    low: float
    high: float


# 97.5% quantiles of Student's t for 1..30 degrees of freedom (two-sided 95% band); beyond 30
# the normal value is within 2%. Hard-coded so that the report does not need scipy.
_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def t_quantile_975(df: int | np.ndarray) -> np.ndarray:
    """97.5% Student-t quantile (for a 95% band of a seed mean with n - 1 dof); NaN for df < 1."""
    d = np.asarray(df)
    table = np.asarray((np.nan,) + _T975)
    out = np.where(d > 30, 1.96, table[np.clip(d, 0, 30).astype(int)])
    return out


def trim_mean(x: ArrayLike, proportion: float = 0.25, axis: int | None = None) -> np.ndarray:
    """Trimmed mean with scipy.stats.trim_mean's semantics (cut ``int(p * n)`` from each end).

    ``axis=None`` flattens first, as rliable's IQM does for a runs x tasks matrix.
    """
    a = np.asarray(x, dtype=float)
    if axis is None:
        a = a.ravel()
        axis = 0
    n = a.shape[axis]
    if n == 0:
        return np.asarray(np.nan)
    cut = int(proportion * n)
    if cut >= n - cut:
        raise ValueError("proportion too big for trim_mean")
    a = np.sort(a, axis=axis)
    sl = [slice(None)] * a.ndim
    sl[axis] = slice(cut, n - cut)
    return np.mean(a[tuple(sl)], axis=axis)


def as_tasks(scores: ArrayLike | PerTask) -> list[np.ndarray]:
    """Normalise input to a list of 1-D per-task arrays without NaN.

    A 2-D array is read as rliable's (num_runs x num_tasks) matrix; a 1-D array is one task;
    a list of arrays is one array per task (tasks may have different numbers of runs).
    """
    if isinstance(scores, np.ndarray):
        if scores.ndim == 1:
            tasks = [scores]
        elif scores.ndim == 2:
            tasks = [scores[:, j] for j in range(scores.shape[1])]
        else:
            raise ValueError("scores must be 1-D, 2-D (runs x tasks) or a list of arrays")
    else:
        seq = list(scores)
        if seq and np.ndim(seq[0]) == 0:
            tasks = [np.asarray(seq, dtype=float)]
        else:
            tasks = [np.asarray(t, dtype=float).ravel() for t in seq]
    out = [np.asarray(t, dtype=float) for t in tasks]
    return [t[~np.isnan(t)] for t in out]


def iqm(scores: ArrayLike | PerTask) -> float:
    """Interquartile mean of all runs of all tasks (rliable's ``aggregate_iqm``)."""
    tasks = [t for t in as_tasks(scores) if t.size]
    if not tasks:
        return float("nan")
    return float(trim_mean(np.concatenate(tasks), 0.25))


def aggregate_mean(scores: ArrayLike | PerTask) -> float:
    """Mean over tasks of the per-task mean (rliable's ``aggregate_mean``).

    With unequal numbers of runs this weights every task equally, which is what a cross-env
    average should do.
    """
    tasks = [t for t in as_tasks(scores) if t.size]
    if not tasks:
        return float("nan")
    return float(np.mean([t.mean() for t in tasks]))


def bootstrap_indices(
    sizes: Sequence[int], n_boot: int, rng: np.random.Generator
) -> list[np.ndarray]:
    """For each task, an (n_boot, n_task) array of resampled run indices (with replacement).

    Drawing task by task is what makes the bootstrap stratified: runs never move between tasks.
    """
    return [rng.integers(0, n, size=(n_boot, n)) for n in sizes]


def _percentile_interval(samples: np.ndarray, alpha: float) -> tuple[float, float]:
    """Percentile interval (numpy's default linear quantile); +inf samples are kept, so an
    interval side that falls among them is +inf (unbounded). NaN samples are dropped."""
    s = np.sort(np.asarray(samples, dtype=float))
    s = s[~np.isnan(s)]
    if s.size == 0:
        return float("nan"), float("nan")
    out = []
    for q in (alpha / 2, 1 - alpha / 2):
        h = (s.size - 1) * q
        lo_i, hi_i = math.floor(h), math.ceil(h)
        a, b = s[lo_i], s[hi_i]
        out.append(float(b) if np.isinf(b) else float(a + (h - lo_i) * (b - a)))
    return out[0], out[1]


def stratified_bootstrap_ci(
    scores: ArrayLike | PerTask,
    statistic: str | Callable[[list[np.ndarray]], float] = "iqm",
    n_boot: int = 2000,
    seed: int = 0,
    alpha: float = 0.05,
) -> Interval:
    """Point estimate and stratified-bootstrap percentile interval of an aggregate statistic.

    ``statistic`` is ``"iqm"``, ``"mean"`` (vectorised) or a callable that receives the list of
    resampled per-task arrays. The same indices are drawn whatever the statistic, so a callable
    computing the IQM gives exactly the vectorised answer for the same seed.
    """
    tasks = [t for t in as_tasks(scores) if t.size]
    if not tasks:
        return Interval(float("nan"), float("nan"), float("nan"))
    if isinstance(statistic, str):
        if statistic not in ("iqm", "mean"):
            raise ValueError(f"unknown statistic {statistic!r}")
        fn: Callable[[list[np.ndarray]], float] = iqm if statistic == "iqm" else aggregate_mean
    else:
        fn = statistic
    point = float(fn(tasks))
    rng = np.random.default_rng(seed)
    idx = bootstrap_indices([t.size for t in tasks], n_boot, rng)
    if statistic == "iqm":
        resampled = np.concatenate([t[i] for t, i in zip(tasks, idx, strict=True)], axis=1)
        reps = trim_mean(resampled, 0.25, axis=1)
    elif statistic == "mean":
        reps = np.mean([t[i].mean(axis=1) for t, i in zip(tasks, idx, strict=True)], axis=0)
    else:
        reps = np.array(
            [fn([t[i[b]] for t, i in zip(tasks, idx, strict=True)]) for b in range(n_boot)]
        )
    lo, hi = _percentile_interval(reps, alpha)
    return Interval(point, lo, hi)


def _poi_task(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y)/2 for batches: x (B, n), y (B, m) -> (B,). Chunked to bound memory."""
    b, n = x.shape
    m = y.shape[1]
    out = np.empty(b)
    chunk = max(1, 4_000_000 // max(1, n * m))
    for s in range(0, b, chunk):
        xs = x[s : s + chunk, :, None]
        ys = y[s : s + chunk, None, :]
        out[s : s + chunk] = ((xs > ys).sum(axis=(1, 2)) + 0.5 * (xs == ys).sum(axis=(1, 2))) / (
            n * m
        )
    return out


def probability_of_improvement(x: ArrayLike | PerTask, y: ArrayLike | PerTask) -> float:
    """Average over tasks of P(X > Y) with ties counting 1/2 (= U / (n m) of Mann-Whitney).

    Tasks where either method has no runs are skipped; NaN when none remain.
    """
    xt, yt = as_tasks(x), as_tasks(y)
    if len(xt) != len(yt):
        raise ValueError("x and y must have the same number of tasks")
    vals = [
        float(_poi_task(a[None, :], b[None, :])[0])
        for a, b in zip(xt, yt, strict=True)
        if a.size and b.size
    ]
    return float(np.mean(vals)) if vals else float("nan")


def probability_of_improvement_ci(
    x: ArrayLike | PerTask,
    y: ArrayLike | PerTask,
    n_boot: int = 2000,
    seed: int = 0,
    alpha: float = 0.05,
) -> Interval:
    """P(X > Y) with a stratified bootstrap interval: X and Y runs are resampled independently
    within each task (rliable's StratifiedIndependentBootstrap)."""
    xt, yt = as_tasks(x), as_tasks(y)
    if len(xt) != len(yt):
        raise ValueError("x and y must have the same number of tasks")
    pairs = [(a, b) for a, b in zip(xt, yt, strict=True) if a.size and b.size]
    if not pairs:
        return Interval(float("nan"), float("nan"), float("nan"))
    point = float(np.mean([_poi_task(a[None, :], b[None, :])[0] for a, b in pairs]))
    rng = np.random.default_rng(seed)
    reps = np.zeros(n_boot)
    for a, b in pairs:
        ia = rng.integers(0, a.size, size=(n_boot, a.size))
        ib = rng.integers(0, b.size, size=(n_boot, b.size))
        reps += _poi_task(a[ia], b[ib])
    reps /= len(pairs)
    lo, hi = _percentile_interval(reps, alpha)
    return Interval(point, lo, hi)


# --------------------------------------------------------------------------- steps to reach


def steps_to_reach_batch(
    steps: ArrayLike, curves: np.ndarray, targets: ArrayLike, interpolate: bool = True
) -> np.ndarray:
    """First step at which each curve (row of ``curves``, shape (B, G)) reaches its target.

    With ``interpolate`` (the default) the crossing is placed by linear interpolation between
    the last evaluation below the target and the first at/above it, which removes the
    evaluation-interval quantisation from ratios; a curve already at/above the target at its
    first evaluation returns that first step (no extrapolation before the data). Without it,
    the answer is the first evaluation step at/above the target. NaN where never reached.
    NaN points are treated as "not reached" and never used as an interpolation end.
    """
    s = np.asarray(steps, dtype=float)
    c = np.atleast_2d(np.asarray(curves, dtype=float))
    t = np.broadcast_to(np.asarray(targets, dtype=float), (c.shape[0],))
    if c.shape[1] != s.size:
        raise ValueError("curves and steps have different lengths")
    out = np.full(c.shape[0], np.nan)
    if s.size == 0:
        return out
    tol = 1e-9 * np.maximum(1.0, np.abs(t))
    with np.errstate(invalid="ignore"):
        hit = c >= (t - tol)[:, None]
    hit &= ~np.isnan(c)
    any_hit = hit.any(axis=1) & ~np.isnan(t)
    first = np.argmax(hit, axis=1)
    rows = np.nonzero(any_hit)[0]
    j = first[rows]
    res = s[j].copy()
    if interpolate:
        inner = j > 0
        r, jj = rows[inner], j[inner]
        c0, c1 = c[r, jj - 1], c[r, jj]
        ok = ~np.isnan(c0) & (c1 > c0)
        frac = np.where(ok, (t[r] - c0) / np.where(ok, c1 - c0, 1.0), 1.0)
        frac = np.clip(frac, 0.0, 1.0)
        res[inner] = s[jj - 1] + frac * (s[jj] - s[jj - 1])
    out[rows] = res
    return out


def steps_to_reach(
    steps: ArrayLike, curve: ArrayLike, target: float, interpolate: bool = True
) -> float:
    """First step where ``curve`` reaches ``target`` (see :func:`steps_to_reach_batch`)."""
    c = np.asarray(curve, dtype=float)[None, :]
    return float(steps_to_reach_batch(steps, c, [target], interpolate)[0])


def bootstrap_mean_curves(
    matrix: np.ndarray, n_boot: int, rng: np.random.Generator
) -> np.ndarray:
    """(n_boot, G) seed-mean curves from resampling the rows (seeds) of ``matrix`` (n, G).

    Resampling with replacement is a multinomial count per seed, so the mean is one matrix
    product instead of a (B, n, G) gather.
    """
    n = matrix.shape[0]
    counts = rng.multinomial(n, np.full(n, 1.0 / n), size=n_boot)
    return counts @ matrix / n


@dataclass(frozen=True)
class SampleEfficiency:
    """Steps for a method to reach a target, relative to the baseline's steps."""

    target: float
    steps_baseline: float
    steps_method: float
    ratio: float
    ci_low: float
    ci_high: float


def _ratio(method_steps: np.ndarray, base_steps: np.ndarray) -> np.ndarray:
    """steps_method / steps_baseline; a method that never reaches is +inf (slower than any),
    an undefined baseline (never reached, or reached at step 0) is NaN."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(np.isnan(method_steps), np.inf, method_steps / base_steps)
    bad = np.isnan(base_steps) | (base_steps <= 0)
    return np.where(bad, np.nan, r)


def sample_efficiency_ratio(
    method: Sequence[tuple[np.ndarray, np.ndarray]],
    baseline: Sequence[tuple[np.ndarray, np.ndarray]],
    target: float | None = None,
    n_boot: int = 2000,
    seed: int = 0,
    alpha: float = 0.05,
    interpolate: bool = True,
) -> SampleEfficiency:
    """Steps for ``method`` to reach ``target`` divided by the steps ``baseline`` needs.

    ``method`` and ``baseline`` are lists over tasks (envs) of ``(steps, matrix)`` with matrix
    of shape (n_seeds, len(steps)) and no NaN; one task is a single env, several tasks are
    averaged (the across-env average curve, each task's seed mean on its own grid having been
    put on a common grid by the caller, i.e. all tasks of one side share ``steps``).
    ``target=None`` means the baseline's final value (last point of its seed-mean curve),
    recomputed in every bootstrap replicate. The interval resamples seeds of each method
    independently within each task. ``ratio`` is NaN when the method never reaches the target;
    ``ci_high`` is +inf when it fails in more than alpha/2 of the replicates.
    """

    def average(parts: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
        steps = np.asarray(parts[0][0], dtype=float)
        for s, _ in parts:
            if not np.array_equal(np.asarray(s, dtype=float), steps):
                raise ValueError("all tasks of one method must share a step grid")
        return steps, np.mean([m.mean(axis=0) for _, m in parts], axis=0)

    if not method or not baseline:
        raise ValueError("method and baseline need at least one task each")
    ms, mc = average(method)
    bs, bc = average(baseline)
    tgt = float(bc[-1]) if target is None else float(target)
    s_base = steps_to_reach(bs, bc, tgt, interpolate)
    s_meth = steps_to_reach(ms, mc, tgt, interpolate)
    point = _ratio(np.array([s_meth]), np.array([s_base]))[0]
    ratio = float(point) if np.isfinite(point) else float("nan")

    rng = np.random.default_rng(seed)
    mb = np.mean([bootstrap_mean_curves(m, n_boot, rng) for _, m in method], axis=0)
    bb = np.mean([bootstrap_mean_curves(m, n_boot, rng) for _, m in baseline], axis=0)
    tg = bb[:, -1] if target is None else np.full(n_boot, tgt)
    reps = _ratio(
        steps_to_reach_batch(ms, mb, tg, interpolate), steps_to_reach_batch(bs, bb, tg, interpolate)
    )
    lo, hi = _percentile_interval(reps, alpha)
    return SampleEfficiency(tgt, s_base, s_meth, ratio, lo, hi)


def performance_profile(scores: ArrayLike | PerTask, taus: np.ndarray, n_boot: int = 2000,
                        seed: int = 0, alpha: float = 0.05
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rliable's run-score distribution: for each tau, the mean over tasks of the fraction of
    the task's runs whose score exceeds tau (the pooled fraction when every task has as many
    runs), with a stratified-bootstrap percentile band. Returns (fraction, low, high)."""
    tasks = [t for t in as_tasks(scores) if t.size]
    taus = np.asarray(taus, dtype=float)
    if not tasks:
        nan = np.full(taus.shape, np.nan)
        return nan, nan, nan

    def frac(runs: np.ndarray) -> np.ndarray:  # runs [..., n] -> [..., len(taus)]
        return (runs[..., :, None] > taus).mean(axis=-2)

    point = np.mean([frac(t) for t in tasks], axis=0)
    rng = np.random.default_rng(seed)
    idx = bootstrap_indices([t.size for t in tasks], n_boot, rng)
    reps = np.mean([frac(t[i]) for t, i in zip(tasks, idx, strict=True)], axis=0)  # [B, taus]
    lo = np.quantile(reps, alpha / 2, axis=0)
    hi = np.quantile(reps, 1 - alpha / 2, axis=0)
    return point, lo, hi
