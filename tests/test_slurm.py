"""`--backend slurm` against a real one-node SLURM cluster (started by conftest.slurm_partition).

Skipped, with the reason, where the cluster cannot start (not root, no apt-get).
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
import threading
import time

from conftest import EXPERTS, ROOT, tiny_job
from rich.console import Console

from soar_cli.backends import SlurmOptions
from soar_cli.sweep import SUBMITIT_DIR, run_sweep
from soar_core.data.done import read_curve, read_status
from soar_core.train.loop import CHECKPOINT


def soar(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "soar_cli.app", *args], capture_output=True,
                          text=True, timeout=600, cwd=ROOT,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))


def test_slurm_sweep_from_the_command_line(tmp_path, slurm_partition):
    out = tmp_path / "results"
    args = ["run", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--seeds", "2", "--steps", "1000",
            "--backend", "slurm", "--partition", slurm_partition, "--time-min", "10",
            "--parallel", "2", "--sbatch", "comment=soar-test", "--out", str(out)]
    res = soar(*args)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "submitted SLURM job" in res.stderr and "done 2 / running 0" in res.stderr
    runs = sorted(out.glob("Pendulum-v1__ml-irl__s*"))
    assert len(runs) == 2
    for d in runs:
        assert read_status(d)["state"] == "done"
        assert read_curve(d)["step"].tolist() == [1000]
    (sub,) = (out / SUBMITIT_DIR).glob("*_submission.sh")
    text = sub.read_text()
    for line in ("#SBATCH --array=0-1%2", "#SBATCH --comment=soar-test", "#SBATCH --time=10",
                 f"#SBATCH --partition={slurm_partition}", "#SBATCH --cpus-per-task=1",
                 "export OMP_NUM_THREADS=1"):
        assert line in text, text
    # the same command again submits nothing
    res = soar(*args)
    assert res.returncode == 0 and "skipping 2 finished run(s)" in res.stderr, res.stderr
    assert len(list((out / SUBMITIT_DIR).glob("*_submission.sh"))) == 1
    res = soar("status", str(out))
    assert res.returncode == 0 and "done 2 / running 0 / failed 0 / pending 0" in res.stdout


def test_preempted_job_is_requeued_and_resumes_from_its_checkpoint(tmp_path, slurm_partition):
    n = 12
    job = tiny_job(tmp_path, iterations=n)
    d = job.run_dir
    buf = io.StringIO()
    result: dict = {}
    opts = SlurmOptions(partition=slurm_partition, time_min=60)  # > 10 min: USR2 = preemption

    def sweep():
        result.update(run_sweep([job], backend="slurm", expert_root=EXPERTS, slurm=opts,
                                console=Console(file=buf, width=250)))

    t = threading.Thread(target=sweep, daemon=True)
    t.start()
    deadline = time.time() + 240
    while time.time() < deadline:
        st, curve = read_status(d), read_curve(d)
        if st.get("state") == "running" and (d / CHECKPOINT).exists() and \
                curve is not None and len(curve) >= 2:
            break
        assert t.is_alive(), buf.getvalue()
        time.sleep(0.1)
    else:
        raise AssertionError(f"the job never got going: {read_status(d)}\n{buf.getvalue()}")
    job_id = st["job"]
    rows_at_interrupt = len(curve)
    assert rows_at_interrupt < n, "finished before the interrupt"
    # what submitit's SlurmJob._interrupt() does: SIGTERM, then the preemption signal USR2;
    # a second apart, so that the run has checkpointed and stopped before USR2 comes (the race
    # a loaded machine hits): the job must still be requeued
    for sig in ("SIGTERM", "USR2"):
        subprocess.run(["scancel", job_id, "--signal", sig], check=True)
        time.sleep(1.0)
    t.join(300)
    assert not t.is_alive(), buf.getvalue()
    assert result["done"] == 1, buf.getvalue()

    curve = read_curve(d)
    assert curve["iteration"].tolist() == list(range(1, n + 1))  # no duplicate, none missing
    assert curve["step"].tolist() == [200 * i for i in range(1, n + 1)]
    st = read_status(d)
    assert st["state"] == "done" and st["restarts"] == 1, st
    assert 1 <= st["resumed_from"] <= rows_at_interrupt, st
    log = (d / "log.txt").read_text()
    assert log.count("started:") == 1, log
    assert "interrupted (preempted or timed out), requeued" in log, log
    assert f"resumed from checkpoint at iteration {st['resumed_from']}/{n}" in log, log
    (err,) = (tmp_path / SUBMITIT_DIR).glob(f"{job_id}_0_log.err")
    assert "this job is preempted" in err.read_text()


def test_expert_training_on_slurm_ends_in_demonstrations(tmp_path, slurm_partition):
    out = tmp_path / "experts"
    args = ["collect-experts", "--envs", "Pendulum-v1", "--backend", "slurm", "--partition",
            slurm_partition, "--time-min", "10", "--steps", "2200", "--episodes", "2",
            "--out", str(out)]
    res = soar(*args)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "submitted SLURM job" in res.stderr and "Pendulum-v1: 2 episodes" in res.stdout
    (run,) = (out / "_training").glob("Pendulum-v1__sac__s0__*")
    assert read_status(run)["state"] == "done" and (run / "agent.pt").exists()
    meta = (out / "Pendulum-v1" / "meta.json").read_text()
    assert "from-run" in meta and str(run) in meta
    status = soar("status", str(out / "_training"))
    assert status.returncode == 0 and "done 1 / running 0" in status.stdout
    again = soar(*args)  # the dataset exists: nothing is trained again
    assert again.returncode == 1 and "already exists" in again.stderr
