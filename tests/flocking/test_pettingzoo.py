"""The PettingZoo view passes PettingZoo's own conformance test and mirrors the batched env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test, parallel_seed_test, state_test
from pettingzoo.utils.conversions import parallel_to_aec

from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
from flocking.gym_env import flocking_frame
from flocking.pettingzoo_env import FlockingParallelEnv

CFG = FlockingConfig(n_agents=4, n_obstacles=3, episode_length=30)


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_parallel_api(reward):
    parallel_api_test(FlockingParallelEnv(CFG, reward=reward, seed=0), num_cycles=40)


def test_matches_batched_env():
    pz = FlockingParallelEnv(CFG, seed=3)
    batched = FlockingEnv(CFG, n_envs=1, seed=3)
    obs, _ = pz.reset(seed=9)
    ref, _ = batched.reset(seed=9)
    assert np.array_equal(np.stack([obs[a] for a in pz.possible_agents]), ref[0].numpy())
    rng = np.random.default_rng(0)
    for _ in range(5):
        acts = {a: rng.uniform(-3, 3, 2).astype(np.float32) for a in pz.agents}
        obs, rew, _, _, infos = pz.step(acts)
        ref, r, _, _, info = batched.step(
            torch.tensor(np.stack([acts[a] for a in pz.possible_agents])).unsqueeze(0)
        )
        assert np.array_equal(np.stack([obs[a] for a in pz.possible_agents]), ref[0].numpy())
        assert [rew[a] for a in pz.possible_agents] == pytest.approx(r[0].tolist())
        assert [infos[a]["collided"] for a in pz.possible_agents] == info["collisions"][0].tolist()
    assert pz.state().shape == (4 * 4 + 4,)


def test_step_after_episode_end_raises():
    pz = FlockingParallelEnv(FlockingConfig(n_agents=2, n_obstacles=0, episode_length=1))
    pz.reset(seed=0)
    _, _, _, trunc, _ = pz.step({a: np.zeros(2, np.float32) for a in pz.agents})
    assert all(trunc.values()) and pz.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        pz.step({})


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_parallel_seed_test(reward):
    parallel_seed_test(lambda: FlockingParallelEnv(CFG, reward=reward), num_cycles=40)


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_state_test(reward):
    env = FlockingParallelEnv(CFG, reward=reward, seed=0)
    state_test(parallel_to_aec(env), FlockingParallelEnv(CFG, reward=reward, seed=1))
    assert env.state_space.shape == (4 * 4 + 4,) and env.state_space.contains(env.state())


def test_each_agent_has_its_own_spaces():
    pz = FlockingParallelEnv(CFG, reward="gibbs")
    a, b = pz.possible_agents[:2]
    assert pz.action_space(a) is not pz.action_space(b)
    assert pz.observation_space(a) is not pz.observation_space(b)
    assert pz.action_space(a) == pz.action_space(b) == pz.env.single_action_space
    pz.action_space(a).seed(0)
    pz.action_space(b).seed(1)
    draws_a = [pz.action_space(a).sample() for _ in range(20)]
    pz.action_space(a).seed(0)
    assert [pz.action_space(a).sample() for _ in range(20)] == draws_a  # b's draws did not move a's


def test_rgb_array_frames_are_the_arena():
    pz = FlockingParallelEnv(CFG, seed=0, render_mode="rgb_array")
    assert pz.render() is not None  # before any reset: the spawned-at-zero world
    pz.reset(seed=4)
    w = pz.env.world
    frame = pz.render()
    want = flocking_frame(CFG, w.positions[0], w.obstacles[0], w.target_pos[0])
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, want)
    pz.step({a: np.full(2, 3.0, np.float32) for a in pz.agents})
    assert not np.array_equal(pz.render(), frame)
    assert FlockingParallelEnv(CFG).render() is None
    with pytest.raises(ValueError, match="render_mode"):
        FlockingParallelEnv(CFG, render_mode="ansi")
