"""One errata page: every ERRATUM row of every chapter script, in one table.

Run ``python -m book.errata``. It runs each chapter's checks (``book.chapter2`` ... in this
process, their printout captured, their recordings written to a scratch folder) and writes
``runs/errata.md``: a markdown table with, for each row a chapter marks ERRATUM, the chapter, where
in the report (the section the row is printed under), what is checked, what the report prints, the
right value (what the code computes), why (the row's note) and the command that prints the row.
Nothing on the page is typed in: change a report value in a chapter script and the page changes.

Each chapter runs with the options in :data:`QUICK`, which shorten only the parts that print no
check (sampling sweeps, Monte Carlo episodes, training iterations, evaluation episodes), so that
every checked row is the one the default run prints; ``--full`` runs every chapter with its
defaults instead. ``--gather runs/checks`` (what ``make demo`` does after running every chapter)
reads the rows that each ``python -m book.chapterN`` saved (:meth:`book.common.Checks.summary`)
and recomputes only the chapters without a saved run of their current source.
"""

# %%
from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from book.common import (
    Checks,
    Row,
    chapter_modules,
    checks_path,
    cli_args,
    load_checks,
    runs_dir,
    runs_redirected,
    source_digest,
)

# Options that leave every checked row as the default run prints it: they shorten only what is
# shown without a check (positional arguments, keyword arguments of the chapter's main()).
QUICK: dict[str, tuple[tuple, dict]] = {
    "book.chapter2": ((["--sweeps", "10"],), {}),  # Gibbs sampling's recording: no check
    "book.chapter3": ((), {"mc_episodes": 200, "cartpole_steps": 500}),  # shown, not checked
    "book.chapter4": ((["--iterations", "1", "--seeds", "1"],), {}),  # the experiment: shown
    "book.chapter5": (([],), {}),
    "book.chapter6": ((["--episodes", "1", "--steps", "4"],), {}),  # the tables: shown
}
COLUMNS = (
    "chapter",
    "where in the report",
    "what",
    "report prints",
    "right value",
    "why",
    "command that shows it",
)


@dataclass
class ChapterChecks:
    """One chapter's checks, the command that prints them and how they were obtained."""

    module: str
    checks: Checks
    command: str
    source: str  # how the rows were obtained: run by book.errata, or the saved JSON they came from
    seconds: float = 0.0

    def rows(self) -> list[Row]:
        return self.checks.erratum_rows()


# %%
def run_chapter(module: str, *, full: bool = False) -> ChapterChecks:
    """Run one chapter's ``main()`` here, output captured and recordings in a scratch folder."""
    args, kwargs = ((), {}) if full else QUICK.get(module, ((), {}))
    chapter = importlib.import_module(module)
    out = io.StringIO()
    t0 = time.perf_counter()
    argv = sys.argv
    with tempfile.TemporaryDirectory(prefix="errata-") as scratch:
        try:
            sys.argv = [module]  # a main() that reads the command line sees none
            with (
                runs_redirected(scratch),
                contextlib.redirect_stdout(out),
                contextlib.redirect_stderr(out),
            ):
                book = chapter.main(*args, **kwargs)
        except BaseException:
            sys.stderr.write(out.getvalue()[-4000:])
            raise
        finally:
            sys.argv = argv
    if not isinstance(book, Checks):
        raise TypeError(f"{module}.main() returned {type(book).__name__}, not its Checks")
    how = "run by book.errata" + (" (defaults)" if full else " (quick options)")
    return ChapterChecks(module, book, f"python -m {module}", how, time.perf_counter() - t0)


def gathered(module: str, folder: str | Path) -> ChapterChecks | None:
    """A chapter's rows as its last ``python -m`` run saved them, if that run's source is current."""
    path = checks_path(module, folder)
    if not path.exists():
        return None
    book, command, digest = load_checks(path)
    if digest != source_digest(module):
        return None
    return ChapterChecks(module, book, command, f"saved by `{command}` ({path})")


def collect(
    modules: list[str] | None = None, *, gather: str | Path | None = None, full: bool = False
) -> list[ChapterChecks]:
    """Every chapter's checks: read from ``gather`` where a current saved run exists, else run."""
    out = []
    for module in modules if modules is not None else chapter_modules():
        found = gathered(module, gather) if gather is not None else None
        out.append(found if found is not None else run_chapter(module, full=full))
    return out


# %%
def _cell(text: str) -> str:
    """A markdown table cell: one line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|") or "—"


def short_where(where: str) -> str:
    """A section heading's reference part: 'Example 3.2: the uniform policy' -> 'Example 3.2'."""
    return re.split(r":| \(|, ", where, maxsplit=1)[0].strip() or "(before any section)"


def page(chapters: list[ChapterChecks]) -> str:
    """The errata page: a heading, a count per chapter and the table of every ERRATUM row."""
    n_rows = sum(len(c.rows()) for c in chapters)
    n_agree = sum(c.checks.agree for c in chapters)
    lines = [
        "# Errata of the report, computed",
        "",
        f"Written by `python -m book.errata`: the {n_rows} checks of the chapter scripts that "
        "the code marks ERRATUM, where the report prints one value and the code computes another "
        f"({n_agree} other checks agree with the report). The right value is the computed one; "
        "each row's command prints it beside the report's.",
        "",
        "| chapter | errata | checks agreeing | from |",
        "| --- | --- | --- | --- |",
    ]
    lines += [
        f"| {_cell(c.checks.chapter)} | {len(c.rows())} | {c.checks.agree} | {_cell(c.source)} |"
        for c in chapters
    ]
    lines += ["", "| " + " | ".join(COLUMNS) + " |", "|" + " --- |" * len(COLUMNS)]
    for c in chapters:
        for row in c.rows():
            cells = (row.chapter, row.where, row.what, row.report, row.computed, row.note)
            lines.append("| " + " | ".join(map(_cell, cells)) + f" | `{_cell(c.command)}` |")
    return "\n".join(lines) + "\n"


def summary(chapters: list[ChapterChecks], path: str | Path) -> str:
    """A few lines for the terminal: errata per chapter, by section, and where the page is."""
    n_rows = sum(len(c.rows()) for c in chapters)
    lines = [f"Errata: {n_rows} rows across {len(chapters)} chapters -> {path}"]
    for c in chapters:
        counts: dict[str, int] = {}
        for row in c.rows():
            key = short_where(row.where)
            counts[key] = counts.get(key, 0) + 1
        where = ", ".join(f"{k} x{n}" if n > 1 else k for k, n in counts.items())
        lines.append(f"  {c.checks.chapter}: {len(c.rows())}" + (f" ({where})" if where else ""))
    return "\n".join(lines)


# %%
def main(argv: list[str] | None = None) -> list[ChapterChecks]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="page path (default runs/errata.md)")
    parser.add_argument(
        "--gather",
        type=Path,
        default=None,
        help="read the rows each `python -m book.chapterN` saved here (e.g. runs/checks); "
        "chapters without a current saved run are run",
    )
    parser.add_argument("--full", action="store_true", help="run chapters with their defaults")
    args = parser.parse_args(cli_args(argv))
    chapters = collect(gather=args.gather, full=args.full)
    for c in chapters:
        if c.source.startswith("run by"):
            print(f"ran {c.module} for its checks ({c.seconds:.1f} s)")
    out = args.out or runs_dir() / "errata.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page(chapters), encoding="utf-8")
    print(summary(chapters, out))
    return chapters


# %%
if __name__ == "__main__":
    main()
