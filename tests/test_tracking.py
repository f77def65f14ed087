"""`soar run --wandb` (issue 28): one W&B run per soar run, written offline and read back."""

from __future__ import annotations

import json

import pandas as pd
from typer.testing import CliRunner

from soar_cli.app import app
from soar_core.config import RunConfig
from soar_core.train.tracking import configuration_id, read_offline_run

TINY = ["loop.iteration_steps=200", "loop.start_steps=100", "loop.update_after=100",
        "loop.rollouts=2", "loop.eval_episodes=2", "loop.horizon=50", "sac.hidden=32-32",
        "sac.batch_size=16"]


def test_an_offline_wandb_run_is_written_and_read_back(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    args = ["run", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--seeds", "2", "--steps",
            "400", "--backend", "debug", "--wandb", "--out", str(tmp_path)]
    for s in TINY:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    runs = sorted(d for d in tmp_path.glob("Pendulum-v1__ml-irl__s*"))
    assert len(runs) == 2
    groups = set()
    for d in runs:
        cfg = RunConfig.from_dict(json.loads((d / "config.json").read_text()))
        back = read_offline_run(d)
        assert back["id"] == cfg.run_id() and back["name"] == d.name
        groups.add(back["group"])
        assert configuration_id(cfg) in back["group"]
        curve = pd.read_parquet(d / "curve.parquet")
        logged = [h for h in back["history"] if "det_return" in h]
        assert [h["_step"] for h in logged] == curve["step"].tolist()
        assert [h["det_return"] for h in logged] == curve["det_return"].tolist()
        config = json.dumps(back["config"])
        assert cfg.run_id() in config and "provenance" in config and "sac" in config
    assert len(groups) == 1  # two seeds of one configuration: one W&B group
    assert cfg.loop.wandb is True and RunConfig.from_dict(
        {**cfg.to_dict(), "loop": {**cfg.to_dict()["loop"], "wandb": False}}).run_id() == \
        cfg.run_id()  # tracking is bookkeeping: not part of the run id
