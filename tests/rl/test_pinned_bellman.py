"""Values and messages of rl.bellman that surviving mutants changed (issue 15)."""

import re

import numpy as np
import pytest

import rl
from rl.envs import GridWorld


def exactly(message):
    return "^" + re.escape(message) + "$"


def iterate(mdp, pi, tol):
    """Iterative policy evaluation by the book, on the dense equations v = b + M v: the values
    and the number of sweeps until max |v_new - v| < tol."""
    M, b = rl.bellman_linear_system(mdp, pi)
    v = np.zeros(mdp.n_states)
    for sweep in range(1, 100_000):
        new = b + M @ v
        if np.abs(new - v).max() < tol:
            return new, sweep
        v = new
    raise AssertionError("no convergence")


def test_iterative_evaluation_counts_sweeps_like_the_book():
    mdp = rl.treasure_hunt().with_gamma(0.9)
    pi = rl.uniform_policy(mdp)
    for tol in (1e-10, 1e-3, 0.5):
        v, sweeps = rl.policy_evaluation(mdp, pi, method="iterative", tol=tol, return_sweeps=True)
        want, n = iterate(mdp, pi, tol)
        assert sweeps == n
        np.testing.assert_allclose(v, want, rtol=1e-12, atol=1e-12)
    # the default tol is 1e-10: within 1e-8 of the exact values
    exact = rl.policy_evaluation(mdp, pi)
    np.testing.assert_allclose(rl.policy_evaluation(mdp, pi, method="iterative"), exact, atol=1e-8)
    assert isinstance(rl.policy_evaluation(mdp, pi, method="iterative"), np.ndarray)
    # one sweep too few is an error naming tol and the sweeps; exactly enough is not
    _, n = iterate(mdp, pi, 1e-3)
    with pytest.raises(
        RuntimeError,
        match=exactly(f"iterative policy evaluation did not reach tol=0.001 in {n - 1} sweeps"),
    ):
        rl.policy_evaluation(mdp, pi, method="iterative", tol=1e-3, max_iter=n - 1)
    rl.policy_evaluation(mdp, pi, method="iterative", tol=1e-3, max_iter=n)


def test_a_change_equal_to_tol_is_not_below_it():
    # gamma = 1 and a deterministic path: the first sweep changes v by exactly max |r_pi|
    mdp = rl.treasure_hunt().with_gamma(1.0)
    pi = np.zeros((4, 4))
    pi[[0, 2], 3] = 1.0  # (1,1) and (2,1) right, (1,2) down: every path ends at (2,2)
    pi[1, 1] = pi[3, 0] = 1.0
    tol = float(np.abs(rl.policy_reward(mdp, pi)).max())
    _, n = iterate(mdp, pi, tol)
    _, sweeps = rl.policy_evaluation(mdp, pi, method="iterative", tol=tol, return_sweeps=True)
    assert sweeps == n and n > 1


def test_messages():
    mdp = rl.treasure_hunt().with_gamma(1.0)
    pi = rl.uniform_policy(mdp)
    with pytest.raises(
        ValueError, match=exactly("method must be 'linear' or 'iterative', got 'x'")
    ):
        rl.policy_evaluation(mdp, pi, method="x")
    with pytest.raises(ValueError, match=exactly("tol must be a positive finite number, got -1")):
        rl.policy_evaluation(mdp, pi, method="iterative", tol=-1)
    with pytest.raises(ValueError, match=exactly("max_iter must be a positive integer, got 0")):
        rl.policy_evaluation(mdp, pi, method="iterative", max_iter=0)
    rl.policy_evaluation(mdp, pi, tol=-1, max_iter=0)  # checked only for the iterative method
    with pytest.raises(ValueError, match=exactly("v contains NaN or infinite entries")):
        rl.action_values(mdp, [np.nan] * 4)
    with pytest.raises(ValueError, match=exactly("v must have shape (4,), got (3,)")):
        rl.action_values(mdp, [0.0] * 3)
    no_horizon = GridWorld(3, 4, goals=[(2, 3)]).mdp
    with pytest.raises(
        ValueError, match=exactly("horizon must be a non-negative integer (the MDP has none)")
    ):
        rl.finite_horizon_values(no_horizon, rl.uniform_policy(no_horizon))
    np.testing.assert_array_equal(rl.finite_horizon_values(mdp, pi, horizon=0), np.zeros(4))


def test_the_improper_policy_message_lists_five_states_and_counts_the_rest():
    mdp = GridWorld(3, 4, goals=[(2, 3)], slip=0.0, step_reward=-1.0, gamma=1.0).mdp
    up = np.zeros((mdp.n_states, 4))
    up[:, 0] = 1.0  # 11 states, none reaching the goal, each paying -1 a step forever
    message = (
        "policy_evaluation: gamma = 1 with an infinite horizon, but under this policy the states "
        "[(0, 0), (0, 1), (0, 2), (0, 3), (1, 0)] (and 6 more) never reach a terminal state and "
        "collect non-zero rewards forever, so the return (Definition 3.5) is not defined and Bellman's equation has no unique "
        "solution; use gamma < 1 or finite_horizon_values"
    )
    with pytest.raises(ValueError, match=exactly(message)):
        rl.policy_evaluation(mdp, up)
    # exactly five states: no "(and 0 more)"; exactly six: "(and 1 more)"
    for up_in_row_1, listed in ((1, "[(0, 0), (0, 1), (0, 2), (0, 3), (1, 0)]"), (2, None)):
        pi = np.zeros((mdp.n_states, 4))
        for i, (r, c) in enumerate(mdp.states):
            stuck = r == 0 or (r == 1 and c < up_in_row_1)
            pi[i, 0 if stuck else (1 if c == 3 else 3)] = 1.0  # up; else down the last column
        bad = rl.bellman.states_never_terminating(mdp, pi)
        assert bad == (listed or "[(0, 0), (0, 1), (0, 2), (0, 3), (1, 0)] (and 1 more)")
