"""`make demo`'s plan (issue 29), checked without running it: the base method against the same
method +soar on a cheap env with at least 3 seeds each (so the report's intervals mean something
and it prints no "fewer than 3 seeds" note), the tabular study, a report over both, and the
closing lines read from the report's tables."""

from __future__ import annotations

import math

import pandas as pd
import pytest
from typer.testing import CliRunner

from soar_cli import demo
from soar_cli.app import app
from soar_core.data.envs import ENVIRONMENTS
from soar_core.hyperparams import env_hyperparams


def options(args: list[str]) -> dict[str, str]:
    """`--key value` pairs of one soar command (every option the demo passes has a value)."""
    return {k: v for k, v in zip(args[1::2], args[2::2], strict=False) if k.startswith("--")}


def seed_count(value: str) -> int:
    return len(value.split(",")) if "," in value else int(value)


def runs_of(env: str) -> list[dict[str, str]]:
    return [options(a) for a in demo.PLAN if a[0] == "run" and options(a)["--envs"] == env]


def test_the_demo_trains_base_and_soar_on_a_cheap_env_with_at_least_3_seeds() -> None:
    (run,) = runs_of(demo.ENV)
    assert ENVIRONMENTS[demo.ENV].cheap
    assert set(run["--algos"].split(",")) == {demo.BASE, demo.METHOD} == {"ml-irl", "ml-irl+soar"}
    assert seed_count(run["--seeds"]) >= 3
    # the env's own preset, nothing on top: `soar run --algos ml-irl,ml-irl+soar --envs
    # Pendulum-v1 --seeds 3` is the demo's study (packing and workers are not part of a run)
    assert not {"--steps", "--set", "--critics", "--clip"} & set(run)
    assert env_hyperparams(demo.ENV).steps <= 20_000  # minutes on 2 cores, not the paper's budgets


def test_the_demo_runs_the_tabular_study_and_reports_both() -> None:
    (tab,) = runs_of("tabular-hard")
    assert set(tab["--algos"].split(",")) == {"tabular", "tabular+soar"}
    assert seed_count(tab["--seeds"]) >= 3
    (report,) = [a for a in demo.PLAN if a[0] == "report"]
    assert {r["--out"] for r in (runs_of(demo.ENV) + [tab])} <= set(report)
    assert options(report)["--out"] == str(demo.REPORT)
    assert demo.MAIN_FIGURE.parent.parent == demo.REPORT
    assert [a[0] for a in demo.PLAN] == ["run", "run", "report"]  # the report comes last


def test_every_run_of_the_plan_is_a_valid_soar_command(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # expert data is found from the checkout soar is installed from
    for args in (a for a in demo.PLAN if a[0] == "run"):
        res = CliRunner().invoke(app, [*args, "--dry-run"])
        assert res.exit_code == 0, res.output


def tables(tmp_path, ratio: float, low: float, high: float):
    t = tmp_path / "tables"
    t.mkdir()
    pd.DataFrame([{"env": demo.ENV, "method": demo.METHOD, "baseline": demo.BASE, "target": 0.5,
                   "steps_baseline": 9000.0, "steps_method": 9000.0 * ratio, "ratio": ratio,
                   "ci_low": low, "ci_high": high}]).to_csv(t / "sample_efficiency.csv")
    pd.DataFrame([{"env": demo.ENV, "method": m, "normalization": "d4rl", "n_seeds": 3,
                   "mean": v, "iqm": v, "ci_low": 0.0, "ci_high": 1.0}
                  for m, v in ((demo.BASE, 0.41), (demo.METHOD, 0.87))]).to_csv(
        t / "final_scores.csv")
    return tmp_path


def test_the_headline_is_one_line_with_the_ratio_its_interval_and_the_final_scores(tmp_path):
    line = demo.headline(tables(tmp_path, 0.62, 0.4, math.inf))
    assert "\n" not in line
    assert "Pendulum-v1, 3/3 seeds: ml-irl+soar needs 0.62x the steps of ml-irl" in line
    assert "(95% CI 0.40-inf)" in line and "ml-irl+soar 0.87, ml-irl 0.41" in line


@pytest.mark.parametrize("ratio", [math.nan])
def test_the_headline_says_when_soar_never_reaches_the_base(tmp_path, ratio) -> None:
    line = demo.headline(tables(tmp_path, ratio, math.nan, math.inf))
    assert "ml-irl+soar never reaches ml-irl's final return" in line and "nan" not in line
