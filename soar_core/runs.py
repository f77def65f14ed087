"""From a grid point (algo, env, seed, ...) to a resolved `RunConfig`, and running one to disk."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from soar_core import provenance
from soar_core.config import CRITIC_REWARDS, LoopConfig, RunConfig
from soar_core.envs import env_info
from soar_core.errors import SoarError, UsageError, did_you_mean
from soar_core.experts import DEFAULT_ROOT, dataset_dir, fingerprint, load_expert
from soar_core.hyperparams import EnvHyperparams, env_hyperparams
from soar_core.lazy import torch
from soar_core.loop import Interrupted, Trainer
from soar_core.methods import SOAR_CRITICS, parse_algo
from soar_core.packed import NotPackable, PackedTrainer
from soar_core.results import (
    CONFIG,
    LOG,
    append_log,
    atomic_write_text,
    clean_temp_files,
    done_problem,
    read_curve,
    read_status,
    write_status,
)
from soar_core.sac import ENSEMBLES, PRECISIONS, SACConfig

MAX_CRITICS = 64  # 2L critic networks and 2L targets: beyond this a typo, not an ensemble


def resolve(algo: str, env: str, seed: int, steps: int | None = None, experts: int = 16,
            critics: int | None = None, sigma: float | None = None,
            device: str = "auto", expert_root: Path = DEFAULT_ROOT,
            critic_reward: str = "learned", precision: str = "fp32",
            ensemble: str = "independent") -> RunConfig:
    """The defaults, the env's table (`soar_core.hyperparams`), the method's table, then the
    explicit grid values on top.

    Without `critics`/`sigma`, a +soar method uses L = 4 and its per-env sigma; a base method is
    always L = 1 (the grid axes only multiply +soar methods). `critic_reward="env"` is the
    paper-code mode (critics on the stored env reward) where the method has one.
    """
    a = parse_algo(algo)
    if critic_reward not in CRITIC_REWARDS:
        raise UsageError(f"--critic-reward must be one of {', '.join(CRITIC_REWARDS)}, "
                         f"got '{critic_reward}'")
    if critic_reward == "env" and not a.method.env_critics_apply:
        raise UsageError(f"--critic-reward env does not apply to {a.name}: "
                         f"{a.method.env_critics_refusal}")
    if not a.method.imitation:  # RL on the true reward (expert training)
        critic_reward = "env"
    if precision not in PRECISIONS:
        raise UsageError(f"--precision must be one of {', '.join(PRECISIONS)}, got '{precision}'")
    if ensemble not in ENSEMBLES:
        raise UsageError(f"--ensemble must be one of {', '.join(ENSEMBLES)}, got '{ensemble}'")
    if ensemble != "independent" and precision != "fp32":
        raise UsageError(f"--ensemble {ensemble} runs in fp32 only (bf16 is the hand-written path's)")
    info = env_info(env)
    table = env_hyperparams(env)
    check_preset(env, table)
    loop = LoopConfig(**{"horizon": info.horizon, **table.loop})
    method_cfg = a.method.method_defaults(env)
    sac = SACConfig(**{**table.sac, **a.method.sac_overrides}, precision=precision,
                    ensemble=ensemble)
    if a.soar:
        sac.critics = SOAR_CRITICS if critics is None else critics
        sac.sigma = a.method.sigma_for(env) if sigma is None else sigma
    for name, value in (("steps", steps), ("experts", experts), ("critics", sac.critics)):
        if value is not None and value <= 0:
            raise UsageError(f"--{name} must be positive, got {value}")
    if not math.isfinite(sac.sigma) or sac.sigma < 0:
        raise UsageError(f"--clip must be a finite number >= 0, got {sac.sigma}")
    if sac.critics > MAX_CRITICS:
        raise UsageError(f"--critics must be at most {MAX_CRITICS}, got {sac.critics}")
    return RunConfig(env=env, algo=a.name, base_algo=a.method.name, soar=a.soar, seed=seed,
                     steps=steps or table.steps, experts=experts,
                     expert_data=fingerprint(env, expert_root) if a.method.needs_expert else "",
                     critic_reward=critic_reward,
                     sac=sac, loop=loop, method=method_cfg, device=device)


def check_preset(env: str, table: EnvHyperparams) -> None:
    """Every key of an env's table names a field: of LoopConfig / SACConfig, or of at least one
    method's Config. A misspelt key is an error naming the nearest valid one, never dropped."""
    from soar_core.methods import METHODS

    valid = {"loop": {f.name for f in dataclasses.fields(LoopConfig)},
             "sac": {f.name for f in dataclasses.fields(SACConfig)},
             "method": {f.name for m in METHODS.values() for f in dataclasses.fields(m.Config)}}
    for section in valid:
        values = getattr(table, section)
        for key in values:
            if key not in valid[section]:
                raise SoarError(f"hyperparameters of {env}: unknown key {section}.{key}"
                                f"{did_you_mean(key, sorted(valid[section]))}")


def check_expert(cfg: RunConfig, expert_root: Path = DEFAULT_ROOT) -> bool:
    """Fail before launching anything if the run's expert data is missing or unusable.
    Returns whether the run reads expert data at all."""
    if not parse_algo(cfg.algo).method.needs_expert:
        return False
    info = env_info(cfg.env)
    load_expert(cfg.env, expert_root, info.obs_dim, info.act_dim).first(cfg.experts)
    return True


def verify_expert_data(cfg: RunConfig, expert_root: Path) -> None:
    """The demonstrations on disk are the ones the run id names (their content hash), or the run
    is refused: data re-collected while a sweep was queued must never train under the old id."""
    if not cfg.expert_data:
        return
    now = fingerprint(cfg.env, expert_root)
    if now != cfg.expert_data:
        where = dataset_dir(cfg.env, expert_root) / "demos.npz"
        what = f"now {now}" if now else "now missing"
        raise SoarError(f"the expert data {where} changed since this run was planned (hash "
                        f"{cfg.expert_data} in its config, {what}); re-run `soar run` to plan runs "
                        f"on the data there now")


def is_done(run_dir: Path, cfg: RunConfig | None = None) -> bool:
    """Done as `results.done_problem` defines it (status done, and the whole curve of this run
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
