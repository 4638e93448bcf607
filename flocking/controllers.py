"""Classical flocking controllers, no learning: Reynolds' boids and Olfati-Saber's algorithms.

Both map the world's state to accelerations ``[n_envs, n_agents, 2]``, batched over environments,
robots and obstacles (no Python loop over any of them), on the inputs' device and dtype, and clip
every component to the action bound ``[-3, 3]`` (Section 5.1's action space). They act through the
same ``FlockingEnv`` as a learned policy, through the one evaluation path of
``flocking.evaluation`` (``rollout``, ``evaluate_controllers``: the reference rows of Tables 6.1-6.2,
``python -m flocking.evaluation``).

The world's dynamics (``flocking.world``, VMAS's integrator) are ``v <- (1 - drag) v + dt a`` per
step. Olfati-Saber's law is designed for a frictionless double integrator ``dv/dt = u``; to give it
one we add the drag back, ``a = u + (drag / dt) v`` (``drag_compensation``), so a robot cruising at
speed ``s`` spends ``2.5 s`` of its bound 3 on drag (all of it at the terminal speed 1.2 m/s).

What they sense: unlike a learned policy, which sees only its observation (LIDAR of range 0.2),
these controllers read the true positions of their neighbours and of the obstacles within their own
ranges (Olfati-Saber: ``r = 0.72`` and ``r_beta = 0.5``; Reynolds: 1.0 and a 0.4 gap), as the
papers assume. That makes them a reference row, not a like-for-like competitor.

Inputs of every controller (a :class:`~typing.Protocol`, :class:`Controller`):

================== ================= ==============================================
positions          [E, N, 2]         robot centres p_i
velocities         [E, N, 2]         robot velocities v_i
obstacles          [E, O, 2]         obstacle centres (fixed, radius ``obstacle_radius``)
target_position    [E, 2]            the target p_c (Olfati-Saber's gamma-agent)
target_velocity    [E, 2]            its velocity v_c
================== ================= ==============================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import torch
from torch import Tensor

from flocking.geometry import offsets, relative

if TYPE_CHECKING:
    from flocking.config import FlockingConfig

__all__ = [
    "Controller",
    "OlfatiSaber",
    "Reynolds",
    "bump",
    "sigma_grad",
    "sigma_norm",
]


class Controller(Protocol):
    """Anything that maps the world's state to accelerations (see the module docstring)."""

    def __call__(
        self,
        positions: Tensor,
        velocities: Tensor,
        obstacles: Tensor,
        target_position: Tensor,
        target_velocity: Tensor,
    ) -> Tensor: ...


def _check(positions, velocities, obstacles, target_position, target_velocity) -> None:
    for name, x, dims in (
        ("positions", positions, 3),
        ("velocities", velocities, 3),
        ("obstacles", obstacles, 3),
        ("target_position", target_position, 2),
        ("target_velocity", target_velocity, 2),
    ):
        if not isinstance(x, Tensor) or x.dim() != dims or x.shape[-1] != 2:
            shape = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
            raise ValueError(
                f"{name} must be a [{'E, *' if dims == 3 else 'E'}, 2] tensor, got {shape}"
            )
        if x.shape[0] != positions.shape[0]:
            raise ValueError(
                f"{name} has {x.shape[0]} environments, positions {positions.shape[0]}"
            )
    if velocities.shape != positions.shape:
        raise ValueError(
            f"velocities {tuple(velocities.shape)} != positions {tuple(positions.shape)}"
        )
    inputs = {
        "positions": positions,
        "velocities": velocities,
        "obstacles": obstacles,
        "target_position": target_position,
        "target_velocity": target_velocity,
    }
    # one device sync for all five: a NaN or infinite input would give NaN accelerations
    finite = torch.stack([torch.isfinite(x).all() for x in inputs.values()])
    if not bool(finite.all()):
        bad = [name for name, ok in zip(inputs, finite.tolist(), strict=True) if not ok]
        raise ValueError(f"controller inputs must be finite; NaN or infinite values in {bad}")


# --------------------------------------------------------------------------------------------------
# Olfati-Saber (2006), "Flocking for multi-agent dynamic systems: algorithms and theory"


def sigma_norm(z: Tensor, eps: float) -> Tensor:
    """The sigma-norm ``|z|_s = (sqrt(1 + eps |z|^2) - 1) / eps`` over the last axis (eq. 8).

    Differentiable everywhere, unlike ``|z|``; ``|z|_s ~ |z|^2 / 2`` near 0 and ``~ |z| / sqrt(eps)``
    far away.

    >>> round(float(sigma_norm(torch.tensor([3.0, 4.0]), 0.1)), 6)
    8.708287
    """
    return (torch.sqrt(1 + eps * (z * z).sum(-1)) - 1) / eps


def sigma_grad(z: Tensor, eps: float) -> Tensor:
    """The gradient of the sigma-norm, ``z / sqrt(1 + eps |z|^2)`` (Olfati-Saber's ``n_ij``, eq. 23)."""
    return z / torch.sqrt(1 + eps * (z * z).sum(-1, keepdim=True))


def bump(z: Tensor, h: float) -> Tensor:
    """The bump function rho_h (eq. 10): 1 on [0, h), a cosine down to 0 on [h, 1], 0 beyond.

    >>> bump(torch.tensor([0.0, 0.1, 0.6, 1.0, 1.5]), 0.2)
    tensor([1.0000, 1.0000, 0.5000, 0.0000, 0.0000])
    """
    middle = 0.5 * (1 + torch.cos(math.pi * (z - h) / (1 - h)))
    return torch.where(z < h, torch.ones_like(z), torch.where(z <= 1, middle, torch.zeros_like(z)))


def _sigma_1(z: Tensor) -> Tensor:
    return z / torch.sqrt(1 + z * z)


@dataclass(frozen=True)
class OlfatiSaber:
    """Olfati-Saber's flocking algorithms 2 and 3 (2006, Sections VII-VIII), batched.

    ``u_i = u_i^alpha + u_i^beta + u_i^gamma`` with, writing ``|.|_s`` for the sigma-norm,
    ``n_ij = sigma_grad(p_j - p_i)`` and ``d_a = |d|_s, r_a = |r|_s``::

        u^alpha = c1_alpha sum_{j: |p_ji| < r} phi_alpha(|p_j - p_i|_s) n_ij
                + c2_alpha sum_j a_ij (v_j - v_i),            a_ij = rho_h(|p_j - p_i|_s / r_a)
        phi_alpha(z) = rho_h(z / r_a) phi(z - d_a),  phi(z) = ((a + b) sigma_1(z + c) + a - b) / 2
        u^beta  = c1_beta sum_k phi_beta(|q_ik - p_i|_s) n_ik + c2_beta sum_k b_ik (w_ik - v_i)
        phi_beta(z) = rho_h_beta(z / d_b) (sigma_1(z - d_b) - 1),   b_ik = rho_h_beta(|q_ik - p_i|_s / d_b)
        u^gamma = -c1_gamma sigma_1(p_i - p_c) - c2_gamma (v_i - v_c)

    with ``sigma_1(z) = z / sqrt(1 + |z|^2)`` and ``c = |a - b| / sqrt(4 ab)``. The beta-agent of
    obstacle ``k`` (centre ``y_k``, radius ``R``) is robot i's projection onto its surface,
    ``q_ik = mu p_i + (1 - mu) y_k`` with ``mu = R / |p_i - y_k|``, moving with ``w_ik = mu P v_i``,
    ``P = I - a a^T``, ``a = (p_i - y_k) / |p_i - y_k|``; it counts when ``|q_ik - p_i| < r_beta``.
    ``obstacles=False`` is algorithm 2 (no beta term); the default, algorithm 3.

    **Scale.** The sigma-norm and sigma_1 bend at lengths near 1 (``1/sqrt(eps)`` and 1), and the
    paper's flocks are spaced d = 7 apart. Our robots are spaced 0.6 m, where every term would be in
    its linear regime and the obstacle repulsion (which scales with ``|q_ik - p_i|``) would fade as a
    robot nears the surface. So the law runs in units of ``unit = 0.1 m``: positions and velocities
    are divided by ``unit``, the result multiplied by it. Distances below are in metres; the gains
    are the law's, in those units.

    Values (ours; the paper gives the ratios): desired spacing ``d = 0.6`` (the Gibbs d_r, Figure 5.2,
    i.e. 6 units, near the paper's 7) and ``r = 1.2 d`` (the paper's kappa); obstacle spacing
    ``d_beta = 0.25``, ``r_beta = 2 d_beta``. The paper requires ``c1_alpha < c1_gamma < c1_beta``
    only for its proofs' examples; we take ``c2 = 2 sqrt(c1)`` for the alpha and beta terms (critical
    damping) and ``c1_gamma / c2_gamma = 6`` so a lone robot approaches the target at
    ``unit * 6 = 0.6 m/s``.
    """

    d: float = 0.6
    r: float = 0.72
    d_beta: float = 0.25
    r_beta: float = 0.5
    unit: float = 0.1
    eps: float = 0.1
    a: float = 5.0
    b: float = 5.0
    h_alpha: float = 0.2
    h_beta: float = 0.9
    c1_alpha: float = 3.0
    c2_alpha: float = 2 * math.sqrt(3.0)
    c1_beta: float = 20.0
    c2_beta: float = 2 * math.sqrt(20.0)
    c1_gamma: float = 3.0
    c2_gamma: float = 0.5
    obstacles: bool = True
    obstacle_radius: float = 0.1
    action_bound: float = 3.0
    drag_compensation: float = 2.5  # drag / dt = 0.25 / 0.1

    def __post_init__(self) -> None:
        if not 0 < self.d < self.r:
            raise ValueError(f"need 0 < d < r, got d={self.d}, r={self.r}")
        if not 0 < self.d_beta < self.r_beta:
            raise ValueError(f"need 0 < d_beta < r_beta, got {self.d_beta}, {self.r_beta}")
        if not (0 < self.a <= self.b):
            raise ValueError(f"phi needs 0 < a <= b, got a={self.a}, b={self.b}")
        for name in ("h_alpha", "h_beta"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"{name} must be in (0, 1), got {getattr(self, name)}")
        for name in ("unit", "eps", "action_bound"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    @classmethod
    def from_config(cls, config: FlockingConfig, **overrides: float) -> OlfatiSaber:
        """Physical constants (obstacle radius, action bound, drag / dt) from a FlockingConfig."""
        kw = {
            "obstacle_radius": config.obstacle_radius,
            "action_bound": config.action_bound,
            "drag_compensation": config.drag / config.dt,
        }
        kw.update(overrides)
        return cls(**kw)

    # the three terms, each [E, N, 2] in m/s^2 from metres and m/s, exposed for tests
    def alpha(self, positions: Tensor, velocities: Tensor) -> Tensor:
        """``u^alpha``: spacing (gradient of the pairwise potential) plus velocity consensus."""
        q, v = positions / self.unit, velocities / self.unit
        p_ji, dist = offsets(q, q)  # [e, i, j] = q_j - q_i
        v_ji = relative(v)  # v_j - v_i
        eye = torch.eye(q.shape[1], dtype=torch.bool, device=q.device)
        near = (dist < self.r / self.unit) & ~eye
        r_a = self._sn(self.r / self.unit)
        d_a = self._sn(self.d / self.unit)
        z = sigma_norm(p_ji, self.eps)
        c = abs(self.a - self.b) / math.sqrt(4 * self.a * self.b)
        phi = 0.5 * ((self.a + self.b) * _sigma_1(z - d_a + c) + (self.a - self.b))
        rho = bump(z / r_a, self.h_alpha) * near
        gradient = ((rho * phi).unsqueeze(-1) * sigma_grad(p_ji, self.eps)).sum(2)
        consensus = (rho.unsqueeze(-1) * v_ji).sum(2)
        return self.unit * (self.c1_alpha * gradient + self.c2_alpha * consensus)

    def beta(self, positions: Tensor, velocities: Tensor, obstacles: Tensor) -> Tensor:
        """``u^beta``: repulsion from, and velocity matching with, the obstacles' beta-agents."""
        if obstacles.shape[1] == 0:
            return torch.zeros_like(positions)
        q, v, y = positions / self.unit, velocities / self.unit, obstacles / self.unit
        y_q, dist = offsets(q, y)  # y_k - q_i, [E, N, O, 2]
        dist = dist.clamp_min(1e-9)
        away = -y_q / dist.unsqueeze(-1)  # a = (q_i - y_k) / |q_i - y_k|
        mu = (self.obstacle_radius / self.unit / dist).clamp_max(1.0)
        beta_q = mu.unsqueeze(-1) * q.unsqueeze(2) + (1 - mu).unsqueeze(-1) * y.unsqueeze(1)
        vi = v.unsqueeze(2)
        beta_v = mu.unsqueeze(-1) * (vi - (vi * away).sum(-1, keepdim=True) * away)  # mu P v_i
        offset = beta_q - q.unsqueeze(2)  # q_ik - q_i
        near = torch.sqrt((offset * offset).sum(-1)) < self.r_beta / self.unit
        d_b = self._sn(self.d_beta / self.unit)
        z = sigma_norm(offset, self.eps)
        rho = bump(z / d_b, self.h_beta) * near
        phi_beta = rho * (_sigma_1(z - d_b) - 1)
        repulsion = (phi_beta.unsqueeze(-1) * sigma_grad(offset, self.eps)).sum(2)
        matching = (rho.unsqueeze(-1) * (beta_v - vi)).sum(2)
        return self.unit * (self.c1_beta * repulsion + self.c2_beta * matching)

    def gamma(
        self,
        positions: Tensor,
        velocities: Tensor,
        target_position: Tensor,
        target_velocity: Tensor,
    ) -> Tensor:
        """``u^gamma``: navigational feedback to the gamma-agent (the target)."""
        e = (positions - target_position.unsqueeze(1)) / self.unit
        s1 = e / torch.sqrt(1 + (e * e).sum(-1, keepdim=True))
        dv = (velocities - target_velocity.unsqueeze(1)) / self.unit
        return self.unit * (-self.c1_gamma * s1 - self.c2_gamma * dv)

    def __call__(
        self,
        positions: Tensor,
        velocities: Tensor,
        obstacles: Tensor,
        target_position: Tensor,
        target_velocity: Tensor,
    ) -> Tensor:
        _check(positions, velocities, obstacles, target_position, target_velocity)
        u = self.alpha(positions, velocities) + self.gamma(
            positions, velocities, target_position, target_velocity
        )
        if self.obstacles:
            u = u + self.beta(positions, velocities, obstacles)
        u = u + self.drag_compensation * velocities
        return u.clamp(-self.action_bound, self.action_bound)

    def _sn(self, x: float) -> float:
        return (math.sqrt(1 + self.eps * x * x) - 1) / self.eps


# --------------------------------------------------------------------------------------------------
# Reynolds (1987), "Flocks, herds and schools: a distributed behavioral model"


@dataclass(frozen=True)
class Reynolds:
    """Reynolds' three rules, plus seeking the target and steering clear of obstacles, batched.

    Each robot sees the robots within ``radius`` (its neighbours ``N_i``) and the obstacles whose
    surface is within ``obstacle_range``; with ``u_ij = (p_i - p_j) / |p_i - p_j|``::

        separation  sum_{j in N_i, |p_ij| < d_sep} u_ij (1 / |p_ij| - 1 / d_sep)   push apart, harder when close
        alignment   mean_{j in N_i} v_j - v_i                                     match the neighbours' velocity
        cohesion    mean_{j in N_i} p_j - p_i                                     move to their centre
        seeking     s * (p_c - p_i) / max(|p_c - p_i|, s * tau) + v_c - v_i       arrive at the target
        avoidance   sum_k u_ik (1 / g_ik - 1 / obstacle_range), g_ik < obstacle_range  (g: surface gap)

    ``a = w_sep sep + w_ali ali + w_coh coh + w_seek seek + w_avoid avoid + (drag / dt) v``,
    clipped to the bound. Seeking asks for speed ``cruise_speed`` far from the target and slows
    linearly within ``cruise_speed * tau`` of it (Reynolds' "arrival"). Robots without neighbours
    have no alignment or cohesion term. The weights are ours, tuned so the default scenario keeps
    robots apart (separation below ``d_sep = 0.4``) while the flock converges on the target.
    """

    radius: float = 1.0
    d_sep: float = 0.4
    obstacle_range: float = 0.4
    cruise_speed: float = 0.8
    tau: float = 1.0
    w_sep: float = 1.5
    w_ali: float = 1.0
    w_coh: float = 0.5
    w_seek: float = 2.0
    w_avoid: float = 1.5
    agent_radius: float = 0.05
    obstacle_radius: float = 0.1
    action_bound: float = 3.0
    drag_compensation: float = 2.5

    def __post_init__(self) -> None:
        for name in ("radius", "d_sep", "obstacle_range", "cruise_speed", "tau", "action_bound"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    @classmethod
    def from_config(cls, config: FlockingConfig, **overrides: float) -> Reynolds:
        """Physical constants (radii, action bound, drag / dt) from a FlockingConfig."""
        kw = {
            "agent_radius": config.agent_radius,
            "obstacle_radius": config.obstacle_radius,
            "action_bound": config.action_bound,
            "drag_compensation": config.drag / config.dt,
        }
        kw.update(overrides)
        return cls(**kw)

    def rules(
        self,
        positions: Tensor,
        velocities: Tensor,
        obstacles: Tensor,
        target_position: Tensor,
        target_velocity: Tensor,
    ) -> dict[str, Tensor]:
        """Each rule's unweighted steering ``[E, N, 2]``: separation, alignment, cohesion, seeking,
        avoidance."""
        p_ji, dist = offsets(positions, positions)  # p_j - p_i
        eye = torch.eye(positions.shape[1], dtype=torch.bool, device=positions.device)
        near = (dist < self.radius) & ~eye
        count = near.sum(-1, keepdim=True)
        safe = dist.clamp_min(1e-9)
        close = near & (dist < self.d_sep)
        push = torch.where(close, 1 / safe - 1 / self.d_sep, torch.zeros_like(dist))
        separation = (-p_ji / safe.unsqueeze(-1) * push.unsqueeze(-1)).sum(2)
        mean_v = (near.unsqueeze(-1) * velocities.unsqueeze(1)).sum(2) / count.clamp_min(1)
        mean_p = (near.unsqueeze(-1) * p_ji).sum(2) / count.clamp_min(1)
        has = count > 0
        alignment = torch.where(has, mean_v - velocities, torch.zeros_like(velocities))
        cohesion = torch.where(has, mean_p, torch.zeros_like(positions))
        to_target = target_position.unsqueeze(1) - positions
        far = torch.sqrt((to_target * to_target).sum(-1, keepdim=True))
        slow = self.cruise_speed * self.tau
        seeking = (
            self.cruise_speed * to_target / far.clamp_min(slow)
            + target_velocity.unsqueeze(1)
            - velocities
        )
        if obstacles.shape[1]:
            y_p, d_o = offsets(positions, obstacles)
            gap = (d_o - self.agent_radius - self.obstacle_radius).clamp_min(1e-3)
            inside = gap < self.obstacle_range
            force = torch.where(inside, 1 / gap - 1 / self.obstacle_range, torch.zeros_like(gap))
            avoidance = (-y_p / d_o.clamp_min(1e-9).unsqueeze(-1) * force.unsqueeze(-1)).sum(2)
        else:
            avoidance = torch.zeros_like(positions)
        return {
            "separation": separation,
            "alignment": alignment,
            "cohesion": cohesion,
            "seeking": seeking,
            "avoidance": avoidance,
        }

    def __call__(
        self,
        positions: Tensor,
        velocities: Tensor,
        obstacles: Tensor,
        target_position: Tensor,
        target_velocity: Tensor,
    ) -> Tensor:
        _check(positions, velocities, obstacles, target_position, target_velocity)
        r = self.rules(positions, velocities, obstacles, target_position, target_velocity)
        a = (
            self.w_sep * r["separation"]
            + self.w_ali * r["alignment"]
            + self.w_coh * r["cohesion"]
            + self.w_seek * r["seeking"]
            + self.w_avoid * r["avoidance"]
            + self.drag_compensation * velocities
        )
        return a.clamp(-self.action_bound, self.action_bound)
