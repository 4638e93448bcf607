"""belief_propagation's iterates against a slow oracle, and values survivors changed (issue 15).

The fixed point of BP does not depend on the schedule's bookkeeping, so mutants of the incremental
sums of the sequential schedule, of the zero counts and of the initial messages survived the tests
that only look at converged results. Here the beliefs after a fixed number of iterations, before
convergence, are compared with a plain sum-product written over dicts in probability space (where
zeros need no special care), for both schedules, on loopy models with zeros.
"""

import itertools
import re
import warnings

import numpy as np
import pytest

from pgm import Factor
from pgm.inference.belief_propagation import belief_propagation


def oracle_bp(factors, iterations, schedule, damping=0.0):
    """Sum-product on the factor graph, messages as normalised probability vectors.

    One iteration updates every factor-to-variable message once: "parallel" from the previous
    iteration's messages, "sequential" factor by factor in input order with the newest ones.
    Returns the variable beliefs and the last iteration's largest message change.
    """
    card = {}
    for f in factors:
        card.update(f.cardinalities())
    f2v = {
        (a, v): np.full(card[v], 1.0 / card[v]) for a, f in enumerate(factors) for v in f.variables
    }

    def normalised(m):
        return m / m.sum()

    def v2f(a, v):
        m = np.ones(card[v])
        for b, g in enumerate(factors):
            if b != a and v in g.variables:
                m = m * f2v[(b, v)]
        return normalised(m)

    def messages_out(a):
        f = factors[a]
        incoming = {v: v2f(a, v) for v in f.variables}
        out = {}
        for i, v in enumerate(f.variables):
            m = np.zeros(card[v])
            for x in itertools.product(*(range(k) for k in f.cardinality)):
                w = f.values[x]
                for j, u in enumerate(f.variables):
                    if j != i:
                        w = w * incoming[u][x[j]]
                m[x[i]] += w
            out[v] = normalised(m)
        return out

    residual = np.inf
    for _ in range(iterations):
        residual = 0.0
        if schedule == "parallel":
            new = {a: messages_out(a) for a in range(len(factors))}
        for a in range(len(factors)):
            out = new[a] if schedule == "parallel" else messages_out(a)
            for v, m in out.items():
                m = (1 - damping) * m + damping * f2v[(a, v)]
                residual = max(residual, float(np.abs(m - f2v[(a, v)]).max()))
                f2v[(a, v)] = m
    beliefs = {}
    for v in card:
        b = np.ones(card[v])
        for a, f in enumerate(factors):
            if v in f.variables:
                b = b * f2v[(a, v)]
        beliefs[v] = normalised(b)
    return beliefs, residual


def loop_with_zeros(seed):
    """A loopy model with a factor of arity 3 and zeros in two tables."""
    rng = np.random.default_rng(seed)
    table = lambda *shape: rng.uniform(0.2, 3.0, shape)  # noqa: E731
    zero_ab = table(2, 3)
    zero_ab[1, 0] = zero_ab[0, 2] = 0.0
    zero_c = table(2)
    zero_c[1] = 0.0
    return [  # C's zero first, so that later factors of C in a sweep must keep counting it
        Factor(["C"], [2], zero_c, allow_zero=True),
        Factor(["A", "B"], [2, 3], zero_ab, allow_zero=True),
        Factor(["B", "C", "D"], [3, 2, 2], table(3, 2, 2)),
        Factor(["D", "A"], [2, 2], table(2, 2)),
        Factor(["A"], [2], table(2)),
        Factor(["C", "A"], [2, 2], table(2, 2)),
    ]


@pytest.mark.parametrize("schedule", ["parallel", "sequential"])
@pytest.mark.parametrize("damping", [0.0, 0.3])
def test_beliefs_after_each_iteration_match_the_oracle(schedule, damping):
    with warnings.catch_warnings():  # log 0 of the zeros, and no damping, warn nothing
        warnings.simplefilter("error")
        _beliefs_match_the_oracle(schedule, damping)


def _beliefs_match_the_oracle(schedule: str, damping: float) -> None:
    for seed in range(2):
        factors = loop_with_zeros(seed)
        for n in (1, 2, 3):
            bp = belief_propagation(
                factors, max_iters=n, tol=0.0, schedule=schedule, damping=damping
            )
            beliefs, residual = oracle_bp(factors, n, schedule, damping)
            assert bp.iterations == n and bp.converged is False
            for v, b in beliefs.items():
                np.testing.assert_allclose(bp.marginal(v).values, b, rtol=1e-10, atol=1e-12)
            assert bp.max_residual == pytest.approx(residual, rel=1e-9, abs=1e-14)


def test_a_uniform_model_converges_in_one_iteration():
    # the initial messages are uniform, so the first update changes nothing
    bp = belief_propagation(
        [Factor(["A", "B"], [2, 3], np.ones(6)), Factor(["B"], [3], np.ones(3))]
    )
    assert bp.converged and bp.iterations == 1 and bp.max_residual == 0.0


def test_bps_own_guard_refuses_impossible_evidence_without_a_warning(monkeypatch):
    # the exact check up front is skipped for models too wide to eliminate; then BP's all-zero
    # message must give the same error, and quietly (no 0 / 0 warning on the way)
    import pgm.inference.belief_propagation as bp_module

    monkeypatch.setattr(bp_module, "check_possible", lambda *args: None)
    ab = Factor(["A", "B"], [2, 3], [[1.0, 1.0, 1.0], [0.0, 1.0, 1.0]], allow_zero=True)
    bc = Factor(["B", "C"], [3, 2], [[1.0, 1.0], [1.0, 0.0], [1.0, 0.0]], allow_zero=True)
    for evidence in ({"A": 1, "C": 1}, {"A": 1, "B": 0}):  # by propagation; a factor's zero
        message = f"belief propagation: the evidence {evidence} has probability zero"
        for schedule in ("parallel", "sequential"):
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                with pytest.raises(ValueError, match=re.escape(message)):
                    belief_propagation([ab, bc], evidence=evidence, schedule=schedule)


def test_tol_zero_never_converges_and_the_default_is_200_iterations():
    uniform = [Factor(["A", "B"], [2, 3], np.ones(6))]
    bp = belief_propagation(uniform, tol=0.0, max_iters=3)  # residual 0 is not below 0
    assert bp.converged is False and bp.iterations == 3 and bp.max_residual == 0.0
    s = np.array([-1.0, 1.0])  # the frustrated triangle: parallel BP oscillates
    fs = [Factor([i], [2], np.exp(0.5 * s)) for i in range(3)]
    fs += [Factor([i, (i + 1) % 3], [2, 2], np.exp(-3.0 * np.outer(s, s))) for i in range(3)]
    bp = belief_propagation(fs)
    assert bp.converged is False and bp.iterations == 200


def test_option_and_input_messages():
    from pgm.examples import mutually_assured_destruction

    P = mutually_assured_destruction()
    for kwargs, message in [
        ({"max_iters": 2.5}, "max_iters must be a positive integer; got 2.5"),
        ({"max_iters": True}, "max_iters must be a positive integer; got True"),
        ({"tol": -1.0}, "tol must be a non-negative number; got -1.0"),
        ({"tol": "a"}, "tol must be a non-negative number; got 'a'"),
    ]:
        with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
            belief_propagation(P, **kwargs)
    assert belief_propagation(P, max_iters=1).iterations == 1
    with pytest.raises(ValueError, match="^belief propagation needs at least one factor$"):
        belief_propagation([])
    ab = Factor(["A", "B"], [2, 3], [[1.0, 1.0, 1.0], [0.0, 1.0, 1.0]], allow_zero=True)
    bc = Factor(["B", "C"], [3, 2], [[1.0, 1.0], [1.0, 0.0], [1.0, 0.0]], allow_zero=True)
    message = (
        "belief propagation: the evidence {'A': 1, 'C': 1} has probability zero under the model, "
        "so P(x | e) is undefined"
    )
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        belief_propagation([ab, bc], evidence={"A": 1, "C": 1})


def test_evidence_by_state_name():
    from pgm.examples import mutually_assured_destruction

    named = belief_propagation(
        mutually_assured_destruction(state_names=True), evidence={"A": "attack"}
    )
    plain = belief_propagation(mutually_assured_destruction(), evidence={"A": 1})
    np.testing.assert_array_equal(named.marginal("B").values, plain.marginal("B").values)


def test_factor_beliefs_and_evidence_marginals_are_complete_factors():
    from pgm import variable_elimination

    rng = np.random.default_rng(3)
    chain = [
        Factor(["A", "B"], [2, 3], rng.uniform(0.5, 2.0, (2, 3))),
        Factor(["B", "C"], [3, 2], rng.uniform(0.5, 2.0, (3, 2))),
        Factor(["C", "D"], [2, 2], rng.uniform(0.5, 2.0, (2, 2))),
    ]
    bp = belief_propagation(chain, evidence={"D": 1})
    assert [b.variables for b in bp.factor_beliefs] == [("A", "B"), ("B", "C"), ("C",)]
    for b in bp.factor_beliefs:
        assert b.cardinality == tuple(bp.marginal(v).cardinality[0] for v in b.variables)
        assert b.allow_zero is True
        exact = variable_elimination(chain, list(b.variables), {"D": 1})
        np.testing.assert_allclose(b.values, exact.aligned(b.variables), atol=1e-12)
    d = bp.marginal("D")
    assert d.cardinality == (2,) and d.allow_zero is True
    np.testing.assert_array_equal(d.values, [0.0, 1.0])


def test_a_marginal_allows_zeros_exactly_where_it_has_one():
    bp = belief_propagation(loop_with_zeros(0))
    assert bp.marginal("C").values[1] == 0.0 and bp.marginal("C").allow_zero is True
    for v in "ABD":
        assert bp.marginal(v).values.min() > 0 and bp.marginal(v).allow_zero is False


def test_impossible_evidence_that_bp_cannot_see_is_refused_up_front():
    # Given A = 1, B, C, D must be pairwise different: an odd cycle of "not equal" constraints,
    # impossible with two states, yet BP's messages all stay uniform (no zero to notice). The
    # exact check before BP is what refuses it.
    def not_equal_if_a(u, w):
        t = np.ones((2, 2, 2))
        t[1, 0, 0] = t[1, 1, 1] = 0.0
        return Factor(["A", u, w], [2, 2, 2], t, allow_zero=True)

    factors = [not_equal_if_a("B", "C"), not_equal_if_a("C", "D"), not_equal_if_a("D", "B")]
    assert belief_propagation(factors).converged  # A = 0 is possible
    message = (
        "belief propagation: the evidence {'A': 1} has probability zero under the model, "
        "so P(x | e) is undefined"
    )
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        belief_propagation(factors, evidence={"A": 1})


def test_the_sequential_residual_counts_each_factors_actual_change():
    # Two factors of one signature, phi(Y, W) then phi(Y, Z): the first sends Y to state 1, which
    # makes the second's message to Z nearly uniform; computed before that update it would be
    # sharply peaked (a change of about 0.9). The residual is of the updates made.
    m = 1e6
    a = Factor(["Y", "W"], [2, 10], np.vstack([np.full(10, 1e-9), np.ones(10)]))
    b = Factor(["Y", "Z"], [2, 10], np.vstack([[m] + [1.0] * 9, np.ones(10)]))
    bp = belief_propagation([a, b], schedule="sequential", max_iters=1, tol=0.0)
    _, residual = oracle_bp([a, b], 1, "sequential")
    assert residual < 0.51
    assert bp.max_residual == pytest.approx(residual, rel=1e-9)


def test_a_three_state_marginal_with_a_zero_allows_zeros():
    f = Factor(["A", "B"], [3, 2], [[0.0, 0.0], [1.0, 2.0], [3.0, 1.0]], allow_zero=True)
    marginal = belief_propagation([f]).marginal("A")
    np.testing.assert_allclose(marginal.values, [0.0, 3 / 7, 4 / 7])
    assert marginal.allow_zero is True
