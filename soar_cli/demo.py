"""`make demo`: the default study, end to end on a cheap environment, in minutes on 2 CPU cores.

1. an expert for Pendulum-v1 (shipped in expert_data/; collected here if missing),
2. ML-IRL against ML-IRL+SOAR, 3 seeds each on Pendulum-v1's own preset (`soar_core/hyperparams.py`),
   each method's seeds packed into one job (`--seeds-per-job`), the two jobs side by side,
3. the tabular SOAR-IL exploration study (seconds),
4. `soar report` over both, then a table of final returns and the closing lines: where the report
   and its main figure are, the headline number and how long it all took.
Each step is an ordinary `soar` command, printed before it runs, so it can be re-run by hand.
`PLAN` is the whole study as data (tests/test_demo.py checks it without running it).
"""

from __future__ import annotations

import math
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ENV, BASE, SEEDS, OUT = "Pendulum-v1", "ml-irl", 3, Path("results/demo")
METHOD = f"{BASE}+soar"
REPORT = OUT / "report"
MAIN_FIGURE = REPORT / "figures" / "learning_curves.png"  # the two methods' curves, 3 seeds each
PLAN = [
    ["run", "--algos", f"{BASE},{METHOD}", "--envs", ENV, "--seeds", str(SEEDS),
     "--seeds-per-job", str(SEEDS), "--workers", "2", "--out", str(OUT / "mujoco")],
    ["run", "--algos", "tabular,tabular+soar", "--envs", "tabular-hard", "--critics", "1,3,10",
     "--seeds", "10", "--out", str(OUT / "tabular")],
    ["report", str(OUT / "mujoco"), str(OUT / "tabular"), "--out", str(REPORT),
     "--normalize", "d4rl"],
]
EXPERT = ["collect-experts", "--envs", ENV, "--steps", "15000", "--episodes", "32"]


def soar(args: list[str]) -> None:
    print(f"\n$ soar {shlex.join(args)}", flush=True)
    rc = subprocess.call([sys.executable, "-m", "soar_cli.app", *args])
    if rc != 0:
        sys.exit(rc)


def final_returns() -> None:
    """The closing table: each method's last deterministic return, next to expert and random."""
    import pandas as pd
    from rich.console import Console
    from rich.table import Table

    from soar_core.data.experts import read_meta

    df = pd.concat(pd.read_parquet(p) for p in sorted((OUT / "mujoco").glob("*/curve.parquet")))
    last = df.sort_values("step").groupby(["algo", "seed"]).tail(1)
    meta = read_meta(ENV) or {}
    t = Table(title=f"{ENV}, {int(last['step'].max()):,} steps: final deterministic return "
                    f"(expert {meta.get('expert_return', float('nan')):.1f}, random "
                    f"{meta.get('random_return', float('nan')):.1f})")
    for col in ("method", "seeds", "mean", "per seed"):
        t.add_column(col)
    for algo, g in last.groupby("algo"):
        t.add_row(algo, str(len(g)), f"{g['det_return'].mean():.1f}",
                  ", ".join(f"{v:.1f}" for v in g["det_return"]))
    Console().print(t)


def headline(report: Path = REPORT) -> str:
    """One line from the report's tables: the steps ML-IRL+SOAR needs to reach ML-IRL's final
    return, as a fraction of ML-IRL's own (95% CI), and both methods' final d4rl scores."""
    import pandas as pd

    se = pd.read_csv(report / "tables" / "sample_efficiency.csv")
    row = se[(se["env"] == ENV) & (se["method"] == METHOD) & (se["baseline"] == BASE)]
    fs = pd.read_csv(report / "tables" / "final_scores.csv").set_index(["env", "method"])
    score = {m: fs.loc[(ENV, m)] for m in (BASE, METHOD) if (ENV, m) in fs.index}
    n = "/".join(str(int(score[m]["n_seeds"])) for m in (METHOD, BASE) if m in score)
    finals = ", ".join(f"{m} {score[m]['mean']:.2f}" for m in (METHOD, BASE) if m in score)
    if row.empty:
        return f"{ENV}: no sample-efficiency row for {METHOD} vs {BASE} (final d4rl score {finals})"
    r = row.iloc[0]
    hi = "inf" if math.isinf(r["ci_high"]) else f"{r['ci_high']:.2f}"
    if math.isnan(r["ratio"]):
        what = f"{METHOD} never reaches {BASE}'s final return (95% CI up to {hi})"
    else:
        what = (f"{METHOD} needs {r['ratio']:.2f}x the steps of {BASE} to reach {BASE}'s final "
                f"return (95% CI {r['ci_low']:.2f}-{hi})")
    return f"{ENV}, {n} seeds: {what}; final d4rl score {finals} (0 random, 1 expert)"


def minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {int(round(seconds % 60)):02d} s"


def main() -> None:
    t0 = time.time()
    if not (Path("expert_data") / ENV / "demos.npz").exists():
        soar(EXPERT)
    for args in PLAN:
        soar(args)
    final_returns()
    took = f"demo took {minutes(time.time() - t0)}"
    made = os.environ.get("SOAR_DEMO_T0", "")  # when `make demo` started (the Makefile sets it)
    if made.isdigit():
        took += f" ({minutes(time.time() - int(made))} since `make demo` started, set-up included)"
    print(f"\nreport:      {REPORT / 'report.md'}\nmain figure: {MAIN_FIGURE}\n"
          f"headline:    {headline()}\n{took}")


if __name__ == "__main__":
    main()
