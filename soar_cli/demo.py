"""`make demo`: the default study, end to end on a cheap environment, in minutes on 2 CPU cores.

1. an expert for Pendulum-v1 (shipped in expert_data/; collected here if missing),
2. ML-IRL against ML-IRL+SOAR, 2 seeds each, as local processes,
3. the tabular SOAR-IL exploration study (seconds),
4. `soar report` over both, ending with a table of final returns.
Each step is an ordinary `soar` command, printed before it runs, so it can be re-run by hand.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

ENV, STEPS, OUT = "Pendulum-v1", 14_000, Path("results/demo")
STEPS_OF = [
    ["run", "--algos", "ml-irl,ml-irl+soar", "--envs", ENV, "--seeds", "2", "--steps", str(STEPS),
     "--workers", "2", "--out", str(OUT / "mujoco")],
    ["run", "--algos", "tabular,tabular+soar", "--envs", "tabular-hard", "--critics", "1,3,10",
     "--seeds", "10", "--out", str(OUT / "tabular")],
    ["report", str(OUT / "mujoco"), str(OUT / "tabular"), "--out", str(OUT / "report"),
     "--normalize", "d4rl"],
]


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

    from soar_core.experts import read_meta

    df = pd.concat(pd.read_parquet(p) for p in sorted((OUT / "mujoco").glob("*/curve.parquet")))
    last = df.sort_values("step").groupby(["algo", "seed"]).tail(1)
    meta = read_meta(ENV) or {}
    t = Table(title=f"{ENV}, {STEPS:,} steps: final deterministic return (expert "
                    f"{meta.get('expert_return', float('nan')):.1f}, random "
                    f"{meta.get('random_return', float('nan')):.1f})")
    for col in ("method", "seeds", "mean", "per seed"):
        t.add_column(col)
    for algo, g in last.groupby("algo"):
        t.add_row(algo, str(len(g)), f"{g['det_return'].mean():.1f}",
                  ", ".join(f"{v:.1f}" for v in g["det_return"]))
    Console().print(t)


def main() -> None:
    if not (Path("expert_data") / ENV / "demos.npz").exists():
        soar(["collect-experts", "--envs", ENV, "--steps", "15000", "--episodes", "32"])
    for args in STEPS_OF:
        soar(args)
    final_returns()
    print(f"\ndemo done: report at {OUT / 'report' / 'report.md'}")


if __name__ == "__main__":
    main()
