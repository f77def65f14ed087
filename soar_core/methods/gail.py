"""GAIL (Ho & Ermon 2016) with a SAC generator.

A discriminator D(s, a) (a logit; MLP 100-100 tanh as in Ho & Ermon, clamped to +-10) is trained
each iteration by binary cross-entropy, expert pairs = 1 against the iteration's fresh agent
rollouts = 0, on aligned pairs (s_t, a_t): `disc_steps` = 100 Adam steps of 256 + 256 rows,
lr 3e-4, weight decay 1e-4, never reinitialised. It is an adversary of the current policy, so it
sees only that policy's fresh rollouts, not the replay buffer.

Reward (the critics relabel every minibatch with it): `softplus` (default) is
r = -log(1 - sigmoid(D)) = softplus(D), GAIL's own minimax objective for the generator and the
reward of the `imitation` library the public baseline used; it lies in (0, 10] (logits clamped),
a positive per-step reward, i.e. a survival bonus, which suits the locomotion tasks where the
expert never falls. `logit` gives r = D = log D_E - log(1 - D_E) (the AIRL-style log-ratio,
no sign bias) instead.

The public baseline trained GAIL's generator with PPO from another library. soar uses SAC, the
generator of every other method here, so GAIL shares the loop, the SAC hyperparameters, the
x-axis and the critic ensemble (`gail+soar` is SOAR on top of it); an on-policy PPO generator
would differ in sample efficiency for reasons that have nothing to do with the reward.
sigma for `gail+soar` was not tuned by the paper: 10 is the median of the paper's tuned sigmas
(ML-IRL, ML-IRL-SA, RKL, CSIL over five envs), whose rewards live on the same +-10 scale.
"""

from __future__ import annotations

from dataclasses import dataclass

from soar_core.data.episodes import Episodes
from soar_core.errors import UsageError
from soar_core.lazy import networks, torch
from soar_core.learn.rewards import train_discriminator
from soar_core.methods.base import Context, Method, to_tensor

REWARD_FORMS = ("softplus", "logit")


@dataclass
class GAILConfig:
    disc_hidden: tuple[int, ...] = (100, 100)
    disc_steps: int = 100  # Adam steps per iteration
    disc_batch: int = 256  # expert rows and agent rows per step
    disc_lr: float = 3e-4
    disc_weight_decay: float = 1e-4
    disc_logit_bound: float = 10.0  # logits clamped to +-10
    reward_form: str = "softplus"  # softplus: -log(1 - sigmoid(D)); logit: D


class GAIL(Method):
    name = "gail"
    description = "GAIL with a SAC generator: reward -log(1 - sigmoid D(s, a))"
    state_only = False
    env_critics_refusal = ("the public GAIL baseline (PPO from `imitation`) trains on the "
                           "discriminator's reward")
    Config = GAILConfig
    learns_reward = True  # -log(1 - D(s, a)) of the discriminator
    default_sigma = 10.0

    def __init__(self, ctx: Context, cfg: GAILConfig):
        super().__init__(ctx, cfg)
        if cfg.reward_form not in REWARD_FORMS:
            raise UsageError(f"gail: reward_form must be one of {', '.join(REWARD_FORMS)}, "
                             f"got '{cfg.reward_form}'")
        dev = ctx.device
        self.disc = networks.ClampedMLP(ctx.obs_dim + ctx.act_dim, tuple(cfg.disc_hidden),
                               cfg.disc_logit_bound).to(dev)
        self.disc_opt = torch.optim.Adam(self.disc.parameters(), lr=cfg.disc_lr,
                                         weight_decay=cfg.disc_weight_decay)
        e = ctx.expert
        self.expert_sa = torch.cat([to_tensor(e.observations, dev), to_tensor(e.actions, dev)], -1)

    def logit(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.disc(torch.cat([obs, act], -1))

    def from_logit(self, d: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.softplus(d) if self.cfg.reward_form == "softplus" else d

    def reward(self, obs, act, next_obs):
        return self.from_logit(self.logit(obs, act))

    def update(self, agent: Episodes) -> dict[str, float]:
        cfg, dev = self.cfg, self.ctx.device
        agent_sa = torch.cat([to_tensor(agent.observations, dev),
                              to_tensor(agent.actions, dev)], -1)
        diag = train_discriminator(self.disc, self.disc_opt, self.expert_sa, agent_sa,
                                   cfg.disc_steps, cfg.disc_batch, self.ctx.rng)
        with torch.no_grad():
            r_agent = self.from_logit(self.disc(agent_sa)).mean().item()
            r_expert = self.from_logit(self.disc(self.expert_sa)).mean().item()
        return {**diag, "reward_agent": r_agent, "reward_expert": r_expert}

    def state_dict(self):
        return {"disc": self.disc.state_dict(), "disc_opt": self.disc_opt.state_dict()}

    def load_state_dict(self, state):
        self.disc.load_state_dict(state["disc"])
        self.disc_opt.load_state_dict(state["disc_opt"])
