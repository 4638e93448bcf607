"""The Hammersley-Clifford theorem made constructive (Section 2.3, Theorem 2.2).

Theorem 2.2: a *positive* distribution P (Definition 2.10) that is a Markov random field with respect
to a graph G is a Gibbs distribution over G's cliques (Definition 2.3). The report states it without
proof; :func:`hammersley_clifford` builds the factors, by the canonical construction of Koller and
Friedman (2009, Theorem 4.8), which is a Möbius inversion over subsets of V.

The formula
-----------
Fix the reference assignment x* = (0, ..., 0). For U ⊆ V write (x_U, x*) for the assignment that
agrees with x on U and with x* elsewhere, and H_U(x_U) = log P(x_U, x*). For every D ⊆ V let

    psi_D(x_D) = sum over U ⊆ D of (-1)^{|D \\ U|} H_U(x_U).

Möbius inversion over the lattice of subsets gives, for every x,

    log P(x) = H_V(x) = sum over D ⊆ V of psi_D(x_D),

and psi_D(x_D) = 0 whenever x_i = x*_i = 0 for some i in D (the terms for U and U ∪ {i} cancel).
If P is positive and Markov with respect to G, psi_D vanishes for every D that is not a clique
(Koller and Friedman, Theorem 4.8), so

    P(x) = exp(psi_∅) prod over non-empty cliques D of phi_D(x_D),   phi_D = exp(psi_D).

Sign convention: psi_D here is a log-factor, phi_D = exp(+psi_D); the report's energies are its
negatives, phi_D = exp(-energy_D). The constant exp(psi_∅) = P(x*) is dropped (the partition
function Z restores it), so each phi_D is "constant-free": it equals 1 wherever some x_i = 0.

Vectorised, the transform is one pass per axis over the table L = log P: along axis i replace
L[..., x_i, ...] by L[..., x_i, ...] - L[..., 0, ...] for x_i >= 1. The result T holds
psi_D(x_D) at the entry whose non-zero coordinates are exactly D (and 0 = x* elsewhere), so every
entry of T belongs to exactly one D, and "psi_D vanishes off the cliques" is a mask over T.

Example 2.1's distribution on its triangle gives back pairwise factors and a 3-clique term of 0:

>>> from pgm.examples import mutually_assured_destruction
>>> mad = mutually_assured_destruction()
>>> gibbs = hammersley_clifford(mad, mad.markov_network())
>>> [f.variables for f in gibbs.factors]
[('A',), ('B',), ('C',), ('A', 'B'), ('A', 'C'), ('B', 'C'), ('A', 'B', 'C')]
>>> gibbs.joint().allclose(mad.joint())
True
>>> float(gibbs.factors[-1].values.max())  # psi_ABC = 0: Example 2.1 is pairwise
1.0
>>> gibbs.factors[3][{"A": 1, "B": 1}]  # phi(1,1) phi(0,0) / (phi(1,0) phi(0,1)) of Figure 2.2
1000.0

A chain A - B - C with A ⟂ C | B is Gibbs over the chain's cliques; on a chain, the triangle's
distribution is refused, and so is any distribution with a zero:

>>> from pgm.factor import Factor
>>> chain = GibbsDistribution([Factor(["A", "B"], [2, 2], [[3, 1], [1, 3]]),
...                            Factor(["B", "C"], [2, 2], [[1, 2], [5, 1]])])
>>> g = chain.markov_network()
>>> [f.variables for f in hammersley_clifford(chain, g).factors]
[('A',), ('B',), ('C',), ('A', 'B'), ('B', 'C')]
>>> hammersley_clifford(mad, g)
Traceback (most recent call last):
...
ValueError: the distribution is not Markov with respect to the graph, so Theorem 2.2 does not apply: \
pairwise, local and global properties fail; pairwise Markov property fails: ('A',) ⟂ ('C',) | ('B',) \
is violated by 0.00121 at {'A': 0, 'C': 0, 'B': 1}
"""

from __future__ import annotations

import numpy as np

from pgm.factor import Factor
from pgm.gibbs import GibbsDistribution
from pgm.graph import UndirectedGraph
from pgm.independence import MAX_MARKOV_VERTICES, as_joint, markov_properties


def mobius_log_potentials(joint: Factor) -> np.ndarray:
    """The table T of canonical log-potentials of a positive joint, axes as ``joint.variables``.

    T[x] = psi_D(x_D) where D = {i : x_i != 0}, with psi_D as in the module docstring (reference
    assignment all zeros). Summing psi_D(x_D) over all D ⊆ V reproduces log P(x).
    """
    t = joint.log_values().copy()
    for axis in range(t.ndim):
        moved = np.moveaxis(t, axis, 0)  # a view: edits land in t
        moved[1:] -= moved[:1]
    return t


def _support_masks(cardinality: tuple[int, ...]) -> np.ndarray:
    """For each table entry, the bitmask of its non-zero coordinates (bit i for axis i)."""
    mask = np.zeros(cardinality, dtype=np.int64)
    for axis, k in enumerate(cardinality):
        shape = [1] * len(cardinality)
        shape[axis] = k
        mask |= (np.arange(k) != 0).astype(np.int64).reshape(shape) << axis
    return mask


def hammersley_clifford(
    joint: Factor | GibbsDistribution,
    graph: UndirectedGraph,
    *,
    atol: float = 1e-9,
    log_atol: float = 1e-7,
    merge: bool = False,
    max_vertices: int = MAX_MARKOV_VERTICES,
) -> GibbsDistribution:
    """The canonical Gibbs distribution over ``graph``'s cliques of a positive Markov distribution.

    Parameters
    ----------
    joint:
        A positive distribution (``Factor``, normalised here, or ``GibbsDistribution``) over exactly
        the graph's vertices.
    graph:
        The graph it is Markov with respect to.
    atol:
        Tolerance of the Markov-property check (:func:`pgm.markov_properties`).
    log_atol:
        Tolerance on the Möbius terms psi_D of non-cliques D, which must vanish (a second guard, on
        the log scale, that catches dependences too small for ``atol`` to see).
    merge:
        If true, multiply each clique's factor into the first maximal clique containing it and
        return one factor per maximal clique; by default there is one factor per non-empty clique D,
        phi_D = exp(psi_D), in the order of ``graph.cliques()``.

    Returns
    -------
    A ``GibbsDistribution`` whose ``joint()`` equals the input to float precision and whose every
    factor's scope is a clique of ``graph``.

    Raises
    ------
    ValueError
        If the input has a zero entry (not positive, Definition 2.10), is not Markov with respect to
        the graph (which property fails and a counter-example), or a Möbius term on a non-clique does
        not vanish.
    """
    if not isinstance(graph, UndirectedGraph):
        raise TypeError(f"graph must be an UndirectedGraph; got {type(graph).__name__}")
    p = as_joint(joint)
    if set(graph.vertices) != set(p.variables) or len(graph.vertices) != len(p.variables):
        raise ValueError(
            f"the graph's vertices {graph.vertices} must be the joint's variables {p.variables}"
        )
    p = p.transpose(graph.vertices)
    zero = p.values <= 0
    if zero.any():
        where = np.unravel_index(int(np.argmax(zero)), zero.shape)
        at = dict(zip(p.variables, map(int, where), strict=True))
        raise ValueError(
            f"the distribution is not positive (Definition 2.10): P(x) = 0 at {at}; "
            "the Hammersley-Clifford theorem (Theorem 2.2) needs P(x) > 0 everywhere"
        )
    report = markov_properties(p, graph, atol, max_vertices=max_vertices)
    if not report.holds:
        failing = [
            name
            for name, ok in (
                ("pairwise", report.pairwise),
                ("local", report.local),
                ("global", report.global_markov),
            )
            if not ok
        ]
        names = failing[0] if len(failing) == 1 else ", ".join(failing[:-1]) + " and " + failing[-1]
        raise ValueError(
            "the distribution is not Markov with respect to the graph, so Theorem 2.2 does not "
            f"apply: {names} {'property fails' if len(failing) == 1 else 'properties fail'}; "
            f"{report.failures()[0]}"
        )

    vs = graph.vertices
    t = mobius_log_potentials(p)
    masks = _support_masks(p.cardinality)
    cliques = graph.cliques()
    bit = {v: 1 << i for i, v in enumerate(vs)}
    clique_mask = np.zeros(1 << len(vs), dtype=bool)
    clique_mask[0] = True
    for c in cliques:
        clique_mask[sum(bit[v] for v in c)] = True
    off = ~clique_mask[masks]
    if off.any():
        worst = int(np.argmax(np.where(off, np.abs(t), -1.0)))
        size = float(np.abs(t.flat[worst]))
        if size > log_atol:
            where = np.unravel_index(worst, t.shape)
            d = tuple(v for v, x in zip(vs, where, strict=True) if x != 0)
            raise ValueError(
                f"the Möbius term psi_{d} on {d}, which is not a clique of the graph, is {size:.3g} "
                f"(tolerance {log_atol:g}) at {dict(zip(vs, map(int, where), strict=True))}: the "
                "distribution is not Markov with respect to the graph to working precision"
            )

    factors = []
    for c in cliques:
        axes = [vs.index(v) for v in c]
        index = tuple(slice(None) if i in axes else 0 for i in range(len(vs)))
        psi = t[index]  # axes in vertex order, which is c's order
        # psi_D(x_D) is the entry with support exactly D; entries with some x_i = 0 belong to
        # smaller sets and are 0 in psi_D.
        inside = np.ones(psi.shape, dtype=bool)
        for n in range(psi.ndim):
            shape = [1] * psi.ndim
            shape[n] = psi.shape[n]
            inside &= (np.arange(psi.shape[n]) != 0).reshape(shape)
        psi = np.where(inside, psi, 0.0)
        factors.append(Factor(c, [p.cardinality_of(v) for v in c], np.exp(psi)))
    if merge:
        maximal = graph.maximal_cliques()
        merged = {
            m: Factor(
                m, [p.cardinality_of(v) for v in m], np.ones([p.cardinality_of(v) for v in m])
            )
            for m in maximal
        }
        for f in factors:
            home = next(m for m in maximal if set(f.variables) <= set(m))
            merged[home] = (merged[home] * f).transpose(home)
        factors = [merged[m] for m in maximal]
    return GibbsDistribution(factors)
