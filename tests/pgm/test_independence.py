"""Conditional independence and the Markov properties, against loops over the definitions."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pgm import (
    Factor,
    GibbsDistribution,
    UndirectedGraph,
    local_independencies,
    pairwise_independencies,
)
from pgm.examples import mutually_assured_destruction
from pgm.independence import (
    Independence,
    independence_violation,
    is_independent,
    local_triples,
    markov_properties,
)

SETTINGS = settings(max_examples=40, deadline=None)


def random_table(rng, variables, card, zeros=0.0):
    shape = [card[v] for v in variables]
    values = rng.uniform(0.1, 1.0, shape)
    values[rng.uniform(size=shape) < zeros] = 0.0
    return Factor(variables, shape, values, allow_zero=True)


def entries(p, variables):
    """{assignment tuple: probability} of the marginal of joint p over variables (by a loop)."""
    out = {}
    for a in p.assignments():
        key = tuple(a[v] for v in variables)
        out[key] = out.get(key, 0.0) + p[a]
    return out


def slow_violation(p, a, b, c):
    """max |P(a,b,c) P(c) - P(a,c) P(b,c)| by a loop over every entry."""
    abc, ac, bc, cc = entries(p, a + b + c), entries(p, a + c), entries(p, b + c), entries(p, c)
    worst = 0.0
    for key, value in abc.items():
        xa, xb, xc = key[: len(a)], key[len(a) : len(a) + len(b)], key[len(a) + len(b) :]
        worst = max(worst, abs(value * cc[xc] - ac[xa + xc] * bc[xb + xc]))
    return worst


def slow_is_independent(p, a, b, c, tol=1e-9):
    """The textbook definition: P(a, b | c) = P(a | c) P(b | c) wherever P(c) > 0."""
    abc, ac, bc, cc = entries(p, a + b + c), entries(p, a + c), entries(p, b + c), entries(p, c)
    for key, value in abc.items():
        xa, xb, xc = key[: len(a)], key[len(a) : len(a) + len(b)], key[len(a) + len(b) :]
        if cc[xc] > 0 and abs(value / cc[xc] - ac[xa + xc] / cc[xc] * bc[xb + xc] / cc[xc]) > tol:
            return False
    return True


@st.composite
def problems(draw):
    """A random joint over up to 5 variables, some entries zero, split into disjoint a, b, c, rest.

    Half the time the joint is built as f(a, c) g(b, c) h(rest), so that A ⟂ B | C holds exactly.
    """
    n = draw(st.integers(2, 5))
    names = [f"X{i}" for i in range(n)]
    card = {v: draw(st.integers(1, 3)) for v in names}
    role = [draw(st.sampled_from("abcr")) for _ in names]
    role[0], role[1] = "a", "b"
    a, b, c, r = ([v for v, x in zip(names, role, strict=True) if x == k] for k in "abcr")
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    zeros = draw(st.sampled_from([0.0, 0.3]))
    if draw(st.booleans()):
        p = random_table(rng, a + c, card, zeros) * random_table(rng, b + c, card, zeros)
        p = p * random_table(rng, r, card) if r else p
        independent = True
    else:
        p = random_table(rng, draw(st.permutations(names)), card, zeros)
        independent = None
    if p.sum() == 0:
        p = Factor(p.variables, p.cardinality, np.ones(p.cardinality))
    return p, a, b, c, independent


@SETTINGS
@given(problems())
def test_violation_and_verdict_match_slow_loops(problem):
    p, a, b, c, independent = problem
    q = p.normalize()
    assert independence_violation(p, a, b, c)[0] == pytest.approx(
        slow_violation(q, a, b, c), abs=1e-15
    )
    assert is_independent(p, a, b, c) == slow_is_independent(q, a, b, c)
    if independent:
        assert is_independent(p, a, b, c)


def test_violation_reports_the_worst_assignment():
    p = Factor(["A", "B"], [2, 2], [[0.4, 0.1], [0.1, 0.4]])
    size, where = independence_violation(p, "A", "B")
    assert size == pytest.approx(0.4 * 1.0 - 0.5 * 0.5)  # P(a,b) P() - P(a) P(b) with P() = 1
    assert where == {"A": 0, "B": 0}


def test_inputs_single_variables_iterables_and_gibbs_agree():
    mad = mutually_assured_destruction()
    joint = mad.joint() * 7.0  # unnormalised: normalised inside
    size, where = independence_violation(mad, "A", "C", "B")
    size2, where2 = independence_violation(joint, ["A"], ("C",), {"B"})
    assert size == pytest.approx(size2, rel=1e-12) and size > 1e-4 and where == where2
    assert not is_independent(mad, "A", ["B", "C"])
    assert is_independent(mad, "A", [])  # nothing is independent of the empty set
    assert is_independent(joint, "A", "C", "B", atol=1.0)


def test_bad_arguments_raise_value_errors():
    mad = mutually_assured_destruction()
    with pytest.raises(ValueError, match="'Z'.*not in the joint"):
        is_independent(mad, "Z", "B")
    with pytest.raises(ValueError, match=r"\['Z'\].*not in the joint"):
        is_independent(mad, "A", ["B", "Z"])
    with pytest.raises(ValueError, match="a and b must be disjoint.*'B'"):
        is_independent(mad, ["A", "B"], "B")
    with pytest.raises(ValueError, match="b and given must be disjoint"):
        is_independent(mad, "A", "B", given=["B", "C"])
    with pytest.raises(ValueError, match="atol"):
        is_independent(mad, "A", "B", atol=-1)
    with pytest.raises(ValueError, match="sums to 0"):
        is_independent(Factor(["A", "B"], [2, 2], np.zeros((2, 2)), allow_zero=True), "A", "B")
    with pytest.raises(TypeError, match="Factor or GibbsDistribution"):
        is_independent(np.ones((2, 2)), 0, 1)


# -- Markov properties -------------------------------------------------------------------------

CHAIN = UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")])


def test_triangle_gibbs_is_markov_on_triangle_but_not_on_chain():
    mad = mutually_assured_destruction()
    assert markov_properties(mad, mad.markov_network()).holds
    report = markov_properties(mad, CHAIN)
    assert (report.pairwise, report.local, report.global_markov, report.holds) == (
        False,
        False,
        False,
        False,
    )
    # The chain asserts exactly one independence, A ⟂ C | B, in all three forms.
    assert report.pairwise_counterexample.triple == (("A",), ("C",), ("B",))
    assert report.local_counterexample.triple in {
        (("A",), ("C",), ("B",)),
        (("C",), ("A",), ("B",)),
    }
    assert report.global_counterexample.triple == (("A",), ("C",), ("B",))
    size, where = independence_violation(mad, "A", "C", "B")
    assert report.pairwise_counterexample.size == pytest.approx(size) and size > 1e-4
    assert report.pairwise_counterexample.assignment == where
    assert [v.property for v in report.failures()] == ["pairwise", "local", "global"]


def test_chain_gibbs_is_markov_on_chain():
    chain = GibbsDistribution(
        [
            Factor(["A", "B"], [2, 3], [[3, 1, 2], [1, 3, 1]]),
            Factor(["B", "C"], [3, 2], [[1, 2], [5, 1], [2, 2]]),
        ]
    )
    report = markov_properties(chain, CHAIN)
    assert report.holds and report.failures() == []
    # ... and not on the empty graph, which also asserts A ⟂ B.
    empty = markov_properties(chain, UndirectedGraph(list("ABC")))
    assert not empty.pairwise and not empty.global_markov


def all_equal(names):
    values = np.zeros((2,) * len(names))
    values[(0,) * len(names)] = values[(1,) * len(names)] = 0.5
    return Factor(list(names), [2] * len(names), values, allow_zero=True)


def test_non_positive_pairwise_and_local_without_global():
    """Four copies of one fair coin on the graph A - B, C - D: the pairwise and local properties
    hold (given its neighbour a variable is determined) but the global one fails, because {A, B}
    and {C, D} are separated by the empty set. Positivity (Definition 2.10) is what is missing."""
    report = markov_properties(
        all_equal("ABCD"), UndirectedGraph(list("ABCD"), [("A", "B"), ("C", "D")])
    )
    assert report.pairwise and report.local and not report.global_markov and not report.holds
    assert report.global_counterexample.triple == (("A", "B"), ("C", "D"), ())
    assert report.global_counterexample.size == pytest.approx(0.25)


def test_non_positive_pairwise_without_local():
    """Three copies of a coin on the empty graph: pairwise holds (given the third, two are fixed),
    local and global (A ⟂ {B, C}) fail."""
    report = markov_properties(all_equal("ABC"), UndirectedGraph(list("ABC")))
    assert report.pairwise and not report.local and not report.global_markov
    assert report.local_counterexample.triple == (("A",), ("B", "C"), ())


def test_koller_friedman_example_4_4_is_markov_on_the_four_cycle():
    """Uniform on eight assignments (K&F Example 4.4): globally Markov on the 4-cycle X1-X2-X3-X4,
    though not positive (and it famously does not factorise over the cycle)."""
    p = koller_friedman_4_4()
    cycle = UndirectedGraph(
        ["X1", "X2", "X3", "X4"], [("X1", "X2"), ("X2", "X3"), ("X3", "X4"), ("X4", "X1")]
    )
    assert markov_properties(p, cycle).holds
    assert not markov_properties(p, UndirectedGraph(p.variables)).holds


def koller_friedman_4_4():
    values = np.zeros((2,) * 4)
    for row in ["0000", "1000", "1100", "1110", "1111", "0111", "0011", "0001"]:
        values[tuple(map(int, row))] = 1 / 8
    return Factor(["X1", "X2", "X3", "X4"], [2] * 4, values, allow_zero=True)


def slow_global(p, graph):
    """Definition 2.9 over every separated triple of disjoint sets with I, J non-empty."""
    for roles in itertools.product("ijkn", repeat=len(graph.vertices)):
        i, j, k = ([v for v, r in zip(graph.vertices, roles, strict=True) if r == x] for x in "ijk")
        if i and j and graph.separates(i, j, k) and not is_independent(p, i, j, k):
            return False
    return True


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_global_check_equals_every_separated_triple(data):
    """The components-of-G-minus-K check of markov_properties agrees with Definition 2.9 verbatim,
    on distributions Markov on one random graph and tested against another."""
    n = data.draw(st.integers(3, 5))
    names = [f"X{i}" for i in range(n)]
    pairs = list(itertools.combinations(names, 2))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    true_edges = [e for e in pairs if data.draw(st.booleans())]
    factors = [Factor([v], [2], rng.uniform(0.2, 2, 2)) for v in names]
    factors += [Factor(e, [2, 2], rng.uniform(0.2, 5, (2, 2))) for e in true_edges]
    p = GibbsDistribution(factors).joint()
    if data.draw(st.booleans()):  # sometimes with zeros
        values = p.values.copy()
        values[rng.uniform(size=values.shape) < 0.3] = 0.0
        if values.sum() > 0:
            p = Factor(p.variables, p.cardinality, values, allow_zero=True)
    if data.draw(st.booleans()):  # a supergraph of the true one: Markov when positive
        graph = UndirectedGraph(
            names, [e for e in pairs if e in true_edges or data.draw(st.booleans())]
        )
    else:
        graph = UndirectedGraph(names, [e for e in pairs if data.draw(st.booleans())])
    assert markov_properties(p, graph).global_markov == slow_global(p, graph)


def test_markov_properties_errors():
    mad = mutually_assured_destruction()
    with pytest.raises(ValueError, match="vertices must be the joint's variables"):
        markov_properties(mad, UndirectedGraph(list("AB"), [("A", "B")]))
    with pytest.raises(ValueError, match="max_vertices"):
        markov_properties(mad, mad.markov_network(), max_vertices=2)
    with pytest.raises(TypeError, match="UndirectedGraph"):
        markov_properties(mad, [("A", "B")])


def test_local_independencies_print_like_pgmpy_and_hold_in_a_gibbs_distribution():
    """pgmpy 1.1.2's get_local_independencies on the chain A - B - C - D prints exactly this."""
    chain = UndirectedGraph(list("ABCD"), [("A", "B"), ("B", "C"), ("C", "D")])
    local = local_independencies(chain)
    assert str(local) == "(A ⟂ C, D | B)\n(B ⟂ D | A, C)\n(C ⟂ A | B, D)\n(D ⟂ A, B | C)"
    assert [(s.event1, s.event2, s.given) for s in local] == local_triples(chain)
    assert str(Independence(("A",), ("B",))) == "(A ⟂ B)"
    rng = np.random.default_rng(0)
    P = GibbsDistribution(
        Factor([u, v], [2, 2], rng.uniform(0.5, 2.0, (2, 2))) for u, v in chain.edges
    )
    assert local_independencies(P) == local  # a model stands for its Markov network
    assert local.holds_in(P) and pairwise_independencies(P).holds_in(P)
    # the chain's statements fail in Example 2.1 (a triangle), which asserts none itself
    mad = mutually_assured_destruction()
    assert local_independencies(mad) == []
    on_chain = local_independencies(UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")]))
    assert [str(s) for s in on_chain.failures(mad)] == ["(A ⟂ C | B)", "(C ⟂ A | B)"]
    with pytest.raises(TypeError, match="UndirectedGraph or a GibbsDistribution"):
        local_independencies([("A", "B")])
