"""gibbs_marl/Flocking-v0: the single-arena Gymnasium view, the vector entry point, and frames."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import gibbs_marl.raster as raster
from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
from flocking.gym_env import (
    BACKGROUND,
    FlockingGymEnv,
    FlockingVectorEnv,
    flocking_frame,
    make_config,
)
from flocking.render import COLLIDED_COLOUR, OBSTACLE_COLOUR, ROBOT_COLOUR, TARGET_COLOUR

CFG = FlockingConfig(n_agents=4, n_obstacles=3, episode_length=6)


def pixel(frame, x, y, ppm=40.0, L=7.5):
    """The colour of the pixel holding world point (x, y)."""
    return tuple(int(v) for v in frame[int((L - y) * ppm), int((x + L) * ppm)])


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_check_env_passes_in_every_render_mode(reward):
    env = gym.make("gibbs_marl/Flocking-v0", config=CFG, reward=reward, render_mode="rgb_array")
    check_env(env.unwrapped)  # with a spec it re-makes the env in "rgb_array" and "human" too


def test_gym_make_takes_config_fields_and_names_unknown_ones():
    env = gym.make("gibbs_marl/Flocking-v0", n_agents=3, n_obstacles=0, episode_length=7)
    assert env.unwrapped.config == FlockingConfig(n_agents=3, n_obstacles=0, episode_length=7)
    assert env.observation_space.shape == (3, 18) and env.action_space.shape == (3, 2)
    gibbs = gym.make("gibbs_marl/Flocking-v0", config={"n_agents": 2}, reward="gibbs").unwrapped
    assert gibbs.action_space == gym.spaces.MultiDiscrete([38, 38])
    K = FlockingConfig().max_neighbours
    assert gibbs.observation_space["neighbours"].shape == (2, K, 4)
    with pytest.raises(TypeError, match=r"unknown arguments \['n_robots'\]"):
        make_config(n_robots=3)
    with pytest.raises(TypeError, match="FlockingConfig or a dict"):
        make_config([1])


def test_single_view_is_one_arena_of_flocking_env():
    env = FlockingGymEnv(CFG)
    ref = FlockingEnv(CFG, n_envs=1)
    obs, _ = env.reset(seed=5)
    r_obs, _ = ref.reset(seed=5)
    assert obs.dtype == np.float32 and np.array_equal(obs, r_obs[0].numpy())
    rng = np.random.default_rng(0)
    for t in range(CFG.episode_length):
        a = rng.uniform(-3, 3, (4, 2)).astype(np.float32)
        obs, rew, term, trunc, info = env.step(a)
        r_obs, r_rew, _, r_trunc, r_info = ref.step(torch.from_numpy(a).unsqueeze(0))
        last = t == CFG.episode_length - 1
        want = r_info["final_observations"] if last else r_obs
        assert np.array_equal(obs, want[0].numpy())
        assert np.array_equal(info["rewards"], r_rew[0].numpy())
        assert rew == pytest.approx(float(r_rew[0].mean()))
        assert (term, trunc) == (False, last) == (False, bool(r_trunc[0]))
        assert info["collisions"].tolist() == r_info["collisions"][0].tolist()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(a)
    with pytest.raises(ValueError, match=r"shape \(4, 2\)"):
        env.reset()
        env.step(np.zeros(8, np.float32))


def test_vector_entry_point_is_the_batched_env_with_identical_rollouts():
    envs = gym.make_vec(
        "gibbs_marl/Flocking-v0",
        num_envs=8,
        vectorization_mode="vector_entry_point",
        config=CFG,
        reward="gibbs",
    )
    assert isinstance(envs, FlockingVectorEnv) and isinstance(envs, FlockingEnv)
    assert envs.unwrapped is envs and envs.spec.id == "gibbs_marl/Flocking-v0"
    assert envs.num_envs == 8 and envs.single_action_space == gym.spaces.Discrete(38)
    assert envs.single_observation_space["ego"].shape == (8,)  # one robot's, not one arena's
    ref = FlockingEnv(CFG, n_envs=8, reward="gibbs")
    obs, _ = envs.reset(seed=3)
    r_obs, _ = ref.reset(seed=3)
    g = torch.Generator().manual_seed(0)
    for _ in range(2 * CFG.episode_length + 1):  # through two autoresets
        assert all(torch.equal(obs[k], r_obs[k]) for k in obs)
        a = torch.randint(0, 38, (8, 4), generator=g)
        obs, rew, term, trunc, info = envs.step(a)
        r_obs, r_rew, r_term, r_trunc, _ = ref.step(a)
        assert torch.equal(rew, r_rew) and torch.equal(trunc, r_trunc)


def test_frame_puts_each_body_where_it_is():
    cfg = FlockingConfig(n_agents=2, n_obstacles=1)
    positions = np.array([[0.0, 0.0], [-7.0, 7.0]])
    frame = flocking_frame(cfg, positions, [[3.0, -2.0]], [5.0, 5.0], collided=[False, True])
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert pixel(frame, 0.0, 0.0) == ROBOT_COLOUR
    assert pixel(frame, -7.0, 7.0) == COLLIDED_COLOUR
    assert pixel(frame, 3.0, -2.0) == OBSTACLE_COLOUR
    assert pixel(frame, 3.08, -2.0) == OBSTACLE_COLOUR  # inside the 0.1 m radius
    assert pixel(frame, 3.13, -2.0) == BACKGROUND
    assert pixel(frame, 5.0, 5.0) == TARGET_COLOUR
    assert pixel(frame, 0.0, 0.1) == BACKGROUND  # a robot is 0.05 m across
    assert tuple(frame[0, 300]) == tuple(frame[300, 599]) == (150, 150, 150)  # the walls
    big = flocking_frame(cfg, positions, [[3.0, -2.0]], [5.0, 5.0], pixels_per_metre=100)
    assert big.shape == (1500, 1500, 3) and pixel(big, -7.0, 7.0, ppm=100) == ROBOT_COLOUR
    with pytest.raises(ValueError, match="pixels_per_metre"):
        flocking_frame(cfg, positions, [[3.0, -2.0]], [5.0, 5.0], pixels_per_metre=0)


def test_rendered_frames_follow_the_world():
    env = gym.make("gibbs_marl/Flocking-v0", config=CFG, render_mode="rgb_array")
    env.reset(seed=0)
    w = env.unwrapped.env.world
    first = env.render()
    x, y = w.positions[0, 0].tolist()
    assert pixel(first, x, y) == ROBOT_COLOUR
    for _ in range(3):
        env.step(np.full((4, 2), 3.0, np.float32))
    second = env.render()
    assert not np.array_equal(first, second)
    x2, y2 = w.positions[0, 0].tolist()
    assert pixel(second, x2, y2) == ROBOT_COLOUR and pixel(second, x, y) != ROBOT_COLOUR
    vec = FlockingVectorEnv(2, CFG, render_mode="rgb_array")
    vec.reset(seed=0)
    p = vec.world.positions[0, 1].tolist()
    assert pixel(vec.render(), *p) == ROBOT_COLOUR
    with pytest.raises(ValueError, match="render_mode"):
        FlockingGymEnv(CFG, render_mode="ansi")


@pytest.mark.parametrize(
    "make",
    [
        lambda: FlockingGymEnv(CFG, render_mode="human"),
        lambda: FlockingVectorEnv(2, CFG, render_mode="human"),
    ],
)
def test_human_mode_streams_each_reset_and_step(make, monkeypatch):
    shown = []
    monkeypatch.setattr(raster.HumanStream, "show", lambda self, f, t: shown.append((f, t)))
    env = make()
    env.reset(seed=0)
    a = np.zeros((4, 2), np.float32)
    env.step(a if isinstance(env, FlockingGymEnv) else np.zeros((2, 4, 2), np.float32))
    assert env.render() is None
    assert [t for _, t in shown] == [0, 1, 1] and shown[0][0].shape == (600, 600, 3)
    env.close()
