"""Kept agents (issue 15): every finished run keeps its agent, which `soar eval` evaluates on the
true reward (with the learned reward beside it), renders to video, and turns into
demonstrations (`collect-experts --from-run`)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import EXPERTS, tiny_job
from typer.testing import CliRunner

from soar_cli.app import app
from soar_cli.sweep import run_sweep
from soar_core.data.done import read_curve
from soar_core.data.experts import load_expert
from soar_core.learn.sac import SAC
from soar_core.methods import parse_algo
from soar_core.runs.resolve import resolve
from soar_core.train.agents import (
    AGENT,
    BEST,
    agent_state,
    evaluate,
    load_agent,
    rebuild,
    record_video,
    save_agent,
)
from soar_core.train.loop import CHECKPOINT

runner = CliRunner()


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    job = tiny_job(out, "ml-irl+soar", iterations=3, keep_best=True)
    assert run_sweep([job], backend="debug", expert_root=EXPERTS)["done"] == 1
    return job


def test_a_finished_run_keeps_its_agent_small_and_loadable(finished) -> None:
    d = finished.run_dir
    assert (d / AGENT).exists() and not (d / CHECKPOINT).exists()
    assert (d / AGENT).stat().st_size < 2_000_000
    state = load_agent(d)
    curve = read_curve(d)
    assert state["step"] == 600 and state["det_return"] == pytest.approx(curve["det_return"].iloc[-1])
    assert state["config"]["algo"] == "ml-irl+soar" and state["actor"] is not None
    best = load_agent(d, best=True)
    assert best["det_return"] == pytest.approx(curve["det_return"].max())
    assert best["iteration"] == int(curve["det_return"].idxmax()) + 1


def test_eval_gives_true_and_learned_returns_of_the_kept_agent(finished) -> None:
    agent = rebuild(load_agent(finished.run_dir), EXPERTS)
    res = evaluate(agent, 3, True, seed=0)
    assert len(res["returns"]) == 3 and len(res["learned_returns"]) == 3
    assert res["returns"] == evaluate(agent, 3, True, seed=0)["returns"]  # seeded
    assert res["returns"] != evaluate(agent, 3, True, seed=1)["returns"]
    # the learned return is the reward net's sum over each episode's transitions
    state = load_agent(finished.run_dir)
    assert np.isfinite(res["learned_mean"]) and state["method"]["reward"]
    out = runner.invoke(app, ["eval", str(finished.run_dir), "--episodes", "2"])
    assert out.exit_code == 0, out.output
    assert "true return" in out.output and "learned return" in out.output
    bad = runner.invoke(app, ["eval", str(finished.run_dir.parent / "nope")])
    assert bad.exit_code == 1 and "no agent.pt" in bad.output


def test_the_kept_agent_is_the_trained_one(tmp_path) -> None:
    from soar_core.train.loop import Trainer

    job = tiny_job(tmp_path, "ml-irl", iterations=2)
    job.run_dir.mkdir(parents=True)
    t = Trainer(job.cfg, job.run_dir, EXPERTS)
    fresh = {k: v.clone() for k, v in t.sac.actor.state_dict().items()}
    t.run()
    kept = load_agent(job.run_dir)
    for k, v in t.sac.actor.state_dict().items():
        assert torch.equal(kept["actor"][k], v)
    assert any(not torch.equal(fresh[k], kept["actor"][k]) for k in fresh)  # it did learn
    reward = t.method.state_dict()["reward"]["net"]
    for k, v in reward.items():
        assert torch.equal(kept["method"]["reward"]["net"][k], v)


def test_collect_experts_from_a_run_writes_soars_format(finished, tmp_path) -> None:
    res = runner.invoke(app, ["collect-experts", "--from-run", str(finished.run_dir),
                              "--episodes", "2", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    data = load_expert("Pendulum-v1", tmp_path, 3, 1)
    assert data.episodes == 2 and "from-run" in data.meta["source"]
    assert json.loads((tmp_path / "Pendulum-v1" / "meta.json").read_text())["random_return"] < 0
    again = runner.invoke(app, ["collect-experts", "--from-run", str(finished.run_dir),
                                "--out", str(tmp_path)])
    assert again.exit_code == 1 and "already exists" in again.output


def test_a_short_video_has_its_frames_and_they_move(tmp_path) -> None:
    pytest.importorskip("imageio_ffmpeg")
    import imageio_ffmpeg

    cfg = resolve("sac", "Hopper-v5", 0, 10_000)
    sac = SAC(11, 3, -np.ones(3), np.ones(3), cfg.sac, torch.device("cpu"))
    algo = parse_algo("sac")
    from soar_core.methods.base import Context

    method = algo.method(Context("Hopper-v5", 11, 3, -np.ones(3), np.ones(3), 1000,
                                 torch.device("cpu"), np.random.default_rng(0), None, "env"),
                         algo.method.Config())
    save_agent(tmp_path, agent_state(cfg, sac, method, {"iteration": 0, "step": 0,
                                                        "det_return": 0.0}))
    agent = rebuild(load_agent(tmp_path), EXPERTS)
    video = tmp_path / "hopper.mp4"
    n = record_video(agent, video, deterministic=False, seed=0, max_steps=15, size=(160, 120))
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
              for f in reader]
    assert len(frames) == n and 2 <= n <= 16
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5  # it moves
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically
    assert (tmp_path / BEST).exists() is False


def test_tensorboard_gets_each_row_as_scalars(tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    job = tiny_job(tmp_path, "ml-irl", iterations=2, tensorboard=True)
    assert run_sweep([job], backend="debug", expert_root=EXPERTS)["done"] == 1
    acc = EventAccumulator(str(job.run_dir / "tensorboard"))
    acc.Reload()
    det = acc.Scalars("det_return")
    curve = read_curve(job.run_dir)
    assert [e.step for e in det] == curve["step"].tolist()
    assert [e.value for e in det] == pytest.approx(curve["det_return"].tolist())
    assert "critic_loss" in acc.Tags()["scalars"]
    plain = tiny_job(tmp_path, "ml-irl", iterations=2)  # logging is not part of the run id
    assert plain.run_dir == job.run_dir


@pytest.mark.parametrize("algo, learned", [("gail", True), ("sqil", False), ("bc", False)])
def test_every_method_rebuilds_and_reports_a_learned_return_only_if_it_learns_one(
        algo, learned, tmp_path) -> None:
    job = tiny_job(tmp_path, algo, iterations=1)
    assert run_sweep([job], backend="debug", expert_root=EXPERTS)["done"] == 1
    agent = rebuild(load_agent(job.run_dir), EXPERTS)
    res = evaluate(agent, 2, True, seed=0)
    assert len(res["returns"]) == 2 and np.isfinite(res["mean"])
    assert ("learned_returns" in res) is learned
    assert learned or f"{algo} learns no reward" in agent.reward_note
