"""rl.tabular_policies against loop oracles on random MDPs with ties and missing actions (issue 15).

The campaign's test subset for this module (the policy-gradient tests) used the three policies
only on the treasure hunt, where every action is available and ties are rare; most mutants of the
tie-breaking (``prefer``, the gamma = 1 layering) and of the masking survived.
"""

import re

import numpy as np
import pytest

import rl
from rl.mdp import TabularMDP


def random_mdp(seed, gamma, n=7, n_actions=3):
    """Sparse random transitions (one to three successors); states 0 and 1 terminal with no actions, some actions missing
    elsewhere (each state keeps at least one)."""
    rng = np.random.default_rng(seed)
    T = np.zeros((n, n_actions, n))
    for s in range(n):
        for a in range(n_actions):
            k = int(rng.integers(1, 4))  # unequal successor counts: padded successor lists
            succ = rng.choice(n, size=k, replace=False)
            T[s, a, succ] = rng.dirichlet(np.ones(k))
    available = rng.random((n, n_actions)) < 0.7
    available[np.arange(n), rng.integers(0, n_actions, n)] = True
    available[:2] = False
    terminal = np.zeros(n, dtype=bool)
    terminal[:2] = True
    initial = np.zeros(n)
    initial[2:] = 1.0 / (n - 2)
    return TabularMDP(T, np.zeros_like(T), initial, gamma, terminal=terminal, available=available)


def oracle_greedy(mdp, q, tol, prefer=None):
    n, n_actions = q.shape
    choice = np.zeros(n, dtype=int)
    ties = np.zeros((n, n_actions), dtype=bool)
    for s in range(n):
        acts = [a for a in range(n_actions) if mdp.available[s, a]]
        if not acts:
            continue
        best = max(q[s, a] for a in acts)
        tied = [a for a in acts if q[s, a] >= best - tol]
        ties[s, tied] = True
        choice[s] = prefer[s] if prefer is not None and prefer[s] in tied else tied[0]
    if mdp.gamma == 1.0:  # settle states in layers away from the terminal ones
        settled = set(np.flatnonzero(mdp.terminal))
        while True:
            layer = {}
            for s in range(n):
                if s in settled:
                    continue
                cand = [
                    a
                    for a in range(n_actions)
                    if ties[s, a]
                    and any(mdp.transitions[s, a, t] > 0 and t in settled for t in range(n))
                ]
                if cand:
                    layer[s] = prefer[s] if prefer is not None and prefer[s] in cand else cand[0]
            if not layer:
                break
            for s, a in layer.items():
                choice[s] = a
            settled |= set(layer)
    pi = np.zeros((n, n_actions))
    for s in range(n):
        if mdp.available[s].any():
            pi[s, choice[s]] = 1.0
    return pi


@pytest.mark.parametrize("gamma", [0.9, 1.0])
def test_greedy_policy_matches_the_oracle_with_ties_and_preferences(gamma):
    for seed in range(6):
        mdp = random_mdp(seed, gamma)
        rng = np.random.default_rng(100 + seed)
        q = rng.integers(0, 3, mdp.available.shape).astype(float)  # many exact ties
        q += rng.choice([0.0, 1e-12, 1e-6], q.shape)  # and near ties, inside or outside tol
        prefer = rng.integers(0, 3, mdp.n_states)
        for tol in (1e-9, 1e-3, 0.0):
            for p in (None, prefer):
                kwargs = {} if tol == 1e-9 else {"tol": tol}
                got = rl.greedy_policy(mdp, q, prefer=p, **kwargs)
                np.testing.assert_array_equal(got, oracle_greedy(mdp, q, tol, p))
    with pytest.raises(ValueError, match=re.escape("q must have shape (7, 3), got (7, 2)")):
        rl.greedy_policy(mdp, np.zeros((7, 2)))


def test_softmax_and_uniform_policies_match_the_oracle():
    mdp = random_mdp(0, 0.9)
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 1, mdp.available.shape)
    logits[2] += 1000.0  # far from the others: each row needs its own shift
    logits[3] -= 1000.0
    junk = [np.full(mdp.available.shape, 7.0) for _ in range(32)]
    del junk  # freed blocks that a result left uninitialised would show
    got = rl.softmax_policy(mdp, logits)
    uniform = rl.uniform_policy(mdp)
    for s in range(mdp.n_states):
        acts = np.flatnonzero(mdp.available[s])
        want, flat = np.zeros(3), np.zeros(3)
        if acts.size:
            z = logits[s, acts]
            want[acts] = np.exp(z - z.max()) / np.exp(z - z.max()).sum()
            flat[acts] = 1.0 / acts.size
        np.testing.assert_allclose(got[s], want, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(uniform[s], flat)
    assert np.isfinite(got).all()
    bad = logits.copy()
    bad[2, np.flatnonzero(mdp.available[2])[0]] = np.nan
    with pytest.raises(ValueError, match="^logits must be finite on available actions$"):
        rl.softmax_policy(mdp, bad)
    unavailable = np.argwhere(~mdp.available)[-1]
    anything = logits.copy()
    anything[tuple(unavailable)] = np.inf  # ignored
    np.testing.assert_array_equal(rl.softmax_policy(mdp, anything), got)
    with pytest.raises(ValueError, match=re.escape("logits must have shape (7, 3), got (3,)")):
        rl.softmax_policy(mdp, np.zeros(3))


def test_gamma_one_ties_are_settled_layer_by_layer_away_from_the_terminal_state():
    # 2 -> 3 -> 4 (terminal); at 2 and 3 action 0 stays put and ties with action 1, which moves on.
    # Layer 1 settles 3 (action 1 reaches 4), layer 2 settles 2 (action 1 reaches 3).
    T = np.zeros((5, 2, 5))
    T[:, 0, :] = np.eye(5)
    T[0, 1, 0] = T[1, 1, 1] = T[2, 1, 3] = T[3, 1, 4] = T[4, 1, 4] = 1.0
    mdp = TabularMDP(
        T, np.zeros_like(T), [0, 0, 1.0, 0, 0], 1.0, terminal=[False, False, False, False, True]
    )
    pi = rl.greedy_policy(mdp, np.zeros((5, 2)))
    np.testing.assert_array_equal(pi.argmax(axis=1)[:4], [0, 0, 1, 1])
