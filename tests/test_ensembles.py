"""The cheaper ensembles of issue 27 (`sac.ensemble` dropout | shared) keep SOAR's three parts:
each member's own minibatch, each member's own bootstrap target, and the actor's
mean + kappa * clamp(std, 0, sigma) over the members; they train end to end, are a grid axis
(id-neutral at "independent") and are refused by seed packing."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import EXPERTS

from soar_core.config import RunConfig, SACConfig
from soar_core.errors import UsageError
from soar_core.learn.buffer import Batch
from soar_core.learn.sac import SAC, optimistic_value
from soar_core.train.agents import load_agent, rebuild
from soar_core.train.loop import Trainer, train
from tests.helpers import tiny

torch.set_num_threads(1)
OBS, ACT, L, B = 5, 2, 3, 8
KINDS = ("dropout", "shared")


def make(kind: str, dropout: float = 0.2, sigma: float = 100.0, **kw) -> SAC:
    """A small SAC; dropout 0.2 (not DroQ's 0.01) so that masks visibly matter."""
    torch.manual_seed(0)
    cfg = SACConfig(hidden=(16, 16), critics=L, sigma=sigma, ensemble=kind, dropout=dropout, **kw)
    return SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), cfg, torch.device("cpu"))


def batch(seed: int = 1) -> Batch:
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return Batch(r(L, B, OBS), torch.rand(L, B, ACT, generator=g) * 2 - 1, r(L, B),
                 r(L, B, OBS), torch.zeros(L, B))


def member_rows(sac: SAC, b: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(q [L, 2, B], y [L, B], each member's loss [L]) under a fixed random stream (the same
    dropout masks and a' draws for the same shapes)."""
    torch.manual_seed(5)
    y = sac.td_targets(b)
    q = sac.q_pairs(b.obs, b.act)
    return q, y, (q - y.unsqueeze(1)).pow(2).mean(-1).sum(-1)


# -------------------------------------------------------------- each member's own minibatch
@pytest.mark.parametrize("kind", KINDS)
def test_each_member_reads_only_its_own_minibatch(kind: str) -> None:
    sac = make(kind)
    b = batch()
    moved = Batch(*(x.clone() for x in b))
    for x in (moved.obs, moved.act, moved.rew, moved.next_obs):
        x[1] += 0.5  # change only member 1's minibatch
    q0, y0, l0 = member_rows(sac, b)
    q1, y1, l1 = member_rows(sac, moved)
    same = [torch.equal(q0[j], q1[j]) and torch.equal(y0[j], y1[j]) and torch.equal(l0[j], l1[j])
            for j in range(L)]
    assert same == [True, False, True]


def test_shared_heads_learn_only_from_their_pairs_minibatch() -> None:
    """The trunk learns from every pair; pair j's heads only from pair j's minibatch."""
    sac = make("shared")
    b = batch()
    moved = b._replace(obs=b.obs.clone(), rew=b.rew.clone())
    moved.obs[1] += 0.5  # change only pair 1's minibatch
    moved.rew[1] += 5.0
    grads = []
    for bt in (b, moved):
        torch.manual_seed(1)
        loss, _ = sac.critic_loss(bt)
        grads.append(torch.autograd.grad(loss, sac.critic.head_weight)[0])
    changed = [(grads[0][m] - grads[1][m]).abs().max().item() > 0 for m in range(2 * L)]
    assert changed == [False, False, True, True, False, False]  # heads 2, 3 = pair 1


# ------------------------------------------------------------ each member's own bootstrap target
def test_dropout_members_bootstrap_from_their_own_pass_of_the_target_pair() -> None:
    sac = make("dropout")
    same = torch.randn(1, B, OBS + ACT).expand(L, -1, -1)  # one input for every member
    q = sac.target.pairs(same)
    assert not torch.equal(q[0], q[1]) and not torch.equal(q[1], q[2])  # own masks
    assert torch.equal(make("dropout", dropout=0.0).target.pairs(same)[0],
                       make("dropout", dropout=0.0).target.pairs(same)[1])  # rate 0: one network
    b = batch()
    _, y, _ = member_rows(sac, b)
    with torch.no_grad():
        sac.critic_flat.add_(1.0)  # the online pair does not enter y
    assert torch.equal(member_rows(sac, b)[1], y)
    with torch.no_grad():
        sac.target_flat.add_(0.1)  # the target pair does
    assert not torch.equal(member_rows(sac, b)[1], y)


def test_shared_pairs_bootstrap_from_their_own_target_heads() -> None:
    sac = make("shared")
    b = batch()
    _, y0, _ = member_rows(sac, b)
    with torch.no_grad():
        sac.critic_flat.add_(1.0)  # the online network does not enter y
        sac.target.head_weight[2:4].add_(0.3)  # pair 1's target heads
    _, y1, _ = member_rows(sac, b)
    assert [torch.equal(y0[j], y1[j]) for j in range(L)] == [True, False, True]


# ------------------------------------------------- the actor: mean + kappa * clamp(std, 0, sigma)
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("sigma,kappa", [(100.0, 1.0), (0.02, 0.7), (0.0, 1.0)])
def test_actor_maximises_the_optimistic_value_of_the_members(kind: str, sigma: float,
                                                             kappa: float) -> None:
    sac = make(kind, sigma=sigma, kappa=kappa)
    with torch.no_grad():  # spread the pairs so the std is far from 0 (shared's heads)
        if kind == "shared":
            sac.critic.head_bias.add_(0.3 * torch.arange(2 * L).div(2, rounding_mode="floor")
                                      .view(-1, 1, 1))
    obs = torch.randn(B, OBS)
    torch.manual_seed(3)
    loss, std = sac.actor_loss(obs)
    torch.manual_seed(3)  # the definition by hand, on the same draws (a, then the masks)
    act, logp = sac.actor.sample(obs)
    q_min = sac.critic.pairs(torch.cat([obs, act], -1).unsqueeze(0)).min(1).values  # [L, B]
    assert q_min.std(0).min() > 0  # the members differ on the same (s, a)
    expect = (sac.cfg.alpha * logp - (q_min.mean(0) + kappa * q_min.std(0).clamp(0, sigma))).mean()
    torch.testing.assert_close(loss, expect)
    torch.testing.assert_close(loss, (sac.cfg.alpha * logp
                                      - optimistic_value(q_min, kappa, sigma)).mean())
    assert std.item() == pytest.approx(q_min.std(0).mean().item(), rel=1e-5)
    loss.backward()  # the critics are frozen in the actor's loss
    assert all(p.grad is None for p in sac.critic.parameters())
    assert any(p.grad is not None for p in sac.actor.parameters())


def test_dropout_rate_zero_has_no_optimism() -> None:
    """With no dropout the L passes are one network: std 0, the actor sees the mean only."""
    sac = make("dropout", dropout=0.0)
    obs = torch.randn(B, OBS)
    _, std = sac.actor_loss(obs)
    assert std.item() == 0.0


# ----------------------------------------------------------------------------- the update
@pytest.mark.parametrize("kind, rate", [("dropout", 0.2), ("shared", 0.2),
                                        ("dropout", 0.0)])  # rate 0: members agree, std 0
def test_update_steps_critics_and_actor_by_the_definitions(kind: str, rate: float) -> None:
    """The hand-written passes of `update` against the readable losses differentiated by
    autograd, from the same state and random stream (the same masks and a' draws)."""
    fast, ref = make(kind, dropout=rate), make(kind, dropout=rate)
    b, obs = batch(), torch.randn(B, OBS)
    target0 = fast.target_flat.clone()
    torch.manual_seed(7)
    diag = fast.update(b, obs)
    torch.manual_seed(7)  # the reference: the losses, autograd, torch's own Adam
    c_loss, _ = ref.critic_loss(b)
    c_loss.backward()
    ref.critic_flat.grad = torch.cat([p.grad.reshape(-1) for p in ref.critic.parameters()])
    ref.critic_opt.step()
    a_loss, q_std = ref.actor_loss(obs)
    a_loss.backward()
    ref.actor_flat.grad = torch.cat([p.grad.reshape(-1) for p in ref.actor.parameters()])
    ref.actor_opt.step()
    assert diag["critic_loss"].item() == pytest.approx(c_loss.item(), rel=1e-6)
    assert diag["actor_loss"].item() == pytest.approx(a_loss.item(), rel=1e-6, abs=1e-7)
    assert diag["q_std"].item() == pytest.approx(q_std.item(), rel=1e-6, abs=1e-7)
    assert torch.isfinite(fast.actor_grad).all() and fast.actor_grad.abs().sum() > 0
    # the gradients themselves (Adam's first step is blind to their scale)
    torch.testing.assert_close(fast.critic_grad, ref.critic_flat.grad, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(fast.actor_grad, ref.actor_flat.grad, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(fast.critic_flat, ref.critic_flat)
    torch.testing.assert_close(fast.actor_flat, ref.actor_flat)
    torch.testing.assert_close(fast.target_flat, 0.995 * target0 + 0.005 * fast.critic_flat)
    assert not torch.equal(fast.target_flat, target0)


@pytest.mark.parametrize("chunk", [None, 3])  # 3: the draws run out, so it goes on drawing
def test_dropout_masks_are_iid_bernoulli(chunk: int | None) -> None:
    """The dropped positions (geometric gaps, not a draw per element) are iid Bernoulli(p):
    each mask's count is Binomial(n, p), every position is dropped at rate p, none twice."""
    from soar_core.learn.networks import bernoulli_positions

    torch.manual_seed(0)
    n, p, draws = 400, 0.05, 2000
    per_position, totals = torch.zeros(n), []
    for _ in range(draws):
        idx = bernoulli_positions(n, p, torch.device("cpu"), chunk)
        assert idx.unique().numel() == idx.numel() and (0 <= idx).all() and (idx < n).all()
        per_position[idx] += 1
        totals.append(idx.numel())
    assert np.mean(totals) == pytest.approx(n * p, abs=0.5)  # 4.6 standard errors
    assert np.var(totals) == pytest.approx(n * p * (1 - p), rel=0.2)
    chi2 = ((per_position - draws * p) ** 2 / (draws * p * (1 - p))).sum().item()
    assert 0.8 * n < chi2 < 1.2 * n  # chi-square with n - ish degrees of freedom, sd 28
    assert per_position.min() > 0.5 * draws * p  # no position spared (the first, the last)
    mask = make("dropout", dropout=0.2).critic._mask(torch.empty(50, 200))
    assert set(mask.unique().tolist()) == {0.0, 1.25} and mask.mean().item() == pytest.approx(1, abs=0.03)


def test_bf16_and_unknown_ensembles_are_refused() -> None:
    with pytest.raises(ValueError, match="bf16"):
        make("dropout", precision="bf16")
    with pytest.raises(ValueError, match="ensemble"):
        make("mixture")


# ------------------------------------------------------------------------------ end to end
@pytest.mark.parametrize("kind", KINDS)
def test_trains_end_to_end_resumes_and_rebuilds(kind: str, tmp_path) -> None:
    def cfg() -> RunConfig:
        c = tiny("ml-irl+soar", steps=600)
        c.sac.ensemble = kind
        return c

    full = train(cfg())
    assert (full["ensemble"] == kind).all() and np.isfinite(full["critic_loss"]).all()
    assert (full["q_std"] > 0).all()  # the members disagree: there is something to be optimistic on
    part = Trainer(cfg(), tmp_path)  # two iterations, checkpointed, then resumed to three
    for it in range(2):
        diag = part.policy_phase(cfg().loop.iteration_steps)
        agent = part.episodes(part.cfg.loop.rollouts, False, part.rng)
        part.env_steps_total += agent.steps
        diag |= part.method.update(agent)
        det = part.episodes(part.cfg.loop.eval_episodes, True, part.eval_rng)
        sto = part.episodes(part.cfg.loop.eval_episodes, False, part.eval_rng)
        part.rows.append(part.make_row(it, det, sto, diag, 0.0))
    part.checkpoint(0.0)
    resumed = Trainer(cfg(), tmp_path).run()
    cols = ["det_return", "critic_loss", "q_std", "env_steps_total"]
    pd.testing.assert_frame_equal(full[cols], resumed[cols])
    agent = rebuild(load_agent(tmp_path), EXPERTS)  # `soar eval` needs only the actor
    assert agent.policy(np.zeros((2, 3), np.float32), True).shape == (2, 1)


# --------------------------------------------------------------- the grid axis and the run id
def test_ensemble_is_a_grid_axis_and_independent_is_id_neutral(tmp_path, monkeypatch) -> None:
    from soar_cli.sweep import expand_grid
    from soar_core.runs.overrides import parse_set
    from soar_core.runs.resolve import resolve
    from soar_core.train.packed import NotPackable, PackedTrainer

    jobs = expand_grid(["ml-irl+soar"], ["Pendulum-v1"], [0], 400, [16], None, None, tmp_path,
                       ensembles=["independent", "dropout", "shared"])
    assert sorted(j.cfg.sac.ensemble for j in jobs) == ["dropout", "independent", "shared"]
    assert len({j.cfg.run_id() for j in jobs}) == 3
    default = resolve("ml-irl+soar", "Pendulum-v1", 0, 400)
    assert next(j for j in jobs if j.cfg.sac.ensemble == "independent").cfg.run_id() \
        == default.run_id()
    plain = RunConfig.to_dict

    def before_the_fields(cfg: RunConfig) -> dict:
        d = plain(cfg)
        del d["sac"]["ensemble"], d["sac"]["dropout"]
        return d

    monkeypatch.setattr(RunConfig, "to_dict", before_the_fields)
    old_id, old = default.run_id(), default.to_dict()  # the id and config.json before issue 27
    monkeypatch.undo()
    assert default.run_id() == old_id  # pinned ids do not move
    assert RunConfig.from_dict(old).run_id() == old_id  # old configs load, as the same run
    dropout = resolve("ml-irl+soar", "Pendulum-v1", 0, 400, ensemble="dropout")
    other_rate = resolve("ml-irl+soar", "Pendulum-v1", 0, 400, ensemble="dropout")
    other_rate.sac.dropout = 0.1
    assert other_rate.run_id() != dropout.run_id()
    with pytest.raises(UsageError, match="--ensemble"):
        resolve("ml-irl+soar", "Pendulum-v1", 0, ensemble="mixture")
    with pytest.raises(UsageError, match="fp32"):
        resolve("ml-irl+soar", "Pendulum-v1", 0, precision="bf16", ensemble="shared")
    with pytest.raises(UsageError, match="--ensemble"):
        parse_set(["sac.ensemble=dropout"])
    seeds = [resolve("ml-irl+soar", "Pendulum-v1", s, 400, ensemble="dropout") for s in (0, 1)]
    with pytest.raises(NotPackable, match="dropout"):
        PackedTrainer(seeds, [None, None])
