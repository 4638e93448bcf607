"""Naive mean-field variational inference (Section 2.4, variational inference / the mean field method).

Section 2.4 of the report names variational inference, including the mean field method (Murphy 2012,
ch. 21; Koller and Friedman 2009, ch. 11), among the ways round the partition function of a Gibbs
distribution P(x) = prod_c phi_c(x_c) / Z (Definition 2.3). Mean field approximates P by a fully
factorised q(x) = prod_i q_i(x_i) chosen to maximise the evidence lower bound

    ELBO(q) = sum_c E_q[log phi_c(x_c)] + sum_i H(q_i)  =  log Z - KL(q || P)  <=  log Z,

with H(q_i) = -sum_x q_i(x) log q_i(x). Coordinate ascent maximises it in one q_i at a time, holding
the others fixed; the optimum is

    q_i(x_i) proportional to exp( sum_{c : i in c} E_{q_{c minus i}}[ log phi_c(x_i, x_{c minus i}) ] ),

where the expectation is over the other variables of factor c, each drawn from its own q_j. Every
such update can only raise the ELBO, so the iteration converges (to a local optimum). For a grid MRF
with energies u, h, w the update of site (r, c) reads

    q_rc(k) proportional to exp( -u[r,c,k] - sum_s q_left(s) h[r,c-1,s,k] - sum_s q_right(s) h[r,c,k,s]
                                           - sum_s q_up(s)   w[r-1,c,s,k] - sum_s q_down(s)  w[r,c,k,s] ),

and because sites of one checkerboard colour share no factor, all of them are updated at once
(exactly the same as updating them one by one): two vectorised half-steps per sweep.

Evidence clamps variables: q_i is the point mass on the observed value, and the ELBO is then a lower
bound on log sum_{x_rest} prod_c phi_c(x_rest, e). Evidence of probability zero is a ValueError, as in
every inference routine.

Zeros (``allow_zero`` tables) have log phi = -inf: E_q[log phi_c] is -inf where q gives such an entry
positive mass and takes no value from the entries q gives none (0 log 0 = 0), so no NaN arises. A
variable every one of whose states meets a zero under the current q has no update; that is a
ValueError naming it (mean field cannot follow hard constraints from such a start).

On a model with only unary factors mean field is exact; on Example 2.1 (a loop) it is a bound:

>>> from pgm.examples import mutually_assured_destruction
>>> P = mutually_assured_destruction()
>>> mf = mean_field(P)
>>> mf.converged, round(float(mf.marginal("A").values[1]), 4)
(True, 0.9999)
>>> bool(mf.elbo <= P.log_partition_function())
True
>>> round(mf.elbo, 4), round(P.log_partition_function(), 4)   # log 406740 = 12.9159
(12.9122, 12.9159)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from pgm.factor import Factor, Variable, cardinalities, state_names
from pgm.gibbs import GibbsDistribution
from pgm.grid import GridMRF
from pgm.inference.common import check_evidence, factors_of
from pgm.inference.elimination import check_possible
from pgm.inference.gibbs_sampling import _check_seed, _grid_kernel


@dataclass(frozen=True)
class MeanFieldResult:
    """The output of :func:`mean_field`.

    Attributes
    ----------
    marginals:
        ``{variable: q_i}``, the factorised approximation's marginals (one-hot for evidence).
    converged:
        Whether a whole sweep changed no q_i(x) by more than ``tol``.
    iterations:
        Sweeps run (each updates every free variable once).
    elbo:
        The evidence lower bound sum_c E_q[log phi_c] + sum_i H(q_i) <= log Z.
    """

    marginals: dict[Variable, Factor]
    converged: bool
    iterations: int
    elbo: float

    def marginal(self, variable: Variable) -> Factor:
        """q_i of one variable."""
        try:
            return self.marginals[variable]
        except KeyError:
            raise ValueError(f"{variable!r} is not a variable of the model") from None

    def marginal_array(self) -> np.ndarray:
        """All q_i as one array ``[n_variables, K]`` (all cardinalities must be equal)."""
        ks = {f.cardinality for f in self.marginals.values()}
        if len(ks) != 1:
            raise ValueError("marginal_array needs equal cardinalities; use marginals")
        return np.stack([f.values for f in self.marginals.values()])


def _entropy(q: np.ndarray) -> float:
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(-np.sum(np.where(q > 0, q * np.log(q), 0.0)))


def _softmax(logits: np.ndarray) -> np.ndarray:
    p = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return p / p.sum(axis=-1, keepdims=True)


def _check_args(max_iters: object, tol: object, damping: object, method: str) -> None:
    number = int | float | np.floating | np.integer
    if not isinstance(max_iters, int | np.integer) or isinstance(max_iters, bool) or max_iters < 1:
        raise ValueError(f"max_iters must be a positive integer; got {max_iters!r}")
    if not (isinstance(tol, number) and tol >= 0):
        raise ValueError(f"tol must be a non-negative number; got {tol!r}")
    if not (isinstance(damping, number) and 0.0 <= damping < 1.0):
        raise ValueError(f"damping must be in [0, 1); got {damping!r}")
    if method not in ("auto", "generic", "grid"):
        raise ValueError(f"method must be 'auto', 'generic' or 'grid'; got {method!r}")


def mean_field(
    factors_or_model: GibbsDistribution | Iterable[Factor],
    evidence: Mapping[Variable, int] | None = None,
    max_iters: int = 500,
    tol: float = 1e-10,
    damping: float = 0.0,
    seed: int | np.random.Generator | None = None,
    *,
    method: str = "auto",
) -> MeanFieldResult:
    """Naive mean field by coordinate ascent on the ELBO (see the module docstring for the update).

    Parameters
    ----------
    factors_or_model:
        Factors of any arity, or a :class:`~pgm.gibbs.GibbsDistribution` (a GridMRF included).
    evidence:
        ``{variable: value}`` to clamp.
    max_iters:
        The most sweeps.
    tol:
        Converged when no q_i(x) changes by more than ``tol`` in a sweep.
    damping:
        d in [0, 1): q_i <- (1 - d) q_i^new + d q_i^old.
    seed:
        ``None`` starts every q_i uniform; otherwise q_i start at random (Dirichlet(1)) from
        ``np.random.default_rng(seed)`` (a different start can reach a different local optimum).
    method:
        ``"auto"`` (the vectorised checkerboard update for a GridMRF, else generic), ``"generic"``
        (one variable at a time, in variable order) or ``"grid"``.
    """
    _check_args(max_iters, tol, damping, method)
    seed = _check_seed(seed)
    is_grid = isinstance(factors_or_model, GridMRF)
    if method == "grid" and not is_grid:
        raise ValueError("method='grid' needs a GridMRF model")
    if is_grid and method != "generic":
        return _mean_field_grid(factors_or_model, evidence, max_iters, tol, damping, seed)
    return _mean_field_generic(factors_or_model, evidence, max_iters, tol, damping, seed)


def _initial(k: int, rng: np.random.Generator | None, shape: tuple[int, ...] = ()) -> np.ndarray:
    if rng is None:
        return np.full((*shape, k), 1.0 / k)
    return rng.dirichlet(np.ones(k), size=shape) if shape else rng.dirichlet(np.ones(k))


def _mean_field_generic(
    model: GibbsDistribution | Iterable[Factor],
    evidence: Mapping[Variable, int] | None,
    max_iters: int,
    tol: float,
    damping: float,
    seed: int | np.random.Generator | None,
) -> MeanFieldResult:
    factors = factors_of(model, "mean field")
    card = cardinalities(factors)
    evidence = check_evidence(evidence, card, state_names(factors))
    check_possible(factors, evidence, "mean field")
    rng = None if seed is None else np.random.default_rng(seed)
    log_const = 0.0
    # (variables, log phi with -inf as 0, where phi = 0 or None when phi > 0 everywhere)
    tables: list[tuple[tuple[Variable, ...], np.ndarray, np.ndarray | None]] = []
    for f in factors:
        r = f.reduce(evidence) if evidence else f
        if r.variables:
            zero = r.values == 0
            log_t = np.where(zero, 0.0, np.log(np.where(zero, 1.0, r.values)))
            tables.append((r.variables, log_t, zero.astype(np.float64) if zero.any() else None))
        else:
            with np.errstate(divide="ignore"):
                log_const += float(np.log(r.values.item()))
    q: dict[Variable, np.ndarray] = {}
    for v, k in card.items():
        if v in evidence:
            q[v] = np.zeros(k)
            q[v][evidence[v]] = 1.0
        else:
            q[v] = _initial(k, rng)
    touching: dict[Variable, list[int]] = {v: [] for v in card}
    for a, (vs, _, _) in enumerate(tables):
        for v in vs:
            touching[v].append(a)
    free = [v for v in card if v not in evidence]

    def expected_log(a: int, keep: Variable | None) -> np.ndarray:
        """E_q[log phi_a] over every variable of a except ``keep`` (a vector over keep's states);
        -inf where q gives an entry with phi_a = 0 positive mass."""
        vs, log_t, zero = tables[a]
        others: list = []
        for j, u in enumerate(vs):
            if u != keep:
                others += [q[u], [j]]
        out = [vs.index(keep)] if keep is not None else []
        expected = np.einsum(log_t, list(range(len(vs))), *others, out)
        if zero is None:
            return expected
        mass = np.einsum(zero, list(range(len(vs))), *others, out)
        return np.where(mass > 0, -np.inf, expected)

    converged = False
    iterations = 0
    for iterations in range(1, int(max_iters) + 1):  # noqa: B007 - reported after the loop
        change = 0.0
        for v in free:
            logits = np.zeros(card[v])
            for a in touching[v]:
                logits += expected_log(a, v)
            if not np.isfinite(logits).any():
                raise ValueError(
                    f"mean field: every state of {v!r} meets a zero of the model under the "
                    "current q (E_q[log phi] = -inf), so q_i has no update; mean field cannot "
                    "follow these hard constraints from this start (try another seed, or "
                    "belief_propagation / gibbs_sampling)"
                )
            new = _softmax(logits)
            if damping:
                new = (1.0 - damping) * new + damping * q[v]
            change = max(change, float(np.abs(new - q[v]).max()))
            q[v] = new
        if change < tol:
            converged = True
            break
    elbo = log_const + sum(float(expected_log(a, None)) for a in range(len(tables)))
    elbo += sum(_entropy(q[v]) for v in free)
    marginals = {v: Factor._trusted((v,), (card[v],), q[v], bool(np.any(q[v] == 0))) for v in card}
    return MeanFieldResult(marginals, converged, iterations, float(elbo))


def _mean_field_grid(
    model: GridMRF,
    evidence: Mapping[Variable, int] | None,
    max_iters: int,
    tol: float,
    damping: float,
    seed: int | np.random.Generator | None,
) -> MeanFieldResult:
    evidence = check_evidence(evidence, model.cardinalities())
    rows, cols = model.shape
    k = model.n_states
    rng = None if seed is None else np.random.default_rng(seed)
    kernel = _grid_kernel(model)
    qp = np.zeros((rows + 2, cols + 2, k))  # zero-padded: missing neighbours contribute nothing
    q = qp[1:-1, 1:-1]
    q[...] = _initial(k, rng, (rows, cols))
    free = np.ones((rows, cols), dtype=bool)
    for (r, c), x in evidence.items():
        q[r, c] = 0.0
        q[r, c, x] = 1.0
        free[r, c] = False
    masks = [m & free for m in kernel.colours]
    neighbours = (qp[1:-1, :-2], qp[1:-1, 2:], qp[:-2, 1:-1], qp[2:, 1:-1])
    converged = False
    iterations = 0
    for iterations in range(1, int(max_iters) + 1):  # noqa: B007 - reported after the loop
        change = 0.0
        for m in masks:
            logits = -kernel.unary.copy()
            for pair, qn in zip(kernel.pairs, neighbours, strict=True):
                logits -= np.einsum("rcs,rcsk->rck", qn, pair)
            new = _softmax(logits)
            if damping:
                new = (1.0 - damping) * new + damping * q
            change = max(change, float(np.abs(new - q)[m].max(initial=0.0)))
            q[m] = new[m]
        if change < tol:
            converged = True
            break
    mean_energy = float(np.sum(q * model.unary))
    mean_energy += float(np.einsum("rcs,rcst,rct->", q[:, :-1], model.horizontal, q[:, 1:]))
    mean_energy += float(np.einsum("rcs,rcst,rct->", q[:-1], model.vertical, q[1:]))
    elbo = -mean_energy + _entropy(q)
    marginals = {
        (r, c): Factor._trusted(((r, c),), (k,), q[r, c].copy(), bool(np.any(q[r, c] == 0)))
        for r in range(rows)
        for c in range(cols)
    }
    return MeanFieldResult(marginals, converged, iterations, elbo)
