"""SAC with the SOAR ensemble, the learned-reward relabelling, ML-IRL, seeding, resume."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from soar_core.config import SACConfig
from soar_core.data.episodes import Episodes
from soar_core.data.experts import ExpertData, load_expert
from soar_core.learn.buffer import ReplayBuffer
from soar_core.learn.networks import EnsembleMLP
from soar_core.learn.rewards import RewardConfig, ml_irl_loss
from soar_core.learn.sac import SAC, optimistic_value
from soar_core.methods import parse_algo
from soar_core.methods.base import Context
from soar_core.methods.ml_irl import MLIRL, MLIRLSA
from soar_core.train.loop import CHECKPOINT, Trainer, train
from tests.helpers import tiny

OBS, ACT = 5, 2


def make_sac(L: int, clip: float = 5.0, **kw) -> SAC:
    torch.manual_seed(0)
    cfg = SACConfig(hidden=(32, 32), critics=L, sigma=clip, batch_size=8, **kw)
    return SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), cfg, torch.device("cpu"))


def filled_buffer(n: int = 200, env_reward: float = float("nan")) -> ReplayBuffer:
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(OBS, ACT, 1000, torch.device("cpu"))
    for _ in range(n):
        buf.add(rng.normal(size=OBS), rng.uniform(-1, 1, ACT), env_reward, rng.normal(size=OBS),
                rng.random() < 0.05)
    return buf


def fake_expert(n_eps: int = 3, T: int = 10) -> ExpertData:
    rng = np.random.default_rng(1)
    n = n_eps * T
    states = rng.normal(1.0, 0.1, (n_eps, T + 1, OBS)).astype(np.float32)  # s_0..s_T per episode
    return ExpertData(states[:, :-1].reshape(n, OBS), rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
                      states[:, 1:].reshape(n, OBS), np.zeros(n, np.float32), np.zeros(n, bool),
                      np.full(n_eps, T), {})


def ctx(expert: ExpertData | None = None) -> Context:
    return Context("test", OBS, ACT, -np.ones(ACT), np.ones(ACT), 10, torch.device("cpu"),
                   np.random.default_rng(0), expert or fake_expert())


# ------------------------------------------------------------------------- the ensemble
def test_ensemble_shapes():
    net = EnsembleMLP(6, OBS + ACT, (32, 32))
    assert net(torch.randn(6, 7, OBS + ACT)).shape == (6, 7, 1)
    assert net.weights[0].shape == (6, OBS + ACT, 32)
    sac = make_sac(L=3)
    obs, act = torch.randn(3, 9, OBS), torch.randn(3, 9, ACT)
    assert sac.q_pairs(obs, act).shape == (3, 2, 9)
    assert sac.q_pairs(obs, act, sac.target).shape == (3, 2, 9)
    # one optimizer holds every critic, as one flat tensor; members are initialised differently
    assert len(sac.critic_opt.param_groups[0]["params"]) == 1
    assert sac.critic_flat.numel() == sum(p.numel() for p in sac.critic.parameters())
    w = sac.critic.weights[0]
    assert not torch.allclose(w[0], w[1])


def test_ensemble_member_equals_its_own_mlp():
    """The batched forward of member m is exactly a plain MLP with member m's weights."""
    net = EnsembleMLP(4, 3, (8,))
    x = torch.randn(4, 5, 3)
    y = net(x)
    for m in range(4):
        h = torch.relu(x[m] @ net.weights[0][m] + net.biases[0][m])
        assert torch.allclose(h @ net.weights[1][m] + net.biases[1][m], y[m], atol=1e-6)


def test_each_pair_learns_only_from_its_own_minibatch():
    sac = make_sac(L=3)
    batch = filled_buffer().gather(np.arange(24).reshape(3, 8), env_reward=False)
    batch = batch._replace(rew=torch.zeros(3, 8))
    grads = []
    for perturb in (False, True):
        b = batch
        if perturb:  # change only pair 1's minibatch
            b = batch._replace(rew=batch.rew.clone().index_fill_(0, torch.tensor([1]), 5.0))
        torch.manual_seed(1)
        sac.critic.zero_grad()
        loss, _ = sac.critic_loss(b)
        loss.backward()
        grads.append(sac.critic.weights[0].grad.clone())
    changed = [(grads[0][m] - grads[1][m]).abs().max().item() > 0 for m in range(6)]
    assert changed == [False, False, True, True, False, False]  # members 2, 3 = pair 1


def test_loop_draws_a_different_minibatch_per_pair():
    buf = filled_buffer()
    idx = buf.sample_index(np.random.default_rng(0), 4, 50)
    assert idx.shape == (4, 50)
    assert len({tuple(r) for r in idx}) == 4


def test_optimistic_value_is_mean_plus_clipped_std():
    q = torch.tensor([[1.0, 0.0], [3.0, 0.0], [5.0, 10.0]])  # [L=3, B=2]
    mean, std = q.mean(0), q.std(0)  # std: 2 and 5.77 (unbiased)
    assert torch.allclose(optimistic_value(q, 1.0, 100.0), mean + std)
    assert torch.allclose(optimistic_value(q, 1.0, 3.0), mean + std.clamp(max=3.0))
    assert torch.allclose(optimistic_value(q, 0.5, 3.0), mean + 0.5 * std.clamp(max=3.0))
    assert torch.allclose(optimistic_value(q, 1.0, 0.0), mean)  # sigma = 0: no bonus
    assert torch.allclose(optimistic_value(q[:1], 1.0, 50.0), q[0])  # L = 1: plain SAC
    assert math.isclose(std[0].item(), 2.0)


def test_actor_loss_uses_optimism_and_leaves_critics_untouched():
    sac = make_sac(L=4, clip=100.0)
    obs = torch.randn(16, OBS)
    torch.manual_seed(3)
    loss_opt, std = sac.actor_loss(obs)
    sac.cfg.sigma = 0.0
    torch.manual_seed(3)
    loss_mean, _ = sac.actor_loss(obs)
    assert std > 0 and loss_opt < loss_mean  # the bonus raises Q_opt, lowering the loss
    sac.critic.zero_grad()
    loss_opt.backward()
    assert all(p.grad is None for p in sac.critic.parameters())
    assert any(p.grad is not None for p in sac.actor.parameters())


def test_targets_are_per_pair_and_soft_updated():
    sac = make_sac(L=2)
    batch = filled_buffer().gather(np.arange(16).reshape(2, 8))._replace(rew=torch.zeros(2, 8))
    before = [t.clone() for t in sac.target.parameters()]
    online_before = [p.clone() for p in sac.critic.parameters()]
    sac.update(batch, batch.obs[0])
    for t0, t1, p0, p1 in zip(before, sac.target.parameters(), online_before,
                              sac.critic.parameters(), strict=True):
        assert torch.allclose(t1, 0.995 * t0 + 0.005 * p1, atol=1e-6)
        assert not torch.equal(p0, p1)


# ----------------------------------------------------------------- learned-reward labels
def test_imitation_critics_never_read_the_env_reward():
    buf = filled_buffer(env_reward=float("nan"))  # any read of the env reward poisons the critics
    assert buf.gather(np.zeros((1, 4), int)).rew is None
    method = MLIRL(ctx(), RewardConfig())
    sac = make_sac(L=2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        idx = buf.sample_index(rng, 3, 8)
        batch = method.critic_batch(buf, idx[:2])
        assert batch.rew.shape == (2, 8) and torch.isfinite(batch.rew).all()
        diag = sac.update(batch, torch.from_numpy(buf.obs[idx[2]]))
        assert torch.isfinite(diag["critic_loss"])
    assert all(torch.isfinite(p).all() for p in sac.critic.parameters())


def test_relabel_follows_the_current_reward():
    method = MLIRLSA(ctx(), RewardConfig())
    buf = filled_buffer()
    idx = np.arange(8).reshape(1, 8)
    r0 = method.critic_batch(buf, idx).rew
    with torch.no_grad():
        for p in method.r.net.parameters():
            p.add_(0.5)
    assert not torch.allclose(r0, method.critic_batch(buf, idx).rew)


# ------------------------------------------------------------------------------ ML-IRL
def test_ml_irl_loss_sign_and_value():
    r_agent, r_expert = torch.tensor([1.0, 3.0]), torch.tensor([4.0, 6.0])
    assert ml_irl_loss(r_agent, r_expert, 10).item() == pytest.approx(10 * (2.0 - 5.0))


@pytest.mark.parametrize("cls", [MLIRL, MLIRLSA])
def test_ml_irl_update_raises_reward_on_expert_data(cls):
    expert = fake_expert()
    method = cls(ctx(expert), RewardConfig(reward_lr=1e-3, reward_steps=20))
    rng = np.random.default_rng(2)
    n = 20
    agent = Episodes(rng.normal(-1, 0.1, (n, OBS)).astype(np.float32),
                     rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
                     rng.normal(-1, 0.1, (n, OBS)).astype(np.float32), np.zeros(n, np.float32),
                     np.zeros(n, bool), np.array([n]))

    def gap() -> float:
        with torch.no_grad():
            t = lambda x: torch.as_tensor(x)  # noqa: E731
            r_e = method.reward(t(expert.observations), t(expert.actions), t(expert.next_observations))
            r_a = method.reward(t(agent.observations), t(agent.actions), t(agent.next_observations))
        return (r_e.mean() - r_a.mean()).item()

    g0 = gap()
    diag = method.update(agent)
    assert gap() > g0 + 0.1
    assert set(diag) >= {"cost_loss", "reward_expert", "reward_agent"}


def test_state_only_reward_reads_next_state_only():
    method = MLIRL(ctx(), RewardConfig())
    s, a, s2 = torch.randn(4, OBS), torch.randn(4, ACT), torch.randn(4, OBS)
    r = method.reward(s, a, s2)
    assert torch.equal(r, method.reward(torch.randn(4, OBS), torch.randn(4, ACT), s2))
    assert not torch.equal(r, method.reward(s, a, torch.randn(4, OBS)))


def test_registry_names_and_aliases():
    assert parse_algo("ml-irl+soar").soar and parse_algo("ml-irl+soar").method is MLIRL
    assert parse_algo("maxentirl").method is MLIRL
    assert parse_algo("maxentirl_sa+soar").name == "ml-irl-sa+soar"


# ------------------------------------------------------------------- loop, seeds, resume
def test_same_seed_same_curve_other_seed_differs():
    a = train(tiny(seed=3))
    b = train(tiny(seed=3))
    c = train(tiny(seed=4))
    cols = ["det_return", "sto_return", "critic_loss", "cost_loss"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert not np.allclose(a["det_return"], c["det_return"])


def test_curve_rows_count_steps_honestly(tmp_path):
    cfg = tiny(steps=500)
    df = train(cfg, tmp_path)
    assert list(df["step"]) == [200, 400, 500]
    assert list(df["iteration"]) == [1, 2, 3]
    # env_steps_total adds the cost update's rollouts (2 per iteration, <= 50 steps each)
    assert (df["env_steps_total"] > df["step"]).all()
    assert (df["env_steps_total"] <= df["step"] + 3 * 2 * 50).all()
    on_disk = pd.read_parquet(tmp_path / "curve.parquet")
    assert {"env", "algo", "seed", "step", "det_return", "base_algo", "soar", "critics", "clip",
            "run_id", "iteration", "env_steps_total", "sto_return", "wall_time_s",
            "cost_loss", "q_std"} <= set(on_disk.columns)
    assert not (tmp_path / CHECKPOINT).exists()  # a finished run keeps only its curve


def test_resume_continues_exactly(tmp_path):
    full = train(tiny(algo="ml-irl+soar", steps=600))
    cfg = tiny(algo="ml-irl+soar", steps=600)
    # interrupt after two iterations: run a trainer whose budget ends there, keep its checkpoint
    part = Trainer(cfg, tmp_path)
    for _ in range(2):
        it = len(part.rows)
        diag = part.policy_phase(cfg.loop.iteration_steps)
        agent = part.episodes(cfg.loop.rollouts, False, part.rng)
        part.env_steps_total += agent.steps
        diag |= part.method.update(agent)
        det = part.episodes(cfg.loop.eval_episodes, True, part.eval_rng)
        sto = part.episodes(cfg.loop.eval_episodes, False, part.eval_rng)
        part.rows.append(part.make_row(it, det, sto, diag, 0.0))
    part.checkpoint(0.0)
    resumed = Trainer(cfg, tmp_path).run()
    assert list(resumed["iteration"]) == [1, 2, 3]
    cols = ["det_return", "sto_return", "critic_loss", "cost_loss", "env_steps_total"]
    pd.testing.assert_frame_equal(full[cols], resumed[cols])


def test_expert_data_round_trip(tmp_path):
    from soar_core.data.experts import save_expert

    data = fake_expert()
    data.meta = {"expert_return": 1.0, "random_return": 0.0, "source": "test"}
    save_expert(data, "Test-v0", tmp_path)
    back = load_expert("Test-v0", tmp_path, OBS, ACT)
    for k in ("observations", "actions", "next_observations", "episode_lengths"):
        np.testing.assert_array_equal(getattr(back, k), getattr(data, k))
    assert back.meta["episodes"] == 3 and back.meta["obs_dim"] == OBS
    first = back.first(2)
    assert first.episodes == 2 and len(first.observations) == 20


def test_run_id_follows_the_expert_data(tmp_path):
    import shutil

    from soar_core.runs.resolve import resolve

    shutil.copytree("expert_data/Pendulum-v1", tmp_path / "Pendulum-v1")
    here = resolve("ml-irl", "Pendulum-v1", 0, 1000)
    copy = resolve("ml-irl", "Pendulum-v1", 0, 1000, expert_root=tmp_path)
    assert here.expert_data and here.run_id() == copy.run_id()  # same bytes, same run
    data = load_expert("Pendulum-v1", tmp_path)
    data.meta["note"] = "re-collected"
    from soar_core.data.experts import save_expert

    save_expert(data.first(data.episodes - 1), "Pendulum-v1", tmp_path)
    assert resolve("ml-irl", "Pendulum-v1", 0, 1000, expert_root=tmp_path).run_id() != here.run_id()
    assert resolve("sac", "Pendulum-v1", 0, 1000).expert_data == ""  # RL reads no demonstrations
