"""The learners are the paper's (issue 10): each test names what it guards and fails when that is
broken (the closing note of issue 10 lists the mutants each one was checked against).

- CSIL's prior, SAC's entropy term, the reward-net layout, OPT-AIL's penalty, SQIL's actor batch,
  expert collection's random episodes, BC's budget, the tabular trajectory mode;
- the paper-code mode `--critic-reward env` and the honest default;
- the ensemble: own minibatches, own targets, the exact optimistic actor objective;
- RKL's discriminator on s', CSIL's reward frozen through real loop iterations.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from soar_cli.app import app
from soar_cli.sweep import expand_grid
from soar_core.config import SACConfig
from soar_core.demos import collect
from soar_core.errors import UsageError
from soar_core.learn.buffer import Batch, ReplayBuffer
from soar_core.learn.networks import GaussianPolicy, RewardNet, TanhGaussianActor
from soar_core.learn.sac import SAC
from soar_core.methods import METHODS
from soar_core.methods import rkl as rkl_module
from soar_core.report.data import _method_labels
from soar_core.report.load import ENV_REWARD_TAG
from soar_core.runs.resolve import resolve
from soar_core.tabular import TabularConfig, run_tabular
from soar_core.train.loop import Trainer
from tests.helpers import tiny
from tests.test_methods import ACT, OBS, T, episodes, make, nan_buffer

torch.set_num_threads(1)


def rows_of(t: torch.Tensor) -> set[tuple]:
    return {tuple(r) for r in t.reshape(-1, t.shape[-1]).numpy().round(5)}


# ------------------------------------------------------------------------ 1. CSIL's prior
def test_csil_default_prior_is_the_public_unsquashed_gaussian() -> None:
    m = make("csil", bc_lr=3e-3, bc_epochs=50, bc_batch=64)
    assert isinstance(m.q, GaussianPolicy) and m.cfg.prior == "gaussian"
    linears = [x for x in m.q.net if isinstance(x, torch.nn.Linear)]
    assert [x.out_features for x in linears] == [64, 64, 2 * ACT]  # the reward net's widths
    m.pretrain()
    e = m.ctx.expert
    obs, act = torch.as_tensor(e.observations), torch.as_tensor(e.actions)
    rand = torch.as_tensor(np.random.default_rng(0).uniform(-1.99, 1.99, size=act.shape),
                           dtype=torch.float32)
    with torch.no_grad():
        out = m.q.net(obs)
        mean, log_std = out[:, :ACT], out[:, ACT:].clamp(-20, 2)
        log_q = torch.distributions.Normal(mean, log_std.exp()).log_prob(rand).sum(-1)
        r = m.reward(obs, rand, obs)
    assert torch.allclose(r, 0.1 * (log_q + math.log(4.0)), atol=1e-5)  # log p = -log 4
    with torch.no_grad():
        assert m.reward(obs, act, obs).mean() > r.mean() + 0.1
    # Ant's preset widens q like the reward net (128-128)
    assert resolve("csil", "Ant-v5", 0).method["reward_hidden"] == (128, 128)
    assert resolve("csil", "Hopper-v5", 0).method["prior"] == "gaussian"


def test_csil_squashed_prior_stays_an_option() -> None:
    m = make("csil", prior="squashed", bc_lr=3e-3, bc_epochs=50, bc_batch=64)
    m.pretrain()
    e = m.ctx.expert
    obs, act = torch.as_tensor(e.observations), torch.as_tensor(e.actions)
    with torch.no_grad():
        mean, log_std = m.q._dist(obs)
        dist = torch.distributions.TransformedDistribution(
            torch.distributions.Normal(mean, log_std.exp()),
            [torch.distributions.TanhTransform(), torch.distributions.AffineTransform(0.0, 2.0)])
        assert torch.allclose(m.reward(obs, act, obs),
                              0.1 * (dist.log_prob(act).sum(-1) + math.log(4.0)), atol=1e-4)
        edge = torch.tensor([[2.0], [-2.0]])
        assert torch.isfinite(m.reward(obs[:2], edge, obs[:2])).all()
    with pytest.raises(UsageError, match="prior"):
        make("csil", prior="bogus")


# ------------------------------------------------------------------ 2. SAC's entropy term
def test_actor_entropy_is_the_squashed_density_whatever_the_action_box() -> None:
    torch.manual_seed(0)
    narrow = TanhGaussianActor(OBS, 4, (16, 16), np.full(4, -0.4), np.full(4, 0.4))
    unit = TanhGaussianActor(OBS, 4, (16, 16), -np.ones(4), np.ones(4))
    unit.load_state_dict({k: v for k, v in narrow.state_dict().items()
                          if k not in ("scale", "bias")}, strict=False)  # same weights
    obs = torch.randn(32, OBS)
    torch.manual_seed(1)
    a_narrow, logp_narrow = narrow.sample(obs)
    torch.manual_seed(1)
    a_unit, logp_unit = unit.sample(obs)
    assert torch.allclose(a_narrow, 0.4 * a_unit, atol=1e-6)
    assert torch.allclose(logp_narrow, logp_unit, atol=1e-5)  # the box's scale does not enter
    with torch.no_grad():
        mean, log_std = unit._dist(obs)
        dist = torch.distributions.TransformedDistribution(
            torch.distributions.Normal(mean, log_std.exp()), [torch.distributions.TanhTransform()])
        y = a_unit.clamp(-1 + 1e-6, 1 - 1e-6)
        assert torch.allclose(logp_unit, dist.log_prob(y).sum(-1), atol=2e-2)


# -------------------------------------------------------------------- 3. reward-net layout
def test_reward_net_has_no_activation_after_its_first_layer() -> None:
    net = RewardNet(5, (64, 64))
    assert sum(isinstance(x, torch.nn.ReLU) for x in net.net) == 1
    assert sum(isinstance(x, torch.nn.ReLU) for x in RewardNet(5, (8, 8, 8)).net) == 2
    lin = [x for x in net.net if isinstance(x, torch.nn.Linear)]
    x = torch.randn(10, 5) * 3
    h = torch.relu(lin[1](lin[0](x)))  # Linear, (no activation), Linear + ReLU, Linear
    with torch.no_grad():
        assert torch.allclose(net(x), lin[2](h).squeeze(-1).clamp(-10, 10), atol=1e-6)
    for name in ("ml-irl", "ml-irl-sa", "rkl", "opt-ail"):
        assert sum(isinstance(x, torch.nn.ReLU) for x in make(name).r.net.net) == 1


# --------------------------------------------------------------------- 4. OPT-AIL's penalty
def test_opt_ail_penalty_is_minus_lambda_mean_q_on_each_critic() -> None:
    lam = METHODS["opt-ail"].sac_overrides["q_penalty"]
    torch.manual_seed(0)
    cfg = dict(hidden=(16, 16), critics=2)
    plain = SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), SACConfig(**cfg), torch.device("cpu"))
    pen = SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), SACConfig(**cfg, q_penalty=lam),
              torch.device("cpu"))
    pen.load_state_dict(plain.state_dict())
    batch = Batch(torch.randn(2, 32, OBS), torch.rand(2, 32, ACT), torch.zeros(2, 32),
                  torch.randn(2, 32, OBS), torch.zeros(2, 32))
    torch.manual_seed(1)
    lp, q = plain.critic_loss(batch)
    torch.manual_seed(1)
    lq, _ = pen.critic_loss(batch)
    per_critic = q.mean(-1)  # [L, 2]: mean Q of each of the 4 critics
    assert (lq - lp).item() == pytest.approx(-lam * per_critic.sum().item(), abs=1e-5)


# -------------------------------------------------------------------- 5. SQIL's actor batch
def test_sqil_actor_batch_mixes_expert_and_learner_states() -> None:
    m = make("sqil")
    buf = nan_buffer()
    idx = np.random.default_rng(0).integers(0, buf.size, size=100)
    obs = m.actor_obs(buf, idx)
    assert obs.shape == (100, OBS)
    assert torch.equal(obs[:50], torch.from_numpy(buf.obs[idx[:50]]))
    assert rows_of(obs[50:]) <= rows_of(torch.as_tensor(m.ctx.expert.observations))
    assert not rows_of(obs[50:]) & rows_of(torch.from_numpy(buf.obs))
    # every other method's actor reads its own learner rows only
    assert torch.equal(make("ml-irl").actor_obs(buf, idx), torch.from_numpy(buf.obs[idx]))


# -------------------------------------------------- 6. expert collection's random episodes
def test_expert_training_starts_with_ten_random_episodes() -> None:
    for env, horizon in (("Hopper-v5", 1000), ("Pendulum-v1", 200)):
        cfg = collect.expert_config(env)
        assert cfg.loop.start_steps == cfg.loop.update_after == 10 * horizon
    for env in ("Hopper-v5", "Pendulum-v1"):  # the shipped experts say how they were made
        meta = json.loads(open(f"expert_data/{env}/meta.json").read())
        assert meta["train_random_steps"] == 1000 and "how_made" in meta


# ------------------------------------------------------------------------- 7. BC's budget
def test_bc_budget_is_the_public_scripts() -> None:
    cfg = METHODS["bc"].Config()
    assert (cfg.bc_epochs, cfg.bc_batch, cfg.bc_lr, cfg.bc_hidden) == (10_000, 1000, 1e-3, (256, 256))
    m = make("bc", bc_epochs=3, bc_batch=50, bc_hidden=(16, 16))  # 160 pairs: 3 full batches
    calls = []
    orig = m.policy.log_prob

    def spy(o, a, eps):
        calls.append(len(o))
        return orig(o, a, eps)

    m.policy.log_prob = spy
    m.pretrain()
    assert calls == [50] * 9  # 3 epochs x (160 // 50) batches, the partial batch dropped


# --------------------------------------------------------------- 8. tabular trajectories
def test_tabular_trajectories_geometric_by_default_fixed_as_option() -> None:
    assert TabularConfig().trajectory == "geometric"
    geo = run_tabular(TabularConfig(iterations=3), 2, [0, 1])
    assert (geo["trajectory"] == "geometric").all()
    fixed = run_tabular(TabularConfig(iterations=3, trajectory="fixed", horizon=7,
                                      occupancy_samples=1, expert_samples=1), 2, [0])
    assert (fixed["trajectory"] == "fixed").all()
    # fixed: each of the 2 critics adds exactly `horizon` transitions (same occupancy draws in
    # the first iteration; later ones follow the diverging policies)
    fixed_long = run_tabular(TabularConfig(iterations=3, trajectory="fixed", horizon=17,
                                           occupancy_samples=1, expert_samples=1), 2, [0])
    diff = fixed_long["env_steps_total"].to_numpy() - fixed["env_steps_total"].to_numpy()
    assert diff[0] == 2 * (17 - 7)
    # geometric: lengths vary (mean 1/(1-gamma) = 100), so two seeds use different step counts
    assert geo.groupby("seed")["env_steps_total"].last().nunique() == 2
    with pytest.raises(ValueError, match="trajectory"):
        run_tabular(TabularConfig(trajectory="bogus"), 1, [0])


def test_tabular_cli_trajectory_flag(tmp_path) -> None:
    res = CliRunner().invoke(app, ["run", "--envs", "tabular-hard", "--algos", "tabular",
                                   "--seeds", "2", "--iterations", "3", "--trajectory", "fixed",
                                   "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    df = pd.concat(pd.read_parquet(p) for p in tmp_path.glob("*/curve.parquet"))
    assert (df["trajectory"] == "fixed").all()
    bad = CliRunner().invoke(app, ["run", "--envs", "tabular-hard", "--algos", "tabular",
                                   "--trajectory", "long", "--out", str(tmp_path), "--dry-run"])
    assert bad.exit_code == 2 and "--trajectory" in bad.output


# ------------------------------------------------- the paper-code mode: --critic-reward
MARK = 1234.5  # a stored env reward no learned reward (clamped to +-10) can produce


def _spy_updates(trainer: Trainer) -> list[tuple[Batch, torch.Tensor]]:
    seen: list[tuple[Batch, torch.Tensor]] = []
    update = trainer.sac.update

    def spy(batch, actor_obs):
        seen.append((batch, actor_obs))
        return update(batch, actor_obs)

    trainer.sac.update = spy
    return seen


def _marked_env_reward(monkeypatch) -> None:
    add = ReplayBuffer.add
    monkeypatch.setattr(ReplayBuffer, "add",
                        lambda self, o, a, r, n, t: add(self, o, a, MARK, n, t))


@pytest.mark.parametrize("algo", ["ml-irl", "csil+soar"])
def test_critics_never_read_the_env_reward_unless_asked(algo: str, monkeypatch) -> None:
    _marked_env_reward(monkeypatch)
    learned = Trainer(tiny(algo))
    seen = _spy_updates(learned)
    learned.policy_phase(150)
    assert seen and all((b.rew.abs() < MARK / 2).all() for b, _ in seen)
    # the labels are the method's reward of the same transitions
    b = seen[-1][0]
    with torch.no_grad():
        assert torch.allclose(b.rew, learned.method.reward(b.obs, b.act, b.next_obs))
    cfg = tiny(algo)
    cfg.critic_reward = "env"
    env = Trainer(cfg)
    seen = _spy_updates(env)
    env.policy_phase(150)
    assert seen and all(torch.equal(b.rew, torch.full_like(b.rew, MARK)) for b, _ in seen)


def test_critic_reward_is_a_grid_axis_in_the_run_id_and_the_rows(tmp_path) -> None:
    a, b = resolve("ml-irl", "Pendulum-v1", 0), resolve("ml-irl", "Pendulum-v1", 0,
                                                        critic_reward="env")
    assert a.critic_reward == "learned" and b.critic_reward == "env"
    assert a.run_id() != b.run_id()
    jobs = expand_grid(["ml-irl", "sqil"], ["Pendulum-v1"], [0], None, [16], None, None, tmp_path,
                       critic_rewards=["learned", "env"])
    assert sorted((j.cfg.algo, j.cfg.critic_reward) for j in jobs) == [
        ("ml-irl", "env"), ("ml-irl", "learned"), ("sqil", "learned")]
    for algo in ("sqil", "bc", "gail", "sqil+soar"):
        with pytest.raises(UsageError, match="does not apply"):
            resolve(algo, "Pendulum-v1", 0, critic_reward="env")
    with pytest.raises(UsageError, match="--critic-reward"):
        resolve("ml-irl", "Pendulum-v1", 0, critic_reward="true")
    assert resolve("sac", "Pendulum-v1", 0).critic_reward == "env"  # expert training is RL
    cfg = tiny("ml-irl", steps=200)
    cfg.critic_reward = "env"
    df = Trainer(cfg).run()
    assert (df["critic_reward"] == "env").all()


def test_critic_reward_on_the_cli_list_and_dry_run(tmp_path) -> None:
    r = CliRunner(env={"COLUMNS": "300"})
    res = r.invoke(app, ["run", "--algos", "ml-irl,sqil", "--envs", "Pendulum-v1",
                         "--critic-reward", "learned,env", "--dry-run", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if "Pendulum-v1__" in ln]
    assert sorted(("sqil" in ln, "env reward" in ln) for ln in lines) == [
        (False, False), (False, True), (True, False)]
    assert "3 jobs" in res.output
    bad = r.invoke(app, ["run", "--algos", "sqil", "--envs", "Pendulum-v1", "--critic-reward",
                         "env", "--dry-run", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "does not apply to sqil" in bad.output
    d = json.loads(r.invoke(app, ["list", "--json"]).output)
    by = {m["name"]: m for m in d["methods"]}
    assert by["ml-irl"]["critic_rewards"] == ["learned", "env"]
    assert by["sqil"]["critic_rewards"] == ["learned"] and by["sqil"]["critic_reward_note"]


def test_report_labels_env_reward_critics() -> None:
    df = pd.DataFrame({"env": ["E"] * 3, "algo": ["ml-irl", "ml-irl", "ml-irl+soar"],
                       "critic_reward": ["learned", "env", "env"]})
    assert _method_labels(df).tolist() == ["ml-irl", "ml-irl" + ENV_REWARD_TAG,
                                           "ml-irl+soar" + ENV_REWARD_TAG]
    assert ENV_REWARD_TAG == " [env-reward critics]"


# ------------------------------------------------------------------------ the ensemble
def test_policy_phase_gives_each_pair_and_the_actor_their_own_rows() -> None:
    trainer = Trainer(tiny("ml-irl+soar"))
    L = trainer.cfg.sac.critics
    assert L == 4
    seen = _spy_updates(trainer)
    trainer.policy_phase(150)
    assert len(seen) >= 40
    for batch, actor_obs in seen:
        rows = [rows_of(batch.obs[j]) for j in range(L)]
        assert all(rows[i] != rows[j] for i in range(L) for j in range(i))
        assert all(rows_of(actor_obs) != r for r in rows)


def test_each_pair_bootstraps_from_its_own_targets_only() -> None:
    torch.manual_seed(0)
    sac = SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT), SACConfig(hidden=(16, 16), critics=2),
              torch.device("cpu"))
    batch = Batch(torch.randn(2, 16, OBS), torch.rand(2, 16, ACT) * 2 - 1, torch.zeros(2, 16),
                  torch.randn(2, 16, OBS), torch.zeros(2, 16))

    def grads() -> torch.Tensor:
        torch.manual_seed(1)
        sac.critic.zero_grad()
        sac.critic_loss(batch)[0].backward()
        return sac.critic.weights[0].grad.clone()

    before = grads()
    with torch.no_grad():  # pair 1's target networks now predict far lower values
        sac.target.biases[-1][2:].sub_(100.0)
    after = grads()
    assert torch.equal(before[:2], after[:2])  # pair 0 (members 0, 1): its own targets only
    assert not torch.allclose(before[2:], after[2:])


def test_actor_objective_is_mean_plus_clipped_unbiased_std() -> None:
    torch.manual_seed(0)
    sac = SAC(OBS, ACT, -np.ones(ACT), np.ones(ACT),
              SACConfig(hidden=(16, 16), critics=3, sigma=1.0, kappa=0.7), torch.device("cpu"))
    with torch.no_grad():  # spread the pairs so their std straddles sigma
        for j in range(6):
            sac.critic.biases[-1][j].add_(float(j // 2) * 0.8)
    obs = torch.randn(64, OBS)
    torch.manual_seed(5)
    act, logp = sac.actor.sample(obs)
    with torch.no_grad():
        q = sac.q_pairs(obs.expand(3, -1, -1), act.expand(3, -1, -1)).min(1).values  # [3, B]
        std = q.std(0, unbiased=True)
        sigma = std.median().item()  # half the states are clipped, half are not
        hand = (0.2 * logp - (q.mean(0) + 0.7 * std.clamp(0.0, sigma))).mean()
    sac.cfg.sigma = sigma
    torch.manual_seed(5)
    loss, _ = sac.actor_loss(obs)
    assert loss.item() == pytest.approx(hand.item(), abs=1e-6)


# --------------------------------------------------------------- RKL reads s', CSIL frozen
def test_rkl_discriminator_reads_next_states_not_states(monkeypatch) -> None:
    m = make("rkl", disc_steps=200, disc_batch=64, demos=4)
    rng = np.random.default_rng(3)
    agent = episodes(4, T, rng, 1.0, False)  # s' distributed like the expert's s' ...
    agent.observations[:] = agent.observations - 4.0  # ... while s is far from the expert's s
    fed = []
    train = rkl_module.train_discriminator

    def spy(net, opt, expert, agent_states, *a):
        fed.append((expert, agent_states))
        return train(net, opt, expert, agent_states, *a)

    monkeypatch.setattr(rkl_module, "train_discriminator", spy)
    diag = m.update(agent)
    expert_fed, agent_fed = fed[0]
    assert torch.equal(agent_fed, torch.as_tensor(agent.next_observations))
    assert torch.equal(expert_fed, torch.as_tensor(m.ctx.expert.next_observations))
    # on s' the two are indistinguishable: D cannot separate them (on s it would, easily)
    assert (diag["disc_acc_expert"] + diag["disc_acc_agent"]) / 2 < 0.75


def test_csil_reward_is_frozen_through_real_loop_iterations() -> None:
    trainer = Trainer(tiny("csil+soar", steps=400))
    rng = np.random.default_rng(0)
    s = torch.as_tensor(rng.normal(size=(64, 3)), dtype=torch.float32)
    a = torch.as_tensor(rng.uniform(-2, 2, size=(64, 1)), dtype=torch.float32)
    with torch.no_grad():
        before = trainer.method.reward(s, a, s).clone()
    df = trainer.run()
    assert len(df) == 2 and df["step"].iloc[-1] == 400
    with torch.no_grad():
        assert torch.equal(trainer.method.reward(s, a, s), before)


def test_tabular_geometric_default_one_critic_sticks_two_min_critics_fix_it() -> None:
    """Under the default (geometric) trajectories, over 200 seeds 7 single critics end on a wrong
    action (README); seeds 49 and 62 are two of them, and two critics combined by min fix both."""
    expert = 74.6269
    one = run_tabular(TabularConfig(optimism="mean-std"), 1, [49, 62])
    two = run_tabular(TabularConfig(optimism="min"), 2, [49, 62])
    last = one["iteration"].max()
    assert (one[one["iteration"] == last]["det_return"] < 0.99 * expert).all()
    assert (two[two["iteration"] == last]["det_return"] >= 0.99 * expert).all()
