"""Exact inference across the whole float range (issue 24): models whose factors hold 1e-300
beside 1e300, against forward-backward (and Viterbi) run in log space.

Tolerances. The oracles and the routines both add and log-sum-exp numbers no larger than |log Z|
in magnitude, about 2 n such steps for n variables, each with a rounding error of at most a few
units of 2^-53 |log Z|: rtol 1e-12 on log Z leaves a margin of more than 30 on any IEEE-754 CPU.
A probability is exp of a difference of such logs, so its relative error is below
1e-12 |log Z| < 1e-7 for |log Z| < 1e5 (30 variables of log-potentials up to 690 give < 5e4).
"""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from pgm import (
    Factor,
    GibbsDistribution,
    GridMRF,
    JunctionTree,
    all_marginals,
    gibbs_sampling,
    log_partition_function,
    map_query,
    variable_elimination,
)
from pgm.inference.elimination import forward_sample
from pgm.inference.gibbs_sampling import GibbsSamples

LOG_RANGE = 690.0  # exp(+-690) = 1e+-299.7: inside the float range, their products are not
LOG_RTOL = 1e-12
P_RTOL, P_ATOL = 1e-7, 1e-300


def lse(a: np.ndarray, axis=None) -> np.ndarray:
    m = np.max(a, axis=axis, keepdims=True)
    out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out.squeeze() if axis is None else np.squeeze(out, axis=axis)


def issue_model() -> list[Factor]:
    return [
        Factor(["A", "B"], [2, 2], [[1e300, 1e300], [1e300, 1e-300]]),
        Factor(["A"], [2], [1e-300, 1e300]),
        Factor(["B"], [2], [1e-300, 1e300]),
    ]


def test_the_issues_model_has_z_3e300_and_p_a_two_thirds():
    """Z = 3e300: partition_function() gave 0.0, log Z -inf, and every exact routine "Z = 0"."""
    fs = issue_model()
    g = GibbsDistribution(fs)
    want_log_z = math.log(3.0) + 300 * math.log(10.0)  # 691.874...
    assert g.log_partition_function() == pytest.approx(want_log_z, rel=LOG_RTOL)
    assert log_partition_function(fs) == pytest.approx(want_log_z, rel=LOG_RTOL)
    # Z = exp(log Z): relative error below |log Z| 2^-52 ~ 1.5e-13
    assert g.partition_function() == pytest.approx(3e300, rel=1e-12)
    marginals = [
        variable_elimination(fs, ["A"]),
        all_marginals(fs)["A"],
        JunctionTree(fs).marginal("A"),
        g.marginal("A"),
    ]
    for m in marginals:
        np.testing.assert_allclose(m.values, [1 / 3, 2 / 3], rtol=1e-12)
    assert JunctionTree(fs).log_partition_function == pytest.approx(want_log_z, rel=LOG_RTOL)
    best = map_query(fs)  # (0, 1), (1, 0) and (1, 1) all have 1e300: P = 1/3 each
    assert (best.assignment["A"], best.assignment["B"]) != (0, 0)
    assert best.probability == pytest.approx(1 / 3, rel=1e-12)
    conditional = variable_elimination(fs, ["B"], evidence={"A": 0})  # 1e-300 : 1e300
    np.testing.assert_allclose(conditional.values, [1e-300 / (1e-300 + 1e300), 1.0], rtol=1e-12)


def test_forward_sampling_of_the_issues_model_never_draws_the_impossible_corner():
    draws = forward_sample(issue_model(), ["A", "B"], 3000, np.random.default_rng(0))
    pairs = {tuple(map(int, d)) for d in draws}
    assert pairs == {(0, 1), (1, 0), (1, 1)}  # (0, 0) has probability 1e-600 / 3


# -- random chains ---------------------------------------------------------------------------------
def random_chain(n: int, k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Log-potentials: unary [n, k] and pairwise [n - 1, k, k], uniform in +-690."""
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-LOG_RANGE, LOG_RANGE, (n, k)),
        rng.uniform(-LOG_RANGE, LOG_RANGE, (n - 1, k, k)),
    )


def chain_factors(u: np.ndarray, w: np.ndarray) -> list[Factor]:
    n, k = u.shape
    fs = [Factor([f"x{i}"], [k], np.exp(u[i])) for i in range(n)]
    fs += [Factor([f"x{i}", f"x{i + 1}"], [k, k], np.exp(w[i])) for i in range(n - 1)]
    return fs


def forward_backward(u: np.ndarray, w: np.ndarray) -> tuple[float, np.ndarray]:
    """(log Z, marginals [n, k]) of the chain, all in log space."""
    n, _ = u.shape
    alpha = [u[0]]
    for i in range(n - 1):
        alpha.append(u[i + 1] + lse(alpha[-1][:, None] + w[i], axis=0))
    beta = [np.zeros_like(u[-1])]
    for i in reversed(range(n - 1)):
        beta.insert(0, lse(w[i] + (u[i + 1] + beta[0])[None, :], axis=1))
    log_z = float(lse(alpha[-1]))
    return log_z, np.exp(np.array(alpha) + np.array(beta) - log_z)


def viterbi(u: np.ndarray, w: np.ndarray) -> float:
    """log max_x prod phi(x) of the chain."""
    delta = u[0]
    for i in range(len(w)):
        delta = u[i + 1] + np.max(delta[:, None] + w[i], axis=0)
    return float(delta.max())


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("k", [2, 3])
def test_a_30_variable_chain_of_1e300_and_1e_300_against_forward_backward(seed, k):
    u, w = random_chain(30, k, seed)
    fs = chain_factors(u, w)
    log_z, p = forward_backward(u, w)
    assert log_partition_function(fs) == pytest.approx(log_z, rel=LOG_RTOL)
    g = GibbsDistribution(fs)
    assert g.log_partition_function() == pytest.approx(log_z, rel=LOG_RTOL)
    jt = JunctionTree(fs)
    assert jt.log_partition_function == pytest.approx(log_z, rel=LOG_RTOL)
    every = all_marginals(fs)
    for i in range(30):
        v = f"x{i}"
        np.testing.assert_allclose(every[v].values, p[i], rtol=P_RTOL, atol=P_ATOL)
        np.testing.assert_allclose(jt.marginal(v).values, p[i], rtol=P_RTOL, atol=P_ATOL)
    for i in (0, 13, 29):
        got = variable_elimination(fs, [f"x{i}"]).values
        np.testing.assert_allclose(got, p[i], rtol=P_RTOL, atol=P_ATOL)
    best = map_query(fs)
    assert best.log_probability == pytest.approx(viterbi(u, w) - log_z, rel=1e-9, abs=1e-7)


def test_chain_evidence_in_the_wide_range():
    """P(x_29 | x_0 = 1): the chain with its first unary clamped, forward-backward again."""
    u, w = random_chain(30, 2, 7)
    fs = chain_factors(u, w)
    clamped = u.copy()
    clamped[0] = [-np.inf, u[0, 1]]
    log_z, p = forward_backward(clamped, w)
    got = variable_elimination(fs, ["x29"], evidence={"x0": 1}).values
    np.testing.assert_allclose(got, p[29], rtol=P_RTOL, atol=P_ATOL)
    assert log_partition_function(fs, evidence={"x0": 1}) == pytest.approx(log_z, rel=LOG_RTOL)


# -- random grids ----------------------------------------------------------------------------------
def random_grid(rows: int, cols: int, seed: int) -> GridMRF:
    """Binary grid energies uniform in +-690 (psi = -log phi: the same range of factors)."""
    rng = np.random.default_rng(seed)
    return GridMRF(
        rng.uniform(-LOG_RANGE, LOG_RANGE, (rows, cols, 2)),
        horizontal=rng.uniform(-LOG_RANGE, LOG_RANGE, (rows, cols - 1, 2, 2)),
        vertical=rng.uniform(-LOG_RANGE, LOG_RANGE, (rows - 1, cols, 2, 2)),
    )


def grid_forward_backward(g: GridMRF) -> tuple[float, np.ndarray]:
    """(log Z, P(x_rc = 1) [rows, cols]): forward-backward over the rows, each row one variable
    of 2^cols states, in log space."""
    rows, cols = g.shape
    configs = np.array(list(itertools.product(range(2), repeat=cols)))  # [S, cols]
    c = np.arange(cols)
    row_u = []
    for r in range(rows):
        e = g.unary[r, c, configs].sum(axis=1)
        if cols > 1:
            e = e + g.horizontal[r, c[:-1], configs[:, :-1], configs[:, 1:]].sum(axis=1)
        row_u.append(-e)
    pair = [
        -g.vertical[r, c, configs[:, None, :], configs[None, :, :]].sum(axis=2)
        for r in range(rows - 1)
    ]
    log_z, p_rows = forward_backward(np.array(row_u), np.array(pair))
    return log_z, p_rows @ configs  # [rows, S] @ [S, cols]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("shape", [(3, 4), (4, 3)])
def test_grids_of_1e300_and_1e_300_against_forward_backward(seed, shape):
    g = random_grid(*shape, seed)
    log_z, p1 = grid_forward_backward(g)
    fs = list(g.factors)
    assert g.log_partition_function() == pytest.approx(log_z, rel=LOG_RTOL)
    assert log_partition_function(fs) == pytest.approx(log_z, rel=LOG_RTOL)
    jt = JunctionTree(fs)
    assert jt.log_partition_function == pytest.approx(log_z, rel=LOG_RTOL)
    every = all_marginals(g)
    for (r, col), want in np.ndenumerate(p1):
        for m in (every[(r, col)], jt.marginal((r, col))):
            np.testing.assert_allclose(m.values, [1 - want, want], rtol=P_RTOL, atol=1e-12)
    got = variable_elimination(g, [(1, 1)]).values
    np.testing.assert_allclose(got, [1 - p1[1, 1], p1[1, 1]], rtol=P_RTOL, atol=1e-12)


def test_ordinary_models_still_take_the_scaled_path():
    """The log-space steps are for tables wider than the floats only: a model within range
    keeps no log tables (and the fast path answers it)."""
    from pgm.inference.elimination import _tables

    u, w = random_chain(6, 2, 0)
    narrow = chain_factors(u / 10, w / 10)  # entries within exp(+-69): a range of 1e60
    assert all(t.logs is None for t in _tables(narrow, {}))
    wide = chain_factors(u, w)
    assert any(t.logs is not None for t in _tables(wide, {}))


# -- products that underflow -----------------------------------------------------------------------
def test_a_product_that_underflows_is_refused_as_overflow_is():
    """Factor(["A"], [2], [1e-300, 1]) * itself held a 0 in a factor that must be positive."""
    f = Factor(["A"], [2], [1e-300, 1.0])
    with pytest.raises(ValueError, match=r"underflows the float range .* at \{'A': 0\}"):
        f * f
    with pytest.raises(ValueError, match="underflows the float range"):
        f * 1e-30
    np.testing.assert_array_equal((f * 1e-8).values, [1e-308, 1e-8])  # still representable
    p = Factor(["A"], [2], [0.0, 1e-300], allow_zero=True)
    with pytest.raises(ValueError, match=r"underflows the float range .* at \{'A': 1\}"):
        p * Factor(["A"], [2], [1.0, 1e-300])
    q = Factor(["A"], [2], [0.0, 1.0], allow_zero=True)
    np.testing.assert_array_equal((q * f).values, [0.0, 1.0])  # a true zero stays


# -- Gibbs sampling ---------------------------------------------------------------------------------
def a_is_b_is_c() -> list[Factor]:
    return [
        Factor(["A", "B"], [2, 2], np.eye(2), allow_zero=True),
        Factor(["A", "C"], [2, 2], np.eye(2), allow_zero=True),
    ]


@pytest.mark.parametrize("seed", range(12))
def test_gibbs_sampling_starts_where_the_model_puts_mass(seed):
    """The random start could be A = 0, C = 1 (probability zero), and the first update raised."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # stuck chains: the R-hat warning (tested below)
        s = gibbs_sampling(a_is_b_is_c(), 5, burn_in=0, seed=seed, n_chains=8)
    x = s.samples
    assert (x[..., 0] == x[..., 1]).all() and (x[..., 0] == x[..., 2]).all()


def test_a_partial_init_is_completed_from_positive_states():
    s = gibbs_sampling(a_is_b_is_c(), 3, burn_in=0, seed=0, n_chains=20, init={"A": 1})
    assert (s.samples == 1).all()
    with pytest.raises(ValueError, match=r"init \{'A': 1, 'B': 0\} has probability zero"):
        gibbs_sampling(a_is_b_is_c(), 3, init={"A": 1, "B": 0})


def test_stuck_chains_are_reported_by_r_hat_and_a_warning():
    """One chain stuck in one mode reports P(A = 1) = 0 against the exact 0.5; several chains
    stuck in different modes disagree, and R-hat says so."""
    with pytest.warns(RuntimeWarning, match=r"the 8 chains disagree \(R-hat = inf for 'A'"):
        s = gibbs_sampling(a_is_b_is_c(), 50, seed=1, n_chains=8)
    assert s.r_hat() == {"A": math.inf, "B": math.inf, "C": math.inf}


def test_chains_that_mix_give_r_hat_near_one_and_no_warning():
    from pgm.examples import mutually_assured_destruction

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = gibbs_sampling(mutually_assured_destruction(), 400, seed=0, n_chains=4)
    assert all(1.0 <= r < 1.05 for r in s.r_hat().values())


def test_r_hat_against_the_textbook_formula():
    rng = np.random.default_rng(3)
    samples = rng.integers(0, 3, size=(4, 30, 2)).astype(np.int8)
    samples[0, :, 1] = 2  # chain 0 stuck in state 2 of the second variable
    s = GibbsSamples(("u", "v"), samples, (3, 3))
    m, n = 4, 30
    for j, v in enumerate(("u", "v")):
        worst = 1.0
        for k in range(3):
            y = (samples[:, :, j] == k).astype(float)
            W = y.var(axis=1, ddof=1).mean()
            B = n * y.mean(axis=1).var(ddof=1)
            worst = max(worst, math.sqrt(((n - 1) / n * W + B / n) / W))
        assert s.r_hat()[v] == pytest.approx(worst, rel=1e-12)
    with pytest.raises(ValueError, match="r_hat needs at least 2 chains of 2 samples"):
        GibbsSamples(("u",), samples[:1, :, :1], (3,)).r_hat()
    assert m == s.n_chains
