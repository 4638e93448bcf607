"""Every inference routine against brute-force enumeration, on random factor graphs (issue 13).

Our other tests put a unary factor on every variable and keep every table positive; the defects a
peer's suite found (issue 13) hid there. A drawn model has 2 to 6 variables of 2 or 3 states, split into up to two disconnected parts, and
1 to 6 factors over 1 to 3 variables of one part each: higher-order factors, variables with no unary
factor, variables in several factors and, where asked, factors with exact zeros (``allow_zero``).
The structure is drawn by Hypothesis (so it shrinks); the table entries come from a seeded numpy
generator. Evidence (up to two variables) is drawn too, possible or not.

What is claimed, and checked:

- exact routines (``variable_elimination``, ``all_marginals``, ``log_partition_function``) equal
  enumeration to 1e-9, zeros, higher-order factors and disconnected parts included; evidence of
  probability zero is the same ValueError from every routine;
- ``belief_propagation`` is exact (1e-8) whenever the factor graph left after clamping the evidence
  is a tree, zeros included; on loopy graphs with weak factors (log phi in [-0.5, 0.5], so no
  entry is more than e times another) its marginals are within ``BP_TOL`` and its Bethe log Z
  within ``BETHE_TOL`` of the truth;
- ``mean_field``: its ELBO never exceeds log Z; it is exact when every factor is unary; on weak
  models its marginals are within ``MF_TOL`` and log Z - ELBO is at most ``ELBO_GAP``; with zeros,
  a finite ELBO means q puts no mass where P puts none (KL(q || P) < inf). Mean field is not exact
  on trees (a chain A - B is already a counterexample), so none of that is claimed;
- ``gibbs_sampling`` leaves P(x | e) invariant (chains started at exact samples stay exact, zeros
  included: single-site Gibbs need not be ergodic there, A = B forced never leaves (0, 0)) and,
  from a random start on positive weak models, its marginals come within a statistical tolerance
  of the exact ones.

The tolerances are about twice the largest errors seen over 600 random weak models.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pgm import (
    Factor,
    JunctionTree,
    all_marginals,
    belief_propagation,
    gibbs_sampling,
    log_partition_function,
    map_query,
    max_marginals,
    mean_field,
    variable_elimination,
)

BP_TOL = 0.1  # loopy BP marginals, weak models (largest error seen 0.043)
BETHE_TOL = 0.15  # |log Z_Bethe - log Z|, weak models (largest seen 0.054)
MF_TOL = 0.12  # mean-field marginals, weak models (largest seen 0.051)
ELBO_GAP = 0.3  # log Z - ELBO, weak models (largest seen 0.147)
WEAK = 0.5  # log phi drawn from [-WEAK, WEAK] for the approximate routines


@dataclass(frozen=True)
class Model:
    factors: list[Factor]
    evidence: dict

    @property
    def variables(self) -> list:
        return list(dict.fromkeys(v for f in self.factors for v in f.variables))

    @property
    def card(self) -> dict:
        return {v: k for f in self.factors for v, k in zip(f.variables, f.cardinality, strict=True)}


@st.composite
def models(
    draw: st.DrawFn,
    zeros: bool = True,
    strength: float = 1.5,
    max_vars: int = 6,
    evidence: bool = True,
) -> Model:
    """A random model; log phi is uniform on [-strength, strength], zeros at random where allowed."""
    n = draw(st.integers(2, max_vars))
    card = [draw(st.integers(2, 3)) for _ in range(n)]
    split = draw(st.integers(0, n - 1))  # variables [0, split) and [split, n): two parts
    parts = [list(range(split)), list(range(split, n))] if split else [list(range(n))]
    n_factors = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    factors = []
    for _ in range(n_factors):
        part = parts[draw(st.integers(0, len(parts) - 1))]
        size = draw(st.integers(1, min(3, len(part))))
        scope = draw(st.permutations(part))[:size]
        shape = [card[i] for i in scope]
        values = np.exp(rng.uniform(-strength, strength, shape))
        with_zeros = zeros and draw(st.booleans())
        if with_zeros:
            values = np.where(rng.random(shape) < 0.35, 0.0, values)
            if not values.any():
                values.flat[0] = 1.0
        factors.append(Factor([f"x{i}" for i in scope], shape, values, allow_zero=with_zeros))
    model = Model(factors, {})
    if not evidence:
        return model
    chosen = draw(st.lists(st.sampled_from(model.variables), unique=True, max_size=2))
    ev = {v: draw(st.integers(0, model.card[v] - 1)) for v in chosen}
    return Model(factors, ev)


def brute_joint(factors: list[Factor], variables: list) -> np.ndarray:
    """prod_c phi_c(x_c) as one table over ``variables`` (axes in that order), by broadcasting."""
    card = {v: k for f in factors for v, k in zip(f.variables, f.cardinality, strict=True)}
    joint = np.ones([card[v] for v in variables])
    for f in factors:
        axes = [variables.index(v) for v in f.variables]
        order = np.argsort(axes)
        t = np.transpose(f.values, order)
        shape = [card[v] if v in f.variables else 1 for v in variables]
        joint = joint * t.reshape(shape)
    return joint


def brute_conditional(model: Model) -> tuple[np.ndarray, float]:
    """(P(x | e) over ``model.variables``, log sum_{x_rest} prod_c phi_c(x_rest, e)); the table
    is zero off the evidence, and the log is -inf when P(e) = 0."""
    variables = model.variables
    joint = brute_joint(model.factors, variables)
    mask = np.ones_like(joint, dtype=bool)
    for v, x in model.evidence.items():
        index = [slice(None)] * len(variables)
        index[variables.index(v)] = np.arange(model.card[v]) != x
        mask[tuple(index)] = False
    joint = np.where(mask, joint, 0.0)
    total = joint.sum()
    with np.errstate(divide="ignore"):
        return (joint / total if total > 0 else joint), float(np.log(total))


def brute_marginal(p: np.ndarray, variables: list, keep: list) -> np.ndarray:
    """The marginal of the table ``p`` over ``keep`` (axes in that order)."""
    drop = tuple(i for i, v in enumerate(variables) if v not in keep)
    m = p.sum(axis=drop)
    kept = [v for v in variables if v in keep]
    return np.transpose(m, [kept.index(v) for v in keep])


def brute_argmax(p: np.ndarray, variables: list) -> tuple[dict, float]:
    """The most probable assignment of the table ``p`` (the first in row-major order on ties)."""
    index = np.unravel_index(int(np.argmax(p)), p.shape)
    return dict(zip(variables, map(int, index), strict=True)), float(p[index])


def is_tree(factors: list[Factor], evidence: dict) -> bool:
    """Whether the factor graph (after clamping the evidence) has no cycle: per component,
    edges = nodes - 1, i.e. edges = nodes - components overall."""
    scopes = [[v for v in f.variables if v not in evidence] for f in factors]
    scopes = [s for s in scopes if s]
    variables = list(dict.fromkeys(v for s in scopes for v in s))
    parent = {("v", v): ("v", v) for v in variables} | {
        ("f", i): ("f", i) for i in range(len(scopes))
    }

    def root(x):
        while parent[x] != x:
            x = parent[x]
        return x

    edges = 0
    for i, s in enumerate(scopes):
        for v in s:
            edges += 1
            parent[root(("f", i))] = root(("v", v))
    components = len({root(x) for x in parent})
    return edges == len(parent) - components


def assignments(card: dict) -> list[dict]:
    names = list(card)
    return [
        dict(zip(names, xs, strict=True))
        for xs in itertools.product(*(range(card[v]) for v in names))
    ]


# -- the tests ------------------------------------------------------------------------------------

#: Examples per property: 40 keeps the file at a few seconds; PGM_EXAMPLES=2000 for a long hunt.
FAST = settings(
    max_examples=int(os.environ.get("PGM_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def _close(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    return bool(np.abs(np.asarray(a) - np.asarray(b)).max() <= atol)


@FAST
@given(models())
def test_exact_routines_equal_enumeration(model):
    p, log_z = brute_conditional(model)
    variables, ev = model.variables, model.evidence
    free = [v for v in variables if v not in ev]
    if log_z == -math.inf:  # P(e) = 0 (or Z = 0): the same error from every routine
        for call in (
            lambda: variable_elimination(model.factors, free[:1], ev),
            lambda: all_marginals(model.factors, ev),
            lambda: belief_propagation(model.factors, ev),
            lambda: mean_field(model.factors, ev),
            lambda: gibbs_sampling(model.factors, 2, burn_in=0, evidence=ev, seed=0),
        ):
            with pytest.raises(ValueError, match="probability zero"):
                call()
        assert log_partition_function(model.factors, ev) == -math.inf
        return
    assert log_partition_function(model.factors, ev) == pytest.approx(log_z, rel=1e-9, abs=1e-9)
    marginals = all_marginals(model.factors, ev)
    assert set(marginals) == set(free)
    for v in free:
        want = brute_marginal(p, variables, [v])
        assert _close(variable_elimination(model.factors, v, ev).values, want, 1e-9)
        assert _close(marginals[v].values, want, 1e-9)
    if len(free) >= 2:
        pair = [free[-1], free[0]]  # a joint query, axes in the order asked
        got = variable_elimination(model.factors, pair, ev)
        assert got.variables == tuple(pair)
        assert _close(got.values, brute_marginal(p, variables, pair), 1e-9)


@FAST
@given(models())
def test_belief_propagation_is_exact_on_trees(model):
    assume(is_tree(model.factors, model.evidence))
    p, log_z = brute_conditional(model)
    assume(log_z > -math.inf)
    bp = belief_propagation(model.factors, model.evidence)
    assert bp.converged
    for v in model.variables:
        assert _close(bp.marginal(v).values, brute_marginal(p, model.variables, [v]), 1e-8)
    assert bp.log_partition_function == pytest.approx(log_z, rel=1e-8, abs=1e-8)


@FAST
@given(models(zeros=False, strength=WEAK))
def test_loopy_bp_and_mean_field_are_within_their_tolerances(model):
    p, log_z = brute_conditional(model)
    bp = belief_propagation(model.factors, model.evidence)
    mf = mean_field(model.factors, model.evidence)
    assert bp.converged and mf.converged
    for v in model.variables:
        want = brute_marginal(p, model.variables, [v])
        assert _close(bp.marginal(v).values, want, BP_TOL)
        assert _close(mf.marginal(v).values, want, MF_TOL)
    assert abs(bp.log_partition_function - log_z) <= BETHE_TOL
    assert log_z - ELBO_GAP <= mf.elbo <= log_z + 1e-9


@FAST
@given(models())
def test_mean_field_is_a_bound_and_exact_on_unary_models(model):
    p, log_z = brute_conditional(model)
    assume(log_z > -math.inf)
    try:
        mf = mean_field(model.factors, model.evidence)
    except ValueError as exc:  # a hard constraint it cannot follow (documented)
        assert "meets a zero of the model" in str(exc)
    else:
        assert mf.elbo <= log_z + 1e-9
        if math.isfinite(mf.elbo):  # KL(q || P) finite: q has no mass where P has none
            for v in model.variables:
                exact = brute_marginal(p, model.variables, [v])
                assert not (mf.marginal(v).values[exact == 0] > 0).any()
    unary = Model([f.keep(f.variables[0]) for f in model.factors], {})  # fully factorised
    unary = Model(unary.factors, {v: x for v, x in model.evidence.items() if v in unary.card})
    p, log_z = brute_conditional(unary)
    assume(log_z > -math.inf)
    mf = mean_field(unary.factors, unary.evidence)
    variables = unary.variables
    for v in variables:
        assert _close(mf.marginal(v).values, brute_marginal(p, variables, [v]), 1e-9)
    assert mf.elbo == pytest.approx(log_z, rel=1e-9, abs=1e-9)


def _exact_samples(p: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    flat = rng.choice(p.size, size=n, p=p.ravel() / p.sum())
    return np.stack(np.unravel_index(flat, p.shape), axis=1)


GIBBS_CHAINS = 2000
GIBBS_TOL = 0.06  # 5 standard errors of a frequency over 2000 independent chains (<= 0.0112)


@FAST
@given(models(), st.integers(0, 2**16))
def test_gibbs_sampling_leaves_the_distribution_invariant(model, seed):
    p, log_z = brute_conditional(model)
    assume(log_z > -math.inf)
    rng = np.random.default_rng(seed)
    init = _exact_samples(p, GIBBS_CHAINS, rng)
    s = gibbs_sampling(
        model.factors,
        3,
        burn_in=0,
        evidence=model.evidence,
        init=init,
        seed=seed,
        n_chains=GIBBS_CHAINS,
    )
    for v in model.variables:
        want = brute_marginal(p, model.variables, [v])
        assert _close(s.marginal(v).values, want, GIBBS_TOL)


@FAST
@given(models(zeros=False, strength=WEAK), st.integers(0, 2**16))
def test_gibbs_sampling_from_a_random_start_reaches_the_marginals(model, seed):
    p, _ = brute_conditional(model)
    s = gibbs_sampling(
        model.factors, 3, burn_in=20, evidence=model.evidence, seed=seed, n_chains=GIBBS_CHAINS
    )
    for v in model.variables:
        assert _close(s.marginal(v).values, brute_marginal(p, model.variables, [v]), GIBBS_TOL)


@FAST
@given(models(), st.data())
def test_map_and_max_marginals_equal_enumeration(model, data):
    p, log_z = brute_conditional(model)
    variables, ev = model.variables, model.evidence
    free = [v for v in variables if v not in ev]
    if log_z == -math.inf:
        with pytest.raises(ValueError, match="probability zero"):
            map_query(model.factors, evidence=ev)
        with pytest.raises(ValueError, match="probability zero"):
            max_marginals(model.factors, ev)
        return
    best = map_query(model.factors, evidence=ev)
    assert set(best.assignment) == set(free)
    x = {**best.assignment, **ev}
    found = float(p[tuple(x[v] for v in variables)])
    assert found == pytest.approx(float(p.max()), rel=1e-9)  # a maximiser (ties: any of them)
    assert best.probability == pytest.approx(float(p.max()), rel=1e-9)
    assert best.log_probability == pytest.approx(math.log(p.max()), abs=1e-9)
    m = max_marginals(model.factors, ev)
    for v in free:
        axes = tuple(i for i, u in enumerate(variables) if u != v)
        want = p.max(axis=axes)
        assert _close(m[v].values, want, 1e-9)
        assert m[v].values[best.assignment[v]] == pytest.approx(float(p.max()), rel=1e-9)
    if free:  # marginal MAP over a subset: the others summed out first
        query = data.draw(st.lists(st.sampled_from(free), unique=True, min_size=1))
        q = brute_marginal(p, variables, query)
        got = map_query(model.factors, query, ev)
        assert list(got.assignment) == query
        assert float(q[tuple(got.assignment[v] for v in query)]) == pytest.approx(
            float(q.max()), rel=1e-9
        )
        assert got.probability == pytest.approx(float(q.max()), rel=1e-9)


@FAST
@given(models())
def test_junction_tree_equals_enumeration_and_all_marginals(model):
    p, log_z = brute_conditional(model)
    variables, ev = model.variables, model.evidence
    if log_z == -math.inf:
        with pytest.raises(ValueError, match="probability zero"):
            JunctionTree(model.factors, ev)
        return
    jt = JunctionTree(model.factors, ev)
    assert jt.log_partition_function == pytest.approx(log_z, rel=1e-9, abs=1e-9)
    for clique, belief in zip(jt.cliques, jt.clique_beliefs, strict=True):
        assert _close(belief.aligned(clique), brute_marginal(p, variables, list(clique)), 1e-9)
    exact = all_marginals(model.factors, ev)
    for v, m in jt.marginals().items():
        assert _close(m.values, exact[v].values, 1e-9)
    for i, j in jt.edges:  # calibrated: both sides and the separator agree on S_ij
        s = jt.separator(i, j)
        mu = jt.separator_belief(i, j).aligned(s)
        assert _close(jt.clique_beliefs[i].keep(s).values, mu, 1e-9)
        assert _close(jt.clique_beliefs[j].keep(s).aligned(s), mu, 1e-9)
