"""SAC updates per second on one core, Hopper shapes (obs 11, act 3), batch 100, 256-256.

Compares soar's batched ensemble (one forward for all 2L critics, one for all 2L targets, one
optimizer) at L = 1 and L = 4 with a plain per-pair Python loop at L = 4. Each update includes
what the training loop does: sampling L + 1 minibatches from the buffer and relabelling the
critics' batches with a learned reward. All variants are timed in this one run, so the ratios
are comparable even on a busy machine. Ends with the line interface.md defines.

Each rate is also judged against the machine: one update's matrix products are recorded (every
mm / addmm / bmm / baddbmm, its shapes and strides, forward and backward), their FLOPs counted,
and the same products replayed on their own in this run. That gives the core's fp32 matmul rate
at these shapes (GFLOP/s) and the update rate matmul speed allows (1 / the products' time); the
measured rate is printed as a fraction of it (1.0: nothing but matmuls).

    python bench/critic_update.py [--seconds 5] [--precision fp32|bf16]

With `--precision bf16` the batched variants are timed in fp32 and in bf16 in the same run
(the ratio is the point), and the last line gives the bf16 rates.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import torch
from common import per_second, timed_args
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_map

from soar_core.config import SACConfig
from soar_core.learn.buffer import Batch, ReplayBuffer
from soar_core.learn.networks import RewardNet, TanhGaussianActor, mlp
from soar_core.learn.sac import SAC, optimistic_value

OBS, ACT, B = 11, 3, 100


class LoopSAC:
    """The same algorithm written the usual way: L separate twin critics, a loop over pairs."""

    def __init__(self, cfg: SACConfig):
        self.cfg, self.L = cfg, cfg.critics
        self.actor = TanhGaussianActor(OBS, ACT, cfg.hidden, -np.ones(ACT), np.ones(ACT))
        self.critics = nn.ModuleList(nn.ModuleList(mlp(OBS + ACT, cfg.hidden, 1) for _ in range(2))
                                     for _ in range(self.L))
        self.targets = copy.deepcopy(self.critics).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=1e-3)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=1e-3)

    def to(self, device: torch.device) -> LoopSAC:
        for net in (self.actor, self.critics, self.targets):
            net.to(device)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=1e-3)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=1e-3)
        return self

    def update(self, batch: Batch, actor_obs: torch.Tensor) -> None:
        cfg = self.cfg
        loss = 0.0
        for j in range(self.L):
            o, a, r, o2, d = (x[j] for x in batch)
            with torch.no_grad():
                a2, logp2 = self.actor.sample(o2)
                x2 = torch.cat([o2, a2], -1)
                q2 = torch.min(*(t(x2).squeeze(-1) for t in self.targets[j]))
                y = r + cfg.gamma * (1 - d) * (q2 - cfg.alpha * logp2)
            x = torch.cat([o, a], -1)
            loss = loss + sum(((q(x).squeeze(-1) - y) ** 2).mean() for q in self.critics[j])
        self.critic_opt.zero_grad()
        loss.backward()
        self.critic_opt.step()
        self.critics.requires_grad_(False)
        act, logp = self.actor.sample(actor_obs)
        x = torch.cat([actor_obs, act], -1)
        q_min = torch.stack([torch.min(*(q(x).squeeze(-1) for q in pair)) for pair in self.critics])
        a_loss = (cfg.alpha * logp - optimistic_value(q_min, cfg.kappa, cfg.sigma)).mean()
        self.actor_opt.zero_grad()
        a_loss.backward()
        self.actor_opt.step()
        self.critics.requires_grad_(True)
        with torch.no_grad():
            for p, t in zip(self.critics.parameters(), self.targets.parameters(), strict=True):
                t.lerp_(p, 1 - cfg.polyak)


def make_step(agent, device: torch.device = torch.device("cpu")) -> Callable[[], None]:
    """One training-loop update of `agent`: L + 1 minibatches drawn, the critics' relabelled."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(OBS, ACT, 50_000, device)
    n = 50_000
    buf.obs[:], buf.next_obs[:] = rng.normal(size=(2, n, OBS)).astype(np.float32)
    buf.act[:] = rng.uniform(-1, 1, (n, ACT))
    buf.size = n
    reward = RewardNet(OBS, (64, 64)).to(device)
    L = agent.L

    def step() -> None:
        idx = buf.sample_index(rng, L + 1, B)
        batch = buf.gather(idx[:L])
        with torch.no_grad():
            batch = batch._replace(rew=reward(batch.next_obs))
        agent.update(batch, torch.from_numpy(buf.obs[idx[L]]).to(device))

    return step


def rate(agent, seconds: float, device: torch.device = torch.device("cpu")) -> float:
    """Updates per second of `agent` over a window of `seconds`, after a warm-up."""
    return per_second(make_step(agent, device), seconds, device)


MATMULS = {torch.ops.aten.mm, torch.ops.aten.addmm, torch.ops.aten.bmm, torch.ops.aten.baddbmm}


def _twin(x):
    """A random tensor laid out like x (shape, strides: broadcast views too), or x itself."""
    if not isinstance(x, torch.Tensor):
        return x
    size = 1 + sum((n - 1) * s for n, s in zip(x.shape, x.stride(), strict=True)) if x.numel() else 0
    return torch.randn(size, device=x.device).to(x.dtype).as_strided(x.shape, x.stride())


class MatmulRecorder(TorchDispatchMode):
    """Records every matrix product run inside it: (op, args, kwargs) with each tensor replaced
    by an operand of the same shape, strides and dtype, and the FLOPs (2 m k n per product)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple] = []
        self.flops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func._overloadpacket in MATMULS:
            a, b = (args[0], args[1]) if func._overloadpacket in (torch.ops.aten.mm, torch.ops.aten.bmm) \
                else (args[1], args[2])
            batch = a.shape[0] if a.dim() == 3 else 1
            self.flops += 2 * batch * a.shape[-2] * a.shape[-1] * b.shape[-1]
            self.calls.append((func, tree_map(_twin, args), tree_map(_twin, kwargs)))
        return func(*args, **kwargs)


def matmul_bound(agent, seconds: float, device: torch.device = torch.device("cpu")
                 ) -> tuple[float, float]:
    """(FLOPs of one update's matrix products, the seconds those products take on their own),
    from one recorded update after a warm-up, replayed for about `seconds`."""
    step = make_step(agent, device)
    for _ in range(30):
        step()
    rec = MatmulRecorder()
    with rec:
        step()

    def replay() -> None:
        for func, args, kwargs in rec.calls:
            func(*args, **kwargs)

    return rec.flops, 1 / per_second(replay, seconds, device)


def against_the_machine(name: str, measured: float, flops: float, matmul_s: float) -> str:
    """One line: the update's FLOPs, the core's matmul rate at its shapes, the rate that allows
    and the measured rate as a fraction of it."""
    return (f"{name:<17}{flops / 1e9:6.3f} GFLOP/update, matmuls {flops / matmul_s / 1e9:6.1f} "
            f"GFLOP/s -> at most {1 / matmul_s:7.1f} updates/s; measured {measured:7.1f} = "
            f"{measured * matmul_s:.2f} of it")


def main() -> None:
    args, dev = timed_args(__doc__)

    def batched(L: int, precision: str = "fp32") -> SAC:
        torch.manual_seed(0)
        return SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT),
                   SACConfig(critics=L, sigma=5.0, precision=precision), dev)

    l1 = rate(batched(1), args.seconds, dev)
    l4 = rate(batched(4), args.seconds, dev)
    loop4 = rate(LoopSAC(SACConfig(critics=4, sigma=5.0)).to(dev), args.seconds, dev)
    print(f"torch {torch.__version__}, {args.device}, 1 thread, batch {B}, hidden 256-256, "
          f"{args.seconds:g}s each")
    print(f"batched L=1      {l1:8.1f} updates/s")
    print(f"batched L=4      {l4:8.1f} updates/s   (L4/L1 time ratio {l1 / l4:.2f})")
    print(f"per-pair loop L=4{loop4:8.1f} updates/s   (loop/batched time ratio {l4 / loop4:.2f})")
    bounds = {"L1": (l1, *matmul_bound(batched(1), args.seconds / 2, dev)),
              "L4": (l4, *matmul_bound(batched(4), args.seconds / 2, dev)),
              "L4_loop": (loop4, *matmul_bound(LoopSAC(SACConfig(critics=4, sigma=5.0)).to(dev),
                                               args.seconds / 2, dev))}
    for name, (measured, flops, matmul_s) in bounds.items():
        print(against_the_machine(name, measured, flops, matmul_s))
    print("fp32 matmul GFLOP/s " + " ".join(f"{n}={f / s / 1e9:.1f}" for n, (_, f, s) in bounds.items())
          + "; fraction of the matmul-bound rate "
          + " ".join(f"{n}={m * s:.2f}" for n, (m, _, s) in bounds.items()))
    if args.precision == "bf16":
        b1 = rate(batched(1, "bf16"), args.seconds, dev)
        b4 = rate(batched(4, "bf16"), args.seconds, dev)
        print(f"bf16 L=1         {b1:8.1f} updates/s   (bf16/fp32 rate {b1 / l1:.2f})")
        print(f"bf16 L=4         {b4:8.1f} updates/s   (bf16/fp32 rate {b4 / l4:.2f})")
        print(f"fp32 updates/s L1={l1:.1f} L4={l4:.1f}")
        l1, l4 = b1, b4
    print(f"updates/s L1={l1:.1f} L4={l4:.1f} L4_loop={loop4:.1f}")


if __name__ == "__main__":
    main()
