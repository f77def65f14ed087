"""Training experts: plain SAC (L = 1) on the true reward, then mean-action demonstrations.

The metadata records what normalisation needs (deterministic and stochastic expert return,
uniform-random return over >= 100 episodes) and how the data was made.
"""

from __future__ import annotations

import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

import soar_core
from soar_core.envs import action_bounds, make_env
from soar_core.errors import SoarError
from soar_core.experts import DEFAULT_ROOT, ExpertData, dataset_dir, save_expert
from soar_core.loop import Trainer
from soar_core.rollout import Episodes, run_episodes
from soar_core.runs import resolve

RANDOM_EPISODES = 100


def random_return(env_id: str, episodes: int = RANDOM_EPISODES, seed: int = 0) -> tuple[float, float]:
    """Mean and std return of a uniform-random policy: the 0 of D4RL-style normalisation."""
    envs = [make_env(env_id) for _ in range(10)]
    low, high = action_bounds(envs[0])
    rng = np.random.default_rng(seed)

    def policy(obs: np.ndarray) -> np.ndarray:
        return rng.uniform(low, high, size=(len(obs), len(low)))

    horizon = envs[0].spec.max_episode_steps
    rets = np.concatenate([
        run_episodes(envs, policy, [seed * 100_000 + b * 10 + i for i in range(10)], horizon).returns
        for b in range(-(-episodes // 10))
    ])
    return float(rets.mean()), float(rets.std())


def versions() -> dict[str, str]:
    return {"soar": soar_core.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def collect_expert(env_id: str, steps: int | None = None, episodes: int = 64, seed: int = 0,
                   root: Path = DEFAULT_ROOT, force: bool = False,
                   on_iteration: Callable[[dict[str, Any]], None] | None = None) -> ExpertData:
    """Train SAC on env_id's reward, roll out `episodes` mean-action demonstrations, save them.

    Training checkpoints under `<root>/<env>/training/`, so an interrupted collection resumes.
    """
    out = dataset_dir(env_id, root)
    if (out / "demos.npz").exists() and not force:
        raise SoarError(f"expert data for {env_id} already exists at {out}: pass --force to replace it")
    cfg = resolve("sac", env_id, seed, steps)
    cfg.loop.eval_episodes = 5  # a progress signal only; the saved returns come from `episodes`
    work = out / "training"
    trainer = Trainer(cfg, work)
    trainer.run(on_iteration)
    n = episodes
    trainer.envs += [make_env(env_id) for _ in range(max(0, n - len(trainer.envs)))]
    rng = np.random.default_rng(seed + 12345)
    det: Episodes = trainer.episodes(n, True, rng)
    sto: Episodes = trainer.episodes(n, False, rng)
    rand_mean, rand_std = random_return(env_id, seed=seed)
    meta = {
        "expert_return": float(det.returns.mean()), "expert_return_std": float(det.returns.std()),
        "expert_stochastic_return": float(sto.returns.mean()),
        "expert_stochastic_return_std": float(sto.returns.std()),
        "random_return": rand_mean, "random_return_std": rand_std,
        "random_episodes": RANDOM_EPISODES,
        "source": "soar collect-experts: SAC (one critic pair) on the true reward, mean-action rollouts",
        "train_steps": cfg.steps, "seed": seed, "versions": versions(),
    }
    data = ExpertData(det.observations, det.actions, det.next_observations, det.rewards,
                      det.terminated, det.episode_lengths, meta)
    save_expert(data, env_id, root)
    torch.save(trainer.sac.actor.state_dict(), work / "actor.pt")
    return data
