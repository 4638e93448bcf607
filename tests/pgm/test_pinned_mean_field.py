"""mean_field's iterates against a slow oracle, and values surviving mutants changed (issue 15).

The oracle is coordinate ascent on the ELBO written over assignments: for each free variable in
turn, q_i(x) proportional to exp(sum over factors a containing i of E_q[log phi_a | x_i = x]), the
expectation by enumerating the other variables of a. Comparing after a fixed number of sweeps
(tol = 0, before convergence) pins the update order, damping, the start and the ELBO.
"""

import itertools
import warnings

import numpy as np
import pytest

from pgm import Factor, GridMRF
from pgm.inference.mean_field import mean_field


def oracle_mean_field(factors, order, sweeps, q0, damping=0.0):
    """Coordinate ascent over ``order`` (free variables; the others keep their q0, one-hot for
    evidence). Returns q and the ELBO sum_a E_q[log phi_a] + sum_i H(q_i)."""
    q = {v: np.array(p, dtype=float) for v, p in q0.items()}

    def expected_log(f, keep=None, x=None):
        total = 0.0
        for xs in itertools.product(*(range(k) for k in f.cardinality)):
            a = dict(zip(f.variables, xs, strict=True))
            if keep is not None and a[keep] != x:
                continue
            w = np.prod([q[u][a[u]] for u in f.variables if u != keep])
            if w > 0:  # a zero of phi with positive mass makes the expectation -inf
                total += w * np.log(f.values[xs]) if f.values[xs] > 0 else -np.inf
        return total

    for _ in range(sweeps):
        for v in order:
            logits = np.array(
                [
                    sum(expected_log(f, v, x) for f in factors if v in f.variables)
                    for x in range(len(q[v]))
                ]
            )
            new = np.exp(logits - logits.max())
            new /= new.sum()
            q[v] = (1 - damping) * new + damping * q[v]
    entropy = sum(-sum(p * np.log(p) for p in q[v] if p > 0) for v in order)
    return q, sum(expected_log(f) for f in factors) + entropy


def small_model(seed):
    rng = np.random.default_rng(seed)
    zero = rng.uniform(0.5, 2.0, (2, 3))
    zero[1, 2] = 0.0  # a zero the updates must steer around
    return [
        Factor(["A", "B"], [2, 3], zero, allow_zero=True),
        Factor(["B", "C", "D"], [3, 2, 2], rng.uniform(0.5, 2.0, (3, 2, 2))),
        Factor(["C"], [2], rng.uniform(0.5, 2.0, 2)),
        Factor(["D", "A"], [2, 2], rng.uniform(0.5, 2.0, (2, 2))),
    ]


CARD = {"A": 2, "B": 3, "C": 2, "D": 2}


@pytest.mark.parametrize("damping", [0.0, 0.4])
def test_sweeps_match_the_oracle_with_evidence_and_a_random_start(damping):
    with warnings.catch_warnings():  # log 0 of the zero entry warns nothing
        warnings.simplefilter("error")
        _sweeps_match_the_oracle(damping)


def _sweeps_match_the_oracle(damping: float) -> None:
    factors = small_model(0)
    for evidence, seed in (({}, None), ({"C": 1}, None), ({}, 5)):
        free = [v for v in CARD if v not in evidence]
        rng = None if seed is None else np.random.default_rng(seed)
        q0 = {}
        for v, k in CARD.items():  # the start: uniform, or Dirichlet(1) draws in variable order
            if v in evidence:
                q0[v] = np.eye(k)[evidence[v]]
            else:
                q0[v] = np.full(k, 1.0 / k) if rng is None else rng.dirichlet(np.ones(k))
        for sweeps in (1, 2, 3):
            mf = mean_field(
                factors, evidence=evidence, max_iters=sweeps, tol=0.0, damping=damping, seed=seed
            )
            q, elbo = oracle_mean_field(factors, free, sweeps, q0, damping)
            assert mf.iterations == sweeps and mf.converged is False
            for v in CARD:
                np.testing.assert_allclose(mf.marginal(v).values, q[v], rtol=1e-10, atol=1e-13)
                assert mf.marginal(v).cardinality == (CARD[v],)
                assert mf.marginal(v).allow_zero is bool((q[v] == 0).any())
            assert mf.elbo == pytest.approx(elbo, rel=1e-10)


@pytest.mark.parametrize("damping", [0.0, 0.4])
def test_the_grid_update_is_the_oracle_in_checkerboard_order(damping):
    # all sites of one colour at once = one at a time in any order (they share no factor)
    rng = np.random.default_rng(1)
    rows, cols, k = 2, 3, 3
    g = GridMRF(
        rng.normal(0, 1.0, (rows, cols, k)),
        rng.normal(0, 0.5, (rows, cols - 1, k, k)),
        rng.normal(0, 0.5, (rows - 1, cols, k, k)),
    )
    evidence = {(0, 1): 2}
    sites = [(r, c) for r in range(rows) for c in range(cols)]
    order = [s for colour in (0, 1) for s in sites if sum(s) % 2 == colour and s not in evidence]
    for seed in (None, 4):
        start = (
            None
            if seed is None
            else np.random.default_rng(seed).dirichlet(np.ones(k), (rows, cols))
        )
        q0 = {
            s: np.eye(k)[evidence[s]]
            if s in evidence
            else (np.full(k, 1.0 / k) if start is None else start[s])
            for s in sites
        }
        for sweeps in (1, 2):
            mf = mean_field(
                g, evidence=evidence, max_iters=sweeps, tol=0.0, damping=damping, seed=seed
            )
            q, elbo = oracle_mean_field(list(g.factors), order, sweeps, q0, damping)
            assert mf.iterations == sweeps and mf.converged is False
            for s in sites:
                np.testing.assert_allclose(mf.marginal(s).values, q[s], rtol=1e-10, atol=1e-13)
                assert mf.marginal(s).cardinality == (k,)
                assert mf.marginal(s).allow_zero is (s in evidence)  # one-hot: zeros
            assert mf.elbo == pytest.approx(elbo, rel=1e-10)


def test_a_fixed_point_with_tol_zero_is_not_convergence():
    flat = GridMRF(np.zeros((2, 2, 2)), np.zeros((2, 1, 2, 2)), np.zeros((1, 2, 2, 2)))
    for method in ("grid", "generic"):
        mf = mean_field(flat, tol=0.0, max_iters=3, method=method)  # change 0 is not below 0
        assert mf.converged is False and mf.iterations == 3


def test_a_single_site_grid_has_one_colour_empty():
    unary = np.array([[[0.0, 1.0, 3.0]]])
    mf = mean_field(GridMRF(unary, np.zeros((1, 0, 3, 3)), np.zeros((0, 1, 3, 3))))
    p = np.exp(-unary[0, 0])
    np.testing.assert_allclose(mf.marginal((0, 0)).values, p / p.sum(), rtol=1e-12)
    assert mf.converged is True and mf.iterations == 2


def test_marginal_array_needs_equal_cardinalities():
    mf = mean_field(small_model(0))
    with pytest.raises(
        ValueError, match="^marginal_array needs equal cardinalities; use marginals$"
    ):
        mf.marginal_array()


def test_messages_state_names_and_the_up_front_evidence_check():
    import re

    from pgm.examples import mutually_assured_destruction

    def exactly(message):
        return "^" + re.escape(message) + "$"

    with pytest.raises(ValueError, match=exactly("mean field needs at least one factor")):
        mean_field([])

    def not_equal_if_a(u, w):  # given A = 1, an odd cycle of not-equal constraints
        t = np.ones((2, 2, 2))
        t[1, 0, 0] = t[1, 1, 1] = 0.0
        return Factor(["A", u, w], [2, 2, 2], t, allow_zero=True)

    factors = [not_equal_if_a("B", "C"), not_equal_if_a("C", "D"), not_equal_if_a("D", "B")]
    message = (
        "mean field: the evidence {'A': 1} has probability zero under the model, so P(x | e) is "
        "undefined"
    )
    with pytest.raises(ValueError, match=exactly(message)):
        mean_field(factors, evidence={"A": 1})
    for kwargs, message in [
        ({"max_iters": 2.5}, "max_iters must be a positive integer; got 2.5"),
        ({"max_iters": True}, "max_iters must be a positive integer; got True"),
        ({"tol": -1}, "tol must be a non-negative number; got -1"),
        ({"tol": "a"}, "tol must be a non-negative number; got 'a'"),
        ({"damping": 1.0}, "damping must be in [0, 1); got 1.0"),
        ({"damping": "a"}, "damping must be in [0, 1); got 'a'"),
        ({"method": "x"}, "method must be 'auto', 'generic' or 'grid'; got 'x'"),
    ]:
        with pytest.raises(ValueError, match=exactly(message)):
            mean_field(factors, **kwargs)
    named = mean_field(mutually_assured_destruction(state_names=True), evidence={"A": "attack"})
    plain = mean_field(mutually_assured_destruction(), evidence={"A": 1})
    np.testing.assert_array_equal(named.marginal("B").values, plain.marginal("B").values)


def test_the_grid_softmax_is_per_site():
    # one site's energies far above the others': a shared shift would underflow it to 0 / 0
    unary = np.zeros((1, 2, 2))
    unary[0, 0] = [1000.0, 1001.0]
    g = GridMRF(unary, np.zeros((1, 1, 2, 2)), np.zeros((0, 2, 2, 2)))
    mf = mean_field(g)
    np.testing.assert_allclose(mf.marginal((0, 0)).values, [1 / (1 + np.exp(-1)), 1 / (1 + np.e)])
    np.testing.assert_allclose(mf.marginal((0, 1)).values, [0.5, 0.5])


def test_hard_constraints_from_a_uniform_start_and_grid_only_options():
    import re

    equal = Factor(["A", "B"], [2, 2], np.eye(2), allow_zero=True)  # A = B, possible
    message = (
        "mean field: every state of 'A' meets a zero of the model under the current q "
        "(E_q[log phi] = -inf), so q_i has no update; mean field cannot follow these hard "
        "constraints from this start (try another seed, or belief_propagation / gibbs_sampling)"
    )
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        mean_field([equal])
    with pytest.raises(ValueError, match="^" + re.escape("method='grid' needs a GridMRF model")):
        mean_field([equal], method="grid")


def test_generic_on_a_grid_is_the_oracle_in_row_major_order_and_the_default_is_500_sweeps():
    rng = np.random.default_rng(2)
    g = GridMRF(
        rng.normal(0, 1.0, (2, 2, 2)),
        rng.normal(0, 0.5, (2, 1, 2, 2)),
        rng.normal(0, 0.5, (1, 2, 2, 2)),
    )
    sites = [(r, c) for r in range(2) for c in range(2)]
    mf = mean_field(g, max_iters=1, tol=0.0, method="generic")
    q, _ = oracle_mean_field(list(g.factors), sites, 1, {s: np.full(2, 0.5) for s in sites})
    for s in sites:
        np.testing.assert_allclose(mf.marginal(s).values, q[s], rtol=1e-10)
    for method in ("grid", "generic"):
        assert mean_field(g, tol=0.0, method=method).iterations == 500


def test_a_marginal_allows_zeros_when_it_has_one_even_if_no_state_is_certain():
    # C is updated first (first seen), and q_C(2) becomes 0
    never_c2 = Factor(["C", "A"], [3, 2], [[1.0, 3.0], [2.0, 1.0], [0.0, 0.0]], allow_zero=True)
    q = mean_field([never_c2]).marginal("C")
    assert q.values[2] == 0.0 and q.values.max() < 1 and q.allow_zero is True
    unary = np.zeros((1, 2, 3))
    unary[0, 0] = [0.0, 0.0, 1000.0]  # exp(-1000) is 0 in floating point
    g = GridMRF(unary, np.zeros((1, 1, 3, 3)), np.zeros((0, 2, 3, 3)))
    q = mean_field(g).marginal((0, 0))
    np.testing.assert_array_equal(q.values, [0.5, 0.5, 0.0])
    assert q.allow_zero is True
