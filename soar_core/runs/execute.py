"""Running one resolved run to disk: its lock, stop signals, status, log and resume (`execute`),
or K seeds packed in one process (`execute_packed`)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from soar_core.config import RunConfig
from soar_core.data.done import CONFIG, done_problem, read_curve, read_status
from soar_core.data.experts import DEFAULT_ROOT
from soar_core.data.results import LOG, append_log, clean_temp_files, write_status
from soar_core.errors import SoarError
from soar_core.files import atomic_write_text
from soar_core.lazy import torch
from soar_core.runs import provenance
from soar_core.runs.resolve import verify_expert_data
from soar_core.train.loop import Interrupted, Trainer
from soar_core.train.packed import NotPackable, PackedTrainer


def is_done(run_dir: Path, cfg: RunConfig | None = None) -> bool:
    """Done as `data.done.done_problem` defines it (status done, and the whole curve of this run
    id, finite, up to the budget). A damaged (unreadable) status.json is decided from the curve:
    a complete curve of this configuration is kept and the status repaired, never retrained."""
    if done_problem(run_dir, cfg) is not None:
        return False
    if read_status(run_dir).get("state") == "unknown":
        with contextlib.suppress(OSError):
            write_status(run_dir, "done", rows=len(read_curve(run_dir)), repaired=True)
            log_event(run_dir, "status.json was unreadable; the curve is complete, so the run "
                               "counts as done (status repaired)")
    return True


log_event = append_log  # one writer of log.txt (results.append_log)


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2)
STOPS_OUTSIDE_TRAINING: list[int] = []  # stop signals a supervised child got when not training


def remember_stop(signum: int, frame: Any) -> None:
    """A supervised run's child, outside training: a stop signal is remembered, not fatal. One
    that comes before training starts stops the run at its first safe point; one that comes
    after (SLURM sends SIGTERM, then USR2) changes nothing, as the state is already safe."""
    STOPS_OUTSIDE_TRAINING.append(signum)


@contextlib.contextmanager
def deferred_stop_signals(trainer: Trainer | PackedTrainer) -> Iterator[dict[int, Any]]:
    """While the block runs, SIGTERM / SIGINT / SIGUSR1 / SIGUSR2 only ask the trainer to stop:
    it checkpoints at the next safe point (between two env steps, or at the iteration's end) and
    raises `Interrupted`. Yields the handlers that were there before (submitit's requeue handler
    among them), for the caller to hand the signal on to once the state is safe."""
    if threading.current_thread() is not threading.main_thread():
        yield {}
        return

    def ask_to_stop(signum: int, frame: Any) -> None:
        trainer.stop_signal = signum

    previous = {s: signal.signal(s, ask_to_stop) for s in STOP_SIGNALS}
    if STOPS_OUTSIDE_TRAINING:  # asked to stop while the trainer was being built
        trainer.stop_signal = STOPS_OUTSIDE_TRAINING.pop()
    try:
        yield previous
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def stop_when_orphaned(trainer: Trainer | PackedTrainer, owner: tuple[int, float | None] | None,
                       every_s: float = 2.0) -> Iterator[None]:
    """Local runs belong to the `soar run` that started them: when it is gone (killed), the run
    checkpoints at the next safe point and stops, and the next `soar run` resumes it."""
    if owner is None:
        yield
        return
    pid, started = owner
    done = threading.Event()

    def watch() -> None:
        while not done.wait(every_s):
            if not process_alive(pid, started):
                trainer.stop_reason = f"the `soar run` that started it (pid {pid}) is gone"
                trainer.stop_signal = signal.SIGTERM
                return

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    try:
        yield
    finally:
        done.set()


def proc_start(pid: int) -> float | None:
    """When process pid started (epoch seconds), from /proc; None where /proc cannot say;
    -1 for a zombie (dead, not yet reaped: a container's init may never reap it)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        if fields[0] in ("Z", "X"):
            return -1.0
        boot = next(float(ln.split()[1]) for ln in Path("/proc/stat").read_text().splitlines()
                    if ln.startswith("btime"))
        return boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def process_alive(pid: Any, started_by: float | None = None) -> bool:
    """pid is a live process on this host (zombies are dead), and, with `started_by`, one that
    started no later than that time (2 s slack), so a recycled pid is not mistaken for it."""
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # alive, someone else's
    start = proc_start(pid)
    if start == -1.0:
        return False
    return started_by is None or start is None or start <= started_by + 2.0


def _begin(cfg: RunConfig, d: Path, info: dict[str, Any]) -> str:
    """A run folder about to train: its config, a running status, no stale temp files.
    Returns where it runs (host, pid, job) for the log."""
    d.mkdir(parents=True, exist_ok=True)
    atomic_write_text(d / CONFIG, json.dumps(cfg.to_dict(), indent=2, default=str))
    write_status(d, "running", **info)
    clean_temp_files(d)
    where = " ".join(f"{k}={info[k]}" for k in ("host", "pid", "job") if info.get(k) is not None)
    return f" ({where})" if where else ""


def _log_start(trainer: Trainer, d: Path, info: dict[str, Any], where: str, expert_root: Path,
               packed_with: list[int] | None = None) -> None:
    """log.txt: a fresh start, or a resume and from where; `info` learns `resumed_from`;
    provenance.json: this attempt."""
    device = str(trainer.device)
    if trainer.device.type == "cuda":
        device += f" ({torch.cuda.get_device_name(trainer.device)})"
    repaired = provenance.start(d, trainer.cfg, expert_root, device, torch.get_num_threads(),
                                packed_with)
    if repaired:
        log_event(d, repaired)
    packed = f", packed with seeds {', '.join(map(str, packed_with))}" if packed_with else ""
    for note in trainer.notes:
        log_event(d, note)
    if trainer.rows or trainer.partial:  # a checkpoint was found: the curve goes on
        info["resumed_from"] = len(trainer.rows)
        write_status(d, "running", **info)
        inside = (f", step {trainer.partial['steps_done']} of iteration "
                  f"{trainer.partial['iteration'] + 1}" if trainer.partial else "")
        log_event(d, f"resumed from checkpoint at iteration {len(trainer.rows)}"
                     f"/{trainer.cfg.iterations}{inside}{packed}{where}")
    else:
        log_event(d, f"started: {trainer.cfg.iterations} iterations{packed}{where}")


def _record_interrupted(d: Path, e: Interrupted, why: str | None, info: dict[str, Any]) -> None:
    name = signal.Signals(e.signum).name
    log_event(d, f"{why or f'{name} received'}: checkpointed at {e.where}; the same `soar run` "
                 f"(or the requeued job) resumes from there")
    write_status(d, "pending", interrupted=name, **info)
    provenance.finish(d, "interrupted")


def _record_failed(d: Path, e: BaseException, info: dict[str, Any]) -> None:
    log_event(d, "failed:\n" + "".join(traceback.format_exception(e)))
    msg = str(e) if isinstance(e, SoarError) else f"{type(e).__name__}: {e}"
    write_status(d, "failed", error=msg.splitlines()[0] if msg else type(e).__name__,
                 log=str(d / LOG), **info)
    provenance.finish(d, "failed")


def _record_done(d: Path, df: Any, info: dict[str, Any]) -> None:
    final = float(df["det_return"].iloc[-1])
    write_status(d, "done", final_det_return=final, rows=len(df), finished=time.time(), **info)
    log_event(d, f"done: {len(df)} iterations, final det return {final:.1f}")
    provenance.finish(d, "done")


def _pass_on(e: Interrupted, previous: dict[int, Any]) -> None:
    """After a checkpoint: Ctrl-C goes on as KeyboardInterrupt; another stop signal goes to the
    handler that was there before (e.g. submitit's: requeue the job and exit)."""
    if e.signum == signal.SIGINT:
        raise KeyboardInterrupt from None
    handler = previous.get(e.signum)
    if callable(handler):
        handler(e.signum, None)


class StopRun(Exception):
    """Raised by an `on_iteration` callback (e.g. `soar tune`'s pruner): the run stops after that
    iteration, checkpointed and resumable (status pending, `stopped` says why), not failed."""


def execute(cfg_dict: dict[str, Any], run_dir: str, expert_root: str = str(DEFAULT_ROOT),
            info: dict[str, Any] | None = None,
            owner: tuple[int, float | None] | None = None,
            on_iteration: Callable[[dict[str, Any]], None] | None = None) -> str:
    """Run one configuration into run_dir (resuming a checkpoint there). Picklable for workers.

    Returns the final state; failures are recorded in status.json and log.txt, not raised, so
    one failing run never stops a sweep. `info` (host, pid, job id...) is kept in status.json;
    log.txt gets a line per attempt saying whether it started fresh or resumed, and where.
    """
    cfg = RunConfig.from_dict(cfg_dict)
    d = Path(run_dir)
    info = {"started": time.time(), **(info or {})}
    where = _begin(cfg, d, info)
    previous: dict[int, Any] = {}
    try:
        verify_expert_data(cfg, Path(expert_root))
        trainer = Trainer(cfg, d, Path(expert_root))
        _log_start(trainer, d, info, where, Path(expert_root))
        with deferred_stop_signals(trainer) as previous, stop_when_orphaned(trainer, owner):
            df = trainer.run(on_iteration)
    except Interrupted as e:  # checkpointed; resumable by the next `soar run` or the requeue
        _record_interrupted(d, e, trainer.stop_reason, info)
        _pass_on(e, previous)
        return "interrupted"
    except StopRun as e:
        if len(trainer.rows) >= trainer.cfg.iterations:  # stopped at its last row: it is done
            import pandas as pd

            trainer.finish()
            _record_done(d, pd.DataFrame(trainer.rows), info)
            return "done"
        trainer.checkpoint(trainer.wall())  # the iteration's row is kept
        log_event(d, f"stopped: {e}; checkpointed at iteration {len(trainer.rows)}, the same "
                     f"`soar run` resumes it")
        write_status(d, "pending", stopped=str(e), **info)
        provenance.finish(d, "stopped")
        return "stopped"
    except Exception as e:  # recorded for the outcome table; the sweep goes on
        _record_failed(d, e, info)
        return "failed"
    _record_done(d, df, info)
    return "done"


def execute_packed(cfg_dicts: list[dict[str, Any]], run_dirs: list[str],
                   expert_root: str = str(DEFAULT_ROOT), info: dict[str, Any] | None = None,
                   owner: tuple[int, float | None] | None = None) -> dict[str, str]:
    """`execute` for K seeds of one configuration trained together (`--seeds-per-job K`):
    each seed keeps its own run folder, status, log and checkpoint, as a single run would.
    Returns each run folder's final state. Seeds that cannot step together (resumed from
    checkpoints at different points) run one after the other instead."""
    cfgs = [RunConfig.from_dict(c) for c in cfg_dicts]
    dirs = [Path(r) for r in run_dirs]
    if len(cfgs) == 1:
        return {run_dirs[0]: execute(cfg_dicts[0], run_dirs[0], expert_root, info, owner)}
    infos = [{"started": time.time(), "packed": len(cfgs), **(info or {})} for _ in cfgs]
    wheres = [_begin(c, d, i) for c, d, i in zip(cfgs, dirs, infos, strict=True)]
    states = {r: "failed" for r in run_dirs}
    previous: dict[int, Any] = {}
    try:
        for c in cfgs:
            verify_expert_data(c, Path(expert_root))
        try:
            trainer = PackedTrainer(cfgs, dirs, Path(expert_root))
        except NotPackable as e:
            for k, d in enumerate(dirs):
                for note in (e.notes[k] if e.notes else []):  # the unpacked run will not see it
                    log_event(d, note)
                log_event(d, f"not packed ({e}): the seeds run one after the other")
            return {r: execute(c, r, expert_root, info, owner)
                    for c, r in zip(cfg_dicts, run_dirs, strict=True)}
        seeds = [c.seed for c in cfgs]
        for t, d, i, w in zip(trainer.trainers, dirs, infos, wheres, strict=True):
            _log_start(t, d, i, w, Path(expert_root), packed_with=seeds)

        def failed(k: int, e: Exception) -> None:
            _record_failed(dirs[k], e, infos[k])

        with deferred_stop_signals(trainer) as previous, stop_when_orphaned(trainer, owner):
            curves = trainer.run(on_failed=failed)
    except Interrupted as e:
        for d, i in zip(dirs, infos, strict=True):
            if read_status(d).get("state") != "failed":
                _record_interrupted(d, e, trainer.stop_reason, i)
                states[str(d)] = "interrupted"
        _pass_on(e, previous)
        return states
    except Exception as e:  # the whole pack failed (e.g. its expert data)
        for d, i in zip(dirs, infos, strict=True):
            _record_failed(d, e, i)
        return states
    for r, d, i, df in zip(run_dirs, dirs, infos, curves, strict=True):
        if df is not None:
            _record_done(d, df, i)
            states[r] = "done"
    return states
