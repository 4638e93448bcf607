"""Junction trees: the structure (triangulation, maximal cliques, running intersection) and the
calibrated answers against brute force and variable elimination."""

import math

import numpy as np
import pytest

from pgm import Factor, JunctionTree, all_marginals, log_partition_function, variable_elimination
from pgm.examples import ising_grid, mad_three_clique, mutually_assured_destruction
from pgm.inference.junction_tree import triangulate


def _running_intersection(jt: JunctionTree) -> bool:
    """Every variable's cliques form one connected subtree of the tree."""
    for v in {u for c in jt.cliques for u in c}:
        holding = {i for i, c in enumerate(jt.cliques) if v in c}
        start = min(holding)
        seen, stack = {start}, [start]
        while stack:
            i = stack.pop()
            for k in jt.neighbours(i):
                if k in holding and k not in seen:
                    seen.add(k)
                    stack.append(k)
        if seen != holding:
            return False
    return True


def test_example_2_1_is_one_clique_with_z_and_marginals():
    for model, z in ((mutually_assured_destruction(), 406740.0), (mad_three_clique(), 406780.0)):
        jt = JunctionTree(model)
        assert jt.cliques == [("A", "B", "C")] and jt.edges == [] and jt.fill_edges == []
        assert math.exp(jt.log_partition_function) == pytest.approx(z, rel=1e-12)
        assert jt.clique_beliefs[0].allclose(model.joint(), rtol=1e-12)


def test_a_grid_is_triangulated_into_a_tree_with_running_intersection():
    grid = ising_grid(4, 5, coupling=0.6, field=0.2)
    jt = JunctionTree(grid)
    assert len(jt.edges) == len(jt.cliques) - 1  # connected: a tree
    assert _running_intersection(jt)
    cliques, fill = triangulate(grid.factors, jt.order)
    assert {frozenset(c) for c in jt.cliques} <= {frozenset(c) for c in cliques}
    assert len(fill) == len(jt.fill_edges) > 0
    assert jt.log_partition_function == pytest.approx(grid.log_partition_function(), rel=1e-12)
    exact = all_marginals(grid)
    for v, m in jt.marginals().items():
        assert m.allclose(exact[v], rtol=1e-10)
    pair = jt.clique_beliefs[0].variables[:2]
    assert jt.clique_beliefs[0].keep(pair).allclose(variable_elimination(grid, pair), rtol=1e-10)


def test_evidence_disconnected_parts_and_a_variable_alone():
    fs = [
        Factor(["A", "B", "C"], [2, 3, 2], np.arange(1.0, 13.0)),
        Factor(["C", "D"], [2, 2], [[1.0, 4.0], [2.0, 1.0]]),
        Factor(["E"], [3], [1.0, 2.0, 3.0]),  # a part of its own, no pairwise factor
    ]
    jt = JunctionTree(fs, evidence=[("B", 2)])
    assert jt.marginal("B").values.tolist() == [0.0, 0.0, 1.0]
    assert jt.log_partition_function == pytest.approx(log_partition_function(fs, {"B": 2}))
    for v in "ACDE":
        assert jt.marginal(v).allclose(variable_elimination(fs, v, {"B": 2}), rtol=1e-12)
    assert len(jt.edges) == len(jt.cliques) - 2  # two parts: a forest of two trees
    with pytest.raises(ValueError, match="not a variable"):
        jt.marginal("F")


def test_zeros_and_impossible_evidence():
    same = Factor(["A", "B"], [2, 2], [[1.0, 0.0], [0.0, 1.0]], allow_zero=True)
    chain = [same, Factor(["B", "C"], [2, 2], [[1.0, 2.0], [3.0, 4.0]])]
    jt = JunctionTree(chain, {"A": 1})
    assert jt.marginal("B").values.tolist() == [0.0, 1.0]
    assert jt.marginal("C").allclose(variable_elimination(chain, "C", {"A": 1}))
    not_one = Factor(["B"], [2], [1.0, 0.0], allow_zero=True)
    with pytest.raises(ValueError, match=r"the evidence \{'A': 1\} has probability zero"):
        JunctionTree([*chain, not_one], {"A": 1})
    with pytest.raises(ValueError, match="needs at least one factor"):
        JunctionTree([])


def test_a_given_order_is_used_and_checked():
    grid = ising_grid(3, 3, coupling=0.4)
    natural = list(grid.variables)
    jt = JunctionTree(grid, order=natural)
    assert jt.order == natural and _running_intersection(jt)
    assert jt.log_partition_function == pytest.approx(grid.log_partition_function(), rel=1e-12)
    with pytest.raises(ValueError, match="exactly once"):
        JunctionTree(grid, order=natural[:-1])
