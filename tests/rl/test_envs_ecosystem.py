"""The grid and box-pushing environments under the ecosystem's own test utilities and wrappers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import parallel_seed_test, state_test
from pettingzoo.utils.conversions import parallel_to_aec

import gibbs_marl  # noqa: F401  (registers the ids)
from rl.envs import BoxPushingEnv


def test_box_pushing_passes_seed_and_state_tests():
    for kwargs in ({}, {"reward": "local", "communication": True}):
        parallel_seed_test(lambda kw=kwargs: BoxPushingEnv(**kw), num_cycles=50)
        state_test(
            parallel_to_aec(BoxPushingEnv(seed=0, **kwargs)), BoxPushingEnv(seed=1, **kwargs)
        )
    env = BoxPushingEnv()
    assert env.action_space("robot_1") is not env.action_space("robot_2")


def test_render_collection_gathers_frames():
    """Gymnasium's RenderCollection gathers the frames (RecordVideo, which needs moviepy, calls
    the same render())."""
    env = gym.wrappers.RenderCollection(
        gym.make("gibbs_marl/TreasureHunt-v0", render_mode="rgb_array")
    )
    env.reset(seed=0)
    for a in (1, 3, 3):
        env.step(a)
    frames = env.render()
    assert len(frames) == 4 and all(f.shape == (128, 128, 3) for f in frames)
    assert all(f.dtype == np.uint8 for f in frames)
    flock = gym.wrappers.RenderCollection(
        gym.make("gibbs_marl/Flocking-v0", n_agents=2, n_obstacles=1, render_mode="rgb_array")
    )
    flock.reset(seed=0)
    flock.step(np.zeros((2, 2), np.float32))
    assert [f.shape for f in flock.render()] == [(600, 600, 3)] * 2


def test_sb3_env_checker_passes():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(gym.make("gibbs_marl/TreasureHunt-v0").unwrapped)
    sb3_checker.check_env(gym.make("gibbs_marl/GridWorld-v0", rows=3, cols=3).unwrapped)
    # advisory warnings only (an [N, 18] observation, a [-3, 3] action box): no error
    with pytest.warns(UserWarning):
        sb3_checker.check_env(gym.make("gibbs_marl/Flocking-v0", n_agents=2).unwrapped)


def test_supersuit_vector_conversion_of_the_flocking_view():
    """supersuit's pettingzoo_env_to_vec_env_v1 / concat_vec_envs_v1, as bench_sb3 trains on them."""
    ss = pytest.importorskip("supersuit")
    from flocking.config import FlockingConfig
    from flocking.pettingzoo_env import FlockingParallelEnv

    cfg = FlockingConfig(n_agents=2, n_obstacles=1, episode_length=3)
    markov = ss.pettingzoo_env_to_vec_env_v1(FlockingParallelEnv(cfg, seed=0))
    vec = ss.concat_vec_envs_v1(markov, 2, num_cpus=0, base_class="stable_baselines3")
    obs = vec.venv.reset(seed=5)[0]  # copies seeded 5 and 6: different arenas
    assert obs.shape == (4, 18) and not np.array_equal(obs[:2], obs[2:])
    ref = FlockingParallelEnv(cfg)
    ref_obs, _ = ref.reset(seed=6)
    assert np.array_equal(obs[2:], np.stack([ref_obs[a] for a in ref.possible_agents]))
    dones = []
    for _ in range(3):
        obs, rew, done, _ = vec.step(np.zeros((4, 2), np.float32))
        dones.append(done.tolist())
    assert dones[-1] == [True] * 4 and dones[0] == [False] * 4 and rew.shape == (4,)
