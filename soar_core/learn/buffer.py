"""Replay buffer shared by every critic pair; each pair draws its own minibatch from it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from soar_core.lazy import torch


class Batch(NamedTuple):
    """Transitions with a leading [L] axis (one minibatch per critic pair): obs [L, B, d] etc."""

    obs: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor | None  # what the critics train on: learned, never the env's in imitation
    next_obs: torch.Tensor
    done: torch.Tensor  # 1.0 where the episode *terminated* (never for time-limit truncation)


class ReplayBuffer:
    """A ring buffer in host memory; sampled minibatches are moved to the training device.

    It stores the environment's reward too, but only expert training (SAC on the true reward)
    reads it: imitation methods relabel every minibatch with their learned reward.
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, device: torch.device):
        self.capacity, self.device = capacity, device
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.act = np.zeros((capacity, act_dim), np.float32)
        self.env_rew = np.zeros(capacity, np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.ptr, self.size = 0, 0

    def add(self, obs, act, env_rew: float, next_obs, terminated: bool) -> None:
        i = self.ptr
        self.obs[i], self.act[i], self.next_obs[i] = obs, act, next_obs
        self.env_rew[i], self.done[i] = env_rew, float(terminated)
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_index(self, rng: np.random.Generator, n: int, batch: int) -> np.ndarray:
        return rng.integers(0, self.size, size=(n, batch))

    def gather(self, idx: np.ndarray, env_reward: bool = False) -> Batch:
        """Transitions at idx [n, B]. `rew` is None unless the env reward is asked for (expert
        training only), so an imitation method that forgot to relabel fails loudly."""

        def t(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(a[idx]).to(self.device, non_blocking=True)

        rew = t(self.env_rew) if env_reward else None
        return Batch(t(self.obs), t(self.act), rew, t(self.next_obs), t(self.done))

    def state_dict(self) -> dict:
        """Tensors and ints only, so checkpoints load with `weights_only=True`."""
        n = self.size
        out: dict = {k: torch.from_numpy(getattr(self, k)[:n].copy())
                     for k in ("obs", "act", "env_rew", "next_obs", "done")}
        out["ptr"] = self.ptr
        return out

    def load_state_dict(self, state: dict) -> None:
        n = len(state["obs"])
        for k in ("obs", "act", "env_rew", "next_obs", "done"):
            v = state[k]
            getattr(self, k)[:n] = v.numpy() if isinstance(v, torch.Tensor) else v
        self.size, self.ptr = n, int(state["ptr"])
