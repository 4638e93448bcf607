"""Gibbs distributions (Section 2.1, Definition 2.3).

Given factors phi_c over cliques c, the Gibbs distribution is

    P(x) = (1/Z) prod_c phi_c(x_c),      Z = sum_x prod_c phi_c(x_c),

or, with energies psi_c = -log phi_c, P(x) = exp(-E(x)) / Z with total energy E(x) = sum_c psi_c(x_c).

Example 2.1 (mutually assured destruction), with the pairwise factors of Figure 2.2:

>>> from pgm.examples import mutually_assured_destruction
>>> P = mutually_assured_destruction()
>>> P.variables
('A', 'B', 'C')
>>> P.partition_function()
406740.0
>>> round(P.probability({"A": 1, "B": 1, "C": 1}), 5)
0.98343
>>> bool(np.isclose(P.energy({"A": 1, "B": 1, "C": 1}), -np.log(100 * 200 * 20)))
True

Queries that need the partition function of a large model (an Ising grid, say) are answered by
variable elimination in log space, never by building the joint table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from functools import cached_property

import numpy as np

from pgm.factor import (
    Assignment,
    Factor,
    Variable,
    _state,
    as_assignment,
    as_variables,
    cardinalities,
    state_names,
)
from pgm.graph import UndirectedGraph
from pgm.inference.common import zero_probability
from pgm.inference.elimination import (
    EliminationCache,
    all_marginals,
    elimination_order,
    forward_sample,
    log_partition_function,
    variable_elimination,
)

#: Largest joint table (number of entries) that ``joint()`` and the brute-force paths will build.
MAX_JOINT_ENTRIES = 1 << 24


class GibbsDistribution:
    """P(x) = prod_c phi_c(x_c) / Z over the union of the factors' variables (Definition 2.3).

    Parameters
    ----------
    factors:
        The clique factors phi_c. Their variables' cardinalities must agree wherever they meet.

    Variable order (``variables``) is the order of first appearance across ``factors``.
    """

    def __init__(self, factors: Iterable[Factor]) -> None:
        factors = tuple(factors)
        if not factors:
            raise ValueError("a Gibbs distribution needs at least one factor")
        cardinality = cardinalities(factors)
        self._factors = factors
        self._cardinality = cardinality
        self._names = state_names(factors)  # also checks that the factors agree on them
        self._log_z: float | None = None
        self._table: tuple[np.ndarray, float] | None = None

    @property
    def factors(self) -> tuple[Factor, ...]:
        """The clique factors phi_c."""
        return self._factors

    @property
    def variables(self) -> tuple[Variable, ...]:
        """All variables, in order of first appearance."""
        return tuple(self._cardinality)

    @property
    def cardinality(self) -> tuple[int, ...]:
        """Cardinality of each variable, aligned with ``variables``."""
        return tuple(self._cardinality.values())

    def cardinalities(self) -> dict[Variable, int]:
        """``{variable: cardinality}``."""
        return dict(self._cardinality)

    def _n_entries(self) -> int:
        return int(np.prod(self.cardinality, dtype=np.float64))

    def _check_small(self, what: str) -> None:
        if self._n_entries() > MAX_JOINT_ENTRIES:
            raise ValueError(
                f"{what} would build a table of {self._n_entries():.3g} entries over "
                f"{len(self._cardinality)} variables (limit {MAX_JOINT_ENTRIES}); use "
                "pgm.variable_elimination or pgm.gibbs_sampling instead"
            )

    # -- the unnormalised measure ------------------------------------------------------------
    def unnormalized(self, assignment: Assignment) -> float:
        """prod_c phi_c(x_c) at a full assignment."""
        assignment = self._check_assignment(assignment)
        return float(np.prod([f[assignment] for f in self._factors]))

    def energy(self, assignment: Assignment) -> float:
        """Total energy E(x) = sum_c psi_c(x_c) = -sum_c log phi_c(x_c)."""
        assignment = self._check_assignment(assignment)
        return float(-sum(np.log(f[assignment]) for f in self._factors))

    def _check_assignment(self, assignment: Assignment) -> dict[Variable, int]:
        assignment = as_assignment(assignment)
        missing = [v for v in self._cardinality if v not in assignment]
        if missing:
            raise KeyError(f"assignment {dict(assignment)} gives no value for {missing}")
        unknown = [v for v in assignment if v not in self._cardinality]
        if unknown:
            raise KeyError(f"assignment names variables {unknown} not in {self.variables}")
        return {v: _state(v, assignment[v], k, self._names) for v, k in self._cardinality.items()}

    # -- normalisation ----------------------------------------------------------------------
    def elimination_order(
        self, eliminate: Iterable[Variable] | None = None, exclude: Iterable[Variable] = ()
    ) -> list[Variable]:
        """The order exact queries sum variables out in.

        The model's own order over the variables not in ``exclude`` (observed evidence, taken out
        of the graph), found once per set of them (the model is immutable), restricted to
        ``eliminate``: a query variable left out of a good order costs at most one extra variable
        in the tables that hold it.
        """
        exclude = as_variables(exclude, self._cardinality)
        if eliminate is not None:
            eliminate = as_variables(eliminate, self._cardinality)
        unknown = [v for v in (*exclude, *(eliminate or ())) if v not in self._cardinality]
        if unknown:
            raise ValueError(f"cannot eliminate {sorted(map(str, unknown))}: not in the model")
        order = self._elimination_cache.order(self._factors, exclude, self._find_order)
        if eliminate is None:
            return list(order)
        wanted = set(eliminate)
        return [v for v in order if v in wanted]

    def _find_order(
        self, eliminate: Iterable[Variable] | None, exclude: Iterable[Variable]
    ) -> list[Variable]:
        return elimination_order(self._factors, eliminate, exclude=exclude)

    @cached_property
    def _elimination_cache(self) -> EliminationCache:
        """What exact queries on this model share (orders, plans, a forward pass), kept here so
        that it lives as long as the model; :func:`pgm.variable_elimination` finds it."""
        return EliminationCache(self._factors)

    def _scaled_joint(self) -> tuple[np.ndarray, float]:
        """(t, log m) with prod_c phi_c(x) = t[x] * m, axes in ``variables`` order.

        The plain product when it fits the float range (exact for integer tables: Z = 406740 for
        Example 2.1); otherwise the product of the log tables, shifted by its largest entry, so
        that factors of 1e300 give the right P(x) rather than inf / inf = NaN.
        """
        if self._table is None:
            self._check_small("the joint table")
            variables = self.variables
            shape = self.cardinality
            with np.errstate(over="ignore", under="ignore", invalid="ignore"):  # inf * 0: NaN
                t = np.ones(shape)
                for f in self._factors:
                    t = t * f._broadcast_to(variables)
            # a zero of t where no factor has one is an underflow (of tiny positive entries)
            underflow = not t.all()
            if underflow and any(f.allow_zero for f in self._factors):
                zero = np.zeros(shape, dtype=bool)
                for f in self._factors:
                    if f.allow_zero:
                        zero = zero | (f._broadcast_to(variables) == 0)
                underflow = bool((~zero & (t == 0)).any())
            if np.isfinite(t).all() and not underflow:
                self._table = (np.broadcast_to(t, shape).copy(), 0.0)
            else:
                log_t = np.zeros(shape)
                for f in self._factors:
                    with np.errstate(divide="ignore"):
                        log_t = log_t + np.log(f._broadcast_to(variables))
                m = float(log_t.max())
                if not math.isfinite(m):  # every entry zero
                    self._table = (np.zeros(shape), -math.inf)
                else:
                    self._table = (np.exp(log_t - m), m)
            self._table[0].setflags(write=False)
        return self._table

    def log_partition_function(self) -> float:
        """log Z, by variable elimination in log space (no joint table is built); -inf when the
        model gives every assignment probability zero."""
        if self._log_z is None:
            self._log_z = log_partition_function(self._factors, order=self.elimination_order())
        return self._log_z

    def partition_function(self) -> float:
        """Z = sum_x prod_c phi_c(x_c) (Definition 2.3).

        Summed exactly over the joint table when that is small and inside the float range, else
        exp(log Z) from variable elimination (``inf`` only when Z itself exceeds the float range).
        """
        if self._n_entries() <= MAX_JOINT_ENTRIES:
            t, log_m = self._scaled_joint()
            if log_m == 0.0:
                return float(t.sum())
        with np.errstate(over="ignore"):  # inf only where Z itself exceeds the float range
            return float(np.exp(self.log_partition_function()))

    def probability(self, assignment: Assignment) -> float:
        """P(x) = prod_c phi_c(x_c) / Z at a full assignment.

        Computed in scaled form (right even where prod_c phi_c overflows the float range); a model
        whose factors are zero everywhere (Z = 0) is a ValueError, not NaN.
        """
        assignment = self._check_assignment(assignment)
        if self._n_entries() <= MAX_JOINT_ENTRIES:
            t, log_m = self._scaled_joint()
            total = float(t.sum())
            if not total > 0:
                raise zero_probability(f"{type(self).__name__}.probability", {})
            index = tuple(assignment[v] for v in self.variables)
            return float(t[index] / total)
        log_z = self.log_partition_function()
        if log_z == -math.inf:
            raise zero_probability(f"{type(self).__name__}.probability", {})
        return float(np.exp(-self.energy(assignment) - log_z))

    def joint(self) -> Factor:
        """The normalised joint table P(x) over ``variables`` (for small models; in scaled form,
        so right even where prod_c phi_c overflows the float range)."""
        self._check_small("joint()")
        t, _ = self._scaled_joint()
        total = float(t.sum())
        if not total > 0:
            raise zero_probability(f"{type(self).__name__}.joint", {})
        allow_zero = any(f.allow_zero for f in self._factors)
        return Factor._trusted(self.variables, self.cardinality, t / total, allow_zero, self._names)

    # -- queries ----------------------------------------------------------------------------
    def marginal(self, variables: Variable | Sequence[Variable]) -> Factor:
        """P(x_V), the normalised marginal over ``variables`` (in that axis order; one name, such
        as ``"A"``, is one variable)."""
        return self.conditional(variables, {})

    def conditional(
        self, query: Variable | Sequence[Variable], evidence: Mapping[Variable, int]
    ) -> Factor:
        """P(x_Q | x_E = e), a normalised table over ``query`` (exact, by variable elimination).

        ``evidence`` is a dict or a list of ``(variable, value)`` pairs, as everywhere in ``pgm``.
        """
        return variable_elimination(self, query, evidence)

    def marginals(
        self,
        variables: Iterable[Variable] | None = None,
        evidence: Mapping[Variable, int] | None = None,
    ) -> dict[Variable, Factor]:
        """{v: P(x_v | e)} for each of ``variables`` (default: every variable not observed), all
        from one calibrated pass of elimination forwards and backwards (:func:`all_marginals`):
        about three queries' work for any number of variables, where asking ``marginal`` of each
        in turn costs one elimination each.

        >>> from pgm.examples import mutually_assured_destruction
        >>> P = mutually_assured_destruction()
        >>> {v: round(float(m.values[1]), 6) for v, m in P.marginals(["C", "A"]).items()}
        {'C': 0.983995, 'A': 0.996238}
        """
        return all_marginals(self, evidence, variables=variables)

    def markov_network(self) -> UndirectedGraph:
        """The graph on ``variables`` whose edges join every two variables that share a factor."""
        edges = set()
        for f in self._factors:
            vs = f.variables
            for i in range(len(vs)):
                for j in range(i + 1, len(vs)):
                    edges.add((vs[i], vs[j]))
        return UndirectedGraph(self.variables, sorted(edges, key=repr))

    def sample(self, n: int, seed: int | np.random.Generator | None = None) -> np.ndarray:
        """``n`` exact, independent samples, shape ``[n, len(variables)]`` (columns = ``variables``).

        Drawn from the joint table when it is small; otherwise by forward sampling along a variable
        elimination order (exact for any model whose elimination cliques fit in memory).
        """
        if not isinstance(n, int | np.integer) or n < 0:
            raise ValueError(f"number of samples must be a non-negative integer; got {n!r}")
        rng = np.random.default_rng(seed)
        if self._n_entries() <= MAX_JOINT_ENTRIES:
            p = self.joint().values.ravel()
            flat = rng.choice(p.size, size=int(n), p=p / p.sum())
            return np.stack(np.unravel_index(flat, self.cardinality), axis=1).astype(np.int64)
        return forward_sample(self._factors, self.variables, int(n), rng)

    def __repr__(self) -> str:
        scopes = ", ".join("(" + ", ".join(map(str, f.variables)) + ")" for f in self._factors)
        return f"GibbsDistribution(factors over {scopes})"
