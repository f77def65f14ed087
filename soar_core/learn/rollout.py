"""Whole episodes, run side by side in several env copies so the policy is called once per step.

Used for the cost update's agent samples and for evaluation; both stop an episode at
termination (never keep stepping after a fall) and pair each s_t with the a_t taken in it.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from soar_core.data.episodes import Episodes

Policy = Callable[[np.ndarray], np.ndarray]  # [n, obs_dim] -> [n, act_dim]


def run_episodes(envs: list[gym.Env], policy: Policy, seeds: list[int], horizon: int) -> Episodes:
    """One episode in each env (reset with its seed), stepped in lockstep until all are done."""
    n = len(envs)
    obs = np.stack([e.reset(seed=int(s))[0] for e, s in zip(envs, seeds, strict=True)]).astype(np.float32)
    low, high = envs[0].action_space.low, envs[0].action_space.high
    traj: list[list[tuple]] = [[] for _ in range(n)]
    active = np.ones(n, bool)
    for _ in range(horizon):
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        acts = np.clip(policy(obs[idx]), low, high)
        for j, i in enumerate(idx):
            nxt, r, term, trunc, _ = envs[i].step(acts[j])
            traj[i].append((obs[i].copy(), acts[j], np.asarray(nxt, np.float32), float(r), bool(term)))
            obs[i] = nxt
            if term or trunc:
                active[i] = False
    steps = [t for tr in traj for t in tr]
    return Episodes(
        observations=np.stack([s[0] for s in steps]),
        actions=np.stack([s[1] for s in steps]).astype(np.float32),
        next_observations=np.stack([s[2] for s in steps]),
        rewards=np.array([s[3] for s in steps], np.float32),
        terminated=np.array([s[4] for s in steps], bool),
        episode_lengths=np.array([len(tr) for tr in traj], np.int64),
    )
