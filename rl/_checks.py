"""Argument checks shared by the rl modules: each names the argument and what was wrong with it.

Numbers may be Python or numpy scalars (``np.float32`` learning rates, ``np.int64`` counts); bools,
NaN, infinities and None are refused where a count or a rate is expected.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

__all__ = ["check_count", "check_positive", "check_probability", "check_seed", "check_finite"]


def check_count(n: Any, name: str, minimum: int = 1, allow_none: bool = False) -> int | None:
    """``n`` as an int >= ``minimum`` (None passes through when ``allow_none``).

    >>> check_count(np.int64(3), "n_episodes")
    3
    >>> check_count(float("nan"), "horizon")
    Traceback (most recent call last):
    ...
    ValueError: horizon must be a positive integer, got nan
    """
    if n is None and allow_none:
        return None
    ok = (
        isinstance(n, numbers.Real)
        and not isinstance(n, bool | np.bool_)
        and math.isfinite(n)
        and float(n).is_integer()
        and n >= minimum
    )
    if not ok:
        kind = {0: "a non-negative integer", 1: "a positive integer"}.get(
            minimum, f"an integer >= {minimum}"
        )
        extra = " or None" if allow_none else ""
        raise ValueError(f"{name} must be {kind}{extra}, got {n!r}")
    return int(n)


def check_positive(x: Any, name: str) -> float:
    """``x`` as a positive finite float (a learning rate, a tolerance)."""
    if not (
        isinstance(x, numbers.Real)
        and not isinstance(x, bool | np.bool_)
        and math.isfinite(x)
        and x > 0
    ):
        raise ValueError(f"{name} must be a positive finite number, got {x!r}")
    return float(x)


def check_probability(x: Any, name: str) -> float:
    """``x`` as a float in [0, 1] (an accuracy, a slip probability); strings and bools refused.

    >>> check_probability(np.float32(0.5), "accuracy")
    0.5
    >>> check_probability("0.8", "accuracy")
    Traceback (most recent call last):
    ...
    ValueError: accuracy must be a probability in [0, 1], got '0.8'
    """
    if not (
        isinstance(x, numbers.Real)
        and not isinstance(x, bool | np.bool_)
        and math.isfinite(x)
        and 0.0 <= x <= 1.0
    ):
        raise ValueError(f"{name} must be a probability in [0, 1], got {x!r}")
    return float(x)


def check_seed(seed: Any, name: str = "seed") -> int:
    """A seed: a non-negative integer (Python or numpy); 1.5 is refused rather than truncated."""
    return check_count(seed, name, minimum=0)  # type: ignore[return-value]


def check_finite(x: Any, name: str) -> np.ndarray:
    """``x`` as a float64 array with no NaN or infinite entry."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be an array of numbers ({err})") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite entries")
    return arr
