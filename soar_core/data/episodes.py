"""Episodes back to back in flat arrays: the one layout of demonstrations (`experts.ExpertData`)
and of the agent's rollouts (`learn.rollout.run_episodes`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Episodes:
    """Episodes back to back (the same flat layout as `ExpertData`)."""

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    episode_lengths: np.ndarray

    @property
    def returns(self) -> np.ndarray:
        ends = np.cumsum(self.episode_lengths)
        return np.add.reduceat(self.rewards, ends - self.episode_lengths) if len(ends) else ends

    @property
    def steps(self) -> int:
        return int(self.episode_lengths.sum())

    def episode_slices(self) -> list[slice]:
        ends = np.cumsum(self.episode_lengths)
        return [slice(int(e - n), int(e)) for n, e in zip(self.episode_lengths, ends, strict=True)]
