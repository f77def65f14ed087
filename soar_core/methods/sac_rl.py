"""Plain SAC on the environment's true reward: how experts are trained (algorithms.md section 5).

Not an imitation method: it is the one place where critics read the stored env reward.
"""

from __future__ import annotations

import numpy as np

from soar_core.learn.buffer import Batch, ReplayBuffer
from soar_core.methods.base import Method


class TrueRewardSAC(Method):
    name = "sac"
    description = "RL on the true reward (expert training, not imitation)"
    needs_expert = False
    needs_rollouts = False
    imitation = False
    env_critics_apply = True  # always: this is RL on the env reward

    def critic_batch(self, buffer: ReplayBuffer, idx: np.ndarray) -> Batch:
        return buffer.gather(idx, env_reward=True)
