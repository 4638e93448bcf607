"""book/notebooks.py: the scripts convert to notebooks (jupytext) whose cells run as in a kernel."""

import contextlib
import io
import re

import nbformat
import pytest

from book import notebooks
from book.notebooks import BOOK, CellError, run_cells, to_notebook


def code_cells(notebook) -> list[str]:
    return [c.source for c in notebook.cells if c.cell_type == "code"]


def test_a_chapter_notebook_runs_cell_by_cell_as_in_a_kernel(tmp_path, monkeypatch):
    """book/chapter5.py as a notebook: every cell runs, the last one calls main() (which must not
    read the kernel's -f argument) and prints the chapter's checks and writes Figure 5.2."""
    source = BOOK / "chapter5.py"
    notebook = to_notebook(source)
    cells = code_cells(notebook)
    if "\n# %%" in source.read_text(encoding="utf-8"):  # cell markers: one cell each
        assert len(cells) > 1
    assert "".join(cells).count("def main(") == 1
    monkeypatch.chdir(tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        namespace = run_cells(notebook, "chapter5")
    assert namespace["__name__"] == "__main__" and "__file__" not in namespace
    assert re.search(r"^Chapter 5: \d+ agree, \d+ errat", printed.getvalue(), re.M)
    assert (tmp_path / "runs" / "figure_5_2.rrd").stat().st_size > 0


def test_errata_script_is_a_notebook_of_its_cells():
    source = (BOOK / "errata.py").read_text(encoding="utf-8")
    cells = code_cells(to_notebook(BOOK / "errata.py"))
    markers = source.count("\n# %%\n")
    assert markers >= 4 and len(cells) == markers + 1  # the docstring's cell, then one a marker
    assert cells[-1] == 'if __name__ == "__main__":\n    main()'


def notebook_of(*sources: str):
    return nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(s) for s in sources])


def test_run_cells_fails_on_the_first_failing_cell():
    nb = notebook_of("x = 1", "raise ValueError('boom')", "y = 2")
    with pytest.raises(CellError, match=r"cell 2 of 3 in planted raised ValueError: boom"):
        run_cells(nb, "planted")
    with pytest.raises(CellError, match="IPython magics"):
        run_cells(notebook_of("%timeit 1"))


def test_run_cells_is_one_namespace_with_a_kernels_argv_and_future_imports():
    ns = run_cells(
        notebook_of(
            "from __future__ import annotations\nimport sys\nseen = list(sys.argv)",
            "def f(x: NotDefinedAnywhere) -> None:\n    return None",  # annotations stay strings
            "total = len(seen) + (f(1) is None)",
        )
    )
    assert ns["seen"] == notebooks.KERNEL_ARGV and ns["total"] == 4
    # a script's argparse reading that command line fails, as it would in Jupyter ...
    plain = "import argparse\nargparse.ArgumentParser().parse_args()"
    with pytest.raises(CellError, match="SystemExit"):
        run_cells(notebook_of(plain))
    # ... and book.common.cli_args hands it no arguments there
    safe = "import argparse\nfrom book.common import cli_args\nargs = argparse.ArgumentParser().parse_args(cli_args(None))"
    assert vars(run_cells(notebook_of(safe))["args"]) == {}


def test_build_writes_a_valid_ipynb_for_every_script(tmp_path):
    written = notebooks.build(tmp_path)
    sources = notebooks.notebook_sources()
    assert len(written) == len(sources) and len(set(written)) == len(written)
    assert [p.stem for p in written] == [s.stem for s in sources]
    for name in ("chapter2", "chapter3", "chapter4", "chapter5", "chapter6", "errata"):
        assert tmp_path / f"{name}.ipynb" in written
    for path, source in zip(written, sources, strict=True):
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        assert nb.metadata.kernelspec.name == "python3"
        assert "".join(code_cells(nb)) == "".join(code_cells(to_notebook(source)))
        if source.parent.name == "exercises":
            assert path.parent == tmp_path / "exercises"
