"""The `soar` command line: run sweeps, collect experts, report, list, status."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import shlex
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from soar_core.data.paths import default_expert_root
from soar_core.errors import SoarError, UsageError
from soar_core.runs.costs import SAC_STEPS_PER_S

# Only what --help needs is imported here (torch, gymnasium and numpy take a second to import):
# each command imports the rest of soar_core when it runs.
DEFAULT_ROOT = default_expert_root()
PAPER_MAIN_ENVS = ("Hopper-v5", "Walker2d-v5", "Ant-v5", "Humanoid-v5")  # its main figure
PAPER_EXPERT_ENVS = (*PAPER_MAIN_ENVS, "HalfCheetah-v5")  # every env it trained an expert for
# SAC training steps a second of an expert training on one core of this 2-core machine, for the
# rough time `collect-experts` announces (one table with the dry run's costs)
EXPERT_STEPS_PER_S = SAC_STEPS_PER_S

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="soar: run, sweep and report optimistic imitation learning (IL-SOAR).")
err = Console(stderr=True)
out = Console()


def one_line_errors(fn):
    """Expected errors become one line on stderr and exit 1 (domain) or 2 (usage)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SoarError as e:
            err.print(f"[red]error:[/red] {e}", highlight=False, soft_wrap=True)
            raise typer.Exit(e.exit_code) from None
        except BrokenPipeError:  # `soar status --json | head`: the reader has what it wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise typer.Exit(0) from None
        except OSError as e:  # read-only folder, full disk, a file where a folder should be...
            where = f"{e.filename}: " if e.filename else ""
            err.print(f"[red]error:[/red] {where}{e.strerror or e}; nothing written before "
                      f"this point was removed", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None

    return wrapper


# ------------------------------------------------------------------------------ parsing
def parse_list(text: str | None, kind: type, name: str) -> list | None:
    if text is None:
        return None
    try:
        values = [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"--{name}: cannot read '{text}' as a list of {kind.__name__}") from None
    if not values:
        raise UsageError(f"--{name} is empty")
    if kind is float and not all(math.isfinite(v) for v in values):
        raise UsageError(f"--{name} must be finite, got {text}")
    return values


# Upper bounds of numeric options: beyond them a value is a typo, not a plan (and some would
# exhaust memory before failing).
LIMITS = {"trials": 100_000, "seeds": 2**31 - 1, "seed count": 100_000, "steps": 10**9, "experts": 100_000,
          "critics": 64, "tabular critics": 1000, "workers": 1024, "threads": 1024,
          "parallel": 100_000, "time-min": 366 * 24 * 60, "cpus": 1024, "gpus": 64,
          "mem-gb": 100_000, "n-boot": 100_000, "episodes": 100_000, "iterations": 100_000,
          "n-actions": 10_000, "seeds-per-job": 1024}


def folder_option(path: Path, name: str) -> None:
    """A folder option that names an existing file, or a path whose bytes are not UTF-8 (pyarrow
    could not read the curves back: the runs would train and then never count as done), is
    refused before anything is written."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        shown = str(os.fsencode(path))[2:-1]
        raise UsageError(f"--{name} {shown}: the path is not UTF-8 (its curves could not be read "
                         f"back); choose a UTF-8 name") from None
    if path.exists() and not path.is_dir():
        raise UsageError(f"--{name} {path} is a file, not a folder")


def at_most(value: float | None, name: str) -> None:
    if value is not None and value > LIMITS[name]:
        option = {"seed count": "seeds", "tabular critics": "critics"}.get(name, name)
        raise UsageError(f"--{option} must be at most {LIMITS[name]:,}, got {value:,}")


def finite(value: float | None, name: str) -> None:
    if value is not None and not math.isfinite(value):
        raise UsageError(f"--{name} must be a finite number, got {value}")


def _show(v: Any) -> str:
    return "-".join(map(str, v)) if isinstance(v, (tuple, list)) else f"{v:g}" \
        if isinstance(v, float) else str(v)


def parse_seeds(text: str) -> list[int]:
    """`10` -> seeds 0..9; `3,7` -> exactly those."""
    values = parse_list(text, int, "seeds")
    if len(values) == 1 and "," not in text:
        if values[0] <= 0:
            raise UsageError(f"--seeds must be a positive count or a list, got {text}")
        at_most(values[0], "seed count")
        return list(range(values[0]))
    if any(v < 0 for v in values):
        raise UsageError(f"--seeds: seeds must be >= 0, got {text}")
    for v in values:
        at_most(v, "seeds")
    return values


def positive(values: list | None, name: str, strict: bool = True,
             limit: str | None = None) -> list | None:
    for v in values or []:
        if v < 0 or (strict and v == 0):
            raise UsageError(f"--{name} must be {'positive' if strict else '>= 0'}, got {v}")
        if limit or name in LIMITS:
            at_most(v, limit or name)
    return values


def positive_options(*named: tuple[str, float | None]) -> None:
    """Numeric options that must be positive (when given) and below their typo bound."""
    for name, value in named:
        finite(value, name)
        if value is not None and value <= 0:
            raise UsageError(f"--{name} must be positive, got {value:g}")
        at_most(value, name)


# SLURM options, shared by `soar run` and `soar collect-experts --backend slurm`
Parallel = Annotated[int | None, typer.Option(help="slurm: array tasks at once")]
Partition = Annotated[str | None, typer.Option(help="slurm: partition")]
TimeMin = Annotated[int | None, typer.Option(
    help="time limit per run in minutes (slurm default 1440; local: none); a run that hits it "
         "is requeued and resumes from its checkpoint")]
Cpus = Annotated[int | None, typer.Option(help="slurm: CPUs per run (default 1)")]
Gpus = Annotated[int | None, typer.Option(help="slurm: GPUs per run (default 0)")]
MemGb = Annotated[float | None, typer.Option(help="slurm: memory per run in GB")]
Account = Annotated[str | None, typer.Option(help="slurm: account")]
Qos = Annotated[str | None, typer.Option(help="slurm: QOS")]
Sbatch = Annotated[list[str] | None, typer.Option(
    help="slurm: extra #SBATCH line KEY=VALUE (repeatable), e.g. constraint=v100")]


def slurm_options(backend: str, parallel, partition, time_min, cpus, gpus, mem_gb, account, qos,
                  sbatch) -> Any:
    """Checked SLURM options (`SlurmOptions`); any of them without `--backend slurm` is an
    error."""
    from soar_cli.backends import SLURM_TIME_MIN, SlurmOptions, parse_sbatch

    positive_options(("parallel", parallel), ("time-min", time_min), ("cpus", cpus),
                     ("mem-gb", mem_gb))
    if gpus is not None and gpus < 0:
        raise UsageError(f"--gpus must be >= 0, got {gpus}")
    at_most(gpus, "gpus")
    slurm_only = [f"--{n}" for n, v in (("parallel", parallel), ("partition", partition),
                                        ("cpus", cpus), ("gpus", gpus), ("mem-gb", mem_gb),
                                        ("account", account), ("qos", qos), ("sbatch", sbatch))
                  if v is not None]
    if slurm_only and backend != "slurm":
        raise UsageError(f"{', '.join(slurm_only)}: only with --backend slurm")
    return SlurmOptions(partition=partition, time_min=time_min or SLURM_TIME_MIN, cpus=cpus or 1,
                        gpus=gpus or 0, mem_gb=mem_gb, account=account, qos=qos,
                        parallel=parallel, sbatch=parse_sbatch(sbatch))


def print_rows(title: str, columns: list[str], rows: list[list[str]]) -> None:
    """A table that never cuts a value: on a terminal a rich table whose cells fold; piped or
    redirected, tab-separated lines (a header, then one line per row) that tools can read."""
    if not out.is_terminal:
        print("\t".join(columns))
        for r in rows:
            print("\t".join(r))
        sys.stdout.flush()
        return
    t = Table(title=title)
    for col in columns:
        t.add_column(col, overflow="fold")
    for r in rows:
        t.add_row(*r)
    out.print(t)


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
         "critic_reward": j.cfg.critic_reward, "run_id": j.cfg.run_id(),
         "run_dir": str(j.run_dir), "set": {k: _show(v) for k, v in j.changed.items()},
         "core_hours": core_hours(j.cfg)} for j in jobs],
        "core_hours": {"total": total, "per_env_algo": [
            {"env": e, "algo": a, "core_hours": h} for (e, a), h in sorted(per.items())],
            "guessed_envs": guessed}}


# ---------------------------------------------------------------------------------- run
@app.command()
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
    if study is None:
        if part is not None:
            raise UsageError("--part picks parts of a --study file")
        return _run(**opts)
    from soar_cli.studies import load_parts

    given = {n for n in opts if ctx.get_parameter_source(n).name == "COMMANDLINE"}
    problems = []
    for name, options in load_parts(study, parse_list(part, str, "part")):
        if name is not None:
            err.print(f"[bold]{study}, part {name}[/bold]", highlight=False)
        try:  # one part's unfinished runs do not keep the next part from running
            _run(**(opts | {k: v for k, v in options.items() if k not in given}))
        except UsageError:
            raise
        except SoarError as e:
            if name is None:
                raise
            problems.append(f"part {name}: {e}")
    if problems:
        raise SoarError("; ".join(problems))


def _run(algos, envs, seeds, steps, experts, critics, clip, critic_reward, precision, ensemble,
         set_,
         backend, workers, threads, seeds_per_job, parallel, partition, time_min, cpus, gpus,
         mem_gb, account, qos, sbatch, out_dir, expert_dir, device, dry_run, json_, force, keep_best,
         tensorboard, wandb, optimism,
         beta, n_actions, epsilon, gamma, iterations, trajectory) -> None:
    """`soar run` once its options (and a study file's) are known."""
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
            out.print_json(json.dumps(plan_json(jobs, out_dir)))
            return
        warm_up_warnings()
        changed = any(j.changed for j in jobs)
        rows = []
        for j in jobs:
            c = j.cfg
            diff = [" ".join(f"{k}={_show(v)}" for k, v in j.changed.items())
                    or "(the preset's values)"] if changed else []
            rows.append([c.env, c.algo, str(c.seed), str(c.steps), str(c.sac.critics),
                         f"{c.sac.sigma:g}", str(c.experts), f"{c.critic_reward} reward", *diff,
                         c.dirname()])
        print_rows(f"{len(jobs)} job(s) -> {out_dir}",
                   ["env", "algo", "seed", "steps", "L", "sigma", "experts", "critics train on",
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


# ------------------------------------------------------------------------ collect-experts
@app.command("collect-experts")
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


# --------------------------------------------------------------------------------- list
def expert_entries(root: Path) -> list[dict]:
    from soar_core.data.envs import listed_envs
    from soar_core.data.experts import read_meta

    rows = []
    for env in listed_envs(root):
        try:
            meta = read_meta(env, root)
        except SoarError:
            meta = {"problem": "meta.json unreadable"}
        if meta is None:
            continue
        d = root / env
        size = sum(f.stat().st_size for f in d.glob("*") if f.is_file())
        if not (d / "demos.npz").is_file():
            meta = dict(meta, problem="demos.npz missing")
        rows.append({"env": env, "episodes": meta.get("episodes"),
                     "expert_return": meta.get("expert_return"),
                     "random_return": meta.get("random_return"),
                     "expert_stochastic_return": meta.get("expert_stochastic_return"),
                     "expert_return_source": meta.get("expert_return_source",
                                                      "rollouts" if "train_steps" in meta
                                                      else None),
                     "source": meta.get("source"), "problem": meta.get("problem"),
                     "path": str(d), "bytes": size})
    return rows


@app.command("list")
@one_line_errors
def list_(
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object, for scripts")] = False,
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
) -> None:
    """Algorithms, environments, presets and the expert data present."""
    from soar_core.data.envs import TABULAR_ENVS, env_info, listed_envs
    from soar_core.data.experts import read_carry
    from soar_core.hyperparams import env_hyperparams
    from soar_core.methods import METHODS, algorithm_names
    from soar_core.report.reference import reference_info

    methods = [{"name": n, "description": m.description, "state_only": m.state_only,
                "soar": m.soar_applies, "per_env": m.per_env,
                "sigma_presets": {e: v["sigma"] for e, v in m.per_env.items() if "sigma" in v},
                "default_sigma": m.default_sigma, "sac_overrides": m.sac_overrides,
                "critic_rewards": ["learned", "env"] if m.env_critics_apply else ["learned"],
                "critic_reward_note": "" if m.env_critics_apply else m.env_critics_refusal,
                "defaults": dataclasses.asdict(m.Config())} for n, m in METHODS.items()]
    envs = [{"id": i.env_id, "obs_dim": i.obs_dim, "act_dim": i.act_dim, "horizon": i.horizon,
             "default_steps": env_hyperparams(i.env_id).steps,
             "expert_steps": env_hyperparams(i.env_id).expert_steps, "cheap": i.cheap,
             "hyperparams": dataclasses.asdict(env_hyperparams(i.env_id)),
             "carry": read_carry(i.env_id, expert_dir)}  # an unfinished expert training
            for i in map(env_info, listed_envs(expert_dir))]
    experts = expert_entries(expert_dir)
    from soar_core.tabular import ENV_ID, TabularConfig

    tab = TabularConfig()
    tabular = {"algorithms": ["tabular", "tabular+soar"], "env": ENV_ID,
               "defaults": dataclasses.asdict(tab),
               "soar": f"L >= 2 count-based critics, {tab.optimism} optimism (beta {tab.beta:g}); "
                       f"--optimism mean-std|min"}
    if as_json:
        print(json.dumps({"algorithms": algorithm_names() + ["tabular", "tabular+soar"],
                          "methods": methods, "tabular": tabular,
                          "environments": listed_envs(expert_dir) + list(TABULAR_ENVS),
                          "environment_info": envs, "experts": experts,
                          "references": reference_info()}, default=str))
        return
    t = Table(title="algorithms")
    for col in ("name", "reward", "+soar", "sigma presets", "critics on", "what"):
        t.add_column(col)
    for m in methods:
        kind = {True: "state-only", False: "state-action", None: "-"}[m["state_only"]]
        presets = ", ".join(f"{k.split('-')[0]} {v:g}" for k, v in m["sigma_presets"].items())
        if presets:
            presets += f", else {m['default_sigma']:g}"
        t.add_row(m["name"], kind, "yes" if m["soar"] else "no",
                  (presets or f"{m['default_sigma']:g}") if m["soar"] else "-",
                  "|".join(m["critic_rewards"]),
                  m["description"])
    t.add_row("tabular", "tabular costs", "tabular+soar", tabular["soar"], "-",
              f"the paper's provable algorithm (Alg. 2-4) on {ENV_ID} only")
    out.print(t)
    out.print("--critic-reward env trains the critics on the stored env reward, as the paper's "
              "public code does (default: learned): the learned reward then never reaches the "
              "policy, so such a run is RL on the true reward, and X against X+soar with env "
              "critics asks whether optimism helps plain RL, not imitation. SQIL, GAIL and BC "
              "are unaffected: learned only. BC: the public script's budget, 10,000 epochs of "
              "batches of 1000.")
    t = Table(title="environments")
    for col in ("id", "obs", "act", "T", "default steps", "expert steps", "expert data"):
        t.add_column(col)
    have = {e["env"]: e for e in experts}
    for e in envs:
        x = have.get(e["id"])
        data = "-"
        if x:
            num = lambda v: "?" if v is None else f"{v:.1f}"  # noqa: E731
            data = (f"{x['episodes']} eps, return {num(x['expert_return'])} "
                    f"({x['expert_return_source'] or '?'}; sto "
                    f"{num(x['expert_stochastic_return'])}), random "
                    f"{num(x['random_return'])}, {x['bytes'] / 1e6:.1f} MB")
            if x["problem"]:
                data += f" [red]{x['problem']}[/red]"
        elif e["carry"]:
            c, last = e["carry"], e["carry"].get("det_return")
            data = (f"- (training carried at {c.get('step', 0):,} steps" +
                    (f", evaluation {last:.1f}" if isinstance(last, (int, float)) else "") +
                    ": soar collect-experts continues it)")
        t.add_row(e["id"], str(e["obs_dim"]), str(e["act_dim"]), str(e["horizon"]),
                  f"{e['default_steps']:,}", f"{e['expert_steps']:,}", data)
    t.add_row(ENV_ID, "2 states", str(tab.n_actions), "-",
              f"{tab.iterations} iterations", "-", "built in (the expert is computed)")
    out.print(t)


# ------------------------------------------------------------------------------- report
@app.command()
@one_line_errors
def report(
    inputs: Annotated[list[Path] | None, typer.Argument(help="results folders or tables")] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="report folder")] = Path("report"),
    normalize: Annotated[str | None, typer.Option(
        help="d4rl | expert (tables: d4rl when not given; given: learning curves too)")] = None,
    threshold: Annotated[float, typer.Option(help="fraction of expert return to reach")] = 0.9,
    scores: Annotated[Path | None, typer.Option(help="CSV/parquet: env, expert_return, "
                                                     "random_return")] = None,
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
    n_boot: Annotated[int, typer.Option(help="bootstrap resamples")] = 2000,
    reference: Annotated[str | None, typer.Option(
        help="paper (the paper's released curves, shipped) or a table in that format: drawn "
             "beside ours, tables/vs_reference.csv; with no results, its own figures")] = None,
    envs: Annotated[str | None, typer.Option(help="only these envs (comma-separated)")] = None,
    algos: Annotated[str | None, typer.Option(help="only these algorithms")] = None,
    smooth: Annotated[int | None, typer.Option(
        help="moving average of the curves over K evaluations (0 = raw; default: about 1/20 "
             "of the longest curve)")] = None,
) -> None:
    """Figures, tables and report.md from learning curves (`soar analyze` is the same)."""
    folder_option(out_dir, "out")
    finite(threshold, "threshold")
    if not 0 < threshold <= 2:
        raise UsageError(f"--threshold must be in (0, 2], got {threshold}")
    if n_boot < 1:
        raise UsageError(f"--n-boot must be positive, got {n_boot}")
    at_most(n_boot, "n-boot")
    if smooth is not None and smooth < 0:
        raise UsageError(f"--smooth must be 0 (raw) or a number of evaluations, got {smooth}")
    from soar_core.report.build import build_report, print_summary

    paths = inputs or ([] if reference else [Path("results")])
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise UsageError(f"no such results folder or table: {', '.join(missing)}")
    try:
        summary = build_report(paths, out_dir, normalize, threshold, scores, expert_dir, n_boot,
                               reference=reference, envs=parse_list(envs, str, "envs"),
                               algos=parse_list(algos, str, "algos"), smooth=smooth)
    except ValueError as e:
        raise UsageError(str(e).splitlines()[0]) from None
    print_summary(summary, out)
    if summary.empty:
        raise SoarError(f"nothing to report in {', '.join(map(str, paths)) or reference}")
    out.print(f"report: {summary.report_md}")


app.command("analyze", help="Same as `soar report`.")(report)


# ------------------------------------------------------------------------------- status
@app.command()
@one_line_errors
def status(results: Annotated[Path, typer.Argument(help="results folder")] = Path("results"),
           as_json: Annotated[bool, typer.Option(
               "--json", help="one JSON object: counts and a record per run")] = False,
           ) -> None:
    """Done / running / failed / pending runs of a sweep (e.g. one running elsewhere)."""
    from soar_cli.backends import slurm_jobs_alive
    from soar_cli.sweep import print_outcome, status_records
    from soar_core.data.results import run_folders

    if not results.is_dir():
        raise SoarError(f"no results folder at {results}")
    dirs, junk = run_folders(results)
    if junk:
        err.print(f"not run folders (no run config or status in them), not listed: "
                  f"{', '.join(d.name for d in junk)}", highlight=False, soft_wrap=True)
    if not dirs:
        raise SoarError(f"no runs in {results}")
    alive = slurm_jobs_alive(dirs)
    if as_json:
        records = status_records(dirs, alive)
        c = {k: sum(r["counted_as"] == k for r in records)
             for k in ("done", "running", "failed", "pending")}
        print(json.dumps({"results": str(results), "counts": c, "runs": records}, indent=1))
        if c["failed"]:
            raise typer.Exit(1)
        return
    c = print_outcome(out, dirs, f"{results}", alive=alive)
    if c["failed"]:
        raise SoarError(f"{c['failed']} of {len(dirs)} run(s) failed (reasons and logs above)")


# --------------------------------------------------------------------------------- eval
@app.command("eval")
@one_line_errors
def eval_(
    run_dirs: Annotated[list[Path], typer.Argument(help="finished run folders")],
    episodes: Annotated[int, typer.Option(help="episodes per run")] = 10,
    stochastic: Annotated[bool, typer.Option(help="sample actions (default: the mean)")] = False,
    seed: Annotated[int, typer.Option(help="seeds the episodes' starts")] = 0,
    best: Annotated[bool, typer.Option(help="the --keep-best agent instead of the final")] = False,
    video: Annotated[Path | None, typer.Option(
        help="also render one episode to this mp4 (one run; pip install 'soar[video]')")] = None,
    expert_dir: Annotated[Path | None, typer.Option(
        help="expert data folder (default: the one the run recorded in provenance.json, else "
             f"{DEFAULT_ROOT})")] = None,
) -> None:
    """A kept agent's return on the true reward (and its learned reward's, where it has one)."""
    if episodes <= 0:
        raise UsageError(f"--episodes must be positive, got {episodes}")
    at_most(episodes, "episodes")
    if seed < 0:
        raise UsageError(f"--seed must be >= 0, got {seed}")
    at_most(seed, "seeds")
    if video is not None and len(run_dirs) != 1:
        raise UsageError("--video renders one run: give one RUN_DIR")
    if video is not None and video.suffix.lower() != ".mp4":
        raise UsageError(f"--video writes an mp4: name it FILE.mp4, got {video}")
    if video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl" if not os.environ.get("DISPLAY") else "glfw")
    from soar_core.train import agents
    if video is not None:
        agents.check_video_path(video)
    for d in run_dirs:
        state = agents.load_agent(d, best)
        agent = agents.rebuild(state, eval_expert_root(d, expert_dir))
        renderer = agents.video_env(agent.env) if video is not None else None  # before episodes
        res = agents.evaluate(agent, episodes, not stochastic, seed)
        t = Table(title=f"{d.name} ({'best' if best else 'final'} agent, iteration "
                        f"{state['iteration']}, step {state['step']})")
        t.add_column("episode")
        t.add_column("true return")
        t.add_column("length")
        learned = res.get("learned_returns")
        if learned is not None:
            t.add_column("learned return")
        for i, (r, n) in enumerate(zip(res["returns"], res["lengths"], strict=True)):
            t.add_row(str(i), f"{r:.1f}", str(n), *([f"{learned[i]:.2f}"] if learned else []))
        out.print(t)
        what = "deterministic" if not stochastic else "stochastic"
        line = f"{agent.env} {agent.algo}: true return {res['mean']:.1f} +- {res['std']:.1f} " \
               f"over {episodes} {what} episodes"
        line += f"; learned return {res['learned_mean']:.2f}" if learned else \
            (f" ({agent.reward_note})" if agent.reward_note else "")
        out.print(line, highlight=False, soft_wrap=True)
        if video is not None:
            frames = agents.record_video(agent, video, not stochastic, seed, env=renderer)
            out.print(f"video: {video} ({frames} frames)", highlight=False)


def eval_expert_root(run_dir: Path, given: Path | None) -> Path:
    """Where `soar eval` reads a run's demonstrations (its learned reward may need them): the
    folder given, else the one the run trained on (provenance.json), else the default."""
    if given is not None:
        return given
    from soar_core.runs.provenance import recorded_expert_root

    return recorded_expert_root(run_dir) or DEFAULT_ROOT


# --------------------------------------------------------------------------------- logs
@app.command()
@one_line_errors
def logs(run_dir: Annotated[Path, typer.Argument(help="a run's folder")],
         follow: Annotated[bool, typer.Option("--follow", "-f",
                                              help="keep printing new lines until the run ends")
                           ] = False,
         lines: Annotated[int, typer.Option("-n", help="last lines to print first")] = 20) -> None:
    """A run's log.txt (attempts, one line per iteration with steps/s and ETA, outcome)."""
    import time

    from soar_core.data.results import LOG

    log = run_dir / LOG
    if not log.exists():
        raise SoarError(f"no {LOG} in {run_dir} (not a run folder, or not started yet)")
    if lines < 0:
        raise UsageError(f"-n must be >= 0, got {lines}")
    from soar_cli.backends import effective_state

    with open(log, errors="replace") as f:  # a log with bytes that are not UTF-8 still reads
        text = f.readlines()
        sys.stdout.write("".join(text[-lines:] if lines else []))
        sys.stdout.flush()
        while follow:
            line = f.readline()
            if line:
                sys.stdout.write(line)
                sys.stdout.flush()
                continue
            state = effective_state(run_dir, None)  # "running" with no live process: stopped
            if state not in ("running", "pending"):
                sys.stdout.write(f.read())
                if state not in ("done", "failed"):
                    err.print(f"the run is not running ({state}): nothing more will be "
                              f"written; `soar run` resumes it", highlight=False)
                return
            time.sleep(0.5)


# --------------------------------------------------------------------------------- show
@app.command()
@one_line_errors
def show(
    run_dir: Annotated[Path | None, typer.Argument(help="a run's folder")] = None,
    algo: Annotated[str | None, typer.Option(help="instead of a run: a method's preset ...")] = None,
    env: Annotated[str | None, typer.Option(help="... on this env")] = None,
) -> None:
    """A run's whole resolved configuration (the keys `--set` takes), its state and provenance;
    or, with --algo and --env, the preset a new run would start from and where each value is
    declared."""
    from soar_core.data.results import CONFIG, read_json_object, read_status, run_curve_problem

    if run_dir is None:
        if not (algo and env):
            raise UsageError("soar show RUN_DIR, or soar show --algo ALGO --env ENV")
        _show_preset(algo, env)
        return
    if algo or env:
        raise UsageError("--algo/--env show a preset: give them without RUN_DIR")
    cfg = read_json_object(run_dir / CONFIG)
    if cfg is None:
        raise SoarError(f"{run_dir} is not a run folder (no readable {CONFIG})")
    if isinstance(cfg.get("sac"), dict):  # a deep run: today's names (renamed fields)
        from soar_core.config import RunConfig

        try:
            cfg = RunConfig.from_dict(cfg).to_dict()
        except Exception:  # noqa: BLE001 - another soar version's, or damaged: shown as written
            pass
    t = Table(title=f"{run_dir.name}", show_header=True)
    t.add_column("key")
    t.add_column("value")
    for section in ("", "sac", "loop", "method"):
        values = cfg.get(section, {}) if section else {k: v for k, v in cfg.items()
                                                       if not isinstance(v, dict)
                                                       or k not in ("sac", "loop", "method")}
        if not isinstance(values, dict):  # a damaged section: shown at the top level
            continue
        for k, v in values.items():
            t.add_row(f"{section}.{k}" if section else k, _show(v))
    out.print(t)
    st = read_status(run_dir)
    state = st.get("state", "unknown")
    if state in ("done", "unknown"):  # the one definition of done (results.done_problem)
        why = run_curve_problem(run_dir)
        state = "done" if why is None else f"incomplete ({why})"
    out.print(f"state: {state}"
              + (f", final det return {st['final_det_return']:.1f}"
                 if isinstance(st.get("final_det_return"), float) else "")
              + (f", error: {st['error']}" if st.get("error") else ""), highlight=False)
    prov = read_json_object(run_dir / "provenance.json")
    if prov:  # any field may be damaged: a wrong type shows as missing
        git = prov.get("git") if isinstance(prov.get("git"), dict) else {}
        attempts = prov.get("attempts") if isinstance(prov.get("attempts"), list) else []
        last = attempts[-1] if attempts and isinstance(attempts[-1], dict) else {}
        out.print(f"made by soar {prov.get('soar')}"
                  + (f" at {str(git.get('commit', '?'))[:12]}"
                     f"{' (dirty)' if git.get('dirty') else ''}"
                     if git else "")
                  + f", {len(attempts)} attempt(s); last: {last.get('command', '?')} on "
                    f"{last.get('host', '?')} ({last.get('device', '?')}, "
                    f"{last.get('threads', '?')} threads), {last.get('started', '?')} to "
                    f"{last.get('ended', 'now')}", highlight=False, soft_wrap=True)
        if isinstance(prov.get("expert_data"), dict):
            e = prov["expert_data"]
            out.print(f"expert data: {e.get('path')} (sha256 {e.get('sha256_12')}, expert "
                      f"{e.get('expert_return')}, random {e.get('random_return')})",
                      highlight=False, soft_wrap=True)


def _show_preset(algo: str, env: str) -> None:
    """The resolved preset of `algo` on `env`, each value with the table it comes from."""
    from soar_core.data.envs import env_info
    from soar_core.runs.overrides import flatten, sources
    from soar_core.runs.resolve import resolve

    env_info(env)  # an unknown env: its one-line error, with the known ones
    cfg = resolve(algo, env, 0, expert_root=Path("/nonexistent"))  # no data read: a preset
    where = sources(cfg)
    flat = flatten({k: v for k, v in cfg.to_dict().items() if k in ("sac", "loop", "method")})
    t = Table(title=f"{cfg.algo} on {env}: the preset (`--set KEY=...` overrides)")
    for col in ("key", "value", "declared in"):
        t.add_column(col)
    for key, value in flat.items():
        t.add_row(key, _show(value), where[key])
    out.print(t)
    out.print(f"steps {cfg.steps:,} ({env} table, hyperparams.py); experts {cfg.experts}; "
              f"critics train on the {cfg.critic_reward} reward", highlight=False)


def _version(value: bool) -> None:
    if value:
        from soar_core.runs.provenance import git_state, version

        git = git_state()
        where = f" (git {git['commit'][:12]}{', dirty' if git['dirty'] else ''})" if git else ""
        print(f"soar {version()}{where}")
        raise typer.Exit()


# --------------------------------------------------------------------------------- tune
@app.command()
@one_line_errors
def tune(
    algos: Annotated[str, typer.Option(help="the method to tune (one), e.g. ml-irl+soar")],
    envs: Annotated[str, typer.Option(help="the env to tune on (one)")],
    search: Annotated[list[str], typer.Option(
        help="KEY=KIND:ARGS (repeatable), KIND loguniform:LOW:HIGH | uniform:LOW:HIGH | "
             "int:LOW:HIGH | categorical:a,b,c; keys as --set takes them")],
    trials: Annotated[int, typer.Option(help="finished trials (complete or pruned) to reach")] = 20,
    objective: Annotated[str, typer.Option(
        help="auc (mean deterministic return over the evaluations) | final (the last one)")
    ] = "auc",
    steps: Annotated[int | None, typer.Option(help="policy-phase env steps per trial")] = None,
    seed: Annotated[int, typer.Option(help="the training seed of every trial")] = 0,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="fixed hyperparameters KEY=VALUE for every trial (one value each)")] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="study folder (trials/, study.db, "
                                                        "best.yaml)")] = Path("results/tune"),
    storage: Annotated[str, typer.Option(
        help="sqlite (OUT/study.db) | journal (OUT/study.journal, for shared file systems) | an "
             "Optuna storage URL")] = "sqlite",
    study_name: Annotated[str | None, typer.Option(help="default: ALGO__ENV")] = None,
    backend: Annotated[str, typer.Option(help="debug (in this process) | local | slurm")
                       ] = "local",
    workers: Annotated[int, typer.Option(help="workers filling the study at once")] = 1,
    threads: Annotated[int, typer.Option(help="torch threads per worker")] = 1,
    startup_trials: Annotated[int, typer.Option(help="trials before the median pruner prunes")
                              ] = 3,
    sampler_seed: Annotated[int, typer.Option(help="seed of Optuna's TPE sampler")] = 0,
    partition: Partition = None,
    time_min: TimeMin = None,
    expert_dir: Annotated[Path, typer.Option(help="expert data folder")] = DEFAULT_ROOT,
) -> None:
    """Hyperparameter search with Optuna (rl-zoo's --optimize): each trial an ordinary run
    folder, a median pruner fed by every evaluation, the best written as a study file."""
    try:
        import optuna  # noqa: F401
    except ImportError:
        raise UsageError("soar tune needs Optuna: pip install 'soar[tune]'") from None
    from soar_cli import tune as t
    from soar_core.runs.overrides import check_keys, parse_set

    folder_option(out_dir, "out")
    positive_options(("trials", trials), ("steps", steps), ("workers", workers),
                     ("threads", threads))
    if objective not in t.OBJECTIVES:
        raise UsageError(f"--objective must be one of {', '.join(t.OBJECTIVES)}, got '{objective}'")
    if backend not in ("debug", "local", "slurm"):
        raise UsageError(f"--backend must be debug, local or slurm, got '{backend}'")
    for name, text in (("algos", algos), ("envs", envs)):
        if "," in text or not text.strip():
            raise UsageError(f"--{name}: soar tune tunes one {name[:-1]} at a time, got '{text}'")
    algo, env = algos.strip(), envs.strip()
    searches = t.parse_search(search)
    fixed = parse_set(set_)
    if any(len(v) > 1 for _, v in fixed):
        raise UsageError("--set in soar tune fixes one value per key (the search is --search)")
    overlap = {k for k, _ in fixed} & {s.key for s in searches}
    if overlap:
        raise UsageError(f"--set and --search both name {', '.join(sorted(overlap))}")
    check_keys([*fixed, *((s.key, list(s.args)) for s in searches)], [algo])
    spec = t.TuneSpec(algo, env, seed, steps, searches, {k: v[0] for k, v in fixed}, trials,
                      objective, out_dir, storage, study_name or f"{algo}__{env}", expert_dir,
                      startup_trials, sampler_seed, threads)
    t.preset(spec)  # an unknown method or env, or missing expert data, fails here
    out_dir.mkdir(parents=True, exist_ok=True)
    recovered = t.recover(spec)
    if recovered:
        err.print(f"{recovered} trial(s) left running by a killed study: enqueued again (their "
                  f"run folders resume)", highlight=False)
    err.print(f"soar tune: {algo} on {env}, {trials} trials ({objective}), study "
              f"{spec.study_name} in {spec.storage}, {workers} {backend} worker(s)", highlight=False)
    t.run_workers(spec, backend, workers, partition, time_min)
    study = spec.study()
    best = study.best_trial
    path = t.best_study_file(spec, study)
    table = Table(title=f"best of {t.counted(study)} trials: {objective} {best.value:.4g} "
                        f"(trial {best.number})")
    for col in ("key", "value"):
        table.add_column(col)
    for k, v in best.params.items():
        table.add_row(k, _show(v))
    out.print(table)
    out.print(f"run folder {best.user_attrs.get('run_dir')}; study file {path} "
              f"(`soar run --study {path}`)", highlight=False, soft_wrap=True)


@app.callback()
def _root(version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="print soar's version and exit")
        ] = False) -> None:
    """soar: run, sweep and report optimistic imitation learning (IL-SOAR)."""


def main() -> None:
    try:
        app()
    except SoarError as e:  # anything raised outside a command body
        err.print(f"error: {e}")
        sys.exit(e.exit_code)


if __name__ == "__main__":
    main()
