"""The child process of an exercise check: ``python -m book.exercises._sandbox ID FILE NAME OUT``.

:func:`book.exercises.run_check` starts it in a fresh working directory of its own, with a time
limit. It imports the student's file ``FILE`` as module ``NAME``, runs exercise ``ID``'s check on
it, and writes the :class:`~book.exercises.Result` as JSON to ``OUT`` only once the check has
returned, with ``"completed": true``. The parent reports a pass only from such a file and a clean
exit, so a process that ends early (``sys.exit``, ``os._exit``), is killed by a signal or runs out
of time can never pass: each is a failure of its own name.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import traceback
from pathlib import Path


def _exit_site(err: BaseException, path: str) -> str:
    """`` at file:line`` of the innermost frame of the student's file in ``err``'s traceback."""
    from book.exercises._checking import shown_path

    frames = [
        f
        for f in traceback.extract_tb(err.__traceback__)
        if Path(f.filename).resolve() == Path(path).resolve()
    ]
    return f" at {shown_path(frames[-1].filename)}:{frames[-1].lineno}" if frames else ""


def run(exercise_id: str, path: str, name: str) -> tuple[str, str]:
    """(status, message) of exercise ``exercise_id``'s check on the file ``path``."""
    from book.exercises import get, run_module
    from book.exercises._checking import StudentError, shown_path

    exercise = get(exercise_id)
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            return "error", f"cannot import {shown_path(path)} as a Python module"
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except SyntaxError as err:
        return "error", f"{shown_path(err.filename or path)}:{err.lineno}: SyntaxError: {err.msg}"
    except Exception as err:  # noqa: BLE001 - reported as one line
        return "error", str(StudentError(err, path, "<module>"))
    result = run_module(exercise, module)
    return result.status, result.message


def main(argv: list[str]) -> int:
    exercise_id, path, name, out = argv
    try:
        status, message = run(exercise_id, path, name)
    except SystemExit as err:  # sys.exit() in the student's code, at import or in a check
        status = "exited early"
        message = (
            f"your code called sys.exit({err.code!r}){_exit_site(err, path)} before the check "
            "finished: a check passes only when every one of its calls has returned"
        )
    except KeyboardInterrupt as err:
        status, message = "exited early", f"interrupted{_exit_site(err, path)} (KeyboardInterrupt)"
    tmp = f"{out}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump({"completed": True, "status": status, "message": message}, f)
    os.replace(tmp, out)  # the parent never reads half a result
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
