"""Values and messages of pgm.factor that the mutation campaign found unpinned (issue 15).

Each test pins an exact value, flag or message that a surviving mutant of ``pgm/factor.py``
changed without any other test noticing; tests/MUTATION.md lists the mutants.
"""

import re
import warnings
from contextlib import contextmanager

import numpy as np
import pytest

from pgm import Factor, product
from pgm.factor import _check_names, as_assignment


@contextmanager
def no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def raises(exc, message):
    return pytest.raises(exc, match="^" + re.escape(message) + "$")


FORM = (
    "an assignment is a dict {variable: value} or a list of (variable, value) pairs, "
    "such as {'A': 1} or [('A', 1)]"
)


def test_assignment_errors_show_both_forms_and_name_the_bad_item():
    with raises(TypeError, f"{FORM}; got 5"):
        as_assignment(5)
    with raises(TypeError, f"{FORM}; got [1, 2], whose item 1 is not a pair"):
        as_assignment([1, 2])  # two items, but a list: not "one pair"
    f = Factor(["A"], [2], [1.0, 2.0])
    with raises(TypeError, f"{FORM.replace('an assignment', 'an evidence')}; got 5"):
        f.reduce(5)


def test_construction_details():
    # a single int is one cardinality; cardinality 1 is allowed; values are always float64
    f = Factor("A", 2, [1, 2])
    assert f.cardinality == (2,) and f.values.dtype == np.float64
    assert Factor(["A", "B"], [1, 2], [[3, 4]]).cardinality == (1, 2)
    with raises(ValueError, "factor has a repeated variable: A, C"):
        Factor(["A", "B", "A", "C", "C"], [2] * 5, np.ones(32))
    with raises(
        ValueError,
        "factor over ('A', 'B') needs one cardinality per variable; got 1 for 2 variables",
    ):
        Factor(["A", "B"], [2], [1, 2])
    for k in (2.0, True):
        with raises(
            ValueError, f"cardinality of variable 'A' must be a positive integer; got {k!r}"
        ):
            Factor(["A"], [k], [1.0, 2.0])
    with raises(
        ValueError,
        "factor values over ('A',) are not numbers: could not convert string to float: 'x'",
    ):
        Factor(["A"], [2], ["x", "y"])
    with raises(
        ValueError,
        "factor over ('A',) has a value that is not positive (Definition 2.1 needs phi > 0): 0.0 "
        "at {'A': 1}; use allow_zero=True for a probability table with zeros",
    ):
        Factor(["A"], [2], [1.0, 0.0])
    with raises(TypeError, "state_names is a dict {variable: [names]}; got 5"):
        Factor(["A"], [2], [1.0, 2.0], state_names=5)


def test_from_energy_converts_first_and_refuses_infinities_of_either_sign():
    # unsigned energies are read as numbers: -psi of a uint8 table would wrap round to 255
    f = Factor.from_energy(["A"], [2], np.array([0, 1], dtype=np.uint8))
    np.testing.assert_allclose(f.values, [1.0, np.exp(-1.0)])
    for bad in (np.inf, -np.inf):
        with raises(ValueError, "energy table over ('A',) contains an infinite energy"):
            Factor.from_energy(["A"], [2], [0.0, bad])
    # exp(-psi) under- or overflowing is reported as a bad factor, never as a float error
    with np.errstate(all="raise"):
        with pytest.raises(ValueError, match="not positive"):
            Factor.from_energy(["A"], [2], [0.0, 800.0])
        with pytest.raises(ValueError, match="not finite"):
            Factor.from_energy(["A"], [2], [0.0, -800.0])


def test_results_are_read_only_and_keep_allow_zero_exactly():
    p = Factor(["A", "B"], [2, 2], [[0.5, 0.0], [0.25, 0.25]], allow_zero=True)
    q = Factor(["B"], [2], [1.0, 2.0])
    results = {
        "marginalize": p.marginalize("B"),
        "maximize": p.maximize("B"),
        "reduce": p.reduce({"A": 0}),
        "normalize": p.normalize(),
        "transpose": p.transpose(["B", "A"]),
        "names": p.with_state_names({"A": ["x", "y"]}),
        "scaled": p * 2.0,
        "product": p * q,
        "product_right": q * p,
        "quotient": p / q,
    }
    for name, r in results.items():
        assert r.allow_zero is True, name
        with pytest.raises(ValueError):
            r.values[(0,) * r.values.ndim] = 9.0
    assert (q * q).allow_zero is False and (q / q).allow_zero is False
    assert q.marginalize("B").allow_zero is False
    assert product([]).allow_zero is False


def test_state_and_bad_values():
    f = Factor(["A"], [3], [1.0, 2.0, 3.0])
    assert f.state("A", 2) == 2
    with raises(ValueError, "value 5 of variable 'A' is not one of 0..2"):
        f[{"A": 5}]
    with raises(ValueError, "value True of variable 'A' is not one of 0..2"):
        f[{"A": True}]
    with raises(ValueError, "evidence value 5 of variable 'A' is not one of 0..2"):
        f.reduce({"A": 5})


def test_scaled_values_are_computed_once_and_an_all_zero_table_has_log_scale_minus_inf():
    f = Factor(["A"], [2], [2.0, 8.0])
    scaled, log_m = f.scaled_values()
    np.testing.assert_array_equal(scaled, [0.25, 1.0])
    assert log_m == pytest.approx(np.log(8.0))
    assert f.scaled_values()[0] is scaled  # cached, not recomputed
    with pytest.raises(ValueError):
        scaled[0] = 1.0
    z = Factor(["A"], [2], [0.0, 0.0], allow_zero=True)
    with no_warnings():
        values, log_m = z.scaled_values()
    np.testing.assert_array_equal(values, [0.0, 0.0])
    assert log_m == -np.inf


def test_energy_and_log_of_a_zero_entry_are_infinite_without_a_warning():
    p = Factor(["A"], [2], [1.0, 0.0], allow_zero=True)
    with no_warnings():
        np.testing.assert_array_equal(p.energy(), [0.0, np.inf])
        np.testing.assert_array_equal(p.log_values(), [0.0, -np.inf])


def test_tuple_variables_are_one_variable_in_every_operation():
    a, b = (0, 0), (0, 1)
    f = Factor([a, b], [2, 3], np.arange(1.0, 7.0).reshape(2, 3))
    np.testing.assert_array_equal(f.marginalize(a).values, [5.0, 7.0, 9.0])
    np.testing.assert_array_equal(f.maximize(a).values, [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(f.keep(a).values, [6.0, 15.0])
    assert f.transpose([b, a]).variables == (b, a)
    single = Factor([a], [2], [1.0, 2.0])
    np.testing.assert_array_equal(single.aligned(a), [1.0, 2.0])
    assert single.transpose(a).variables == (a,)
    with raises(ValueError, "('A', 'C') is not a permutation of the scope ('A', 'B')"):
        Factor(["A", "B"], [2, 2], np.ones(4)).aligned(["A", "C"])


def test_maximize_values_and_cardinality():
    f = Factor(["A", "B", "C"], [2, 3, 2], np.arange(1.0, 13.0).reshape(2, 3, 2))
    m = f.maximize(["B"])
    assert m.variables == ("A", "C") and m.cardinality == (2, 2)
    np.testing.assert_array_equal(m.values, [[5.0, 6.0], [11.0, 12.0]])


def test_scaling_by_a_number():
    f = Factor(["A"], [2], [1.0, 2.0], state_names={"A": ["x", "y"]})
    for g in (f * 2.5, 2.5 * f, f * np.float32(2.5), f * 3 / Factor(["A"], [2], [1.2, 1.2])):
        assert g.variables == ("A",) and g.cardinality == (2,)
        np.testing.assert_allclose(g.values, [2.5, 5.0])
        assert g.state_names == {"A": ("x", "y")}
    np.testing.assert_array_equal((f * 0.5).values, [0.5, 1.0])
    for bad in (0, -1.0, np.inf, np.nan):
        with raises(ValueError, f"a factor can only be scaled by a positive number; got {bad}"):
            f * bad
    with pytest.raises(TypeError):
        f * True  # a bool is not a scale
    with no_warnings(), raises(ValueError, overflow(("A",))):
        f * 1e308


def overflow(variables):
    return (
        f"the factor product over {variables} overflows the float range (an entry is above "
        "1.8e308); multiply energies instead (psi = -log phi adds), or put the factors in a "
        "GibbsDistribution, whose probability(), joint() and log_partition_function() are "
        "computed in scaled form"
    )


def test_an_overflowing_product_is_refused_by_name_without_a_warning():
    f = Factor(["A"], [2], [1e200, 1.0])
    g = Factor(["B"], [2], [1e200, 1.0])
    with no_warnings(), raises(ValueError, overflow(("A", "B"))):
        f * g


def test_normalize_refuses_only_a_zero_sum():
    np.testing.assert_allclose(Factor(["A"], [2], [0.1, 0.3]).normalize().values, [0.25, 0.75])
    with raises(
        ValueError,
        "cannot normalise Factor(variables=('A',), cardinality=(2,)): its entries sum to 0.0",
    ):
        Factor(["A"], [2], [0.0, 0.0], allow_zero=True).normalize()


def test_allclose_and_equality_tolerances():
    f = Factor(["A"], [2], [1.0, 2.0])
    assert f.allclose(Factor(["A"], [2], [1.0, 2.0 + 1e-10]))
    assert not f.allclose(Factor(["A"], [2], [1.0, 2.0 + 1e-7]))  # numpy's rtol would pass it
    assert not f.allclose(Factor(["A"], [2], [1.0, 2.02]))
    tiny = Factor(["A"], [2], [1e-12, 1.0])
    assert not tiny.allclose(Factor(["A"], [2], [2e-12, 1.0]))  # numpy's atol would pass it
    assert not f.allclose(Factor(["B"], [2], [1.0, 2.0]))
    assert not f.allclose(Factor(["A"], [3], [1.0, 2.0, 3.0]))
    assert f == Factor(["A"], [2], [1.0, 2.0])
    assert f != Factor(["A"], [2], [1.0, 2.0 + 1e-12])  # equality is exact


def test_table_layout():
    f = Factor(["A", "B"], [2, 2], [[1, 2], [3, 40]])
    assert f.table() == (
        "A  B  phi(A, B)\n0  0          1\n0  1          2\n1  0          3\n1  1         40"
    )
    assert f.table("P").splitlines()[0] == "A  B  P(A, B)"
    g = Factor(["A"], [2], [1, 2], state_names={"A": ["no", "yes"]}) * f
    assert g.table().splitlines() == [
        "  A  B  phi(A, B)",
        " no  0          1",
        " no  1          2",
        "yes  0          6",
        "yes  1         80",
    ]


def test_state_names_checks_and_merging():
    one = Factor(["A"], [1], [2.0], state_names={"A": "only"})  # one name for one state
    assert one.state_names == {"A": ("only",)}
    with raises(TypeError, "state_names is a dict {variable: [names]}; got 5"):
        _check_names(5, {"A": 2})
    with raises(ValueError, "state_names names 'B', which is not a variable of ('A',)"):
        _check_names({"B": ["x"]}, {"A": 2})
    named = Factor(["A"], [2], [1.0, 2.0], state_names={"A": ["x", "y"]})
    plain = Factor(["B"], [2], [1.0, 2.0])
    assert (named * plain).state_names == {"A": ("x", "y")}
    assert (plain * named).state_names == {"A": ("x", "y")}
    assert (plain * plain).state_names == {}


def test_product_of_several_and_of_none():
    fs = [Factor([v], [2], [1.0, k]) for v, k in zip("ABC", (2.0, 3.0, 5.0), strict=True)]
    p = product(fs)
    assert p.variables == ("A", "B", "C")
    assert p[{"A": 1, "B": 1, "C": 1}] == 30.0
    empty = product([])
    assert empty.variables == () and empty.cardinality == () and empty.sum() == 1.0
