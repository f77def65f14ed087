"""One full Hopper-v5 iteration on one core, and how much of it is not SAC updates.

An iteration as the loop runs it (algorithms.md section 1): 5000 policy-phase env steps with one
SAC update each, 10 stochastic rollouts, ML-IRL's cost update, then 20 deterministic and 20
stochastic evaluation episodes. The buffer is first filled with 1000 random-action steps
(untimed), so every timed step updates. Times every phase, and the SAC updates inside the policy
phase, for L = 1 (ml-irl) and L = 4 (ml-irl+soar) in one run; the last line is interface.md's.

    python bench/iteration.py [--steps 5000] [--precision fp32|bf16]
"""

from __future__ import annotations

import time

from common import one_core, parser

from soar_core.loop import Trainer
from soar_core.runs import resolve


def one_iteration(algo: str, steps: int, precision: str, device: str) -> dict[str, float]:
    cfg = resolve(algo, "Hopper-v5", 0, steps + 1000, device=device)
    cfg.loop.iteration_steps = steps
    cfg.sac.precision = precision
    trainer = Trainer(cfg)
    trainer.policy_phase(cfg.loop.start_steps)  # fill the buffer with random actions (untimed)
    spent = {"updates": 0.0}
    update = trainer.sac.update

    def timed(batch, actor_obs):
        t = time.perf_counter()
        out = update(batch, actor_obs)
        spent["updates"] += time.perf_counter() - t
        return out

    trainer.sac.update = timed
    t0 = time.perf_counter()
    trainer.policy_phase(steps)
    t1 = time.perf_counter()
    agent = trainer.episodes(cfg.loop.rollouts, False, trainer.rng)
    t2 = time.perf_counter()
    trainer.method.update(agent)
    t3 = time.perf_counter()
    trainer.evaluate()
    t4 = time.perf_counter()
    return {"total": t4 - t0, "updates": spent["updates"], "policy_phase": t1 - t0,
            "rollouts": t2 - t1, "cost_update": t3 - t2, "evaluation": t4 - t3}


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--steps", type=int, default=5000, help="policy-phase steps (the paper's 5000)")
    args = p.parse_args()
    one_core()
    share = {}
    for L, algo in ((1, "ml-irl"), (4, "ml-irl+soar")):
        t = one_iteration(algo, args.steps, args.precision, args.device)
        other = t["total"] - t["updates"]
        share[L] = 100 * other / t["total"]
        print(f"L={L}: iteration {t['total']:.1f}s = SAC updates {t['updates']:.1f}s + "
              f"the rest {other:.1f}s (policy-phase steps without their updates "
              f"{t['policy_phase'] - t['updates']:.1f}s, rollouts {t['rollouts']:.1f}s, "
              f"cost update {t['cost_update']:.2f}s, evaluation {t['evaluation']:.1f}s)")
    print(f"iteration overhead L1={share[1]:.1f}% L4={share[4]:.1f}%")


if __name__ == "__main__":
    main()
