"""`soar run --dry-run` before 80 jobs start (issue 28): core-hours per env and algorithm and in
total, the plan as JSON, and full values when piped (nothing cut to "Pendu…")."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from soar_cli.app import app
from soar_core.runs.costs import EPISODE_STEP_S, FIXED_SHARE, core_hours, steps_per_s
from soar_core.runs.resolve import resolve


def dry(*args: str) -> str:
    res = CliRunner().invoke(app, ["run", *args, "--dry-run"])
    assert res.exit_code == 0, res.output
    return res.output


def test_core_hours_scale_with_steps_and_l() -> None:
    base = resolve("ml-irl", "Hopper-v5", 0, 100_000)
    soar = resolve("ml-irl+soar", "Hopper-v5", 0, 100_000)
    episodes = (10 + 2 * 20) * 1000 * EPISODE_STEP_S  # rollouts + evaluations, full length
    per_iteration = 5000 / steps_per_s("Hopper-v5", 1) + episodes
    assert core_hours(base) == pytest.approx(20 * per_iteration / 3600)
    update_l4 = 5000 / steps_per_s("Hopper-v5", 4)
    assert update_l4 == pytest.approx(5000 / steps_per_s("Hopper-v5", 1)
                                      * (FIXED_SHARE + (1 - FIXED_SHARE) * 4))
    assert core_hours(soar) == pytest.approx(20 * (update_l4 + episodes) / 3600)
    assert core_hours(resolve("ml-irl", "Hopper-v5", 0, 200_000)) == pytest.approx(
        2 * core_hours(base))
    # the expert's speeds: slower envs cost more per step
    assert core_hours(resolve("ml-irl", "Humanoid-v5", 0, 100_000)) > core_hours(base)


def test_the_dry_run_ends_with_core_hours_per_env_and_algo_and_in_total(tmp_path) -> None:
    text = dry("--algos", "ml-irl,ml-irl+soar", "--envs", "Hopper-v5", "--seeds", "3",
               "--steps", "300000", "--out", str(tmp_path))
    lines = text.strip().splitlines()
    per = {ln.split(":")[0].strip(): float(ln.split(":")[1]) for ln in lines[-3:-1]}
    total = float(lines[-1].split(":")[1].split()[0])
    want = {a: 3 * core_hours(resolve(a, "Hopper-v5", 0, 300_000))
            for a in ("ml-irl", "ml-irl+soar")}
    assert per["Hopper-v5 ml-irl"] == pytest.approx(want["ml-irl"], abs=0.06)
    assert per["Hopper-v5 ml-irl+soar"] == pytest.approx(want["ml-irl+soar"], abs=0.06)
    assert total == pytest.approx(sum(want.values()), abs=0.06)
    assert "estimated core-hours" in text


def test_the_dry_run_as_json_is_the_plan_as_data(tmp_path) -> None:
    text = dry("--algos", "ml-irl,ml-irl+soar", "--envs", "Hopper-v5,Swimmer-v5", "--seeds",
               "2", "--steps", "50000", "--json", "--out", str(tmp_path))
    plan = json.loads(text[text.index("{"):])
    assert len(plan["runs"]) == 8
    r = plan["runs"][0]
    assert {"env", "algo", "seed", "steps", "critics", "run_id", "run_dir", "core_hours"} <= set(r)
    assert plan["core_hours"]["total"] == pytest.approx(sum(x["core_hours"] for x in plan["runs"]))
    assert plan["core_hours"]["guessed_envs"] == ["Swimmer-v5"]


def test_the_dry_run_names_the_ensemble_and_precision_of_each_run(tmp_path) -> None:
    """Runs of an --ensemble grid differ in no other column, so the axis is shown (as a column
    only where a run leaves the default, always in the JSON)."""
    text = dry("--algos", "ml-irl+soar", "--envs", "Hopper-v5", "--ensemble", "dropout,shared",
               "--out", str(tmp_path))
    rows = [ln.split("\t") for ln in text.splitlines() if "\t" in ln]
    col = rows[0].index("ensemble")
    assert [r[col] for r in rows[1:]] == ["dropout", "shared"] and "precision" not in rows[0]
    assert "ensemble" not in dry("--algos", "ml-irl", "--envs", "Hopper-v5", "--out", str(tmp_path))
    text = dry("--algos", "ml-irl+soar", "--envs", "Hopper-v5", "--ensemble", "dropout,shared",
               "--json", "--out", str(tmp_path))
    runs = json.loads(text[text.index("{"):])["runs"]
    assert [(r["ensemble"], r["precision"]) for r in runs] == [("dropout", "fp32"),
                                                               ("shared", "fp32")]


def test_a_piped_dry_run_prints_every_value_whole(tmp_path) -> None:
    """CliRunner's stdout is not a terminal: tab-separated rows, nothing cut."""
    text = dry("--algos", "ml-irl+soar", "--envs", "Pendulum-v1", "--seeds", "2",
               "--set", "method.reward_lr=0.02", "--out", str(tmp_path))
    rows = [ln.split("\t") for ln in text.splitlines() if "\t" in ln]
    header, body = rows[0], rows[1:]
    assert header[:2] == ["env", "algo"] and len(body) == 2
    for r in body:
        assert len(r) == len(header)
        assert r[0] == "Pendulum-v1" and r[1] == "ml-irl+soar"
        assert r[-1].startswith("Pendulum-v1__ml-irl+soar__s") and len(r[-1].split("__")[-1]) == 12
        assert "method.reward_lr=0.02" in r[header.index("--set (differs from the preset)")]
    assert "…" not in text


def test_status_json_records_carry_env_algo_seed_progress_and_eta(tmp_path) -> None:
    from conftest import tiny_job

    from soar_cli.sweep import run_sweep

    done, half = tiny_job(tmp_path, seed=0), tiny_job(tmp_path, seed=1, iterations=4)
    run_sweep([done], "debug", 1, False)
    # the second run: two of its four iterations, as a stopped run leaves them
    from soar_core.runs.execute import StopRun, execute

    def stop_after_two(row):
        if row["iteration"] == 2:
            raise StopRun("test")

    execute(half.cfg.to_dict(), str(half.run_dir), on_iteration=stop_after_two)
    res = CliRunner().invoke(app, ["status", str(tmp_path), "--json"])
    records = {r["seed"]: r for r in json.loads(res.output[res.output.index("{"):])["runs"]}
    assert records[0]["env"] == "Pendulum-v1" and records[0]["algo"] == "ml-irl"
    assert records[0]["progress"] == 1.0 and records[0]["eta_s"] is None
    assert records[1]["progress"] == pytest.approx(0.5) and records[1]["eta_s"] > 0
    assert records[1]["steps_per_s"] > 0


def test_core_hours_know_the_cheaper_ensembles() -> None:
    ind, drop, shared = (core_hours(resolve("ml-irl+soar", "Hopper-v5", 0, 100_000, ensemble=e))
                         for e in ("independent", "dropout", "shared"))
    assert shared < ind < drop
