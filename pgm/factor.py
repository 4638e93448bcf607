"""Factors over discrete variables (Section 2.1, Definition 2.1).

A *factor* is a positive function phi : X -> R_{>0} of a tuple of discrete random variables. Here it is
a table: ``values[x_1, ..., x_n] = phi(X_1 = x_1, ..., X_n = x_n)``, where axis ``i`` of ``values``
belongs to ``variables[i]`` and has length ``cardinality[i]``. That is the whole layout convention, and
it never changes: every operation returns a *new* factor whose variable order is deterministic (the
left operand's variables first, then the right operand's new ones, in their order).

The pairwise factor phi(A, B) of Figure 2.2 (Example 2.1) is the 2 x 2 table indexed ``[a, b]``:

>>> phi_ab = Factor(["A", "B"], [2, 2], [[10, 1], [1, 100]])
>>> phi_ab[{"A": 1, "B": 1}]
100.0
>>> phi_ab[{"A": 1, "B": 0}]
1.0
>>> phi_ac = Factor(["A", "C"], [2, 2], [[10, 1], [1, 200]])
>>> product = phi_ab * phi_ac
>>> product.variables, product.cardinality
(('A', 'B', 'C'), (2, 2, 2))
>>> product[{"A": 1, "B": 1, "C": 1}]
20000.0
>>> product.marginalize(["B", "C"]).values  # sum over b, c of phi(a, b) phi(a, c)
array([  121., 20301.])

Energies are the logs' negatives, psi = -log phi (Section 2.1, after Definition 2.3):

>>> Factor.from_energy(["A"], [2], [0.0, 1.0]).values
array([1.        , 0.36787944])

Values that are not positive are refused, as Definition 2.1 demands:

>>> Factor(["A"], [2], [1.0, 0.0])
Traceback (most recent call last):
...
ValueError: factor over ('A',) has a value that is not positive (Definition 2.1 needs phi > 0): \
0.0 at {'A': 1}; use allow_zero=True for a probability table with zeros
"""

from __future__ import annotations

from collections.abc import Container, Hashable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

Variable = Hashable
Assignment = Mapping[Variable, int]


def as_variables(
    variables: Variable | Iterable[Variable], known: Container[Variable] | None = None
) -> tuple[Variable, ...]:
    """The variable names a caller passed, as a tuple: the one rule every ``pgm`` routine follows.

    A single name stands for one variable: a string (``"X1"`` is the variable X1, not ``X``
    and ``1``), anything that is not iterable (``3``), or, where ``known`` (the model's variables)
    is given, a hashable that is one of them (a grid site ``(0, 0)``). Anything else iterable is a
    list of names.

    >>> as_variables("X1"), as_variables(["A", "B"]), as_variables(3)
    (('X1',), ('A', 'B'), (3,))
    >>> as_variables((0, 1), known={(0, 1), (1, 1)}), as_variables((0, 1))
    (((0, 1),), (0, 1))
    """
    if isinstance(variables, str | bytes):
        return (variables,)
    if known is not None and isinstance(variables, Hashable):
        try:
            if variables in known:
                return (variables,)
        except TypeError:  # an unhashable part inside a tuple
            pass
    if not isinstance(variables, Iterable):
        return (variables,)
    return tuple(variables)


def as_assignment(assignment: Any, what: str = "assignment") -> dict[Variable, Any]:
    """An assignment ``{variable: value}`` as a dict: the one form every ``pgm`` routine reads.

    A mapping is taken as it is; pgmpy's list of ``(variable, value)`` pairs (``[("x1", 0)]``,
    as in ``DiscreteFactor.reduce``) is read the same way. Anything else is a TypeError that
    shows both forms; a variable named twice is a ValueError. Values are checked by the caller,
    which knows the cardinalities.

    >>> as_assignment({"A": 1}), as_assignment([("A", 1), ("B", 0)])
    ({'A': 1}, {'A': 1, 'B': 0})
    >>> as_assignment(("A", 1))
    Traceback (most recent call last):
    ...
    TypeError: an assignment is a dict {variable: value} or a list of (variable, value) pairs, \
such as {'A': 1} or [('A', 1)]; got ('A', 1), which is one pair: wrap it in a list
    """
    if isinstance(assignment, Mapping):
        return dict(assignment)
    form = (
        f"an {what} is a dict {{variable: value}} or a list of (variable, value) pairs, "
        "such as {'A': 1} or [('A', 1)]"
    )
    if isinstance(assignment, str | bytes) or not isinstance(assignment, Iterable):
        raise TypeError(f"{form}; got {assignment!r}")
    pairs = list(assignment)
    out: dict[Variable, Any] = {}
    for pair in pairs:
        if not isinstance(pair, tuple | list) or len(pair) != 2:
            if isinstance(assignment, tuple) and len(pairs) == 2:
                raise TypeError(f"{form}; got {assignment!r}, which is one pair: wrap it in a list")
            raise TypeError(f"{form}; got {assignment!r}, whose item {pair!r} is not a pair")
        v, x = pair
        if v in out:
            raise ValueError(f"{what} names variable {v!r} twice: {assignment!r}")
        out[v] = x
    return out


class Factor:
    """A table ``phi(x_1, ..., x_n) > 0`` over named discrete variables (Definition 2.1).

    Parameters
    ----------
    variables:
        The variables' names (any hashables, usually strings); no repeats. A single string is one
        variable (``Factor("X1", [2], ...)`` is a factor over X1; see :func:`as_variables`).
    cardinality:
        ``cardinality[i]`` is the number of values variable ``i`` takes, values ``0..cardinality[i]-1``.
    values:
        Array-like of shape ``cardinality``; axis ``i`` belongs to ``variables[i]``. Must be finite
        and strictly positive.
    allow_zero:
        Accept zeros too. Such a table is not a factor in the sense of Definition 2.1, but it is
        what a non-positive probability distribution (Definition 2.10) looks like, and the
        Markov-property checks of :mod:`pgm.independence` need to be able to hold one.
    state_names:
        Optional ``{variable: [name of state 0, name of state 1, ...]}`` for some variables, as
        pgmpy's ``state_names``: printed by :meth:`table` and accepted wherever a value is (an
        index, ``reduce``, every routine's evidence), beside the integers. Operations keep them.
        Names of variables outside the scope are ignored, so one dict can serve a whole model.

    >>> f = Factor("A", [2], [1.0, 3.0], state_names={"A": ["no attack", "attack"]})
    >>> f[{"A": "attack"}], f.reduce({"A": "no attack"}).values
    (3.0, array(1.))
    >>> print(f.table())
            A  phi(A)
    no attack       1
       attack       3

    A factor is immutable: its ``values`` array is read-only and every operation returns a new factor.
    """

    __slots__ = (
        "_variables",
        "_cardinality",
        "_values",
        "_allow_zero",
        "_index",
        "_scaled",
        "_names",
        "__weakref__",  # elimination keeps per-model caches that must not outlive the factors
    )

    def __init__(
        self,
        variables: Variable | Iterable[Variable],
        cardinality: Iterable[int],
        values: Any,
        *,
        allow_zero: bool = False,
        state_names: Mapping[Variable, Sequence[str]] | None = None,
    ) -> None:
        variables = as_variables(variables)
        cardinality = (cardinality,) if isinstance(cardinality, int | np.integer) else cardinality
        cardinality = tuple(cardinality)
        if len(set(variables)) != len(variables):
            repeated = sorted({str(v) for v in variables if variables.count(v) > 1})
            raise ValueError(f"factor has a repeated variable: {', '.join(repeated)}")
        if len(cardinality) != len(variables):
            raise ValueError(
                f"factor over {variables} needs one cardinality per variable; "
                f"got {len(cardinality)} for {len(variables)} variables"
            )
        for v, k in zip(variables, cardinality, strict=True):
            if not isinstance(k, int | np.integer) or isinstance(k, bool) or k < 1:
                raise ValueError(
                    f"cardinality of variable {v!r} must be a positive integer; got {k!r}"
                )
        cardinality = tuple(int(k) for k in cardinality)
        try:
            array = np.array(values, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"factor values over {variables} are not numbers: {exc}") from None
        if array.shape != cardinality:
            if array.size == int(np.prod(cardinality)) and array.ndim <= 1:
                array = array.reshape(cardinality)
            else:
                raise ValueError(
                    f"factor values over {variables} have shape {array.shape}, "
                    f"but the cardinality is {cardinality}"
                )
        bad = ~np.isfinite(array)
        if bad.any():
            where = _first(bad, variables)
            raise ValueError(
                f"factor over {variables} has a value that is not finite: "
                f"{array[tuple(where.values())]} at {where}"
            )
        bad = array < 0 if allow_zero else array <= 0
        if bad.any():
            where = _first(bad, variables)
            if allow_zero:
                raise ValueError(
                    f"probability table over {variables} has a negative entry: "
                    f"{array[tuple(where.values())]} at {where}"
                )
            raise ValueError(
                f"factor over {variables} has a value that is not positive (Definition 2.1 needs "
                f"phi > 0): {array[tuple(where.values())]} at {where}; use allow_zero=True for a "
                "probability table with zeros"
            )
        array.setflags(write=False)
        self._variables: tuple[Variable, ...] = variables
        self._cardinality: tuple[int, ...] = cardinality
        self._values: np.ndarray = array
        self._allow_zero = bool(allow_zero)
        self._index = {v: i for i, v in enumerate(variables)}
        self._names = None
        if state_names is not None:
            if not isinstance(state_names, Mapping):
                raise TypeError(f"state_names is a dict {{variable: [names]}}; got {state_names!r}")
            mine = {v: ns for v, ns in state_names.items() if v in self._index}
            self._names = _check_names(mine, self.cardinalities()) or None

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_energy(
        cls, variables: Variable | Iterable[Variable], cardinality: Iterable[int], energies: Any
    ) -> Factor:
        """The factor phi = exp(-psi) of an energy table psi (Section 2.1, after Definition 2.3).

        >>> Factor.from_energy(["X"], [2], [0.0, np.log(2.0)]).values
        array([1. , 0.5])
        """
        variables = as_variables(variables)
        psi = np.asarray(energies, dtype=np.float64)
        if np.isnan(psi).any():
            raise ValueError(f"energy table over {variables} contains NaN")
        if np.isposinf(psi).any() or np.isneginf(psi).any():
            raise ValueError(f"energy table over {variables} contains an infinite energy")
        with np.errstate(over="ignore", under="ignore"):
            return cls(variables, cardinality, np.exp(-psi))

    @classmethod
    def _trusted(
        cls,
        variables: tuple[Variable, ...],
        cardinality: tuple[int, ...],
        values: np.ndarray,
        allow_zero: bool,
        names: Mapping[Variable, tuple[str, ...]] | None = None,
    ) -> Factor:
        """Build without re-validating (for results of operations on valid factors); ``names``
        may hold variables beyond ``variables`` (they are dropped)."""
        self = cls.__new__(cls)
        values = np.ascontiguousarray(values, dtype=np.float64)
        if values.shape != cardinality:  # ascontiguousarray turns a 0-d table into shape (1,)
            values = values.reshape(cardinality).copy()
        if values.flags.writeable and values.base is None:
            values.setflags(write=False)
        self._variables = variables
        self._cardinality = cardinality
        self._values = values
        self._allow_zero = allow_zero
        self._index = {v: i for i, v in enumerate(variables)}
        kept = {v: n for v, n in names.items() if v in self._index} if names else None
        self._names = kept or None
        return self

    # -- accessors ----------------------------------------------------------------------------
    @property
    def variables(self) -> tuple[Variable, ...]:
        """The variables, in axis order."""
        return self._variables

    @property
    def cardinality(self) -> tuple[int, ...]:
        """Number of values of each variable, in axis order."""
        return self._cardinality

    @property
    def values(self) -> np.ndarray:
        """The (read-only) table, shape ``cardinality``."""
        return self._values

    @property
    def allow_zero(self) -> bool:
        """Whether this table may hold zeros (a probability table, not a Definition 2.1 factor)."""
        return self._allow_zero

    @property
    def state_names(self) -> dict[Variable, tuple[str, ...]]:
        """``{variable: state names}`` for the variables that have them (empty if none)."""
        return dict(self._names or {})

    def with_state_names(self, names: Mapping[Variable, Sequence[str]]) -> Factor:
        """The same table with state names for some of its variables (others in ``names``
        ignored), on top of those it has."""
        mine = {v: n for v, n in names.items() if v in self._index}
        merged = {**(self._names or {}), **_check_names(mine, self.cardinalities())}
        return Factor._trusted(
            self._variables, self._cardinality, self._values, self._allow_zero, merged
        )

    def state(self, variable: Variable, value: Any) -> int:
        """The index of ``value`` (an integer or one of the variable's state names)."""
        return _state(variable, value, self.cardinality_of(variable), self._names)

    @property
    def scope(self) -> frozenset[Variable]:
        """The set of variables the factor depends on."""
        return frozenset(self._variables)

    def cardinality_of(self, variable: Variable) -> int:
        """The cardinality of one variable of this factor."""
        return self._cardinality[self._axis(variable)]

    def cardinalities(self) -> dict[Variable, int]:
        """``{variable: cardinality}`` in axis order."""
        return dict(zip(self._variables, self._cardinality, strict=True))

    def energy(self) -> np.ndarray:
        """The energy table psi = -log phi (same layout as ``values``).

        >>> Factor(["A"], [2], [1.0, np.e]).energy()
        array([ 0., -1.])
        """
        with np.errstate(divide="ignore"):
            return 0.0 - np.log(self._values)  # 0.0 - x, not -x: phi = 1 gives 0, not -0

    def scaled_values(self) -> tuple[np.ndarray, float]:
        """``(values / m, log m)`` with m the largest entry (computed once; used by elimination)."""
        cached = getattr(self, "_scaled", None)
        if cached is None:
            m = float(self._values.max())
            if m > 0:
                scaled = self._values / m
                scaled.setflags(write=False)
                cached = (scaled, float(np.log(m)))
            else:
                cached = (self._values, float("-inf"))
            self._scaled = cached
        return cached

    def log_values(self) -> np.ndarray:
        """log phi, the table in log space (``-energy()``)."""
        with np.errstate(divide="ignore"):
            return np.log(self._values)

    def __getitem__(self, assignment: Assignment | Iterable[tuple[Variable, int]]) -> float:
        """phi(x) for an assignment ``{variable: value}`` (or a list of ``(variable, value)``
        pairs, see :func:`as_assignment`); keys beyond the scope are ignored."""
        return float(self._values[self._index_of(assignment)])

    def _index_of(self, assignment: Assignment) -> tuple[int, ...]:
        assignment = as_assignment(assignment)
        missing = [v for v in self._variables if v not in assignment]
        if missing:
            raise KeyError(f"assignment {dict(assignment)} gives no value for {missing}")
        index = []
        for v, k in zip(self._variables, self._cardinality, strict=True):
            index.append(_state(v, assignment[v], k, self._names))
        return tuple(index)

    def _axis(self, variable: Variable) -> int:
        try:
            return self._index[variable]
        except KeyError:
            raise ValueError(
                f"variable {variable!r} is not in this factor's scope {self._variables}"
            ) from None

    # -- operations ---------------------------------------------------------------------------
    def aligned(self, variables: Variable | Sequence[Variable]) -> np.ndarray:
        """``values`` with axes permuted to ``variables`` (a permutation of the scope)."""
        variables = as_variables(variables, self._index)
        if sorted(map(repr, variables)) != sorted(map(repr, self._variables)) or len(
            variables
        ) != len(self._variables):
            raise ValueError(f"{variables} is not a permutation of the scope {self._variables}")
        return np.transpose(self._values, [self._index[v] for v in variables])

    def transpose(self, variables: Variable | Sequence[Variable]) -> Factor:
        """The same factor with its axes in the order ``variables``."""
        variables = as_variables(variables, self._index)
        values = self.aligned(variables)
        return Factor._trusted(
            variables,
            tuple(self.cardinality_of(v) for v in variables),
            values,
            self._allow_zero,
            self._names,
        )

    def _broadcast_to(self, variables: tuple[Variable, ...]) -> np.ndarray:
        """``values`` viewed with one axis per entry of ``variables`` (length 1 where absent)."""
        mine = [v for v in variables if v in self._index]
        values = np.transpose(self._values, [self._index[v] for v in mine])
        shape = [self._cardinality[self._index[v]] if v in self._index else 1 for v in variables]
        return values.reshape(shape)

    def _union(self, other: Factor) -> tuple[tuple[Variable, ...], tuple[int, ...]]:
        variables = list(self._variables)
        cardinality = list(self._cardinality)
        for v, k in zip(other._variables, other._cardinality, strict=True):
            if v in self._index:
                mine = self._cardinality[self._index[v]]
                if mine != k:
                    raise ValueError(
                        f"variable {v!r} has cardinality {mine} in one factor and {k} in the other"
                    )
            else:
                variables.append(v)
                cardinality.append(k)
        return tuple(variables), tuple(cardinality)

    def __mul__(self, other: Factor | float) -> Factor:
        """The factor product: (phi * psi)(x) = phi(x_phi) psi(x_psi), variables aligned by name.

        A product whose entries exceed the float range (about 1.8e308) is refused rather than
        returned with ``inf`` in it, and so is one where a product of two positive entries
        underflows to 0 (below about 4.9e-324), which would put a zero in a factor that must be
        positive: ``Factor(["A"], [2], [1e-300, 1]) * itself``. :class:`~pgm.gibbs.GibbsDistribution`
        keeps such models in scaled form, and exact inference in log space.
        """
        if isinstance(other, int | float | np.floating | np.integer) and not isinstance(
            other, bool
        ):
            if not np.isfinite(other) or other <= 0:
                raise ValueError(f"a factor can only be scaled by a positive number; got {other}")
            with np.errstate(over="ignore", under="ignore"):
                values = self._values * float(other)
            _check_no_overflow(values, self._variables)
            _check_no_underflow(values, self._values, None, self._variables)
            return Factor._trusted(
                self._variables, self._cardinality, values, self._allow_zero, self._names
            )
        if not isinstance(other, Factor):
            return NotImplemented
        variables, cardinality = self._union(other)
        mine, theirs = self._broadcast_to(variables), other._broadcast_to(variables)
        with np.errstate(over="ignore", under="ignore"):
            values = mine * theirs
        _check_no_overflow(values, variables)
        values = np.broadcast_to(values, cardinality)
        _check_no_underflow(values, mine, theirs, variables)
        return Factor._trusted(
            variables,
            cardinality,
            values,
            self._allow_zero or other._allow_zero,
            _merge_names(self, other),
        )

    __rmul__ = __mul__

    def __truediv__(self, other: Factor) -> Factor:
        """Factor division (phi / psi)(x) = phi(x) / psi(x_psi), where psi's scope is a subset of
        phi's.

        One rule for zeros: 0 / 0 is taken as 0 (as in a conditional P(x, y) / P(y) where P(y) = 0,
        whose numerator is then 0 too), and x / 0 with x > 0 is refused, since it has no finite
        value. Only ``allow_zero`` tables can hold zeros.

        >>> p = Factor(["A", "B"], [2, 2], [[0.5, 0.0], [0.0, 0.0]], allow_zero=True)
        >>> (p / p.marginalize("B")).values   # P(B | A), with the impossible row A = 1 left 0
        array([[1., 0.],
               [0., 0.]])
        >>> Factor(["A"], [2], [1.0, 2.0]) / Factor(["A"], [2], [1.0, 0.0], allow_zero=True)
        Traceback (most recent call last):
        ...
        ValueError: factor division by zero: 2 / 0 at {'A': 1} (only 0 / 0 is taken as 0)
        """
        if not isinstance(other, Factor):
            return NotImplemented
        extra = [v for v in other._variables if v not in self._index]
        if extra:
            raise ValueError(f"cannot divide by a factor over {extra}, which are not in {self}")
        variables, cardinality = self._union(other)
        numerator = self._values
        denominator = np.broadcast_to(other._broadcast_to(variables), cardinality)
        zero = denominator == 0
        if zero.any():
            bad = zero & (numerator != 0)
            if bad.any():
                where = _first(bad, variables)
                raise ValueError(
                    f"factor division by zero: {numerator[tuple(where.values())]:g} / 0 at "
                    f"{where} (only 0 / 0 is taken as 0)"
                )
            denominator = np.where(zero, 1.0, denominator)  # 0 / 1 = 0 where both are 0
        values = numerator / denominator
        return Factor._trusted(
            variables,
            cardinality,
            values,
            self._allow_zero or other._allow_zero,
            _merge_names(self, other),
        )

    def marginalize(self, variables: Variable | Iterable[Variable]) -> Factor:
        """Sum the given variables out: (sum_{x_V} phi)(x_rest). Returns a new factor."""
        variables = as_variables(variables, self._index)
        axes = tuple(sorted({self._axis(v) for v in variables}))
        keep = tuple(i for i in range(len(self._variables)) if i not in axes)
        return Factor._trusted(
            tuple(self._variables[i] for i in keep),
            tuple(self._cardinality[i] for i in keep),
            self._values.sum(axis=axes),
            self._allow_zero,
            self._names,
        )

    def maximize(self, variables: Variable | Iterable[Variable]) -> Factor:
        """Max the given variables out: (max_{x_V} phi)(x_rest)."""
        variables = as_variables(variables, self._index)
        axes = tuple(sorted({self._axis(v) for v in variables}))
        keep = tuple(i for i in range(len(self._variables)) if i not in axes)
        return Factor._trusted(
            tuple(self._variables[i] for i in keep),
            tuple(self._cardinality[i] for i in keep),
            self._values.max(axis=axes),
            self._allow_zero,
            self._names,
        )

    def keep(self, variables: Variable | Iterable[Variable]) -> Factor:
        """Sum out every variable *not* in ``variables``; the result's axes follow ``variables``."""
        variables = as_variables(variables, self._index)
        for v in variables:
            self._axis(v)
        out = self.marginalize([v for v in self._variables if v not in set(variables)])
        return out.transpose(variables)

    def reduce(self, evidence: Assignment | Iterable[tuple[Variable, int]]) -> Factor:
        """Fix variables to observed values: phi(x_rest, x_E = e). Keys outside the scope are ignored.

        ``evidence`` is a dict ``{variable: value}`` or pgmpy's list of ``(variable, value)`` pairs
        (:func:`as_assignment`), as everywhere in ``pgm``:

        >>> f = Factor(["x1", "x2"], [2, 3], range(1, 7))
        >>> f.reduce([("x1", 1)]).values, f.reduce({"x1": 1}).values
        (array([4., 5., 6.]), array([4., 5., 6.]))
        """
        index: list[Any] = [slice(None)] * len(self._variables)
        for v, x in as_assignment(evidence, "evidence").items():
            if v not in self._index:
                continue
            i = self._index[v]
            index[i] = _state(v, x, self._cardinality[i], self._names, "evidence value")
        keep = tuple(i for i, s in enumerate(index) if isinstance(s, slice))
        return Factor._trusted(
            tuple(self._variables[i] for i in keep),
            tuple(self._cardinality[i] for i in keep),
            self._values[tuple(index)],
            self._allow_zero,
            self._names,
        )

    def sum(self) -> float:
        """The sum of all entries (the partition function of this single factor)."""
        return float(self._values.sum())

    def normalize(self) -> Factor:
        """The factor divided by the sum of its entries, so that it sums to 1."""
        total = self._values.sum()
        if not total > 0:
            raise ValueError(f"cannot normalise {self}: its entries sum to {total}")
        return Factor._trusted(
            self._variables, self._cardinality, self._values / total, self._allow_zero, self._names
        )

    def allclose(self, other: Factor, rtol: float = 1e-9, atol: float = 0.0) -> bool:
        """Whether two factors have the same scope and (after aligning axes) close values."""
        if set(self._variables) != set(other._variables):
            return False
        if self.cardinalities() != {v: other.cardinality_of(v) for v in self._variables}:
            return False
        return bool(np.allclose(self._values, other.aligned(self._variables), rtol=rtol, atol=atol))

    def assignments(self) -> list[dict[Variable, int]]:
        """Every assignment of the scope, in the table's row-major order (for printing)."""
        grids = np.indices(self._cardinality).reshape(len(self._cardinality), -1).T
        return [dict(zip(self._variables, map(int, row), strict=True)) for row in grids]

    def table(self, name: str = "phi") -> str:
        """The factor printed as a table, one row per assignment, like Figures 2.2 and 2.3."""
        header = [str(v) for v in self._variables] + [
            f"{name}({', '.join(map(str, self._variables))})"
        ]
        names = self._names or {}
        rows = [
            [names[v][a[v]] if v in names else str(a[v]) for v in self._variables]
            + [f"{self[a]:g}"]
            for a in self.assignments()
        ]
        widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
        return "\n".join(
            "  ".join(cell.rjust(w) for cell, w in zip(r, widths, strict=True))
            for r in [header, *rows]
        )

    def __repr__(self) -> str:
        return f"Factor(variables={self._variables}, cardinality={self._cardinality})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Factor):
            return NotImplemented
        return self.allclose(other, rtol=0.0)

    __hash__ = None  # type: ignore[assignment]


def _check_names(
    names: Mapping[Variable, Sequence[str]], card: Mapping[Variable, int]
) -> dict[Variable, tuple[str, ...]]:
    """Validated state names: for variables of the scope, one distinct string per state."""
    if not isinstance(names, Mapping):
        raise TypeError(f"state_names is a dict {{variable: [names]}}; got {names!r}")
    out = {}
    for v, ns in names.items():
        if v not in card:
            raise ValueError(f"state_names names {v!r}, which is not a variable of {tuple(card)}")
        ns = (ns,) if isinstance(ns, str) else tuple(ns)
        if len(ns) != card[v] or len(set(ns)) != len(ns) or not all(isinstance(n, str) for n in ns):
            raise ValueError(
                f"state names of {v!r} must be {card[v]} distinct strings, one per state; got {ns}"
            )
        out[v] = ns
    return out


def _state(
    v: Variable,
    x: Any,
    k: int,
    names: Mapping[Variable, tuple[str, ...]] | None,
    what: str = "value",
) -> int:
    """The index of value ``x`` of variable ``v`` (k states): an integer 0..k-1 or a state name."""
    if isinstance(x, str):
        known = (names or {}).get(v)
        if known is None:
            raise ValueError(f"{what} {x!r} of variable {v!r}: {v!r} has no state names")
        if x not in known:
            raise ValueError(f"{what} {x!r} of variable {v!r} is not one of its states {known}")
        return known.index(x)
    if not isinstance(x, int | np.integer) or isinstance(x, bool) or not 0 <= x < k:
        raise ValueError(f"{what} {x!r} of variable {v!r} is not one of 0..{k - 1}")
    return int(x)


def _merge_names(f: Factor, g: Factor) -> dict[Variable, tuple[str, ...]] | None:
    if not f._names and not g._names:
        return None
    merged = dict(f._names or {})
    for v, ns in (g._names or {}).items():
        if merged.setdefault(v, ns) != ns:
            raise ValueError(
                f"variable {v!r} has state names {merged[v]} in one factor, {ns} in the other"
            )
    return merged


def state_names(factors: Iterable[Factor]) -> dict[Variable, tuple[str, ...]]:
    """The state names several factors give their variables (the same wherever they meet)."""
    out: dict[Variable, tuple[str, ...]] = {}
    for f in factors:
        for v, ns in (f._names or {}).items():
            if out.setdefault(v, ns) != ns:
                raise ValueError(
                    f"variable {v!r} has state names {out[v]} in one factor and {ns} in another"
                )
    return out


def _check_no_overflow(values: np.ndarray, variables: tuple[Variable, ...]) -> None:
    if not np.isfinite(values).all():
        raise ValueError(
            f"the factor product over {variables} overflows the float range (an entry is above "
            "1.8e308); multiply energies instead (psi = -log phi adds), or put the factors in a "
            "GibbsDistribution, whose probability(), joint() and log_partition_function() are "
            "computed in scaled form"
        )


def _check_no_underflow(
    values: np.ndarray, a: np.ndarray, b: np.ndarray | None, variables: tuple[Variable, ...]
) -> None:
    """Refuse a product ``values = a * b`` (or ``a`` times a positive number) with a zero where
    neither operand has one: an underflow, not a zero of a probability table."""
    zero = values == 0
    if not zero.any():
        return
    zero = zero & np.broadcast_to(a != 0, values.shape)
    if b is not None:
        zero = zero & np.broadcast_to(b != 0, values.shape)
    if zero.any():
        raise ValueError(
            f"the factor product over {variables} underflows the float range (a product of "
            f"positive entries is below 4.9e-324, at {_first(zero, variables)}): it would hold a "
            "0 where both factors are positive; multiply energies instead (psi = -log phi adds), "
            "or put the factors in a GibbsDistribution, whose inference works in log space"
        )


def _first(mask: np.ndarray, variables: tuple[Variable, ...]) -> dict[Variable, int]:
    """The first assignment (row-major) where ``mask`` is true, as a dict."""
    index = np.unravel_index(int(np.argmax(mask)), mask.shape)
    return dict(zip(variables, map(int, index), strict=True))


def product(factors: Iterable[Factor]) -> Factor:
    """The product of several factors (the unnormalised Gibbs measure of Definition 2.3)."""
    factors = list(factors)
    if not factors:
        return Factor._trusted((), (), np.array(1.0), False)
    result = factors[0]
    for f in factors[1:]:
        result = result * f
    return result


def cardinalities(factors: Iterable[Factor]) -> dict[Variable, int]:
    """``{variable: cardinality}`` over several factors, in order of first appearance.

    A variable given two different cardinalities is an error, naming it.
    """
    card: dict[Variable, int] = {}
    for f in factors:
        if not isinstance(f, Factor):
            raise TypeError(f"expected Factor objects; got {f!r}")
        for v, k in zip(f.variables, f.cardinality, strict=True):
            if card.setdefault(v, k) != k:
                raise ValueError(
                    f"variable {v!r} has cardinality {card[v]} in one factor and {k} in another"
                )
    return card
