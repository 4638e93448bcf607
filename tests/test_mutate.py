"""The mutation campaign's configuration covers the math modules issue 15 lists (tests/mutate.py).

Runs nothing of the campaign itself (that is ``make mutate``): only checks that pyproject.toml's
``[tool.mutmut]`` and ``tests/mutate.py``'s test subsets agree and name files that exist.
"""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("mutate_campaign", ROOT / "tests" / "mutate.py")
mutate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mutate)

# Issue 15: factor algebra, elimination, BP, Gibbs sampling, mean field, separation,
# Hammersley-Clifford; Bellman, dynamic programming, the policy gradient, REINFORCE, policies, PPO;
# the world (its contact solver), sensors, energies, rewards, metrics.
REQUIRED = {
    "pgm/factor.py",
    "pgm/inference/elimination.py",
    "pgm/inference/belief_propagation.py",
    "pgm/inference/gibbs_sampling.py",
    "pgm/inference/mean_field.py",
    "pgm/graph.py",
    "pgm/hammersley_clifford.py",
    "rl/bellman.py",
    "rl/dynamic_programming.py",
    "rl/policy_gradient.py",
    "rl/reinforce_algorithms.py",
    "rl/policies.py",
    "rl/ppo.py",
    "flocking/world.py",
    "flocking/sensors.py",
    "flocking/energies.py",
    "flocking/rewards.py",
    "flocking/metrics.py",
}


def test_campaign_covers_the_math_modules():
    modules = mutate.campaign_modules()
    assert len(modules) == len(set(modules))
    assert REQUIRED <= set(modules)
    assert set(modules) == set(mutate.TESTS), "every campaign module needs a test subset and back"


def test_modules_and_test_subsets_exist():
    for module, tests in mutate.TESTS.items():
        assert (ROOT / module).is_file(), module
        assert tests, module
        for t in tests:
            assert (ROOT / t).is_file() and Path(t).name.startswith("test_"), (module, t)
        assert module.split("/")[0] in mutate.PACKAGES


def test_the_campaign_is_not_part_of_the_suite():
    # pytest never collects the driver as tests (its name does not match test_*.py) and CI runs
    # no `make mutate`.
    assert not Path(mutate.__file__).name.startswith("test_")
    ci = ROOT / ".ci" / "run"
    if ci.exists():
        assert "mutate" not in ci.read_text()


def test_every_pinned_test_file_belongs_to_a_campaign_module_and_joins_its_subset():
    pinned = {mutate.pinned_tests(m): m for m in mutate.campaign_modules()}
    for path in sorted(ROOT.glob("tests/*/test_pinned_*.py")):
        name = str(path.relative_to(ROOT))
        assert name in pinned, f"{name} matches no module of the campaign"
        assert name in mutate.test_files(pinned[name])
        assert mutate.test_files(pinned[name], pinned=False) == mutate.TESTS[pinned[name]]
    assert (
        mutate.pinned_tests("pgm/inference/mean_field.py") == "tests/pgm/test_pinned_mean_field.py"
    )


def test_root_files_the_tests_read_travel_with_each_snapshot():
    # tests/rl/test_conventions.py reads README.md: mutmut copies it into mutants/ (also_copy)
    # and the snapshot must hold it too
    also = mutate._mutmut_config()["also_copy"]
    assert "README.md" in also and all((ROOT / name).is_file() for name in also)
