"""Nothing wrong ever counts as done (issue 11): one test per fault, numbered as in the issue.

The promise: a run soar marks done was made by exactly the configuration and data its run id
names and is complete; anything else is re-run, repaired or refused with one clear line."""

from __future__ import annotations

import builtins
import errno
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import EXPERTS, ROOT, tiny_job
from rich.console import Console
from typer.testing import CliRunner

from soar_cli import backends
from soar_cli.app import app
from soar_cli.backends import RunJob, effective_state, is_live
from soar_cli.sweep import run_sweep
from soar_core.data import experts as experts_module
from soar_core.data.done import read_curve, read_status
from soar_core.data.experts import load_expert, save_expert
from soar_core.data.results import write_status
from soar_core.errors import SoarError
from soar_core.learn.sac import SAC
from soar_core.runs.execute import execute, is_done
from soar_core.runs.resolve import resolve
from soar_core.train.loop import CHECKPOINT, Trainer

runner = CliRunner()
PENDULUM = "Pendulum-v1"


def quiet() -> Console:
    return Console(file=io.StringIO(), width=250, force_terminal=False)


def copy_experts(tmp_path: Path) -> Path:
    root = tmp_path / "experts"
    shutil.copytree(EXPERTS / PENDULUM, root / PENDULUM)
    return root


def finished_run(tmp_path: Path, iterations: int = 2):
    job = tiny_job(tmp_path / "out", iterations=iterations)
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=quiet())["done"] == 1
    return job


def log_of(d: Path) -> str:
    return (d / "log.txt").read_text()


# ----------------------------------------------------------- 1. expert data swapped mid-sweep
def test_1_expert_data_swapped_after_planning_is_refused(tmp_path):
    root = copy_experts(tmp_path)
    cfg = tiny_job(tmp_path / "out").cfg
    cfg = resolve("ml-irl", PENDULUM, 0, cfg.steps, expert_root=root)  # planned on this data
    cfg.loop = tiny_job(tmp_path / "out").cfg.loop
    data = load_expert(PENDULUM, root)
    save_expert(data.first(data.episodes - 1), PENDULUM, root)  # `collect-experts --force`
    d = tmp_path / "run"
    assert execute(cfg.to_dict(), str(d), str(root)) == "failed"
    st = read_status(d)
    assert "changed since this run was planned" in st["error"] and "demos.npz" in st["error"]
    assert read_curve(d) is None  # nothing trained under the old id


# ------------------------------------------------------------------ 2. damaged status.json
def test_2_invalid_status_never_retrains_a_finished_run(tmp_path):
    job = finished_run(tmp_path)
    d = job.run_dir
    curve = (d / "curve.parquet").read_bytes()
    (d / "status.json").write_text('{"state": "do')  # a torn write from another tool
    con = quiet()
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=con)["done"] == 1
    assert (d / "curve.parquet").read_bytes() == curve  # not retrained, not overwritten
    assert read_status(d)["state"] == "done" and read_status(d)["repaired"] is True
    assert "status.json was unreadable" in log_of(d)


@pytest.mark.parametrize("text", ["[1, 2]", "null", '"done"', "{}", '{"state": 3}'])
def test_2_non_object_status_and_job_files_give_no_traceback(tmp_path, text):
    job = finished_run(tmp_path)
    d = job.run_dir
    (d / "status.json").write_text(text)
    (d / "job.json").write_text(text)
    assert read_status(d) == {"state": "unknown"}
    res = runner.invoke(app, ["status", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output  # the complete curve decides: done
    assert "done 1" in res.output and "Traceback" not in res.output
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=quiet())["done"] == 1


# -------------------------------------------------------- 3. "done" without a complete curve
def test_3_done_with_a_truncated_curve_is_not_done_and_runs_again(tmp_path):
    job = finished_run(tmp_path, iterations=3)
    d = job.run_dir
    read_curve(d).iloc[:1].to_parquet(d / "curve.parquet")  # truncated behind soar's back
    assert read_status(d)["state"] == "done" and not is_done(d, job.cfg)
    assert effective_state(d, set()) == "incomplete"
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=quiet())["done"] == 1
    assert read_curve(d)["iteration"].tolist() == [1, 2, 3]
    (d / "curve.parquet").write_bytes(b"PAR1 garbage")  # unreadable is not complete either
    assert not is_done(d, job.cfg)


# --------------------------------------------- 4. checkpoints on SIGTERM / SIGUSR, in time too
def _signal_on_step(monkeypatch, signum: int, at_call: int) -> None:
    """Send signum to this process during the at_call-th env step of the run."""
    import gymnasium

    calls = {"n": 0}
    step = gymnasium.wrappers.TimeLimit.step

    def stepping(self, action):
        calls["n"] += 1
        if calls["n"] == at_call:
            os.kill(os.getpid(), signum)
        return step(self, action)

    monkeypatch.setattr(gymnasium.wrappers.TimeLimit, "step", stepping)


def test_4_a_second_stop_signal_after_the_checkpoint_does_not_kill_the_run(tmp_path,
                                                                          monkeypatch):
    """SLURM preempts with SIGTERM and then USR2: the second one may land after the run has
    checkpointed and left training, while it records its outcome; it must change nothing."""
    from soar_core.runs import provenance
    job = tiny_job(tmp_path / "out", iterations=3, checkpoint_every=100)
    _signal_on_step(monkeypatch, signal.SIGTERM, 150)
    finish = provenance.finish

    def finish_then_usr2(run_dir, state):  # outside training, after the handlers are restored
        finish(run_dir, state)
        os.kill(os.getpid(), signal.SIGUSR2)

    monkeypatch.setattr(provenance, "finish", finish_then_usr2)
    state = RunJob(threads=1, supervise=True)(job.cfg.to_dict(), str(job.run_dir), str(EXPERTS))
    assert state == "interrupted", log_of(job.run_dir)
    assert read_status(job.run_dir)["state"] == "pending" and (job.run_dir / CHECKPOINT).exists()


def test_4_sigterm_checkpoints_inside_an_iteration_and_the_run_resumes(tmp_path, monkeypatch):
    job = tiny_job(tmp_path / "out", iterations=3, checkpoint_every=100)  # no periodic ones
    d = job.run_dir
    _signal_on_step(monkeypatch, signal.SIGTERM, 150)  # inside iteration 1 (200 steps)
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "interrupted"
    monkeypatch.undo()
    assert (d / CHECKPOINT).exists()
    st = read_status(d)
    assert st["state"] == "pending" and st["interrupted"] == "SIGTERM"
    assert "SIGTERM received: checkpointed at iteration 1, step 150/200" in log_of(d)
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "done"
    curve = read_curve(d)
    assert curve["iteration"].tolist() == [1, 2, 3] and curve["step"].tolist() == [200, 400, 600]
    assert "resumed from checkpoint at iteration 0/3, step 150 of iteration 1" in log_of(d)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored


def test_4_usr2_is_handed_to_the_previous_handler_after_the_checkpoint(tmp_path, monkeypatch):
    job = tiny_job(tmp_path / "out", iterations=2, checkpoint_every=100)
    seen = []

    def submitit_like(signum, frame):  # e.g. submitit's checkpoint_and_try_requeue
        seen.append((signum, (job.run_dir / CHECKPOINT).exists()))

    old = signal.signal(signal.SIGUSR2, submitit_like)
    try:
        _signal_on_step(monkeypatch, signal.SIGUSR2, 40)
        assert execute(job.cfg.to_dict(), str(job.run_dir), str(EXPERTS)) == "interrupted"
    finally:
        signal.signal(signal.SIGUSR2, old)
    assert seen == [(signal.SIGUSR2, True)]  # called once, after the checkpoint was on disk


def test_4_checkpoint_interval_in_minutes(tmp_path):
    seen = {}
    for minutes in (0.0, 10.0):
        job = tiny_job(tmp_path / str(minutes), iterations=3, checkpoint_every=100,
                       checkpoint_minutes=minutes)
        job.run_dir.mkdir(parents=True)
        seen[minutes] = []
        Trainer(job.cfg, job.run_dir, EXPERTS).run(
            lambda row, d=job.run_dir, m=minutes: seen[m].append((d / CHECKPOINT).exists()))
        assert not (job.run_dir / CHECKPOINT).exists()  # a finished run keeps its curve only
    assert seen == {0.0: [True, True, True], 10.0: [False, False, False]}
    a, b = (tiny_job(tmp_path, checkpoint_minutes=m, checkpoint_every=e).cfg
            for m, e in ((0.0, 1), (10.0, 100)))
    assert a.run_id() == b.run_id()  # when state is saved is not the run's identity


# -------------------------------------------------------------------- 5. corrupt checkpoints
def test_5_corrupt_checkpoint_is_kept_aside_and_the_run_starts_over(tmp_path):
    job = tiny_job(tmp_path / "out", iterations=2)
    d = job.run_dir
    d.mkdir(parents=True)
    (d / CHECKPOINT).write_bytes(b"PK\x03\x04 truncated")
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "done"
    aside = list(d.glob("checkpoint.pt.corrupt-*"))
    assert len(aside) == 1
    assert f"kept as {aside[0].name}, starting over" in log_of(d) and str(d / CHECKPOINT) in log_of(d)


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {_Payload.marker}",))


def test_5_a_checkpoint_cannot_run_code(tmp_path):
    job = tiny_job(tmp_path / "out", iterations=2)
    d = job.run_dir
    d.mkdir(parents=True)
    _Payload.marker = tmp_path / "pwned"
    torch.save({"rows": [], "buffer": {}, "rng": _Payload()}, d / CHECKPOINT)
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "done"
    assert not _Payload.marker.exists()
    assert list(d.glob("checkpoint.pt.corrupt-*"))


# ---------------------------------------------------------------- 6. NaN and absurd values
@pytest.mark.parametrize("args,needle", [
    (["run", "--algos", "ml-irl+soar", "--envs", PENDULUM, "--clip", "nan"], "--clip"),
    (["run", "--algos", "ml-irl+soar", "--envs", PENDULUM, "--clip", "inf"], "--clip"),
    (["run", "--algos", "ml-irl", "--envs", PENDULUM, "--seeds", "99999999999999999999"], "--seeds"),
    (["run", "--algos", "ml-irl", "--envs", PENDULUM, "--seeds", "3,99999999999"], "--seeds"),
    (["run", "--algos", "ml-irl+soar", "--envs", PENDULUM, "--critics", "100000"], "--critics"),
    (["run", "--algos", "ml-irl", "--envs", PENDULUM, "--workers", "10000"], "--workers"),
    (["run", "--algos", "ml-irl", "--envs", PENDULUM, "--steps", "10000000000000"], "--steps"),
    (["report", "results", "--n-boot", "1000000000"], "--n-boot"),
    (["report", "results", "--threshold", "nan"], "--threshold"),
    (["collect-experts", "--env", PENDULUM, "--expert-return", "nan"], "--expert-return"),
    (["collect-experts", "--env", PENDULUM, "--expert-return", "inf"], "--expert-return"),
])
def test_6_absurd_values_are_one_line_usage_errors(tmp_path, args, needle):
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "o")] if args[0] != "report" else
                        [*args, "--out", str(tmp_path / "r")])
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists() and not (tmp_path / "r").exists()


def test_6_a_run_whose_losses_become_nan_stops_as_diverged(tmp_path, monkeypatch):
    job = tiny_job(tmp_path / "out", iterations=3)
    update, calls = SAC.update, {"n": 0}

    def poisoned(self, batch, actor_obs):
        calls["n"] += 1
        out = update(self, batch, actor_obs)
        if calls["n"] > 150:  # during iteration 2
            out["critic_loss"] = out["critic_loss"] * float("nan")
        return out

    monkeypatch.setattr(SAC, "update", poisoned)
    d = job.run_dir
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "failed"
    st = read_status(d)
    assert st["state"] == "failed" and st["error"].startswith("diverged at iteration 2")
    assert "critic_loss" in st["error"]
    assert read_curve(d)["iteration"].tolist() == [1] and not is_done(d, job.cfg)


# --------------------------------------------------------------------- 7. expert data ranges
@pytest.mark.parametrize("damage,needle", [
    (lambda data: data.actions.__imul__(1000), "outside the action box"),
    (lambda data: data.observations.__setitem__((0, 0), 1e30), "magnitude"),
    (lambda data: data.meta.__setitem__("env", "Hopper-v5"), "is for Hopper-v5"),
])
def test_7_out_of_range_expert_data_is_refused(tmp_path, damage, needle):
    root = copy_experts(tmp_path)
    data = load_expert(PENDULUM, root)
    damage(data)  # (observations[0] is no successor of anything: the pairs stay aligned)
    arrays = {k: getattr(data, k) for k in experts_module.ARRAYS}
    np.savez_compressed(root / PENDULUM / "demos.npz", **arrays)
    meta = json.loads((root / PENDULUM / "meta.json").read_text())
    meta["env"] = data.meta.get("env", PENDULUM)
    (root / PENDULUM / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(SoarError, match=needle):
        load_expert(PENDULUM, root, 3, 1)


@pytest.mark.parametrize("episodes", [16.5, "32", True, -1])
def test_7_non_integer_episode_count_is_refused(tmp_path, episodes):
    root = copy_experts(tmp_path)
    meta = json.loads((root / PENDULUM / "meta.json").read_text())
    meta["episodes"] = episodes
    (root / PENDULUM / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(SoarError, match="not a positive integer"):
        load_expert(PENDULUM, root, 3, 1)


# ----------------------------------------------------------------- 8. OS errors, one line each
@pytest.fixture
def read_only(monkeypatch):
    """Deny every write under a folder, as a read-only mount would (the tests run as root, whom
    permission bits do not stop)."""
    roots: list[str] = []

    def denied(path) -> bool:
        p = os.path.abspath(os.fspath(path))
        return any(p == r or p.startswith(r + os.sep) for r in roots)

    real_open, real_os_open, real_mkdir = builtins.open, os.open, os.mkdir
    real_replace, real_unlink = os.replace, os.unlink

    def fail(path):
        raise PermissionError(errno.EROFS, "Read-only file system", os.fspath(path))

    def open_(file, mode="r", *a, **k):
        if isinstance(file, str | Path) and denied(file) and any(c in mode for c in "wax+"):
            fail(file)
        return real_open(file, mode, *a, **k)

    def os_open(path, flags, *a, **k):
        if denied(path) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND):
            fail(path)
        return real_os_open(path, flags, *a, **k)

    def guard(real):
        def f(path, *a, **k):
            if denied(path):
                fail(path)
            return real(path, *a, **k)
        return f

    monkeypatch.setattr(builtins, "open", open_)
    monkeypatch.setattr(os, "open", os_open)
    monkeypatch.setattr(os, "mkdir", guard(real_mkdir))
    monkeypatch.setattr(os, "replace", lambda a, b: guard(real_replace)(b) if denied(b)
                        else real_replace(a, b))
    monkeypatch.setattr(os, "unlink", guard(real_unlink))
    return roots


def test_8_read_only_results_folder_status_and_run_when_all_done(tmp_path, read_only):
    job = finished_run(tmp_path)
    read_only.append(str(tmp_path / "out"))
    before = sorted((p.name, p.stat().st_mtime_ns) for p in job.run_dir.iterdir())
    res = runner.invoke(app, ["status", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=quiet())["done"] == 1
    assert sorted((p.name, p.stat().st_mtime_ns) for p in job.run_dir.iterdir()) == before
    # a run that must write there: one line naming the path, exit 1
    res = runner.invoke(app, ["run", "--algos", "ml-irl", "--envs", PENDULUM, "--steps", "400",
                              "--out", str(tmp_path / "out"), "--backend", "debug"])
    assert res.exit_code == 1 and "Read-only file system" in res.output
    assert str(tmp_path / "out") in res.output and len(res.output.strip().splitlines()) == 1


def test_8_out_is_a_file_or_too_long_or_the_disk_is_full(tmp_path, monkeypatch):
    f = tmp_path / "file"
    f.write_text("keep me")
    for args in (["run", "--algos", "ml-irl", "--envs", PENDULUM, "--out", str(f)],
                 ["report", str(tmp_path), "--out", str(f)],
                 ["collect-experts", "--env", PENDULUM, "--out", str(f)]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and "is a file, not a folder" in res.output, res.output
    assert f.read_text() == "keep me"
    long = tmp_path / ("x" * 300)
    res = runner.invoke(app, ["run", "--algos", "ml-irl", "--envs", PENDULUM, "--steps", "400",
                              "--out", str(long), "--backend", "debug"])
    assert res.exit_code == 1 and "File name too long" in res.output
    assert len(res.output.strip().splitlines()) == 1

    def full(path, write):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("soar_core.data.experts.atomic_write_bytes", full)
    monkeypatch.setattr("soar_core.files.atomic_write_bytes", full)  # every other writer's
    res = runner.invoke(app, ["run", "--algos", "ml-irl", "--envs", PENDULUM, "--steps", "400",
                              "--out", str(tmp_path / "o"), "--backend", "debug"])
    assert res.exit_code == 1 and "No space left on device" in res.output
    assert "config.json" in res.output and len(res.output.strip().splitlines()) == 1


def test_8_a_job_submitted_just_before_a_failure_is_cancelled(tmp_path, monkeypatch):
    job = tiny_job(tmp_path / "out", iterations=50)
    submitted = []
    real_write_job = backends._write_job

    def disk_full(task, backend, j):
        submitted.append(j)
        real_write_job(task, backend, j)
        raise OSError(errno.ENOSPC, "No space left on device", str(task.run_dir / "job.json"))

    monkeypatch.setattr(backends, "_write_job", disk_full)
    with pytest.raises(OSError):
        run_sweep([job], backend="local", workers=1, expert_root=EXPERTS, console=quiet())
    deadline = time.time() + 30
    while time.time() < deadline and not submitted[0].done():
        time.sleep(0.2)
    assert submitted[0].done()  # cancelled, not left training with no one watching
    assert not is_done(job.run_dir, job.cfg)


def test_8_report_out_existing_file(tmp_path):
    f = tmp_path / "report.md"
    f.write_text("mine")
    res = runner.invoke(app, ["report", str(tmp_path), "--out", str(f)])
    assert res.exit_code == 2 and f.read_text() == "mine"


# ------------------------------------------------------------------------------ 9. liveness
def test_9_a_deleted_lock_file_does_not_let_a_second_sweep_in(tmp_path):
    job = tiny_job(tmp_path / "out", iterations=2)
    d = job.run_dir
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps(job.cfg.to_dict()))
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        write_status(d, "running", host=socket.gethostname(), pid=other.pid,
                     started=time.time())
        assert not (d / ".lock").exists()
        assert is_live(d, set())
        con = quiet()
        run_sweep([job], backend="debug", expert_root=EXPERTS, console=con)
        assert "leaving 1 run(s) alone" in con.file.getvalue()
        assert RunJob(threads=None)(job.cfg.to_dict(), str(d), str(EXPERTS)) == "busy"
        assert read_curve(d) is None
    finally:
        other.kill()
        other.wait()
    assert not is_live(d, set()) and effective_state(d, set()) == "interrupted"


SWEEP = """
import json, sys
from pathlib import Path
from soar_cli.sweep import Job, run_sweep
from soar_core.config import RunConfig
cfg = RunConfig.from_dict(json.loads(Path(sys.argv[1]).read_text()))
run_sweep([Job(cfg, Path(sys.argv[2]))], backend="local", workers=1, expert_root=Path(sys.argv[3]))
"""


def _start_sweep(tmp_path: Path, job) -> subprocess.Popen:
    (tmp_path / "cfg.json").write_text(json.dumps(job.cfg.to_dict()))
    return subprocess.Popen([sys.executable, "-c", SWEEP, str(tmp_path / "cfg.json"),
                             str(job.run_dir), str(EXPERTS)], start_new_session=True, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_for(pred, timeout: float = 120) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if pred():
            return
        time.sleep(0.1)
    raise AssertionError("timed out")


def test_9_jobs_of_a_killed_sweep_checkpoint_and_stop(tmp_path):
    job = tiny_job(tmp_path / "out", iterations=200, checkpoint_every=1000)
    d = job.run_dir
    proc = _start_sweep(tmp_path, job)
    try:
        _wait_for(lambda: read_status(d).get("state") == "running" and read_curve(d) is not None)
        trainer_pid = read_status(d)["pid"]
        proc.kill()  # only the sweep: its job is left with no owner
        proc.wait(10)
        _wait_for(lambda: read_status(d).get("state") == "pending", 60)
        _wait_for(lambda: not backends.process_alive(trainer_pid), 30)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
    assert "is gone: checkpointed at" in log_of(d)
    assert (d / CHECKPOINT).exists() and effective_state(d, set()) == "pending"


# --------------------------------------------------------------------------- 10. post-mortems
def test_10_a_run_killed_by_a_signal_records_it_and_its_last_log_lines(tmp_path):
    job = tiny_job(tmp_path / "out", iterations=200)
    d = job.run_dir
    proc = _start_sweep(tmp_path, job)
    try:
        _wait_for(lambda: read_status(d).get("state") == "running" and read_curve(d) is not None)
        os.kill(read_status(d)["pid"], signal.SIGKILL)  # what the out-of-memory killer does
        proc.wait(60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    st = read_status(d)
    assert st["state"] == "failed" and "killed by SIGKILL (signal 9)" in st["error"]
    assert st["signal"] == 9 and any("started" in ln for ln in st["log_tail"])
    assert "killed by SIGKILL" in log_of(d)
    res = runner.invoke(app, ["status", str(tmp_path / "out")])
    assert res.exit_code == 1 and "killed by SIGKILL" in res.output


def test_10_sigterm_is_logged_and_temp_leftovers_are_cleaned(tmp_path, monkeypatch):
    job = tiny_job(tmp_path / "out", iterations=2)
    d = job.run_dir
    d.mkdir(parents=True)
    (d / ".curve.parquet.abc123.tmp").write_bytes(b"half a file")
    _signal_on_step(monkeypatch, signal.SIGTERM, 10)
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "interrupted"
    assert not list(d.glob(".*.tmp"))
    assert "SIGTERM received" in log_of(d)


def test_10_atomic_writes_fsync_before_the_rename(tmp_path, monkeypatch):
    order = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (order.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (order.append("rename"), real_replace(a, b))[1])
    experts_module.atomic_write_bytes(tmp_path / "x.json", lambda f: f.write(b"{}"))
    assert order == ["fsync", "rename"]
