"""What runs a sweep's runs: the submitted callable, the three backends, and liveness checks.

The backend is always chosen explicitly (`--backend`), never detected: `srun` may exist on a
machine where no cluster answers.

- `RunJob` is the one callable every backend runs. It is importable by module name
  (`soar_cli.backends.RunJob`) so a SLURM job can unpickle it, and it is a submitit
  `Checkpointable`: on preemption or time-out submitit calls `RunJob.checkpoint()`, which returns a
  `DelayedSubmission` of itself with the same arguments; the job is requeued and the run resumes
  from `checkpoint.pt` (written atomically at iteration boundaries by `soar_core.train.loop.Trainer`).
  Iterations after the last checkpoint are redone, never duplicated: the curve is rewritten from
  the checkpoint's rows.
- `debug`: in this process, one run after the other (for tests and pdb).
- `local`: submitit's `LocalExecutor`. It would start every submitted job at once and kill each
  after `timeout_min` (2 minutes by default), so we bound it ourselves: at most `workers` jobs are
  submitted at a time and the next one is submitted when one finishes; `timeout_min` is always
  set (`LOCAL_TIMEOUT_MIN` unless `--time-min` says otherwise; a run that hits it is requeued
  from its checkpoint like on SLURM). Each job is its own process with `threads` torch threads.
- `slurm`: one job array per sweep (`executor.batch()`), at most `parallel` tasks at once
  (`slurm_array_parallelism`), always with a time limit.

Liveness. A run that is executing holds an exclusive `flock` on `run_dir/.lock` (released by the
kernel when its process dies, however it dies). The sweep also writes `run_dir/job.json` with the
backend's job id. A run whose status says "running" but whose lock is free and whose SLURM job
(if any) is gone was killed: it is resumable, shown as "interrupted", and the next `soar run`
resumes it. A run that is live (lock held, its status naming a live process on this host, or
its SLURM job still queued or running) is never started twice nor deleted by `--force`.

Local and SLURM runs train in a forked child of the job process (`RunJob(supervise=True)`), so
that a child killed by a signal is recorded with that signal; stop signals reach the child,
which checkpoints at a safe point (`soar_core.runs.execute.deferred_stop_signals`) before the job's own
handler (submitit's requeue) runs. Local runs also stop, after a checkpoint, when the
`soar run` that started them is gone.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import submitit

from soar_core.config import RunConfig
from soar_core.data.done import read_json_object, read_status
from soar_core.data.results import write_status
from soar_core.errors import SoarError, UsageError
from soar_core.files import atomic_write_text
from soar_core.runs.execute import (
    STOP_SIGNALS,
    execute_packed,
    is_done,
    log_event,
    proc_start,
    process_alive,
    remember_stop,
)

LOCK, JOB = ".lock", "job.json"
USR2_AFTER_TERM_S = 5.0  # how long a SLURM job whose run stopped on SIGTERM waits for the USR2
LOCAL_TIMEOUT_MIN = 30 * 24 * 60  # local runs: a month, i.e. no practical limit
SLURM_TIME_MIN = 24 * 60  # default --time-min on SLURM
FINAL = ("done", "failed")
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")  # set to the run's thread count


# --------------------------------------------------------------------------------- liveness
@contextlib.contextmanager
def run_lock(run_dir: Path) -> Iterator[bool]:
    """Hold the run's lock for the block; yields False (and holds nothing) if another has it."""
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / LOCK, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def lock_held(run_dir: Path) -> bool:
    """Someone holds the run's flock. Opened read-only, so a read-only results folder can be
    inspected (a flock needs no write access)."""
    try:
        fd = os.open(run_dir / LOCK, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


def owner_alive(st: dict[str, Any]) -> bool:
    """The process that status.json says is running the run is alive on this host (not this
    process): the second check behind the lock file, which a user can delete."""
    if st.get("state") != "running" or st.get("host") != socket.gethostname():
        return False
    if st.get("pid") == os.getpid():
        return False
    started = st.get("started")
    return process_alive(st.get("pid"), started if isinstance(started, int | float) else None)


def read_job(run_dir: Path) -> dict[str, Any]:
    """job.json ({} when missing or damaged: a run with no known job)."""
    return read_json_object(run_dir / JOB) or {}


def slurm_jobs_alive(run_dirs: list[Path]) -> set[str] | None:
    """Ids (`123`, `123_4`) of this user's queued or running SLURM jobs, for `is_live`.

    Empty when no run was submitted to SLURM or there is no squeue here (results copied off the
    cluster: nothing can be alive); None when squeue fails (unknown: is_live assumes alive).
    """
    if shutil.which("squeue") is None or not any(
            read_job(d).get("backend") == "slurm" for d in run_dirs):
        return set()
    try:
        out = subprocess.run(["squeue", "-h", "-r", "--me", "-o", "%i"], capture_output=True,
                             text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return set(out.stdout.split()) if out.returncode == 0 else None


def is_live(run_dir: Path, alive: set[str] | None) -> bool:
    """Executing now, or queued on SLURM. `alive` is `slurm_jobs_alive()` (None: unknown)."""
    if lock_held(run_dir) or owner_alive(read_status(run_dir)):
        return True
    job = read_job(run_dir)
    if job.get("backend") != "slurm" or read_status(run_dir).get("state") in FINAL:
        return False
    return True if alive is None else str(job.get("job")) in alive


def effective_state(run_dir: Path, alive: set[str] | None) -> str:
    """status.json's state, except that "running" with nothing alive behind it is "interrupted"."""
    state = read_status(run_dir).get("state", "pending")
    if state == "running" and not is_live(run_dir, alive):
        return "interrupted"
    if state in ("done", "unknown"):  # done only with a complete curve (runs.is_done)
        return "done" if is_done(run_dir) else ("incomplete" if state == "done" else "unknown")
    return state


# ------------------------------------------------------------------------- the job callable
def _job_info() -> dict[str, Any]:
    info: dict[str, Any] = {"host": socket.gethostname(), "pid": os.getpid()}
    if os.environ.get("SUBMITIT_EXECUTOR"):
        with contextlib.suppress(Exception):
            info["job"] = submitit.JobEnvironment().job_id
    if os.environ.get("SLURM_RESTART_COUNT"):
        info["restarts"] = int(os.environ["SLURM_RESTART_COUNT"])
    return info


class RunJob(submitit.helpers.Checkpointable):
    """One job: `RunJob(threads)(cfg_dict, run_dir, expert_root)` -> "done" | "failed" | "busy"
    | "interrupted" for one run, or, for a pack of seeds trained together (`--seeds-per-job`),
    `RunJob(threads)([cfg_dict, ...], [run_dir, ...], expert_root)` -> {run_dir: state}.

    Takes each run's lock (another live process on it -> "busy", nothing done there), skips a
    run that is already done, else executes the rest, resuming their checkpoints if any.
    """

    def __init__(self, threads: int | None = 1, supervise: bool = False,
                 owner: tuple[int, float | None] | None = None):
        self.threads, self.supervise, self.owner = threads, supervise, owner

    def __call__(self, cfg_dict: dict[str, Any] | list[dict[str, Any]],
                 run_dir: str | list[str], expert_root: str) -> str | dict[str, str]:
        single = isinstance(cfg_dict, dict)
        cfgs = [cfg_dict] if single else list(cfg_dict)
        dirs = [run_dir] if single else list(run_dir)
        states: dict[str, str] = {}
        with contextlib.ExitStack() as locks:
            todo = []
            for c, r in zip(cfgs, dirs, strict=True):
                d = Path(r)
                got = locks.enter_context(run_lock(d))
                if not got or owner_alive(read_status(d)):  # the lock file may have been deleted
                    states[r] = "busy"
                elif is_done(d, RunConfig.from_dict(c)):
                    states[r] = "done"
                else:
                    todo.append((c, r))
            if todo:
                todo_cfgs, todo_dirs = [c for c, _ in todo], [r for _, r in todo]
                states |= (self._supervised(todo_cfgs, todo_dirs, expert_root) if self.supervise
                           else self._execute(todo_cfgs, todo_dirs, expert_root))
        return states[dirs[0]] if single else states

    def _execute(self, cfgs: list[dict[str, Any]], dirs: list[str],
                 expert_root: str) -> dict[str, str]:
        if self.threads:
            import torch

            torch.set_num_threads(self.threads)
        return execute_packed(cfgs, dirs, expert_root, info=_job_info(), owner=self.owner)

    def _supervised(self, cfgs: list[dict[str, Any]], dirs: list[str],
                    expert_root: str) -> dict[str, str]:
        """Train in a forked child and wait for it, so that a run killed by a signal (the
        out-of-memory killer's SIGKILL, a segfault) is recorded with that signal and the last
        lines of its log. Stop signals are passed on to the child, which checkpoints; once it has,
        the signal's previous handler (submitit's requeue) runs here."""
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: train, report the states through the pipe, never return
            code = 1
            try:
                os.close(r)
                for s in STOP_SIGNALS:  # remembered outside training, deferred inside it
                    signal.signal(s, remember_stop)
                states = self._execute(cfgs, dirs, expert_root)
                os.write(w, json.dumps(states).encode())
                code = 0
            except BaseException:  # noqa: BLE001 (KeyboardInterrupt after a checkpoint, ...)
                with contextlib.suppress(Exception):
                    os.write(w, json.dumps(dict.fromkeys(dirs, "interrupted")).encode())
            finally:
                os._exit(code)
        os.close(w)
        received: list[int] = []

        def forward(signum: int, frame: Any) -> None:
            received.append(signum)
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signum)

        previous = {}
        if threading.current_thread() is threading.main_thread():
            previous = {s: signal.signal(s, forward) for s in STOP_SIGNALS}
        try:
            _, status = os.waitpid(pid, 0)
            with os.fdopen(r, "rb") as f:
                raw = f.read().decode()
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
        states: dict[str, str] = json.loads(raw) if raw else {}
        if os.WIFSIGNALED(status):
            return {d: _record_killed(Path(d), os.WTERMSIG(status), pid) for d in dirs}
        if ("interrupted" in states.values() and set(received) == {signal.SIGTERM}
                and previous and os.environ.get("SLURM_JOB_ID")):
            # SLURM's preemption (submitit's `_interrupt`) sends SIGTERM, then USR2, whose handler
            # requeues: the child may have checkpointed on the first before the second came.
            # Wait for it with submitit's handlers back in place; they requeue and exit.
            deadline = time.monotonic() + USR2_AFTER_TERM_S
            log_event(Path(dirs[0]), f"stopped on SIGTERM: waiting {USR2_AFTER_TERM_S:g} s for "
                                     f"SLURM's USR2 (requeue)")
            while time.monotonic() < deadline:
                time.sleep(0.05)
        if "interrupted" in states.values() and received:
            handler = previous.get(received[-1])
            if callable(handler):
                handler(received[-1], None)
        return {d: states.get(d) or _record_killed(Path(d), None, pid, os.WEXITSTATUS(status))
                for d in dirs}

    def checkpoint(self, cfg_dict: dict[str, Any] | list[dict[str, Any]],
                   run_dir: str | list[str],
                   expert_root: str) -> submitit.helpers.DelayedSubmission:
        """Preempted or timed out (submitit's signal handler): requeue the same call.

        The runs' own state is already on disk (checkpoint.pt), so nothing is pickled but the
        arguments; the requeued job resumes from there.
        """
        for r in [run_dir] if isinstance(run_dir, str) else run_dir:
            d = Path(r)
            with contextlib.suppress(OSError):
                log_event(d, f"interrupted (preempted or timed out), requeued: {_job_info()}")
                write_status(d, "pending", requeued=True, **_job_info())
        return super().checkpoint(cfg_dict, run_dir, expert_root)


def log_tail(run_dir: Path, n: int = 5) -> list[str]:
    try:
        return [ln for ln in (run_dir / "log.txt").read_text().splitlines() if ln.strip()][-n:]
    except OSError:
        return []


def _record_killed(run_dir: Path, sig: int | None, pid: int, code: int | None = None) -> str:
    """A run whose process died without recording an outcome: failed, with why and the tail of
    its log, in status.json and log.txt."""
    if sig is not None:
        name = signal.Signals(sig).name
        why = f"killed by {name} (signal {sig})" + (
            ": often the out-of-memory killer" if sig == signal.SIGKILL else "")
    else:
        why = f"exited with code {code} without recording an outcome"
    tail = log_tail(run_dir)
    with contextlib.suppress(OSError):
        log_event(run_dir, f"the run's process {pid} was {why}" if sig is not None else
                  f"the run's process {pid} {why}")
        write_status(run_dir, "failed", error=f"process {pid} {why}", log=str(run_dir / "log.txt"),
                     log_tail=tail, signal=sig)
    return "failed"


# ------------------------------------------------------------------------------- backends
@dataclass
class Task:
    """What a backend needs of one run."""

    cfg: dict[str, Any]
    run_dir: Path  # absolute


Report = Callable[[Task, str], None]  # called once per finished run with its final state


@dataclass
class SlurmOptions:
    partition: str | None = None
    time_min: int = SLURM_TIME_MIN
    cpus: int = 1
    gpus: int = 0
    mem_gb: float | None = None
    account: str | None = None
    qos: str | None = None
    parallel: int | None = None  # slurm_array_parallelism; None = submitit's default (256)
    sbatch: dict[str, Any] = field(default_factory=dict)  # extra #SBATCH lines
    max_timeouts: int = 5  # time-outs requeued before a run is given up (preemptions: always)

    def executor_parameters(self, threads: int) -> dict[str, Any]:
        p: dict[str, Any] = {
            "name": "soar", "timeout_min": self.time_min, "cpus_per_task": self.cpus,
            "slurm_setup": [f"export {v}={threads}" for v in THREAD_VARS],
        }
        optional = {"gpus_per_node": self.gpus or None, "mem_gb": self.mem_gb,
                    "slurm_partition": self.partition, "slurm_account": self.account,
                    "slurm_qos": self.qos, "slurm_array_parallelism": self.parallel,
                    "slurm_additional_parameters": dict(self.sbatch) or None}
        p.update({k: v for k, v in optional.items() if v is not None})
        return p


def parse_sbatch(items: list[str] | None) -> dict[str, Any]:
    """`--sbatch KEY=VALUE` (repeatable; `--sbatch requeue` for a bare flag) -> a dict."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip().lstrip("-").replace("-", "_")
        if not key:
            raise UsageError(f"--sbatch expects KEY=VALUE (e.g. constraint=v100), got '{item}'")
        out[key] = value if sep else True
    return out


def _write_job(task: Task, backend: str, job: submitit.Job) -> None:
    atomic_write_text(task.run_dir / JOB, json.dumps({
        "backend": backend, "job": job.job_id, "submitted": time.time(),
        "stdout": str(job.paths.stdout), "stderr": str(job.paths.stderr)}))


def _settle(task: Task, job: submitit.Job | None, why: str = "") -> str:
    """The run's final state after its job ended; a job that died without the run recording an
    outcome (killed, out of memory, timed out too often, broken environment) is marked failed."""
    st = read_status(task.run_dir)
    state = st.get("state")
    if state in FINAL:
        return state
    result, error = None, why
    if job is not None and job.paths.result_pickle.exists():
        job._results_timeout_s = 2
        try:
            result = job.result()
            if isinstance(result, dict):  # a pack's job: each run's own state
                result = result.get(str(task.run_dir))
        except Exception as e:  # the job raised outside execute(): keep its last line
            lines = [ln for ln in str(e).splitlines() if ln.strip()]
            error = lines[-1].strip() if lines else type(e).__name__
    if result == "busy":  # another process holds the run: it is not ours to settle
        return "running"
    if result == "interrupted" or (state == "pending" and st.get("interrupted")):
        return "pending"  # stopped by a signal after a checkpoint: the next run resumes it
    if result in FINAL:
        return result
    log = str(job.paths.stderr) if job is not None else str(task.run_dir / "log.txt")
    error = error or f"job {getattr(job, 'job_id', '?')} ended without finishing the run"
    write_status(task.run_dir, "failed", error=error, log=log)
    return "failed"


Pack = list[Task]  # seeds of one configuration trained in one job (`--seeds-per-job`)


def _submit(ex: submitit.Executor, job: RunJob, pack: Pack, expert_root: Path) -> submitit.Job:
    if len(pack) == 1:  # a single run keeps the single-run call
        return ex.submit(job, pack[0].cfg, str(pack[0].run_dir), str(expert_root))
    return ex.submit(job, [t.cfg for t in pack], [str(t.run_dir) for t in pack], str(expert_root))


def run_debug(packs: list[Pack], expert_root: Path, report: Report) -> None:
    for pack in packs:
        states = RunJob(threads=None)([t.cfg for t in pack], [str(t.run_dir) for t in pack],
                                      str(expert_root))
        for t in pack:
            report(t, states[str(t.run_dir)])


@contextlib.contextmanager
def _thread_env(threads: int) -> Iterator[None]:
    """OMP/MKL thread counts for the processes started inside the block (they copy os.environ)."""
    old = {k: os.environ.get(k) for k in THREAD_VARS}
    os.environ.update({k: str(threads) for k in THREAD_VARS})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def _stoppable() -> Iterator[None]:
    """SIGTERM and SIGHUP stop the pool like Ctrl-C does (its `finally` cancels the jobs), and
    SIGINT is handled even where this process was started with it ignored (`cmd &` in a script):
    the job processes inherit an ignored SIGINT, and submitit cancels local jobs with SIGINT."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    sigs = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: interrupt,
            signal.SIGHUP: interrupt}
    old = {s: signal.signal(s, h) for s, h in sigs.items()}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def _child_stderr(path: Path) -> Iterator[None]:
    """Processes started inside the block write their stderr to `path`: submitit's local job
    controller inherits ours and prints a traceback of its own when a job is cancelled."""
    sys.stderr.flush()
    saved, fd = os.dup(2), os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(fd)
        os.close(saved)


def run_local(packs: list[Pack], expert_root: Path, folder: Path, report: Report, workers: int,
              threads: int = 1, time_min: int | None = None, poll_s: float = 0.5) -> None:
    """At most `workers` submitit local jobs at once; the next is submitted when one ends."""
    ex = submitit.LocalExecutor(folder=folder)
    ex.update_parameters(timeout_min=time_min or LOCAL_TIMEOUT_MIN)
    queue, running = list(packs), {}
    owner = (os.getpid(), proc_start(os.getpid()))  # jobs stop if this sweep dies
    with _stoppable():
        try:
            while queue or running:
                while queue and len(running) < workers:
                    pack = queue.pop(0)
                    with _thread_env(threads), _child_stderr(folder / "controllers.log"):
                        job = _submit(ex, RunJob(threads, supervise=True, owner=owner), pack,
                                      expert_root)
                    running[job] = pack  # before anything else can fail: `finally` cancels it
                    for t in pack:
                        _write_job(t, "local", job)
                for job, pack in list(running.items()):
                    if job.done():
                        del running[job]
                        for t in pack:
                            report(t, _settle(t, job))
                time.sleep(poll_s)
        finally:  # interrupted (Ctrl-C, SIGTERM, an error): stop our jobs; runs stay resumable
            for job in running:
                job.cancel(check=False)


def check_slurm() -> None:
    if shutil.which("sbatch") is None or shutil.which("srun") is None:
        raise SoarError("--backend slurm: no sbatch/srun on this machine (is this a SLURM login "
                        "node, and is SLURM_CONF set if the cluster needs it?)")


def run_slurm(packs: list[Pack], expert_root: Path, folder: Path, report: Report,
              opts: SlurmOptions, threads: int, log: Callable[[str], None] = print,
              poll_s: float = 2.0, sacct_every_s: float = 15.0, grace_s: float = 30.0) -> None:
    """One job array for all packs (a task each); waits for them, settling each run as its job
    ends."""
    check_slurm()
    ex = submitit.AutoExecutor(folder=folder, cluster="slurm",
                               slurm_max_num_timeout=opts.max_timeouts)
    try:
        ex.update_parameters(**opts.executor_parameters(threads))
    except ValueError as e:
        raise UsageError(f"SLURM options: {str(e).splitlines()[0]}") from None
    try:
        with ex.batch():
            jobs = [_submit(ex, RunJob(threads, supervise=True), pack, expert_root)
                    for pack in packs]
    except Exception as e:  # sbatch refused (bad partition, account, limits...)
        lines = [ln for ln in str(e).splitlines() if ln.strip()]
        raise SoarError(f"sbatch failed: {lines[-1] if lines else type(e).__name__}") from None
    for pack, job in zip(packs, jobs, strict=True):
        for t in pack:
            _write_job(t, "slurm", job)
    array = jobs[0].job_id.split("_")[0]
    runs = sum(len(p) for p in packs)
    what = f"{runs} run(s)" if runs == len(jobs) else f"{runs} runs in {len(jobs)} packed jobs"
    log(f"submitted SLURM job {array}: {what}, at most "
        f"{min(len(jobs), opts.parallel or 256)} at once; logs in {folder}")
    with _stoppable():
        try:
            _wait_slurm(dict(zip(jobs, packs, strict=True)), report, poll_s, sacct_every_s,
                        grace_s)
        except KeyboardInterrupt:
            log(f"stopped waiting; job {array} goes on on the cluster (`soar status DIR` follows "
                f"it, `scancel {array}` stops it, the same `soar run` resumes)")
            raise


def _wait_slurm(pending: dict[submitit.Job, Pack], report: Report, poll_s: float,
                sacct_every_s: float, grace_s: float) -> None:
    """Until every run is settled: done/failed in its status, a result pickle, or a job that
    sacct has shown ended for `grace_s` (sacct lags the files; requeues pass through states)."""
    watcher = next(iter(pending)).watcher
    for job in pending:
        watcher.register_job(job.job_id)
    last_sacct, ended_since = 0.0, {}
    while pending:
        if time.time() - last_sacct > sacct_every_s:
            watcher.update()  # one sacct call for all jobs: catches jobs that died silently
            last_sacct = time.time()
        for job, pack in list(pending.items()):
            if watcher.is_done(job.job_id, mode="cache"):
                ended_since.setdefault(job.job_id, time.time())
            else:
                ended_since.pop(job.job_id, None)
            ended = job.job_id in ended_since
            if (all(read_status(t.run_dir).get("state") in FINAL for t in pack)
                    or job.paths.result_pickle.exists()
                    or (ended and time.time() - ended_since[job.job_id] > grace_s)):
                del pending[job]
                why = f"SLURM job {job.job_id} ended: {watcher.get_state(job.job_id, 'cache')}" \
                    if ended else ""
                for t in pack:
                    report(t, _settle(t, job, why))
        time.sleep(poll_s)
