"""SQIL (soft Q imitation learning, Reddy et al. 2020): SAC whose critic minibatches mix expert
transitions labelled reward 1 with the learner's own (replay-buffer) transitions labelled 0.

Each critic pair's minibatch of B transitions is half and half, as in the SQIL paper (balanced
batches): B - B // 2 learner transitions at the pair's own buffer indices and B // 2 expert
transitions drawn uniformly (with replacement, the run's rng) from the demonstrations, fresh for
each pair. The actor's batch of states is mixed the same way (its own learner rows plus fresh
expert states), as in the public code [common/sac_sqil.py]. `done` comes from the data (the
expert's `terminated`, the buffer's terminations), never from a time limit. The environment's
reward never enters, and nothing is learned besides SAC: there is no cost update
(`needs_rollouts = False`).

sigma for `sqil+soar` was not tuned by the paper: its rewards are 0/1, a tenth of the +-10 scale
of the tuned methods, so the default is a tenth of their median sigma (10): 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soar_core.lazy import torch
from soar_core.learn.buffer import Batch, ReplayBuffer
from soar_core.methods.base import Context, Method, to_tensor


@dataclass
class SQILConfig:
    expert_fraction: float = 0.5  # share of each critic minibatch drawn from the demonstrations


class SQIL(Method):
    name = "sqil"
    description = "soft Q imitation: expert transitions reward 1, learner transitions 0"
    state_only = None  # the label is the data's source, not a function of (s, a)
    needs_rollouts = False
    env_critics_refusal = "its critics train on its 0/1 labels, in the public code too"
    Config = SQILConfig
    default_sigma = 1.0

    def __init__(self, ctx: Context, cfg: SQILConfig):
        super().__init__(ctx, cfg)
        dev, e = ctx.device, ctx.expert
        self.expert = (to_tensor(e.observations, dev), to_tensor(e.actions, dev),
                       to_tensor(e.next_observations, dev), to_tensor(e.terminated, dev))

    def reward(self, obs, act, next_obs):
        """The label of any learner (buffer) transition: 0."""
        return torch.zeros(obs.shape[:-1], device=obs.device)

    def _n_expert(self, batch: int) -> int:
        return int(round(batch * self.cfg.expert_fraction))

    def _expert_rows(self, shape: tuple[int, ...]) -> torch.Tensor:
        n = len(self.expert[0])
        return torch.as_tensor(self.ctx.rng.integers(0, n, size=shape), device=self.ctx.device)

    def actor_obs(self, buffer: ReplayBuffer, idx: np.ndarray) -> torch.Tensor:
        n_e = self._n_expert(len(idx))
        ours = super().actor_obs(buffer, idx[:len(idx) - n_e])
        return torch.cat([ours, self.expert[0][self._expert_rows((n_e,))]])

    def critic_batch(self, buffer: ReplayBuffer, idx: np.ndarray) -> Batch:
        L, B = idx.shape
        n_e = self._n_expert(B)
        ours = buffer.gather(idx[:, :B - n_e])
        ie = self._expert_rows((L, n_e))
        obs, act, next_obs, done = (x[ie] for x in self.expert)
        dev = self.ctx.device
        rew = torch.cat([torch.zeros(L, B - n_e, device=dev), torch.ones(L, n_e, device=dev)], 1)
        return Batch(torch.cat([ours.obs, obs], 1), torch.cat([ours.act, act], 1), rew,
                     torch.cat([ours.next_obs, next_obs], 1), torch.cat([ours.done, done], 1))
