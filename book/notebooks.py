"""The chapter scripts as notebooks, with no notebook file in the repository.

The chapter scripts, ``book/errata.py`` and the exercises' starters mark their cells with ``# %%``
(jupytext's *percent* format), so they open as notebooks as they are: in VS Code (Run Cell), and in
Jupyter with jupytext installed (Open With -> Notebook). ``make notebooks`` (``python -m
book.notebooks``) installs the optional ``notebooks`` extra and writes ``.ipynb`` copies under
``runs/notebooks/`` (exercises under ``runs/notebooks/exercises/``) for any other notebook tool.

:func:`run_cells` runs a notebook's code cells in order in one namespace, the way a Jupyter kernel
runs them: ``__name__ == "__main__"``, a ``__main__`` module holding the namespace, no
``__file__``, ``from __future__`` imports kept for later cells, and the kernel's own command line
in ``sys.argv`` (``ipykernel_launcher.py -f kernel.json``, which a script's argparse must not read:
see :func:`book.common.cli_args`). The tests execute a chapter's notebook with it; it needs no
kernel, so it costs no ipykernel, pyzmq or tornado in the test environment.
"""

# %%
from __future__ import annotations

import argparse
import codeop
import sys
import types
from pathlib import Path

from book.common import chapter_modules, cli_args, runs_dir

BOOK = Path(__file__).resolve().parent
KERNEL_ARGV = ["ipykernel_launcher.py", "-f", "kernel.json"]  # what a kernel's sys.argv holds
KERNELSPEC = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}


class CellError(RuntimeError):
    """A notebook cell raised: names the notebook and the cell (1-based among code cells)."""


# %%
def notebook_sources() -> list[Path]:
    """The scripts that are notebooks: the chapters in order, ``errata.py``, the exercises'
    starters (``book/exercises/ex*.py``, not their solutions)."""
    chapters = [BOOK / f"{m.removeprefix('book.')}.py" for m in chapter_modules()]
    return [*chapters, BOOK / "errata.py", *sorted((BOOK / "exercises").glob("ex*.py"))]


def to_notebook(path: str | Path):
    """Read a ``# %%`` script as a notebook (jupytext, percent format), with a Python kernelspec."""
    import jupytext

    notebook = jupytext.read(Path(path), fmt="py:percent")
    notebook.metadata["kernelspec"] = dict(KERNELSPEC)
    return notebook


def build(out: str | Path | None = None) -> list[Path]:
    """Write every :func:`notebook_sources` script as ``.ipynb`` under ``out`` (runs/notebooks)."""
    import jupytext

    out = Path(out) if out is not None else runs_dir() / "notebooks"
    written = []
    for source in notebook_sources():
        folder = out / "exercises" if source.parent.name == "exercises" else out
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{source.stem}.ipynb"
        jupytext.write(to_notebook(source), path, fmt="ipynb")
        written.append(path)
    return written


# %%
def run_cells(notebook, name: str = "notebook") -> dict:
    """Execute the code cells in order in one namespace, as a Jupyter kernel does; return it.

    Raises :class:`CellError` naming the first cell that fails (a ``SystemExit`` from argparse
    included). Cells holding IPython magics (``%...``, ``!...``) are Python only in IPython: they
    are refused with a clear error rather than skipped.
    """
    main = types.ModuleType("__main__")
    namespace = main.__dict__
    compile_cell = codeop.Compile()  # remembers `from __future__` imports, as IPython does
    saved_main, saved_argv = sys.modules.get("__main__"), sys.argv
    code_cells = [c for c in notebook.cells if c.cell_type == "code"]
    try:
        sys.modules["__main__"], sys.argv = main, list(KERNEL_ARGV)
        for number, cell in enumerate(code_cells, start=1):
            where = f"cell {number} of {len(code_cells)} in {name}"
            if any(line.lstrip().startswith(("%", "!")) for line in cell.source.splitlines()):
                raise CellError(f"{where} uses IPython magics; run it in Jupyter")
            try:
                exec(compile_cell(cell.source, f"<{where}>", "exec"), namespace)
            except (Exception, SystemExit) as err:  # SystemExit: argparse on a kernel's argv
                raise CellError(f"{where} raised {type(err).__name__}: {err}") from err
    finally:
        sys.argv = saved_argv
        if saved_main is not None:
            sys.modules["__main__"] = saved_main
    return namespace


# %%
def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="folder (default runs/notebooks)")
    args = parser.parse_args(cli_args(argv))
    written = build(args.out)
    for path in written:
        print(path)
    print(f"{len(written)} notebooks written (open them in Jupyter or VS Code)")
    return written


# %%
if __name__ == "__main__":
    main()
