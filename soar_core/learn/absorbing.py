"""Absorbing states (Kostrikov et al., ICLR 2019, Discriminator-Actor-Critic), `loop.absorbing`.

Why: on an env that terminates (Hopper falls), a critic that cuts the return at the fall makes
the learned reward's sign a survival bonus (r > 0: living pays) or a reason to fall (r < 0), and
the ML-IRL loss cannot see a constant shift of r. With absorbing states a termination that is not
a time limit leads to one absorbing state s_a, which loops on itself under the action a_a; the
reward net scores s_a like any other state, so what falling is worth is learned, not implied.

Representation: every observation gets one flag feature (0 for the env's states); s_a is zeros
with the flag 1, a_a is the zero action. What changes, each in one place:
- the replay buffer (`store`): a terminal transition (s, a, s') is stored as (s, a, s_a) with
  done 0, followed by the loop (s_a, a_a, s_a), done 0: the critic bootstraps through s_a
  (y = r(s_a) + gamma * V(s_a)) instead of cutting the return at the fall;
- the cost update's samples (`pad`): a rollout that terminated after n < T steps ends in s_a and
  is continued to T with (s_a, a_a, s_a), so every trajectory contributes T states to the reward
  loss (the expert's end by time limit and are not padded: s_a appears on the agent's side);
- the policy (`augment`): actor and critics read the flagged observation.
Off (the default, the paper's behaviour), nothing here runs.
"""

from __future__ import annotations

import dataclasses
from typing import TypeVar

import numpy as np

from soar_core.data.episodes import Episodes

E = TypeVar("E", bound=Episodes)


def augment(obs: np.ndarray) -> np.ndarray:
    """Observations [..., d] -> [..., d + 1] with the absorbing flag 0."""
    obs = np.asarray(obs, np.float32)
    return np.concatenate([obs, np.zeros((*obs.shape[:-1], 1), np.float32)], -1)


def absorbing_state(obs_dim: int) -> np.ndarray:
    """s_a for an env with obs_dim features: zeros, flag 1 (length obs_dim + 1)."""
    s = np.zeros(obs_dim + 1, np.float32)
    s[-1] = 1.0
    return s


def store(buffer, obs: np.ndarray, act: np.ndarray, env_rew: float, next_obs: np.ndarray,
          terminated: bool) -> None:
    """One env transition into the replay buffer (raw observations; the buffer holds flagged
    ones). A termination stores (s, a, s_a) and the loop (s_a, a_a, s_a), both not done; their
    env reward (read only by `--critic-reward env`) is the step's and 0."""
    if not terminated:
        buffer.add(augment(obs), act, env_rew, augment(next_obs), False)
        return
    s_a = absorbing_state(len(obs))
    buffer.add(augment(obs), act, env_rew, s_a, False)
    buffer.add(s_a, np.zeros_like(act), 0.0, s_a, False)


def pad(episodes: E, horizon: int) -> E:
    """Flagged episodes, each terminated one ending in s_a and continued to `horizon` steps by
    the loop (s_a, a_a, s_a) with env reward 0; episodes cut by the time limit are unchanged
    (flagged only). Returns the same type (demonstrations keep their metadata)."""
    obs_dim, act_dim = episodes.observations.shape[1], episodes.actions.shape[1]
    s_a, a_a = absorbing_state(obs_dim), np.zeros(act_dim, np.float32)
    parts: list[tuple[np.ndarray, ...]] = []
    lengths = []
    for sl in episodes.episode_slices():
        o, a = augment(episodes.observations[sl]), episodes.actions[sl].astype(np.float32)
        nxt, r = augment(episodes.next_observations[sl]), episodes.rewards[sl].astype(np.float32)
        term = episodes.terminated[sl].copy()
        n = len(o)
        if n and term[-1]:
            nxt[-1] = s_a
            k = max(0, horizon - n)
            o = np.concatenate([o, np.tile(s_a, (k, 1))])
            a = np.concatenate([a, np.tile(a_a, (k, 1))])
            nxt = np.concatenate([nxt, np.tile(s_a, (k, 1))])
            r = np.concatenate([r, np.zeros(k, np.float32)])
            term = np.zeros(n + k, bool)
        parts.append((o, a, nxt, r, term))
        lengths.append(len(o))
    cat = [np.concatenate(x) for x in zip(*parts, strict=True)] if parts else [
        np.zeros((0, obs_dim + 1), np.float32), np.zeros((0, act_dim), np.float32),
        np.zeros((0, obs_dim + 1), np.float32), np.zeros(0, np.float32), np.zeros(0, bool)]
    o, a, nxt, r, term = cat
    return dataclasses.replace(episodes, observations=o, actions=a, next_observations=nxt,
                               rewards=r, terminated=term,
                               episode_lengths=np.array(lengths, np.int64))
