"""The baselines of issue 4 (RKL, CSIL, GAIL, SQIL, OPT-AIL, BC): their losses and rewards on
tiny hand-made data, that critics never read the env reward, +soar refusals, and a smoke run of
each through the shared loop on Pendulum-v1."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from soar_cli.app import app
from soar_core.config import SACConfig
from soar_core.data.episodes import Episodes
from soar_core.data.experts import ExpertData
from soar_core.errors import UsageError
from soar_core.learn.buffer import Batch, ReplayBuffer
from soar_core.learn.sac import SAC
from soar_core.methods import METHODS, parse_algo
from soar_core.methods.base import Context
from soar_core.methods.rkl import rkl_loss, trajectory_sums
from soar_core.runs.execute import execute
from soar_core.runs.resolve import resolve

torch.set_num_threads(1)
OBS, ACT, T = 3, 1, 20
LOW, HIGH = np.full(ACT, -2.0, np.float32), np.full(ACT, 2.0, np.float32)
NEW = ("rkl", "csil", "gail", "sqil", "opt-ail", "opt-ail-sa", "bc")
SAC_METHODS = ("rkl", "csil", "gail", "sqil", "opt-ail", "opt-ail-sa")


def linear_expert(s: np.ndarray) -> np.ndarray:
    return np.clip(1.5 * np.tanh(s @ np.array([[0.8], [-0.5], [0.3]], np.float32)), -1.9, 1.9)


def episodes(n: int, length: int, rng: np.random.Generator, shift: float, expert: bool,
             terminal: bool = False):
    """n back-to-back episodes of random states around `shift`; expert ones act linearly."""
    N = n * length
    obs = (rng.normal(size=(N, OBS)) + shift).astype(np.float32)
    nxt = (rng.normal(size=(N, OBS)) + shift).astype(np.float32)
    act = linear_expert(obs) if expert else rng.uniform(LOW, HIGH, size=(N, ACT))
    term = np.zeros(N, bool)
    if terminal:
        term[length - 1::length] = True
    arrays = dict(observations=obs, actions=act.astype(np.float32), next_observations=nxt,
                  rewards=np.full(N, np.nan, np.float32), terminated=term,
                  episode_lengths=np.full(n, length, np.int64))
    return ExpertData(**arrays, meta={"env": "toy"}) if expert else Episodes(**arrays)


def make(name: str, seed: int = 0, env_id: str = "toy", **cfg):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    expert = episodes(8, T, rng, 1.0, True, terminal=True)
    ctx = Context(env_id, OBS, ACT, LOW, HIGH, T, torch.device("cpu"), rng, expert)
    cls = METHODS[name]
    return cls(ctx, cls.Config(**cfg))


def nan_buffer(n: int = 500, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(OBS, ACT, n, torch.device("cpu"))
    for i in range(n):
        buf.add(rng.normal(size=OBS), rng.uniform(LOW, HIGH), float("nan"), rng.normal(size=OBS),
                i % 50 == 49)
    assert np.isnan(buf.env_rew).all()
    return buf


# ------------------------------------------------------------------------- registry, CLI
def test_registry_flags_and_presets() -> None:
    for name in NEW:
        assert name in METHODS and METHODS[name].needs_expert
    assert parse_algo("cisl").method is METHODS["csil"]
    for name in ("rkl", "csil", "gail", "sqil"):
        assert parse_algo(name + "+soar").soar
    for name in ("bc", "opt-ail", "opt-ail-sa"):
        assert not METHODS[name].soar_applies and METHODS[name].soar_refusal
        with pytest.raises(UsageError, match=r"\+soar does not apply"):
            parse_algo(name + "+soar")
    assert {m: METHODS[m].state_only for m in NEW} == {
        "rkl": True, "csil": False, "gail": False, "sqil": None, "opt-ail": True,
        "opt-ail-sa": False, "bc": None}
    assert resolve("rkl+soar", "Walker2d-v5", 0).sac.sigma == 30
    assert resolve("rkl+soar", "Ant-v5", 0).sac.sigma == 0.8
    assert resolve("csil+soar", "Humanoid-v5", 0).sac.sigma == 0.1
    assert resolve("gail+soar", "Hopper-v5", 0).sac.sigma == METHODS["gail"].default_sigma
    assert resolve("sqil+soar", "Hopper-v5", 0).sac.critics == 4
    assert resolve("opt-ail", "Hopper-v5", 0).sac.q_penalty == 1e-3
    assert resolve("opt-ail-sa", "Hopper-v5", 0).sac.q_penalty == 1e-3
    for other in ("ml-irl", "rkl", "gail", "sqil", "csil"):
        assert resolve(other, "Hopper-v5", 0).sac.q_penalty == 0.0
    assert METHODS["bc"].uses_sac is False and METHODS["bc"].needs_rollouts is False
    assert METHODS["sqil"].needs_rollouts is False


@pytest.mark.parametrize("algo", ["bc+soar", "opt-ail+soar", "opt-ail-sa+soar"])
def test_cli_refuses_soar(algo: str, tmp_path) -> None:
    res = CliRunner().invoke(app, ["run", "--algos", algo, "--envs", "Pendulum-v1",
                                   "--out", str(tmp_path), "--dry-run"])
    assert res.exit_code == 2, res.output
    assert "+soar does not apply" in res.output
    assert not any(tmp_path.iterdir())


def test_cli_list_shows_methods() -> None:
    res = CliRunner().invoke(app, ["list", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    names = set(d["algorithms"])
    assert {"rkl+soar", "csil+soar", "gail+soar", "sqil+soar", "bc", "opt-ail"} <= names
    assert "bc+soar" not in d["algorithms"] and "opt-ail+soar" not in d["algorithms"]


# ---------------------------------------------------------- rewards never read the env's
@pytest.mark.parametrize("name", SAC_METHODS)
def test_critic_batch_shape_and_env_reward_unused(name: str) -> None:
    m = make(name)
    m.pretrain()
    buf = nan_buffer()
    L, B = 3, 16
    idx = np.random.default_rng(1).integers(0, buf.size, size=(L, B))
    batch = m.critic_batch(buf, idx)
    assert batch.rew.shape == (L, B) and batch.obs.shape == (L, B, OBS)
    assert batch.done.shape == (L, B)
    assert torch.isfinite(batch.rew).all()
    sac = SAC(OBS, ACT, LOW, HIGH, SACConfig(hidden=(16, 16), critics=L), torch.device("cpu"))
    loss, q = sac.critic_loss(batch)
    assert torch.isfinite(loss) and q.shape == (L, 2, B)


@pytest.mark.parametrize("name", NEW)
def test_state_dict_round_trip(name: str) -> None:
    fields = {f.name for f in dataclasses.fields(METHODS[name].Config)}
    small = {k: v for k, v in {"disc_steps": 5, "bc_epochs": 2}.items() if k in fields}
    a, b = make(name, seed=0, **small), make(name, seed=1, **small)
    a.pretrain()
    if a.needs_rollouts:
        a.update(episodes(3, T, np.random.default_rng(2), -1.0, False))
    b.load_state_dict(a.state_dict())
    obs = torch.randn(5, OBS)
    act = torch.rand(5, ACT) * 3.8 - 1.9
    if name == "bc":
        assert np.allclose(a.act(obs.numpy(), True), b.act(obs.numpy(), True))
    else:
        assert torch.allclose(a.reward(obs, act, obs), b.reward(obs, act, obs))


# -------------------------------------------------------------------------------- RKL
def test_rkl_covariance_by_hand() -> None:
    # 3 trajectories of lengths 2, 1, 3
    lengths = torch.tensor([2, 1, 3])
    logits = torch.tensor([1.0, 2.0, 3.0, 0.0, 1.0, -1.0])
    rewards = torch.tensor([0.5, 0.5, 2.0, 1.0, 1.0, 1.0], requires_grad=True)
    assert trajectory_sums(logits, lengths).tolist() == [3.0, 3.0, 0.0]
    # t1 = -(3, 3, 0), t2 = (1, 2, 3): mean(t1 t2) = -3, mean t1 = -2, mean t2 = 2
    # cov = -3 - (-2)(2) = 1, divided by T = 10
    loss = rkl_loss(logits, rewards, lengths, 10)
    assert loss.item() == pytest.approx(0.1)
    loss.backward()
    # d loss / d r_t = (t1_i - mean t1) / (n T): rewards rise (negative gradient) on the
    # trajectories D finds expert-like (sum of logits above average) and fall on the others
    g = rewards.grad
    assert g[:3].allclose(torch.full((3,), (-3 + 2) / 30))
    assert g[3:].allclose(torch.full((3,), 2 / 30))
    assert (g[:3] < 0).all() and (g[3:] > 0).all()


def test_rkl_update_raises_reward_on_expert_states() -> None:
    m = make("rkl", disc_steps=300, disc_batch=64, reward_lr=1e-2, reward_steps=20, demos=4)
    assert len(m.disc.blocks) == 2
    agent = episodes(4, T, np.random.default_rng(5), -1.0, False)
    e = m.ctx.expert

    def gap() -> float:
        with torch.no_grad():
            z = torch.zeros(0)
            return (m.r(z, z, torch.as_tensor(e.next_observations)).mean()
                    - m.r(z, z, torch.as_tensor(agent.next_observations)).mean()).item()

    before = gap()
    diag = m.update(agent)
    assert diag["disc_acc_expert"] > 0.8 and diag["disc_acc_agent"] > 0.8
    assert diag["logit_expert"] > 0 > diag["logit_agent"]
    assert gap() > before + 0.1
    ant = {k: v for k, v in resolve("rkl", "Ant-v5", 0).method.items() if k != "reward_hidden"}
    assert len(make("rkl", **ant).disc.blocks) == 5 and len(make("rkl").disc.blocks) == 2
    assert len(make("rkl", disc_blocks=3).disc.blocks) == 3
    assert resolve("rkl", "Ant-v5", 0).method["reward_hidden"] == (128, 128)


def test_rkl_disc_reads_next_states() -> None:
    """D is trained on s' (what the state-only reward reads), not on s."""
    m = make("rkl", disc_steps=200, disc_batch=64)
    rng = np.random.default_rng(3)
    agent = episodes(4, T, rng, 0.0, False)
    # agent s' far from the expert's s' while its s equal the expert's s distribution
    agent.next_observations[:] = agent.next_observations - 3.0
    m.update(agent)
    with torch.no_grad():
        assert m.disc(torch.as_tensor(agent.next_observations)).mean() < 0


# -------------------------------------------------------------------------------- CSIL
def test_csil_pretrain_freezes_q_and_optional_clip_bounds_reward() -> None:
    m = make("csil", bc_lr=3e-3, bc_epochs=100, bc_batch=64)
    diag = m.pretrain()
    assert math.isfinite(diag["bc_nll"]) and math.isfinite(diag["reward_expert"])
    assert not any(p.requires_grad for p in m.q.parameters())
    e = m.ctx.expert
    obs = torch.as_tensor(e.observations)
    rand = torch.as_tensor(np.random.default_rng(0).uniform(-1.99, 1.99, size=e.actions.shape),
                           dtype=torch.float32)
    # the optional clip (off by default) bounds the unbounded-below log q
    clipped = make("csil", bc_lr=3e-3, bc_epochs=100, bc_batch=64, reward_bound=0.05)
    clipped.pretrain()
    with torch.no_grad():
        assert m.reward(obs, rand, obs).abs().max() > 0.05
        assert clipped.reward(obs, rand, obs).abs().max() <= 0.05


# -------------------------------------------------------------------------------- GAIL
def test_gail_discriminator_separates_and_rewards_expert() -> None:
    m = make("gail", disc_steps=300, disc_batch=64, disc_lr=1e-3)
    agent = episodes(4, T, np.random.default_rng(4), -1.0, False)
    diag = m.update(agent)
    e = m.ctx.expert
    with torch.no_grad():
        d_e = m.logit(torch.as_tensor(e.observations), torch.as_tensor(e.actions))
        d_a = m.logit(torch.as_tensor(agent.observations), torch.as_tensor(agent.actions))
        r_e = m.reward(torch.as_tensor(e.observations), torch.as_tensor(e.actions), None)
    assert (d_e > 0).float().mean() > 0.9 and (d_a < 0).float().mean() > 0.9
    assert diag["reward_expert"] > diag["reward_agent"]
    # softplus(D) = -log(1 - sigmoid(D)), positive
    assert torch.allclose(r_e, -torch.log1p(-torch.sigmoid(d_e)), atol=1e-4) and (r_e > 0).all()
    logit = make("gail", reward_form="logit")
    x = torch.randn(4, OBS), torch.rand(4, ACT)
    with torch.no_grad():
        assert torch.equal(logit.reward(*x, None), logit.logit(*x))
    with pytest.raises(UsageError):
        make("gail", reward_form="bogus")


# -------------------------------------------------------------------------------- SQIL
def test_sqil_batches_are_half_expert_reward_one() -> None:
    m = make("sqil")
    buf = nan_buffer()
    L, B = 4, 100
    idx = np.random.default_rng(0).integers(0, buf.size, size=(L, B))
    batch = m.critic_batch(buf, idx)
    n_e = B // 2
    assert torch.equal(batch.rew[:, :B - n_e], torch.zeros(L, B - n_e))
    assert torch.equal(batch.rew[:, B - n_e:], torch.ones(L, n_e))
    # the learner half is the buffer at the pair's own indices, dones included
    own = buf.gather(idx[:, :B - n_e])
    assert torch.equal(batch.obs[:, :B - n_e], own.obs)
    assert torch.equal(batch.done[:, :B - n_e], own.done)
    # the expert half is expert data, with the expert's own terminations
    e = m.ctx.expert
    rows = {tuple(r) for r in e.observations.round(5)}
    assert all(tuple(r) in rows for r in batch.obs[:, B - n_e:].reshape(-1, OBS).numpy().round(5))
    done_of = {tuple(o): d for o, d in zip(e.observations.round(5), e.terminated, strict=True)}
    got = [done_of[tuple(o)] for o in batch.obs[:, B - n_e:].reshape(-1, OBS).numpy().round(5)]
    assert np.array_equal(np.array(got, np.float32), batch.done[:, B - n_e:].reshape(-1).numpy())
    # each pair draws its own expert rows
    assert not torch.equal(batch.obs[0, B - n_e:], batch.obs[1, B - n_e:])
    assert torch.isfinite(batch.rew).all()


# ------------------------------------------------------------------------------ OPT-AIL
def test_opt_ail_q_penalty_lowers_loss_when_q_rises() -> None:
    lam = METHODS["opt-ail"].sac_overrides["q_penalty"]
    assert lam == 1e-3
    torch.manual_seed(0)
    plain = SAC(OBS, ACT, LOW, HIGH, SACConfig(hidden=(16, 16)), torch.device("cpu"))
    pen = SAC(OBS, ACT, LOW, HIGH, SACConfig(hidden=(16, 16), q_penalty=lam), torch.device("cpu"))
    pen.load_state_dict(plain.state_dict())
    batch = Batch(torch.randn(1, 32, OBS), torch.rand(1, 32, ACT), torch.zeros(1, 32),
                  torch.randn(1, 32, OBS), torch.zeros(1, 32))

    def extra() -> float:
        torch.manual_seed(1)
        lp, _ = plain.critic_loss(batch)
        torch.manual_seed(1)
        lq, _ = pen.critic_loss(batch)
        return (lq - lp).item()

    d0 = extra()
    with torch.no_grad():  # raise every online Q by 5 (the last layer's bias)
        plain.critic.biases[-1].add_(5.0)
        pen.critic.biases[-1].add_(5.0)
    # two critics (Q1, Q2), each penalised by -lambda mean(Q_i): 2 x 5 x lambda lower
    assert extra() == pytest.approx(d0 - 2 * 5.0 * lam, abs=2e-5)


def test_opt_ail_cost_update_is_ml_irl() -> None:
    """OPT-AIL's reward step is ML-IRL's: from the same net and data, the same parameters after,
    and the reported loss is T (mean r_agent - mean r_expert) of the net before the step."""
    for name, base, reads_action in (("opt-ail", "ml-irl", False),
                                     ("opt-ail-sa", "ml-irl-sa", True)):
        m, ref = make(name, reward_lr=1e-2, reward_steps=1), make(base, reward_lr=1e-2, reward_steps=1)
        ref.r.net.load_state_dict(m.r.net.state_dict())
        agent = episodes(4, T, np.random.default_rng(6), -1.0, False)
        t = [torch.as_tensor(x) for x in (agent.observations, agent.actions, agent.next_observations)]
        e = m.ctx.expert
        te = [torch.as_tensor(x) for x in (e.observations, e.actions, e.next_observations)]
        with torch.no_grad():
            hand = T * (m.r(*t).mean() - m.r(*te).mean()).item()
        diag = m.update(agent)
        ref.update(agent)
        assert diag["cost_loss"] == pytest.approx(hand, rel=1e-5)
        for p, q in zip(m.r.net.parameters(), ref.r.net.parameters(), strict=True):
            assert torch.equal(p, q)
        with torch.no_grad():
            assert T * (m.r(*t).mean() - m.r(*te).mean()).item() < hand  # the step lowered it
        assert m.r.net.net[0].in_features == OBS + ACT * reads_action


# ---------------------------------------------------------------------------------- BC
def test_bc_fits_linear_expert() -> None:
    m = make("bc", bc_epochs=200, bc_batch=64, bc_hidden=(64, 64))
    m.pretrain()
    s = np.random.default_rng(9).normal(size=(200, OBS)).astype(np.float32) + 1.0
    a = m.act(s, deterministic=True)
    assert isinstance(a, np.ndarray) and a.shape == (200, ACT)
    assert np.mean((a - linear_expert(s)) ** 2) < 0.05
    sto = m.act(s, deterministic=False)
    assert sto.shape == (200, ACT) and (np.abs(sto) <= 2.0).all()


# ------------------------------------------------------------------- smoke: shared loop
@pytest.mark.parametrize("algo", ["rkl", "rkl+soar", "csil", "csil+soar", "gail", "gail+soar",
                                  "sqil", "sqil+soar", "opt-ail", "opt-ail-sa", "bc"])
def test_smoke_run_pendulum(algo: str, tmp_path) -> None:
    cfg = resolve(algo, "Pendulum-v1", 0, steps=300, experts=4)
    cfg.loop = dataclasses.replace(cfg.loop, iteration_steps=150, start_steps=100,
                                   update_after=100, rollouts=2, eval_episodes=2, horizon=50)
    cfg.sac.hidden = (32, 32)
    small = {"disc_steps": 10, "disc_batch": 64, "bc_epochs": 5, "bc_hidden": (32, 32)}
    cfg.method.update({k: v for k, v in small.items() if k in cfg.method})
    d = tmp_path / "run"
    assert execute(cfg.to_dict(), str(d), "expert_data") == "done", (d / "log.txt").read_text()
    df = pd.read_parquet(d / "curve.parquet")
    assert {"env", "algo", "seed", "step", "det_return"} <= set(df.columns)
    assert df["algo"].eq(algo).all() and df["step"].tolist() == [150, 300]
    assert np.isfinite(df["det_return"]).all()
    if algo == "bc":
        assert (df["env_steps_total"] == 0).all()
