"""The PettingZoo view passes PettingZoo's own conformance test and mirrors the batched env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test

from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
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
