"""Tabular policies pi(a|s) as arrays [S, A] (Definition 3.2; softmax of Definition 3.8).

Every policy here puts zero mass on actions outside A(s). Terminal states get the same rule as the
others (their row is never used by the solvers).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rl.mdp import TabularMDP

__all__ = ["uniform_policy", "greedy_policy", "softmax_policy"]


def uniform_policy(mdp: TabularMDP) -> np.ndarray:
    """pi(a|s) = 1/|A(s)| for a in A(s), the policy of Example 3.2.

    >>> from rl.treasure_hunt import treasure_hunt
    >>> uniform_policy(treasure_hunt())[0]
    array([0.25, 0.25, 0.25, 0.25])
    >>> uniform_policy(treasure_hunt(actions="adjacent"))[0]   # A((1,1)) = {down, right}
    array([0. , 0.5, 0. , 0.5])
    """
    avail = mdp.available.astype(float)
    n = avail.sum(axis=1, keepdims=True)
    return np.divide(avail, n, out=np.zeros_like(avail), where=n > 0)


def greedy_policy(
    mdp: TabularMDP, q: Any, tol: float = 1e-9, prefer: np.ndarray | None = None
) -> np.ndarray:
    """Deterministic greedy policy: pi(a|s) = 1 for one a in argmax_{a in A(s)} q(s, a).

    Actions within ``tol`` of the best count as tied. Ties go to the action ``prefer[s]`` if it is
    among them (policy iteration passes its current policy, so it never cycles between equally
    good actions), otherwise to the lowest action index.

    With gamma = 1 a tie can hide a trap: an action that keeps the agent where it is, with reward
    0, has q(s, a) = v*(s) and so always ties with the best action, but a policy that takes it
    never reaches a terminal state and its value is 0, not v*(s). So for gamma = 1 ties are broken
    in layers away from the terminal states: a state picks, among its tied actions, one that
    reaches an already settled state with positive probability (``prefer[s]`` first, then the
    lowest index). The resulting policy is proper whenever the tied actions allow it.

    >>> mdp = TabularMDP(np.ones((1, 3, 1)), np.zeros((1, 3, 1)), [1.0], 0.5)
    >>> greedy_policy(mdp, [[1.0, 2.0, 2.0 - 1e-12]])
    array([[0., 1., 0.]])
    >>> greedy_policy(mdp, [[1.0, 2.0, 2.0 - 1e-12]], prefer=np.array([2]))
    array([[0., 0., 1.]])
    """
    q = np.asarray(q, dtype=float)
    if q.shape != (mdp.n_states, mdp.n_actions):
        raise ValueError(f"q must have shape ({mdp.n_states}, {mdp.n_actions}), got {q.shape}")
    masked = np.where(mdp.available, q, -np.inf)
    best = masked.max(axis=1, keepdims=True)
    ties = masked >= best - tol
    choice = np.argmax(ties, axis=1)  # first tied action
    if prefer is not None:
        prefer = np.asarray(prefer)
        keep = ties[np.arange(mdp.n_states), prefer]
        choice = np.where(keep, prefer, choice)
    if mdp.gamma == 1.0:
        choice = _proper_choice(mdp, ties, choice, prefer)
    pi = np.zeros((mdp.n_states, mdp.n_actions))
    rows = np.flatnonzero(mdp.available.any(axis=1))
    pi[rows, choice[rows]] = 1.0
    return pi


def _proper_choice(
    mdp: TabularMDP, ties: np.ndarray, choice: np.ndarray, prefer: np.ndarray | None
) -> np.ndarray:
    """Choose among tied actions so that the greedy policy reaches a terminal state."""
    S = mdp.n_states
    settled = mdp.terminal.copy()
    choice = choice.copy()
    positive = mdp.used_probs > 0
    while True:
        to_settled = (positive & settled[mdp.next_states]).any(axis=2)  # [S, A]
        cand = ties & to_settled & ~settled[:, None]
        new = cand.any(axis=1)
        if not new.any():
            return choice
        first = np.argmax(cand, axis=1)
        if prefer is not None:
            first = np.where(cand[np.arange(S), prefer], prefer, first)
        choice = np.where(new, first, choice)
        settled |= new


def softmax_policy(mdp: TabularMDP, logits: Any) -> np.ndarray:
    """Tabular softmax policy pi_theta(a|s) = softmax(theta[s, A(s)])_a (Definition 3.8).

    ``logits[s, a]`` is the preference h(a, s, theta) = theta[s, a]; entries for a outside A(s)
    are ignored.

    >>> mdp = TabularMDP(np.ones((1, 2, 1)), np.zeros((1, 2, 1)), [1.0], 0.5)
    >>> softmax_policy(mdp, [[0.0, np.log(3.0)]])
    array([[0.25, 0.75]])
    """
    theta = np.asarray(logits, dtype=float)
    if theta.shape != (mdp.n_states, mdp.n_actions):
        raise ValueError(
            f"logits must have shape ({mdp.n_states}, {mdp.n_actions}), got {theta.shape}"
        )
    if not np.all(np.isfinite(theta[mdp.available])):
        raise ValueError("logits must be finite on available actions")
    z = np.where(mdp.available, theta, -np.inf)
    zmax = z.max(axis=1, keepdims=True)
    zmax = np.where(np.isfinite(zmax), zmax, 0.0)
    e = np.where(mdp.available, np.exp(z - zmax), 0.0)
    n = e.sum(axis=1, keepdims=True)
    return np.divide(e, n, out=np.zeros_like(e), where=n > 0)
