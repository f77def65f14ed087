"""The ensemble study's per-seed table and summary, written from the committed curves alone.

    python docs/ensemble-study/summarise.py [RUNS_DIR] > docs/ensemble-study/per_seed.md

For each arm (L = 1; L = 4 `independent`, `dropout`, `shared`) and seed: the deterministic return
at 25k, 50k, 75k and 100k policy-phase steps, the best evaluation, the final score of a done run
(mean of the last 10% of evaluations, as `soar report` computes it), the ensemble's median spread
q_std, and the run's state with the step it reached; planned runs not started yet (`soar run
--study studies/ensemble-study.yaml --dry-run --json`) are listed as "planned". Then, per arm:
seeds done, the mean final score with its t 95% interval, and its ratio to the `independent`
arm's mean and to L = 1's, each with a percentile-bootstrap 95% interval (seeds resampled within
each arm, a fixed generator; with 3 seeds an arm a rough interval). Memory and speed are not read
here: the runs shared their cores with other work (and the reused arms ran on an earlier
machine), so their wall times do not compare; `bench/ensemble.py` measures both in one run.
Numbers are read, never typed.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from soar_core.report.stats import t_quantile_975

CHECKPOINTS = (25_000, 50_000, 75_000, 100_000)
STUDY = Path(__file__).resolve().parents[2] / "studies" / "ensemble-study.yaml"
ARMS = ("L=1", "independent", "dropout", "shared")  # table order; the ratios' references first


def planned_runs() -> list[dict]:
    """Every run the study file plans, as `soar run --dry-run --json` lists them."""
    out = subprocess.run([sys.executable, "-m", "soar_cli.app", "run", "--study", str(STUDY),
                          "--dry-run", "--json"], capture_output=True, text=True, check=True,
                         cwd=STUDY.parents[1])
    return json.loads(out.stdout)["runs"]


def arm(critics: int, ensemble: str | None) -> str:
    """L = 1 is plain SAC's critic pair whatever the ensemble kind; at L > 1 the kind names the arm
    (a run written before `sac.ensemble` existed is `independent`, its only kind then)."""
    return "L=1" if critics == 1 else (ensemble or "independent")


def final_score(curve: pd.DataFrame) -> float:
    """Mean of the last ceil(10%) evaluations, as `soar report` computes a final score."""
    r = curve["det_return"].dropna()
    return float(r.iloc[-max(1, math.ceil(0.1 * len(r))):].mean())


def ratio_ci(x: np.ndarray, y: np.ndarray, rng: np.random.Generator,
             n_boot: int = 10_000) -> str:
    """mean(x) / mean(y) with a percentile-bootstrap 95% interval over seeds within each arm."""
    point = f"{x.mean() / y.mean():.2f}"
    if min(x.size, y.size) < 2:
        return point
    bx = x[rng.integers(0, x.size, (n_boot, x.size))].mean(axis=1)
    by = y[rng.integers(0, y.size, (n_boot, y.size))].mean(axis=1)
    lo, hi = np.quantile(bx / by, [0.025, 0.975])
    return f"{point} ({lo:.2f} to {hi:.2f})"


def main(root: Path) -> None:
    rows: list[dict] = []
    finals: dict[str, dict[int, float]] = {}
    plan = planned_runs()
    for run in plan:
        if not (root / Path(run["run_dir"]).name / "curve.parquet").exists():
            rows.append({"arm": arm(int(run["critics"]), run.get("ensemble")),
                         "seed": run["seed"], "state": "planned", "reached": 0})
    for d in sorted(p for p in root.iterdir() if (p / "curve.parquet").exists()):
        cfg = json.loads((d / "config.json").read_text())
        state = json.loads((d / "status.json").read_text()).get("state", "?") \
            if (d / "status.json").exists() else "?"
        curve = pd.read_parquet(d / "curve.parquet")
        a = arm(int(cfg["sac"]["critics"]), cfg["sac"].get("ensemble"))
        row: dict = {"arm": a, "seed": int(cfg["seed"]), "state": state,
                     "reached": int(curve["step"].max()) if len(curve) else 0}
        if len(curve):
            by_step = curve.set_index("step")["det_return"]
            row.update({f"{s // 1000}k": by_step.get(s, math.nan) for s in CHECKPOINTS})
            row["best"] = float(curve["det_return"].max())
            row["median q_std"] = float(curve["q_std"].median()) if "q_std" in curve else math.nan
            if state == "done":
                row["final"] = final_score(curve)
                finals.setdefault(a, {})[row["seed"]] = row["final"]
        rows.append(row)
    df = pd.DataFrame(rows)
    counts = df["state"].value_counts()
    print(f"**{int(counts.get('done', 0))} of {len(plan)} planned runs done** ("
          + ", ".join(f"{n} {s}" for s, n in counts.items()) + "). `soar run --study "
          "studies/ensemble-study.yaml --dry-run` lists every planned run.\n")
    cols = ["arm", "seed", "state", "reached", *[f"{s // 1000}k" for s in CHECKPOINTS],
            "best", "final", "median q_std"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    order = {a: i for i, a in enumerate(ARMS)}
    df["_o"] = df["arm"].map(order)
    for _, r in df.sort_values(["_o", "seed"]).iterrows():
        cells = []
        for c in cols:
            v = r.get(c)
            if v is None or (isinstance(v, float) and math.isnan(v)):
                cells.append("")
            elif c == "median q_std":
                cells.append(f"{v:.1f}")
            elif isinstance(v, float):
                cells.append(f"{v:.0f}")
            elif c == "reached":
                cells.append(f"{int(v):,}")
            else:
                cells.append(str(v))
        print("| " + " | ".join(cells) + " |")
    rng = np.random.default_rng(0)
    print("\n**Final scores per arm** (done runs; mean with its t 95% interval; ratios of means "
          "with a percentile-bootstrap 95% interval over seeds within each arm)\n")
    print("| arm | seeds | mean | 95% CI | ratio to independent | ratio to L=1 |")
    print("|---|---|---|---|---|---|")
    for a in [a for a in ARMS if a in finals]:
        x = np.array(list(finals[a].values()))
        half = float(t_quantile_975(x.size - 1)) * x.std(ddof=1) / math.sqrt(x.size) \
            if x.size > 1 else math.nan
        ci = f"{x.mean() - half:.0f} to {x.mean() + half:.0f}" if x.size > 1 else ""
        refs = [ratio_ci(x, np.array(list(finals[b].values())), rng)
                if b in finals and b != a else "" for b in ("independent", "L=1")]
        print(f"| {a} | {x.size} | {x.mean():.0f} | {ci} | {refs[0]} | {refs[1]} |")


if __name__ == "__main__":
    runs_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "runs"
    if not runs_dir.is_dir():
        sys.exit(f"usage: python docs/ensemble-study/summarise.py [RUNS_DIR]; no folder {runs_dir}")
    main(runs_dir)
