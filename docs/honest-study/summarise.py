"""The honest study's per-seed table and status, written from the committed curves alone.

    python docs/honest-study/summarise.py [RUNS_DIR] > docs/honest-study/per_seed.md

For each configuration (run id less the seed) and seed: the deterministic return at 50k, 100k,
150k, 200k, 250k and 300k policy-phase steps, the best evaluation so far, the final score of a
done run (mean over the last 10% of evaluations, as `soar report` computes it) and the run's
state with the step it reached; then n of N runs done, N the runs the study file plans (`soar run
--study studies/honest-study.yaml --dry-run --json`; a planned run not started yet is listed as
"planned"). Numbers are read, never typed.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pandas as pd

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


def main(root: Path) -> None:
    rows = []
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
            by_step = curve.set_index("step")["det_return"]
            for s in CHECKPOINTS:
                row[f"{s // 1000}k"] = by_step.get(s, math.nan)
            n = len(curve)
            row["best"] = float(curve["det_return"].max())
            if state == "done":  # a partial run has no final score
                row["final"] = float(curve["det_return"].iloc[-max(1, math.ceil(0.1 * n)):].mean())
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


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "runs")
