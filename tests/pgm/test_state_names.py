"""Optional state names (pgmpy's state_names): printed, accepted wherever a value is, kept by
operations, and the integers still work everywhere (issue 13)."""

import pytest

import pgm
from pgm import Factor
from pgm.examples import MAD_STATES, mutually_assured_destruction

NAMES = {"A": MAD_STATES, "B": MAD_STATES}


def test_names_are_accepted_beside_integers_in_every_routine():
    P = mutually_assured_destruction(state_names=True)
    plain = mutually_assured_destruction()
    named = {"A": "no attack", "B": "attack"}
    ints = {"A": 0, "B": 1}
    want = pgm.variable_elimination(plain, "C", ints)
    assert pgm.variable_elimination(P, "C", named).allclose(want)
    assert pgm.variable_elimination(P, "C", [("A", "no attack"), ("B", 1)]).allclose(want)
    assert pgm.all_marginals(P, named)["C"].allclose(want)
    assert pgm.JunctionTree(P, named).marginal("C").allclose(want)
    assert pgm.belief_propagation(P, named).marginal("C").allclose(want)  # a tree once clamped
    assert pgm.map_query(P, evidence=named) == pgm.map_query(plain, evidence=ints)
    assert pgm.max_marginals(P, named)["C"].allclose(pgm.max_marginals(plain, ints)["C"])
    assert pgm.mean_field(P, named).marginal("C").allclose(want)
    s = pgm.gibbs_sampling(P, 5, burn_in=0, evidence=named, seed=0)
    assert (s.samples[..., :2] == [0, 1]).all()
    assert P.conditional("C", named).allclose(want)
    assert P.probability({"A": "attack", "B": "attack", "C": 1}) == pytest.approx(
        plain.probability({"A": 1, "B": 1, "C": 1})
    )


def test_tables_print_names_and_operations_keep_them():
    P = mutually_assured_destruction(state_names=True)
    ab = P.factors[0]
    assert ab.state_names == NAMES
    assert ab.table().splitlines()[1].split() == ["no", "attack", "no", "attack", "10"]
    assert ab[{"A": "attack", "B": "attack"}] == 100.0
    product = ab * P.factors[1]
    assert product.state_names == {**NAMES, "C": MAD_STATES}
    for f in (
        product.marginalize("C"),
        product.maximize("C"),
        product.reduce({"C": "attack"}),
        product.transpose(["B", "A", "C"]).keep(["B", "A"]),
        product.normalize().marginalize("C"),
        product / product.marginalize("C"),
    ):
        assert f.state_names["A"] == MAD_STATES
    marginal = pgm.variable_elimination(P, "A")
    assert marginal.state_names == {"A": MAD_STATES}
    assert "no attack" in marginal.table() and "attack" in marginal.table()
    assert Factor("A", [2], [1.0, 2.0]).with_state_names(NAMES).state("A", "attack") == 1


def test_bad_names_are_refused_with_the_problem_named():
    with pytest.raises(ValueError, match="2 distinct strings"):
        Factor("A", [2], [1.0, 2.0], state_names={"A": ["on"]})
    with pytest.raises(ValueError, match="2 distinct strings"):
        Factor("A", [2], [1.0, 2.0], state_names={"A": ["on", "on"]})
    f = Factor("A", [2], [1.0, 2.0], state_names={"A": ["off", "on"]})
    with pytest.raises(ValueError, match=r"'maybe' of variable 'A' is not one of its states"):
        f[{"A": "maybe"}]
    with pytest.raises(ValueError, match="has no state names"):
        Factor("B", [2], [1.0, 2.0]).reduce({"B": "on"})
    with pytest.raises(ValueError, match="has no state names"):
        pgm.variable_elimination(mutually_assured_destruction(), "C", {"A": "attack"})
    g = Factor("A", [2], [1.0, 2.0], state_names={"A": ["no", "yes"]})
    with pytest.raises(ValueError, match="state names"):
        f * g
    with pytest.raises(ValueError, match="state names"):
        pgm.GibbsDistribution([f, g])
