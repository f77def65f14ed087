"""Reward-step ablation for honest (learned-reward) ML-IRL on Hopper-v5 (issue 13 item 6): reward
lr 1e-4 / 1e-3 x 1 / 10 Adam steps per iteration, 2 seeds, 50k steps; the paper's setting
(1e-4, 1 step) stays soar's default. A script until `soar run --set` exists:

    python docs/reference-study/ablation.py OUT_DIR
"""

import sys
from pathlib import Path

import torch

from soar_core.runs.execute import execute
from soar_core.runs.resolve import resolve

torch.set_num_threads(1)
out = Path(sys.argv[1])
for seed in (0, 1):
    for lr in (1e-4, 1e-3):
        for steps in (1, 10):
            cfg = resolve("ml-irl", "Hopper-v5", seed, 50_000)
            cfg.method["reward_lr"], cfg.method["reward_steps"] = lr, steps
            d = out / f"{cfg.dirname()}__lr{lr:g}_k{steps}"
            print(d.name, execute(cfg.to_dict(), str(d), "expert_data"), flush=True)
