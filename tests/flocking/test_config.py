"""FlockingConfig: the report's values, and refusal of every scenario the simulator cannot run."""

from __future__ import annotations

import math

import pytest

from flocking.config import FlockingConfig, _oler_bound


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_agents": 0}, "n_agents"),
        ({"delta_c": -0.4}, "delta_c must be > 0"),
        ({"drag": 1.0}, "drag"),
        ({"agent_spawn_x": (-8.0, -4.5)}, "leaves the arena"),
        ({"agent_spawn_x": (-4.5, -7.5)}, "low < high"),
        ({"gibbs_magnitudes": ()}, "gibbs_magnitudes"),
        ({"substeps": 0}, "substeps"),
        ({"interaction_range": 0.05}, "interaction_range"),
        ({"overlap_tolerance": 0.0}, "overlap_tolerance"),
        ({"overlap_tolerance": float("nan")}, "overlap_tolerance"),
        ({"overlap_tolerance": 0.05}, "overlap_tolerance=0.05 must be below agent_radius"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlockingConfig(**kwargs)


def test_config_report_values():
    cfg = FlockingConfig()
    assert (cfg.arena_half_size, cfg.episode_length, cfg.lidar_rays, cfg.lidar_range) == (
        7.5,
        500,
        12,
        0.2,
    )
    assert (cfg.delta_p, cfg.delta_d, cfg.desired_distance) == (1.0, 2.0, 0.1)
    assert cfg.simple_observation_dim == 18
    assert math.isclose(cfg.terminal_speed(0.2), 0.08)


# ---------------------------------------------------------------- scenarios that cannot be simulated
@pytest.mark.parametrize(
    "kwargs, match",
    [
        # a body larger than the arena
        ({"agent_radius": 8.0, "interaction_range": 20.0}, "agent_radius=8.0 does not fit"),
        ({"obstacle_radius": 7.5}, "obstacle_radius=7.5 does not fit"),
        # spawn boxes inside the arena but too close to a wall for any centre
        ({"agent_spawn_x": (7.46, 7.5)}, "robots' spawn box .* has no room"),
        ({"obstacle_spawn_y": (-7.5, -7.45)}, "obstacles' spawn box .* has no room"),
        # spawn boxes that cannot hold their bodies
        (
            {"n_agents": 200, "agent_spawn_x": (-7.5, -7.3), "agent_spawn_y": (-0.2, 0.2)},
            "cannot hold 200 robots .* at most 7 fit",
        ),
        ({"n_obstacles": 3000}, "cannot hold 3000 obstacles"),
    ],
)
def test_config_refuses_unsimulable_scenarios(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlockingConfig(**kwargs)


def test_an_empty_kind_needs_no_room():
    cfg = FlockingConfig(n_obstacles=0, obstacle_spawn_x=(7.46, 7.5))
    assert cfg.n_obstacles == 0


def test_oler_bound_against_hand_counts():
    d = 1.0
    assert _oler_bound(0.0, 0.0, d) == 1  # a point holds one centre
    assert _oler_bound(3.0, 0.0, d) == 4  # a segment of length 3 holds 4 (0, 1, 2, 3)
    # a 1 x 1 square holds its 4 corners, and its area adds 2/sqrt(3): the bound is 4
    assert _oler_bound(1.0, 1.0, d) == 4
    # never below a square grid's count, (W/d + 1)(H/d + 1)
    for w, h in [(2.0, 3.0), (10.0, 1.0), (7.0, 7.0)]:
        assert _oler_bound(w, h, d) >= (w + 1) * (h + 1)


# ---------------------------------------------------------------- time step and substeps
def test_top_speed_is_the_terminal_speed_of_the_largest_action():
    cfg = FlockingConfig()
    assert math.isclose(cfg.top_acceleration(), 3.0 * math.sqrt(2.0))
    assert math.isclose(cfg.top_speed(), 0.1 * 3.0 * math.sqrt(2.0) / 0.25)
    assert FlockingConfig(max_speed=0.5).top_speed() == 0.5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"substeps": 1}, r"too long .* use substeps >= 4"),
        ({"substeps": 3}, r"too long .* use substeps >= 4"),
        ({"dt": 0.3}, r"too long"),
        ({"drag": 0.0}, "drag = 0 with max_speed = None"),
    ],
)
def test_config_refuses_substeps_too_long_for_contacts(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlockingConfig(**kwargs)


def test_the_bound_is_a_robot_radius_per_substep():
    # accepted: the default (0.034 m per substep), 4 substeps (0.042 m), a speed cap with no drag
    for kwargs in (
        {},
        {"substeps": 4},
        {"drag": 0.0, "max_speed": 2.0},
        {"substeps": 1, "dt": 0.02},
    ):
        cfg = FlockingConfig(**kwargs)
        assert cfg.top_speed() * cfg.substep_dt < cfg.agent_radius
