"""`soar tune`: hyperparameter search with Optuna; the study logic is in `soar_cli.tune`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from soar_cli.common import (
    DEFAULT_ROOT,
    Partition,
    TimeMin,
    err,
    folder_option,
    one_line_errors,
    out,
    positive_options,
    show_value,
)
from soar_core.errors import UsageError


# --------------------------------------------------------------------------------- tune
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
        table.add_row(k, show_value(v))
    out.print(table)
    out.print(f"run folder {best.user_attrs.get('run_dir')}; study file {path} "
              f"(`soar run --study {path}`)", highlight=False, soft_wrap=True)
