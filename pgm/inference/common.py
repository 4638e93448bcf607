"""What every inference routine checks first: its model and its evidence, and the one error they
all raise for evidence of probability zero.

This module sits below :mod:`pgm.gibbs` (which uses variable elimination), so it recognises a model
by what it holds: a :class:`~pgm.gibbs.GibbsDistribution` (a GridMRF included) is anything with a
``factors`` tuple.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from pgm.factor import Factor, Variable, _state, as_assignment


def factors_of(model: Any, what: str) -> list[Factor]:
    """The factors of a model given as a GibbsDistribution, one Factor, or an iterable of them.

    Every inference routine reads its model through this, so all of them accept the same things
    and refuse the same things: an empty list is a ValueError naming the routine.
    """
    if isinstance(model, Factor):
        return [model]
    held = getattr(model, "factors", None)
    if isinstance(held, tuple | list):  # a GibbsDistribution or GridMRF
        model = held
    if not isinstance(model, Iterable) or isinstance(model, str | bytes | Mapping):
        raise TypeError(
            f"{what} needs a GibbsDistribution, a Factor or a list of Factors; "
            f"got {type(model).__name__}"
        )
    factors = list(model)
    if not factors:
        raise ValueError(f"{what} needs at least one factor")
    for f in factors:
        if not isinstance(f, Factor):
            raise TypeError(f"expected Factor objects; got {f!r}")
    return factors


def check_evidence(
    evidence: Any,
    card: Mapping[Variable, int],
    names: Mapping[Variable, tuple[str, ...]] | None = None,
) -> dict[Variable, int]:
    """Validated ``{variable: value}``: a ValueError names an unknown variable or a bad value.

    ``evidence`` is a dict or a list of ``(variable, value)`` pairs (:func:`~pgm.factor.as_assignment`);
    a value is an integer or, for a variable with state names (``names``), one of them.
    """
    evidence = as_assignment(evidence or {}, "evidence")
    out = {}
    for v, x in evidence.items():
        if v not in card:
            raise ValueError(f"evidence names {v!r}, which is not a variable of the model")
        out[v] = _state(v, x, card[v], names, "evidence value")
    return out


def has_zeros(factors: Iterable[Factor]) -> bool:
    """Whether some factor has a zero entry (only ``allow_zero`` tables can): the only way a
    model can give evidence probability zero."""
    return any(f.allow_zero and not f.values.all() for f in factors)


def zero_probability(routine: str, evidence: Mapping[Variable, int]) -> ValueError:
    """The error every inference routine raises when P(e) = 0, so that P(x | e) is undefined.

    Without evidence it is the model itself that gives every assignment probability zero (Z = 0).
    """
    if evidence:
        what = f"the evidence {dict(evidence)} has probability zero"
    else:
        what = "every assignment has probability zero (Z = 0)"
    return ValueError(f"{routine}: {what} under the model, so P(x | e) is undefined")
