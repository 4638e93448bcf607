"""Variable elimination against brute-force enumeration of the joint (no Factor products)."""

import itertools

import numpy as np
import pytest

from pgm import (
    Factor,
    all_marginals,
    elimination_order,
    log_partition_function,
    variable_elimination,
)
from pgm.examples import ising_grid, mutually_assured_destruction
from pgm.inference.elimination import MAX_TABLE_ENTRIES, order_cost


def random_model(seed, n_vars=5, n_factors=6, max_arity=3):
    rng = np.random.default_rng(seed)
    names = [f"X{i}" for i in range(n_vars)]
    card = {v: int(rng.integers(2, 4)) for v in names}
    factors = []
    for i in range(n_factors):
        arity = int(rng.integers(1, max_arity + 1))
        scope = list(rng.choice(names, size=arity, replace=False))
        if i < n_vars:  # every variable appears somewhere
            scope = list(dict.fromkeys([names[i], *scope]))[:max_arity]
        shape = [card[v] for v in scope]
        factors.append(Factor(scope, shape, rng.uniform(0.1, 4.0, shape)))
    return factors, card


def brute_joint(factors, card, evidence=None):
    """{assignment tuple: unnormalised weight} over all variables, by looping over assignments."""
    evidence = evidence or {}
    names = list(card)
    table = {}
    for xs in itertools.product(*(range(card[v]) for v in names)):
        a = dict(zip(names, xs, strict=True))
        if any(a[v] != x for v, x in evidence.items()):
            continue
        w = 1.0
        for f in factors:
            w *= f[a]
        table[xs] = w
    return names, table


def brute_query(factors, card, query, evidence=None):
    names, table = brute_joint(factors, card, evidence)
    out = np.zeros([card[q] for q in query])
    for xs, w in table.items():
        a = dict(zip(names, xs, strict=True))
        out[tuple(a[q] for q in query)] += w
    return out / out.sum()


@pytest.mark.parametrize("seed", range(8))
def test_single_and_multi_variable_queries(seed):
    factors, card = random_model(seed)
    names = list(card)
    for q in names:
        got = variable_elimination(factors, [q])
        assert got.variables == (q,)
        assert np.allclose(got.values, brute_query(factors, card, [q]), rtol=1e-10)
    query = [names[3], names[0]]
    got = variable_elimination(factors, query)
    assert got.variables == tuple(query)
    assert np.allclose(got.values, brute_query(factors, card, query), rtol=1e-10)


@pytest.mark.parametrize("seed", range(6))
def test_queries_with_evidence(seed):
    factors, card = random_model(seed + 100, n_vars=6, n_factors=7)
    names = list(card)
    evidence = {names[1]: card[names[1]] - 1, names[4]: 0}
    for query in ([names[0]], [names[2], names[5]]):
        got = variable_elimination(factors, query, evidence)
        assert np.allclose(got.values, brute_query(factors, card, query, evidence), rtol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_custom_order_gives_the_same_answer(seed):
    factors, card = random_model(seed + 200)
    names = list(card)
    hidden = names[1:]
    expected = brute_query(factors, card, [names[0]])
    for perm in (hidden, hidden[::-1], list(np.random.default_rng(seed).permutation(hidden))):
        got = variable_elimination(factors, [names[0]], order=perm)
        assert np.allclose(got.values, expected, rtol=1e-10)


@pytest.mark.parametrize("seed", range(6))
def test_log_partition_function_vs_brute_force(seed):
    factors, card = random_model(seed + 300)
    _, table = brute_joint(factors, card)
    assert log_partition_function(factors) == pytest.approx(np.log(sum(table.values())), rel=1e-12)
    names = list(card)
    evidence = {names[2]: 1}
    _, table = brute_joint(factors, card, evidence)
    assert log_partition_function(factors, evidence) == pytest.approx(
        np.log(sum(table.values())), rel=1e-12
    )
    order = names[::-1]
    assert log_partition_function(factors, order=order) == pytest.approx(
        log_partition_function(factors), rel=1e-12
    )


def test_example_2_1():
    P = mutually_assured_destruction()
    assert np.exp(log_partition_function(P.factors)) == pytest.approx(406740.0, rel=1e-12)
    joint = variable_elimination(P.factors, ["A", "B", "C"])
    assert joint[{"A": 1, "B": 1, "C": 1}] == pytest.approx(400000 / 406740, rel=1e-12)


def test_ising_chain_closed_form_beyond_float_range():
    # Zero-field open chain of n spins: sum over s of exp(J sum_i s_i s_{i+1}). Summing s_n first
    # gives sum_{s_n} exp(J s_{n-1} s_n) = 2 cosh J whatever s_{n-1} is; repeating down the chain,
    # Z = 2 (2 cosh J)^(n-1) = 2^n cosh(J)^(n-1).
    n, J = 400, 3.0
    g = ising_grid(1, n, coupling=J)
    expected = n * np.log(2.0) + (n - 1) * np.log(np.cosh(J))
    assert expected > 709  # exp would overflow
    assert log_partition_function(g.factors) == pytest.approx(expected, rel=1e-12)


def test_strongly_coupled_ising_grid_low_temperature_expansion():
    # 14 x 14, J = 3: the two ground states (all up, all down) have energy -J |E| with |E| = 364
    # edges, so log Z > 1092 and Z overflows a float. Excitations: flipping one corner spin breaks 2
    # bonds (weight e^{-4J}, 4 corners); anything else breaks >= 3 bonds (weight <= e^{-6J}). So
    # log Z = log 2 + 364 J + log(1 + 4 e^{-4J} + O(200 e^{-6J})), within 2e-5 of log 2 + 364 J + 4e^{-4J}.
    rows = cols = 14
    J = 3.0
    g = ising_grid(rows, cols, coupling=J)
    n_edges = rows * (cols - 1) + (rows - 1) * cols
    assert n_edges == 364
    log_z = log_partition_function(g.factors)
    assert np.isfinite(log_z) and log_z > 709
    leading = np.log(2.0) + n_edges * J
    assert log_z - leading == pytest.approx(4 * np.exp(-4 * J), abs=2e-5)
    assert log_z - leading > 0
    # and the per-spin marginal is still exactly 1/2 by symmetry
    assert variable_elimination(g.factors, [(7, 7)]).values == pytest.approx([0.5, 0.5])


def induced_width(factors, order):
    adj = {}
    for f in factors:
        for a in f.variables:
            adj.setdefault(a, set()).update(b for b in f.variables if b != a)
    width = 0
    for v in order:
        nb = adj.pop(v)
        width = max(width, len(nb))
        for a in nb:
            adj[a].discard(v)
            adj[a].update(nb - {a})
    return width


# The greedy heuristics reach the treewidth min(rows, cols) on small grids but not on larger ones
# (measured: width 8 on 7 x 7, 10 on 8 x 8, 19 on 14 x 14, 9 on 7 x 14), where they eat the grid from
# the corners along diagonals. Strict xfails: they document the gap the band orders close below.
_GREEDY_GAP = pytest.mark.xfail(
    strict=True, reason="greedy elimination order exceeds min(rows, cols) on larger grids"
)


@pytest.mark.parametrize(
    ("rows", "cols"),
    [
        (3, 9),
        (5, 5),
        (6, 4),
        (5, 12),
        (3, 20),
        pytest.param(7, 7, marks=_GREEDY_GAP),
        pytest.param(8, 8, marks=_GREEDY_GAP),
        pytest.param(7, 14, marks=_GREEDY_GAP),
    ],
)
def test_min_fill_order_on_grids(rows, cols):
    g = ising_grid(rows, cols)
    order = elimination_order(g.factors, heuristic="min-fill")
    assert sorted(order) == sorted(g.variables)
    assert induced_width(g.factors, order) <= min(rows, cols)


@pytest.mark.parametrize(("rows", "cols"), [(5, 5), (8, 8), (7, 14), (14, 7), (16, 16), (20, 20)])
def test_grid_order_is_never_worse_than_greedy_or_band(rows, cols):
    g = ising_grid(rows, cols)
    chosen = order_cost(g.factors, g.elimination_order())
    assert sorted(g.elimination_order()) == sorted(g.variables)
    greedy = order_cost(g.factors, elimination_order(g.factors, heuristic="min-fill"))
    bands = [order_cost(g.factors, o) for o in g.band_orders()]
    fits = [c for c in [greedy, *bands] if c.largest <= MAX_TABLE_ENTRIES]
    assert chosen.total <= min(c.total for c in fits)
    assert chosen.largest <= MAX_TABLE_ENTRIES
    assert min(b.width for b in bands) == min(rows, cols)  # the band orders reach the treewidth
    if rows == cols == 20:  # min-fill would build a 2^30-entry table here; the band needs 2^21
        assert greedy.largest > MAX_TABLE_ENTRIES and chosen.width == 20


def test_min_fill_on_a_chain_has_width_one():
    g = ising_grid(1, 12)
    assert induced_width(g.factors, elimination_order(g.factors)) == 1


def test_errors():
    P = mutually_assured_destruction()
    with pytest.raises(ValueError, match="also given as evidence"):
        variable_elimination(P.factors, ["A"], evidence={"A": 1})
    with pytest.raises(ValueError, match="'D'"):
        variable_elimination(P.factors, ["D"])
    with pytest.raises(ValueError, match="'D'"):
        variable_elimination(P.factors, ["A"], evidence={"D": 0})
    with pytest.raises(ValueError, match="not one of"):
        variable_elimination(P.factors, ["A"], evidence={"B": 2})
    with pytest.raises(ValueError, match="repeats"):
        variable_elimination(P.factors, ["A", "A"])
    with pytest.raises(ValueError, match="exactly once"):
        variable_elimination(P.factors, ["A"], order=["B"])
    with pytest.raises(ValueError, match="exactly once"):
        variable_elimination(P.factors, ["A"], order=["B", "B", "C"])
    # an order may list more variables than are summed out (a whole-model order): they are skipped
    assert variable_elimination(P.factors, ["A"], order=["A", "B", "C"]).allclose(
        variable_elimination(P.factors, ["A"])
    )
    with pytest.raises(ValueError, match="exactly once"):
        variable_elimination(P.factors, ["A"], order=["B", "Z"])
    with pytest.raises(ValueError, match="exactly once"):
        log_partition_function(P.factors, order=["A", "B"])
    with pytest.raises(ValueError, match="heuristic"):
        elimination_order(P.factors, heuristic="random")
    with pytest.raises(ValueError, match="cannot eliminate"):
        elimination_order(P.factors, eliminate=["Z"])


# -- all_marginals: the clique-tree pass against single-variable elimination (issue 15) ----------
def loopy_higher_order_model(seed):
    """Factors over 2-4 variables that close loops, with no unary factor on most variables."""
    rng = np.random.default_rng(seed)
    names = [f"X{i}" for i in range(6)]
    card = {v: int(rng.integers(2, 4)) for v in names}
    scopes = [names[0:3], names[2:5], [names[4], names[5], names[0]], [names[1], names[3]]]
    scopes.append(list(rng.choice(names, size=4, replace=False)))
    factors = [
        Factor(s, [card[v] for v in s], rng.uniform(0.1, 4.0, [card[v] for v in s])) for s in scopes
    ]
    return factors, card


@pytest.mark.parametrize("seed", range(6))
def test_all_marginals_match_single_variable_elimination_on_loopy_higher_order_models(seed):
    factors, card = loopy_higher_order_model(seed)
    names = list(card)
    for evidence in ({}, {names[2]: card[names[2]] - 1}, {names[0]: 0, names[4]: 1}):
        got = all_marginals(factors, evidence)
        assert set(got) == {v for v in names if v not in evidence}
        for v, marginal in got.items():
            want = variable_elimination(factors, [v], evidence)
            assert marginal.variables == (v,)
            assert np.allclose(marginal.values, want.values, rtol=1e-10, atol=0)
            assert np.allclose(marginal.values, brute_query(factors, card, [v], evidence))


def test_all_marginals_on_one_factor_over_three_variables():
    """Issue 13: the downward message over a separator variable no input holds (einsum error)."""
    f = Factor(["A", "B", "C"], [2, 2, 2], range(1, 9))
    got = all_marginals([f])
    for v in "ABC":
        assert np.allclose(got[v].values, f.keep([v]).normalize().values, rtol=1e-12)


def test_all_marginals_sees_impossible_evidence_in_a_part_no_belief_covers():
    """Found by the random-model property test: P(e) = 0 in a fully observed factor (its own
    component) was dropped, and all_marginals returned the other part's beliefs (or {})."""
    impossible = Factor(["x4"], [2], [0.0, 1.0], allow_zero=True)
    other = Factor(["x0"], [2], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"the evidence \{'x4': 0\} has probability zero"):
        all_marginals([impossible, other], {"x4": 0})
    with pytest.raises(ValueError, match="probability zero"):
        all_marginals([impossible], {"x4": 0})
    assert all_marginals([impossible], {"x4": 1}) == {}
    split = [Factor(["A", "B"], [2, 2], [[0.0, 0.0], [0.0, 1.0]], allow_zero=True), other]
    with pytest.raises(ValueError, match="probability zero"):
        all_marginals(split, {"A": 0})
