"""Messages of rl.policy_gradient that surviving mutants changed (issue 15)."""

import re

import numpy as np
import pytest

import rl
from rl.mdp import TabularMDP


def exactly(message):
    return "^" + re.escape(message) + "$"


def test_messages():
    mdp = rl.treasure_hunt()
    pi = rl.uniform_policy(mdp)
    with pytest.raises(ValueError, match=exactly("k must be a non-negative integer, got -1")):
        rl.k_step_transition(mdp, pi, -1)
    up = np.zeros((4, 4))
    up[:, 0] = 1.0  # stuck at the top
    message = (
        "on_policy_distribution: gamma = 1 with an infinite horizon, but under this policy the "
        "states [(1, 1), (1, 2)] never reach a terminal state, so the return (Definition 3.5) "
        "is not defined and Bellman's equation has no unique solution; use gamma < 1 or "
        "finite_horizon_values"
    )
    with pytest.raises(ValueError, match=exactly(message)):
        rl.on_policy_distribution(mdp, up)


def test_initial_mass_on_terminal_states_is_not_visited():
    T = np.zeros((2, 1, 2))
    T[0, 0, 1] = 1.0
    R = np.zeros((2, 1, 2))

    def chain(initial):
        return TabularMDP(T, R, initial, 1.0, terminal=[False, True])

    eta, mu = rl.on_policy_distribution(chain([0.25, 0.75]), np.ones((2, 1)))
    np.testing.assert_allclose(eta, [0.25, 0.0])
    np.testing.assert_allclose(mu, [1.0, 0.0])
    with pytest.raises(
        ValueError, match=exactly("every initial state is terminal: eta is zero and mu undefined")
    ):
        rl.on_policy_distribution(chain([0.0, 1.0]), np.ones((2, 1)))
