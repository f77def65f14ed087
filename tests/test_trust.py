"""Done means complete, groups mean configurations, every bad input gets one line (issue 24).

One test (or a few) per item of the issue, numbered as there. Each failed on the code before
the change; the closing note of issue 24 has the before/after table."""

from __future__ import annotations

import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import EXPERTS, tiny_job
from rich.console import Console
from typer.testing import CliRunner

from soar_cli.app import app
from soar_cli.backends import effective_state
from soar_cli.sweep import run_sweep
from soar_core.report import build_report
from soar_core.results import read_curve, read_status
from soar_core.runs import execute, is_done

runner = CliRunner()
PENDULUM = "Pendulum-v1"


def quiet() -> Console:
    return Console(file=io.StringIO(), width=250, force_terminal=False)


def finished_run(out: Path, iterations: int = 3, **loop):
    job = tiny_job(out, iterations=iterations, **loop)
    assert run_sweep([job], backend="debug", expert_root=EXPERTS, console=quiet())["done"] == 1
    return job


def one_line(res, code: int, *needles: str) -> None:
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output
    for n in needles:
        assert n in res.output, res.output


# ------------------------------------------------------ 1. the report groups by configuration
def _fake_run(root: Path, name: str, seed: int, steps: int, level: float) -> None:
    d = root / name
    d.mkdir(parents=True)
    grid = np.arange(5000, steps + 1, 5000)
    pd.DataFrame({"env": "Hopper-v5", "algo": "ml-irl", "seed": seed, "run_id": name,
                  "step": grid, "det_return": level + grid / 1000}).to_parquet(d / "curve.parquet")
    cfg = {"env": "Hopper-v5", "algo": "ml-irl", "seed": seed, "steps": steps,
           "loop": {"iteration_steps": 5000, "rollouts": 10}, "device": "cpu"}
    (d / "config.json").write_text(json.dumps(cfg))
    (d / "status.json").write_text(json.dumps({"state": "done"}))


def test_1_seeds_of_one_configuration_stay_one_group(tmp_path):
    for seed in range(3):
        _fake_run(tmp_path / "res", f"a{seed}", seed, 10000, 100.0 * seed)
    _fake_run(tmp_path / "res", "b0", 0, 20000, 0.0)  # seed 0 also run with more steps
    s = build_report([tmp_path / "res"], tmp_path / "rep", normalize="expert", n_boot=20,
                     expert_dir=tmp_path)
    final = pd.read_csv(s.tables["final_scores"])
    seeds = dict(zip(final["method"], final["n_seeds"], strict=True))
    assert seeds == {"ml-irl {steps=10000}": 3, "ml-irl {steps=20000}": 1}, seeds
    assert not any("missing seed" in w and "10000" in w for w in s.warnings), s.warnings


# ----------------------------------------------------- 2. one definition of a complete curve
def _damage(d: Path, how: str) -> None:
    df = read_curve(d)
    if how == "single row":
        df = df.iloc[-1:]
    elif how == "gap":
        df = df.iloc[[0, 2]]
    elif how == "nan returns":
        df["det_return"] = float("nan")
    df.to_parquet(d / "curve.parquet")


@pytest.mark.parametrize("how", ["single row", "gap", "nan returns"])
def test_2_a_curve_that_reaches_the_budget_but_is_not_whole_is_not_done(tmp_path, how):
    job = finished_run(tmp_path / "out")
    d = job.run_dir
    _damage(d, how)
    assert read_curve(d)["step"].max() == job.cfg.steps  # it still reaches the budget
    assert not is_done(d, job.cfg) and not is_done(d)
    assert effective_state(d, set()) == "incomplete"
    res = runner.invoke(app, ["show", str(d)])
    assert "state: incomplete" in res.output, res.output
    s = build_report([tmp_path / "out"], tmp_path / "rep", normalize="expert", n_boot=20,
                     expert_dir=EXPERTS)
    assert any("partial run" in w or "have NaN det_return" in w for w in s.warnings), s.warnings


def test_2_show_and_status_agree_on_an_unreadable_curve(tmp_path):
    job = finished_run(tmp_path / "out", iterations=2)
    (job.run_dir / "curve.parquet").write_bytes(b"PAR1 garbage")
    res = runner.invoke(app, ["show", str(job.run_dir)])
    assert "state: incomplete" in res.output and "state: done" not in res.output, res.output
    status = json.loads(runner.invoke(app, ["status", str(tmp_path / "out"), "--json"]).output)
    assert status["runs"][0]["state"] == "incomplete"


# ------------------------------------------------------------- 3. symlinked run folders
def test_3_a_symlinked_run_folder_counts_the_same_everywhere(tmp_path):
    job = finished_run(tmp_path / "elsewhere", iterations=2)
    (tmp_path / "res").mkdir()
    os.symlink(job.run_dir, tmp_path / "res" / job.run_dir.name)
    status = json.loads(runner.invoke(app, ["status", str(tmp_path / "res"), "--json"]).output)
    assert status["counts"]["done"] == 1
    s = build_report([tmp_path / "res"], tmp_path / "rep", normalize="expert", n_boot=20,
                     expert_dir=EXPERTS)
    assert not any("no curve.parquet" in w for w in s.warnings), s.warnings
    final = pd.read_csv(s.tables["final_scores"])
    assert final.loc[final["env"] == PENDULUM, "n_seeds"].tolist() == [1]


# --------------------------------------------------------- 4. output paths that are not UTF-8
@pytest.mark.parametrize("command", ["run", "collect-experts", "report"])
def test_4_an_output_path_that_is_not_utf8_is_refused_up_front(tmp_path, command):
    bad = tmp_path / os.fsdecode(b"out\xff")
    args = {"run": ["run", "--algos", "ml-irl", "--envs", PENDULUM, "--steps", "400",
                    "--backend", "debug"],
            "collect-experts": ["collect-experts", "--env", PENDULUM, "--steps", "400"],
            "report": ["report", str(EXPERTS)]}[command]
    res = runner.invoke(app, [*args, "--out", str(bad)])
    one_line(res, 2, "not UTF-8")
    assert not bad.exists()


# ------------------------------------------------------- 5. bookkeeping never fails training
def test_5_an_unwritable_tensorboard_folder_warns_once_and_the_run_finishes(tmp_path):
    job = tiny_job(tmp_path / "out", iterations=3, tensorboard=True)
    d = job.run_dir
    d.mkdir(parents=True)
    (d / "tensorboard").write_text("a file where the folder should be")
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "done"
    log = (d / "log.txt").read_text()
    assert log.count("TensorBoard") == 1 and "the curve is unaffected" in log, log
    assert len(read_curve(d)) == 3


def test_5_a_damaged_provenance_is_kept_aside_and_repaired_with_a_log_line(tmp_path):
    job = finished_run(tmp_path / "out", iterations=2)
    d = job.run_dir
    (d / "provenance.json").write_text('{"attempts": [{"started": "earlier"')  # torn
    shutil.rmtree(d / "agent.pt", ignore_errors=True)
    assert execute(job.cfg.to_dict(), str(d), str(EXPERTS)) == "done"
    aside = list(d.glob("provenance.json.corrupt-*"))
    assert len(aside) == 1 and aside[0].read_text().startswith('{"attempts"')
    assert f"kept as {aside[0].name}" in (d / "log.txt").read_text()
    assert json.loads((d / "provenance.json").read_text())["attempts"]
    assert read_status(d)["state"] == "done"

