"""Any registered Gymnasium id with flat Box spaces runs (issue 28): its shapes and T from the
env and its spec, budgets from `hyperparams.DEFAULT`, SAC's shared values."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from soar_cli.app import app
from soar_core.data.envs import ENVIRONMENTS, env_info
from soar_core.hyperparams import DEFAULT, env_hyperparams
from soar_core.runs.resolve import resolve


def test_a_registered_env_outside_the_table_takes_its_shapes_and_horizon_from_gymnasium() -> None:
    assert "Swimmer-v5" not in ENVIRONMENTS
    info = env_info("Swimmer-v5")
    assert (info.obs_dim, info.act_dim, info.horizon, info.act_limit) == (8, 2, 1000, 1.0)
    assert env_hyperparams("Swimmer-v5") is DEFAULT
    cfg = resolve("sac", "Swimmer-v5", 0)
    assert cfg.loop.horizon == 1000 and cfg.steps == DEFAULT.steps
    assert env_info("InvertedDoublePendulum-v5").obs_dim == 9


@pytest.mark.parametrize("env, needle", [
    ("Swimer-v5", "did you mean 'Swimmer-v5'"),
    ("Hoper-v5", "did you mean 'Hopper-v5'"),
    ("CartPole-v1", "needs flat Box observation and action spaces, its action space is Discrete"),
])
def test_a_misspelt_or_unusable_env_is_one_line(env, needle, tmp_path) -> None:
    res = CliRunner().invoke(app, ["run", "--algos", "sac", "--envs", env, "--dry-run",
                                   "--out", str(tmp_path)])
    assert res.exit_code == 2 and needle in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1


def test_a_swimmer_sac_run_completes(tmp_path) -> None:
    sets = ["loop.iteration_steps=200", "loop.start_steps=100", "loop.update_after=100",
            "loop.eval_episodes=2", "loop.horizon=100", "sac.hidden=32-32", "sac.batch_size=16"]
    args = ["run", "--algos", "sac", "--envs", "Swimmer-v5", "--steps", "400", "--backend",
            "debug", "--out", str(tmp_path)]
    for s in sets:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    (run,) = [d for d in tmp_path.iterdir() if d.name.startswith("Swimmer-v5__sac")]
    assert json.loads((run / "status.json").read_text())["state"] == "done"
    curve = pd.read_parquet(run / "curve.parquet")
    assert list(curve["step"]) == [200, 400] and curve["det_return"].notna().all()


def test_soar_list_shows_an_env_outside_the_table_once_it_has_expert_data(tmp_path) -> None:
    res = CliRunner().invoke(app, ["list", "--json", "--expert-dir", str(tmp_path)])
    assert "Swimmer-v5" not in json.loads(res.output)["environments"]
    (tmp_path / "Swimmer-v5").mkdir()
    (tmp_path / "Swimmer-v5" / "meta.json").write_text(json.dumps(
        {"env": "Swimmer-v5", "episodes": 4, "expert_return": 300.0, "random_return": 0.0}))
    res = CliRunner().invoke(app, ["list", "--json", "--expert-dir", str(tmp_path)])
    data = json.loads(res.output)
    assert "Swimmer-v5" in data["environments"]
    info = next(e for e in data["environment_info"] if e["id"] == "Swimmer-v5")
    assert (info["obs_dim"], info["act_dim"], info["horizon"]) == (8, 2, 1000)
    (entry,) = [e for e in data["experts"] if e["env"] == "Swimmer-v5"]
    assert entry["problem"] == "demos.npz missing"
