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


def _never_terminating(
    mdp: TabularMDP, weights: np.ndarray, any_policy: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(never, pays, zero): boolean [S] masks for the actions with ``weights[s, a] > 0``.

    ``never``: the states that reach no terminal state. Under one policy (the chain P_pi) a path
    from them ends in a closed class of ``never`` (a recurrent class), where it takes every
    transition infinitely often. ``pays``: the states of ``never`` that reach a closed class
    holding a transition of non-zero reward R(s', a, s), where the return sum_t R_t does not
    settle. ``zero``: the states of the closed classes whose rewards are all 0 (return 0).

    With ``any_policy`` (the optimal return; ``weights`` marks every available action) the
    classes are the maximal end components inside ``never``: sets of states, each with actions
    that keep the path inside, strongly connected through them. Every policy ends in one, and a
    policy can stay in one forever taking any of its transitions, so ``pays`` is then the states
    that can reach an end component holding a rewarded transition.
    """
    S, A, K = mdp.next_states.shape
    none = np.zeros(S, dtype=bool)
    keep = (weights[:, :, None] * mdp.used_probs) > 0  # [S, A, K]
    rows = np.broadcast_to(np.arange(S)[:, None, None], (S, A, K))[keep]
    cols = mdp.next_states[keep]
    never = ~_linalg.reaches_terminal(mdp.terminal, rows, cols)
    if not never.any():
        return never, none, none
    succ, rew = mdp.next_states, mdp.next_rewards
    if not any_policy:
        act = never[:, None] & keep.any(axis=2)  # one chain: every action of pi at once
        merge = True
    else:
        act = never[:, None] & keep.any(axis=2)
        merge = False
    state_ok = never.copy()
    while True:  # prune to the (maximal end / closed) components
        leaves = (keep & ~state_ok[succ]).any(axis=2)
        if merge:  # a chain's state leaves when any of its actions does
            act &= ~leaves.any(axis=1, keepdims=True)
        else:
            act &= ~leaves
        state_ok &= act.any(axis=1)
        live = keep & act[:, :, None]
        r = np.broadcast_to(np.arange(S)[:, None, None], (S, A, K))[live]
        c = succ[live]
        label = _linalg.strongly_connected(S, r, c)
        out = (live & (label[succ] != label[:, None, None])).any(axis=2)
        if merge:
            out = out.any(axis=1, keepdims=True) & act
        new_act = act & ~out
        new_ok = state_ok & new_act.any(axis=1)
        if np.array_equal(new_act, act) and np.array_equal(new_ok, state_ok):
            break
        act, state_ok = new_act, new_ok
    live = keep & act[:, :, None]
    n = int(label.max()) + 1 if S else 0
    rewarded = np.zeros(n, dtype=bool)
    r = np.broadcast_to(np.arange(S)[:, None, None], (S, A, K))[live]
    np.logical_or.at(rewarded, label[r], rew[live] != 0)
    bad_class = state_ok & rewarded[label]
    pays = _linalg.reaches_terminal(bad_class, rows, cols) & never
    zero = state_ok & ~rewarded[label]
    return never, pays, zero


def _state_list(mdp: TabularMDP, mask: np.ndarray) -> str:
    bad = np.flatnonzero(mask)
    more = f" (and {bad.size - 5} more)" if bad.size > 5 else ""
    return f"{[mdp.states[i] for i in bad[:5]]}{more}"


def states_never_terminating(mdp: TabularMDP, weights: np.ndarray) -> str | None:
    """The states (up to five, as text) that reach no terminal state taking only the actions with
    ``weights[s, a] > 0`` ([S, A]); None when every state reaches one."""
    never = _never_terminating(mdp, weights)[0]
    return _state_list(mdp, never) if never.any() else None


def _check_proper(
    mdp: TabularMDP, policy: np.ndarray, what: str, zero_rewards_ok: bool = False
) -> np.ndarray:
    """With gamma = 1 and no horizon the return (Definition 3.5) must be defined in every state.

    A state that never reaches a terminal state under the policy ends in a recurrent class and
    takes each of its transitions infinitely often, so its return sum_t R_t is defined only when
    every reward of that class is 0 (earlier rewards are finitely many). With
    ``zero_rewards_ok`` the states of such zero-reward classes are returned as a mask (to be
    solved as v = 0) and only states that collect non-zero rewards forever are refused; without
    it (eta of Definition 3.10 is infinite there) every never-terminating state is refused.
    """
    if mdp.gamma < 1.0:
        return np.zeros(mdp.n_states, dtype=bool)
    never, pays, zero = _never_terminating(mdp, policy)
    bad = pays if zero_rewards_ok else never
    if bad.any():
        why = "never reach a terminal state"
        if zero_rewards_ok:
            why += " and collect non-zero rewards forever"
        raise ValueError(
            f"{what}: gamma = 1 with an infinite horizon, but under this policy the states "
            f"{_state_list(mdp, bad)} {why}, so the return (Definition 3.5) is not "
            "defined and Bellman's equation has no unique solution; use gamma < 1 or "
            "finite_horizon_values"
        )
    return zero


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
    policy and keeps collecting non-zero rewards (the return of Definition 3.5 is then
    undefined), naming those states. A state that never terminates but ends in a class whose
    rewards are all 0 has a finite return (only finitely many non-zero R_t), and gets it.

    Example 3.2 (uniform policy, gamma = 1): v(1,1) = -9, v(1,2) = -19/2, v(2,1) = -9/2, v(2,2) = 0.

    >>> from rl import treasure_hunt, uniform_policy
    >>> mdp = treasure_hunt().with_gamma(1.0)
    >>> policy_evaluation(mdp, uniform_policy(mdp))
    array([-9. , -9.5, -4.5,  0. ])
    >>> policy_evaluation(mdp, uniform_policy(mdp), method="iterative").round(6)
    array([-9. , -9.5, -4.5,  0. ])
    >>> up = np.zeros((4, 4)); up[:, 0] = 1.0     # "up": (1,2) slips into the pit, pays, returns
    >>> policy_evaluation(mdp, up)
    Traceback (most recent call last):
    ...
    ValueError: policy_evaluation: gamma = 1 with an infinite horizon, but under this policy the states [(1, 2)] never reach a terminal state and collect non-zero rewards forever, so the return (Definition 3.5) is not defined and Bellman's equation has no unique solution; use gamma < 1 or finite_horizon_values
    """
    pi = check_policy(mdp, policy)
    if method not in ("linear", "iterative"):
        raise ValueError(f"method must be 'linear' or 'iterative', got {method!r}")
    if method == "iterative":
        tol = check_positive(tol, "tol")
        max_iter = check_count(max_iter, "max_iter")
    zero_forever = _check_proper(mdp, pi, "policy_evaluation", zero_rewards_ok=True)
    r = policy_reward(mdp, pi)
    if method == "linear":
        # the closed zero-reward classes are solved as absorbing (v = 0): they move only among
        # themselves, so dropping the columns into them drops their rows too; every other state
        # is transient, so I - P over them is non-singular
        absorbing = mdp.terminal | zero_forever
        rows, cols, vals = _linalg.policy_coo(mdp.next_states, mdp.used_probs, absorbing, pi)
        v = _linalg.solve_identity_minus(mdp.n_states, rows, cols, vals, mdp.gamma, r)
        v[absorbing] = 0.0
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
