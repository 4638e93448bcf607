"""MAP inference by max-product elimination: Example 2.1 by hand, grids by their known optimum,
and the edge cases (random models against enumeration are in test_random_models.py)."""

import numpy as np
import pytest

from pgm import Factor, GibbsDistribution, map_query, max_marginals, variable_elimination
from pgm.examples import ising_grid, mutually_assured_destruction

Z = 406740.0  # Example 2.1


def test_example_2_1_by_hand():
    P = mutually_assured_destruction()
    best = map_query(P)
    assert best.assignment == {"A": 1, "B": 1, "C": 1}
    assert best.probability == pytest.approx(100 * 200 * 20 / Z, rel=1e-12)
    # given B = 0: phi(a, 0) phi(a, c) phi(0, c) is largest at a = 0, c = 0 (10 * 10 * 10)
    given = map_query(P, evidence={"B": 0})
    assert given.assignment == {"A": 0, "C": 0}
    z_b0 = sum(P.unnormalized({"A": a, "B": 0, "C": c}) for a in range(2) for c in range(2))
    assert given.probability == pytest.approx(1000 / z_b0, rel=1e-12)
    assert map_query(P, evidence=[("B", 0)]) == given  # pgmpy's list of pairs
    # marginal MAP of A alone: argmax P(A), not the joint MAP's A (which here agree)
    assert map_query(P, "A").probability == pytest.approx(
        float(variable_elimination(P, "A").values.max()), rel=1e-12
    )
    m = max_marginals(P)
    assert m["C"].values == pytest.approx(np.array([5000, 400000]) / Z, rel=1e-12)
    assert m["A"].values == pytest.approx(np.array([1000, 400000]) / Z, rel=1e-12)


def test_marginal_map_differs_from_the_joint_map():
    """P(a, b): the joint optimum is (0, 0) with 0.35, but P(A = 1) = 0.6 > P(A = 0) = 0.4."""
    joint = Factor(["A", "B"], [2, 3], [[0.35, 0.05, 0.0], [0.25, 0.2, 0.15]], allow_zero=True)
    assert map_query(joint).assignment == {"A": 0, "B": 0}
    assert map_query(joint).probability == pytest.approx(0.35)
    assert map_query(joint, "A").assignment == {"A": 1}
    assert map_query(joint, "A").probability == pytest.approx(0.6)


def test_a_ferromagnetic_grid_takes_the_field_everywhere_and_stays_finite_in_logs():
    """J > 0 with a field h > 0: all spins up is the unique optimum. On 12 x 12 with strong
    coupling P(x*) is close to 1 while its product of factors is e^(hundreds)."""
    grid = ising_grid(12, 12, coupling=3.0, field=0.5)
    best = map_query(grid)
    assert set(best.assignment.values()) == {1}
    x = best.assignment
    want = -grid.energy(x) - grid.log_partition_function()
    assert best.log_probability == pytest.approx(want, abs=1e-9)
    weak = ising_grid(12, 12, coupling=0.05, field=0.01)
    low = map_query(weak)  # P(x*) is tiny, its log exact
    assert low.log_probability == pytest.approx(
        -weak.energy(low.assignment) - weak.log_partition_function(), abs=1e-8
    )
    assert low.log_probability < -50


def test_ties_take_the_first_maximiser_and_zeros_are_never_chosen():
    flat = Factor(["A", "B"], [2, 3], np.ones((2, 3)))
    assert map_query(flat).assignment == {"A": 0, "B": 0}
    assert map_query(flat).probability == pytest.approx(1 / 6)
    same = Factor(["A", "B"], [2, 2], [[0.0, 1.0], [1.0, 0.0]], allow_zero=True)
    unary = Factor(["A"], [2], [1.0, 0.0], allow_zero=True)
    assert map_query([same, unary]).assignment == {"A": 0, "B": 1}
    with pytest.raises(ValueError, match=r"the evidence \{'A': 1\} has probability zero"):
        map_query([same, unary], evidence={"A": 1})
    with pytest.raises(ValueError, match="probability zero"):
        max_marginals([same, unary], {"A": 1})


def test_bad_queries_are_refused_with_the_problem_named():
    P = mutually_assured_destruction()
    with pytest.raises(ValueError, match="also given as evidence"):
        map_query(P, ["A"], {"A": 1})
    with pytest.raises(ValueError, match="in no factor"):
        map_query(P, ["D"])
    with pytest.raises(ValueError, match="repeats"):
        map_query(P, ["A", "A"])
    with pytest.raises(ValueError, match="exactly once"):
        map_query(P, order=["A", "B"])
    with pytest.raises(ValueError, match="needs at least one factor"):
        map_query([])
    assert map_query(P, order=["C", "B", "A"]) == map_query(P)
    everything = map_query(P, evidence={"A": 1, "B": 1, "C": 1})
    assert everything.assignment == {} and everything.probability == 1.0


def test_max_marginals_peak_at_the_map_with_its_probability():
    grid = GibbsDistribution(ising_grid(3, 3, coupling=0.7, field=-0.2).factors)
    best = map_query(grid)
    m = max_marginals(grid)
    for v, x in best.assignment.items():
        assert int(np.argmax(m[v].values)) == x
        assert m[v].values.max() == pytest.approx(best.probability, rel=1e-10)
