"""book/exercises: every reference passes its check, every untouched starter fails it as intended,
planted wrong answers get "expected ... got ..." naming the value, and the command line works."""

from __future__ import annotations

import dataclasses
import re
import runpy
import types
from pathlib import Path

import numpy as np
import pytest
import torch

import pgm
import rl
from book.exercises import EXERCISES, load, run_check, run_module
from book.exercises.__main__ import main
from flocking.rewards import GibbsReward

ROOT = Path(__file__).resolve().parents[2]
IDS = list(EXERCISES)


def test_every_chapter_with_code_has_two_to_four_exercises():
    for chapter in (2, 3, 4, 5, 6):
        n = sum(e.chapter == chapter for e in EXERCISES.values())
        assert 2 <= n <= 4, (chapter, n)


@pytest.mark.parametrize("exercise_id", IDS)
def test_reference_solution_passes(exercise_id):
    result = run_check(exercise_id, solution=True)  # in its own process, as `make exercise` runs
    assert result.passed, str(result)
    assert result.message  # it says what the exercise has shown


@pytest.mark.parametrize("exercise_id", IDS)
def test_untouched_starter_says_not_started(exercise_id):
    e = EXERCISES[exercise_id]
    result = run_check(exercise_id, isolate=False)  # the in-process path (the child's is above)
    assert result.status == "not started", str(result)
    assert result.message.startswith(
        f"not started yet: fill in the gap marked TODO in {e.path} (function "
    )


@pytest.mark.parametrize("exercise_id", IDS)
def test_starter_and_solution_files(exercise_id):
    """Both open as notebooks (# %% cells); the starter marks its gaps, the solution has none."""
    e = EXERCISES[exercise_id]
    starter = (ROOT / e.path).read_text()
    solution = (ROOT / e.solution_path).read_text()
    for text in (starter, solution):
        assert text.startswith("# %% [markdown]\n")
        assert text.count("\n# %%\n") >= 2
    assert "TODO(student)" in starter and "raise NotImplementedError" in starter
    assert f"`python -m book.exercises check {e.id}` (or `make exercise N={e.id}`)" in starter
    assert "TODO(student)" not in solution and "NotImplementedError" not in solution
    # the starter is the solution with gaps: every function of the solution is in the starter
    defs = re.findall(r"^(?:def|class) (\w+)", solution, flags=re.M)
    assert defs and defs == re.findall(r"^(?:def|class) (\w+)", starter, flags=re.M)


@pytest.mark.parametrize("exercise_id", IDS)
def test_solution_runs_as_a_script_and_notebook(exercise_id, capsys):
    """Its last cell (run as a script, or in Jupyter where __name__ is "__main__") prints a demo."""
    runpy.run_path(str(ROOT / EXERCISES[exercise_id].solution_path), run_name="__main__")
    assert capsys.readouterr().out.strip()


def test_every_exercise_has_a_planted_wrong_answer_below():
    planted = set(re.findall(r'_planted\(\s*"(\d\.\d)"', Path(__file__).read_text()))
    assert planted == set(IDS)


def _planted(exercise_id: str, **functions) -> str:
    """The check's message for the reference solution with some functions replaced."""
    e = EXERCISES[exercise_id]
    path = ROOT / e.solution_path
    fake = types.ModuleType(f"planted_{e.module}")
    fake.__file__ = str(path)
    exec(compile(path.read_text(), str(path), "exec"), fake.__dict__)  # its own globals
    fake.__dict__.update(functions)  # so the solution's own calls reach the planted ones
    result = run_module(e, fake)
    assert result.status == "wrong", str(result)
    return result.message


# ---------------------------------------------------------------- planted wrong answers, Ch 2


def test_2_1_graph_left_unchanged_names_the_missing_edge():
    msg = _planted("2.1", markov_graph_after=lambda graph, scope: graph)
    assert msg.startswith("markov_graph_after(ladder, ('A', 'C', 'E')): edge A - C is missing")
    assert "hint: a factor makes its scope a clique of the Markov network" in msg


def test_2_1_every_old_independence_kept_names_a_lost_one():
    def surviving_pairwise(graph, scope):
        return [(ind.event1[0], ind.event2[0]) for ind in pgm.pairwise_independencies(graph)]

    msg = _planted("2.1", surviving_pairwise=surviving_pairwise)
    assert msg.startswith(
        "surviving_pairwise: (A ⟂ C | B, D, E, F) in the new distribution: expected fails, "
        "got holds"
    )


def test_2_2_undamped_update_does_not_converge_on_the_frustrated_grid():
    ref = load(EXERCISES["2.2"], solution=True)

    def update_messages(log_m, log_unary, log_pair, src, dst, rev, damping):
        return ref.update_messages(log_m, log_unary, log_pair, src, dst, rev, 0.0)

    msg = _planted("2.2", update_messages=update_messages)
    assert msg.startswith(
        "loopy_bp on the frustrated 3 x 3 grid with damping 0.5: converged: expected True, got False"
    )


def test_2_2_keeping_the_returning_message_is_wrong_even_on_a_tree():
    ref = load(EXERCISES["2.2"], solution=True)

    def update_messages(log_m, log_unary, log_pair, src, dst, rev, damping):
        incoming = np.zeros_like(log_unary)
        np.add.at(incoming, dst, log_m)
        cavity = log_unary[src] + incoming[src]  # forgets to leave out m_{dst -> src}
        new = ref.logsumexp(cavity[:, :, None] + log_pair, axis=1)
        return new - ref.logsumexp(new, axis=1)[:, None]

    msg = _planted("2.2", update_messages=update_messages)
    assert msg.startswith("loopy_bp on a 5-variable chain (a tree): P(x_i = 1)[x_")
    assert "leave out the message from j itself" in msg


def test_2_3_unconditional_marginal_is_named():
    msg = _planted("2.3", site_conditional=lambda P, site, x: P.marginal(site).values)
    assert msg.startswith("site_conditional for Example 2.1, site ")
    assert ": expected " in msg and "hint: multiply only the factors whose scope" in msg


# ---------------------------------------------------------------- planted wrong answers, Ch 3


def test_3_1_one_pit_only_names_the_reward():
    msg = _planted("3.1", second_pit_mdp=lambda: rl.treasure_hunt())
    assert msg.startswith("rewards[s=(1, 1), a=down, s'=(2, 1)]: expected -5, got 1 (the first of")
    assert "hint: R(s', a, s) = -5 when s' is either pit" in msg


def test_3_1_values_without_the_discount_structure():
    def bellman_values(mdp, policy):  # forgets the terminal state: v = r_pi everywhere
        return np.einsum("sa,sat,sat->s", policy, mdp.transitions, mdp.rewards)

    msg = _planted("3.1", bellman_values=bellman_values)
    assert msg.startswith("bellman_values(mdp, the uniform policy)[(1, 1)]: expected -20, got -")


def test_3_2_missing_weight_is_named():
    ref = load(EXERCISES["3.2"], solution=True)

    def reinforce_gradient(logits, states, actions, rewards, gamma, discount_weight):
        return ref.reinforce_gradient(logits, states, actions, rewards, gamma, False)

    msg = _planted("3.2", reinforce_gradient=reinforce_gradient)
    assert "reinforce_gradient(..., discount_weight=True) on a " in msg
    assert ": expected " in msg and ", got " in msg and "hint: g_t = " in msg


def test_3_3_vectorised_update_misses_repeated_visits():
    def baseline_update(w, states, returns, alpha):
        w = np.array(w, dtype=float)
        w[states] += alpha * (np.asarray(returns) - w[states])
        return w

    msg = _planted("3.3", baseline_update=baseline_update)
    assert "on an episode that visits" in msg and "more than once" in msg
    assert "hint: Algorithm 2 updates w after every step t" in msg


# ---------------------------------------------------------------- planted wrong answers, Ch 4


def test_4_1_prediction_along_the_wrong_axis():
    msg = _planted("4.1", predict=lambda T, belief, action: T[:, action, :] @ belief)
    assert msg.startswith("predict(...) for the noisy treasure hunter, step 1 (a = ")
    assert ": expected " in msg and "hint: the prediction is sum_s' T(s | a, s') b(s')" in msg


def test_4_1_correction_without_normalising():
    msg = _planted("4.1", correct=lambda Z, predicted, observation: Z[:, observation] * predicted)
    assert msg.startswith("correct(...) for the noisy treasure hunter, step 1")
    assert "divide by the sum (eta)" in msg


def test_4_2_always_listening_falls_short_of_maa_star():
    msg = _planted("4.2", tiger_rule=lambda agent, heard: "listen")
    best, _ = rl.maa_star(rl.dec_tiger(), 3)
    assert msg.startswith(
        "the expected return of your joint policy over 3 steps (rl.evaluate_joint_policy): "
        f"expected {best:.6g}, got -6 (the optimum found by rl.maa_star"
    )


def test_4_2_an_action_that_is_not_one_names_it():
    msg = _planted("4.2", tiger_rule=lambda agent, heard: "open")
    assert (
        msg
        == "tiger_rule(0, ()) should be one of ['listen', 'open-left', 'open-right']; got 'open'"
    )


def test_4_3_up_and_down_swapped():
    ref = load(EXERCISES["4.3"], solution=True)

    def observe(state, size):
        return ref.observe(state, size)[:, [1, 0, 2, 3]]

    msg = _planted("4.3", observe=observe)
    assert msg.startswith("observe(state=[")
    assert (
        "for robot_1, looking up: expected " in msg or "for robot_2, looking up: expected " in msg
    )
    assert "hint: x is the column and y the row" in msg


# ---------------------------------------------------------------- planted wrong answers, Ch 5


def test_5_1_heading_away_from_the_target_is_named():
    ref = load(EXERCISES["5.1"], solution=True)

    class HeadingReward(ref.HeadingReward):
        def terms(self, inputs):
            flipped = dataclasses.replace(inputs, velocities=-inputs.velocities)
            terms = super().terms(flipped)  # psi_h of the opposite heading
            terms.update({k: v for k, v in GibbsReward.terms(self, inputs).items()})
            return terms

    msg = _planted("5.1", HeadingReward=HeadingReward)
    assert msg.startswith("terms['psi_h'] at step 1[env 0, robot 0]: expected ")
    assert "hint: psi_h = c_h (1 - cos)" in msg


def test_5_1_dropping_the_reports_terms_is_named():
    ref = load(EXERCISES["5.1"], solution=True)

    class HeadingReward(ref.HeadingReward):
        def terms(self, inputs):
            return {"psi_h": super().terms(inputs)["psi_h"]}

    msg = _planted("5.1", HeadingReward=HeadingReward)
    assert msg.startswith("HeadingReward.terms lost the report's term 'psi_")


def test_5_2_energy_without_the_factor_v_and_a_wrong_flock():
    ref = load(EXERCISES["5.2"], solution=True)
    msg = _planted(
        "5.2",
        normalised_pairwise_energy=lambda psi, n: (
            ref.normalised_pairwise_energy(psi, n) / psi.shape[-1]
        ),
    )
    assert msg.startswith("normalised_pairwise_energy[flock 0 (random flock, |E| = ")
    msg = _planted(
        "5.2", minimum_flock=lambda: (0.5 / 0.6 * ref.minimum_flock()[0], ref.minimum_flock()[1])
    )
    assert msg.startswith("E_p of minimum_flock() (flocking.energies): expected -0.09, got ")
    assert "Proposition 5.2: every pair at d_r = 0.6" in msg


def test_5_3_reward_with_the_wrong_sign_and_a_self_pair():
    ref = load(EXERCISES["5.3"], solution=True)
    msg = _planted(
        "5.3", distance_reward=lambda p0, p1, d_r, k: -ref.distance_reward(p0, p1, d_r, k)
    )
    assert msg.startswith(
        "distance_reward at step 1 (against FlockingEnv's info['reward_terms']['distance'])"
        "[env 0, robot 0]: expected "
    )
    msg = _planted(
        "5.3",
        spacing_potential=lambda p, d_r: ((torch.cdist(p, p) - d_r) ** 2).sum(-1),  # j = i too
    )
    assert msg.startswith("spacing_potential at the start of the episodes[env 0, robot 0]")
    assert "leave out j = i" in msg


# ---------------------------------------------------------------- planted wrong answers, Ch 6


def test_6_1_mean_velocity_instead_of_mean_heading():
    def polarisation(velocities, eps=1e-8):
        return torch.linalg.vector_norm(velocities.mean(dim=-2), dim=-1).mean(dim=-1)

    msg = _planted("6.1", polarisation=polarisation)
    assert msg.startswith("polarisation of two hand-made episodes[episode 0 (aligned, then one ")
    assert "hint: average the unit headings v_i / |v_i|" in msg


def test_6_2_per_step_rate_instead_of_survival():
    msg = _planted("6.2", survival_curve=lambda collided: (~collided).float().mean(dim=-1))
    assert msg.startswith(
        "survival_curve of random collision flags [4 episodes, 30 steps, 5 robots][episode "
    )
    assert "hint: a robot counts as failed from its first collision on" in msg


def test_6_3_a_robot_is_not_its_own_neighbour():
    def nearest_neighbours(positions, k):
        d = torch.cdist(positions, positions)
        idx = torch.topk(d, k, largest=False).indices  # the robot itself comes first
        return torch.zeros(d.shape, dtype=torch.bool).scatter(-1, idx, True)

    msg = _planted("6.3", nearest_neighbours=nearest_neighbours)
    assert msg.startswith(
        "nearest_neighbours(random positions [2 episodes, 4 steps, 6 robots], k=2)"
        "[episode 0, step 1, robot 0 -> 0]: expected 0, got 1"
    )


# ---------------------------------------------------------------- errors in student code


def test_student_exception_is_one_line_with_file_and_line():
    def second_pit_mdp():
        return 1 / 0

    e = EXERCISES["3.1"]
    ref = load(e, solution=True)
    fake = types.ModuleType(ref.__name__)
    fake.__dict__.update(ref.__dict__)
    fake.__file__ = __file__
    fake.second_pit_mdp = second_pit_mdp
    result = run_module(e, fake)
    assert result.status == "error"
    assert re.fullmatch(
        r"your code raised ZeroDivisionError: division by zero at "
        r"tests/book/test_exercises\.py:\d+ \(in second_pit_mdp\)",
        result.message,
    )


@pytest.mark.parametrize("isolate", [True, False])
def test_syntax_error_in_a_starter_is_reported_with_its_line(tmp_path, monkeypatch, isolate):
    import book.exercises as ex

    (tmp_path / "ex_broken.py").write_text("x = 1\ndef f(:\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(ex, "_module_name", lambda exercise, solution: "ex_broken")
    monkeypatch.setattr(ex, "_module_file", lambda exercise, solution: tmp_path / "ex_broken.py")
    result = run_check("3.1", isolate=isolate)
    assert result.status == "error"
    assert re.search(r"ex_broken\.py:2: SyntaxError: ", result.message), result.message


def test_a_function_that_returns_nothing_is_told_so():
    msg = _planted("4.1", predict=lambda T, belief, action: None)
    assert msg.startswith("predict(...) for the noisy treasure hunter, step 1 (a = ")
    assert msg.endswith("): your function returned None\nhint: is its return statement missing?")


# ---------------------------------------------------------------- the command line


def test_list_prints_every_exercise(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for e in EXERCISES.values():
        assert f"  {e.id:4} {e.title}\n       {e.path}\n" in out
    for chapter in (2, 3, 4, 5, 6):
        assert f"Chapter {chapter}\n" in out


def test_check_exit_codes_and_messages(capsys):
    assert main(["check", "3.1", "--solution"]) == 0
    assert "exercise 3.1 (A second pit in the treasure hunt): passed\n" in capsys.readouterr().out
    assert main(["check", "3.1"]) == 1
    out = capsys.readouterr().out
    assert (
        "not started yet: fill in the gap marked TODO in book/exercises/ex3_1_second_pit.py" in out
    )
    assert main(["check", "7.7"]) == 1
    assert capsys.readouterr().out.startswith(
        "no exercise '7.7'; the exercises are " + ", ".join(EXERCISES)
    )


# ------------------------------------------- student code in a process of its own (issue 24)

SOLUTION_3_1 = (ROOT / EXERCISES["3.1"].solution_path).read_text()


def _student(tmp_path, monkeypatch, text: str) -> Path:
    """Make ``text`` the file that exercise 3.1's check imports; returns its path."""
    import book.exercises as ex

    path = tmp_path / "student" / "ex3_1_second_pit.py"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    monkeypatch.setattr(ex, "_module_file", lambda exercise, solution: path)
    return path


def test_the_solution_copied_elsewhere_passes_in_its_own_process(tmp_path, monkeypatch):
    _student(tmp_path, monkeypatch, SOLUTION_3_1)
    assert run_check("3.1").passed


def test_an_endless_loop_is_stopped_and_named(tmp_path, monkeypatch):
    """``while True: pass`` hung the check forever."""
    _student(tmp_path, monkeypatch, "while True:\n    pass\n")
    result = run_check("3.1", timeout=1)
    assert result.status == "timed out" and not result.passed
    assert result.message.startswith("the check did not finish within 1 s (the time limit;")


def test_an_endless_loop_inside_a_checked_function_is_stopped(tmp_path, monkeypatch):
    text = SOLUTION_3_1 + "\n\ndef second_pit_mdp():\n    while True:\n        pass\n"
    _student(tmp_path, monkeypatch, text)
    assert run_check("3.1", timeout=2).status == "timed out"


@pytest.mark.parametrize("where", ["import", "check"])
def test_sys_exit_zero_is_not_a_pass(tmp_path, monkeypatch, where):
    """``sys.exit(0)`` gave exit code 0 and no output, which `make exercise` took as a pass."""
    if where == "import":
        text = "import sys\nsys.exit(0)\n"
        line = 2
    else:
        text = SOLUTION_3_1 + "\n\ndef second_pit_mdp():\n    import sys\n    sys.exit(0)\n"
        line = text.count("\n")
    path = _student(tmp_path, monkeypatch, text)
    result = run_check("3.1")
    assert result.status == "exited early" and not result.passed
    assert result.message.startswith(f"your code called sys.exit(0) at {path}:{line} before")


@pytest.mark.parametrize("where", ["import", "check"])
def test_os_exit_zero_is_not_a_pass(tmp_path, monkeypatch, where):
    if where == "import":
        text = "import os\nos._exit(0)\n"
    else:
        text = SOLUTION_3_1 + "\n\ndef second_pit_mdp():\n    import os\n    os._exit(0)\n"
    _student(tmp_path, monkeypatch, text)
    result = run_check("3.1")
    assert result.status == "exited early" and not result.passed
    assert result.message.startswith(
        "the check's process ended with exit code 0 before the check finished (does your code "
        "call sys.exit or os._exit?)"
    )


def test_a_clean_exit_is_needed_after_the_check_too(tmp_path, monkeypatch):
    text = "import atexit, os\natexit.register(lambda: os._exit(3))\n" + SOLUTION_3_1
    _student(tmp_path, monkeypatch, text)
    result = run_check("3.1")
    assert result.status == "exited early"
    assert result.message == "the check finished, but its process then exited with code 3"


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM", "SIGSEGV"])
def test_a_signal_is_named(tmp_path, monkeypatch, sig):
    _student(tmp_path, monkeypatch, f"import os, signal\nos.kill(os.getpid(), signal.{sig})\n")
    result = run_check("3.1")
    assert result.status == "killed" and not result.passed
    assert result.message == f"the check's process was killed by {sig} before it finished"


def test_student_code_runs_in_a_working_directory_of_its_own(tmp_path, monkeypatch):
    """A relative path no longer reaches the repository (the checker's working directory)."""
    here = tmp_path / "repo"
    here.mkdir()
    (here / "victim.txt").write_text("keep me")
    monkeypatch.chdir(here)
    text = "import os\nopen('scratch.txt', 'w').close()\nos.remove('victim.txt')\n" + SOLUTION_3_1
    _student(tmp_path, monkeypatch, text)
    result = run_check("3.1")
    assert result.status == "error" and not result.passed
    assert result.message.startswith("your code raised FileNotFoundError:")
    assert (here / "victim.txt").read_text() == "keep me"
    assert not (here / "scratch.txt").exists()


def test_a_deleted_repository_file_is_named(tmp_path, monkeypatch):
    """A student file that deletes a repository file was "passed"."""
    import book.exercises as ex

    repo = tmp_path / "repo"
    repo.mkdir()
    for name in ("victim.txt", "other.txt"):
        (repo / name).write_text("x")
    monkeypatch.setattr(ex, "_guarded_files", lambda: {p.name for p in repo.iterdir()})
    text = f"import os\nos.remove({str(repo / 'victim.txt')!r})\n" + SOLUTION_3_1
    _student(tmp_path, monkeypatch, text)
    result = run_check("3.1")
    assert result.status == "deleted files" and not result.passed
    assert result.message.startswith(
        "the check ran, but files of the repository are gone afterwards: victim.txt; restore"
    )


def test_the_guarded_files_are_the_projects():
    import book.exercises as ex

    files = ex._guarded_files()
    assert {"README.md", "pyproject.toml", "book/exercises/__init__.py", "pgm/factor.py"} <= files
    assert not any("__pycache__" in f or f.startswith(("runs/", ".venv/")) for f in files)


@pytest.mark.parametrize("bad", ["0", "-1", "abc", "inf", "nan"])
def test_the_timeout_option_is_checked(bad, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["check", "3.1", "--timeout", bad])
    assert exit_info.value.code == 2
    assert "--timeout: must be a positive number of seconds" in capsys.readouterr().err


@pytest.mark.parametrize("bad", [0, -1.0, True, "60", float("nan")])
def test_run_check_names_a_bad_timeout(bad):
    with pytest.raises(ValueError, match="timeout must be a positive number of seconds"):
        run_check("3.1", timeout=bad)
