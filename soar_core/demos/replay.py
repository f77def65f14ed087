"""Replaying imported demonstrations in MuJoCo: from stored (s, a, s') pairs, set the simulator to
s, step a, and read the reward and termination the file may lack (the paper's format stores
none). The hidden leading qpos entries (x, or x and y) are searched; a layout is accepted only
when the replayed s' matches the stored one (`REPLAY_EXACT`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from soar_core.data.envs import make_env

# max |replayed s_{t+1} - stored s_{t+1}|: the median over steps must be below REPLAY_EXACT for
# a layout to be accepted (a shifted alignment gives ~0.1); a step within REPLAY_CLOSE counts as
# reproduced (contact solver warm starts and clipped velocities make some steps inexact).
REPLAY_EXACT, REPLAY_CLOSE = 1e-3, 0.1


@dataclass
class Replay:
    rewards: np.ndarray  # [N] the simulator's reward of each stored (s_t, a_t)
    terminated: np.ndarray  # [N]
    hidden: int  # leading qpos entries not in the observation (x, or x and y)
    median_error: float  # of replayed vs stored s_{t+1}
    exact: float  # fraction of steps within REPLAY_EXACT
    close: float  # fraction of steps within REPLAY_CLOSE
    env: Any = None


def _mujoco(env_id: str):
    try:
        env = make_env(env_id)
        u = env.unwrapped
        u.set_state  # noqa: B018 (MuJoCo envs only)
        model = u.model
    except Exception:  # noqa: BLE001 (not a MuJoCo env)
        return None
    env.reset(seed=0)
    return env, model.nq, model.nv


def is_mujoco(env_id: str) -> bool:
    found = _mujoco(env_id)
    if found is not None:
        found[0].close()
    return found is not None


def _step_from(u, hidden: int, nq: int, nv: int, s: np.ndarray, a: np.ndarray):
    qpos = np.concatenate([np.zeros(hidden), s[: nq - hidden]])
    qvel = s[nq - hidden: nq - hidden + nv]
    u.set_state(qpos, qvel)
    o, r, term, _, _ = u.step(a)
    return np.asarray(o, np.float32), float(r), bool(term)


def replay(env_id: str, obs: np.ndarray, act: np.ndarray, nxt: np.ndarray) -> Replay | None:
    """Step a MuJoCo simulator from each stored state with the stored action.

    The observation is taken to be qpos[hidden:], qvel, ... (Gymnasium's v5 layout); `hidden`
    (0..2) is chosen on a sample of steps. None when the env is no MuJoCo env or no layout
    reproduces the stored next states (then the data, or its alignment, is not what it claims).
    """
    found = _mujoco(env_id)
    if found is None or len(obs) == 0:
        return None
    env, nq, nv = found
    u = env.unwrapped
    d = obs.shape[1]
    sample = np.unique(np.linspace(0, len(obs) - 1, min(len(obs), 64)).astype(int))
    best = None
    for hidden in range(3):
        if nq - hidden + nv > d or hidden > nq:
            continue
        try:
            errs = [np.abs(_step_from(u, hidden, nq, nv, obs[i], act[i])[0] - nxt[i]).max()
                    for i in sample]
        except Exception:  # noqa: BLE001 (shape mismatch: not this layout)
            continue
        med = float(np.median(errs))
        if best is None or med < best[1]:
            best = (hidden, med)
    if best is None or not best[1] < REPLAY_EXACT:
        return None
    hidden = best[0]
    rew = np.empty(len(obs), np.float32)
    term = np.empty(len(obs), bool)
    err = np.empty(len(obs))
    for i in range(len(obs)):
        o, rew[i], term[i] = _step_from(u, hidden, nq, nv, obs[i], act[i])
        err[i] = np.abs(o - nxt[i]).max()
    return Replay(rew, term, hidden, float(np.median(err)), float((err < REPLAY_EXACT).mean()),
                  float((err < REPLAY_CLOSE).mean()), env)


def first_step_rewards(rep: Replay, first_actions: np.ndarray) -> np.ndarray:
    """Paper format: r_0 of each episode from the noiseless reset state (s_0 is not stored)."""
    u = rep.env.unwrapped
    out = []
    for a in first_actions:
        u.set_state(u.init_qpos.copy(), u.init_qvel.copy())
        out.append(float(u.step(a)[1]))
    return np.array(out)
