"""soar's remedies for the honest slow start (algorithms.md section 8; issue 23), each a `--set`
key that is off by default: absorbing states (`loop.absorbing`), reward centring
(`method.reward_center`) and a zero-initialised reward output layer (`method.reward_zero_init`).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import tiny

from soar_core.config import RunConfig
from soar_core.learn import absorbing
from soar_core.learn.buffer import ReplayBuffer
from soar_core.learn.rewards import ml_irl_loss
from soar_core.runs.overrides import apply
from soar_core.train.agents import evaluate, load_agent, rebuild
from soar_core.train.loop import Trainer, train


def hopper(**loop) -> RunConfig:
    """A tiny Hopper-v5 ML-IRL run (Hopper terminates when it falls; Pendulum never does)."""
    return tiny("ml-irl", env="Hopper-v5", steps=600, **{"horizon": 1000, **loop})


def test_every_remedy_is_off_by_default_and_id_neutral() -> None:
    cfg = tiny("ml-irl")
    assert cfg.loop.absorbing is False
    assert cfg.method["reward_center"] is False and cfg.method["reward_zero_init"] is False
    off = apply(cfg, {"loop.absorbing": "false", "method.reward_center": "false",
                      "method.reward_zero_init": "false"})
    assert off.run_id() == cfg.run_id()
    for key in ("loop.absorbing", "method.reward_center", "method.reward_zero_init"):
        assert apply(cfg, {key: "true"}).run_id() != cfg.run_id(), key


def test_off_the_critic_batch_is_bitwise_todays() -> None:
    """With every remedy off a critic minibatch is the buffer's transitions (no flag feature,
    done where the env terminated) labelled with r_theta itself: nothing is shifted or added."""
    t = Trainer(hopper(start_steps=10**6, update_after=10**6))
    t.policy_phase(300)
    assert t.buffer.obs.shape[1] == 11 and t.buffer.size == 300  # no flag, no extra rows
    assert t.buffer.done[:300].sum() >= 1  # random Hopper falls within 300 steps
    idx = t.buffer.sample_index(np.random.default_rng(0), 2, 64)
    batch = t.method.critic_batch(t.buffer, idx)
    raw = t.buffer.gather(idx)
    with torch.no_grad():
        expected = t.method.r(raw.obs, raw.act, raw.next_obs)
    assert torch.equal(batch.rew, expected)
    assert torch.equal(batch.done, raw.done) and torch.equal(batch.next_obs, raw.next_obs)


def test_zero_initialised_reward_is_zero_everywhere_at_step_0_then_learns() -> None:
    cfg = apply(hopper(), {"method.reward_zero_init": "true"})
    t = Trainer(cfg)
    x = torch.randn(500, 11) * 5
    assert torch.count_nonzero(t.method.r(x, x, x)) == 0
    assert torch.count_nonzero(t.method.r(*t.method.expert)) == 0
    # the hidden layers are initialised as without the remedy (same draws), only the output is 0
    plain = Trainer(hopper())
    first = dict(t.method.r.net.named_parameters())["net.0.weight"]
    assert torch.equal(first, dict(plain.method.r.net.named_parameters())["net.0.weight"])
    t.end_iteration(0, {})  # one cost update: r is no longer constant
    assert torch.count_nonzero(t.method.r(x, x, x)) > 0


def test_centred_labels_have_mean_zero_over_the_centring_set() -> None:
    """After a reward step, the critics' labels over the states that step used (the iteration's
    agent rollouts and the expert's) average 0; the actor's reward (r itself) is unchanged."""
    cfg = apply(hopper(), {"method.reward_center": "true"})
    t = Trainer(cfg)
    agent = t.episodes(cfg.loop.rollouts, False, t.rng)
    t.method.update(agent)
    diag = t.method.after_update(agent)
    assert "reward_centre" in diag
    # the centring set, through the critics' own path (a buffer holding exactly those states)
    n_a, n_e = agent.steps, len(t.method.expert[0])
    buf = ReplayBuffer(11, 3, n_a + n_e, t.device)
    ex = [x.numpy() for x in t.method.expert]
    for o, a, n in zip(agent.observations, agent.actions, agent.next_observations, strict=True):
        buf.add(o, a, 0.0, n, False)
    for o, a, n in zip(*ex, strict=True):
        buf.add(o, a, 0.0, n, False)
    labels = t.method.critic_batch(buf, np.arange(n_a + n_e)[None]).rew
    assert abs(labels.mean().item()) < 1e-5
    with torch.no_grad():
        r = t.method.r(*(torch.as_tensor(x) for x in (buf.obs, buf.act, buf.next_obs)))
    assert abs(r.mean().item()) > 1e-3  # r itself is not centred: the shift is the remedy's
    assert torch.allclose(labels, r - t.method.centre)


def test_an_absorbing_transition_is_stored_and_bootstrapped() -> None:
    """A fall (termination, not a time limit) is stored as (s, a, s_a) and the loop (s_a, a_a,
    s_a), both with done 0, so the critic target bootstraps through s_a; r scores s_a."""
    cfg = apply(hopper(start_steps=10**6, update_after=10**6), {"loop.absorbing": "true"})
    t = Trainer(cfg)
    t.policy_phase(300)
    b, n = t.buffer, t.buffer.size
    s_a = absorbing.absorbing_state(11)
    loops = np.flatnonzero((b.obs[:n] == s_a).all(1))
    assert len(loops) >= 1 and n == 300 + len(loops)  # one loop row per fall
    assert b.obs.shape[1] == 12 and (b.obs[:n, -1][~np.isin(np.arange(n), loops)] == 0).all()
    assert b.done[:n].sum() == 0  # nothing cuts the return
    for i in loops:
        assert (b.next_obs[i - 1] == s_a).all()  # the fall leads to s_a
        assert (b.next_obs[i] == s_a).all() and (b.act[i] == 0).all()  # s_a loops under a_a
        assert b.env_rew[i] == 0.0
    # the critic target of the loop row: r(s_a) + gamma * (min Q'(s_a, a') - alpha log pi)
    batch = t.method.critic_batch(b, loops[None])
    with torch.no_grad():
        r_sa = t.method.r(*(torch.as_tensor(s_a)[None],) * 3)
    assert torch.allclose(batch.rew, r_sa.expand_as(batch.rew))
    assert (batch.done == 0).all()
    # without the remedy the same seed's falls are done = 1 (the paper's cut)
    plain = Trainer(hopper(start_steps=10**6, update_after=10**6))
    plain.policy_phase(300)
    assert plain.buffer.done[:300].sum() == len(loops)


def test_absorbing_pads_falls_to_the_horizon_for_the_reward_step() -> None:
    t = Trainer(apply(hopper(), {"loop.absorbing": "true"}))
    agent = t.episodes(2, False, t.rng)
    assert agent.terminated[np.cumsum(agent.episode_lengths) - 1].all()  # untrained: it falls
    padded = absorbing.pad(agent, 1000)
    assert (padded.episode_lengths == 1000).all()
    s_a = absorbing.absorbing_state(11)
    for sl, n in zip(padded.episode_slices(), agent.episode_lengths, strict=True):
        nxt = padded.next_observations[sl]
        assert (nxt[n - 1] == s_a).all() and (nxt[n:] == s_a).all()
        assert (nxt[: n - 1, -1] == 0).all()
    # the expert's demonstrations end by time limit: flagged, not padded (s_a only on our side)
    expert_s = t.method.expert[2]
    assert expert_s.shape[1] == 12 and (expert_s[:, -1] == 0).all()
    # so the ML-IRL loss sees T states per trajectory on both sides
    r = torch.as_tensor(padded.next_observations[:, 0])
    assert ml_irl_loss(r, r, 1000).item() == pytest.approx(0.0, abs=1e-6)


def test_absorbing_run_trains_resumes_and_evaluates(tmp_path) -> None:
    cfg = apply(hopper(iteration_steps=200, start_steps=100, update_after=100),
                {"loop.absorbing": "true", "method.reward_center": "true",
                 "method.reward_zero_init": "true"})
    cfg.steps = 400
    run = tmp_path / "run"
    run.mkdir()
    whole = train(cfg, None)
    t = Trainer(cfg, run)
    t.end_iteration(0, t.policy_phase(200, 0))  # checkpoint_every=1: a checkpoint is written
    resumed = Trainer(cfg, run).run()
    assert np.allclose(resumed["det_return"], whole["det_return"])
    assert np.isfinite(whole["reward_centre"]).all()
    agent = rebuild(load_agent(run))
    out = evaluate(agent, 1, True, 0)
    assert np.isfinite(out["mean"]) and np.isfinite(out["learned_mean"])


@pytest.mark.parametrize("algo", ["csil", "sqil", "gail", "bc"])
def test_absorbing_is_refused_where_no_learned_reward_scores_it(algo, tmp_path) -> None:
    from typer.testing import CliRunner

    from soar_cli.app import app

    res = CliRunner().invoke(app, ["run", "--algos", algo, "--envs", "Hopper-v5", "--set",
                                   "loop.absorbing=true", "--dry-run", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "loop.absorbing does not apply" in res.output, res.output
    ok = CliRunner().invoke(app, ["run", "--algos", "rkl,ml-irl-sa,opt-ail", "--envs", "Hopper-v5",
                                  "--set", "loop.absorbing=true", "--dry-run", "--out",
                                  str(tmp_path)])
    assert ok.exit_code == 0, ok.output


@pytest.mark.parametrize("args, needle", [
    (["--algos", "ml-irl", "--critic-reward", "env", "--set", "method.reward_center=true"],
     "its critics train on the env reward"),
    (["--algos", "ml-irl+soar", "--set", "sac.dropout=0.1"], "only the dropout ensemble"),
])
def test_keys_that_change_nothing_for_the_run_are_refused(args, needle, tmp_path) -> None:
    from typer.testing import CliRunner

    from soar_cli.app import app

    res = CliRunner().invoke(app, ["run", *args, "--envs", "Hopper-v5", "--dry-run", "--out",
                                   str(tmp_path)])
    assert res.exit_code == 2 and needle in res.output, res.output
