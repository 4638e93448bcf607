"""Values and messages of flocking.sensors that surviving mutants changed (issue 15).

A first campaign on flocking/sensors.py (458 mutants, 387 killed = 84.5 %) left survivors in the
argument checks, ray_directions' precision and lidar's defaults; these tests pin them. The
survivors inside the ray casting itself (_cast, cast_rays) are not triaged yet (tests/MUTATION.md).
"""

from __future__ import annotations

import math

import pytest
import torch

from flocking.sensors import lidar, ray_directions


def test_one_ray_is_allowed_and_points_along_x():
    d = ray_directions(1, "cpu", torch.float64)
    assert d.tolist() == [[1.0, 0.0]]
    with pytest.raises(ValueError, match=r"^n_rays must be an int >= 1, got 0$"):
        ray_directions(0)


def test_ray_angles_are_computed_in_double_precision():
    d = ray_directions(12, "cpu", torch.float64)
    k = torch.arange(12, dtype=torch.float64) * (2 * math.pi / 12)
    assert d.dtype == torch.float64 and d.shape == (12, 2)
    assert torch.equal(d, torch.stack((torch.cos(k), torch.sin(k)), dim=-1))


def test_a_length_of_one_is_a_valid_length():
    robot = torch.zeros(1, 1, 2, dtype=torch.float64)
    obstacle = torch.tensor([[[0.5, 0.0]]], dtype=torch.float64)
    r = lidar(robot, obstacle, 0.3, n_rays=4, max_range=1.0)
    assert r[0, 0].tolist() == pytest.approx([0.2, 1.0, 1.0, 1.0])


def test_lidar_defaults_are_the_reports():
    robot = torch.zeros(1, 1, 2)
    far = torch.tensor([[[5.0, 5.0]]])
    r = lidar(robot, far, 0.1)
    assert r.shape == (1, 1, 12)
    assert torch.all(r == 0.2)  # nothing in range: the range 0.2, from the centre (ray_start 0)
    near = torch.tensor([[[0.15, 0.0]]])
    assert float(lidar(robot, near, 0.1)[0, 0, 0]) == pytest.approx(0.05)


def test_centres_of_three_coordinates_are_refused_even_as_floats():
    with pytest.raises(ValueError, match=r"positions must be a float tensor \[n_envs, n, 2\]"):
        lidar(torch.zeros(1, 2, 3), torch.zeros(1, 1, 2), 0.1)


def test_lidar_messages_name_the_argument():
    robots, obstacles = torch.zeros(1, 2, 2), torch.ones(1, 1, 2)
    with pytest.raises(ValueError, match=r"^max_range must be a finite number > 0, got 0$"):
        lidar(robots, obstacles, 0.1, max_range=0)
    with pytest.raises(ValueError, match=r"^robot_radius is required when see_robots=True$"):
        lidar(robots, obstacles, 0.1, see_robots=True)
    with pytest.raises(ValueError, match=r"^robot_radius must be a finite number > 0, got -1$"):
        lidar(robots, obstacles, 0.1, see_robots=True, robot_radius=-1)
