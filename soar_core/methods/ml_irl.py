"""ML-IRL (Zeng et al. 2022; public name maxentirl): maximum-likelihood IRL, one reward step per
iteration on T (mean_agent r - mean_expert r). `ml-irl` uses a state-only reward r(s'),
`ml-irl-sa` (Alg. 9) a state-action reward r(s, a)."""

from __future__ import annotations

from soar_core.methods.base import Context, Method, to_tensor
from soar_core.rewards import LearnedReward, RewardConfig, ml_irl_loss
from soar_core.rollout import Episodes


class MLIRL(Method):
    name = "ml-irl"
    description = "maximum-likelihood IRL, state-only reward r(s')"
    state_only = True
    Config = RewardConfig
    clip_presets = {"Hopper-v5": 50, "Walker2d-v5": 0.5, "Ant-v5": 10, "Humanoid-v5": 5,
                    "HalfCheetah-v5": 500}

    def __init__(self, ctx: Context, cfg: RewardConfig):
        super().__init__(ctx, cfg)
        self.r = LearnedReward(ctx.obs_dim, ctx.act_dim, self.state_only, cfg, ctx.device)
        e, dev = ctx.expert, ctx.device
        self.expert = (to_tensor(e.observations, dev), to_tensor(e.actions, dev),
                       to_tensor(e.next_observations, dev))

    def reward(self, obs, act, next_obs):
        return self.r(obs, act, next_obs)

    def update(self, agent: Episodes) -> dict[str, float]:
        dev = self.ctx.device
        ours = (to_tensor(agent.observations, dev), to_tensor(agent.actions, dev),
                to_tensor(agent.next_observations, dev))
        for _ in range(self.cfg.reward_steps):
            r_agent, r_expert = self.r(*ours), self.r(*self.expert)
            loss = ml_irl_loss(r_agent, r_expert, self.ctx.horizon)
            self.r.step(loss)
        return {"cost_loss": loss.item(), "reward_expert": r_expert.mean().item(),
                "reward_agent": r_agent.mean().item()}

    def state_dict(self):
        return {"reward": self.r.state_dict()}

    def load_state_dict(self, state):
        self.r.load_state_dict(state["reward"])


class MLIRLSA(MLIRL):
    name = "ml-irl-sa"
    description = "maximum-likelihood IRL, state-action reward r(s, a)"
    state_only = False
    clip_presets = {"Hopper-v5": 10, "Walker2d-v5": 0.5, "Ant-v5": 5, "Humanoid-v5": 50,
                    "HalfCheetah-v5": 50}
