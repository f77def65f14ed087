"""The honest study's per-seed table and status, written from the committed curves alone.

    python docs/honest-study/summarise.py [RUNS_DIR] > docs/honest-study/per_seed.md

For each configuration (run id less the seed) and seed: the deterministic return at 50k, 100k,
150k, 200k, 250k and 300k policy-phase steps, the best evaluation so far, the final score of a
done run (mean over the last 10% of evaluations, as `soar report` computes it) and the run's
state with the step it reached; then n of N runs done, N the runs the study file plans (`soar run
--study studies/honest-study.yaml --dry-run --json`; a planned run not started yet is listed as
"planned"). Then two summaries the verdict reads:
- part b's remedies against the baseline at 150k: each configuration's score at 150k (the mean of
  its last 10% of evaluations up to 150k, as `soar report` computes a final score) over the
  seeds both have; the baseline is part a's `ml-irl` (its first 150k are those of a 150k run);
- for each X+soar against X with done seeds: the difference of final means, its Welch 95%
  interval, and at the spread these seeds show (a two-sided test, alpha 0.05, power 0.8) the
  smallest difference these seeds would see and the seeds per method a difference that large,
  or one of 10% of the expert's return, would need; and the same paired by seed (a seed fixes
  both methods' initial reward net, so outcomes may go together);
- each configuration's final scores: seeds done, mean with its t 95% interval, and for X+soar the
  ratio of its mean to X's with a percentile-bootstrap 95% interval (seeds resampled within each
  arm; with 3 seeds an arm the bootstrap sees few distinct draws, so it is a rough interval);
- for each 300k run, its learned reward's margin (expert's states over the agent's) early on,
  the step it left the plateau, and its final score;
- for each +soar run, its critic ensemble's Q scale and spread against the clip sigma.
Numbers are read, never typed.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from soar_core.report.stats import t_quantile_975

CHECKPOINTS = (50_000, 100_000, 150_000, 200_000, 250_000, 300_000)
STUDY = Path(__file__).resolve().parents[2] / "studies" / "honest-study.yaml"
REMEDIES = ("absorbing", "reward_center", "reward_zero_init")


def planned_runs() -> list[dict]:
    """Every run the study file plans (all its parts), as `soar run --dry-run --json` lists them."""
    out = subprocess.run([sys.executable, "-m", "soar_cli.app", "run", "--study", str(STUDY),
                          "--dry-run", "--json"], capture_output=True, text=True, check=True,
                         cwd=STUDY.parents[1])
    return json.loads(out.stdout)["runs"]  # one document: every part's runs together


def config_label(cfg: dict) -> str:
    """algo plus the remedies that are on (the only things that differ inside this study)."""
    on = [k for k in ("absorbing",) if cfg["loop"].get(k)]
    on += [k for k in ("reward_center", "reward_zero_init") if cfg["method"].get(k)]
    return cfg["algo"] + (" + " + " + ".join(on) if on else "")


def score_upto(curve: pd.DataFrame, step: int) -> float:
    """The final score of the curve cut at `step` (mean of its last ceil(10%) evaluations); NaN
    where the curve has not reached `step`."""
    cut = curve[curve["step"] <= step]["det_return"].dropna()
    if cut.empty or curve["step"].max() < step:
        return math.nan
    return float(cut.iloc[-max(1, math.ceil(0.1 * len(cut))):].mean())


def remedies_at(curves: dict[tuple[str, int, int], pd.DataFrame], step: int = 150_000,
                baseline: tuple[str, int] = ("ml-irl", 300_000)) -> list[str]:
    """Part b's table: each remedy's `step`-step runs and the baseline cut at `step`, on the
    remedy runs' seeds (keys: config, budget, seed)."""
    remedy = sorted({(c, b) for c, b, _ in curves if c.startswith("ml-irl + ") and b == step})
    seeds = sorted({s for c, b, s in curves if (c, b) in remedy})
    if not remedy:
        return []
    out = [f"\n**Part b at {step // 1000}k** (score at {step // 1000}k = mean of the last 10% of "
           f"evaluations up to it; baseline: part a's `ml-irl`, same seeds)\n",
           "| config | " + " | ".join(f"seed {s}" for s in seeds) + " | mean |", "|---|"
           + "---|" * (len(seeds) + 1)]
    for c, b in [baseline, *remedy]:
        vals = [score_upto(curves[(c, b, s)], step) if (c, b, s) in curves else math.nan
                for s in seeds]
        done = [v for v in vals if not math.isnan(v)]
        mean = f"{sum(done) / len(done):.0f} ({len(done)} seeds)" if done else ""
        out.append(f"| {c} ({b // 1000}k run) | "
                   + " | ".join("" if math.isnan(v) else f"{v:.0f}" for v in vals) + f" | {mean} |")
    return out


def seeds_needed(a: list[float], b: list[float], expert: float) -> list[str]:
    """Difference of means b - a, its Welch 95% interval, and, for a two-sided two-sample test
    (alpha 0.05, power 0.8, normal approximation) at the pooled spread: the seeds per arm it
    needs for a difference of that size and for one of 10% of the expert's return, and the
    smallest difference it would see with these seeds."""
    na, nb = len(a), len(b)
    ma, mb = sum(a) / na, sum(b) / nb
    va = sum((x - ma) ** 2 for x in a) / (na - 1)
    vb = sum((x - mb) ** 2 for x in b) / (nb - 1)
    se = math.sqrt(va / na + vb / nb)
    dof = se ** 4 / ((va / na) ** 2 / (na - 1) + (vb / nb) ** 2 / (nb - 1))
    half = float(t_quantile_975(int(dof))) * se  # dof rounded down: the wider interval
    pooled = ((na - 1) * va + (nb - 1) * vb) / (na + nb - 2)
    z = statistics.NormalDist().inv_cdf(0.975) + statistics.NormalDist().inv_cdf(0.8)
    d = mb - ma
    n = math.ceil(2 * z ** 2 * pooled / d ** 2) if d else math.inf
    n10 = math.ceil(2 * z ** 2 * pooled / (0.1 * expert) ** 2)
    seen = z * math.sqrt(pooled * (1 / na + 1 / nb))
    return [f"difference {d:+.0f} (Welch 95% CI {d - half:+.0f} to {d + half:+.0f}; seed sd "
            f"{math.sqrt(va):.0f} and {math.sqrt(vb):.0f}). At this spread (alpha 0.05, power "
            f"0.8) these seeds would see a difference of about {seen:.0f} "
            f"({seen / expert:.0%} of the expert's {expert:.0f}); a difference as large as this "
            f"one needs about {n} seeds per method, one of 10% of the expert's return about {n10}"]


def paired(a: dict[int, float], b: dict[int, float], expert: float) -> str:
    """The same comparison seed by seed (a seed fixes the reward net's and the actor's initial
    weights and the env seeds in both methods): the mean of the per-seed differences b - a, its
    t 95% interval, and the seeds a paired test (alpha 0.05, power 0.8) needs for a difference of
    10% of the expert's return at the spread of the differences."""
    seeds = sorted(set(a) & set(b))
    diffs = [b[s] - a[s] for s in seeds]
    n = len(diffs)
    mean = sum(diffs) / n
    sd = math.sqrt(sum((x - mean) ** 2 for x in diffs) / (n - 1))
    half = float(t_quantile_975(n - 1)) * sd / math.sqrt(n)
    z = statistics.NormalDist().inv_cdf(0.975) + statistics.NormalDist().inv_cdf(0.8)
    n10 = math.ceil((z * sd / (0.1 * expert)) ** 2)
    each = ", ".join(f"seed {s} {d:+.0f}" for s, d in zip(seeds, diffs, strict=True))
    return (f"paired by seed ({each}): "
            f"mean {mean:+.0f} (95% CI {mean - half:+.0f} to {mean + half:+.0f}, sd {sd:.0f}); "
            f"a paired test would need about {n10} seeds for a difference of 10% of the expert's "
            "return")


def finals_table(finals: dict[str, dict[int, float]], n_boot: int = 10_000) -> list[str]:
    """Per configuration and budget: seeds done, mean and its t 95% interval; for X+soar also the
    ratio of its mean to X's, with a percentile-bootstrap interval (seeds resampled with
    replacement within each arm, a fixed generator)."""
    if not finals:
        return []
    rng = np.random.default_rng(0)
    out = ["\n**Final scores per configuration** (done runs; mean with its t 95% interval; +soar "
           "against its base: ratio of means, percentile bootstrap over seeds within each arm)\n",
           "| config | seeds | mean | 95% CI | ratio to base | ratio 95% CI |", "|---|---|---|---|---|---|"]
    for m in sorted(finals):
        x = np.array(list(finals[m].values()))
        half = float(t_quantile_975(x.size - 1)) * x.std(ddof=1) / math.sqrt(x.size) \
            if x.size > 1 else math.nan
        ci = f"{x.mean() - half:.0f} to {x.mean() + half:.0f}" if x.size > 1 else ""
        ratio = lo = hi = ""
        base = m.replace("+soar", "")
        if "+soar" in m and base in finals:
            y = np.array(list(finals[base].values()))
            ratio = f"{x.mean() / y.mean():.2f}"
            if min(x.size, y.size) > 1:
                bx = x[rng.integers(0, x.size, (n_boot, x.size))].mean(axis=1)
                by = y[rng.integers(0, y.size, (n_boot, y.size))].mean(axis=1)
                lo, hi = (f"{q:.2f}" for q in np.quantile(bx / by, [0.025, 0.975]))
        out.append(f"| {m} | {x.size} | {x.mean():.0f} | {ci} | {ratio} | "
                   + (f"{lo} to {hi}" if lo else "") + " |")
    return out


def comparisons(finals: dict[str, dict[int, float]], expert: float) -> list[str]:
    """X+soar against X, for each pair with at least two done seeds on each side."""
    out = []
    for m in sorted(finals):
        base = m.replace("+soar", "")
        if "+soar" in m and base in finals and min(len(finals[m]), len(finals[base])) > 1:
            a, b = list(finals[base].values()), list(finals[m].values())
            out.append(f"- `{m}` ({len(b)} seeds, mean {sum(b) / len(b):.0f}) against `{base}` "
                       f"({len(a)} seeds, mean {sum(a) / len(a):.0f}), final scores: "
                       + seeds_needed(a, b, expert)[0])
            if len(set(finals[m]) & set(finals[base])) > 1:
                out.append("  - " + paired(finals[base], finals[m], expert))
    return ["\n**X+soar against X, final scores of done runs**\n", *out] if out else []


def ensembles(runs: list[tuple[dict, pd.DataFrame]]) -> list[str]:
    """For each +soar run: its ensemble's Q scale and spread (the curve's per-iteration q_mean and
    q_std: the std over the L pairs of each pair's min Q at the actor's actions, averaged over the
    actor's minibatch, then over the iteration's updates) against its clip sigma: how often the
    optimistic bonus kappa * min(std, sigma) sat at its cap."""
    rows = [(c, d) for c, d in runs if c["sac"]["critics"] > 1 and "q_std" in d]
    if not rows:
        return []
    out = ["\n**Critic ensembles of the +soar runs** (per iteration: q_mean, and q_std = the std "
           "over the L pairs of each pair's min Q at the actor's actions, averaged over the "
           "minibatch and the iteration's updates; sigma = the clip)\n",
           "| config | seed | sigma | median q_mean | median q_std | max q_std (at) | iterations "
           "with q_std > sigma |", "|---|---|---|---|---|---|---|"]
    for c, d in sorted(rows, key=lambda r: (config_label(r[0]), r[0]["seed"])):
        sigma = float(c["sac"].get("sigma", c["sac"].get("clip", math.nan)))
        at = int(d.loc[d["q_std"].idxmax(), "step"])
        out.append(f"| {config_label(c)} | {c['seed']} | {sigma:g} | {d['q_mean'].median():.1f} "
                   f"| {d['q_std'].median():.1f} | {d['q_std'].max():.0f} ({at // 1000}k) | "
                   f"{int((d['q_std'] > sigma).sum())} of {len(d)} |")
    return out


def margins(runs: list[tuple[dict, pd.DataFrame]], budget: int = 300_000,
            at: tuple[int, ...] = (5_000, 20_000, 50_000, 100_000), level: float = 1500.0
            ) -> list[str]:
    """For each `budget`-step run: its learned reward's margin r_expert - r_agent (the mean
    reward of the expert's states minus the agent's, per iteration) at a few steps, the first
    step its return passed `level`, and its final score if done: whether a seed that leaves the
    plateau is one whose reward ranked the expert's states above the agent's early."""
    rows = [(c, d) for c, d in runs if int(c["steps"]) == budget and "reward_expert" in d]
    if not rows:
        return []
    out = [f"\n**The learned reward's margin and the plateau** ({budget // 1000}k runs; margin = "
           "mean r over the expert's states minus over the agent's, at the iteration ending at "
           f"that step; 'passed {level:.0f}' = the first evaluation above it)\n",
           "| config | seed | " + " | ".join(f"margin {s // 1000}k" for s in at)
           + f" | passed {level:.0f} at | final |", "|---|---|" + "---|" * (len(at) + 2)]
    for c, d in sorted(rows, key=lambda r: (config_label(r[0]), r[0]["seed"])):
        m = (d["reward_expert"] - d["reward_agent"]).set_axis(d["step"])
        above = d.loc[d["det_return"] > level, "step"]
        final = f"{score_upto(d, budget):.0f}" if d["step"].max() >= budget else ""
        out.append(f"| {config_label(c)} | {c['seed']} | "
                   + " | ".join(f"{m[s]:+.3f}" if s in m.index else "" for s in at)
                   + f" | {f'{int(above.iloc[0]) // 1000}k' if len(above) else 'no'} | {final} |")
    return out


def main(root: Path) -> None:
    rows = []
    curves: dict[tuple[str, int, int], pd.DataFrame] = {}  # (config, budget, seed)
    loaded: list[tuple[dict, pd.DataFrame]] = []
    expert = math.nan  # the expert's return, from the runs' provenance.json (one expert here)
    finals: dict[str, dict[int, float]] = {}  # "config @ budget" -> seed -> final score
    plan = planned_runs()
    for run in plan:  # planned, not started: no folder with a curve yet
        if not (root / Path(run["run_dir"]).name / "curve.parquet").exists():
            on = [k.split(".")[1] for k, v in run["set"].items()
                  if k.split(".")[1] in REMEDIES and str(v).lower() == "true"]
            rows.append({"config": run["algo"] + (" + " + " + ".join(on) if on else ""),
                         "steps": run["steps"], "seed": run["seed"], "state": "planned",
                         "reached": 0})
    for d in sorted(p for p in root.iterdir() if (p / "curve.parquet").exists()):
        cfg = json.loads((d / "config.json").read_text())
        state = json.loads((d / "status.json").read_text()).get("state", "?") \
            if (d / "status.json").exists() else "?"
        curve = pd.read_parquet(d / "curve.parquet") if (d / "curve.parquet").exists() else None
        last = 0 if curve is None or curve.empty else int(curve["step"].max())
        row = {"config": config_label(cfg), "steps": cfg["steps"], "seed": cfg["seed"],
               "state": state, "reached": last}
        if curve is not None and not curve.empty:
            curves[(row["config"], int(cfg["steps"]), int(cfg["seed"]))] = curve
            expert = json.loads((d / "provenance.json").read_text())["expert_data"]["expert_return"]
            loaded.append((cfg, curve))
            by_step = curve.set_index("step")["det_return"]
            for s in CHECKPOINTS:
                row[f"{s // 1000}k"] = by_step.get(s, math.nan)
            row["best"] = float(curve["det_return"].max())
            if state == "done":  # a partial run has no final score
                row["final"] = score_upto(curve, last)
                at = f"{row['config']} @ {int(cfg['steps']) // 1000}k"  # a budget, a comparison
                finals.setdefault(at, {})[int(cfg["seed"])] = row["final"]
        rows.append(row)
    df = pd.DataFrame(rows)
    counts = df["state"].value_counts()
    started = df[df["reached"] > 0]
    print(f"**{int(counts.get('done', 0))} of {len(plan)} planned runs done** ("
          + ", ".join(f"{n} {s}" for s, n in counts.items()) + f"); {len(started)} started. "
          "`soar run --study studies/honest-study.yaml --dry-run` lists every planned run.\n")
    cols = ["config", "steps", "seed", "state", "reached",
            *[f"{s // 1000}k" for s in CHECKPOINTS if f"{s // 1000}k" in df], "best", "final"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for _, r in df.sort_values(["config", "steps", "seed"]).iterrows():
        cells = []
        for c in cols:
            v = r.get(c)
            if v is None or (isinstance(v, float) and math.isnan(v)):
                cells.append("")
            elif isinstance(v, float):
                cells.append(f"{v:.0f}")
            elif c in ("steps", "reached"):
                cells.append(f"{int(v):,}")
            else:
                cells.append(str(v))
        print("| " + " | ".join(cells) + " |")
    for line in (remedies_at(curves) + finals_table(finals) + comparisons(finals, expert)
                 + margins(loaded) + ensembles(loaded)):
        print(line)


if __name__ == "__main__":
    runs_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "runs"
    if not runs_dir.is_dir():
        sys.exit(f"usage: python docs/honest-study/summarise.py [RUNS_DIR]; no folder {runs_dir}")
    main(runs_dir)
