"""``python -m book.exercises list`` and ``python -m book.exercises check N [--solution]``.

``check`` exits 0 when the exercise passes and 1 otherwise, printing in plain words what is wrong.
The student's code runs in a child process of its own, in a temporary working directory, and is
stopped after ``--timeout`` seconds (default 60).
"""

from __future__ import annotations

import argparse
import sys
import textwrap

from book.exercises import DEFAULT_TIMEOUT_S, EXERCISES, get, run_check


def _seconds(text: str) -> float:
    """--timeout: a positive finite number of seconds."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def list_exercises() -> str:
    """Each exercise's id, title, starter file and what it asks, grouped by chapter."""
    lines, chapter = [], None
    for e in EXERCISES.values():
        if e.chapter != chapter:
            chapter = e.chapter
            lines.append(f"Chapter {chapter}")
        lines.append(f"  {e.id:4} {e.title}")
        lines.append(f"       {e.path}")
        lines += textwrap.wrap(e.summary, 95, initial_indent=" " * 7, subsequent_indent=" " * 7)
    lines.append("check one with: python -m book.exercises check N   (or: make exercise N=N)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m book.exercises", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the exercises")
    check = sub.add_parser("check", help="check an exercise")
    check.add_argument("id", help="the exercise, e.g. 3.1")
    check.add_argument(
        "--solution", action="store_true", help="check the reference solution instead"
    )
    check.add_argument(
        "--timeout",
        type=_seconds,
        default=DEFAULT_TIMEOUT_S,
        help=f"stop the check after this many seconds (default {DEFAULT_TIMEOUT_S:g})",
    )
    args = parser.parse_args(argv)
    if args.command == "list":
        print(list_exercises())
        return 0
    try:
        get(args.id)
    except ValueError as err:
        print(err)
        return 1
    result = run_check(args.id, solution=args.solution, timeout=args.timeout)
    print(result)
    return 0 if result.passed else 1


if __name__ == "__main__":
    sys.exit(main())
