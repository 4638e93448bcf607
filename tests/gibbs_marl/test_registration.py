"""gym.make / gym.make_vec reach every environment from an interpreter that imports only gymnasium."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import gymnasium as gym
import pytest

import gibbs_marl


def fresh_python(code: str, tmp_path) -> str:
    """Run ``code`` in a new interpreter outside the repository; return its stdout."""
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_gym_make_with_the_module_prefix_needs_no_import(tmp_path):
    out = fresh_python(
        """
        import sys
        import gymnasium as gym
        assert not {"rl", "flocking", "gibbs_marl"} & set(sys.modules)
        env = gym.make("gibbs_marl:gibbs_marl/TreasureHunt-v0", render_mode="rgb_array")
        obs, _ = env.reset(seed=0)
        print(type(env.unwrapped).__name__, obs, env.render().shape)
        env = gym.make("gibbs_marl/GridWorld-v0", rows=3, cols=3)  # registered by now
        print(type(env.unwrapped).__name__, env.unwrapped.mdp.n_states)
        """,
        tmp_path,
    )
    assert out.split("\n")[:2] == ["TreasureHuntEnv 0 (128, 128, 3)", "GridWorld 9"]


def test_importing_gibbs_marl_is_light(tmp_path):
    """The registration imports no torch: `gym.make` loads each env's module when it is made."""
    out = fresh_python(
        "import sys, gibbs_marl; print(sorted({'torch', 'rl', 'flocking'} & set(sys.modules)))",
        tmp_path,
    )
    assert out.strip() == "[]"


def test_without_the_prefix_or_an_import_gymnasium_says_namespace_not_found(tmp_path):
    """Gymnasium >= 1.0 has no plugin entry points: this is why ids take the module prefix."""
    out = fresh_python(
        """
        import gymnasium as gym
        try:
            gym.make("gibbs_marl/TreasureHunt-v0")
        except gym.error.NamespaceNotFound:
            print("NamespaceNotFound")
        """,
        tmp_path,
    )
    assert out.strip() == "NamespaceNotFound"


@pytest.mark.parametrize("env_id", sorted(gibbs_marl.ENV_IDS))
def test_every_id_is_registered(env_id):
    spec = gym.spec(env_id)
    assert spec.entry_point == gibbs_marl.ENV_IDS[env_id]["entry_point"]
    gibbs_marl.register_envs()  # idempotent: no re-registration warning, same spec
    assert gym.spec(env_id) is spec


def test_readme_three_ways_in_runs(tmp_path):
    """The README's "Three ways in" example, run as written in a fresh interpreter."""
    from pathlib import Path

    readme = (Path(__file__).parents[2] / "README.md").read_text()
    section = readme.split("## Three ways in", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    code += "\nprint(obs.shape, hunt.reset(seed=0)[0], envs.num_envs, sorted(observations)[0])\n"
    out = fresh_python(code, tmp_path)
    assert out.strip() == "torch.Size([1024, 10, 18]) 0 1024 agent_0"
