"""Mutation testing of the mathematics (issue 15): ``make mutate`` or ``make mutate MODULE=pgm/graph.py``.

The tool is mutmut 3 (``pip install -e '.[mutate]'``). It never edits the working tree: it copies
the packages to ``mutants/`` and compiles every mutant of a function into the copy behind a
trampoline, so one warm pytest process is forked per mutant (no interpreter start-up, numpy and
torch already imported) and each mutant runs only the tests that were seen calling its function.
The common settings are ``[tool.mutmut]`` in pyproject.toml; ``only_mutate`` there lists the
modules of the campaign, and ``TESTS`` below gives each one the test files whose tests may kill its
mutants.

Each module runs in its own snapshot, ``runs/mutate/<module>/`` (a copy of the packages and tests
and a pyproject.toml whose ``[tool.mutmut]`` names that module and its tests), so a campaign
neither sees edits made while it runs nor writes into the checkout, and per-module results stay
apart. Hypothesis runs its derandomised CI profile, so a verdict does not depend on the draw. The
report, ``runs/mutate/report.md``, gives the kill rate per module and per package and the diff of
every surviving mutant; ``tests/MUTATION.md`` records the triage (killed by a new test, or
equivalent, with the reason).

Not part of ``make test`` or CI: a campaign takes far longer than the suite.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "runs" / "mutate"
PACKAGES = ("pgm", "rl", "flocking", "book")

# Module -> the test files that exercise it. mutmut narrows further, per mutated function, to the
# tests that called it; these lists bound the stats run and keep a module's campaign affordable.
_PGM_CORE = ("tests/pgm/test_factor.py", "tests/pgm/test_gibbs.py", "tests/pgm/test_conventions.py")
TESTS: dict[str, tuple[str, ...]] = {
    # pgm: factor algebra, Gibbs distributions, separation, Hammersley-Clifford, inference
    "pgm/factor.py": (*_PGM_CORE, "tests/pgm/test_state_names.py"),
    "pgm/gibbs.py": (*_PGM_CORE, "tests/pgm/test_state_names.py"),
    "pgm/graph.py": ("tests/pgm/test_graph.py",),
    "pgm/hammersley_clifford.py": ("tests/pgm/test_theorems.py",),
    "pgm/inference/elimination.py": (
        "tests/pgm/test_elimination.py",
        "tests/pgm/test_max_product.py",
        "tests/pgm/test_random_models.py",
    ),
    "pgm/inference/belief_propagation.py": (
        "tests/pgm/test_belief_propagation.py",
        "tests/pgm/test_random_models.py",
    ),
    "pgm/inference/gibbs_sampling.py": (
        "tests/pgm/test_gibbs_sampling.py",
        "tests/pgm/test_random_models.py",
    ),
    "pgm/inference/mean_field.py": (
        "tests/pgm/test_mean_field.py",
        "tests/pgm/test_random_models.py",
    ),
    # rl: Bellman, dynamic programming, the policy gradient, REINFORCE, policies, PPO
    "rl/bellman.py": ("tests/rl/test_rl_bellman.py", "tests/rl/test_rl_dynamic_programming.py"),
    "rl/dynamic_programming.py": ("tests/rl/test_rl_dynamic_programming.py",),
    "rl/policy_gradient.py": ("tests/rl/test_rl_policy_gradient.py",),
    "rl/reinforce_algorithms.py": ("tests/rl/test_reinforce.py", "tests/rl/test_conventions.py"),
    "rl/policies.py": ("tests/rl/test_policies.py", "tests/rl/test_reinforce.py"),
    "rl/tabular_policies.py": ("tests/rl/test_rl_policy_gradient.py",),
    "rl/ppo.py": ("tests/rl/test_ppo.py", "tests/rl/test_ppo_box_pushing.py"),
    # flocking: the world and its contact solver, sensors, energies, rewards, metrics
    # (on CPU the kernels of flocking/kernels.py run by default; test_kernels.py compares them
    # with the torch code of these modules, which is what a mutant of that code changes)
    "flocking/world.py": (
        "tests/flocking/test_world.py",
        "tests/flocking/test_fused.py",
        "tests/flocking/test_kernels.py",
    ),
    "flocking/sensors.py": ("tests/flocking/test_sensors.py", "tests/flocking/test_kernels.py"),
    "flocking/energies.py": (
        "tests/flocking/test_energies.py",
        "tests/flocking/test_rewards.py",
        "tests/flocking/test_kernels.py",
    ),
    "flocking/rewards.py": ("tests/flocking/test_rewards.py", "tests/flocking/test_kernels.py"),
    "flocking/metrics.py": ("tests/flocking/test_metrics.py",),
}

# mutmut's exit statuses that count as killed; "no tests" (no selected test calls the function)
# and "survived" are the gaps, "timeout" counts as killed (the mutant broke termination).
KILLED = ("killed", "timeout", "segfault")


# Tests left out of a module's campaign: a learning run checks that training works, not the
# arithmetic, and every mutant of a function it calls would run it (13 s alone, minutes under
# load) unless a faster test killed the mutant first; the loop-oracle tests pin that arithmetic.
DESELECT: dict[str, tuple[str, ...]] = {
    "rl/ppo.py": ("tests/rl/test_ppo.py::test_cartpole_learns_within_budget",),
}


def pinned_tests(module: str) -> str:
    """The file of tests written to kill ``module``'s survivors: ``tests/<pkg>/test_pinned_<name>.py``."""
    package, *_, name = module.removesuffix(".py").split("/")
    return f"tests/{package}/test_pinned_{name}.py"


def test_files(module: str, pinned: bool = True) -> tuple[str, ...]:
    """``module``'s test subset: its ``TESTS`` entry and (unless ``pinned`` is false, for a
    "before" run) its pinned tests, where they exist."""
    path = pinned_tests(module)
    return (*TESTS[module], path) if pinned and (ROOT / path).is_file() else TESTS[module]


def campaign_modules() -> list[str]:
    """The modules of the campaign: ``[tool.mutmut] only_mutate`` in pyproject.toml."""
    return list(_mutmut_config()["only_mutate"])


def _mutmut_config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]


def _toml(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def _snapshot(module: str, pinned: bool = True) -> Path:
    """A fresh copy of the packages and tests with a pyproject.toml naming ``module``'s campaign."""
    work = OUT / module.removesuffix(".py").replace("/", ".")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    for name in (*PACKAGES, "tests"):
        shutil.copytree(ROOT / name, work / name, ignore=ignore)
    for name in _mutmut_config().get("also_copy", []):  # root files some tests read
        shutil.copy2(ROOT / name, work / name)
    text = (ROOT / "pyproject.toml").read_text()
    text = re.sub(r"(?ms)^\[tool\.mutmut\]\n.*?(?=^\[|\Z)", "", text)
    settings = dict(_mutmut_config())
    settings["only_mutate"] = [module]
    settings["pytest_add_cli_args_test_selection"] = list(test_files(module, pinned))
    for test in DESELECT.get(module, ()):
        settings["pytest_add_cli_args"] = [
            *settings.get("pytest_add_cli_args", []),
            "--deselect",
            test,
        ]
    section = "\n".join(f"{k} = {_toml(v)}" for k, v in settings.items())
    (work / "pyproject.toml").write_text(f"{text.rstrip()}\n\n[tool.mutmut]\n{section}\n")
    return work


def _mutmut(work: Path, *args: str, log: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, CI="true", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "mutmut", *args]
    if log is None:
        return subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    with log.open("w") as f:
        return subprocess.run(cmd, cwd=work, env=env, stdout=f, stderr=subprocess.STDOUT, text=True)


# One process for every diff (``mutmut show`` starts an interpreter per mutant: minutes for a
# module with many survivors on a loaded machine); the same text as ``mutmut show``.
_SHOW = """
import json, sys
from mutmut.__main__ import find_mutant
from mutmut.mutation.diff_apply import get_diff_for_mutant
out = {}
for name, status in json.load(sys.stdin).items():
    diff = get_diff_for_mutant(name, path=find_mutant(name).path)
    out[name] = f"# {name}: {status}\\n{diff}"
json.dump(out, sys.stdout)
"""


def _diffs(work: Path, gaps: dict[str, str]) -> dict[str, str]:
    """``mutmut show``'s diff of each mutant in ``gaps`` (name -> status)."""
    if not gaps:
        return {}
    proc = subprocess.run(
        [sys.executable, "-c", _SHOW],
        cwd=work,
        input=json.dumps(gaps),
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout)


def run_module(module: str, jobs: int, pinned: bool = True) -> dict:
    """Mutate ``module``, run each mutant against its tests; counts, survivors and their diffs."""
    work = _snapshot(module, pinned)
    start = time.monotonic()
    proc = _mutmut(work, "run", "--max-children", str(jobs), log=work / "mutmut.log")
    elapsed = time.monotonic() - start
    if proc.returncode != 0:
        tail = (work / "mutmut.log").read_text()[-3000:]
        raise RuntimeError(f"mutmut run failed on {module} (see {work}/mutmut.log):\n{tail}")
    statuses: dict[str, str] = {}
    for line in _mutmut(work, "results", "--all", "true").stdout.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep:
            statuses[name] = status
    gaps = {n: s for n, s in statuses.items() if s not in KILLED}
    diffs = _diffs(work, gaps)
    killed = sum(s in KILLED for s in statuses.values())
    return {
        "module": module,
        "total": len(statuses),
        "killed": killed,
        "seconds": round(elapsed),
        "gaps": gaps,
        "diffs": diffs,
    }


def _rate(killed: int, total: int) -> str:
    return f"{100 * killed / total:.1f} %" if total else "n/a"


def write_report(results: list[dict], path: Path) -> str:
    lines = [
        "# Mutation campaign",
        "",
        "| module | mutants | killed | score | time |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        score = _rate(r["killed"], r["total"])
        lines.append(
            f"| {r['module']} | {r['total']} | {r['killed']} | {score} | {r['seconds']} s |"
        )
    for package in PACKAGES:
        rs = [r for r in results if r["module"].startswith(package + "/")]
        if rs:
            k, t = sum(r["killed"] for r in rs), sum(r["total"] for r in rs)
            lines.append(f"| **{package}/** | {t} | {k} | {_rate(k, t)} | |")
    for r in results:
        if r["gaps"]:
            lines += ["", f"## {r['module']}: {len(r['gaps'])} not killed", ""]
            for name, status in r["gaps"].items():
                lines += [f"### {name} ({status})", "", "```diff", r["diffs"][name], "```", ""]
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "modules", nargs="*", help="e.g. pgm/graph.py (default: the whole campaign)"
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 2, help="mutants at once")
    parser.add_argument(
        "--without-pinned",
        action="store_true",
        help="leave out tests/<pkg>/test_pinned_<module>.py (the 'before' rate of tests/MUTATION.md)",
    )
    args = parser.parse_args(argv)
    modules = args.modules or campaign_modules()
    unknown = [m for m in modules if m not in TESTS]
    if unknown:
        parser.error(f"no test subset for {unknown}; known: {sorted(TESTS)}")
    OUT.mkdir(parents=True, exist_ok=True)
    results = []
    for module in modules:
        pinned = not args.without_pinned
        print(f"=== {module}: {', '.join(test_files(module, pinned))}", flush=True)
        r = run_module(module, args.jobs, pinned)
        results.append(r)
        print(
            f"    {r['killed']}/{r['total']} killed ({_rate(r['killed'], r['total'])}) in "
            f"{r['seconds']} s; not killed: {', '.join(r['gaps']) or 'none'}",
            flush=True,
        )
    name = (
        "report.md"
        if not args.modules
        else "report-" + "+".join(m.removesuffix(".py").replace("/", ".") for m in modules) + ".md"
    )
    print(write_report(results, OUT / name))
    print(f"report: {OUT / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
