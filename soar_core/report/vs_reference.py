"""soar's curves against reference curves (`soar report --reference paper|FILE`).

For each of our (env, method) the reference runs of the same configuration (`reference.matching`)
give a curve drawn beside ours and the rows of `tables/vs_reference.csv`: at every 50k steps and
at the last step both have, our seed mean with its 95% t interval against the reference's mean
and std, and a verdict: `within` when the two means are within the pooled 95% interval of their
difference (two-sample t, pooled variance), else `above` / `below`; `n/a` with one seed each.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from soar_core.report import reference, stats
from soar_core.report.data import _Data

VS_COLUMNS = ("env", "algo", "critic_reward", "step", "ours_mean", "ours_ci_low", "ours_ci_high",
              "ours_n", "ref_mean", "ref_std", "ref_n", "verdict")
EVERY = 50_000


def paper_only_frame(ref: pd.DataFrame, envs: list[str] | None, algos: list[str] | None,
                     experts: int = 16) -> pd.DataFrame:
    """The reference's own runs as results (its figures from its data alone): the paper's main
    grid (16 demonstrations, main-grid sigma for +soar) up to its plot caps, its experts as the
    normaliser."""
    df = ref[(ref["experts"] == experts)
             & (ref["step"] <= ref["env"].map(reference.PLOT_CAPS).fillna(np.inf))]
    if envs:
        df = df[df["env"].isin(envs)]
    if algos:
        df = df[df["algo"].isin(algos)]
    keep = [not s or math.isclose(c, reference.MAIN_GRID_CLIP.get((b, e), c))
            for s, c, b, e in zip(df["soar"], df["clip"], df["base_algo"], df["env"], strict=True)]
    df = df[keep].copy()
    df["critic_reward"] = "env"  # the public code's critics
    df["expert_return"] = df["env"].map(reference.PAPER_EXPERT_RETURNS)
    df["run_id"] = "paper-" + df["seed"].astype(str)
    return df


def reference_curves(data: _Data, ref: pd.DataFrame) -> dict[tuple[str, str], pd.DataFrame]:
    """(env, method) -> the matching reference curve (step, mean, std, n) on soar's axis; none
    for a method that leaves the paper's way (a remedy, another ensemble: `departs`)."""
    out = {}
    df = data.df
    for (env, method), g in df.groupby(["env", "method"], sort=False):
        first = g.iloc[0]
        if str(first.get("departs", "") or ""):
            continue
        rows = reference.matching(
            ref, env, str(first["base_algo"]), bool(first["soar"]),
            float(first.get("critics", np.nan)), float(first.get("clip", np.nan)),
            float(first["experts"]) if "experts" in g and pd.notna(first["experts"]) else np.nan)
        if len(rows):
            out[(env, method)] = reference.curve(rows)
    return out


def _verdict(m1: float, s1: float, n1: int, m2: float, s2: float, n2: int) -> str:
    dof = n1 + n2 - 2
    if dof <= 0:
        return "n/a"
    v1 = (n1 - 1) * (s1 if n1 > 1 else 0.0) ** 2
    v2 = (n2 - 1) * (s2 if n2 > 1 else 0.0) ** 2
    sp = math.sqrt((v1 + v2) / dof)
    half = float(stats.t_quantile_975(dof)) * sp * math.sqrt(1 / n1 + 1 / n2)
    diff = m1 - m2
    return "within" if abs(diff) <= half else ("above" if diff > 0 else "below")


def vs_reference_table(data: _Data, curves: dict[tuple[str, str], pd.DataFrame]) -> pd.DataFrame:
    rows = []
    for (env, method), refc in curves.items():
        g = data.df[(data.df["env"] == env) & (data.df["method"] == method)]
        per_step = g.groupby("step")["det_return"]
        ours = pd.DataFrame({"mean": per_step.mean(), "std": per_step.std(ddof=1),
                             "n": per_step.count()})
        common = sorted(set(ours.index) & set(refc["step"]))
        if not common:
            continue
        steps = [s for s in common if s % EVERY == 0]
        steps = sorted(set(steps) | {common[-1]})
        first = g.iloc[0]
        for s in steps:
            o, r = ours.loc[s], refc[refc["step"] == s].iloc[0]
            n = int(o["n"])
            half = (float(stats.t_quantile_975(n - 1)) * o["std"] / math.sqrt(n)) if n > 1 \
                else float("nan")
            rows.append({
                "env": env, "algo": str(first["algo"]),
                "critic_reward": str(first.get("critic_reward", "learned")), "step": int(s),
                "ours_mean": float(o["mean"]), "ours_ci_low": float(o["mean"] - half),
                "ours_ci_high": float(o["mean"] + half), "ours_n": n,
                "ref_mean": float(r["mean"]), "ref_std": float(r["std"]), "ref_n": int(r["n"]),
                "verdict": _verdict(float(o["mean"]), float(o["std"]), n, float(r["mean"]),
                                    float(r["std"]), int(r["n"])),
            })
    return pd.DataFrame(rows, columns=list(VS_COLUMNS))


def sentences(table: pd.DataFrame) -> list[str]:
    """One sentence per env and method for report.md."""
    out = []
    for (env, algo, cr), g in table.groupby(["env", "algo", "critic_reward"], sort=False):
        verdicts = g["verdict"].value_counts().to_dict()
        last = g.iloc[-1]
        tally = ", ".join(f"{k} {v}" for k, v in sorted(verdicts.items()))
        out.append(f"{env}, {algo} ({cr}-reward critics): at {int(last['step']):,} steps "
                   f"{last['ours_mean']:.0f} (n={int(last['ours_n'])}) against the reference's "
                   f"{last['ref_mean']:.0f} +- {last['ref_std']:.0f} (n={int(last['ref_n'])}), "
                   f"{last['verdict']}; over {len(g)} compared steps: {tally}.")
    return out
