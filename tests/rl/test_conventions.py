"""Issue 8's conventions for rl: read-only MDP arrays, no silent NaN, clear errors for bad counts,
seeds and tolerances, numpy scalars accepted, envs that refuse step() before reset(), and one
settings object and one update for Algorithms 1-3."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import rl
from rl import _linalg
from rl.envs import GridWorld, TreasureHuntEnv
from rl.policies import SoftmaxPolicy, ValueFunction
from rl.reinforce_algorithms import Settings, discounted_returns

# -- TabularMDP's arrays are read-only; the solvers take plain arrays -----------------------------


def test_tabular_mdp_arrays_are_read_only():
    mdp = rl.treasure_hunt()
    for name in (
        "next_states",
        "next_probs",
        "next_rewards",
        "initial",
        "terminal",
        "available",
        "expected_rewards",
        "used_probs",
    ):
        arr = getattr(mdp, name)
        with pytest.raises(ValueError, match="read-only"):
            arr[(0,) * arr.ndim] = 1
    for arr in mdp.by_action:
        if arr is not None:
            with pytest.raises(ValueError, match="read-only"):
                arr[(0,) * arr.ndim] = 1


def test_construction_copies_the_caller_arrays():
    T = np.zeros((2, 1, 2))
    T[0, 0, 1] = 1.0
    R = np.zeros((2, 1, 2))
    lam = np.array([1.0, 0.0])
    rl.TabularMDP(T, R, lam, 0.5, terminal=[False, True])
    T[0, 0, 1] = 0.5  # the caller's arrays stay writable
    lam[0] = 0.5


def test_linalg_takes_plain_arrays():
    mdp = rl.treasure_hunt()
    pi = rl.uniform_policy(mdp)
    rows, cols, vals = _linalg.policy_coo(mdp.next_states, mdp.used_probs, mdp.terminal, pi)
    P = np.zeros((4, 4))
    np.add.at(P, (rows, cols), vals)
    assert np.allclose(P, rl.k_step_transition(mdp, pi, 1) * ~mdp.terminal[:, None] * ~mdp.terminal)
    reach = _linalg.reaches_terminal(np.array([False, False, True]), np.array([0]), np.array([2]))
    assert reach.tolist() == [True, False, True]


# -- no silent NaN --------------------------------------------------------------------------------


def test_nan_values_are_refused():
    mdp = rl.treasure_hunt()
    with pytest.raises(ValueError, match="NaN"):
        rl.action_values(mdp, [0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        ValueFunction.tabular(3, [0.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="last_value"):
        discounted_returns([1.0, 2.0], 0.9, last_value=np.nan)
    with pytest.raises(ValueError, match="NaN"):
        discounted_returns([1.0, np.nan], 0.9)


# -- clear errors for bad counts, tolerances, seeds ---------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, 2.5, 0, True])
def test_horizon_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="horizon must be a positive integer"):
        rl.treasure_hunt(horizon=bad)
    with pytest.raises(ValueError, match="horizon must be a positive integer"):
        GridWorld(2, 2, horizon=bad)


def test_finite_horizon_needs_a_horizon():
    mdp = rl.treasure_hunt(horizon=None)
    with pytest.raises(ValueError, match="horizon"):
        rl.finite_horizon_values(mdp, rl.uniform_policy(mdp))
    with pytest.raises(ValueError, match="horizon"):
        rl.finite_horizon_values(mdp, rl.uniform_policy(mdp), horizon=math.nan)
    assert rl.finite_horizon_values(mdp, rl.uniform_policy(mdp), horizon=np.int64(3)).shape == (4,)


@pytest.mark.parametrize("bad", [math.nan, None, math.inf, 0, 1.5])
def test_episode_counts_must_be_positive_integers(bad):
    env = TreasureHuntEnv()
    with pytest.raises(ValueError, match="n_episodes must be a positive integer"):
        rl.reinforce(env, SoftmaxPolicy.tabular(4, 4), n_episodes=bad)
    with pytest.raises(ValueError, match="n_episodes must be a positive integer"):
        rl.reinforce_with_baseline(
            env, SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4), n_episodes=bad
        )


@pytest.mark.parametrize("seed", [1.5, -1, None])
def test_reinforce_seed_must_be_an_integer(seed):
    with pytest.raises(ValueError, match="seed"):
        rl.reinforce(TreasureHuntEnv(), SoftmaxPolicy.tabular(4, 4), n_episodes=1, seed=seed)


def test_tol_nan_is_refused_before_any_sweep():
    mdp = rl.treasure_hunt()
    with pytest.raises(ValueError, match="tol"):
        rl.value_iteration(mdp, tol=math.nan)
    with pytest.raises(ValueError, match="tol"):
        rl.policy_evaluation(mdp, rl.uniform_policy(mdp), method="iterative", tol=math.nan)


def test_value_iteration_checks_gamma_one_first():
    """A state from which nothing reaches a terminal state: refused at once (was 6 s, then a
    RuntimeError), as policy_evaluation refuses an improper policy."""
    T = np.zeros((3, 1, 3))
    T[0, 0, 1] = T[1, 0, 0] = 1.0  # 0 <-> 1 forever; 2 is terminal but unreachable
    R = np.ones((3, 1, 3))
    mdp = rl.TabularMDP(T, R, [1.0, 0.0, 0.0], 1.0, terminal=[False, False, True])
    with pytest.raises(ValueError, match=r"no policy reaches a terminal state"):
        rl.value_iteration(mdp, max_iter=50)
    v, _ = rl.value_iteration(mdp.with_gamma(0.5))
    assert np.allclose(v[:2], 2.0)


# -- numpy scalars accepted -----------------------------------------------------------------------


def test_numpy_scalars_are_accepted():
    env = TreasureHuntEnv()
    h = rl.reinforce(
        env,
        SoftmaxPolicy.tabular(4, 4),
        n_episodes=np.int64(2),
        lr=np.float32(0.05),
        gamma=np.float32(0.9),
        window=np.int64(2),
        seed=np.int64(0),
    )
    assert len(h.episode_returns) == 2
    h = rl.reinforce_with_baseline(
        env,
        SoftmaxPolicy.tabular(4, 4),
        ValueFunction.tabular(4),
        n_episodes=np.int64(2),
        lr_policy=np.float32(0.05),
        lr_value=np.float16(0.1),
    )
    assert len(h.value_losses) == 2
    mdp = rl.treasure_hunt()
    rl.value_iteration(mdp, tol=np.float32(1e-8), max_iter=np.int64(1000))


# -- Gymnasium envs -------------------------------------------------------------------------------


@pytest.mark.parametrize("make", [lambda: GridWorld(3, 3), lambda: TreasureHuntEnv()])
def test_step_before_reset_raises(make):
    env = make()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    env.step(0)


def test_gridworld_is_exported_registered_and_documented():
    assert "GridWorld" in rl.envs.__all__
    assert GridWorld.__init__.__doc__ and "horizon" in GridWorld.__init__.__doc__
    env = gym.make("gibbs_marl/GridWorld-v0", rows=2, cols=3, horizon=5)
    assert env.unwrapped.mdp.n_states == 6 and isinstance(env.unwrapped, GridWorld)
    from pathlib import Path

    readme = (Path(rl.__file__).parent.parent / "README.md").read_text()
    assert "GridWorld" in readme


# -- value iteration's greedy step keeps its tie tolerance (issue 15) -----------------------------


def test_value_iteration_breaks_a_rounding_level_tie_as_policy_iteration_does():
    """Action 0 pays 0.3; action 1 pays 0.2 or 0.4 with probability 1/2 each, whose expected value
    0.5 * 0.2 + 0.5 * 0.4 rounds to 0.30000000000000004: a tie at rounding level (5.6e-17)."""
    T = np.zeros((3, 2, 3))
    T[0, 0, 1] = 1.0
    T[0, 1, 1] = T[0, 1, 2] = 0.5
    R = np.zeros((3, 2, 3))
    R[0, 0, 1] = 0.3
    R[0, 1, 1], R[0, 1, 2] = 0.2, 0.4
    mdp = rl.TabularMDP(T, R, [1.0, 0.0, 0.0], 1.0, terminal=[False, True, True])
    q = rl.action_values(mdp, np.zeros(3))
    assert 0 < q[0, 1] - q[0, 0] < 1e-15  # the rounding-level difference
    _, pi_pi = rl.policy_iteration(mdp)
    _, pi_vi = rl.value_iteration(mdp)
    assert pi_pi[0].argmax() == pi_vi[0].argmax() == 0


# -- one settings object, one update for Algorithms 1-3 --------------------------------------------


def test_settings_validate_once_and_name_the_callers_argument():
    with pytest.raises(ValueError, match="lr must be a positive"):
        Settings.of(
            {"n_episodes": 3, "lr": -1.0, "gamma": 0.9}, iterations="n_episodes", lr_policy="lr"
        )
    s = Settings.of(
        {"n_episodes": np.int64(3), "lr": np.float32(0.5), "gamma": 1},
        iterations="n_episodes",
        lr_policy="lr",
    )
    assert (s.n_iterations, s.lr_policy, s.gamma, s.lr_value) == (3, 0.5, 1.0, None)
    with pytest.raises(ValueError, match="window"):
        Settings(n_iterations=1, lr_policy=0.1, gamma=0.9, window=0)


def test_algorithm_2_equals_algorithm_3_with_one_environment():
    """A single episode is a batch of one: Algorithm 2 and Algorithm 3 with K = 1 (same seed,
    same data) end with the same parameters."""
    a_pol, a_val = SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4)
    b_pol, b_val = SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4)
    kw = dict(lr_policy=0.1, lr_value=0.2, gamma=0.9, seed=3)
    rl.reinforce_with_baseline(TreasureHuntEnv(), a_pol, a_val, n_episodes=1, **kw)
    envs = gym.vector.SyncVectorEnv([TreasureHuntEnv])
    rl.reinforce_batched(envs, b_pol, b_val, n_iterations=1, **kw)
    assert torch.allclose(a_pol.h[0].weight, b_pol.h[0].weight, atol=1e-6)
    assert torch.allclose(a_val.v[0].weight, b_val.v[0].weight, atol=1e-6)
