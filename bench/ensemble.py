"""What each critic ensemble costs at L = 4, Hopper shapes (obs 11, act 3), batch 100, 256-256.

For `sac.ensemble` independent (2L MLPs), dropout (one DroQ pair, L dropout passes) and
shared (one trunk, 2L heads), each trained by its hand-written passes: the memory of the
SAC state that grows with the ensemble (parameters of actor, critics and targets, plus Adam's two
moments of actor and critics; no replay buffer) and updates per second on one core, as
`bench/critic_update.py` counts an update (minibatch sampling and reward relabelling included).
Each rate is also given as a fraction of the rate the core's matmul speed allows at that
update's own shapes (critic_update.py's recorder). Every variant is timed in this one run, so
the ratios are comparable on a busy machine. Then, in the same run, what the hand-written
passes buy: dropout and shared updated by autograd on the readable losses (`SAC.critic_loss`,
`SAC.actor_loss`, as they trained before). Ends with the line interface.md defines.

    python bench/ensemble.py [--seconds 5]
"""

from __future__ import annotations

import numpy as np
import torch
from common import timed_args
from critic_update import ACT, OBS, make_step, matmul_bound, rate

from soar_core.config import SACConfig
from soar_core.learn.sac import ENSEMBLES, SAC, adam_step

L = 4


def build(kind: str, device: torch.device) -> SAC:
    torch.manual_seed(0)
    return SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT),
               SACConfig(critics=L, sigma=5.0, ensemble=kind), device)


class AutogradUpdate:
    """`SAC.update` by autograd on the readable losses instead of the hand-written passes: the
    critics' step, then the actor's against the stepped critics, then the Polyak average."""

    def __init__(self, sac: SAC):
        self.sac, self.L = sac, sac.L

    def update(self, batch, actor_obs: torch.Tensor) -> None:
        s = self.sac
        for loss, module, opt, flat in ((lambda: s.critic_loss(batch)[0], s.critic, s.critic_opt,
                                         s.critic_flat),
                                        (lambda: s.actor_loss(actor_obs)[0], s.actor, s.actor_opt,
                                         s.actor_flat)):
            grads = torch.autograd.grad(loss(), list(module.parameters()))
            adam_step(opt, flat, torch.cat([g.reshape(-1) for g in grads]))
        with torch.no_grad():
            s.target_flat.lerp_(s.critic_flat, 1.0 - s.cfg.polyak)


def state_bytes(sac: SAC) -> dict[str, int]:
    """Bytes of parameters and of Adam's moments (after a step, so the moments exist)."""
    params = sum(t.numel() * t.element_size()
                 for t in (sac.actor_flat, sac.critic_flat, sac.target_flat))
    adam = sum(v.numel() * v.element_size()
               for opt in (sac.actor_opt, sac.critic_opt) for state in opt.state.values()
               for v in state.values() if torch.is_tensor(v) and v.dim() > 0)
    critic = sac.critic_flat.numel() * sac.critic_flat.element_size()
    return {"params": params, "adam": adam, "critic_params": critic}


def main() -> None:
    args, dev = timed_args(__doc__)
    mb, rates = {}, {}
    print(f"torch {torch.__version__}, {args.device}, 1 thread, L = {L}, batch 100, hidden 256-256, "
          f"{args.seconds:g}s each")
    for kind in ENSEMBLES:
        sac = build(kind, dev)
        for _ in range(3):
            make_step(sac, dev)()  # Adam's moments exist after the first step
        size = state_bytes(sac)
        mb[kind] = (size["params"] + size["adam"]) / 1e6
        rates[kind] = rate(build(kind, dev), args.seconds, dev)
        flops, matmul_s = matmul_bound(build(kind, dev), args.seconds / 2, dev)
        print(f"{kind:<12} params {size['params'] / 1e6:6.2f} MB (critics {size['critic_params'] / 1e6:5.2f}"
              f" MB, targets as much) + Adam {size['adam'] / 1e6:6.2f} MB = {mb[kind]:6.2f} MB; "
              f"{rates[kind]:6.1f} updates/s; {flops / 1e9:.3f} GFLOP/update, matmuls "
              f"{flops / matmul_s / 1e9:.1f} GFLOP/s -> at most {1 / matmul_s:.1f} updates/s: "
              f"{rates[kind] * matmul_s:.2f} of it")
    sac1 = SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), SACConfig(critics=1), dev)
    make_step(sac1, dev)()
    plain = state_bytes(sac1)
    print(f"for reference, plain SAC (independent, L = 1): "
          f"{(plain['params'] + plain['adam']) / 1e6:.2f} MB")
    base = rates["independent"]
    print("time per update relative to independent: "
          + " ".join(f"{k}={base / r:.2f}" for k, r in rates.items()))
    by_autograd = {k: rate(AutogradUpdate(build(k, dev)), args.seconds, dev)
                   for k in ENSEMBLES if k != "independent"}
    print("hand-written passes against autograd on the losses: "
          + ", ".join(f"{k} {rates[k]:.1f} against {r:.1f} updates/s ({rates[k] / r:.2f}x)"
                      for k, r in by_autograd.items()))
    print(f"ensemble L4 MB {' '.join(f'{k}={v:.2f}' for k, v in mb.items())} updates/s "
          + " ".join(f"{k}={v:.1f}" for k, v in rates.items()))


if __name__ == "__main__":
    main()
