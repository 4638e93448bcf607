"""flocking.sensors against a per-ray, per-circle loop that solves the ray-circle quadratic.

Each test runs on the compiled cast (the CPU default) and on the tensor code (``cast_path``).
"""

from __future__ import annotations

import math

import pytest
import torch

from flocking import kernels
from flocking.sensors import cast_rays, lidar, ray_directions


@pytest.fixture(autouse=True, params=["kernel", "tensor"])
def cast_path(request, monkeypatch):
    if request.param == "tensor":
        monkeypatch.setattr(kernels, "usable", lambda *tensors: False)
    return request.param


def lidar_loop(pos, obs, R, r, n_rays, rng, start, see_robots):
    E, N, _ = pos.shape
    out = torch.full((E, N, n_rays), rng, dtype=torch.float64)
    for e in range(E):
        for i in range(N):
            circles = [(obs[e, k].tolist(), R) for k in range(obs.shape[1])]
            if see_robots:
                circles += [(pos[e, j].tolist(), r) for j in range(N) if j != i]
            ox, oy = pos[e, i].tolist()
            for k in range(n_rays):
                th = 2 * math.pi * k / n_rays
                ex, ey = math.cos(th), math.sin(th)
                best = rng
                for (cx, cy), rad in circles:
                    # |o + t e - c|^2 = rad^2  ->  t^2 + 2 t e.(o-c) + |o-c|^2 - rad^2 = 0
                    bq = ex * (ox - cx) + ey * (oy - cy)
                    cq = (ox - cx) ** 2 + (oy - cy) ** 2 - rad**2
                    disc = bq * bq - cq
                    if disc < 0:
                        continue
                    t1, t2 = -bq - math.sqrt(disc), -bq + math.sqrt(disc)
                    if t2 < start:
                        continue  # behind the ray's start
                    best = min(best, max(t1 - start, 0.0))
                out[e, i, k] = min(best, rng)
    return out


@pytest.mark.parametrize("see_robots", [False, True])
@pytest.mark.parametrize("start", [0.0, 0.05])
def test_lidar_matches_loop(see_robots, start):
    g = torch.Generator().manual_seed(0)
    pos = torch.rand(3, 9, 2, generator=g, dtype=torch.float64) * 0.8
    obs = torch.rand(3, 7, 2, generator=g, dtype=torch.float64) * 0.8
    got = lidar(
        pos,
        obs,
        0.1,
        n_rays=12,
        max_range=0.2,
        ray_start=start,
        robot_radius=0.05,
        see_robots=see_robots,
    )
    want = lidar_loop(pos, obs, 0.1, 0.05, 12, 0.2, start, see_robots)
    assert got.shape == (3, 9, 12)
    assert torch.allclose(got, want, atol=1e-9)
    assert (got < 0.2).any() and (got == 0.2).any()  # both hits and misses were exercised
    assert (got >= 0).all() and (got <= 0.2).all()


def test_a_robot_never_sees_itself_and_known_distances():
    pos = torch.tensor([[[0.0, 0.0], [0.0, 0.3]]])
    obs = torch.tensor([[[0.35, 0.0]]])
    out = lidar(
        pos, obs, 0.1, n_rays=4, max_range=0.2, ray_start=0.05, robot_radius=0.05, see_robots=True
    )
    # robot 0: east ray hits the obstacle 0.35 - 0.1 - 0.05 = 0.2 (= range); north ray hits
    # robot 1 at 0.3 - 0.05 - 0.05 = 0.2; alone in its own circle it sees nothing else.
    assert torch.allclose(out[0, 0], torch.tensor([0.2, 0.2, 0.2, 0.2]))
    pos = torch.tensor([[[0.0, 0.0], [0.0, 0.15]]])
    out = lidar(
        pos,
        torch.zeros(1, 0, 2),
        0.1,
        n_rays=4,
        max_range=0.2,
        ray_start=0.05,
        robot_radius=0.05,
        see_robots=True,
    )
    assert torch.allclose(out[0, 0], torch.tensor([0.2, 0.05, 0.2, 0.2]))
    assert torch.allclose(out[0, 1], torch.tensor([0.2, 0.2, 0.2, 0.05]))
    # touching bodies read 0 from the surface; overlapping ones too (never negative)
    pos = torch.tensor([[[0.0, 0.0], [0.09, 0.0]]])
    out = lidar(
        pos,
        torch.zeros(1, 0, 2),
        0.1,
        n_rays=4,
        max_range=0.2,
        ray_start=0.05,
        robot_radius=0.05,
        see_robots=True,
    )
    assert float(out[0, 0, 0]) == 0.0 and float(out[0, 1, 2]) == 0.0
    obstacles_only = lidar(pos, torch.zeros(1, 0, 2), 0.1, n_rays=4, max_range=0.2)
    assert torch.equal(obstacles_only, torch.full((1, 2, 4), 0.2))


def test_see_robots_needs_their_radius():
    with pytest.raises(ValueError, match="robot_radius"):
        lidar(torch.zeros(1, 2, 2), torch.zeros(1, 0, 2), 0.1, see_robots=True)


# ---------------------------------------------------------------- bad inputs: errors, not readings
NAN = float("nan")


@pytest.mark.parametrize(
    "change, error, match",
    [
        ({"positions": torch.tensor([[[NAN, 0.0]]])}, ValueError, "positions contain NaN"),
        ({"positions": torch.tensor([[[math.inf, 0.0]]])}, ValueError, "positions contain NaN"),
        ({"obstacles": torch.tensor([[[0.25, NAN]]])}, ValueError, "obstacles contain NaN"),
        ({"obstacle_radius": -0.1}, ValueError, "obstacle_radius must be a finite number > 0"),
        ({"obstacle_radius": NAN}, ValueError, "obstacle_radius"),
        ({"max_range": -1.0}, ValueError, "max_range"),
        ({"ray_start": -0.05}, ValueError, "ray_start must be a finite number >= 0"),
        ({"n_rays": 0}, ValueError, "n_rays must be an int >= 1"),
        ({"n_rays": 1.5}, ValueError, "n_rays must be an int >= 1"),
        ({"n_rays": True}, ValueError, "n_rays"),
        ({"see_robots": True, "robot_radius": -0.05}, ValueError, "robot_radius"),
        ({"positions": [[[0.0, 0.0]]]}, TypeError, "positions must be a torch.Tensor, got list"),
        ({"obstacles": torch.zeros(1, 1, 2).numpy()}, TypeError, "got ndarray"),
        ({"obstacles": torch.zeros(2, 1, 2)}, ValueError, "2 environments, the robots 1"),
        ({"positions": torch.zeros(1, 2)}, ValueError, r"\[n_envs, n, 2\]"),
    ],
)
def test_lidar_refuses_bad_inputs(change, error, match):
    """Each of these used to return readings (NaN centres and a negative radius: "nothing there"
    on every ray; a negative range: -1 everywhere) or fail inside (n_rays = 0: ZeroDivisionError)."""
    args = {
        "positions": torch.zeros(1, 1, 2),
        "obstacles": torch.tensor([[[0.25, 0.0]]]),
        "obstacle_radius": 0.1,
    }
    args.update(change)
    with pytest.raises(error, match=match):
        lidar(
            args.pop("positions"),
            args.pop("obstacles"),
            args.pop("obstacle_radius"),
            **args,
        )


def test_ray_directions_and_cast_rays_refuse_bad_inputs():
    with pytest.raises(ValueError, match="n_rays must be an int >= 1, got 0"):
        ray_directions(0)
    dirs = ray_directions(4)
    p = torch.zeros(1, 1, 2)
    with pytest.raises(ValueError, match="radius"):
        cast_rays(p, p + 0.2, -0.1, dirs, 0.2)
    with pytest.raises(ValueError, match="origins contain NaN"):
        cast_rays(p * NAN, p + 0.2, 0.1, dirs, 0.2)
    with pytest.raises(ValueError, match="exclude_self"):
        cast_rays(p, torch.zeros(1, 2, 2), 0.1, dirs, 0.2, exclude_self=True)
    # valid input still reads: the circle 0.2 east, radius 0.1, is 0.1 away along e_0
    assert torch.allclose(
        cast_rays(p, p + torch.tensor([0.2, 0.0]), 0.1, dirs, 0.2)[0, 0, 0], torch.tensor(0.1)
    )
