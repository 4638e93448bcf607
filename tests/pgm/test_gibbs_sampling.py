"""Gibbs sampling against exact marginals (variable elimination), and the checkerboard kernel
against a slow per-site oracle."""

import numpy as np
import pytest

from pgm import Factor, GibbsDistribution, GridMRF, variable_elimination
from pgm.examples import ising_grid, mutually_assured_destruction
from pgm.inference.gibbs_sampling import _grid_kernel, checkerboard_sweep, gibbs_sampling


def exact_marginals(model, evidence=None):
    evidence = evidence or {}
    return {
        v: variable_elimination(model.factors, [v], evidence).values
        for v in model.variables
        if v not in evidence
    }


def max_error(samples, exact):
    return max(np.abs(samples.marginal(v).values - p).max() for v, p in exact.items())


def random_grid(rng, rows, cols, k, scale=0.7):
    return GridMRF(
        rng.normal(0, scale, (rows, cols, k)),
        rng.normal(0, scale, (rows, cols - 1, k, k)),
        rng.normal(0, scale, (rows - 1, cols, k, k)),
    )


def test_example_2_1_marginals():
    P = mutually_assured_destruction()
    s = gibbs_sampling(P, n_samples=400, burn_in=50, n_chains=200, seed=1)
    assert s.samples.shape == (200, 400, 3)
    assert s.variables == ("A", "B", "C")
    assert max_error(s, exact_marginals(P)) < 0.01
    assert s.marginal("A").values[1] == pytest.approx(0.99624, abs=0.01)


def test_random_model_with_higher_order_factor_and_k3():
    rng = np.random.default_rng(3)
    card = {"A": 2, "B": 3, "C": 3, "D": 2}
    scopes = [["A", "B"], ["B", "C", "D"], ["A", "D"], ["C"]]
    P = GibbsDistribution(
        Factor(s, [card[v] for v in s], rng.uniform(0.2, 3.0, [card[v] for v in s])) for s in scopes
    )
    s = gibbs_sampling(P, n_samples=300, burn_in=30, n_chains=200, seed=0)
    assert max_error(s, exact_marginals(P)) < 0.02
    for v, k in zip(P.variables, P.cardinality, strict=True):
        assert s.marginal(v).cardinality == (k,)
        assert s.marginal(v).values.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("method", ["generic", "checkerboard"])
def test_ising_4x4_both_paths_match_exact(method):
    g = ising_grid(4, 4, coupling=0.35, field=np.linspace(-0.3, 0.3, 16).reshape(4, 4))
    s = gibbs_sampling(g, n_samples=300, burn_in=30, n_chains=200, seed=5, method=method)
    exact = np.array([variable_elimination(g.factors, [v]).values for v in g.variables])
    assert s.marginal_array().shape == (16, 2)
    assert np.abs(s.marginal_array() - exact).max() < 0.02
    assert s.grid().shape == (200, 300, 4, 4)


def test_generic_and_checkerboard_agree_in_distribution():
    # Same model, independent chains: the pair correlations E[s_i s_j] must agree, not only means.
    rng = np.random.default_rng(11)
    g = random_grid(rng, 3, 3, 2, scale=0.5)
    a = gibbs_sampling(g, 300, burn_in=30, n_chains=200, seed=1, method="generic")
    b = gibbs_sampling(g, 300, burn_in=30, n_chains=200, seed=2, method="checkerboard")
    for s in (a, b):
        assert s.grid_shape == (3, 3)
    assert np.abs(a.marginal_array() - b.marginal_array()).max() < 0.03
    ca = np.einsum("nti,ntj->ij", a.samples.astype(float), a.samples.astype(float)) / 60000
    cb = np.einsum("nti,ntj->ij", b.samples.astype(float), b.samples.astype(float)) / 60000
    exact = g.joint()
    pair = exact.keep([(0, 0), (0, 1)]).values[1, 1]
    assert ca[0, 1] == pytest.approx(pair, abs=0.03)
    assert np.abs(ca - cb).max() < 0.03


def slow_conditional_energies(model, state):
    """e(k) - e(0) for every site by recomputing the total energy: a per-site loop oracle."""
    rows, cols = model.shape
    k = model.n_states
    out = np.zeros((rows, cols, k))
    for r in range(rows):
        for c in range(cols):
            for s in range(k):
                x = state.copy()
                x[r, c] = s
                out[r, c, s] = model.energy_of(x)
            out[r, c] -= out[r, c, 0]
    return out


def test_checkerboard_conditional_matches_per_site_loop_k3():
    rng = np.random.default_rng(7)
    g = random_grid(rng, 3, 4, 3, scale=1.0)
    kernel = _grid_kernel(g)
    for _ in range(3):
        state = rng.integers(0, 3, (3, 4))
        xp = np.zeros((1, 5, 6), dtype=np.int64)
        xp[0, 1:-1, 1:-1] = state
        e = kernel.energies(xp)[0]
        assert np.allclose(e - e[..., :1], slow_conditional_energies(g, state), atol=1e-12)


def test_checkerboard_half_step_draws_from_the_conditional_k3():
    # Many chains in the same state, one half-step: black sites must follow softmax(-e).
    rng = np.random.default_rng(8)
    g = random_grid(rng, 3, 3, 3, scale=1.0)
    state = rng.integers(0, 3, (3, 3))
    n = 40000
    xp = np.zeros((n, 5, 5), dtype=np.int8)
    xp[:, 1:-1, 1:-1] = state
    black = _grid_kernel(g).colours[0]
    _grid_kernel(g).half_step(xp, black, np.random.default_rng(0))
    e = slow_conditional_energies(g, state)
    p = np.exp(-e) / np.exp(-e).sum(axis=-1, keepdims=True)
    new = xp[:, 1:-1, 1:-1]
    for r in range(3):
        for c in range(3):
            if black[r, c]:
                freq = np.bincount(new[:, r, c], minlength=3) / n
                assert np.abs(freq - p[r, c]).max() < 0.012
            else:
                assert (new[:, r, c] == state[r, c]).all()


def test_checkerboard_binary_sublattice_step_draws_from_the_conditional():
    # K = 2 fast path on an odd-sized grid: one black half-sweep from a fixed state.
    rng = np.random.default_rng(12)
    g = random_grid(rng, 3, 5, 2, scale=1.0)
    state = rng.integers(0, 2, (3, 5))
    n = 40000
    xp = np.zeros((n, 5, 7), dtype=np.int8)
    xp[:, 1:-1, 1:-1] = state
    kernel = _grid_kernel(g)
    for i, j in ((0, 0), (1, 1)):
        kernel.binary_sublattice_step(xp, i, j, np.random.default_rng(i), None)
    e = slow_conditional_energies(g, state)
    p1 = 1.0 / (1.0 + np.exp(e[..., 1] - e[..., 0]))
    new = xp[:, 1:-1, 1:-1]
    black = kernel.colours[0]
    assert np.abs(new.mean(axis=0) - p1)[black].max() < 0.012
    assert (new[:, ~black] == state[~black]).all()


def test_checkerboard_odd_grid_with_evidence_matches_exact():
    rng = np.random.default_rng(13)
    g = random_grid(rng, 3, 5, 2, scale=0.6)
    evidence = {(1, 2): 1, (2, 4): 0}
    s = gibbs_sampling(g, 300, burn_in=20, n_chains=200, seed=6, evidence=evidence)
    assert (s.grid()[:, :, 1, 2] == 1).all() and (s.grid()[:, :, 2, 4] == 0).all()
    assert max_error(s, exact_marginals(g, evidence)) < 0.02


def test_checkerboard_k3_marginals_match_exact():
    rng = np.random.default_rng(9)
    g = random_grid(rng, 2, 3, 3, scale=0.8)
    s = gibbs_sampling(g, 300, burn_in=20, n_chains=200, seed=3)
    exact = np.array([variable_elimination(g.factors, [v]).values for v in g.variables])
    assert np.abs(s.marginal_array() - exact).max() < 0.02


@pytest.mark.parametrize("method", ["generic", "checkerboard"])
def test_evidence_is_clamped_and_conditions(method):
    g = ising_grid(3, 3, coupling=0.5, field=0.1)
    evidence = {(1, 1): 0, (0, 2): 1}
    s = gibbs_sampling(g, 300, burn_in=20, n_chains=200, evidence=evidence, seed=4, method=method)
    grid = s.grid()
    assert (grid[:, :, 1, 1] == 0).all() and (grid[:, :, 0, 2] == 1).all()
    assert s.marginal((1, 1)).values.tolist() == [1.0, 0.0]
    assert max_error(s, exact_marginals(g, evidence)) < 0.025


def test_evidence_generic_example_2_1():
    P = mutually_assured_destruction()
    s = gibbs_sampling(P, 500, n_chains=100, evidence={"A": 0, "B": 1}, seed=0)
    assert (s.samples[:, :, 0] == 0).all() and (s.samples[:, :, 1] == 1).all()
    assert s.marginal("C").values[1] == pytest.approx(20 / 520, abs=0.006)


@pytest.mark.filterwarnings("ignore:Gibbs sampling.*chains disagree")  # 3 short chains
@pytest.mark.parametrize("method", ["generic", "checkerboard"])
def test_seeding_is_reproducible(method):
    g = ising_grid(4, 5, coupling=0.4)
    a = gibbs_sampling(g, 20, burn_in=5, n_chains=3, seed=42, method=method)
    b = gibbs_sampling(g, 20, burn_in=5, n_chains=3, seed=42, method=method)
    c = gibbs_sampling(g, 20, burn_in=5, n_chains=3, seed=43, method=method)
    assert np.array_equal(a.samples, b.samples)
    assert not np.array_equal(a.samples, c.samples)


def test_thin_burn_in_init_and_callback():
    g = ising_grid(4, 4, coupling=0.3)
    seen = []
    s = gibbs_sampling(
        g,
        5,
        burn_in=3,
        thin=2,
        n_chains=2,
        seed=0,
        init=np.zeros((4, 4), dtype=int),
        callback=lambda t, state: seen.append((t, state.copy())),
    )
    assert [t for t, _ in seen] == list(range(3 + 5 * 2))
    assert seen[0][1].shape == (2, 4, 4)
    # kept samples are the states after sweeps 4, 6, 8, 10, 12 (0-based)
    for i, t in enumerate(range(4, 13, 2)):
        assert np.array_equal(s.grid()[:, i], seen[t][1])
    # generic path: the callback sees [n_chains, n_variables]
    P = mutually_assured_destruction()
    shapes = []
    gibbs_sampling(
        P, 2, burn_in=0, n_chains=4, seed=0, callback=lambda t, x: shapes.append(x.shape)
    )
    assert shapes == [(4, 3), (4, 3)]


def test_init_is_used():
    P = mutually_assured_destruction()
    # From all-zero states, one sweep of A's update sees B = C = 0: check the init reached the chain
    s = gibbs_sampling(P, 1, burn_in=0, n_chains=1000, seed=0, init={"B": 0, "C": 0})
    # P(A = 1 | B = 0, C = 0) = 1 / (100 + 1) ... A is updated first from (B, C) = (0, 0)
    assert s.marginal("A").values[1] == pytest.approx(1 / 101, abs=0.015)


def test_checkerboard_sweep_in_place_and_clamped():
    g = ising_grid(6, 6, coupling=0.4)
    rng = np.random.default_rng(0)
    state = np.zeros((2, 6, 6), dtype=np.int64)
    clamped = np.zeros((6, 6), dtype=bool)
    clamped[2, 3] = True
    out = checkerboard_sweep(g, state, rng, n_sweeps=3, clamped=clamped)
    assert out is state
    assert state.any() and (state[:, 2, 3] == 0).all()


def test_checkerboard_sweep_speed_smoke():
    g = ising_grid(128, 128, coupling=0.4)
    rng = np.random.default_rng(0)
    state = rng.integers(0, 2, (1, 128, 128))
    checkerboard_sweep(g, state, rng, n_sweeps=10)
    assert set(np.unique(state)) <= {0, 1}


def test_errors():
    P = mutually_assured_destruction()
    with pytest.raises(ValueError, match="n_samples"):
        gibbs_sampling(P, 0)
    with pytest.raises(ValueError, match="burn_in"):
        gibbs_sampling(P, 1, burn_in=-1)
    with pytest.raises(ValueError, match="thin"):
        gibbs_sampling(P, 1, thin=0)
    with pytest.raises(ValueError, match="'D'"):
        gibbs_sampling(P, 1, evidence={"D": 0})
    with pytest.raises(ValueError, match="not one of 0..1"):
        gibbs_sampling(P, 1, evidence={"A": 2})
    with pytest.raises(ValueError, match="GridMRF"):
        gibbs_sampling(P, 1, method="checkerboard")
    with pytest.raises(ValueError, match="init"):
        gibbs_sampling(P, 1, init=np.zeros(5, dtype=int))
    with pytest.raises(ValueError, match="outside"):
        gibbs_sampling(P, 1, init=np.array([0, 1, 2]))
    g = ising_grid(2, 2)
    with pytest.raises(ValueError, match="shape"):
        checkerboard_sweep(g, np.zeros((1, 3, 2), dtype=int), np.random.default_rng(0))
    with pytest.raises(ValueError, match="values"):
        checkerboard_sweep(g, np.full((1, 2, 2), 2), np.random.default_rng(0))
    with pytest.raises(ValueError, match="marginal_array"):
        gibbs_sampling(
            GibbsDistribution([Factor(["A", "B"], [2, 3], np.ones((2, 3)))]), 2, n_chains=1
        ).marginal_array()
    with pytest.raises(ValueError, match="grid"):
        gibbs_sampling(P, 1).grid()
