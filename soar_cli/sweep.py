"""Sweeps: expand algos x envs x seeds (x experts x L x sigma) into runs, skip finished ones,
resume interrupted ones, run the rest on a backend (see `soar_cli.backends`).

A run's identity is the hash of its resolved configuration, so its folder is the same in every
invocation: re-running a sweep skips runs that are done, resumes unfinished ones from their
latest checkpoint in that folder, and leaves runs that are live elsewhere alone. `force` deletes
a (non-live) run's folder first. The progress display and the outcome table read each run's
status and curve files, so they work the same whatever runs the jobs, and `soar status` shows
a sweep running elsewhere.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table

from soar_cli.backends import (
    SlurmOptions,
    Task,
    check_slurm,
    effective_state,
    is_live,
    run_debug,
    run_local,
    run_slurm,
    slurm_jobs_alive,
)
from soar_core.config import RunConfig
from soar_core.data.done import CONFIG, read_curve, read_json_object, read_status, run_curve_problem
from soar_core.data.experts import expert_warnings
from soar_core.data.results import LOG, write_status
from soar_core.errors import SoarError, UsageError
from soar_core.files import atomic_write_text
from soar_core.methods import parse_algo
from soar_core.runs.execute import is_done
from soar_core.runs.overrides import apply, check_inert, check_keys, differences
from soar_core.runs.resolve import check_expert, resolve
from soar_core.train.loop import CHECKPOINT

BACKENDS = ("local", "slurm", "debug")
SUBMITIT_DIR = "_submitit"  # beside the run folders: submitit's pickles and job logs
FULL_TABLE_MAX = 40  # bigger sweeps list only the runs that are not done


@dataclass
class Job:
    cfg: RunConfig
    run_dir: Path
    changed: dict[str, Any] = field(default_factory=dict)  # --set values unlike the preset's


def expand_grid(algos: list[str], envs: list[str], seeds: list[int], steps: int | None,
                experts: list[int], critics: list[int] | None, clips: list[float] | None,
                out: Path, device: str = "auto", expert_root: Path = Path("expert_data"),
                critic_rewards: list[str] | None = None,
                precisions: list[str] | None = None,
                sets: list[tuple[str, list[str]]] | None = None,
                ensembles: list[str] | None = None) -> list[Job]:
    """Every grid point once; the L and sigma axes multiply +soar methods only, the
    critic-reward axis the methods it applies to (others run `learned` only; asking only for
    `env` on such a method is an error); each `--set` key's values are one more axis."""
    sets = sets or []
    check_keys(sets, algos)
    if clips and critics and set(critics) == {1} and any(parse_algo(a).soar for a in algos):
        raise UsageError("--clip changes nothing with --critics 1 (L = 1: one critic pair has no "
                         "ensemble std to clip); it would only rename the same runs")
    assignments = [dict(zip([k for k, _ in sets], combo, strict=True))
                   for combo in itertools.product(*[values for _, values in sets])]
    jobs: dict[str, Job] = {}
    critic_rewards = critic_rewards or ["learned"]
    for algo in algos:
        a = parse_algo(algo)
        rewards = critic_rewards if a.method.env_critics_apply or critic_rewards == ["env"] \
            else ["learned"]
        for env, seed, n_exp, reward, precision, ensemble in itertools.product(
                envs, seeds, experts, rewards, precisions or ["fp32"],
                ensembles or ["independent"]):
            for L in (critics or [None]) if a.soar else [None]:
                # with one pair there is no ensemble std to clip: sigma would only rename it
                axis = (clips or [None])[:1] if L == 1 else clips or [None]
                for clip in axis if a.soar else [None]:
                    preset = resolve(algo, env, seed, steps, n_exp, L, clip, device,
                                     expert_root, reward, precision, ensemble)
                    for assignment in assignments:
                        cfg = apply(preset, assignment)
                        check_inert(cfg, assignment)
                        jobs.setdefault(cfg.run_id(), Job(cfg, out / cfg.dirname(),
                                                          differences(cfg, preset)))
    return list(jobs.values())


# ------------------------------------------------------------------------ tables and counts
COUNT_KEYS = ("done", "running", "failed", "pending")


def states_of(run_dirs: list[Path], alive: set[str] | None = None) -> dict[Path, str]:
    """Each run's effective state; `alive` as for `backends.is_live` (None: trust SLURM runs)."""
    return {d: effective_state(d, alive) for d in run_dirs}


def counts(run_dirs: list[Path], states: dict[Path, str] | None = None) -> dict[str, int]:
    """done / running / failed / pending; an interrupted run (resumable) counts as pending."""
    states = states if states is not None else states_of(run_dirs)
    c = dict.fromkeys(COUNT_KEYS, 0)
    for d in run_dirs:
        s = states[d]
        c[s if s in c else "pending"] += 1
    return c


def summary_line(run_dirs: list[Path], states: dict[Path, str]) -> str:
    text = " / ".join(f"{k} {v}" for k, v in counts(run_dirs, states).items())
    stale = sum(s == "interrupted" for s in states.values())
    return text + (f" ({stale} interrupted: the same `soar run` resumes them)" if stale else "")


def _total_steps(d: Path, planned: dict[Path, dict] | None = None) -> int | None:
    """The run's step budget: its config's, else (no folder yet) the study plan's."""
    try:
        saved = json.loads((d / CONFIG).read_text())
        return int(saved.get("config", saved)["steps"])  # a run's config, or a training's sidecar
    except (OSError, ValueError, KeyError, TypeError):
        return (planned or {}).get(d, {}).get("steps")


def _note(d: Path, state: str, st: dict) -> str:
    if state == "failed":
        return st.get("error", "") + (f"  log: {st['log']}" if st.get("log") else "")
    if state == "incomplete":
        return f"status says done but {run_curve_problem(d)}: the next run redoes it"
    if state == "unknown":
        return (f"status.json is damaged and the curve is not complete ({run_curve_problem(d)}): "
                f"the next run resumes it")
    if state == "interrupted":
        if (d / CHECKPOINT).exists():
            return "resumes from its checkpoint"
        return "no checkpoint yet: restarts from scratch"
    if state == "running":
        where = " ".join(str(st[k]) for k in ("job", "host") if st.get(k))
        resumed = f", resumed at iteration {st['resumed_from']}" if st.get("resumed_from") else ""
        return where + resumed
    if state == "pending" and st.get("requeued"):
        return "requeued (preempted or timed out)"
    if state == "pending" and not d.exists():  # `soar status --study`: planned, never launched
        return "not started (no run folder yet)"
    return ""


def _speed(curve: Any, total: int | None) -> str:
    """Policy-phase steps/s over the run so far, and the time left at that rate."""
    step, wall = float(curve["step"].iloc[-1]), float(curve["wall_time_s"].iloc[-1])
    if wall <= 0:
        return ""
    rate = step / wall
    left = "" if not total else \
        f", ETA {time.strftime('%H:%M:%S', time.gmtime(max(total - step, 0) / rate))}"
    return f"{rate:.0f} steps/s{left}"


def outcome_table(run_dirs: list[Path], title: str = "runs",
                  states: dict[Path, str] | None = None,
                  planned: dict[Path, dict] | None = None) -> Table:
    """One row per run: state, progress and latest return, read from its files. `planned`: a
    study's plan (`--dry-run --json` records by run folder), for runs with no folder yet."""
    states = states if states is not None else states_of(run_dirs)
    rows = []
    for d in run_dirs:
        curve = read_curve(d)
        total = _total_steps(d, planned)
        step = ret = ""
        if curve is not None and len(curve):
            step, ret = str(int(curve["step"].iloc[-1])), f"{curve['det_return'].iloc[-1]:.1f}"
        note = _note(d, states[d], read_status(d))
        if total and states[d] != "done":
            step = f"{step or 0}/{total}"
        if states[d] == "running" and curve is not None and len(curve):
            note = ", ".join(filter(None, [note, _speed(curve, total)]))
        rows.append((d.name, states[d], step, ret, note))
    t = Table(title=title)
    # run ids and log paths are folded, never cut; the note column only where a run has one
    notes = any(r[4] for r in rows)
    for col in ("run", "state", "step", "det return") + (("note",) if notes else ()):
        t.add_column(col, overflow="fold")
    for r in rows:
        t.add_row(*(r if notes else r[:4]))
    return t


def status_records(run_dirs: list[Path], alive: set[str] | None = None,
                   planned: dict[Path, dict] | None = None) -> list[dict[str, Any]]:
    """`soar status --json`: what the outcome table shows, as data (a planned run with no folder
    yet: env, algo, seed and steps from `planned`, as in `outcome_table`)."""
    states = states_of(run_dirs, alive)
    out = []
    for d in run_dirs:
        curve, st = read_curve(d), read_status(d)
        last = curve.iloc[-1] if curve is not None and len(curve) else None
        cfg = read_json_object(d / "config.json") or (planned or {}).get(d, {})
        state, total = states[d], _total_steps(d, planned)
        step = None if last is None else int(last["step"])
        rate = None if last is None or float(last.get("wall_time_s", 0)) <= 0 else \
            step / float(last["wall_time_s"])
        out.append({
            "run": d.name, "path": str(d), "state": state,
            "counted_as": state if state in COUNT_KEYS else "pending",
            "env": cfg.get("env"), "algo": cfg.get("algo"), "seed": cfg.get("seed"),
            "step": step, "steps": total,
            "progress": None if step is None or not total else min(step / total, 1.0),
            "steps_per_s": rate,
            "eta_s": None if rate is None or not total or state == "done" else
            max(total - step, 0) / rate,
            "det_return": None if last is None else float(last["det_return"]),
            "error": st.get("error"), "log": str(d / "log.txt"), "note": _note(d, state, st)})
    return out


def print_outcome(console: Console, run_dirs: list[Path], title: str,
                  alive: set[str] | None = None,
                  planned: dict[Path, dict] | None = None) -> dict[str, int]:
    """The outcome table (big sweeps: only runs not done), the summary line; returns counts."""
    states = states_of(run_dirs, alive)
    shown = run_dirs
    if len(run_dirs) > FULL_TABLE_MAX:
        shown = [d for d in run_dirs if states[d] != "done"]
        title += f" ({len(run_dirs) - len(shown)} done runs not listed)"
    if shown:
        console.print(outcome_table(shown, title, states, planned))
    for d in run_dirs:  # unwrapped, so that each log path can be copied whole
        if states[d] == "failed":
            st = read_status(d)
            console.print(f"failed: {d.name}: {st.get('error', '?')}\n  log: {st.get('log', '-')}",
                          highlight=False, soft_wrap=True)
    console.print(summary_line(run_dirs, states))
    return counts(run_dirs, states)


class _Display:
    """Re-rendered by rich's refresh thread: counts plus the running runs' latest rows."""

    def __init__(self, dirs: list[Path]):
        self.dirs = dirs

    def __rich__(self):
        states = states_of(self.dirs)  # the sweep knows its SLURM jobs: no squeue per refresh
        running = [d for d in self.dirs if states[d] == "running"]
        head = summary_line(self.dirs, states) + sweep_speed(self.dirs, states)
        return Group(f"[bold]runs[/bold]: {head}", outcome_table(running, "running", states))


def sweep_speed(dirs: list[Path], states: dict[Path, str]) -> str:
    """", N steps/s in all, ETA ...": the running runs' rates summed, and the steps the sweep
    still has to do at that rate (as many runs at once as now)."""
    rate, left = 0.0, 0
    for d in dirs:
        total = _total_steps(d) or 0
        curve = read_curve(d) if states[d] != "done" else None
        step = int(curve["step"].iloc[-1]) if curve is not None and len(curve) else 0
        if states[d] != "done":
            left += max(total - step, 0)
        if states[d] == "running" and curve is not None and len(curve):
            wall = float(curve["wall_time_s"].iloc[-1])
            rate += step / wall if wall > 0 else 0.0
    if rate <= 0:
        return ""
    eta = time.strftime("%H:%M:%S", time.gmtime(left / rate))
    return f"; {rate:.0f} steps/s in all, sweep ETA {eta}"


# ------------------------------------------------------------------------------- the sweep
def _prepare(job: Job) -> Task:
    """The run's folder with its config and a pending status, so `soar status` sees it."""
    d = job.run_dir
    d.mkdir(parents=True, exist_ok=True)
    atomic_write_text(d / CONFIG, json.dumps(job.cfg.to_dict(), indent=2, default=str))
    write_status(d, "pending")
    return Task(job.cfg.to_dict(), d.resolve())


def packs_of(tasks: list[Task], per_job: int) -> list[list[Task]]:
    """Seeds of one configuration grouped `per_job` at a time (in grid order), to be trained
    together in one process; anything else that differs keeps runs in separate packs."""
    groups: dict[str, list[Task]] = {}
    for t in tasks:
        groups.setdefault(json.dumps({**t.cfg, "seed": None}, sort_keys=True, default=str),
                          []).append(t)
    return [g[i:i + per_job] for g in groups.values() for i in range(0, len(g), per_job)]


def run_sweep(jobs: list[Job], backend: str = "local", workers: int = 1, force: bool = False,
              expert_root: Path = Path("expert_data"), console: Console | None = None,
              threads: int | None = None, slurm: SlurmOptions | None = None,
              time_min: int | None = None, seeds_per_job: int = 1) -> dict[str, int]:
    """Run every job not already done; returns the outcome counts. Never raises for a run.

    threads: torch threads per job (default: 1 locally, `slurm.cpus` on SLURM, unchanged in
    debug). time_min: the local backend's per-job time limit (default: none in practice).
    seeds_per_job: seeds of one configuration trained together in one process (seed packing).
    """
    if backend not in BACKENDS:
        raise UsageError(f"backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    console = console or Console(stderr=True)
    slurm = slurm or SlurmOptions()
    checked: set[tuple[str, int]] = set()
    missing: dict[str, str] = {}  # env -> why: every env is named before anything starts
    for job in jobs:
        key = (job.cfg.env, job.cfg.experts)
        if key in checked or job.cfg.env in missing:
            continue
        try:
            if check_expert(job.cfg, expert_root):
                checked.add(key)
        except SoarError as e:
            missing[job.cfg.env] = str(e)
    if len(missing) == 1:
        raise SoarError(next(iter(missing.values())))
    absent = [e for e, why in missing.items() if why.startswith("no expert data")]
    if missing and len(absent) == len(missing):
        raise SoarError(f"no expert data for {', '.join(absent)} in {expert_root}: make it with "
                        f"`soar collect-experts --envs {','.join(absent)}`")
    if missing:
        make = (f"; make the missing ones with `soar collect-experts --envs {','.join(absent)}`"
                if absent else "")
        raise SoarError(f"expert data unusable for {len(missing)} envs: "
                        + "; ".join(f"{e}: {why}" for e, why in missing.items()) + make)
    for env in sorted({env for env, _ in checked}):  # usable data whose scores look wrong
        for w in expert_warnings(env, expert_root):
            console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    if backend == "slurm":
        check_slurm()
    dirs = [j.run_dir for j in jobs]
    alive = slurm_jobs_alive([d for d in dirs if d.exists()])
    todo, elsewhere, done, resumed = [], 0, 0, 0
    for job in jobs:
        d = job.run_dir
        if d.exists() and is_live(d, alive):  # never run or delete a run that is live elsewhere
            elsewhere += 1
            continue
        if force and d.exists():
            shutil.rmtree(d)
        elif is_done(d, job.cfg):
            done += 1
            continue
        elif d.exists() and read_status(d).get("state") in ("done", "unknown"):
            console.print(f"{d.name}: status.json says done but the curve is incomplete, or the "
                          f"status is damaged and the curve does not complete it: it runs again",
                          highlight=False, soft_wrap=True)
        resumed += (d / CHECKPOINT).exists()
        todo.append(job)
    if done:
        console.print(f"skipping {done} finished run(s); --force reruns them")
    if elsewhere:
        unsure = " (squeue failed, so their SLURM jobs count as alive)" if alive is None else ""
        console.print(f"leaving {elsewhere} run(s) alone: queued or running elsewhere{unsure}; "
                      f"`soar status` follows them")
    if resumed:
        console.print(f"resuming {resumed} unfinished run(s) from their checkpoints")
    if todo:
        packs = packs_of([_prepare(j) for j in todo], seeds_per_job)
        _execute(packs, backend, workers, expert_root.resolve(), console, threads, slurm,
                 time_min, dirs[0].parent / SUBMITIT_DIR)
    return print_outcome(console, dirs, "outcome", alive=None)


class _Follower:
    """Without a terminal (CI, a SLURM log, `| tee`): a line per finished iteration of every run,
    read from the runs' log.txt, so that a long sweep shows progress in any log."""

    def __init__(self, dirs: list[Path], console: Console, every_s: float = 2.0):
        self.dirs, self.console, self.every_s = dirs, console, every_s
        self.offsets = {d: _size(d / LOG) for d in dirs}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self) -> _Follower:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.poll()

    def _loop(self) -> None:
        while not self.stop.wait(self.every_s):
            self.poll()

    def poll(self) -> None:
        for d in self.dirs:
            try:
                with open(d / LOG, "rb") as f:
                    f.seek(self.offsets[d])
                    chunk = f.read()
            except OSError:
                continue
            complete = chunk[: chunk.rfind(b"\n") + 1]  # whole lines only
            self.offsets[d] += len(complete)
            for line in complete.decode(errors="replace").splitlines():
                if " iteration " in line:
                    self.console.print(f"{d.name}: {line.split(' ', 2)[-1]}", highlight=False,
                                       soft_wrap=True)


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


def _execute(packs: list[list[Task]], backend: str, workers: int, expert_root: Path,
             console: Console, threads: int | None, slurm: SlurmOptions, time_min: int | None,
             folder: Path) -> None:
    live = Live(_Display([t.run_dir for p in packs for t in p]), console=console,
                refresh_per_second=1,
                transient=True) if console.is_terminal else None

    def report(task: Task, state: str) -> None:
        if not live:
            console.print(f"{state}: {task.run_dir.name}", highlight=False)

    follow = contextlib.nullcontext() if live else _Follower(
        [t.run_dir for p in packs for t in p], console)
    if live:
        live.start()
    try:
        with follow:
            if backend == "debug":
                run_debug(packs, expert_root, report)
            elif backend == "local":
                run_local(packs, expert_root, folder, report, workers, threads or 1, time_min)
            else:
                run_slurm(packs, expert_root, folder, report, slurm, threads or slurm.cpus,
                          log=lambda m: console.print(m, highlight=False))
    finally:
        if live:
            time.sleep(0.05)
            live.stop()
