"""Run configuration: one `RunConfig` per run, resolved once (`runs/resolve.py`) and carried whole.

A run is fully described by a `RunConfig` (with its `SACConfig` and `LoopConfig`); its hash is the
run id, so every hyperparameter that changes the result must live here. The values come from the
dataclass defaults, the per-env table (`soar_core.hyperparams`) and the method's own table, then
the command line. This module imports nothing of soar: every part may read a config.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

# Bump when the meaning of a results column or of a config field changes. 2: the learners match
# the paper's code (CSIL's unsquashed prior, SAC's entropy in [-1, 1], the reward-net layout,
# OPT-AIL's per-critic penalty, SQIL's mixed actor batch, BC's budget) and `critic_reward`.
SCHEMA_VERSION = 2
CRITIC_REWARDS = ("learned", "env")  # what the critics train on: r_theta, or the stored env reward
# LoopConfig fields not in run ids: when state is saved changes nothing a run computes
CHECKPOINT_FIELDS = ("checkpoint_every", "checkpoint_minutes", "keep_best", "tensorboard", "wandb")
# Fields added after a schema version, with the value that reproduces what runs computed before
# them: at that value a field is left out of the run id, so adding it renames no finished run.
# A new field with a default that keeps today's behaviour goes here (tests/test_hyperparameters.py
# pins the ids of a fixed set of configurations).
ID_NEUTRAL: dict[str, Any] = {"expert_data": "", "loop.absorbing": False,
                               "method.reward_center": False, "method.reward_zero_init": False,
                               "sac.ensemble": "independent", "sac.dropout": 0.01}
# Fields renamed after schema 2 without a change of meaning (new dotted name -> old). Run ids hash
# the old spelling and configs saved with it load, so a rename renames no finished run.
RENAMED: dict[str, str] = {"sac.sigma": "sac.clip", "method.reward_bound": "method.reward_clip",
                           "method.disc_logit_bound": "method.disc_clip"}
# Fields whose per-env paper value was implicit (None: "the paper's") until it became data in the
# method's table, with the values None stood for then (RKL's table at schema 2: 5 residual blocks
# on Ant-v5, 2 elsewhere). A record, not a source: the method's table may change later, what a
# saved None meant may not. At that value the id still hashes None.
WAS_IMPLICIT: dict[str, dict[str, Any]] = {"method.disc_blocks": {"Ant-v5": 5, "*": 2}}


@dataclass
class SACConfig:
    """The paper's SAC hyperparameters (algorithms.md section 2)."""

    hidden: tuple[int, ...] = (256, 256)
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    alpha: float = 0.2  # fixed entropy temperature
    gamma: float = 0.99
    polyak: float = 0.995  # target <- polyak * target + (1 - polyak) * online
    batch_size: int = 100
    buffer_size: int = 1_000_000
    critics: int = 1  # L, number of critic pairs
    sigma: float = 0.0  # the clip of the ensemble std in the actor's objective
    kappa: float = 1.0  # weight of the clipped std
    q_penalty: float = 0.0  # lambda of OPT-AIL's -lambda * mean(Q) critic term (0 elsewhere)
    precision: str = "fp32"  # "bf16": hidden-layer matmuls in bfloat16 (weights, losses fp32)
    ensemble: str = "independent"  # the L pairs: "independent" | "dropout" | "shared" (below)
    dropout: float = 0.01  # the dropout rate of ensemble "dropout" (DroQ's)


@dataclass
class LoopConfig:
    """The outer loop of algorithms.md section 1."""

    iteration_steps: int = 5000  # policy-phase env steps (and SAC updates) per iteration
    start_steps: int = 1000  # uniform random actions until the buffer holds this many
    update_after: int = 1000  # SAC updates start once the buffer holds this many
    rollouts: int = 10  # fresh stochastic trajectories per iteration for the cost update
    eval_episodes: int = 20  # deterministic and stochastic episodes each, on the true reward
    horizon: int = 1000  # T
    absorbing: bool = False  # absorbing states at terminations (soar_core/learn/absorbing.py); off: paper
    checkpoint_every: int = 5  # iterations between checkpoints (at most)
    checkpoint_minutes: float = 10.0  # minutes between checkpoints (at most)
    keep_best: bool = False  # also keep the agent of the best deterministic evaluation
    tensorboard: bool = False  # also write each row as TensorBoard scalars (run_dir/tensorboard)
    wandb: bool = False  # also log each row to a Weights & Biases run (soar_core/train/tracking.py)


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
        """A config from `to_dict` (a run folder's config.json), old spellings (`RENAMED`) and
        implicit values (`WAS_IMPLICIT`) included."""
        d = {k: dict(v) if isinstance(v, dict) else v for k, v in d.items()}
        for new, old in RENAMED.items():
            section, new_leaf = new.split(".")
            old_leaf = old.split(".")[1]
            if old_leaf in d.get(section, {}):
                d[section][new_leaf] = d[section].pop(old_leaf)
        sac = d.pop("sac")
        sac["hidden"] = tuple(sac["hidden"])
        cfg = cls(sac=SACConfig(**sac), loop=LoopConfig(**d.pop("loop")), **d)
        for dotted in WAS_IMPLICIT:
            leaf = dotted.split(".")[1]
            if leaf in cfg.method and cfg.method[leaf] is None:
                cfg.method[leaf] = _implicit_value(dotted, cfg.env)
        return cfg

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
        for new, old in RENAMED.items():
            section, new_leaf = new.split(".")
            if new_leaf in d[section]:
                d[section][old.split(".")[1]] = d[section].pop(new_leaf)
        for dotted in WAS_IMPLICIT:
            leaf = dotted.split(".")[1]
            if leaf in d["method"] and d["method"][leaf] == _implicit_value(dotted, self.env):
                d["method"][leaf] = None
        d["schema"] = SCHEMA_VERSION
        blob = json.dumps(d, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:12]

    def dirname(self) -> str:
        return f"{self.env}__{self.algo}__s{self.seed}__{self.run_id()}"


def _implicit_value(dotted: str, env: str) -> Any:
    """The value that None stood for in field `dotted` on `env` (`WAS_IMPLICIT`)."""
    values = WAS_IMPLICIT[dotted]
    return values.get(env, values["*"])
