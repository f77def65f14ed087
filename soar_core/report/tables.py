"""The aggregate tables of `soar report` (final scores, sample efficiency, probability of
improvement, ablations), each a DataFrame also written as CSV; definitions in `build`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from soar_core.report import stats
from soar_core.report.data import _curve_matrix, _Data, _env_average_parts
from soar_core.report.load import TABULAR_ENV

FINAL_COLUMNS = ["env", "method", "normalization", "n_seeds", "mean", "iqm", "ci_low", "ci_high"]
SE_COLUMNS = [
    "env", "method", "baseline", "target", "steps_baseline", "steps_method", "ratio",
    "ci_low", "ci_high",
]  # fmt: skip
POI_COLUMNS = ["env", "method", "baseline", "n_method", "n_baseline", "poi", "ci_low", "ci_high"]
ABLATION_COLUMNS = [
    "env", "base_algo", "axis", "critics", "clip", "normalization", "n_seeds", "mean",
    "ci_low", "ci_high",
]  # fmt: skip
# ----------------------------------------------------------------------------- tables


def _final_scores_table(data: _Data, n_boot: int, seed: int) -> pd.DataFrame:
    rows = []
    for env in data.envs():
        norm = data.norms[env]
        for m in data.methods_in(env):
            vals = data.final_scores(env, m)
            ci = stats.stratified_bootstrap_ci([vals], "iqm", n_boot=n_boot, seed=seed)
            rows.append(
                {
                    "env": env,
                    "method": m,
                    "normalization": norm.label,
                    "n_seeds": int(vals.size),
                    "mean": float(vals.mean()) if vals.size else np.nan,
                    "iqm": ci.point,
                    "ci_low": ci.low,
                    "ci_high": ci.high,
                }
            )
    scored = [e for e in data.envs(tabular=False) if data.norms[e].scored]
    for m in data.methods:
        tasks = [data.final_scores(e, m) for e in scored if m in data.methods_in(e)]
        tasks = [t for t in tasks if t.size]
        if not tasks:
            continue
        ci = stats.stratified_bootstrap_ci(tasks, "iqm", n_boot=n_boot, seed=seed)
        rows.append(
            {
                "env": "all",
                "method": m,
                "normalization": data.mode,
                "n_seeds": int(sum(t.size for t in tasks)),
                "mean": stats.aggregate_mean(tasks),
                "iqm": ci.point,
                "ci_low": ci.low,
                "ci_high": ci.high,
            }
        )
    return pd.DataFrame(rows, columns=FINAL_COLUMNS)


def _se_row(
    env: str,
    method: str,
    baseline: str,
    m_parts: tuple[np.ndarray, list[np.ndarray]],
    b_parts: tuple[np.ndarray, list[np.ndarray]],
    target: float | None,
    n_boot: int,
    seed: int,
) -> dict[str, Any]:
    res = stats.sample_efficiency_ratio(
        [(m_parts[0], m) for m in m_parts[1]],
        [(b_parts[0], b) for b in b_parts[1]],
        target=target,
        n_boot=n_boot,
        seed=seed,
    )
    return {
        "env": env,
        "method": method,
        "baseline": baseline,
        "target": res.target,
        "steps_baseline": res.steps_baseline,
        "steps_method": res.steps_method,
        "ratio": res.ratio,
        "ci_low": res.ci_low,
        "ci_high": res.ci_high,
    }


def _sample_efficiency_tables(
    data: _Data, threshold: float, n_boot: int, seed: int
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(sample_efficiency, steps_to_threshold) for every X+soar / X pair."""
    se_rows, th_rows = [], []
    envs = data.envs(tabular=False)
    for m, b in data.pairs():
        both = [e for e in envs if m in data.methods_in(e) and b in data.methods_in(e)]
        for env in both:
            pm = _curve_matrix(data.group(env, m, complete_only=True), common=True)
            pb = _curve_matrix(data.group(env, b, complete_only=True), common=True)
            if not pm[0].size or not pb[0].size:
                continue
            mp, bp = (pm[0], [pm[1]]), (pb[0], [pb[1]])
            se_rows.append(_se_row(env, m, b, mp, bp, None, n_boot, seed))
            if data.norms[env].scored:
                th_rows.append(_se_row(env, m, b, mp, bp, threshold, n_boot, seed))
        scored = [e for e in both if data.norms[e].scored]
        if not scored:
            continue
        am = _env_average_parts(data, m, scored)
        ab = _env_average_parts(data, b, scored)
        if am is None or ab is None:
            continue
        common = sorted(set(am[2]) & set(ab[2]))
        if common != am[2] or common != ab[2]:
            am = _env_average_parts(data, m, common)
            ab = _env_average_parts(data, b, common)
            if am is None or ab is None:
                continue
        se_rows.append(_se_row("all", m, b, am[:2], ab[:2], None, n_boot, seed))
        th_rows.append(_se_row("all", m, b, am[:2], ab[:2], threshold, n_boot, seed))
    return pd.DataFrame(se_rows, columns=SE_COLUMNS), pd.DataFrame(th_rows, columns=SE_COLUMNS)


def _poi_table(data: _Data, n_boot: int, seed: int) -> pd.DataFrame:
    """P(X+soar > X) on raw final returns (rank-based, so per-env normalisation is moot)."""
    rows = []
    envs = data.envs(tabular=False)
    for m, b in data.pairs():
        xs, ys = [], []
        for env in envs:
            x, y = data.final_scores(env, m, raw=True), data.final_scores(env, b, raw=True)
            if not (x.size and y.size):
                continue
            ci = stats.probability_of_improvement_ci([x], [y], n_boot=n_boot, seed=seed)
            rows.append(
                {
                    "env": env, "method": m, "baseline": b, "n_method": x.size,
                    "n_baseline": y.size, "poi": ci.point, "ci_low": ci.low, "ci_high": ci.high,
                }  # fmt: skip
            )
            xs.append(x)
            ys.append(y)
        if xs:
            ci = stats.probability_of_improvement_ci(xs, ys, n_boot=n_boot, seed=seed)
            rows.append(
                {
                    "env": "all", "method": m, "baseline": b,
                    "n_method": int(sum(x.size for x in xs)),
                    "n_baseline": int(sum(y.size for y in ys)),
                    "poi": ci.point, "ci_low": ci.low, "ci_high": ci.high,
                }  # fmt: skip
            )
    return pd.DataFrame(rows, columns=POI_COLUMNS)


def _ablation_table(data: _Data) -> pd.DataFrame:
    """Final score per swept value of critics (L) or clip (sigma), per env and base method."""
    t = data.runs_table.merge(
        data.df.groupby(["env", "method", "seed"], as_index=False)[
            ["critics", "clip", "base_algo", "soar"]
        ].first(),
        on=["env", "method", "seed"],
    )
    t = t[t["soar"] & t["complete"] & (t["env"] != TABULAR_ENV) & np.isfinite(t["final_score"])]
    rows = []
    for axis in ("critics", "clip"):
        for (env, base), g in t.groupby(["env", "base_algo"], sort=True):
            if g[axis].nunique() < 2:
                continue
            for (crit, clip), h in g.groupby(["critics", "clip"], dropna=False, sort=True):
                v = h["final_score"].to_numpy(dtype=float)
                mean = float(v.mean())
                if v.size > 1:
                    half = float(stats.t_quantile_975(v.size - 1)) * v.std(ddof=1) / math.sqrt(
                        v.size
                    )
                else:
                    half = float("nan")
                rows.append(
                    {
                        "env": env, "base_algo": base, "axis": axis, "critics": crit,
                        "clip": clip, "normalization": data.norms[env].label,
                        "n_seeds": int(v.size), "mean": mean, "ci_low": mean - half,
                        "ci_high": mean + half,
                    }  # fmt: skip
                )
    return pd.DataFrame(rows, columns=ABLATION_COLUMNS)
