"""The learned reward r_theta shared by the IRL methods (ML-IRL, RKL, OPT-AIL), and the
discriminator trainer shared by RKL and GAIL, and the behavioural cloning shared by CSIL and BC.

State-only rewards read the state a transition lands in, r(s_{t+1}): the critic of (s_t, a_t) is
credited for where a_t leads, and the cost update scores the visited states s_1..s_T of expert
and agent alike. State-action rewards read the aligned pair r(s_t, a_t).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soar_core.lazy import networks, torch


@dataclass
class RewardConfig:
    """The paper's reward net: 64-64 ReLU (128-128 on Ant), output clamped to +-10."""

    reward_hidden: tuple[int, ...] = (64, 64)
    reward_lr: float = 1e-4
    reward_weight_decay: float = 1e-3
    reward_steps: int = 1  # Adam steps per iteration (1 in the paper)
    reward_bound: float = 10.0  # r_theta clamped to +-reward_bound
    # soar's remedies for the honest slow start (algorithms.md section 8), off = the paper's:
    reward_center: bool = False  # critics' labels r - mean r over the latest reward step's states
    reward_zero_init: bool = False  # the output layer starts at zero: r = 0 everywhere at step 0


class LearnedReward:
    def __init__(self, obs_dim: int, act_dim: int, state_only: bool, cfg: RewardConfig,
                 device: torch.device):
        self.state_only = state_only
        self.net = networks.RewardNet(obs_dim if state_only else obs_dim + act_dim, tuple(cfg.reward_hidden),
                             cfg.reward_bound).to(device)
        if cfg.reward_zero_init:  # after the usual init, so every other draw is unchanged
            out = self.net.net[-1]
            torch.nn.init.zeros_(out.weight)
            torch.nn.init.zeros_(out.bias)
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


def ml_irl_update(reward: LearnedReward, agent: tuple[torch.Tensor, ...],
                  expert: tuple[torch.Tensor, ...], steps: int, horizon: int) -> dict[str, float]:
    """ML-IRL's cost update (`steps` Adam steps of `ml_irl_loss`); agent/expert are
    (obs, act, next_obs) tensors. Shared by the methods that reuse it (OPT-AIL)."""
    for _ in range(steps):
        r_agent, r_expert = reward(*agent), reward(*expert)
        loss = ml_irl_loss(r_agent, r_expert, horizon)
        reward.step(loss)
    return {"cost_loss": loss.item(), "reward_expert": r_expert.mean().item(),
            "reward_agent": r_agent.mean().item()}


def train_discriminator(net: torch.nn.Module, opt: torch.optim.Optimizer, expert: torch.Tensor,
                        agent: torch.Tensor, steps: int, batch: int,
                        rng: np.random.Generator) -> dict[str, float]:
    """`steps` Adam steps of binary cross-entropy on logits, expert rows labelled 1 and agent
    rows 0; each step draws `batch` rows of each (with replacement) with the run's rng.
    Shared by RKL (D(s)) and GAIL (D(s, a)). Returns the last step's loss and accuracies."""
    dev = expert.device
    ie = torch.as_tensor(rng.integers(0, len(expert), size=(steps, batch)), device=dev)
    ia = torch.as_tensor(rng.integers(0, len(agent), size=(steps, batch)), device=dev)
    labels = torch.cat([torch.ones(batch, device=dev), torch.zeros(batch, device=dev)])
    for k in range(steps):
        logits = net(torch.cat([expert[ie[k]], agent[ia[k]]]))
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, labels)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        le, la = logits[:batch], logits[batch:]
        return {"disc_loss": loss.item(), "disc_acc_expert": (le > 0).float().mean().item(),
                "disc_acc_agent": (la < 0).float().mean().item()}


def behaviour_clone(policy: torch.nn.Module, opt: torch.optim.Optimizer, obs: torch.Tensor,
                    act: torch.Tensor, steps: int, batch: int, rng: np.random.Generator,
                    eps: float = 1e-4, drop_last: bool = False) -> dict[str, float]:
    """`steps` Adam steps of the negative log-likelihood -log q(a|s) on expert pairs, in shuffled
    epochs of minibatches of `batch` (the last one of an epoch smaller, or dropped with
    `drop_last` when there is a full batch). `policy` has `log_prob(obs, act, eps)`. Shared by
    CSIL's prior q(a|s) and BC. Returns the mean NLL over the last epoch's worth of steps."""
    n = len(obs)
    per_epoch = max(1, n // batch) if drop_last else -(-n // batch)
    losses: list[torch.Tensor] = []
    order = np.empty(0, np.int64)
    for k in range(steps):
        j = k % per_epoch
        if j == 0:
            order = rng.permutation(n)
        i = torch.as_tensor(order[j * batch:(j + 1) * batch], device=obs.device)
        loss = -policy.log_prob(obs[i], act[i], eps).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.detach())
    return {"bc_nll": torch.stack(losses[-per_epoch:]).mean().item() if losses else float("nan")}
