"""`soar report`: tables, figures and report.md from learning curves.

Needs only numpy, pandas, matplotlib (Agg, through ``Figure`` objects, so no pyplot state),
json and rich: a report can be made on a machine without torch or gymnasium.

This module holds the public API (``build_report``, ``print_summary``, ``ReportSummary``;
``load_results`` / ``load_scores`` are re-exported from soar_core.report.data), the tables
and report.md; the figures are in soar_core.report.figures.

Definitions used throughout (also written into report.md):

* Normalisation: ``d4rl`` = (R - random) / (expert - random) (default), ``expert`` = R / expert
  (the paper's plots). Envs without reference scores are reported on raw returns ("raw").
* Final score of a run = mean deterministic return over its last 10% of (non-NaN) evaluations,
  at least the last one (ceil(0.1 n) points), which averages out evaluation noise at the end.
* A run is *complete* when it reached the step budget of its config.json or its status.json
  says done; for tables without that information, when its last evaluation is at >= 95% of the
  longest run of the same env and method. Partial runs are drawn in the learning curves but
  left out of final scores, sample efficiency and the across-env average (they would compare
  different budgets). A method with no complete run yet falls back to the 95% rule (noted).
* Seed-mean curves put the seeds of a method on the union of their evaluation steps by linear
  interpolation (no extrapolation); learning-curve bands are 95% percentile-bootstrap intervals
  of the seed mean (seeds resampled; none below 3 seeds), after an optional moving average
  (``smooth``, soar_core.report.figures); aggregate intervals are stratified bootstrap percentile
  intervals (soar_core.report.stats).
* Sample efficiency: target = the baseline's final normalised return (last point of its
  seed-mean curve, or of the across-env average for ``all``); steps = first crossing with linear
  interpolation between evaluations. The ``--threshold`` variant (target = threshold on the
  normalised scale: threshold x expert for ``expert``) is written to
  ``tables/steps_to_threshold.csv`` with the same columns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from soar_core.files import atomic_write_csv, atomic_write_text
from soar_core.report import stats
from soar_core.report.data import (
    COMPLETE_FRACTION,
    ENV_REWARD_TAG,
    NORMALIZATIONS,
    TABULAR_ENV,
    _clean,
    _curve_matrix,
    _Data,
    _env_average_parts,
    _prepare,
    _resolve_scores,
    load_results,
    load_scores,
)
from soar_core.report.figures import _fmt_steps as _fmt_steps  # re-exported (tests use it)
from soar_core.report.figures import draw_figures, figure_captions
from soar_core.report.reference import LABEL as REFERENCE_LABEL
from soar_core.report.reference import load_reference
from soar_core.report.vs_reference import (
    paper_only_frame,
    reference_curves,
    sentences,
    vs_reference_table,
)

__all__ = ["ReportSummary", "build_report", "load_results", "load_scores", "print_summary"]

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


# ----------------------------------------------------------------------------- summary


@dataclass
class ReportSummary:
    """What build_report wrote; the CLI decides its exit code from ``n_runs`` / ``warnings``."""

    out: Path
    figures: list[Path] = field(default_factory=list)
    tables: dict[str, Path] = field(default_factory=dict)
    final_scores: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=FINAL_COLUMNS))
    sample_efficiency: pd.DataFrame = field(
        default_factory=lambda: pd.DataFrame(columns=SE_COLUMNS)
    )
    warnings: list[str] = field(default_factory=list)
    report_md: Path | None = None
    n_runs: int = 0
    normalization: str = "d4rl"

    @property
    def empty(self) -> bool:
        """True when there was nothing to report."""
        return self.n_runs == 0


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


# ----------------------------------------------------------------------------- report.md


def _fmt_cell(x: Any, steps: bool = False) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool | np.bool_):
        return str(bool(x))
    if isinstance(x, int | np.integer):
        return str(int(x))
    if isinstance(x, float | np.floating):
        if math.isnan(x):
            return "never" if steps else "—"
        if math.isinf(x):
            return "∞" if x > 0 else "-∞"
        if steps:
            return f"{x:,.0f}"
        if abs(x) >= 1000:
            return f"{x:,.0f}"
        return f"{x:.3g}" if abs(x) < 1 else f"{x:.4g}"
    return str(x).replace("|", "\\|")


def _has_env_critics(data: _Data) -> bool:
    """Whether any run trained its critics on the env reward (the paper-code mode)."""
    df = data.df
    return "critic_reward" in df.columns and bool((df["critic_reward"].astype(str) == "env").any())


def _md_table(df: pd.DataFrame, step_cols: Sequence[str] = ()) -> str:
    if df.empty:
        return "_(no rows)_\n"
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        cells = [_fmt_cell(v, c in step_cols) for c, v in zip(cols, row, strict=True)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _missing_notes(data: _Data, se: pd.DataFrame, th: pd.DataFrame) -> list[str]:
    """Everything missing or partial, one line each (also returned as summary warnings)."""
    notes: list[str] = []
    t = data.runs_table
    for env in data.envs():
        et = t[t["env"] == env]
        expected = set(et["seed"])
        for m in data.methods_in(env):
            have = set(et.loc[et["method"] == m, "seed"])
            miss = sorted(expected - have)
            if miss:
                notes.append(
                    f"{env} / {m}: missing seed(s) {', '.join(map(str, miss))} "
                    f"(has {len(have)} of the {len(expected)} seeds seen in this env)"
                )
    notes += data.notes
    for (env, m), g in t.groupby(["env", "method"], sort=True):
        part = g[~g["complete"]]
        longest = g["last_step"].max()
        for _, r in part.iterrows():
            last = "no valid evaluation" if pd.isna(r["last_step"]) else f"{r['last_step']:,.0f}"
            of = r["budget"] if pd.notna(r["budget"]) else longest
            state = f"status {r['state']}, " if isinstance(r["state"], str) else ""
            why = f": {r['problem']}" if r.get("problem") and r["state"] in ("done", None) else ""
            notes.append(
                f"{env} / {m} seed {r['seed']}: partial run ({state}last step {last} of "
                f"{of:,.0f}{why}); drawn in learning curves, left out of final scores"
            )
        done = g[g["complete"]]
        if done["last_step"].nunique() > 1:
            notes.append(
                f"{env} / {m}: finished runs of different lengths "
                f"({done['last_step'].min():,.0f}–{done['last_step'].max():,.0f} steps)"
            )
    budgets = t.groupby(["env", "method"])["last_step"].max()
    for env in data.envs():
        b = budgets.loc[env] if env in budgets.index.get_level_values(0) else pd.Series()
        if b.nunique() > 1:
            desc = ", ".join(f"{m} {v:,.0f}" for m, v in b.items())
            notes.append(f"{env}: methods ran for different numbers of steps ({desc})")
    envs = data.envs(tabular=False)
    if len(envs) > 1:
        by_envs: dict[tuple[str, ...], list[str]] = {}
        for m in data.methods:
            present = tuple(e for e in envs if m in data.methods_in(e))
            if present and len(present) < len(envs):
                by_envs.setdefault(present, []).append(m)
        for present, ms in by_envs.items():
            only = "only in" if len(present) == 1 else "in"
            missing = ", ".join(e for e in envs if e not in present)
            notes.append(
                f"present {only} {', '.join(present)} (missing in {missing}; cross-env "
                f"aggregates cover fewer envs): {', '.join(ms)}"
            )
    for _, r in t[t["n_nan"] > 0].iterrows():
        notes.append(
            f"{r['env']} / {r['method']} seed {r['seed']}: {r['n_nan']} of {r['n_evals']} "
            "evaluation(s) with NaN return (ignored)"
        )
    for env in data.envs():
        if not data.norms[env].scored:
            notes.append(
                f"{env}: no expert/random scores; raw returns reported, left out of `all`"
            )
    for m in data.methods:
        if data.info[m]["soar"] and not any(p[0] == m for p in data.pairs()):
            notes.append(f"{m}: no baseline {data.info[m]['base']} in the results; no pair")
    for name, table in (("sample_efficiency", se), ("steps_to_threshold", th)):
        never: dict[tuple[str, str], list[str]] = {}
        for _, r in table.iterrows():
            if pd.isna(r["steps_method"]):
                never.setdefault((r["method"], "method"), []).append(r["env"])
            if pd.isna(r["steps_baseline"]):
                never.setdefault((r["baseline"], "baseline"), []).append(r["env"])
        for (m, role), where in never.items():
            what = "ratio NaN" if role == "method" else "ratio undefined"
            label = m if role == "method" else f"baseline {m}"
            notes.append(
                f"{name}: {label} never reaches the target in "
                f"{', '.join(dict.fromkeys(where))} ({what})"
            )
    return notes


def _env_table(data: _Data) -> pd.DataFrame:
    rows = []
    t = data.runs_table
    for env in data.envs():
        et = t[t["env"] == env]
        e, r = data.scores.get(env, (float("nan"), float("nan")))
        seeds = et.groupby("method")["seed"].nunique()
        rows.append(
            {
                "env": env,
                "expert_return": e,
                "random_return": r,
                "score source": data.sources.get(env, "none"),
                "normalization": data.norms[env].label,
                "budget (max step)": float(et["last_step"].max()),
                "methods": len(seeds),
                "seeds per method": f"{seeds.min()}–{seeds.max()}"
                if seeds.min() != seeds.max()
                else str(seeds.min()),
            }
        )
    return pd.DataFrame(rows)


def _write_report_md(
    out: Path,
    data: _Data,
    inputs: Sequence[Path],
    tables: dict[str, pd.DataFrame],
    figures: dict[str, list[Path]],
    threshold: float,
    notes: list[str],
    load_warnings: list[str],
    figure_text: dict[str, str] | None = None,
) -> Path:
    mode = data.mode
    mode_desc = {
        "d4rl": "d4rl: (R − random) / (expert − random); 0 = random policy, 1 = expert",
        "expert": "expert: R / expert (the paper's plots); 0 = zero return, 1 = expert",
    }[mode]
    th_raw = (
        f"{threshold:g} x expert"
        if mode == "expert"
        else f"random + {threshold:g} x (expert - random)"
    )
    md = [
        "# soar report",
        "",
        f"Inputs: {', '.join(f'`{p}`' for p in inputs)}. "
        f"{len(data.runs)} runs, {len(data.envs())} env(s), {len(data.methods)} method(s).",
        "",
        f"**Normalisation: {mode_desc}.** Envs without scores are shown on raw returns.",
        "",
        "**Final score** of a run = mean deterministic return over its last 10% of "
        "evaluations (ceil(0.1 n), at least the last one; NaN evaluations ignored). Runs that "
        "have not reached their configured budget (status not done; for plain tables: ending "
        f"before {COMPLETE_FRACTION:.0%} of the longest run of the same env and method) are "
        "partial: drawn in the learning curves, left out of final scores, sample efficiency "
        "and the across-env average.",
        "",
        *([f"**Runs tagged `{ENV_REWARD_TAG.strip()}` are RL on the true reward.** Their "
           "critics train on the environment's reward stored in the buffer, as the paper's "
           "public code does, so the learned reward never reaches their policy: X against "
           "X+soar among them asks whether optimism helps plain RL, not imitation. The paper's "
           "released curves are such runs. Untagged deep-method runs train their critics on "
           "the learned reward (the method as written).", ""]
          if _has_env_critics(data) else []),
        "## Environments",
        "",
        "Reference scores, their source, the step budget (largest policy-phase step seen) "
        "and the number of seeds.",
        "",
        _md_table(_env_table(data), step_cols=["budget (max step)"]),
    ]
    captions = {
        "learning_curves": (
            "Learning curves",
            "Deterministic return (raw) per env: seed mean with a 95% Student-t band over "
            "seeds, n = seeds in the legend; dotted lines are the expert and random scores.",
        ),
        "average_normalized": (
            "Across-env average",
            f"Mean over envs with scores of the {mode}-normalised seed-mean return, on a common "
            "step grid up to the shortest env (paper Figure 1 style), with a 95% stratified "
            "bootstrap band.",
        ),
        "final_iqm": (
            "Final-score IQM",
            f"Interquartile mean of the {mode}-normalised final scores of all runs over envs "
            "with scores, with 95% stratified-bootstrap intervals (runs resampled within env).",
        ),
        "performance_profile": (
            "Performance profiles",
            f"Fraction of runs (all envs with scores pooled) whose {mode}-normalised final score "
            "exceeds tau, rliable's score distribution, with a 95% stratified-bootstrap band.",
        ),
        "probability_of_improvement": (
            "Probability of improvement",
            "P(X+soar > X): chance that a random run of X+soar ends above a random run of X in "
            "the same env (ties 1/2), averaged over envs, with a 95% stratified bootstrap CI.",
        ),
        "ablation_critics": (
            "Ablation: number of critic pairs L",
            "Final score against L for SOAR sweeps (mean over seeds, 95% t CI); the flat line "
            "is the method without SOAR.",
        ),
        "ablation_clip": (
            "Ablation: clip sigma",
            "Final score against sigma (log x) for SOAR sweeps (mean over seeds, 95% t CI); "
            "the flat line is the method without SOAR.",
        ),
        "tabular": (
            "Tabular experiment",
            "Value of the last iterate (solid, 95% t band) and of the mixture of iterates "
            "(dashed) against MDP trajectories used (log x), one line per L and a panel per "
            "optimism rule; the dotted line is the expert value.",
        ),
    }
    for key, sentence in (figure_text or {}).items():  # captions that depend on the options
        captions[key] = (captions[key][0], sentence)
    md += ["## Figures", ""]
    if not any(figures.values()):
        md += ["_No figure could be drawn from these results._", ""]
    for key, (title, sentence) in captions.items():
        paths = figures.get(key) or []
        png = next((p for p in paths if p.suffix == ".png"), None)
        if png is None:
            continue
        pdf = png.with_suffix(".pdf").name
        md += [f"### {title}", "", sentence, "",
               f"![{title}](figures/{png.name})", "", f"PDF: `figures/{pdf}`", ""]  # fmt: skip
    md += [
        "## Tables",
        "",
        "### Final scores (`tables/final_scores.csv`)",
        "",
        f"Per env and method: number of complete seeds, mean and IQM of the final score "
        f"(normalisation column: {mode}, or raw where an env has no scores) and the 95% "
        "bootstrap interval of the IQM; `all` rows aggregate over envs with scores "
        "(stratified bootstrap; mean = mean of per-env means; tabular-hard excluded).",
        "",
        _md_table(tables["final_scores"]),
        "### Sample efficiency (`tables/sample_efficiency.csv`)",
        "",
        "Steps X+soar needs to reach the final seed-mean return of X (target, normalised; raw "
        "for envs without scores), divided by the steps X needs (first crossing, linear "
        "interpolation between evaluations); `all` uses the across-env average normalised "
        "curve, i.e. the paper's \"half the episodes\" number. CI: 95% bootstrap over seeds "
        "(target recomputed per replicate); ∞ = the method misses the target in more than "
        "2.5% of replicates; `never`/— = not reached.",
        "",
        _md_table(tables["sample_efficiency"], step_cols=["steps_baseline", "steps_method"]),
        f"### Steps to {threshold:g} of expert (`tables/steps_to_threshold.csv`)",
        "",
        f"Same columns with target = {threshold:g} on the {mode}-normalised scale "
        f"(raw return {th_raw}); envs with scores only.",
        "",
        _md_table(tables["steps_to_threshold"], step_cols=["steps_baseline", "steps_method"]),
        "### Probability of improvement (`tables/probability_of_improvement.csv`)",
        "",
        "P(X+soar > X) per env and over envs (`all`), with 95% stratified bootstrap CI.",
        "",
        _md_table(tables["probability_of_improvement"]),
    ]
    if not tables["ablation"].empty:
        md += [
            "### Ablation (`tables/ablation.csv`)",
            "",
            "Final score per swept L (critics) or sigma (clip) value: mean over seeds, 95% t CI.",
            "",
            _md_table(tables["ablation"]),
        ]
    md += ["## Missing / partial", ""]
    items = load_warnings + notes
    md += [f"- {n}" for n in items] if items else ["Nothing missing: all runs complete."]
    md.append("")
    path = out / "report.md"
    atomic_write_text(path, "\n".join(md))
    return path


def _write_empty(out: Path, inputs: Sequence[Path], warnings: list[str], mode: str) -> Path:
    lines = [
        "# soar report",
        "",
        f"Inputs: {', '.join(f'`{p}`' for p in inputs) or '(none)'}.",
        "",
        "**Nothing to report**: no readable result rows (with a non-NaN `det_return`) were "
        f"found. Normalisation would be {mode}.",
        "",
        "## Missing / partial",
        "",
    ]
    lines += [f"- {w}" for w in warnings] or ["- no input files"]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


# ----------------------------------------------------------------------------- entry point


def build_report(
    inputs: Sequence[Path],
    out: Path,
    normalize: str | None = None,
    threshold: float = 0.9,
    scores_file: Path | None = None,
    expert_dir: Path = Path("expert_data"),
    n_boot: int = 2000,
    seed: int = 0,
    reference: str | Path | None = None,
    envs: Sequence[str] | None = None,
    algos: Sequence[str] | None = None,
    smooth: int | None = None,
) -> ReportSummary:
    """Write report.md, tables/*.csv and figures/*.{png,pdf} under ``out``.

    `reference` (`paper` or a table in its format) draws the matching reference curve beside
    each of ours and writes tables/vs_reference.csv; with no inputs, the reference's own runs
    are reported (its main grid), normalised by its experts. `envs` / `algos` filter the rows.
    `normalize=None` is d4rl for the tables with learning curves on raw returns; a named
    normalisation draws them normalised too. `smooth`: moving-average window of the curves in
    evaluations (0 = raw, None = a default for the curves' length).
    Raises ValueError (one line) for impossible options; bad or partial data never raises:
    it is described in report.md and in ``summary.warnings``.
    """
    mode = str(normalize or "d4rl").lower()
    if mode not in NORMALIZATIONS:
        raise ValueError(f"unknown normalization {normalize!r}; choose one of d4rl, expert")
    try:
        threshold = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"threshold must be a number in (0, 1], got {threshold!r}") from None
    if not (0.0 < threshold <= 1.0):
        raise ValueError(f"threshold must be in (0, 1], got {threshold:g}")
    if int(n_boot) < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    n_boot = int(n_boot)
    if smooth is not None and int(smooth) < 0:
        raise ValueError(f"smooth must be 0 (raw) or a number of evaluations, got {smooth}")
    out = Path(out)
    inputs = [Path(p) for p in inputs]
    out.mkdir(parents=True, exist_ok=True)
    ref = load_reference(reference) if reference is not None else None
    if not inputs and ref is not None:  # the reference's own figures, from its data alone
        warnings: list[str] = []
        frame = _clean(paper_only_frame(ref, list(envs or []), list(algos or [])), warnings)
        expert_dir = out / ".no-expert-data"  # its experts, carried by the rows
        ref = None
    else:
        frame, warnings = load_results(inputs)
    if len(frame) and envs:
        frame = frame[frame["env"].isin(list(envs))]
    if len(frame) and algos:
        frame = frame[frame["algo"].isin(list(algos))]
    scores, sources, score_warn = _resolve_scores(
        frame["env"].unique() if len(frame) else [], expert_dir, scores_file, frame
    )
    warnings += score_warn
    summary = ReportSummary(out=out, warnings=warnings, normalization=mode)
    valid = frame[frame["det_return"].notna()] if len(frame) else frame
    tables_dir = out / "tables"
    if valid.empty:
        if len(frame):
            warnings.append(f"all {len(frame)} row(s) have NaN det_return")
        for name, cols in (
            ("final_scores", FINAL_COLUMNS), ("sample_efficiency", SE_COLUMNS),
            ("steps_to_threshold", SE_COLUMNS), ("probability_of_improvement", POI_COLUMNS),
        ):  # fmt: skip
            path = tables_dir / f"{name}.csv"
            atomic_write_csv(path, pd.DataFrame(columns=cols))
            summary.tables[name] = path
        summary.report_md = _write_empty(out, inputs, warnings, mode)
        return summary

    data = _prepare(frame, scores, sources, mode, warnings)
    final = _final_scores_table(data, n_boot, seed)
    se, th = _sample_efficiency_tables(data, threshold, n_boot, seed)
    poi = _poi_table(data, n_boot, seed)
    abl = _ablation_table(data)
    tables = {
        "final_scores": final,
        "sample_efficiency": se,
        "steps_to_threshold": th,
        "probability_of_improvement": poi,
        "ablation": abl,
    }
    for name, table in tables.items():
        if name == "ablation" and table.empty:
            continue
        path = tables_dir / f"{name}.csv"
        atomic_write_csv(path, table)
        summary.tables[name] = path

    refcurves = reference_curves(data, ref) if ref is not None else None
    vs_lines: list[str] = []
    if refcurves is not None:
        vs = vs_reference_table(data, refcurves)
        path = tables_dir / "vs_reference.csv"
        atomic_write_csv(path, vs)
        summary.tables["vs_reference"] = path
        tables["vs_reference"] = vs
        vs_lines = sentences(vs) or ["No run here has a matching reference configuration."]
    normalized = normalize is not None
    figures = draw_figures(data, final, poi, abl, out / "figures", n_boot, seed, warnings,
                           refcurves, smooth=smooth, normalized=normalized)

    load_warnings = list(warnings)
    notes = _missing_notes(data, se, th)
    counts = (data.runs_table.groupby(["env", "method"]).size() if len(data.runs_table)
              else pd.Series(dtype=int))
    few = [f"{e}/{m} ({n})" for (e, m), n in counts.items() if n < 3]
    if few:
        notes.append("fewer than 3 seeds, so their intervals are not meaningful: "
                     + ", ".join(few))
    summary.report_md = _write_report_md(
        out, data, inputs, tables, figures, threshold, notes, load_warnings,
        figure_captions(data, smooth, normalized),
    )
    if vs_lines:
        text = summary.report_md.read_text() + (
            f"\n## Against the reference ({REFERENCE_LABEL})\n\nThe grey lines in the learning "
            f"curves are the matching reference runs (mean +- std over their seeds), shifted onto "
            f"soar's step axis; `tables/vs_reference.csv` compares them every 50k steps.\n\n"
            + "\n".join(f"- {line}" for line in vs_lines) + "\n")
        atomic_write_text(summary.report_md, text)
    summary.figures = [p for ps in figures.values() for p in ps]
    summary.final_scores = final
    summary.sample_efficiency = se
    summary.warnings = load_warnings + notes
    summary.n_runs = len(data.runs)
    return summary


def print_summary(summary: ReportSummary, console: Any) -> None:
    """Print the final scores and sample efficiency as rich tables, then the warnings."""
    from rich.table import Table

    def table_of(df: pd.DataFrame, title: str, step_cols: Sequence[str] = ()) -> Table:
        t = Table(title=title, title_justify="left")
        for c in df.columns:
            numeric = pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])
            t.add_column(str(c), justify="right" if numeric else "left")
        for row in df.itertuples(index=False):
            t.add_row(*[_fmt_cell(v, c in step_cols) for c, v in zip(df.columns, row, strict=True)])
        return t

    if summary.empty:
        console.print(f"[yellow]Nothing to report[/yellow]; see {summary.report_md}")
    else:
        console.print(
            table_of(summary.final_scores, f"Final scores ({summary.normalization} normalisation)")
        )
        if summary.sample_efficiency.empty:
            console.print("No X+soar / X pair: no sample-efficiency table.")
        else:
            console.print(
                table_of(
                    summary.sample_efficiency,
                    "Sample efficiency (steps_method / steps_baseline to the baseline's final)",
                    step_cols=["steps_baseline", "steps_method"],
                )
            )
    if summary.warnings:
        n = len(summary.warnings)
        console.print(f"[yellow]{n} note(s) on missing or partial data:[/yellow]")
        for w in summary.warnings:
            console.print(f"  - {w}", markup=False, highlight=False)
    console.print(f"Report: {summary.report_md}", markup=False)
    if summary.figures:
        console.print(f"Figures: {len(summary.figures)} file(s) under {summary.out / 'figures'}",
                      markup=False)  # fmt: skip
