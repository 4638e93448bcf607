"""Sum-product belief propagation on the factor graph (Section 2.4, message passing).

Section 2.4 of the report names message passing (Bishop 2006, ch. 8) among the ways to do inference
in a Gibbs distribution P(x) = prod_a phi_a(x_a) / Z (Definition 2.3) without the joint table. The
factor graph has a node per variable i and per factor a, joined when i is in a's scope. Messages,
here kept in log space and normalised after every update:

    variable -> factor:  m_{i->a}(x_i) = sum_{b ∋ i, b != a} m_{b->i}(x_i)                  (log)
    factor -> variable:  m_{a->i}(x_i) = log sum_{x_a minus i} phi_a(x_a) exp(sum_{j in a, j != i} m_{j->a}(x_j))

Beliefs:  b_i(x_i) ∝ exp(sum_{a ∋ i} m_{a->i}(x_i)),   b_a(x_a) ∝ phi_a(x_a) exp(sum_{j in a} m_{j->a}(x_j)).

The Bethe approximation of the log partition function, at the messages' fixed point, is

    log Z_Bethe = sum_a sum_{x_a} b_a (log phi_a - log b_a) + sum_i (d_i - 1) sum_{x_i} b_i log b_i,

with d_i the number of factors containing i. When the factor graph is a tree (any arity of factor),
the fixed point is reached after at most diameter-many parallel updates and beliefs and log Z are
exact; on graphs with cycles this is *loopy* BP, an approximation that may converge or oscillate, and
the result says which (``converged``, ``max_residual``). Damping mixes each new message with the old
one, m <- (1 - d) m_new + d m_old in probability space, which often cures oscillation.

Factors are grouped by their cardinality signature and every update is a numpy operation over a
whole group (all pairwise factors of a grid at once); ``schedule="sequential"`` instead updates one
factor at a time in the given order, using the newest messages (slower per sweep in Python, often
fewer sweeps).

Evidence clamps variables: each factor is reduced to the observed values first, so BP runs on the
remaining variables and ``log_partition_function`` approximates log sum_{x_rest} prod_a phi_a(x_rest, e).

Zeros (``allow_zero`` tables) are exact zeros of the messages, -inf in log space. A message is never
formed by subtracting one log message from a sum (that would be -inf - (-inf)): each variable keeps
the sum of the finite parts of its incoming messages and the count of those that are zero at each
state, so leaving one message out is exact. A message that is zero at every state can only come from
evidence of probability zero (the support of BP's messages always contains every assignment of
positive probability), and is the same ValueError as in the other inference routines.

The code follows the equations in named steps: :func:`_reduce` (evidence), :class:`_Group` (the
factor-to-variable update), :class:`_Incoming` (the sums over a variable's factors and the
variable-to-factor update), :func:`_damp`, the two schedules :func:`_parallel_sweep` and
:func:`_sequential_sweep`, and :func:`_bethe_log_z`.

A chain A - B - C with Example 2.1's factors phi(A, B) and phi(B, C) is a tree, so BP is exact:

>>> from pgm.examples import mutually_assured_destruction
>>> from pgm.inference.elimination import variable_elimination, log_partition_function
>>> P = mutually_assured_destruction()
>>> chain = [P.factors[0], P.factors[2]]          # phi(A, B), phi(B, C): no A - C edge
>>> bp = belief_propagation(chain)
>>> bp.converged, bp.iterations
(True, 3)
>>> bp.marginal("A").values
array([0.02503129, 0.97496871])
>>> bool(bp.marginal("A").allclose(variable_elimination(chain, ["A"])))
True
>>> bool(np.isclose(bp.log_partition_function, log_partition_function(chain)))
True

Example 2.1 itself is a triangle (a loop), where BP is only approximate: exact P(A = 1) is 0.99624.

>>> tri = belief_propagation(P)
>>> tri.converged, round(float(tri.marginal("A").values[1]), 3)
(True, 0.998)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from pgm.factor import Factor, Variable, cardinalities, state_names
from pgm.gibbs import GibbsDistribution
from pgm.inference.common import check_evidence, factors_of, zero_probability
from pgm.inference.elimination import _logsumexp, check_possible


@dataclass(frozen=True)
class BPResult:
    """The output of :func:`belief_propagation`.

    Attributes
    ----------
    marginals:
        ``{variable: normalised belief b_i}`` for every variable (evidence variables get the
        one-hot table of their observed value).
    converged:
        Whether the largest message change fell below ``tol`` within ``max_iters`` iterations.
    iterations:
        Iterations run (one iteration updates every factor-to-variable message once).
    max_residual:
        The largest change max |m_new(x) - m_old(x)| of a normalised message (in probability
        space) in the last iteration.
    log_partition_function:
        The Bethe approximation of log Z (exact on trees), evidence included.
    factor_beliefs:
        The normalised factor beliefs b_a, one per factor that still has a free variable after the
        evidence is applied (over the reduced scope), in the order of the input factors.
    """

    marginals: dict[Variable, Factor]
    converged: bool
    iterations: int
    max_residual: float
    log_partition_function: float
    factor_beliefs: list[Factor] = field(default_factory=list)

    def marginal(self, variable: Variable) -> Factor:
        """The belief of one variable."""
        try:
            return self.marginals[variable]
        except KeyError:
            raise ValueError(f"{variable!r} is not a variable of the model") from None


def _normalise(log_m: np.ndarray) -> np.ndarray:
    """Shift log messages ``[..., K]`` so that each sums to one in probability space (a message that
    is zero everywhere becomes NaN, which the caller reports)."""
    with np.errstate(invalid="ignore"):
        return log_m - _logsumexp(log_m, (log_m.ndim - 1,))[..., None]


class _Group:
    """All factors with one cardinality signature (k_1, ..., k_n), stacked for vectorised updates.

    ``f2v[p][g]`` is the log message m_{a->i} from factor a = row g to its p-th variable i.
    """

    def __init__(self, cards: tuple[int, ...], log_phi: np.ndarray, var_ids: np.ndarray) -> None:
        self.cards = cards
        self.arity = len(cards)
        self.log_phi = log_phi  # [G, k_1, ..., k_n]
        self.var_ids = var_ids  # [G, n]
        self.f2v = [np.full((len(var_ids), k), -np.log(k)) for k in cards]

    def _expand(self, p: int, m: np.ndarray) -> np.ndarray:
        shape = [m.shape[0]] + [1] * self.arity
        shape[1 + p] = m.shape[1]
        return m.reshape(shape)

    def factor_log_belief(self, v2f: list[np.ndarray], rows: slice) -> np.ndarray:
        """log b_a(x_a) + const = log phi_a(x_a) + sum_{j in a} m_{j->a}(x_j)."""
        total = self.log_phi[rows]
        for p, m in enumerate(v2f):
            total = total + self._expand(p, m)
        return total

    def messages_out(self, v2f: list[np.ndarray], rows: slice) -> list[np.ndarray]:
        """The factor-to-variable update, normalised:

        m_{a->i}(x_i) = log sum_{x_a minus i} phi_a(x_a) exp(sum_{j in a, j != i} m_{j->a}(x_j)).

        The sum over j != i is formed without i's own message (no -inf - (-inf) at zeros).
        """
        out = []
        for p in range(self.arity):
            total = self.log_phi[rows]
            for q, m in enumerate(v2f):
                if q != p:
                    total = total + self._expand(q, m)
            axes = tuple(1 + q for q in range(self.arity) if q != p)
            out.append(_normalise(_logsumexp(total, axes)))
        return out


class _Incoming:
    """For every variable i and state x, sum_{a ∋ i} m_{a->i}(x), held as the sum of the finite
    parts ``finite[i, x]`` and the number ``zeros[i, x]`` of messages that are zero (-inf) there.

    Then the log belief is -inf where ``zeros > 0`` and ``finite`` elsewhere, and the
    variable-to-factor update m_{i->a}(x) = sum_{b ∋ i, b != a} m_{b->i}(x) leaves a's message out
    exactly.
    """

    def __init__(self, groups: list[_Group], n_vars: int, k_max: int) -> None:
        self.groups = groups
        self.n_vars = n_vars
        self.k_max = k_max
        self.resum()

    def resum(self) -> None:
        """Recompute both sums from every group's current messages."""
        self.finite = np.zeros((self.n_vars, self.k_max))
        self.zeros = np.zeros((self.n_vars, self.k_max), dtype=np.int64)
        for g in self.groups:
            for p, k in enumerate(g.cards):
                ids = g.var_ids[:, p]
                zero = np.isneginf(g.f2v[p])
                finite = np.where(zero, 0.0, g.f2v[p])
                for s in range(k):
                    self.finite[:, s] += np.bincount(
                        ids, weights=finite[:, s], minlength=self.n_vars
                    )
                    self.zeros[:, s] += np.bincount(
                        ids, weights=zero[:, s], minlength=self.n_vars
                    ).astype(np.int64)

    def replace(self, i: int, k: int, old: np.ndarray, new: np.ndarray) -> None:
        """Swap one incoming message of variable i (``old`` for ``new``, both length k)."""
        for m, sign in ((old, -1), (new, 1)):
            zero = np.isneginf(m)
            self.finite[i, :k] += sign * np.where(zero, 0.0, m)
            self.zeros[i, :k] += sign * zero

    def v2f(self, g: _Group, rows: slice) -> list[np.ndarray]:
        """Normalised variable-to-factor messages m_{i->a} of the factors ``rows`` of group g."""
        out = []
        for p, k in enumerate(g.cards):
            ids = g.var_ids[rows, p]
            mine = g.f2v[p][rows]
            zero = np.isneginf(mine)
            others_zero = self.zeros[ids, :k] - zero
            finite = self.finite[ids, :k] - np.where(zero, 0.0, mine)
            out.append(_normalise(np.where(others_zero > 0, -np.inf, finite)))
        return out

    def log_belief(self, i: int, k: int) -> np.ndarray:
        """log b_i(x) + const = sum_{a ∋ i} m_{a->i}(x)."""
        return np.where(self.zeros[i, :k] > 0, -np.inf, self.finite[i, :k])


def _reduce(factors: list[Factor], evidence: Mapping[Variable, int]) -> tuple[list[Factor], float]:
    """Reduce every factor by the evidence; fully observed factors only scale Z (their log)."""
    log_const = 0.0
    reduced: list[Factor] = []
    for f in factors:
        r = f.reduce(evidence) if evidence else f
        if r.variables:
            reduced.append(r)
        else:
            with np.errstate(divide="ignore"):
                log_const += float(np.sum(r.log_values()))
    return reduced, log_const


def _group(
    reduced: list[Factor], vid: Mapping[Variable, int]
) -> tuple[list[_Group], list[tuple[int, int]]]:
    """Stack the factors by cardinality signature; ``where[a] = (group, row)`` of factor a."""
    by_sig: dict[tuple[int, ...], list[int]] = {}
    for a, f in enumerate(reduced):
        by_sig.setdefault(f.cardinality, []).append(a)
    groups: list[_Group] = []
    where: list[tuple[int, int]] = [(0, 0)] * len(reduced)
    for cards, members in by_sig.items():
        with np.errstate(divide="ignore"):
            log_phi = np.stack([reduced[a].log_values() for a in members])
        ids = np.array([[vid[v] for v in reduced[a].variables] for a in members], dtype=np.int64)
        for row, a in enumerate(members):
            where[a] = (len(groups), row)
        groups.append(_Group(cards, log_phi, ids))
    return groups, where


def _damp(new: np.ndarray, old: np.ndarray, damping: float) -> np.ndarray:
    """m <- (1 - d) m_new + d m_old, in probability space (log messages in and out)."""
    if damping == 0.0:
        return new
    return np.logaddexp(np.log1p(-damping) + new, np.log(damping) + old)


def _change(new: np.ndarray, old: np.ndarray) -> float:
    """max |m_new(x) - m_old(x)| in probability space (NaN, a message zero everywhere, raises)."""
    if np.isnan(new).any():
        raise _AllZero
    return float(np.abs(np.exp(new) - np.exp(old)).max(initial=0.0))


class _AllZero(Exception):
    """A message that is zero at every state: the evidence has probability zero."""


def _parallel_sweep(groups: list[_Group], incoming: _Incoming, damping: float) -> float:
    """Flooding: every factor's messages from the previous iteration's ones; the residual."""
    residual = 0.0
    everything = slice(None)
    updated = []
    for g in groups:
        new = g.messages_out(incoming.v2f(g, everything), everything)
        updated.append([_damp(n, o, damping) for n, o in zip(new, g.f2v, strict=True)])
    for g, new in zip(groups, updated, strict=True):
        for p in range(g.arity):
            residual = max(residual, _change(new[p], g.f2v[p]))
        g.f2v = new
    incoming.resum()
    return residual


def _sequential_sweep(
    groups: list[_Group],
    where: list[tuple[int, int]],
    incoming: _Incoming,
    damping: float,
) -> float:
    """Factor by factor in input order, each with the newest messages; the residual."""
    residual = 0.0
    for gi, row in where:
        g = groups[gi]
        rows = slice(row, row + 1)
        new = g.messages_out(incoming.v2f(g, rows), rows)
        for p, k in enumerate(g.cards):
            m = _damp(new[p], g.f2v[p][rows], damping)
            residual = max(residual, _change(m, g.f2v[p][rows]))
            incoming.replace(int(g.var_ids[row, p]), k, g.f2v[p][row], m[0])
            g.f2v[p][row] = m[0]
    incoming.resum()  # re-sum to shed round-off from the incremental updates
    return residual


def _entropy_term(p: np.ndarray, log_p: np.ndarray) -> float:
    """sum_x p(x) log p(x), with 0 log 0 = 0."""
    return float(np.sum(np.where(p > 0, p * np.where(p > 0, log_p, 0.0), 0.0)))


def _bethe_log_z(
    groups: list[_Group],
    incoming: _Incoming,
    log_b: list[np.ndarray],
    n_vars: int,
    log_const: float,
) -> tuple[float, list[np.ndarray]]:
    """The Bethe log Z of the module docstring and the normalised factor beliefs of each group:

    log Z_Bethe = sum_a sum_{x_a} b_a (log phi_a - log b_a) + sum_i (d_i - 1) sum_{x_i} b_i log b_i.
    """
    degree = np.zeros(n_vars)
    for g in groups:
        degree += np.bincount(g.var_ids.ravel(), minlength=n_vars)
    log_z = log_const
    for i in range(n_vars):
        log_z += (degree[i] - 1.0) * _entropy_term(np.exp(log_b[i]), log_b[i])
    beliefs = []
    for g in groups:
        rows = slice(None)
        total = g.factor_log_belief(incoming.v2f(g, rows), rows)
        axes = tuple(range(1, g.arity + 1))
        log_ba = total - _logsumexp(total, axes).reshape((-1,) + (1,) * g.arity)
        ba = np.exp(log_ba)
        log_z -= _entropy_term(ba, log_ba)
        log_z += float(np.sum(np.where(ba > 0, ba * np.where(ba > 0, g.log_phi, 0.0), 0.0)))
        beliefs.append(ba)
    return log_z, beliefs


def _check_options(max_iters: object, tol: object, damping: object, schedule: object) -> None:
    if not isinstance(max_iters, int | np.integer) or isinstance(max_iters, bool) or max_iters < 1:
        raise ValueError(f"max_iters must be a positive integer; got {max_iters!r}")
    if not (isinstance(tol, int | float | np.floating | np.integer) and tol >= 0):
        raise ValueError(f"tol must be a non-negative number; got {tol!r}")
    if not (isinstance(damping, int | float | np.floating | np.integer) and 0.0 <= damping < 1.0):
        raise ValueError(f"damping must be in [0, 1); got {damping!r}")
    if schedule not in ("parallel", "sequential"):
        raise ValueError(f"schedule must be 'parallel' or 'sequential'; got {schedule!r}")


def belief_propagation(
    factors_or_model: GibbsDistribution | Iterable[Factor],
    evidence: Mapping[Variable, int] | None = None,
    max_iters: int = 200,
    tol: float = 1e-10,
    damping: float = 0.0,
    schedule: str = "parallel",
) -> BPResult:
    """Sum-product belief propagation: marginals, the Bethe log Z and a convergence report.

    Parameters
    ----------
    factors_or_model:
        Factors of any arity, or a :class:`~pgm.gibbs.GibbsDistribution` (a GridMRF included).
    evidence:
        ``{variable: value}`` to clamp. Evidence of probability zero is a ValueError (as in
        every inference routine).
    max_iters:
        The most iterations (each updates every factor-to-variable message once).
    tol:
        Converged when no normalised message changes by more than ``tol`` (probability space).
    damping:
        d in [0, 1): m <- (1 - d) m_new + d m_old. 0 is plain BP.
    schedule:
        ``"parallel"`` (flooding: all messages from the previous iteration's ones) or
        ``"sequential"`` (factor by factor, in input order, with the newest messages).
    """
    factors = factors_of(factors_or_model, "belief propagation")
    card = cardinalities(factors)
    evidence = check_evidence(evidence, card, state_names(factors))
    _check_options(max_iters, tol, damping, schedule)
    damping = float(damping)
    check_possible(factors, evidence, "belief propagation")

    reduced, log_const = _reduce(factors, evidence)
    free = [v for v in card if v not in evidence]
    vid = {v: i for i, v in enumerate(free)}
    n_vars = len(free)
    groups, where = _group(reduced, vid)
    incoming = _Incoming(groups, n_vars, max((card[v] for v in free), default=1))
    if log_const == -np.inf:  # a fully observed factor is zero at the evidence
        raise zero_probability("belief propagation", evidence)

    converged = False
    residual = np.inf
    iterations = 0
    try:
        for iterations in range(1, int(max_iters) + 1):  # noqa: B007 - reported after the loop
            if schedule == "parallel":
                residual = _parallel_sweep(groups, incoming, damping)
            else:
                residual = _sequential_sweep(groups, where, incoming, damping)
            if residual < tol:
                converged = True
                break
        log_b = [_normalise(incoming.log_belief(i, card[v])) for i, v in enumerate(free)]
        if any(np.isnan(lb).any() for lb in log_b):
            raise _AllZero
        log_z, group_beliefs = _bethe_log_z(groups, incoming, log_b, n_vars, log_const)
    except _AllZero:
        raise zero_probability("belief propagation", evidence) from None

    factor_beliefs: list[Factor] = [None] * len(reduced)  # type: ignore[list-item]
    for a, (gi, row) in enumerate(where):
        factor_beliefs[a] = Factor._trusted(
            reduced[a].variables, reduced[a].cardinality, group_beliefs[gi][row], True
        )
    marginals: dict[Variable, Factor] = {}
    for v in card:
        if v in evidence:
            onehot = np.zeros(card[v])
            onehot[evidence[v]] = 1.0
            marginals[v] = Factor._trusted((v,), (card[v],), onehot, True)
        else:
            p = np.exp(log_b[vid[v]])
            marginals[v] = Factor._trusted((v,), (card[v],), p / p.sum(), bool(np.any(p == 0)))
    return BPResult(
        marginals=marginals,
        converged=converged,
        iterations=iterations,
        max_residual=float(residual),
        log_partition_function=float(log_z),
        factor_beliefs=factor_beliefs,
    )
