"""OPT-AIL (Xu et al. 2024, optimism-regularised adversarial IL), as run by the paper: ML-IRL's
cost update (one Adam step of T (mean_agent r - mean_expert r) on the same reward net) and a
critic loss with OPT-AIL's optimism term, loss - lambda mean(Q), lambda = 1e-3
(`SACConfig.q_penalty`, applied to OPT-AIL only). `opt-ail` uses a state-only reward r(s'),
`opt-ail-sa` a state-action reward r(s, a). The paper runs it with one critic pair only, so
`+soar` is refused.
"""

from __future__ import annotations

from soar_core.methods.base import Context, Method, to_tensor
from soar_core.rewards import LearnedReward, RewardConfig, ml_irl_update
from soar_core.rollout import Episodes


class OptAIL(Method):
    name = "opt-ail"
    description = "ML-IRL cost update + optimistic critic term -1e-3 mean(Q), reward r(s')"
    state_only = True
    soar_applies = False
    soar_refusal = "OPT-AIL has its own optimism (-lambda mean(Q)); the paper runs it with L = 1"
    Config = RewardConfig
    sac_overrides = {"q_penalty": 1e-3}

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
        return ml_irl_update(self.r, ours, self.expert, self.cfg.reward_steps, self.ctx.horizon)

    def state_dict(self):
        return {"reward": self.r.state_dict()}

    def load_state_dict(self, state):
        self.r.load_state_dict(state["reward"])


class OptAILSA(OptAIL):
    name = "opt-ail-sa"
    description = "ML-IRL cost update + optimistic critic term -1e-3 mean(Q), reward r(s, a)"
    state_only = False
