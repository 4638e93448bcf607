"""Bellman's equation (3.1), Lemmas 3.1-3.2, finite horizons; Example 3.2 reproduced."""

import numpy as np
import pytest

import rl
from rl.envs import GridWorld


def dense_oracle(mdp, pi):
    """v_pi by np.linalg.solve on the dense matrices, written straight from equation (3.1)."""
    T, R = mdp.transitions, mdp.rewards
    T = T * (mdp.available & ~mdp.terminal[:, None])[:, :, None]
    P = np.einsum("sa,sat->st", pi, T)
    r = np.einsum("sa,sat,sat->s", pi, T, R)
    keep = ~mdp.terminal
    v = np.zeros(mdp.n_states)
    A = np.eye(keep.sum()) - mdp.gamma * P[np.ix_(keep, keep)]
    v[keep] = np.linalg.solve(A, r[keep])
    return v


def loop_q(mdp, v):
    """Lemma 3.2 with plain loops."""
    T, R = mdp.transitions, mdp.rewards
    q = np.zeros((mdp.n_states, mdp.n_actions))
    for s in range(mdp.n_states):
        for a in range(mdp.n_actions):
            if mdp.terminal[s]:
                continue
            for s2 in range(mdp.n_states):
                q[s, a] += T[s, a, s2] * (R[s, a, s2] + mdp.gamma * v[s2])
    return q


def test_example_3_2_values():
    mdp = rl.treasure_hunt()
    pi = rl.uniform_policy(mdp)
    assert np.all(pi == 0.25)  # "pi(a|s) = 1/4 for all s and a"
    v = rl.policy_evaluation(mdp, pi)
    report = np.array([-9.0, -19 / 2, -9 / 2, 0.0])
    np.testing.assert_allclose(v, report, atol=1e-12)
    np.testing.assert_allclose(dense_oracle(mdp, pi), report, atol=1e-12)


def test_example_3_2_printed_equations():
    """v11 = -1 + 1/2 v11 + 1/4 v21 + 1/4 v12, v12 = -5/2 + 1/2 v12 + 1/4 v11 + 1/4 v22,
    v21 = 1/2 v21 + 1/4 v11 + 1/4 v22 (indices: v11=0, v12=1, v21=2, v22=3)."""
    mdp = rl.treasure_hunt()
    M, b = rl.bellman_linear_system(mdp, rl.uniform_policy(mdp))
    printed_M = np.zeros((4, 4))
    printed_M[0, [0, 2, 1]] = [1 / 2, 1 / 4, 1 / 4]
    printed_M[1, [1, 0, 3]] = [1 / 2, 1 / 4, 1 / 4]
    printed_M[2, [2, 0, 3]] = [1 / 2, 1 / 4, 1 / 4]
    np.testing.assert_allclose(M, printed_M, atol=1e-15)
    np.testing.assert_allclose(b, [-1.0, -5 / 2, 0.0, 0.0], atol=1e-15)
    # and those equations hold at the printed values
    v = np.array([-9.0, -9.5, -4.5, 0.0])
    np.testing.assert_allclose((b + M @ v)[:3], v[:3], atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_linear_iterative_and_oracle_agree_on_random_mdps(seed):
    mdp = rl.random_mdp(
        7, 3, gamma=0.85, seed=seed, n_terminal=seed % 3, sparsity=0.4, restricted_actions=seed > 2
    )
    pi = rl.softmax_policy(mdp, np.random.default_rng(seed).normal(size=(7, 3)))
    v_lin = rl.policy_evaluation(mdp, pi)
    v_it = rl.policy_evaluation(mdp, pi, method="iterative", tol=1e-13)
    np.testing.assert_allclose(v_lin, dense_oracle(mdp, pi), atol=1e-10)
    np.testing.assert_allclose(v_it, v_lin, atol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_lemmas_3_1_and_3_2(seed):
    mdp = rl.random_mdp(6, 4, gamma=0.9, seed=seed, n_terminal=1, restricted_actions=True)
    pi = rl.softmax_policy(mdp, np.random.default_rng(seed).normal(size=(6, 4)))
    v = rl.policy_evaluation(mdp, pi)
    q = rl.action_values(mdp, v)
    avail = mdp.available
    np.testing.assert_allclose(q[avail], loop_q(mdp, v)[avail], atol=1e-12)
    assert np.all(np.isnan(q[~avail]))
    lemma_3_1 = np.where(avail, pi * np.nan_to_num(q), 0.0).sum(axis=1)
    np.testing.assert_allclose(lemma_3_1, v, atol=1e-12)


def test_lemma_3_1_on_the_treasure_hunt():
    mdp = rl.treasure_hunt()
    pi = rl.uniform_policy(mdp)
    v = rl.policy_evaluation(mdp, pi)
    q = rl.action_values(mdp, v)
    np.testing.assert_allclose((pi * q).sum(axis=1), v, atol=1e-12)


def test_banded_solver_on_a_large_grid_matches_dense_solve():
    env = GridWorld(
        46,
        50,
        goals=[(45, 49), (3, 7)],
        pits=[(10, 10), (20, 30)],
        walls=[(5, 5), (6, 5)],
        slip=0.3,
        gamma=0.97,
    )
    mdp = env.mdp
    assert mdp.n_states > 2048  # past the dense threshold: the block-tridiagonal path
    rng = np.random.default_rng(0)
    pi = rl.softmax_policy(mdp, rng.normal(size=(mdp.n_states, 4)))
    v = rl.policy_evaluation(mdp, pi)
    # oracle: a dense solve assembled by np.add.at from the successor arrays
    S = mdp.n_states
    keep = ~mdp.terminal
    P = np.zeros((S, S))
    rows = np.broadcast_to(np.arange(S)[:, None, None], mdp.next_states.shape)
    np.add.at(P, (rows, mdp.next_states), pi[:, :, None] * mdp.next_probs)
    r = (pi * (mdp.next_probs * mdp.next_rewards).sum(axis=2)).sum(axis=1)
    want = np.zeros(S)
    want[keep] = np.linalg.solve(np.eye(keep.sum()) - 0.97 * P[np.ix_(keep, keep)], r[keep])
    np.testing.assert_allclose(v, want, atol=1e-9)
    eta, _ = rl.on_policy_distribution(mdp, pi)
    lam = mdp.initial[keep]
    eta_want = np.linalg.solve((np.eye(keep.sum()) - 0.97 * P[np.ix_(keep, keep)]).T, lam)
    np.testing.assert_allclose(eta[keep], eta_want, atol=1e-9)


def test_gamma_one_with_a_policy_that_never_terminates_is_refused():
    mdp = rl.treasure_hunt()
    up = np.zeros((4, 4))
    up[:, 0] = 1.0  # always "up": the pit (1,2) keeps paying -5 a step
    for method in ("linear", "iterative"):
        with pytest.raises(
            ValueError,
            match=r"states \[\(1, 2\)\] never reach a terminal state and collect non-zero",
        ):
            rl.policy_evaluation(mdp, up, method=method)
    pi = np.zeros((4, 4))
    pi[:, 2] = 1.0  # always "left": (1,1) stays, (1,2) -> (1,1) mostly, (2,1) stays
    # it never terminates, but ends where every reward is 0: the return is finite (issue 24)
    for method in ("linear", "iterative"):
        v = rl.policy_evaluation(mdp, pi, method=method)
        np.testing.assert_allclose(v, rl.finite_horizon_values(mdp, pi, horizon=200), atol=1e-9)
    # eta (expected visits) is still infinite there
    with pytest.raises(ValueError, match="never reach"):
        rl.on_policy_distribution(mdp, pi)
    # with discounting the same policy is fine, and its values are 0 except for the pit
    v = rl.policy_evaluation(mdp.with_gamma(0.5), pi)
    np.testing.assert_allclose(v, dense_oracle(mdp.with_gamma(0.5), pi))
    # and the finite horizon is always defined
    assert np.isfinite(rl.finite_horizon_values(mdp, pi)).all()


def finite_horizon_loop(mdp, pi, H):
    """Recursive expectation over (state, steps left) with plain loops."""
    T, R = mdp.transitions, mdp.rewards
    memo = {}

    def value(s, k):
        if k == 0 or mdp.terminal[s]:
            return 0.0
        if (s, k) not in memo:
            total = 0.0
            for a in range(mdp.n_actions):
                for s2 in range(mdp.n_states):
                    if pi[s, a] * T[s, a, s2] > 0:
                        total += (
                            pi[s, a] * T[s, a, s2] * (R[s, a, s2] + mdp.gamma * value(s2, k - 1))
                        )
            memo[s, k] = total
        return memo[s, k]

    return np.array([value(s, H) for s in range(mdp.n_states)])


@pytest.mark.parametrize("actions", ["fixed", "adjacent"])
def test_finite_horizon_values(actions):
    mdp = rl.treasure_hunt(actions=actions)
    pi = rl.uniform_policy(mdp)
    v10 = rl.finite_horizon_values(mdp, pi)
    np.testing.assert_allclose(v10, finite_horizon_loop(mdp, pi, 10), atol=1e-12)
    table = rl.finite_horizon_values(mdp, pi, horizon=10, return_all=True)
    assert table.shape == (11, 4) and np.all(table[0] == 0) and np.allclose(table[-1], v10)
    # the 10-step values differ from the infinite-horizon ones of Example 3.2 ...
    v_inf = rl.policy_evaluation(mdp, pi)
    assert np.max(np.abs(v10 - v_inf)) > 0.1
    # ... and converge to them as the horizon grows
    np.testing.assert_allclose(rl.finite_horizon_values(mdp, pi, horizon=2000), v_inf, atol=1e-9)
    with pytest.raises(ValueError, match="horizon must be"):
        rl.finite_horizon_values(mdp, pi, horizon=-1)


@pytest.mark.parametrize("actions", ["fixed", "adjacent"])
def test_shared_successor_fast_path_matches_the_generic_path(actions):
    env = GridWorld(
        7, 9, goals=[(6, 8)], pits=[(2, 3)], walls=[(4, 4)], gamma=0.95, actions=actions
    )
    fast = env.mdp
    assert fast.by_action.shared is not None
    slow = rl.TabularMDP(
        fast.transitions, fast.rewards, fast.initial, fast.gamma, fast.terminal, fast.available
    )
    assert slow.by_action.shared is None
    pi = rl.softmax_policy(fast, np.random.default_rng(1).normal(size=(63, 4)))
    for f in (
        lambda m: rl.policy_evaluation(m, pi, method="iterative", tol=1e-12),
        lambda m: rl.finite_horizon_values(m, pi, horizon=15),
        lambda m: np.nan_to_num(rl.action_values(m, np.arange(63.0))),
        lambda m: rl.value_iteration(m)[0],
    ):
        np.testing.assert_allclose(f(fast), f(slow), atol=1e-10)
    np.testing.assert_allclose(
        rl.policy_evaluation(fast, pi, method="iterative", tol=1e-12),
        rl.policy_evaluation(fast, pi),
        atol=1e-9,
    )


# ------------------------------------------- gamma = 1 without termination (issue 24)
def loop_mdp():
    """The issue's case: two states swapping forever, no terminal state, every reward 0."""
    T = np.zeros((2, 2, 2))
    T[0, :, 1] = T[1, :, 0] = 1.0
    return rl.TabularMDP(T, np.zeros((2, 2, 2)), [1.0, 0.0], gamma=1.0)


def test_gamma_one_with_all_rewards_zero_is_accepted():
    """Every return is 0, so every value is 0; this was refused as undefined."""
    mdp = loop_mdp()
    for method in ("linear", "iterative"):
        np.testing.assert_array_equal(
            rl.policy_evaluation(mdp, rl.uniform_policy(mdp), method=method), [0.0, 0.0]
        )
    for solve in (rl.value_iteration, rl.policy_iteration):
        np.testing.assert_array_equal(solve(mdp)[0], [0.0, 0.0])


def test_gamma_one_refuses_only_the_classes_that_keep_paying():
    """State 0 pays 3 once into a zero loop {1, 2}; state 3 loops paying 1: only 3 is named."""
    T = np.zeros((4, 1, 4))
    T[0, 0, 1] = T[1, 0, 2] = T[2, 0, 1] = T[3, 0, 3] = 1.0
    R = np.zeros((4, 1, 4))
    R[0, 0, 1] = 3.0
    R[3, 0, 3] = 1.0
    mdp = rl.TabularMDP(T, R, [1.0, 0, 0, 0], gamma=1.0)
    with pytest.raises(ValueError, match=r"the states \[3\] never reach a terminal state and"):
        rl.policy_evaluation(mdp, np.ones((4, 1)))
    with pytest.raises(ValueError, match=r"from the states \[3\] no policy reaches"):
        rl.value_iteration(mdp)
    R[3, 0, 3] = 0.0
    fine = rl.TabularMDP(T, R, [1.0, 0, 0, 0], gamma=1.0)
    np.testing.assert_array_equal(rl.policy_evaluation(fine, np.ones((4, 1))), [3.0, 0, 0, 0])
    np.testing.assert_array_equal(rl.value_iteration(fine)[0], [3.0, 0, 0, 0])


@pytest.mark.parametrize("seed", range(6))
def test_gamma_one_values_with_zero_reward_classes_equal_long_finite_horizons(seed):
    """Random MDPs whose only recurrent class (states 0, 1) pays 0: v_pi is the limit of the
    finite-horizon values, which the transient states reach geometrically (mass >= 0.3 a step
    flows into the class, so 0.7^300 < 1e-46 is left after 300 steps)."""
    rng = np.random.default_rng(seed)
    S, A = 6, 3
    T = rng.dirichlet(np.ones(S), size=(S, A)) * 0.7
    T[:, :, 0] += 0.3
    T[0] = T[1] = 0.0
    T[0, :, 1] = T[1, :, 0] = 1.0  # 0 <-> 1 forever
    R = rng.uniform(-1, 1, size=(S, A, S))
    R[:2] = 0.0
    mdp = rl.TabularMDP(T, R, np.full(S, 1 / S), gamma=1.0)
    pi = rng.dirichlet(np.ones(A), size=S)
    want = rl.finite_horizon_values(mdp, pi, horizon=300)
    for method in ("linear", "iterative"):
        np.testing.assert_allclose(rl.policy_evaluation(mdp, pi, method=method), want, atol=1e-8)
    v_star, _ = rl.value_iteration(mdp)
    v_pi, _ = rl.policy_iteration(mdp)
    np.testing.assert_allclose(v_star, v_pi, atol=1e-7)
    assert (v_star >= rl.policy_evaluation(mdp, pi) - 1e-7).all()


@pytest.mark.parametrize("seed", range(8))
def test_strongly_connected_components_are_mutual_reachability(seed):
    from rl._linalg import strongly_connected

    rng = np.random.default_rng(seed)
    n = 12
    adj = rng.random((n, n)) < 0.12
    rows, cols = np.nonzero(adj)
    label = strongly_connected(n, rows, cols)
    reach = adj | np.eye(n, dtype=bool)
    for _ in range(n):
        reach = reach | ((reach.astype(int) @ reach.astype(int)) > 0)
    np.testing.assert_array_equal(label[:, None] == label[None, :], reach & reach.T)
    # labels in reverse topological order: an edge never climbs to a higher label
    assert (label[rows] >= label[cols]).all()
