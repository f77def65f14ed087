"""Environments soar knows, with their shapes and episode cap.

Every environment is a plain Gymnasium id; `EnvInfo` only records what the loop needs to plan a
run (shapes, T) so that `soar list` and `soar run --dry-run` need no simulator. Budgets and other
per-env hyperparameters are in `soar_core.hyperparams`.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass
from pathlib import Path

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
    """Look an environment up: soar's table first (no simulator needed), else any Gymnasium id
    with flat Box observation and action spaces (`registered_info`); a one-line error with the
    nearest names otherwise."""
    if env_id in ENVIRONMENTS:
        return ENVIRONMENTS[env_id]
    if env_id in gym.registry:
        return registered_info(env_id)
    names = list(ENVIRONMENTS) + list(TABULAR_ENVS)
    hint = did_you_mean(env_id, names) or did_you_mean(env_id, list(gym.registry))
    raise UsageError(f"unknown environment '{env_id}'{hint} (soar's: {', '.join(names)}; any "
                     f"registered Gymnasium id with Box spaces works too)")


def listed_envs(expert_root: Path) -> list[str]:
    """What `soar list` shows: soar's table, then every other Gymnasium id with a folder in
    expert_root (an expert collected for it)."""
    extra = sorted(d.name for d in expert_root.iterdir()
                   if d.is_dir() and d.name not in ENVIRONMENTS and d.name in gym.registry) \
        if expert_root.is_dir() else []
    return [*ENVIRONMENTS, *extra]


@functools.cache
def registered_info(env_id: str) -> EnvInfo:
    """A Gymnasium id outside soar's table: its shapes from one env made and closed, T from its
    spec's `max_episode_steps` (1000 where it has none). Its budgets are soar's defaults
    (`hyperparams.DEFAULT`), its SAC values the shared ones."""
    _mujoco_warnings_to_python()
    try:
        env = gym.make(env_id)
    except Exception as e:  # noqa: BLE001 (a missing extra, a broken registration...)
        raise UsageError(f"environment '{env_id}' cannot be made here ({type(e).__name__}: "
                         f"{str(e).splitlines()[0][:160] if str(e) else ''})") from None
    obs, act = env.observation_space, env.action_space
    env.close()
    for what, space in (("observation", obs), ("action", act)):
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise UsageError(f"environment '{env_id}': soar needs flat Box observation and "
                             f"action spaces, its {what} space is {space}")
    if not (np.isfinite(act.low).all() and np.isfinite(act.high).all()):
        raise UsageError(f"environment '{env_id}': its action box is unbounded ({act})")
    horizon = gym.spec(env_id).max_episode_steps or 1000
    limit = float(max(np.abs(act.low).max(), np.abs(act.high).max()))
    return EnvInfo(env_id, int(obs.shape[0]), int(act.shape[0]), int(horizon), act_limit=limit)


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
