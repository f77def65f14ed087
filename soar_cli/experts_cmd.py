"""`soar collect-experts`: train SAC experts on the true reward and record their demonstrations
(or import them, or collect from a finished run), locally or on SLURM."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from soar_cli.common import (
    DEFAULT_ROOT,
    EXPERT_STEPS_PER_S,
    PAPER_EXPERT_ENVS,
    Account,
    Cpus,
    Gpus,
    MemGb,
    Parallel,
    Partition,
    Qos,
    Sbatch,
    TimeMin,
    at_most,
    err,
    finite,
    folder_option,
    one_line_errors,
    out,
    parse_list,
    positive_options,
    slurm_options,
)
from soar_core.errors import SoarError, UsageError


# ------------------------------------------------------------------------ collect-experts
@one_line_errors
def collect_experts(
    envs: Annotated[str | None, typer.Option("--envs", "--env",
                                             help="comma-separated Gymnasium ids")] = None,
    steps: Annotated[int | None, typer.Option(
        help="SAC training steps (default: the paper's, 1M Hopper, 3M other MuJoCo)")] = None,
    episodes: Annotated[int | None, typer.Option(
        help="mean-action demonstrations to save (default 64; with --import: all)")] = None,
    seed: Annotated[int, typer.Option(help="training seed (also seeds the random policy)")] = 0,
    backend: Annotated[str, typer.Option(
        help="local | debug (in this process) | slurm (one job per env, checkpointed and "
             "requeued like runs; `soar status OUT/_training` follows them)")] = "local",
    out_dir: Annotated[Path, typer.Option("--out", help="expert data folder")] = DEFAULT_ROOT,
    force: Annotated[bool, typer.Option(help="replace an existing dataset")] = False,
    from_checkpoint: Annotated[bool, typer.Option(
        help="stop early: demonstrations from the latest checkpoint of an unfinished training "
             "(the metadata records the steps actually trained)")] = False,
    until: Annotated[float | None, typer.Option(
        help="stop early at a gate: once the --episodes demonstrations of a checkpoint reach "
             "this mean return, every one the full T steps, they are saved and training stops "
             "(resumable)")] = None,
    import_paths: Annotated[list[Path] | None, typer.Option(
        "--import", help="import instead of training: the paper's folder with states.pt and "
                         "actions.pt (or the two files), a Minari dataset, or a .npz")] = None,
    expert_return: Annotated[float | None, typer.Option(
        help="with --import: the demonstrator's (deterministic) return, if known")] = None,
    export_minari: Annotated[Path | None, typer.Option(
        help="also write each dataset as a Minari dataset under this folder")] = None,
    from_run: Annotated[Path | None, typer.Option(
        help="instead of training: demonstrations from a finished run's kept agent (any "
             "`soar run`, e.g. --algos sac); its env is the run's")] = None,
    parallel: Parallel = None,
    partition: Partition = None,
    time_min: TimeMin = None,
    cpus: Cpus = None,
    gpus: Gpus = None,
    mem_gb: MemGb = None,
    account: Account = None,
    qos: Qos = None,
    sbatch: Sbatch = None,
    threads: Annotated[int | None, typer.Option(
        help="torch threads of a local training (default: torch's own, all cores)")] = None,
    dry_run: Annotated[bool, typer.Option(help="print the plan (envs, steps, rough time) and "
                                               "exit; nothing is trained")] = False,
    yes: Annotated[bool, typer.Option(
        "--yes", help="without a terminal, start a plan of more than an hour into the "
                      "checkout's expert_data/ (without --out)")] = False,
) -> None:
    """Train plain SAC on the true reward and record demonstrations with their returns.

    A re-run of the same command resumes an interrupted training (OUT/ENV/training/).
    With --import, demonstrations made elsewhere are checked and converted instead.
    """
    from soar_cli.sweep import BACKENDS
    from soar_core.data.envs import env_info
    from soar_core.data.experts import dataset_dir, load_expert, meta_warnings, read_carry
    from soar_core.demos.collect import RichProgress, collect_expert

    if backend not in BACKENDS:
        raise UsageError(f"--backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    slurm = slurm_options(backend, parallel, partition, time_min, cpus, gpus, mem_gb, account,
                          qos, sbatch)
    if time_min is not None and backend != "slurm":
        raise UsageError("--time-min: only with --backend slurm (local training has no limit)")
    finite(until, "until")
    if until is not None and (from_checkpoint or import_paths or from_run or backend == "slurm"):
        raise UsageError("--until stops a local training at a gate: not with --from-checkpoint, "
                         "--import, --from-run or --backend slurm")

    def num(x) -> str:
        return "?" if x is None else f"{x:.1f}"

    def finish(e: str, data) -> None:
        m = data.meta
        src = m.get("expert_return_source", "?")
        out.print(f"{e}: {data.episodes} episodes ({data.steps:,} steps), expert "
                  f"{num(m.get('expert_return'))} ({src}; stochastic "
                  f"{num(m.get('expert_stochastic_return'))}), random "
                  f"{num(m.get('random_return'))}"
                  + (f", the paper's expert {m['paper_expert_return']:.1f}"
                     if m.get("paper_expert_return") else "")
                  + f" -> {dataset_dir(e, out_dir)}", highlight=False, soft_wrap=True)
        for w in meta_warnings(m):
            err.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
        if export_minari is not None:
            from soar_core.demos.importers import export_minari as to_minari

            out.print(f"{e}: Minari dataset -> {to_minari(data, e, export_minari, force)}",
                      highlight=False)

    if from_run is not None:
        from soar_core.demos.collect import collect_from_run

        if envs or import_paths or steps is not None or from_checkpoint:
            raise UsageError("--from-run takes the env from the run: no --envs, --import, "
                             "--steps or --from-checkpoint with it")
        at_most(episodes, "episodes")
        if episodes is not None and episodes <= 0:
            raise UsageError(f"--episodes must be positive, got {episodes}")
        folder_option(out_dir, "out")
        progress = RichProgress(err)
        data = collect_from_run(from_run, episodes or 64, seed, out_dir, force,
                                progress=progress)
        finish(data.meta["env"], data)
        return
    if envs is None and import_paths:
        raise UsageError("--import needs --env")
    if envs is None:  # the paper's experts that are not there yet
        from soar_core.demos.collect import expert_config, expert_steps

        todo = [e for e in PAPER_EXPERT_ENVS
                if force or not (dataset_dir(e, out_dir) / "demos.npz").exists()]
        # steps already trained: a committed carry's, where it is this configuration's
        done = {e: c.get("step", 0) if (c := read_carry(e, out_dir))
                and c.get("run_id") == expert_config(e, steps, seed).run_id() else 0 for e in todo}
        if not todo:
            out.print(f"every paper expert is in {out_dir} "
                      f"({', '.join(PAPER_EXPERT_ENVS)}); --force re-collects them")
            return
        hours = sum(max(0, (steps or expert_steps(e)) - done[e]) / EXPERT_STEPS_PER_S.get(e, 150)
                    for e in todo) / 3600
        plan = ", ".join(f"{e} ({(steps or expert_steps(e)):,} steps"
                         + (f", {done[e]:,} carried" if done[e] else "") + ")" for e in todo)
        err.print(f"--envs not given: training the paper's missing experts one after the "
                  f"other: {plan}; roughly {hours:.0f} h on one core of this kind of CPU "
                  f"(a re-run resumes)",
                  highlight=False, soft_wrap=True)
        envs = ",".join(todo)
    if steps is not None and steps <= 0:
        raise UsageError(f"--steps must be positive, got {steps}")
    if episodes is not None and episodes <= 0:
        raise UsageError(f"--episodes must be positive, got {episodes}")
    at_most(steps, "steps")
    at_most(episodes, "episodes")
    folder_option(out_dir, "out")
    finite(expert_return, "expert-return")
    env_list = parse_list(envs, str, "envs")
    for e in env_list:
        env_info(e)

    if import_paths:
        from soar_core.demos.importers import import_expert

        if len(env_list) != 1:
            raise UsageError("--import takes exactly one --env")
        if steps is not None:
            raise UsageError("--steps sets the training budget; it does not apply to --import")
        progress = RichProgress(err)
        progress.env = env_list[0]
        data, warns = import_expert(list(import_paths), env_list[0], out_dir, expert_return,
                                    episodes, force, seed, progress)
        for w in warns:
            err.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
        finish(env_list[0], data)
        return
    if expert_return is not None:
        raise UsageError("--expert-return applies to --import only (training measures it)")
    positive_options(("threads", threads))
    check_expert_plan(env_list, steps, seed, out_dir, dry_run, yes)
    if dry_run:
        return
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    existing = [e for e in env_list if (dataset_dir(e, out_dir) / "demos.npz").exists()]
    if existing and not force and export_minari is None:
        raise SoarError(f"expert data for {', '.join(existing)} already exists in {out_dir}: "
                        f"pass --force to replace it")
    if backend == "slurm":
        if from_checkpoint:
            raise UsageError("--from-checkpoint reads a local training; on SLURM a run that "
                             "stops resumes from its checkpoint when resubmitted")
        collect_on_slurm([e for e in env_list if e not in existing or force], steps,
                         episodes or 64, seed, out_dir, force, slurm, finish)
        return
    for e in env_list:
        if e in existing and not force:  # --export-minari of the data already there
            info = env_info(e)
            err.print(f"{e}: keeping the existing dataset (--force re-collects it)")
            finish(e, load_expert(e, out_dir, info.obs_dim, info.act_dim))
            continue
        progress = RichProgress(err)
        try:
            data = collect_expert(e, steps, episodes or 64, seed, out_dir, force, progress,
                                  from_checkpoint=from_checkpoint, until=until)
        finally:
            progress.close()
        finish(e, data)


def check_expert_plan(envs: list[str], steps: int | None, seed: int, out_dir: Path,
                      dry_run: bool, yes: bool) -> float:
    """The training plan, checked before anything trains: a budget that is all random warm-up
    (no SAC update would run, so the "expert" would be a random policy) is refused; with
    `dry_run` the plan is printed; a plan of more than an hour into the checkout's own
    expert_data/ without a terminal needs `--yes`. Returns its rough hours."""
    from soar_core.demos.collect import expert_config
    from soar_core.runs.provenance import ROOT

    plan, hours = [], 0.0
    for e in envs:
        cfg = expert_config(e, steps, seed)
        if cfg.steps <= cfg.loop.update_after:
            raise UsageError(f"--steps {cfg.steps:,} for {e} is all random warm-up (the first "
                             f"{cfg.loop.update_after:,} steps): no SAC update would run; give "
                             f"more than {cfg.loop.update_after:,}")
        h = cfg.steps / EXPERT_STEPS_PER_S.get(e, 150) / 3600
        hours += h
        plan.append(f"{e}: {cfg.steps:,} SAC steps (about {h:.1f} h on one core of this kind "
                    f"of CPU), seed {seed}")
    if dry_run:
        for line in plan:
            out.print(line, highlight=False)
        out.print(f"-> {out_dir}; roughly {hours:.1f} h in all (dry run: nothing trained)",
                  highlight=False)
        return hours
    into_checkout = out_dir.resolve() == (ROOT / "expert_data").resolve()
    if hours > 1 and into_checkout and not yes and not sys.stdin.isatty():
        raise UsageError(f"this plan trains for roughly {hours:.1f} h into the checkout's "
                         f"{out_dir}: pass --yes to start it without a terminal, or --out DIR "
                         f"(--dry-run shows the plan)")
    return hours


def collect_on_slurm(envs: list[str], steps: int | None, episodes: int, seed: int,
                     out_dir: Path, force: bool, slurm: Any, finish) -> None:
    """Expert trainings as SLURM runs (one job per env, in OUT/_training/, resumable and
    requeued like any run), then demonstrations from each finished run's kept agent."""
    from soar_cli.sweep import Job, run_sweep
    from soar_core.demos.collect import collect_from_run, expert_config
    from soar_core.runs.execute import is_done

    jobs = []
    for e in envs:
        cfg = expert_config(e, steps, seed)
        jobs.append(Job(cfg, out_dir / "_training" / cfg.dirname()))
    res = run_sweep(jobs, "slurm", expert_root=out_dir, console=err, slurm=slurm)
    for job in jobs:
        if is_done(job.run_dir, job.cfg):
            finish(job.cfg.env, collect_from_run(job.run_dir, episodes, seed, out_dir, force))
    if res["failed"] or res["running"] or res["pending"]:
        raise SoarError(f"{res['failed']} expert training(s) failed and "
                        f"{res['running'] + res['pending']} did not finish: `soar status "
                        f"{out_dir / '_training'}`; the same command resumes them")
