"""Values and messages of pgm.gibbs that the mutation campaign found unpinned (issue 15).

Each test pins an exact value, flag or message that a surviving mutant of ``pgm/gibbs.py``
changed without any other test noticing; tests/MUTATION.md lists the mutants. The oracles are
loops over every assignment.
"""

import itertools
import math
import re
import warnings
from contextlib import contextmanager

import numpy as np
import pytest

import pgm.gibbs
from pgm import Factor, GibbsDistribution
from pgm.examples import MAD_STATES, mutually_assured_destruction

ABC = ("A", "B", "C")


@contextmanager
def no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def raises(exc, message):
    return pytest.raises(exc, match="^" + re.escape(message) + "$")


def zero_message(routine):
    return (
        f"GibbsDistribution.{routine}: every assignment has probability zero (Z = 0) under the "
        "model, so P(x | e) is undefined"
    )


def assignments(model):
    names = model.variables
    for xs in itertools.product(*(range(k) for k in model.cardinality)):
        yield xs, dict(zip(names, xs, strict=True))


def brute_product(model, a):
    """prod_c phi_c(x_c), multiplied out in Python floats."""
    out = 1.0
    for f in model.factors:
        out *= float(f.values[tuple(a[v] for v in f.variables)])
    return out


def random_model(seed):
    rng = np.random.default_rng(seed)
    card = {"W": 2, "X": 3, "Y": 2, "Z": 3}
    scopes = [("W", "X"), ("X", "Y", "Z"), ("Z",), ("W", "Z")]
    return GibbsDistribution(
        Factor(s, [card[v] for v in s], rng.uniform(0.2, 5.0, [card[v] for v in s])) for s in scopes
    )


def test_unnormalized_is_the_product_and_energy_its_minus_log():
    model = random_model(0)
    for _, a in assignments(model):
        want = brute_product(model, a)
        assert model.unnormalized(a) == pytest.approx(want, rel=1e-13)
        assert model.unnormalized(list(a.items())) == model.unnormalized(a)
        assert model.energy(a) == pytest.approx(-math.log(want), rel=1e-12)
    P = mutually_assured_destruction(state_names=True)
    assert P.unnormalized({"A": "attack", "B": 1, "C": "attack"}) == 100 * 200 * 20
    with raises(KeyError, "\"assignment {'A': 1} gives no value for ['B', 'C']\""):
        P.unnormalized({"A": 1})


def test_repr_lists_each_factors_scope():
    model = GibbsDistribution(
        [
            Factor(["A", "B"], [2, 2], np.ones((2, 2))),
            Factor([(0, 0), "C"], [2, 3], np.ones((2, 3))),
        ]
    )
    assert repr(model) == "GibbsDistribution(factors over (A, B), ((0, 0), C))"
    assert repr(GibbsDistribution([Factor("A", 2, [1.0, 2.0])])) == (
        "GibbsDistribution(factors over (A))"
    )


def test_messages():
    with raises(ValueError, "a Gibbs distribution needs at least one factor"):
        GibbsDistribution([])


def test_the_joint_table_limit_is_inclusive(monkeypatch):
    # Example 2.1 has 2^3 = 8 joint entries: with the limit at 8 it still uses the exact table
    P = mutually_assured_destruction()
    default = P.sample(500, seed=3)
    monkeypatch.setattr(pgm.gibbs, "MAX_JOINT_ENTRIES", 8)
    P = mutually_assured_destruction()
    assert P.joint().values[1, 1, 1] == 400000 / 406740
    assert P.partition_function() == 406740.0  # the table's exact sum, not exp(log Z)
    assert P.probability({"A": 1, "B": 1, "C": 1}) == 400000 / 406740  # exactly, too
    np.testing.assert_array_equal(P.sample(500, seed=3), default)  # the same draws


def test_above_the_limit_no_table_is_built_and_the_message_says_what_to_use(monkeypatch):
    monkeypatch.setattr(pgm.gibbs, "MAX_JOINT_ENTRIES", 7)
    P = mutually_assured_destruction()
    with raises(
        ValueError,
        "joint() would build a table of 8 entries over 3 variables (limit 7); use "
        "pgm.variable_elimination or pgm.gibbs_sampling instead",
    ):
        P.joint()
    # probability() and partition_function() answer by elimination instead
    z = 406740
    assert P.partition_function() == pytest.approx(z, rel=1e-13)
    for _, a in assignments(P):
        assert P.probability(a) == pytest.approx(brute_product(P, a) / z, rel=1e-12)
    assert P._table is None  # no table was built
    # and a model without any possible assignment is refused, as on the table path
    zero = GibbsDistribution([Factor(ABC, [2, 2, 2], np.zeros((2, 2, 2)), allow_zero=True)])
    assert zero.log_partition_function() == -math.inf
    assert zero.partition_function() == 0.0
    with raises(ValueError, zero_message("probability")):
        zero.probability({"A": 0, "B": 1, "C": 0})


def test_a_model_that_is_zero_everywhere_is_refused_with_the_routines_name():
    zero = GibbsDistribution([Factor(["A", "B"], [2, 2], np.zeros((2, 2)), allow_zero=True)])
    assert zero.partition_function() == 0.0
    with raises(ValueError, zero_message("probability")):
        zero.probability({"A": 0, "B": 0})
    with raises(ValueError, zero_message("joint")):
        zero.joint()


def test_a_partition_function_below_one_is_fine():
    model = GibbsDistribution([Factor(["A", "B"], [2, 2], [[0.1, 0.2], [0.05, 0.15]])])
    assert model.partition_function() == pytest.approx(0.5, rel=1e-15)
    assert model.probability({"A": 0, "B": 1}) == pytest.approx(0.4, rel=1e-15)
    np.testing.assert_allclose(model.joint().values, [[0.2, 0.4], [0.1, 0.3]], rtol=1e-15)


def test_the_joint_allows_zeros_exactly_when_a_factor_does_and_keeps_state_names():
    assert mutually_assured_destruction().joint().allow_zero is False
    f = Factor(["A"], [2], [1.0, 0.0], allow_zero=True)
    assert (
        GibbsDistribution([*mutually_assured_destruction().factors, f]).joint().allow_zero is True
    )
    named = mutually_assured_destruction(state_names=True).joint()
    assert named.state_names == dict.fromkeys(ABC, MAD_STATES)
    assert named == mutually_assured_destruction().joint()


def test_an_integer_model_with_zeros_sums_its_table_exactly():
    P = mutually_assured_destruction()
    f = Factor(["B"], [2], [0.0, 3.0], allow_zero=True)
    model = GibbsDistribution([*P.factors, f])
    z = sum(round(brute_product(model, a)) for _, a in assignments(model))
    assert model.partition_function() == float(z)  # exact: no detour through log Z
    a = {"A": 1, "B": 1, "C": 1}
    assert model.probability(a) == 3 * 400000 / z
    assert model.probability({"A": 1, "B": 0, "C": 1}) == 0.0


def test_products_beyond_the_float_range_are_scaled_quietly():
    # 1e300 * 1e300 overflows: the table is built from logs, without warnings
    big = GibbsDistribution(
        [
            Factor(["A"], [3], [1e300, 2e300, 3e300]),
            Factor(["A", "B"], [3, 2], np.full((3, 2), 1e300)),
        ]
    )
    with no_warnings():
        assert big.probability({"A": 1, "B": 0}) == pytest.approx(2 / 12, rel=1e-13)
        np.testing.assert_allclose(big.joint().values[:, 1], [1 / 12, 2 / 12, 3 / 12], rtol=1e-13)
        assert big.partition_function() == math.inf  # Z itself is beyond the float range
        assert big.log_partition_function() == pytest.approx(math.log(12) + 600 * math.log(10))
    # so do zeros of a factor that allows them, and an inf * 0 along the way
    zeros = GibbsDistribution(
        [
            Factor(["A"], [3], [1e300, 0.0, 1e300], allow_zero=True),
            Factor(["A"], [3], [1e300, 1e300, 1e300]),
            Factor(["A"], [3], [2.0, 1e300, 0.0], allow_zero=True),
        ]
    )
    with no_warnings():
        assert zeros.probability({"A": 0}) == 1.0
        assert zeros.probability({"A": 1}) == 0.0
        np.testing.assert_array_equal(zeros.joint().values, [1.0, 0.0, 0.0])


def test_a_model_that_is_zero_everywhere_by_way_of_inf_times_zero():
    # the product is [inf * 0 = nan, 0]: the log table is -inf everywhere
    model = GibbsDistribution(
        [
            Factor(["A"], [2], [1e300, 0.0], allow_zero=True),
            Factor(["A"], [2], [1e300, 1e300]),
            Factor(["A"], [2], [0.0, 1e300], allow_zero=True),
        ]
    )
    with no_warnings():
        with raises(ValueError, zero_message("probability")):
            model.probability({"A": 0})
        with raises(ValueError, zero_message("joint")):
            model.joint()


def test_products_below_the_float_range_are_scaled_not_lost():
    # 1e-200 * 1e-200 underflows to 0, which no factor has: the table is built from logs
    tiny = [
        Factor(["A"], [2], [1e-200, 2e-200]),
        Factor(["A", "B"], [2, 2], np.full((2, 2), 1e-200)),
    ]
    model = GibbsDistribution(tiny)
    with no_warnings(), np.errstate(under="raise"):  # quietly, whatever the caller's error state
        assert model.probability({"A": 1, "B": 0}) == pytest.approx(2 / 6, rel=1e-13)
        np.testing.assert_allclose(model.joint().values, [[1 / 6, 1 / 6], [2 / 6, 2 / 6]])
    # also beside the true zeros of a factor that allows them (a zero there is not an underflow)
    f = Factor(["A", "B"], [2, 2], [[1.0, 0.0], [3.0, 1.0]], allow_zero=True)
    model = GibbsDistribution([*tiny, f])
    with no_warnings():
        assert model.probability({"A": 0, "B": 0}) == pytest.approx(1 / 9, rel=1e-13)
        assert model.probability({"A": 0, "B": 1}) == 0.0
        np.testing.assert_allclose(model.joint().values, [[1 / 9, 0.0], [6 / 9, 2 / 9]], rtol=1e-13)
        assert model.joint().allow_zero is True
    # where every entry underflows, P is still defined (it was a "Z = 0" ValueError)
    model = GibbsDistribution([*tiny, Factor(["A"], [2], [1.0, 0.0], allow_zero=True)])
    with no_warnings():
        assert model.probability({"A": 0, "B": 1}) == pytest.approx(0.5, rel=1e-13)
        assert model.marginal("A").values.tolist() == [1.0, 0.0]


def cycle(card_d=3):
    """A - B - C - D - A, all binary but D."""
    card = {"A": 2, "B": 2, "C": 2, "D": card_d}
    edges = [("A", "B"), ("B", "C"), ("C", "D"), ("D", "A")]
    return GibbsDistribution(
        Factor(e, [card[v] for v in e], np.ones([card[v] for v in e])) for e in edges
    )


def test_elimination_order_restricted_and_with_evidence_taken_out_of_the_graph():
    model = cycle()
    full = model.elimination_order()
    assert sorted(full) == ["A", "B", "C", "D"]
    for wanted in (["C", "A"], ["D"], ["B", "C", "D"], []):
        assert model.elimination_order(eliminate=wanted) == [v for v in full if v in wanted]
    assert model.elimination_order(eliminate="D") == ["D"]
    # with D observed the rest is the path A - B - C (min-fill: an end first); left in the graph,
    # D would make every vertex cost one fill-in edge, and B's table the smallest
    assert model.elimination_order(exclude=["D"]) == ["A", "B", "C"]
    assert model.elimination_order(exclude="D") == ["A", "B", "C"]
    assert model.elimination_order(["C", "B"], exclude=["D"]) == ["B", "C"]


def test_elimination_order_reads_a_grid_site_as_one_variable():
    sites = [(0, 0), (0, 1), (1, 0), (1, 1)]
    edges = [((0, 0), (0, 1)), ((0, 1), (1, 1)), ((1, 1), (1, 0)), ((1, 0), (0, 0))]
    model = GibbsDistribution(Factor(e, [2, 2], np.ones((2, 2))) for e in edges)
    assert set(model.elimination_order()) == set(sites)
    assert model.elimination_order(eliminate=(0, 1)) == [(0, 1)]
    rest = model.elimination_order(exclude=(0, 1))
    assert sorted(rest) == [(0, 0), (1, 0), (1, 1)]
    assert model.elimination_order(exclude=[(0, 1)]) == rest


def test_elimination_order_refuses_unknown_variables():
    model = cycle()
    with raises(ValueError, "cannot eliminate ['5', 'Z']: not in the model"):
        model.elimination_order(exclude=["Z", 5])
    with raises(ValueError, "cannot eliminate ['E']: not in the model"):
        model.elimination_order(eliminate=["A", "E"])


def brute_conditional(model, v, evidence):
    table = np.zeros(model.cardinalities()[v])
    for _, a in assignments(model):
        if all(a[u] == x for u, x in evidence.items()):
            table[a[v]] += brute_product(model, a)
    return table / table.sum()


def test_marginals_of_some_variables_given_evidence():
    model = random_model(1)
    got = model.marginals(["Z", "W"], {"Y": 1})
    assert list(got) == ["Z", "W"]
    for v, m in got.items():
        assert m.variables == (v,)
        np.testing.assert_allclose(m.values, brute_conditional(model, v, {"Y": 1}), rtol=1e-12)
    everything = model.marginals(evidence={"X": 2})
    assert list(everything) == ["W", "Y", "Z"]
    for v, m in everything.items():
        np.testing.assert_allclose(m.values, brute_conditional(model, v, {"X": 2}), rtol=1e-12)
    plain = model.marginals()
    assert list(plain) == list(model.variables)
    np.testing.assert_allclose(plain["X"].values, brute_conditional(model, "X", {}), rtol=1e-12)


def test_markov_network_of_variables_of_mixed_types():
    # edges are sorted by repr, so names that Python cannot order ("A" < 1) are fine
    model = GibbsDistribution(
        [
            Factor(["A", 1, "B"], [2, 2, 2], np.ones((2, 2, 2))),
            Factor([1, (0, 0)], [2, 2], np.ones((2, 2))),
        ]
    )
    g = model.markov_network()
    assert set(g.vertices) == {"A", 1, "B", (0, 0)}
    assert {frozenset(e) for e in g.edges} == {
        frozenset(e) for e in [("A", 1), ("A", "B"), (1, "B"), (1, (0, 0))]
    }


def test_zero_samples_is_an_empty_array():
    samples = mutually_assured_destruction().sample(0, seed=0)
    assert samples.shape == (0, 3) and samples.dtype == np.int64
    with raises(ValueError, "number of samples must be a non-negative integer; got 2.0"):
        mutually_assured_destruction().sample(2.0)


def test_the_table_builder_refuses_a_large_joint_on_its_own(monkeypatch):
    # every public caller checks the size first; the builder checks again (a second line of
    # defence for new callers), in its own words
    monkeypatch.setattr(pgm.gibbs, "MAX_JOINT_ENTRIES", 7)
    with raises(
        ValueError,
        "the joint table would build a table of 8 entries over 3 variables (limit 7); use "
        "pgm.variable_elimination or pgm.gibbs_sampling instead",
    ):
        mutually_assured_destruction()._scaled_joint()
