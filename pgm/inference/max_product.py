"""MAP inference by max-product variable elimination (the max counterpart of Section 2.4's sums).

The most probable joint assignment of a Gibbs distribution (Definition 2.3) given evidence E = e,

    x* = argmax_x P(x | e) = argmax_x prod_c phi_c(x_c, e),

needs no partition function: eliminating one variable X takes a max where sum-product takes a sum,

    tau(x_N) = max_x prod_{c : X in c} phi_c(x, x_N),

and the maximiser is read back in reverse elimination order (*traceback*): the variable eliminated
last takes the value maximising its clique table, and each earlier one the value maximising its
clique table at the values already chosen for the later variables it was joined to. Every table is
kept in log space (max_x sum_c log phi_c needs no shift), so no product underflows.

With ``variables`` (a subset Q) the query is the *marginal* MAP argmax_{x_Q} P(x_Q | e), pgmpy's
``map_query(variables=...)``: the other free variables are summed out first, then Q is maximised.
That is not the restriction of the joint MAP to Q in general.

The *max-marginals* max_{x_rest} P(x_i, x_rest | e) are the beliefs of max-product calibration of
the elimination clique tree (:func:`pgm.all_marginals` with max for sum); the largest entry of every
one of them is P(x* | e), attained at x*_i.

Example 2.1: mutual destruction, A = B = C = 1, is the most probable outcome; told that A does not
attack, the most probable is that nobody does (phi = 10 * 10 * 10 of Z(A = 0) = 1530):

>>> from pgm.examples import mutually_assured_destruction
>>> P = mutually_assured_destruction()
>>> best = map_query(P)
>>> best.assignment, round(best.probability, 5)          # 100 * 200 * 20 / 406740
({'A': 1, 'B': 1, 'C': 1}, 0.98343)
>>> calm = map_query(P, evidence={"A": 0})
>>> calm.assignment, round(calm.probability, 5)          # 1000 / 1530
({'B': 0, 'C': 0}, 0.65359)
>>> max_marginals(P)["C"].values                        # (5000, 400000) / 406740
array([0.01229287, 0.98342922])
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pgm.factor import Factor, Variable, as_variables, cardinalities, state_names
from pgm.inference.common import check_evidence, factors_of, zero_probability
from pgm.inference.elimination import (
    _check_order,
    _combine_max,
    _eliminate,
    _log_product,
    _log_total,
    _Table,
    _tables,
    _two_pass,
    elimination_order,
    log_partition_function,
)


@dataclass(frozen=True)
class MAPResult:
    """The output of :func:`map_query`.

    Attributes
    ----------
    assignment:
        ``{variable: value}`` of the most probable assignment of the query variables (every free
        variable by default; evidence variables are not repeated). On ties, the first maximiser
        in each clique table's row-major order.
    probability:
        P(x*_Q | e), the probability of that assignment given the evidence.
    log_probability:
        log P(x*_Q | e) (exact even where the probability underflows).
    """

    assignment: dict[Variable, int]
    probability: float
    log_probability: float


def _max_eliminate(
    tables: list[_Table], order: Sequence[Variable], card: Mapping[Variable, int]
) -> tuple[list[_Table], list[tuple[Variable, tuple[Variable, ...], np.ndarray]]]:
    """Max the variables of ``order`` out, in turn; what is left, and each step's clique log
    table (variable, clique variables, log table) for the traceback."""
    live = list(tables)
    steps = []
    for v in order:
        involved = [t for t in live if v in t.vars]
        live = [t for t in live if v not in t.vars]
        if not involved:
            continue
        clique, log_t = _log_product(involved, (v,), card)
        steps.append((v, clique, log_t))
        rest = tuple(u for u in clique if u != v)
        live.append(_combine_max(involved, rest, card))
    return live, steps


def _traceback(
    steps: list[tuple[Variable, tuple[Variable, ...], np.ndarray]],
) -> dict[Variable, int]:
    """The maximiser, read back from the last elimination step to the first."""
    x: dict[Variable, int] = {}
    for v, clique, log_t in reversed(steps):
        index = tuple(slice(None) if u == v else x[u] for u in clique)
        x[v] = int(np.argmax(log_t[index]))
    return x


def map_query(
    factors: Any,
    variables: Variable | Sequence[Variable] | None = None,
    evidence: Mapping[Variable, int] | Iterable[tuple[Variable, int]] | None = None,
    order: Sequence[Variable] | None = None,
) -> MAPResult:
    """The most probable assignment argmax_{x_Q} P(x_Q | e), by max-product variable elimination.

    ``factors`` is a list of factors, one Factor or a :class:`~pgm.gibbs.GibbsDistribution`.
    ``variables`` defaults to every free (non-evidence) variable: the joint MAP. A subset is the
    marginal MAP (the others summed out first, see the module docstring). ``order`` orders the
    maximised variables (by default min-fill's). Evidence of probability zero is a ValueError, as
    in every inference routine.
    """
    factors = factors_of(factors, "map_query")
    card = cardinalities(factors)
    evidence = check_evidence(evidence, card, state_names(factors))
    free = [v for v in card if v not in evidence]
    if variables is None:
        query = free
    else:
        query = list(as_variables(variables, card))
        if len(set(query)) != len(query):
            raise ValueError(f"map_query: query {query} repeats a variable")
        for q in query:
            if q not in card:
                raise ValueError(f"map_query: query variable {q!r} is in no factor")
            if q in evidence:
                raise ValueError(f"map_query: query variable {q!r} is also given as evidence")
    hidden = [v for v in free if v not in set(query)]
    tables = _tables(factors, evidence)
    if hidden:  # marginal MAP: sum the others out first
        tables, _ = _eliminate(tables, elimination_order(factors, hidden, exclude=evidence), card)
    if order is None:
        scopes = [
            Factor._trusted(t.vars, tuple(card[u] for u in t.vars), t.values, True)
            for t in tables
            if t.vars
        ]
        order = elimination_order(scopes, query) if query else []
    else:
        order = _check_order(order, query)
    left, steps = _max_eliminate(tables, order, card)
    log_max = float(sum(_log_total(t) for t in left))  # every left table is a scalar
    log_z = log_partition_function(factors, evidence)
    if log_z == -math.inf or log_max == -math.inf:
        raise zero_probability("map_query", evidence)
    x = _traceback(steps)
    log_p = min(log_max - log_z, 0.0)
    return MAPResult({v: x[v] for v in query}, float(math.exp(log_p)), float(log_p))


def max_marginals(
    factors: Any,
    evidence: Mapping[Variable, int] | Iterable[tuple[Variable, int]] | None = None,
    order: Sequence[Variable] | None = None,
) -> dict[Variable, Factor]:
    """max_{x_rest} P(x_i, x_rest | e) for every free variable i, by max-product calibration.

    Each table gives, for every value of X_i, the probability of the best assignment that takes
    it; its largest entry is P(x* | e) for every i. Not normalised (the entries do not sum to 1).
    """
    factors = factors_of(factors, "max_marginals")
    card = cardinalities(factors)
    evidence = check_evidence(evidence, card, state_names(factors))
    beliefs, log_max = _two_pass(factors, card, evidence, order, _combine_max, "max_marginals")
    log_z = log_partition_function(factors, evidence)
    if log_z == -math.inf:
        raise zero_probability("max_marginals", evidence)
    # b_i(x_i) is the best product over i's own connected part with X_i = x_i; the other parts
    # contribute their own maxima, so m_i = P(x* | e) b_i / max b_i.
    best = math.exp(min(log_max - log_z, 0.0))
    out = {}
    names = state_names(factors)
    for v, b in beliefs.items():
        p = best * b.values / b.values.max()
        out[v] = Factor._trusted((v,), (card[v],), p, bool(np.any(p == 0)), names)
    return out
