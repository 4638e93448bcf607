"""The grid and box-pushing environments under the ecosystem's own test utilities and wrappers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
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
