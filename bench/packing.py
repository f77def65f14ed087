"""Seed packing: policy-phase steps/s of one job with K packed seeds against K single jobs.

Hopper-v5, the paper's loop: every timed env step is followed by one SAC update (the buffer is
first filled with 1000 random-action steps, untimed), with ML-IRL's reward relabelling the
critics' minibatches. Both sides get the same cores (`--cores`, default: all this process may
use): the K single jobs run `cores` at a time with one torch thread each, as `soar run
--workers <cores>` runs them; the packed job is one process with `cores` torch threads, as
`soar run --seeds-per-job K --threads <cores>` runs it. Each job is its own process (timed from
inside, set-up excluded), for L = 1 (ml-irl) and L = 4 (ml-irl+soar). The last line is
interface.md's.

    python bench/packing.py [--k 4] [--steps 2000] [--cores 2] [--precision fp32|bf16]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from common import parser

HERE = Path(__file__).resolve().parent


def worker(algo: str, seeds: list[int], steps: int, threads: int, precision: str,
           device: str) -> float:
    """In this process: policy-phase steps/s of `seeds` (packed when more than one)."""
    import torch

    from soar_core.runs.resolve import resolve
    from soar_core.train.loop import Trainer
    from soar_core.train.packed import PackedTrainer

    torch.set_num_threads(threads)
    cfgs = []
    for s in seeds:
        cfg = resolve(algo, "Hopper-v5", s, steps + 1000, device=device, precision=precision)
        cfg.loop.iteration_steps = steps
        cfgs.append(cfg)
    warm = cfgs[0].loop.start_steps
    if len(seeds) == 1:
        t = Trainer(cfgs[0])
        t.policy_phase(warm)
        start = time.perf_counter()
        t.policy_phase(steps)
    else:
        p = PackedTrainer(cfgs, [None] * len(cfgs))
        p.policy_phase(warm, 0)
        start = time.perf_counter()
        p.policy_phase(steps, 1)
    return len(seeds) * steps / (time.perf_counter() - start)


def spawn(algo: str, seeds: list[int], args, threads: int) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    cmd = [sys.executable, str(HERE / "packing.py"), "--worker", algo, "--seeds",
           ",".join(map(str, seeds)), "--steps", str(args.steps), "--threads", str(threads),
           "--precision", args.precision, "--device", args.device]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)


def rate(procs: list[subprocess.Popen]) -> list[float]:
    out = []
    for p in procs:
        stdout, _ = p.communicate()
        if p.returncode:
            raise SystemExit(f"a bench worker failed (exit {p.returncode})")
        out.append(json.loads(stdout.strip().splitlines()[-1])["steps_per_s"])
    return out


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--k", type=int, default=4, help="seeds per packed job")
    p.add_argument("--steps", type=int, default=2000, help="timed policy-phase steps per seed")
    p.add_argument("--cores", type=int, default=len(os.sched_getaffinity(0)))
    p.add_argument("--worker", help=argparse_hidden())
    p.add_argument("--seeds", help=argparse_hidden())
    p.add_argument("--threads", type=int, default=1, help=argparse_hidden())
    args = p.parse_args()
    if args.worker:
        seeds = [int(s) for s in args.seeds.split(",")]
        r = worker(args.worker, seeds, args.steps, args.threads, args.precision, args.device)
        print(json.dumps({"steps_per_s": r}))
        return
    speedup = {}
    for L, algo in ((1, "ml-irl"), (4, "ml-irl+soar")):
        seeds = list(range(args.k))
        # K single jobs, `cores` at a time: total steps over the wall time of all rounds
        single_rates, wall = [], 0.0
        for i in range(0, args.k, args.cores):
            procs = [spawn(algo, [s], args, 1) for s in seeds[i:i + args.cores]]
            rates = rate(procs)
            single_rates += rates
            wall += max(args.steps / r for r in rates)  # the round lasts as long as its slowest
        single_total = args.k * args.steps / wall
        packed = rate([spawn(algo, seeds, args, args.cores)])[0]
        speedup[L] = packed / single_total
        print(f"L={L}: {args.k} single jobs, {args.cores} at a time: {single_total:.0f} steps/s "
              f"in all (each {min(single_rates):.0f}-{max(single_rates):.0f}); one job of "
              f"{args.k} packed seeds, {args.cores} threads: {packed:.0f} steps/s "
              f"({speedup[L]:.2f}x)", flush=True)
    print(f"packing K={args.k} speedup L1={speedup[1]:.2f} L4={speedup[4]:.2f}")


def argparse_hidden() -> str:
    import argparse

    return argparse.SUPPRESS


if __name__ == "__main__":
    main()
