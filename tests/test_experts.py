"""Expert data: the on-disk format, importers (npz, Minari, the paper's), quality gates, and
`soar collect-experts` on a tiny budget. Every file here is synthetic, made in tmp dirs from
short real rollouts whose (s_t, a_t, s_{t+1}) pairs are known."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import ROOT
from typer.testing import CliRunner

import soar_core.demos.collect as collect
from soar_cli.app import app
from soar_core.data.envs import make_env
from soar_core.data.experts import (
    ExpertData,
    expert_warnings,
    load_expert,
    meta_warnings,
    read_meta,
    save_expert,
)
from soar_core.demos.importers import import_expert
from soar_core.errors import SoarError
from soar_core.learn.rollout import run_episodes

runner = CliRunner()
PENDULUM, HOPPER = "Pendulum-v1", "Hopper-v5"
META_FIELDS = ("env", "episodes", "obs_dim", "act_dim", "expert_return", "expert_return_source",
               "expert_stochastic_return", "random_return", "random_return_std",
               "random_episodes", "seed", "versions", "source")


def soar(*args: str):
    return runner.invoke(app, list(args))


def assert_one_line_error(res, *needles: str) -> None:
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    for n in needles:
        assert n in res.output, res.output


def rollout(env_id: str, episodes: int, horizon: int, scale: float = 1.0, seed: int = 0):
    """Short real episodes with random actions: the true aligned pairs."""
    envs = [make_env(env_id) for _ in range(episodes)]
    rng = np.random.default_rng(seed)
    low, high = envs[0].action_space.low, envs[0].action_space.high

    def policy(obs):
        return scale * rng.uniform(low, high, size=(len(obs), len(low)))

    return run_episodes(envs, policy, list(range(seed, seed + episodes)), horizon)


def as_data(ep, **meta) -> ExpertData:
    return ExpertData(ep.observations, ep.actions, ep.next_observations, ep.rewards,
                      ep.terminated, ep.episode_lengths, dict(meta))


@pytest.fixture
def fast_random(monkeypatch):
    """The random-policy return is measured for real in the CLI tests; stubbed elsewhere."""
    monkeypatch.setattr(collect, "random_return", lambda env_id, episodes=100, seed=0: (-5.0, 1.0))


@pytest.fixture(scope="module")
def pendulum_eps():
    return rollout(PENDULUM, 3, 40)


# --------------------------------------------------------------------------- soar's npz
def test_npz_round_trip_and_validation(tmp_path, pendulum_eps):
    data = as_data(pendulum_eps, expert_return=1.0, random_return=0.0)
    save_expert(data, PENDULUM, tmp_path)
    back = load_expert(PENDULUM, tmp_path, 3, 1)
    for k in ("observations", "actions", "next_observations", "rewards", "terminated",
              "episode_lengths"):
        np.testing.assert_array_equal(getattr(back, k), getattr(data, k))
    assert back.meta["episodes"] == 3 and back.meta["obs_dim"] == 3
    np.testing.assert_allclose(back.episode_returns(), pendulum_eps.returns, rtol=1e-5)
    assert back.first(2).steps == 80

    # a hand-made float64 file with a hand-written meta.json loads the same
    d = tmp_path / "hand" / PENDULUM
    d.mkdir(parents=True)
    np.savez(d / "demos.npz", **{k: np.asarray(getattr(data, k), np.float64)
                                 if k != "terminated" else data.terminated
                                 for k in ("observations", "actions", "next_observations",
                                           "rewards", "terminated", "episode_lengths")})
    (d / "meta.json").write_text(json.dumps({"expert_return": 1.0, "random_return": 0.0}))
    assert load_expert(PENDULUM, tmp_path / "hand", 3, 1).observations.dtype == np.float32

    # misaligned pairs and a dataset holding fewer episodes than its metadata says
    bad = as_data(pendulum_eps)
    bad.next_observations = np.roll(bad.next_observations, 1, axis=0)
    save_expert(bad, PENDULUM, tmp_path / "shifted")
    with pytest.raises(SoarError, match="misaligned"):
        load_expert(PENDULUM, tmp_path / "shifted")
    meta = json.loads((tmp_path / PENDULUM / "meta.json").read_text())
    (tmp_path / PENDULUM / "meta.json").write_text(json.dumps(dict(meta, episodes=64)))
    with pytest.raises(SoarError, match="truncated"):
        load_expert(PENDULUM, tmp_path)


def test_meta_warnings(tmp_path):
    assert meta_warnings({"env": "E", "expert_return": 10.0, "random_return": 1.0}) == []
    w = meta_warnings({"env": "E", "expert_return": -10.0, "random_return": 1.0})
    assert len(w) == 1 and "below the random policy" in w[0]
    assert any("unknown" in x for x in meta_warnings({"env": "E", "expert_return": None,
                                                       "random_return": 1.0}))
    assert expert_warnings(PENDULUM, tmp_path) == []  # no data: nothing to warn about
    ok = {"env": "E", "expert_return": 10.0, "random_return": 1.0, "horizon": 1000,
          "episodes": 64}
    assert meta_warnings({**ok, "min_episode_length": 1000, "episodes_full_length": 64}) == []
    (w,) = meta_warnings({**ok, "min_episode_length": 412, "episodes_full_length": 61})
    assert "only 61 of 64 demonstrations run the full 1000 steps (the shortest 412)" in w


# ---------------------------------------------------------------------- plain npz import
def test_import_plain_npz_variants(tmp_path, pendulum_eps, fast_random):
    ep = pendulum_eps
    E, T = 3, 40
    flat = {"observations": ep.observations, "actions": ep.actions,
            "next_observations": ep.next_observations, "rewards": ep.rewards}
    obs3 = ep.observations.reshape(E, T, 3)
    final = ep.next_observations.reshape(E, T, 3)[:, -1:]
    variants = {
        "lengths": dict(flat, episode_lengths=ep.episode_lengths),
        "starts": dict(flat, episode_starts=np.arange(E * T) % T == 0),
        "breaks": flat,  # episodes told apart where next_observations[t] != observations[t+1]
        "per_episode": {"observations": np.concatenate([obs3, final], 1),
                        "actions": ep.actions.reshape(E, T, 1),
                        "rewards": ep.rewards.reshape(E, T)},
    }
    for name, arrays in variants.items():
        np.savez(tmp_path / f"{name}.npz", **arrays)
        data, warns = import_expert([tmp_path / f"{name}.npz"], PENDULUM, tmp_path / name)
        assert warns == [], name
        np.testing.assert_array_equal(data.observations, ep.observations, err_msg=name)
        np.testing.assert_array_equal(data.actions, ep.actions, err_msg=name)
        np.testing.assert_array_equal(data.next_observations, ep.next_observations, err_msg=name)
        assert list(data.episode_lengths) == [T] * E, name
        meta = read_meta(PENDULUM, tmp_path / name)
        assert meta["expert_return_source"] == "rewards"
        assert meta["expert_return"] == pytest.approx(ep.returns.mean(), rel=1e-5)
        assert meta["random_return"] == -5.0 and meta["import_format"] == "npz"
        load_expert(PENDULUM, tmp_path / name, 3, 1)
    # without next_observations the last step of each episode (successor unknown) is dropped
    np.savez(tmp_path / "nonext.npz", observations=ep.observations, actions=ep.actions,
             episode_lengths=ep.episode_lengths)
    data, _ = import_expert([tmp_path / "nonext.npz"], PENDULUM, tmp_path / "nonext",
                            expert_return=-100.0)
    keep = np.arange(E * T) % T != T - 1
    np.testing.assert_array_equal(data.observations, ep.observations[keep])
    np.testing.assert_array_equal(data.next_observations, ep.next_observations[keep])
    assert data.meta["expert_return_source"] == "argument" and data.meta["expert_return"] == -100
    assert np.isnan(data.rewards).all() and data.meta["rewards_source"] == "unknown"
    # a soar dataset folder imports with its own metadata
    save_expert(as_data(ep, expert_return=-7.0, expert_stochastic_return=-8.0), PENDULUM,
                tmp_path / "soar")
    data, _ = import_expert([tmp_path / "soar" / PENDULUM], PENDULUM, tmp_path / "again")
    assert data.meta["expert_return"] == -7.0 and data.meta["expert_return_source"] == "file"
    assert data.meta["expert_stochastic_return"] == -8.0


# ------------------------------------------------------------------------- paper format
def write_paper(folder: Path, ep, T: int) -> None:
    """The paper's layout: states[t] = s_{t+1} (s_0 not stored), actions[t] = a_t."""
    E = len(ep.episode_lengths)
    assert (ep.episode_lengths == T).all()
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(torch.from_numpy(ep.next_observations.reshape(E, T, -1)), folder / "states.pt")
    torch.save(torch.from_numpy(ep.actions.reshape(E, T, -1)), folder / "actions.pt")


def test_paper_format_alignment_against_true_pairs(tmp_path, pendulum_eps, fast_random):
    ep, E, T = pendulum_eps, 3, 40
    write_paper(tmp_path / "paper", ep, T)
    data, _ = import_expert([tmp_path / "paper"], PENDULUM, tmp_path / "out",
                            expert_return=-150.0)
    later = np.arange(E * T) % T != 0  # t >= 1: s_0 is not stored, so (s_0, a_0) is dropped
    np.testing.assert_array_equal(data.observations, ep.observations[later])
    np.testing.assert_array_equal(data.actions, ep.actions[later])
    np.testing.assert_array_equal(data.next_observations, ep.next_observations[later])
    assert list(data.episode_lengths) == [T - 1] * E
    loaded = load_expert(PENDULUM, tmp_path / "out", 3, 1)
    for k in META_FIELDS:
        assert k in loaded.meta, k
    assert loaded.meta["expert_return_source"] == "argument"
    assert "import_alignment" in loaded.meta
    # the two files given separately, in either order, give the same pairs
    files = [tmp_path / "paper" / "actions.pt", tmp_path / "paper" / "states.pt"]
    again, _ = import_expert(files, PENDULUM, tmp_path / "out2")
    np.testing.assert_array_equal(again.observations, data.observations)
    np.testing.assert_array_equal(again.actions, data.actions)
    assert again.meta["expert_return_source"] == "unknown" and again.meta["expert_return"] is None


def test_paper_format_on_hopper_recomputes_rewards_by_replay(tmp_path, fast_random):
    T = 25
    ep = rollout(HOPPER, 2, T, scale=0.2)
    assert (ep.episode_lengths == T).all() and not ep.terminated.any()
    write_paper(tmp_path / "paper", ep, T)
    data, warns = import_expert([tmp_path / "paper"], HOPPER, tmp_path / "out")
    assert warns == []
    later = np.arange(2 * T) % T != 0
    np.testing.assert_array_equal(data.actions, ep.actions[later])
    m = data.meta
    assert m["expert_return_source"] == "replay" and m["rewards_source"] == "replay"
    assert m["replay_close_fraction"] > 0.9 and m["replay_median_error"] < 1e-3
    np.testing.assert_allclose(data.rewards, ep.rewards[later], atol=1e-3)
    # r_0 comes from the noiseless reset state: close to, not exactly, the true return
    assert m["expert_return"] == pytest.approx(ep.returns.mean(), abs=0.05)
    # actions shifted by one step (the classic off-by-one) no longer replay
    shifted = tmp_path / "shifted"
    write_paper(shifted, ep, T)
    acts = torch.load(shifted / "actions.pt")
    torch.save(torch.roll(acts, 1, dims=1), shifted / "actions.pt")
    data, warns = import_expert([shifted], HOPPER, tmp_path / "out_shifted")
    assert any("do not replay" in w for w in warns)
    assert data.meta["expert_return_source"] == "unknown"


# ------------------------------------------------------------------------------ Minari
def test_minari_round_trip(tmp_path, pendulum_eps, fast_random):
    pytest.importorskip("minari")
    from soar_core.demos.importers import export_minari

    ret = float(pendulum_eps.returns.mean())
    data = as_data(pendulum_eps, env=PENDULUM, expert_return=ret, expert_return_source="rollouts",
                   expert_stochastic_return=-10.0, random_return=-5.0)
    target = export_minari(data, PENDULUM, tmp_path / "minari")
    assert (target / "data" / "metadata.json").is_file()
    meta = json.loads((target / "data" / "metadata.json").read_text())
    assert meta["ref_max_score"] == pytest.approx(ret) and meta["ref_min_score"] == -5.0
    with pytest.raises(SoarError, match="already exists"):
        export_minari(data, PENDULUM, tmp_path / "minari")
    back, warns = import_expert([target], PENDULUM, tmp_path / "out")
    assert warns == []
    for k in ("observations", "actions", "next_observations", "rewards", "terminated",
              "episode_lengths"):
        np.testing.assert_array_equal(getattr(back, k), getattr(data, k), err_msg=k)
    assert back.meta["expert_return"] == ret and back.meta["expert_return_source"] == "file"
    assert back.meta["expert_stochastic_return"] == -10.0
    assert back.meta["minari_env"] == PENDULUM


# ------------------------------------------------------------------ CLI quality gates
@pytest.fixture
def broken_dirs(tmp_path, pendulum_eps):
    ep = pendulum_eps
    good = as_data(ep, expert_return=-100.0, random_return=-1200.0)
    save_expert(good, PENDULUM, tmp_path / "truncated")
    f = tmp_path / "truncated" / PENDULUM / "demos.npz"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    nan = as_data(ep, expert_return=-100.0, random_return=-1200.0)
    nan.observations = nan.observations.copy()
    nan.observations[5, 1] = np.nan
    save_expert(nan, PENDULUM, tmp_path / "nan")
    wide = as_data(ep)
    wide.observations = np.concatenate([ep.observations, ep.observations[:, :1]], 1)
    wide.next_observations = np.concatenate([ep.next_observations, ep.next_observations[:, :1]], 1)
    save_expert(wide, PENDULUM, tmp_path / "shape")
    return tmp_path


@pytest.mark.parametrize("case,needle", [("truncated", "corrupt or truncated"),
                                         ("nan", "NaN"), ("shape", "size 4")])
def test_run_refuses_bad_expert_data(broken_dirs, case, needle, tmp_path):
    res = soar("run", "--algos", "ml-irl", "--envs", PENDULUM, "--steps", "200", "--backend",
               "debug", "--expert-dir", str(broken_dirs / case), "--out", str(tmp_path / "res"))
    assert_one_line_error(res, needle)
    assert not list((tmp_path / "res").glob("*/curve.parquet"))


def test_import_refuses_bad_files(tmp_path, pendulum_eps):
    ep = pendulum_eps
    np.savez(tmp_path / "good.npz", observations=ep.observations, actions=ep.actions,
             next_observations=ep.next_observations, episode_lengths=ep.episode_lengths)
    raw = (tmp_path / "good.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    res = soar("collect-experts", "--import", str(tmp_path / "cut.npz"), "--env", PENDULUM,
               "--out", str(tmp_path / "out"))
    assert_one_line_error(res, "corrupt or truncated")
    # Hopper's observation has 11 entries, Pendulum's 3
    res = soar("collect-experts", "--import", str(tmp_path / "good.npz"), "--env", HOPPER,
               "--out", str(tmp_path / "out"))
    assert_one_line_error(res, "size 3", "11")
    bad = ep.actions.copy()
    bad[3] = np.inf
    np.savez(tmp_path / "nan.npz", observations=ep.observations, actions=bad,
             next_observations=ep.next_observations, episode_lengths=ep.episode_lengths)
    res = soar("collect-experts", "--import", str(tmp_path / "nan.npz"), "--env", PENDULUM,
               "--out", str(tmp_path / "out"))
    assert_one_line_error(res, "NaN")
    (tmp_path / "paper").mkdir()
    (tmp_path / "paper" / "states.pt").write_bytes(b"not a tensor")
    (tmp_path / "paper" / "actions.pt").write_bytes(b"not a tensor")
    res = soar("collect-experts", "--import", str(tmp_path / "paper"), "--env", PENDULUM,
               "--out", str(tmp_path / "out"))
    assert_one_line_error(res, "states.pt")
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------ collect-experts
def test_collect_experts_tiny_budget_and_overwrite(tmp_path):
    out = tmp_path / "experts"
    # 2200: past the 2000 random warm-up steps (a budget inside them is refused, issue 24)
    res = soar("collect-experts", "--envs", PENDULUM, "--steps", "2200", "--episodes", "2",
               "--out", str(out), "--backend", "debug")
    assert res.exit_code == 0, res.output
    assert "iteration 3/3" in res.output  # progress: iterations, step, latest return
    data = load_expert(PENDULUM, out, 3, 1)
    assert data.episodes == 2 and data.steps == 400
    m = data.meta
    for k in META_FIELDS + ("expert_return_std", "expert_stochastic_return_std", "train_steps"):
        assert k in m, k
    assert m["expert_return_source"] == "rollouts" and m["train_steps"] == 2200
    assert m["random_episodes"] >= 100 and -2000 < m["random_return"] < -800
    assert m["expert_return"] == pytest.approx(data.episode_returns().mean(), rel=1e-4)
    assert (out / PENDULUM / "training" / "final.pt").is_file()
    # refuses to overwrite without --force; a different config in the training dir is refused
    res = soar("collect-experts", "--envs", PENDULUM, "--steps", "2200", "--out", str(out))
    assert_one_line_error(res, "already exists", "--force")
    res = soar("collect-experts", "--envs", PENDULUM, "--steps", "3000", "--out", str(out),
               "--force")
    assert_one_line_error(res, "another configuration", "steps 2200 there, 3000 now")
    res = soar("collect-experts", "--envs", PENDULUM, "--backend", "nope", "--out", str(out))
    assert res.exit_code == 2
    res = soar("list", "--json", "--expert-dir", str(out))
    entry = json.loads(res.output)["experts"][0]
    assert entry["env"] == PENDULUM and entry["episodes"] == 2
    assert entry["expert_return_source"] == "rollouts" and entry["bytes"] > 0
    res = soar("list", "--expert-dir", str(out))
    assert res.exit_code == 0 and "rollouts" in res.output


def test_collect_resumes_from_checkpoint(tmp_path, fast_random):
    loop = {"checkpoint_every": 1, "iteration_steps": 300, "start_steps": 200, "update_after": 200}

    class Stop(collect.Progress):
        def __init__(self, stop_at=None):
            self.starts, self.stop_at = [], stop_at

        def training(self, env_id, iterations, done, steps):
            self.starts.append((done, iterations))

        def iteration(self, row):
            if row["iteration"] == self.stop_at:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        collect.collect_expert(PENDULUM, 600, 1, root=tmp_path, progress=Stop(1), loop=loop)
    assert (tmp_path / PENDULUM / "training" / "checkpoint.pt").is_file()
    status = soar("status", str(tmp_path / PENDULUM))  # `soar status` sees expert trainings
    assert "training" in status.output and "pending" in status.output, status.output
    p = Stop()
    data = collect.collect_expert(PENDULUM, 600, 1, root=tmp_path, progress=p, loop=loop)
    assert p.starts == [(1, 2)]  # resumed after the first of two iterations
    assert data.meta["train_steps"] == 600
    assert not (tmp_path / PENDULUM / "training" / "checkpoint.pt").exists()
    assert "done 1 / running 0" in soar("status", str(tmp_path / PENDULUM)).output
    assert collect.expert_steps(HOPPER) == 1_000_000
    assert collect.expert_steps("Walker2d-v5") == 3_000_000


def test_a_carry_continues_a_training_without_its_buffer(tmp_path, fast_random):
    """The committed carry (checkpoint less buffer) resumes a training whose folder is gone:
    the same rows, the buffer refilled by the policy, the restart named in the metadata."""
    import shutil

    from soar_core.train.loop import Trainer

    loop = {"checkpoint_every": 1, "iteration_steps": 300, "start_steps": 200, "update_after": 200}

    class Stop(collect.Progress):
        def __init__(self, stop_at=None):
            self.starts, self.stop_at, self.phases = [], stop_at, []

        def training(self, env_id, iterations, done, steps):
            self.starts.append(done)

        def iteration(self, row):
            if row["iteration"] == self.stop_at:
                raise KeyboardInterrupt

        def phase(self, text):
            self.phases.append(text)

    with pytest.raises(KeyboardInterrupt):
        collect.collect_expert(PENDULUM, 900, 1, root=tmp_path, progress=Stop(1), loop=loop)
    work, carry = tmp_path / PENDULUM / "training", tmp_path / PENDULUM / "carry.pt"
    full = torch.load(work / "checkpoint.pt", weights_only=True)
    state = torch.load(carry, weights_only=True)
    assert state["buffer"] is None and len(full["buffer"]["obs"]) == 300
    assert state["rows"] == full["rows"] and carry.stat().st_size < (work / "checkpoint.pt").stat().st_size
    info = json.loads((tmp_path / PENDULUM / "carry.json").read_text())  # read without torch
    assert info["step"] == 300 and info["run_id"] == state["run_id"] and info["wall_time_s"] > 0
    listed = json.loads(soar("list", "--json", "--expert-dir", str(tmp_path)).output)
    assert {e["id"]: e["carry"] for e in listed["environment_info"]}[PENDULUM]["step"] == 300
    shutil.rmtree(work)  # another machine: only the committed files

    # after the carry every step acts with the policy, none uniform-random, none updates yet
    cfg = collect.expert_config(PENDULUM, 900, 0, loop)
    shutil.copyfile(carry, tmp_path / "checkpoint.pt")
    trainer, calls = Trainer(cfg, tmp_path), []
    trainer.act = lambda obs, deterministic: calls.append(obs) or trainer.sac.act(obs, deterministic)
    trainer.policy_phase(150, 1)
    assert len(calls) == 150 and trainer.buffer.size == 150 and trainer.buffer_dropped_at == [300]

    p = Stop()
    data = collect.collect_expert(PENDULUM, 900, 1, root=tmp_path, progress=p, loop=loop)
    assert p.starts == [1] and any("without a replay buffer" in t for t in p.phases)
    assert data.meta["train_steps"] == 900 and data.meta["train_buffer_restarts"] == [300]
    assert not carry.exists() and not carry.with_suffix(".json").exists()  # done its work

    # a carry of another configuration (here: other --steps) is not used (said): a fresh start
    (tmp_path / "other" / PENDULUM).mkdir(parents=True)
    torch.save(state, tmp_path / "other" / PENDULUM / "carry.pt")
    p = Stop()
    again = collect.collect_expert(PENDULUM, 600, 1, root=tmp_path / "other", progress=p,
                                   loop=loop)
    assert again.meta["train_buffer_restarts"] == [] and p.starts == [0]
    assert any("another configuration" in t for t in p.phases)


def test_collect_from_checkpoint_stops_early_and_says_so(tmp_path, fast_random):
    loop = {"checkpoint_every": 1, "iteration_steps": 300, "start_steps": 200, "update_after": 200}

    class StopAtFirst(collect.Progress):
        def iteration(self, row):
            raise KeyboardInterrupt

    with pytest.raises(SoarError, match="no training checkpoint"):
        collect.collect_expert(PENDULUM, 900, 1, root=tmp_path, loop=loop, from_checkpoint=True)
    with pytest.raises(KeyboardInterrupt):
        collect.collect_expert(PENDULUM, 900, 1, root=tmp_path, progress=StopAtFirst(), loop=loop)
    data = collect.collect_expert(PENDULUM, 900, 2, root=tmp_path, loop=loop, from_checkpoint=True)
    assert data.meta["train_steps"] == 300 and data.meta["train_steps_planned"] == 900
    assert data.episodes == 2
    # the unfinished training is left as it was, so it can still be resumed
    assert (tmp_path / PENDULUM / "training" / "checkpoint.pt").is_file()


def test_collect_until_stops_at_the_gate_untouched_and_resumable(tmp_path, fast_random) -> None:
    import pandas as pd

    loop = {"checkpoint_every": 1, "iteration_steps": 300, "start_steps": 200, "update_after": 200}
    plain = collect.collect_expert(PENDULUM, 900, 2, root=tmp_path / "plain", loop=loop)
    assert plain.meta["train_until"] is None
    gated = collect.collect_expert(PENDULUM, 900, 2, root=tmp_path / "gated", loop=loop,
                                   until=-1e9)  # any demonstrations pass
    assert gated.meta["train_steps"] == 300 and gated.meta["train_until"] == -1e9
    work = tmp_path / "gated" / PENDULUM / "training"
    assert (work / "checkpoint.pt").is_file() and not (work / "final.pt").exists()
    assert "pending" in soar("status", str(tmp_path / "gated" / PENDULUM)).output
    resumed = collect.collect_expert(PENDULUM, 900, 2, root=tmp_path / "gated", loop=loop,
                                     force=True)
    assert resumed.meta["train_steps"] == 900 and resumed.meta["train_until"] is None
    # the gate's rollouts drew nothing from the training's random streams: the same curve
    cols = ["step", "det_return", "sto_return", "critic_loss"]
    a = pd.read_parquet(tmp_path / "plain" / PENDULUM / "training" / "curve.parquet")[cols]
    b = pd.read_parquet(work / "curve.parquet")[cols]
    pd.testing.assert_frame_equal(a, b)
    np.testing.assert_array_equal(plain.actions, resumed.actions)


def test_collect_until_is_refused_where_it_cannot_apply(tmp_path) -> None:
    res = soar("collect-experts", "--envs", PENDULUM, "--until", "100", "--from-checkpoint",
               "--out", str(tmp_path))
    assert res.exit_code == 2 and "--until stops a local training at a gate" in res.output
    res = soar("collect-experts", "--envs", PENDULUM, "--until", "nan", "--out", str(tmp_path))
    assert res.exit_code == 2 and "--until must be a finite number" in res.output


def test_new_datasets_are_compact_and_load_back_the_same(tmp_path) -> None:
    """Rollouts chain (s_{t+1} is the next step's s_t), so soar stores each episode's last
    next observation instead of all of them; the loader rebuilds them exactly."""
    from soar_core.data.experts import ExpertData, load_expert, save_expert

    ep = rollout(PENDULUM, 3, 40, seed=5)
    data = ExpertData(ep.observations, ep.actions, ep.next_observations, ep.rewards,
                      ep.terminated, ep.episode_lengths, {"expert_return": -100.0})
    save_expert(data, PENDULUM, tmp_path)
    with np.load(tmp_path / PENDULUM / "demos.npz") as z:
        assert "next_observations" not in z.files and z["final_observations"].shape == (3, 3)
    back = load_expert(PENDULUM, tmp_path, 3, 1)
    for k in ("observations", "actions", "next_observations", "rewards", "terminated"):
        assert np.array_equal(getattr(back, k), getattr(data, k)), k
    broken = ExpertData(ep.observations, ep.actions, ep.next_observations + 1e-3, ep.rewards,
                        ep.terminated, ep.episode_lengths, {})
    save_expert(broken, PENDULUM, tmp_path / "b")  # pairs that do not chain are kept whole
    with np.load(tmp_path / "b" / PENDULUM / "demos.npz") as z:
        assert "next_observations" in z.files


# ----------------------------------------------------------------- the shipped datasets
# What a shipped paper-env dataset must reach (deterministic return over its episodes); the
# paper's experts: Hopper 3500.9, Walker2d 5580.4, Ant 4061.4, HalfCheetah 13030.4, Humanoid 5237.5
SHIP_GATES = {"Hopper-v5": 3000.0, "Walker2d-v5": 4500.0, "Ant-v5": 3500.0,
              "HalfCheetah-v5": 9000.0, "Humanoid-v5": 4500.0}
SHIPPED = sorted(p.parent.name for p in (ROOT / "expert_data").glob("*/demos.npz"))


@pytest.mark.parametrize("env", SHIPPED)
def test_every_shipped_dataset_loads_and_passes_its_gate(env) -> None:
    data = load_expert(env, ROOT / "expert_data")
    meta = data.meta
    assert set(META_FIELDS) <= set(meta), sorted(set(META_FIELDS) - set(meta))
    assert data.episodes >= 16 and meta["episodes"] == data.episodes
    assert meta["expert_return"] > meta["random_return"]
    assert np.isclose(data.returns.mean(), meta["expert_return"], rtol=1e-4)
    if env in SHIP_GATES:
        assert meta["expert_return"] >= SHIP_GATES[env]
        assert (data.episode_lengths == 1000).all()  # no shipped demonstration falls
        assert data.observations.dtype == np.float32  # stored compactly


def test_a_dry_run_over_the_shipped_paper_envs_finds_their_data(tmp_path) -> None:
    assert set(SHIP_GATES) <= set(SHIPPED)  # all five paper envs ship an expert
    paper = [e for e in SHIPPED if e in SHIP_GATES]
    res = soar("run", "--algos", "rkl,rkl+soar", "--envs", ",".join(paper), "--seeds", "10",
               "--dry-run", "--out", str(tmp_path))
    assert res.exit_code == 0 and "missing" not in res.output, res.output
    assert f"{len(paper) * 20} jobs" in res.output
    listed = json.loads(soar("list", "--json").output)["experts"]
    assert {e["env"] for e in listed} >= set(paper) and not any(e["problem"] for e in listed)


def test_collect_experts_alone_trains_the_missing_paper_experts_in_order(tmp_path,
                                                                        monkeypatch) -> None:
    trained: list[tuple[str, int]] = []

    def fake_collect(env, steps, *args, **kwargs):
        trained.append((env, steps))
        raise SoarError(f"stop after planning {env}")  # no training in a test

    monkeypatch.setattr(collect, "collect_expert", fake_collect)
    (tmp_path / "Hopper-v5").mkdir()
    (tmp_path / "Hopper-v5" / "demos.npz").write_bytes(b"")  # present: not retrained
    res = soar("collect-experts", "--out", str(tmp_path))
    assert res.exit_code == 1 and trained == [("Walker2d-v5", None)], res.output
    assert "training the paper's missing experts one after the other: Walker2d-v5 (3,000,000 " \
           "steps), Ant-v5" in " ".join(res.output.split())
    assert "Hopper-v5 (" not in res.output and "roughly 21 h" in res.output, res.output
    # a committed carry of this configuration shortens the plan; another one's does not
    for env, run_id in (("Walker2d-v5", collect.expert_config("Walker2d-v5").run_id()),
                        ("Ant-v5", "another-config")):
        (tmp_path / env).mkdir()
        (tmp_path / env / "carry.json").write_text(json.dumps({"run_id": run_id,
                                                               "step": 1_000_000}))
    res = soar("collect-experts", "--out", str(tmp_path))
    text = " ".join(res.output.split())
    assert "Walker2d-v5 (3,000,000 steps, 1,000,000 carried), Ant-v5 (3,000,000 steps)" in text
    assert "roughly 20 h" in text, text
    trained.clear()
    for env in ("Walker2d-v5", "Ant-v5", "HalfCheetah-v5", "Humanoid-v5"):
        (tmp_path / env).mkdir(exist_ok=True)
        (tmp_path / env / "demos.npz").write_bytes(b"")
    res = soar("collect-experts", "--out", str(tmp_path))
    assert res.exit_code == 0 and "every paper expert is in" in res.output
    assert not trained
