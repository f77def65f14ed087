"""The learned reward r_theta shared by the IRL methods (ML-IRL, RKL, OPT-AIL).

State-only rewards read the state a transition lands in, r(s_{t+1}): the critic of (s_t, a_t) is
credited for where a_t leads, and the cost update scores the visited states s_1..s_T of expert
and agent alike. State-action rewards read the aligned pair r(s_t, a_t).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from soar_core.networks import RewardNet


@dataclass
class RewardConfig:
    """The paper's reward net: 64-64 ReLU (128-128 on Ant), output clamped to +-10."""

    reward_hidden: tuple[int, ...] = (64, 64)
    reward_lr: float = 1e-4
    reward_weight_decay: float = 1e-3
    reward_steps: int = 1  # Adam steps per iteration (1 in the paper)
    reward_clip: float = 10.0


class LearnedReward:
    def __init__(self, obs_dim: int, act_dim: int, state_only: bool, cfg: RewardConfig,
                 device: torch.device):
        self.state_only = state_only
        self.net = RewardNet(obs_dim if state_only else obs_dim + act_dim, tuple(cfg.reward_hidden),
                             cfg.reward_clip).to(device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.reward_lr,
                                    weight_decay=cfg.reward_weight_decay, betas=(0.9, 0.999))

    def features(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        return next_obs if self.state_only else torch.cat([obs, act], -1)

    def __call__(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.features(obs, act, next_obs))

    def step(self, loss: torch.Tensor) -> None:
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])


def ml_irl_loss(r_agent: torch.Tensor, r_expert: torch.Tensor, horizon: int) -> torch.Tensor:
    """T (mean_agent r - mean_expert r): minimising it raises r on expert data, lowers it on ours."""
    return horizon * (r_agent.mean() - r_expert.mean())
