"""Seed packing (issue 12): K seeds of one configuration trained in one process.

What must hold: the packed SAC step is each seed's own SAC step (no seed sees another's data),
a packed seed starts from its single run's weights and follows it up to kernel rounding, a
packed job keeps one run folder per seed in the single-run format, and one that is stopped
resumes every seed where it was."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import EXPERTS, tiny_job
from typer.testing import CliRunner

from soar_cli.app import app
from soar_cli.backends import Task
from soar_cli.sweep import packs_of, run_sweep
from soar_core.config import SACConfig
from soar_core.data.done import read_curve, read_status
from soar_core.learn.buffer import Batch
from soar_core.learn.sac import SAC
from soar_core.runs.execute import execute, execute_packed
from soar_core.train.loop import CHECKPOINT, Diverged, Trainer, train
from soar_core.train.packed import PackedSAC, PackedTrainer

OBS, ACT, B = 5, 2, 16
DIAG = ["critic_loss", "actor_loss", "q_mean", "q_std"]


def sacs(n: int, **cfg) -> list[SAC]:
    out = []
    for k in range(n):
        torch.manual_seed(10 + k)
        s = SAC(OBS, ACT, np.full(ACT, -1.0), np.full(ACT, 1.0),
                SACConfig(hidden=(16, 16), **cfg), torch.device("cpu"))
        with torch.no_grad():  # spread the pairs so the ensemble std is far from 0
            for j in range(2 * s.L):
                s.critic.biases[-1][j].add_(0.5 * (j // 2))
        s.target.load_state_dict(s.critic.state_dict())
        out.append(s)
    return out


def batches(n: int, L: int, seed: int) -> list[tuple[Batch, torch.Tensor]]:
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    return [(Batch(r(L, B, OBS), torch.rand(L, B, ACT, generator=g) * 2 - 1, r(L, B),
                   r(L, B, OBS), (torch.rand(L, B, generator=g) < 0.2).float()), r(B, OBS))
            for _ in range(n)]


def streams(n: int) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(100 + k) for k in range(n)]


@pytest.mark.parametrize("cfg", [dict(critics=1), dict(critics=3, sigma=0.5, kappa=0.7),
                                 dict(critics=2, sigma=5.0, q_penalty=1e-3)])
def test_a_packed_step_is_each_seeds_own_step(cfg) -> None:
    K = 3
    singles, packed_from = sacs(K, **cfg), sacs(K, **cfg)
    for k, (a, b) in enumerate(zip(singles, packed_from, strict=True)):
        data = batches(1, a.L, 5 + k)[0]
        for s in (a, b):  # the same first step: Adam moments exist, the pack takes them over
            torch.manual_seed(k)
            s.update(*data)
    packed = PackedSAC(packed_from, streams(K))
    data = [batches(1, singles[0].L, 20 + k)[0] for k in range(K)]
    diag = packed.update_seeds(Batch(*(torch.cat(f) for f in zip(*[b for b, _ in data],
                                                                   strict=True))),
                               torch.stack([o for _, o in data]))
    for k, (s, g) in enumerate(zip(singles, streams(K), strict=True)):
        torch.set_rng_state(g.get_state())  # the single run draws what seed k's stream holds
        ref = s.update(*data[k])
        for name in DIAG:
            assert torch.allclose(diag[name][k], ref[name], rtol=1e-4, atol=1e-5), name
        exported = packed.export(k)
        for net in ("actor", "critic", "target"):
            for key, v in s.__getattribute__(net).state_dict().items():
                assert torch.allclose(exported[net][key], v, rtol=1e-4, atol=1e-6), (net, key)
        for opt in ("actor_opt", "critic_opt"):
            mine, theirs = exported[opt]["state"][0], getattr(s, opt).state_dict()["state"][0]
            assert float(mine["step"]) == float(theirs["step"]) == 2.0
            assert torch.allclose(mine["exp_avg_sq"], theirs["exp_avg_sq"], rtol=1e-4,
                                  atol=1e-10)


def test_packing_and_exporting_round_trips_every_number() -> None:
    members = sacs(2, critics=2, sigma=1.0)
    for s, data in zip(members, batches(2, 2, 3), strict=True):
        s.update(*data)
    before = [json.dumps({n: {k: v.tolist() for k, v in getattr(s, n).state_dict().items()}
                          for n in ("actor", "critic", "target")}) for s in members]
    moments = [s.critic_opt.state[s.critic_flat]["exp_avg"].clone() for s in members]
    packed = PackedSAC(members, streams(2))
    for s in members:  # scribble over the seeds' own copies: export must restore them
        for flat in (s.actor_flat, s.critic_flat, s.target_flat):
            flat.data.fill_(7.0)
        s.critic_opt.state[s.critic_flat]["exp_avg"].fill_(7.0)
    for k, s in enumerate(members):
        state = packed.export(k)
        assert json.dumps({n: {key: v.tolist() for key, v in state[n].items()}
                           for n in ("actor", "critic", "target")}) == before[k]
        assert torch.equal(s.critic_opt.state[s.critic_flat]["exp_avg"], moments[k])


def test_a_packed_seed_follows_its_single_run(tmp_path) -> None:
    """Same initial weights and random streams: the first iteration agrees to rounding, and
    the whole short run stays close (not bitwise: batched kernels round differently)."""
    cfgs = [tiny_job(tmp_path, "ml-irl+soar", seed=s, iterations=3).cfg for s in (0, 1)]
    singles = [train(c, None, EXPERTS) for c in cfgs]
    packed = PackedTrainer(cfgs, [None, None], EXPERTS).run()
    for single, p in zip(singles, packed, strict=True):
        assert len(p) == 3
        first = ["det_return", "sto_return", "env_steps_total", *DIAG, "cost_loss"]
        np.testing.assert_allclose(p[first].iloc[0], single[first].iloc[0], rtol=1e-3, atol=1e-3)
        np.testing.assert_allclose(p[DIAG].to_numpy(), single[DIAG].to_numpy(), rtol=0.1,
                                   atol=0.05)
    assert not np.allclose(packed[0]["q_mean"], packed[1]["q_mean"])  # two seeds, two runs


def _stop_on_step(monkeypatch, at_call: int) -> None:
    import gymnasium

    calls = {"n": 0}
    step = gymnasium.wrappers.TimeLimit.step

    def stepping(self, action):
        calls["n"] += 1
        if calls["n"] == at_call:
            os.kill(os.getpid(), signal.SIGTERM)
        return step(self, action)

    monkeypatch.setattr(gymnasium.wrappers.TimeLimit, "step", stepping)


def _stopped_and_resumed(tmp_path, monkeypatch, at_call: int) -> list:
    jobs = [tiny_job(tmp_path, "ml-irl+soar", seed=s, iterations=3, checkpoint_every=100)
            for s in (0, 1)]
    cfgs, dirs = [j.cfg.to_dict() for j in jobs], [str(j.run_dir) for j in jobs]
    _stop_on_step(monkeypatch, at_call)
    assert set(execute_packed(cfgs, dirs, str(EXPERTS)).values()) == {"interrupted"}
    monkeypatch.undo()
    for j in jobs:
        assert (j.run_dir / CHECKPOINT).exists() and read_status(j.run_dir)["state"] == "pending"
    assert execute_packed(cfgs, dirs, str(EXPERTS)) == dict.fromkeys(dirs, "done")
    for j in jobs:
        assert read_curve(j.run_dir)["step"].tolist() == [200, 400, 600]
        assert not (j.run_dir / CHECKPOINT).exists()
    return jobs


# iteration 1 is 2 x 200 packed policy steps, then per seed 2 rollouts + 4 evaluation episodes
ITERATION_1_CALLS = 2 * 200 + 2 * 6 * 50


def test_a_packed_job_stopped_inside_an_iteration_resumes_every_seed_there(tmp_path,
                                                                             monkeypatch):
    for j in _stopped_and_resumed(tmp_path, monkeypatch, ITERATION_1_CALLS + 2 * 50):
        log = (j.run_dir / "log.txt").read_text()
        assert "checkpointed at iteration 2, step 50/200" in log
        assert "resumed from checkpoint at iteration 1/3, step 50 of iteration 2, packed" in log


def test_a_packed_job_stopped_between_iterations_resumes_as_if_never_stopped(tmp_path,
                                                                               monkeypatch):
    jobs = _stopped_and_resumed(tmp_path / "a", monkeypatch, 2 * 200 + 10)  # in the rollouts
    again = [tiny_job(tmp_path / "b", "ml-irl+soar", seed=s, iterations=3) for s in (0, 1)]
    assert set(execute_packed([j.cfg.to_dict() for j in again], [str(j.run_dir) for j in again],
                              str(EXPERTS)).values()) == {"done"}
    for j, ref in zip(jobs, again, strict=True):  # seed for seed, to the last bit
        assert "checkpointed at the end of iteration 1" in (j.run_dir / "log.txt").read_text()
        cols = ["det_return", "sto_return", "env_steps_total", *DIAG, "cost_loss"]
        pd.testing.assert_frame_equal(read_curve(j.run_dir)[cols], read_curve(ref.run_dir)[cols])


def test_a_packed_seeds_checkpoint_resumes_as_a_single_run(tmp_path, monkeypatch) -> None:
    jobs = [tiny_job(tmp_path, "ml-irl", seed=s, iterations=2, checkpoint_every=100)
            for s in (0, 1)]
    _stop_on_step(monkeypatch, 2 * 120)
    execute_packed([j.cfg.to_dict() for j in jobs], [str(j.run_dir) for j in jobs], str(EXPERTS))
    monkeypatch.undo()
    t = Trainer(jobs[1].cfg, jobs[1].run_dir, EXPERTS)  # the single-run format
    assert t.partial["steps_done"] == 120 and isinstance(t.sac, SAC)
    assert execute(jobs[1].cfg.to_dict(), str(jobs[1].run_dir), str(EXPERTS)) == "done"
    assert read_curve(jobs[1].run_dir)["iteration"].tolist() == [1, 2]


def test_a_diverged_seed_fails_alone(tmp_path, monkeypatch) -> None:
    jobs = [tiny_job(tmp_path, "ml-irl", seed=s, iterations=2) for s in (0, 1)]
    end = Trainer.end_iteration

    def diverge_seed_1(self, it, diag):
        if self.cfg.seed == 1:
            raise Diverged("diverged at iteration 1: critic_loss is not finite")
        return end(self, it, diag)

    monkeypatch.setattr(Trainer, "end_iteration", diverge_seed_1)
    states = execute_packed([j.cfg.to_dict() for j in jobs], [str(j.run_dir) for j in jobs],
                            str(EXPERTS))
    assert states == {str(jobs[0].run_dir): "done", str(jobs[1].run_dir): "failed"}
    assert "critic_loss is not finite" in read_status(jobs[1].run_dir)["error"]
    assert read_curve(jobs[0].run_dir)["iteration"].tolist() == [1, 2]


def test_packs_group_seeds_of_one_configuration_only(tmp_path) -> None:
    tasks = [Task(tiny_job(tmp_path, algo, seed=s).cfg.to_dict(), tmp_path / f"{algo}{s}")
             for algo in ("ml-irl", "ml-irl+soar") for s in range(5)]
    packs = packs_of(tasks, 2)
    assert [len(p) for p in packs] == [2, 2, 1, 2, 2, 1]
    for p in packs:
        assert len({t.cfg["algo"] for t in p}) == 1 and len({t.cfg["seed"] for t in p}) == len(p)
    assert packs_of(tasks, 1) == [[t] for t in tasks]


def test_a_packed_sweep_writes_the_same_run_folders(tmp_path) -> None:
    jobs = [tiny_job(tmp_path / "out", "ml-irl+soar", seed=s, iterations=1) for s in range(3)]
    res = run_sweep(jobs, backend="debug", expert_root=EXPERTS, seeds_per_job=2)
    assert res["done"] == 3
    for j in jobs:
        assert read_curve(j.run_dir)["seed"].tolist() == [j.cfg.seed]
        assert "packed with seeds" in (j.run_dir / "log.txt").read_text() or j.cfg.seed == 2
    assert run_sweep(jobs, backend="debug", expert_root=EXPERTS, seeds_per_job=2)["done"] == 3


def test_seeds_per_job_on_the_command_line(tmp_path) -> None:
    r = CliRunner().invoke(app, ["run", "--algos", "ml-irl", "--envs", "Pendulum-v1",
                                 "--seeds", "5", "--seeds-per-job", "0", "--dry-run"])
    assert r.exit_code != 0 and "--seeds-per-job must be positive" in r.output
    r = CliRunner().invoke(app, ["run", "--algos", "ml-irl,ml-irl+soar", "--envs", "Pendulum-v1",
                                 "--seeds", "5", "--seeds-per-job", "4", "--dry-run",
                                 "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert "--seeds-per-job 4: 4 job(s)" in r.output
