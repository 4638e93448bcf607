"""Variable elimination against brute-force enumeration and loop oracles, and values surviving
mutants changed (issue 15).

The oracles: the joint table by enumerating every assignment (marginals, conditionals, log Z,
backward sampling replayed with the same generator), greedy elimination orders recomputed from
scratch at every step, order costs by simulating the elimination graph, and the planned bounds
of the fast path recomputed from the module docstring's rule (every entry of a table built from
factors f, summed over S configurations, lies in [exp(-sum_f r_f), S]; a table whose bounds drift
more than SAFE_LOG_DRIFT off centre is multiplied by the power of two that recentres them).
"""

import gc
import itertools
import math
import re
import sys
import warnings

import numpy as np
import pytest

from pgm import (
    Factor,
    GibbsDistribution,
    all_marginals,
    elimination_order,
    log_partition_function,
    map_query,
    max_marginals,
    variable_elimination,
)
from pgm.examples import ising_grid, mutually_assured_destruction
from pgm.factor import cardinalities
from pgm.inference import elimination
from pgm.inference.elimination import (
    _cache_of,
    _logsumexp,
    _put,
    _run,
    _tables,
    _variable_elimination_plain,
    check_possible,
    forward_sample,
    order_cost,
)

# -- oracles ----------------------------------------------------------------------------------------


def random_model(seed, n_vars=5, n_factors=6, max_arity=3, low=0.2, high=3.0, zeros=False):
    """Random factors over variables of 2 to 4 states; each variable is in some factor."""
    rng = np.random.default_rng(seed)
    names = [f"V{i}" for i in range(n_vars)]
    card = {v: int(rng.integers(2, 5)) for v in names}
    factors = []
    for i in range(n_factors):
        arity = int(rng.integers(1, max_arity + 1))
        scope = [str(v) for v in rng.choice(names, size=arity, replace=False)]
        if i < n_vars:
            scope = list(dict.fromkeys([names[i], *scope]))[:max_arity]
        shape = [card[v] for v in scope]
        values = rng.uniform(low, high, shape)
        if zeros and i % 2 == 0:
            values[tuple(0 for _ in shape)] = 0.0
        factors.append(Factor(scope, shape, values, allow_zero=zeros))
    return factors, {v: card[v] for v in names}


def joint(factors, card):
    """The unnormalised joint table, axes in ``card``'s order (by enumeration)."""
    names = list(card)
    out = np.ones([card[v] for v in names])
    for xs in itertools.product(*(range(card[v]) for v in names)):
        a = dict(zip(names, xs, strict=True))
        out[xs] = math.prod(f[a] for f in factors)
    return out


def brute(factors, card, query, evidence=None):
    """P(x_Q | e) by enumeration, axes in ``query`` order."""
    names = list(card)
    t = joint(factors, card)
    for v, x in (evidence or {}).items():
        index = [slice(None)] * len(names)
        index[names.index(v)] = x
        keep = np.zeros_like(t)
        keep[tuple(index)] = t[tuple(index)]
        t = keep
    drop = tuple(i for i, v in enumerate(names) if v not in query)
    m = t.sum(axis=drop)
    kept = [v for v in names if v in query]
    m = np.transpose(m, [kept.index(q) for q in query])
    return m / m.sum()


def brute_log_z(factors, card, evidence=None):
    total = brute_unnormalised_total(factors, card, evidence)
    return math.log(total) if total > 0 else -math.inf


def brute_unnormalised_total(factors, card, evidence=None):
    names = list(card)
    total = 0.0
    for xs in itertools.product(*(range(card[v]) for v in names)):
        a = dict(zip(names, xs, strict=True))
        if any(a[v] != x for v, x in (evidence or {}).items()):
            continue
        total += math.prod(f[a] for f in factors)
    return total


def simulate_cost(factors, order, exclude=()):
    """(width, total, largest) of eliminating ``order`` on the interaction graph."""
    card = {v: k for f in factors for v, k in zip(f.variables, f.cardinality, strict=True)}
    adj = {}
    for f in factors:
        scope = [v for v in f.variables if v not in set(exclude)]
        for a in scope:
            adj.setdefault(a, set()).update(b for b in scope if b != a)
    width = total = largest = 0
    for v in order:
        nb = adj.pop(v)
        size = card[v] * math.prod(card[u] for u in nb)
        width, total, largest = max(width, len(nb)), total + size, max(largest, size)
        for a in nb:
            adj[a] = (adj[a] | nb) - {a, v}
    return width, total, largest


def greedy_oracle(factors, todo, heuristic, exclude=()):
    """The greedy order, every cost recomputed from the current graph at every step."""
    card = {}
    for f in factors:
        for v, k in zip(f.variables, f.cardinality, strict=True):
            card.setdefault(v, k)
    rank = {v: i for i, v in enumerate(card)}
    adj = {}
    for f in factors:
        scope = [v for v in f.variables if v not in set(exclude)]
        for a in scope:
            adj.setdefault(a, set()).update(b for b in scope if b != a)
    left, order = list(todo), []
    while left:

        def cost(v):
            nb = adj[v]
            weight = card[v] * math.prod(card[u] for u in nb)
            fill = sum(
                1 for a, b in itertools.combinations(sorted(nb, key=rank.get), 2) if b not in adj[a]
            )
            if heuristic == "min-degree":
                return (len(nb), weight, rank[v])
            if heuristic == "min-weight":
                return (weight, len(nb), rank[v])
            return (fill, weight, rank[v])

        v = min(left, key=cost)
        left.remove(v)
        nb = adj.pop(v)
        for a in nb:
            adj[a] = (adj[a] | nb) - {a, v}
        order.append(v)
    return order


def named_model():
    """Example 2.1 with state names on A."""
    P = mutually_assured_destruction()
    names = {"A": ["calm", "attack"]}
    return [Factor(f.variables, f.cardinality, f.values, state_names=names) for f in P.factors]


# -- forward sampling -------------------------------------------------------------------------------


def replay_forward_sample(factors, card, variables, n, seed, order):
    """Backward sampling by the inverse CDF of P(x_v | the variables eliminated after v), with
    the conditionals from the joint table and the generator's draws replayed: one (n, 1) draw
    per variable, last eliminated first."""
    names = list(card)
    t = joint(factors, card)
    rng = np.random.default_rng(seed)
    out = np.zeros((n, len(variables)), dtype=np.int64)
    col = {v: i for i, v in enumerate(variables)}
    for i in reversed(range(len(order))):
        v, later = order[i], list(order[i + 1 :])
        keep = [v, *later]
        m = t.sum(axis=tuple(j for j, u in enumerate(names) if u not in keep))
        kept = [u for u in names if u in keep]
        m = np.transpose(m, [kept.index(u) for u in later] + [kept.index(v)])
        p = m[tuple(out[:, col[u]] for u in later)] if later else np.broadcast_to(m, (n, card[v]))
        cdf = np.cumsum(p, axis=1)
        u = rng.random((n, 1)) * cdf[:, -1:]
        out[:, col[v]] = (cdf < u).sum(axis=1)
    return out


@pytest.mark.parametrize("seed", range(3))
def test_forward_sample_is_backward_sampling_of_the_exact_conditionals(seed):
    factors, card = random_model(seed + 10, n_vars=5, n_factors=5, max_arity=3)
    variables = list(card)[::-1]  # columns in another order than the model's
    order = list(np.random.default_rng(seed).permutation(list(card)))
    order = [str(v) for v in order]
    got = forward_sample(factors, variables, 400, np.random.default_rng(seed), order=order)
    assert got.dtype == np.int64 and got.shape == (400, 5)
    want = replay_forward_sample(factors, card, variables, 400, seed, order)
    assert np.array_equal(got, want)
    # the default order is the model's elimination order
    default = elimination_order(factors)
    got = forward_sample(factors, variables, 300, np.random.default_rng(seed + 1))
    assert np.array_equal(
        got, replay_forward_sample(factors, card, variables, 300, seed + 1, default)
    )


def test_forward_sample_frequencies_match_the_joint():
    factors, card = random_model(3, n_vars=3, n_factors=3, max_arity=3)
    names = list(card)
    x = forward_sample(factors, names, 20000, np.random.default_rng(0))
    p = joint(factors, card)
    p = p / p.sum()
    counts = np.zeros(p.shape)
    np.add.at(counts, tuple(x.T), 1)
    assert np.abs(counts / len(x) - p).max() < 0.02
    # a GibbsDistribution's sampler draws the same way when its joint is too large to list
    assert forward_sample(GibbsDistribution(factors), names, 5, np.random.default_rng(1)).shape == (
        5,
        3,
    )


class Fixed:
    """A generator whose uniforms are given: draws at the CDF's boundaries."""

    def __init__(self, draws):
        self.draws = list(draws)

    def random(self, shape):
        return np.full(shape, self.draws.pop(0))


def test_forward_sample_takes_the_first_state_whose_cdf_reaches_the_draw():
    f = Factor(["A"], [3], [1.0, 1.0, 2.0])  # cdf (1, 2, 4) / 4
    for r, want in ((0.0, 0), (0.25, 0), (0.2500001, 1), (0.5, 1), (0.75, 2), (0.999, 2)):
        assert forward_sample([f], ["A"], 1, Fixed([r]))[0, 0] == want
    g = Factor(["A", "B"], [2, 2], [[1.0, 3.0], [2.0, 2.0]])  # P(B) = (3, 5) / 8
    x = forward_sample([g], ["B", "A"], 1, Fixed([3 / 8, 0.5]), order=["A", "B"])
    assert x.tolist() == [[0, 1]]  # B at its cdf's first step, then A | B = 0 from (1, 2) / 3


def test_forward_sample_checks_its_order_and_names_itself():
    factors, card = random_model(1, n_vars=3, n_factors=3)
    with pytest.raises(ValueError, match="elimination order must list each of"):
        forward_sample(factors, list(card), 2, np.random.default_rng(0), order=["V0", "V1"])
    with pytest.raises(ValueError, match="^forward sampling needs at least one factor$"):
        forward_sample([], [], 2, np.random.default_rng(0))
    with pytest.raises(TypeError, match="^forward sampling needs a GibbsDistribution"):
        forward_sample(3, [], 2, np.random.default_rng(0))
    # a grid site is one variable of an order, as everywhere
    g = ising_grid(1, 2, coupling=0.5)
    x = forward_sample(
        g.factors, list(g.variables), 3, np.random.default_rng(0), order=[(0, 1), (0, 0)]
    )
    assert x.shape == (3, 2)


# -- messages naming the routine ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda f: variable_elimination(f, "A"), "variable elimination"),
        (lambda f: _variable_elimination_plain(f, "A"), "variable elimination"),
        (lambda f: all_marginals(f), "all_marginals"),
        (lambda f: log_partition_function(f), "log_partition_function"),
        (lambda f: elimination_order(f), "elimination_order"),
        (lambda f: order_cost(f, []), "order_cost"),
    ],
)
def test_every_routine_names_itself_when_given_no_factors(call, name):
    with pytest.raises(ValueError, match=f"^{name} needs at least one factor$"):
        call([])
    with pytest.raises(TypeError, match=f"^{name} needs a GibbsDistribution, a Factor or a list"):
        call("AB")


def test_zero_probability_messages_name_the_routine_and_the_evidence():
    p = Factor(["A", "B"], [2, 2], [[0.0, 1.0], [2.0, 3.0]], allow_zero=True)
    q = Factor(["B", "C"], [2, 2], [[0.0, 2.0], [1.0, 1.0]], allow_zero=True)
    ev = {"A": 0, "B": 0}
    tail = r"has probability zero under the model, so P\(x \| e\) is undefined$"
    for routine, call in (
        ("variable elimination", lambda: variable_elimination([p, q], "C", ev)),
        ("variable elimination", lambda: _variable_elimination_plain([p, q], "C", ev)),
        ("all_marginals", lambda: all_marginals([p, q], ev)),
        ("Gibbs sampling", lambda: check_possible([p, q], ev, "Gibbs sampling")),
    ):
        with pytest.raises(
            ValueError, match=rf"^{routine}: the evidence \{{'A': 0, 'B': 0\}} " + tail
        ):
            call()
    assert log_partition_function([p, q], ev) == -math.inf
    check_possible([p, q], {"A": 1}, "Gibbs sampling")  # possible evidence passes
    # a model without zeros is never checked; one too wide for elimination is let through
    check_possible(ising_grid(2, 2).factors, {(0, 0): 1}, "mean field")
    # every assignment impossible, no evidence
    r = Factor(["A"], [2], [0.0, 0.0], allow_zero=True)
    with pytest.raises(
        ValueError, match=r"^variable elimination: every assignment has probability zero"
    ):
        variable_elimination([r, q], "B")


def test_a_zero_message_passed_on_gives_zero_not_an_error():
    """Evidence that zeroes a table whose message then feeds later steps: log Z = -inf, and the
    queries refuse the evidence by name."""
    a = Factor(["E", "A"], [2, 2], [[0.0, 0.0], [1.0, 2.0]], allow_zero=True)
    b = Factor(["A", "B"], [2, 2], [[1.0, 2.0], [3.0, 4.0]])
    c = Factor(["B", "C"], [2, 2], [[1.0, 5.0], [2.0, 1.0]])
    d = Factor(["C", "D"], [2, 2], [[2.0, 1.0], [1.0, 3.0]])
    fs = [a, b, c, d]
    for order in (["A", "B", "C", "D"], ["A", "B", "D", "C"], None):
        assert log_partition_function(fs, {"E": 0}, order=order) == -math.inf
    with pytest.raises(ValueError, match="^variable elimination: the evidence"):
        variable_elimination(fs, ["D"], {"E": 0}, order=["A", "B", "C"])
    with pytest.raises(ValueError, match="^variable elimination: the evidence"):
        variable_elimination(fs, ["D"], {"E": 0, "A": 1})
    z = brute_unnormalised_total(fs, {v: 2 for v in "EABCD"}, {"E": 1})
    assert log_partition_function(fs, {"E": 1}) == pytest.approx(math.log(z), rel=1e-12)


def test_a_fully_observed_zero_factor_makes_the_evidence_impossible():
    z = Factor(["A", "B"], [2, 2], [[1.0, 0.0], [2.0, 3.0]], allow_zero=True)
    g = Factor(["B", "C"], [2, 2], [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ValueError, match=r"^variable elimination: the evidence \{'A': 0, 'B': 1\}"):
        variable_elimination([z, g], ["C"], {"A": 0, "B": 1})
    with pytest.raises(ValueError, match=r"^variable elimination: the evidence"):
        variable_elimination([z, g], [], {"A": 0, "B": 1})
    assert log_partition_function([z, g], {"A": 0, "B": 1}) == -math.inf
    got = variable_elimination([z, g], ["C"], {"A": 1, "B": 1})
    assert np.allclose(got.values, [3 / 7, 4 / 7], rtol=1e-12)


# -- inputs: state names, grid sites, the empty query --------------------------------------------


def test_state_names_are_read_in_evidence_and_kept_in_every_result():
    fs = named_model()
    P = mutually_assured_destruction()
    for model in (fs, GibbsDistribution(fs)):
        want = variable_elimination(P, ["C"], {"A": 1}).values
        for got in (
            variable_elimination(model, ["C"], {"A": "attack"}),
            _variable_elimination_plain(model, ["C"], {"A": "attack"}),
        ):
            assert np.allclose(got.values, want, rtol=1e-12)
        assert variable_elimination(model, "A").state_names == {"A": ("calm", "attack")}
        assert _variable_elimination_plain(model, "A").state_names == {"A": ("calm", "attack")}
        plain_order = variable_elimination(model, "A", order=["B", "C"])
        assert plain_order.state_names == {"A": ("calm", "attack")}
        m = all_marginals(model, {"B": 1})
        assert m["A"].state_names == {"A": ("calm", "attack")}
        m = all_marginals(model, {"A": "attack"}, variables=["C"])
        assert np.allclose(m["C"].values, want, rtol=1e-12)
        assert log_partition_function(model, {"A": "attack"}) == pytest.approx(
            log_partition_function(P, {"A": 1}), rel=1e-12
        )


def test_evidence_in_the_wrong_form_is_named_as_evidence():
    P = mutually_assured_destruction()
    with pytest.raises(TypeError, match="^an evidence is a dict"):
        variable_elimination(P.factors, "A", ("B", 1))
    with pytest.raises(ValueError, match="'D', which is not a variable of the model"):
        variable_elimination(P.factors, "A", {"D": 1})


def test_a_grid_site_is_one_variable_wherever_variables_are_expected():
    g = ising_grid(2, 2, coupling=0.4, field=0.2)
    card = {v: 2 for v in g.variables}
    want = brute(g.factors, card, [(0, 1)])
    assert np.allclose(variable_elimination(g.factors, (0, 1)).values, want, rtol=1e-12)
    assert np.allclose(_variable_elimination_plain(g.factors, (0, 1)).values, want, rtol=1e-12)
    m = all_marginals(g.factors, variables=(0, 1))
    assert list(m) == [(0, 1)] and np.allclose(m[(0, 1)].values, want, rtol=1e-12)
    # an order of one site, given bare
    h = ising_grid(1, 2, coupling=0.4, field=0.2)
    two = {v: 2 for v in h.variables}
    got = variable_elimination(h.factors, [(0, 0)], order=(0, 1))
    assert np.allclose(got.values, brute(h.factors, two, [(0, 0)]), rtol=1e-12)
    assert elimination_order(g.factors, exclude=(0, 0)) == elimination_order(
        g.factors, exclude=[(0, 0)]
    )
    assert (0, 0) not in elimination_order(g.factors, exclude=(0, 0))
    assert elimination_order(g.factors, eliminate=(1, 1)) == [(1, 1)]


def test_the_empty_query_is_the_scalar_one():
    factors, _ = random_model(2)
    for got in (variable_elimination(factors, []), _variable_elimination_plain(factors, [])):
        assert got.variables == () and float(got.values) == 1.0
    got = variable_elimination(factors, [], {"V0": 1})
    assert got.variables == () and float(got.values) == 1.0


def test_results_allow_zero_exactly_where_a_probability_is_zero():
    f = Factor(["A", "B"], [3, 2], [[0.0, 0.0], [1.0, 2.0], [3.0, 1.0]], allow_zero=True)
    got = variable_elimination([f], "A")
    assert got.values.tolist() == [0.0, 3 / 7, 4 / 7] and got.allow_zero is True
    assert variable_elimination([f], "B").allow_zero is False
    assert all_marginals([f])["A"].allow_zero is True
    assert all_marginals([f])["B"].allow_zero is False
    one = Factor(["A", "U"], [2, 1], [[1.0], [3.0]])  # U has a single state: P(U = 0) = 1
    assert variable_elimination([one], "U").allow_zero is False
    assert variable_elimination([one], "A").allow_zero is False


# -- all_marginals ----------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_all_marginals_of_chosen_variables_in_the_order_asked(seed):
    factors, card = random_model(seed + 30, n_vars=6, n_factors=7)
    ev = {"V2": 1}
    got = all_marginals(factors, ev, variables=["V5", "V0", "V3"])
    assert list(got) == ["V5", "V0", "V3"]
    for v, m in got.items():
        assert m.variables == (v,)
        assert np.allclose(m.values, brute(factors, card, [v], ev), rtol=1e-10, atol=0)
    every = all_marginals(factors, ev)
    assert list(every) == [v for v in cardinalities(factors) if v != "V2"]
    assert list(all_marginals(factors, variables="V4")) == ["V4"]
    order = ["V5", "V4", "V3", "V1", "V0"]
    again = all_marginals(factors, ev, order=order)
    for v in every:
        assert np.allclose(again[v].values, brute(factors, card, [v], ev), rtol=1e-10, atol=0)


def test_all_marginals_refuses_unknown_observed_and_misordered_variables():
    factors, _ = random_model(4)
    with pytest.raises(ValueError, match=r"^all_marginals: variable 'X9' is in no factor$"):
        all_marginals(factors, variables=["V1", "X9"])
    with pytest.raises(
        ValueError, match=r"^all_marginals: variable 'V1' is also given as evidence$"
    ):
        all_marginals(factors, {"V1": 0}, variables=["V0", "V1"])
    with pytest.raises(ValueError, match="elimination order must list each of"):
        all_marginals(factors, order=["V0", "nope"])
    with pytest.raises(ValueError, match="elimination order must list each of"):
        all_marginals(factors, {"V1": 0}, order=["V0", "V2"])


def test_max_marginals_and_map_without_an_order_and_without_divide_warnings():
    f = Factor(["A", "B"], [2, 3], [[0.0, 4.0, 1.0], [2.0, 0.0, 3.0]], allow_zero=True)
    g = Factor(["B", "C"], [3, 2], [[1.0, 0.0], [2.0, 1.0], [0.0, 5.0]], allow_zero=True)
    card = {"A": 2, "B": 3, "C": 2}
    t = joint([f, g], card)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = max_marginals([f, g], {"C": 1})
        best = map_query([f, g], evidence={"C": 1})
    tc = t[:, :, 1] / t[:, :, 1].sum()
    assert np.allclose(m["A"].values, tc.max(axis=1), rtol=1e-12)
    assert np.allclose(m["B"].values, tc.max(axis=0), rtol=1e-12)
    a, b = np.unravel_index(np.argmax(tc), tc.shape)
    assert best.assignment == {"A": int(a), "B": int(b)}
    assert best.probability == pytest.approx(tc.max(), rel=1e-12)


# -- the own order of a GibbsDistribution, and the caches ------------------------------------------


class Spied(GibbsDistribution):
    """A GibbsDistribution that records the orders asked of it."""

    def __init__(self, factors):
        super().__init__(factors)
        self.asked = []

    def elimination_order(self, eliminate=None, exclude=()):
        self.asked.append(sorted(map(str, exclude)))
        return super().elimination_order(eliminate, exclude)


def test_queries_on_a_gibbs_distribution_use_its_own_order_and_cache():
    factors, card = random_model(6, n_vars=5, n_factors=6)
    P = Spied(factors)
    key = tuple(map(id, P.factors))
    got = variable_elimination(P, ["V1"], {"V3": 0})
    assert np.allclose(got.values, brute(factors, card, ["V1"], {"V3": 0}), rtol=1e-10)
    assert P.asked == [["V3"]]
    all_marginals(P, {"V0": 1})
    assert P.asked[-1] == ["V0"]
    _variable_elimination_plain(P, ["V2"])
    assert P.asked[-1] == []
    assert len(P.asked) == 3
    all_marginals(P, order=["V4", "V3", "V2", "V1", "V0"])  # an order given: none asked
    assert len(P.asked) == 3
    assert key not in elimination._CACHES  # the model's own cache answered, not the list one
    assert P._elimination_cache._plans  # and kept the plans


def count_calls(monkeypatch, name):
    calls = []
    real = getattr(elimination, name)

    def spy(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(elimination, name, spy)
    return calls


def test_a_list_models_order_plans_and_initial_tables_are_found_once(monkeypatch):
    factors, card = random_model(8, n_vars=6, n_factors=7)
    cache = _cache_of(factors, factors)
    assert _cache_of(factors, factors) is cache
    orders = count_calls(monkeypatch, "elimination_order")
    planned = count_calls(monkeypatch, "_plan")
    tables = count_calls(monkeypatch, "_tables")
    for _ in range(3):
        for q in (["V0"], ["V5", "V1"]):
            got = variable_elimination(factors, q, {"V2": 1})
            assert np.allclose(got.values, brute(factors, card, q, {"V2": 1}), rtol=1e-10)
    assert len(orders) == 1 and len(tables) == 1
    n_plans = len(planned)
    order = [v for v in reversed(list(card)) if v not in ("V0", "V2")]
    for _ in range(3):
        got = variable_elimination(factors, ["V0"], {"V2": 1}, order=order)
        assert np.allclose(got.values, brute(factors, card, ["V0"], {"V2": 1}), rtol=1e-10)
    assert len(planned) == n_plans + 1  # one plan for the caller's order, kept
    assert (("V0",), frozenset({"V2"}), tuple(order)) in cache._plans
    got = variable_elimination(factors, ["V0"], {"V2": 0})  # new values: the pass is redone
    assert np.allclose(got.values, brute(factors, card, ["V0"], {"V2": 0}), rtol=1e-10)
    assert len(tables) == 2 and len(orders) == 1
    # the orders of a cache with a finder of its own: asked once per set of observed variables
    asked = []

    def find(free, observed):
        asked.append((list(free), list(observed)))
        return list(free)

    fresh = elimination.EliminationCache(factors)
    first = fresh.order(factors, ["V3"], find)
    assert fresh.order(factors, ["V3"], find) is first
    free = [v for v in cardinalities(factors) if v != "V3"]
    assert asked == [(free, ["V3"])]
    assert first == free
    assert fresh.order(factors, ()) == elimination_order(factors)


def test_different_queries_with_orders_of_their_own_get_their_own_plans():
    factors, card = random_model(9, n_vars=5, n_factors=6)
    for q in card:
        hidden = [v for v in card if v != q]
        for order in (hidden, hidden[::-1]):
            got = variable_elimination(factors, [q], order=order)
            assert np.allclose(got.values, brute(factors, card, [q]), rtol=1e-10)


def test_caches_of_list_models_are_bounded_oldest_first_and_freed_with_their_factors():
    keep = []
    for seed in range(elimination.MAX_CACHED_MODELS + 3):
        factors, _ = random_model(seed, n_vars=3, n_factors=3)
        variable_elimination(factors, ["V0"])
        keep.append(factors)
    assert len(elimination._CACHES) <= elimination.MAX_CACHED_MODELS
    assert tuple(map(id, keep[-1])) in elimination._CACHES
    assert tuple(map(id, keep[0])) not in elimination._CACHES
    # freeing a model (every one of its factors) drops its entry, quietly
    seen = []
    hook, sys.unraisablehook = sys.unraisablehook, seen.append
    try:
        key = tuple(map(id, keep[-1]))
        del keep[-1], factors
        gc.collect()
    finally:
        sys.unraisablehook = hook
    assert key not in elimination._CACHES
    # factors freed together by the cycle collector: every one's callback runs, the first drops
    # the entry and the others find it gone
    factors, _ = random_model(99, n_vars=3, n_factors=3)
    variable_elimination(factors, ["V1"])
    key = tuple(map(id, factors))
    cycle = [factors]
    cycle.append(cycle)
    sys.unraisablehook = seen.append
    gc.disable()
    try:
        del factors, cycle
        assert key in elimination._CACHES
        gc.collect()
    finally:
        gc.enable()
        sys.unraisablehook = hook
    assert key not in elimination._CACHES
    assert seen == []


def test_put_drops_the_oldest_entry_at_the_limit():
    store = {}
    for k in range(5):
        _put(store, k, str(k), 3)
        assert len(store) == min(k + 1, 3)
    assert store == {2: "2", 3: "3", 4: "4"}
    _put(store, 9, None, 4)  # below the limit: nothing dropped
    assert list(store) == [2, 3, 4, 9]


# -- elimination orders and their costs ------------------------------------------------------------


def test_order_cost_of_a_chain_and_of_independent_variables():
    a = Factor(["A", "B"], [2, 3], np.ones((2, 3)))
    b = Factor(["B", "C"], [3, 4], np.ones((3, 4)))
    assert order_cost([a, b], ["A", "B", "C"]) == (1, 2 * 3 + 3 * 4 + 4, 12)
    assert order_cost([a, b], ["B", "A", "C"]) == (2, 24 + 8 + 4, 24)
    assert order_cost([a, b], ["A", "C"], exclude=["B"]) == (0, 2 + 4, 4)
    single = [Factor(["A"], [2], [1.0, 2.0]), Factor(["B"], [3], [1.0, 2.0, 3.0])]
    assert order_cost(single, ["A", "B"]) == (0, 5, 3)
    assert order_cost(single, []) == (0, 0, 0)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("heuristic", ["min-fill", "min-weight", "min-degree"])
def test_greedy_orders_match_a_from_scratch_greedy(seed, heuristic):
    factors, card = random_model(seed + 50, n_vars=8, n_factors=10, max_arity=3)
    names = list(card)
    want = greedy_oracle(factors, names, heuristic)
    assert elimination_order(factors, heuristic=heuristic) == want
    sub = names[1::2]
    assert elimination_order(factors, sub, heuristic=heuristic) == greedy_oracle(
        factors, sub, heuristic
    )
    ex = [names[0], names[3]]
    rest = [v for v in names if v not in ex]
    got = elimination_order(factors, heuristic=heuristic, exclude=ex)
    assert got == greedy_oracle(factors, rest, heuristic, exclude=ex)
    assert order_cost(factors, got, ex) == simulate_cost(factors, got, ex)
    assert order_cost(factors, want) == simulate_cost(factors, want)


def test_natural_order_and_the_order_arguments_checks():
    factors, _ = random_model(5, n_vars=5, n_factors=6)
    names = list(cardinalities(factors))
    assert elimination_order(factors, heuristic="natural") == names
    assert elimination_order(factors, ["V3", "V1", "V3"], heuristic="natural") == ["V3", "V1"]
    assert elimination_order(factors, heuristic="natural", exclude=["V2"]) == [
        v for v in names if v != "V2"
    ]
    with pytest.raises(ValueError, match=r"^cannot both eliminate and exclude 'V1'$"):
        elimination_order(factors, ["V0", "V1"], exclude=["V1"])
    with pytest.raises(ValueError, match=r"^cannot eliminate 'Q': no factor mentions it$"):
        elimination_order(factors, ["Q"])
    with pytest.raises(ValueError, match=r"^unknown elimination heuristic 'best'; choose one of"):
        elimination_order(factors, heuristic="best")


def auto_oracle(factors, todo, exclude, candidates, small, large):
    greedy = greedy_oracle(factors, todo, "min-fill", exclude)
    if simulate_cost(factors, greedy, exclude)[2] <= small:
        return greedy
    options = [greedy, list(todo)]
    for c in candidates:
        c = [v for v in c if v in set(todo)]
        if len(set(c)) == len(c) == len(todo):
            options.append(c)
    costs = [simulate_cost(factors, o, exclude) for o in options]
    keys = [(c[2] > large, c[1]) for c in costs]
    return options[keys.index(min(keys))]


@pytest.mark.parametrize("seed", range(8))
def test_auto_takes_the_cheapest_of_min_fill_natural_and_the_candidates(seed, monkeypatch):
    monkeypatch.setattr(elimination, "SMALL_TABLE_ENTRIES", 0)  # always compare
    factors, card = random_model(seed + 70, n_vars=7, n_factors=9, max_arity=3)
    names = list(card)
    rng = np.random.default_rng(seed)
    ex = [names[seed % 7]]
    todo = [v for v in names if v not in ex]
    cands = [[str(v) for v in rng.permutation(names)] for _ in range(4)]  # excluded ones skipped
    cands.append(todo[:-1])  # too short: ignored
    cands.append([*todo[:-1], todo[0]])  # a repeat: ignored
    big = elimination.MAX_TABLE_ENTRIES
    want = auto_oracle(factors, todo, ex, cands, 0, big)
    assert elimination_order(factors, exclude=ex, candidates=cands) == want
    assert elimination_order(factors, candidates=cands[:2]) == auto_oracle(
        factors, names, [], cands[:2], 0, big
    )


def chain78():
    """A model on which the natural order builds fewer entries (584) but min-fill (603) a smaller
    largest table (288 vs 192); the candidate below builds 534, its largest 288."""
    rng = np.random.default_rng(78)
    names = [f"V{i}" for i in range(7)]
    card = {v: int(rng.integers(2, 5)) for v in names}
    factors = []
    for i in range(9):
        k = int(rng.integers(2, 4))
        scope = [str(v) for v in rng.choice(names, size=k, replace=False)]
        if i < 7:
            scope = list(dict.fromkeys([names[i], *scope]))
        shape = [card[v] for v in scope]
        factors.append(Factor(scope, shape, rng.uniform(0.5, 2, shape)))
    return factors


def test_auto_compares_only_above_the_small_table_size_and_refuses_tables_above_the_limit(
    monkeypatch,
):
    factors = chain78()
    greedy = elimination_order(factors, heuristic="min-fill")
    natural = list(GibbsDistribution(factors).variables)
    assert simulate_cost(factors, greedy)[1:] == (603, 288)
    assert simulate_cost(factors, natural)[1:] == (584, 192)
    cand = ["V4", "V3", "V0", "V1", "V5", "V2", "V6"]
    assert simulate_cost(factors, cand)[1:] == (534, 288)
    monkeypatch.setattr(elimination, "SMALL_TABLE_ENTRIES", 288)  # min-fill's largest: small
    assert elimination_order(factors) == greedy
    monkeypatch.setattr(elimination, "SMALL_TABLE_ENTRIES", 287)
    assert elimination_order(factors) == natural
    assert elimination_order(factors, candidates=[cand]) == cand
    monkeypatch.setattr(elimination, "MAX_TABLE_ENTRIES", 288)  # a largest table of 288 fits
    assert elimination_order(factors, candidates=[cand]) == cand
    monkeypatch.setattr(elimination, "MAX_TABLE_ENTRIES", 287)  # now only natural's fits
    assert elimination_order(factors, candidates=[cand]) == natural
    # an observed variable joined to every other: taken out of the graph before the costs too
    e = [
        Factor(["E", v], [5, f.cardinality[0]], np.ones((5, f.cardinality[0])))
        for v, f in ((f.variables[0], f) for f in factors[:7])
    ]
    with_e = factors + e
    monkeypatch.setattr(elimination, "MAX_TABLE_ENTRIES", 1 << 24)
    monkeypatch.setattr(elimination, "SMALL_TABLE_ENTRIES", 288)
    assert simulate_cost(with_e, greedy, ["E"])[2] == 288
    assert elimination_order(with_e, exclude=["E"]) == greedy
    monkeypatch.setattr(elimination, "SMALL_TABLE_ENTRIES", 287)
    assert elimination_order(with_e, exclude=["E"]) == natural


def test_joins_up_to_the_letter_and_size_limits(monkeypatch):
    """A step may join 52 variables (einsum's letters) and build MAX_TABLE_ENTRIES entries."""
    ones = [f"U{i}" for i in range(51)]
    f = Factor(["A", *ones], [2] + [1] * 51, np.ones([2] + [1] * 51))
    got = variable_elimination([f, Factor(["A"], [2], [1.0, 3.0])], ["A"])
    assert np.allclose(got.values, [0.25, 0.75])
    g = Factor(["A", *ones, "B"], [2] + [1] * 51 + [2], np.ones([2] + [1] * 51 + [2]))
    msg = (
        "an elimination step would join 53 variables in one table: the model's induced width is "
        "too large for exact inference; use gibbs_sampling or mean_field"
    )
    with pytest.raises(ValueError, match="^" + re.escape(msg) + "$"):
        _variable_elimination_plain([g], ["A"])
    monkeypatch.setattr(elimination, "MAX_TABLE_ENTRIES", 8)
    chain = [Factor([a, b], [2, 2], [[1.0, 2.0], [3.0, 1.0]]) for a, b in ("AB", "BC", "CD")]
    card = {v: 2 for v in "ABCD"}
    for q in ("A", "C", ["A", "D"], ["D", "B", "A"]):  # tables of 8 entries at most
        got = _variable_elimination_plain(chain, q)
        assert np.allclose(got.values, brute(chain, card, list(q)), rtol=1e-12)
    for q in ("A", "C", ["A", "D"]):
        got = variable_elimination(chain, q)
        assert np.allclose(got.values, brute(chain, card, list(q)), rtol=1e-12)
    msg = (
        "an elimination step would build a table of 16 entries (limit 8): the model's induced "
        "width is too large for exact inference; use gibbs_sampling, belief_propagation or "
        "mean_field"
    )
    for call in (
        lambda: _variable_elimination_plain(chain, ["A", "D", "B", "C"]),
        lambda: variable_elimination(chain, ["A", "C", "B", "D"], order=[]),
        # with the model's own order, the query's axes ride along to the root: the refusal
        # is the path step's (A and B carried through the steps that sum C and D out)
        lambda: variable_elimination(chain, ["A", "B"]),
        lambda: variable_elimination(chain, ["A", "D", "B"]),
    ):
        with pytest.raises(ValueError, match="^" + re.escape(msg) + "$"):
            call()
    monkeypatch.setattr(elimination, "MAX_TABLE_ENTRIES", 4)
    with pytest.raises(
        ValueError, match=r"^an elimination step would build a table of 8 entries \(limit 4\)"
    ):
        log_partition_function(chain, order=["B", "A", "C", "D"])


def test_too_wide_a_query_is_refused_by_name():
    """One-state variables: tables of one entry, but more variables than einsum has letters."""
    us = [f"U{i}" for i in range(60)]
    fs = [Factor(["A", u], [2, 1], [[1.0], [2.0 + i]]) for i, u in enumerate(us)]
    for call in (variable_elimination, _variable_elimination_plain):
        with pytest.raises(
            ValueError, match="^an elimination step would join 55 variables in one table"
        ):
            call(fs, us[:53])
    # the model's own order carries the query's axes to the root: 53 there
    with pytest.raises(
        ValueError, match="^an elimination step would join 53 variables in one table"
    ):
        variable_elimination(fs, ["A", *us[:51]])
    got = _variable_elimination_plain(fs, ["A", *us[:51]])
    w = math.prod(2.0 + i for i in range(60))
    assert got.values.ravel() == pytest.approx([1 / (1 + w), w / (1 + w)], rel=1e-12)
    g = ising_grid(6, 6)
    with pytest.raises(ValueError, match="^an elimination step would build a table of"):
        variable_elimination(g.factors, list(g.variables)[:30])


# -- the plain path's underflow, the log-space helpers ---------------------------------------------


def log_brute(factors, card, query):
    names = list(card)
    out = np.full([card[q] for q in query], -np.inf)
    for xs in itertools.product(*(range(card[v]) for v in names)):
        a = dict(zip(names, xs, strict=True))
        w = sum(math.log(f[a]) for f in factors)
        i = tuple(a[q] for q in query)
        out[i] = np.logaddexp(out[i], w)
    return np.exp(out - np.logaddexp.reduce(out, axis=None))


def test_products_that_underflow_are_formed_in_logs():
    """Three factors each spanning 1e250 (their product spans 1e750); the plan cannot bound it, so
    the plain path answers, forming the underflowing products in log space."""
    table = [[1.0, 1e-250], [1e-250, 1.0]]
    factors = [
        Factor(["A", "B"], [2, 2], table),
        Factor(["B", "C"], [2, 2], table),
        Factor(["C", "D"], [2, 2], table),
        Factor(["D"], [2], [1.0, 1e-200]),
        Factor(["A", "E"], [2, 3], [[1.0, 1e-300, 2.0], [1e-280, 1.0, 1e-100]]),
    ]
    card = {"A": 2, "B": 2, "C": 2, "D": 2, "E": 3}
    for q in (["A"], ["D"], ["E"], ["B", "E"], ["E", "C"]):
        want = log_brute(factors, card, q)
        for got in (variable_elimination(factors, q), _variable_elimination_plain(factors, q)):
            assert got.variables == tuple(q)
            assert np.allclose(got.values, want, rtol=1e-9, atol=0)
        for order in (["B", "C", "D", "E", "A"], ["E", "A", "D", "C", "B"]):
            order = [v for v in order if v not in q]
            for run in (variable_elimination, _variable_elimination_plain):
                got = run(factors, q, order=order)
                assert np.allclose(got.values, want, rtol=1e-9, atol=0)
    with pytest.raises(ValueError, match="elimination order must list each of"):
        _variable_elimination_plain(factors, ["A"], order=["B", "C", "D"])
    m = all_marginals(factors)
    for v in card:
        assert np.allclose(m[v].values, log_brute(factors, card, [v]), rtol=1e-9, atol=0)
    assert not any(p.safe for p in _cache_of(factors, factors)._plans.values())


def test_a_product_whose_every_entry_underflows_is_formed_in_logs():
    """Four tables on B that disagree: every entry of their product is 1e-400, below the float
    range, though the product's shape is ordinary: P(B) is proportional to (4, 3)."""
    fs = [
        Factor(["B"], [2], [1.0, 1e-200]),
        Factor(["B"], [2], [1e-200, 1.0]),
        Factor(["A", "B"], [2, 2], [[1.0, 2.0], [3.0, 1.0]]),
        Factor(["B"], [2], [1.0, 1e-200]),
        Factor(["B"], [2], [1e-200, 1.0]),
    ]
    for got in (variable_elimination(fs, "A"), _variable_elimination_plain(fs, "A")):
        assert np.allclose(got.values, [3 / 7, 4 / 7], rtol=1e-12, atol=0)
    for got in (variable_elimination(fs, "B"), all_marginals(fs)["B"], all_marginals(fs)["A"]):
        assert np.allclose(
            got.values, [4 / 7, 3 / 7] if got.variables == ("B",) else [3 / 7, 4 / 7]
        )
    assert np.allclose(
        variable_elimination(fs, ["B", "A"]).values, [[1 / 7, 3 / 7], [2 / 7, 1 / 7]]
    )
    log_z = math.log(7.0) + 2 * math.log(1e-200)
    assert log_partition_function(fs) == pytest.approx(log_z, rel=1e-12)
    assert log_partition_function(fs, {"A": 1}) == pytest.approx(
        math.log(4.0) + 2 * math.log(1e-200), rel=1e-12
    )
    x = forward_sample(fs, ["A", "B"], 2000, np.random.default_rng(5))
    assert abs(x[:, 0].mean() - 4 / 7) < 0.05


def test_logsumexp_shifts_each_slice_by_its_own_maximum():
    a = np.array([[0.0, math.log(3.0)], [-1000.0, -1000.0], [800.0, 800.0]])
    assert np.allclose(
        _logsumexp(a, (1,)), [math.log(4.0), -1000 + math.log(2.0), 800 + math.log(2.0)]
    )
    assert _logsumexp(a, ()) is a
    b = np.array([[[-math.inf, -math.inf, -math.inf]], [[1.0, 2.0, 3.0]]])  # shape (2, 1, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = _logsumexp(b, (2,))
    assert got.shape == (2, 1)
    assert got[0, 0] == -math.inf and got[1, 0] == pytest.approx(
        np.logaddexp.reduce([1.0, 2.0, 3.0])
    )
    assert np.allclose(_logsumexp(b[1:], (0, 2)), [np.logaddexp.reduce([1.0, 2.0, 3.0])])


# -- the fast path: planned bounds and rescaling, shared steps, the kept pass --------------------


def check_own_pass(factors, evidence, log_z):
    """The own pass's plan against the bounds rule, and its run against those bounds and log Z."""
    cache = _cache_of(factors, factors)
    observed = frozenset(evidence)
    own = cache.order(factors, evidence)
    mine = cache.own_plan(observed, own)
    state = mine.state
    n_init = len(factors)
    ranges = [math.log(f.values.max() / f.values.min()) for f in factors]
    assert cache.ranges == pytest.approx(ranges, rel=1e-15)
    bounds = [(-r, 0.0) for r in ranges]
    assert state.bounds[:n_init] == bounds
    assert state.vars[:n_init] == [
        tuple(u for u in f.variables if u not in observed) for f in factors
    ]
    shifts, entries = [], 0
    for j, step in enumerate(mine.steps):
        lo = sum(bounds[k][0] for k in step.inputs)
        hi = sum(bounds[k][1] for k in step.inputs)
        if j < len(state.eliminated):
            hi += math.log(cache.card[state.eliminated[j]])
        assert -elimination.SAFE_LOG_RANGE <= lo and hi <= elimination.SAFE_LOG_RANGE
        centre = (lo + hi) / 2
        s = round(centre / math.log(2.0)) if abs(centre) > elimination.SAFE_LOG_DRIFT else 0
        shifts.append(s)
        bounds.append((lo - s * math.log(2.0), hi - s * math.log(2.0)))
        entries += math.prod(cache.card[u] for u in state.vars[n_init + j])
        for k in step.inputs:
            assert state.reader[k] == j
    assert [s.shift for s in mine.steps] == shifts
    assert np.allclose(state.bounds, bounds, rtol=1e-12, atol=1e-12)
    assert mine.safe is True and mine.shared == 0 and mine.entries == entries
    assert len(state.eliminated) == len(mine.steps) - 1
    assert sorted(map(str, state.eliminated)) == sorted(map(str, own))
    # run it: every table inside its bounds, and the factors taken out add back up to log Z
    tables = _tables(factors, evidence)
    slots = [t.values for t in tables]
    log_scale = _run(mine.steps, slots)
    assert len(slots) == n_init + len(mine.steps)
    for t, (lo, hi) in zip(slots[n_init:], bounds[n_init:], strict=True):
        assert math.log(t.min()) >= lo - 1e-9 and math.log(t.max()) <= hi + 1e-9
    assert log_scale == pytest.approx(sum(s * math.log(2.0) for s in shifts), rel=1e-15)
    total = math.log(float(slots[-1])) + log_scale + sum(t.log_scale for t in tables)
    assert total == pytest.approx(log_z, rel=1e-11)
    return cache, mine


@pytest.mark.parametrize("seed", range(3))
def test_the_own_pass_follows_the_bounds_rule_on_random_models(seed):
    factors, card = random_model(seed + 90, n_vars=6, n_factors=8, low=0.05, high=20.0)
    for evidence in ({}, {"V1": 1}):
        check_own_pass(factors, evidence, brute_log_z(factors, card, evidence))


def test_the_own_pass_of_a_long_chain_is_recentred_by_powers_of_two():
    g = ising_grid(1, 300, coupling=0.7, field=0.3)
    cache, mine = check_own_pass(g.factors, {}, log_partition_function(g.factors))
    assert any(s.shift for s in mine.steps)
    # a query at the chain's end carries its axis along the whole path, rescaled the same way
    for v in [(0, 0), (0, 299), (0, 150)]:
        got = variable_elimination(g.factors, [v])
        plain = _variable_elimination_plain(g.factors, [v])
        assert np.allclose(got.values, plain.values, rtol=1e-12, atol=0)
    assert all(p.safe for p in cache._plans.values())
    path = cache._plans[(((0, 0),), frozenset(), None)]
    assert path.shared == len(mine.steps) and path.entries == 0
    assert [s.shift for s in path.steps] == [s.shift for s in mine.steps[-len(path.steps) :]]


def test_a_weakly_coupled_long_chain_stays_finite_only_with_the_recentring():
    g = ising_grid(1, 1300, coupling=0.01, field=0.02)
    for v in [(0, 0), (0, 1299)]:
        got = variable_elimination(g.factors, [v])
        assert np.isfinite(got.values).all()
        assert np.allclose(
            got.values, _variable_elimination_plain(g.factors, [v]).values, rtol=1e-12
        )
    cache = _cache_of(g.factors, g.factors)
    assert cache._plans and all(p.safe for p in cache._plans.values())


def test_the_cache_answers_a_query_with_an_unnormalised_table_or_none():
    factors, card = random_model(12, n_vars=5, n_factors=6)
    cache = _cache_of(factors, factors)
    own = cache.order(factors, {"V4": 0})
    for query in (("V0",), ("V3", "V1")):
        for order in (None, [v for v in own if v not in query]):
            t = cache.query(factors, query, {"V4": 0}, order, own)
            assert t.shape == tuple(card[q] for q in query)
            assert np.allclose(
                t / t.sum(), brute(factors, card, list(query), {"V4": 0}), rtol=1e-10
            )
    zeros, _ = random_model(12, n_vars=5, n_factors=6, zeros=True)
    zc = _cache_of(zeros, zeros)
    assert zc.ranges[0] == math.inf
    assert zc.query(zeros, ("V0",), {}, None, zc.order(zeros, {})) is None


def test_a_callers_order_resumes_the_own_pass_after_the_steps_they_share():
    factors, card = random_model(13, n_vars=7, n_factors=9)
    cache = _cache_of(factors, factors)
    own = cache.order(factors, {})
    eliminated = cache.own_plan(frozenset(), own).state.eliminated
    last = own[-1]
    whole = [v for v in own if v != last]  # the own order but for the root's variable
    got = variable_elimination(factors, [last], order=whole)
    assert np.allclose(got.values, brute(factors, card, [last]), rtol=1e-10)
    assert cache._plans[((last,), frozenset(), tuple(whole))].shared == len(eliminated) - 1
    q = (own[-1], own[-2])
    shorter = [v for v in own if v not in q]
    got = variable_elimination(factors, list(q), order=shorter)
    assert np.allclose(got.values, brute(factors, card, list(q)), rtol=1e-10)
    assert cache._plans[(q, frozenset(), tuple(shorter))].shared == len(shorter)
    swapped = [own[1], own[0], *own[2:-1]]
    got = variable_elimination(factors, [last], order=swapped)
    assert np.allclose(got.values, brute(factors, card, [last]), rtol=1e-10)
    assert cache._plans[((last,), frozenset(), tuple(swapped))].shared == 0
    three = [*own[:3], *reversed(own[3:-1])]
    got = variable_elimination(factors, [last], order=three)
    assert np.allclose(got.values, brute(factors, card, [last]), rtol=1e-10)
    assert cache._plans[((last,), frozenset(), tuple(three))].shared == 3


def test_repeated_queries_reuse_their_plans(monkeypatch):
    factors, card = random_model(14, n_vars=6, n_factors=7)
    planned = count_calls(monkeypatch, "_plan")
    parsed = count_calls(monkeypatch, "_parsed")
    counts = []
    for _ in range(3):
        for q in (["V0"], ["V2", "V5"], ["V3"]):
            got = variable_elimination(factors, q, {"V1": 0})
            assert np.allclose(got.values, brute(factors, card, q, {"V1": 0}), rtol=1e-10)
        counts.append((len(planned), len(parsed)))
    assert counts[0] == counts[1] == counts[2]
    assert counts[0][0] == 1  # the own pass, planned once; the queries follow its paths


def test_the_kept_pass_is_kept_up_to_its_size_limit(monkeypatch):
    factors, card = random_model(15, n_vars=6, n_factors=7)
    cache = _cache_of(factors, factors)
    own = cache.order(factors, {})
    mine = cache.own_plan(frozenset(), own)
    n_init = len(factors)
    monkeypatch.setattr(elimination, "SHARED_PASS_ENTRIES", mine.entries)  # just fits
    got = variable_elimination(factors, ["V0"])
    assert np.allclose(got.values, brute(factors, card, ["V0"]), rtol=1e-10)
    assert len(cache._pass[2]) == n_init + len(mine.steps)
    assert cache._plans[(("V0",), frozenset(), None)].shared == len(mine.steps)
    fresh, fresh_card = random_model(15, n_vars=6, n_factors=7)
    monkeypatch.setattr(elimination, "SHARED_PASS_ENTRIES", mine.entries - 1)  # too large
    for evidence in ({"V4": 1}, {}):
        for q in fresh_card:
            if q in evidence:
                continue
            got = variable_elimination(fresh, [q], evidence)
            assert np.allclose(got.values, brute(fresh, fresh_card, [q], evidence), rtol=1e-10)
    c = _cache_of(fresh, fresh)
    assert c._pass[2][len(fresh) :] == []  # nothing kept of the pass without evidence
    assert (("V1",), frozenset(), None) not in c._plans  # and no path plans
    assert all(p.safe for p in c._plans.values())


def test_a_table_exactly_at_the_drift_limit_is_not_recentred(monkeypatch):
    factors, _ = random_model(16, n_vars=6, n_factors=8, low=0.05, high=20.0)
    order = elimination_order(factors)
    first = elimination.EliminationCache(factors).own_plan(frozenset(), order)
    assert not any(s.shift for s in first.steps)
    n_init = len(factors)
    centres = [abs(lo + hi) / 2 for lo, hi in first.state.bounds[n_init:]]
    edge = max(centres)
    assert round(edge / math.log(2.0)) != 0
    monkeypatch.setattr(elimination, "SAFE_LOG_DRIFT", edge)
    again = elimination.EliminationCache(factors).own_plan(frozenset(), order)
    assert not any(s.shift for s in again.steps)
    monkeypatch.setattr(elimination, "SAFE_LOG_DRIFT", edge * (1 - 1e-12))
    again = elimination.EliminationCache(factors).own_plan(frozenset(), order)
    j = centres.index(edge)
    assert [bool(s.shift) for s in again.steps[: j + 1]] == [False] * j + [True]


@pytest.mark.parametrize("side", ["lo", "hi"])
def test_a_table_exactly_at_the_safe_range_is_safe(side, monkeypatch):
    if side == "lo":  # wide factors: the smallest bound is the extreme
        factors = [
            Factor(["A", "B"], [2, 2], [[1.0, 1e-30], [1e-20, 1.0]]),
            Factor(["B", "C"], [2, 2], [[1e-25, 1.0], [1.0, 1.0]]),
        ]
    else:  # flat factors over many states: the largest bound is
        factors = [
            Factor(["A", "B"], [9, 9], np.ones((9, 9))),
            Factor(["B", "C"], [9, 9], np.ones((9, 9))),
        ]
    order = ["A", "B", "C"]
    first = elimination.EliminationCache(factors).own_plan(frozenset(), order)
    lows = [lo for lo, _ in first.state.bounds]
    highs = [hi for _, hi in first.state.bounds]
    edge = -min(lows) if side == "lo" else max(highs)
    assert (-min(lows) > max(highs)) == (side == "lo")
    monkeypatch.setattr(elimination, "SAFE_LOG_RANGE", edge)
    assert elimination.EliminationCache(factors).own_plan(frozenset(), order).safe is True
    monkeypatch.setattr(elimination, "SAFE_LOG_RANGE", edge * (1 - 1e-12))
    assert elimination.EliminationCache(factors).own_plan(frozenset(), order).safe is False


def test_evidence_is_taken_out_of_the_graph_before_the_order_is_chosen(monkeypatch):
    """A chain A - B - C - D whose ends both touch E: with E in the graph, min-fill would sum B
    out first (the ends' fill-in with E ties B's, and E's 9 states make them heavier), joining
    A, B and C; with E observed and taken out, the chain is eaten from its end, two at a time."""

    def t(*shape):
        return np.random.default_rng(len(shape) + sum(shape)).uniform(0.5, 2.0, shape)

    fs = [
        Factor(["A", "B"], [2, 2], t(2, 2)),
        Factor(["B", "C"], [2, 2], t(2, 2)),
        Factor(["C", "D"], [2, 2], t(2, 2)),
        Factor(["A", "E"], [2, 9], t(2, 9)),
        Factor(["D", "E"], [2, 9], t(2, 9)),
    ]
    card = {"A": 2, "B": 2, "C": 2, "D": 2, "E": 9}
    assert elimination_order(fs, list("ABCD"), exclude=["E"]) == ["A", "B", "C", "D"]
    assert elimination_order(fs, list("ABCD"))[0] == "B"
    monkeypatch.setattr(elimination, "MAX_TABLE_ENTRIES", 4)  # no step may join three
    ev = {"E": 3}
    with pytest.raises(ValueError, match=r"^an elimination step would build a table of 8 entries"):
        log_partition_function(fs, ev, order=["B", "C", "A", "D"])
    assert log_partition_function(fs, ev) == pytest.approx(brute_log_z(fs, card, ev), rel=1e-12)
    want = brute(fs, card, ["D"], ev)
    assert np.allclose(variable_elimination(fs, "D", ev).values, want, rtol=1e-12)
    assert np.allclose(_variable_elimination_plain(fs, "D", ev).values, want, rtol=1e-12)
    P = GibbsDistribution(fs)
    assert np.allclose(variable_elimination(P, "D", ev).values, want, rtol=1e-12)
    m = all_marginals(fs, ev)
    for v in "ABCD":
        assert np.allclose(m[v].values, brute(fs, card, [v], ev), rtol=1e-12)
    tj = joint(fs, card)[..., 3]
    tj = tj / tj.sum()
    mm = max_marginals(fs, ev)
    for i, v in enumerate("ABCD"):
        other = tuple(j for j in range(4) if j != i)
        assert np.allclose(mm[v].values, tj.max(axis=other), rtol=1e-12)
