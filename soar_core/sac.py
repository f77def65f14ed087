"""SAC with the SOAR critic ensemble (paper Alg. 5 OptimisticQ-NN and Alg. 7 UpdateCritics).

L critic pairs live in one `EnsembleMLP` of 2L members (and one of 2L targets); members 2j and
2j+1 are pair j's twins. Each pair trains on its own minibatch against its own targets; the actor
maximises the optimistic value  mean_j min(Q_j1, Q_j2) + kappa * clamp(std_j, 0, sigma).
With L = 1 the bonus vanishes and this is plain twin-critic SAC.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from soar_core.buffer import Batch
from soar_core.networks import EnsembleMLP, TanhGaussianActor


@dataclass
class SACConfig:
    """The paper's SAC hyperparameters (algorithms.md section 2)."""

    hidden: tuple[int, ...] = (256, 256)
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    alpha: float = 0.2  # fixed entropy temperature
    gamma: float = 0.99
    polyak: float = 0.995  # target <- polyak * target + (1 - polyak) * online
    batch_size: int = 100
    buffer_size: int = 1_000_000
    critics: int = 1  # L, number of critic pairs
    clip: float = 0.0  # sigma, the clip of the ensemble std in the actor's objective
    kappa: float = 1.0  # weight of the clipped std
    q_penalty: float = 0.0  # lambda of OPT-AIL's -lambda * mean(Q) critic term (0 elsewhere)


def optimistic_value(q_min: torch.Tensor, kappa: float, clip: float) -> torch.Tensor:
    """Q_opt = mean over pairs + kappa * clamp(std over pairs, 0, sigma); q_min is [L, B].

    The std is the unbiased one; with one pair it is defined as 0 (no optimism).
    """
    mean = q_min.mean(0)
    if q_min.shape[0] == 1 or kappa == 0.0 or clip <= 0.0:
        return mean
    return mean + kappa * q_min.std(0).clamp(0.0, clip)


class SAC:
    def __init__(self, obs_dim: int, act_dim: int, low, high, cfg: SACConfig, device: torch.device):
        self.cfg, self.device = cfg, device
        self.L = cfg.critics
        self.actor = TanhGaussianActor(obs_dim, act_dim, cfg.hidden, low, high).to(device)
        self.critic = EnsembleMLP(2 * self.L, obs_dim + act_dim, cfg.hidden).to(device)
        self.target = EnsembleMLP(2 * self.L, obs_dim + act_dim, cfg.hidden).to(device)
        self.target.load_state_dict(self.critic.state_dict())
        self.target.requires_grad_(False)
        fused = device.type in ("cuda", "cpu")
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, fused=fused)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, fused=fused)
        self._online = list(self.critic.parameters())
        self._targets = list(self.target.parameters())

    def q_pairs(self, obs: torch.Tensor, act: torch.Tensor, net: EnsembleMLP | None = None,
                detach: bool = False) -> torch.Tensor:
        """Q of every critic: obs/act [L, B, .] (pair j reads row j) -> [L, 2, B]."""
        x = torch.cat([obs, act], -1).repeat_interleave(2, dim=0)  # [2L, B, d]
        q = (net or self.critic)(x, detach=detach).squeeze(-1)
        return q.view(self.L, 2, -1)

    def critic_loss(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Sum over pairs of MSE(Q_j1, y_j) + MSE(Q_j2, y_j), each pair against its own targets."""
        cfg = self.cfg
        with torch.no_grad():
            next_act, next_logp = self.actor.sample(batch.next_obs)  # fresh a' for each pair's batch
            q_next = self.q_pairs(batch.next_obs, next_act, self.target).min(1).values  # [L, B]
            y = batch.rew + cfg.gamma * (1.0 - batch.done) * (q_next - cfg.alpha * next_logp)
        q = self.q_pairs(batch.obs, batch.act)  # [L, 2, B]
        loss = (q - y.unsqueeze(1)).pow(2).mean(-1).sum()
        if cfg.q_penalty:  # OPT-AIL: -lambda mean(Q_i) per critic: -lambda (mean Q1 + mean Q2) a pair
            loss = loss - cfg.q_penalty * q.mean(-1).sum()
        return loss, q

    def actor_loss(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """mean(alpha log pi(a|s) - Q_opt(s, a)) on one batch obs [B, d]; the critics are frozen."""
        act, logp = self.actor.sample(obs)
        q = self.q_pairs(obs.expand(self.L, -1, -1), act.expand(self.L, -1, -1), detach=True)
        q_min = q.min(1).values  # [L, B]
        q_opt = optimistic_value(q_min, self.cfg.kappa, self.cfg.clip)
        std = q_min.std(0).mean() if self.L > 1 else torch.zeros((), device=obs.device)
        return (self.cfg.alpha * logp - q_opt).mean(), std

    def update(self, batch: Batch, actor_obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """One SAC step. Returns diagnostics as tensors (no host sync in the hot path)."""
        c_loss, q = self.critic_loss(batch)
        self.critic_opt.zero_grad(set_to_none=True)
        c_loss.backward()
        self.critic_opt.step()

        a_loss, q_std = self.actor_loss(actor_obs)
        self.actor_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.actor_opt.step()

        with torch.no_grad():
            torch._foreach_lerp_(self._targets, self._online, 1.0 - self.cfg.polyak)
        return {"critic_loss": c_loss.detach(), "actor_loss": a_loss.detach(),
                "q_mean": q.detach().mean(), "q_std": q_std.detach()}

    @torch.no_grad()
    def act(self, obs, deterministic: bool):
        o = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        return self.actor.act(o, deterministic).cpu().numpy()

    def state_dict(self) -> dict:
        return {k: getattr(self, k).state_dict()
                for k in ("actor", "critic", "target", "actor_opt", "critic_opt")}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            getattr(self, k).load_state_dict(v)
