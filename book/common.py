"""What every chapter script shares: printing a worked example beside the report's value.

Each check prints one row — what the code computes, what the report prints, and a mark:

    ✓        the two agree (to the report's printed precision, or ``rtol``)
    ERRATUM  they do not: the computed value is the right one, and the row says why

>>> book = Checks("Chapter 0")
>>> book.section("Example 0.1")
<BLANKLINE>
Example 0.1
-----------
>>> book.compare("Z", 406740.0, 406740)
  ✓        Z                                                  computed 406740       report 406740
True
>>> book.compare("P(A=1)", 0.5, 0.25, note="the report rounds the wrong way")
  ERRATUM  P(A=1)                                             computed 0.5          report 0.25
           -> the report rounds the wrong way
False
>>> book.agreements, book.errata
(['Z'], ['P(A=1)'])
>>> book.erratum_rows()[0]
Row(chapter='Chapter 0', where='Example 0.1', what='P(A=1)', computed='0.5', report='0.25', note='the report rounds the wrong way', agrees=False)
>>> book.summary()
Chapter 0: 1 agree, 1 erratum: P(A=1)

Every row is kept (``rows``) with the section it was printed under — where in the report it is —
so that ``python -m book.errata`` can gather every chapter's errata into one page. When a chapter
runs as a script (``python -m book.chapter3 ...``), :meth:`Checks.summary` also writes its rows and
the command to ``runs/checks/book.chapter3.json``; ``make demo`` gathers those instead of running
every chapter twice.

Recordings are started with :func:`flocking.render.start_recording` (one helper for the book and the
flocking package).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import shlex
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

_RUNS = [Path("runs")]


def runs_dir() -> Path:
    """The folder where chapter scripts write their recordings and tables (created if needed):
    ``runs/``, or the folder of an enclosing :func:`runs_redirected`."""
    path = _RUNS[-1]
    path.mkdir(parents=True, exist_ok=True)
    return path


@contextlib.contextmanager
def runs_redirected(path: str | Path) -> Iterator[Path]:
    """Within the block, :func:`runs_dir` is ``path``: how ``book.errata`` runs a chapter for its
    checks without overwriting the recordings of a full run in ``runs/``."""
    _RUNS.append(Path(path))
    try:
        yield Path(path)
    finally:
        _RUNS.pop()


def in_notebook_kernel() -> bool:
    """True inside a Jupyter kernel (Jupyter, VS Code's interactive window), whose ``sys.argv`` is
    the kernel's own (``ipykernel_launcher.py -f kernel.json``), not a command line for the script."""
    return "ipykernel" in sys.modules or Path(sys.argv[0]).stem == "ipykernel_launcher"


def cli_args(argv: list[str] | None) -> list[str] | None:
    """What a chapter's ``main(argv)`` hands ``parser.parse_args``: ``argv``, or the command line
    (None) — except in a notebook kernel, where a script's cells run with no arguments ([]).

    >>> cli_args(["--seed", "1"])
    ['--seed', '1']
    """
    if argv is None and in_notebook_kernel():
        return []
    return argv


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


@dataclass(frozen=True)
class Row:
    """One printed check: the chapter, the section it was printed under (``where``), what was
    checked, the computed and the report's value as printed, the note, and whether they agree."""

    chapter: str
    where: str
    what: str
    computed: str
    report: str
    note: str
    agrees: bool


@dataclass
class Checks:
    """A running list of worked-example checks for one chapter: ``agreements`` and ``errata`` name
    every check in order (tests pin both lists), ``agree`` counts the agreements, ``rows`` holds
    each check in full (:class:`Row`), ``where`` is the current section."""

    chapter: str
    agree: int = 0
    errata: list[str] = field(default_factory=list)
    agreements: list[str] = field(default_factory=list)
    rows: list[Row] = field(default_factory=list)
    where: str = ""

    def section(self, title: str) -> None:
        """Print a section heading; the rows that follow are recorded under it."""
        self.where = title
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
        self.rows.append(
            Row(self.chapter, self.where, what, _fmt(computed), _fmt(report), note, bool(ok))
        )
        return ok

    def show(self, what: str, value: object) -> None:
        """Print a computed value the report does not give (no mark)."""
        print(f"  {'':7}  {what:<50} computed {_fmt(value)}")

    def erratum_rows(self) -> list[Row]:
        """The rows marked ERRATUM, in order."""
        return [row for row in self.rows if not row.agrees]

    def summary(self) -> None:
        """Print how many checks agreed and which were errata; run as a chapter script, also
        write the rows to ``runs/checks/`` (:func:`save_checks`)."""
        n = len(self.errata)
        word = "erratum" if n == 1 else "errata"
        listed = (": " + "; ".join(self.errata)) if n else ""
        print(f"{self.chapter}: {self.agree} agree, {n} {word}{listed}")
        script = _script_module()
        if script is not None:
            save_checks(self, script, "python -m " + shlex.join([script, *sys.argv[1:]]))


def chapter_modules() -> list[str]:
    """The chapter scripts, ``book.chapter2`` ... in chapter order."""
    files = Path(__file__).parent.glob("chapter*.py")
    numbered = [(int(f.stem.removeprefix("chapter")), f.stem) for f in files]
    return [f"book.{stem}" for _, stem in sorted(numbered)]


def _script_module() -> str | None:
    """The chapter module run as ``python -m book.chapterN``, if that is how Python started."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    name = getattr(spec, "name", None)
    return name if name in chapter_modules() else None


def source_digest(module: str) -> str:
    """SHA-256 of a book module's source: tells a saved run of an older script from a fresh one."""
    path = Path(__file__).parent / (module.removeprefix("book.") + ".py")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def checks_path(module: str, folder: str | Path | None = None) -> Path:
    """Where :meth:`Checks.summary` saves a chapter script's rows: ``runs/checks/<module>.json``."""
    return Path(folder if folder is not None else runs_dir() / "checks") / f"{module}.json"


def save_checks(book: Checks, module: str, command: str, folder: str | Path | None = None) -> Path:
    """Write a chapter's rows, the command that printed them and its source digest as JSON."""
    path = checks_path(module, folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "module": module,
        "chapter": book.chapter,
        "command": command,
        "source_sha256": source_digest(module),
        "rows": [asdict(row) for row in book.rows],
    }
    path.write_text(json.dumps(record, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return path


def load_checks(path: str | Path) -> tuple[Checks, str, str]:
    """Read :func:`save_checks`' JSON back: the Checks (its rows, errata and agreements), the
    command that printed them and the source digest of the script that ran."""
    record = json.loads(Path(path).read_text(encoding="utf-8"))
    book = Checks(record["chapter"])
    for row in (Row(**r) for r in record["rows"]):
        book.rows.append(row)
        (book.agreements if row.agrees else book.errata).append(row.what)
    book.agree = len(book.agreements)
    return book, record["command"], record["source_sha256"]


def recording_rows(path: str | Path) -> dict[str, int]:
    """Rows logged per entity path in an ``.rrd`` file (how tests read a recording back)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows
