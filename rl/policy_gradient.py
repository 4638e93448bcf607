"""The on-policy state distribution and the policy gradient theorem, exactly (Section 3.2.2).

Definition 3.9: P_pi(s -> s', 1) = sum_a pi(a|s) T(s'|s,a), and P_pi(s -> x, k+1) =
sum_s' P_pi(s -> s', k) P_pi(s' -> x, 1), i.e. the k-th power of the one-step matrix.

Definition 3.10 (equation 3.3): eta(s) = E_{S0 ~ lambda}[ sum_t gamma^t P_pi(S0 -> s, t) ].
Here the episode ends on reaching a terminal state, so P_pi has zero rows and columns there and
eta counts the time steps at which the agent is in s and acts (eta = 0 on terminal states; with
gamma = 1, sum_s eta(s) is the expected episode length). In matrix form
eta^T (I - gamma P_pi) = lambda^T over the non-terminal states.

Definition 3.11: mu(s) = eta(s) / sum_s' eta(s').

Theorem 3.1 (policy gradient), with phi(s) = sum_a q_pi(s, a) grad pi(a|s)::

    grad J(theta) = sum_s eta(s) phi(s) = (sum_s' eta(s')) * sum_s mu(s) phi(s)

For the tabular softmax pi(a|s) = softmax(theta[s, :])_a, d pi(a|s)/d theta[s, b] =
pi(a|s) (1[a = b] - pi(b|s)), so by Lemma 3.1 phi(s)_b = pi(b|s) (q_pi(s, b) - v_pi(s)) and

    dJ/dtheta[s, b] = eta(s) pi(b|s) (q_pi(s, b) - v_pi(s)).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rl import _linalg
from rl._checks import check_count
from rl.bellman import _check_proper, action_values, policy_evaluation
from rl.mdp import TabularMDP, check_policy
from rl.tabular_policies import softmax_policy

__all__ = [
    "k_step_transition",
    "on_policy_distribution",
    "expected_return",
    "exact_policy_gradient",
]


def k_step_transition(mdp: TabularMDP, policy: Any, k: int) -> np.ndarray:
    """P_pi(s -> s', k) as a dense [S, S] array by the recursion of Definition 3.9.

    Terminal states absorb (the agent stays there, with the episode over), so rows of this matrix
    sum to 1. Dense: for small MDPs (the oracle of the tests and the examples).

    >>> from rl import treasure_hunt, uniform_policy
    >>> mdp = treasure_hunt()
    >>> k_step_transition(mdp, uniform_policy(mdp), 1)[0]    # from (1,1)
    array([0.5 , 0.25, 0.25, 0.  ])
    >>> k_step_transition(mdp, uniform_policy(mdp), 0)[0]
    array([1., 0., 0., 0.])
    """
    pi = check_policy(mdp, policy)
    k = check_count(k, "k", minimum=0)
    T = mdp.transitions
    P1 = np.einsum("sa,sat->st", pi, T * mdp.available[:, :, None])
    P1[mdp.terminal] = 0.0
    P1[mdp.terminal, mdp.terminal] = 1.0
    P = np.eye(mdp.n_states)
    for _ in range(int(k)):
        P = P @ P1
    return P


def on_policy_distribution(mdp: TabularMDP, policy: Any) -> tuple[np.ndarray, np.ndarray]:
    """(eta, mu) of Definitions 3.10 and 3.11 for a policy (see the module docstring).

    Raises ValueError when gamma = 1 and some state never reaches a terminal state (eta would be
    infinite there).

    >>> from rl import treasure_hunt, uniform_policy
    >>> mdp = treasure_hunt()
    >>> eta, mu = on_policy_distribution(mdp, uniform_policy(mdp))
    >>> eta.round(4), eta.sum().round(4)         # expected visits; expected episode length
    (array([4., 2., 2., 0.]), np.float64(8.0))
    >>> mu.round(4)
    array([0.5 , 0.25, 0.25, 0.  ])
    """
    pi = check_policy(mdp, policy)
    _check_proper(mdp, pi, "on_policy_distribution")
    rows, cols, vals = _linalg.policy_coo(mdp.next_states, mdp.used_probs, mdp.terminal, pi)
    lam = np.where(mdp.terminal, 0.0, mdp.initial)
    if not lam.any():
        raise ValueError("every initial state is terminal: eta is zero and mu undefined")
    eta = _linalg.solve_identity_minus(
        mdp.n_states, rows, cols, vals, mdp.gamma, lam, transpose=True
    )
    eta[mdp.terminal] = 0.0
    return eta, eta / eta.sum()


def expected_return(mdp: TabularMDP, policy: Any) -> float:
    """J = E_{S0 ~ lambda}[v_pi(S0)] = lambda^T v_pi (Section 3.2.2)."""
    return float(mdp.initial @ policy_evaluation(mdp, policy))


def exact_policy_gradient(mdp: TabularMDP, logits: Any, normalise: bool = False) -> np.ndarray:
    """grad J(theta) [S, A] for the tabular softmax policy pi = softmax(logits) (Theorem 3.1).

    dJ/dtheta[s, b] = eta(s) pi(b|s) (q_pi(s, b) - v_pi(s)), zero for b outside A(s) and at
    terminal states. With ``normalise=True`` returns the right-hand side of Theorem 3.1,
    sum_s mu(s) sum_a q(s, a) grad pi(a|s), which is grad J divided by sum_s eta(s).

    >>> from rl import treasure_hunt
    >>> mdp = treasure_hunt()
    >>> g = exact_policy_gradient(mdp, np.zeros((4, 4)))   # at the uniform policy
    >>> g[0].round(4)     # at (1,1), "down" is the action to reinforce
    array([ 0. ,  3.3,  0. , -3.3])
    """
    pi = softmax_policy(mdp, logits)
    v = policy_evaluation(mdp, pi)
    q = action_values(mdp, v)
    eta, _ = on_policy_distribution(mdp, pi)
    adv = np.where(mdp.available, q - v[:, None], 0.0)
    grad = eta[:, None] * pi * adv
    grad[mdp.terminal] = 0.0
    return grad / eta.sum() if normalise else grad
