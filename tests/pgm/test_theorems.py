"""Property tests of Section 2.3: Lemma 2.2, Theorem 2.1, and Hammersley-Clifford (Theorem 2.2)."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pgm import (
    Factor,
    GibbsDistribution,
    UndirectedGraph,
    hammersley_clifford,
    is_independent,
    markov_properties,
)

SETTINGS = settings(max_examples=40, deadline=None)


@st.composite
def random_gibbs(draw, max_vertices=7):
    """A random graph, and a Gibbs distribution with random factors over random cliques of it.

    Every vertex gets a unary factor (so the distribution is over all of them); each other clique
    gets a factor with probability 1/2. Variables are binary or ternary.
    """
    n = draw(st.integers(2, max_vertices))
    names = [f"X{i}" for i in range(n)]
    card = {v: draw(st.integers(2, 3)) for v in names}
    pairs = list(itertools.combinations(names, 2))
    graph = UndirectedGraph(names, [e for e in pairs if draw(st.booleans())])
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scopes = [c for c in graph.cliques() if len(c) == 1 or draw(st.booleans())]
    factors = [
        Factor(c, [card[v] for v in c], np.exp(rng.normal(0.0, 1.0, [card[v] for v in c])))
        for c in scopes
    ]
    return graph, GibbsDistribution(factors)


@settings(max_examples=20, deadline=None)
@given(random_gibbs(max_vertices=5))
def test_random_gibbs_generator_is_a_gibbs_distribution_over_the_graph(model):
    graph, p = model
    assert set(p.variables) == set(graph.vertices)
    assert all(graph.is_clique(f.variables) for f in p.factors)


# -- Lemma 2.2 ----------------------------------------------------------------------------------


@SETTINGS
@given(st.data())
def test_lemma_2_2_factorisation_implies_independence(data):
    """P(x) = f(a, c) g(b, c) with A ∪ B ∪ C = X gives A ⟂ B | C, zeros in f and g allowed."""
    n = data.draw(st.integers(2, 6))
    names = [f"X{i}" for i in range(n)]
    card = {v: data.draw(st.integers(1, 3)) for v in names}
    roles = ["a", "b"] + [data.draw(st.sampled_from("abc")) for _ in names[2:]]
    a, b, c = ([v for v, r in zip(names, roles, strict=True) if r == k] for k in "abc")
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    zeros = data.draw(st.sampled_from([0.0, 0.4]))

    def table(scope):
        shape = [card[v] for v in scope]
        values = rng.uniform(0.0, 5.0, shape) * (rng.uniform(size=shape) >= zeros)
        return Factor(scope, shape, values, allow_zero=True)

    joint = table(a + c) * table(b + c)
    if joint.sum() == 0:
        return
    assert is_independent(joint, a, b, c)
    # The lemma needs the c-dependence split between f and g, not a non-trivial a-b coupling: a
    # factor on one a and one b variable generically breaks the independence.
    coupling = Factor(
        [a[0], b[0]], [card[a[0]], card[b[0]]], rng.uniform(0.5, 5.0, [card[a[0]], card[b[0]]])
    )
    if card[a[0]] > 1 and card[b[0]] > 1 and zeros == 0.0:
        assert not is_independent(joint * coupling, a, b, c)


# -- Theorem 2.1 --------------------------------------------------------------------------------


def separated_triples(graph):
    """Every (I, J, K) of disjoint sets, I and J non-empty, with sep_G(I; J | K)."""
    for roles in itertools.product("ijkn", repeat=len(graph.vertices)):
        i, j, k = ([v for v, r in zip(graph.vertices, roles, strict=True) if r == x] for x in "ijk")
        if i and j and graph.separates(i, j, k):
            yield i, j, k


@settings(max_examples=30, deadline=None)
@given(random_gibbs(max_vertices=5))
def test_theorem_2_1_every_separated_triple_is_independent(model):
    """Definition 2.9 verbatim on the distribution's own Markov network (up to 5 variables)."""
    _, p = model
    joint = p.joint()
    net = p.markov_network()
    checked = 0
    for i, j, k in separated_triples(net):
        assert is_independent(joint, i, j, k), (i, j, k)
        checked += 1
    assert checked > 0 or len(net.edges) == len(net.vertices) * (len(net.vertices) - 1) // 2


@SETTINGS
@given(random_gibbs(max_vertices=7))
def test_theorem_2_1_gibbs_distributions_are_markov(model):
    """All three Markov properties, on the Markov network and on the graph the cliques came from."""
    graph, p = model
    joint = p.joint()
    assert markov_properties(joint, p.markov_network()).holds
    assert markov_properties(joint, graph).holds


@SETTINGS
@given(random_gibbs(max_vertices=6), st.data())
def test_theorem_2_1_does_not_need_positive_factors(model, data):
    """Zero entries in the factors (not factors by Definition 2.1) keep the global property: the
    proof only uses Lemma 2.2, which needs no positivity. Only the converse (Theorem 2.2) does."""
    graph, p = model
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    factors = []
    for f in p.factors:
        values = f.values * (rng.uniform(size=f.values.shape) >= 0.25)
        factors.append(Factor(f.variables, f.cardinality, values, allow_zero=True))
    q = GibbsDistribution(factors)
    unnormalised = q.factors[0]
    for f in q.factors[1:]:
        unnormalised = unnormalised * f
    if unnormalised.sum() == 0:
        return
    joint = unnormalised.normalize()
    assert markov_properties(joint, graph).holds
    assert markov_properties(joint, q.markov_network()).holds


@SETTINGS
@given(random_gibbs(max_vertices=5), st.data())
def test_positive_distributions_have_all_three_properties_or_none(model, data):
    """Section 2.2: global => local => pairwise always, and pairwise => global when P is positive.
    A positive Gibbs distribution on one random graph, checked against another random graph."""
    _, p = model
    names = list(p.variables)
    other = UndirectedGraph(
        names, [e for e in itertools.combinations(names, 2) if data.draw(st.booleans())]
    )
    report = markov_properties(p, other)
    assert report.pairwise == report.local == report.global_markov
    # Each failure's counter-example is a real violation, re-measured independently.
    for v in report.failures():
        assert not is_independent(p, v.a, v.b, v.given)


# -- Theorem 2.2 (Hammersley-Clifford) ----------------------------------------------------------


@SETTINGS
@given(random_gibbs(max_vertices=7), st.booleans())
def test_hammersley_clifford_round_trips(model, merge):
    graph, p = model
    joint = p.joint()
    rebuilt = hammersley_clifford(joint, graph, merge=merge)
    assert rebuilt.joint().allclose(joint, rtol=1e-7, atol=1e-12)
    scopes = [f.variables for f in rebuilt.factors]
    assert all(graph.is_clique(s) for s in scopes)
    expected = graph.maximal_cliques() if merge else graph.cliques()
    assert scopes == expected
    if not merge:
        # Canonical (reference x* = 0): phi_D(x_D) = 1 wherever some x_i = 0, i in D.
        for f in rebuilt.factors:
            for axis in range(len(f.variables)):
                assert np.allclose(np.take(f.values, 0, axis=axis), 1.0)


@SETTINGS
@given(random_gibbs(max_vertices=6), st.data())
def test_hammersley_clifford_refuses_non_markov_input(model, data):
    """Add a factor over a non-edge u - v that does not split into f(u) g(v): not Markov on G."""
    graph, p = model
    non_edges = [e for e in itertools.combinations(graph.vertices, 2) if not graph.has_edge(*e)]
    if not non_edges:
        return
    u, v = data.draw(st.sampled_from(non_edges))
    card = p.cardinalities()
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    ku, kv = card[u], card[v]
    coupling = np.exp(1.5 * (np.arange(ku)[:, None] == np.arange(kv)[None, :]))
    coupling = coupling * rng.uniform(0.8, 1.25, (ku, kv))
    q = GibbsDistribution([*p.factors, Factor([u, v], [ku, kv], coupling)])
    with pytest.raises(ValueError, match="not Markov with respect to the graph"):
        hammersley_clifford(q.joint(), graph)


@SETTINGS
@given(random_gibbs(max_vertices=6), st.data())
def test_hammersley_clifford_refuses_non_positive_input(model, data):
    graph, p = model
    values = p.joint().values.copy()
    flat = data.draw(st.integers(0, values.size - 1))
    values.flat[flat] = 0.0
    where = dict(zip(p.variables, map(int, np.unravel_index(flat, values.shape)), strict=True))
    joint = Factor(p.variables, p.cardinality, values, allow_zero=True)
    with pytest.raises(ValueError, match=r"not positive \(Definition 2.10\)") as err:
        hammersley_clifford(joint, graph)
    assert str(where) in str(err.value)


def test_hammersley_clifford_refuses_koller_friedman_4_4():
    """Markov on the 4-cycle but not positive: Theorem 2.2 does not apply (and indeed it does not
    factorise over the cycle's cliques, K&F Example 4.4)."""
    values = np.zeros((2,) * 4)
    for row in ["0000", "1000", "1100", "1110", "1111", "0111", "0011", "0001"]:
        values[tuple(map(int, row))] = 1 / 8
    p = Factor(["X1", "X2", "X3", "X4"], [2] * 4, values, allow_zero=True)
    cycle = UndirectedGraph(p.variables, [("X1", "X2"), ("X2", "X3"), ("X3", "X4"), ("X4", "X1")])
    assert markov_properties(p, cycle).holds
    with pytest.raises(ValueError, match="not positive"):
        hammersley_clifford(p, cycle)


def test_mobius_guard_catches_dependence_below_the_markov_tolerance():
    """A - C coupling that only acts where P is tiny: invisible to atol=1e-9 in the product form,
    but its Möbius term psi_AC(1, 1) = log 1.5 is not, and the chain A - B - C is refused."""
    rare = Factor(["A"], [2], [1.0, 1e-6]), Factor(["C"], [2], [1.0, 1e-6])
    p = GibbsDistribution(
        [
            *rare,
            Factor(["A", "B"], [2, 2], [[2, 1], [1, 3]]),
            Factor(["B", "C"], [2, 2], [[1, 2], [2, 1]]),
            Factor(["A", "C"], [2, 2], [[1, 1], [1, 1.5]]),
        ]
    )
    chain = UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")])
    assert markov_properties(p, chain).holds  # to within atol = 1e-9
    assert not markov_properties(p, chain, atol=0.0).holds
    with pytest.raises(ValueError, match=r"Möbius term psi_\('A', 'C'\).*not a clique") as err:
        hammersley_clifford(p, chain)
    assert "0.405" in str(err.value)  # log 1.5


def test_hammersley_clifford_argument_errors():
    p = GibbsDistribution([Factor(["A", "B"], [2, 2], [[1, 2], [3, 4]])])
    with pytest.raises(ValueError, match="must be the joint's variables"):
        hammersley_clifford(p, UndirectedGraph(list("ABC"), [("A", "B")]))
    with pytest.raises(TypeError, match="UndirectedGraph"):
        hammersley_clifford(p, None)
