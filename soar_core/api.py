"""soar from Python (a notebook, a script): run one configuration, load curves, evaluate an agent.

    from soar_core import api
    run_dir = api.run("ml-irl+soar", "Pendulum-v1", seed=0, sac__kappa=0.5)
    curves = api.load_curves("results")           # one run folder, or a folder of them
    episodes = api.evaluate(run_dir, episodes=10)  # the kept agent on the true reward

A run is the same run as `soar run` would make: the same resolution (defaults, the env's table,
the method's, then the overrides), the same run id and folder (config, status, curve,
provenance, agent), so `soar show`, `soar eval`, `soar report` and a later `soar run` accept it
and skip it when done. It trains in this process (as `--backend debug`); a sweep of many runs is
`soar run`'s job.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from soar_core.data.experts import DEFAULT_ROOT
from soar_core.errors import SoarError


def configure(algo: str, env: str, seed: int = 0, steps: int | None = None,
              critic_reward: str = "learned", expert_dir: str | Path | None = None,
              **overrides: Any) -> Any:
    """The resolved `RunConfig` `run` trains: overrides are `--set` keys, written `sac__kappa=0.5`
    (or `**{"sac.kappa": 0.5}`), checked as `--set` checks them; tuples may be given as tuples."""
    from soar_core.runs.overrides import apply, as_set_value, check_inert, check_keys
    from soar_core.runs.resolve import resolve

    root = Path(expert_dir) if expert_dir is not None else DEFAULT_ROOT
    raw = {k.replace("__", "."): as_set_value(v) for k, v in overrides.items()}
    check_keys([(k, [v]) for k, v in raw.items()], [algo])
    preset = resolve(algo, env, seed, steps, expert_root=root, critic_reward=critic_reward)
    cfg = apply(preset, raw)
    check_inert(cfg, raw)  # a key that changes nothing is refused, as `soar run` refuses it
    return cfg


def run(algo: str, env: str, seed: int = 0, steps: int | None = None, out: str | Path = "results",
        critic_reward: str = "learned", expert_dir: str | Path | None = None,
        **overrides: Any) -> Path:
    """Train (or resume, or skip when done) one run into `out`; returns its run folder."""
    from soar_core.runs.execute import execute, is_done

    root = Path(expert_dir) if expert_dir is not None else DEFAULT_ROOT
    cfg = configure(algo, env, seed, steps, critic_reward, root, **overrides)
    run_dir = Path(out) / cfg.dirname()
    if is_done(run_dir, cfg):
        return run_dir
    state = execute(cfg.to_dict(), str(run_dir), str(root))
    if state != "done":
        raise SoarError(f"{run_dir.name} {state}: see {run_dir / 'log.txt'}")
    return run_dir


def load_curves(path: str | Path) -> pd.DataFrame:
    """Every learning curve under `path` (a run folder, or a folder of run folders, as `soar
    report` reads them), one row per evaluation, with the run's folder and state."""
    from soar_core.data.done import read_curve, read_status, run_folders

    path = Path(path)
    dirs = [path] if (path / "curve.parquet").exists() else run_folders(path)[0]
    frames = []
    for d in dirs:
        curve = read_curve(d)
        if curve is not None and len(curve):
            frames.append(curve.assign(run_dir=str(d), state=read_status(d).get("state")))
    if not frames:
        raise SoarError(f"no learning curves under {path}")
    return pd.concat(frames, ignore_index=True)


def evaluate(run_dir: str | Path, episodes: int = 10, stochastic: bool = False,
             seed: int = 0) -> pd.DataFrame:
    """The run's kept agent (agent.pt) for `episodes` episodes on the true reward: one row per
    episode with its return, length and, where the method learns one, its learned return."""
    from soar_core.runs.provenance import recorded_expert_root
    from soar_core.train.agents import evaluate as run_agent
    from soar_core.train.agents import load_agent, rebuild

    run_dir = Path(run_dir)
    agent = rebuild(load_agent(run_dir), recorded_expert_root(run_dir) or DEFAULT_ROOT)
    out = run_agent(agent, episodes, deterministic=not stochastic, seed=seed)
    table = {"episode": range(episodes), "return": out["returns"], "length": out["lengths"]}
    if "learned_returns" in out:
        table["learned_return"] = out["learned_returns"]
    return pd.DataFrame(table)
