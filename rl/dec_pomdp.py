"""Dec-POMDPs solved exactly where they are small (report, Section 4.2, Definition 4.3).

A Dec-POMDP (Definition 4.3) is the tuple (V, S, A, T, O, Z, R, lambda): n agents V = {1..n}, a
global state space S, joint actions A = A_1 x ... x A_n, a joint transition function T(s' | s, a),
joint observations O = O_1 x ... x O_n with a joint sensor model Z(o | s), one reward R(s', a, s)
shared by every agent, and the initial distribution lambda. Agent i sees only its own o_i.

Storage
-------
:class:`DecPOMDP` keeps the hidden process as a :class:`rl.mdp.TabularMDP` over *joint* actions
(joint action index = ``np.ravel_multi_index((a_1, ..., a_n), action_counts)``, agent 1 most
significant) and the sensor model as::

    observation_model[s, o]    = Z(o | s)        Definition 4.3's form
    observation_model[a, s, o] = Z(o | s, a)     the action-dependent form (needed by Dec-Tiger)

with joint observation o = ``np.ravel_multi_index((o_1, ..., o_n), observation_counts)``.

Policies
--------
Over a finite horizon h an agent's deterministic policy maps its own observation history
(o_{i,1}, ..., o_{i,t}) to an action (its own past actions follow from the policy, so they need not
be remembered). It is stored as an *observation-history table*: a list ``rules`` of h integer
arrays, ``rules[t][k]`` = the action after the history whose base-|O_i| digits are k (o_{i,1} most
significant; ``rules[0]`` has one entry). This is the same object as a *policy tree* (the root is
``rules[0][0]``; the child of node k at depth t along o is node k |O_i| + o at depth t + 1);
:func:`policy_tree_lines` prints it as one. A joint policy is a tuple of n such tables.

The value of a joint policy pi over horizon h is E[sum_{t<h} gamma^t R(S_{t+1}, A_t, S_t)]
(:func:`evaluate_joint_policy`: exact, forward over every joint history). Observations o_1 .. o_{h-1}
matter; the first action is taken before any observation (the usual convention of Dec-Tiger's
published values; Definition 4.2's o_0 is not used).

Exact solvers
-------------
* :func:`brute_force_optimum` (two agents): every pair of policy trees, evaluated by the backward
  recursion V(q_1, q_2, s) = r(s, a) + gamma sum_{s', o} T(s'|s,a) Z(o|s',a) V(q_1/o_1, q_2/o_2, s');
  |A_i|^((|O_i|^h - 1) / (|O_i| - 1)) trees per agent (Dec-Tiger h = 3: 2187, 4.8 million pairs).
* :func:`maa_star` (two agents): multi-agent A* (Szer, Charpillet and Zilberstein 2005), searching
  partial joint policies stage by stage. A node fixes the decision rules of stages 0..t-1; its
  value is the exact reward of those stages plus an upper bound on the rest, the value of the
  centralised POMDP in which the agents share every observation (Q_POMDP), at each joint history's
  joint belief. Nodes are expanded lazily, best child first (incremental expansion), and the last
  stage is solved exactly as a collaborative Bayesian game (max over one agent's rule of the sum
  of the other's best responses), so the 3^8 x 3^8 last-stage children of Dec-Tiger h = 4 are
  never listed. Observation histories are clustered losslessly into types (Oliehoek, Whiteson and
  Spaan 2009: histories that induce the same distribution over the state and the other agent's
  histories), and decision rules range over types. The first complete policy popped is optimal.
  The search is exact; its cost grows doubly exponentially with h, as it must (finite-horizon
  Dec-POMDPs are NEXP-complete). Dec-Tiger: h = 4 in well under a second, h = 5 in about 15 s.

:func:`dec_tiger` builds the classic problem with the rewards of the MADP toolbox's
``problems/dectiger.dpomdp`` (listening accuracy 0.85). Its optimal values for h = 2, 3, 4, 5
are -4, 5.1908, 4.8028 and 7.0265 (published: -4, 5.19, 4.80, 7.03; Szer et al. 2005, Oliehoek
et al. 2008).

>>> tiger = dec_tiger()
>>> value, policy = maa_star(tiger, horizon=2)
>>> round(value, 4), policy_tree_lines(tiger, policy[0], agent=0)[0]
(-4.0, 't=0: listen')
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from rl._checks import check_count, check_probability
from rl.mdp import TabularMDP

__all__ = [
    "DecPOMDP",
    "dec_tiger",
    "random_dec_pomdp",
    "evaluate_joint_policy",
    "brute_force_optimum",
    "maa_star",
    "centralised_pomdp_value",
    "policy_tree_lines",
    "joint_policy_from_function",
    "SearchStats",
]

Rules = list[np.ndarray]  # one agent's observation-history table
JointPolicy = tuple[Rules, ...]

_DENSE_LIMIT = 20_000_000


def _log_history_count(O: int, h: int) -> float:
    """log of sum_{t<h} O^t, an agent's observation histories over h stages (no big integers)."""
    if O == 1:
        return math.log(h)
    # sum = (O^h - 1) / (O - 1); log(O^h - 1) = h log O + log1p(-O^-h)
    return h * math.log(O) + math.log1p(-math.exp(-h * math.log(O))) - math.log(O - 1)


def _about(log_n: float) -> str:
    """A count given by its logarithm, for messages: exact below 10^15, else 10^k."""
    if log_n < math.log(1e15):
        return f"{round(math.exp(log_n)):,}"
    if not math.isfinite(log_n):
        return "more than 10^300"
    return f"about 10^{log_n / math.log(10):.0f}"


class DecPOMDP:
    """A finite Dec-POMDP (V, S, A, T, O, Z, R, lambda) (Definition 4.3).

    Parameters
    ----------
    mdp : TabularMDP
        The hidden process over joint actions: ``mdp.n_actions == prod(action_counts)``; its
        rewards are the shared reward R, its gamma the discount. It must have no terminal states
        (finite-horizon problems reset instead, as Dec-Tiger does).
    observation_model : array [S, O] or [A, S, O]
        Z(o | s) or Z(o | s, a) over joint observations o (module docstring).
    action_counts, observation_counts : sequences of ints
        |A_i| and |O_i| for each agent (the same length n >= 1).
    action_labels, observation_labels : per-agent lists of labels, optional.

    >>> tiger = dec_tiger()
    >>> tiger.n_agents, tiger.action_counts, tiger.observation_counts
    (2, (3, 3), (2, 2))
    >>> tiger.joint_action(("listen", "listen"))
    0
    """

    def __init__(
        self,
        mdp: TabularMDP,
        observation_model: Any,
        action_counts: Sequence[int],
        observation_counts: Sequence[int],
        action_labels: Sequence[Sequence[Any]] | None = None,
        observation_labels: Sequence[Sequence[Any]] | None = None,
    ) -> None:
        if not isinstance(mdp, TabularMDP):
            raise ValueError(f"mdp must be a TabularMDP over joint actions, got {type(mdp)}")
        self.action_counts = tuple(check_count(c, "action_counts[i]") for c in action_counts)
        self.observation_counts = tuple(
            check_count(c, "observation_counts[i]") for c in observation_counts
        )
        if len(self.action_counts) == 0 or len(self.action_counts) != len(self.observation_counts):
            raise ValueError(
                "action_counts and observation_counts need one entry per agent (n >= 1), got "
                f"{len(self.action_counts)} and {len(self.observation_counts)}"
            )
        self.n_agents = len(self.action_counts)
        JA, JO = int(np.prod(self.action_counts)), int(np.prod(self.observation_counts))
        if mdp.n_actions != JA:
            raise ValueError(
                f"mdp has {mdp.n_actions} actions but the agents' joint actions number "
                f"prod{self.action_counts} = {JA}"
            )
        if mdp.terminal.any():
            raise ValueError("a DecPOMDP's mdp must not have terminal states (reset instead)")
        S = mdp.n_states
        if S * JA * S * JO > _DENSE_LIMIT:
            raise ValueError(f"S^2 |A| |O| = {S * JA * S * JO:,} is too large for exact solvers")
        Z = np.asarray(observation_model, dtype=float)
        if Z.shape == (S, JO):
            Z = np.broadcast_to(Z, (JA, S, JO))
            self.action_dependent = False
        elif Z.shape == (JA, S, JO):
            self.action_dependent = True
        else:
            raise ValueError(
                f"observation_model must have shape [S, O] = [{S}, {JO}] or [A, S, O] = "
                f"[{JA}, {S}, {JO}] over joint actions and observations, got {Z.shape}"
            )
        if not np.all(np.isfinite(Z)) or np.any(Z < 0):
            raise ValueError("observation_model must hold finite non-negative probabilities")
        sums = Z.sum(axis=-1)
        if np.any(np.abs(sums - 1.0) > 1e-9):
            a, s = map(int, np.argwhere(np.abs(sums - 1.0) > 1e-9)[0])
            raise ValueError(f"observation_model: row Z(.|s={s}, a={a}) sums to {sums[a, s]:g}")
        self.mdp = mdp
        self.n_states, self.n_joint_actions, self.n_joint_observations = S, JA, JO
        self.gamma = mdp.gamma
        self.observation_model = np.array(Z)
        self.observation_model.setflags(write=False)
        T = mdp.transitions  # [S, JA, S']
        # P[s, a, s', o] = T(s' | s, a) Z(o | s', a)
        self.dynamics = np.einsum("sat,ato->sato", T, self.observation_model)
        self.dynamics.setflags(write=False)
        self.rewards = mdp.expected_rewards  # r[s, a] = sum_s' T R
        self.action_labels = [
            list(range(c)) if action_labels is None else list(action_labels[i])
            for i, c in enumerate(self.action_counts)
        ]
        self.observation_labels = [
            list(range(c)) if observation_labels is None else list(observation_labels[i])
            for i, c in enumerate(self.observation_counts)
        ]
        for kind, labels, counts in (
            ("action", self.action_labels, self.action_counts),
            ("observation", self.observation_labels, self.observation_counts),
        ):
            for i, (lab, c) in enumerate(zip(labels, counts, strict=True)):
                if len(lab) != c:
                    raise ValueError(f"agent {i} has {len(lab)} {kind} labels for {c} {kind}s")

    def joint_action(self, actions: Sequence[Any]) -> int:
        """The joint action index of per-agent actions (indices or labels)."""
        if len(actions) != self.n_agents:
            raise ValueError(f"need one action per agent ({self.n_agents}), got {len(actions)}")
        idx = []
        for i, a in enumerate(actions):
            if isinstance(a, bool | np.bool_):  # True == 1, but not an action
                raise ValueError(f"agent {i}: an action is an index or a label, got {a!r}")
            if isinstance(a, int | np.integer) and 0 <= int(a) < self.action_counts[i]:
                idx.append(int(a))
            elif isinstance(a, str) and a in self.action_labels[i]:
                idx.append(self.action_labels[i].index(a))
            else:
                raise ValueError(f"agent {i} has no action {a!r}")
        return int(np.ravel_multi_index(idx, self.action_counts))

    def __repr__(self) -> str:
        return (
            f"DecPOMDP(n={self.n_agents}, S={self.n_states}, A={self.action_counts}, "
            f"O={self.observation_counts}, gamma={self.gamma})"
        )


# ------------------------------------------------------------------------------------ problems
TIGER_ACTIONS = ["listen", "open-left", "open-right"]
TIGER_OBSERVATIONS = ["hear-left", "hear-right"]


def dec_tiger(accuracy: float = 0.85) -> DecPOMDP:
    """Dec-Tiger (Nair et al. 2003) as in the MADP toolbox's ``problems/dectiger.dpomdp``.

    States tiger-left, tiger-right (uniform start). Actions listen, open-left, open-right; each
    agent hears the tiger's side correctly with probability ``accuracy`` when both listen (the
    joint observation's two parts independent), and hears either side with probability 1/2
    otherwise; any joint action but (listen, listen) resets the tiger uniformly. Rewards R(s, a):
    both listen -2; both open the tiger's door -50; both open the other door +20; they open
    different doors -100; one opens the tiger's door while the other listens -101; one opens the
    other door while the other listens +9. gamma = 1.
    """
    accuracy = check_probability(accuracy, "accuracy")
    L, OL, OR = 0, 1, 2
    S, A = 2, 3
    T = np.full((S, A * A, S), 0.5)
    T[:, L * A + L] = np.eye(2)
    hear = np.array([[accuracy, 1 - accuracy], [1 - accuracy, accuracy]])  # [s, o_i]
    Z = np.full((A * A, S, 4), 0.25)
    Z[L * A + L] = np.einsum("so,sp->sop", hear, hear).reshape(S, 4)
    r = np.zeros((S, A, A))  # r[s, a1, a2], s = 0 tiger-left
    for s, tiger_door, other_door in ((0, OL, OR), (1, OR, OL)):
        r[s, L, L] = -2
        r[s, tiger_door, tiger_door] = -50
        r[s, other_door, other_door] = 20
        r[s, OL, OR] = r[s, OR, OL] = -100
        r[s, tiger_door, L] = r[s, L, tiger_door] = -101
        r[s, other_door, L] = r[s, L, other_door] = 9
    R = np.broadcast_to(r.reshape(S, A * A, 1), (S, A * A, S))
    mdp = TabularMDP(
        T, R, [0.5, 0.5], gamma=1.0, states=["tiger-left", "tiger-right"],
        actions=[f"{a}/{b}" for a in TIGER_ACTIONS for b in TIGER_ACTIONS],
    )  # fmt: skip
    return DecPOMDP(mdp, Z, (3, 3), (2, 2), [TIGER_ACTIONS] * 2, [TIGER_OBSERVATIONS] * 2)


def random_dec_pomdp(
    n_states: int,
    action_counts: Sequence[int],
    observation_counts: Sequence[int],
    *,
    seed: int,
    gamma: float = 1.0,
) -> DecPOMDP:
    """A random Dec-POMDP for tests: Dirichlet T and Z(o | s, a), rewards in [-1, 1]."""
    rng = np.random.default_rng(seed)
    JA, JO = int(np.prod(action_counts)), int(np.prod(observation_counts))
    T = rng.dirichlet(np.ones(n_states), size=(n_states, JA))
    Z = rng.dirichlet(np.ones(JO) * 0.7, size=(JA, n_states))
    R = rng.uniform(-1, 1, size=(n_states, JA, 1)) * np.ones((1, 1, n_states))
    mdp = TabularMDP(T, R, rng.dirichlet(np.ones(n_states)), gamma)
    return DecPOMDP(mdp, Z, action_counts, observation_counts)


# --------------------------------------------------------------------------------- evaluation
def _check_rules(dec: DecPOMDP, policy: Sequence[Rules], horizon: int) -> list[list[np.ndarray]]:
    if len(policy) != dec.n_agents:
        raise ValueError(f"a joint policy needs one table per agent ({dec.n_agents})")
    out = []
    for i, rules in enumerate(policy):
        if len(rules) < horizon:
            raise ValueError(f"agent {i}'s policy has {len(rules)} stages, horizon is {horizon}")
        checked = []
        for t in range(horizon):
            r = np.asarray(rules[t])
            n_hist = dec.observation_counts[i] ** t
            if r.shape != (n_hist,) or not np.issubdtype(r.dtype, np.integer):
                raise ValueError(
                    f"agent {i}, stage {t}: need {n_hist} integer actions (one per observation "
                    f"history), got shape {r.shape} dtype {r.dtype}"
                )
            if r.min() < 0 or r.max() >= dec.action_counts[i]:
                raise ValueError(
                    f"agent {i}, stage {t}: actions outside [0, {dec.action_counts[i]})"
                )
            checked.append(r)
        out.append(checked)
    return out


def evaluate_joint_policy(
    dec: DecPOMDP, policy: Sequence[Rules], horizon: int, max_entries: int = _DENSE_LIMIT
) -> float:
    """E[sum_{t<h} gamma^t R_t] of a deterministic joint policy (exact, any number of agents).

    Keeps alpha_t[s, theta_1, ..., theta_n] = P(S_t = s, observation histories theta) and adds
    gamma^t sum alpha_t(s, theta) r(s, pi(theta)) stage by stage. Its largest array, the last
    transition P(s', o | s, pi(theta)) over every joint history, has S^2 prod_i |O_i|^(h-1)
    entries; a horizon needing more than ``max_entries`` is refused before any work.
    """
    horizon = check_count(horizon, "horizon")
    max_entries = check_count(max_entries, "max_entries")
    S, logO = dec.n_states, sum(math.log(o) for o in dec.observation_counts)
    log_size = math.log(S) * (2 if horizon > 1 else 1) + (horizon - 1) * logO
    if log_size > math.log(max_entries):
        raise ValueError(
            f"evaluating horizon {horizon} needs {_about(log_size)} entries over the joint "
            f"observation histories (S^2 prod |O_i|^(h-1); max_entries = {max_entries:,})"
        )
    rules = _check_rules(dec, policy, horizon)
    n, S = dec.n_agents, dec.n_states
    alpha = dec.mdp.initial.reshape((S,) + (1,) * n)
    value = 0.0
    for t in range(horizon):
        grids = np.meshgrid(*[rules[i][t] for i in range(n)], indexing="ij")
        ja = np.ravel_multi_index(grids, dec.action_counts)  # [H_1, ..., H_n]
        value += dec.gamma**t * float((alpha * dec.rewards[:, ja]).sum())
        if t == horizon - 1:
            break
        P = dec.dynamics[:, ja]  # [S, H..., S', JO]
        P = P.reshape(P.shape[:-1] + dec.observation_counts)  # [S, H..., S', O_1..O_n]
        nxt = np.einsum(alpha, [0, *range(1, n + 1)], P, [0, *range(1, 2 * n + 2)],
                        [n + 1, *range(1, n + 1), *range(n + 2, 2 * n + 2)])  # fmt: skip
        # [S', H_1..H_n, O_1..O_n] -> [S', H_1 O_1, ..., H_n O_n] (history digits, o last)
        order = [0] + [k for i in range(n) for k in (1 + i, n + 1 + i)]
        H = nxt.shape[1 : n + 1]
        alpha = nxt.transpose(order).reshape(
            (S,) + tuple(h * o for h, o in zip(H, dec.observation_counts, strict=True))
        )
    return value


def _check_table_sizes(dec: DecPOMDP, horizon: int, max_entries: Any) -> None:
    """Refuse, before any work, a horizon whose observation-history tables (sum_{t<h} |O_i|^t
    entries for agent i) exceed ``max_entries``."""
    max_entries = check_count(max_entries, "max_entries")
    for i, O in enumerate(dec.observation_counts):
        log_n = _log_history_count(O, horizon)
        if log_n > math.log(max_entries):
            raise ValueError(
                f"horizon {horizon}: agent {i}'s policy table has {_about(log_n)} observation "
                f"histories (max_entries = {max_entries:,})"
            )


def joint_policy_from_function(
    dec: DecPOMDP, agent_policy, horizon: int, max_entries: int = _DENSE_LIMIT
) -> JointPolicy:
    """Tables from a function ``agent_policy(i, history: tuple of observation indices) -> action``.

    Agent i's table has sum_{t<h} |O_i|^t entries, one call each; a horizon giving any agent more
    than ``max_entries`` is refused before the first call. Each returned action must be an integer
    index in [0, |A_i|).
    """
    horizon = check_count(horizon, "horizon")
    _check_table_sizes(dec, horizon, max_entries)
    out = []
    for i in range(dec.n_agents):
        O, A = dec.observation_counts[i], dec.action_counts[i]
        rules = []
        for t in range(horizon):
            row = []
            for h in itertools.product(range(O), repeat=t):
                a = agent_policy(i, h)
                if isinstance(a, bool | np.bool_) or not (
                    isinstance(a, int | np.integer) and 0 <= a < A
                ):
                    raise ValueError(
                        f"agent_policy({i}, {h}) returned {a!r}: need an action index in [0, {A})"
                    )
                row.append(int(a))
            rules.append(np.array(row, dtype=np.int64))
        out.append(rules)
    return tuple(out)


def policy_tree_lines(dec: DecPOMDP, rules: Rules, agent: int) -> list[str]:
    """One agent's table as text, one line per stage: ``t=1: hear-left -> listen, ...``."""
    acts, obs = dec.action_labels[agent], dec.observation_labels[agent]
    lines = []
    for t, r in enumerate(rules):
        if t == 0:
            lines.append(f"t=0: {acts[int(r[0])]}")
            continue
        items = []
        for k, h in enumerate(itertools.product(range(len(obs)), repeat=t)):
            items.append(f"{','.join(str(obs[o]) for o in h)} -> {acts[int(r[k])]}")
        lines.append(f"t={t}: " + "; ".join(items))
    return lines


# ------------------------------------------------------------------------------- brute force
def _two_agents(dec: DecPOMDP, who: str) -> None:
    if dec.n_agents != 2:
        raise ValueError(f"{who} is implemented for two agents, this Dec-POMDP has {dec.n_agents}")


def _log_tree_count(A: int, O: int, h: int) -> float:
    """log of A^(sum_{t<h} O^t), the number of policy trees, without forming the integer."""
    log_hist = _log_history_count(O, h)
    if A == 1:
        return 0.0
    return math.inf if log_hist > 700 else math.log(A) * math.exp(log_hist)


def brute_force_optimum(
    dec: DecPOMDP, horizon: int, max_pairs: int = 5_000_000
) -> tuple[float, JointPolicy]:
    """The optimal joint policy by evaluating every pair of policy trees (two agents).

    Raises ValueError when there are more than ``max_pairs`` pairs (Dec-Tiger h = 4 would need
    3^15 trees per agent: use :func:`maa_star`). The count is compared in logarithms, so a long
    horizon is refused at once (Dec-Tiger h = 30 has 3^(2^30 - 1) trees per agent).
    """
    _two_agents(dec, "brute_force_optimum")
    horizon = check_count(horizon, "horizon")
    max_pairs = check_count(max_pairs, "max_pairs")
    (A1, A2), (O1, O2) = dec.action_counts, dec.observation_counts
    log_pairs = _log_tree_count(A1, O1, horizon) + _log_tree_count(A2, O2, horizon)
    over = log_pairs > math.log(max_pairs) + 1.0
    if not over and log_pairs > math.log(max_pairs) - 1.0:  # near the limit: the exact integers
        n1, n2 = (sum(o**t for t in range(horizon)) for o in (O1, O2))
        over = A1**n1 * A2**n2 > max_pairs
    if over:
        raise ValueError(
            f"horizon {horizon} has {_about(log_pairs)} pairs of policy trees "
            f"(max_pairs = {max_pairs:,})"
        )
    S = dec.n_states
    P = dec.dynamics.reshape(S, A1, A2, S, O1, O2)
    r = dec.rewards.reshape(S, A1, A2)
    # trees[k] = (action [N], children [N, O] into trees[k-1]); k steps to go
    trees1 = [(np.arange(A1), np.zeros((A1, 0), dtype=np.int64))]
    trees2 = [(np.arange(A2), np.zeros((A2, 0), dtype=np.int64))]
    V = np.transpose(r, (1, 2, 0))  # [N1, N2, S] for one step to go
    for _ in range(1, horizon):
        new = []
        for A, O, trees in ((A1, O1, trees1), (A2, O2, trees2)):
            N = len(trees[-1][0])
            combos = np.array(list(itertools.product(range(A), *[range(N)] * O)), dtype=np.int64)
            new.append((combos[:, 0], combos[:, 1:]))
        (a, c), (b, d) = new
        trees1.append(new[0])
        trees2.append(new[1])
        # W[a, b, s, o1, o2, i, j] = sum_s' P[s, a, b, s', o1, o2] V[i, j, s']
        W = np.einsum("sabtuv,ijt->absuvij", P, V)
        Vn = np.empty((len(a), len(b), S))
        for s in range(S):
            acc = r[s][a[:, None], b[None, :]].copy()
            for o1 in range(O1):
                for o2 in range(O2):
                    acc += dec.gamma * W[a[:, None], b[None, :], s, o1, o2, c[:, o1][:, None],
                                         d[:, o2][None, :]]  # fmt: skip
            Vn[:, :, s] = acc
        V = Vn
    values = V @ dec.mdp.initial
    i, j = np.unravel_index(int(np.argmax(values)), values.shape)
    return float(values[i, j]), (_tree_to_rules(trees1, i, O1), _tree_to_rules(trees2, j, O2))


def _tree_to_rules(trees, root: int, O: int) -> Rules:
    h = len(trees)
    rules: Rules = []
    nodes = np.array([root])
    for k in range(h - 1, -1, -1):
        act, children = trees[k]
        rules.append(act[nodes].astype(np.int64))
        if k > 0:
            nodes = children[nodes].reshape(-1)  # history digits: parent then o
    return rules


# ------------------------------------------------------------------------------------ MAA*
def centralised_pomdp_value(dec: DecPOMDP, beliefs: np.ndarray, steps: int, memo=None):
    """Q_POMDP: the optimal value of the centralised POMDP (every agent sees the joint
    observation) over ``steps`` stages, for unnormalised beliefs ``[B, S]`` (mass times belief;
    the value is positively homogeneous). An upper bound on any Dec-POMDP policy's value.

    V_k(b) = max_a [ b . r(., a) + gamma sum_o ||b T_a Z_o|| V_{k-1}(b T_a Z_o / ||b T_a Z_o||) ],
    V_0 = 0, memoised on (k, b rounded to 12 digits). The recursion runs on an explicit stack, so
    any ``steps`` >= 0 works without Python's recursion limit (the cost is the number of distinct
    beliefs reached).
    """
    steps = check_count(steps, "steps", minimum=0)
    beliefs = np.atleast_2d(np.asarray(beliefs, dtype=float))
    if beliefs.ndim != 2 or beliefs.shape[1] != dec.n_states:
        raise ValueError(f"beliefs must have shape [B, {dec.n_states}], got {beliefs.shape}")
    if not (np.isfinite(beliefs).all() and (beliefs >= 0).all()):
        raise ValueError("beliefs must be finite and non-negative (mass times a belief)")
    memo = {} if memo is None else memo
    out = np.zeros(len(beliefs))
    if steps == 0:
        return out
    for k, beta in enumerate(beliefs):
        mass = beta.sum()
        if mass <= 0:
            continue
        b = beta / mass
        out[k] = mass * _q_pomdp(dec, b, steps, memo)
    return out


def _children(dec: DecPOMDP, b: np.ndarray, steps: int):
    """The successors of normalised belief ``b`` with ``steps`` to go: [A, O] masses and keys."""
    nxt = np.einsum("s,sato->aot", b, dec.dynamics).reshape(-1, dec.n_states)  # [A O, S']
    mass = nxt.sum(axis=1)
    kids = []
    for beta, m in zip(nxt, mass, strict=True):
        if m <= 0:
            kids.append(None)
        else:
            nb = beta / m
            kids.append(((steps - 1, tuple(np.round(nb, 12))), nb))
    return mass, kids


def _q_pomdp(dec: DecPOMDP, b: np.ndarray, steps: int, memo: dict) -> float:
    """V_steps(b) for a normalised belief (see :func:`centralised_pomdp_value`), depth first on an
    explicit stack: a belief is valued once all its successors are in ``memo``."""
    root = (steps, tuple(np.round(b, 12)))
    stack = [(root, b)]
    n_actions = dec.dynamics.shape[1]
    while stack:
        key, belief = stack[-1]
        if key in memo:
            stack.pop()
            continue
        k = key[0]
        mass, kids = _children(dec, belief, k)
        if k > 1:
            todo = [kid for kid in kids if kid is not None and kid[0] not in memo]
            if todo:
                stack.extend(todo)
                continue
        future = np.zeros(len(kids))
        if k > 1:
            for n, kid in enumerate(kids):
                if kid is not None:
                    future[n] = mass[n] * memo[kid[0]]
        future = future.reshape(n_actions, -1)
        memo[key] = float(np.max(belief @ dec.rewards + dec.gamma * future.sum(axis=1)))
        stack.pop()
    return memo[root]


class SearchStats:
    """Counters of one :func:`maa_star` run."""

    def __init__(self) -> None:
        self.expanded = 0  # nodes whose children were scored
        self.generated = 0  # children materialised
        self.last_stage_solves = 0

    def __repr__(self) -> str:
        return (
            f"SearchStats(expanded={self.expanded}, generated={self.generated}, "
            f"last_stage_solves={self.last_stage_solves})"
        )


_RULE_CACHE: dict[tuple[int, int], np.ndarray] = {}


def _all_rules(A: int, n_hist: int) -> np.ndarray:
    """Every decision rule: [A^n_hist, n_hist] actions (row index = base-A digits)."""
    key = (A, n_hist)
    if key not in _RULE_CACHE:
        _RULE_CACHE[key] = np.array(list(itertools.product(range(A), repeat=n_hist)), np.int64)
    return _RULE_CACHE[key]


def _merge_types(alpha: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Merge one agent's types that induce the same P(s, other's type | own type).

    Returns the merged alpha and each old type's new index. Types of probability zero join the
    first cluster (their action cannot matter).
    """
    moved = np.moveaxis(alpha, axis, 0)
    flat = moved.reshape(len(moved), -1)
    mass = flat.sum(axis=1)
    pos = mass > 0
    labels = np.zeros(len(moved), dtype=np.int64)
    n = 1
    if pos.any():
        keys = np.round(flat[pos] / mass[pos, None], 10)
        _, inv = np.unique(keys, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        labels[pos] = inv
        labels[~pos] = inv[0]
        n = int(inv.max()) + 1
    merged = np.zeros((n,) + moved.shape[1:])
    np.add.at(merged, labels, moved)
    return np.moveaxis(merged, 0, axis), labels


def _cluster_types(alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lossless clustering of both agents' types (Oliehoek, Whiteson and Spaan 2009): two
    histories of agent i with the same P(s, theta_j | theta_i) are probabilistically equivalent,
    now and after every continuation, so an optimal policy may treat them alike."""
    lab1 = np.arange(alpha.shape[1])
    lab2 = np.arange(alpha.shape[2])
    while True:
        before = alpha.shape
        alpha, l1 = _merge_types(alpha, 1)
        lab1 = l1[lab1]
        alpha, l2 = _merge_types(alpha, 2)
        lab2 = l2[lab2]
        if alpha.shape == before:
            return alpha, lab1, lab2


def maa_star(
    dec: DecPOMDP,
    horizon: int,
    max_children: int = 2_000_000,
    stats: SearchStats | None = None,
    cluster: bool = True,
    max_entries: int = _DENSE_LIMIT,
) -> tuple[float, JointPolicy]:
    """The optimal joint policy over ``horizon`` stages by multi-agent A* (two agents).

    See the module docstring. With ``cluster`` (default) each node's observation histories are
    clustered losslessly into types (histories that induce the same distribution over the state
    and the other agent's histories), so decision rules range over types, not histories: this is
    what brings Dec-Tiger h = 5 and 6 within reach. Raises ValueError when a node would have more
    than ``max_children`` children (without clustering, Dec-Tiger h = 5 needs 3^8 x 3^8 at
    stage 3). The policy it returns (and the history-to-type maps it keeps) has
    sum_{t<h} |O_i|^t entries per agent; a horizon needing more than ``max_entries`` is refused
    before the search starts (Dec-Tiger: h <= 24).
    """
    _two_agents(dec, "maa_star")
    horizon = check_count(horizon, "horizon")
    max_children = check_count(max_children, "max_children")
    _check_table_sizes(dec, horizon, max_entries)
    stats = SearchStats() if stats is None else stats
    (A1, A2), (O1, O2) = dec.action_counts, dec.observation_counts
    S, g = dec.n_states, dec.gamma
    P = dec.dynamics.reshape(S, A1, A2, S, O1, O2)
    r = dec.rewards.reshape(S, A1, A2)
    memo: dict = {}

    def stage_payoff(alpha: np.ndarray, t: int) -> np.ndarray:
        """G[x, y, a1, a2]: stage-t reward plus the Q_POMDP bound on the stages after it."""
        G = np.einsum("sxy,sab->xyab", alpha, r)
        rest = horizon - t - 1
        if rest > 0:
            nxt = np.einsum("sxy,sabtuv->xyabuvt", alpha, P)
            fut = centralised_pomdp_value(dec, nxt.reshape(-1, S), rest, memo)
            G = G + g * fut.reshape(nxt.shape[:-1]).sum(axis=(-2, -1))
        return g**t * G

    def child_alpha(alpha: np.ndarray, d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
        Pg = P[:, d1[:, None], d2[None, :]]  # [S, X, Y, S', O1, O2]
        nxt = np.einsum("sxy,sxytuv->txuyv", alpha, Pg)
        return nxt.reshape(S, alpha.shape[1] * O1, alpha.shape[2] * O2)

    def solve_last(G: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """max over both rules of sum G[x, y, d1(x), d2(y)]: enumerate the rules of the agent
        with fewer of them, the other best-responds type by type."""
        swap = A2 ** G.shape[1] < A1 ** G.shape[0]
        if swap:
            G = G.transpose(1, 0, 3, 2)
        X, Y, _, B = G.shape
        rules = _all_rules(G.shape[2], X)
        M = np.zeros((len(rules), Y, B))
        for x in range(X):
            M += G[x][:, rules[:, x], :].transpose(1, 0, 2)
        per = M.max(axis=2).sum(axis=1)
        k = int(np.argmax(per))
        mine, other = rules[k], M[k].argmax(axis=1).astype(np.int64)
        return (float(per[k]), other, mine) if swap else (float(per[k]), mine, other)

    counter = itertools.count()
    heap: list = []
    # entries: (-F, tie, kind, payload); kind 0 = node to expand, 1 = cursor into sorted children,
    # 2 = complete policy
    one = np.zeros(1, dtype=np.int64)
    # a node: (stage t, agent 1's rules over types, agent 2's, alpha_t[s, type_1, type_2], exact
    # value of stages < t, agent 1's history -> type maps per stage, agent 2's)
    root = (0, [], [], dec.mdp.initial.reshape(S, 1, 1).copy(), 0.0, [one], [one])

    def tables(rules: list[np.ndarray], types: list[np.ndarray]) -> Rules:
        return [rules[t][types[t]].astype(np.int64) for t in range(len(rules))]

    heapq.heappush(heap, (-np.inf, next(counter), 0, root))
    while heap:
        negF, _, kind, payload = heapq.heappop(heap)
        if kind == 2:
            value, rules1, rules2, ty1, ty2 = payload
            return value, (tables(rules1, ty1), tables(rules2, ty2))
        if kind == 1:
            parent, k = payload
            t, r1, r2, alpha, past, ty1, ty2, order, F, rows1, rows2 = parent
            idx = order[k]
            i, j = divmod(int(idx), len(rows2))
            d1, d2 = rows1[i], rows2[j]
            stage = float(np.einsum("sxy,sxy->", alpha, r[:, d1[:, None], d2[None, :]])) * g**t
            nxt = child_alpha(alpha, d1, d2)
            if cluster:
                nxt, lab1, lab2 = _cluster_types(nxt)
            else:
                lab1, lab2 = np.arange(nxt.shape[1]), np.arange(nxt.shape[2])
            new1 = lab1[(ty1[-1][:, None] * O1 + np.arange(O1)).reshape(-1)]
            new2 = lab2[(ty2[-1][:, None] * O2 + np.arange(O2)).reshape(-1)]
            child = (t + 1, r1 + [d1], r2 + [d2], nxt, past + stage, ty1 + [new1], ty2 + [new2])
            stats.generated += 1
            heapq.heappush(heap, (-F[idx], next(counter), 0, child))
            if k + 1 < len(order):
                heapq.heappush(heap, (-F[order[k + 1]], next(counter), 1, (parent, k + 1)))
            continue
        t, r1, r2, alpha, past, ty1, ty2 = payload
        stats.expanded += 1
        G = stage_payoff(alpha, t)
        X, Y = alpha.shape[1:]
        if t == horizon - 1:
            stats.last_stage_solves += 1
            best, d1, d2 = solve_last(G)
            done = (past + best, r1 + [d1], r2 + [d2], ty1, ty2)
            heapq.heappush(heap, (-(past + best), next(counter), 2, done))
            continue
        rows1, rows2 = _all_rules(A1, X), _all_rules(A2, Y)
        if len(rows1) * len(rows2) > max_children:
            raise ValueError(
                f"stage {t} has {len(rows1) * len(rows2):,} joint decision rules "
                f"(max_children = {max_children:,}): horizon {horizon} is out of reach"
            )
        H = np.zeros((len(rows1), Y, A2))
        for x in range(X):
            H += G[x][:, rows1[:, x], :].transpose(1, 0, 2)
        F = np.zeros((len(rows1), len(rows2)))
        for y in range(Y):
            F += H[:, y, :][:, rows2[:, y]]
        F = (past + F).reshape(-1)
        order = np.argsort(-F, kind="stable")
        parent = (t, r1, r2, alpha, past, ty1, ty2, order, F, rows1, rows2)
        heapq.heappush(heap, (-F[order[0]], next(counter), 1, (parent, 0)))
    raise RuntimeError("MAA* ran out of nodes (cannot happen for a finite problem)")
