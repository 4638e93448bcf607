"""Factor: validation, and every operation against a brute-force loop over assignments."""

import itertools

import numpy as np
import pytest

from pgm import Factor, product


def brute_product(f: Factor, g: Factor) -> dict:
    card = {**f.cardinalities(), **g.cardinalities()}
    names = list(card)
    out = {}
    for xs in itertools.product(*(range(card[v]) for v in names)):
        a = dict(zip(names, xs, strict=True))
        out[xs] = f[a] * g[a]
    return names, out


def random_factor(rng, variables, card):
    return Factor(
        variables, [card[v] for v in variables], rng.uniform(0.1, 3.0, [card[v] for v in variables])
    )


@pytest.mark.parametrize("seed", range(5))
def test_product_matches_loop(seed):
    rng = np.random.default_rng(seed)
    card = {"A": 2, "B": 3, "C": 4, "D": 2}
    f = random_factor(rng, ["C", "A", "B"], card)
    g = random_factor(rng, ["B", "D", "C"], card)
    h = f * g
    assert h.variables == ("C", "A", "B", "D")
    names, table = brute_product(f, g)
    for xs, value in table.items():
        assert h[dict(zip(names, xs, strict=True))] == pytest.approx(value, rel=1e-12)


def test_marginalize_reduce_normalize_against_loops():
    rng = np.random.default_rng(7)
    f = Factor(["X", "Y", "Z"], [2, 3, 2], rng.uniform(0.5, 2.0, (2, 3, 2)))
    m = f.marginalize(["Y"])
    assert m.variables == ("X", "Z")
    for x, z in itertools.product(range(2), range(2)):
        assert m[{"X": x, "Z": z}] == pytest.approx(
            sum(f[{"X": x, "Y": y, "Z": z}] for y in range(3))
        )
    r = f.reduce({"Y": 2, "W": 0})  # W is not in scope: ignored
    assert r.variables == ("X", "Z")
    assert r[{"X": 1, "Z": 0}] == f[{"X": 1, "Y": 2, "Z": 0}]
    n = f.normalize()
    assert n.sum() == pytest.approx(1.0)
    assert n[{"X": 0, "Y": 1, "Z": 1}] == pytest.approx(f[{"X": 0, "Y": 1, "Z": 1}] / f.sum())
    k = f.keep(["Z", "X"])
    assert k.variables == ("Z", "X")
    assert k.allclose(m)


def test_from_energy_and_energy_round_trip():
    psi = np.array([[0.0, 1.5], [-2.0, 3.0]])
    f = Factor.from_energy(["A", "B"], [2, 2], psi)
    np.testing.assert_allclose(f.values, np.exp(-psi))
    np.testing.assert_allclose(f.energy(), psi)


def test_operations_return_new_objects_and_values_are_read_only():
    f = Factor(["A"], [2], [1.0, 2.0])
    g = f.normalize()
    assert g is not f and f.values[1] == 2.0
    with pytest.raises(ValueError):
        f.values[0] = 5.0


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ([1.0, 0.0], "not positive"),
        ([1.0, -2.0], "not positive"),
        ([1.0, np.nan], "not finite"),
        ([1.0, np.inf], "not finite"),
        ([[1.0, 2.0]], "shape"),
    ],
)
def test_bad_values_are_refused_with_a_named_problem(values, message):
    with pytest.raises(ValueError, match=message):
        Factor(["A"], [2], values)


def test_other_bad_input():
    with pytest.raises(ValueError, match="repeated variable: A"):
        Factor(["A", "A"], [2, 2], np.ones((2, 2)))
    with pytest.raises(ValueError, match="cardinality"):
        Factor(["A"], [0], [])
    with pytest.raises(ValueError, match="cardinality 2 in one factor and 3"):
        Factor(["A"], [2], [1, 1]) * Factor(["A"], [3], [1, 1, 1])
    with pytest.raises(ValueError, match="not one of 0..1"):
        Factor(["A"], [2], [1, 1])[{"A": 2}]
    with pytest.raises(KeyError, match="no value for"):
        Factor(["A", "B"], [2, 2], np.ones((2, 2)))[{"A": 0}]
    with pytest.raises(ValueError, match="not in this factor's scope"):
        Factor(["A"], [2], [1, 1]).marginalize(["B"])
    with pytest.raises(ValueError, match="energy table .* NaN"):
        Factor.from_energy(["A"], [2], [0.0, np.nan])


def test_allow_zero_tables_for_probability_distributions():
    p = Factor(["A", "B"], [2, 2], [[0.5, 0.0], [0.0, 0.5]], allow_zero=True)
    assert p.marginalize(["B"]).values.tolist() == [0.5, 0.5]
    with pytest.raises(ValueError, match="negative entry"):
        Factor(["A"], [2], [0.5, -0.5], allow_zero=True)


def test_division_and_product_of_many():
    rng = np.random.default_rng(3)
    f = Factor(["A", "B"], [2, 2], rng.uniform(1, 2, (2, 2)))
    g = f.marginalize(["B"])
    cond = f / g  # P(B | A) up to the normalisation of f
    np.testing.assert_allclose(cond.marginalize(["B"]).values, 1.0)
    assert product([f]).allclose(f)
    assert product([]).sum() == 1.0


def test_division_takes_only_zero_over_zero_as_zero():
    """Issue 13 item 3: 0/0 = 0 (the docstring's rule); x/0 with x > 0 is refused, not 0."""
    p = Factor(["A", "B"], [2, 3], [[0.2, 0.0, 0.3], [0.0, 0.0, 0.0]], allow_zero=True)
    cond = p / p.marginalize("B")
    assert cond.variables == ("A", "B")
    np.testing.assert_allclose(cond.values, [[0.4, 0.0, 0.6], [0.0, 0.0, 0.0]])
    # the denominator's axes are aligned by name, not position
    swapped = p.transpose(["B", "A"]) / p.marginalize("B")
    assert swapped.allclose(cond)
    assert (p / p).allclose(Factor(["A", "B"], [2, 3], [[1, 0, 1], [0, 0, 0]], allow_zero=True))
    with pytest.raises(ValueError, match=r"division by zero: 0.3 / 0 at \{'A': 0, 'B': 2\}"):
        p / Factor(["B"], [3], [1.0, 1.0, 0.0], allow_zero=True)
    with pytest.raises(ValueError, match="division by zero"):
        Factor(["A"], [2], [1.0, 2.0]) / Factor(["A"], [2], [1.0, 0.0], allow_zero=True)
    with pytest.raises(ValueError, match="not in"):
        p / Factor(["C"], [2], [1.0, 1.0])


def test_pgmpy_list_of_pairs_is_an_assignment_everywhere():
    """Issue 13 item 4: ``reduce([("x1", 0)])`` raised AttributeError while variable_elimination
    took the same list silently; now reduce, indexing, evidence and GibbsDistribution all read
    a dict or a list of (variable, value) pairs, and refuse anything else alike."""
    import pgm

    f = Factor(["x1", "x2"], [2, 3], np.arange(1.0, 7.0))
    assert f.reduce([("x1", 0)]) == f.reduce({"x1": 0})
    assert f.reduce((("x1", 1), ("x2", 2))).values == f[{"x1": 1, "x2": 2}]
    assert f[[("x1", 1), ("x2", 0)]] == f[{"x1": 1, "x2": 0}] == 4.0
    g = Factor(["x2", "x3"], [3, 2], np.arange(1.0, 7.0))
    want = pgm.variable_elimination([f, g], ["x3"], {"x1": 1})
    assert pgm.variable_elimination([f, g], ["x3"], [("x1", 1)]).allclose(want)
    assert pgm.all_marginals([f, g], [("x1", 1)])["x3"].allclose(want)
    assert pgm.belief_propagation([f, g], [("x1", 1)]).marginal("x3").allclose(want)
    P = pgm.GibbsDistribution([f, g])
    assert P.conditional("x3", [("x1", 1)]).allclose(want)
    assert P.probability([("x1", 1), ("x2", 0), ("x3", 1)]) == pytest.approx(
        P.probability({"x1": 1, "x2": 0, "x3": 1})
    )
    expected = r"dict \{variable: value\} or a list of \(variable, value\) pairs"
    for bad in (("x1", 0), "x1", 3, [("x1", 0, 1)], ["x1"]):
        for call in (
            lambda b: f.reduce(b),
            lambda b: f[b],
            lambda b: pgm.variable_elimination([f, g], ["x3"], b),
            lambda b: pgm.belief_propagation([f, g], b),
            lambda b: P.conditional("x3", b),
        ):
            with pytest.raises(TypeError, match=expected):
                call(bad)
    with pytest.raises(TypeError, match="one pair: wrap it in a list"):
        f.reduce(("x1", 0))
    with pytest.raises(ValueError, match="names variable 'x1' twice"):
        f.reduce([("x1", 0), ("x1", 1)])
    with pytest.raises(ValueError, match="not one of 0..1"):
        f.reduce([("x1", 2)])
