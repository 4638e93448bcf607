"""What every exercise check shares: calling the student's code and saying, in words, what is wrong.

A check is a function ``check(module) -> str`` that calls the functions of a starter (or of its
reference solution) through :func:`call`, compares what they return with what an oracle in the
project computes, and either returns a short note on what the student has found or raises one of:

- :class:`NotStarted` — the student's function still raises ``NotImplementedError`` (the gap
  marked ``TODO(student)`` is untouched);
- :class:`Wrong` — a value differs from the oracle's: the message names the value, gives expected
  and got, and a hint;
- :class:`StudentError` — the student's code raised: one line with the exception and the
  ``file:line`` in the student's file where it happened (no traceback).

>>> err = Wrong("v[(1,1)]", expected=-9.0, got=-8.5, hint="terminal states have value 0")
>>> print(err)
v[(1,1)]: expected -9, got -8.5
hint: terminal states have value 0
>>> import numpy as np
>>> expect_array("v", np.array([1.0, 2.0]), np.array([1.0, 2.5]), labels=["a", "b"], hint="h")
Traceback (most recent call last):
...
book.exercises._checking.Wrong: v[b]: expected 2, got 2.5 (the first of 1 wrong entries)
hint: h
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def shown_path(path: str | Path) -> str:
    """``path`` relative to the repository root when it lies inside it (as the messages print it)."""
    p = Path(path).resolve()
    try:
        return p.relative_to(ROOT).as_posix()
    except ValueError:
        return str(path)


def fmt(value: Any) -> str:
    """A value as the messages print it: numbers to 6 significant digits, arrays compactly."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return f"{float(value):.6g}"
    if hasattr(value, "detach"):  # a torch tensor
        value = value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        return np.array2string(value, precision=4, suppress_small=True, separator=", ")
    return repr(value)


class CheckFailure(Exception):
    """A check did not pass; ``str(err)`` is the message for the student."""

    status = "wrong"


class Wrong(CheckFailure):
    """A value differs from the oracle's: ``what: expected E, got G`` and a hint."""

    def __init__(
        self,
        what: str,
        expected: Any = None,
        got: Any = None,
        hint: str | None = None,
        *,
        detail: str | None = None,
    ) -> None:
        if expected is None and got is None:
            text = what
        else:
            e, g = fmt(expected), fmt(got)
            if e == g and isinstance(expected, float) and isinstance(got, float):
                e, g = f"{expected:.12g}", f"{got:.12g}"  # equal to 6 digits: show more
            text = f"{what}: expected {e}, got {g}"
        if detail:
            text += f" ({detail})"
        if hint:
            text += f"\nhint: {hint}"
        super().__init__(text)


class NotStarted(CheckFailure):
    """The student's function still raises NotImplementedError."""

    status = "not started"

    def __init__(self, path: str, function: str) -> None:
        super().__init__(
            f"not started yet: fill in the gap marked TODO in {path} (function {function})"
        )


class StudentError(CheckFailure):
    """The student's code raised an exception: one line, with the file:line in their file."""

    status = "error"

    def __init__(self, err: BaseException, path: str, function: str) -> None:
        frames = traceback.extract_tb(err.__traceback__)
        theirs = [f for f in frames if Path(f.filename).resolve() == Path(path).resolve()]
        where = theirs[-1] if theirs else (frames[-1] if frames else None)
        text = f"your code raised {type(err).__name__}: {err}"
        if where is not None:
            text += f" at {shown_path(where.filename)}:{where.lineno} (in {where.name})"
            last = frames[-1]
            if theirs and last is not where:
                text += f"; it was raised in {shown_path(last.filename)}:{last.lineno}"
        else:
            text += f" (in {function})"
        super().__init__(text)


def _raising_function(err: BaseException, module: ModuleType) -> str | None:
    """The innermost function of the student's file in ``err``'s traceback (the unfilled gap)."""
    path = getattr(module, "__file__", None)
    if not path:
        return None
    frames = [
        f
        for f in traceback.extract_tb(err.__traceback__)
        if Path(f.filename).resolve() == Path(path).resolve()
    ]
    return frames[-1].name if frames else None


def module_path(module: ModuleType) -> str:
    """The student's file as the messages print it."""
    return shown_path(getattr(module, "__file__", None) or module.__name__)


def call(module: ModuleType, name: str, *args: Any, **kwargs: Any) -> Any:
    """``module.name(*args, **kwargs)``, with the student's failures turned into messages."""
    fn = getattr(module, name, None)
    if not callable(fn):
        raise Wrong(
            f"{module_path(module)} has no function {name}(...), which the check calls",
            hint="keep the function names of the starter",
        )
    return guard(module, name, fn, *args, **kwargs)


def guard(module: ModuleType, label: str, fn: Callable, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` where ``fn`` runs the student's code (a method, a rollout that
    calls it): NotImplementedError becomes NotStarted, any other exception one StudentError line."""
    try:
        return fn(*args, **kwargs)
    except NotImplementedError as err:
        raise NotStarted(module_path(module), _raising_function(err, module) or label) from None
    except CheckFailure:
        raise
    except Exception as err:  # noqa: BLE001 - every error in student code becomes one line
        raise StudentError(err, getattr(module, "__file__", "") or "", label) from None


def as_array(what: str, got: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``got`` as a float array of ``shape``, or a Wrong that says what came back instead."""
    if got is None:
        raise Wrong(f"{what}: your function returned None", hint="is its return statement missing?")
    if hasattr(got, "detach"):
        got = got.detach().cpu().numpy()
    try:
        arr = np.asarray(got, dtype=float)
    except (TypeError, ValueError):
        raise Wrong(f"{what} should be an array of numbers; got {type(got).__name__}") from None
    if shape is not None and arr.shape != tuple(shape):
        raise Wrong(f"{what} has the wrong shape", expected=tuple(shape), got=arr.shape)
    return arr


def expect_close(
    what: str, expected: float, got: Any, hint: str | None = None, atol: float = 1e-8
) -> float:
    """Raise Wrong unless the number ``got`` is within ``atol`` (+ 1e-8 relative) of ``expected``."""
    try:
        value = float(got)
    except (TypeError, ValueError):
        raise Wrong(f"{what} should be a number; got {type(got).__name__}", hint=hint) from None
    if not np.isclose(value, expected, rtol=1e-8, atol=atol):
        raise Wrong(what, expected=float(expected), got=value, hint=hint)
    return value


def expect_array(
    what: str,
    expected: Any,
    got: Any,
    labels: Sequence[Any] | Callable[[tuple[int, ...]], str] | None = None,
    hint: str | None = None,
    atol: float = 1e-8,
    rtol: float = 1e-8,
) -> np.ndarray:
    """Raise Wrong naming the first entry of ``got`` that differs from ``expected``.

    ``labels`` names entries: a sequence (for 1-D arrays) or a function of the index tuple.
    """
    if hasattr(expected, "detach"):
        expected = expected.detach().cpu().numpy()
    expected = np.asarray(expected, dtype=float)
    arr = as_array(what, got, expected.shape)
    bad = ~np.isclose(arr, expected, rtol=rtol, atol=atol)
    bad |= np.isnan(arr) & ~np.isnan(expected)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        if labels is None:
            name = ", ".join(map(str, index))
        elif callable(labels):
            name = labels(index)
        else:
            name = str(labels[index[0]])
        raise Wrong(
            f"{what}[{name}]",
            expected=float(expected[index]),
            got=float(arr[index]),
            hint=hint,
            detail=f"the first of {int(bad.sum())} wrong entries",
        )
    return arr
