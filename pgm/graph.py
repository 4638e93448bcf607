"""Undirected graphs: neighbourhoods, separation and cliques (Section 2.2).

Definition 2.4: the neighbourhood of i is N_i = {j : (i, j) in E}.
Definition 2.7: a path v_1 - ... - v_k is *active given I* if none of its vertices is in I.
Definition 2.8: K separates I from J, sep_G(I; J | K), if no path between any i in I and any j in J
is active given K.
Definition 2.2: a clique is a set of vertices that are all neighbours of each other.

The triangle of Example 2.1 (Figure 2.1):

>>> g = UndirectedGraph(["A", "B", "C"], [("A", "B"), ("A", "C"), ("B", "C")])
>>> sorted(g.neighbours("A"))
['B', 'C']
>>> g.maximal_cliques()
[('A', 'B', 'C')]
>>> g.separates({"A"}, {"C"}, {"B"})   # the edge A - C is an active path
False

A chain A - B - C, in which B separates A from C:

>>> chain = UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")])
>>> chain.separates({"A"}, {"C"}, {"B"})
True
>>> chain.cliques()
[('A',), ('B',), ('C',), ('A', 'B'), ('B', 'C')]
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable

from pgm.factor import as_variables

Vertex = Hashable


class UndirectedGraph:
    """A simple undirected graph G = (V, E): no self-loops, no repeated edges.

    Vertex order is the order given; it fixes the order of every list this class returns.
    """

    def __init__(
        self, vertices: Vertex | Iterable[Vertex], edges: Iterable[tuple[Vertex, Vertex]] = ()
    ) -> None:
        vertices = as_variables(vertices)
        if len(set(vertices)) != len(vertices):
            raise ValueError(f"graph has a repeated vertex among {vertices}")
        self._vertices = vertices
        self._order = {v: i for i, v in enumerate(vertices)}
        self._adj: dict[Vertex, set[Vertex]] = {v: set() for v in vertices}
        for edge in edges:
            try:
                u, v = edge
            except (TypeError, ValueError):
                raise ValueError(f"an edge is a pair of vertices; got {edge!r}") from None
            for w in (u, v):
                if w not in self._adj:
                    raise ValueError(f"edge {edge!r} names vertex {w!r}, which is not in the graph")
            if u == v:
                raise ValueError(f"self-loop at {u!r}: an undirected graph here has none")
            self._adj[u].add(v)
            self._adj[v].add(u)

    @property
    def vertices(self) -> tuple[Vertex, ...]:
        """The vertices, in the order given."""
        return self._vertices

    @property
    def edges(self) -> list[tuple[Vertex, Vertex]]:
        """Each edge once, as (u, v) with u before v in vertex order."""
        return [
            (u, v)
            for u in self._vertices
            for v in self._sorted(self._adj[u])
            if self._order[u] < self._order[v]
        ]

    def _sorted(self, vs: Iterable[Vertex]) -> list[Vertex]:
        return sorted(vs, key=self._order.__getitem__)

    def _check(self, vs: Vertex | Iterable[Vertex], name: str) -> set[Vertex]:
        vs = set(as_variables(vs, self._adj))  # one vertex ("A") or several
        unknown = [v for v in vs if v not in self._adj]
        if unknown:
            raise ValueError(f"{name} contains vertices not in the graph: {unknown}")
        return vs

    def has_edge(self, u: Vertex, v: Vertex) -> bool:
        """Whether (u, v) is in E."""
        return v in self._adj.get(u, ())

    def neighbours(self, v: Vertex) -> set[Vertex]:
        """N_v = {j : (v, j) in E} (Definition 2.4)."""
        self._check([v], "vertex")
        return set(self._adj[v])

    def reachable(
        self, sources: Vertex | Iterable[Vertex], blocked: Vertex | Iterable[Vertex] = ()
    ) -> set[Vertex]:
        """Vertices joined to ``sources`` by a path that is active given ``blocked`` (Def. 2.7).

        Sources inside ``blocked`` start no path.
        """
        blocked = self._check(blocked, "blocked set")
        frontier = [s for s in self._check(sources, "sources") if s not in blocked]
        seen = set(frontier)
        while frontier:
            u = frontier.pop()
            for w in self._adj[u]:
                if w not in seen and w not in blocked:
                    seen.add(w)
                    frontier.append(w)
        return seen

    def separates(
        self,
        i: Vertex | Iterable[Vertex],
        j: Vertex | Iterable[Vertex],
        k: Vertex | Iterable[Vertex],
    ) -> bool:
        """sep_G(I; J | K): no path from I to J is active given K (Definitions 2.7-2.8).

        A path's end points count as its vertices, so a vertex of I or J that lies in K starts or
        ends no active path. A vertex in both I and J (and not in K) is a path of length one.
        """
        i = self._check(i, "I")
        j = self._check(j, "J")
        k = self._check(k, "K")
        return not (self.reachable(i, k) & (j - k))

    def components(self, within: Iterable[Vertex] | None = None) -> list[list[Vertex]]:
        """Connected components of the subgraph induced on ``within`` (default: all vertices)."""
        allowed = set(self._vertices) if within is None else self._check(within, "within")
        blocked = set(self._vertices) - allowed
        out, seen = [], set()
        for v in self._vertices:
            if v in allowed and v not in seen:
                comp = self.reachable([v], blocked)
                seen |= comp
                out.append(self._sorted(comp))
        return out

    def is_clique(self, vs: Iterable[Vertex]) -> bool:
        """Whether every two vertices of ``vs`` are neighbours (Definition 2.2)."""
        vs = list(self._check(vs, "vertex set"))
        return all(self.has_edge(a, b) for n, a in enumerate(vs) for b in vs[n + 1 :])

    def maximal_cliques(self) -> list[tuple[Vertex, ...]]:
        """Cliques not contained in a larger clique (Bron-Kerbosch with pivoting), sorted."""
        out: list[tuple[Vertex, ...]] = []

        def expand(r: set, p: set, x: set) -> None:
            if not p and not x:
                out.append(tuple(self._sorted(r)))
                return
            pivot = max(p | x, key=lambda u: len(self._adj[u] & p))
            for v in self._sorted(p - self._adj[pivot]):
                expand(r | {v}, p & self._adj[v], x & self._adj[v])
                p = p - {v}
                x = x | {v}

        expand(set(), set(self._vertices), set())
        return sorted(out, key=lambda c: (len(c), [self._order[v] for v in c]))

    def cliques(self) -> list[tuple[Vertex, ...]]:
        """Every non-empty clique (all subsets of the maximal cliques), by size then vertex order."""
        found: set[tuple[Vertex, ...]] = set()
        for clique in self.maximal_cliques():
            n = len(clique)
            for mask in range(1, 1 << n):
                found.add(tuple(clique[b] for b in range(n) if mask >> b & 1))
        return sorted(found, key=lambda c: (len(c), [self._order[v] for v in c]))

    def subgraph(self, vertices: Iterable[Vertex]) -> UndirectedGraph:
        """The subgraph induced on ``vertices``."""
        keep = self._check(vertices, "vertices")
        vs = [v for v in self._vertices if v in keep]
        return UndirectedGraph(vs, [(u, v) for u, v in self.edges if u in keep and v in keep])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, UndirectedGraph):
            return NotImplemented
        return set(self._vertices) == set(other._vertices) and {
            frozenset(e) for e in self.edges
        } == {frozenset(e) for e in other.edges}

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"UndirectedGraph(vertices={list(self._vertices)}, edges={self.edges})"
