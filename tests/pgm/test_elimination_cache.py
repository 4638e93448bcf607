"""The fast path of variable elimination (issue 12): per-model caches, compiled plans, the shared
forward pass and the batch form, each against brute-force enumeration and the plain path."""

import gc
import itertools

import numpy as np
import pytest

import pgm
from pgm import Factor, GibbsDistribution, all_marginals, variable_elimination
from pgm.examples import ising_grid
from pgm.inference import elimination
from pgm.inference.elimination import _cache_of, _variable_elimination_plain


def random_model(seed, n_vars=6, n_factors=8, max_arity=4, low=0.1, high=4.0):
    """Random factors of arity 1 to ``max_arity`` over variables of 2 or 3 states."""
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
        factors.append(Factor(scope, shape, rng.uniform(low, high, shape)))
    return factors, card


def brute_query(factors, card, query, evidence=None):
    """P(x_Q | e) by enumerating every assignment, in log space (so wide factors are no problem)."""
    evidence = evidence or {}
    names = list(card)
    out = np.full([card[q] for q in query], -np.inf)
    for xs in itertools.product(*(range(card[v]) for v in names)):
        a = dict(zip(names, xs, strict=True))
        if any(a[v] != x for v, x in evidence.items()):
            continue
        w = sum(np.log(f[a]) for f in factors)
        i = tuple(a[q] for q in query)
        out[i] = np.logaddexp(out[i], w)
    return np.exp(out - np.logaddexp.reduce(out, axis=None))


def plans(model):
    """The plans the model's cache holds."""
    factors = list(model.factors) if hasattr(model, "factors") else list(model)
    return list(_cache_of(model, factors)._plans.values())


@pytest.mark.parametrize("seed", range(8))
def test_fast_path_matches_brute_force_on_random_higher_order_models(seed):
    factors, card = random_model(seed)
    names = list(card)
    rng = np.random.default_rng(seed)
    observed = [names[1], names[4]]
    # the same observed variables with different values in turn: the shared pass must follow them
    for values in ((0, 1), (1, 0), (0, 1), (card[names[1]] - 1, 0)):
        evidence = dict(zip(observed, values, strict=True))
        for q in names:
            if q in evidence:
                continue
            want = brute_query(factors, card, [q], evidence)
            got = variable_elimination(factors, q, evidence)
            assert got.variables == (q,)
            assert np.allclose(got.values, want, rtol=1e-10, atol=0)
            plain = _variable_elimination_plain(factors, q, evidence)
            assert np.allclose(got.values, plain.values, rtol=1e-12, atol=0)
        pair = [v for v in rng.permutation(names) if v not in evidence][:2]
        got = variable_elimination(factors, pair, evidence)
        assert got.variables == tuple(pair)
        assert np.allclose(got.values, brute_query(factors, card, pair, evidence), rtol=1e-10)
    for q in names:  # and without evidence
        got = variable_elimination(factors, [q])
        assert np.allclose(got.values, brute_query(factors, card, [q]), rtol=1e-10, atol=0)
    kept = plans(factors)
    assert kept and all(p.safe for p in kept)  # every answer above came from a plan
    assert any(p.shared > 0 for p in kept)  # and some began with the model's own pass


@pytest.mark.parametrize("evidence", [{}, {(3, 3): 1, (0, 5): 0}])
def test_fast_path_equals_the_plain_one_on_the_8x8_ising_grid(evidence):
    g = ising_grid(8, 8, coupling=0.4, field=0.1)
    free = [v for v in g.variables if v not in evidence]
    by_list = {v: variable_elimination(g.factors, [v], evidence) for v in free}
    by_model = {v: g.conditional([v], evidence) for v in free}
    batch = g.marginals(evidence=evidence)
    assert list(batch) == free
    for v in free:
        plain = _variable_elimination_plain(g.factors, [v], evidence)
        for got in (by_list[v], by_model[v], batch[v]):
            assert got.variables == (v,)
            assert np.allclose(got.values, plain.values, rtol=1e-12, atol=0)
    assert all(p.safe for p in plans(g)) and all(p.safe for p in plans(g.factors))
    shared = [p.shared for p in plans(g) if p.shared]
    assert len(shared) > len(free) / 2  # most queries start from the model's own pass


def test_a_list_changed_in_place_is_another_model():
    factors, card = random_model(7)
    before = variable_elimination(factors, ["X0"])
    assert np.allclose(before.values, brute_query(factors, card, ["X0"]))
    i = next(i for i, f in enumerate(factors) if "X0" in f.variables)
    f = factors[i]
    factors[i] = Factor(
        f.variables, f.cardinality, np.random.default_rng(0).uniform(1, 9, f.cardinality)
    )
    after = variable_elimination(factors, ["X0"])
    assert np.allclose(after.values, brute_query(factors, card, ["X0"]), rtol=1e-10)
    assert not np.allclose(after.values, before.values)  # the new factor matters
    factors.append(Factor(["X0"], [card["X0"]], np.arange(1.0, card["X0"] + 1)))
    again = variable_elimination(factors, ["X0"])
    assert np.allclose(again.values, brute_query(factors, card, ["X0"]), rtol=1e-10)


def test_a_freed_model_drops_its_cache_and_reused_ids_find_no_old_cache():
    def model(seed):
        return random_model(seed, n_vars=4, n_factors=5, max_arity=3)

    factors, card = model(1)
    variable_elimination(factors, ["X2"])
    key = tuple(map(id, factors))
    assert key in elimination._CACHES
    del factors
    gc.collect()
    assert key not in elimination._CACHES
    # New factors often land at the ids of freed ones: every answer must be the new model's.
    seen, reused = set(), 0
    for seed in range(30):
        factors, card = model(seed)
        ids = tuple(map(id, factors))
        reused += bool(seen & set(ids))
        seen |= set(ids)
        got = variable_elimination(factors, ["X0"], {"X3": 1})
        assert np.allclose(got.values, brute_query(factors, card, ["X0"], {"X3": 1}), rtol=1e-10)
        del factors
    assert len(elimination._CACHES) <= elimination.MAX_CACHED_MODELS


def test_gibbs_distributions_sharing_factors_keep_their_own_caches():
    factors, card = random_model(3)
    P = GibbsDistribution(factors)
    Q = GibbsDistribution(factors[:-1])
    q_card = {v: k for v, k in card.items() if any(v in f.variables for f in factors[:-1])}
    for v in q_card:
        assert np.allclose(P.marginal(v).values, brute_query(factors, card, [v]), rtol=1e-10)
        assert np.allclose(Q.marginal(v).values, brute_query(factors[:-1], q_card, [v]), rtol=1e-10)
    assert P._elimination_cache is not Q._elimination_cache


@pytest.mark.parametrize("seed", range(3))
def test_explicit_orders(seed):
    factors, card = random_model(seed + 40)
    names = list(card)
    rng = np.random.default_rng(seed)
    for q in names[:3]:
        hidden = [v for v in names if v != q]
        for order in (hidden, hidden[::-1], list(rng.permutation(hidden))):
            got = variable_elimination(factors, [q], order=order)
            assert np.allclose(got.values, brute_query(factors, card, [q]), rtol=1e-10)


def test_wide_factors_fall_back_to_the_plain_path():
    """Three factors each spanning a factor of 1e250: their product spans 1e750, wider than a float
    holds; the plan cannot bound it, so the plain path (which rescales and checks) answers."""
    table = [[1.0, 1e-250], [1e-250, 1.0]]
    factors = [
        Factor(["A", "B"], [2, 2], table),
        Factor(["B", "C"], [2, 2], table),
        Factor(["C", "D"], [2, 2], table),
        Factor(["D"], [2], [1.0, 1e-200]),
    ]
    card = {v: 2 for v in "ABCD"}
    for q in "ABCD":
        got = variable_elimination(factors, [q])
        assert np.allclose(got.values, brute_query(factors, card, [q]), rtol=1e-10, atol=0)
    assert not any(p.safe for p in plans(factors))


def test_models_with_zeros_take_the_plain_path():
    p = Factor(["A", "B"], [2, 2], [[0.5, 0.0], [0.2, 0.3]], allow_zero=True)
    q = Factor(["B", "C"], [2, 2], [[1.0, 2.0], [3.0, 4.0]])
    card = {"A": 2, "B": 2, "C": 2}
    for v in "AC":
        got = variable_elimination([p, q], [v], {"B": 1})
        with np.errstate(divide="ignore"):
            assert np.allclose(got.values, brute_query([p, q], card, [v], {"B": 1}), atol=1e-15)
    assert not any(pl.safe for pl in plans([p, q]))
    impossible = [Factor(["A"], [2], [0.0, 1.0], allow_zero=True), q]
    with pytest.raises(ValueError, match="probability zero"):
        variable_elimination(impossible, ["B"], {"A": 0})


def test_long_chains_are_recentred_by_powers_of_two():
    """A 300-spin chain: tables summed over up to 2^299 configurations (beyond 1e89), which the
    plan keeps in range by multiplying by powers of two; the marginals stay exact."""
    g = ising_grid(1, 300, coupling=0.7, field=0.3)
    sites = [(0, 0), (0, 150), (0, 299)]
    for v in sites:
        got = variable_elimination(g.factors, [v])
        assert np.allclose(
            got.values, _variable_elimination_plain(g.factors, [v]).values, rtol=1e-12
        )
    kept = plans(g.factors)
    assert all(p.safe for p in kept)
    assert any(s.shift for p in kept for s in p.steps)  # the recentring was needed
    # the zero-field chain's closed form: every spin is up or down with probability 1/2
    flat = ising_grid(1, 300, coupling=2.0)
    assert np.allclose(
        variable_elimination(flat.factors, [(0, 123)]).values, [0.5, 0.5], rtol=1e-12
    )


def test_gibbs_order_is_cached_per_evidence_set_and_restricted():
    g = ising_grid(4, 4, coupling=0.3)
    full = g.elimination_order(exclude=[(1, 1)])
    assert sorted(full) == sorted(v for v in g.variables if v != (1, 1))
    assert g.elimination_order(exclude=[(1, 1)]) == full
    assert g.elimination_order(exclude=[(1, 1)]) is not g.elimination_order(exclude=[(1, 1)])
    part = g.elimination_order([(0, 0), (3, 3), (2, 1)], exclude=[(1, 1)])
    assert part == [v for v in full if v in {(0, 0), (3, 3), (2, 1)}]
    with pytest.raises(ValueError, match="not in the model"):
        g.elimination_order(["nope"])
    with pytest.raises(ValueError, match="not in the model"):
        g.elimination_order(exclude=["nope"])


def test_batch_marginals():
    factors, card = random_model(11)
    P = GibbsDistribution(factors)
    evidence = {"X2": 1}
    got = P.marginals(["X5", "X0"], evidence)
    assert list(got) == ["X5", "X0"]
    for v, m in got.items():
        assert np.allclose(m.values, brute_query(factors, card, [v], evidence), rtol=1e-10)
    assert list(P.marginals()) == list(P.variables)
    assert list(all_marginals(factors, variables="X3")) == ["X3"]
    with pytest.raises(ValueError, match="also given as evidence"):
        P.marginals(["X2"], evidence)
    with pytest.raises(ValueError, match="in no factor"):
        pgm.all_marginals(factors, variables=["X9"])


def test_weakly_coupled_long_chain_would_overflow_without_recentring():
    """1300 nearly independent spins: each step about doubles the table (2^1300 > 1e308), so only
    the planned powers of two keep it finite."""
    g = ising_grid(1, 1300, coupling=0.01, field=0.02)
    for v in [(0, 1299), (0, 600)]:
        got = variable_elimination(g.factors, [v])
        assert np.isfinite(got.values).all()
        plain = _variable_elimination_plain(g.factors, [v])
        assert np.allclose(got.values, plain.values, rtol=1e-12)
    assert all(p.safe for p in plans(g.factors))


def test_queries_on_a_model_of_several_components():
    """Each component's pass ends in its own total; a query carries its axes up one of them."""
    factors, card = random_model(5, n_vars=4, n_factors=5, max_arity=3)
    other = [
        Factor(["Y0", "Y1"], [2, 3], np.arange(1.0, 7.0).reshape(2, 3)),
        Factor(["Y1", "Y2"], [3, 2], np.arange(2.0, 8.0).reshape(3, 2)),
    ]
    both, card = factors + other, card | {"Y0": 2, "Y1": 3, "Y2": 2}
    for query in (["Y1"], ["X0"], ["Y2", "X3"], ["X1", "Y0", "X2"]):
        got = variable_elimination(both, query)
        assert got.variables == tuple(query)
        assert np.allclose(got.values, brute_query(both, card, query), rtol=1e-10, atol=0)
    got = variable_elimination(both, ["X0"], {"Y1": 2})
    assert np.allclose(got.values, brute_query(both, card, ["X0"], {"Y1": 2}), rtol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_query_variables_on_one_path_to_the_root(seed):
    """Two or three query variables where one's step feeds the other's: axes carried together."""
    factors, card = random_model(seed + 60, n_vars=7, n_factors=9, max_arity=3)
    names = list(card)
    for query in itertools.islice(itertools.permutations(names, 2), 0, None, 5):
        got = variable_elimination(factors, list(query))
        assert np.allclose(got.values, brute_query(factors, card, list(query)), rtol=1e-10)
    triple = names[-3:]
    got = variable_elimination(factors, triple, {names[0]: 1})
    assert np.allclose(got.values, brute_query(factors, card, triple, {names[0]: 1}), rtol=1e-10)


def test_without_the_kept_pass_queries_resume_from_its_first_steps(monkeypatch):
    """A model whose own pass is too large to keep: each query runs the steps its order shares
    with the own pass itself, then its own; the answers are the same."""
    monkeypatch.setattr(elimination, "SHARED_PASS_ENTRIES", 0)
    factors, card = random_model(21)
    for evidence in ({}, {"X4": 1}):
        for q in card:
            if q in evidence:
                continue
            got = variable_elimination(factors, [q], evidence)
            assert np.allclose(got.values, brute_query(factors, card, [q], evidence), rtol=1e-10)
    kept = plans(factors)
    whole = max(len(p.steps) for p in kept if p.state is not None)  # the own passes' length
    resumed = [p.shared for p in kept if p.state is None]
    assert all(k < whole for k in resumed)  # none read the whole own pass (no path plans)
    assert any(resumed)  # but some started part-way, where their order begins as the own one
    assert _cache_of(factors, factors)._pass[2][len(factors) :] == []  # and nothing was kept


def test_too_wide_a_query_is_refused_by_name():
    g = ising_grid(6, 6)
    with pytest.raises(ValueError, match="induced width is too large"):
        variable_elimination(g.factors, list(g.variables)[:30])
