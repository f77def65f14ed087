"""Environments soar knows, with their shapes and episode cap.

Every environment is a plain Gymnasium id; `EnvInfo` only records what the loop needs to plan a
run (shapes, T) so that `soar list` and `soar run --dry-run` need no simulator. Budgets and other
per-env hyperparameters are in `soar_core.hyperparams`.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from soar_core.errors import UsageError, did_you_mean


@dataclass(frozen=True)
class EnvInfo:
    env_id: str
    obs_dim: int
    act_dim: int
    horizon: int  # T, the episode cap
    cheap: bool = False  # seconds-scale, for demos and tests
    act_limit: float = 1.0  # the action box is [-act_limit, act_limit]^act_dim


ENVIRONMENTS: dict[str, EnvInfo] = {
    e.env_id: e
    for e in [
        EnvInfo("Hopper-v5", 11, 3, 1000),
        EnvInfo("Walker2d-v5", 17, 6, 1000),
        EnvInfo("Ant-v5", 105, 8, 1000),
        EnvInfo("Humanoid-v5", 348, 17, 1000, act_limit=0.4),
        EnvInfo("HalfCheetah-v5", 17, 6, 1000),
        EnvInfo("Pendulum-v1", 3, 1, 200, cheap=True, act_limit=2.0),
        EnvInfo("InvertedPendulum-v5", 4, 1, 1000, cheap=True, act_limit=3.0),
    ]
}
TABULAR_ENVS = ("tabular-hard",)


def env_info(env_id: str) -> EnvInfo:
    """Look an environment up, with a one-line error that lists the known ones."""
    try:
        return ENVIRONMENTS[env_id]
    except KeyError:
        names = list(ENVIRONMENTS) + list(TABULAR_ENVS)
        raise UsageError(f"unknown environment '{env_id}'{did_you_mean(env_id, names)} "
                         f"(known: {', '.join(names)})") from None


@functools.cache
def _mujoco_warnings_to_python() -> None:
    """MuJoCo prints each of its warnings to stderr and appends it to ./MUJOCO_LOG.TXT, once per
    env made (HalfCheetah-v5's `settotalmass` deprecation: 64 times per expert collection, in
    whatever folder soar runs from). Routed through Python's `warnings`, each is shown once."""
    try:
        import mujoco
    except ImportError:  # the classic-control envs need no MuJoCo
        return
    mujoco.set_mju_user_warning(lambda text: warnings.warn(f"MuJoCo: {text}", stacklevel=2))


def make_env(env_id: str) -> gym.Env:
    """A Gymnasium env with its default time limit; actions are clipped to the box by the loop."""
    info = env_info(env_id)
    _mujoco_warnings_to_python()
    env = gym.make(env_id, max_episode_steps=info.horizon)
    assert isinstance(env.action_space, gym.spaces.Box)
    return env


def action_bounds(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    space = env.action_space
    return space.low.astype(np.float32), space.high.astype(np.float32)
