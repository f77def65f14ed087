"""OPT-AIL (Xu et al. 2024, optimism-regularised adversarial IL), as run by the paper: ML-IRL's
cost update (one Adam step of T (mean_agent r - mean_expert r) on the same reward net) and a
critic loss with OPT-AIL's optimism term, loss - lambda mean(Q), lambda = 1e-3
(`SACConfig.q_penalty`, applied to OPT-AIL only). `opt-ail` uses a state-only reward r(s'),
`opt-ail-sa` a state-action reward r(s, a). The paper runs it with one critic pair only, so
`+soar` is refused.
"""

from __future__ import annotations

from soar_core.data.episodes import Episodes
from soar_core.learn.rewards import ml_irl_update
from soar_core.methods.base import RewardNetMethod, transitions


class OptAIL(RewardNetMethod):
    name = "opt-ail"
    description = "ML-IRL cost update + optimistic critic term -1e-3 mean(Q), reward r(s')"
    state_only = True
    soar_applies = False
    soar_refusal = "OPT-AIL has its own optimism (-lambda mean(Q)); the paper runs it with L = 1"
    sac_overrides = {"q_penalty": 1e-3}

    def update(self, agent: Episodes) -> dict[str, float]:
        return ml_irl_update(self.r, transitions(agent, self.ctx.device), self.expert,
                             self.cfg.reward_steps, self.ctx.horizon)


class OptAILSA(OptAIL):
    name = "opt-ail-sa"
    description = "ML-IRL cost update + optimistic critic term -1e-3 mean(Q), reward r(s, a)"
    state_only = False
