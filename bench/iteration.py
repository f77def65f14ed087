"""One full Hopper-v5 iteration on one core, and how much of it is not SAC updates.

An iteration as the loop runs it (algorithms.md section 1): 5000 policy-phase env steps with one
SAC update each, 10 stochastic rollouts, ML-IRL's cost update, then 20 deterministic and 20
stochastic evaluation episodes. An update is counted as `bench/critic_update.py` counts it:
drawing its L + 1 minibatches and relabelling the critics' ones included (the line also gives
the share without them). The buffer is first filled with 1000 random-action steps
(untimed), so every timed step updates. Times every phase, and the SAC updates inside the policy
phase, for L = 1 (ml-irl) and L = 4 (ml-irl+soar) in one run; the last line is interface.md's.

    python bench/iteration.py [--steps 5000] [--precision fp32|bf16]
"""

from __future__ import annotations

import time

from common import one_core, parser

from soar_core.runs.resolve import resolve
from soar_core.train.loop import Trainer


def one_iteration(algo: str, steps: int, precision: str, device: str) -> dict[str, float]:
    cfg = resolve(algo, "Hopper-v5", 0, steps + 1000, device=device)
    cfg.loop.iteration_steps = steps
    cfg.sac.precision = precision
    trainer = Trainer(cfg)
    trainer.policy_phase(cfg.loop.start_steps)  # fill the buffer with random actions (untimed)
    spent = {"updates": 0.0, "sample_relabel": 0.0}

    def timed(obj, name: str, key: str) -> None:
        inner = getattr(obj, name)

        def wrapper(*args):
            t = time.perf_counter()
            out = inner(*args)
            spent[key] += time.perf_counter() - t
            return out

        setattr(obj, name, wrapper)

    timed(trainer.sac, "update", "updates")
    # an update as bench/critic_update.py times it: its L + 1 minibatches drawn and relabelled
    timed(trainer.buffer, "sample_index", "sample_relabel")
    timed(trainer.method, "critic_batch", "sample_relabel")
    timed(trainer.method, "actor_obs", "sample_relabel")
    t0 = time.perf_counter()
    trainer.policy_phase(steps)
    t1 = time.perf_counter()
    agent = trainer.episodes(cfg.loop.rollouts, False, trainer.rng)
    t2 = time.perf_counter()
    trainer.method.update(agent)
    t3 = time.perf_counter()
    trainer.evaluate()
    t4 = time.perf_counter()
    return {"total": t4 - t0, "updates": spent["updates"], "sample_relabel": spent["sample_relabel"],
            "policy_phase": t1 - t0,
            "rollouts": t2 - t1, "cost_update": t3 - t2, "evaluation": t4 - t3}


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--steps", type=int, default=5000, help="policy-phase steps (the paper's 5000)")
    args = p.parse_args()
    one_core()
    share = {}
    for L, algo in ((1, "ml-irl"), (4, "ml-irl+soar")):
        t = one_iteration(algo, args.steps, args.precision, args.device)
        updates = t["updates"] + t["sample_relabel"]
        other = t["total"] - updates
        share[L] = 100 * other / t["total"]
        print(f"L={L}: iteration {t['total']:.1f}s = SAC updates {updates:.1f}s (SAC.update "
              f"{t['updates']:.1f}s + drawing and relabelling their minibatches "
              f"{t['sample_relabel']:.1f}s, as bench/critic_update.py counts an update) + the "
              f"rest {other:.1f}s (policy-phase env steps, actions and buffer writes "
              f"{t['policy_phase'] - updates:.1f}s, rollouts {t['rollouts']:.1f}s, cost update "
              f"{t['cost_update']:.2f}s, evaluation {t['evaluation']:.1f}s); without counting "
              f"the minibatches: {100 * (t['total'] - t['updates']) / t['total']:.1f}%")
    print(f"iteration overhead L1={share[1]:.1f}% L4={share[4]:.1f}%")


if __name__ == "__main__":
    main()
