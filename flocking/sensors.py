"""LIDAR: analytic ray casting against circles, batched (report §5.1.1 and §5.2.1, Figure 5.1b).

Robot i carries l rays in the directions e_k = (cos θ_k, sin θ_k), θ_k = 2πk/l, k = 0..l−1 (the
action directions of §5.2.1; the report's e_l at angle 2π is our e_0). A ray starts at distance s
from the robot's centre — s = r (the robot's surface, our default: a reading is the free gap) or
s = 0 (VMAS's centre) — and returns the distance from its start to the first circle it meets, or the
range (0.2) when it meets none within range::

    ray:    x(t) = p_i + t·e_k,  t >= s
    circle: |x − c|² = R²  ⇔  t² − 2bt + |u|² − R² = 0,  u = c − p_i,  b = u·e_k
    roots:  t± = b ± sqrt(R² − (|u|² − b²))           (real iff the perpendicular distance <= R)
    reading = t− − s      if s <= t−                   (circle ahead)
              0           if t− < s <= t+              (the ray starts inside the circle: contact)
              range       otherwise, and min(·, range) always

Readings are therefore in [0, range]; VMAS's centre-cast readings can go negative on penetration,
which is why the report tests o_il ∈ (−0.005, 0.005) — with our readings the test is o_il < 0.005.

Cost: only circles whose centre is within s + range + R of the ray origin can be hit, so the pairs
(robot, circle) in reach are listed once (`torch.nonzero`) and the l rays are cast against those
only; the nearest hit per ray is a scatter-min. The work is proportional to the number of nearby
pairs, not to n_agents·(n_agents + n_obstacles), and the result is exactly the all-pairs minimum.
On CPU the same cast runs as one compiled loop (`flocking.kernels.lidar_cast`; the torch code
above it is the reference it is tested against, and runs on other devices): a step of a small
flock is otherwise a dozen tensor operations whose dispatch costs more than their arithmetic.

>>> import torch
>>> robot = torch.tensor([[[0.0, 0.0]]])
>>> obstacle = torch.tensor([[[0.25, 0.0]]])                 # 0.25 m to the east, radius 0.1
>>> lidar(robot, obstacle, 0.1, n_rays=4, max_range=0.2, ray_start=0.05)
tensor([[[0.1000, 0.2000, 0.2000, 0.2000]]])
"""

from __future__ import annotations

import math
from numbers import Real

import torch
from torch import Tensor

from flocking import kernels
from flocking.geometry import near_mask

__all__ = ["ray_directions", "lidar", "cast_rays"]


def _check_rays(n_rays: object) -> None:
    if not isinstance(n_rays, int) or isinstance(n_rays, bool) or n_rays < 1:
        raise ValueError(f"n_rays must be an int >= 1, got {n_rays!r}")


def _check_length(name: str, value: object, *, zero_ok: bool = False) -> None:
    """A length in metres: a finite real number > 0 (>= 0 where ``zero_ok``)."""
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not zero_ok):
        bound = ">= 0" if zero_ok else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")


def _check_points(name: str, x: object, n_envs: int | None = None) -> None:
    """Centres: a float tensor ``[E, n, 2]`` (E = ``n_envs`` if given) of finite coordinates."""
    if not isinstance(x, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 3 or x.shape[-1] != 2 or not x.is_floating_point():
        raise ValueError(
            f"{name} must be a float tensor [n_envs, n, 2], got {tuple(x.shape)} {x.dtype}"
        )
    if n_envs is not None and x.shape[0] != n_envs:
        raise ValueError(f"{name} has {x.shape[0]} environments, the robots {n_envs}")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} contain NaN or infinite coordinates")


def ray_directions(
    n_rays: int, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32
) -> Tensor:
    """Unit vectors e_k at angles 2πk/n_rays, ``[n_rays, 2]``.

    >>> d = ray_directions(4)                         # e_1 points along +y
    >>> d.shape, bool(torch.allclose(d[1], torch.tensor([0.0, 1.0])))
    (torch.Size([4, 2]), True)
    """
    _check_rays(n_rays)
    theta = torch.arange(n_rays, device=device, dtype=torch.float64) * (2 * math.pi / n_rays)
    return torch.stack((torch.cos(theta), torch.sin(theta)), dim=-1).to(dtype)


def cast_rays(
    origins: Tensor,
    centres: Tensor,
    radius: float,
    directions: Tensor,
    max_range: float,
    ray_start: float = 0.0,
    exclude_self: bool = False,
) -> Tensor:
    """Readings ``[E, N, L]`` of rays from ``origins`` [E, N, 2] against circles ``centres`` [E, M, 2].

    ``exclude_self``: the circles are the casting robots themselves (M = N); circle i is skipped
    for the rays of robot i, so a robot never sees itself.
    """
    _check_points("origins", origins)
    _check_points("centres", centres, origins.shape[0])
    if not isinstance(directions, Tensor) or directions.dim() != 2 or directions.shape[-1] != 2:
        raise ValueError("directions must be a tensor [n_rays, 2] (see ray_directions)")
    _check_length("radius", radius)
    _check_length("max_range", max_range)
    _check_length("ray_start", ray_start, zero_ok=True)
    if exclude_self and centres.shape[1] != origins.shape[1]:
        raise ValueError("exclude_self needs the circles to be the casting robots (M = N)")
    return _cast(origins, centres, radius, directions, max_range, ray_start, exclude_self)


def _cast(
    origins: Tensor,
    centres: Tensor,
    radius: float | Tensor,
    directions: Tensor,
    max_range: float,
    ray_start: float,
    exclude_self: bool | int,
    compiled: bool | None = None,
) -> Tensor:
    """`cast_rays` on validated arguments.

    ``radius`` is one float, or a float per circle ``[M]`` (one cast over robots and obstacles
    at once). ``exclude_self``: False, True (the circles are the robots), or the column at which
    the robots start among the circles (robot i is circle ``exclude_self + i``). ``compiled``:
    cast with `flocking.kernels.lidar_cast` (None: wherever it can run, i.e. on CPU).
    """
    E, N, _ = origins.shape
    M = centres.shape[1]
    L = directions.shape[0]
    if compiled is None:
        compiled = kernels.usable(origins, centres)
    if compiled:
        return _cast_compiled(
            origins, centres, radius, directions, max_range, ray_start, exclude_self
        )
    out = torch.full((E * N, L), float(max_range), device=origins.device, dtype=origins.dtype)
    if M == 0 or N == 0:
        return out.view(E, N, L)
    per_circle = isinstance(radius, Tensor)
    reach = ray_start + max_range + (radius.to(origins.dtype) if per_circle else radius)
    near = near_mask(origins, centres, reach)  # a superset; every kept pair is cast exactly
    if exclude_self is not False:
        first = 0 if exclude_self is True else int(exclude_self)
        near[:, :, first : first + N] &= ~torch.eye(N, dtype=torch.bool, device=origins.device)
    pairs = near.nonzero()  # [P, 3] = (env, robot, circle)
    if pairs.shape[0] == 0:
        return out.view(E, N, L)
    e, i, m = pairs.unbind(-1)
    u = centres.reshape(-1, 2).index_select(0, e * M + m) - origins.reshape(-1, 2).index_select(
        0, e * N + i
    )  # [P, 2], c - p_i
    # [P, L], u·e_k as two products and a sum, each correctly rounded: the same float on every
    # CPU and for any number of pairs (a matrix product's rounding depends on the BLAS kernel,
    # which MKL picks by CPU and by the matrix's shape), and the same float as the kernel's.
    b = u[:, :1] * directions[:, 0] + u[:, 1:] * directions[:, 1]
    # R² as a float32 of the float64 square, per pair or once: the same value either way
    if per_circle:
        r2 = (radius.double() ** 2).to(b.dtype).index_select(0, m).unsqueeze(-1)
    else:
        r2 = radius * radius
    h2 = r2 - ((u * u).sum(-1, keepdim=True) - b * b)  # R² − perpendicular distance²
    h = torch.sqrt(h2.clamp_min(0.0))
    hit = (h2 >= 0) & (b + h >= ray_start)
    reading = torch.where(hit, (b - h - ray_start).clamp(0.0, max_range), max_range)
    row = (e * N + i).unsqueeze(-1).expand(-1, L)
    out.scatter_reduce_(0, row, reading, reduce="amin", include_self=True)
    return out.view(E, N, L)


def _cast_compiled(
    origins: Tensor,
    centres: Tensor,
    radius: float | Tensor,
    directions: Tensor,
    max_range: float,
    ray_start: float,
    exclude_self: bool | int,
) -> Tensor:
    """`_cast` by `flocking.kernels.lidar_cast`, with the same per-circle R² and reach."""
    E, N, _ = origins.shape
    M = centres.shape[1]
    dtype = origins.dtype
    if isinstance(radius, Tensor):
        r64 = radius.detach().to("cpu", torch.float64)
        radius2 = (r64**2).to(dtype)
    else:
        r64 = torch.full((M,), float(radius), dtype=torch.float64)
        radius2 = torch.full((M,), radius * radius, dtype=dtype)
    reach2 = (ray_start + max_range + r64) ** 2 + 1e-4
    first = -1 if exclude_self is False else 0 if exclude_self is True else int(exclude_self)
    out = torch.empty(E, N, directions.shape[0], dtype=dtype)
    scalar = radius2.numpy().dtype.type
    kernels.lidar_cast(
        origins.detach().contiguous().numpy(),
        centres.detach().contiguous().to(dtype).numpy(),
        radius2.numpy(),
        directions.detach().to(dtype).contiguous().numpy(),
        scalar(max_range),
        scalar(ray_start),
        first,
        reach2.numpy(),
        out.numpy(),
    )
    return out


def lidar(
    positions: Tensor,
    obstacles: Tensor,
    obstacle_radius: float,
    *,
    n_rays: int = 12,
    max_range: float = 0.2,
    ray_start: float = 0.0,
    robot_radius: float | None = None,
    see_robots: bool = False,
) -> Tensor:
    """LIDAR readings ``[E, N, n_rays]`` of every robot (see the module docstring).

    Args:
        positions: robot centres ``[E, N, 2]`` (the ray origins).
        obstacles: obstacle centres ``[E, O, 2]``.
        obstacle_radius: R of the obstacles.
        n_rays, max_range: l and the range (12 and 0.2 in the report).
        ray_start: s, where rays start from the centre (the robot radius to cast from the surface).
        robot_radius: radius of the robots as seen by the others (needed if ``see_robots``).
        see_robots: True for the simple scheme (the report's modification of VMAS: robots see
            each other), False for the Gibbs scheme (o_io: "anything other than other robots").

    Raises ValueError for NaN or infinite centres, radii or ranges that are not finite and
    positive, ``n_rays < 1``; TypeError for centres that are not tensors (numpy arrays, lists).
    """
    _check_points("positions", positions)
    _check_points("obstacles", obstacles, positions.shape[0])
    _check_rays(n_rays)
    _check_length("obstacle_radius", obstacle_radius)
    _check_length("max_range", max_range)
    _check_length("ray_start", ray_start, zero_ok=True)
    if see_robots:
        if robot_radius is None:
            raise ValueError("robot_radius is required when see_robots=True")
        _check_length("robot_radius", robot_radius)
    directions = ray_directions(n_rays, positions.device, positions.dtype)
    radius = robot_radius if see_robots else None
    return _lidar(positions, obstacles, obstacle_radius, directions, max_range, ray_start, radius)


def _lidar(
    positions: Tensor,
    obstacles: Tensor,
    obstacle_radius: float,
    directions: Tensor,
    max_range: float,
    ray_start: float,
    robot_radius: float | None,
    compiled: bool | None = None,
) -> Tensor:
    """`lidar` on checked arguments (robots seen iff ``robot_radius`` is given); the env's call.

    ``compiled`` is `_cast`'s (None: the compiled cast wherever it can run).

    Robots and obstacles are cast in one go: the same readings as the minimum of the two casts
    (`cast_rays` each; tests compare), with one pair search instead of two.
    """
    if robot_radius is None:
        return _cast(
            positions, obstacles, obstacle_radius, directions, max_range, ray_start, False, compiled
        )
    O, N = obstacles.shape[1], positions.shape[1]
    radii = torch.tensor([obstacle_radius] * O + [robot_radius] * N, dtype=torch.float64)
    circles = torch.cat((obstacles, positions), 1)
    radii = radii.to(positions.device)
    return _cast(positions, circles, radii, directions, max_range, ray_start, O, compiled)
