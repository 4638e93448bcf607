"""Sweep bookkeeping, init forms and messages of gibbs_sampling that mutants changed (issue 15)."""

import re

import numpy as np
import pytest

from pgm import Factor
from pgm.examples import ising_grid, mutually_assured_destruction
from pgm.inference.gibbs_sampling import checkerboard_sweep, gibbs_sampling


def exactly(message):
    return "^" + re.escape(message) + "$"


@pytest.mark.parametrize("grid", [False, True])
def test_kept_samples_are_the_states_after_the_right_sweeps(grid):
    rng = np.random.default_rng(0)  # weak factors: the chain moves every few sweeps
    weak = [Factor([a, b], [2, 2], rng.uniform(0.5, 2.0, (2, 2))) for a, b in ("AB", "BC", "CA")]
    model = ising_grid(2, 3, coupling=0.4) if grid else weak
    for burn_in, thin in ((None, 1), (3, 2), (0, 3)):
        seen = []

        def record(sweep, state, seen=seen):
            seen.append((sweep, np.array(state).reshape(state.shape[0], -1).copy()))

        kwargs = {} if burn_in is None else {"burn_in": burn_in}
        s = gibbs_sampling(model, 4, thin=thin, seed=1, callback=record, **kwargs)
        b = 100 if burn_in is None else burn_in  # the default burn-in is 100 sweeps
        assert [k for k, _ in seen] == list(range(b + 4 * thin))
        assert s.samples.shape == (1, 4, len(s.variables))  # one chain by default
        for i in range(4):
            np.testing.assert_array_equal(s.samples[:, i], seen[b + (i + 1) * thin - 1][1])


def test_init_forms_agree_on_a_grid():
    g = ising_grid(2, 3, coupling=0.4)
    start = np.array([[0, 1, 1], [1, 0, 0]])
    forms = (start.ravel(), start, start[None], start.ravel()[None])
    runs = [gibbs_sampling(g, 3, burn_in=0, seed=2, init=f).samples for f in forms]
    for r in runs[1:]:
        np.testing.assert_array_equal(r, runs[0])
    two = gibbs_sampling(g, 3, burn_in=0, seed=2, n_chains=2, init=np.stack([start, 1 - start]))
    assert two.samples.shape == (2, 3, 6)


def test_marginals_of_samples():
    s = gibbs_sampling(mutually_assured_destruction(), 50, seed=0, evidence={"A": 1})
    for v, m in s.marginals().items():
        assert m == s.marginal(v) and m.allow_zero is True
    np.testing.assert_array_equal(s.marginal("A").values, [0.0, 1.0])
    assert s.evidence == {"A": 1}


def test_state_name_evidence_and_impossible_evidence():
    named = gibbs_sampling(
        mutually_assured_destruction(state_names=True), 20, seed=3, evidence={"A": "attack"}
    )
    plain = gibbs_sampling(mutually_assured_destruction(), 20, seed=3, evidence={"A": 1})
    np.testing.assert_array_equal(named.samples, plain.samples)

    def not_equal_if_a(u, w):  # given A = 1, an odd cycle of not-equal constraints
        t = np.ones((2, 2, 2))
        t[1, 0, 0] = t[1, 1, 1] = 0.0
        return Factor(["A", u, w], [2, 2, 2], t, allow_zero=True)

    factors = [not_equal_if_a("B", "C"), not_equal_if_a("C", "D"), not_equal_if_a("D", "B")]
    message = (
        "Gibbs sampling: the evidence {'A': 1} has probability zero under the model, so "
        "P(x | e) is undefined"
    )
    with pytest.raises(ValueError, match=exactly(message)):
        gibbs_sampling(factors, 5, evidence={"A": 1})
    a_is_b_is_c = [
        Factor(["A", "B"], [2, 2], np.eye(2), allow_zero=True),
        Factor(["A", "C"], [2, 2], np.eye(2), allow_zero=True),
    ]
    message = (
        "Gibbs sampling: no value of 'A' has positive probability given the rest of the chain's "
        "state, so the chain is in a state of probability zero; start it from one of positive "
        "probability (init)"
    )
    with pytest.raises(ValueError, match=exactly(message)):
        gibbs_sampling(a_is_b_is_c, 5, init={"A": 0, "B": 0, "C": 1})


def test_messages():
    P = mutually_assured_destruction()
    g = ising_grid(2, 3, coupling=0.3)
    rng = np.random.default_rng(0)
    zeros = np.zeros((1, 2, 3), dtype=int)
    s = gibbs_sampling(P, 5, seed=0)
    cases = [
        (lambda: s.marginal("Z"), "'Z' is not a sampled variable"),
        (lambda: s.grid(), "grid() is only available for samples of a GridMRF"),
        (
            lambda: checkerboard_sweep(g, zeros.copy(), rng, n_sweeps=-1),
            "n_sweeps must be an integer >= 0; got -1",
        ),
        (
            lambda: checkerboard_sweep(g, zeros.copy(), rng, clamped=np.zeros((3, 2), bool)),
            "clamped must have shape (2, 3); got (3, 2)",
        ),
        (
            lambda: checkerboard_sweep(g, [[0]], rng),
            "state must be an integer numpy array [n_chains, rows, cols]",
        ),
        (
            lambda: checkerboard_sweep(g, np.zeros((1, 2, 3)), rng),
            "state must be an integer numpy array [n_chains, rows, cols]",
        ),
        (
            lambda: checkerboard_sweep(g, np.zeros((1, 3, 2), int), rng),
            "state must have shape [n_chains, 2, 3]; got (1, 3, 2)",
        ),
        (
            lambda: checkerboard_sweep(g, np.full((1, 2, 3), 2), rng),
            "state values must be in 0..1",
        ),
        (lambda: gibbs_sampling(P, 0), "n_samples must be an integer >= 1; got 0"),
        (lambda: gibbs_sampling(P, 5, burn_in=-1), "burn_in must be an integer >= 0; got -1"),
        (lambda: gibbs_sampling(P, 5, thin=0), "thin must be an integer >= 1; got 0"),
        (lambda: gibbs_sampling(P, 5, n_chains=0), "n_chains must be an integer >= 1; got 0"),
        (lambda: gibbs_sampling(P, 5, n_chains=2.5), "n_chains must be an integer >= 1; got 2.5"),
        (
            lambda: gibbs_sampling(P, 5, method="x"),
            "method must be 'auto', 'generic' or 'checkerboard'; got 'x'",
        ),
        (
            lambda: gibbs_sampling(P, 5, method="checkerboard"),
            "the checkerboard method needs a GridMRF model",
        ),
        (
            lambda: gibbs_sampling(P, 5, seed=-1),
            "seed must be a non-negative integer, a numpy Generator or None; got -1",
        ),
        (
            lambda: gibbs_sampling(P, 5, seed=True),
            "seed must be a non-negative integer, a numpy Generator or None; got True",
        ),
        (
            lambda: gibbs_sampling(P, 5, init={"Z": 0}),
            "init names 'Z', which is not a variable of the model",
        ),
        (
            lambda: gibbs_sampling(P, 5, init={"A": 1.5}),
            "init value 1.5 of 'A' is not an integer state 0..1",
        ),
        (
            lambda: gibbs_sampling(P, 5, init={"A": True}),
            "init value True of 'A' is not an integer state 0..1",
        ),
        (
            lambda: gibbs_sampling(P, 5, init={"A": 2}),
            "init value 2 of 'A' is outside its range 0..1",
        ),
        (
            lambda: gibbs_sampling(P, 5, init=np.zeros(3)),
            "init must be an integer array; got dtype float64",
        ),
        (
            lambda: gibbs_sampling(P, 5, init=np.zeros((2, 2), int)),
            "init must have shape [3] or [1, 3] (or a grid [rows, cols] / [n_chains, rows, "
            "cols]); got (2, 2)",
        ),
        (
            lambda: gibbs_sampling(P, 5, init=np.full(3, 2)),
            "init has a value outside its variable's range 0..K-1",
        ),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=exactly(message)):
            call()
    with pytest.raises(
        TypeError, match=exactly("checkerboard_sweep needs a GridMRF; got GibbsDistribution")
    ):
        checkerboard_sweep(P, zeros.copy(), rng)
    # n_sweeps = 0 is allowed and changes nothing; the default is one sweep
    state = np.array([[[0, 1, 0], [1, 1, 0]]])
    np.testing.assert_array_equal(checkerboard_sweep(g, state.copy(), rng, n_sweeps=0), state)
    one = checkerboard_sweep(g, state.copy(), np.random.default_rng(5))
    also = checkerboard_sweep(g, state.copy(), np.random.default_rng(5), n_sweeps=1)
    np.testing.assert_array_equal(one, also)
    seen = []
    checkerboard_sweep(g, state.copy(), rng, n_sweeps=3, callback=lambda k, x: seen.append(k))
    assert seen == [0, 1, 2]


def test_three_state_grid_keeps_evidence_and_shifts_energies_per_site():
    import warnings

    from pgm import GridMRF

    # site (0, 0) has energies near 1000, the rest near 0: a shared shift would underflow one
    # of them to probability 0 everywhere; (1, 2) is observed and must never move
    unary = np.zeros((2, 3, 3))
    unary[..., 1] = 0.3
    unary[0, 0] = [1000.0, 1000.5, 1001.0]
    g = GridMRF(unary, np.full((2, 2, 3, 3), 0.1), np.full((1, 3, 3, 3), 0.1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = gibbs_sampling(g, 300, burn_in=0, seed=4, evidence={(1, 2): 2})
    col = s.variables.index((1, 2))
    assert (s.samples[..., col] == 2).all()
    high = s.samples[..., s.variables.index((0, 0))]
    assert set(np.unique(high)) == {0, 1, 2}


def test_binary_samplers_take_huge_energies_quietly_and_clamped_may_be_any_truthy_array():
    import warnings

    g = ising_grid(2, 3, coupling=500.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gibbs_sampling(g, 5, burn_in=2, seed=0)
        gibbs_sampling(g, 5, burn_in=2, seed=0, method="generic")
    state = np.zeros((1, 2, 3), dtype=np.int64)
    state[0, 0, 0] = 1
    clamped = np.zeros((2, 3), dtype=int)
    clamped[0, 0] = 1  # an int mask, read as bool
    weak = ising_grid(2, 3, coupling=-2.0)  # neighbours disagree: (0, 0) would flip to 0 often
    out = checkerboard_sweep(weak, state, np.random.default_rng(0), 20, clamped=clamped)
    assert out[0, 0, 0] == 1


def test_generic_sampler_details():
    # a single Factor is a model
    s = gibbs_sampling(Factor(["A"], [3], [1.0, 2.0, 3.0]), 10, seed=0)
    assert s.variables == ("A",)
    # the zero-probability check is per chain: one stuck chain among good ones is found
    a_is_b_is_c = [
        Factor(["A", "B"], [2, 2], np.eye(2), allow_zero=True),
        Factor(["A", "C"], [2, 2], np.eye(2), allow_zero=True),
    ]
    with pytest.raises(ValueError, match="no value of 'A' has positive probability"):
        gibbs_sampling(a_is_b_is_c, 2, n_chains=2, init=np.array([[0, 0, 0], [0, 0, 1]]))
    # logits are shifted per chain: given B = 0, A's logits are near -1380, given B = 1 near 0;
    # a shift shared by the chains would underflow the first to A = 0 always
    table = np.array([[1e-300, 1.0], [2e-300, 2.0], [3e-300, 3.0]])
    factors = [Factor(["A", "B"], [3, 2], table), Factor(["A", "B"], [3, 2], table)]
    init = np.zeros((200, 2), dtype=int)
    init[100:, 1] = 1
    s = gibbs_sampling(factors, 1, burn_in=0, seed=0, n_chains=200, init=init)
    a_given_b0 = s.samples[:100, 0, 0]
    assert set(np.unique(a_given_b0)) == {0, 1, 2}


def test_samples_are_held_in_the_smallest_integer_dtype_that_fits():
    for k, dtype in ((2, np.int8), (127, np.int8), (128, np.int16), (32767, np.int16)):
        s = gibbs_sampling(Factor(["A"], [k], np.ones(k)), 2, burn_in=0, seed=0)
        assert s.samples.dtype == dtype, k
    s = gibbs_sampling(Factor(["A"], [32768], np.ones(32768)), 1, burn_in=0, seed=0)
    assert s.samples.dtype == np.int32


def test_method_generic_on_a_grid_is_the_generic_sampler():
    from pgm import GibbsDistribution

    g = ising_grid(2, 3, coupling=0.4)
    a = gibbs_sampling(g, 5, burn_in=3, seed=7, method="generic").samples
    b = gibbs_sampling(GibbsDistribution(list(g.factors)), 5, burn_in=3, seed=7).samples
    np.testing.assert_array_equal(a, b)
