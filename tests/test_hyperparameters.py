"""Hyperparameters as data (issue 14): `--set` axes, pinned run ids, provenance, expert data
found from any folder, the design card's commands, and a CLI that answers fast."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import EXPERTS, ROOT, tiny_job
from typer.testing import CliRunner

from soar_cli.app import app
from soar_cli.sweep import expand_grid, run_sweep
from soar_core.data import paths
from soar_core.data.envs import ENVIRONMENTS
from soar_core.errors import UsageError
from soar_core.report.build import load_results
from soar_core.runs.overrides import apply, parse_set
from soar_core.runs.resolve import resolve

runner = CliRunner()


def soar(*args: str):
    return runner.invoke(app, list(args))


# -------------------------------------------------------------------------- stable run ids
# Ids of finished runs that ship in docs/reference-study/ (and of runs without demonstrations):
# a new hyperparameter whose default keeps today's behaviour must leave every one of them alone
# (list it in config.ID_NEUTRAL); a change of meaning bumps config.SCHEMA_VERSION instead.
PINNED = {
    ("ml-irl", "Hopper-v5", 0, 100_000, "env"): "6dafd38f88f0",
    ("ml-irl", "Hopper-v5", 0, 100_000, "learned"): "ae0357d8b5af",
    ("ml-irl+soar", "Hopper-v5", 0, 100_000, "env"): "d5bbd3bcc0df",
    ("ml-irl+soar", "Hopper-v5", 1, 100_000, "learned"): "d9c7925d960e",
    ("sac", "Walker2d-v5", 3, 50_000, "env"): "bcb62f1e18e1",
    # made before sigma, reward_bound, disc_logit_bound were renamed and disc_blocks became data
    ("rkl", "Ant-v5", 0, 100_000, "learned"): "aaf2dc1df0a3",
    ("rkl+soar", "Ant-v5", 2, 100_000, "env"): "897ac2f653e4",
    ("rkl+soar", "Hopper-v5", 0, 100_000, "learned"): "e9fb44f25b55",
    ("csil+soar", "Hopper-v5", 0, 100_000, "learned"): "f87d9bf081ed",
    ("gail", "Hopper-v5", 0, 100_000, "learned"): "75feb2690ab6",
    # Pendulum-v1 is no paper env: its preset became 64-64 SAC networks for `make demo` (issue 29),
    # so its id moved (was ab75a70100ff); every paper env's id above and below is unchanged
    ("opt-ail", "Pendulum-v1", 0, 30_000, "learned"): "28ae89215692",
    ("sqil+soar", "Hopper-v5", 1, 50_000, "learned"): "42bf0f423626",
}


@pytest.mark.parametrize("point", sorted(PINNED))
def test_run_ids_of_existing_configurations_are_pinned(point, tmp_path) -> None:
    algo, env, seed, steps, reward = point
    # the demonstrations' hash is part of an id: envs whose data may still be (re)collected are
    # pinned without data, the two datasets that stay as they are with theirs
    root = EXPERTS if env in ("Hopper-v5", "Pendulum-v1") else tmp_path
    assert resolve(algo, env, seed, steps, expert_root=root,
                   critic_reward=reward).run_id() == PINNED[point]


def test_the_pinned_ids_name_the_shipped_study_folders() -> None:
    shipped = {p.name.rsplit("__", 1)[1] for p in (ROOT / "docs/reference-study/runs").glob("H*")}
    assert {v for k, v in PINNED.items() if k[0] in ("ml-irl", "ml-irl+soar")} <= shipped


# ---------------------------------------------------------------------------------- --set
def test_set_values_are_typed_and_land_in_the_config() -> None:
    cfg = resolve("ml-irl+soar", "Hopper-v5", 0, 10_000, expert_root=EXPERTS)
    new = apply(cfg, {"sac.kappa": "0.5", "loop.eval_episodes": "10",
                      "method.reward_hidden": "128-128", "method.reward_steps": "1e1"})
    assert new.sac.kappa == 0.5 and new.loop.eval_episodes == 10
    assert new.method["reward_hidden"] == (128, 128) and new.method["reward_steps"] == 10
    assert cfg.sac.kappa == 1.0 and new.run_id() != cfg.run_id()  # a copy, a new run
    assert apply(cfg, {"sac.kappa": "1"}).run_id() == cfg.run_id()  # the preset's value: same run


def test_set_is_a_grid_axis_and_the_dry_run_shows_what_differs(tmp_path, monkeypatch) -> None:
    from soar_cli import app as cli

    monkeypatch.setattr(cli.out, "_width", 300)  # restored to None (auto), not to 80
    jobs = expand_grid(["ml-irl+soar"], ["Hopper-v5"], [0], 10_000, [16], None, None, tmp_path,
                       expert_root=EXPERTS, sets=parse_set(["sac.kappa=0.5,1,2"]))
    assert [j.cfg.sac.kappa for j in jobs] == [0.5, 1.0, 2.0]
    assert [j.changed for j in jobs] == [{"sac.kappa": 0.5}, {}, {"sac.kappa": 2.0}]
    res = soar("run", "--algos", "ml-irl+soar", "--envs", "Hopper-v5", "--seeds", "2",
               "--set", "sac.kappa=0.5,1,2", "--set", "loop.eval_episodes=10", "--dry-run",
               "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert "6 jobs" in res.output and "sac.kappa=0.5 loop.eval_episodes=10" in res.output


@pytest.mark.parametrize("args, needle", [
    (["--set", "sac.kapa=1"], "unknown key 'sac.kapa' (did you mean 'sac.kappa'?)"),
    (["--set", "sac.batch_size=0"], "sac.batch_size=0: must be >= 1"),
    (["--set", "sac.gamma=1.5"], "sac.gamma=1.5: must be in [0, 1]"),
    (["--set", "sac.batch_size=2.5"], "expected an integer"),
    (["--set", "method.reward_hidden=64-x"], "expected sizes like 64-64"),
    (["--set", "sac.critics=2"], "use --critics"),
    (["--set", "sac.kappa"], "--set expects KEY=V1,V2"),
    (["--set", "sac.kappa=1", "--set", "sac.kappa=2"], "given twice"),
    (["--algos", "ml-irl,gail", "--set", "method.reward_lr=1e-3"],
     "gail has no such hyperparameter"),
])
def test_bad_set_values_are_one_line_errors(args, needle) -> None:
    algos = [] if "--algos" in args else ["--algos", "ml-irl"]
    res = soar("run", *algos, "--envs", "Hopper-v5", *args, "--dry-run")
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output
    with pytest.raises(UsageError):
        parse_set(["=1"])


@pytest.mark.parametrize("args, needle", [
    (["--algos", "ml-irl+saor", "--envs", "Hopper-v5"], "did you mean 'ml-irl+soar'?"),
    (["--algos", "ml-irl", "--envs", "Hoper-v5"], "did you mean 'Hopper-v5'?"),
])
def test_misspelt_names_get_a_suggestion(args, needle) -> None:
    res = soar("run", *args, "--dry-run")
    assert res.exit_code == 2 and needle in res.output


# ----------------------------------------------------------------------------- provenance
def test_every_run_folder_records_its_provenance_and_the_report_uses_its_scores(tmp_path):
    job = tiny_job(tmp_path, iterations=1)
    os.environ["SOAR_COMMAND"] = "soar run --the-command"
    try:
        run_sweep([job], backend="debug", expert_root=EXPERTS)
    finally:
        del os.environ["SOAR_COMMAND"]
    prov = json.loads((job.run_dir / "provenance.json").read_text())
    meta = json.loads((EXPERTS / "Pendulum-v1" / "meta.json").read_text())
    assert prov["run_id"] == job.cfg.run_id() and prov["versions"]["torch"]
    assert prov["expert_data"]["sha256_12"] == job.cfg.expert_data
    assert prov["expert_data"]["expert_return"] == meta["expert_return"]
    (attempt,) = prov["attempts"]
    assert attempt["command"] == "soar run --the-command" and attempt["state"] == "done"
    assert attempt["threads"] >= 1 and attempt["device"] == "cpu" and attempt["ended"]
    if (ROOT / ".git").exists():
        assert len(prov["git"]["commit"]) == 40 and isinstance(prov["git"]["dirty"], bool)
    prov["expert_data"] |= {"expert_return": 123.0, "random_return": -7.0}
    (job.run_dir / "provenance.json").write_text(json.dumps(prov))
    frame, _ = load_results([tmp_path])
    assert frame["expert_return"].unique().tolist() == [123.0]
    show = soar("show", str(job.run_dir))
    assert show.exit_code == 0 and "sac.kappa" in show.output and "method.reward_lr" in show.output
    assert "soar run --the-command" in show.output
    old = json.loads((job.run_dir / "config.json").read_text())  # as written before the renames
    old["sac"]["clip"] = old["sac"].pop("sigma")
    (job.run_dir / "config.json").write_text(json.dumps(old))
    show = soar("show", str(job.run_dir))
    assert "sac.sigma" in show.output and "sac.clip" not in show.output


# ------------------------------------------------------- expert data from anywhere, defaults
def test_expert_data_is_found_from_any_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(paths.EXPERT_DIR_VAR, raising=False)
    assert paths.default_expert_root() == ROOT / "expert_data"
    monkeypatch.setenv(paths.EXPERT_DIR_VAR, str(tmp_path))
    assert paths.default_expert_root() == tmp_path
    monkeypatch.delenv(paths.EXPERT_DIR_VAR)
    out = subprocess.run([sys.executable, "-m", "soar_cli.app", "run", "--algos", "rkl",
                          "--envs", "Hopper-v5,InvertedPendulum-v5", "--dry-run"], cwd=tmp_path,
                         capture_output=True, text=True, env={**os.environ, "COLUMNS": "200"})
    assert out.returncode == 0, out.stderr
    assert "missing: no expert data for InvertedPendulum-v5" in out.stderr
    assert "Hopper-v5" not in out.stderr.split("missing:", 1)[1]  # the shipped one is found


def test_the_design_cards_run_command_works_as_written(tmp_path) -> None:
    res = soar("run", "--algos", "rkl,rkl+soar", "--seeds", "10", "--dry-run", "--out",
               str(tmp_path))
    assert res.exit_code == 0, res.output
    assert "80 jobs" in res.output and "the paper's main benchmark" in res.output
    # without some experts (a folder holding only Hopper's) it refuses, naming the command
    only_hopper = tmp_path / "experts"
    only_hopper.mkdir()
    (only_hopper / "Hopper-v5").symlink_to(EXPERTS / "Hopper-v5")
    res = soar("run", "--algos", "rkl", "--seeds", "1", "--out", str(tmp_path / "r"),
               "--backend", "debug", "--expert-dir", str(only_hopper))
    assert res.exit_code == 1
    assert "soar collect-experts --envs Walker2d-v5,Ant-v5,Humanoid-v5" in res.output
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").glob("*/curve.parquet"))


def test_help_and_version_answer_without_importing_torch() -> None:
    code = ("import sys; from soar_cli.app import app; "
            "print(sorted(m for m in ('torch', 'gymnasium', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    v = subprocess.run([sys.executable, "-m", "soar_cli.app", "--version"], capture_output=True,
                       text=True, check=True)
    assert v.stdout.startswith("soar ")


@pytest.mark.parametrize("args", [
    ["list"], ["list", "--json"], ["show", "--algo", "rkl+soar", "--env", "Ant-v5"],
    ["run", "--algos", "rkl,rkl+soar,csil+soar,gail,bc", "--envs", "Hopper-v5,Ant-v5", "--seeds",
     "2", "--set", "loop.eval_episodes=5,10", "--dry-run"],
])
def test_list_and_dry_run_answer_without_loading_torch(args, tmp_path) -> None:
    code = ("import sys; from soar_cli.app import main; from soar_core.lazy import is_loaded\n"
            f"sys.argv = ['soar', *{args!r}, *(['--out', {str(tmp_path)!r}] if 'run' in "
            f"{args!r} else [])]\n"
            "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            "print('LOADED', is_loaded('torch'), is_loaded('soar_core.learn.networks'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "LOADED False False" in out.stdout, out.stdout[-500:]


@pytest.mark.parametrize("args, needle", [
    (["--algos", "ml-irl", "--critics", "2"], "none of ml-irl is one (it would be ignored)"),
    (["--algos", "ml-irl", "--clip", "5"], "--clip sets the ensemble of +soar methods"),
    (["--algos", "ml-irl", "--device", "gpu"], "--device must be auto, cpu, cuda or cuda:N"),
    (["--algos", "ml-irl", "--device", "cuda:7"], "--device cuda:7: no such CUDA device"),
])
def test_options_a_run_would_ignore_or_cannot_use_are_refused(args, needle) -> None:
    res = soar("run", *args, "--envs", "Hopper-v5", "--dry-run")
    assert res.exit_code == 2 and needle in res.output, res.output


def test_steps_inside_the_warm_up_warn() -> None:
    res = soar("run", "--algos", "ml-irl", "--envs", "Hopper-v5", "--steps", "500", "--dry-run")
    assert res.exit_code == 0 and "within the 1000 random-action warm-up" in res.output
    res = soar("run", "--algos", "ml-irl", "--envs", "Hopper-v5", "--steps", "5000", "--dry-run")
    assert "warm-up" not in res.output


# ---------------------------------------------------------------------------- study files
@pytest.mark.parametrize("study", sorted((ROOT / "studies").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_study_file_plans_its_grid(study, tmp_path) -> None:
    res = soar("run", "--study", str(study), "--dry-run", "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert " jobs" in res.output


def test_a_study_file_is_the_grid_and_the_command_line_wins(tmp_path) -> None:
    from soar_cli.studies import load_study

    opts = load_study(ROOT / "studies/reward-step-ablation.yaml")
    assert opts["set_"] == ["method.reward_lr=0.0001,0.001", "method.reward_steps=1,10"]
    assert opts["algos"] == "ml-irl" and opts["steps"] == 50000
    res = soar("run", "--study", str(ROOT / "studies/reward-step-ablation.yaml"), "--seeds", "1",
               "--dry-run", "--out", str(tmp_path))
    assert res.exit_code == 0 and "4 jobs" in res.output, res.output  # 2 x 2 axes x 1 seed
    ref = load_study(ROOT / "studies/reference-study.yaml")
    jobs = expand_grid(ref["algos"].split(","), ref["envs"].split(","), [0, 1, 2], ref["steps"],
                       [16], None, None, ROOT / ref["out_dir"], expert_root=EXPERTS,
                       critic_rewards=ref["critic_reward"].split(","))
    shipped = {p.name for p in (ROOT / "docs/reference-study/runs").glob("H*")}
    assert len(jobs) == 12 and shipped <= {j.run_dir.name for j in jobs}  # re-running skips them
    bad = tmp_path / "bad.yaml"
    bad.write_text("algos: [ml-irl]\nenv: [Hopper-v5]\n")
    res = soar("run", "--study", str(bad), "--dry-run")
    assert res.exit_code == 2 and "unknown key 'env' (did you mean 'envs'?)" in res.output
    bad.write_text("algos: [ml-irl")
    assert "not valid YAML" in soar("run", "--study", str(bad), "--dry-run").output
    toml = tmp_path / "ok.toml"  # TOML works too
    toml.write_text('algos = ["ml-irl"]\nenvs = ["Hopper-v5"]\nseeds = 2\n')
    res = soar("run", "--study", str(toml), "--dry-run", "--out", str(tmp_path))
    assert res.exit_code == 0 and "2 jobs" in res.output, res.output
    toml.write_text("algos = [")
    assert "not valid TOML" in soar("run", "--study", str(toml), "--dry-run").output


# ------------------------------------------------- following runs (issue 15, item 5)
def test_each_iteration_is_a_log_line_and_a_piped_sweep_prints_them(tmp_path) -> None:
    from soar_cli import sweep

    job = tiny_job(tmp_path, iterations=2)
    lines: list[str] = []

    class Piped:  # what a CI log or `| tee` sees: no terminal
        is_terminal = False

        def print(self, text, **kw):
            lines.append(str(text))

    sweep._execute([[sweep._prepare(job)]], "debug", 1, EXPERTS, Piped(), None,
                   sweep.SlurmOptions(), None, tmp_path / "_submitit")
    log = (job.run_dir / "log.txt").read_text()
    assert "iteration 1/2 step 200: det " in log and "iteration 2/2 step 400" in log
    assert "steps/s, ETA" in log and "critic_loss" in log
    followed = [ln for ln in lines if " iteration " in ln]
    assert len(followed) == 2 and followed[0].startswith(job.run_dir.name)
    res = soar("status", str(tmp_path), "--json")
    (rec,) = json.loads(res.output)["runs"]
    assert res.exit_code == 0 and rec["state"] == "done" and rec["step"] == 400
    logs = soar("logs", str(job.run_dir), "-n", "1")
    assert logs.exit_code == 0 and logs.output.strip().endswith(
        f"final det return {rec['det_return']:.1f}")
    assert soar("logs", str(job.run_dir), "--follow").exit_code == 0  # a done run: ends
    assert soar("logs", str(tmp_path / "nope")).exit_code == 1


def test_the_live_display_sums_the_running_runs_speed_into_a_sweep_eta(tmp_path) -> None:
    import pandas as pd

    from soar_cli.sweep import sweep_speed

    dirs = []
    for name, step, wall in (("a", 1000, 10.0), ("b", 500, 10.0), ("c", 0, 0.0)):
        d = tmp_path / name
        d.mkdir()
        (d / "config.json").write_text(json.dumps({"steps": 3000}))
        if step:
            pd.DataFrame({"step": [step], "wall_time_s": [wall], "det_return": [1.0]}).to_parquet(
                d / "curve.parquet")
        dirs.append(d)
    text = sweep_speed(dirs, {dirs[0]: "running", dirs[1]: "running", dirs[2]: "pending"})
    # 100 + 50 steps/s; 2000 + 2500 + 3000 steps left -> 50 s
    assert text == "; 150 steps/s in all, sweep ETA 00:00:50"
    assert sweep_speed(dirs, dict.fromkeys(dirs, "pending")) == ""


def test_every_shipped_table_resolves_and_a_misspelt_key_is_an_error(monkeypatch) -> None:
    import dataclasses

    from soar_core import hyperparams
    from soar_core.errors import SoarError
    from soar_core.methods import METHODS, RKL, algorithm_names

    for env in hyperparams.ENV_HYPERPARAMS:  # every env x method table is valid
        for algo in algorithm_names():
            resolve(algo, env, 0, 1000, expert_root=EXPERTS)
    assert set(hyperparams.ENV_HYPERPARAMS) == set(ENVIRONMENTS)
    for m in METHODS.values():
        assert set(m.per_env) <= set(ENVIRONMENTS), m.name
    table = hyperparams.ENV_HYPERPARAMS["Hopper-v5"]
    monkeypatch.setitem(hyperparams.ENV_HYPERPARAMS, "Hopper-v5",
                        dataclasses.replace(table, method={"reward_lrr": 1e-3}))
    with pytest.raises(SoarError, match=r"unknown key method.reward_lrr \(did you mean 'reward_lr'"):
        resolve("ml-irl", "Hopper-v5", 0, 1000, expert_root=EXPERTS)
    monkeypatch.setitem(hyperparams.ENV_HYPERPARAMS, "Hopper-v5",
                        dataclasses.replace(table, loop={"horizn": 10}))
    with pytest.raises(SoarError, match=r"unknown key loop.horizn \(did you mean 'horizon'"):
        resolve("ml-irl", "Hopper-v5", 0, 1000, expert_root=EXPERTS)
    monkeypatch.setitem(RKL.per_env, "Ant-v5", {"sigma": 0.8, "disc_block": 5})
    with pytest.raises(SoarError, match=r"rkl's per_env table for Ant-v5: unknown key 'disc_block' "
                                        r"\(did you mean 'disc_blocks'"):
        resolve("rkl", "Ant-v5", 0, 1000, expert_root=EXPERTS)


def test_per_env_values_resolve_into_the_config() -> None:
    ant = resolve("rkl+soar", "Ant-v5", 0, 1000, expert_root=EXPERTS)
    assert ant.sac.sigma == 0.8 and ant.method["disc_blocks"] == 5  # RKL's own table
    assert ant.method["reward_hidden"] == (128, 128)  # the env's table, for every reward net
    hop = resolve("rkl+soar", "Hopper-v5", 0, 1000, expert_root=EXPERTS)
    assert hop.sac.sigma == 50 and hop.method["disc_blocks"] == 2
    assert hop.method["reward_hidden"] == (64, 64)
    assert resolve("csil", "Ant-v5", 0, 1000, expert_root=EXPERTS).method["reward_hidden"] == (
        128, 128)  # CSIL's q has the reward net's widths


def test_renamed_fields_keep_run_ids_and_old_configs_load() -> None:
    from soar_core.config import RunConfig

    cfg = resolve("rkl+soar", "Ant-v5", 0, 1000, expert_root=EXPERTS)
    old = cfg.to_dict()  # as a run folder's config.json of before the renames spelt it
    old["sac"]["clip"] = old["sac"].pop("sigma")
    old["method"]["disc_clip"] = old["method"].pop("disc_logit_bound")
    old["method"]["reward_clip"] = old["method"].pop("reward_bound")
    old["method"]["disc_blocks"] = None  # "the paper's per-env depth"
    back = RunConfig.from_dict(old)
    assert back == cfg and back.run_id() == cfg.run_id()
    deeper = apply(cfg, {"method.disc_blocks": "3"})  # a real change is a new run
    assert deeper.run_id() != cfg.run_id()
    assert RunConfig.from_dict(deeper.to_dict()).method["disc_blocks"] == 3


def test_show_a_preset_names_where_each_value_is_declared(monkeypatch) -> None:
    from soar_cli import app as cli
    from soar_core.runs.overrides import sources

    where = sources(resolve("rkl+soar", "Ant-v5", 0, 1000, expert_root=EXPERTS))
    assert where["sac.sigma"] == where["method.disc_blocks"] == "rkl.per_env[Ant-v5]"
    assert where["method.reward_hidden"] == "Ant-v5 table (hyperparams.py)"
    assert where["sac.kappa"] == "SACConfig default" and where["sac.critics"] == "+soar: L = 4"
    assert where["method.disc_steps"] == "RKLConfig default"
    pend = sources(resolve("opt-ail", "Pendulum-v1", 0, 1000, expert_root=EXPERTS))
    assert pend["loop.iteration_steps"] == pend["method.reward_lr"] == (
        "Pendulum-v1 table (hyperparams.py)")
    assert pend["sac.q_penalty"] == "opt-ail.sac_overrides"
    assert sources(resolve("gail+soar", "Hopper-v5", 0, 1000))["sac.sigma"] == (
        "gail.default_sigma")
    monkeypatch.setattr(cli.out, "_width", 200)  # restored to None (auto), not to 80
    res = soar("show", "--algo", "csil+soar", "--env", "Humanoid-v5")
    assert res.exit_code == 0 and "csil.per_env[Humanoid-v5]" in res.output, res.output
    for args, needle in ((["show"], "soar show RUN_DIR, or soar show --algo"),
                         (["show", "--algo", "rkl", "--env", "Hoper-v5"], "did you mean"),
                         (["show", "x", "--algo", "rkl", "--env", "Hopper-v5"], "without RUN_DIR")):
        bad = soar(*args)
        assert bad.exit_code == 2 and needle in bad.output, bad.output


@pytest.mark.parametrize("item, needle", [
    ("sac.clip=1", "--set sac.clip: renamed sac.sigma (use --clip)"),
    ("method.reward_clip=1", "--set method.reward_clip: renamed method.reward_bound"),
])
def test_set_of_an_old_name_says_its_new_one(item, needle) -> None:
    with pytest.raises(UsageError) as e:
        parse_set([item])
    assert needle in str(e.value)
