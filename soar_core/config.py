"""Run configuration: explicit dataclasses plus per-environment presets (rl-zoo style).

A run is fully described by a `RunConfig`; its hash is the run id, so every hyperparameter that
changes the result must live here. Presets hold the paper's values (algorithms.md sections 1, 5,
6); cheap environments get a smaller loop so that a demo finishes in minutes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from soar_core.sac import SACConfig

# Bump when the meaning of a results column or of a config field changes. 2: the learners match
# the paper's code (CSIL's unsquashed prior, SAC's entropy in [-1, 1], the reward-net layout,
# OPT-AIL's per-critic penalty, SQIL's mixed actor batch, BC's budget) and `critic_reward`.
SCHEMA_VERSION = 2
CRITIC_REWARDS = ("learned", "env")  # what the critics train on: r_theta, or the stored env reward
# LoopConfig fields not in run ids: when state is saved changes nothing a run computes
CHECKPOINT_FIELDS = ("checkpoint_every", "checkpoint_minutes", "keep_best", "tensorboard")
# Fields added after a schema version, with the value that reproduces what runs computed before
# them: at that value a field is left out of the run id, so adding it renames no finished run.
# A new field with a default that keeps today's behaviour goes here (tests/test_run_ids.py pins
# the ids of a fixed set of configurations).
ID_NEUTRAL: dict[str, Any] = {"expert_data": ""}


@dataclass
class LoopConfig:
    """The outer loop of algorithms.md section 1."""

    iteration_steps: int = 5000  # policy-phase env steps (and SAC updates) per iteration
    start_steps: int = 1000  # uniform random actions until the buffer holds this many
    update_after: int = 1000  # SAC updates start once the buffer holds this many
    rollouts: int = 10  # fresh stochastic trajectories per iteration for the cost update
    eval_episodes: int = 20  # deterministic and stochastic episodes each, on the true reward
    horizon: int = 1000  # T
    checkpoint_every: int = 5  # iterations between checkpoints (at most)
    checkpoint_minutes: float = 10.0  # minutes between checkpoints (at most)
    keep_best: bool = False  # also keep the agent of the best deterministic evaluation
    tensorboard: bool = False  # also write each row as TensorBoard scalars (run_dir/tensorboard)


@dataclass
class RunConfig:
    env: str
    algo: str  # full name, e.g. "ml-irl+soar"
    base_algo: str
    soar: bool
    seed: int
    steps: int  # policy-phase env steps of the run
    experts: int = 16  # number of demonstrations used
    expert_data: str = ""  # fingerprint of the demonstrations file: new data, new run id
    critic_reward: str = "learned"  # "env": the public code's critics, on the stored env reward
    sac: SACConfig = field(default_factory=SACConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    method: dict[str, Any] = field(default_factory=dict)  # the method's own hyperparameters
    device: str = "auto"  # not part of the id: the same run on CPU or GPU is the same run

    @property
    def iterations(self) -> int:
        return -(-self.steps // self.loop.iteration_steps)

    def iteration_steps_at(self, it: int) -> int:
        """Policy-phase steps of iteration it (the last one may be shorter)."""
        return min(self.loop.iteration_steps, self.steps - it * self.loop.iteration_steps)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        d = dict(d)
        sac = dict(d.pop("sac"))
        sac["hidden"] = tuple(sac["hidden"])
        return cls(sac=SACConfig(**sac), loop=LoopConfig(**d.pop("loop")), **d)

    def run_id(self) -> str:
        d = self.to_dict()
        d.pop("device")
        for k in CHECKPOINT_FIELDS:  # when state is saved does not change what a run computes
            d["loop"].pop(k, None)
        for dotted, neutral in ID_NEUTRAL.items():
            *parents, leaf = dotted.split(".")
            owner = d
            for key in parents:
                owner = owner[key]
            if leaf in owner and owner[leaf] == neutral:
                owner.pop(leaf)
        d["schema"] = SCHEMA_VERSION
        blob = json.dumps(d, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:12]

    def dirname(self) -> str:
        return f"{self.env}__{self.algo}__s{self.seed}__{self.run_id()}"


# Per-environment overrides of the loop and SAC defaults, and of the reward-net width.
ENV_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "Hopper-v5": {},
    "Walker2d-v5": {},
    "HalfCheetah-v5": {},
    "Ant-v5": {"method": {"reward_hidden": (128, 128)}},
    "Humanoid-v5": {},
    # Cheap environments: shorter iterations so a run shows learning within minutes on a CPU.
    "Pendulum-v1": {
        "loop": {"iteration_steps": 1000, "horizon": 200, "rollouts": 10, "eval_episodes": 10},
        # CSIL's 10 epochs at lr 1e-4 are ~130 steps on 3200 pairs: a prior worse than random
        "method": {"reward_lr": 1e-3, "reward_steps": 5, "bc_lr": 1e-3, "bc_epochs": 100},
    },
    "InvertedPendulum-v5": {
        "loop": {"iteration_steps": 2000, "eval_episodes": 10},
        "method": {"reward_lr": 1e-3, "reward_steps": 5},
    },
}


def env_preset(env_id: str) -> dict[str, dict[str, Any]]:
    return ENV_PRESETS.get(env_id, {})
