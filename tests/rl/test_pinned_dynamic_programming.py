"""Values and messages of rl.dynamic_programming that surviving mutants changed (issue 15)."""

import re

import numpy as np
import pytest

import rl
from rl.mdp import TabularMDP


def exactly(message):
    return "^" + re.escape(message) + "$"


def two_arms(r0, r1, available=None):
    """State 0 has two actions to the terminal state 1, with rewards r0 and r1."""
    T = np.zeros((2, 2, 2))
    T[0, :, 1] = 1.0
    R = np.zeros((2, 2, 2))
    R[0, 0, 1], R[0, 1, 1] = r0, r1
    return TabularMDP(T, R, [1.0, 0.0], 1.0, terminal=[False, True], available=available)


def test_policy_iteration_keeps_its_action_when_a_later_evaluation_ties_it():
    # s0: action 0 to s1 (reward 0), action 1 to the end (reward 1); s1: action 1 ends with 1.
    # From the uniform policy s0 picks action 1; once s1 is improved, action 0 is worth 0.99,
    # within tie_tol = 0.05 of action 1, and policy iteration keeps action 1.
    T = np.zeros((3, 2, 3))
    T[0, 0, 1] = T[0, 1, 2] = T[1, :, 2] = 1.0
    R = np.zeros((3, 2, 3))
    R[0, 1, 2] = R[1, 1, 2] = 1.0
    mdp = TabularMDP(T, R, [1.0, 0.0, 0.0], 0.99, terminal=[False, False, True])
    v, pi = rl.policy_iteration(mdp, tie_tol=0.05)
    np.testing.assert_array_equal(pi[:2].argmax(axis=1), [1, 1])
    np.testing.assert_allclose(v, [1.0, 1.0, 0.0])
    # and tie_tol reaches the greedy step: 1.0 and 1.2 tie within 0.5, so the first stays
    _, pi = rl.policy_iteration(two_arms(1.0, 1.2), tie_tol=0.5)
    assert pi[0].argmax() == 0
    _, pi = rl.policy_iteration(two_arms(1.0, 1.2))
    assert pi[0].argmax() == 1


def test_value_iteration_tie_tol_default_and_terminals_without_actions():
    # 5e-8 apart: a tie at the default tie_tol = 1e-7 (first action), not at 1e-9
    mdp = two_arms(1.0, 1.0 + 5e-8)
    assert rl.value_iteration(mdp)[1][0].argmax() == 0
    assert rl.value_iteration(mdp, tie_tol=1e-9)[1][0].argmax() == 1
    # a terminal state with no available action: its value is 0, not max over nothing
    mdp = two_arms(1.0, 2.0, available=[[True, True], [False, False]])
    v, pi, sweeps = rl.value_iteration(mdp, return_sweeps=True)
    np.testing.assert_array_equal(v, [2.0, 0.0])
    assert sweeps == 2 and pi[0].argmax() == 1


def sweeps_by_the_book(mdp, tol):
    v = np.zeros(mdp.n_states)
    for sweep in range(1, 100_000):
        q = rl.action_values(mdp, v)
        new = np.where(mdp.available, q, -np.inf).max(axis=1)
        new[mdp.terminal] = 0.0
        if np.abs(new - v).max() < tol:
            return sweep
        v = new
    raise AssertionError("no convergence")


def test_value_iteration_counts_sweeps_like_the_book():
    mdp = rl.treasure_hunt().with_gamma(0.9)
    for tol in (1e-10, 1e-3):
        n = sweeps_by_the_book(mdp, tol)
        assert rl.value_iteration(mdp, tol=tol, return_sweeps=True)[2] == n
        rl.value_iteration(mdp, tol=tol, max_iter=n)
        with pytest.raises(
            RuntimeError,
            match=exactly(f"value iteration did not reach tol={tol} in {n - 1} sweeps"),
        ):
            rl.value_iteration(mdp, tol=tol, max_iter=n - 1)
    # the first sweep changes v by exactly max |r|: a change equal to tol is not below it
    mdp = two_arms(1.0, 2.0)
    assert rl.value_iteration(mdp, tol=2.0, return_sweeps=True)[2] == 2


def test_messages():
    mdp = rl.treasure_hunt()
    for call in (rl.policy_iteration, rl.value_iteration):
        with pytest.raises(ValueError, match=exactly("max_iter must be a positive integer, got 0")):
            call(mdp, max_iter=0)
    with pytest.raises(ValueError, match=exactly("tol must be a positive finite number, got 0")):
        rl.value_iteration(mdp, tol=0)
    T = np.zeros((3, 1, 3))
    T[0, 0, 0] = T[1, 0, 2] = 1.0  # state 0 loops forever
    R = np.zeros((3, 1, 3))
    R[0, 0, 0] = -1.0  # and pays -1 on each loop: its return diverges
    stuck = TabularMDP(T, R, [1.0, 0, 0], 1.0, terminal=[False, False, True])
    message = (
        "value_iteration: gamma = 1 with an infinite horizon, but from the states [0] no policy "
        "reaches a terminal state and non-zero rewards can be collected forever, so their return "
        "(Definition 3.5) is not defined and value iteration would not converge; use gamma < 1"
    )
    with pytest.raises(ValueError, match=exactly(message)):
        rl.value_iteration(stuck)
    # v(0) = -1 / (1 - 0.5); value iteration stops within tol gamma / (1 - gamma) = 1e-10
    np.testing.assert_allclose(
        rl.value_iteration(stuck.with_gamma(0.5))[0], [-2.0, 0, 0], atol=1e-9
    )


def test_policy_iteration_needs_two_iterations_to_see_a_stable_policy():
    mdp = rl.treasure_hunt()
    with pytest.raises(
        RuntimeError, match=exactly("policy iteration did not converge in 1 iterations")
    ):
        rl.policy_iteration(mdp, max_iter=1)
    v, _ = rl.policy_iteration(mdp, max_iter=3)
    np.testing.assert_allclose(v, [0.5, 0.7, 0.7, 0.0])
