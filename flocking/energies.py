"""The Gibbs energies of Section 5.2.3 and the local rewards of Section 5.2.4.

Zhang et al. (2025) reward a flock with an unnormalised Gibbs distribution over the robots'
observations, ``r = exp(-E(o))``. The energy has a pairwise part over the ordered-pair edges
``E = {(i, j) : j in N_i}`` and a unary part over the robots::

    psi_p(o_i, o_j) = psi_d + psi_v                          pairwise   (Section 5.2.3)
    psi_u(o_i, a_i) = psi_t + psi_k + psi_c + psi_o + psi_b  unary

    psi_d = c_p1 [1 - exp(-c_p2 (d_ij - d_r))]^2 - c_p1      position alignment (Morse), Prop 5.1
    psi_v = c_v max(0, -v_ji . p_ji / |p_ji|^2)              velocity alignment, Example 5.1
    psi_t = c_t1 (|p_i - p_c| - c_t2)                        position tracking
    psi_k = c_k |v_i - v_c|^2                                motion smoothness
    psi_c = c_c |a_i|^2                                      control
    psi_o = c_o1 [1 - exp(-c_o2 min(0, d_oi - d_or))]^2      obstacle avoidance
    psi_b = c_b max(0, -v_oi . p_oi / |p_oi|^2)              collision aversion

    E_p(o)  = |V| / |E| * sum_{(i,j) in E} psi_p(o_i, o_j)               equation (5.1)
    Ê_p(o)  = sum_i 1/|N_i| sum_{j in N_i} psi_p(o_i, o_j)               Section 5.2.4
    r_i     = exp(-psi_u(o_i, a_i) - 1/|N_i| sum_{j in N_i} psi_p(o_i, o_j))   local reward

with ``p_ji = p_j - p_i`` and ``v_ji = v_j - v_i`` (the state of j seen from i), ``p_c, v_c`` the
target's position and velocity, ``d_oi`` the distance to the nearest obstacle and ``p_oi`` its offset.

Conventions, where the report is silent:

- **Tensors.** Everything is batched over environments and robots: positions, velocities and actions
  are ``[n_envs, n_agents, 2]``, neighbour masks ``[n_envs, n_agents, n_agents]`` (bool, ``[e, i, j]``
  true iff ``j in N_i``, never ``i = i``), LIDAR ``[n_envs, n_agents, n_rays]``. Results keep the
  input's dtype and device; nothing loops over robots or environments in Python. On CPU,
  `local_energy_terms` (the Gibbs reward's call) computes the same terms in two compiled passes
  (`flocking.kernels.unary_terms`, `flocking.kernels.pairwise_means`; ``compiled=False`` gives the
  tensor code here, which tests/flocking/test_kernels.py compares them with).
- **Empty neighbourhoods.** A robot with ``N_i`` empty has no pairwise term: its share of Ê_p and of
  its local reward is 0, not 0/0. ``E_p`` of a graph with no edges is 0 (an empty sum).
- **Coincident robots** (``p_ji = 0``) have no direction, so ``psi_v = 0`` there, and likewise ``psi_b``.
- **Obstacles from LIDAR.** Robots compute their rewards from their own observations (Section 5.2.2),
  so ``d_oi`` is the shortest LIDAR return, ``min_k d_ik``, and ``p_oi`` is the point that ray hits,
  ``(s + d_ik) e_k`` from the robot's centre, where ``s`` (``ray_start``) is where rays begin: the
  robot radius for ``FlockingConfig``'s default surface-cast LIDAR (a reading is the free gap, 0 at
  contact), 0 for VMAS's centre-cast one. Obstacles are fixed, so ``v_oi = 0 - v_i`` (the report's ``v_o,min = 0``). A robot
  whose rays all return the full range sees no obstacle and gets ``psi_b = 0`` (``psi_o`` is 0 there by
  its own formula, as long as ``d_or`` is below the LIDAR range).

The Morse well at the report's Figure 5.2 values (d_r = 0.6, c_p1 = 0.03, c_p2 = 1):

>>> import torch
>>> k = GibbsCoefficients()
>>> position_alignment(torch.tensor([0.1, 0.6, 1.1, 50.0], dtype=torch.float64), k)
tensor([-0.0174, -0.0300, -0.0253, -0.0000], dtype=torch.float64)

Two robots closing at 1 m/s from 0.5 m apart (time to contact 0.5 s) pay ``c_v / 0.5``:

>>> p = torch.tensor([[[0.0, 0.0], [0.5, 0.0]]])
>>> v = torch.tensor([[[0.5, 0.0], [-0.5, 0.0]]])
>>> pairwise_energy(p, v, k)[0, 0, 1] - position_alignment(torch.tensor(0.5), k)
tensor(0.0600)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
from torch import Tensor

from flocking import kernels

__all__ = [
    "EnergyInputs",
    "GibbsCoefficients",
    "approximate_pairwise_energy",
    "collision_aversion",
    "control",
    "local_energy_terms",
    "local_pairwise_energy",
    "local_rewards",
    "motion_smoothness",
    "nearest_obstacle",
    "normalised_pairwise_energy",
    "obstacle_avoidance",
    "pairwise_energy",
    "position_alignment",
    "position_tracking",
    "unary_energy",
    "velocity_alignment",
]


@dataclass(frozen=True)
class GibbsCoefficients:
    """Every coefficient of the Gibbs energies (Section 5.2.3), with where each value comes from.

    From the report: ``c_c = 1e-5`` (Zhang et al. 2025, quoted in Section 5.2.3) and the Figure 5.2
    Morse parameters ``d_r = 0.6, c_p1 = 0.03, c_p2 = 1``. The report gives no other value (it says
    Zhang et al. list their hyperparameters incompletely, Section 6.2), so the rest are ours, chosen
    against the Morse well depth ``c_p1 = 0.03`` and this simulator's scales (robot radius 0.05,
    speeds up to about 1.2 m/s, LIDAR range 0.2, distances to the target of a few metres):

    ====== ======= ==========================================================================
    name   default why
    ====== ======= ==========================================================================
    d_r    0.6     Figure 5.2. Desired spacing between neighbours (m); ``d_in`` must exceed it.
    c_p1   0.03    Figure 5.2. Depth of the Morse well: ``min psi_d = -c_p1`` (Prop 5.1).
    c_p2   1.0     Figure 5.2. Width of the well (1/m). Note ``c_p2 d_r = 0.6 < ln 2``, so the
                   well's inner wall is *lower* than its outer plateau: ``psi_d(0) = -0.0097`` but
                   ``psi_d -> 0`` as ``d -> inf``; at contact (d = 0.1) ``psi_d = -0.0174``. The
                   wall's slope there, ``-dpsi_d/dd = 0.064`` per metre, is what ``c_t1`` is set
                   below. Closing speed (``psi_v``), not ``psi_d``, does most of the collision work.
    c_v    0.03    ``-v_ji.p_ji/|p_ji|^2`` is closing speed over distance: one over the time to
                   contact. One well depth per 1/s: closing with 1 s to contact costs as much as
                   the whole well; with 0.1 s (1 m/s at 0.1 m) ten times as much.
    c_t1   0.05    Pull to the target, per metre: under the Morse wall's slope at contact (0.064/m)
                   so that approaching the target never outweighs keeping two touching robots apart,
                   yet 6 m from the target (a typical start) ``psi_t`` is about 10 well depths.
    c_t2   0.6     Offset (m): ``psi_t = 0`` one spacing ``d_r`` from the target, where the front of
                   a flock around it sits. It shifts rewards by the factor ``exp(c_t1 c_t2)`` only.
    c_k    0.05    Velocity error (m/s): an error of 1 m/s costs as much as 1 m of distance from the
                   target under ``c_t1`` (0.05 each), so tracking does not sacrifice matching.
    c_c    1e-5    Zhang et al. via Section 5.2.3. With ``|a| <= 3`` it is at most 9e-5: a
                   tie-breaker that prefers gentle actions, by design (the report: it must be small).
    c_o1   0.05    Obstacle wall height: at contact (surface-cast LIDAR reads 0, so ``d_oi - d_or =
                   -0.1``) ``psi_o = c_o1 (e - 1)^2 = 0.148``, about five well depths and 3 m of
                   tracking: hitting an obstacle ends a robot's success (Definition 6.1).
    c_o2   10.0    Wall steepness (1/m): ``c_o2 d_or = 1`` puts contact one e-fold into the wall.
    d_or   0.1     Reaction distance (m, a LIDAR reading: the free gap by default): below the LIDAR
                   range 0.2 (else an unseen obstacle would cost energy), above the 0.06 m a robot
                   cruising at 0.6 m/s moves in one 0.1 s step. (With centre-cast LIDAR, readings
                   include the 0.05 radius: use ``d_or = 0.15``.)
    c_b    0.03    As ``c_v``, with the nearest obstacle in place of a neighbour (Section 5.2.3:
                   "mimics the pairwise energies").
    ====== ======= ==========================================================================

    >>> GibbsCoefficients(c_v=0.0).c_v
    0.0
    >>> GibbsCoefficients(d_r=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: GibbsCoefficients.d_r must be positive, got -1.0
    """

    d_r: float = 0.6
    c_p1: float = 0.03
    c_p2: float = 1.0
    c_v: float = 0.03
    c_t1: float = 0.05
    c_t2: float = 0.6
    c_k: float = 0.05
    c_c: float = 1e-5
    c_o1: float = 0.05
    c_o2: float = 10.0
    d_or: float = 0.1
    c_b: float = 0.03

    _POSITIVE = ("d_r", "c_p2", "c_o2", "d_or")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(
                    f"GibbsCoefficients.{f.name} must be a finite number, got {value!r}"
                )
            if f.name in self._POSITIVE and value <= 0:
                raise ValueError(f"GibbsCoefficients.{f.name} must be positive, got {value!r}")
            if value < 0:
                raise ValueError(
                    f"GibbsCoefficients.{f.name} must be non-negative (energies penalise), got {value!r}"
                )


@dataclass(frozen=True)
class EnergyInputs:
    """What the local energies read at one step (Section 5.2.2's observations), one object.

    Tensors are batched ``[n_envs, n_agents, ...]`` (see `local_rewards` for every field's shape);
    the last three fields say how to read the LIDAR. ``flocking.rewards.GibbsReward`` builds one
    from the environment's ``RewardInputs``.
    """

    positions: Tensor
    velocities: Tensor
    target_position: Tensor
    target_velocity: Tensor
    actions: Tensor
    lidar: Tensor
    neighbours: Tensor | None = None
    lidar_range: float = 0.2
    ray_angles: Tensor | None = None
    ray_start: float = 0.0


# --------------------------------------------------------------------------------------------------
# input checks


def _check_vectors(name: str, x: Tensor, like: Tensor | None = None) -> None:
    if not isinstance(x, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 3 or x.shape[-1] != 2:
        raise ValueError(f"{name} must have shape [n_envs, n_agents, 2], got {tuple(x.shape)}")
    if like is not None and x.shape != like.shape:
        raise ValueError(f"{name} has shape {tuple(x.shape)}, expected {tuple(like.shape)}")


def _target(name: str, x: Tensor, positions: Tensor) -> Tensor:
    """The target's [n_envs, 2] (or [n_envs, 1, 2]) state, as [n_envs, 1, 2] for broadcasting."""
    if not isinstance(x, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() == 2:
        x = x.unsqueeze(1)
    if x.dim() != 3 or x.shape[1] != 1 or x.shape[2] != 2 or x.shape[0] != positions.shape[0]:
        raise ValueError(
            f"{name} must have shape [n_envs, 2] with n_envs = {positions.shape[0]}, got "
            f"{tuple(x.shape)}"
        )
    return x


def _check_neighbours(neighbours: Tensor, positions: Tensor) -> None:
    n_envs, n_agents = positions.shape[:2]
    if not isinstance(neighbours, Tensor) or neighbours.dtype != torch.bool:
        raise ValueError("neighbours must be a bool tensor [n_envs, n_agents, n_agents]")
    if neighbours.shape != (n_envs, n_agents, n_agents):
        raise ValueError(
            f"neighbours must have shape {(n_envs, n_agents, n_agents)}, got {tuple(neighbours.shape)}"
        )
    if neighbours.diagonal(dim1=1, dim2=2).any():
        raise ValueError("neighbours has a self-edge: a robot is never its own neighbour (j != i)")


def _check_lidar(lidar: Tensor, positions: Tensor) -> None:
    if not isinstance(lidar, Tensor) or lidar.dim() != 3 or lidar.shape[:2] != positions.shape[:2]:
        shape = tuple(lidar.shape) if isinstance(lidar, Tensor) else type(lidar).__name__
        raise ValueError(
            f"lidar must have shape [n_envs, n_agents, n_rays] = {tuple(positions.shape[:2])} + "
            f"[n_rays], got {shape}"
        )
    if lidar.shape[-1] == 0:
        raise ValueError("lidar has no rays")


def _safe_sq_norm(x: Tensor) -> Tensor:
    """|x|^2 along the last axis, floored at the dtype's smallest normal number (so 0/0 -> 0)."""
    return (x * x).sum(-1).clamp_min(torch.finfo(x.dtype).tiny)


# --------------------------------------------------------------------------------------------------
# pairwise energies


def position_alignment(distances: Tensor, coefficients: GibbsCoefficients) -> Tensor:
    """Position alignment energy psi_d, the Morse potential of Section 5.2.3 (Prop 5.1, Fig 5.2).

    ``psi_d(d_ij) = c_p1 [1 - exp(-c_p2 (d_ij - d_r))]^2 - c_p1``, elementwise on distances of any
    shape. Its minimum is ``-c_p1`` at ``d_ij = d_r`` and it is asymmetric: for every eps in
    (0, d_r), ``psi_d(d_r - eps) > psi_d(d_r + eps)`` (Proposition 5.1). ``1 - exp(-x)`` is computed
    as ``-expm1(-x)`` so the well stays accurate next to its minimum.

    >>> k = GibbsCoefficients()
    >>> float(position_alignment(torch.tensor(k.d_r, dtype=torch.float64), k)) == -k.c_p1
    True
    """
    if not isinstance(distances, Tensor):
        raise ValueError(f"distances must be a torch.Tensor, got {type(distances).__name__}")
    k = coefficients
    well = torch.expm1(-k.c_p2 * (distances - k.d_r))  # = -(1 - exp(-c_p2 (d - d_r)))
    return k.c_p1 * well * well - k.c_p1


def velocity_alignment(
    relative_positions: Tensor, relative_velocities: Tensor, coefficients: GibbsCoefficients
) -> Tensor:
    """Velocity alignment energy psi_v of Section 5.2.3 (Example 5.1, Figure 5.3).

    ``psi_v = c_v max(0, -v_ji . p_ji / |p_ji|^2)`` with ``p_ji = p_j - p_i`` and
    ``v_ji = v_j - v_i`` given as ``[..., 2]`` tensors; the result has shape ``[...]``. The quantity
    in the max is the rate at which the distance shrinks over the distance, ``-(d/dt)|p_ji| /
    |p_ji|``, i.e. one over the time to contact; it is 0 (the minimum) iff ``v_ji . p_ji >= 0``.
    At ``p_ji = 0`` the energy is 0 (no direction to close along).

    Example 5.1's robots (the report prints ``v_ji = (-1, -0.9)`` and ``0.512 c_v``; its own
    ``v_j - v_i`` is ``(-1, -0.7)``, which gives ``3.19 / 6.89 = 0.463 c_v``):

    >>> p_i, p_j = torch.tensor([-4.0, 0.8]), torch.tensor([-2.0, 2.5])
    >>> v_i, v_j = torch.tensor([0.0, 0.8]), torch.tensor([-1.0, 0.1])
    >>> round(float(velocity_alignment(p_j - p_i, v_j - v_i, GibbsCoefficients(c_v=1.0))), 3)
    0.463
    """
    if not isinstance(relative_positions, Tensor) or not isinstance(relative_velocities, Tensor):
        raise ValueError("relative_positions and relative_velocities must be torch.Tensors")
    shape = relative_positions.shape
    if shape != relative_velocities.shape or shape[-1:] != (2,):
        raise ValueError(
            "relative_positions and relative_velocities must share a shape [..., 2], got "
            f"{tuple(relative_positions.shape)} and {tuple(relative_velocities.shape)}"
        )
    dot = (relative_velocities * relative_positions).sum(-1)
    closing = -dot / _safe_sq_norm(relative_positions)
    return coefficients.c_v * closing.clamp_min(0.0)


def pairwise_energy(
    positions: Tensor, velocities: Tensor, coefficients: GibbsCoefficients
) -> Tensor:
    """The total pairwise energy psi_p(o_i, o_j) = psi_d + psi_v for every ordered pair.

    Returns ``[n_envs, n_agents, n_agents]`` with entry ``[e, i, j] = psi_p(o_i, o_j)``, where
    ``p_ji = p_j - p_i`` and ``v_ji = v_j - v_i``; the diagonal (no self-pair) is 0. Note
    ``psi_p(o_i, o_j) = psi_p(o_j, o_i)``: ``psi_d`` depends on distance only and ``psi_v``'s ratio
    is unchanged when both ``p_ji`` and ``v_ji`` flip sign.
    """
    _check_vectors("positions", positions)
    _check_vectors("velocities", velocities, positions)
    psi_d, psi_v = _pairwise_terms(positions, velocities, coefficients)
    psi = psi_d + psi_v
    eye = torch.eye(positions.shape[1], dtype=torch.bool, device=positions.device)
    return psi.masked_fill(eye, 0.0)


def local_pairwise_energy(
    positions: Tensor, velocities: Tensor, neighbours: Tensor, coefficients: GibbsCoefficients
) -> Tensor:
    """Each robot's mean pairwise energy over its neighbours, ``1/|N_i| sum_{j in N_i} psi_p``.

    ``[n_envs, n_agents]``; 0 for a robot with no neighbours (it has no pairwise term). This is the
    summand of Ê_p and the pairwise part of the local reward (Section 5.2.4).
    """
    _check_neighbours(neighbours, positions)
    psi = pairwise_energy(positions, velocities, coefficients)
    total = torch.where(neighbours, psi, torch.zeros_like(psi)).sum(-1)
    count = neighbours.sum(-1)
    return total / count.clamp_min(1).to(total.dtype)


def normalised_pairwise_energy(
    positions: Tensor, velocities: Tensor, neighbours: Tensor, coefficients: GibbsCoefficients
) -> Tensor:
    """The normalised pairwise energy E_p of equation (5.1), one value per environment ``[n_envs]``.

    ``E_p(o) = |V| / |E| * sum_{(i,j) in E} psi_p(o_i, o_j)`` over the ordered-pair edges
    ``E = {(i, j) : j in N_i}`` (so an edge is counted once per direction, Section 5.2.2);
    ``|V| = n_agents``. With no edges it is 0. Since it is ``|V|`` times the mean over edges, and
    ``psi_p >= -c_p1``, ``E_p >= -c_p1 |V|`` whenever ``|E| > 0`` (Proposition 5.2).
    """
    _check_neighbours(neighbours, positions)
    psi = pairwise_energy(positions, velocities, coefficients)
    total = torch.where(neighbours, psi, torch.zeros_like(psi)).sum((-1, -2))
    n_edges = neighbours.sum((-1, -2)).clamp_min(1).to(total.dtype)
    return positions.shape[1] * total / n_edges


def approximate_pairwise_energy(
    positions: Tensor, velocities: Tensor, neighbours: Tensor, coefficients: GibbsCoefficients
) -> Tensor:
    """The approximate pairwise energy Ê_p of Section 5.2.4, one value per environment ``[n_envs]``.

    ``Ê_p(o) = sum_i 1/|N_i| sum_{j in N_i} psi_p(o_i, o_j)``; robots with ``N_i`` empty add 0.
    Hence ``Ê_p >= -c_p1 |V'|`` with ``V'`` the robots that have a neighbour: Proposition 5.2's
    shared minimum ``-c_p1 |V|`` needs every robot to have one (its proof's ``|N_i| / |N_i| = 1``).
    """
    return local_pairwise_energy(positions, velocities, neighbours, coefficients).sum(-1)


# --------------------------------------------------------------------------------------------------
# unary energies


def position_tracking(
    positions: Tensor, target_position: Tensor, coefficients: GibbsCoefficients
) -> Tensor:
    """Position tracking energy ``psi_t = c_t1 (|p_i - p_c| - c_t2)``, ``[n_envs, n_agents]``.

    ``target_position`` is ``[n_envs, 2]``. Minimum ``-c_t1 c_t2`` at ``p_i = p_c`` (Section 5.2.3).
    """
    _check_vectors("positions", positions)
    p_c = _target("target_position", target_position, positions)
    k = coefficients
    return k.c_t1 * (torch.linalg.vector_norm(positions - p_c, dim=-1) - k.c_t2)


def motion_smoothness(
    velocities: Tensor, target_velocity: Tensor, coefficients: GibbsCoefficients
) -> Tensor:
    """Motion smoothness energy ``psi_k = c_k |v_i - v_c|^2``, ``[n_envs, n_agents]``.

    ``target_velocity`` is the flock's desired velocity ``v_c``, ``[n_envs, 2]`` (Section 5.2.3).
    """
    _check_vectors("velocities", velocities)
    v_c = _target("target_velocity", target_velocity, velocities)
    return coefficients.c_k * ((velocities - v_c) ** 2).sum(-1)


def control(actions: Tensor, coefficients: GibbsCoefficients) -> Tensor:
    """Control energy ``psi_c = c_c |a_i|^2`` of the acceleration action, ``[n_envs, n_agents]``.

    ``actions`` are the acceleration vectors ``a_i`` (a discrete action index is mapped to its
    vector ``M e_k``, or to ``-v_i`` / ``v_c - v_i``, before this is called). The report's footnote 2
    reads Zhang et al.'s ``c_c a_i^2`` as ``|a_i|^2``; so do we.
    """
    _check_vectors("actions", actions)
    return coefficients.c_c * (actions * actions).sum(-1)


def obstacle_avoidance(lidar: Tensor, coefficients: GibbsCoefficients) -> Tensor:
    """Obstacle avoidance energy psi_o of Section 5.2.3, ``[n_envs, n_agents]``.

    ``psi_o = c_o1 [1 - exp(-c_o2 min(0, d_oi - d_or))]^2`` with ``d_oi = min_k d_ik`` the shortest
    of the robot's LIDAR returns ``lidar[e, i, k]`` (shape ``[n_envs, n_agents, n_rays]``). It is 0
    for ``d_oi >= d_or`` and grows as the robot comes closer than the reaction distance ``d_or``.
    (The report's derivation says "for d_oi > d_or, however" where it means ``d_oi < d_or``.)
    """
    if not isinstance(lidar, Tensor) or lidar.dim() < 1 or lidar.shape[-1] == 0:
        raise ValueError("lidar must be a tensor [..., n_rays] with at least one ray")
    return _obstacle_well(lidar.amin(-1), coefficients)


def _obstacle_well(d_oi: Tensor, k: GibbsCoefficients) -> Tensor:
    """psi_o of the nearest obstacle's distance d_oi (see `obstacle_avoidance`)."""
    well = torch.expm1(-k.c_o2 * (d_oi - k.d_or).clamp_max(0.0))
    return k.c_o1 * well * well


def nearest_obstacle(
    lidar: Tensor,
    lidar_range: float,
    ray_angles: Tensor | None = None,
    ray_start: float = 0.0,
) -> tuple[Tensor, Tensor]:
    """The nearest obstacle as a robot's LIDAR sees it: offset ``p_oi`` and whether any ray hit.

    ``lidar`` is ``[n_envs, n_agents, n_rays]``; ray ``k`` points along ``e_k = (cos t_k, sin t_k)``
    with ``t_k = ray_angles[k]``, by default ``2 pi k / n_rays`` (Figure 5.1's directions; ray 0
    along +x). Rays start ``ray_start`` from the robot's centre (its radius for surface-cast LIDAR,
    0 for centre-cast). Returns ``offsets [n_envs, n_agents, 2] = (ray_start + d_ik*) e_k*``, the hit
    point of the shortest ray ``k*`` relative to the centre, and ``visible [n_envs, n_agents]``, true
    iff that ray returned less than ``lidar_range``.

    >>> offsets, visible = nearest_obstacle(torch.tensor([[[0.2, 0.1, 0.2, 0.2]]]), lidar_range=0.2)
    >>> offsets.round(decimals=6), visible
    (tensor([[[0.0000, 0.1000]]]), tensor([[True]]))
    """
    angles = _ray_angles(lidar, lidar_range, ray_angles, ray_start)
    _, offsets, visible = _nearest(lidar, lidar_range, angles, ray_start)
    return offsets, visible


def _ray_angles(
    lidar: Tensor, lidar_range: float, ray_angles: Tensor | None, ray_start: float
) -> Tensor:
    """`nearest_obstacle`'s checks; the ray angles as a tensor like ``lidar``."""
    if not isinstance(lidar, Tensor) or lidar.dim() != 3 or lidar.shape[-1] == 0:
        raise ValueError("lidar must be a tensor [n_envs, n_agents, n_rays] with at least one ray")
    if not lidar_range > 0:
        raise ValueError(f"lidar_range must be positive, got {lidar_range!r}")
    if not ray_start >= 0:
        raise ValueError(f"ray_start must be non-negative, got {ray_start!r}")
    n_rays = lidar.shape[-1]
    if ray_angles is None:
        return torch.arange(n_rays, dtype=lidar.dtype, device=lidar.device) * (2 * math.pi / n_rays)
    ray_angles = torch.as_tensor(ray_angles, dtype=lidar.dtype, device=lidar.device)
    if ray_angles.shape != (n_rays,):
        raise ValueError(f"ray_angles must have shape ({n_rays},), got {tuple(ray_angles.shape)}")
    return ray_angles


def _nearest(
    lidar: Tensor, lidar_range: float, ray_angles: Tensor, ray_start: float
) -> tuple[Tensor, Tensor, Tensor]:
    """`nearest_obstacle` on checked arguments, with the shortest reading d_oi first."""
    distance, ray = lidar.min(-1)
    angle = ray_angles[ray]
    reach = (distance + ray_start).unsqueeze(-1)
    offsets = torch.stack((torch.cos(angle), torch.sin(angle)), -1) * reach
    return distance, offsets, distance < lidar_range


def collision_aversion(
    velocities: Tensor,
    obstacle_offsets: Tensor,
    coefficients: GibbsCoefficients,
    visible: Tensor | None = None,
) -> Tensor:
    """Collision aversion energy psi_b of Section 5.2.3, ``[n_envs, n_agents]``.

    ``psi_b = c_b max(0, -v_oi . p_oi / |p_oi|^2)`` with ``p_oi = obstacle_offsets`` (nearest
    obstacle minus robot, ``[n_envs, n_agents, 2]``) and ``v_oi = 0 - v_i``: obstacles are fixed
    (the report's ``v_o,min = 0``), so this is ``c_b max(0, v_i . p_oi / |p_oi|^2)``, one over the
    time to reach the obstacle. Robots with ``visible`` false (no obstacle in sight) get 0; so do
    robots at ``p_oi = 0``. Same form as psi_v with the obstacle for robot j.
    """
    _check_vectors("velocities", velocities)
    _check_vectors("obstacle_offsets", obstacle_offsets, velocities)
    closing = (velocities * obstacle_offsets).sum(-1) / _safe_sq_norm(obstacle_offsets)
    psi = coefficients.c_b * closing.clamp_min(0.0)
    if visible is not None:
        if not isinstance(visible, Tensor) or visible.shape != psi.shape:
            raise ValueError(f"visible must be a bool tensor of shape {tuple(psi.shape)}")
        psi = torch.where(visible, psi, torch.zeros_like(psi))
    return psi


def unary_energy(inputs: EnergyInputs, coefficients: GibbsCoefficients | None = None) -> Tensor:
    """The total unary energy ``psi_u = psi_t + psi_k + psi_c + psi_o + psi_b``, ``[n_envs, n_agents]``.

    ``inputs.neighbours`` is not needed (None is fine): the unary terms are each robot's own.
    """
    k = GibbsCoefficients() if coefficients is None else coefficients
    return sum(_unary_terms(inputs, k).values())


def _unary_terms(
    inputs: EnergyInputs, k: GibbsCoefficients, compiled: bool = False
) -> dict[str, Tensor]:
    """The five unary terms; ``compiled``: by `flocking.kernels.unary_terms` (one pass)."""
    if not isinstance(inputs, EnergyInputs):
        raise TypeError(f"inputs must be an EnergyInputs, got {type(inputs).__name__}")
    p, v, a, lidar = inputs.positions, inputs.velocities, inputs.actions, inputs.lidar
    _check_vectors("positions", p)
    _check_vectors("velocities", v, p)
    _check_vectors("actions", a, p)
    _check_lidar(lidar, p)
    angles = _ray_angles(lidar, inputs.lidar_range, inputs.ray_angles, inputs.ray_start)
    if compiled:
        p_c = _target("target_position", inputs.target_position, p)
        v_c = _target("target_velocity", inputs.target_velocity, v)
        out = torch.empty(5, *p.shape[:2], dtype=p.dtype)
        consts = [k.c_t1, k.c_t2, k.c_k, k.c_c, k.c_o1, -k.c_o2, k.d_or, k.c_b]
        consts += [torch.finfo(p.dtype).tiny, inputs.lidar_range, inputs.ray_start]
        kernels.unary_terms(
            p.detach().contiguous().numpy(),
            v.detach().contiguous().numpy(),
            p_c.detach().reshape(-1, 2).contiguous().numpy(),
            v_c.detach().reshape(-1, 2).contiguous().numpy(),
            a.detach().contiguous().numpy(),
            lidar.detach().contiguous().numpy(),
            torch.cos(angles).contiguous().numpy(),
            torch.sin(angles).contiguous().numpy(),
            torch.tensor(consts, dtype=torch.float64).to(p.dtype).numpy(),
            out.numpy(),
        )
        return dict(zip(("psi_t", "psi_k", "psi_c", "psi_o", "psi_b"), out.unbind(0), strict=True))
    d_oi, offsets, visible = _nearest(lidar, inputs.lidar_range, angles, inputs.ray_start)
    return {
        "psi_t": position_tracking(p, inputs.target_position, k),
        "psi_k": motion_smoothness(v, inputs.target_velocity, k),
        "psi_c": control(a, k),
        "psi_o": _obstacle_well(d_oi, k),  # = obstacle_avoidance(lidar, k), one min fewer
        "psi_b": collision_aversion(v, offsets, k, visible),
    }


# --------------------------------------------------------------------------------------------------
# local rewards


def local_energy_terms(
    inputs: EnergyInputs,
    coefficients: GibbsCoefficients | None = None,
    compiled: bool | None = None,
) -> dict[str, Tensor]:
    """Each term of each robot's local energy, ``{name: [n_envs, n_agents]}``, for logging.

    Keys ``psi_t, psi_k, psi_c, psi_o, psi_b`` (unary) and ``psi_d, psi_v`` (pairwise, each the mean
    over the robot's neighbours, 0 without neighbours). Their sum is ``-log r_i``. Arguments as
    :func:`local_rewards`. ``compiled``: the pairwise means by `flocking.kernels.pairwise_means`
    (the same arithmetic over the pairs of N_i only; tests compare) instead of the tensor code
    below; None: wherever the kernel can run (CPU tensors of one dtype, no autograd).
    """
    k = GibbsCoefficients() if coefficients is None else coefficients
    if compiled is None and isinstance(inputs, EnergyInputs):
        tensors = [getattr(inputs, f.name) for f in fields(inputs)]
        compiled = kernels.usable(*(t for t in tensors if isinstance(t, Tensor)))
    terms = _unary_terms(inputs, k, bool(compiled))
    positions, velocities, neighbours = inputs.positions, inputs.velocities, inputs.neighbours
    if neighbours is None:
        raise ValueError("inputs.neighbours is needed for the pairwise terms")
    _check_neighbours(neighbours, positions)
    if compiled:  # flocking.kernels.pairwise_means: the pairs of N_i only, in one pass
        E, N = positions.shape[:2]
        psi_d = torch.empty(E, N, dtype=positions.dtype)
        psi_v = torch.empty(E, N, dtype=positions.dtype)
        scalar = psi_d.numpy().dtype.type
        kernels.pairwise_means(
            positions.detach().contiguous().numpy(),
            velocities.detach().contiguous().numpy(),
            neighbours.contiguous().numpy(),
            scalar(k.c_p1),
            scalar(-k.c_p2),
            scalar(k.d_r),
            scalar(k.c_v),
            scalar(torch.finfo(positions.dtype).tiny),
            psi_d.numpy(),
            psi_v.numpy(),
        )
        terms["psi_d"], terms["psi_v"] = psi_d, psi_v
        return terms
    psi_d, psi_v = _pairwise_terms(positions, velocities, k)
    count = neighbours.sum(-1).clamp_min(1).to(positions.dtype)
    zero = torch.zeros((), dtype=positions.dtype, device=positions.device)
    terms["psi_d"] = torch.where(neighbours, psi_d, zero).sum(-1) / count
    terms["psi_v"] = torch.where(neighbours, psi_v, zero).sum(-1) / count
    return terms


def _pairwise_terms(
    positions: Tensor, velocities: Tensor, k: GibbsCoefficients
) -> tuple[Tensor, Tensor]:
    """psi_d and psi_v ``[n_envs, n_agents, n_agents]`` of every ordered pair, coordinate by coordinate.

    The same arithmetic as `position_alignment` of ``sqrt(_safe_sq_norm(p_ji))`` and
    `velocity_alignment` of ``(p_ji, v_ji)`` (tests compare them), on x and y apart: broadcasts and
    sums over a last axis of size 2 are several times slower on CPU than these [E, N, N] operations,
    and they were most of a Gibbs step's reward cost.
    """
    px, py = positions[..., 0], positions[..., 1]
    vx, vy = velocities[..., 0], velocities[..., 1]
    dx, dy = px.unsqueeze(1) - px.unsqueeze(2), py.unsqueeze(1) - py.unsqueeze(2)  # p_ji
    dvx, dvy = vx.unsqueeze(1) - vx.unsqueeze(2), vy.unsqueeze(1) - vy.unsqueeze(2)  # v_ji
    sq = (dx * dx + dy * dy).clamp_min(torch.finfo(positions.dtype).tiny)
    psi_d = position_alignment(torch.sqrt(sq), k)
    closing = -(dvx * dx + dvy * dy) / sq
    return psi_d, k.c_v * closing.clamp_min(0.0)


def local_rewards(inputs: EnergyInputs, coefficients: GibbsCoefficients | None = None) -> Tensor:
    """The local rewards of Section 5.2.4, ``r_i = exp(-psi_u(o_i, a_i) - 1/|N_i| sum_j psi_p)``.

    ``inputs`` is an `EnergyInputs`; ``coefficients`` defaults to ``GibbsCoefficients()``.

    ==================  ===============================  ============================================
    inputs field        shape                            meaning
    ==================  ===============================  ============================================
    positions           [n_envs, n_agents, 2]            p_i
    velocities          [n_envs, n_agents, 2]            v_i
    target_position     [n_envs, 2]                      p_c
    target_velocity     [n_envs, 2]                      v_c, the flock's desired velocity
    actions             [n_envs, n_agents, 2]            a_i, the acceleration vectors chosen
    lidar               [n_envs, n_agents, n_rays]       obstacle-only LIDAR returns d_ik
    neighbours          [n_envs, n_agents, n_agents]     bool, [e, i, j] iff j in N_i (no self)
    lidar_range         float                            a return this long means "no hit"
    ray_angles          [n_rays] or None                 ray k's angle; default 2 pi k / n_rays
    ray_start           float                            rays' start from the centre (see module)
    ==================  ===============================  ============================================

    Returns ``[n_envs, n_agents]``, positive. A robot without neighbours has no pairwise term,
    ``r_i = exp(-psi_u)``. The product over robots is Section 5.2.4's approximate reward
    ``exp(-E_u - Ê_p)``. No report energy depends on the previous action, so none is taken.

    >>> p = torch.tensor([[[0.0, 0.0], [0.6, 0.0], [5.0, 5.0]]])
    >>> zeros = torch.zeros(1, 3, 2)
    >>> near = torch.tensor([[[False, True, False], [True, False, False], [False, False, False]]])
    >>> lidar = torch.full((1, 3, 12), 0.2)
    >>> r = local_rewards(EnergyInputs(p, zeros, p[:, 0], torch.zeros(1, 2), zeros, lidar, near))
    >>> k = GibbsCoefficients()
    >>> abs(float(r[0, 0]) - math.exp(k.c_t1 * k.c_t2 + k.c_p1)) < 1e-6  # on target, d_r from 1
    True
    >>> abs(float(r[0, 2]) - math.exp(-k.c_t1 * (math.hypot(5, 5) - k.c_t2))) < 1e-6  # isolated
    True
    """
    terms = local_energy_terms(inputs, coefficients)
    return torch.exp(-sum(terms.values()))
