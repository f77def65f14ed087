"""`soar tune` (issue 28): an Optuna search whose trials are ordinary run folders, pruned by a
median rule fed by each evaluation, resumable, with the best trial written as a study file."""

from __future__ import annotations

import signal
import socket

import optuna
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from soar_cli import tune as t
from soar_cli.app import app

TINY = ["loop.iteration_steps=200", "loop.start_steps=100", "loop.update_after=100",
        "loop.rollouts=2", "loop.eval_episodes=2", "loop.horizon=50", "sac.hidden=32-32",
        "sac.batch_size=16"]


def tune_args(out, *extra: str) -> list[str]:
    args = ["tune", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--steps", "1000", "--objective", "final",
            "--search", "method.reward_lr=loguniform:1e-4:1e-1",
            "--search", "sac.actor_lr=loguniform:1e-5:1e-2", "--trials", "3",
            "--startup-trials", "1", "--backend", "debug", "--out", str(out), *extra]
    for s in TINY:
        args += ["--set", s]
    return args


def test_a_three_trial_pendulum_search_prunes_and_its_best_reruns(tmp_path) -> None:
    res = CliRunner().invoke(app, tune_args(tmp_path / "tune"))
    assert res.exit_code == 0, res.output
    study = optuna.load_study(study_name="ml-irl__Pendulum-v1",
                              storage=f"sqlite:///{tmp_path / 'tune' / 'study.db'}")
    states = [tr.state for tr in study.trials]
    assert states.count(optuna.trial.TrialState.COMPLETE) >= 1
    assert optuna.trial.TrialState.PRUNED in states, states  # the pruner was fed and acted
    pruned = next(tr for tr in study.trials if tr.state == optuna.trial.TrialState.PRUNED)
    assert pruned.intermediate_values  # reported at evaluation steps
    folder = tmp_path / "tune" / "trials"
    assert len(list(folder.glob("Pendulum-v1__ml-irl__s0__*"))) == len(study.trials)
    # the best trial as a study file, run again by `soar run --study`: the same curve
    best = yaml.safe_load((tmp_path / "tune" / "best.yaml").read_text())
    assert set(best["set"]) >= {"method.reward_lr", "sac.actor_lr", "loop.horizon"}
    rerun = CliRunner().invoke(app, ["run", "--study", str(tmp_path / "tune" / "best.yaml"),
                                     "--backend", "debug", "--out", str(tmp_path / "rerun")])
    assert rerun.exit_code == 0, rerun.output
    (again,) = (tmp_path / "rerun").glob("Pendulum-v1__*")
    original = folder / again.name  # the same run id as the trial
    assert study.best_trial.user_attrs["run_dir"] == str(original)
    a, b = (pd.read_parquet(d / "curve.parquet")["det_return"] for d in (original, again))
    assert a.tolist() == b.tolist()
    # running the tune again adds nothing: the study already holds 3 finished trials
    res = CliRunner().invoke(app, tune_args(tmp_path / "tune"))
    assert res.exit_code == 0 and len(optuna.load_study(
        study_name="ml-irl__Pendulum-v1",
        storage=f"sqlite:///{tmp_path / 'tune' / 'study.db'}").trials) == len(study.trials)


def test_a_killed_study_enqueues_its_orphaned_trials_again(tmp_path) -> None:
    spec = t.TuneSpec("ml-irl", "Pendulum-v1", 0, 600, t.parse_search(
        ["method.reward_lr=loguniform:1e-4:1e-1"]), {}, 3, "auc", tmp_path, "journal", "s",
        tmp_path)
    study = spec.study()
    orphan = study.ask()
    orphan.suggest_float("method.reward_lr", 1e-4, 1e-1, log=True)
    orphan.set_user_attr("worker", f"{socket.gethostname()}:999999999")  # no such process
    assert t.recover(spec) == 1
    study = spec.study()
    assert study.trials[0].state == optuna.trial.TrialState.FAIL
    assert study.trials[1].state == optuna.trial.TrialState.WAITING
    assert study.trials[1].params == {} and study.trials[1].system_attrs[
        "fixed_params"] == orphan.params


@pytest.mark.parametrize("args, needle", [
    (["--search", "method.reward_lr=gauss:1:2"], "KIND one of loguniform"),
    (["--search", "method.reward_lr=loguniform:0:1"], "loguniform needs LOW > 0"),
    (["--search", "method.nope=uniform:0:1"], "unknown key 'method.nope'"),
    (["--search", "sac.batch_size=loguniform:1e-3:1"], "expected an integer"),
    (["--objective", "best"], "--objective must be one of auc, final"),
])
def test_bad_tune_input_is_one_line(args, needle, tmp_path) -> None:
    base = ["tune", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--backend", "debug",
            "--out", str(tmp_path)]
    if not any(a == "--search" for a in args):
        base += ["--search", "method.reward_lr=loguniform:1e-4:1e-1"]
    res = CliRunner().invoke(app, base + args)
    assert res.exit_code == 2 and needle in res.output, res.output


class Deadline(Exception):
    pass


def test_a_search_whose_trials_all_fail_stops_with_one_line(tmp_path, monkeypatch) -> None:
    def broken(spec, trial):
        raise t.SoarError("trial failed: see its log")

    def too_long(signum, frame):  # a search that never stops fails the test instead of hanging
        raise Deadline("the all-failing search did not stop within 60 s")

    monkeypatch.setattr(t, "run_trial", broken)
    previous = signal.signal(signal.SIGALRM, too_long)
    signal.alarm(60)
    try:
        res = CliRunner().invoke(app, tune_args(tmp_path / "tune"))
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert res.exit_code == 1 and "3 trials in a row failed" in res.output, res.output
