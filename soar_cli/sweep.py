"""Sweeps: expand algos x envs x seeds (x L x sigma) into runs, skip finished ones, run the rest.

Backends: `debug` runs in this process (for tests and pdb); `local` runs each job in its own
process, at most `workers` at a time, each with one torch thread. The display reads each run's
curve file, so it works the same whatever runs the jobs.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table

from soar_core.config import RunConfig
from soar_core.methods import parse_algo
from soar_core.results import read_curve, read_status
from soar_core.runs import check_expert, execute, is_done, resolve

BACKENDS = ("local", "debug")


@dataclass
class Job:
    cfg: RunConfig
    run_dir: Path


def expand_grid(algos: list[str], envs: list[str], seeds: list[int], steps: int | None,
                experts: list[int], critics: list[int] | None, clips: list[float] | None,
                out: Path, device: str = "auto") -> list[Job]:
    """Every grid point once; the L and sigma axes multiply +soar methods only."""
    jobs: dict[str, Job] = {}
    for algo in algos:
        soar = parse_algo(algo).soar
        for env in envs:
            for seed in seeds:
                for n_exp in experts:
                    for L in (critics or [None]) if soar else [None]:
                        for clip in (clips or [None]) if soar else [None]:
                            cfg = resolve(algo, env, seed, steps, n_exp, L, clip, device)
                            jobs.setdefault(cfg.run_id(), Job(cfg, out / cfg.dirname()))
    return list(jobs.values())


def _init_worker(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def outcome_table(run_dirs: list[Path], title: str = "runs") -> Table:
    """One row per run: state, progress and latest return, read from its files."""
    t = Table(title=title)
    for col in ("run", "state", "step", "det return", "note"):
        t.add_column(col)
    for d in run_dirs:
        st = read_status(d)
        curve = read_curve(d)
        step = ret = ""
        if curve is not None and len(curve):
            step, ret = str(int(curve["step"].iloc[-1])), f"{curve['det_return'].iloc[-1]:.1f}"
        note = st.get("error", "") + (f"  log: {st['log']}" if st.get("log") else "")
        t.add_row(d.name, st.get("state", "?"), step, ret, note)
    return t


def counts(run_dirs: list[Path]) -> dict[str, int]:
    c = {"done": 0, "running": 0, "failed": 0, "pending": 0}
    for d in run_dirs:
        s = read_status(d).get("state", "pending")
        c[s if s in c else "pending"] += 1
    return c


class _Display:
    """Re-rendered by rich's refresh thread: counts plus the running runs' latest rows."""

    def __init__(self, dirs: list[Path]):
        self.dirs = dirs

    def __rich__(self):
        c = counts(self.dirs)
        head = " / ".join(f"{k} {v}" for k, v in c.items())
        running = [d for d in self.dirs if read_status(d).get("state") == "running"]
        return Group(f"[bold]runs[/bold]: {head}", outcome_table(running, "running"))


def run_sweep(jobs: list[Job], backend: str = "local", workers: int = 1, force: bool = False,
              expert_root: Path = Path("expert_data"), console: Console | None = None,
              threads: int = 1) -> dict[str, int]:
    """Run every job not already done; returns the outcome counts. Never raises for a run."""
    console = console or Console(stderr=True)
    for job in jobs:  # fail fast on missing/corrupt expert data, before anything starts
        check_expert(job.cfg, expert_root)
    todo = []
    for job in jobs:
        if force and job.run_dir.exists():
            shutil.rmtree(job.run_dir)
        if not is_done(job.run_dir):
            todo.append(job)
    skipped = len(jobs) - len(todo)
    if skipped:
        console.print(f"skipping {skipped} finished run(s); --force reruns them")
    dirs = [j.run_dir for j in jobs]
    live = Live(_Display(dirs), console=console, refresh_per_second=1, transient=True) \
        if console.is_terminal else None
    if live:
        live.start()
    try:
        if backend == "debug":
            for job in todo:
                state = execute(job.cfg.to_dict(), str(job.run_dir), str(expert_root))
                if not live:
                    console.print(f"{state}: {job.run_dir.name}")
        else:
            ctx = mp.get_context("spawn")
            with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                        initargs=(threads,)) as pool:
                futs = {pool.submit(execute, j.cfg.to_dict(), str(j.run_dir), str(expert_root)): j
                        for j in todo}
                for fut in cf.as_completed(futs):
                    state = fut.result() if fut.exception() is None else "failed"
                    if not live:
                        console.print(f"{state}: {futs[fut].run_dir.name}")
    finally:
        if live:
            time.sleep(0.05)
            live.stop()
    console.print(outcome_table(dirs, "outcome"))
    return counts(dirs)
