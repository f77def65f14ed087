"""ML-IRL (Zeng et al. 2022; public name maxentirl): maximum-likelihood IRL, one reward step per
iteration on T (mean_agent r - mean_expert r). `ml-irl` uses a state-only reward r(s'),
`ml-irl-sa` (Alg. 9) a state-action reward r(s, a)."""

from __future__ import annotations

from soar_core.data.episodes import Episodes
from soar_core.learn.rewards import ml_irl_update
from soar_core.methods.base import RewardNetMethod, transitions


class MLIRL(RewardNetMethod):
    name = "ml-irl"
    description = "maximum-likelihood IRL, state-only reward r(s')"
    state_only = True
    per_env = {  # sigma of +soar (algorithms.md section 5)
        "Hopper-v5": {"sigma": 50},
        "Walker2d-v5": {"sigma": 0.5},
        "Ant-v5": {"sigma": 10},
        "Humanoid-v5": {"sigma": 5},
        "HalfCheetah-v5": {"sigma": 500},
    }

    def update(self, agent: Episodes) -> dict[str, float]:
        return ml_irl_update(self.r, transitions(agent, self.ctx.device), self.expert,
                             self.cfg.reward_steps, self.ctx.horizon)


class MLIRLSA(MLIRL):
    name = "ml-irl-sa"
    description = "maximum-likelihood IRL, state-action reward r(s, a)"
    state_only = False
    per_env = {  # sigma of +soar (algorithms.md section 5)
        "Hopper-v5": {"sigma": 10},
        "Walker2d-v5": {"sigma": 0.5},
        "Ant-v5": {"sigma": 5},
        "Humanoid-v5": {"sigma": 50},
        "HalfCheetah-v5": {"sigma": 50},
    }
