"""The command line: a tiny end-to-end run, `soar list --json`, and one-line errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from soar_cli.app import app

runner = CliRunner()
PENDULUM = Path("expert_data/Pendulum-v1")


def soar(*args: str):
    return runner.invoke(app, list(args))


def assert_one_line_error(res, code: int, *needles: str) -> None:
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output
    text = res.output.strip()
    assert len(text.splitlines()) == 1 if "Usage" not in text else True
    for n in needles:
        assert n in text


def test_tiny_end_to_end_run_writes_curves(tmp_path):
    res = soar("run", "--algos", "ml-irl,ml-irl+soar", "--envs", "Pendulum-v1", "--seeds", "1",
               "--steps", "1200", "--backend", "debug", "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    curves = sorted(tmp_path.glob("*/curve.parquet"))
    assert len(curves) == 2
    for c in curves:
        df = pd.read_parquet(c)
        assert {"env", "algo", "seed", "step", "det_return"} <= set(df.columns)
        assert list(df["step"]) == [1000, 1200]
        cfg = json.loads((c.parent / "config.json").read_text())
        assert cfg["steps"] == 1200
    soar_cfg = [json.loads((c.parent / "config.json").read_text()) for c in curves]
    assert sorted(c["sac"]["critics"] for c in soar_cfg) == [1, 4]
    # re-running skips finished runs and rewrites nothing
    mtimes = [c.stat().st_mtime_ns for c in curves]
    res = soar("run", "--algos", "ml-irl,ml-irl+soar", "--envs", "Pendulum-v1", "--seeds", "1",
               "--steps", "1200", "--backend", "debug", "--out", str(tmp_path))
    assert res.exit_code == 0 and "skipping 2" in res.output
    assert [c.stat().st_mtime_ns for c in curves] == mtimes


def test_dry_run_counts_the_grid():
    res = soar("run", "--algos", "ml-irl,ml-irl-sa+soar", "--envs", "Hopper-v5,Walker2d-v5",
               "--seeds", "3", "--critics", "1,4", "--clip", "0.5,5", "--dry-run")
    assert res.exit_code == 0, res.output
    assert "24 jobs" in res.output  # 2 envs x 3 seeds x (1 + L=1 once + L=4 x 2 sigma)


def test_list_json(monkeypatch):
    from soar_cli import app as cli

    monkeypatch.setattr(cli.out, "_width", 250)  # restored to None (auto), not to 80
    res = soar("list", "--json")
    assert res.exit_code == 0
    d = json.loads(res.output)
    assert "ml-irl+soar" in d["algorithms"] and "Hopper-v5" in d["environments"]
    pend = [e for e in d["experts"] if e["env"] == "Pendulum-v1"]
    assert pend and {"env", "episodes", "expert_return", "random_return", "path"} <= set(pend[0])
    methods = {m["name"]: m for m in d["methods"]}
    assert methods["ml-irl"]["defaults"]["reward_lr"] == 1e-4 and methods["ml-irl"]["state_only"]
    assert methods["ml-irl-sa"]["state_only"] is False and methods["bc"]["soar"] is False
    assert methods["opt-ail"]["sac_overrides"] == {"q_penalty": 1e-3}
    assert methods["rkl"]["sigma_presets"]["Ant-v5"] == 0.8  # every sigma preset is listed
    assert methods["rkl"]["per_env"]["Ant-v5"]["disc_blocks"] == 5
    assert d["tabular"]["env"] == "tabular-hard" and d["tabular"]["defaults"]["beta"] == 1e-3
    hop = next(e for e in d["environment_info"] if e["id"] == "Hopper-v5")
    assert hop["default_steps"] == hop["expert_steps"] == 1_000_000
    table = soar("list").output
    assert "tabular+soar" in table and "tabular-hard" in table and "Humanoid 100" in table


@pytest.mark.parametrize("args,code,needle", [
    (["--algos", "nope", "--envs", "Pendulum-v1"], 2, "unknown algorithm 'nope'"),
    (["--algos", "ml-irl", "--envs", "Nope-v0"], 2, "unknown environment 'Nope-v0'"),
    (["--algos", "ml-irl", "--envs", "Pendulum-v1", "--seeds", "0"], 2, "--seeds"),
    (["--algos", "ml-irl", "--envs", "Pendulum-v1", "--seeds", "-2"], 2, "--seeds"),
    (["--algos", "ml-irl", "--envs", "Pendulum-v1", "--steps", "0"], 2, "--steps"),
    (["--algos", "ml-irl+soar", "--envs", "Pendulum-v1", "--critics", "0"], 2, "--critics"),
    (["--algos", "ml-irl+soar", "--envs", "Pendulum-v1", "--clip", "-1"], 2, "--clip"),
    (["--algos", "ml-irl", "--envs", "Pendulum-v1", "--experts", "0"], 2, "--experts"),
    (["--algos", "ml-irl", "--envs", "Pendulum-v1", "--workers", "0"], 2, "--workers"),
    (["--algos", "ml-irl", "--envs", "Pendulum-v1", "--backend", "cloud"], 2, "--backend"),
    (["--algos", "ml-irl", "--envs", "Pendulum-v1", "--experts", "1000"], 1, "asked for 1000"),
])
def test_bad_input_is_one_line(args, code, needle, tmp_path):
    res = soar("run", *args, "--out", str(tmp_path), "--backend" if "--backend" not in args else
               "--dry-run", *(["debug"] if "--backend" not in args else []))
    assert_one_line_error(res, code, needle)


def test_soar_refused_where_no_critics():
    res = soar("run", "--algos", "opt-ail+soar", "--envs", "Pendulum-v1", "--dry-run")
    assert_one_line_error(res, 2, "+soar does not apply")


def test_missing_and_malformed_expert_data(tmp_path):
    res = soar("run", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--expert-dir",
               str(tmp_path), "--out", str(tmp_path / "r"), "--backend", "debug")
    assert_one_line_error(res, 1, "no expert data for Pendulum-v1")
    d = tmp_path / "Pendulum-v1"
    shutil.copytree(PENDULUM, d)
    with np.load(d / "demos.npz") as z:
        arrays = {k: z[k] for k in z.files if k != "actions"}
    np.savez_compressed(d / "demos.npz", **arrays)
    res = soar("run", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--expert-dir",
               str(tmp_path), "--out", str(tmp_path / "r"), "--backend", "debug")
    assert_one_line_error(res, 1, "malformed", "actions")
    (d / "demos.npz").write_bytes(b"PK\x03\x04 truncated")
    res = soar("run", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--expert-dir",
               str(tmp_path), "--out", str(tmp_path / "r"), "--backend", "debug")
    assert_one_line_error(res, 1, "corrupt or truncated")
    assert not (tmp_path / "r").exists()  # nothing was started
