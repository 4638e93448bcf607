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
