"""SAC with the SOAR critic ensemble (paper Alg. 5 OptimisticQ-NN and Alg. 7 UpdateCritics).

L critic pairs live in one `EnsembleMLP` of 2L members (and one of 2L targets); members 2j and
2j+1 are pair j's twins (`sac.ensemble` "independent"; the cheaper "dropout" and "shared" kinds
are in `networks.critic_ensemble`; all three train by hand-written passes). Each pair trains
on its own minibatch against its own targets; the actor maximises the optimistic value
mean_j min(Q_j1, Q_j2) + kappa * clamp(std_j, 0, sigma).
With L = 1 the bonus vanishes and this is plain twin-critic SAC.
"""

from __future__ import annotations

import math
from typing import Any

from soar_core.config import SACConfig
from soar_core.lazy import networks, torch
from soar_core.learn.buffer import Batch

PRECISIONS = ("fp32", "bf16")
# independent: 2L MLPs (the paper); dropout: one DroQ pair, L stochastic passes as the members;
# shared: one trunk with L pairs of heads. Every kind keeps each member's own minibatch and own
# bootstrap target and the actor's mean + kappa * clamp(std, 0, sigma) (README, Methods).
ENSEMBLES = ("independent", "dropout", "shared")


def optimistic_value(q_min: torch.Tensor, kappa: float, sigma: float) -> torch.Tensor:
    """Q_opt = mean over pairs + kappa * clamp(std over pairs, 0, sigma); q_min is [L, B].

    The std is the unbiased one; with one pair it is defined as 0 (no optimism).
    """
    mean = q_min.mean(0)
    if q_min.shape[0] == 1 or kappa == 0.0 or sigma <= 0.0:
        return mean
    return mean + kappa * q_min.std(0).clamp(0.0, sigma)


def adam_step(opt: torch.optim.Adam, param: torch.Tensor, grad: torch.Tensor) -> None:
    """`opt.step()` for an Adam over the single tensor `param` with gradient `grad`: the same
    fused kernel with the same state, called directly once the state exists (the optimiser's
    Python bookkeeping costs more than the kernel at these sizes)."""
    param.grad = grad
    state = opt.state.get(param)
    group = opt.param_groups[0]
    if not state or not group["fused"] or group["amsgrad"] or group["weight_decay"]:
        opt.step()  # first step (initialises the state) or a configuration we do not shortcut
        return
    state["step"].add_(1)
    beta1, beta2 = group["betas"]
    torch._fused_adam_([param], [grad], [state["exp_avg"]], [state["exp_avg_sq"]], [],
                       [state["step"]], amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2,
                       weight_decay=0.0, eps=group["eps"], maximize=group["maximize"])


class SAC:
    def __init__(self, obs_dim: int, act_dim: int, low, high, cfg: SACConfig, device: torch.device):
        self.cfg, self.device = cfg, device
        self.L = cfg.critics
        self.actor = networks.TanhGaussianActor(obs_dim, act_dim, cfg.hidden, low, high).to(device)
        if cfg.ensemble not in ENSEMBLES:
            raise ValueError(f"ensemble must be one of {ENSEMBLES}, got {cfg.ensemble!r}")
        critics = (cfg.ensemble, self.L, obs_dim + act_dim, cfg.hidden, cfg.dropout)
        self.critic = networks.critic_ensemble(*critics).to(device)
        self.target = networks.critic_ensemble(*critics).to(device)
        self.target.load_state_dict(self.critic.state_dict())
        self.target.requires_grad_(False)
        # each network's parameters live in one flat tensor: one fused Adam step, one lerp
        self.actor_flat = networks.flatten_parameters(self.actor)
        self.critic_flat = networks.flatten_parameters(self.critic)
        self.target_flat = networks.flatten_parameters(self.target).requires_grad_(False)
        self.actor_grad, self.critic_grad = (torch.zeros_like(self.actor_flat),
                                             torch.zeros_like(self.critic_flat))
        self._actor_grads = networks.grad_views(self.actor, self.actor_grad)
        self._critic_grads = networks.grad_views(self.critic, self.critic_grad)
        fused = device.type in ("cuda", "cpu")
        self.actor_opt = torch.optim.Adam([self.actor_flat], lr=cfg.actor_lr, fused=fused)
        self.critic_opt = torch.optim.Adam([self.critic_flat], lr=cfg.critic_lr, fused=fused)
        if cfg.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {cfg.precision!r}")
        self.bf16 = cfg.precision == "bf16"
        if self.bf16 and self.ensemble != "independent":
            raise ValueError(f"precision bf16 is for the independent ensemble, not {self.ensemble}")
        self.act_scale, self.act_bias = self.actor.scale, self.actor.bias
        self._low_buffers: dict[int, tuple[torch.Tensor, list[torch.Tensor]]] = {}

    @property
    def ensemble(self) -> str:
        """`sac.ensemble`, read from the config (`PackedSAC` builds no critics of its own)."""
        return self.cfg.ensemble

    def q_pairs(self, obs: torch.Tensor, act: torch.Tensor, net: torch.nn.Module | None = None,
                detach: bool = False) -> torch.Tensor:
        """Q of every critic: obs/act [L, B, .] (pair j reads row j; for "dropout" and
        "shared" also [1, B, .]: one batch for every pair) -> [L, 2, B]."""
        if self.ensemble != "independent":
            return (net or self.critic).pairs(torch.cat([obs, act], -1), detach=detach)
        x = torch.cat([obs, act], -1).repeat_interleave(2, dim=0)  # [2L, B, d]
        q = (net or self.critic)(x, detach=detach).squeeze(-1)
        return q.view(self.L, 2, -1)

    def td_targets(self, batch: Batch) -> torch.Tensor:
        """y_j = r + gamma (1 - d) (min(Qbar_j1, Qbar_j2)(s', a') - alpha log pi(a'|s')) [L, B]:
        row j from pair j's own minibatch and pair j's own target (networks, heads or pass)."""
        cfg = self.cfg
        with torch.no_grad():
            next_act, next_logp = self.actor.sample(batch.next_obs)  # fresh a' for each pair's batch
            q_next = self.q_pairs(batch.next_obs, next_act, self.target).min(1).values  # [L, B]
            return batch.rew + cfg.gamma * (1.0 - batch.done) * (q_next - cfg.alpha * next_logp)

    def critic_loss(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Sum over pairs of MSE(Q_j1, y_j) + MSE(Q_j2, y_j), each pair against its own targets."""
        cfg = self.cfg
        y = self.td_targets(batch)
        q = self.q_pairs(batch.obs, batch.act)  # [L, 2, B]
        loss = (q - y.unsqueeze(1)).pow(2).mean(-1).sum()
        if cfg.q_penalty:  # OPT-AIL: -lambda mean(Q_i) per critic: -lambda (mean Q1 + mean Q2) a pair
            loss = loss - cfg.q_penalty * q.mean(-1).sum()
        return loss, q

    def actor_loss(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """mean(alpha log pi(a|s) - Q_opt(s, a)) on one batch obs [B, d]; the critics are frozen."""
        act, logp = self.actor.sample(obs)
        n = self.L if self.ensemble == "independent" else 1  # the others broadcast one batch
        q = self.q_pairs(obs.expand(n, -1, -1), act.expand(n, -1, -1), detach=True)
        q_min = q.min(1).values  # [L, B]
        q_opt = optimistic_value(q_min, self.cfg.kappa, self.cfg.sigma)
        std = q_min.std(0).mean() if self.L > 1 else torch.zeros((), device=obs.device)
        return (self.cfg.alpha * logp - q_opt).mean(), std

    def update(self, batch: Batch, actor_obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """One SAC step: exactly `critic_loss` then `actor_loss` (the readable definitions
        above), with gradients written by hand instead of by autograd, which on a CPU spends
        more time building graphs than multiplying matrices at these sizes. `tests/test_speed.py`
        checks every gradient against autograd. Returns diagnostics as tensors (no host sync)."""
        return {k: v[0] for k, v in self.update_seeds(batch, actor_obs.unsqueeze(0)).items()}

    def update_seeds(self, batch: Batch, actor_obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """`update` with a leading seed axis: batch [K*L, B, ...] (seed-major), actor_obs
        [K, B, d]; diagnostics [K]. K = `self.seeds`: 1 here, more in `PackedSAC`."""
        with torch.no_grad():
            c_loss, q = self._critic_step(batch)
            a_loss, q_std = self._actor_step(actor_obs)
            self.target_flat.lerp_(self.critic_flat, 1.0 - self.cfg.polyak)
        return {"critic_loss": c_loss, "actor_loss": a_loss,
                "q_mean": q.view(self.seeds, -1).mean(-1), "q_std": q_std}

    # What `PackedSAC` replaces: where the actor's weights live and whose noise is drawn.
    seeds = 1  # K, the seeds trained together; every tensor below has K leading

    def _actor_forward(self, obs: torch.Tensor, low: list[torch.Tensor] | None):
        """obs [K, N, d] -> the actor head's raw output [K, N, 2 act] and the layer inputs."""
        raw, inputs = self.actor.forward_cached(obs[0], low)
        return raw.unsqueeze(0), inputs

    def _actor_backward(self, inputs: list[torch.Tensor], d: torch.Tensor,
                        low: list[torch.Tensor] | None) -> None:
        self.actor.backward_cached(inputs, d[0], self._actor_grads, low)

    def _noise(self, shape: torch.Size) -> torch.Tensor:
        """Standard normal draws [K, N, act] for the reparameterised samples."""
        return torch.randn(shape, device=self.device)

    def _low(self, module: torch.nn.Module, flat: torch.Tensor) -> list[torch.Tensor] | None:
        """bf16 copies of a network's parameters for the hidden layers (None in fp32): one
        conversion of its flat tensor into a buffer kept for it, viewed per parameter."""
        if not self.bf16:
            return None
        if id(flat) not in self._low_buffers:
            buf = torch.empty_like(flat, dtype=torch.bfloat16)
            self._low_buffers[id(flat)] = (buf, networks.grad_views(module, buf))
        buf, views = self._low_buffers[id(flat)]
        buf.copy_(flat.detach())
        return views

    def _sample(self, obs: torch.Tensor, low: list[torch.Tensor] | None):
        """`actor.sample` by hand on obs [K, N, d]: action, log-prob, and what backward needs."""
        raw, inputs = self._actor_forward(obs, low)
        mean, log_std_raw = raw.chunk(2, dim=-1)
        log_std = log_std_raw.clamp(networks.LOG_STD_MIN, networks.LOG_STD_MAX)
        std = log_std.exp()
        eps = self._noise(mean.shape)
        u = mean + std * eps
        logp = (-0.5 * eps * eps - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2) - u - torch.nn.functional.softplus(-2 * u))).sum(-1)
        t = torch.tanh(u)
        act = t * self.act_scale + self.act_bias
        return act, logp, (inputs, log_std_raw, std, eps, t)

    def _pairs_forward(self, net: torch.nn.Module, x: torch.Tensor,
                       low: list[torch.Tensor] | None) -> tuple[torch.Tensor, Any]:
        """Q of every pair [K*L, 2, B] by the network's hand-written pass, and what
        `_pairs_backward` needs. x [K*L, B, d]: row j is pair j's own minibatch; x [K, B, d]: one
        batch for all of a seed's pairs (the actor's). The independent ensemble's 2L stacked
        MLPs read one row each (twins the same); "dropout" and "shared" take x as it is."""
        if self.ensemble != "independent":
            return net.forward_cached(x)  # K = 1
        K, L, B = self.seeds, self.L, x.shape[1]
        if x.shape[0] == K * L:
            x = x.repeat_interleave(2, dim=0)  # [2KL, B, d]
        else:
            x = x.unsqueeze(1).expand(K, 2 * L, B, -1).reshape(2 * K * L, B, -1)
        q, cache = net.forward_cached(x, low)
        return q.view(K * L, 2, B), cache

    def _pairs_backward(self, cache: Any, dq: torch.Tensor, low: list[torch.Tensor] | None,
                        obs_dim: int | None = None) -> torch.Tensor | None:
        """Backpropagate dq = dL/dQ [K*L, 2, B] through the critics: into their gradient
        buffer, or with `obs_dim` (the actor's step; the critics frozen) return dL/da for the
        actor's one batch [K, B, act], summed over the pairs that read it."""
        grads = None if obs_dim is not None else self._critic_grads
        if self.ensemble != "independent":
            dx = self.critic.backward_cached(cache, dq, grads)
            return None if dx is None else dx[..., obs_dim:]
        K, L, B = self.seeds, self.L, dq.shape[-1]
        dx = self.critic.backward_cached(cache, dq.reshape(2 * K * L, B, 1), grads, low,
                                         need_input=grads is None)
        return None if dx is None else dx[..., obs_dim:].unflatten(0, (K, 2 * L)).sum(1)

    def _critic_step(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        cfg, K, L = self.cfg, self.seeds, self.L
        B = batch.obs.shape[1]
        next_obs = batch.next_obs.reshape(K, L * B, -1)
        self._actor_low = self._low(self.actor, self.actor_flat)
        next_act, next_logp, _ = self._sample(next_obs, self._actor_low)  # fresh a' per batch
        x2 = torch.cat([next_obs, next_act], -1).view(K * L, B, -1)
        target_low = self._low(self.target, self.target_flat)
        q_next = self._pairs_forward(self.target, x2, target_low)[0].min(1).values
        y = batch.rew + cfg.gamma * (1.0 - batch.done) * (
            q_next - cfg.alpha * next_logp.view(K * L, B))
        x = torch.cat([batch.obs, batch.act], -1)  # [KL, B, d]
        critic_low = self._low(self.critic, self.critic_flat)
        q, inputs = self._pairs_forward(self.critic, x, critic_low)
        diff = q - y.unsqueeze(1)
        loss = diff.pow(2).mean(-1).view(K, -1).sum(-1)  # each seed's own loss [K]
        if cfg.q_penalty:
            loss = loss - cfg.q_penalty * q.mean(-1).view(K, -1).sum(-1)
        dq = (2.0 * diff - cfg.q_penalty) / B
        self._pairs_backward(inputs, dq, critic_low)
        adam_step(self.critic_opt, self.critic_flat, self.critic_grad)
        return loss, q

    def _actor_step(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cfg, K, L = self.cfg, self.seeds, self.L
        _, B, obs_dim = obs.shape
        act, logp, (inputs, log_std_raw, std, eps, t) = self._sample(obs, self._actor_low)
        x = torch.cat([obs, act], -1)  # [K, B, d]: one batch for each seed's pairs
        critic_low = self._low(self.critic, self.critic_flat)  # the critics just stepped
        q, critic_inputs = self._pairs_forward(self.critic, x, critic_low)
        q_min, which = q.view(K, L, 2, B).min(2)  # [K, L, B]
        mean = q_min.mean(1, keepdim=True)
        dq_min = torch.full_like(q_min, 1.0 / L)  # dQ_opt / dq_min
        q_opt, q_std = mean, torch.zeros(K, device=obs.device)
        if L > 1:
            std_q = q_min.std(1, keepdim=True)
            q_std = std_q.mean((1, 2))
            if cfg.kappa != 0.0 and cfg.sigma > 0.0:
                q_opt = mean + cfg.kappa * std_q.clamp(0.0, cfg.sigma)
                inside = (std_q <= cfg.sigma).to(q.dtype)  # where the clamp passes gradient
                # kappa d std / d q_min; 0 where every member agrees (std 0: autograd's
                # convention, and where dropout members can coincide exactly)
                bonus = cfg.kappa * inside * (q_min - mean) / ((L - 1) * std_q)
                dq_min = dq_min + torch.where(std_q > 0, bonus, 0.0)
        loss = (cfg.alpha * logp - q_opt.squeeze(1)).mean(-1)  # [K]
        # into the critics (frozen) to reach the action: the min routes to the chosen twin
        dq = torch.zeros(K, L, 2, B, dtype=q.dtype, device=q.device)
        dq.scatter_(2, which.unsqueeze(2), (-dq_min / B).unsqueeze(2))
        d_act = self._pairs_backward(critic_inputs, dq.view(K * L, 2, B), critic_low, obs_dim)
        # through tanh and the box, plus alpha * d logp: logp's tanh term has d/du = 2 tanh(u)
        du = d_act * self.act_scale * (1 - t * t) + (cfg.alpha / B) * 2 * t
        d_log_std = (du * std * eps - cfg.alpha / B) * (
            (log_std_raw >= networks.LOG_STD_MIN) & (log_std_raw <= networks.LOG_STD_MAX))
        self._actor_backward(inputs, torch.cat([du, d_log_std], -1), self._actor_low)
        adam_step(self.actor_opt, self.actor_flat, self.actor_grad)
        return loss, q_std

    def act(self, obs, deterministic: bool):
        o = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        return self.actor.act(o, deterministic).cpu().numpy()

    def state_dict(self) -> dict:
        return {k: getattr(self, k).state_dict()
                for k in ("actor", "critic", "target", "actor_opt", "critic_opt")}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            getattr(self, k).load_state_dict(v)
