"""Exercises that extend the report, one starter file each, with a check that says what is wrong.

Each exercise is a starter ``book/exercises/exN_M_<name>.py`` with ``# %%`` cells (it opens as a
notebook in Jupyter via jupytext, and in VS Code) and one or more gaps marked ``TODO(student)``
that raise ``NotImplementedError`` until filled in. Edit the starter in place, then::

    python -m book.exercises list          # every exercise
    python -m book.exercises check 3.1     # or: make exercise N=3.1
    python -m book.exercises check 3.1 --solution   # the reference solution, for comparison

A check imports the starter, calls its functions, and compares them with an oracle in the project
(``rl.policy_evaluation``, ``pgm.markov_properties``, ``flocking.metrics`` ...): it prints either
what is wrong — which value, expected and got, and a hint — or what the exercise has shown. The
student's code runs in a child process of its own (:mod:`book.exercises._sandbox`), in a fresh
temporary working directory and under a time limit (``--timeout``, 60 s by default): an endless
loop, ``sys.exit`` / ``os._exit``, a signal, or a deleted repository file is a named failure,
never a pass. Reference
solutions live apart, in ``book/exercises/solutions/``.

Adding an exercise: write the reference solution (``solutions/exN_M_<name>.py``, ``# %%`` cells, a
last cell under ``if __name__ == "__main__":`` that demonstrates it); copy it to the starter and
replace each gap by a comment marked ``TODO(student)`` and ``raise NotImplementedError``; write
``check(module) -> note`` in ``checks/chN.py`` that calls the student's functions through
``_checking.call`` and compares them with an oracle of the project (never a typed-in number),
raising ``Wrong(what, expected, got, hint)``; register it below; and plant a wrong answer in
``tests/book/test_exercises.py`` (a test insists on one per exercise).

>>> [e.id for e in EXERCISES.values() if e.chapter == 3]
['3.1', '3.2', '3.3']
>>> EXERCISES["3.1"].path
'book/exercises/ex3_1_second_pit.py'
"""

from __future__ import annotations

import importlib
import json
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from book.exercises._checking import ROOT, CheckFailure, StudentError, shown_path


@dataclass(frozen=True)
class Exercise:
    """One exercise: its id ("3.1"), title, chapter, starter module and check.

    ``check`` is ``"module:function"`` inside ``book.exercises.checks`` (imported only when run, so
    ``list`` stays fast); the function takes the student's module and returns a note on success.
    """

    id: str
    title: str
    chapter: int
    module: str
    check: str
    summary: str

    @property
    def path(self) -> str:
        """The starter file, relative to the repository root."""
        return f"book/exercises/{self.module}.py"

    @property
    def solution_path(self) -> str:
        """The reference solution, relative to the repository root."""
        return f"book/exercises/solutions/{self.module}.py"

    def check_function(self):
        """The check, imported."""
        mod, fn = self.check.split(":")
        return getattr(importlib.import_module(f"book.exercises.checks.{mod}"), fn)


@dataclass(frozen=True)
class Result:
    """What ``check`` reports: ``status`` is "passed", "wrong", "not started" or "error", or for a
    check run in its own process (:func:`run_check`) "timed out", "exited early", "killed" or
    "deleted files"."""

    exercise: Exercise
    status: str
    message: str

    @property
    def passed(self) -> bool:
        return self.status == "passed"

    def __str__(self) -> str:
        head = f"exercise {self.exercise.id} ({self.exercise.title}): {self.status}"
        return f"{head}\n{self.message}" if self.message else head


def _register(*exercises: Exercise) -> dict[str, Exercise]:
    return {e.id: e for e in exercises}


EXERCISES: dict[str, Exercise] = _register(
    Exercise(
        "2.1",
        "A factor over a 3-clique: which Markov properties survive",
        2,
        "ex2_1_three_clique",
        "ch2:three_clique",
        "Multiply Figure 2.3's table over (A, C, E) into a pairwise model on the 2 x 3 ladder; "
        "predict from the graph which independencies survive and check them on the joint "
        "(Defs. 2.5, 2.6, 2.9, Thm. 2.1).",
    ),
    Exercise(
        "2.2",
        "Damped loopy belief propagation on a frustrated grid",
        2,
        "ex2_2_damped_bp",
        "ch2:damped_bp",
        "Write the sum-product message update with damping; exact on a tree, convergent where "
        "plain BP oscillates on a frustrated Ising grid (Section 2.4's message passing).",
    ),
    Exercise(
        "2.3",
        "The local Markov property: a site's conditional from its neighbours",
        2,
        "ex2_3_markov_blanket",
        "ch2:markov_blanket",
        "P(x_i | all others) from the factors that touch i alone (Def. 2.5), the step of every "
        "Gibbs sampler, checked against the full conditional.",
    ),
    Exercise(
        "3.1",
        "A second pit in the treasure hunt",
        3,
        "ex3_1_second_pit",
        "ch3:second_pit",
        "Build T and R of Example 3.1 with a second pit at (2,1) and solve Bellman's equation "
        "(3.1) as a linear system.",
    ),
    Exercise(
        "3.2",
        "The gamma^t factor the printed REINFORCE omits",
        3,
        "ex3_2_gamma_t",
        "ch3:gamma_t",
        "One episode's REINFORCE gradient with and without gamma^t; only with it does the "
        "average match Theorem 3.1's exact gradient when gamma < 1.",
    ),
    Exercise(
        "3.3",
        "REINFORCE's learned baseline against the true v_pi",
        3,
        "ex3_3_learned_baseline",
        "ch3:learned_baseline",
        "Algorithm 2's w-update for a tabular baseline V(s, w); run under a fixed policy it "
        "learns v_pi of Bellman's equation.",
    ),
    Exercise(
        "4.1",
        "The Bayes filter by hand",
        4,
        "ex4_1_bayes_filter",
        "ch4:bayes_filter",
        "b_t(s) = eta Z(o_t|s) sum_s' T(s|a, s') b_{t-1}(s') (Def. 4.2) for the noisy treasure "
        "hunter and random POMDPs.",
    ),
    Exercise(
        "4.2",
        "A Dec-Tiger policy of your own",
        4,
        "ex4_2_dec_tiger",
        "ch4:dec_tiger",
        "Write each agent's rule from its own observation history; reach the optimum of "
        "horizon 3, found by MAA* (Def. 4.3).",
    ),
    Exercise(
        "4.3",
        "What a box-pushing robot sees",
        4,
        "ex4_3_box_observations",
        "ch4:box_observations",
        "Example 4.1's observation o_i = (o_up, o_down, o_left, o_right) from the global state, "
        "checked against the environment step by step.",
    ),
    Exercise(
        "5.1",
        "A new energy term in the Gibbs reward",
        5,
        "ex5_1_heading_energy",
        "ch5:heading_energy",
        "Add a heading energy psi_h to GibbsReward through RewardScheme.terms and see what it "
        "does to r_i = exp(-E_i) (Section 5.2.4).",
    ),
    Exercise(
        "5.2",
        "E_p against its approximation (Proposition 5.2)",
        5,
        "ex5_2_pairwise_energies",
        "ch5:pairwise_energies",
        "The normalised pairwise energy (5.1) and the approximate one from the pairwise energy "
        "matrix, and a flock where both reach -c_p1 |V|.",
    ),
    Exercise(
        "5.3",
        "The simple method's distance reward is a potential reward",
        5,
        "ex5_3_potential_reward",
        "ch5:potential_reward",
        "R^d of Section 5.1.1 from the spacing potential, against FlockingEnv's reward terms "
        "step by step; summed over an episode it telescopes.",
    ),
    Exercise(
        "6.1",
        "A flock metric of your own: polarisation",
        6,
        "ex6_1_polarisation",
        "ch6:polarisation",
        "The global order |mean_i v_i/|v_i||, beside flocking order (Def. 6.2), on Reynolds and "
        "Olfati-Saber rollouts.",
    ),
    Exercise(
        "6.2",
        "Success rate over time",
        6,
        "ex6_2_survival",
        "ch6:survival",
        "Definition 6.1 at every step: the fraction of robots that have not collided yet, "
        "vectorised, on random flags and a flock of untrained, randomly pushed robots.",
    ),
    Exercise(
        "6.3",
        "Flocking order with a topological neighbourhood",
        6,
        "ex6_3_topological",
        "ch6:topological",
        "The k nearest robots as N_i, vectorised, fed to flocking_order (Def. 6.2) beside the "
        "metric neighbourhood on a Reynolds rollout.",
    ),
)


def _module_name(exercise: Exercise, solution: bool) -> str:
    return f"book.exercises.{'solutions.' if solution else ''}{exercise.module}"


def load(exercise: Exercise, solution: bool = False) -> ModuleType:
    """Import (afresh) the starter, or with ``solution`` the reference, of ``exercise``."""
    name = _module_name(exercise, solution)
    sys.modules.pop(name, None)  # the student may have edited it since
    return importlib.import_module(name)


def run_module(exercise: Exercise, module: ModuleType) -> Result:
    """Run ``exercise``'s check on an already imported module (tests plant wrong answers here)."""
    try:
        note = exercise.check_function()(module)
    except CheckFailure as failure:
        return Result(exercise, failure.status, str(failure))
    return Result(exercise, "passed", note or "")


DEFAULT_TIMEOUT_S = 60.0  # a check's time limit (the slowest reference takes a few seconds)

# What a check must leave alone: the project's files (runs/ and results/ are written by training).
GUARDED = ("book", "pgm", "rl", "flocking", "gibbs_marl", "tests")


def _module_file(exercise: Exercise, solution: bool) -> Path:
    """The file the check imports: the starter, or with ``solution`` the reference."""
    return ROOT / (exercise.solution_path if solution else exercise.path)


def _guarded_files() -> set[str]:
    """The repository's files a check must not delete (relative paths; caches left out)."""
    found = {p.name for p in ROOT.iterdir() if p.is_file() and not p.name.startswith(".")}
    for top in GUARDED:
        for dirpath, dirnames, filenames in os.walk(ROOT / top):
            dirnames[:] = [d for d in dirnames if not d.startswith((".", "__pycache__"))]
            rel = Path(dirpath).relative_to(ROOT)
            found.update((rel / f).as_posix() for f in filenames if not f.endswith(".pyc"))
    return found


def _signal_name(returncode: int) -> str:
    try:
        return signal.Signals(-returncode).name
    except ValueError:
        return f"signal {-returncode}"


def run_check(
    exercise_id: str,
    solution: bool = False,
    timeout: float = DEFAULT_TIMEOUT_S,
    isolate: bool = True,
) -> Result:
    """Import the starter (or the reference solution) of an exercise and run its check.

    With ``isolate`` (the default, and what ``python -m book.exercises check`` does) the student's
    module is imported and checked in a child process (:mod:`book.exercises._sandbox`) whose
    working directory is a fresh temporary one, stopped after ``timeout`` seconds. A pass is
    reported only when the child wrote the check's result and exited cleanly; otherwise the
    status names what happened: ``"timed out"`` (an endless loop), ``"exited early"``
    (``sys.exit`` or ``os._exit`` before the check returned), ``"killed"`` (a signal), and
    ``"deleted files"`` when a file of the repository is gone afterwards. Without ``isolate``
    the check runs in this process (the tests' fast path for trusted files).
    """
    exercise = get(exercise_id)
    if not isolate:
        return _run_here(exercise, solution)
    if not (isinstance(timeout, int | float) and not isinstance(timeout, bool) and timeout > 0):
        raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
    path = _module_file(exercise, solution)
    before = _guarded_files()
    with tempfile.TemporaryDirectory(prefix=f"exercise-{exercise.id}-") as work:
        out = Path(work) / "result.json"
        cwd = Path(work) / "cwd"
        cwd.mkdir()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
        )
        cmd = [
            sys.executable,
            "-m",
            "book.exercises._sandbox",
            exercise.id,
            str(path),
            _module_name(exercise, solution),
            str(out),
        ]
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, start_new_session=True)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the child and anything it started
            proc.wait()
            return Result(
                exercise,
                "timed out",
                f"the check did not finish within {timeout:g} s (the time limit; --timeout "
                "changes it): is there an endless loop in your code?",
            )
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # processes the student's code left behind
        except (ProcessLookupError, PermissionError):
            pass
        result = json.loads(out.read_text()) if out.exists() else None
    gone = sorted(before - _guarded_files())
    if gone:
        more = f" (and {len(gone) - 5} more)" if len(gone) > 5 else ""
        return Result(
            exercise,
            "deleted files",
            f"the check ran, but files of the repository are gone afterwards: "
            f"{', '.join(gone[:5])}{more}; restore them (git checkout -- FILE) and keep your code "
            "to its own working directory",
        )
    if code < 0:
        return Result(
            exercise,
            "killed",
            f"the check's process was killed by {_signal_name(code)} before it finished",
        )
    if result is None or not result.get("completed"):
        return Result(
            exercise,
            "exited early",
            f"the check's process ended with exit code {code} before the check finished (does "
            "your code call sys.exit or os._exit?): a check passes only when every one of its "
            "calls has returned",
        )
    if code != 0:
        return Result(
            exercise,
            "exited early",
            f"the check finished, but its process then exited with code {code}",
        )
    return Result(exercise, str(result["status"]), str(result["message"]))


def _run_here(exercise: Exercise, solution: bool) -> Result:
    """The check in this process (no time limit, no isolation)."""
    path = exercise.solution_path if solution else exercise.path
    try:
        module = load(exercise, solution)
    except SyntaxError as err:
        where = f"{shown_path(err.filename or path)}:{err.lineno}"
        return Result(exercise, "error", f"{where}: SyntaxError: {err.msg}")
    except Exception as err:  # noqa: BLE001 - reported as one line
        return Result(exercise, "error", str(StudentError(err, path, "<module>")))
    return run_module(exercise, module)


def get(exercise_id: str) -> Exercise:
    """The exercise with this id, or a ValueError listing the ids."""
    try:
        return EXERCISES[exercise_id]
    except KeyError:
        raise ValueError(
            f"no exercise {exercise_id!r}; the exercises are {', '.join(EXERCISES)}"
        ) from None


__all__ = [
    "DEFAULT_TIMEOUT_S",
    "EXERCISES",
    "Exercise",
    "Result",
    "get",
    "load",
    "run_check",
    "run_module",
]
