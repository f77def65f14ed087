"""The hand-written SAC update (issue 12) computes what the autograd definitions do.

`SAC.update` writes its gradients by hand; `SAC.critic_loss` / `SAC.actor_loss` are the readable
autograd definitions. These tests run both from the same state and random stream and compare
losses, every gradient and the parameters after the step, for single critics and ensembles,
clipped and unclipped bonus, OPT-AIL's penalty, and in bf16 (loosely)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from soar_core.config import SACConfig
from soar_core.learn.buffer import Batch
from soar_core.learn.networks import flatten_parameters
from soar_core.learn.sac import SAC

torch.set_num_threads(1)
OBS, ACT, B = 5, 2, 32


def pair(**cfg) -> tuple[SAC, SAC]:
    torch.manual_seed(0)
    low, high = np.full(ACT, -0.4), np.full(ACT, 0.4)  # a narrow box, as Humanoid's
    a = SAC(OBS, ACT, low, high, SACConfig(hidden=(24, 24), **cfg), torch.device("cpu"))
    b = SAC(OBS, ACT, low, high, SACConfig(hidden=(24, 24), **cfg), torch.device("cpu"))
    b.load_state_dict(a.state_dict())
    with torch.no_grad():  # spread the pairs so the ensemble std is far from 0
        for s in (a, b):
            for j in range(2 * s.L):
                s.critic.biases[-1][j].add_(0.7 * (j // 2))
    return a, b


def batch(L: int) -> tuple[Batch, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    done = (torch.rand(L, B, generator=g) < 0.2).float()
    return (Batch(r(L, B, OBS), torch.rand(L, B, ACT, generator=g) * 0.8 - 0.4, r(L, B),
                  r(L, B, OBS), done), r(B, OBS))


def flat_grad(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.grad.reshape(-1) for p in module.parameters()])


@pytest.mark.parametrize("cfg", [
    dict(critics=1),
    dict(critics=3, sigma=100.0),
    dict(critics=3, sigma=0.5, kappa=0.7),  # some states clipped, some not
    dict(critics=2, sigma=5.0, q_penalty=1e-3),
    dict(critics=4, sigma=0.0),
])
def test_hand_written_update_equals_autograd(cfg) -> None:
    fast, ref = pair(**cfg)
    bt, obs = batch(fast.L)
    torch.manual_seed(7)
    diag = fast.update(bt, obs)
    torch.manual_seed(7)  # the reference: autograd on the readable losses, same draws
    c_loss, q = ref.critic_loss(bt)
    ref.critic_opt.zero_grad()
    c_loss.backward()
    torch.testing.assert_close(fast.critic_grad, flat_grad(ref.critic), rtol=1e-4, atol=1e-6)
    ref.critic_flat.grad = flat_grad(ref.critic)
    ref.critic_opt.step()
    a_loss, q_std = ref.actor_loss(obs)
    ref.actor.zero_grad()
    a_loss.backward()
    torch.testing.assert_close(fast.actor_grad, flat_grad(ref.actor), rtol=1e-4, atol=1e-6)
    assert diag["critic_loss"].item() == pytest.approx(c_loss.item(), rel=1e-5)
    assert diag["actor_loss"].item() == pytest.approx(a_loss.item(), rel=1e-5, abs=1e-6)
    assert diag["q_std"].item() == pytest.approx(q_std.item(), rel=1e-5, abs=1e-7)
    ref.actor_flat.grad = flat_grad(ref.actor)
    ref.actor_opt.step()
    with torch.no_grad():
        ref.target_flat.lerp_(ref.critic_flat, 1 - ref.cfg.polyak)
    for x, y in ((fast.actor_flat, ref.actor_flat), (fast.critic_flat, ref.critic_flat),
                 (fast.target_flat, ref.target_flat)):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-6)


def test_bf16_update_is_close_to_fp32() -> None:
    fast, _ = pair(critics=2, sigma=5.0)
    slow, _ = pair(critics=2, sigma=5.0, precision="bf16")
    bt, obs = batch(2)
    torch.manual_seed(3)
    fast.update(bt, obs)
    torch.manual_seed(3)
    slow.update(bt, obs)
    cos = torch.nn.functional.cosine_similarity
    assert cos(fast.critic_grad, slow.critic_grad, dim=0) > 0.99
    assert cos(fast.actor_grad, slow.actor_grad, dim=0) > 0.95
    assert not torch.equal(fast.critic_grad, slow.critic_grad)  # it did run in bf16
    with pytest.raises(ValueError, match="precision"):
        pair(precision="fp16")


def test_flat_parameters_are_shared_views() -> None:
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 1))
    before = [p.detach().clone() for p in net.parameters()]
    flat = flatten_parameters(net)
    assert flat.numel() == sum(p.numel() for p in net.parameters())
    for p, q in zip(net.parameters(), before, strict=True):
        assert torch.equal(p, q)
    with torch.no_grad():
        flat.add_(1.0)  # one op moves every layer
    assert all(torch.equal(p, q + 1) for p, q in zip(net.parameters(), before, strict=True))
    net.load_state_dict({k: torch.zeros_like(v) for k, v in net.state_dict().items()})
    assert flat.abs().sum() == 0


@pytest.mark.cuda
def test_hand_written_update_equals_autograd_on_cuda() -> None:
    import os

    if not torch.cuda.is_available():
        if os.environ.get("SOAR_REQUIRE_CUDA") == "1":
            pytest.fail("SOAR_REQUIRE_CUDA=1 but no CUDA device")
        pytest.skip("no CUDA device")
    dev = torch.device("cuda")
    torch.manual_seed(0)
    low, high = np.full(ACT, -1.0), np.full(ACT, 1.0)
    cfg = SACConfig(hidden=(24, 24), critics=3, sigma=0.5)
    fast, ref = SAC(OBS, ACT, low, high, cfg, dev), SAC(OBS, ACT, low, high, cfg, dev)
    ref.load_state_dict(fast.state_dict())
    bt, obs = batch(3)
    bt = Batch(*(x.to(dev) for x in bt))
    obs = obs.to(dev)
    torch.manual_seed(7)
    fast.update(bt, obs)
    torch.manual_seed(7)
    c_loss, _ = ref.critic_loss(bt)
    c_loss.backward()
    torch.testing.assert_close(fast.critic_grad, flat_grad(ref.critic), rtol=1e-3, atol=1e-5)


def test_precision_is_a_grid_axis_in_the_run_id_and_the_rows(tmp_path) -> None:
    from soar_cli.sweep import expand_grid
    from soar_core.errors import UsageError
    from soar_core.runs.resolve import resolve
    from soar_core.train.loop import Trainer
    from tests.helpers import tiny

    jobs = expand_grid(["ml-irl+soar"], ["Pendulum-v1"], [0], 400, [16], None, None, tmp_path,
                       precisions=["fp32", "bf16"])
    assert sorted(j.cfg.sac.precision for j in jobs) == ["bf16", "fp32"]
    assert len({j.cfg.run_id() for j in jobs}) == 2
    with pytest.raises(UsageError, match="--precision"):
        resolve("ml-irl", "Pendulum-v1", 0, precision="fp16")
    cfg = tiny("ml-irl+soar")
    cfg.sac.precision = "bf16"
    df = Trainer(cfg).run()
    assert (df["precision"] == "bf16").all() and np.isfinite(df["critic_loss"]).all()
