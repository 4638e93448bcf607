"""Reward schemes: the simple potential-based scheme of Section 5.1.1 and the Gibbs scheme of §5.2.4.

A `RewardScheme` turns one step's `RewardInputs` (state after the step, LIDAR, actions,
neighbourhoods) into named per-robot terms (`RewardScheme.terms`, ``{name: [n_envs, n_agents]}``)
and combines them into rewards ``[n_envs, n_agents]`` (`RewardScheme.combine`; the default is their
sum). Calling a scheme returns both, ``rewards, terms = scheme(inputs)``; `flocking.env.FlockingEnv`
puts the terms in ``info["reward_terms"]`` for every scheme, a user's own included. Schemes that
need the previous step (potential rewards) keep it themselves and are told about resets through
`RewardScheme.reset`, so a student can swap schemes without touching the world, the sensors or the
environment.

A scheme of one's own needs only ``terms``::

    class Spread(RewardScheme):
        name = "spread"
        def terms(self, inputs):
            d = inputs.distances.masked_fill(inputs.neighbours.logical_not(), 0.0)
            return {"spacing": d.sum(-1), "collision": -inputs.collided.float()}

Simple scheme (report §5.1.1; constants §6.1), for robot i at step t::

    R^c_i = −δ_c · #{l : o_il,t ∈ (−tol, tol)}                         collisions seen by LIDAR
    R^p_i = δ_p · (|p_i,t−1 − p_c,t−1| − |p_i,t − p_c,t|)                potential tracking
    R^d_i = δ_d/(n−1) · (Σ_{j≠i} (d_ij,t−1 − d_r)² − Σ_{j≠i} (d_ij,t − d_r)²)   distance to others
    R_i   = R^c_i + R^p_i + R^d_i

with δ_c = 0.4, δ_p = 1, δ_d = 2, d_r = 0.1, tol = 0.005 and o_il the LIDAR that sees robots and
obstacles. On the sign of δ_c: §5.1.1 defines R^c with a leading minus and requires δ_c > 0, and
§6.1 lists "δ_c = −0.4". Substituted into the formula, −0.4 would make R^c = +0.4 per ray touching
something, a reward for colliding. VMAS's flocking scenario adds its ``collision_reward`` (−0.1 by
default) directly, so the code's −0.4 is the reward per hit and the formula's constant is
δ_c = +0.4; `FlockingConfig` stores +0.4 and rejects negative values. With a single robot (n = 1)
R^d has no pairs and is 0. The target is not one of the "others" (VMAS's stock shaping includes it).

Gibbs scheme (report §5.2.4): r_i = exp(−ψ_u(o_i, a_i) − 1/|N_i| Σ_{j∈N_i} ψ_p(o_i, o_j)). Its terms
are the energies ψ_t, ψ_k, ψ_c, ψ_o, ψ_b (unary) and ψ_d, ψ_v (pairwise, averaged over N_i) of
``flocking.energies.local_energy_terms``; ``combine`` is exp(−Σ terms).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch
from torch import Tensor

from flocking import kernels
from flocking.config import FlockingConfig
from flocking.energies import EnergyInputs, GibbsCoefficients, local_energy_terms
from flocking.metrics import neighbour_alignment

__all__ = [
    "RewardInputs",
    "RewardScheme",
    "SimpleReward",
    "GibbsReward",
    "make_reward_scheme",
]


@dataclass(frozen=True)
class RewardInputs:
    """Everything a reward scheme may use at one step (shapes over E envs, N robots).

    ========================= ================= =============================================
    field                     shape             meaning
    ========================= ================= =============================================
    positions                 [E, N, 2]         p_i,t
    velocities                [E, N, 2]         v_i,t
    target_position           [E, 2]            p_c,t
    target_velocity           [E, 2]            v_c,t
    accelerations             [E, N, 2]         a_i, the accelerations applied this step
    lidar                     [E, N, l]         the scheme's LIDAR (simple: robots + obstacles)
    distances                 [E, N, N]         d_ij,t = |p_i,t − p_j,t| (0 on the diagonal)
    neighbours                [E, N, N] bool    j ∈ N_i (|p_i − p_j| < d_in, j ≠ i)
    collided                  [E, N] bool       contact this step (flocking.world)
    compiled                  bool or None      kernels or tensor code (None: kernels on CPU)
    ========================= ================= =============================================
    """

    positions: Tensor
    velocities: Tensor
    target_position: Tensor
    target_velocity: Tensor
    accelerations: Tensor
    lidar: Tensor
    distances: Tensor
    neighbours: Tensor
    collided: Tensor
    # True / False: compute with the compiled kernels (flocking.kernels) / the tensor code; None:
    # the kernels wherever they can run. FlockingEnv passes its world's ``compiled``.
    compiled: bool | None = None


class RewardScheme(ABC):
    """Interface of a reward scheme. ``lidar_sees_robots`` tells the env which LIDAR to give it.

    Subclasses implement `terms`; `combine` (default: the sum of the terms) makes the reward.
    ``scheme(inputs)`` returns ``(rewards, terms)``.
    """

    name: str = "abstract"
    lidar_sees_robots: bool = True
    # The interface FlockingEnv offers with this scheme unless told otherwise (its ``actions`` and
    # ``observations`` arguments): the simple scheme's by default, the Gibbs scheme's for GibbsReward.
    actions: str = "continuous"
    observations: str = "vector"

    def __init__(self, config: FlockingConfig) -> None:
        self.config = config

    def reset(self, inputs: RewardInputs, env_mask: Tensor | None = None) -> None:  # noqa: B027
        """Called after (partial) resets with the new initial state; default: nothing to remember."""

    @abstractmethod
    def terms(self, inputs: RewardInputs) -> dict[str, Tensor]:
        """The scheme's named per-robot terms ``{name: [E, N]}`` for the step that led to ``inputs``."""

    def combine(self, terms: dict[str, Tensor]) -> Tensor:
        """Rewards ``[E, N]`` from the terms; default: their sum."""
        return sum(terms.values())  # type: ignore[return-value]

    def __call__(self, inputs: RewardInputs) -> tuple[Tensor, dict[str, Tensor]]:
        """``(rewards [E, N], terms)`` for the step that led to ``inputs``."""
        terms = self.terms(inputs)
        if not terms:
            raise ValueError(f"reward scheme {self.name!r} returned no terms")
        return self.combine(terms), terms


class SimpleReward(RewardScheme):
    """The simple scheme of §5.1.1 (see the module docstring for the formulas and δ_c's sign).

    >>> import torch
    >>> cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    >>> def inputs(p):
    ...     d = torch.cdist(p, p)
    ...     z = torch.zeros_like(p)
    ...     return RewardInputs(p, z, torch.zeros(1, 2), torch.zeros(1, 2), z,
    ...                         torch.full((1, 2, 12), 0.2), d, d < 1, torch.zeros(1, 2, dtype=bool))
    >>> scheme = SimpleReward(cfg)
    >>> scheme.reset(inputs(torch.tensor([[[-1.0, 0.0], [1.0, 0.0]]])))
    >>> rewards, terms = scheme(inputs(torch.tensor([[[-0.5, 0.0], [1.0, 0.0]]])))
    >>> rewards  # robot 0 moved 0.5 m closer
    tensor([[3.8000, 3.3000]])
    >>> sorted(terms)
    ['collision', 'distance', 'tracking']
    """

    name = "simple"
    lidar_sees_robots = True

    def __init__(self, config: FlockingConfig) -> None:
        super().__init__(config)
        self._prev_target_dist: Tensor | None = None
        self._prev_spacing: Tensor | None = None

    def _potentials(self, inputs: RewardInputs) -> tuple[Tensor, Tensor, Tensor]:
        """(|p_i − p_c|, Σ_{j≠i} (d_ij − d_r)², #{l : |o_il| < tol}), each ``[E, N]``.

        On CPU one compiled pass (`flocking.kernels.simple_potentials`, tested equal to the
        tensor code below, which runs elsewhere and when ``inputs.compiled`` is False).
        """
        cfg = self.config
        p, target, d, lidar = (
            inputs.positions,
            inputs.target_position,
            inputs.distances,
            inputs.lidar,
        )
        compiled = inputs.compiled
        if compiled is None:
            compiled = kernels.usable(p, target, d, lidar)
        if compiled:
            E, N = p.shape[:2]
            to_target, spacing = torch.empty(E, N, dtype=p.dtype), torch.empty(E, N, dtype=p.dtype)
            hits = torch.empty(E, N, dtype=torch.int64)
            scalar = to_target.numpy().dtype.type
            kernels.simple_potentials(
                p.contiguous().numpy(),
                target.contiguous().numpy(),
                d.contiguous().numpy(),
                lidar.contiguous().numpy(),
                scalar(cfg.desired_distance),
                scalar(cfg.rc_lidar_tolerance),
                to_target.numpy(),
                spacing.numpy(),
                hits.numpy(),
            )
            return to_target, spacing, hits
        to_target = torch.linalg.vector_norm(p - target.unsqueeze(1), dim=-1)
        err = (d - cfg.desired_distance) ** 2
        eye = torch.eye(p.shape[1], dtype=torch.bool, device=err.device)
        spacing = err.masked_fill(eye, 0.0).sum(-1)  # Σ_{j≠i} (d_ij − d_r)²
        hits = (lidar.abs() < cfg.rc_lidar_tolerance).sum(-1)  # o_il ∈ (−tol, tol)
        return to_target, spacing, hits

    def reset(self, inputs: RewardInputs, env_mask: Tensor | None = None) -> None:
        to_target, spacing, _ = self._potentials(inputs)
        if env_mask is None or self._prev_target_dist is None:
            self._prev_target_dist, self._prev_spacing = to_target, spacing
        else:
            m = env_mask.unsqueeze(-1)
            self._prev_target_dist = torch.where(m, to_target, self._prev_target_dist)
            self._prev_spacing = torch.where(m, spacing, self._prev_spacing)

    def terms(self, inputs: RewardInputs) -> dict[str, Tensor]:
        """R^c, R^p, R^d separately (``[E, N]`` each); advances the stored potentials."""
        if self._prev_target_dist is None or self._prev_spacing is None:
            raise RuntimeError("SimpleReward.reset must be called before the first step")
        cfg = self.config
        to_target, spacing, hits = self._potentials(inputs)
        r_c = -cfg.delta_c * hits.to(to_target.dtype)
        r_p = cfg.delta_p * (self._prev_target_dist - to_target)
        N = inputs.positions.shape[1]
        r_d = (
            cfg.delta_d / (N - 1) * (self._prev_spacing - spacing)
            if N > 1
            else torch.zeros_like(r_p)
        )
        self._prev_target_dist, self._prev_spacing = to_target, spacing
        return {"collision": r_c, "tracking": r_p, "distance": r_d}


class GibbsReward(RewardScheme):
    """The Gibbs local rewards of §5.2.4: terms ψ_t … ψ_v, reward ``exp(−Σ terms)``.

    Args:
        config: the scenario (LIDAR range, ray start and directions are passed on).
        coefficients: the energies' coefficients; default ``GibbsCoefficients()``.
        contact_energy: ours, not the report's: a unary energy ``ψ_x = contact_energy · 1[contact]``
            (term ``"psi_x"``) for a robot touching a robot or an obstacle this step
            (``RewardInputs.collided``, Definition 6.1's collisions). The report's energies price a
            contact only through the Morse walls, averaged over the neighbourhood; this names the
            event the success rate counts. Default 0: the report's scheme, without the term.
        alignment_energy: ours, not the report's: ``ψ_a = alignment_energy · (1 − 1/|N_i| Σ_{j ∈ N_i}
            cos(v_i, v_j))`` (term ``"psi_a"``, 0 without neighbours), the heading disagreement that
            flocking order (Definition 6.2) averages; a robot at rest has no heading (cosine 0, as in
            the metric). The report's ψ_k matches each velocity to v_c, whose 0.08 m/s leaves the
            heading of a robot hovering at the target to noise. Default 0.
        isolation_energy: ours, not the report's: ``ψ_n = isolation_energy · 1[N_i = ∅]`` (term
            ``"psi_n"``), a unary energy for a robot with no neighbour within ``interaction_range``.
            Every pairwise energy of §5.2.3 is averaged over N_i and so is 0 for a robot alone:
            where the neighbourhood's energies are positive on average (closing speeds, heading
            disagreement), leaving it is a minimum, and learned flocks disperse just beyond
            d_in (issue 21: nearest robot 1.07 m, d_in = 1 m). Default 0.
        tracking_floor: ours, not the report's: ψ_t = c_t1 · max(|p_i − p_c| − c_t2, 0), no pull
            within c_t2 of the target. The report's ψ_t = c_t1 (|p_i − p_c| − c_t2) pulls every
            robot towards the target's point with the same force however many robots are already
            there, while the Morse repulsion is averaged over N_i (Ê_p): in a flock of 30 the pull
            beats the repulsion and the robots pile onto the target. Default False.
        form: ``"exp"`` (the report's r_i = exp(−E_i)) or ``"log"`` (ours: log r_i = −E_i). The log
            is a monotone map of each step's global reward, log r̂ = Σ_i log r_i = −Ê, so both share
            §5.2.4's per-step maximiser; but exp(−E) lies in (0, 1], so a contact can cost at most one
            step's reward, however high its energy, while −E keeps the energies' scale (a contact at
            energy 12 costs 12).
    """

    name = "gibbs"
    lidar_sees_robots = False
    actions = "discrete"
    observations = "neighbourhood"

    def __init__(
        self,
        config: FlockingConfig,
        coefficients: GibbsCoefficients | None = None,
        contact_energy: float = 0.0,
        form: str = "exp",
        alignment_energy: float = 0.0,
        tracking_floor: bool = False,
        isolation_energy: float = 0.0,
    ) -> None:
        super().__init__(config)
        self.tracking_floor = bool(tracking_floor)
        if not (isinstance(isolation_energy, int | float) and 0 <= isolation_energy < math.inf):
            raise ValueError(f"isolation_energy must be finite and >= 0, got {isolation_energy!r}")
        self.isolation_energy = float(isolation_energy)
        if not (isinstance(alignment_energy, int | float) and 0 <= alignment_energy < math.inf):
            raise ValueError(f"alignment_energy must be finite and >= 0, got {alignment_energy!r}")
        self.alignment_energy = float(alignment_energy)
        if form not in ("exp", "log"):
            raise ValueError(f"form must be 'exp' or 'log', got {form!r}")
        self.form = form
        if not (isinstance(contact_energy, int | float) and 0 <= contact_energy < math.inf):
            raise ValueError(f"contact_energy must be finite and >= 0, got {contact_energy!r}")
        self.contact_energy = float(contact_energy)
        if coefficients is not None and not isinstance(coefficients, GibbsCoefficients):
            raise TypeError(
                f"coefficients must be a GibbsCoefficients, got {type(coefficients).__name__}"
            )
        self.coefficients = coefficients if coefficients is not None else GibbsCoefficients()
        # the ray directions of flocking.sensors: θ_k = 2πk/l
        self._angles = torch.arange(config.lidar_rays, dtype=torch.float64) * (
            2 * torch.pi / config.lidar_rays
        )

    def terms(self, inputs: RewardInputs) -> dict[str, Tensor]:
        cfg = self.config
        energy_inputs = EnergyInputs(
            inputs.positions,
            inputs.velocities,
            inputs.target_position,
            inputs.target_velocity,
            inputs.accelerations,
            inputs.lidar,
            inputs.neighbours,
            lidar_range=cfg.lidar_range,
            ray_angles=self._angles.to(
                device=inputs.positions.device, dtype=inputs.positions.dtype
            ),
            ray_start=cfg.agent_radius if cfg.lidar_from_surface else 0.0,
        )
        terms = local_energy_terms(energy_inputs, self.coefficients, inputs.compiled)
        if self.tracking_floor:
            terms["psi_t"] = terms["psi_t"].clamp_min(0.0)
        if self.contact_energy:
            terms["psi_x"] = self.contact_energy * inputs.collided.to(inputs.positions.dtype)
        if self.alignment_energy:
            mean_cos, has = neighbour_alignment(inputs.velocities, inputs.neighbours)
            terms["psi_a"] = self.alignment_energy * torch.where(has, 1.0 - mean_cos, 0.0)
        if self.isolation_energy:
            N = inputs.neighbours.shape[-1]
            eye = torch.eye(N, dtype=torch.bool, device=inputs.neighbours.device)
            alone = ~(inputs.neighbours & ~eye).any(-1)
            terms["psi_n"] = self.isolation_energy * alone.to(inputs.positions.dtype)
        return terms

    def combine(self, terms: dict[str, Tensor]) -> Tensor:
        """r_i = exp(−ψ_u(o_i, a_i) − 1/|N_i| Σ_j ψ_p(o_i, o_j)) (§5.2.4), or its log."""
        energy = sum(terms.values())
        return -energy if self.form == "log" else torch.exp(-energy)


def make_reward_scheme(
    reward: str | RewardScheme,
    config: FlockingConfig,
    coefficients: GibbsCoefficients | None = None,
) -> RewardScheme:
    """``"simple"`` → `SimpleReward`, ``"gibbs"`` → `GibbsReward`; a `RewardScheme` passes through."""
    if isinstance(reward, RewardScheme):
        if coefficients is not None:
            raise ValueError("coefficients are for reward='gibbs'; a RewardScheme carries its own")
        return reward
    if reward == "simple":
        if coefficients is not None:
            raise ValueError("coefficients are for reward='gibbs', not the simple scheme")
        return SimpleReward(config)
    if reward == "gibbs":
        return GibbsReward(config, coefficients)
    raise ValueError(f"reward must be 'simple', 'gibbs' or a RewardScheme, got {reward!r}")
