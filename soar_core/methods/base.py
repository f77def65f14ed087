"""What a method plugs into the shared loop: its reward for the critics and its cost update.

A method module holds only what differs between methods: a config dataclass with its defaults,
its per-environment sigma presets for +soar, how it labels critic minibatches, and its update
after each iteration's rollouts. Everything else (SAC, the ensemble, the loop) is shared.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from soar_core.data.episodes import Episodes
from soar_core.data.experts import ExpertData
from soar_core.errors import SoarError, did_you_mean
from soar_core.hyperparams import env_hyperparams
from soar_core.lazy import torch
from soar_core.learn.buffer import Batch, ReplayBuffer
from soar_core.learn.rewards import LearnedReward, RewardConfig


@dataclass
class Context:
    """What a method may know about the run."""

    env_id: str
    obs_dim: int
    act_dim: int
    low: np.ndarray
    high: np.ndarray
    horizon: int
    device: torch.device
    rng: np.random.Generator
    expert: ExpertData | None
    critic_reward: str = "learned"  # "env": critics train on the stored env reward (paper code)


@dataclass
class NoConfig:
    pass


class Method:
    name: ClassVar[str]
    description: ClassVar[str] = ""
    state_only: ClassVar[bool | None] = None  # None: the reward reads no (s, a) features
    soar_applies: ClassVar[bool] = True  # False: refuse "+soar" (no critic ensemble to boost)
    soar_refusal: ClassVar[str] = ""
    needs_expert: ClassVar[bool] = True
    uses_sac: ClassVar[bool] = True
    imitation: ClassVar[bool] = True  # imitation methods never let critics see the env reward
    needs_rollouts: ClassVar[bool] = True  # the cost update reads fresh agent trajectories
    learns_reward: ClassVar[bool] = False  # its reward is learned (soar eval reports its return)
    # whether `--critic-reward env` (the public code's critics, on the env reward) applies
    env_critics_apply: ClassVar[bool] = False
    env_critics_refusal: ClassVar[str] = "its public code does not train critics on the env reward"
    # whether `loop.absorbing` applies: a learned reward that scores the absorbing state
    absorbing_applies: ClassVar[bool] = False
    Config: ClassVar[type] = NoConfig  # the method's hyperparameters and their defaults
    default_sigma: ClassVar[float] = 5.0  # sigma of +soar where `per_env` gives none
    # The method's own per-env values: "sigma" (of +soar) and fields of Config. What every method
    # shares on an env is in `soar_core.hyperparams` instead.
    per_env: ClassVar[dict[str, dict[str, Any]]] = {}
    sac_overrides: ClassVar[dict[str, Any]] = {}  # the method's SAC values, e.g. OPT-AIL's q_penalty

    def __init__(self, ctx: Context, cfg: Any):
        self.ctx, self.cfg = ctx, cfg

    @classmethod
    def sigma_for(cls, env_id: str) -> float:
        return cls.per_env.get(env_id, {}).get("sigma", cls.default_sigma)

    @classmethod
    def method_defaults(cls, env_id: str) -> dict[str, Any]:
        """The Config of a run on env_id before the command line: the dataclass defaults, the
        env's shared method values (for the fields this method has), then `per_env`."""
        fields = {f.name for f in dataclasses.fields(cls.Config)}
        shared = {k: v for k, v in env_hyperparams(env_id).method.items() if k in fields}
        own = {k: v for k, v in cls.per_env.get(env_id, {}).items() if k != "sigma"}
        unknown = sorted(set(own) - fields)
        if unknown:
            raise SoarError(f"{cls.name}'s per_env table for {env_id}: unknown key '{unknown[0]}'"
                            f"{did_you_mean(unknown[0], sorted(fields | {'sigma'}))}")
        return dataclasses.asdict(cls.Config(**{**shared, **own}))

    def pretrain(self) -> dict[str, float]:
        """Work done once before the loop (e.g. CSIL's behavioural cloning)."""
        return {}

    def reward(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        raise RuntimeError(f"{self.name} trains no critics, so it defines no reward")

    def critic_batch(self, buffer: ReplayBuffer, idx: np.ndarray) -> Batch:
        """Each pair's minibatch [L, B, ...], relabelled with the current learned reward, or,
        in the paper-code mode (`critic_reward="env"`), with the env reward stored in the buffer
        as the public code does."""
        if self.ctx.critic_reward == "env":
            return buffer.gather(idx, env_reward=True)
        batch = buffer.gather(idx)
        with torch.no_grad():
            return batch._replace(rew=self.reward(batch.obs, batch.act, batch.next_obs))

    def actor_obs(self, buffer: ReplayBuffer, idx: np.ndarray) -> torch.Tensor:
        """The actor's batch of states [B, d] at buffer rows idx [B] (its own draw, not a
        critic's); SQIL mixes expert states in."""
        return torch.from_numpy(buffer.obs[idx]).to(self.ctx.device)

    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """The policy of a method that trains no SAC (`uses_sac = False`, e.g. BC)."""
        raise RuntimeError(f"{self.name} acts through SAC")

    def update(self, agent: Episodes) -> dict[str, float]:
        """The cost update after each iteration's fresh rollouts; returns diagnostics."""
        return {}

    def after_update(self, agent: Episodes) -> dict[str, float]:
        """What follows every cost update whatever the method (reward centring)."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


def to_tensor(x: np.ndarray, device: torch.device) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, np.float32), device=device)


def transitions(data: Episodes, device: torch.device) -> tuple[torch.Tensor, ...]:
    """(s_t, a_t, s_{t+1}) of flat episodes (demonstrations or rollouts) as tensors."""
    return tuple(to_tensor(x, device) for x in (data.observations, data.actions,
                                                 data.next_observations))


class RewardNetMethod(Method):
    """What the methods that learn r_theta share (ML-IRL, RKL, OPT-AIL): the reward net and its
    optimiser, the expert transitions, relabelling and checkpoint state. They differ only in
    `update`, their cost step."""

    Config = RewardConfig
    env_critics_apply = True
    learns_reward = True
    absorbing_applies = True

    def __init__(self, ctx: Context, cfg: RewardConfig):
        super().__init__(ctx, cfg)
        self.r = LearnedReward(ctx.obs_dim, ctx.act_dim, bool(self.state_only), cfg, ctx.device)
        self.expert = transitions(ctx.expert, ctx.device)
        # reward centring (`method.reward_center`): the critics' labels are r - centre, the
        # centre the mean of r over the states of the latest reward step (before the first
        # one: over the expert's). A constant shift of r, which the ML-IRL loss cannot see,
        # then no longer reaches the critics as a survival bonus or penalty.
        self.centre = self._mean_reward(self.expert) if cfg.reward_center else None

    def reward(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        return self.r(obs, act, next_obs)

    def critic_batch(self, buffer: ReplayBuffer, idx: np.ndarray) -> Batch:
        batch = super().critic_batch(buffer, idx)
        if self.centre is None or self.ctx.critic_reward == "env":
            return batch
        return batch._replace(rew=batch.rew - self.centre)

    def _mean_reward(self, *data: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """Mean of r over the states of every (obs, act, next_obs) set in data, pooled."""
        with torch.no_grad():
            return torch.cat([self.r(*d) for d in data]).mean()

    def after_update(self, agent: Episodes) -> dict[str, float]:
        if self.centre is None:
            return {}
        self.centre = self._mean_reward(transitions(agent, self.ctx.device), self.expert)
        return {"reward_centre": self.centre.item()}

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"reward": self.r.state_dict()}
        if self.centre is not None:
            out["centre"] = self.centre
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.r.load_state_dict(state["reward"])
        if self.centre is not None and "centre" in state:
            self.centre = state["centre"].to(self.ctx.device)
