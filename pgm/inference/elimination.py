"""Exact inference by variable elimination (sum-product), in log space.

For factors phi_c and a query Q with evidence E = e,

    P(x_Q | e) proportional to  sum_{x_rest} prod_c phi_c(x_c, e).

Eliminating one variable X multiplies the factors that mention X and sums X out:

    tau(x_N) = sum_x prod_{c : X in c} phi_c(x, x_N),

where N is X's set of neighbours among the remaining variables. The cost is exponential in the size
of the largest such N (the induced width of the order), so the order matters; the default is the
cheapest of the greedy *min-fill* order and the variables' own order (see
:func:`elimination_order`).

Every intermediate table is held as log phi, each product is formed as an ``einsum`` of the shifted
tables exp(log phi - max log phi) and the shifts are added back in log space, so partition functions
far beyond the float range (a 64 x 64 Ising grid has log Z of order 10^4) stay exact. A table
whose own range is wider than the floats' (1e-300 beside 1e300, where a shifted entry would
underflow to 0) also keeps its logs, and the steps that read it are taken in log space (a sum of
log tables, then a log-sum-exp), as is any step whose shifted product comes too close to
underflow: so any positive model whose log Z is finite gets exact marginals and log Z, whatever
the range of its factors (issue 24).

Queries on one model share what does not change between them: the order, each query's planned
einsum steps, and the model's own forward pass, whose results a query reuses wherever its steps
are the same (:class:`EliminationCache`, in "the fast path" below; issue 12). The plain path
(:func:`_eliminate`) is what the plans are tested against, and what answers where they cannot.

Example 2.1:

>>> from pgm.examples import mutually_assured_destruction
>>> P = mutually_assured_destruction()
>>> float(np.exp(log_partition_function(P.factors)))
406740.0...
>>> variable_elimination(P.factors, ["A"]).values
array([0.00376162, 0.99623838])
>>> variable_elimination(P.factors, ["C"], evidence={"A": 0, "B": 1}).values  # (500, 20) / 520
array([0.96153846, 0.03846154])
"""

from __future__ import annotations

import math
import string
import weakref
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from pgm.factor import Factor, Variable, as_assignment, as_variables, cardinalities, state_names
from pgm.inference.common import check_evidence, factors_of, has_zeros, zero_probability


class _Table(NamedTuple):
    """A table held as ``values * exp(log_scale)``, with ``values``' largest entry 1.

    The scale keeps products of many factors inside the float range without taking logs and
    exponentials of every table at every step: each step multiplies the scaled tables (entries at
    most 1) with one ``einsum``, rescales the result by its largest entry, and adds the scales.

    A table whose own range is wider than the floats' (an entry below ``_TINY`` times the largest:
    1e-300 beside 1e300) cannot be held scaled without its small entries underflowing to 0; it
    also keeps ``logs`` = log ``values``, exact, and every step that reads it is taken in log
    space. So any positive model whose log Z is finite gets exact marginals and log Z.
    """

    vars: tuple[Variable, ...]
    values: np.ndarray
    log_scale: float
    logs: np.ndarray | None = None  # log values (-inf at zeros), where values alone underflow


#: Smallest entry, relative to the largest, that a scaled table holds without also keeping its
#: logs; and the smallest entry a scaled einsum may return before its step is redone in logs. The
#: terms an einsum drops to underflow are each below 2.3e-308 and there are at most
#: MAX_TABLE_ENTRIES = 2^24 of them: an absolute error below 4e-301, a relative one below 4e-21
#: for any entry of at least 1e-280.
_TINY = 1e-280
_LOG_TINY = math.log(_TINY)


#: Largest table one elimination step may build (2^24 doubles = 128 MiB).
MAX_TABLE_ENTRIES = 1 << 24
#: "auto" orders look beyond min-fill only when min-fill builds a table larger than this.
SMALL_TABLE_ENTRIES = 1 << 14


def _scaled(variables: tuple[Variable, ...], values: np.ndarray, log_scale: float = 0.0) -> _Table:
    m = float(values.max())
    if not m > 0:  # an all-zero table (possible only with allow_zero factors)
        return _Table(variables, np.zeros_like(values, dtype=np.float64), -math.inf)
    scaled = values / m
    return _Table(variables, scaled, log_scale + math.log(m), _logs_if_wide(values, scaled, m))


def _logs_if_wide(values: np.ndarray, scaled: np.ndarray, m: float) -> np.ndarray | None:
    """log(values / m), exact, where ``scaled = values / m`` holds a positive entry below _TINY
    (underflowed or about to); else None."""
    positive = values > 0
    if not (positive & (scaled < _TINY)).any():
        return None
    with np.errstate(divide="ignore"):
        return np.log(values) - math.log(m)


def _tables(factors: Iterable[Factor], evidence: Mapping[Variable, int]) -> list[_Table]:
    tables = []
    for f in factors:
        if not isinstance(f, Factor):
            raise TypeError(f"expected Factor objects; got {f!r}")
        if evidence and not f.scope.isdisjoint(evidence):
            r = f.reduce(evidence)
            tables.append(_scaled(r.variables, r.values))
        else:
            scaled, log_m = f.scaled_values()
            logs = _logs_if_wide(f.values, scaled, math.exp(log_m)) if log_m > -math.inf else None
            tables.append(_Table(f.variables, scaled, log_m, logs))
    return tables


def _low(t: _Table) -> float:
    """log of the smallest positive entry of a scaled table (0 for a table without one)."""
    m = float(t.values.min())
    if m > 0:
        return math.log(m)
    positive = t.values[t.values > 0]
    return math.log(float(positive.min())) if positive.size else 0.0


def _check_size(
    tables: Sequence[_Table], out_vars: tuple[Variable, ...], card: Mapping[Variable, int]
) -> dict[Variable, None]:
    """The variables one step joins (in order); a ValueError where the table would not fit."""
    return _check_join([t.vars for t in tables], out_vars, card)


def _check_join(
    scopes: Sequence[tuple[Variable, ...]],
    out_vars: tuple[Variable, ...],
    card: Mapping[Variable, int],
) -> dict[Variable, None]:
    """:func:`_check_size` for tables given by their variables."""
    involved = dict.fromkeys([u for vs in scopes for u in vs] + list(out_vars))
    if len(involved) > len(string.ascii_letters):
        raise ValueError(
            f"an elimination step would join {len(involved)} variables in one table: the model's "
            "induced width is too large for exact inference; use gibbs_sampling or mean_field"
        )
    size = math.prod(card[v] for v in involved)
    if size > MAX_TABLE_ENTRIES:
        raise ValueError(
            f"an elimination step would build a table of {size:.3g} entries (limit "
            f"{MAX_TABLE_ENTRIES}): the model's induced width is too large for exact inference; "
            "use gibbs_sampling, belief_propagation or mean_field"
        )
    return involved


def _combine(
    tables: Sequence[_Table], out_vars: tuple[Variable, ...], card: Mapping[Variable, int]
) -> _Table:
    """The product of the tables, summed over every variable not in ``out_vars``."""
    involved = _check_size(tables, out_vars, card)
    letters = dict(zip(involved, string.ascii_letters, strict=False))
    scale = 0.0
    constant = 1.0
    operands, spec = [], []
    held = {u for t in tables for u in t.vars}
    for v in out_vars:
        if v not in held:  # a message over a separator variable no input holds: constant in it
            operands.append(np.ones(card[v]))
            spec.append(letters[v])
    for t in tables:
        scale += t.log_scale
        if t.vars:
            operands.append(t.values)
            spec.append("".join(letters[v] for v in t.vars))
        else:  # a scalar (a fully reduced factor or a finished message)
            constant *= float(t.values)
    if not math.isfinite(scale) or constant == 0.0:
        return _Table(out_vars, np.zeros([card[v] for v in out_vars]), -math.inf)
    if any(t.logs is not None for t in tables):  # wider than the floats: the step in logs
        return _combine_in_logs(tables, out_vars, card, scale)
    if operands:
        expr = ",".join(spec) + "->" + "".join(letters[v] for v in out_vars)
        # No path optimisation: a single pass costs the clique size, which is already bounded,
        # and einsum_path would cost more than the sum on these small tables.
        out = np.einsum(expr, *operands, optimize=False)
    else:
        out = np.ones([card[v] for v in out_vars])
    # Exact as it is when no product of positive entries can fall below _TINY (zeros in the
    # result are then true zeros); a positive model's result is also exact when its smallest
    # entry is at least _TINY (see _TINY). Anything else is redone in logs.
    if sum(_low(t) for t in tables if t.vars) + math.log(constant) < _LOG_TINY:
        if not (out.min() >= _TINY and all(t.values.all() for t in tables)):
            return _combine_in_logs(tables, out_vars, card, scale)
    return _scaled(out_vars, out * constant, scale)


def _combine_in_logs(
    tables: Sequence[_Table],
    out_vars: tuple[Variable, ...],
    card: Mapping[Variable, int],
    scale: float,
) -> _Table:
    """The slow, safe way for products that underflow even when scaled: all in log space."""
    full, total = _log_product(tables, out_vars, card)
    result = _logsumexp(total, tuple(i for i, v in enumerate(full) if v not in out_vars))
    return _from_logs(full, result, out_vars, scale)


def _log_product(
    tables: Sequence[_Table], out_vars: tuple[Variable, ...], card: Mapping[Variable, int]
) -> tuple[tuple[Variable, ...], np.ndarray]:
    """(variables, sum_t log t.values) over every variable of the tables and ``out_vars``
    (the scales left out; -inf at zeros)."""
    full = tuple(dict.fromkeys([v for t in tables for v in t.vars] + list(out_vars)))
    total = np.zeros([card[v] for v in full])  # out_vars no table holds stay constant (0 in logs)
    for t in tables:
        if t.logs is not None:
            log_t = t.logs
        else:
            with np.errstate(divide="ignore"):
                log_t = np.log(t.values)
        perm = np.transpose(log_t, [t.vars.index(v) for v in full if v in t.vars])
        total = total + perm.reshape([card[v] if v in t.vars else 1 for v in full])
    return full, total


def _from_logs(
    full: tuple[Variable, ...], result: np.ndarray, out_vars: tuple[Variable, ...], scale: float
) -> _Table:
    """A log table over the variables of ``full`` that are in ``out_vars`` as a scaled
    :class:`_Table`, its axes in ``out_vars`` order."""
    kept = [v for v in full if v in out_vars]
    result = np.transpose(result, [kept.index(v) for v in out_vars])
    m = float(result.max())
    if not (math.isfinite(m) and math.isfinite(scale)):  # every entry zero
        return _Table(out_vars, np.zeros(result.shape), -math.inf)
    shifted = result - m
    values = np.exp(shifted)
    wide = bool((np.isfinite(shifted) & (shifted < _LOG_TINY)).any())
    return _Table(out_vars, values, scale + m, shifted if wide else None)


def _combine_max(
    tables: Sequence[_Table], out_vars: tuple[Variable, ...], card: Mapping[Variable, int]
) -> _Table:
    """The product of the tables, maximised over every variable not in ``out_vars``
    (the max-product step). In log space, where a max needs no shift and cannot underflow."""
    _check_size(tables, out_vars, card)
    scale = sum(t.log_scale for t in tables)
    full, total = _log_product(tables, out_vars, card)
    drop = tuple(i for i, v in enumerate(full) if v not in out_vars)
    return _from_logs(full, total.max(axis=drop) if drop else total, out_vars, scale)


def _logsumexp(a: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    if not axes:
        return a
    m = np.max(a, axis=axes, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.sum(np.exp(a - m), axis=axes)) + np.squeeze(m, axis=axes)


def _graph(factors: Sequence[Factor], exclude: set) -> dict[Variable, set[Variable]]:
    adj: dict[Variable, set[Variable]] = {}
    for f in factors:
        scope = [a for a in f.variables if a not in exclude]
        for a in scope:
            adj.setdefault(a, set()).update(b for b in scope if b != a)
    return adj


class OrderCost(NamedTuple):
    """What eliminating in some order costs: induced width, entries built in all, largest table."""

    width: int
    total: int
    largest: int


def order_cost(
    factors: Iterable[Factor], order: Sequence[Variable], exclude: Iterable[Variable] = ()
) -> OrderCost:
    """The :class:`OrderCost` of eliminating ``order``, in turn (no table is built)."""
    factors = factors_of(factors, "order_cost")
    card = cardinalities(factors)
    adj = _graph(factors, set(exclude))
    width, total, largest = 0, 0, 0
    for v in order:
        nb = adj.pop(v)
        width = max(width, len(nb))
        size = math.prod(card[u] for u in nb) * card[v]
        total += size
        largest = max(largest, size)
        for a in nb:
            adj[a].discard(v)
            adj[a].update(nb - {a})
    return OrderCost(width, total, largest)


def _greedy(
    factors: Sequence[Factor],
    card: Mapping[Variable, int],
    todo: list[Variable],
    heuristic: str,
    exclude: set,
) -> list[Variable]:
    rank = {v: i for i, v in enumerate(card)}
    adj = _graph(factors, exclude)

    def cost(v: Variable) -> tuple:
        nb = adj[v]
        weight = math.prod(card[u] for u in nb) * card[v]
        if heuristic == "min-degree":
            return (len(nb), weight, rank[v])
        if heuristic == "min-weight":
            return (weight, len(nb), rank[v])
        missing = sum(len(nb - adj[a]) for a in nb) - len(nb)  # ordered non-adjacent pairs
        return (missing // 2, weight, rank[v])

    costs = {v: cost(v) for v in todo}
    order = []
    while costs:
        v = min(costs, key=costs.__getitem__)
        del costs[v]
        nb = adj.pop(v)
        for a in nb:
            adj[a].discard(v)
            adj[a].update(nb - {a})
        # Only v's neighbours and their neighbours can have a new degree or fill-in count.
        touched = set(nb)
        for a in nb:
            touched |= adj[a]
        for a in touched:
            if a in costs:
                costs[a] = cost(a)
        order.append(v)
    return order


HEURISTICS = ("auto", "min-fill", "min-weight", "min-degree", "natural")


def elimination_order(
    factors: Iterable[Factor],
    eliminate: Iterable[Variable] | None = None,
    heuristic: str = "auto",
    exclude: Iterable[Variable] = (),
    candidates: Iterable[Sequence[Variable]] = (),
) -> list[Variable]:
    """An elimination order for ``eliminate`` (default: every variable not excluded).

    ``heuristic``:

    - ``"min-fill"``: greedily eliminate the variable adding the fewest fill-in edges (then the
      smallest new table, then the first);
    - ``"min-weight"``: the smallest new table first; ``"min-degree"``: the fewest neighbours first;
    - ``"natural"``: the order the variables are listed in;
    - ``"auto"`` (default): min-fill when its largest table is small (at most 2^14 entries);
      otherwise the cheapest (fewest table entries built in all, among the orders whose largest
      table fits in memory) of min-fill, natural and any ``candidates``.
      The greedy rules are optimal on trees but eat a large grid diagonally from its corners:
      width 10 on an 8 x 8 grid, where the row-by-row order has width 8 (yet builds more entries
      in all), and width 29 on a 20 x 20 grid, a table of 2^30 entries, where row by row needs
      only 2^21. A model that knows its shape offers such orders as candidates
      (:meth:`pgm.GridMRF.elimination_order` does).

    ``exclude`` lists variables taken out of the graph beforehand (observed evidence, which no
    longer joins its neighbours). Candidate orders may list more variables than are eliminated;
    the others are skipped.

    >>> from pgm.examples import ising_grid
    >>> order = elimination_order(ising_grid(3, 3).factors, heuristic="min-fill")
    >>> order[:4]   # the corners first: eliminating them adds no edge
    [(0, 0), (0, 2), (2, 0), (2, 2)]
    >>> g = ising_grid(8, 8).factors
    >>> [order_cost(g, elimination_order(g, heuristic=h)) for h in ("min-fill", "natural")]
    [OrderCost(width=10, total=9822, largest=2048), OrderCost(width=8, total=26614, largest=512)]
    """
    factors = factors_of(factors, "elimination_order")
    card = cardinalities(factors)
    exclude = set(as_variables(exclude, card))
    if eliminate is None:
        todo = [v for v in card if v not in exclude]
    else:
        todo = list(dict.fromkeys(as_variables(eliminate, card)))
    for v in todo:
        if v not in card:
            raise ValueError(f"cannot eliminate {v!r}: no factor mentions it")
        if v in exclude:
            raise ValueError(f"cannot both eliminate and exclude {v!r}")
    if heuristic not in HEURISTICS:
        raise ValueError(f"unknown elimination heuristic {heuristic!r}; choose one of {HEURISTICS}")
    if heuristic == "natural":
        return todo
    if heuristic != "auto":
        return _greedy(factors, card, todo, heuristic, exclude)
    greedy = _greedy(factors, card, todo, "min-fill", exclude)
    if order_cost(factors, greedy, exclude).largest <= SMALL_TABLE_ENTRIES:
        return greedy  # cheap already: not worth the time to look further
    wanted = set(todo)
    options = [greedy, todo]
    for c in candidates:
        c = [v for v in c if v in wanted]
        if len(set(c)) == len(c) == len(todo):
            options.append(c)

    def key(o: list[Variable]) -> tuple[bool, int]:
        cost = order_cost(factors, o, exclude)
        return (cost.largest > MAX_TABLE_ENTRIES, cost.total)

    return min(options, key=key)


def _eliminate(
    tables: list[_Table],
    order: Sequence[Variable],
    card: Mapping[Variable, int],
    keep_steps: bool = False,
) -> tuple[list[_Table], list[tuple[Variable, _Table]]]:
    """Sum the variables of ``order`` out, in turn; returns what is left (and, if asked, each
    step's clique table, which backward sampling needs)."""
    steps = []
    live: dict[int, _Table] = dict(enumerate(tables))
    holding: dict[Variable, set[int]] = {}
    for k, t in live.items():
        for u in t.vars:
            holding.setdefault(u, set()).add(k)
    next_id = len(live)
    for v in order:
        ids = sorted(holding.pop(v, ()))
        if not ids:
            continue
        involved = [live.pop(k) for k in ids]
        clique = tuple(dict.fromkeys(u for t in involved for u in t.vars))
        rest = tuple(u for u in clique if u != v)
        for t, k in zip(involved, ids, strict=True):
            for u in t.vars:
                if u != v:
                    holding[u].discard(k)
        if keep_steps:
            joint = _combine(involved, clique, card)
            steps.append((v, joint))
            if joint.logs is not None:
                summed = _logsumexp(joint.logs, (clique.index(v),))
                message = _from_logs(rest, summed, rest, joint.log_scale)
            else:
                message = _scaled(rest, joint.values.sum(axis=clique.index(v)), joint.log_scale)
        else:  # the einsum sums v out itself: no clique table
            message = _combine(involved, rest, card)
        live[next_id] = message
        for u in rest:
            holding[u].add(next_id)
        next_id += 1
    return list(live.values()), steps


def _log_total(t: _Table) -> float:
    if t.logs is not None:
        return float(_logsumexp(t.logs, tuple(range(t.logs.ndim)))) + t.log_scale
    total = float(t.values.sum())
    return math.log(total) + t.log_scale if total > 0 else -math.inf


def log_partition_function(
    factors: Iterable[Factor],
    evidence: Mapping[Variable, int] | None = None,
    order: Sequence[Variable] | None = None,
) -> float:
    """log Z = log sum_x prod_c phi_c(x_c) (with the evidence variables clamped, if any).

    ``factors`` may also be a :class:`~pgm.gibbs.GibbsDistribution` (or one Factor). The result is
    -inf when the evidence (or, with none, every assignment) has probability zero.
    """
    factors = factors_of(factors, "log_partition_function")
    card = cardinalities(factors)
    evidence = check_evidence(evidence, card, state_names(factors))
    tables = _tables(factors, evidence)
    free = [v for v in card if v not in evidence]
    if order is None:
        order = elimination_order(factors, free, exclude=evidence)
    else:
        order = _check_order(order, free)
    tables, _ = _eliminate(tables, order, card)
    return float(sum(_log_total(t) for t in tables))


def _check_order(order: Sequence[Variable], needed: Iterable[Variable]) -> list[Variable]:
    """``order`` restricted to ``needed``, which it must list, each variable once."""
    needed = set(needed)
    given = list(as_variables(order, needed))
    kept = [v for v in given if v in needed]
    if len(set(given)) != len(given) or set(kept) != needed:
        raise ValueError(
            f"elimination order must list each of {sorted(map(str, needed))} exactly once; "
            f"got {given}"
        )
    return kept


def variable_elimination(
    factors: Any,
    query: Variable | Sequence[Variable],
    evidence: Mapping[Variable, int] | None = None,
    order: Sequence[Variable] | None = None,
) -> Factor:
    """P(x_Q | x_E = e) by variable elimination: a normalised Factor over ``query``, in that order.

    ``factors`` is a list of factors, one Factor, or a :class:`~pgm.gibbs.GibbsDistribution`
    (whose own elimination order is then used, as the other inference routines accept one).
    ``query`` is a list of variables or a single one (``"A"``). ``order`` is the order in which the
    non-query, non-evidence variables are summed out (it may list the others too; they are
    skipped). By default it is the model's own order over the variables not observed
    (:func:`elimination_order`'s, found once per model and set of observed variables), in which
    the query variables keep their axes instead of being summed out: each table then holds at most
    the query variables beyond those it holds in the model's own pass. A query variable may not
    also be evidence. Evidence of probability zero is a ValueError (as in every inference routine).

    Queries on the same model share what does not change between them (see
    :class:`EliminationCache`); the answer is the plain elimination's
    (:func:`_variable_elimination_plain`) up to rounding. For the single-variable marginals of
    many variables at once, :func:`all_marginals` answers them all from one calibrated pass.
    """
    model = factors
    cache, factors, query, evidence, hidden = _query_inputs(model, query, evidence)
    own = _own_order(cache, model, factors, evidence)
    if order is not None:
        order = _check_order(order, hidden)
    table = cache.query(factors, query, evidence, order, own) if query else None
    if table is None:  # bounds too wide (or zeros) for the unchecked plan: the plain path
        if order is None:
            order = [v for v in own if v in hidden]
        return _eliminate_plainly(factors, cache, query, evidence, order)
    return _normalised(
        _Table(query, table, 0.0), cache.card, evidence, "variable elimination", cache.names
    )


def _variable_elimination_plain(
    factors: Any,
    query: Variable | Sequence[Variable],
    evidence: Mapping[Variable, int] | None = None,
    order: Sequence[Variable] | None = None,
) -> Factor:
    """:func:`variable_elimination` without plans or shared passes: every step joins its tables,
    sums, rescales by the largest entry and checks for underflow, as :func:`_eliminate` does (the
    oracle the fast path is tested against; also its fallback)."""
    model = factors
    cache, factors, query, evidence, hidden = _query_inputs(model, query, evidence)
    if order is None:
        order = [v for v in _own_order(cache, model, factors, evidence) if v in hidden]
    else:
        order = _check_order(order, hidden)
    return _eliminate_plainly(factors, cache, query, evidence, order)


def _query_inputs(
    model: Any, query: Variable | Sequence[Variable], evidence: Mapping[Variable, int] | None
) -> tuple[EliminationCache, list[Factor], tuple[Variable, ...], dict[Variable, int], set]:
    """(cache, factors, query, evidence, hidden variables), each checked."""
    factors = factors_of(model, "variable elimination")
    cache = _cache_of(model, factors)
    card = cache.card
    query = as_variables(query, card)
    evidence = as_assignment(evidence or {}, "evidence")
    if len(set(query)) != len(query):
        raise ValueError(f"query {query} repeats a variable")
    for q in query:
        if q not in card:
            raise ValueError(f"query variable {q!r} is in no factor")
        if q in evidence:
            raise ValueError(f"query variable {q!r} is also given as evidence")
    evidence = check_evidence(evidence, card, cache.names)
    wanted = set(query)
    hidden = {v for v in card if v not in evidence and v not in wanted}
    return cache, factors, query, evidence, hidden


def _own_order(
    cache: EliminationCache,
    model: Any,
    factors: Sequence[Factor],
    evidence: Mapping[Variable, int],
) -> list[Variable]:
    """The model's order over its free variables: a GibbsDistribution's own, else the cache's."""
    find = getattr(model, "elimination_order", None)  # a GibbsDistribution's cached order
    if callable(find):
        return find(exclude=list(evidence))
    return cache.order(factors, evidence)


def _eliminate_plainly(
    factors: Sequence[Factor],
    cache: EliminationCache,
    query: tuple[Variable, ...],
    evidence: dict[Variable, int],
    order: Sequence[Variable],
) -> Factor:
    tables, _ = _eliminate(_tables(factors, evidence), order, cache.card)
    return _normalised(
        _combine(tables, query, cache.card),
        cache.card,
        evidence,
        "variable elimination",
        cache.names,
    )


def _normalised(
    t: _Table,
    card: Mapping[Variable, int],
    evidence: Mapping[Variable, int],
    routine: str,
    names: Mapping[Variable, tuple[str, ...]] | None = None,
) -> Factor:
    if t.logs is not None:  # P = exp(log t - log sum t), each entry to full precision
        log_total = _logsumexp(t.logs, tuple(range(t.logs.ndim)))
        if log_total == -math.inf:
            raise zero_probability(routine, evidence)
        p = np.exp(t.logs - log_total)
    else:
        total = t.values.sum()
        if not total > 0:
            raise zero_probability(routine, evidence)
        p = t.values / total
    return Factor._trusted(t.vars, tuple(card[v] for v in t.vars), p, bool(np.any(p == 0)), names)


# -- the fast path: what every query on one model shares, worked out once ---------------------------
#
# A small model's single-variable query is mostly Python bookkeeping, not arithmetic: the 8 x 8
# Ising grid's 64 steps build under 10^4 entries in all, microseconds of einsum each, while reading
# the factors, finding the order and planning each step cost milliseconds a query (issue 12). What
# depends only on the model's factors and on which variables are observed is therefore worked out
# once per model and kept in an :class:`EliminationCache`:
#
# - the cardinalities, state names and each factor's log range r_f = log(max phi_f / min phi_f);
# - for a list of factors, the elimination order over the free variables, once per set of observed
#   variables (a GibbsDistribution keeps its own);
# - the plan of the model's *own pass* (every free variable summed out, in that order): each step's
#   einsum subscripts, the tables it reads and the power of two that rescales its result, if any
#   (below); and its results, for the latest evidence values, while they fit SHARED_PASS_ENTRIES;
# - per query, a plan of the steps it does not share with the own pass. With the model's order
#   (the default) those are the steps on the path from each query variable's step to the root of
#   the elimination tree, run again with the query axes kept (:meth:`EliminationCache.path_plan`):
#   15 steps on average on the 8 x 8 grid, instead of 64. With an order of the caller's, the
#   query resumes the own pass after the steps the two orders begin with alike
#   (:meth:`EliminationCache.plan`); so does a default query where the own pass is too large to
#   keep.
#
# Running a plan is one einsum per step and nothing else: the plain path's per-step joins, scale
# bookkeeping and checks (:func:`_eliminate`) are what the plan does once.
#
# Rescaling is planned, not measured. An entry of a table the plan builds is a sum, over S
# configurations of the variables summed out so far, of products of scaled factor entries, each in
# [exp(-r_f), 1]: so every entry lies in [exp(-sum_f r_f), S], over the factors f it was built from,
# and the plan carries such bounds [lo, hi] (in logs) for every table. A step multiplies its inputs'
# entries, so its own bounds are the sums of theirs (plus log S for the variable it sums out). While
# they stay within exp(+-680) nothing can overflow, underflow or reach the subnormals (below
# exp(-708)). Where a result's bounds drift off centre (|lo + hi| / 2 above 64), the plan
# multiplies it by a power of two (exact in floating point) that brings them back to about [-w/2,
# w/2], so the bounds grow only with the width w = hi - lo of what a table was built from: sum_f r_f
# plus log S, under 150 for the 8 x 8 Ising grid. A query whose bounds still leave the range (or a
# model with zeros, r_f = inf) is answered by the plain path, which rescales and checks every step.

#: |log| of the largest and smallest entries a planned table may hold (exp(680) ~ 1e295).
SAFE_LOG_RANGE = 680.0
#: How far off centre (in logs) a planned table's bounds may drift before the plan rescales it.
SAFE_LOG_DRIFT = 64.0
#: Most entries an EliminationCache keeps of a model's own forward pass (2^22 doubles = 32 MiB).
SHARED_PASS_ENTRIES = 1 << 22
#: Most plans (queries) and orders (sets of observed variables) one cache keeps; and most models
#: given as lists of factors whose caches are kept.
MAX_PLANS = 1024
MAX_ORDERS = 64
MAX_CACHED_MODELS = 8


_LOG2 = math.log(2.0)


class _Step(NamedTuple):
    spec: str  # einsum subscripts
    inputs: tuple[int, ...]  # slots read: the initial tables, then each earlier step's result
    shift: int  # multiply the result by 2^-shift


class _Plan(NamedTuple):
    """The steps that answer one query after the first ``shared`` steps of the model's own pass
    (the last step builds the query's table)."""

    steps: tuple[_Step, ...]
    shared: int
    safe: bool  # every bound within the safe range: the plan may run unchecked
    entries: int  # entries of the tables its steps build
    state: _State | None = None  # for the model's own pass: where its query plans resume


class _State(NamedTuple):
    """The symbolic tables of the model's own pass, slot by slot: the initial tables, then each
    step's result."""

    vars: list[tuple[Variable, ...]]
    bounds: list[tuple[float, float]]  # log of the smallest and of the largest possible entry
    reader: list[int | None]  # the step that reads each slot (None: none does)
    eliminated: list[Variable]  # the variable each step sums out
    parsed: list[Any]  # each step taken apart, once a path plan needs it (:func:`_parsed`)


def _plan(
    slot_vars: list[tuple[Variable, ...]],
    bounds: list[tuple[float, float]],
    live: Iterable[int],
    order: Sequence[Variable],
    query: tuple[Variable, ...],
    card: Mapping[Variable, int],
    reader: list[int | None] | None = None,
) -> tuple[list[_Step], list[Variable], bool, int]:
    """Plan the elimination of ``order`` from the ``live`` slots of ``slot_vars`` (whose log
    bounds are ``bounds``), keeping ``query``: :func:`_eliminate`'s bookkeeping, done once and
    symbolically. Appends each step's slot to ``slot_vars`` and ``bounds`` (and, if given,
    records in ``reader`` the step that reads each slot). Returns the steps, the variable each
    sums out, whether every step is safe, and the entries they build."""
    live = dict.fromkeys(live)
    holding: dict[Variable, dict[int, None]] = {}
    for k in live:
        for u in slot_vars[k]:
            holding.setdefault(u, {})[k] = None
    steps: list[_Step] = []
    eliminated: list[Variable] = []
    safe, entries = True, 0

    def step(ids: list[int], out: tuple[Variable, ...], log_summed: float) -> None:
        nonlocal safe, entries
        clique = _check_join([slot_vars[k] for k in ids], out, card)
        letters = dict(zip(clique, string.ascii_letters, strict=False))
        spec = ",".join(["".join([letters[u] for u in slot_vars[k]]) for k in ids])
        spec += "->" + "".join([letters[u] for u in out])
        lo = hi = 0.0
        for k in ids:
            lo += bounds[k][0]
            hi += bounds[k][1]
        hi += log_summed
        shift = 0
        # Every table has lo <= 0 <= hi and feeds the last step, whose bounds hold the sum of its
        # inputs': a table out of range leaves the whole plan unsafe.
        safe = safe and -SAFE_LOG_RANGE <= lo and hi <= SAFE_LOG_RANGE
        if safe and abs(lo + hi) / 2 > SAFE_LOG_DRIFT:  # recentre: multiply by 2^-shift
            shift = round((lo + hi) / 2 / _LOG2)
            lo, hi = lo - shift * _LOG2, hi - shift * _LOG2
        if reader is not None:
            for k in ids:
                reader[k] = len(steps)
            reader.append(None)
        steps.append(_Step(spec, tuple(ids), shift))
        slot_vars.append(out)
        bounds.append((lo, hi))
        entries += math.prod([card[u] for u in out])

    for v in order:
        ids = sorted(holding.pop(v, ()))
        if not ids:
            continue
        rest = {}
        for k in ids:
            del live[k]
            for u in slot_vars[k]:
                if u != v:
                    del holding[u][k]
                    rest[u] = None
        step(ids, tuple(rest), math.log(card[v]))
        eliminated.append(v)
        new = len(slot_vars) - 1
        live[new] = None
        for u in rest:
            holding[u][new] = None
    step(list(live), query, 0.0)  # the product of what is left, over the query
    return steps, eliminated, safe, entries


def _parsed(
    plan: _Plan, j: int, card: Mapping[Variable, int]
) -> tuple[list[str], str, dict[Variable, str], str, int]:
    """Step j of a model's own pass, taken apart: its inputs' subscripts, its result's, the letter
    of each variable, the letters it leaves unused, and the size of its clique (kept in the plan's
    state: every path plan reads the same steps)."""
    parsed = plan.state.parsed
    if parsed[j] is None:
        spec, inputs, _ = plan.steps[j]
        subs, out = spec.split("->")
        subs = subs.split(",")
        letter = {}
        for k, sub in zip(inputs, subs, strict=True):
            letter.update(zip(plan.state.vars[k], sub, strict=True))
        spare = "".join(c for c in string.ascii_letters if c not in letter.values())
        parsed[j] = (subs, out, letter, spare, math.prod([card[u] for u in letter]))
    return parsed[j]


def _run(steps: Sequence[_Step], slots: list[np.ndarray]) -> float:
    """Run ``steps``, appending each result to ``slots`` (which holds what they read); returns
    the log of the factor the rescaling steps took out."""
    log_scale = 0.0
    for spec, inputs, shift in steps:
        out = np.einsum(spec, *[slots[k] for k in inputs])
        if shift:  # not in place: an einsum that sums nothing may return a view of its input
            out = out * 2.0**-shift
            log_scale += shift * _LOG2
        slots.append(out)
    return log_scale


class EliminationCache:
    """What exact queries on one model share: structure, orders, plans and a forward pass.

    A cache belongs to one tuple of factors, which cannot change (a Factor's table is read-only, a
    GibbsDistribution's factors are a tuple), so nothing in it goes stale: another set of factors
    gets another cache (:func:`_cache_of`). It keeps no reference to the factors themselves (each
    call passes them), so a model given as a list is freed as soon as its factors are. Like the
    rest of ``pgm``, it is not meant for queries from several threads at once.
    """

    def __init__(self, factors: Sequence[Factor]) -> None:
        self.card = cardinalities(factors)
        self.names = state_names(factors)
        self.scopes = [f.variables for f in factors]
        self.ranges = [_log_range(f.values) for f in factors]
        self._orders: dict[frozenset, list[Variable]] = {}
        self._plans: dict[tuple, _Plan] = {}
        # The model's own pass for one evidence: (evidence, its plan, initial tables + messages).
        self._pass: tuple[frozenset, _Plan, list[np.ndarray]] | None = None

    def order(
        self,
        factors: Sequence[Factor],
        evidence: Iterable[Variable] = (),
        find: Callable[[list[Variable], list[Variable]], list[Variable]] | None = None,
    ) -> list[Variable]:
        """The order over the variables not in ``evidence``, found once per set of them by
        ``find(free, observed)`` (default: :func:`elimination_order` of ``factors``)."""
        observed = frozenset(evidence)
        found = self._orders.get(observed)
        if found is None:
            free = [v for v in self.card if v not in observed]
            if find is None:
                found = elimination_order(factors, free, exclude=observed)
            else:
                found = list(find(free, [v for v in self.card if v in observed]))
            _put(self._orders, observed, found, MAX_ORDERS)
        return found

    def own_plan(self, observed: frozenset, own: Sequence[Variable]) -> _Plan:
        """The plan of the model's own pass: every free variable summed out, in ``own``."""
        key = ((), observed, tuple(own))
        found = self._plans.get(key)
        if found is None:
            slot_vars = [tuple(u for u in vs if u not in observed) for vs in self.scopes]
            bounds = [(-r, 0.0) for r in self.ranges]
            reader: list[int | None] = [None] * len(slot_vars)
            live = range(len(slot_vars))
            steps, eliminated, safe, entries = _plan(
                slot_vars, bounds, live, own, (), self.card, reader
            )
            state = _State(slot_vars, bounds, reader, eliminated, [None] * len(steps))
            found = _Plan(tuple(steps), 0, safe, entries, state)
            _put(self._plans, key, found, MAX_PLANS)
        return found

    def plan(
        self,
        query: tuple[Variable, ...],
        observed: frozenset,
        order: Sequence[Variable],
        own: Sequence[Variable],
    ) -> _Plan:
        """The plan that sums ``order`` out given the ``observed`` variables, keeping ``query``:
        it resumes the model's own pass (order ``own``) after the steps the two orders begin
        with alike, which are the same steps on the same tables."""
        key = (query, observed, tuple(order))
        found = self._plans.get(key)
        if found is None:
            state = self.own_plan(observed, own).state
            k = 0
            for a, b in zip(order, state.eliminated[:-1], strict=False):  # its last is the root's
                if a != b:
                    break
                k += 1
            first = len(self.scopes) + k  # the slots those k steps leave
            live = [s for s in range(first) if state.reader[s] is None or state.reader[s] >= k]
            steps, _, safe, _ = _plan(
                state.vars[:first], state.bounds[:first], live, order[k:], query, self.card
            )
            found = _Plan(tuple(steps), k, safe, 0)  # (an unsafe first step: an unsafe last)
            _put(self._plans, key, found, MAX_PLANS)
        return found

    def path_plan(
        self, query: tuple[Variable, ...], observed: frozenset, own: Sequence[Variable]
    ) -> _Plan:
        """The plan that answers ``query`` from the whole of the model's own pass (order
        ``own``), redoing only the steps that depend on a query variable.

        In the own pass, step j sums X_j out of its inputs. Keep X_q instead (leave its axis in the
        result) and that result carries one more axis; so does every later step that reads it,
        up to the root: the path from q's step to the root of the elimination tree. Every other
        step reads and builds exactly what it did in the own pass, so its result is reused. The
        plan is those path steps, each the own step's einsum with the query axes appended to the
        inputs and result that carry them (axes: the own table's, then the query variables it
        carries, in query order); they sum out the same configurations or fewer, so the own
        pass's bounds and rescaling hold for them too. Tables grow by the query variables only.
        """
        key = (query, observed, None)
        found = self._plans.get(key)
        if found is None:
            mine = self.own_plan(observed, own)
            state, n = mine.state, len(mine.steps)
            wanted = dict.fromkeys(query)
            first = len(self.scopes) + n  # the query's own tables come after the whole pass
            at = {v: j for j, v in enumerate(state.eliminated)}
            carried: dict[int, tuple[Variable, ...]] = {}  # own slot -> query axes its twin adds
            twin: dict[int, int] = {}  # own slot -> the slot of its twin in the query's run
            steps: list[_Step] = []
            for j in range(min(at[q] for q in query), n):
                spec, inputs, shift = mine.steps[j]
                v = state.eliminated[j] if j < len(state.eliminated) else None
                if v not in wanted and not any(k in twin for k in inputs):
                    continue  # the own step's result serves as it is
                result = len(self.scopes) + j
                extra = {u for k in inputs for u in carried.get(k, ())}
                if v in wanted:
                    extra.add(v)
                axes = tuple(u for u in wanted if u in extra)
                subs, out, letter, spare, size = _parsed(mine, j, self.card)
                new = [u for u in axes if u not in letter]
                size *= math.prod([self.card[u] for u in new])
                if len(new) > len(spare) or size > MAX_TABLE_ENTRIES:
                    scopes = [state.vars[k] + carried.get(k, ()) for k in inputs]
                    _check_join(scopes, state.vars[result] + axes, self.card)  # says why
                if new:
                    letter = {**letter, **dict(zip(new, spare, strict=False))}
                subs = [
                    sub + "".join(letter[u] for u in carried.get(k, ()))
                    for k, sub in zip(inputs, subs, strict=True)
                ]
                spec = ",".join(subs) + "->" + out + "".join(letter[u] for u in axes)
                steps.append(_Step(spec, tuple(twin.get(k, k) for k in inputs), shift))
                twin[result] = first + len(steps) - 1
                carried[result] = axes
            found = _Plan(tuple(steps), n, mine.safe, 0)
            _put(self._plans, key, found, MAX_PLANS)
        return found

    def query(
        self,
        factors: Sequence[Factor],
        query: tuple[Variable, ...],
        evidence: Mapping[Variable, int],
        order: Sequence[Variable] | None,
        own: Sequence[Variable],
    ) -> np.ndarray | None:
        """The unnormalised table over ``query`` (axes in that order) that summing ``order`` out
        leaves (None: the model's own order, by :meth:`path_plan` where the own pass is small
        enough to keep), or None where the plan is not safe to run unchecked."""
        observed = frozenset(evidence)
        if order is not None:
            plan = self.plan(query, observed, order, own)
        elif self.own_plan(observed, own).entries <= SHARED_PASS_ENTRIES:
            plan = self.path_plan(query, observed, own)
        else:
            wanted = set(query)
            plan = self.plan(query, observed, [v for v in own if v not in wanted], own)
        if not plan.safe:
            return None
        slots = self._shared(factors, evidence, observed, own, plan.shared)
        _run(plan.steps, slots)
        return slots[-1]

    def _shared(
        self,
        factors: Sequence[Factor],
        evidence: Mapping[Variable, int],
        observed: frozenset,
        own: Sequence[Variable],
        k: int,
    ) -> list[np.ndarray]:
        """A new list of the initial tables and the first ``k`` results of the model's own pass."""
        key = frozenset(evidence.items())
        if self._pass is None or self._pass[0] != key:
            initial = [t.values for t in _tables(factors, evidence)]
            self._pass = (key, self.own_plan(observed, own), initial)
        _, mine, slots = self._pass
        n = len(self.scopes) + k
        done = len(slots) - len(self.scopes)
        if done < k:
            if mine.entries > SHARED_PASS_ENTRIES:  # too large to keep: run it for this query only
                slots = slots[: len(self.scopes)]
                done = 0
            _run(mine.steps[done:k], slots)
        return slots[:n]


def _log_range(values: np.ndarray) -> float:
    """log(max / min) of a table's entries; inf where one is zero."""
    low = float(values.min())
    return math.log(float(values.max()) / low) if low > 0 else math.inf


def _put(store: dict, key: Any, value: Any, limit: int) -> None:
    """``store[key] = value``, first dropping the oldest entry if ``store`` holds ``limit``."""
    if len(store) >= limit:
        store.pop(next(iter(store)), None)  # (a weak reference's callback may have taken it)
    store[key] = value


#: Caches of models given as lists of factors, by the factors' ids; each entry also holds weak
#: references to those factors, which drop it as soon as one of them is freed (before its id can be
#: reused by a new factor, so an id never finds another factor's cache).
_CACHES: dict[tuple[int, ...], tuple[tuple[weakref.ref, ...], EliminationCache]] = {}


def _cache_of(model: Any, factors: Sequence[Factor]) -> EliminationCache:
    """The EliminationCache of a model: a GibbsDistribution's own, else one kept for the list."""
    own = getattr(model, "_elimination_cache", None)
    if isinstance(own, EliminationCache):
        return own
    key = tuple(map(id, factors))
    found = _CACHES.get(key)
    if (
        found is not None
    ):  # the same ids, all alive (a freed factor's entry is gone): the same factors
        return found[1]
    cache = EliminationCache(factors)

    def forget(_: weakref.ref, key: tuple[int, ...] = key) -> None:
        _CACHES.pop(key, None)

    _put(_CACHES, key, (tuple(weakref.ref(f, forget) for f in factors), cache), MAX_CACHED_MODELS)
    return cache


def forward_sample(
    factors: Iterable[Factor],
    variables: Sequence[Variable],
    n: int,
    rng: np.random.Generator,
    order: Sequence[Variable] | None = None,
) -> np.ndarray:
    """Exact samples, shape ``[n, len(variables)]``, by elimination then backward sampling.

    Eliminating X_1, ..., X_m in order leaves, at step i, a table psi_i(x_i, x_{N_i}) over X_i and
    variables eliminated later. Sampling X_m from psi_m, then X_{m-1} from psi_{m-1}( . , x_{N}), and
    so on back to X_1, draws exactly from P (each psi_i is proportional to P(x_i | x_{later})).
    """
    factors = factors_of(factors, "forward sampling")
    card = cardinalities(factors)
    tables = _tables(factors, {})
    order = elimination_order(factors) if order is None else _check_order(order, card)
    _, steps = _eliminate(tables, order, card, keep_steps=True)
    col = {v: i for i, v in enumerate(variables)}
    out = np.zeros((n, len(variables)), dtype=np.int64)
    for v, step in reversed(steps):
        others = [u for u in step.vars if u != v]
        table = step.values if step.logs is None else step.logs
        t = np.moveaxis(table, step.vars.index(v), -1)  # axes: others..., v
        idx = tuple(out[:, col[u]] for u in others)
        p = t[idx] if others else np.broadcast_to(t, (n, card[v]))
        if step.logs is not None:  # each row relative to its largest entry
            p = np.exp(p - p.max(axis=1, keepdims=True))
        cdf = np.cumsum(p, axis=1)
        u = rng.random((n, 1)) * cdf[:, -1:]
        out[:, col[v]] = np.minimum((cdf < u).sum(axis=1), card[v] - 1)
    return out


def all_marginals(
    factors: Iterable[Factor],
    evidence: Mapping[Variable, int] | None = None,
    order: Sequence[Variable] | None = None,
    variables: Iterable[Variable] | None = None,
) -> dict[Variable, Factor]:
    """P(x_i | e) for every free variable i at once: variable elimination run forwards and backwards.

    One elimination pass in ``order`` builds a clique tree: step i's clique C_i holds the variable
    X_i it eliminates and the later variables it is joined to; its potential psi_i is the product of
    the original factors first used there, and its message tau_i(C_i minus X_i) feeds the later step
    that uses it. The forward pass is ordinary elimination (the messages upward); a backward pass sends

        m_{j -> i}(S_ij) = sum_{C_j minus S_ij} psi_j * prod_{k != i} m_{k -> j},

    down the same tree, and the belief psi_i * prod_k m_{k -> i} is then proportional to P(x_{C_i} | e)
    (the sum-product calibration of a clique tree). Each marginal costs one small table sum instead
    of a whole elimination: about three eliminations' work for all n marginals, instead of n.

    ``order`` defaults to the model's own (as :func:`variable_elimination`'s). ``variables``, if
    given, are the ones to return (in that order; none may be evidence): the batch form of asking
    :func:`variable_elimination` for one variable at a time.

    >>> from pgm.examples import mutually_assured_destruction
    >>> m = all_marginals(mutually_assured_destruction().factors)
    >>> [round(float(m[v].values[1]), 6) for v in "ABC"]
    [0.996238, 0.997001, 0.983995]
    """
    model = factors
    factors = factors_of(model, "all_marginals")
    cache = _cache_of(model, factors)
    card, names = cache.card, cache.names
    evidence = check_evidence(evidence, card, names)
    if variables is not None:
        variables = as_variables(variables, card)
        for v in variables:
            if v not in card:
                raise ValueError(f"all_marginals: variable {v!r} is in no factor")
            if v in evidence:
                raise ValueError(f"all_marginals: variable {v!r} is also given as evidence")
    if order is None:
        order = _own_order(cache, model, factors, evidence)
    beliefs, _ = _two_pass(factors, card, evidence, order, _combine, "all_marginals")
    wanted = beliefs if variables is None else variables
    return {v: _normalised(beliefs[v], card, evidence, "all_marginals", names) for v in wanted}


Combine = Callable[[Sequence[_Table], tuple[Variable, ...], Mapping[Variable, int]], _Table]


def _two_pass(
    factors: Sequence[Factor],
    card: Mapping[Variable, int],
    evidence: Mapping[Variable, int],
    order: Sequence[Variable] | None,
    combine: Combine,
    routine: str,
) -> tuple[dict[Variable, _Table], float]:
    """Calibrate the elimination clique tree with ``combine`` (:func:`_combine` for sum-product,
    :func:`_combine_max` for max-product): each free variable's unnormalised belief (over its
    own connected part of the model), in the model's variable order, and the log of the whole
    model's total (log Z(e) for sums, log max_x prod_c phi_c(x, e) for maxima)."""
    free = [v for v in card if v not in evidence]
    if order is None:
        order = elimination_order(factors, free, exclude=evidence)
    else:
        order = _check_order(order, free)
    # Forward pass, remembering where every table came from.
    pending: list[tuple[_Table, int | None]] = [(t, None) for t in _tables(factors, evidence)]
    potentials: list[list[_Table]] = []
    children: list[list[int]] = []
    upward: list[_Table] = []
    parent: list[int | None] = []
    totals: list[_Table] = []
    for i, v in enumerate(order):
        involved = [(t, src) for t, src in pending if v in t.vars]
        pending = [(t, src) for t, src in pending if v not in t.vars]
        clique = tuple(dict.fromkeys([v, *(u for t, _ in involved for u in t.vars)]))
        potentials.append([t for t, src in involved if src is None])
        children.append([src for _, src in involved if src is not None])
        for c in children[i]:
            parent[c] = i
        parent.append(None)
        message = combine([t for t, _ in involved], clique[1:], card)
        upward.append(message)
        if message.vars:  # an empty message is a root's total (Z of its component)
            pending.append((message, i))
        else:
            totals.append(message)
    # P(e) = 0 may show only in a part no belief sees: a fully observed factor, or a component
    # whose total is zero while another component's beliefs are fine.
    log_total = sum(_log_total(t) for t in totals + [t for t, _ in pending])
    if log_total == -math.inf:
        raise zero_probability(routine, evidence)
    # Backward pass: from the roots (last steps) down.
    downward: dict[int, _Table] = {}
    beliefs: dict[Variable, _Table] = {}
    for i in reversed(range(len(order))):
        incoming = list(potentials[i]) + [upward[c] for c in children[i]]
        if parent[i] is not None:
            incoming.append(downward[i])
        for c in children[i]:
            others = [t for t in incoming if t is not upward[c]]
            downward[c] = combine(others, upward[c].vars, card)
        beliefs[order[i]] = combine(incoming, (order[i],), card)
    return {v: beliefs[v] for v in free}, float(log_total)


def check_possible(
    factors: Sequence[Factor], evidence: Mapping[Variable, int], routine: str
) -> None:
    """Raise :func:`~pgm.inference.common.zero_probability` if P(e) = 0 (exactly, by elimination).

    Only a model with zeros can give evidence probability zero, so a positive model costs nothing.
    The approximate routines call this first so that all four agree on such evidence; where the
    model is too wide for exact elimination the check is skipped, and each routine's own guard
    (an all-zero message, conditional or update) still refuses what it meets.
    """
    if not has_zeros(factors):
        return
    try:
        log_z = log_partition_function(factors, evidence)
    except ValueError:  # too wide for exact inference: the routine's own guard remains
        return
    if log_z == -math.inf:
        raise zero_probability(routine, evidence)
