"""Markov decision processes with finite state and action sets (report, Section 3.1, Def. 3.1).

An MDP is the tuple (S, A, R, T, lambda) of Definition 3.1, plus the discount rate gamma of
Definition 3.4, the terminal states of an episodic task, the state-dependent action sets A(s)
(discussed after Definition 3.1) and an optional episode length (the horizon).

Two storage forms
-----------------
*Dense* (small MDPs, the form of the report's formulas)::

    transitions[s, a, s'] = T(s' | s, a)
    rewards[s, a, s']     = R(s', a, s)

The report writes the reward's arguments as (next state, action, state); the arrays are indexed in
the order things happen, (state, action, next state), so ``rewards[s, a, s2]`` is R(s2, a, s).

*Successor* (sparse; large grids, where an S x A x S array does not fit in memory). Each (s, a) has
at most K possible next states::

    next_states[s, a, k]  = the k-th possible next state s'_k       (integers in [0, S))
    next_probs[s, a, k]   = T(s'_k | s, a)                          (padding entries have prob 0)
    next_rewards[s, a, k] = R(s'_k, a, s)

Build it with :meth:`TabularMDP.from_successors`. Every solver in :mod:`rl` works on the successor
form; a dense MDP is converted once, at construction (K = the largest number of non-zero entries in
a row of T). ``mdp.transitions`` and ``mdp.rewards`` give the dense arrays back for small MDPs.

Conventions
-----------
* Every array of a TabularMDP is read-only (as a Factor's are): solvers use arrays derived from them
  once, at construction, so an edit would silently change nothing. Build a new MDP instead
  (:meth:`TabularMDP.with_gamma`, :meth:`TabularMDP.from_successors`).
* Terminal states end the episode: their values are 0 (Definition 3.6 and the remark after it) and
  their rows of T are ignored (they may be all zeros).
* ``available[s, a]`` is True when a is in A(s). Rows of T for unavailable actions are ignored.
* A policy is an array ``policy[s, a] = pi(a | s)`` (Definition 3.2) that puts no mass on
  unavailable actions and sums to 1 on every non-terminal state.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from rl._checks import check_count

__all__ = ["TabularMDP", "ActionMajor", "random_mdp", "check_policy"]

_ATOL = 1e-9
_DENSE_LIMIT = 50_000_000  # largest S*A*S we are willing to materialise as a dense array


def _as_float_array(x: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be an array of numbers ({err})") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite entries")
    return arr


def _frozen(x: np.ndarray) -> np.ndarray:
    """A read-only copy (the MDP caches what it derives from its arrays, so they must not change)."""
    out = np.array(x)
    out.setflags(write=False)
    return out


class ActionMajor(NamedTuple):
    """The successor form with states on the last (contiguous) axis, for the solvers' sweeps.

    Reductions over the short action and successor axes are several times faster this way. Grid
    worlds list the same K successors for every action: then ``shared`` [K, S] is that one list
    and one gather serves every action (policy evaluation can sum over actions first).
    """

    successors: np.ndarray  # [A, K, S] intp, s'_k of (s, a)
    probs: np.ndarray  # [A, K, S], T(s'_k | s, a) where it counts (zero on ignored rows)
    rewards: np.ndarray  # [A, S], r(s, a) = sum_s' T(s'|s,a) R(s',a,s)
    shared: np.ndarray | None  # [K, S] when every action has the same successor list


def _as_bool_array(x: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.asarray(x)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if arr.dtype != bool:
        if not np.all(np.isin(arr, (0, 1))):
            raise ValueError(f"{name} must be boolean (or 0/1)")
        arr = arr.astype(bool)
    return arr.copy()


class TabularMDP:
    """A finite MDP (S, A, R, T, lambda) with discount gamma (Definitions 3.1 and 3.4).

    Parameters
    ----------
    transitions : array [S, A, S]
        ``transitions[s, a, s2] = T(s2 | s, a)``.
    rewards : array [S, A, S]
        ``rewards[s, a, s2] = R(s2, a, s)`` (the report's argument order reversed; see module doc).
    initial : array [S]
        ``initial[s] = lambda(s)``, the initial state distribution.
    gamma : float in [0, 1]
        Discount rate (Definition 3.4). gamma = 1 is allowed; solvers for the infinite-horizon
        return then check that the policy reaches a terminal state (Definition 3.5 forbids
        T = infinity together with gamma = 1).
    terminal : bool array [S], optional
        Terminal states (value 0, rows of T ignored). Default: none.
    available : bool array [S, A], optional
        ``available[s, a]`` is True when a is in A(s). Default: every action everywhere.
    states, actions : sequences, optional
        Labels used in messages and printing (default 0..S-1 and 0..A-1).
    horizon : int, optional
        The episode length when the task also ends after a fixed number of steps (Example 3.1 ends
        after 10). Used by :func:`rl.finite_horizon_values` and by the Gymnasium environments;
        :func:`rl.policy_evaluation` solves the stationary Bellman equation (3.1), which ignores it.

    Raises
    ------
    ValueError
        For shape mismatches, negative probabilities, rows of T (over available actions of
        non-terminal states) or lambda not summing to 1, gamma outside [0, 1], non-terminal states
        without available actions.

    Examples
    --------
    A two-state chain: from state 0 one action moves to the terminal state 1 with reward 1.

    >>> T = np.zeros((2, 1, 2)); T[0, 0, 1] = 1.0
    >>> R = np.zeros((2, 1, 2)); R[0, 0, 1] = 1.0
    >>> mdp = TabularMDP(T, R, initial=[1.0, 0.0], gamma=1.0, terminal=[False, True])
    >>> mdp.n_states, mdp.n_actions, mdp.n_successors
    (2, 1, 1)
    >>> mdp.expected_rewards
    array([[1.],
           [0.]])
    >>> TabularMDP(T * 0.5, R, initial=[1.0, 0.0], gamma=1.0, terminal=[False, True])
    Traceback (most recent call last):
    ...
    ValueError: transitions: row T(.|s=0, a=0) sums to 0.5, not 1 (rows over available actions of non-terminal states must be probability distributions)
    """

    def __init__(
        self,
        transitions: Any,
        rewards: Any,
        initial: Any,
        gamma: float,
        terminal: Any = None,
        available: Any = None,
        states: Sequence[Any] | None = None,
        actions: Sequence[Any] | None = None,
        horizon: int | None = None,
    ) -> None:
        T = _as_float_array(transitions, "transitions")
        R = _as_float_array(rewards, "rewards")
        if T.ndim != 3 or T.shape[0] != T.shape[2]:
            raise ValueError(f"transitions must have shape [S, A, S], got {T.shape}")
        if R.shape != T.shape:
            raise ValueError(
                f"rewards must have the shape of transitions {T.shape} (rewards[s, a, s'] = "
                f"R(s', a, s)), got {R.shape}"
            )
        S, A, _ = T.shape
        if S == 0 or A == 0:
            raise ValueError("an MDP needs at least one state and one action")
        nz = T != 0
        K = max(int(nz.sum(axis=2).max()), 1)
        # Stable argsort of "is zero" puts the non-zero entries first, in increasing s'.
        order = np.argsort(~nz, axis=2, kind="stable")[:, :, :K]
        probs = np.take_along_axis(T, order, axis=2)
        rews = np.take_along_axis(R, order, axis=2)
        self._init(
            order, probs, rews, initial, gamma, terminal, available, states, actions, horizon
        )
        self._dense = (T.copy(), R.copy())

    @classmethod
    def from_successors(
        cls,
        next_states: Any,
        next_probs: Any,
        next_rewards: Any,
        initial: Any,
        gamma: float,
        terminal: Any = None,
        available: Any = None,
        states: Sequence[Any] | None = None,
        actions: Sequence[Any] | None = None,
        horizon: int | None = None,
    ) -> TabularMDP:
        """Build an MDP from the successor (sparse) form, arrays of shape [S, A, K].

        ``next_probs[s, a, k] = T(next_states[s, a, k] | s, a)`` and ``next_rewards[s, a, k] =
        R(next_states[s, a, k], a, s)``; a next state may appear more than once (probabilities
        add up). Validation is the same as for the dense form.

        >>> mdp = TabularMDP.from_successors(
        ...     next_states=[[[1, 0]], [[1, 1]]], next_probs=[[[0.9, 0.1]], [[1.0, 0.0]]],
        ...     next_rewards=[[[1.0, 0.0]], [[0.0, 0.0]]], initial=[1, 0], gamma=0.5,
        ...     terminal=[False, True])
        >>> mdp.transitions[0, 0]
        array([0.1, 0.9])
        """
        succ = np.asarray(next_states)
        if succ.ndim != 3:
            raise ValueError(f"next_states must have shape [S, A, K], got {succ.shape}")
        if not np.issubdtype(succ.dtype, np.integer):
            if not np.all(np.equal(np.mod(succ, 1), 0)):
                raise ValueError("next_states must hold integer state indices")
            succ = succ.astype(np.int64)
        probs = _as_float_array(next_probs, "next_probs")
        rews = _as_float_array(next_rewards, "next_rewards")
        for name, arr in (("next_probs", probs), ("next_rewards", rews)):
            if arr.shape != succ.shape:
                raise ValueError(f"{name} must have the shape of next_states {succ.shape}")
        S = succ.shape[0]
        if S == 0 or succ.shape[1] == 0 or succ.shape[2] == 0:
            raise ValueError("next_states must have S, A, K >= 1")
        if succ.min() < 0 or succ.max() >= S:
            raise ValueError(f"next_states must lie in [0, {S}), found {succ.min()}..{succ.max()}")
        mdp = cls.__new__(cls)
        mdp._init(succ, probs, rews, initial, gamma, terminal, available, states, actions, horizon)
        mdp._dense = None
        return mdp

    def _init(
        self, succ, probs, rews, initial, gamma, terminal, available, states, actions, horizon
    ):
        S, A, _ = succ.shape
        self.next_states = _frozen(np.ascontiguousarray(succ, dtype=np.int64))
        self.next_probs = _frozen(np.ascontiguousarray(probs, dtype=float))
        self.next_rewards = _frozen(np.ascontiguousarray(rews, dtype=float))
        self.n_states, self.n_actions, self.n_successors = S, A, succ.shape[2]

        try:
            gamma = float(gamma)
        except (TypeError, ValueError):
            raise ValueError(f"gamma must be a number in [0, 1], got {gamma!r}") from None
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1] (Definition 3.4), got {gamma}")
        self.gamma = gamma

        lam = _as_float_array(initial, "initial")
        if lam.shape != (S,):
            raise ValueError(f"initial must have shape ({S},), got {lam.shape}")
        if np.any(lam < 0):
            raise ValueError(f"initial has negative entries, e.g. lambda({int(np.argmin(lam))})")
        if abs(lam.sum() - 1.0) > _ATOL:
            raise ValueError(f"initial (lambda) sums to {lam.sum():g}, not 1")
        self.initial = _frozen(lam)

        self.terminal = (
            np.zeros(S, dtype=bool)
            if terminal is None
            else _as_bool_array(terminal, (S,), "terminal")
        )
        self.available = (
            np.ones((S, A), dtype=bool)
            if available is None
            else _as_bool_array(available, (S, A), "available")
        )
        self.terminal = _frozen(self.terminal)
        self.available = _frozen(self.available)
        stuck = ~self.terminal & ~self.available.any(axis=1)
        if stuck.any():
            raise ValueError(
                f"non-terminal states without any available action: {np.flatnonzero(stuck)[:10]}"
            )

        if np.any(self.next_probs < 0):
            s, a, _ = np.unravel_index(np.argmin(self.next_probs), self.next_probs.shape)
            raise ValueError(
                f"transitions has negative probabilities, e.g. in T(.|s={s}, a={a}) "
                f"(min {self.next_probs.min():g})"
            )
        sums = self.next_probs.sum(axis=2)
        check = self.available & ~self.terminal[:, None]
        bad = check & (np.abs(sums - 1.0) > _ATOL)
        if bad.any():
            s, a = map(int, np.argwhere(bad)[0])
            raise ValueError(
                f"transitions: row T(.|s={s}, a={a}) sums to {sums[s, a]:g}, not 1 (rows over "
                "available actions of non-terminal states must be probability distributions)"
            )

        self.states = list(range(S)) if states is None else list(states)
        self.actions = list(range(A)) if actions is None else list(actions)
        if len(self.states) != S:
            raise ValueError(f"states has {len(self.states)} labels for {S} states")
        if len(self.actions) != A:
            raise ValueError(f"actions has {len(self.actions)} labels for {A} actions")
        self.horizon = check_count(horizon, "horizon", 1, allow_none=True)

        # Derived once (the arrays above are read-only, so these stay right).
        # used_probs[s, a, k] = T(s'_k | s, a) where the row counts (non-terminal s, a in A(s)).
        self.used_probs = _frozen(np.where(check[:, :, None], self.next_probs, 0.0))
        # r[s, a] = sum_s' T(s'|s,a) R(s',a,s); zero where ignored.
        self.expected_rewards = _frozen((self.used_probs * self.next_rewards).sum(axis=2))
        succ_t = np.ascontiguousarray(self.next_states.transpose(1, 2, 0)).astype(np.intp)
        shared = bool(np.all(self.next_states == self.next_states[:, :1, :]))
        self.by_action = ActionMajor(
            successors=_frozen(succ_t),
            probs=_frozen(np.ascontiguousarray(self.used_probs.transpose(1, 2, 0))),
            rewards=_frozen(np.ascontiguousarray(self.expected_rewards.T)),
            shared=_frozen(np.ascontiguousarray(succ_t[0])) if shared else None,
        )
        self._probs_used = self.used_probs  # the old private name (tests/bench reads it)

    # ------------------------------------------------------------------ dense views (small MDPs)
    def _dense_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._dense is None:
            S, A, K = self.next_states.shape
            if S * A * S > _DENSE_LIMIT:
                raise ValueError(
                    f"this MDP has {S} states: a dense [S, A, S] array would hold {S * A * S:,} "
                    "numbers; use next_states / next_probs / next_rewards instead"
                )
            T = np.zeros((S, A, S))
            R = np.zeros((S, A, S))
            s_idx, a_idx, _ = np.indices((S, A, K))
            np.add.at(T, (s_idx, a_idx, self.next_states), self.next_probs)
            # Where one s' appears twice, keep the probability-weighted reward.
            np.add.at(R, (s_idx, a_idx, self.next_states), self.next_probs * self.next_rewards)
            R = np.divide(R, T, out=np.zeros_like(R), where=T > 0)
            self._dense = (T, R)
        return self._dense

    @property
    def transitions(self) -> np.ndarray:
        """Dense ``T[s, a, s'] = T(s'|s, a)`` (a copy)."""
        return self._dense_arrays()[0].copy()

    @property
    def rewards(self) -> np.ndarray:
        """Dense ``R[s, a, s'] = R(s', a, s)`` (a copy)."""
        return self._dense_arrays()[1].copy()

    @property
    def bandwidth(self) -> int:
        """max |s' - s| over transitions with positive probability (used by the banded solver)."""
        s = np.arange(self.n_states)[:, None, None]
        d = np.abs(self.next_states - s)
        return int(np.where(self.used_probs > 0, d, 0).max())

    def state_index(self, label: Any) -> int:
        """Index of the state with this label (e.g. ``(1, 1)`` in the treasure hunt)."""
        try:
            return self.states.index(label)
        except ValueError:
            raise ValueError(f"no state labelled {label!r}") from None

    def action_index(self, label: Any) -> int:
        """Index of the action with this label (e.g. ``"down"``)."""
        try:
            return self.actions.index(label)
        except ValueError:
            raise ValueError(f"no action labelled {label!r}") from None

    def with_gamma(self, gamma: float) -> TabularMDP:
        """A copy of this MDP with another discount rate."""
        new = TabularMDP.from_successors(
            self.next_states,
            self.next_probs,
            self.next_rewards,
            self.initial,
            gamma,
            self.terminal,
            self.available,
            self.states,
            self.actions,
            self.horizon,
        )
        new._dense = self._dense
        return new

    def __repr__(self) -> str:
        return (
            f"TabularMDP(S={self.n_states}, A={self.n_actions}, K={self.n_successors}, "
            f"gamma={self.gamma}, terminal={int(self.terminal.sum())}, horizon={self.horizon})"
        )


def check_policy(mdp: TabularMDP, policy: Any) -> np.ndarray:
    """Validate ``policy[s, a] = pi(a|s)`` (Definition 3.2) for ``mdp`` and return it as floats.

    Raises ValueError for a wrong shape, negative entries, mass on actions outside A(s), or rows of
    non-terminal states that do not sum to 1.
    """
    pi = _as_float_array(policy, "policy")
    if pi.shape != (mdp.n_states, mdp.n_actions):
        raise ValueError(
            f"policy must have shape ({mdp.n_states}, {mdp.n_actions}), got {pi.shape}"
        )
    if np.any(pi < 0):
        raise ValueError("policy has negative probabilities")
    off = ~mdp.available & (pi > 0)
    if off.any():
        s, a = map(int, np.argwhere(off)[0])
        raise ValueError(f"policy puts mass on action {mdp.actions[a]!r} outside A(s) at s={s}")
    sums = pi.sum(axis=1)
    bad = ~mdp.terminal & (np.abs(sums - 1.0) > 1e-8)
    if bad.any():
        s = int(np.flatnonzero(bad)[0])
        raise ValueError(f"policy row pi(.|s={s}) sums to {sums[s]:g}, not 1")
    return pi


def random_mdp(
    n_states: int,
    n_actions: int,
    gamma: float = 0.9,
    *,
    seed: int,
    n_terminal: int = 0,
    sparsity: float = 0.0,
    restricted_actions: bool = False,
) -> TabularMDP:
    """A random dense MDP for tests and exercises (rewards in [-1, 1], T from a Dirichlet).

    ``sparsity`` is the fraction of T entries set to zero (each row keeps at least one entry);
    ``n_terminal`` makes the last states terminal; ``restricted_actions`` removes actions at random
    (keeping at least one per state), giving state-dependent sets A(s).

    >>> mdp = random_mdp(5, 3, gamma=0.9, seed=0)
    >>> np.allclose(mdp.transitions.sum(axis=2), 1.0)
    True
    """
    rng = np.random.default_rng(seed)
    S, A = n_states, n_actions
    T = rng.dirichlet(np.ones(S), size=(S, A))
    if sparsity > 0:
        keep = rng.random((S, A, S)) >= sparsity
        keep[np.arange(S)[:, None], np.arange(A)[None, :], rng.integers(0, S, (S, A))] = True
        T = T * keep
        T /= T.sum(axis=2, keepdims=True)
    R = rng.uniform(-1.0, 1.0, size=(S, A, S))
    terminal = np.zeros(S, dtype=bool)
    if n_terminal:
        terminal[S - n_terminal :] = True
    available = None
    if restricted_actions:
        available = rng.random((S, A)) < 0.6
        available[np.arange(S), rng.integers(0, A, S)] = True
        T = T * available[:, :, None]
    initial = rng.dirichlet(np.ones(S))
    return TabularMDP(T, R, initial, gamma, terminal=terminal, available=available)
