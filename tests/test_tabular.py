"""Tabular SOAR-IL on the hard two-state MDP (soar_core.tabular)."""

import numpy as np
import pandas as pd
import pytest

from soar_core.tabular import (
    HardMDP,
    TabularConfig,
    _occupancy,
    _sample_actions,
    _state_path,
    policy_value,
    policy_values,
    run_tabular,
    summarise_tabular,
    value_iteration,
)

SEEDS = list(range(20))
UNIFORM = np.full((2, 20), 1 / 20)


def final_values(df: pd.DataFrame) -> pd.Series:
    return df[df["iteration"] == df["iteration"].max()].set_index("seed")["det_return"]


@pytest.fixture(scope="module")
def mean_std_runs() -> dict[int, pd.DataFrame]:
    cfg = TabularConfig(optimism="mean-std", trajectory="fixed")
    return {L: run_tabular(cfg, L, SEEDS) for L in (1, 3)}


@pytest.mark.parametrize("n_actions,epsilon,gamma", [(20, 0.01, 0.99), (5, 0.0, 0.9), (3, 0.05, 0.95)])
def test_transition_rows_sum_to_one(n_actions, epsilon, gamma):
    P = HardMDP(n_actions, epsilon, gamma).P
    assert P.shape == (2, n_actions, 2)
    assert np.all(P >= 0)
    np.testing.assert_allclose(P.sum(axis=-1), 1.0)


def test_kernel_matches_spec():
    P = HardMDP().P
    assert P[0, 0, 0] == pytest.approx(0.999899, abs=1e-6)
    np.testing.assert_allclose(P[0, 1:, 0], 0.989899, atol=1e-6)
    np.testing.assert_allclose(P[1, :, 1], 0.989899, atol=1e-6)
    np.testing.assert_array_equal(HardMDP().reward, [1.0, 0.0])
    np.testing.assert_array_equal(HardMDP().start, [1.0, 0.0])


def test_expert_picks_action_zero_in_s0():
    expert = value_iteration(HardMDP())
    assert expert[0].argmax() == 0
    np.testing.assert_array_equal(expert.sum(axis=1), 1.0)


def test_reference_values():
    # results.md quotes 67.49 / 43.83, which this MDP cannot give: with epsilon = 0 every policy
    # is worth exactly 50 (V0 = 200/3, V1 = V0/2), and the bonus only adds, so the uniform policy
    # is worth more than 50. Exact policy evaluation gives 74.63 (expert) and 50.84 (uniform).
    mdp = HardMDP()
    assert policy_value(mdp, value_iteration(mdp)) == pytest.approx(74.6269, abs=1e-3)
    assert policy_value(mdp, UNIFORM) == pytest.approx(50.8388, abs=1e-3)
    flat = HardMDP(epsilon=0.0)
    rng = np.random.default_rng(0)
    pis = rng.dirichlet(np.ones(20), size=(7, 2))
    np.testing.assert_allclose(policy_value(flat, pis), 50.0)


def test_policy_evaluation_matches_closed_form_and_iteration():
    mdp = HardMDP()
    p = 1 - (1 - mdp.gamma) / mdp.gamma + mdp.epsilon
    V0 = 1 / (1 - mdp.gamma * p - mdp.gamma * (1 - p) / 2)  # V1 = V0 / 2 for this kernel
    np.testing.assert_allclose(policy_values(mdp, value_iteration(mdp)), [V0, V0 / 2])
    P_pi = np.einsum("sa,sat->st", UNIFORM, mdp.P)
    V = np.zeros(2)
    for _ in range(5000):
        V = mdp.reward + mdp.gamma * P_pi @ V
    np.testing.assert_allclose(policy_values(mdp, UNIFORM), V, rtol=1e-8)


def test_occupancy_sampler_is_unbiased():
    mdp = HardMDP()
    P_pi = np.einsum("sa,sat->st", UNIFORM, mdp.P)
    exact = (1 - mdp.gamma) * np.linalg.solve((np.eye(2) - mdp.gamma * P_pi).T, mdp.start)
    rngs = [np.random.default_rng(s) for s in range(4)]
    d, steps = _occupancy(mdp, np.broadcast_to(UNIFORM, (4, 2, 20)), rngs, 20_000)
    np.testing.assert_allclose(d.mean(axis=0), exact, atol=0.01)
    assert steps.mean() / 20_000 == pytest.approx(mdp.gamma / (1 - mdp.gamma), rel=0.05)


def test_vectorised_rollout_matches_a_step_by_step_walk():
    mdp, rng = HardMDP(n_actions=4, gamma=0.9), np.random.default_rng(1)
    pi = rng.dirichlet(np.ones(4), size=(3, 2))
    lengths = np.array([0, 5, 40, 1, 300, 17])
    owner = np.array([0, 1, 2, 0, 1, 2])
    n = lengths.sum()
    u_act, u_next = rng.random(n), rng.random(n)
    step_owner = np.repeat(owner, lengths)
    act = _sample_actions(pi, step_owner, u_act)
    flip = u_next[:, None] < np.stack([mdp.P[0, act[:, 0], 1], mdp.P[1, act[:, 1], 0]], 1)
    s, final = _state_path(flip, lengths)
    j = 0
    for i, T in enumerate(lengths):
        state = 0
        for _ in range(T):
            cdf = np.cumsum(pi[owner[i], state])
            a = int(np.searchsorted(cdf, u_act[j], side="right"))
            assert s[j] == state and act[j, state] == a
            state = 1 - state if u_next[j] < mdp.P[state, a, 1 - state] else state
            j += 1
        assert final[i] == state


def test_one_critic_gets_stuck_three_critics_do_not(mean_std_runs):
    # The paper's claim (results.md) with fixed-length critic trajectories (the option): a single
    # count table can lock onto a wrong action, a few critics combined by mean - beta std reach
    # the expert on every seed. It is a rare event (over 500 seeds: 7 stuck with L=1, 0 with
    # L=3); here seed 5 is the stuck one. The geometric default: test_fidelity / README.
    expert = mean_std_runs[1]["expert_return"].iloc[0]
    final_1 = final_values(mean_std_runs[1])
    assert (final_1 < 0.99 * expert).sum() >= 1
    assert final_1.min() == pytest.approx(50.0, abs=0.1)  # the value of any wrong action
    assert (final_values(mean_std_runs[3]) >= 0.99 * expert).all()


def test_rules_agree_for_one_critic(mean_std_runs):
    # with L = 1, min and mean - beta std (std = 0) are the same backup
    cfg = TabularConfig(optimism="min", iterations=30, trajectory="fixed")
    a = run_tabular(cfg, 1, [0, 5])
    b = mean_std_runs[1]
    b = b[b["seed"].isin([0, 5]) & (b["iteration"] <= 30)].reset_index(drop=True)
    np.testing.assert_allclose(a["det_return"], b["det_return"])


def test_min_with_many_critics_over_explores():
    cfg = TabularConfig(optimism="min")
    df = run_tabular(cfg, 100, [0, 1, 2])
    expert, uniform = df["expert_return"].iloc[0], df["random_return"].iloc[0]
    final = final_values(df)
    assert (final < 0.8 * expert).all()
    assert final.mean() == pytest.approx(uniform, abs=1.0)  # every action looks like action 0


def test_mixture_lies_between_worst_and_best_iterate(mean_std_runs):
    for _, g in mean_std_runs[1].groupby("seed"):
        det, mix = g["det_return"].to_numpy(), g["mixture_return"].to_numpy()
        assert np.all(mix >= np.minimum.accumulate(det) - 1e-9)
        assert np.all(mix <= np.maximum.accumulate(det) + 1e-9)
        np.testing.assert_allclose(mix, np.cumsum(det) / np.arange(1, len(det) + 1))


def test_frame_layout_and_bookkeeping(mean_std_runs):
    df = mean_std_runs[3]
    assert len(df) == 20 * 100
    assert set(df["env"]) == {"tabular-hard"} and set(df["algo"]) == {"tabular+soar"}
    assert set(mean_std_runs[1]["algo"]) == {"tabular"} and not mean_std_runs[1]["soar"].any()
    assert df["soar"].all() and set(df["critics"]) == {3} and set(df["clip"]) == {1e-3}
    assert (df["step"] == df["iteration"]).all()
    assert (df["mdp_trajectories"] == 3 * df["iteration"]).all()
    assert (df["det_return"] == df["sto_return"]).all()
    for _, g in df.groupby("seed"):
        assert (np.diff(g["env_steps_total"]) > 0).all()
    assert df["expert_return"].iloc[0] == pytest.approx(74.6269, abs=1e-3)


def test_same_seed_same_frame_and_batch_independence():
    cfg = TabularConfig(iterations=15)
    a = run_tabular(cfg, 2, [3, 7])
    pd.testing.assert_frame_equal(a, run_tabular(cfg, 2, [3, 7]))
    alone = run_tabular(cfg, 2, [7]).reset_index(drop=True)
    pd.testing.assert_frame_equal(a[a["seed"] == 7].reset_index(drop=True), alone)
    other = run_tabular(cfg, 2, [4])
    assert not np.allclose(other["det_return"], alone["det_return"])


def test_mdp_parameters_change_the_mdp():
    base = HardMDP()
    assert HardMDP(n_actions=5).P.shape == (2, 5, 2)
    assert not np.allclose(HardMDP(epsilon=0.005).P, base.P)
    smaller_bonus = HardMDP(epsilon=0.005)
    assert policy_value(smaller_bonus, value_iteration(base)) < policy_value(
        base, value_iteration(base)
    )
    cfg = TabularConfig(n_actions=5, epsilon=0.005, iterations=3)
    df = run_tabular(cfg, 1, [0])
    small = HardMDP(5, 0.005)
    assert df["expert_return"].iloc[0] == pytest.approx(policy_value(small, value_iteration(small)))
    assert df["random_return"].iloc[0] != pytest.approx(policy_value(base, UNIFORM))


def test_bad_settings_are_rejected():
    with pytest.raises(ValueError, match="optimism"):
        run_tabular(TabularConfig(optimism="max", iterations=1), 2, [0])
    with pytest.raises(ValueError, match="epsilon"):
        HardMDP(epsilon=0.05)  # 0.9899 + 0.05 > 1


def test_summary(mean_std_runs):
    summary = summarise_tabular(pd.concat(mean_std_runs.values()))
    row = summary.set_index("critics").loc[3]
    assert row["seeds"] == 20 and row["stuck"] == 0 and row["first_k"] is not None
    assert row["final_mean"] == pytest.approx(74.6269, abs=1e-2)
    assert summary.set_index("critics").loc[1, "stuck"] >= 1
