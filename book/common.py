"""What every chapter script shares: printing a worked example beside the report's value.

Each check prints one row — what the code computes, what the report prints, and a mark:

    ✓        the two agree (to the report's printed precision, or ``rtol``)
    ERRATUM  they do not: the computed value is the right one, and the row says why

>>> book = Checks("Chapter 0")
>>> book.compare("Z", 406740.0, 406740)
  ✓        Z                                                  computed 406740       report 406740
True
>>> book.compare("P(A=1)", 0.5, 0.25, note="the report rounds the wrong way")
  ERRATUM  P(A=1)                                             computed 0.5          report 0.25
           -> the report rounds the wrong way
False
>>> book.agreements, book.errata
(['Z'], ['P(A=1)'])
>>> book.summary()
Chapter 0: 1 agree, 1 erratum: P(A=1)

Recordings are started with :func:`flocking.render.start_recording` (one helper for the book and the
flocking package).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path


def runs_dir() -> Path:
    """The folder where chapter scripts write their recordings and tables (created if needed)."""
    path = Path("runs")
    path.mkdir(exist_ok=True)
    return path


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


@dataclass
class Checks:
    """A running list of worked-example checks for one chapter: ``agreements`` and ``errata`` name
    every check in order (tests pin both lists), ``agree`` counts the agreements."""

    chapter: str
    agree: int = 0
    errata: list[str] = field(default_factory=list)
    agreements: list[str] = field(default_factory=list)

    def section(self, title: str) -> None:
        """Print a section heading."""
        print(f"\n{title}\n{'-' * len(title)}")

    def compare(
        self,
        what: str,
        computed: object,
        report: object,
        *,
        rtol: float | None = None,
        digits: int | None = None,
        note: str = "",
    ) -> bool:
        """Print one check; numbers agree within ``rtol``, or when rounded to ``digits`` places.

        With neither given, numbers must agree to 1e-9 relative; anything else must be equal.
        ``note`` is printed under an erratum (or under an agreement, if it needs context).
        """
        if isinstance(computed, int | float) and isinstance(report, int | float):
            if digits is not None:
                ok = round(float(computed), digits) == round(float(report), digits)
            else:
                ok = math.isclose(float(computed), float(report), rel_tol=rtol or 1e-9)
        else:
            ok = computed == report
        mark = "✓      " if ok else "ERRATUM"
        print(f"  {mark}  {what:<50} computed {_fmt(computed):<12} report {_fmt(report)}")
        if note:
            print(f"           -> {note}")
        if ok:
            self.agree += 1
            self.agreements.append(what)
        else:
            self.errata.append(what)
        return ok

    def show(self, what: str, value: object) -> None:
        """Print a computed value the report does not give (no mark)."""
        print(f"  {'':7}  {what:<50} computed {_fmt(value)}")

    def summary(self) -> None:
        """Print how many checks agreed and which were errata."""
        n = len(self.errata)
        word = "erratum" if n == 1 else "errata"
        listed = (": " + "; ".join(self.errata)) if n else ""
        print(f"{self.chapter}: {self.agree} agree, {n} {word}{listed}")


def recording_rows(path: str | Path) -> dict[str, int]:
    """Rows logged per entity path in an ``.rrd`` file (how tests read a recording back)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows
