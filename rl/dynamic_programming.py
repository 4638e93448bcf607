"""Dynamic programming (Bellman 1957): policy iteration and value iteration (report, Section 3.2).

Policy iteration alternates policy evaluation (Bellman's equation 3.1, solved exactly) with greedy
improvement pi'(s) = argmax_a q_pi(s, a) (q from Lemma 3.2) until the policy is stable.
Value iteration repeats the Bellman optimality backup

    v_{k+1}(s) = max_{a in A(s)} sum_s' T(s'|s,a) (R(s',a,s) + gamma v_k(s'))

from v_0 = 0 until max_s |v_{k+1}(s) - v_k(s)| < tol. Both return (optimal values, greedy policy);
ties between actions within ``tie_tol`` are broken deterministically (see
:func:`rl.tabular_policies.greedy_policy`). Both solve the infinite-horizon problem, i.e. they
ignore ``mdp.horizon``.
"""

from __future__ import annotations

import numpy as np

from rl._checks import check_count, check_positive
from rl.bellman import (
    _never_terminating,
    _state_list,
    action_values,
    expected_next,
    policy_evaluation,
)
from rl.mdp import TabularMDP
from rl.tabular_policies import greedy_policy, uniform_policy

__all__ = ["policy_iteration", "value_iteration"]


def policy_iteration(
    mdp: TabularMDP, tie_tol: float = 1e-9, max_iter: int = 10_000
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal values v* [S] and a deterministic optimal policy [S, A] by policy iteration.

    Starts from the uniform policy (which reaches a terminal state whenever any policy can, so
    gamma = 1 works for such MDPs). Keeps the current action whenever it is within ``tie_tol`` of
    the best, so it stops instead of cycling among equally good policies.

    The treasure hunt (gamma = 1): go down from the start, then right; from the pit, go down.

    >>> from rl import treasure_hunt
    >>> mdp = treasure_hunt()
    >>> v, pi = policy_iteration(mdp)
    >>> v.round(4)
    array([0.5, 0.7, 0.7, 0. ])
    >>> [mdp.actions[a] for a in pi.argmax(axis=1)]
    ['down', 'down', 'right', 'up']
    """
    max_iter = check_count(max_iter, "max_iter")
    pi = uniform_policy(mdp)
    current = None
    for _ in range(max_iter):
        v = policy_evaluation(mdp, pi, method="linear")
        q = action_values(mdp, v)
        new = greedy_policy(mdp, q, tol=tie_tol, prefer=current)
        choice = new.argmax(axis=1)
        if current is not None and np.array_equal(choice, current):
            return v, new
        pi, current = new, choice
    raise RuntimeError(f"policy iteration did not converge in {max_iter} iterations")


def _check_terminal_reachable(mdp: TabularMDP) -> None:
    """With gamma = 1 the optimal return (Definition 3.5) must be defined in every state.

    From a state where no policy reaches a terminal state, every policy ends in an end component
    of those states (a set it can stay in forever). Where the end components pay only 0, every
    return is finite. A policy can stay in an end component with a non-zero reward and collect
    it forever, so its return may diverge: the states that can reach one are refused
    (conservatively: an end component whose rewards are negative and avoidable is refused too).
    """
    if mdp.gamma < 1.0:
        return
    _, pays, _ = _never_terminating(mdp, np.ones(mdp.next_states.shape[:2]), any_policy=True)
    if pays.any():
        raise ValueError(
            f"value_iteration: gamma = 1 with an infinite horizon, but from the states "
            f"{_state_list(mdp, pays)} no policy reaches a terminal state and non-zero rewards "
            "can be collected forever, so their return (Definition 3.5) is not defined and value "
            "iteration would not converge; use gamma < 1"
        )


def value_iteration(
    mdp: TabularMDP,
    tol: float = 1e-10,
    max_iter: int = 1_000_000,
    tie_tol: float = 1e-7,
    return_sweeps: bool = False,
):
    """Optimal values v* [S] and a greedy policy [S, A] by value iteration (see module docstring).

    Vectorised over states and actions: one sweep is a gather ``v[next_states]`` on the
    [S, A, K] successor arrays. With ``return_sweeps`` also returns the number of sweeps. Raises
    RuntimeError if it has not converged after ``max_iter`` sweeps (possible with gamma = 1).
    With gamma = 1, a state from which no policy reaches a terminal state and where non-zero
    rewards can be collected forever is a ValueError before any sweep (its return, Definition
    3.5, is undefined), as in :func:`rl.policy_evaluation`; where every reward is 0, v* = 0.

    >>> from rl import treasure_hunt
    >>> v, pi = value_iteration(treasure_hunt())
    >>> v.round(4)
    array([0.5, 0.7, 0.7, 0. ])
    """
    tol = check_positive(tol, "tol")
    max_iter = check_count(max_iter, "max_iter")
    _check_terminal_reachable(mdp)
    # States on the last axis: [A, K, S] and [A, S] (see rl.mdp.ActionMajor).
    by_action, g, r = mdp.by_action, mdp.gamma, mdp.by_action.rewards
    unavailable = ~mdp.available.T
    mask = unavailable.any()
    fix_terminal = (mdp.terminal & ~mdp.available.any(axis=1)).any()
    v = np.zeros(mdp.n_states)
    for sweep in range(1, max_iter + 1):
        q = r + g * expected_next(by_action, v)
        if mask:
            q[unavailable] = -np.inf
        v_new = q.max(axis=0)  # terminal rows of q are 0: r and T are zero there
        if fix_terminal:
            v_new[mdp.terminal] = 0.0
        if np.max(np.abs(v_new - v)) < tol:
            pi = greedy_policy(mdp, action_values(mdp, v_new), tol=tie_tol)
            return (v_new, pi, sweep) if return_sweeps else (v_new, pi)
        v = v_new
    raise RuntimeError(f"value iteration did not reach tol={tol} in {max_iter} sweeps")
