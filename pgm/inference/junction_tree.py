"""Exact belief propagation on a junction tree (clique tree), for a Gibbs distribution (Def. 2.3).

Belief propagation (:mod:`pgm.inference.belief_propagation`) is exact on trees only. A junction tree
makes any model a tree, of cliques instead of variables (Koller and Friedman 2009, ch. 10):

1. *Triangulate*: eliminate the variables in an elimination order; eliminating X joins all its
   remaining neighbours (fill-in edges). The result is a chordal graph, and the elimination cliques
   {X} + N(X) contain all its maximal cliques C_1, ..., C_k.
2. *Clique tree*: join the maximal cliques by a maximum-weight spanning tree, the weight of C_i - C_j
   being the size of the separator S_ij = C_i & C_j. On the cliques of a chordal graph that tree
   has the running intersection property (a variable's cliques form a connected subtree); a
   model in several disconnected parts gives a forest.
3. *Potentials*: every factor phi_c (reduced by the evidence) is multiplied into one clique that
   holds its scope: psi_i = prod_{c assigned to i} phi_c.
4. *Two-pass calibration*: messages from the leaves to a root (collect), then back (distribute),

       delta_{i->j}(S_ij) = sum_{C_i minus S_ij} psi_i prod_{k in N(i), k != j} delta_{k->i},

   and the calibrated clique beliefs beta_i = psi_i prod_{k in N(i)} delta_{k->i} are proportional
   to P(x_{C_i} | e); neighbouring beliefs agree on their separators. Every beta_i of one part sums
   to that part's Z(e), and Z(e) is the product over parts.

Every table is held scaled (``values * exp(log_scale)``) as in variable elimination, so Z far
beyond the float range stays exact.

Example 2.1 is one 3-clique, the whole model; a 3 x 3 grid needs fill-in edges to be triangulated:

>>> from pgm.examples import mutually_assured_destruction
>>> jt = JunctionTree(mutually_assured_destruction())
>>> jt.cliques, round(float(np.exp(jt.log_partition_function)))
([('A', 'B', 'C')], 406740)
>>> jt.marginal("A").values
array([0.00376162, 0.99623838])
>>> from pgm.examples import ising_grid
>>> grid = JunctionTree(ising_grid(3, 3, coupling=0.5))
>>> len(grid.cliques), max(len(c) for c in grid.cliques), len(grid.fill_edges)
(6, 4, 5)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from pgm.factor import Factor, Variable, cardinalities, state_names
from pgm.inference.common import check_evidence, factors_of, zero_probability
from pgm.inference.elimination import (
    _check_order,
    _combine,
    _graph,
    _log_total,
    _normalised,
    _Table,
    _tables,
    elimination_order,
)


def triangulate(
    factors: Sequence[Factor], order: Sequence[Variable], exclude: Iterable[Variable] = ()
) -> tuple[list[tuple[Variable, ...]], list[tuple[Variable, Variable]]]:
    """(elimination cliques, fill-in edges) of eliminating ``order`` from the factors' graph.

    The clique of step i is (X_i, then its neighbours still in the graph, in order of first
    appearance); the fill-in edges are the pairs of neighbours the step joins that no factor did.
    """
    adj = _graph(factors, set(exclude))
    for v in order:
        adj.setdefault(v, set())
    rank = {v: i for i, v in enumerate(order)}
    cliques, fill = [], []
    for v in order:
        nb = sorted(adj.pop(v), key=lambda u: rank.get(u, -1))
        cliques.append((v, *nb))
        for n, a in enumerate(nb):
            adj[a].discard(v)
            for b in nb[n + 1 :]:
                if b not in adj[a]:
                    fill.append((a, b))
                    adj[a].add(b)
                    adj[b].add(a)
    return cliques, fill


def _maximal(cliques: list[tuple[Variable, ...]]) -> list[tuple[Variable, ...]]:
    """The cliques not contained in another (the first of equal ones kept)."""
    sets = [frozenset(c) for c in cliques]
    keep = []
    for i, c in enumerate(sets):
        if not any((c < d) or (c == d and j < i) for j, d in enumerate(sets) if j != i):
            keep.append(cliques[i])
    return keep


def _spanning_forest(cliques: list[tuple[Variable, ...]]) -> list[tuple[int, int]]:
    """A maximum-weight spanning forest of the clique graph, weight |C_i & C_j| > 0 (Kruskal)."""
    sets = [set(c) for c in cliques]
    pairs = [
        (len(sets[i] & sets[j]), i, j)
        for i in range(len(sets))
        for j in range(i + 1, len(sets))
        if sets[i] & sets[j]
    ]
    pairs.sort(key=lambda t: (-t[0], t[1], t[2]))
    root = list(range(len(sets)))

    def find(i: int) -> int:
        while root[i] != i:
            root[i] = root[root[i]]
            i = root[i]
        return i

    edges = []
    for _, i, j in pairs:
        a, b = find(i), find(j)
        if a != b:
            root[a] = b
            edges.append((i, j))
    return edges


class JunctionTree:
    """A calibrated junction tree of a model: clique beliefs, Z and every marginal, exactly.

    Parameters
    ----------
    factors:
        A list of factors, one Factor, or a :class:`~pgm.gibbs.GibbsDistribution`.
    evidence:
        ``{variable: value}`` (or a list of pairs) to clamp; the tree is built on the others.
        Evidence of probability zero is a ValueError, as in every inference routine.
    order:
        The elimination order that triangulates the graph (default :func:`elimination_order`'s).

    Attributes
    ----------
    cliques:
        The maximal cliques C_i of the triangulated graph, each a tuple of variables.
    edges:
        The tree's edges (i, j), i < j, indexes into ``cliques``.
    fill_edges:
        The edges triangulation added.
    clique_beliefs:
        P(x_{C_i} | e) for every clique, normalised (the calibrated beta_i / Z).
    log_partition_function:
        log Z(e) = log sum_{x_rest} prod_c phi_c(x_rest, e).
    """

    def __init__(
        self,
        factors: Any,
        evidence: Mapping[Variable, int] | Iterable[tuple[Variable, int]] | None = None,
        order: Sequence[Variable] | None = None,
    ) -> None:
        factors = factors_of(factors, "JunctionTree")
        card = cardinalities(factors)
        evidence = check_evidence(evidence, card, state_names(factors))
        free = [v for v in card if v not in evidence]
        if order is None:
            order = elimination_order(factors, free, exclude=evidence)
        else:
            order = _check_order(order, free)
        elimination_cliques, fill = triangulate(factors, order, evidence)
        cliques = _maximal(elimination_cliques)
        self._card = card
        self._names = state_names(factors)
        self.evidence = evidence
        self.order = list(order)
        self.cliques: list[tuple[Variable, ...]] = cliques
        self.fill_edges: list[tuple[Variable, Variable]] = fill
        self.edges: list[tuple[int, int]] = sorted(
            (min(e), max(e)) for e in _spanning_forest(cliques)
        )
        self._calibrate(_tables(factors, evidence))

    # -- structure ----------------------------------------------------------------------------
    def separator(self, i: int, j: int) -> tuple[Variable, ...]:
        """S_ij = C_i & C_j, in C_i's order."""
        other = set(self.cliques[j])
        return tuple(v for v in self.cliques[i] if v in other)

    def neighbours(self, i: int) -> list[int]:
        """The cliques joined to clique i by a tree edge."""
        return sorted({b for a, b in self.edges if a == i} | {a for a, b in self.edges if b == i})

    # -- calibration ----------------------------------------------------------------------------
    def _calibrate(self, tables: list[_Table]) -> None:
        card, cliques = self._card, self.cliques
        sets = [set(c) for c in cliques]
        assigned: list[list[_Table]] = [[] for _ in cliques]
        constants: list[_Table] = []
        for t in tables:
            if not t.vars:  # fully observed: only scales Z(e)
                constants.append(t)
                continue
            home = min(
                (i for i, s in enumerate(sets) if s.issuperset(t.vars)),
                key=lambda i: len(cliques[i]),
            )
            assigned[home].append(t)
        potentials = [_combine(assigned[i], cliques[i], card) for i in range(len(cliques))]
        nbrs = {i: self.neighbours(i) for i in range(len(cliques))}
        messages: dict[tuple[int, int], _Table] = {}

        def send(i: int, j: int) -> None:
            incoming = [potentials[i]] + [messages[k, i] for k in nbrs[i] if k != j]
            messages[i, j] = _combine(incoming, self.separator(i, j), card)

        seen: set[int] = set()
        roots = []
        for r in range(len(cliques)):
            if r in seen:
                continue
            roots.append(r)
            # depth-first order from the root: parents before children
            visit, stack, parent = [], [r], {r: None}
            while stack:
                i = stack.pop()
                visit.append(i)
                for k in nbrs[i]:
                    if k not in parent:
                        parent[k] = i
                        stack.append(k)
            seen.update(visit)
            for i in reversed(visit):  # collect: leaves to the root
                if parent[i] is not None:
                    send(i, parent[i])
            for i in visit:  # distribute: the root to the leaves
                for k in nbrs[i]:
                    if parent.get(k) == i:
                        send(i, k)
        beliefs = [
            _combine([potentials[i]] + [messages[k, i] for k in nbrs[i]], cliques[i], card)
            for i in range(len(cliques))
        ]
        log_z = sum(_log_total(t) for t in constants) + sum(_log_total(beliefs[r]) for r in roots)
        if log_z == -np.inf:
            raise zero_probability("JunctionTree", self.evidence)
        self._messages = messages
        self.log_partition_function: float = float(log_z)
        self.clique_beliefs: list[Factor] = [
            _normalised(b, card, self.evidence, "JunctionTree", self._names) for b in beliefs
        ]
        self._home = {}
        for i, c in enumerate(cliques):
            for v in c:
                if v not in self._home or len(c) < len(cliques[self._home[v]]):
                    self._home[v] = i

    # -- queries --------------------------------------------------------------------------------
    def marginal(self, variable: Variable) -> Factor:
        """P(x_i | e), from the smallest calibrated clique that holds i (one-hot for evidence)."""
        if variable in self.evidence:
            k = self._card[variable]
            onehot = np.zeros(k)
            onehot[self.evidence[variable]] = 1.0
            return Factor._trusted((variable,), (k,), onehot, True, self._names)
        if variable not in self._home:
            raise ValueError(f"{variable!r} is not a variable of the model")
        return self.clique_beliefs[self._home[variable]].keep([variable])

    def marginals(self) -> dict[Variable, Factor]:
        """P(x_i | e) for every free variable, in the model's variable order."""
        return {v: self.marginal(v) for v in self._card if v not in self.evidence}

    def separator_belief(self, i: int, j: int) -> Factor:
        """mu_ij = delta_{i->j} delta_{j->i}, normalised: P(x_{S_ij} | e) once calibrated."""
        m = _combine([self._messages[i, j], self._messages[j, i]], self.separator(i, j), self._card)
        return _normalised(m, self._card, self.evidence, "JunctionTree")

    def __repr__(self) -> str:
        return f"JunctionTree(cliques={self.cliques}, edges={self.edges})"
