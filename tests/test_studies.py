"""Study files with parts: one committed file plans a whole study of several grids."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from soar_cli.app import app
from soar_cli.studies import load_parts, load_study
from soar_core.errors import UsageError

ROOT = Path(__file__).resolve().parents[1]
STUDY = """
envs: [Pendulum-v1]
steps: 2000
set: {loop.eval_episodes: [5]}
parts:
  base:
    algos: [ml-irl]
    seeds: 2
  remedy:
    algos: [ml-irl]
    seeds: 1
    set: {method.reward_center: [true]}
"""


def test_parts_overlay_the_top_level_options_and_merge_set(tmp_path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(STUDY)
    (a, base), (b, remedy) = load_parts(f)
    assert (a, b) == ("base", "remedy")
    assert base["envs"] == remedy["envs"] == "Pendulum-v1" and base["steps"] == 2000
    assert base["seeds"] == "2" and remedy["seeds"] == "1"
    assert base["set_"] == ["loop.eval_episodes=5"]
    assert sorted(remedy["set_"]) == ["loop.eval_episodes=5", "method.reward_center=True"]
    assert [n for n, _ in load_parts(f, ["remedy"])] == ["remedy"]
    with pytest.raises(UsageError, match="no such part"):
        load_parts(f, ["remdy"])
    with pytest.raises(UsageError, match="has parts"):
        load_study(f)


def test_a_dry_run_plans_every_part_and_part_picks_one(tmp_path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(STUDY)
    out = ["--out", str(tmp_path / "runs")]
    res = CliRunner().invoke(app, ["run", "--study", str(f), "--dry-run", *out])
    assert res.exit_code == 0, res.output
    rows = [ln for ln in res.output.splitlines() if ln.startswith("Pendulum-v1\t")]
    assert len(rows) == 3 and sum("method.reward_center=True" in r for r in rows) == 1
    res = CliRunner().invoke(app, ["run", "--study", str(f), "--part", "remedy", "--dry-run",
                                   *out])
    rows = [ln for ln in res.output.splitlines() if ln.startswith("Pendulum-v1\t")]
    assert res.exit_code == 0 and len(rows) == 1
    res = CliRunner().invoke(app, ["run", "--algos", "ml-irl", "--part", "a", "--dry-run", *out])
    assert res.exit_code == 2 and "--part picks parts of a --study file" in res.output


def test_a_json_dry_run_of_a_study_is_one_document(tmp_path) -> None:
    """`--dry-run --json` of a study with parts parses as one JSON object: every part's plan, and
    all their runs together (a script reads N planned runs from `runs`)."""
    f = tmp_path / "s.yaml"
    f.write_text(STUDY)
    res = CliRunner().invoke(app, ["run", "--study", str(f), "--dry-run", "--json", "--out",
                                   str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    plan = json.loads(res.stdout)
    assert [p["part"] for p in plan["parts"]] == ["base", "remedy"]
    assert [len(p["runs"]) for p in plan["parts"]] == [2, 1] and len(plan["runs"]) == 3
    assert plan["core_hours"]["total"] == pytest.approx(
        sum(p["core_hours"]["total"] for p in plan["parts"]))


def test_the_honest_study_file_plans_its_committed_folders() -> None:
    """Every folder docs/honest-study/runs holds is one the study file plans (under the same
    name, so `soar run --study` skips or resumes it), and part a is its six runs."""
    study = str(ROOT / "studies/honest-study.yaml")
    res = CliRunner().invoke(app, ["run", "--study", study, "--dry-run"])
    assert res.exit_code == 0, res.output
    planned = {ln.split("\t")[-1] for ln in res.output.splitlines() if ln.startswith("Hopper-v5\t")}
    committed = {d.name for d in (ROOT / "docs/honest-study/runs").glob("Hopper-v5__*")}
    assert committed and committed <= planned
    res = CliRunner().invoke(app, ["run", "--study", study, "--part", "a", "--dry-run"])
    assert len([ln for ln in res.output.splitlines() if ln.startswith("Hopper-v5\t")]) == 6


def test_the_ensemble_study_file_plans_its_committed_folders() -> None:
    """The reused arm of docs/ensemble-study is the reference study's env-reward runs under their
    own names (sac.ensemble is id-neutral at independent), so the study counts them done."""
    study = str(ROOT / "studies/ensemble-study.yaml")
    res = CliRunner().invoke(app, ["run", "--study", study, "--dry-run"])
    assert res.exit_code == 0, res.output
    planned = {ln.split("\t")[-1] for ln in res.output.splitlines() if ln.startswith("Hopper-v5\t")}
    assert len(planned) == 12
    committed = {d.name for d in (ROOT / "docs/ensemble-study/runs").glob("Hopper-v5__*")}
    assert len(committed) >= 6 and committed <= planned
    reused = {d.name for d in (ROOT / "docs/reference-study/runs").glob("Hopper-v5__*")}
    assert len(committed & reused) == 6


def test_report_study_reads_the_started_runs_of_the_parts_named(tmp_path, monkeypatch) -> None:
    """`soar report --study F --part P` reports the run folders P plans that have a curve, not
    every run beside them (the honest study's parts share one folder)."""
    import pandas as pd

    from soar_cli.report_cmd import _study_inputs

    monkeypatch.chdir(ROOT)  # a study's `out` is relative to where soar runs
    study = Path("studies/honest-study.yaml")
    part_a = _study_inputs(study, "a")
    assert len(part_a) == 6 and all(d.parent == Path("docs/honest-study/runs") for d in part_a)
    absorbing = _study_inputs(study, "b-absorbing")
    assert len(absorbing) == 2 and not set(absorbing) & set(part_a)
    assert all(json.loads((d / "config.json").read_text())["loop"]["absorbing"] for d in absorbing)
    assert len(_study_inputs(study, "a,b-absorbing")) == 8
    out = tmp_path / "report"
    res = CliRunner().invoke(app, ["report", "--study", str(study), "--part", "b-absorbing",
                                   "--n-boot", "20", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "2 of 2 planned runs have started" in res.output
    scores = pd.read_csv(out / "tables/final_scores.csv")
    assert set(scores["n_seeds"]) == {2} and scores["method"].nunique() == 1


def test_report_study_errors_are_one_line(tmp_path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(STUDY.replace("envs:", f"out: {tmp_path / 'runs'}\nenvs:"))
    for args, want in ((["--part", "base"], "--part picks parts of a --study file"),
                       ([str(tmp_path), "--study", str(f)], "not both"),
                       (["--study", str(f), "--part", "bse"], "no such part"),
                       (["--study", str(f)], "none of its 3 planned runs has started")):
        res = CliRunner().invoke(app, ["report", *args, "--out", str(tmp_path / "r")])
        assert res.exit_code != 0 and want in res.output, res.output
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1


def test_status_study_lists_every_planned_run_started_or_not(tmp_path) -> None:
    """`soar status --study F` counts the runs F plans, those with no folder yet as pending
    ("not started"), and --part narrows it; a failed one still exits 1."""
    f = tmp_path / "s.yaml"
    f.write_text(STUDY.replace("envs:", f"out: {tmp_path / 'runs'}\nenvs:"))
    plan = json.loads(CliRunner().invoke(app, ["run", "--study", str(f), "--dry-run",
                                               "--json"]).stdout)
    failed = Path(plan["parts"][0]["runs"][0]["run_dir"])
    failed.mkdir(parents=True)
    (failed / "status.json").write_text(json.dumps({"state": "failed", "error": "diverged"}))
    res = CliRunner().invoke(app, ["status", "--study", str(f), "--json"])
    assert res.exit_code == 1, res.output
    doc = json.loads(res.stdout)
    assert doc["study"] == str(f) and doc["counts"] == {"done": 0, "running": 0, "failed": 1,
                                                         "pending": 2}
    assert [r["note"] for r in doc["runs"]].count("not started (no run folder yet)") == 2
    assert [(r["algo"], r["seed"], r["steps"]) for r in doc["runs"]][1:] == [
        ("ml-irl", 1, 2000), ("ml-irl", 0, 2000)]  # not started: what the plan says they are
    res = CliRunner().invoke(app, ["status", "--study", str(f), "--part", "remedy"])
    assert res.exit_code == 0, res.output
    assert res.output.count("not started") == 1 and "pending 1" in res.output
    assert "0/2000" in res.output  # the plan's steps, though the run has no config yet
    for args, want in ((["--part", "remedy"], "--part picks parts of a --study file"),
                       ([str(tmp_path), "--study", str(f)], "not both")):
        res = CliRunner().invoke(app, ["status", *args])
        assert res.exit_code == 2 and want in res.output, res.output
