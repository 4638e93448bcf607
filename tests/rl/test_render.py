"""rgb_array and human rendering of the grid worlds, the treasure hunt and box pushing."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import gibbs_marl.raster as raster
from rl.envs import BoxPushingEnv, GridWorld, TreasureHuntEnv
from rl.envs.box_pushing import ROBOT_2
from rl.envs.gridworld import AGENT, FLOOR, GOAL, PIT, WALL, cell_pixels


def colour_at(frame, r, c, k):
    """The colour at the centre of cell (r, c) of a frame of k-pixel cells."""
    return tuple(int(v) for v in frame[r * k + k // 2, c * k + k // 2])


def test_cell_pixels_rule():
    assert [cell_pixels(2, 2), cell_pixels(5, 5), cell_pixels(4, 100), cell_pixels(300, 300)] == [
        64,
        64,
        5,
        4,
    ]


def test_gridworld_frame_draws_cells_and_agent():
    env = GridWorld(
        4, 5, start=(2, 0), pits=[(1, 1)], walls=[(0, 3)], goals=[(3, 4)], render_mode="rgb_array"
    )
    env.reset(seed=0)
    frame = env.render()
    k = cell_pixels(4, 5)
    assert frame.shape == (4 * k, 5 * k, 3) and frame.dtype == np.uint8
    assert colour_at(frame, 2, 0, k) == AGENT
    assert colour_at(frame, 1, 1, k) == PIT
    assert colour_at(frame, 0, 3, k) == WALL
    assert colour_at(frame, 3, 4, k) == GOAL
    assert colour_at(frame, 0, 0, k) == FLOOR
    # the agent is a disc: its cell's corner is floor
    assert tuple(int(v) for v in frame[2 * k + 3, 3]) == FLOOR
    assert int((frame == np.array(AGENT, np.uint8)).all(-1).sum()) > 0.3 * k * k


def test_frames_follow_the_state():
    env = GridWorld(3, 3, slip=0.0, render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    env.step(3)  # right, no slip: (0, 0) -> (0, 1)
    after = env.render()
    k = cell_pixels(3, 3)
    assert not np.array_equal(before, after)
    assert colour_at(after, 0, 1, k) == AGENT and colour_at(after, 0, 0, k) == FLOOR
    assert np.array_equal(env.frame(), after)  # the same drawing whatever the mode


def test_treasure_hunt_frame():
    env = gym.make("gibbs_marl/TreasureHunt-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    assert colour_at(frame, 0, 0, 64) == AGENT  # the hunter starts at (1,1)
    assert colour_at(frame, 0, 1, 64) == PIT and colour_at(frame, 1, 1, 64) == GOAL
    assert TreasureHuntEnv(render_mode="ansi").render() == "HP\n.D\n"


@pytest.mark.parametrize("mode", ["rgb_array", "human", "ansi", None])
def test_check_env_in_every_mode(mode):
    """Made through gym.make, check_env also re-makes the env in each declared render mode."""
    check_env(gym.make("gibbs_marl/TreasureHunt-v0", render_mode=mode).unwrapped)
    kwargs = dict(rows=3, cols=4, pits=[(1, 1)], horizon=20, render_mode=mode)
    check_env(gym.make("gibbs_marl/GridWorld-v0", **kwargs).unwrapped)


def test_gym_make_takes_rgb_array_as_sb3_asks():
    """SB3's make_vec_env passes render_mode="rgb_array" to gym.make first."""
    env = gym.make("gibbs_marl/GridWorld-v0", rows=2, cols=3, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (128, 192, 3)
    with pytest.raises(ValueError, match=r"render_mode must be None or one of \['ansi'"):
        GridWorld(2, 2, render_mode="video")


def test_box_pushing_frame():
    env = BoxPushingEnv(render_mode="rgb_array")
    env.reset(seed=3)  # robots (2, 2) and (5, 1), small box (3, 1), big box (3, 4)-(3, 5), G (5, 3)
    frame = env.render()
    k = cell_pixels(5, 5)
    assert frame.shape == (5 * k, 5 * k, 3) and frame.dtype == np.uint8

    def at(x, y):  # cell (x, y), 1-based column and row
        return colour_at(frame, y - 1, x - 1, k)

    from rl.envs.box_pushing import BIG_BOX, GOAL_CELL, SMALL_BOX

    assert at(2, 2) == AGENT and at(5, 1) == ROBOT_2
    assert at(3, 1) == SMALL_BOX and at(3, 4) == at(3, 5) == BIG_BOX and at(5, 3) == GOAL_CELL
    assert at(1, 1) == FLOOR
    env.step({"robot_1": 1, "robot_2": 1})  # both down
    after = env.render()
    assert not np.array_equal(frame, after)
    assert colour_at(after, 2, 1, k) == AGENT and colour_at(after, 1, 1, k) == FLOOR


def test_box_pushing_robots_sharing_a_cell_both_show():
    env = BoxPushingEnv(render_mode="rgb_array")
    env.reset(seed=3)
    env.robots = np.array([[2, 2], [2, 2]])
    frame = env.render()
    k = cell_pixels(5, 5)
    cell = frame[k : 2 * k, k : 2 * k]
    for colour in (AGENT, ROBOT_2):
        assert (cell == np.array(colour, np.uint8)).all(-1).any()


def test_box_pushing_api_with_rgb_array():
    parallel_api_test(BoxPushingEnv(render_mode="rgb_array", seed=0), num_cycles=20)


@pytest.mark.parametrize(
    "make",
    [
        lambda: TreasureHuntEnv(render_mode="human"),
        lambda: GridWorld(3, 3, render_mode="human"),
        lambda: BoxPushingEnv(render_mode="human"),
    ],
)
def test_human_mode_streams_each_reset_and_step(make, monkeypatch):
    shown = []
    monkeypatch.setattr(raster, "spawn_viewer", lambda rec: None)
    monkeypatch.setattr(raster.HumanStream, "show", lambda self, f, t: shown.append((f, t)))
    env = make()
    if isinstance(env, BoxPushingEnv):
        env.reset(seed=0)
        env.step({a: 0 for a in env.agents})
    else:
        env.reset(seed=0)
        env.step(1)
    assert env.render() is None
    assert [t for _, t in shown] == [0, 1, 1]
    assert np.array_equal(shown[-1][0], env.frame()) and shown[0][0].dtype == np.uint8
    env.close()


def test_sb3_make_vec_env_builds_without_arguments():
    sb3 = pytest.importorskip("stable_baselines3.common.env_util")
    vec = sb3.make_vec_env("gibbs_marl/TreasureHunt-v0", n_envs=2)
    assert vec.reset().shape == (2,)
    assert vec.render_mode == "rgb_array"
    vec.close()
