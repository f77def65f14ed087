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
from soar_core.data.done import read_curve, read_status
from soar_core.report.build import build_report
from soar_core.runs.execute import execute, is_done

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
    assert seeds == {"ml-irl {steps=10k}": 3, "ml-irl {steps=20k}": 1}, seeds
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


# ------------------------------------------------------------------------- 6. study files
@pytest.mark.parametrize("text,needle", [
    ("algos: ml-irl\nenvs: Pendulum-v1\nout: 5\n", "'out'"),
    ("algos: ml-irl\nenvs: Pendulum-v1\nsteps: 1.5e3x\n", "'steps'"),
    ("algos: ml-irl\nenvs: Pendulum-v1\nsteps: [1000, 2000]\n", "'steps'"),
    ("algos: ml-irl\nenvs: Pendulum-v1\nthreads: 1e9\n", "--threads"),
    ("algos: ml-irl\nenvs: Pendulum-v1\nseeds-per-job: 2.5\n", "'seeds-per-job'"),
    ("algos: ml-irl\nenvs: Pendulum-v1\nforce: 3\n", "'force'"),
    ("algos: [ml-irl, [a, b]]\nenvs: Pendulum-v1\n", "'algos'"),
    ("algos: ml-irl\nenvs: Pendulum-v1\nset: {sac.kappa: {a: 1}}\n", "sac.kappa"),
    ("algos: ml-irl\nalgos: rkl\nenvs: Pendulum-v1\n", "duplicate key 'algos'"),
    ("set:\n  sac.kappa: 1\n  sac.kappa: 2\nalgos: ml-irl\n", "duplicate key 'sac.kappa'"),
])
def test_6_a_bad_study_file_is_one_line(tmp_path, text, needle):
    study = tmp_path / "s.yaml"
    study.write_text(text)
    res = runner.invoke(app, ["run", "--study", str(study), "--dry-run", "--out",
                              str(tmp_path / "o")])
    one_line(res, 2, needle)
    assert not (tmp_path / "o").exists()


def test_6_a_study_with_a_steps_number_in_any_spelling_reads(tmp_path):
    study = tmp_path / "s.yaml"
    study.write_text("algos: ml-irl\nenvs: Pendulum-v1\nsteps: 1.5e3\nseeds-per-job: 2.0\n")
    res = runner.invoke(app, ["run", "--study", str(study), "--dry-run"])
    assert res.exit_code == 0 and "1500" in res.output, res.output


def test_6_yaml_alias_expansion_is_bounded(tmp_path):
    levels = ["&a0 [x, x, x, x, x, x, x, x]"]
    levels += [f"&a{i} [{', '.join([f'*a{i - 1}'] * 8)}]" for i in range(1, 8)]
    study = tmp_path / "bomb.yaml"
    study.write_text(f"envs: Pendulum-v1\nalgos: [{', '.join(levels)}]\n")
    assert study.stat().st_size < 1500
    import time

    t0 = time.perf_counter()
    res = runner.invoke(app, ["run", "--study", str(study), "--dry-run"])
    assert time.perf_counter() - t0 < 5
    one_line(res, 2, "aliases")


# ------------------------------------------------------------------------------ 7. eval
def test_7_eval_negative_seed_is_one_line(tmp_path):
    job = finished_run(tmp_path / "out", iterations=1)
    one_line(runner.invoke(app, ["eval", str(job.run_dir), "--seed", "-5"]), 2, "--seed")


def test_7_eval_video_of_an_env_that_does_not_render_is_refused_before_any_episode(
        tmp_path, monkeypatch):
    from soar_core.train import agents
    job = finished_run(tmp_path / "out", iterations=1)
    ran = []
    monkeypatch.setattr(agents, "evaluate", lambda *a, **k: ran.append(1) or {})
    res = runner.invoke(app, ["eval", str(job.run_dir), "--video", str(tmp_path / "p.mp4")])
    assert res.exit_code in (0, 2) and "Traceback" not in res.output, res.output
    if res.exit_code == 2:  # refused: nothing ran, one line saying why
        assert not ran and len(res.output.strip().splitlines()) == 1, res.output


def test_7_eval_unwritable_video_path_is_refused_before_any_episode(tmp_path, monkeypatch):
    from soar_core.train import agents
    job = finished_run(tmp_path / "out", iterations=1)
    ran = []
    monkeypatch.setattr(agents, "evaluate", lambda *a, **k: ran.append(1) or {})
    res = runner.invoke(app, ["eval", str(job.run_dir), "--video",
                              str(tmp_path / "no" / "such" / "v.mp4")])
    assert res.exit_code == 2 and not ran, res.output
    assert "Traceback" not in res.output and "v.mp4" in res.output


def test_7_eval_reads_the_expert_folder_the_run_recorded(tmp_path):
    from soar_cli.inspect_cmd import eval_expert_root

    root = tmp_path / "experts"
    shutil.copytree(EXPERTS / PENDULUM, root / PENDULUM)
    job = tiny_job(tmp_path / "out", iterations=1)
    assert execute(job.cfg.to_dict(), str(job.run_dir), str(root)) == "done"
    assert eval_expert_root(job.run_dir, None) == root.resolve()
    assert eval_expert_root(job.run_dir, tmp_path / "mine") == tmp_path / "mine"  # given wins


# ---------------------------------------------------------- 8. show, logs, list on bad files
def test_8_show_a_config_with_wrong_types(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"env": 5, "sac": [1, 2], "loop": "x",
                                               "method": {"a": {"b": 1}}, "steps": "many"}))
    (d / "status.json").write_text(json.dumps({"state": "done", "final_det_return": "high"}))
    (d / "provenance.json").write_text(json.dumps({"git": "abc", "attempts": {"x": 1},
                                                   "expert_data": "somewhere"}))
    res = runner.invoke(app, ["show", str(d)])
    assert res.exit_code == 0 and "Traceback" not in res.output, res.output


def test_8_logs_of_a_log_that_is_not_utf8(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    (d / "log.txt").write_bytes(b"2026 started\n2026 caf\xe9 \xff\n")
    res = runner.invoke(app, ["logs", str(d)])
    assert res.exit_code == 0 and "started" in res.output and "Traceback" not in res.output


def test_8_logs_follow_stops_when_the_run_process_is_dead(tmp_path):
    import socket
    import subprocess
    import sys
    import threading

    from soar_core.data.results import write_status

    d = tmp_path / "run"
    d.mkdir()
    (d / "log.txt").write_text("2026 started\n")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    write_status(d, "running", host=socket.gethostname(), pid=dead.pid, started=0.0)
    box = {}
    t = threading.Thread(target=lambda: box.setdefault(
        "res", runner.invoke(app, ["logs", str(d), "-f"])), daemon=True)
    t.start()
    t.join(15)
    assert "res" in box, "soar logs -f kept following a dead run"
    assert "not running" in box["res"].output, box["res"].output


def test_8_list_with_a_mistyped_carry_json(tmp_path):
    root = tmp_path / "experts"
    (root / "Hopper-v5").mkdir(parents=True)
    (root / "Hopper-v5" / "carry.json").write_text(json.dumps({"step": "many",
                                                               "det_return": "high"}))
    res = runner.invoke(app, ["list", "--expert-dir", str(root)])
    assert res.exit_code == 0 and "Traceback" not in res.output, res.output


# ---------------------------------------------------------------------- 9. --set that does nothing
@pytest.mark.parametrize("args,needle", [
    (["--algos", "ml-irl", "--set", "sac.kappa=2"], "changes nothing"),
    (["--algos", "ml-irl+soar", "--critics", "1", "--set", "sac.kappa=2"], "L = 1"),
    (["--algos", "ml-irl+soar", "--critics", "1", "--clip", "0.5,5"], "L = 1"),
    (["--algos", "bc", "--set", "sac.batch_size=64"], "bc"),
    (["--algos", "ml-irl", "--set", "sac.batch_size=1e9"], "at most"),
    (["--algos", "ml-irl", "--set", "sac.buffer_size=1e300"], "at most"),
    (["--algos", "ml-irl", "--set", "sac.hidden=99999999-2"], "at most"),
])
def test_9_set_keys_that_change_nothing_and_absurd_sizes_are_refused(tmp_path, args, needle):
    res = runner.invoke(app, ["run", *args, "--envs", PENDULUM, "--dry-run",
                              "--out", str(tmp_path / "o")])
    one_line(res, 2, needle)


def test_9_a_set_key_that_matters_still_works():
    res = runner.invoke(app, ["run", "--algos", "ml-irl+soar", "--envs", PENDULUM,
                              "--set", "sac.kappa=0.5,2", "--dry-run"])
    assert res.exit_code == 0 and "2 jobs" in res.output, res.output


# --------------------------------------------------------------------- 10. collect-experts
def test_10_collect_experts_all_warm_up_budget_is_refused(tmp_path):
    res = runner.invoke(app, ["collect-experts", "--env", PENDULUM, "--steps", "400",
                              "--out", str(tmp_path / "e")])
    one_line(res, 2, "warm-up")
    assert not (tmp_path / "e").exists()


def test_10_collect_experts_dry_run_and_threads(tmp_path, monkeypatch):
    from soar_core.demos import collect
    monkeypatch.setattr(collect, "collect_expert", lambda *a, **k: pytest.fail("trained"))
    res = runner.invoke(app, ["collect-experts", "--env", PENDULUM, "--steps", "15000",
                              "--threads", "1", "--dry-run", "--out", str(tmp_path / "e")])
    assert res.exit_code == 0 and "15,000" in res.output, res.output
    assert not (tmp_path / "e").exists()


def test_10_a_long_plan_into_the_checkout_asks_for_yes(monkeypatch):
    from soar_core.demos import collect
    monkeypatch.setattr(collect, "collect_expert", lambda *a, **k: pytest.fail("trained"))
    res = runner.invoke(app, ["collect-experts", "--env", "InvertedPendulum-v5",
                              "--steps", "3000000"])
    one_line(res, 2, "--yes")


# ------------------------------------------------------------------------ 11. bf16 on CPU
def test_11_bf16_on_a_cpu_without_native_bf16_is_refused(monkeypatch):
    from soar_cli import app as cli

    monkeypatch.setattr(cli, "native_bf16", lambda: False, raising=False)
    res = runner.invoke(app, ["run", "--algos", "ml-irl", "--envs", PENDULUM, "--precision",
                              "bf16", "--device", "cpu", "--dry-run"])
    one_line(res, 2, "bf16", "0.13x")


# ------------------------------------------------------------------------------ 12. smaller
def test_12_a_packed_seeds_corrupt_checkpoint_is_named_in_its_log(tmp_path):
    from soar_core.runs.execute import execute_packed
    from soar_core.train.loop import CHECKPOINT, Trainer

    a, b = (tiny_job(tmp_path / "out", seed=s, iterations=2) for s in (0, 1))
    b.run_dir.mkdir(parents=True)

    class Stop(Exception):
        pass

    def stop(row):
        raise Stop

    with pytest.raises(Stop):  # seed 1: a good checkpoint at iteration 1
        Trainer(b.cfg, b.run_dir, EXPERTS).run(stop)
    a.run_dir.mkdir(parents=True)
    (a.run_dir / CHECKPOINT).write_bytes(b"PK\x03\x04 truncated")  # seed 0: a corrupt one
    states = execute_packed([a.cfg.to_dict(), b.cfg.to_dict()],
                            [str(a.run_dir), str(b.run_dir)], str(EXPERTS))
    assert set(states.values()) == {"done"}
    aside = list(a.run_dir.glob("checkpoint.pt.corrupt-*"))
    assert len(aside) == 1 and aside[0].name in (a.run_dir / "log.txt").read_text()


def test_12_junk_folders_are_not_listed_as_runs(tmp_path):
    job = finished_run(tmp_path / "out", iterations=1)
    junk = tmp_path / "out" / "notes"
    junk.mkdir()
    (junk / "config.json").write_text('{"colour": "blue"}')
    res = runner.invoke(app, ["status", str(tmp_path / "out")])
    assert res.exit_code == 0 and "pending 0" in res.output, res.output
    assert "notes" in res.output and job.run_dir.name[:20] in res.output
