"""BC (behavioural cloning): a tanh-squashed Gaussian policy (MLP 256-256, log-std clamped to
[-20, 2], rescaled to the action box: SAC's actor, as in the public BC script) fitted to the
expert pairs (s_t, a_t) by negative log-likelihood in `pretrain()`; no SAC, no environment
interaction beyond evaluation. The loop still evaluates it every iteration, so its curve is flat
over `step` but its rows look like every other method's.

Budget: the public script's (baselines/bc.py with the agents' configs): 10,000 epochs of
minibatches of 1000 pairs (an epoch's last partial batch is dropped, as there; at least one
batch per epoch), Adam lr 1e-3 (SAC's actor optimiser), no weight decay. On 16 Hopper
demonstrations that is 160,000 gradient steps. Unlike the script, pairs are aligned (s_t, a_t)
and shuffled every epoch. Deterministic evaluation takes the squashed mean, stochastic
evaluation samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soar_core.lazy import networks, no_grad, torch
from soar_core.learn.rewards import behaviour_clone
from soar_core.methods.base import Context, Method, to_tensor


@dataclass
class BCConfig:
    bc_hidden: tuple[int, ...] = (256, 256)
    bc_lr: float = 1e-3
    bc_weight_decay: float = 0.0
    bc_batch: int = 1000
    bc_epochs: int = 10_000
    action_eps: float = 1e-4  # boundary actions are pulled this far inside (in half-widths)


class BC(Method):
    name = "bc"
    description = "behavioural cloning: Gaussian policy fitted to expert (s, a), no SAC"
    state_only = None
    soar_applies = False
    soar_refusal = "BC trains no SAC critics, so there is no critic ensemble to make optimistic"
    uses_sac = False
    needs_rollouts = False
    env_critics_refusal = "BC trains no critics"
    Config = BCConfig

    def __init__(self, ctx: Context, cfg: BCConfig):
        super().__init__(ctx, cfg)
        dev = ctx.device
        self.policy = networks.SquashedGaussianPolicy(ctx.obs_dim, ctx.act_dim, tuple(cfg.bc_hidden),
                                             ctx.low, ctx.high).to(dev)
        self.expert = (to_tensor(ctx.expert.observations, dev), to_tensor(ctx.expert.actions, dev))

    def pretrain(self) -> dict[str, float]:
        cfg = self.cfg
        opt = torch.optim.Adam(self.policy.parameters(), lr=cfg.bc_lr,
                               weight_decay=cfg.bc_weight_decay)
        per_epoch = max(1, len(self.expert[0]) // cfg.bc_batch)  # partial batch dropped
        return behaviour_clone(self.policy, opt, *self.expert, cfg.bc_epochs * per_epoch,
                               cfg.bc_batch, self.ctx.rng, cfg.action_eps, drop_last=True)

    @no_grad
    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        o = torch.as_tensor(np.asarray(obs, np.float32), device=self.ctx.device)
        return self.policy.act(o, deterministic).cpu().numpy()

    def state_dict(self):
        return {"policy": self.policy.state_dict()}

    def load_state_dict(self, state):
        self.policy.load_state_dict(state["policy"])
