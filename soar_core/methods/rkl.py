"""RKL (f-IRL with the reverse KL, Ni et al. 2020; paper Alg. 8): a state discriminator D(s)
estimates log rho_E(s) / rho_pi(s); the state-only reward r(s) takes one Adam step (the ML-IRL
reward net and optimiser) on the sample covariance

    loss = (mean_i(t1_i t2_i) - mean_i(t1_i) mean_i(t2_i)) / T,
    t1_i = -sum_t D(s_t) (D fixed),   t2_i = sum_t r(s_t),

over the iteration's agent rollouts plus `demos` expert demonstrations (resampled without
replacement when there are at least `demos`, with replacement otherwise). Minimising it raises r
on the trajectories D finds expert-like.

States: like every state-only reward here, r reads s' (the state a transition lands in, see
`soar_core.learn.rewards`), so D is trained on, and the sums run over, next_observations s_1..s_T of
expert and agent alike: the states D scores are exactly the ones SAC's reward is read on.
D is trained each iteration (BCE, expert = 1, agent = 0) and never reinitialised.
"""

from __future__ import annotations

from dataclasses import dataclass

from soar_core.data.episodes import Episodes
from soar_core.lazy import networks, torch
from soar_core.learn.rewards import RewardConfig, train_discriminator
from soar_core.methods.base import Context, RewardNetMethod, to_tensor


@dataclass
class RKLConfig(RewardConfig):
    disc_hidden: int = 128
    disc_blocks: int = 2  # residual blocks (5 on Ant-v5: `RKL.per_env`)
    disc_steps: int = 1200  # Adam steps per iteration
    disc_batch: int = 800  # expert rows and agent rows per step (800 + 800)
    disc_lr: float = 3e-4
    disc_weight_decay: float = 1e-4
    disc_logit_bound: float = 10.0  # logits clamped to +-10
    demos: int = 10  # expert trajectories in the covariance


def trajectory_sums(values: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Per-trajectory sums of flat per-step values (trajectories back to back)."""
    seg = torch.repeat_interleave(torch.arange(len(lengths), device=values.device), lengths)
    out = torch.zeros(len(lengths), dtype=values.dtype, device=values.device)
    return out.index_add(0, seg, values)


def rkl_loss(logits: torch.Tensor, rewards: torch.Tensor, lengths: torch.Tensor,
             horizon: int) -> torch.Tensor:
    """(mean(t1 t2) - mean(t1) mean(t2)) / T with t1 = -sum logit, t2 = sum r per trajectory."""
    t1 = -trajectory_sums(logits.detach(), lengths)
    t2 = trajectory_sums(rewards, lengths)
    return ((t1 * t2).mean() - t1.mean() * t2.mean()) / horizon


class RKL(RewardNetMethod):
    name = "rkl"
    description = "f-IRL reverse KL: state discriminator + covariance step of r(s')"
    state_only = True
    Config = RKLConfig
    per_env = {  # sigma of +soar (algorithms.md section 5); f-IRL's deeper D on Ant (section 6)
        "Hopper-v5": {"sigma": 50},
        "Walker2d-v5": {"sigma": 30},
        "Ant-v5": {"sigma": 0.8, "disc_blocks": 5},
        "Humanoid-v5": {"sigma": 100},
        "HalfCheetah-v5": {"sigma": 500},
    }

    def __init__(self, ctx: Context, cfg: RKLConfig):
        super().__init__(ctx, cfg)
        dev = ctx.device
        self.disc = networks.ResidualTanhDiscriminator(ctx.obs_dim, cfg.disc_hidden, cfg.disc_blocks,
                                              cfg.disc_logit_bound).to(dev)
        self.disc_opt = torch.optim.Adam(self.disc.parameters(), lr=cfg.disc_lr,
                                         weight_decay=cfg.disc_weight_decay)
        self.expert_s = self.expert[2]  # s' of the demonstrations
        self.expert_slices = ctx.expert.episode_slices()

    def update(self, agent: Episodes) -> dict[str, float]:
        cfg, ctx, dev = self.cfg, self.ctx, self.ctx.device
        agent_s = to_tensor(agent.next_observations, dev)
        diag = train_discriminator(self.disc, self.disc_opt, self.expert_s, agent_s,
                                   cfg.disc_steps, cfg.disc_batch, ctx.rng)
        n_e = len(self.expert_slices)
        picks = ctx.rng.choice(n_e, size=cfg.demos, replace=n_e < cfg.demos)
        demo_s = torch.cat([self.expert_s[self.expert_slices[i]] for i in picks])
        states = torch.cat([agent_s, demo_s])
        lengths = torch.as_tensor(
            [*agent.episode_lengths, *(self.expert_slices[i].stop - self.expert_slices[i].start
                                       for i in picks)], device=dev)
        with torch.no_grad():
            logits = self.disc(states)
        zeros = torch.zeros(0, device=dev)  # a state-only reward reads no obs/act
        for _ in range(cfg.reward_steps):
            loss = rkl_loss(logits, self.r(zeros, zeros, states), lengths, ctx.horizon)
            self.r.step(loss)
        n_a = len(agent_s)
        with torch.no_grad():
            r_all = self.r(zeros, zeros, states)
        return {**diag, "cost_loss": loss.item(), "reward_agent": r_all[:n_a].mean().item(),
                "reward_expert": r_all[n_a:].mean().item(),
                "logit_agent": logits[:n_a].mean().item(),
                "logit_expert": logits[n_a:].mean().item()}

    def state_dict(self):
        return {**super().state_dict(), "disc": self.disc.state_dict(),
                "disc_opt": self.disc_opt.state_dict()}

    def load_state_dict(self, state):
        super().load_state_dict(state)
        self.disc.load_state_dict(state["disc"])
        self.disc_opt.load_state_dict(state["disc_opt"])
