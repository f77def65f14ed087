"""CSIL (coherent soft imitation learning, Watson et al. 2023; paper Alg. 10; public name "cisl").

Before the loop, behavioural cloning fits a Gaussian q(a|s) to the expert pairs by negative
log-likelihood (Adam lr 1e-4, weight decay 1e-3, batch 256, 10 epochs); the critics are then
trained on the frozen state-action reward

    r(s, a) = 0.1 (log q(a|s) - log p(a)),

with p uniform on the action box (log p = -sum log(high - low)).

q is, by default, the public code's prior: a plain, unsquashed Gaussian on the raw action (MLP
with the reward net's hidden sizes, 64-64, 128-128 on Ant, ReLU; mean and log-std heads, log-std
clamped to [-20, 2]). That fixes the reward's scale, on which the paper's CSIL sigma presets were
tuned: on the 16 Hopper demonstrations uniform actions score about -4 with it, against about -17
with a tanh-squashed 256-256 q (algorithms.md section 3). `prior="squashed"` keeps the squashed
alternative: a density on the action box like p (a log-ratio of two densities with the same
support), with boundary actions pulled `action_eps` (in half-widths) inside before atanh.

Following the paper's code (not the original CSIL): SAC's policy is *not* initialised from q and
is *not* regularised towards it (no KL term); q only defines the reward. Neither option is
offered: both would need the method to reach SAC's actor, which the `Method` interface does not
give it.

log q is unbounded below (an action far from a confident q's mean scores very low), as in the
paper; `reward_bound` > 0 clamps r to +-reward_bound (off by default). The reward never changes
after pre-training, so the method reads no agent rollouts (`needs_rollouts = False`: no reward
rollouts are collected, and `env_steps_total` counts only the policy phase).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soar_core.errors import UsageError
from soar_core.lazy import networks, torch
from soar_core.learn.rewards import behaviour_clone
from soar_core.methods.base import Context, Method, to_tensor

PRIORS = ("gaussian", "squashed")


@dataclass
class CSILConfig:
    prior: str = "gaussian"  # gaussian: the public code's unsquashed q; squashed: tanh on the box
    reward_hidden: tuple[int, ...] = (64, 64)  # q's hidden sizes: the reward net's (Ant: 128-128)
    bc_lr: float = 1e-4
    bc_weight_decay: float = 1e-3
    bc_batch: int = 256
    bc_epochs: int = 10
    reward_scale: float = 0.1  # r = reward_scale * (log q - log p)
    action_eps: float = 1e-4  # squashed prior: boundary actions pulled this far inside
    reward_bound: float = 0.0  # > 0: clamp r to +-reward_bound; 0: the paper's unbounded reward


class CSIL(Method):
    name = "csil"
    description = "coherent soft IL: frozen reward 0.1 (log q_BC(a|s) - log p(a))"
    state_only = False
    needs_rollouts = False
    env_critics_apply = True
    learns_reward = True  # the frozen log-ratio of the BC policy and the prior
    Config = CSILConfig
    per_env = {  # sigma of +soar (algorithms.md section 5)
        "Hopper-v5": {"sigma": 5},
        "Walker2d-v5": {"sigma": 0.5},
        "Ant-v5": {"sigma": 10},
        "Humanoid-v5": {"sigma": 0.1},
        "HalfCheetah-v5": {"sigma": 5},
    }

    def __init__(self, ctx: Context, cfg: CSILConfig):
        super().__init__(ctx, cfg)
        dev = ctx.device
        if cfg.prior not in PRIORS:
            raise UsageError(f"csil: prior must be one of {', '.join(PRIORS)}, got '{cfg.prior}'")
        hidden = tuple(cfg.reward_hidden)
        if cfg.prior == "gaussian":
            q = networks.GaussianPolicy(ctx.obs_dim, ctx.act_dim, hidden)
        else:
            q = networks.SquashedGaussianPolicy(ctx.obs_dim, ctx.act_dim, hidden, ctx.low, ctx.high)
        self.q = q.to(dev)
        self.log_p = -float(np.log(np.asarray(ctx.high, np.float64)
                                   - np.asarray(ctx.low, np.float64)).sum())
        self.expert = (to_tensor(ctx.expert.observations, dev), to_tensor(ctx.expert.actions, dev))

    def pretrain(self) -> dict[str, float]:
        cfg = self.cfg
        opt = torch.optim.Adam(self.q.parameters(), lr=cfg.bc_lr, weight_decay=cfg.bc_weight_decay)
        obs, act = self.expert
        steps = cfg.bc_epochs * -(-len(obs) // cfg.bc_batch)
        diag = behaviour_clone(self.q, opt, obs, act, steps, cfg.bc_batch, self.ctx.rng,
                               cfg.action_eps)
        self.q.requires_grad_(False)  # frozen: the reward never changes after pre-training
        with torch.no_grad():
            diag["reward_expert"] = self.reward(obs, act, obs).mean().item()
        return diag

    def log_q(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.q.log_prob(obs, act, self.cfg.action_eps)

    def reward(self, obs, act, next_obs):
        r = self.cfg.reward_scale * (self.log_q(obs, act) - self.log_p)
        bound = self.cfg.reward_bound
        return r.clamp(-bound, bound) if bound > 0 else r

    def state_dict(self):
        return {"q": self.q.state_dict()}

    def load_state_dict(self, state):
        self.q.load_state_dict(state["q"])
        self.q.requires_grad_(False)
