"""`soar_core.api` (issue 26 item 4): a run from Python is the CLI's run, and the README's
notebook example works as written."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from soar_cli.app import app
from soar_core import api
from soar_core.errors import UsageError

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(loop__iteration_steps=200, loop__start_steps=100, loop__update_after=100,
            loop__eval_episodes=2, loop__rollouts=2, sac__hidden=(32, 32), sac__batch_size=16)


def test_a_python_run_is_the_cli_s_run(tmp_path) -> None:
    run_dir = api.run("ml-irl", "Pendulum-v1", seed=1, steps=400, out=tmp_path, **TINY)
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k.replace('__', '.')}="
                                                 f"{'-'.join(map(str, v)) if isinstance(v, tuple) else v}")]
    res = CliRunner().invoke(app, ["run", "--algos", "ml-irl", "--envs", "Pendulum-v1", "--seeds",
                                   "1,", "--steps", "400", *sets, "--dry-run", "--json",
                                   "--out", str(tmp_path)])
    plan = json.loads(res.output[res.output.index("{"):])
    assert plan["runs"][0]["run_dir"] == str(run_dir)  # the same run id and folder
    assert json.loads((run_dir / "status.json").read_text())["state"] == "done"
    assert {"config.json", "curve.parquet", "provenance.json", "agent.pt"} <= {
        p.name for p in run_dir.iterdir()}
    # soar show and a later soar run accept it: the run is found done, nothing retrained
    assert CliRunner().invoke(app, ["show", str(run_dir)]).exit_code == 0
    again = CliRunner().invoke(app, ["run", "--algos", "ml-irl", "--envs", "Pendulum-v1",
                                     "--seeds", "1,", "--steps", "400", *sets, "--backend",
                                     "debug", "--out", str(tmp_path)])
    assert again.exit_code == 0 and "done 1" in again.output, again.output
    curves = api.load_curves(tmp_path)
    assert curves["step"].tolist() == [200, 400] and set(curves["state"]) == {"done"}
    episodes = api.evaluate(run_dir, episodes=2)
    assert list(episodes.columns) == ["episode", "return", "length", "learned_return"]
    assert len(episodes) == 2


def test_python_overrides_are_checked_as_set_is() -> None:
    with pytest.raises(UsageError, match="unknown key"):
        api.configure("ml-irl", "Pendulum-v1", sac__kapa=0.5)
    with pytest.raises(UsageError, match="changes nothing"):
        api.configure("ml-irl", "Pendulum-v1", sac__kappa=0.5)  # L = 1: no ensemble std
    cfg = api.configure("ml-irl+soar", "Pendulum-v1", **{"sac.kappa": 0.5})
    assert cfg.sac.kappa == 0.5


def test_the_readme_notebook_example_runs(tmp_path, monkeypatch, capsys) -> None:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- notebook-example -->\n```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "det_return" in out and "learned_return" in out
    assert len(list((tmp_path / "results/notebook").glob("Pendulum-v1__ml-irl+soar__s0__*"))) == 1
