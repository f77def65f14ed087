"""Sweeps: the grid and run ids, skip / resume / force, the local pool, failures, the CLI."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import EXPERTS, ROOT, tiny_job
from rich.console import Console
from typer.testing import CliRunner

from soar_cli import backends
from soar_cli.app import app
from soar_cli.backends import effective_state, parse_sbatch, run_lock
from soar_cli.sweep import expand_grid, run_sweep
from soar_core.data.done import read_curve, read_status
from soar_core.data.results import write_status
from soar_core.errors import UsageError
from soar_core.runs.resolve import resolve
from soar_core.train.loop import CHECKPOINT

runner = CliRunner()
PEND = ("--algos", "ml-irl", "--envs", "Pendulum-v1")


def console() -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, width=250, force_terminal=False), buf


def iterations(run_dir: Path) -> list[int]:
    return read_curve(run_dir)["iteration"].tolist()


# ------------------------------------------------------------------------ grid and run ids
GRID = (["ml-irl", "ml-irl+soar"], ["Pendulum-v1", "Hopper-v5"], [0, 1, 1], 2000, [1, 16],
        [1, 2, 4, 8], [0.5, 5.0, 50.0])


def test_grid_axes_multiply_soar_methods_only(tmp_path):
    jobs = expand_grid(*GRID, tmp_path)
    # per env and seed: ml-irl x 2 experts + ml-irl+soar x 2 experts x (L = 1 once: sigma
    # changes nothing there, issue 24 + 3 L x 3 sigma)
    assert len(jobs) == 2 * 2 * (2 + 2 * (1 + 3 * 3))
    assert len({j.run_dir for j in jobs}) == len(jobs)
    base = [j.cfg for j in jobs if not j.cfg.soar]
    assert {c.sac.critics for c in base} == {1}
    soar = [j.cfg for j in jobs if j.cfg.soar]
    assert {c.sac.critics for c in soar} == {1, 2, 4, 8}
    assert {c.sac.sigma for c in soar} == {0.5, 5.0, 50.0}
    assert {j.cfg.experts for j in jobs} == {1, 16}


def test_run_ids_stable_across_processes_and_sensitive_to_every_value(tmp_path):
    ids = [j.cfg.run_id() for j in expand_grid(*GRID, tmp_path)]
    code = ("import json, sys; from pathlib import Path; from soar_cli.sweep import expand_grid; "
            f"print(json.dumps([j.cfg.run_id() for j in expand_grid(*{GRID!r}, Path('x'))]))")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, cwd=ROOT, env=dict(os.environ, PYTHONHASHSEED="123"))
    assert json.loads(other.stdout) == ids
    base = resolve("ml-irl+soar", "Pendulum-v1", 0, 2000)
    assert resolve("ml-irl+soar", "Pendulum-v1", 0, 2000, device="cpu").run_id() == base.run_id()
    variants = [resolve("ml-irl", "Pendulum-v1", 0, 2000),
                resolve("ml-irl+soar", "Hopper-v5", 0, 2000),
                resolve("ml-irl+soar", "Pendulum-v1", 1, 2000),
                resolve("ml-irl+soar", "Pendulum-v1", 0, 3000),
                resolve("ml-irl+soar", "Pendulum-v1", 0, 2000, experts=8),
                resolve("ml-irl+soar", "Pendulum-v1", 0, 2000, critics=2),
                resolve("ml-irl+soar", "Pendulum-v1", 0, 2000, sigma=0.5)]
    for field, value in (("loop", "rollouts"), ("sac", "critic_lr"), ("sac", "batch_size")):
        cfg = resolve("ml-irl+soar", "Pendulum-v1", 0, 2000)
        obj = getattr(cfg, field)
        setattr(obj, value, getattr(obj, value) * 2)
        variants.append(cfg)
    cfg = resolve("ml-irl+soar", "Pendulum-v1", 0, 2000)
    cfg.method = {**cfg.method, next(iter(cfg.method)): "changed"}
    variants.append(cfg)
    all_ids = [base.run_id()] + [v.run_id() for v in variants]
    assert len(set(all_ids)) == len(all_ids)


# -------------------------------------------------------------------------- resume and skip
KILL_SCRIPT = """
import json, sys
from pathlib import Path
from soar_cli.sweep import Job, run_sweep
from soar_core.config import RunConfig
cfg = RunConfig.from_dict(json.loads(Path(sys.argv[1]).read_text()))
run_sweep([Job(cfg, Path(sys.argv[2]))], backend="local", workers=1, expert_root=Path(sys.argv[3]))
"""


def test_killed_local_run_resumes_from_checkpoint_without_duplicate_rows(tmp_path):
    n = 10
    job = tiny_job(tmp_path / "out", iterations=n)
    d = job.run_dir
    (tmp_path / "cfg.json").write_text(json.dumps(job.cfg.to_dict()))
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(tmp_path / "cfg.json"), str(d),
                             str(EXPERTS)], start_new_session=True, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:  # kill the sweep and its job (one process group) once a checkpoint is on disk
        deadline = time.time() + 180
        while time.time() < deadline and proc.poll() is None:
            curve = read_curve(d)
            if (d / CHECKPOINT).exists() and curve is not None and len(curve) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    time.sleep(0.3)
    rows_at_kill = len(read_curve(d))
    assert 2 <= rows_at_kill < n
    assert read_status(d)["state"] == "running"  # what a killed run leaves behind
    assert effective_state(d, set()) == "interrupted"
    res = runner.invoke(app, ["status", str(tmp_path / "out")])
    assert res.exit_code == 0 and "interrupted" in res.output and "resumes from" in res.output

    con, buf = console()
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=con)["done"] == 1
    assert "resuming 1 unfinished run(s)" in buf.getvalue()
    assert iterations(d) == list(range(1, n + 1))
    curve = read_curve(d)
    assert curve["step"].tolist() == [200 * i for i in range(1, n + 1)]
    assert curve["env_steps_total"].is_monotonic_increasing
    st = read_status(d)
    assert st["state"] == "done" and 1 <= st["resumed_from"] <= rows_at_kill
    log = (d / "log.txt").read_text()
    assert log.count("started:") == 1
    assert f"resumed from checkpoint at iteration {st['resumed_from']}/{n}" in log
    assert not (d / CHECKPOINT).exists()

    # a second invocation skips it and rewrites nothing; --force deletes and reruns it
    mtime = (d / "curve.parquet").stat().st_mtime_ns
    con, buf = console()
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=con)["done"] == 1
    assert "skipping 1 finished run(s)" in buf.getvalue()
    assert (d / "curve.parquet").stat().st_mtime_ns == mtime


def test_force_reruns_from_scratch(tmp_path):
    job = tiny_job(tmp_path, iterations=1)
    con, _ = console()
    run_sweep([job], backend="debug", expert_root=EXPERTS, console=con)
    (job.run_dir / "marker").write_text("old")
    assert run_sweep([job], backend="debug", force=True, expert_root=EXPERTS,
                     console=con)["done"] == 1
    assert not (job.run_dir / "marker").exists()
    assert (job.run_dir / "log.txt").read_text().count("started:") == 1


def test_live_run_is_never_started_twice_nor_deleted(tmp_path):
    job = tiny_job(tmp_path, iterations=1)
    d = job.run_dir
    write_status(d, "running")
    with run_lock(d) as got:  # as if another process were executing it
        assert got
        assert effective_state(d, set()) == "running"
        con, buf = console()
        res = run_sweep([job], backend="debug", force=True, expert_root=EXPERTS, console=con)
        assert res["running"] == 1 and "leaving 1 run(s) alone" in buf.getvalue()
        assert d.exists() and not (d / "curve.parquet").exists()
        # the job callable itself refuses to run a run that another process holds
        assert backends.RunJob(None)(job.cfg.to_dict(), str(d), str(EXPERTS)) == "busy"
    assert effective_state(d, set()) == "interrupted"


def test_slurm_job_liveness_from_squeue_ids(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    write_status(d, "running")
    (d / backends.JOB).write_text(json.dumps({"backend": "slurm", "job": "41_3"}))
    assert effective_state(d, {"41_3", "7"}) == "running"  # queued/running per squeue
    assert effective_state(d, {"7"}) == "interrupted"  # gone from the queue: resumable
    assert effective_state(d, None) == "running"  # squeue failed: assume alive


# ------------------------------------------------------------------- local pool and failure
def test_local_pool_bounded_and_one_failure_does_not_stop_the_rest(tmp_path):
    jobs = [tiny_job(tmp_path, seed=s, iterations=1) for s in range(3)]
    jobs[1].cfg.sac.hidden = (-1,)  # fails at construction, inside the job
    con, buf = console()
    res = run_sweep(jobs, backend="local", workers=2, expert_root=EXPERTS, console=con)
    assert res == {"done": 2, "running": 0, "failed": 1, "pending": 0}
    spans = []
    for j in jobs:
        st = read_status(j.run_dir)
        spans.append((st["started"], st.get("finished", st["time"])))
        assert json.loads((j.run_dir / backends.JOB).read_text())["backend"] == "local"
    most = max(sum(a <= t < b for a, b in spans) for t, _ in spans)
    assert 1 <= most <= 2, spans
    failed = read_status(jobs[1].run_dir)
    assert failed["state"] == "failed" and "negative dimension" in failed["error"]
    out = buf.getvalue()
    assert failed["log"] in out and "failed" in out
    assert "negative dimension" in Path(failed["log"]).read_text()


def test_cli_debug_backend_skip_status_and_failure_exit_code(tmp_path, monkeypatch):
    args = ["run", *PEND, "--seeds", "1", "--steps", "1000", "--backend", "debug",
            "--out", str(tmp_path)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    (d,) = tmp_path.glob("Pendulum-v1__ml-irl__s0__*")
    assert read_curve(d)["step"].tolist() == [1000]
    res = runner.invoke(app, args)
    assert res.exit_code == 0 and "skipping 1 finished run(s)" in res.output
    res = runner.invoke(app, ["status", str(tmp_path)])
    assert res.exit_code == 0 and "done 1 / running 0 / failed 0 / pending 0" in res.output

    import soar_core.runs.execute

    class Broken:  # seed 1's run breaks inside execute(); seed 0 is already done
        def __init__(self, *a, **k):
            raise RuntimeError("deliberate failure for the test")

    monkeypatch.setattr(soar_core.runs.execute, "Trainer", Broken)
    res = runner.invoke(app, [*args[:5], "--seeds", "0,1", *args[7:]])
    assert res.exit_code == 1, res.output
    assert "1 of 2 run(s) failed" in res.output and "Traceback" not in res.output
    (bad,) = tmp_path.glob("Pendulum-v1__ml-irl__s1__*")
    assert str(bad / "log.txt") in res.output.replace("\n", "")
    assert "deliberate failure" in (bad / "log.txt").read_text()


@pytest.mark.parametrize("extra,needle", [
    (["--partition", "gpu"], "--partition: only with --backend slurm"),
    (["--sbatch", "constraint=v100", "--backend", "debug"], "--sbatch: only with --backend slurm"),
    (["--backend", "slurm", "--workers", "2"], "--workers is for --backend local"),
    (["--backend", "slurm", "--sbatch", "=x"], "--sbatch expects KEY=VALUE"),
    (["--backend", "slurm", "--time-min", "0"], "--time-min must be positive"),
    (["--threads", "0"], "--threads must be positive"),
])
def test_cli_rejects_bad_backend_options(tmp_path, extra, needle):
    res = runner.invoke(app, ["run", *PEND, "--out", str(tmp_path), *extra])
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output
    assert not any(tmp_path.iterdir())


def test_slurm_backend_without_a_cluster_is_one_line_error(tmp_path, monkeypatch):
    monkeypatch.setattr(backends.shutil, "which", lambda name: None)
    res = runner.invoke(app, ["run", *PEND, "--steps", "1000", "--backend", "slurm",
                              "--out", str(tmp_path)])
    assert res.exit_code == 1 and "no sbatch/srun on this machine" in res.output
    assert not any(tmp_path.iterdir())  # nothing prepared


def test_dry_run_and_sbatch_parsing(tmp_path):
    res = runner.invoke(app, ["run", "--algos", "ml-irl,ml-irl+soar", "--envs", "Pendulum-v1",
                              "--seeds", "5", "--critics", "1,2,4,8", "--clip", "0.5,5,50",
                              "--experts", "1,16", "--backend", "slurm", "--parallel", "8",
                              "--dry-run", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    n = 5 * (2 + 2 * (1 + 3 * 3))  # L = 1 runs once: sigma changes nothing there
    assert f"{n} jobs" in res.output and "at most 8 at once" in res.output
    assert not any(tmp_path.iterdir())
    assert parse_sbatch(["constraint=v100", "--gres=gpu:1", "requeue"]) == {
        "constraint": "v100", "gres": "gpu:1", "requeue": True}
    with pytest.raises(UsageError):
        parse_sbatch(["=1"])


def test_outcome_and_status_read_files_only(tmp_path):
    jobs = [tiny_job(tmp_path, seed=s) for s in range(3)]
    for j in jobs:
        j.run_dir.mkdir(parents=True)
        (j.run_dir / "config.json").write_text(json.dumps(j.cfg.to_dict()))
    c = jobs[0].cfg
    pd.DataFrame({"env": c.env, "algo": c.algo, "seed": c.seed, "step": [200, 400],
                  "det_return": [-950.0, -900.0], "iteration": [1, 2]}).to_parquet(
        jobs[0].run_dir / "curve.parquet")
    write_status(jobs[0].run_dir, "done")
    write_status(jobs[1].run_dir, "failed", error="boom", log="/x/log.txt")
    res = runner.invoke(app, ["status", str(tmp_path)])
    assert res.exit_code == 1, res.output  # a failed run makes `soar status` exit non-zero
    assert "done 1 / running 0 / failed 1 / pending 1" in res.output
    assert "1 of 3 run(s) failed" in res.output
    assert "boom  log: /x/log.txt" in res.output and "-900.0" in res.output
    res = runner.invoke(app, ["status", str(tmp_path / "nope")])
    assert res.exit_code == 1 and "no results folder" in res.output
