"""Conditional independence and the Markov properties of Section 2.2 (Definitions 2.5, 2.6, 2.9).

Conditional independence, checked without division
----------------------------------------------------
For disjoint sets of variables A, B, C of a joint distribution P, A ⟂ B | C means
P(a, b | c) = P(a | c) P(b | c) for every (a, b, c) with P(c) > 0. Multiplying through by P(c)^2
gives the equivalent, division-free form

    P(a, b, c) P(c) = P(a, c) P(b, c)        for every (a, b, c),

which also holds trivially where P(c) = 0 (both sides are 0), so it is the right test for
non-positive distributions too (Definition 2.10). :func:`independence_violation` returns

    max over (a, b, c) of |P(a, b, c) P(c) - P(a, c) P(b, c)|

and where it is attained; :func:`is_independent` compares it with ``atol``. Both are one numpy
expression over the marginal table P(a, b, c) (no Python loop over its entries). An empty A or B
is independent of anything (the violation is 0).

The Markov properties of a distribution P with respect to a graph G = (V, E)
-----------------------------------------------------------------------------
- pairwise (Definition 2.6): X_i ⟂ X_j | X_{V \\ {i, j}} for every non-adjacent pair i, j;
- local (Definition 2.5, the *local Markov property*): X_i ⟂ X_{V \\ (N_i ∪ {i})} | X_{N_i} for every
  i, which is the report's P(x_i | x_{V \\ i}) = P(x_i | x_{N_i}) written as an independence;
- global (Definition 2.9): A ⟂ B | C whenever sep_G(I; J | K).

:func:`markov_properties` checks all three exactly on the joint table. The global property quantifies
over every separated triple of sets, far too many to list; it is enough to check, for every
K ⊆ V with components C_1, ..., C_m (m >= 2) of the graph with K removed,

    C_t ⟂ C_{t+1} ∪ ... ∪ C_m | K        for t = 1, ..., m - 1,

that is, that the components are mutually independent given K (the chain rule turns these m - 1
statements into P(c_1, ..., c_m | k) = prod_t P(c_t | k)). Why that is equivalent to Definition 2.9:

- each checked triple is itself separated (no active path leaves a component of G minus K), so the
  global property implies every check;
- conversely take disjoint I, J, K with sep_G(I; J | K) (a vertex of I or J that lies in K is fixed
  given X_K and can be dropped from it, so disjoint sets are the whole story). No component of G minus
  K meets both I and J, else it would hold an active path. Let S be the union of the components that
  meet I and T the union of the rest, so I ⊆ S and J ⊆ T. Mutual independence of the components gives
  S ⟂ T | K, and the decomposition property (Lemma 2.1), applied on each side, gives I ⟂ J | K.

The global check therefore costs at most 2^|V| subsets K, each with a few table marginalisations:
exact, and meant for graphs of up to about 10 vertices (``max_vertices`` guards it, default 12).

The global property implies the local and the local the pairwise for every distribution; the pairwise
implies the global only for *positive* distributions (Definition 2.10). Without positivity the chain
can break: let four binary variables be always equal, P(0000) = P(1111) = 1/2, on the graph with the
two edges A - B and C - D. Given its neighbour, each variable is determined, so the local (and hence
pairwise) property holds; but {A, B} and {C, D} are separated by the empty set and are not
independent:

>>> import numpy as np
>>> from pgm.factor import Factor
>>> from pgm.graph import UndirectedGraph
>>> table = np.zeros((2, 2, 2, 2)); table[0, 0, 0, 0] = table[1, 1, 1, 1] = 0.5
>>> P = Factor(list("ABCD"), [2, 2, 2, 2], table, allow_zero=True)
>>> report = markov_properties(P, UndirectedGraph(list("ABCD"), [("A", "B"), ("C", "D")]))
>>> report.pairwise, report.local, report.global_markov
(True, True, False)
>>> print(report.global_counterexample)
global Markov property fails: ('A', 'B') ⟂ ('C', 'D') | () is violated by 0.25 at {'A': 0, 'B': 0, 'C': 0, 'D': 0}

Positive distributions cannot do that. Example 2.1's Gibbs distribution is Markov with respect to its
triangle (Theorem 2.1; on a complete graph there is nothing to check), but not with respect to the
chain A - B - C, which asserts A ⟂ C | B:

>>> from pgm.examples import mutually_assured_destruction
>>> mad = mutually_assured_destruction()
>>> markov_properties(mad, mad.markov_network()).holds
True
>>> chain = markov_properties(mad, UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")]))
>>> chain.holds, chain.pairwise_counterexample.triple
(False, (('A',), ('C',), ('B',)))
>>> is_independent(mad, "A", "C", given="B")
False
"""

from __future__ import annotations

import itertools
from collections.abc import Hashable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pgm.factor import Factor, Variable
from pgm.gibbs import GibbsDistribution
from pgm.graph import UndirectedGraph

#: Largest graph :func:`markov_properties` checks by default (the global check visits 2^|V| sets).
MAX_MARKOV_VERTICES = 12

VariableSet = Variable | Iterable[Variable]


def as_joint(joint: Factor | GibbsDistribution) -> Factor:
    """The normalised joint table of a ``Factor`` (normalised here) or a ``GibbsDistribution``."""
    if isinstance(joint, GibbsDistribution):
        return joint.joint()
    if isinstance(joint, Factor):
        total = joint.sum()
        if not total > 0:
            raise ValueError(
                f"joint table over {joint.variables} sums to {total}, not a distribution"
            )
        return joint.normalize()
    raise TypeError(
        f"expected a Factor or GibbsDistribution as the joint; got {type(joint).__name__}"
    )


def _variable_set(x: Any, variables: tuple[Variable, ...], name: str) -> tuple[Variable, ...]:
    """``x`` as a tuple of the joint's variables: a single variable, or an iterable of them."""
    known = set(variables)
    if isinstance(x, Hashable) and x in known:
        return (x,)
    if isinstance(x, str) or not isinstance(x, Iterable):
        raise ValueError(f"{name} names variable {x!r}, which is not in the joint {variables}")
    out = tuple(dict.fromkeys(x))  # drop repeats, keep order
    unknown = [v for v in out if v not in known]
    if unknown:
        raise ValueError(
            f"{name} names variables {unknown}, which are not in the joint {variables}"
        )
    return out


def _resolve(
    joint: Factor | GibbsDistribution, a: Any, b: Any, given: Any
) -> tuple[Factor, tuple[Variable, ...], tuple[Variable, ...], tuple[Variable, ...]]:
    p = as_joint(joint)
    sa = _variable_set(a, p.variables, "a")
    sb = _variable_set(b, p.variables, "b")
    sc = _variable_set(given, p.variables, "given")
    for (n1, s1), (n2, s2) in itertools.combinations([("a", sa), ("b", sb), ("given", sc)], 2):
        common = [v for v in s1 if v in s2]
        if common:
            raise ValueError(f"the sets {n1} and {n2} must be disjoint; both contain {common}")
    return p, sa, sb, sc


def _violation(
    p: Factor, a: tuple[Variable, ...], b: tuple[Variable, ...], c: tuple[Variable, ...]
) -> tuple[float, dict[Variable, int]]:
    """max |P(a,b,c) P(c) - P(a,c) P(b,c)| over a normalised joint ``p``, and an argmax."""
    if not a or not b:
        return 0.0, {}
    abc = p.keep(a + b + c).values  # axes: a..., b..., c...
    ax_a = tuple(range(len(a)))
    ax_b = tuple(range(len(a), len(a) + len(b)))
    p_ac = abc.sum(axis=ax_b, keepdims=True)
    p_bc = abc.sum(axis=ax_a, keepdims=True)
    p_c = p_ac.sum(axis=ax_a, keepdims=True)
    diff = np.abs(abc * p_c - p_ac * p_bc)
    flat = int(np.argmax(diff))
    where = np.unravel_index(flat, diff.shape)
    return float(diff.flat[flat]), dict(zip(a + b + c, map(int, where), strict=True))


def independence_violation(
    joint: Factor | GibbsDistribution, a: VariableSet, b: VariableSet, given: VariableSet = ()
) -> tuple[float, dict[Variable, int]]:
    """The largest violation of A ⟂ B | C and an assignment (a, b, c) that attains it.

    The violation is max |P(a, b, c) P(c) - P(a, c) P(b, c)| over the normalised joint; it is 0
    exactly when A ⟂ B | C.

    >>> from pgm.examples import mutually_assured_destruction
    >>> size, where = independence_violation(mutually_assured_destruction(), "A", "C", "B")
    >>> round(size, 6), where
    (0.001208, {'A': 0, 'C': 0, 'B': 1})
    """
    p, sa, sb, sc = _resolve(joint, a, b, given)
    return _violation(p, sa, sb, sc)


def is_independent(
    joint: Factor | GibbsDistribution,
    a: VariableSet,
    b: VariableSet,
    given: VariableSet = (),
    atol: float = 1e-9,
) -> bool:
    """Whether A ⟂ B | C: P(a, b, c) P(c) = P(a, c) P(b, c) for all entries, to within ``atol``.

    ``joint`` is a ``Factor`` (normalised here; zeros allowed) or a ``GibbsDistribution``; ``a``,
    ``b`` and ``given`` are each one variable or an iterable of variables, pairwise disjoint.

    ``atol`` bounds an absolute difference of products of probabilities, so a dependence that acts
    only where P is tiny can fall below it (a violation scales like P(a, b, c) P(c)); pass a
    smaller ``atol`` for a stricter test, or look at :func:`independence_violation`.

    A chain A - B - C: A and C are dependent, but independent given B (Lemma 2.2 with f = phi_AB,
    g = phi_BC):

    >>> from pgm.factor import Factor
    >>> chain = GibbsDistribution([Factor(["A", "B"], [2, 2], [[3, 1], [1, 3]]),
    ...                            Factor(["B", "C"], [2, 2], [[1, 2], [5, 1]])])
    >>> is_independent(chain, "A", "C"), is_independent(chain, "A", "C", given="B")
    (False, True)
    >>> is_independent(chain, "A", ["B", "C"], given="A")
    Traceback (most recent call last):
    ...
    ValueError: the sets a and given must be disjoint; both contain ['A']
    """
    if not atol >= 0:
        raise ValueError(f"atol must be a non-negative number; got {atol!r}")
    size, _ = independence_violation(joint, a, b, given)
    return size <= atol


@dataclass(frozen=True)
class Violation:
    """A triple (A, B, C) whose independence A ⟂ B | C the graph asserts but the distribution breaks.

    ``size`` is max |P(a,b,c) P(c) - P(a,c) P(b,c)| and ``assignment`` an (a, b, c) attaining it.
    """

    property: str
    a: tuple[Variable, ...]
    b: tuple[Variable, ...]
    given: tuple[Variable, ...]
    size: float
    assignment: dict[Variable, int]

    @property
    def triple(self) -> tuple[tuple[Variable, ...], tuple[Variable, ...], tuple[Variable, ...]]:
        """(A, B, C)."""
        return self.a, self.b, self.given

    def __str__(self) -> str:
        return (
            f"{self.property} Markov property fails: {self.a} ⟂ {self.b} | {self.given} is "
            f"violated by {self.size:.3g} at {self.assignment}"
        )


@dataclass(frozen=True)
class MarkovReport:
    """Which Markov properties of Section 2.2 a distribution has with respect to a graph.

    Attributes
    ----------
    pairwise:
        Definition 2.6: X_i ⟂ X_j | all other variables, for every non-adjacent pair i, j.
    local:
        Definition 2.5 (the local Markov property): X_i ⟂ X_{V \\ (N_i ∪ {i})} | X_{N_i} for each i.
    global_markov:
        Definition 2.9: A ⟂ B | C for every separated triple sep_G(I; J | K).
    pairwise_counterexample, local_counterexample, global_counterexample:
        For a property that fails, the checked triple with the largest violation (else ``None``).
    atol:
        The tolerance each independence was checked with.
    """

    pairwise: bool
    local: bool
    global_markov: bool
    pairwise_counterexample: Violation | None
    local_counterexample: Violation | None
    global_counterexample: Violation | None
    atol: float

    @property
    def holds(self) -> bool:
        """Whether all three properties hold (the distribution is Markov with respect to the graph)."""
        return self.pairwise and self.local and self.global_markov

    def failures(self) -> list[Violation]:
        """The counter-examples of the properties that fail, in the order pairwise, local, global."""
        return [
            v
            for v in (
                self.pairwise_counterexample,
                self.local_counterexample,
                self.global_counterexample,
            )
            if v is not None
        ]


def _worst(
    p: Factor,
    name: str,
    triples: Iterable[tuple[tuple[Variable, ...], tuple[Variable, ...], tuple[Variable, ...]]],
) -> Violation | None:
    worst: Violation | None = None
    for a, b, c in triples:
        size, where = _violation(p, a, b, c)
        if worst is None or size > worst.size:
            worst = Violation(name, a, b, c, size, where)
    return worst


def pairwise_triples(graph: UndirectedGraph) -> list[tuple[tuple, tuple, tuple]]:
    """(i, j, V \\ {i, j}) for every non-adjacent pair (Definition 2.6)."""
    vs = graph.vertices
    return [
        ((u,), (v,), tuple(w for w in vs if w not in (u, v)))
        for u, v in itertools.combinations(vs, 2)
        if not graph.has_edge(u, v)
    ]


def local_triples(graph: UndirectedGraph) -> list[tuple[tuple, tuple, tuple]]:
    """(i, V \\ (N_i ∪ {i}), N_i) for every vertex whose complement set is non-empty (Def. 2.5)."""
    vs = graph.vertices
    out = []
    for u in vs:
        nb = graph.neighbours(u)
        rest = tuple(w for w in vs if w != u and w not in nb)
        if rest:
            out.append(((u,), rest, tuple(w for w in vs if w in nb)))
    return out


def global_triples(graph: UndirectedGraph) -> list[tuple[tuple, tuple, tuple]]:
    """(C_t, C_{t+1} ∪ ... ∪ C_m, K) for every K ⊆ V and components C_1..C_m of G minus K.

    These are equivalent to the global property (Definition 2.9); see the module docstring.
    """
    vs = graph.vertices
    out = []
    for r in range(len(vs) - 1):
        for k in itertools.combinations(vs, r):
            comps = graph.components([v for v in vs if v not in k])
            for t in range(len(comps) - 1):
                later = {v for c in comps[t + 1 :] for v in c}
                out.append((tuple(comps[t]), tuple(v for v in vs if v in later), k))
    return out


def markov_properties(
    joint: Factor | GibbsDistribution,
    graph: UndirectedGraph,
    atol: float = 1e-9,
    *,
    max_vertices: int = MAX_MARKOV_VERTICES,
) -> MarkovReport:
    """Check the pairwise, local and global Markov properties of ``joint`` with respect to ``graph``.

    The graph's vertices must be exactly the joint's variables. Each property is checked exactly on
    the joint table, every independence with :func:`is_independent`'s test and tolerance; for each
    property that fails the report carries the triple with the largest violation. The global check
    visits every subset K of the vertices (see the module docstring), so graphs with more than
    ``max_vertices`` vertices are refused.

    >>> from pgm.examples import mutually_assured_destruction
    >>> g = UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")])
    >>> report = markov_properties(mutually_assured_destruction(), g)
    >>> report.pairwise, report.local, report.global_markov
    (False, False, False)
    >>> print(report.pairwise_counterexample)
    pairwise Markov property fails: ('A',) ⟂ ('C',) | ('B',) is violated by 0.00121 at {'A': 0, 'C': 0, 'B': 1}
    """
    if not isinstance(graph, UndirectedGraph):
        raise TypeError(f"graph must be an UndirectedGraph; got {type(graph).__name__}")
    if not atol >= 0:
        raise ValueError(f"atol must be a non-negative number; got {atol!r}")
    p = as_joint(joint)
    if set(graph.vertices) != set(p.variables) or len(graph.vertices) != len(p.variables):
        missing = [v for v in p.variables if v not in set(graph.vertices)]
        extra = [v for v in graph.vertices if v not in set(p.variables)]
        raise ValueError(
            "the graph's vertices must be the joint's variables; "
            f"variables without a vertex: {missing}, vertices without a variable: {extra}"
        )
    if len(graph.vertices) > max_vertices:
        raise ValueError(
            f"the global Markov check visits 2^|V| vertex sets; {len(graph.vertices)} vertices is "
            f"more than max_vertices={max_vertices}"
        )
    found = {}
    for name, triples in (
        ("pairwise", pairwise_triples(graph)),
        ("local", local_triples(graph)),
        ("global", global_triples(graph)),
    ):
        worst = _worst(p, name, triples)
        found[name] = worst if worst is not None and worst.size > atol else None
    return MarkovReport(
        pairwise=found["pairwise"] is None,
        local=found["local"] is None,
        global_markov=found["global"] is None,
        pairwise_counterexample=found["pairwise"],
        local_counterexample=found["local"],
        global_counterexample=found["global"],
        atol=float(atol),
    )


# -- independence statements a graph asserts, as a list to print (pgmpy's get_local_independencies)


@dataclass(frozen=True)
class Independence:
    """One statement X ⟂ Y | Z over sets of variables, printed as pgmpy prints it."""

    event1: tuple[Variable, ...]
    event2: tuple[Variable, ...]
    given: tuple[Variable, ...] = ()

    def __str__(self) -> str:
        def names(vs: tuple[Variable, ...]) -> str:
            return ", ".join(map(str, vs))

        given = f" | {names(self.given)}" if self.given else ""
        return f"({names(self.event1)} ⟂ {names(self.event2)}{given})"

    def holds_in(self, joint: Factor | GibbsDistribution, atol: float = 1e-9) -> bool:
        """Whether the distribution satisfies it (:func:`is_independent`)."""
        return is_independent(joint, self.event1, self.event2, self.given, atol=atol)


class Independencies(list):
    """A list of :class:`Independence` statements that prints one per line."""

    def __str__(self) -> str:
        return "\n".join(map(str, self))

    def holds_in(self, joint: Factor | GibbsDistribution, atol: float = 1e-9) -> bool:
        """Whether the distribution satisfies every statement."""
        return all(s.holds_in(joint, atol) for s in self)

    def failures(self, joint: Factor | GibbsDistribution, atol: float = 1e-9) -> Independencies:
        """The statements the distribution violates."""
        return Independencies(s for s in self if not s.holds_in(joint, atol))


def _graph_of(model: UndirectedGraph | GibbsDistribution) -> UndirectedGraph:
    if isinstance(model, UndirectedGraph):
        return model
    if isinstance(model, GibbsDistribution):
        return model.markov_network()
    raise TypeError(f"expected an UndirectedGraph or a GibbsDistribution; got {model!r}")


def local_independencies(model: UndirectedGraph | GibbsDistribution) -> Independencies:
    """The local Markov property's statements (Definition 2.5), X_i ⟂ X_{V minus (N_i + i)} | X_{N_i}
    for every vertex i with something outside its neighbourhood; pgmpy's
    ``MarkovNetwork.get_local_independencies``. A model stands for its Markov network.

    >>> chain = UndirectedGraph(list("ABCD"), [("A", "B"), ("B", "C"), ("C", "D")])
    >>> print(local_independencies(chain))
    (A ⟂ C, D | B)
    (B ⟂ D | A, C)
    (C ⟂ A | B, D)
    (D ⟂ A, B | C)
    >>> from pgm.examples import mutually_assured_destruction
    >>> local_independencies(mutually_assured_destruction())   # a triangle asserts nothing
    []
    """
    return Independencies(Independence(*t) for t in local_triples(_graph_of(model)))


def pairwise_independencies(model: UndirectedGraph | GibbsDistribution) -> Independencies:
    """The pairwise Markov property's statements (Definition 2.6): X_i ⟂ X_j | X_{V minus {i, j}}
    for every non-adjacent pair.

    >>> print(pairwise_independencies(UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")])))
    (A ⟂ C | B)
    """
    return Independencies(Independence(*t) for t in pairwise_triples(_graph_of(model)))
