"""Values and messages of pgm.hammersley_clifford that surviving mutants changed (issue 15)."""

import re

import numpy as np
import pytest

from pgm import Factor, UndirectedGraph
from pgm.examples import mutually_assured_destruction
from pgm.hammersley_clifford import hammersley_clifford

CHAIN = UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")])


def raises(exc, message):
    return pytest.raises(exc, match="^" + re.escape(message) + "$")


def test_the_not_markov_message_names_every_failing_property_and_the_first_counterexample():
    # a positive distribution fails the pairwise, local and global properties together
    with raises(
        ValueError,
        "the distribution is not Markov with respect to the graph, so Theorem 2.2 does not apply: "
        "pairwise, local and global properties fail; pairwise Markov property fails: ('A',) ⟂ "
        "('C',) | ('B',) is violated by 0.00121 at {'A': 0, 'C': 0, 'B': 1}",
    ):
        hammersley_clifford(mutually_assured_destruction(), CHAIN)


def test_atol_reaches_the_markov_check_and_the_mobius_guard_catches_what_it_lets_through():
    with raises(
        ValueError,
        "the Möbius term psi_('A', 'C') on ('A', 'C'), which is not a clique of the graph, is 7.6 "
        "(tolerance 1e-07) at {'A': 1, 'B': 0, 'C': 1}: the distribution is not Markov with "
        "respect to the graph to working precision",
    ):
        hammersley_clifford(mutually_assured_destruction(), CHAIN, atol=1.0)


def test_log_atol_zero_accepts_exactly_vanishing_terms():
    uniform = Factor(["A", "B"], [2, 3], np.ones(6))
    gibbs = hammersley_clifford(uniform, UndirectedGraph(["A", "B"], []), log_atol=0.0)
    assert [f.variables for f in gibbs.factors] == [("A",), ("B",)]
    assert all((f.values == 1.0).all() for f in gibbs.factors)


def test_defaults_one_factor_per_clique_and_max_vertices_is_passed_on():
    mad = mutually_assured_destruction()
    assert len(hammersley_clifford(mad, mad.markov_network()).factors) == 7  # merge=False
    with raises(
        ValueError,
        "the global Markov check visits 2^|V| vertex sets; 3 vertices is more than max_vertices=2",
    ):
        hammersley_clifford(mad, mad.markov_network(), max_vertices=2)


def test_bad_input_messages():
    mad = mutually_assured_destruction()
    with raises(TypeError, "graph must be an UndirectedGraph; got list"):
        hammersley_clifford(mad, [1])
    with raises(
        ValueError,
        "the graph's vertices ('A', 'B', 'D') must be the joint's variables ('A', 'B', 'C')",
    ):
        hammersley_clifford(mad, UndirectedGraph(list("ABD"), []))
    zero = Factor(list("ABC"), [2, 2, 2], [1, 1, 1, 1, 1, 1, 1, 0], allow_zero=True)
    with raises(
        ValueError,
        "the distribution is not positive (Definition 2.10): P(x) = 0 at {'A': 1, 'B': 1, 'C': 1}; "
        "the Hammersley-Clifford theorem (Theorem 2.2) needs P(x) > 0 everywhere",
    ):
        hammersley_clifford(zero, CHAIN)


def test_with_a_tolerance_one_or_two_properties_can_fail_and_the_message_says_which():
    # the three properties are equivalent for a positive P, but their largest violations differ,
    # so an atol between them lets some pass: the message names only those that fail
    chain = [("A", "B"), ("B", "C"), ("C", "D"), ("D", "E")]
    p = Factor(list("ABCDE"), [2] * 5, np.random.default_rng(1).uniform(0.5, 2, 32))
    with raises(
        ValueError,
        "the distribution is not Markov with respect to the graph, so Theorem 2.2 does not apply: "
        "global property fails; global Markov property fails: ('A', 'B') ⟂ ('D', 'E') | ('C',) is "
        "violated by 0.00882 at {'A': 1, 'B': 0, 'D': 0, 'E': 1, 'C': 1}",
    ):
        hammersley_clifford(p, UndirectedGraph(list("ABCDE"), chain), atol=0.008)
    p = Factor(list("ABCD"), [2] * 4, np.random.default_rng(0).uniform(0.5, 2, 16))
    with raises(
        ValueError,
        "the distribution is not Markov with respect to the graph, so Theorem 2.2 does not apply: "
        "local and global properties fail; local Markov property fails: ('D',) ⟂ ('A', 'B') | "
        "('C',) is violated by 0.0144 at {'D': 0, 'A': 1, 'B': 1, 'C': 0}",
    ):
        hammersley_clifford(p, UndirectedGraph(list("ABCD"), chain[:3]), atol=0.01)
