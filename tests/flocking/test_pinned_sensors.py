"""Values and messages of flocking.sensors that surviving mutants changed (issue 15).

A first campaign on flocking/sensors.py (458 mutants, 387 killed = 84.5 %) left survivors in the
argument checks, ray_directions' precision and lidar's defaults; the first tests below pin them.
The second round pins the ray casting itself: cast_rays' messages and its directions check, casts
with M != N circles and E != N, exclude_self against a loop, the boundary cases of the module
docstring's quadratic (a tangent ray hits; a ray starting exactly where it leaves a circle reads
contact), the one fused cast in double precision, and the device arguments (on the meta device).
Since issue 12 each case runs on the compiled cast and on the tensor code (``cast_path``), and the
last cases pin the compiled cast's own pruning: a circle at the edge of the rays' reach is seen.
"""

from __future__ import annotations

import math

import pytest
import torch

from flocking import kernels
from flocking.sensors import _cast, cast_rays, lidar, ray_directions


@pytest.fixture(autouse=True, params=["kernel", "tensor"])
def cast_path(request, monkeypatch):
    """Every case on both casts: the compiled one (the CPU default since issue 12) and the tensor
    code it was checked against first (what runs on other devices)."""
    if request.param == "tensor":
        monkeypatch.setattr(kernels, "usable", lambda *tensors: False)
    return request.param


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


# ------------------------------------------------- second round: cast_rays, the cast, the devices
# A loop over (robot, ray, circle) solving the module docstring's quadratic in Python floats: the
# reading of a ray is the smallest t- - s over circles with a real root and s <= t+, floored at 0
# (the ray starts inside: contact), and the range when there is none or it is farther.


def _cast_loop(origins, centres, radius, directions, max_range, ray_start, exclude_self=False):
    E, N, _ = origins.shape
    out = torch.full((E, N, directions.shape[0]), float(max_range), dtype=torch.float64)
    for e in range(E):
        for i in range(N):
            px, py = origins[e, i].tolist()
            for k, (dx, dy) in enumerate(directions.tolist()):
                best = float(max_range)
                for m in range(centres.shape[1]):
                    if exclude_self and m == i:
                        continue
                    ux, uy = centres[e, m, 0].item() - px, centres[e, m, 1].item() - py
                    b = ux * dx + uy * dy
                    h2 = radius * radius - (ux * ux + uy * uy - b * b)
                    if h2 < 0 or b + math.sqrt(h2) < ray_start:
                        continue
                    best = min(best, max(b - math.sqrt(h2) - ray_start, 0.0))
                out[e, i, k] = best
    return out


def test_cast_rays_messages_name_the_argument():
    p, dirs = torch.zeros(1, 1, 2), ray_directions(4)
    c = p + torch.tensor([0.2, 0.0])
    with pytest.raises(ValueError, match=r"^centres contain NaN or infinite coordinates$"):
        cast_rays(p, c * float("nan"), 0.1, dirs, 0.2)
    with pytest.raises(ValueError, match=r"^centres has 2 environments, the robots 1$"):
        cast_rays(p, torch.zeros(2, 1, 2), 0.1, dirs, 0.2)
    with pytest.raises(ValueError, match=r"^radius must be a finite number > 0, got 0$"):
        cast_rays(p, c, 0, dirs, 0.2)
    with pytest.raises(ValueError, match=r"^max_range must be a finite number > 0, got -1$"):
        cast_rays(p, c, 0.1, dirs, -1)
    with pytest.raises(ValueError, match=r"^ray_start must be a finite number >= 0, got -1$"):
        cast_rays(p, c, 0.1, dirs, 0.2, -1)
    msg = r"^exclude_self needs the circles to be the casting robots \(M = N\)$"
    with pytest.raises(ValueError, match=msg):
        cast_rays(p, torch.zeros(1, 2, 2), 0.1, dirs, 0.2, exclude_self=True)


@pytest.mark.parametrize(
    "directions",
    [
        [[1.0, 0.0]],  # not a tensor
        torch.ones(4, 3),  # two dimensions, but not 2-vectors
        torch.ones(2),  # one direction without its row
        torch.ones(1, 4, 2),  # a batch of directions
    ],
)
def test_cast_rays_refuses_directions_that_are_not_a_tensor_of_rays(directions):
    p = torch.zeros(1, 1, 2)
    msg = r"^directions must be a tensor \[n_rays, 2\] \(see ray_directions\)$"
    with pytest.raises(ValueError, match=msg):
        cast_rays(p, p + torch.tensor([0.2, 0.0]), 0.1, directions, 0.2)


def test_cast_rays_with_more_circles_than_robots_and_more_robots_than_envs():
    g = torch.Generator().manual_seed(3)
    origins = torch.rand(2, 3, 2, generator=g, dtype=torch.float64) * 0.6
    centres = torch.rand(2, 5, 2, generator=g, dtype=torch.float64) * 0.6
    dirs = ray_directions(8, dtype=torch.float64)
    for start in (0.0, 0.05):
        got = cast_rays(origins, centres, 0.1, dirs, 0.2, start)
        want = _cast_loop(origins, centres, 0.1, dirs, 0.2, start)
        assert got.shape == (2, 3, 8)
        assert torch.allclose(got, want, rtol=0, atol=1e-12)
        assert (got < 0.2).any() and (got == 0.2).any()


def test_cast_rays_excluding_self_skips_only_the_own_circle():
    g = torch.Generator().manual_seed(4)
    robots = torch.rand(2, 4, 2, generator=g, dtype=torch.float64) * 0.4
    dirs = ray_directions(12, dtype=torch.float64)
    got = cast_rays(robots, robots, 0.05, dirs, 0.2, 0.05, exclude_self=True)
    want = _cast_loop(robots, robots, 0.05, dirs, 0.2, 0.05, exclude_self=True)
    assert torch.allclose(got, want, rtol=0, atol=1e-12)
    assert (got < 0.2).any()
    # without the exclusion every ray starts inside its own circle (radius 0.05 = ray_start)
    assert torch.equal(
        cast_rays(robots, robots, 0.05, dirs, 0.2, 0.05), torch.zeros(2, 4, 12, dtype=torch.float64)
    )


def test_a_tangent_ray_hits_the_circle():
    """Perpendicular distance = R: a real (double) root, "real iff the perpendicular distance <= R".

    Every number here is exact in binary, so h² is exactly 0."""
    p = torch.zeros(1, 1, 2, dtype=torch.float64)
    east = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    for y in (0.25, -0.25):
        c = torch.tensor([[[0.5, y]]], dtype=torch.float64)
        assert cast_rays(p, c, 0.25, east, 1.0).item() == 0.5
    c = torch.tensor([[[0.5, 0.25]]], dtype=torch.float64)
    assert cast_rays(p, c, 0.24, east, 1.0).item() == 1.0  # passes just outside: the range


def test_a_ray_starting_exactly_where_it_leaves_a_circle_reads_contact():
    """t- < s <= t+ reads 0: with the circle centred 0.25 behind the origin, radius 0.5, the ray
    along +x leaves it at t+ = 0.25 = s (exact in binary)."""
    p = torch.zeros(1, 1, 2, dtype=torch.float64)
    east = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    c = torch.tensor([[[-0.25, 0.0]]], dtype=torch.float64)
    assert cast_rays(p, c, 0.5, east, 0.2, 0.25).item() == 0.0
    assert cast_rays(p, c, 0.5, east, 0.2, 0.375).item() == 0.2  # s > t+: behind the ray


@pytest.mark.parametrize("ray_start", [0.0, 0.05])
def test_one_cast_over_robots_and_obstacles_is_the_minimum_of_two_in_double(ray_start):
    """`_lidar`'s docstring: the readings of the minimum of the two casts, bit for bit; in double
    precision the radii must stay doubles (0.1 and 0.05 are not floats)."""
    g = torch.Generator().manual_seed(5)
    p = torch.rand(3, 6, 2, generator=g, dtype=torch.float64) * 0.6
    obstacles = torch.rand(3, 4, 2, generator=g, dtype=torch.float64) * 0.6
    got = lidar(p, obstacles, 0.1, ray_start=ray_start, robot_radius=0.05, see_robots=True)
    dirs = ray_directions(12, dtype=torch.float64)
    want = torch.minimum(
        cast_rays(p, obstacles, 0.1, dirs, 0.2, ray_start),
        cast_rays(p, p, 0.05, dirs, 0.2, ray_start, exclude_self=True),
    )
    assert torch.equal(got, want)
    assert (got < 0.2).any()


# The device arguments: on CPU, device=None and the CPU are the same, so the tests run the cast on
# the meta device (tensors with shapes, dtypes and a device, no data), where a tensor made on the
# CPU instead of the positions' device fails the cast. torch.nonzero has no meta implementation
# unless one assumes every entry is nonzero (every pair is cast, which is fine for shapes).
def test_ray_directions_are_made_on_the_asked_device():
    d = ray_directions(5, "meta", torch.float64)
    assert d.device.type == "meta" and d.shape == (5, 2) and d.dtype == torch.float64


@pytest.mark.parametrize("robot_radius", [None, 0.05])
@pytest.mark.parametrize("n_obstacles", [0, 4])
def test_the_cast_runs_on_the_positions_device(robot_radius, n_obstacles):
    from torch.fx.experimental import _config

    from flocking.sensors import _lidar

    positions = torch.zeros(2, 3, 2, device="meta")
    obstacles = torch.zeros(2, n_obstacles, 2, device="meta")
    dirs = ray_directions(5, "meta")
    with _config.patch(meta_nonzero_assume_all_nonzero=True):
        r = _lidar(positions, obstacles, 0.1, dirs, 0.2, 0.0, robot_radius)
    assert r.device.type == "meta" and r.shape == (2, 3, 5) and r.dtype == torch.float32


def test_a_circle_at_the_edge_of_the_rays_reach_is_seen(cast_path):
    """Its centre 50 µm inside s + range + R along a ray: that ray reads range − 50 µm, so no
    pruning may drop the circle (the compiled cast's reach² + 1e-4 keeps a superset)."""
    s, rng, R = 0.05, 0.2, 0.1
    robot = torch.zeros(1, 1, 2, dtype=torch.float64)
    obstacle = torch.tensor([[[s + rng + R - 5e-5, 0.0]]], dtype=torch.float64)
    got = _cast(robot, obstacle, R, ray_directions(4, dtype=torch.float64), rng, s, False)
    assert got[0, 0, 0].item() == pytest.approx(rng - 5e-5, abs=1e-12)
    assert got[0, 0, 1:].tolist() == [rng] * 3


def test_a_far_circle_within_a_long_range_is_seen(cast_path):
    """A 3 m range reaches a circle 2.5 m away (reading 2.4): the reach is squared, (s + range +
    R)², which for reaches above 2 m is more than twice the reach (a doubled reach would drop it)."""
    robot = torch.zeros(1, 1, 2, dtype=torch.float64)
    obstacle = torch.tensor([[[0.0, 2.5]]], dtype=torch.float64)
    got = _cast(robot, obstacle, 0.1, ray_directions(4, dtype=torch.float64), 3.0, 0.0, False)
    assert got[0, 0].tolist() == pytest.approx([3.0, 2.4, 3.0, 3.0], abs=1e-12)
