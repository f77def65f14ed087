"""Per-environment hyperparameters: every value that depends on the environment but not on the
method, in one table (rl-baselines3-zoo's per-env blocks, written as typed Python).

Where the other values live, each declared once:
- defaults: SAC's in `config.SACConfig`, the loop's in `config.LoopConfig`, each method's in its own
  module's Config dataclass;
- a method's per-env values (sigma of +soar, RKL's discriminator depth on Ant) in that method's
  `per_env` table, next to its defaults;
- here: what all methods share on an env: the run budget, the expert-training budget, loop and
  SAC values, and method values that every method whose Config has the field takes (the paper's
  128-128 reward nets on Ant, faster reward learning on the cheap envs).

Resolution order (fixed, `soar show RUN_DIR` prints the result): dataclass defaults, this table,
the method's `per_env` values, then the command line (`--critics`, `--clip`, `--set`). A key no
config has is an error naming the nearest valid one (`runs.resolve.check_preset`, tested for every entry).

Python rather than YAML: values keep their types (tuples, ints, floats) without a parser or a
schema, a reader finds each value with one grep, and the whole table fits one screen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# uniform-random episodes (x T steps) before an expert's SAC updates start (algorithms.md sec. 5)
EXPERT_RANDOM_EPISODES = 10
EXPERT_EVAL_EPISODES = 5  # an expert's training curve is a progress signal only


@dataclass(frozen=True)
class EnvHyperparams:
    steps: int  # policy-phase env steps of a full run (the paper's plot cap)
    expert_steps: int  # SAC training steps of `soar collect-experts` (the paper's)
    loop: dict[str, Any] = field(default_factory=dict)  # LoopConfig fields
    sac: dict[str, Any] = field(default_factory=dict)  # SACConfig fields
    method: dict[str, Any] = field(default_factory=dict)  # taken by each method having the field


ENV_HYPERPARAMS: dict[str, EnvHyperparams] = {
    "Hopper-v5": EnvHyperparams(steps=1_000_000, expert_steps=1_000_000),
    "Walker2d-v5": EnvHyperparams(steps=1_500_000, expert_steps=3_000_000),
    "Ant-v5": EnvHyperparams(steps=1_200_000, expert_steps=3_000_000,
                             method={"reward_hidden": (128, 128)}),
    "Humanoid-v5": EnvHyperparams(steps=1_000_000, expert_steps=3_000_000),
    "HalfCheetah-v5": EnvHyperparams(steps=1_500_000, expert_steps=3_000_000),
    # Cheap environments: shorter iterations so a run shows learning within minutes on a CPU.
    # Pendulum-v1 is no paper env, so its budget and networks are soar's: `make demo`'s study (3
    # seeds of ml-irl and of ml-irl+soar) in about 3 minutes on 2 CPU cores (issue 29). 64-64
    # SAC networks (a 3-d observation, a 1-d action) learn it as the paper's 256-256 do, at a
    # third of the cost; 12k steps take ML-IRL(+SOAR) most of the way from random to the expert.
    "Pendulum-v1": EnvHyperparams(
        steps=12_000, expert_steps=30_000,
        loop={"iteration_steps": 1000, "horizon": 200, "rollouts": 10, "eval_episodes": 10},
        sac={"hidden": (64, 64)},
        # CSIL's 10 epochs at lr 1e-4 are ~130 steps on 3200 pairs: a prior worse than random
        method={"reward_lr": 1e-3, "reward_steps": 5, "bc_lr": 1e-3, "bc_epochs": 100}),
    "InvertedPendulum-v5": EnvHyperparams(
        steps=50_000, expert_steps=50_000,
        loop={"iteration_steps": 2000, "eval_episodes": 10},
        method={"reward_lr": 1e-3, "reward_steps": 5}),
}


# Any other Gymnasium id with Box spaces (`envs.registered_info`): Hopper's budgets, every other
# value the shared default (its T comes from its spec).
DEFAULT = EnvHyperparams(steps=1_000_000, expert_steps=1_000_000)


def env_hyperparams(env_id: str) -> EnvHyperparams:
    """The env's entry (no simulator import for the table's envs: the report code reads budgets
    from here too); `DEFAULT` for any other registered Gymnasium id with Box spaces."""
    if env_id in ENV_HYPERPARAMS:
        return ENV_HYPERPARAMS[env_id]
    from soar_core.data.envs import env_info  # the registry lookup: only for envs outside the table

    env_info(env_id)  # an unknown or unusable id is a one-line error naming the nearest ones
    return DEFAULT
