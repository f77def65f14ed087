"""Tabular SOAR-IL on the two-state "hard" MDP (paper Algorithms 2-4, spec algorithms.md sec. 7).

What the experiment shows: the costs are state-only, so the only thing that singles out the
expert's action (action 0 in s0, which leaves s0 slightly less often) is the estimated transition
kernel. Each critic is a count table fed one fresh trajectory per iteration, and unvisited
kernels are uniform, i.e. pessimistic here. With one critic an unlucky seed (action 0 unvisited
early, or seen leaving s0 once) drops action 0 before its estimate is right and locks onto a wrong
action, worth 50, less than the uniform policy. A few critics combined optimistically (mean - beta
std, or min) fix that; too many waste trajectories (L per iteration), and `min` over many critics
is so optimistic that every action looks as good as action 0 (the policy stays near uniform).

Everything is vectorised over seeds and critics (leading [seeds, L] axes); only the iteration
loop is in Python. Each seed draws from its own numpy Generator, so a seed's curve does not
depend on which other seeds run alongside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

ENV_ID = "tabular-hard"
TRAJECTORIES = ("geometric", "fixed")  # how long each critic's fresh trajectory is


@dataclass(frozen=True)
class HardMDP:
    """Two states; reward 1 in s0; action 0 in s0 stays ``epsilon`` more often than the rest."""

    n_actions: int = 20
    epsilon: float = 0.01
    gamma: float = 0.99

    @property
    def n_states(self) -> int:
        return 2

    def __post_init__(self) -> None:
        if not (0.0 < self.gamma < 1.0 and self.n_actions >= 1):
            raise ValueError("need 0 < gamma < 1 and at least one action")
        if not 0.0 <= self.epsilon <= (1.0 - self.gamma) / self.gamma:
            raise ValueError("epsilon must lie in [0, (1-gamma)/gamma] so P[s0, 0] is a distribution")

    @property
    def P(self) -> np.ndarray:
        """Transition kernel P[s, a, s']."""
        stay = 1.0 - (1.0 - self.gamma) / self.gamma
        P = np.zeros((2, self.n_actions, 2))
        P[0, :, 0] = stay
        P[0, 0, 0] = stay + self.epsilon
        P[1, :, 1] = stay
        P[0, :, 1] = np.maximum(1.0 - P[0, :, 0], 0.0)  # exactly 0 when epsilon is at its max
        P[1, :, 0] = 1.0 - P[1, :, 1]
        return P

    @property
    def reward(self) -> np.ndarray:
        """True (state-only) reward r[s]: 1 in s0, 0 in s1."""
        return np.array([1.0, 0.0])

    @property
    def start(self) -> np.ndarray:
        """Start distribution: always s0."""
        return np.array([1.0, 0.0])


def value_iteration(mdp: HardMDP, tol: float = 1e-10) -> np.ndarray:
    """Optimal deterministic policy pi[s, a] (one-hot) for the true reward."""
    P, r, V = mdp.P, mdp.reward, np.zeros(2)
    for _ in range(100_000):  # a gamma-contraction: converges long before this
        Q = r[:, None] + mdp.gamma * P @ V
        V_new = Q.max(axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            break
        V = V_new
    return np.eye(mdp.n_actions)[Q.argmax(axis=1)]


def policy_values(mdp: HardMDP, pi: np.ndarray) -> np.ndarray:
    """Exact V^pi[..., s] for (batches of) stochastic policies pi[..., s, a]: V = (I - g P_pi)^-1 r."""
    P_pi = np.einsum("...sa,sat->...st", pi, mdp.P)
    A = np.eye(2) - mdp.gamma * P_pi
    b = np.broadcast_to(mdp.reward, P_pi.shape[:-1])[..., None]
    return np.linalg.solve(A, b)[..., 0]


def policy_value(mdp: HardMDP, pi: np.ndarray) -> np.ndarray:
    """The paper's metric: the mean over the two states of V^pi under the true reward."""
    return policy_values(mdp, pi).mean(axis=-1)


def _state_path(flip: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State of every step of many trajectories from s0, laid end to end in one flat array.

    flip[j, s] says whether step j would leave state s if the walker were in s (drawn up front
    for both states). Flips are rare (~1% of steps), so instead of looping over time we jump
    from one flip to the next: the Python loop runs once per switch, not once per step.
    Returns the per-step state and each trajectory's final state (after its last transition).
    """
    n_steps, n_traj = len(flip), len(lengths)
    starts = np.cumsum(lengths) - lengths
    ends = starts + lengths
    # next_flip[s, j] = first step >= j at which being in s means leaving it (n_steps if none)
    idx = np.where(flip.T, np.arange(n_steps), n_steps)
    next_flip = np.minimum.accumulate(idx[:, ::-1], axis=1)[:, ::-1]
    next_flip = np.concatenate([next_flip, np.full((2, 1), n_steps)], axis=1)
    switch = np.zeros(n_steps + 1, dtype=np.int64)
    state = np.zeros(n_traj, dtype=np.int64)
    cur, active = starts.copy(), lengths > 0
    while active.any():
        j = next_flip[state, cur]
        hit = active & (j < ends)
        switch[j[hit] + 1] += 1  # one switch per trajectory per round: no duplicate indices
        state = np.where(hit, 1 - state, state)
        cur, active = np.where(hit, j + 1, cur), hit & (j + 1 < ends)
    csum = np.cumsum(switch)
    step_traj = np.repeat(np.arange(n_traj), lengths)
    return (csum[:n_steps] - csum[starts][step_traj]) % 2, state


def _sample_actions(pi: np.ndarray, owner: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse-CDF draw of an action for both states at every step: act[j, s] ~ pi[owner[j], s].

    All (seed, state) CDF rows go into one sorted array (row r shifted by 2r), so a single
    searchsorted serves every seed at once.
    """
    B, S, A = pi.shape
    cdf = np.cumsum(pi, axis=-1)
    cdf[..., -1] = 1.0  # guard against round-off so u < 1 always lands inside its row
    rows = owner[:, None] * S + np.arange(S)  # [n_steps, S]
    flat = (cdf + 2.0 * np.arange(B * S).reshape(B, S, 1)).ravel()
    return np.searchsorted(flat, u[:, None] + 2.0 * rows, side="right") - rows * A


def _geometric(rng: np.random.Generator, gamma: float, size: int) -> np.ndarray:
    """Number of transitions before stopping with prob 1-gamma at each step (0, 1, 2, ...)."""
    return rng.geometric(1.0 - gamma, size=size) - 1


def _occupancy(
    mdp: HardMDP, pi: np.ndarray, rngs: list[np.random.Generator], n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Empirical discounted occupancy d[seed, s] from n samples per seed, and transitions used.

    Each sample starts in s0, steps with pi, stops with prob 1-gamma per step and records where
    it stopped. Only states matter here, so each step uses the action-marginal leave prob.
    """
    lengths = [_geometric(g, mdp.gamma, n) for g in rngs]
    u = np.concatenate([g.random(t.sum()) for g, t in zip(rngs, lengths, strict=True)])
    lengths = np.concatenate(lengths)
    leave = np.stack([pi[:, 0] @ mdp.P[0, :, 1], pi[:, 1] @ mdp.P[1, :, 0]], axis=1)  # [B, S]
    owner = np.repeat(np.repeat(np.arange(len(rngs)), n), lengths)
    _, final = _state_path(u[:, None] < leave[owner], lengths)
    d = np.eye(2)[final].reshape(len(rngs), n, 2).mean(axis=1)
    return d, lengths.reshape(len(rngs), n).sum(axis=1)


@dataclass(frozen=True)
class TabularConfig:
    """Defaults are the paper's. `trajectory` is how long each critic's fresh trajectory is:
    "geometric" (the default, the public notebook's sample_trajectory: after every step it stops
    with probability 1 - gamma, so lengths are 1, 2, ... with mean 1/(1-gamma) = 100) or "fixed"
    (`horizon` steps, default round(1/(1-gamma)) = 100). README "The tabular experiment" reports
    what holds of the paper's claim under each."""

    n_actions: int = 20
    epsilon: float = 0.01
    gamma: float = 0.99
    iterations: int = 100
    beta: float = 1e-3
    optimism: str = "mean-std"  # or "min"
    cost_lr: float = 0.9
    policy_lr: float = 4.0
    expert_samples: int = 100
    occupancy_samples: int = 100
    trajectory: str = "geometric"  # or "fixed"
    horizon: int | None = None  # fixed trajectories: their length (None: 1/(1-gamma))

    @property
    def mdp(self) -> HardMDP:
        return HardMDP(self.n_actions, self.epsilon, self.gamma)


def _optimistic_q(cfg: TabularConfig, counts: np.ndarray, c: np.ndarray, V: np.ndarray):
    """Alg. 4: Q[seed, s, a] from L count tables counts[seed, L, s, a, s'] (uniform if unvisited)."""
    n_sa = counts.sum(axis=-1, keepdims=True)
    P_hat = np.where(n_sa > 0, counts / np.maximum(n_sa, 1), 0.5)
    PV = np.einsum("blsat,bt->blsa", P_hat, V)
    if cfg.optimism == "min":
        return c[:, :, None] + cfg.gamma * PV.min(axis=1)
    Q = c[:, :, None] + cfg.gamma * (PV.mean(axis=1) - cfg.beta * PV.std(axis=1))  # mean-std
    return np.clip(Q, 0.0, 1.0 / (1.0 - cfg.gamma))


def run_tabular(cfg: TabularConfig, critics: int, seeds: list[int]) -> pd.DataFrame:
    """Alg. 2 for every seed at once; one row per (seed, iteration k = 1..K).

    Row k evaluates the policy returned by iteration k (the spec's pi_{k+1}), i.e. what the
    learner holds after L*k critic trajectories. `mixture_return` is the value of the uniform
    mixture of the returned policies 1..k, where one policy is drawn per episode: its occupancy
    is the average of their occupancies, and the value is linear in the occupancy, so the
    mixture's value is exactly the mean of the iterates' values.
    env_steps_total counts every transition the learner sampled (critic trajectories and the
    occupancy samples for d_k); the expert's samples are data, not interaction, so excluded.
    """
    if cfg.optimism not in ("min", "mean-std"):
        raise ValueError(f"unknown optimism rule {cfg.optimism!r} (use 'min' or 'mean-std')")
    if cfg.trajectory not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory mode {cfg.trajectory!r} (use 'geometric' or 'fixed')")
    if critics < 1 or not seeds:
        raise ValueError("need at least one critic and one seed")
    mdp, B, L, A = cfg.mdp, len(seeds), int(critics), cfg.n_actions
    horizon = cfg.horizon if cfg.horizon is not None else round(1.0 / (1.0 - cfg.gamma))
    rngs = [np.random.default_rng(s) for s in seeds]
    expert = value_iteration(mdp)
    d_E, _ = _occupancy(mdp, np.broadcast_to(expert, (B, 2, A)), rngs, cfg.expert_samples)

    log_pi = np.full((B, 2, A), -np.log(A))
    c = np.full((B, 2), 0.5)  # state-only: d_E and d_k are, so c is the same for every action
    V = np.zeros((B, 2))
    counts = np.zeros((B * L * 2 * A * 2,), dtype=np.int64)
    steps, values = np.zeros(B, dtype=np.int64), np.zeros((cfg.iterations, B))
    step_hist = np.zeros((cfg.iterations, B), dtype=np.int64)
    for k in range(cfg.iterations):
        pi = np.exp(log_pi)
        # Alg. 3: projected gradient step on the cost, d_k from fresh occupancy samples of pi_k
        d_k, used = _occupancy(mdp, pi, rngs, cfg.occupancy_samples)
        c = np.clip(c - cfg.cost_lr * (d_E - d_k), 0.0, 1.0)
        # one fresh trajectory of pi_k per critic, into that critic's own counts
        if cfg.trajectory == "geometric":  # stop after each step w.p. 1 - gamma: length >= 1
            lengths = [_geometric(g, mdp.gamma, L) + 1 for g in rngs]
        else:
            lengths = [np.full(L, horizon) for _ in rngs]
        u = [g.random((2, t.sum())) for g, t in zip(rngs, lengths, strict=True)]
        u = np.concatenate(u, axis=1)
        lengths = np.concatenate(lengths)
        traj = np.repeat(np.arange(B * L), lengths)
        act = _sample_actions(pi, traj // L, u[0])  # [n_steps, S]
        flip = u[1][:, None] < np.stack([mdp.P[0, act[:, 0], 1], mdp.P[1, act[:, 1], 0]], 1)
        s, _ = _state_path(flip, lengths)
        rows = np.arange(len(s))
        a, s2 = act[rows, s], s ^ flip[rows, s]
        counts += np.bincount(((traj * 2 + s) * A + a) * 2 + s2, minlength=counts.size)
        steps += used + lengths.reshape(B, L).sum(axis=1)
        # Alg. 4: optimistic Q, one backup of V, mirror-descent policy step
        Q = _optimistic_q(cfg, counts.reshape(B, L, 2, A, 2), c, V)
        V = (pi * Q).sum(axis=-1)
        log_pi = log_pi - cfg.policy_lr * Q
        log_pi -= np.logaddexp.reduce(log_pi, axis=-1, keepdims=True)
        values[k], step_hist[k] = policy_value(mdp, np.exp(log_pi)), steps

    ks = np.arange(1, cfg.iterations + 1)
    mixture = np.cumsum(values, axis=0) / ks[:, None]
    n = cfg.iterations * B
    return pd.DataFrame({
        "env": ENV_ID,
        "algo": "tabular" if L == 1 else "tabular+soar",
        "base_algo": "tabular",
        "soar": L > 1,
        "critics": L,
        "clip": float(cfg.beta),
        "optimism": cfg.optimism,
        "trajectory": cfg.trajectory,
        "seed": np.tile(np.asarray(seeds, dtype=np.int64), cfg.iterations),
        "step": np.repeat(ks, B),
        "iteration": np.repeat(ks, B),
        "mdp_trajectories": np.repeat(ks * L, B),
        "env_steps_total": step_hist.reshape(n),
        "det_return": values.reshape(n),
        "sto_return": values.reshape(n),
        "mixture_return": mixture.reshape(n),
        "expert_return": float(policy_value(mdp, expert)),
        "random_return": float(policy_value(mdp, np.full((2, A), 1.0 / A))),
    }).sort_values(["seed", "iteration"], kind="stable").reset_index(drop=True)


def summarise_tabular(df: pd.DataFrame, threshold: float = 0.99) -> pd.DataFrame:
    """Per (trajectory, optimism, critics): final value mean/std over seeds, seeds stuck below threshold x
    expert at the last iteration, and the first k at which the seed-mean reaches it (or None).
    final_std is the population std (ddof=0), which is what results.md's "+-" uses."""
    rows = []
    if "trajectory" not in df:  # rows from before the column existed: fixed-length critics
        df = df.assign(trajectory="fixed")
    for (traj, rule, L), g in df.groupby(["trajectory", "optimism", "critics"], sort=True):
        target = threshold * g["expert_return"].iloc[0]
        final = g[g["iteration"] == g["iteration"].max()]["det_return"]
        curve = g.groupby("iteration")["det_return"].mean()
        reached = curve.index[curve.to_numpy() >= target]
        rows.append({
            "trajectory": traj, "optimism": rule, "critics": int(L), "seeds": int(final.size),
            "final_mean": float(final.mean()), "final_std": float(final.std(ddof=0)),
            "stuck": int((final < target).sum()),
            "first_k": int(reached[0]) if len(reached) else None,
        })
    out = pd.DataFrame(rows)
    out["first_k"] = pd.Series([r["first_k"] for r in rows], dtype=object)  # keep None, not NaN
    return out
