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

ENV, STEPS, OUT = "Pendulum-v1", 12_000, Path("results/demo")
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


def main() -> None:
    if not (Path("expert_data") / ENV / "demos.npz").exists():
        soar(["collect-experts", "--envs", ENV, "--steps", "15000", "--episodes", "32"])
    for args in STEPS_OF:
        soar(args)
    print(f"\ndemo done: report at {OUT / 'report' / 'report.md'}")


if __name__ == "__main__":
    main()
