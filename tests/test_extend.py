"""The README's recipes for extending soar, done exactly as written there (Architecture): a new
method is one file plus one registry line, a new env one table entry. Each is then run through
the CLI end to end (plan, resolve, train, write, report), with and without +soar."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from soar_cli.app import app
from soar_core import api
from soar_core.data.experts import ExpertData, save_expert
from soar_core.hyperparams import ENV_HYPERPARAMS, EnvHyperparams
from soar_core.methods import METHODS

# ---- the one file of a new method (README: "A new method") ------------------------------
TOY_METHOD = '''
"""Toy: a fixed reward, minus the squared distance of s' to the mean expert state (no update)."""
from soar_core.lazy import torch
from soar_core.methods.base import Method


class Toy(Method):
    name = "toy"
    description = "fixed reward: closeness of s' to the mean expert state"
    needs_rollouts = False  # no cost update, so no fresh trajectories

    def __init__(self, ctx, cfg):
        super().__init__(ctx, cfg)
        self.centre = torch.as_tensor(ctx.expert.observations.mean(0), device=ctx.device)

    def reward(self, obs, act, next_obs):
        return -((next_obs - self.centre) ** 2).sum(-1)
'''


# ---- a toy env: a point on a line, pushed by its action (any Box-space Gymnasium env) -------
class Line(gym.Env):
    observation_space = gym.spaces.Box(-10.0, 10.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-2.0, 2.0, 1).astype(np.float32)
        return self.x.copy(), {}

    def step(self, action):
        self.x = np.clip(self.x + 0.1 * np.asarray(action, np.float32), -10, 10).astype(np.float32)
        return self.x.copy(), float(-abs(self.x[0])), False, False, {}


ENV = "SoarToyLine-v0"


@pytest.fixture
def extended(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The toy method and env added as the README says, plus demonstrations of the env's
    obvious expert (step towards 0); returns the expert folder."""
    if ENV not in gym.registry:
        gym.register(ENV, entry_point=Line, max_episode_steps=20)
    file = tmp_path / "toy.py"  # the method's one file (soar_core/methods/toy.py in the tree)
    file.write_text(TOY_METHOD)
    spec = importlib.util.spec_from_file_location("toy_method", file)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "toy_method", module)
    spec.loader.exec_module(module)
    # the one registry line (METHODS in soar_core/methods/__init__.py)
    monkeypatch.setitem(METHODS, module.Toy.name, module.Toy)
    # the env's one table entry (ENV_HYPERPARAMS in soar_core/hyperparams.py)
    monkeypatch.setitem(ENV_HYPERPARAMS, ENV, EnvHyperparams(
        steps=200, expert_steps=200, sac={"hidden": (16, 16), "batch_size": 16},
        loop={"iteration_steps": 100, "start_steps": 50, "update_after": 50, "horizon": 20,
              "eval_episodes": 2}))
    env = gym.make(ENV)
    obs, act, nxt, rew, lengths = [], [], [], [], []
    for ep in range(4):
        o, _ = env.reset(seed=ep)
        for _ in range(20):
            a = np.clip(-o, -1, 1).astype(np.float32)
            o2, r, *_ = env.step(a)
            obs.append(o), act.append(a), nxt.append(o2), rew.append(r)
            o = o2
        lengths.append(20)
    data = ExpertData(np.array(obs), np.array(act), np.array(nxt), np.array(rew, np.float32),
                      np.zeros(len(obs), bool), np.array(lengths, np.int64),
                      {"expert_return": float(np.sum(rew) / 4), "random_return": -40.0})
    root = tmp_path / "experts"
    save_expert(data, ENV, root)
    return root


def test_a_new_method_and_env_run_end_to_end(extended: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    listed = runner.invoke(app, ["list", "--json", "--expert-dir", str(extended)])
    assert listed.exit_code == 0, listed.output
    names = json.loads(listed.output)
    assert {"toy", "toy+soar"} <= set(names["algorithms"]) and ENV in names["environments"]

    # the table entry is what a run of the new env starts from (its budget, loop and SAC values)
    cfg = api.configure("toy+soar", ENV, expert_dir=extended)
    assert (cfg.steps, cfg.loop.iteration_steps, cfg.sac.hidden) == (200, 100, (16, 16))
    assert cfg.sac.critics == 4 and cfg.base_algo == "toy"

    out = tmp_path / "results"
    res = runner.invoke(app, ["run", "--algos", "toy,toy+soar", "--envs", ENV, "--seeds", "1",
                              "--experts", "4", "--backend", "debug", "--out", str(out),
                              "--expert-dir", str(extended)])
    assert res.exit_code == 0, res.output
    folders = {p.name.split("__")[1]: p for p in out.iterdir() if p.name.startswith(ENV)}
    assert sorted(folders) == ["toy", "toy+soar"]
    for algo, folder in folders.items():
        curve = pd.read_parquet(folder / "curve.parquet")
        assert curve["step"].tolist() == [100, 200]  # the table entry's budget and iteration
        assert np.isfinite(curve["det_return"]).all()
        cfg = json.loads((folder / "config.json").read_text())
        assert cfg["sac"]["hidden"] == [16, 16] and cfg["loop"]["horizon"] == 20
        assert cfg["sac"]["critics"] == (4 if algo == "toy+soar" else 1)
    # SOAR's ensemble really trained on the toy method's reward: its critics disagree
    soar_curve = pd.read_parquet(folders["toy+soar"] / "curve.parquet")
    assert (soar_curve["q_std"] > 0).all()

    rep = runner.invoke(app, ["report", str(out), "--out", str(tmp_path / "report"),
                              "--expert-dir", str(extended)])
    assert rep.exit_code == 0, rep.output
    assert (tmp_path / "report" / "report.md").exists()


def test_an_unregistered_method_is_still_a_clear_error() -> None:
    res = CliRunner().invoke(app, ["run", "--algos", "toy", "--envs", "Pendulum-v1",
                                   "--dry-run"])
    assert res.exit_code == 2 and "unknown algorithm 'toy'" in res.output
