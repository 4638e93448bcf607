"""Partially observable MDPs and the Bayes filter (report, Section 4.1, Definitions 4.1 and 4.2).

A POMDP (Definition 4.1) is the tuple (S, A, T, O, Z, R, lambda): an MDP whose state the agent does
not see; it receives an observation o in O drawn from the sensor model Z(o | s) of the state s it
has just reached. :class:`TabularPOMDP` is a :class:`rl.mdp.TabularMDP` (S, A, T, R, lambda, gamma)
plus the sensor model as an array::

    observation_model[s, o]    = Z(o | s)          the report's form (Definition 4.1)
    observation_model[a, s, o] = Z(o | s, a)       the action-dependent form: the probability of o
                                                   when action a has just led to state s

The report (Section 4.1) leaves out the action-dependent form ("we do not consider this
extension"); it is accepted here because the classic problems need it (Dec-Tiger's observations are
uninformative after a door is opened, :mod:`rl.dec_pomdp`). With a [S, O] model both forms agree.

Belief state and the Bayes filter (Definition 4.2)
--------------------------------------------------
The belief b_t(s) = P(S_t = s | o_1, ..., o_t, a_0, ..., a_{t-1}) is updated by the Bayes filter

    b_t(s) = eta Z(o_t | s) sum_{s'} T(s | a_{t-1}, s') b_{t-1}(s'),

where T(s | a, s') is the probability of moving from s' to s under a (the report's argument order;
``mdp.transitions[s', a, s]`` here) and eta normalises. b_0 = lambda. The report's history
h_t = (o_0, a_0, ..., o_t, a_{t-1}) also holds an observation o_0 of the initial state; b_0 = lambda
ignores it, so :func:`belief_trajectory` takes it as ``initial_observation`` and then starts from
b_0(s) = eta Z(o_0 | s) lambda(s) (see the errata of ``book/chapter4.py``).

An observation that has probability zero under the predicted belief (an impossible history) raises
ValueError; the filter never returns NaN.

Terminal states of the MDP are absorbing here (their rows of T are ignored by the MDP, which may
leave them empty): a belief that puts mass on a terminal state keeps it there.

>>> pomdp = noisy_treasure_hunt(accuracy=0.7)
>>> b = bayes_filter(pomdp, pomdp.mdp.initial, action="down", observation=(2, 1))
>>> # 0.2 x 0.1 : 0.8 x 0.7 for (1,2) : (2,1)
>>> np.round(b, 4)
array([0.    , 0.0345, 0.9655, 0.    ])
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rl._checks import check_count, check_probability, check_seed
from rl.mdp import TabularMDP
from rl.treasure_hunt import TREASURE_STATES, treasure_hunt

__all__ = [
    "TabularPOMDP",
    "bayes_filter",
    "belief_trajectory",
    "predict_belief",
    "condition_belief",
    "noisy_treasure_hunt",
    "random_pomdp",
    "sample_episode",
]

_ATOL = 1e-9


def _frozen(x: np.ndarray) -> np.ndarray:
    out = np.array(x, dtype=float)
    out.setflags(write=False)
    return out


class TabularPOMDP:
    """A finite POMDP (S, A, T, O, Z, R, lambda) (Definition 4.1): an MDP plus a sensor model.

    Parameters
    ----------
    mdp : TabularMDP
        S, A, T, R, lambda (and gamma, horizon, terminal states) of the hidden process.
    observation_model : array [S, O] or [A, S, O]
        ``[s, o] = Z(o | s)`` (Definition 4.1), or ``[a, s, o] = Z(o | s, a)``, the probability of
        observing o on arriving in s by action a. Every row must be a distribution over O.
    observations : sequence, optional
        Labels of the observations (default 0..O-1).

    Raises
    ------
    ValueError
        If the model has the wrong shape, negative entries or rows not summing to 1.

    >>> mdp = treasure_hunt()
    >>> TabularPOMDP(mdp, np.eye(4)).n_observations
    4
    >>> TabularPOMDP(mdp, np.ones((4, 3)))
    Traceback (most recent call last):
    ...
    ValueError: observation_model: row Z(.|s=0) sums to 3, not 1
    """

    def __init__(
        self, mdp: TabularMDP, observation_model: Any, observations: Sequence[Any] | None = None
    ) -> None:
        if not isinstance(mdp, TabularMDP):
            raise ValueError(f"mdp must be a TabularMDP, got {type(mdp).__name__}")
        try:
            Z = np.asarray(observation_model, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(f"observation_model must be an array of numbers ({err})") from None
        S, A = mdp.n_states, mdp.n_actions
        if Z.ndim == 2 and Z.shape[0] == S:
            self.action_dependent = False
            full = np.broadcast_to(Z, (A, *Z.shape))
        elif Z.ndim == 3 and Z.shape[:2] == (A, S):
            self.action_dependent = True
            full = Z
        else:
            raise ValueError(
                f"observation_model must have shape [S, O] = [{S}, O] (Z(o|s)) or "
                f"[A, S, O] = [{A}, {S}, O] (Z(o|s, a)), got {Z.shape}"
            )
        if full.shape[-1] == 0:
            raise ValueError("observation_model needs at least one observation")
        if not np.all(np.isfinite(full)):
            raise ValueError("observation_model contains NaN or infinite entries")
        if np.any(full < 0):
            raise ValueError("observation_model has negative probabilities")
        sums = full.sum(axis=-1)
        bad = np.abs(sums - 1.0) > _ATOL
        if bad.any():
            a, s = map(int, np.argwhere(bad)[0])
            where = f"s={s}, a={a}" if self.action_dependent else f"s={s}"
            raise ValueError(f"observation_model: row Z(.|{where}) sums to {sums[a, s]:g}, not 1")
        self.mdp = mdp
        self.observation_model = _frozen(Z)
        self._Z = _frozen(full)  # [A, S, O]
        self.n_states, self.n_actions, self.n_observations = S, A, full.shape[-1]
        self.observations = (
            list(range(self.n_observations)) if observations is None else list(observations)
        )
        if len(self.observations) != self.n_observations:
            raise ValueError(
                f"observations has {len(self.observations)} labels for {self.n_observations} "
                "observations"
            )

    def sensor(self, action: int | None = None) -> np.ndarray:
        """``Z[s, o]`` after ``action`` (any action for the report's action-free form)."""
        if action is None:
            if self.action_dependent:
                raise ValueError("this sensor model depends on the action: pass action=")
            action = 0
        return self._Z[action]

    def observation_index(self, label: Any) -> int:
        """Index of the observation with this label."""
        if isinstance(label, int | np.integer) and not isinstance(label, bool):
            if 0 <= int(label) < self.n_observations:
                return int(label)
            raise ValueError(f"observation index {label} outside [0, {self.n_observations})")
        try:
            return self.observations.index(label)
        except ValueError:
            raise ValueError(f"no observation labelled {label!r}") from None

    def __repr__(self) -> str:
        form = "Z(o|s,a)" if self.action_dependent else "Z(o|s)"
        return (
            f"TabularPOMDP(S={self.n_states}, A={self.n_actions}, O={self.n_observations}, {form})"
        )


def _action(pomdp: TabularPOMDP, action: Any) -> int:
    """An action index, from an index or a label."""
    if isinstance(action, int | np.integer) and not isinstance(action, bool):
        if 0 <= int(action) < pomdp.n_actions:
            return int(action)
        raise ValueError(f"action index {action} outside [0, {pomdp.n_actions})")
    return pomdp.mdp.action_index(action)


def _belief(pomdp: TabularPOMDP, belief: Any) -> np.ndarray:
    try:
        b = np.asarray(belief, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"belief must be an array of numbers ({err})") from None
    if b.shape != (pomdp.n_states,):
        raise ValueError(f"belief must have shape ({pomdp.n_states},), got {b.shape}")
    if not np.all(np.isfinite(b)) or np.any(b < 0) or abs(b.sum() - 1.0) > 1e-8:
        raise ValueError(f"belief must be a probability distribution over S (sum {b.sum():g})")
    return b


def predict_belief(pomdp: TabularPOMDP, belief: Any, action: Any) -> np.ndarray:
    """The prediction step sum_{s'} T(s | a, s') b(s'), before the observation.

    Terminal states keep their mass. Raises ValueError if the belief puts mass on a state where
    the action is not available.
    """
    b = _belief(pomdp, belief)
    a = _action(pomdp, action)
    mdp = pomdp.mdp
    live = ~mdp.terminal
    off = live & ~mdp.available[:, a] & (b > 0)
    if off.any():
        raise ValueError(
            f"action {mdp.actions[a]!r} is not available in state {mdp.states[int(np.argmax(off))]!r}"
            ", which the belief gives positive probability"
        )
    out = np.zeros(pomdp.n_states)
    weights = mdp.next_probs[:, a, :] * np.where(live, b, 0.0)[:, None]
    np.add.at(out, mdp.next_states[:, a, :], weights)
    out += np.where(live, 0.0, b)
    return out


def condition_belief(
    pomdp: TabularPOMDP, predicted: Any, observation: Any, action: Any = None
) -> np.ndarray:
    """The correction step eta Z(o | s) b(s) (Z(o | s, a) for action-dependent models).

    Raises ValueError when the observation has probability zero under ``predicted``.
    """
    b = _belief(pomdp, predicted)
    o = pomdp.observation_index(observation)
    a = None if action is None else _action(pomdp, action)
    if a is None and not pomdp.action_dependent:
        a = 0
    if a is None:
        raise ValueError("this sensor model depends on the action: pass action=")
    unnorm = pomdp._Z[a, :, o] * b
    total = unnorm.sum()
    if total <= 0.0:
        raise ValueError(
            f"observation {pomdp.observations[o]!r} has probability 0 under the current belief "
            "(an impossible history): the Bayes filter's normaliser eta = 1 / 0 is undefined"
        )
    return unnorm / total


def bayes_filter(pomdp: TabularPOMDP, belief: Any, action: Any, observation: Any) -> np.ndarray:
    """One step of the Bayes filter (Definition 4.2):
    b'(s) = eta Z(o | s) sum_{s'} T(s | a, s') b(s').

    ``action`` and ``observation`` are indices or labels. Raises ValueError for an observation of
    probability zero (never returns NaN).
    """
    return condition_belief(pomdp, predict_belief(pomdp, belief, action), observation, action)


def belief_trajectory(
    pomdp: TabularPOMDP,
    belief: Any,
    actions: Sequence[Any],
    observations: Sequence[Any],
    initial_observation: Any = None,
) -> np.ndarray:
    """b_0, b_1, ..., b_T for a history a_0, o_1, ..., a_{T-1}, o_T, as an array [T + 1, S].

    ``belief`` is b_0 (usually ``pomdp.mdp.initial``, b_0 = lambda). With ``initial_observation``
    o_0 (the report's h_t starts with o_0), b_0 is first conditioned on it:
    b_0(s) = eta Z(o_0 | s) lambda(s) (for action-dependent models with action 0's sensor).
    """
    if len(actions) != len(observations):
        raise ValueError(
            f"need one observation per action (o_t follows a_{{t-1}}): got {len(actions)} "
            f"actions and {len(observations)} observations"
        )
    b = _belief(pomdp, belief)
    if initial_observation is not None:
        b = condition_belief(pomdp, b, initial_observation, action=0)
    out = [b]
    for a, o in zip(actions, observations, strict=True):
        out.append(bayes_filter(pomdp, out[-1], a, o))
    return np.array(out)


def sample_episode(
    pomdp: TabularPOMDP, policy: Any, steps: int, seed: int
) -> tuple[list[int], list[int], list[int]]:
    """Sample states s_0..s_T, actions a_0..a_{T-1} and observations o_1..o_T.

    ``policy[s, a]`` is an MDP policy (an [S, A] array of probabilities; the sampler sees the
    state, the belief does not), or a callable ``t -> action`` (an index or a label). ``steps`` >= 0
    is T; the episode stops early at a terminal state. ``seed`` is a non-negative integer.
    """
    if not isinstance(pomdp, TabularPOMDP):
        raise ValueError(f"pomdp must be a TabularPOMDP, got {type(pomdp).__name__}")
    steps = check_count(steps, "steps", minimum=0)
    rng = np.random.default_rng(check_seed(seed))
    mdp = pomdp.mdp
    table = None
    if not callable(policy):
        try:
            table = np.asarray(policy, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"policy must be an [S, A] array of probabilities or a callable ({err})"
            ) from None
        if table.shape != (mdp.n_states, mdp.n_actions):
            raise ValueError(
                f"policy must have shape ({mdp.n_states}, {mdp.n_actions}), got {table.shape}"
            )
        live = ~mdp.terminal
        rows_ok = (
            np.isfinite(table).all(axis=1)
            & (table >= 0).all(axis=1)
            & (np.abs(table.sum(axis=1) - 1.0) <= 1e-8)
        )
        if not rows_ok[live].all():
            s_bad = int(np.flatnonzero(live & ~rows_ok)[0])
            raise ValueError(
                f"policy[{mdp.states[s_bad]!r}] must be a probability distribution over the actions"
            )
    s = int(rng.choice(mdp.n_states, p=mdp.initial))
    states, actions, obs = [s], [], []
    for t in range(steps):
        if mdp.terminal[s]:
            break
        if table is None:
            chosen = policy(t)
            try:
                a = _action(pomdp, chosen)
            except ValueError as err:
                raise ValueError(f"policy({t}) returned {chosen!r}: {err}") from None
        else:
            a = int(rng.choice(mdp.n_actions, p=table[s]))
        if not mdp.available[s, a]:
            raise ValueError(
                f"step {t}: action {mdp.actions[a]!r} is not available in state {mdp.states[s]!r}"
            )
        s = int(mdp.next_states[s, a, rng.choice(mdp.n_successors, p=mdp.next_probs[s, a])])
        o = int(rng.choice(pomdp.n_observations, p=pomdp._Z[a, s]))
        states.append(s)
        actions.append(a)
        obs.append(o)
    return states, actions, obs


def noisy_treasure_hunt(accuracy: float = 0.8, slip: float = 0.2) -> TabularPOMDP:
    """The drunk treasure hunter (Example 3.1) with a noisy sensor: he reads his cell correctly
    with probability ``accuracy`` and otherwise one of the other three cells, uniformly.

    Observations are labelled by the cells (1,1), (1,2), (2,1), (2,2); Z(o | s) does not depend on
    the action (the report's form). The MDP is ``rl.treasure_hunt(slip)`` with fixed actions.

    >>> pomdp = noisy_treasure_hunt(0.8)
    >>> pomdp.sensor()[0]
    array([0.8       , 0.06666667, 0.06666667, 0.06666667])
    """
    accuracy = check_probability(accuracy, "accuracy")
    mdp = treasure_hunt(slip=check_probability(slip, "slip"))
    Z = np.full((4, 4), (1.0 - accuracy) / 3.0)
    np.fill_diagonal(Z, accuracy)
    return TabularPOMDP(mdp, Z, observations=list(TREASURE_STATES))


def random_pomdp(
    n_states: int, n_actions: int, n_observations: int, *, seed: int, action_dependent: bool = False
) -> TabularPOMDP:
    """A random POMDP for tests (random_mdp's dynamics, Dirichlet sensor rows with some zeros)."""
    from rl.mdp import random_mdp

    rng = np.random.default_rng(seed)
    mdp = random_mdp(n_states, n_actions, seed=seed, sparsity=0.3)
    shape = (n_actions, n_states) if action_dependent else (n_states,)
    Z = rng.dirichlet(np.ones(n_observations), size=shape)
    Z = Z * (rng.random(Z.shape) > 0.25)
    Z[..., 0] += 1e-3 * (Z.sum(-1) == 0)
    Z /= Z.sum(-1, keepdims=True)
    return TabularPOMDP(mdp, Z)
