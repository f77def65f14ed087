"""`soar tune`: hyperparameter search with Optuna, as rl-baselines3-zoo's `--optimize` does it.

Each trial is an ordinary run folder (`OUT/trials/<env>__<algo>__s<seed>__<run id>`): the same
run id a `soar run --set ...` of those values gets, so a trial that was done is not trained again
and a killed one resumes from its checkpoint. The study lives in Optuna storage (SQLite in OUT by
default; `--storage journal` is Optuna's journal file, for shared file systems where SQLite's
locking is unreliable; any Optuna URL works), so several workers (local processes or SLURM jobs)
fill one study and a killed study resumes: trials still marked running whose workers are gone
are failed and their values enqueued again, so their run folders resume.

A median pruner is fed by every evaluation (the objective so far at that step): a pruned trial
stops after that iteration, its folder left resumable (status pending, `stopped` names why). The
best trial is written as a study file, `OUT/best.yaml`, that `soar run --study` runs.

    soar tune --algos ml-irl+soar --envs Pendulum-v1 --search method.reward_lr=loguniform:1e-4:1e-2 \\
        --search sac.kappa=uniform:0.5:2 --trials 20 --objective auc --out results/tune
"""

from __future__ import annotations

import math
import os
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from soar_core.errors import SoarError, UsageError, did_you_mean

KINDS = ("loguniform", "uniform", "int", "categorical")
OBJECTIVES = ("auc", "final")


@dataclass(frozen=True)
class Search:
    """One `--search KEY=KIND:ARGS` axis."""

    key: str
    kind: str
    args: tuple[str, ...]

    def suggest(self, trial: Any) -> Any:
        if self.kind == "loguniform":
            return trial.suggest_float(self.key, float(self.args[0]), float(self.args[1]), log=True)
        if self.kind == "uniform":
            return trial.suggest_float(self.key, float(self.args[0]), float(self.args[1]))
        if self.kind == "int":
            return trial.suggest_int(self.key, int(self.args[0]), int(self.args[1]))
        return trial.suggest_categorical(self.key, list(self.args))


def parse_search(items: list[str]) -> list[Search]:
    """`["method.reward_lr=loguniform:1e-5:1e-2", ...]`: syntax and bounds (keys are checked
    against the method by `soar_core.runs.overrides`, as `--set` keys are)."""
    out: list[Search] = []
    for item in items:
        key, sep, spec = item.partition("=")
        kind, _, rest = spec.partition(":")
        key, kind = key.strip(), kind.strip()
        if not sep or not key or kind not in KINDS:
            raise UsageError(f"--search expects KEY=KIND:ARGS with KIND one of {', '.join(KINDS)} "
                             f"(e.g. method.reward_lr=loguniform:1e-5:1e-2), got '{item}'"
                             f"{did_you_mean(kind, list(KINDS)) if sep else ''}")
        args = tuple(a.strip() for a in (rest.split(",") if kind == "categorical"
                                         else rest.split(":")))
        if kind == "categorical":
            if not all(args) or len(set(args)) < 2:
                raise UsageError(f"--search {key}: categorical needs two or more values a,b,...")
        else:
            try:
                lo, hi = (int(a) for a in args) if kind == "int" else (float(a) for a in args)
            except ValueError:
                raise UsageError(f"--search {key}={spec}: {kind} takes LOW:HIGH numbers") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise UsageError(f"--search {key}={spec}: needs finite LOW < HIGH")
            if kind == "loguniform" and lo <= 0:
                raise UsageError(f"--search {key}={spec}: loguniform needs LOW > 0")
        if key in {s.key for s in out}:
            raise UsageError(f"--search {key} given twice")
        out.append(Search(key, kind, args))
    if not out:
        raise UsageError("--search is required (e.g. --search method.reward_lr=loguniform:1e-5:1e-2)")
    return out


def objective_value(returns: list[float], objective: str) -> float:
    """auc: the mean deterministic return over the evaluations so far (the area under the curve
    per step, evaluations being evenly spaced); final: the last one."""
    return float(returns[-1]) if objective == "final" else float(sum(returns) / len(returns))


@dataclass
class TuneSpec:
    """Everything a worker needs (picklable: a SLURM job unpickles it)."""

    algo: str
    env: str
    seed: int
    steps: int | None
    searches: list[Search]
    fixed: dict[str, str]
    trials: int
    objective: str
    out: Path
    storage: str
    study_name: str
    expert_root: Path
    startup_trials: int = 3
    sampler_seed: int = 0
    threads: int = 1
    extra: dict[str, Any] = field(default_factory=dict)

    def storage_object(self) -> Any:
        import optuna

        if self.storage == "journal":
            from optuna.storages.journal import JournalFileBackend

            return optuna.storages.JournalStorage(JournalFileBackend(str(self.out / "study.journal")))
        if self.storage == "sqlite":
            return f"sqlite:///{(self.out / 'study.db').resolve()}"
        return self.storage

    def study(self) -> Any:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        return optuna.create_study(
            storage=self.storage_object(), study_name=self.study_name, direction="maximize",
            load_if_exists=True, sampler=optuna.samplers.TPESampler(seed=self.sampler_seed),
            pruner=optuna.pruners.MedianPruner(n_startup_trials=self.startup_trials))


def preset(spec: TuneSpec) -> Any:
    from soar_core.runs.resolve import resolve

    return resolve(spec.algo, spec.env, spec.seed, spec.steps, expert_root=spec.expert_root)


def trial_config(spec: TuneSpec, values: dict[str, Any]) -> Any:
    from soar_core.runs.overrides import apply, as_set_value

    return apply(preset(spec), {**spec.fixed, **{k: as_set_value(v) for k, v in values.items()}})


def run_trial(spec: TuneSpec, trial: Any) -> float:
    """One trial: an ordinary run folder trained (or skipped, or resumed) with the pruner fed."""
    import optuna
    import pandas as pd

    from soar_core.runs.execute import StopRun, execute, is_done

    cfg = trial_config(spec, {s.key: s.suggest(trial) for s in spec.searches})
    run_dir = spec.out / "trials" / cfg.dirname()
    trial.set_user_attr("run_dir", str(run_dir))
    trial.set_user_attr("run_id", cfg.run_id())
    trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
    returns: list[float] = []

    def on_iteration(row: dict[str, Any]) -> None:
        returns.append(float(row["det_return"]))
        trial.report(objective_value(returns, spec.objective), int(row["step"]))
        if trial.should_prune():
            raise StopRun(f"pruned by `soar tune` (median rule) at step {int(row['step']):,}")

    if not is_done(run_dir, cfg):  # a complete run of this id is not trained again
        state = execute(cfg.to_dict(), str(run_dir), str(spec.expert_root),
                        on_iteration=on_iteration)
        if state == "stopped":
            raise optuna.TrialPruned()
        if state != "done":
            raise SoarError(f"trial {trial.number} {state}: {run_dir / 'log.txt'}")
    curve = pd.read_parquet(run_dir / "curve.parquet")
    return objective_value(curve["det_return"].tolist(), spec.objective)


def counted(study: Any) -> int:
    from optuna.trial import TrialState

    return sum(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in study.trials)


def worker(spec: TuneSpec) -> int:
    """Fill the study until it holds `trials` finished (complete or pruned) trials."""
    import optuna
    import torch

    torch.set_num_threads(spec.threads)
    study = spec.study()
    stop = optuna.study.MaxTrialsCallback(
        spec.trials, states=(optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED))
    failed = 0
    while counted(study) < spec.trials:
        before = counted(study)
        study.optimize(lambda t: run_trial(spec, t), n_trials=1, callbacks=[stop],
                       catch=(SoarError,))
        failed = failed + 1 if counted(study) == before else 0
        if failed >= 3:  # a search that only fails would otherwise never end
            last = study.trials[-1]
            raise SoarError(f"3 trials in a row failed; the last: {last.user_attrs.get('run_dir')}"
                            f"/log.txt")
    return counted(study)


def recover(spec: TuneSpec) -> int:
    """Trials left running by a killed study whose workers are gone: failed, and their values
    enqueued again (the same run ids, so their folders resume). Returns how many."""
    from optuna.trial import TrialState

    from soar_core.runs.execute import process_alive

    study = spec.study()
    n = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        host, _, pid = str(t.user_attrs.get("worker", "")).partition(":")
        if host == socket.gethostname() and pid.isdigit() and process_alive(int(pid)):
            continue
        study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        study.enqueue_trial(t.params, skip_if_exists=False)
        n += 1
    return n


def best_study_file(spec: TuneSpec, study: Any) -> Path:
    """`OUT/best.yaml`: the best trial as a study file (`soar run --study` runs it)."""
    import yaml

    from soar_core.files import atomic_write_text
    from soar_core.runs.overrides import as_set_value

    best = study.best_trial
    sets = {**spec.fixed, **{k: as_set_value(v) for k, v in best.params.items()}}
    data = {"description": (f"The best of {counted(study)} `soar tune` trials "
                            f"({spec.objective} {best.value:.4g}, trial {best.number}) of "
                            f"{spec.algo} on {spec.env}; study {spec.study_name}."),
            "algos": [spec.algo], "envs": [spec.env], "seeds": f"{spec.seed},",
            "out": str(spec.out / "trials"),
            **({"steps": spec.steps} if spec.steps else {}),
            "set": {k: [v] for k, v in sets.items()}}
    path = spec.out / "best.yaml"
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))
    return path


def run_workers(spec: TuneSpec, backend: str, workers: int, partition: str | None = None,
                time_min: int | None = None) -> None:
    """`workers` workers fill the study: in this process (debug), as local processes, or as a
    SLURM job array (submitit); each stops once the study holds `trials` finished trials."""
    if backend == "debug":
        worker(spec)
        return
    import submitit

    if backend == "local":
        ex = submitit.LocalExecutor(folder=spec.out / "_submitit")
        ex.update_parameters(timeout_min=time_min or 7 * 24 * 60)
    else:
        ex = submitit.AutoExecutor(folder=spec.out / "_submitit", cluster="slurm")
        ex.update_parameters(name="soar-tune", timeout_min=time_min or 24 * 60, cpus_per_task=
                             spec.threads, **({"slurm_partition": partition} if partition else {}))
    jobs = [ex.submit(worker, spec) for _ in range(workers)]
    for job in jobs:
        try:
            job.result()
        except Exception as e:  # noqa: BLE001 (a worker's failure: its log names it)
            raise SoarError(f"a tune worker failed ({type(e).__name__}); its log: "
                            f"{job.paths.stderr}") from None
