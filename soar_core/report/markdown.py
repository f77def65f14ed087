"""report.md: the tables as markdown, the notes on what is missing or partial, the figures
with their captions, and the definitions `build` documents."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from soar_core.files import atomic_write_text
from soar_core.report.data import _Data
from soar_core.report.load import COMPLETE_FRACTION, ENV_REWARD_TAG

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


SE_MARKS = {"steps_method": "method", "steps_baseline": "baseline"}


def _marked(table: pd.DataFrame, data: _Data, cells: dict[str, str],
            steps: bool = False) -> pd.DataFrame:
    """A table as report.md shows it: a cell (column -> the column naming its method) of a
    method none of whose runs has finished reads "<value> (provisional)": those are the scores
    of the runs that got furthest, not final ones (the CSV keeps the interface's columns; the
    warnings say the same)."""
    shown = table.astype({c: object for c in cells})
    for i, r in table.iterrows():
        for col, who in cells.items():
            if data.provisional(str(r["env"]), str(r[who])):
                shown.at[i, col] = f"{_fmt_cell(r[col], steps)} (provisional)"
    return shown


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
            "bootstrap band (a method marked provisional has no finished run yet).",
        ),
        "final_iqm": (
            "Final-score IQM",
            f"Interquartile mean of the {mode}-normalised final scores of all runs over envs "
            "with scores, with 95% stratified-bootstrap intervals (runs resampled within env); "
            "a method marked provisional has no finished run yet (the scores of its runs that "
            "got furthest).",
        ),
        "performance_profile": (
            "Performance profiles",
            f"Fraction of runs (all envs with scores pooled) whose {mode}-normalised final score "
            "exceeds tau, rliable's score distribution, with a 95% stratified-bootstrap band "
            "(a method marked provisional has no finished run yet, as above).",
        ),
        "probability_of_improvement": (
            "Probability of improvement",
            "P(X+soar > X): chance that a random run of X+soar ends above a random run of X in "
            "the same env (ties 1/2), averaged over envs, with a 95% stratified bootstrap CI "
            "(provisional where either side has no finished run yet).",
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
        "A cell marked `(provisional)` belongs to a method none of whose runs has finished yet: "
        "its numbers come from the runs that got furthest, not from final scores (the CSV "
        "files hold the plain values).",
        "",
        "### Final scores (`tables/final_scores.csv`)",
        "",
        f"Per env and method: number of complete seeds, mean and IQM of the final score "
        f"(normalisation column: {mode}, or raw where an env has no scores) and the 95% "
        "bootstrap interval of the IQM; `all` rows aggregate over envs with scores "
        "(stratified bootstrap; mean = mean of per-env means; tabular-hard excluded).",
        "",
        _md_table(_marked(tables["final_scores"], data, {"n_seeds": "method"})),
        "### Sample efficiency (`tables/sample_efficiency.csv`)",
        "",
        "Steps X+soar needs to reach the final seed-mean return of X (target, normalised; raw "
        "for envs without scores), divided by the steps X needs (first crossing, linear "
        "interpolation between evaluations); `all` uses the across-env average normalised "
        "curve, i.e. the paper's \"half the episodes\" number. CI: 95% bootstrap over seeds "
        "(target recomputed per replicate); ∞ = the method misses the target in more than "
        "2.5% of replicates; `never`/— = not reached.",
        "",
        _md_table(_marked(tables["sample_efficiency"], data, SE_MARKS, steps=True),
                  step_cols=["steps_baseline", "steps_method"]),
        f"### Steps to {threshold:g} of expert (`tables/steps_to_threshold.csv`)",
        "",
        f"Same columns with target = {threshold:g} on the {mode}-normalised scale "
        f"(raw return {th_raw}); envs with scores only.",
        "",
        _md_table(_marked(tables["steps_to_threshold"], data, SE_MARKS, steps=True),
                  step_cols=["steps_baseline", "steps_method"]),
        "### Probability of improvement (`tables/probability_of_improvement.csv`)",
        "",
        "P(X+soar > X) per env and over envs (`all`), with 95% stratified bootstrap CI.",
        "",
        _md_table(_marked(tables["probability_of_improvement"], data,
                          {"n_method": "method", "n_baseline": "baseline"})),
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
