"""Value functions of a policy: Bellman's equation (3.1), Lemma 3.2, finite horizons (Sec. 3.1.2).

Bellman's equation (Proposition 3.2, equation 3.1)::

    v(s) = sum_a pi(a|s) sum_s' T(s'|s,a) (R(s',a,s) + gamma v(s'))
         = r_pi(s) + gamma sum_s' P_pi(s -> s', 1) v(s')

with r_pi(s) = sum_a pi(a|s) sum_s' T(s'|s,a) R(s',a,s) and P_pi(s -> s', 1) of Definition 3.9,
and v(s) = 0 for terminal s. In matrix form (I - gamma P_pi) v = r_pi over the non-terminal states.

All functions take the MDP in its successor form (see :mod:`rl.mdp`) and never loop over states.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from rl import _linalg
from rl._checks import check_count, check_finite, check_positive
from rl.mdp import ActionMajor, TabularMDP, check_policy

__all__ = [
    "policy_evaluation",
    "action_values",
    "finite_horizon_values",
    "bellman_linear_system",
    "policy_reward",
]


def policy_reward(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """r_pi(s) = sum_a pi(a|s) sum_s' T(s'|s,a) R(s',a,s), zero at terminal states."""
    return (policy * mdp.expected_rewards).sum(axis=1)


def expected_next(by_action: ActionMajor, v: np.ndarray) -> np.ndarray:
    """E[v(S') | s, a] = sum_s' T(s'|s,a) v(s') as [A, S] (zero on ignored rows), from the
    action-major arrays of an MDP (``mdp.by_action``)."""
    if by_action.shared is not None:  # one gather serves every action (grid worlds)
        return np.einsum("aks,ks->as", by_action.probs, v[by_action.shared])
    return np.einsum("aks,aks->as", by_action.probs, v[by_action.successors])


def _policy_weights(by_action: ActionMajor, pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """w[j, s] = pi(a|s) T(s'_k|s,a) and succ[j, s] = s'_k for j = (a, k): [A*K, S] each
    (or [K, S], summed over actions, when every action has the same successor list)."""
    A, K, S = by_action.successors.shape
    w = pi.T[:, None, :] * by_action.probs
    if by_action.shared is not None:  # same successors for every action: sum over actions first
        return w.sum(axis=0), by_action.shared
    return w.reshape(A * K, S), by_action.successors.reshape(A * K, S)


def states_never_terminating(mdp: TabularMDP, weights: np.ndarray) -> str | None:
    """The states (up to five, as text) that reach no terminal state taking only the actions with
    ``weights[s, a] > 0`` ([S, A]); None when every state reaches one."""
    S, A, K = mdp.next_states.shape
    keep = (weights[:, :, None] * mdp.used_probs) > 0
    rows = np.broadcast_to(np.arange(S)[:, None, None], (S, A, K))[keep]
    reach = _linalg.reaches_terminal(mdp.terminal, rows, mdp.next_states[keep])
    if reach.all():
        return None
    bad = np.flatnonzero(~reach)
    more = f" (and {bad.size - 5} more)" if bad.size > 5 else ""
    return f"{[mdp.states[i] for i in bad[:5]]}{more}"


def _check_proper(mdp: TabularMDP, policy: np.ndarray, what: str) -> None:
    """With gamma = 1 and no horizon, every state must reach a terminal state (Definition 3.5)."""
    if mdp.gamma < 1.0:
        return
    bad = states_never_terminating(mdp, policy)
    if bad is not None:
        raise ValueError(
            f"{what}: gamma = 1 with an infinite horizon, but under this policy the states "
            f"{bad} never reach a terminal state, so the return (Definition 3.5) is not "
            "defined and Bellman's equation has no unique solution; use gamma < 1 or "
            "finite_horizon_values"
        )


def bellman_linear_system(mdp: TabularMDP, policy: Any) -> tuple[np.ndarray, np.ndarray]:
    """The linear equations v = b + M v of Bellman's equation (3.1), as dense (M [S, S], b [S]).

    M[s, s'] = gamma P_pi(s -> s', 1) and b[s] = r_pi(s); rows of terminal states are zero (there
    v = 0). These are the equations printed in Example 3.2:

    >>> from rl import treasure_hunt, uniform_policy
    >>> mdp = treasure_hunt().with_gamma(1.0)
    >>> M, b = bellman_linear_system(mdp, uniform_policy(mdp))
    >>> print(b)             # constants of v11, v12, v21, v22
    [-1.  -2.5  0.   0. ]
    >>> print(M)             # columns v11, v12, v21, v22
    [[0.5  0.25 0.25 0.  ]
     [0.25 0.5  0.   0.25]
     [0.25 0.   0.5  0.25]
     [0.   0.   0.   0.  ]]
    """
    pi = check_policy(mdp, policy)
    S, A, K = mdp.next_states.shape
    M = np.zeros((S, S))
    rows = np.broadcast_to(np.arange(S)[:, None, None], (S, A, K))
    np.add.at(M, (rows, mdp.next_states), mdp.gamma * pi[:, :, None] * mdp.used_probs)
    return M, policy_reward(mdp, pi)


def policy_evaluation(
    mdp: TabularMDP,
    policy: Any,
    method: Literal["linear", "iterative"] = "linear",
    tol: float = 1e-10,
    max_iter: int = 1_000_000,
    return_sweeps: bool = False,
):
    """State values v_pi [S] of a policy, from Bellman's equation (3.1).

    ``method="linear"`` solves (I - gamma P_pi) v = r_pi over the non-terminal states directly
    (dense LU up to 2048 states, block-banded LU for large sparse MDPs such as grid worlds).
    ``method="iterative"`` is iterative policy evaluation, v_{k+1} = r_pi + gamma P_pi v_k from
    v_0 = 0, stopped when max_s |v_{k+1}(s) - v_k(s)| < tol (error at most tol gamma / (1 - gamma));
    with ``return_sweeps`` it returns (v, number of sweeps).

    Raises ValueError when gamma = 1 and some state never reaches a terminal state under the
    policy (the return of Definition 3.5 is then undefined), naming those states.

    Example 3.2 (uniform policy, gamma = 1): v(1,1) = -9, v(1,2) = -19/2, v(2,1) = -9/2, v(2,2) = 0.

    >>> from rl import treasure_hunt, uniform_policy
    >>> mdp = treasure_hunt().with_gamma(1.0)
    >>> policy_evaluation(mdp, uniform_policy(mdp))
    array([-9. , -9.5, -4.5,  0. ])
    >>> policy_evaluation(mdp, uniform_policy(mdp), method="iterative").round(6)
    array([-9. , -9.5, -4.5,  0. ])
    >>> up = np.zeros((4, 4)); up[:, 0] = 1.0     # always "up": stuck at the top forever
    >>> policy_evaluation(mdp, up)
    Traceback (most recent call last):
    ...
    ValueError: policy_evaluation: gamma = 1 with an infinite horizon, but under this policy the states [(1, 1), (1, 2)] never reach a terminal state, so the return (Definition 3.5) is not defined and Bellman's equation has no unique solution; use gamma < 1 or finite_horizon_values
    """
    pi = check_policy(mdp, policy)
    if method not in ("linear", "iterative"):
        raise ValueError(f"method must be 'linear' or 'iterative', got {method!r}")
    if method == "iterative":
        tol = check_positive(tol, "tol")
        max_iter = check_count(max_iter, "max_iter")
    _check_proper(mdp, pi, "policy_evaluation")
    r = policy_reward(mdp, pi)
    if method == "linear":
        rows, cols, vals = _linalg.policy_coo(mdp.next_states, mdp.used_probs, mdp.terminal, pi)
        v = _linalg.solve_identity_minus(mdp.n_states, rows, cols, vals, mdp.gamma, r)
        v[mdp.terminal] = 0.0
        return v
    w, succ = _policy_weights(mdp.by_action, pi)
    g = mdp.gamma
    v = np.zeros(mdp.n_states)
    for sweep in range(1, max_iter + 1):
        v_new = r + g * np.einsum("js,js->s", w, v[succ])
        if np.max(np.abs(v_new - v)) < tol:
            return (v_new, sweep) if return_sweeps else v_new
        v = v_new
    raise RuntimeError(f"iterative policy evaluation did not reach tol={tol} in {max_iter} sweeps")


def action_values(mdp: TabularMDP, v: Any) -> np.ndarray:
    """q [S, A] from state values v (Lemma 3.2).

    q(s, a) = sum_s' T(s'|s,a) (R(s',a,s) + gamma v(s')); q = 0 at terminal states and NaN for
    actions outside A(s). With v = v_pi this is q_pi, and Lemma 3.1 gives back
    v_pi(s) = sum_a pi(a|s) q_pi(s, a).

    >>> from rl import treasure_hunt, uniform_policy
    >>> mdp = treasure_hunt().with_gamma(1.0)
    >>> v = policy_evaluation(mdp, uniform_policy(mdp))
    >>> action_values(mdp, v)[0]     # at (1,1): up, down, left, right
    array([ -9. ,  -5.7,  -9. , -12.3])
    """
    v = check_finite(v, "v")
    if v.shape != (mdp.n_states,):
        raise ValueError(f"v must have shape ({mdp.n_states},), got {v.shape}")
    q = mdp.expected_rewards + mdp.gamma * expected_next(mdp.by_action, v).T
    q[mdp.terminal] = 0.0
    q[~mdp.available] = np.nan
    return q


def finite_horizon_values(
    mdp: TabularMDP, policy: Any, horizon: int | None = None, return_all: bool = False
) -> np.ndarray:
    """Values at t = 0 of an episode that is cut off after ``horizon`` steps (backward induction).

    v_0 = 0 and v_{k+1} = r_pi + gamma P_pi v_k, so v_k(s) is the expected (discounted) return with
    k steps left; the answer is v_H with H = ``horizon`` (default ``mdp.horizon``). With
    ``return_all`` the whole table [H + 1, S] (row k = k steps left) is returned.

    The treasure hunt ends after 10 steps (Example 3.1), which Example 3.2 ignores:

    >>> from rl import treasure_hunt, uniform_policy
    >>> mdp = treasure_hunt().with_gamma(1.0)
    >>> finite_horizon_values(mdp, uniform_policy(mdp)).round(4)
    array([-7.0603, -8.126 , -3.1309,  0.    ])
    """
    pi = check_policy(mdp, policy)
    H = mdp.horizon if horizon is None else horizon
    if H is None:
        raise ValueError("horizon must be a non-negative integer (the MDP has none)")
    H = check_count(H, "horizon", minimum=0)
    w, succ = _policy_weights(mdp.by_action, pi)
    r = policy_reward(mdp, pi)
    out = np.zeros((int(H) + 1, mdp.n_states))
    for k in range(int(H)):
        out[k + 1] = r + mdp.gamma * np.einsum("js,js->s", w, out[k][succ])
    return out if return_all else out[-1]
