"""UndirectedGraph: neighbourhoods, separation and cliques against brute-force oracles."""

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pgm import UndirectedGraph

SETTINGS = settings(max_examples=60, deadline=None)


@st.composite
def graphs(draw, max_vertices=7):
    n = draw(st.integers(1, max_vertices))
    vertices = [f"v{i}" for i in range(n)]
    draw(st.randoms()).shuffle(vertices)  # vertex order is not the name order
    pairs = list(itertools.combinations(vertices, 2))
    edges = [p for p in pairs if draw(st.booleans())]
    return UndirectedGraph(vertices, edges)


def subsets(draw, vertices):
    return {v for v in vertices if draw(st.booleans())}


def simple_paths(graph, start, end):
    """Every simple path from start to end (the single vertex [start] when start == end)."""
    if start == end:
        yield [start]
        return
    stack = [[start]]
    while stack:
        path = stack.pop()
        for w in graph.neighbours(path[-1]):
            if w == end:
                yield [*path, w]
            elif w not in path:
                stack.append([*path, w])


def slow_separates(graph, i, j, k):
    """Definition 2.8 literally: no path between i in I and j in J has all its vertices outside K."""
    return not any(
        all(v not in k for v in path) for a in i for b in j for path in simple_paths(graph, a, b)
    )


def test_neighbours_and_edges_of_a_small_graph():
    g = UndirectedGraph(list("ABCD"), [("A", "B"), ("C", "B"), ("C", "D")])
    assert g.neighbours("B") == {"A", "C"}
    assert g.neighbours("D") == {"C"}
    assert g.edges == [("A", "B"), ("B", "C"), ("C", "D")]
    assert g.has_edge("B", "A") and not g.has_edge("A", "C")
    assert g.separates({"A"}, {"D"}, {"C"}) and not g.separates({"A"}, {"D"}, set())
    assert g.components(["A", "C", "D"]) == [["A"], ["C", "D"]]


@SETTINGS
@given(st.data())
def test_neighbours_match_the_edge_list(data):
    g = data.draw(graphs())
    for v in g.vertices:
        expected = {b for a, b in g.edges if a == v} | {a for a, b in g.edges if b == v}
        assert g.neighbours(v) == expected
        assert v not in g.neighbours(v)


@SETTINGS
@given(st.data())
def test_separates_matches_the_path_enumeration_oracle(data):
    g = data.draw(graphs(max_vertices=6))
    i, j, k = (subsets(data.draw, g.vertices) for _ in range(3))
    assert g.separates(i, j, k) == slow_separates(g, i, j, k)


@SETTINGS
@given(st.data())
def test_components_are_the_classes_of_the_path_oracle(data):
    g = data.draw(graphs(max_vertices=6))
    within = subsets(data.draw, g.vertices)
    blocked = set(g.vertices) - within
    comps = g.components(within)
    assert sorted(v for c in comps for v in c) == sorted(within)
    label = {v: n for n, c in enumerate(comps) for v in c}
    for a, b in itertools.combinations(sorted(within), 2):
        joined = not slow_separates(g, {a}, {b}, blocked)
        assert joined == (label[a] == label[b])


@SETTINGS
@given(st.data())
def test_cliques_match_brute_force_subsets(data):
    g = data.draw(graphs())
    order = {v: n for n, v in enumerate(g.vertices)}
    brute = [
        c
        for r in range(1, len(g.vertices) + 1)
        for c in itertools.combinations(g.vertices, r)
        if all(g.has_edge(a, b) for a, b in itertools.combinations(c, 2))
    ]
    key = lambda c: (len(c), [order[v] for v in c])  # noqa: E731
    assert g.cliques() == sorted(brute, key=key)
    maximal = [c for c in brute if not any(set(c) < set(d) for d in brute)]
    assert g.maximal_cliques() == sorted(maximal, key=key)
    for c in brute:
        assert g.is_clique(c)
    for r in range(2, len(g.vertices) + 1):
        for c in itertools.combinations(g.vertices, r):
            assert g.is_clique(c) == (c in brute)


def test_bad_graphs_and_queries_raise_clear_errors():
    with pytest.raises(ValueError, match="repeated vertex"):
        UndirectedGraph(list("ABA"))
    with pytest.raises(ValueError, match="self-loop"):
        UndirectedGraph(list("AB"), [("A", "A")])
    with pytest.raises(ValueError, match="not in the graph"):
        UndirectedGraph(list("AB"), [("A", "C")])
    with pytest.raises(ValueError, match="pair of vertices"):
        UndirectedGraph(list("ABC"), [("A", "B", "C")])
    g = UndirectedGraph(list("AB"), [("A", "B")])
    with pytest.raises(ValueError, match="not in the graph"):
        g.neighbours("Z")
    with pytest.raises(ValueError, match="not in the graph"):
        g.separates({"A"}, {"Z"}, set())


# The tests below close the gaps the first mutation run of pgm/graph.py found (issue 15,
# tests/MUTATION.md): tuple vertices, has_edge off the graph, components() by default, the
# argument each error names, subgraph, equality and repr had no test.


def test_a_tuple_vertex_is_one_vertex_wherever_a_set_is_expected():
    # Grid sites are (r, c): a bare site is one vertex (as_variables' `known`), not two vertices.
    a, b, c = (0, 0), (0, 1), (1, 1)
    g = UndirectedGraph([a, b, c], [(a, b), (b, c)])
    assert g.separates(a, c, b) and not g.separates(a, c, ())
    assert g.reachable(a) == {a, b, c} and g.reachable(a, b) == {a}
    assert g.is_clique([a, b]) and not g.is_clique([a, c])
    assert g.components(c) == [[c]]
    assert g.subgraph([a, b]) == UndirectedGraph([a, b], [(a, b)])


def test_has_edge_is_false_for_a_vertex_outside_the_graph():
    g = UndirectedGraph(list("AB"), [("A", "B")])
    assert not g.has_edge("Z", "A") and not g.has_edge("A", "Z")


def test_components_default_to_the_whole_graph():
    g = UndirectedGraph(list("ABCD"), [("A", "C"), ("B", "D")])
    assert g.components() == [["A", "C"], ["B", "D"]]
    assert UndirectedGraph(list("AB")).components() == [["A"], ["B"]]


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda g: g.neighbours("Z"), "vertex"),
        (lambda g: g.reachable("Z"), "sources"),
        (lambda g: g.reachable("A", "Z"), "blocked set"),
        (lambda g: g.separates("Z", "A", ()), "I"),
        (lambda g: g.separates("A", "Z", ()), "J"),
        (lambda g: g.separates("A", "B", "Z"), "K"),
        (lambda g: g.components(["Z"]), "within"),
        (lambda g: g.is_clique(["A", "Z"]), "vertex set"),
        (lambda g: g.subgraph(["Z"]), "vertices"),
    ],
)
def test_an_unknown_vertex_error_names_the_argument(call, name):
    g = UndirectedGraph(list("AB"), [("A", "B")])
    with pytest.raises(ValueError, match=rf"^{name} contains vertices not in the graph: \['Z'\]$"):
        call(g)


@SETTINGS
@given(st.data())
def test_subgraph_is_the_induced_subgraph(data):
    g = data.draw(graphs())
    keep = subsets(data.draw, g.vertices)
    sub = g.subgraph(keep)
    assert sub.vertices == tuple(v for v in g.vertices if v in keep)
    assert sub.edges == [(u, v) for u, v in g.edges if u in keep and v in keep]


def test_equality_is_of_vertex_and_edge_sets_and_repr_shows_both():
    g = UndirectedGraph(list("ABC"), [("A", "B"), ("B", "C")])
    assert g == UndirectedGraph(list("CBA"), [("C", "B"), ("B", "A")])  # order is not compared
    assert g != UndirectedGraph(list("ABC"), [("A", "B")])  # an edge fewer
    assert g != UndirectedGraph(list("ABC"), [("A", "B"), ("A", "C")])  # same count, other edge
    assert g != UndirectedGraph(list("ABCD"), [("A", "B"), ("B", "C")])  # a vertex more
    assert UndirectedGraph(list("AB")) != UndirectedGraph(list("AC"))  # no edges, other vertices
    assert g.__eq__("ABC") is NotImplemented and g != "ABC"
    assert repr(g) == "UndirectedGraph(vertices=['A', 'B', 'C'], edges=[('A', 'B'), ('B', 'C')])"


def test_vertices_of_mixed_types_need_no_ordering_between_them():
    # Any hashable is a vertex, and "A" < 1 is a TypeError: every order comes from the vertex list,
    # including Bron-Kerbosch's choice of pivot.
    g = UndirectedGraph(["A", 1, (0, 0)], [("A", 1), (1, (0, 0))])
    assert g.maximal_cliques() == [("A", 1), (1, (0, 0))]
    assert g.cliques() == [("A",), (1,), ((0, 0),), ("A", 1), (1, (0, 0))]
    assert g.components() == [["A", 1, (0, 0)]] and g.separates("A", (0, 0), 1)
