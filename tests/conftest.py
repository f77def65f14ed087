"""Shared fixtures: tiny run configurations, and a real one-node SLURM cluster for test_slurm.py.

The cluster is started once per session, only if a test asks for `slurm_partition`, with the
scripts copied into tests/slurm/ (from ../shared/slurm). Starting it needs root (apt-get install
on a fresh machine, then the daemons); where it cannot start the SLURM tests are skipped with the
reason (`make test` runs pytest with -rs, so the reason is printed). SOAR_REQUIRE_SLURM=1 turns
that skip into a failure. The cluster is stopped at the end of the session if this session
started it (LOCAL_SLURM_KEEP=1 keeps it).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from soar_cli.sweep import Job
from soar_core.runs.resolve import resolve

ROOT = Path(__file__).resolve().parents[1]
EXPERTS = ROOT / "expert_data"
SCRIPTS = Path(os.environ.get("LOCAL_SLURM_SCRIPTS", Path(__file__).resolve().parent / "slurm"))
SLURM_DIR = Path(os.environ.get("LOCAL_SLURM_DIR", "/tmp/local-slurm"))

TINY_LOOP = dict(iteration_steps=200, start_steps=100, update_after=100, rollouts=2,
                 eval_episodes=2, horizon=50, checkpoint_every=1)


def tiny_job(out: Path, algo: str = "ml-irl", seed: int = 0, iterations: int = 2,
             **loop) -> Job:
    """A Pendulum-v1 run of `iterations` x 200 steps that checkpoints every iteration."""
    cfg = resolve(algo, "Pendulum-v1", seed, 200 * iterations)
    for k, v in {**TINY_LOOP, **loop}.items():
        setattr(cfg.loop, k, v)
    cfg.sac.hidden, cfg.sac.batch_size = (32, 32), 16
    return Job(cfg, out / cfg.dirname())


def _cluster_up() -> bool:
    pid_file = SLURM_DIR / "run" / "slurmctld.pid"
    try:
        pid = pid_file.read_text().strip()
        return Path(f"/proc/{pid}/comm").read_text().strip() == "slurmctld"
    except OSError:
        return False


def _unavailable(reason: str):
    if os.environ.get("SOAR_REQUIRE_SLURM") == "1":
        pytest.fail(f"SLURM required (SOAR_REQUIRE_SLURM=1) but {reason}")
    print(f"\nSLURM tests SKIPPED: {reason}")
    pytest.skip(f"real SLURM cluster unavailable: {reason}")


@pytest.fixture(scope="session")
def slurm_partition():
    if os.geteuid() != 0:
        _unavailable("starting the local cluster needs root (apt-get install, daemons)")
    start = SCRIPTS / "start-local-slurm.sh"
    if not start.exists():
        _unavailable(f"no {start}")
    was_up, existed = _cluster_up(), SLURM_DIR.exists()
    env = dict(os.environ, LOCAL_SLURM_DIR=str(SLURM_DIR))
    try:
        proc = subprocess.run(["bash", str(start)], env=env, capture_output=True, text=True,
                              timeout=600)
    except subprocess.TimeoutExpired:
        proc = None
    if proc is None or proc.returncode != 0:
        if not was_up:
            subprocess.run(["bash", str(SCRIPTS / "stop-local-slurm.sh")], env=env, timeout=120,
                           capture_output=True)
        tail = "timed out" if proc is None else proc.stderr.strip()[-1500:]
        _unavailable(f"start-local-slurm.sh failed: {tail}")
    os.environ["SLURM_CONF"] = str(SLURM_DIR / "etc" / "slurm.conf")  # sbatch/sacct need it
    yield proc.stdout.split()[-1]
    if not was_up and os.environ.get("LOCAL_SLURM_KEEP") != "1":
        stop = ["bash", str(SCRIPTS / "stop-local-slurm.sh")] + ([] if existed else ["--purge"])
        subprocess.run(stop, env=env, timeout=180, capture_output=True)
