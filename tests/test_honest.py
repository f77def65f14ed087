"""Issue 23's naming: env-reward runs are called RL on the true reward wherever they are shown."""

from __future__ import annotations

import pandas as pd
from typer.testing import CliRunner

from soar_cli.app import app


def table(path, critic_rewards: list[str]) -> None:
    rows = [{"env": "Hopper-v5", "algo": a, "seed": s, "step": k * 5000, "det_return": 100.0 * k + s,
             "critic_reward": cr, "critics": 4 if a.endswith("+soar") else 1}
            for a in ("ml-irl", "ml-irl+soar") for cr in critic_rewards for s in range(3)
            for k in range(1, 5)]
    pd.DataFrame(rows).to_parquet(path)


def test_the_report_says_env_reward_runs_are_rl_on_the_true_reward(tmp_path) -> None:
    table(tmp_path / "both.parquet", ["env", "learned"])
    res = CliRunner().invoke(app, ["report", str(tmp_path / "both.parquet"), "--out",
                                   str(tmp_path / "r1"), "--n-boot", "50"])
    assert res.exit_code == 0, res.output
    text = (tmp_path / "r1" / "report.md").read_text()
    assert "are RL on the true reward" in text and "not imitation" in text
    table(tmp_path / "learned.parquet", ["learned"])
    res = CliRunner().invoke(app, ["report", str(tmp_path / "learned.parquet"), "--out",
                                   str(tmp_path / "r2"), "--n-boot", "50"])
    assert res.exit_code == 0, res.output
    assert "RL on the true reward" not in (tmp_path / "r2" / "report.md").read_text()


def test_soar_list_says_what_env_reward_critics_make_of_a_method() -> None:
    res = CliRunner().invoke(app, ["list"])
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    assert "such a run is RL on the true reward" in text
    assert "optimism helps plain RL, not imitation" in text
