"""book/errata.py: the page lists exactly the rows the chapter checks mark ERRATUM, computed."""

import contextlib
import io
import json
import re
import runpy
import sys

import pytest

import book.chapter6 as chapter6
from book import errata
from book.common import Checks, chapter_modules, checks_path, load_checks


def table_rows(page: str) -> list[list[str]]:
    """The errata table's rows read back from the markdown: cells split on unescaped pipes."""
    table = page.split("| " + " | ".join(errata.COLUMNS) + " |\n", 1)[1]
    rows = []
    for line in table.splitlines()[1:]:
        if not line.startswith("|"):
            break
        cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
        rows.append([c.strip().replace("\\|", "|") for c in cells])
    return rows


@pytest.fixture(scope="module")
def every_chapter(tmp_path_factory):
    """``python -m book.errata --out ...`` once, in this process: the chapters' Checks and page."""
    out = tmp_path_factory.mktemp("errata") / "errata.md"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        chapters = errata.main(["--out", str(out)])
    return chapters, out.read_text(encoding="utf-8"), printed.getvalue()


def test_page_lists_exactly_every_chapters_erratum_rows(every_chapter):
    chapters, page, printed = every_chapter
    assert [c.module for c in chapters] == chapter_modules()
    assert chapter_modules()[:5] == [f"book.chapter{n}" for n in range(2, 7)]
    rows = table_rows(page)
    # exactly the ERRATUM rows, in order: chapter and what, against each chapter's own Checks
    assert [(r[0], r[2]) for r in rows] == [
        (c.checks.chapter, what) for c in chapters for what in c.checks.errata
    ]
    assert len(rows) == sum(len(c.checks.errata) for c in chapters) > 0
    by_row = [(c, row) for c in chapters for row in c.checks.erratum_rows()]
    for cells, (c, row) in zip(rows, by_row, strict=True):
        assert len(cells) == len(errata.COLUMNS)
        chapter, where, what, report, right, why, command = cells
        assert where == row.where != ""  # the section the row was printed under
        assert (report, right) == (row.report, row.computed) and report != right
        assert why == (row.note or "—")
        assert command == f"`python -m {c.module}`"
    # an agreement is never on the page
    for c in chapters:
        for what in c.checks.agreements:
            assert (c.checks.chapter, what) not in {(r[0], r[2]) for r in rows}
    # the summary counts what the page lists, chapter by chapter
    assert f"Errata: {len(rows)} rows across {len(chapters)} chapters" in printed
    for c in chapters:
        assert f"  {c.checks.chapter}: {len(c.checks.errata)}" in printed


def test_where_column_is_the_section_printed_above_the_row(capsys):
    book = Checks("Chapter 9")
    book.compare("before any section", 1, 2)
    book.section("Example 9.1: a planted example")
    book.compare("x", 1.5, 2.5, note="planted | with a pipe")
    book.compare("agrees", 3, 3)
    book.section("Section 9.2 (another)")
    book.compare("y", [1, 2], [1, 3])
    capsys.readouterr()
    chapter = errata.ChapterChecks("book.chapter9", book, "python -m book.chapter9", "test")
    rows = table_rows(errata.page([chapter]))
    assert rows == [
        ["Chapter 9", "—", "before any section", "2", "1", "—", "`python -m book.chapter9`"],
        [
            "Chapter 9",
            "Example 9.1: a planted example",
            "x",
            "2.5",
            "1.5",
            "planted | with a pipe",
            "`python -m book.chapter9`",
        ],
        ["Chapter 9", "Section 9.2 (another)", "y", "[1, 3]", "[1, 2]", "—", "`python -m book.chapter9`"],
    ]  # fmt: skip
    text = errata.summary([chapter], "page.md")
    assert "Chapter 9: 3 ((before any section), Example 9.1, Section 9.2)" in text


def test_a_planted_report_value_shows_up_on_the_page(monkeypatch):
    """Nothing is typed in: change one value the report prints and the page has a new row."""
    clean = errata.run_chapter("book.chapter6")
    before = table_rows(errata.page([clean]))  # the chapter's own errata
    assert len(before) == len(clean.checks.errata)
    simple = chapter6.REPORT_TABLES["Simple method (report)"]
    order, _ = simple[5, 10]
    monkeypatch.setitem(simple, (5, 10), (order, (0.7, 0.0)))
    planted = errata.run_chapter("book.chapter6")
    assert len(planted.checks.errata) == len(clean.checks.errata) + 1
    rows = [row for row in table_rows(errata.page([planted])) if row not in before]
    assert len(rows) == 1
    chapter, where, what, report, right, _, command = rows[0]
    assert (chapter, command) == ("Chapter 6", "`python -m book.chapter6`")
    assert where == "Section 6.2's reading of Table 6.2 (simple method)"
    assert "(5 robots, 10 obstacles)" in what and (right, report) == ("0.7", "0.8")


@pytest.mark.filterwarnings("ignore:'book.chapter6' found in sys.modules:RuntimeWarning")
def test_a_chapter_script_saves_its_rows_and_gather_reads_them(tmp_path, monkeypatch):
    """``python -m book.chapter6 ...`` (as make demo runs it) saves runs/checks/book.chapter6.json;
    --gather reads it, and runs the chapter again once the saved source digest is stale."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["chapter6", "--episodes", "1", "--steps", "2"])
    with contextlib.redirect_stdout(io.StringIO()):
        runpy.run_module("book.chapter6", run_name="__main__", alter_sys=True)
    saved = checks_path("book.chapter6", tmp_path / "runs" / "checks")
    book, command, _ = load_checks(saved)
    assert command == "python -m book.chapter6 --episodes 1 --steps 2"
    assert book.chapter == "Chapter 6" and book.agree == 12 and len(book.errata) == 2
    assert [r.where for r in book.rows][0] == "Definitions 6.1 and 6.2"

    found = errata.collect(["book.chapter6"], gather=tmp_path / "runs" / "checks")[0]
    assert found.command == command and str(saved) in found.source
    assert found.checks.rows == book.rows
    # a planted erratum in the saved rows reaches the page through --gather
    record = json.loads(saved.read_text(encoding="utf-8"))
    record["rows"][0].update(agrees=False, report="0.5")
    saved.write_text(json.dumps(record), encoding="utf-8")
    page = errata.page(errata.collect(["book.chapter6"], gather=saved.parent))
    shown = [r[2:5] for r in table_rows(page)]
    assert len(shown) == len(book.errata) + 1 and [book.rows[0].what, "0.5", "0.8"] in shown
    # the saved run's script changed since: it is run again
    record["source_sha256"] = "0" * 64
    saved.write_text(json.dumps(record), encoding="utf-8")
    rerun = errata.collect(["book.chapter6"], gather=saved.parent)[0]
    assert rerun.source.startswith("run by book.errata") and rerun.checks.errata == book.errata


def test_a_module_run_in_another_way_saves_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with contextlib.redirect_stdout(io.StringIO()):
        chapter6.main(["--episodes", "1", "--steps", "2"])  # as the tests call it: no file
    assert not (tmp_path / "runs" / "checks").exists()
