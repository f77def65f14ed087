"""`soar run`: plan a grid (or a study file) of runs, check it, and hand it to a backend;
`--dry-run` prints the plan and its core-hour estimate."""

from __future__ import annotations

import json
import os
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from soar_cli.common import (
    DEFAULT_ROOT,
    PAPER_MAIN_ENVS,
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
    parse_seeds,
    positive,
    positive_options,
    print_rows,
    show_value,
    slurm_options,
)
from soar_cli.studies import part_needs_study
from soar_core.config import SACConfig
from soar_core.errors import SoarError, UsageError

# Grid axes with a flag of their own beyond the table's fixed columns: (column, value, default).
GRID_COLUMNS: list[tuple[str, Callable[[Any], str], str]] = [
    ("ensemble", lambda c: c.sac.ensemble, SACConfig.ensemble),
    ("precision", lambda c: c.sac.precision, SACConfig.precision),
]


def plan_costs(jobs: list) -> tuple[dict[tuple[str, str], float], float, list[str]]:
    """Core-hours per (env, algo), in total, and the envs whose speed is a guess."""
    from soar_core.runs.costs import core_hours, measured

    per: dict[tuple[str, str], float] = {}
    for j in jobs:
        key = (j.cfg.env, j.cfg.algo)
        per[key] = per.get(key, 0.0) + core_hours(j.cfg)
    guessed = sorted({j.cfg.env for j in jobs if not measured(j.cfg.env)})
    return per, sum(per.values()), guessed


def print_cost(jobs: list) -> None:
    """The dry run's last lines: what the plan costs in core-hours on this machine."""
    per, total, guessed = plan_costs(jobs)
    out.print("estimated core-hours (one thread per run; speeds measured on this 2-core AMD EPYC "
              "machine, updates scaled by L, episodes at full length" +
              (f"; {', '.join(guessed)}: not measured, a guess" if guessed else "") + "):",
              highlight=False, soft_wrap=True)
    for (env, algo), h in sorted(per.items()):
        out.print(f"  {env} {algo}: {h:,.1f}", highlight=False, soft_wrap=True)
    out.print(f"  total: {total:,.1f} core-hours", highlight=False)


def plan_json(jobs: list, out_dir: Path) -> dict[str, Any]:
    """`soar run --dry-run --json`: every run of the plan and its estimated cost."""
    from soar_core.runs.costs import core_hours

    per, total, guessed = plan_costs(jobs)
    return {"out": str(out_dir), "runs": [
        {"env": j.cfg.env, "algo": j.cfg.algo, "seed": j.cfg.seed, "steps": j.cfg.steps,
         "critics": j.cfg.sac.critics, "sigma": j.cfg.sac.sigma, "experts": j.cfg.experts,
         "critic_reward": j.cfg.critic_reward,
         **{name: get(j.cfg) for name, get, _ in GRID_COLUMNS}, "run_id": j.cfg.run_id(),
         "run_dir": str(j.run_dir), "set": {k: show_value(v) for k, v in j.changed.items()},
         "core_hours": core_hours(j.cfg)} for j in jobs],
        "core_hours": {"total": total, "per_env_algo": [
            {"env": e, "algo": a, "core_hours": h} for (e, a), h in sorted(per.items())],
            "guessed_envs": guessed}}


# ---------------------------------------------------------------------------------- run
@one_line_errors
def run(
    ctx: typer.Context,
    algos: Annotated[str | None, typer.Option(help="comma-separated, e.g. ml-irl,ml-irl+soar")
                     ] = None,
    envs: Annotated[str | None, typer.Option(
        help="comma-separated Gymnasium ids (default: the paper's main benchmark, "
             "Hopper-v5,Walker2d-v5,Ant-v5,Humanoid-v5)")] = None,
    seeds: Annotated[str, typer.Option(help="a count (10 = seeds 0..9) or a list (3,7)")] = "1",
    steps: Annotated[int | None, typer.Option(help="policy-phase env steps per run")] = None,
    experts: Annotated[str, typer.Option(help="expert demonstrations (list = grid axis)")] = "16",
    critics: Annotated[str | None, typer.Option(help="L for +soar (list = grid axis)")] = None,
    clip: Annotated[str | None, typer.Option(
        "--clip", "--sigma",
        help="sigma, the clip of the ensemble std, for +soar (list = grid axis)")] = None,
    critic_reward: Annotated[str, typer.Option(
        help="what the critics train on: learned (r_theta, the method) | env (the stored env "
             "reward, as the paper's public code does); list = grid axis. SQIL, GAIL and BC: "
             "learned only")] = "learned",
    precision: Annotated[str, typer.Option(
        help="fp32 | bf16 (hidden-layer matmuls in bfloat16; list = grid axis)")] = "fp32",
    ensemble: Annotated[str, typer.Option(
        help="the critic ensemble: independent (L pairs, the paper) | dropout (one DroQ pair, L "
             "dropout passes; rate sac.dropout) | shared (one trunk, L pairs of heads); list = "
             "grid axis")] = "independent",
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="any hyperparameter KEY=V1,V2,... (dotted: sac.kappa=0.5,1,2, "
                      "method.reward_lr=1e-3, loop.eval_episodes=10; repeatable; each list a "
                      "grid axis). `soar show RUN_DIR` lists a run's keys")] = None,
    backend: Annotated[str, typer.Option(
        help="local (processes on this machine) | slurm (one job array) | debug (in-process)")
    ] = "local",
    workers: Annotated[int | None, typer.Option(help="local: runs at once (default: CPU cores)")
                       ] = None,
    threads: Annotated[int | None, typer.Option(
        help="torch threads per job (default: 1 locally, --cpus on SLURM)")] = None,
    seeds_per_job: Annotated[int, typer.Option(
        help="seed packing: train K seeds of one configuration in one job, every SAC network "
             "batched over seeds (one run folder per seed, as without it)")] = 1,
    parallel: Parallel = None,
    partition: Partition = None,
    time_min: TimeMin = None,
    cpus: Cpus = None,
    gpus: Gpus = None,
    mem_gb: MemGb = None,
    account: Account = None,
    qos: Qos = None,
    sbatch: Sbatch = None,
    out_dir: Annotated[Path, typer.Option("--out", help="results folder")] = Path("results"),
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda | cuda:N")] = "auto",
    dry_run: Annotated[bool, typer.Option(help="print the grid and exit")] = False,
    json_: Annotated[bool, typer.Option(
        "--json", help="with --dry-run: the plan as JSON (runs, core-hours)")] = False,
    force: Annotated[bool, typer.Option(help="rerun finished runs")] = False,
    keep_best: Annotated[bool, typer.Option(
        help="also keep the agent of each run's best deterministic evaluation (agent_best.pt; "
             "every finished run keeps its final agent.pt)")] = False,
    tensorboard: Annotated[bool, typer.Option(
        help="also write each run's rows as TensorBoard scalars (RUN/tensorboard/; pip install "
             "'soar[tensorboard]')")] = False,
    wandb: Annotated[bool, typer.Option(
        help="also log each run to Weights & Biases: its scalars, config and provenance, one W&B "
             "run per run grouped by configuration (WANDB_MODE=offline works with no network; "
             "pip install 'soar[wandb]')")] = False,
    optimism: Annotated[str, typer.Option(help="tabular: mean-std | min")] = "mean-std",
    beta: Annotated[float, typer.Option(help="tabular: std weight of mean-std")] = 1e-3,
    n_actions: Annotated[int, typer.Option(help="tabular: actions of the hard MDP")] = 20,
    epsilon: Annotated[float, typer.Option(help="tabular: action 0's extra stay probability")] = 0.01,
    gamma: Annotated[float, typer.Option(help="tabular: discount")] = 0.99,
    iterations: Annotated[int, typer.Option(help="tabular: iterations K")] = 100,
    trajectory: Annotated[str, typer.Option(
        help="tabular: critic trajectory length, geometric (stop w.p. 1-gamma, the public "
             "notebook's) | fixed (1/(1-gamma) steps)")] = "geometric",
    study: Annotated[Path | None, typer.Option(
        help="a study file (YAML or TOML, see studies/): the whole grid in one committed file; options "
             "given on the command line win over it")] = None,
    part: Annotated[str | None, typer.Option(
        help="with --study: only these of its parts (comma-separated names)")] = None,
) -> None:
    """Run the grid algos x envs x seeds; re-running skips finished runs."""
    os.environ["SOAR_COMMAND"] = shlex.join(["soar", *sys.argv[1:]])  # for provenance.json
    opts = {k: (list(v) or None) if isinstance(v, (tuple, list)) else v  # as typer passes them
            for k, v in ctx.params.items()}
    del opts["study"], opts["part"]
    part_needs_study(study, part)
    if study is None:
        plan = _run(**opts)
        if plan is not None:
            out.print_json(json.dumps(plan))
        return
    from soar_cli.studies import load_parts

    given = {n for n in opts if ctx.get_parameter_source(n).name == "COMMANDLINE"}
    problems, plans = [], []
    for name, options in load_parts(study, parse_list(part, str, "part")):
        if name is not None:
            err.print(f"[bold]{study}, part {name}[/bold]", highlight=False)
        try:  # one part's unfinished runs do not keep the next part from running
            plan = _run(**(opts | {k: v for k, v in options.items() if k not in given}))
            if plan is not None:
                plans.append({"part": name, **plan})
        except UsageError:
            raise
        except SoarError as e:
            if name is None:
                raise
            problems.append(f"part {name}: {e}")
    if plans:  # --dry-run --json: one document, every part's runs also listed together
        if plans[0]["part"] is None:  # a study without parts: its plan as a grid's
            doc = {k: v for k, v in plans[0].items() if k != "part"}
        else:
            doc = {"study": str(study), "runs": [r for p in plans for r in p["runs"]],
                   "core_hours": {"total": sum(p["core_hours"]["total"] for p in plans)},
                   "parts": plans}
        out.print_json(json.dumps(doc))
    if problems:
        raise SoarError("; ".join(problems))


def study_plan(study: Path, parts: list[str] | None) -> dict[Path, dict[str, Any]]:
    """The runs a study file plans (the parts named, or all of them) by run folder, each as its
    `--dry-run --json` record: what `soar report --study` and `soar status --study` read. The
    options `soar run` would take from the command line are its defaults here."""
    import inspect

    from soar_cli.studies import load_parts

    defaults = {n: p.default for n, p in inspect.signature(run).parameters.items()
                if n not in ("ctx", "study", "part")}
    runs: dict[Path, dict[str, Any]] = {}  # a run two parts plan is listed once
    for name, options in load_parts(study, parts):
        plan = _run(**(defaults | options | {"dry_run": True, "json_": True}))
        if plan is None:  # the tabular study writes one table, not run folders
            raise UsageError(f"--study {study}" + (f", part {name}" if name else "")
                             + ": its runs are tabular; use its results folder instead")
        runs |= {Path(r["run_dir"]): r for r in plan["runs"]}
    return runs


def _run(algos, envs, seeds, steps, experts, critics, clip, critic_reward, precision, ensemble,
         set_,
         backend, workers, threads, seeds_per_job, parallel, partition, time_min, cpus, gpus,
         mem_gb, account, qos, sbatch, out_dir, expert_dir, device, dry_run, json_, force, keep_best,
         tensorboard, wandb, optimism,
         beta, n_actions, epsilon, gamma, iterations, trajectory) -> dict[str, Any] | None:
    """`soar run` once its options (and a study file's) are known; with --dry-run --json, the
    plan as data (the caller prints it: a study's parts become one document)."""
    if algos is None:
        raise UsageError("--algos is required (or --study FILE)")
    if envs is None:
        envs = ",".join(PAPER_MAIN_ENVS)
        err.print(f"--envs not given: the paper's main benchmark ({envs})", highlight=False)
    if "tabular-hard" in envs.split(","):
        if set_:
            raise UsageError("--set is for the deep methods; the tabular experiment has its own "
                             "options (soar run --help)")
        return _run_tabular(algos, envs, seeds, critics, out_dir, force, dry_run, optimism, beta,
                            n_actions, epsilon, gamma, iterations, trajectory)
    from soar_cli.backends import Task
    from soar_cli.sweep import BACKENDS, expand_grid, run_sweep
    from soar_core.data.envs import env_info
    from soar_core.methods import parse_algo
    from soar_core.runs.overrides import parse_set

    if backend not in BACKENDS:
        raise UsageError(f"--backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    folder_option(out_dir, "out")
    positive_options(("steps", steps), ("workers", workers), ("threads", threads),
                     ("seeds-per-job", seeds_per_job))
    slurm = slurm_options(backend, parallel, partition, time_min, cpus, gpus, mem_gb, account,
                          qos, sbatch)
    if workers is not None and backend == "slurm":
        raise UsageError("--workers is for --backend local; on SLURM --parallel caps the runs "
                         "at once")
    algo_list = parse_list(algos, str, "algos")
    env_list = parse_list(envs, str, "envs")
    soar_algos = [a for a in algo_list if parse_algo(a).soar]
    for name, value in (("critics", critics), ("clip", clip)):
        if value is not None and not soar_algos:
            raise UsageError(f"--{name} sets the ensemble of +soar methods, and none of "
                             f"{', '.join(algo_list)} is one (it would be ignored)")
    for e in env_list:
        env_info(e)
    check_device(device)
    check_precision(parse_list(precision, str, "precision"), device, backend)
    jobs = expand_grid(algo_list, env_list, parse_seeds(seeds), steps,
                       positive(parse_list(experts, int, "experts"), "experts"),
                       positive(parse_list(critics, int, "critics"), "critics"),
                       positive(parse_list(clip, float, "clip"), "clip", strict=False),
                       out_dir, device, expert_dir, parse_list(critic_reward, str, "critic-reward"),
                       parse_list(precision, str, "precision"), parse_set(set_),
                       ensembles=parse_list(ensemble, str, "ensemble"))
    if tensorboard:
        try:
            import tensorboard as _  # noqa: F401
        except ImportError:
            raise UsageError("--tensorboard needs TensorBoard: pip install 'soar[tensorboard]'"
                             ) from None
    if wandb:
        try:
            import wandb as _  # noqa: F401
        except ImportError:
            raise UsageError("--wandb needs Weights & Biases: pip install 'soar[wandb]'") from None
    for j in jobs:  # not part of the run id: what is kept or logged changes nothing computed
        j.cfg.loop.keep_best, j.cfg.loop.tensorboard = keep_best, tensorboard
        j.cfg.loop.wandb = wandb
    short = sorted({(j.cfg.env, j.cfg.loop.update_after) for j in jobs
                    if j.cfg.steps <= j.cfg.loop.update_after})

    def warm_up_warnings() -> None:  # with the plan, or after the outcome (never with an error)
        for env, warm in short:
            err.print(f"[yellow]warning:[/yellow] {env}: --steps {steps} is within the {warm} "
                      f"random-action warm-up, so no SAC update happens", highlight=False)

    if json_ and not dry_run:
        raise UsageError("--json is for --dry-run (the plan as data); `soar status DIR --json` "
                         "reports runs")
    if dry_run:
        if json_:
            return plan_json(jobs, out_dir)
        warm_up_warnings()
        changed = any(j.changed for j in jobs)
        # the grid axes with a flag of their own, as columns where a job leaves the default
        # (else two runs of a --ensemble grid would differ only in their run ids)
        axes = [(name, get) for name, get, default in GRID_COLUMNS
                if any(get(j.cfg) != default for j in jobs)]
        rows = []
        for j in jobs:
            c = j.cfg
            diff = [" ".join(f"{k}={show_value(v)}" for k, v in j.changed.items())
                    or "(the preset's values)"] if changed else []
            rows.append([c.env, c.algo, str(c.seed), str(c.steps), str(c.sac.critics),
                         f"{c.sac.sigma:g}", str(c.experts), f"{c.critic_reward} reward",
                         *(get(c) for _, get in axes), *diff, c.dirname()])
        print_rows(f"{len(jobs)} job(s) -> {out_dir}",
                   ["env", "algo", "seed", "steps", "L", "sigma", "experts", "critics train on",
                    *(name for name, _ in axes),
                    *(["--set (differs from the preset)"] if changed else []), "run"], rows)
        out.print(f"{len(jobs)} jobs")
        print_cost(jobs)
        for line in missing_experts(jobs, expert_dir):
            err.print(f"[yellow]missing:[/yellow] {line}", highlight=False, soft_wrap=True)
        if seeds_per_job > 1:
            from soar_cli.sweep import packs_of

            packs = packs_of([Task(j.cfg.to_dict(), j.run_dir) for j in jobs], seeds_per_job)
            out.print(f"--seeds-per-job {seeds_per_job}: {len(packs)} job(s), each training "
                      f"up to {seeds_per_job} seeds of one configuration together")
        if backend == "slurm":
            out.print(f"--backend slurm: one job array of {len(jobs)} task(s), at most "
                      f"{min(len(jobs), parallel or 256)} at once, {slurm.time_min} min each")
        return
    try:
        res = run_sweep(jobs, backend, workers or len(os.sched_getaffinity(0)), force, expert_dir,
                        err, threads=threads, slurm=slurm,
                        time_min=time_min if backend == "local" else None,
                        seeds_per_job=seeds_per_job)
    except KeyboardInterrupt:
        raise SoarError("interrupted; unfinished runs keep their checkpoints and the same "
                        "command resumes them") from None
    warm_up_warnings()
    unfinished = res["running"] + res["pending"]
    problems = []
    if res["failed"]:
        problems.append(f"{res['failed']} of {len(jobs)} run(s) failed (log paths above)")
    if unfinished:
        problems.append(f"{unfinished} of {len(jobs)} not finished (queued or running "
                        f"elsewhere: `soar status {out_dir}`)")
    if problems:
        raise SoarError("; ".join(problems))


def native_bf16() -> bool:
    """This CPU computes bfloat16 natively (AVX512-BF16 or AMX), from /proc/cpuinfo's flags."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return True  # cannot tell: not refused
    return any(f in flags for f in ("avx512_bf16", "amx_bf16"))


def check_precision(precisions: list[str], device: str, backend: str) -> None:
    """`--precision bf16` where the runs would train on this machine's CPU without native bf16
    is refused (exit 2): there it is emulated, and `bench/critic_update.py --precision bf16`
    measured 0.13x the fp32 rate on this project's AMD EPYC. A GPU (cuda, or auto on SLURM or
    where nvidia-smi exists) is left to decide."""
    import shutil

    if "bf16" not in precisions or device.startswith("cuda"):
        return
    if device == "auto" and (backend == "slurm" or shutil.which("nvidia-smi")):
        return
    if not native_bf16():
        raise UsageError("--precision bf16: this CPU has no native bf16 (AVX512-BF16 or AMX), so "
                         "bf16 is emulated (bench/critic_update.py: 0.13x the fp32 rate on an AMD "
                         "EPYC); use fp32 here, or a GPU")


def check_device(device: str) -> None:
    """`--device` names a device this machine has, before any job starts (exit 2)."""
    import re

    if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", device):
        raise UsageError(f"--device must be auto, cpu, cuda or cuda:N, got '{device}'")
    if device.startswith("cuda"):
        import torch

        index = int(device.split(":")[1]) if ":" in device else 0
        if not torch.cuda.is_available() or index >= torch.cuda.device_count():
            raise UsageError(f"--device {device}: no such CUDA device on this machine "
                             f"({torch.cuda.device_count()} visible)")


def missing_experts(jobs: list, expert_dir: Path) -> list[str]:
    """One line per env whose demonstrations are missing or unusable for the jobs planned."""
    from soar_core.runs.resolve import check_expert

    lines, seen = [], set()
    for j in jobs:
        key = (j.cfg.env, j.cfg.experts)
        if key in seen:
            continue
        seen.add(key)
        try:
            check_expert(j.cfg, expert_dir)
        except SoarError as e:
            lines.append(str(e))
    return lines


def _run_tabular(algos, envs, seeds, critics, out_dir, force, dry_run, optimism, beta, n_actions,
                 epsilon, gamma, iterations, trajectory) -> None:
    from soar_cli.tabular_cmd import run_tabular_sweep
    from soar_core.tabular import TRAJECTORIES, TabularConfig

    folder_option(out_dir, "out")
    if envs.split(",") != ["tabular-hard"]:
        raise UsageError("run tabular-hard in its own command (its algorithms differ)")
    if optimism not in ("mean-std", "min"):
        raise UsageError(f"--optimism must be mean-std or min, got '{optimism}'")
    if trajectory not in TRAJECTORIES:
        raise UsageError(f"--trajectory must be {' or '.join(TRAJECTORIES)}, got '{trajectory}'")
    for name, v in (("beta", beta), ("epsilon", epsilon), ("gamma", gamma)):
        finite(v, name)
    at_most(iterations, "iterations")
    at_most(n_actions, "n-actions")
    if n_actions < 2 or iterations <= 0 or not 0 < gamma < 1 or beta < 0:
        raise UsageError("tabular: need --n-actions >= 2, --iterations > 0, 0 < --gamma < 1, "
                         "--beta >= 0")
    stay = 1 - (1 - gamma) / gamma
    if not 0 <= stay + epsilon <= 1:
        raise UsageError(f"--epsilon {epsilon} makes a stay probability outside [0, 1]")
    cfg = TabularConfig(n_actions=n_actions, epsilon=epsilon, gamma=gamma, iterations=iterations,
                        beta=beta, optimism=optimism, trajectory=trajectory)
    run_tabular_sweep(parse_list(algos, str, "algos"),
                      positive(parse_list(critics, int, "critics"), "critics",
                               limit="tabular critics"),
                      parse_seeds(seeds), cfg, out_dir, force, dry_run, out)
