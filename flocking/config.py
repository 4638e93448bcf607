"""Every constant of the flocking simulator, with where it comes from (Sections 5.1, 5.2 and 6.1).

`FlockingConfig` is a frozen dataclass: one object describes a scenario completely, so an experiment
is reproducible from ``(config, seed)``. Each field's comment names its source:

- **report §6.1** — the arena, the spawn boxes, the target's motion, T, and the simple scheme's
  hyperparameters (δ_c, δ_p, δ_d, d_r);
- **report §5.1 / §5.2** — the action bound 3, the 12 LIDAR rays of range 0.2, the (−0.005, 0.005)
  LIDAR collision test, the Gibbs action set;
- **VMAS** — the report trained in VMAS 1.5.2's ``flocking`` scenario and is silent on the physics, so
  radii, time step, drag and substeps are VMAS's values (``vmas/scenarios/flocking.py`` and
  ``vmas/simulator/core.py``);
- **ours** — values neither source gives (interaction range, neighbour cap, Gibbs magnitudes, spawn
  clearance, edge behaviour); the comment says why that value.

Dynamics in one line (VMAS's integrator, actions are accelerations, so the mass is irrelevant):
per step ``v ← (1 − drag)·v`` once, then ``substeps`` times ``v ← v + a·h; p ← p + v·h`` with
``h = dt / substeps``. A constant action ``a`` therefore settles at speed ``0.4·|a|`` for dt 0.1 and
drag 0.25 (from ``v = 0.75·v + 0.1·a``): 1.2 m/s for |a| = 3, 0.08 m/s for the target's 0.2.

>>> cfg = FlockingConfig(n_agents=5, n_obstacles=20)
>>> cfg.n_gibbs_actions            # 3 magnitudes x 12 directions + {-v_i, v_c - v_i}
38
>>> round(cfg.terminal_speed(3.0), 6)
1.2
>>> FlockingConfig(delta_c=-0.4)
Traceback (most recent call last):
...
ValueError: delta_c must be > 0 ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["FlockingConfig", "REPORT_CONFIGURATIONS"]

# The seven (robots, obstacles) pairs evaluated in Tables 6.1 and 6.2 of the report.
REPORT_CONFIGURATIONS: tuple[tuple[int, int], ...] = (
    (5, 10),
    (5, 20),
    (5, 50),
    (10, 10),
    (10, 20),
    (10, 50),
    (30, 50),
)


def _check_box(name: str, box: tuple[float, float]) -> None:
    if len(box) != 2 or not all(math.isfinite(float(v)) for v in box) or not box[0] < box[1]:
        raise ValueError(f"{name} must be a finite interval (low, high) with low < high, got {box}")


def _oler_bound(width: float, height: float, spacing: float) -> int:
    """At most this many points at mutual distances >= spacing fit in a width x height rectangle.

    Oler's inequality (1961) for a convex region of area A and perimeter P, points at mutual
    distance >= 1: n <= (2/sqrt(3))·A + P/2 + 1; here scaled to the spacing.
    """
    area, perimeter = width * height / spacing**2, 2 * (width + height) / spacing
    return math.floor(2 / math.sqrt(3) * area + perimeter / 2 + 1 + 1e-9)


@dataclass(frozen=True)
class FlockingConfig:
    """Constants of one flocking scenario (units: metres, seconds; see the module docstring)."""

    # --- population (report §6.2: 5, 10, 30 robots; 10, 20, 50 obstacles; any count works) -------
    n_agents: int = 10
    n_obstacles: int = 10

    # --- arena and spawning (report §6.1) -------------------------------------------------------
    # The arena is [-arena_half_size, arena_half_size]^2 = [-7.5, 7.5]^2 (15 m x 15 m, as Zhang et al.)
    arena_half_size: float = 7.5
    # Obstacle centres ~ uniform on [-3.5, 3.5] x [-7.5, 7.5] (report §6.1).
    obstacle_spawn_x: tuple[float, float] = (-3.5, 3.5)
    obstacle_spawn_y: tuple[float, float] = (-7.5, 7.5)
    # Robot centres ~ uniform on [-7.5, -4.5] x [-7.5, 7.5] (report §6.1), without overlap.
    agent_spawn_x: tuple[float, float] = (-7.5, -4.5)
    agent_spawn_y: tuple[float, float] = (-7.5, 7.5)
    # Ours: minimum surface gap between any two spawned bodies. It exceeds collision_tolerance so no
    # robot starts "collided"; 0.05 (one robot radius) keeps the spawn as uniform as possible.
    # Obstacles are also spawned apart from each other (VMAS does the same, min distance 0.15).
    spawn_clearance: float = 0.05
    # Ours: rounds of vectorised rejection sampling before spawning gives up with an error.
    spawn_max_rounds: int = 200

    # --- the target (report §6.1) ---------------------------------------------------------------
    # Starts at (0, 0) and is driven every step by the constant acceleration (0.2, 0) through the
    # same dynamics as the robots (drag included), so it settles at 0.08 m/s and travels about 3.9 m
    # in T = 500 steps: it stays inside the arena. It is a point: nothing collides with it.
    target_start: tuple[float, float] = (0.0, 0.0)
    target_acceleration: tuple[float, float] = (0.2, 0.0)

    # --- episode (report §6.1: T = 500, as Zhang et al.) -----------------------------------------
    episode_length: int = 500

    # --- bodies and physics (VMAS flocking scenario; the report is silent) -----------------------
    agent_radius: float = 0.05  # VMAS Agent default Sphere radius
    obstacle_radius: float = 0.1  # VMAS flocking: Landmark(shape=Sphere(radius=0.1))
    dt: float = 0.1  # VMAS World default
    drag: float = 0.25  # VMAS World default, applied once per step
    substeps: int = 5  # VMAS flocking: World(..., substeps=5)
    # Ours: optional speed cap |v| <= max_speed after each substep (VMAS: Agent.max_speed=None).
    max_speed: float | None = None
    # Ours: the contact solver (flocking.world) projects overlapping bodies apart in Jacobi passes,
    # walls included, until no robot overlaps a robot, an obstacle or a wall by more than
    # overlap_tolerance, at most collision_iterations passes per substep. An isolated contact is
    # resolved exactly by the first pass, so most substeps need one; crowds pushed into a wall
    # need more: 10 robots thrusting at |a| = 3 into a corner need up to 18 passes, 10 robots in
    # a line thrusting into a wall up to 46 (tests/flocking/test_world.py). 0 = no resolution
    # (bodies pass through each other; contacts are still flagged; walls still hold).
    collision_iterations: int = 64
    # Ours: 1 mm, a fiftieth of a robot radius and a fifth of collision_tolerance, so the solver's
    # residue never reads as a collision; a tighter value costs passes in crowds (0.1 mm: 64 passes
    # leave the line above 0.4 mm deep).
    overlap_tolerance: float = 1e-3
    # Report footnote 1 / VMAS min_collision_distance: a robot "collides" when the surface gap to a
    # robot or obstacle drops below this (Definition 6.1's collisions, info["collisions"]).
    collision_tolerance: float = 0.005

    # --- actions (report §5.1: continuous accelerations in [-3, 3]^2) ----------------------------
    action_bound: float = 3.0

    # --- LIDAR (report §5.1: 12 directions, range 0.2) -------------------------------------------
    lidar_rays: int = 12
    lidar_range: float = 0.2
    # Ours: rays start on the robot's surface, so a reading is the free gap in that direction and
    # "reading ≈ 0" (the collision test of R^c) means "touching". VMAS casts from the centre, where
    # a reading of 0 means the centre is on the other body's surface — a 0.05 m penetration (and
    # readings can go negative, hence the report's (-0.005, 0.005) test). False = VMAS's convention.
    lidar_from_surface: bool = True

    # --- simple scheme rewards (report §5.1, values §6.1) ----------------------------------------
    # R^c = -delta_c * #{rays l : o_il in (-tol, tol)}. §5.1 requires delta_c > 0, §6.1 lists
    # "delta_c = -0.4": read literally that would *reward* collisions (+0.4 per ray). The VMAS code
    # adds its (negative) collision_reward directly, so §6.1's -0.4 is the reward per contact, i.e.
    # delta_c = +0.4 in the formula of §5.1. We store the formula's positive constant.
    delta_c: float = 0.4
    rc_lidar_tolerance: float = 0.005  # report footnote 1: the test o_il in (-0.005, 0.005)
    delta_p: float = 1.0  # report §6.1
    delta_d: float = 2.0  # report §6.1
    desired_distance: float = 0.1  # d_r of the simple scheme, report §6.1 (VMAS desired_distance)

    # --- Gibbs scheme (report §5.2; the report and Zhang et al. give no values) -------------------
    # Ours: d_in = 1.0 m. With the Gibbs desired spacing d_r = 0.6 (Figure 5.2) the first ring of a
    # triangular lattice lies at 0.6 m and the second at 0.6*sqrt(3) = 1.04 m, so d_in = 1.0 makes
    # each robot's neighbourhood its six lattice neighbours. Also the neighbourhood of Def. 6.2.
    interaction_range: float = 1.0
    # Ours: neighbourhood observations are padded/truncated to this many (the nearest first). Six
    # lattice neighbours plus slack; a robot with more neighbours than this sees only the nearest.
    # Rewards and metrics use the full metric neighbourhood (info["neighbours"]), never truncated.
    max_neighbours: int = 8
    # Ours: magnitudes M_1..M_m of the discrete actions M·e_k. 3.0 is the simple scheme's bound
    # (terminal speed 1.2 m/s); 1.5 and 0.5 give cruising (0.6 m/s) and fine (0.2 m/s) control.
    gibbs_magnitudes: tuple[float, ...] = field(default=(0.5, 1.5, 3.0))

    def __post_init__(self) -> None:
        for name in (
            "n_agents",
            "n_obstacles",
            "episode_length",
            "substeps",
            "lidar_rays",
            "spawn_max_rounds",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{name} must be an int, got {value!r}")
        if self.n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {self.n_agents}")
        if self.n_obstacles < 0:
            raise ValueError(f"n_obstacles must be >= 0, got {self.n_obstacles}")
        for name in ("episode_length", "substeps", "lidar_rays", "spawn_max_rounds"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not isinstance(self.max_neighbours, int) or self.max_neighbours < 1:
            raise ValueError(f"max_neighbours must be an int >= 1, got {self.max_neighbours!r}")
        if not isinstance(self.collision_iterations, int) or self.collision_iterations < 0:
            raise ValueError(
                f"collision_iterations must be an int >= 0, got {self.collision_iterations!r}"
            )
        positive = (
            "arena_half_size",
            "agent_radius",
            "obstacle_radius",
            "dt",
            "collision_tolerance",
            "action_bound",
            "lidar_range",
            "rc_lidar_tolerance",
            "delta_p",
            "delta_d",
            "interaction_range",
        )
        for name in positive:
            value = float(getattr(self, name))
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be finite and > 0, got {getattr(self, name)!r}")
        if not (math.isfinite(self.delta_c) and self.delta_c > 0):
            raise ValueError(
                f"delta_c must be > 0 (R^c = -delta_c * #hits, report §5.1), got {self.delta_c}; "
                "§6.1's 'delta_c = -0.4' is the per-contact reward, i.e. delta_c = 0.4 here"
            )
        if not (math.isfinite(self.desired_distance) and self.desired_distance >= 0):
            raise ValueError(f"desired_distance must be >= 0, got {self.desired_distance}")
        if not (0.0 <= self.drag < 1.0):
            raise ValueError(f"drag must be in [0, 1), got {self.drag}")
        if not (math.isfinite(self.spawn_clearance) and self.spawn_clearance >= 0):
            raise ValueError(f"spawn_clearance must be >= 0, got {self.spawn_clearance}")
        if self.max_speed is not None and not (
            math.isfinite(self.max_speed) and self.max_speed > 0
        ):
            raise ValueError(f"max_speed must be None or > 0, got {self.max_speed}")
        for name in ("obstacle_spawn_x", "obstacle_spawn_y", "agent_spawn_x", "agent_spawn_y"):
            box = getattr(self, name)
            _check_box(name, box)
            if min(box) < -self.arena_half_size or max(box) > self.arena_half_size:
                raise ValueError(
                    f"{name}={box} leaves the arena [-{self.arena_half_size}, "
                    f"{self.arena_half_size}]"
                )
        for name in ("target_start", "target_acceleration"):
            vec = getattr(self, name)
            if len(vec) != 2 or not all(math.isfinite(float(v)) for v in vec):
                raise ValueError(f"{name} must be two finite numbers, got {vec}")
        if max(abs(v) for v in self.target_start) > self.arena_half_size:
            raise ValueError(f"target_start={self.target_start} is outside the arena")
        if len(self.gibbs_magnitudes) < 1 or not all(
            math.isfinite(m) and m > 0 for m in self.gibbs_magnitudes
        ):
            raise ValueError(
                f"gibbs_magnitudes must be one or more finite values > 0, got "
                f"{self.gibbs_magnitudes}"
            )
        if 2 * self.agent_radius >= self.interaction_range:
            raise ValueError(
                "interaction_range must exceed a robot's diameter "
                f"({2 * self.agent_radius}), got {self.interaction_range}"
            )

        if not (math.isfinite(self.overlap_tolerance) and 0 < self.overlap_tolerance):
            raise ValueError(
                f"overlap_tolerance must be finite and > 0, got {self.overlap_tolerance}"
            )
        self._check_simulable()

    def _check_simulable(self) -> None:
        """Refuse scenarios the simulator cannot run: bodies that do not fit, spawn boxes that
        cannot hold their bodies, substeps too long for the contact solver."""
        L = self.arena_half_size
        for what, radius in (
            ("agent_radius", self.agent_radius),
            ("obstacle_radius", self.obstacle_radius),
        ):
            if radius >= L:
                raise ValueError(f"{what}={radius} does not fit in the arena [-{L}, {L}]^2")
        if self.overlap_tolerance >= self.agent_radius:
            raise ValueError(
                f"overlap_tolerance={self.overlap_tolerance} must be below agent_radius "
                f"{self.agent_radius}"
            )
        spawns = (
            ("robots", "agent", self.n_agents, self.agent_radius),
            ("obstacles", "obstacle", self.n_obstacles, self.obstacle_radius),
        )
        for what, prefix, count, radius in spawns:
            box_x, box_y = getattr(self, f"{prefix}_spawn_x"), getattr(self, f"{prefix}_spawn_y")
            # centres lie in the box shrunk to keep the whole body inside the arena
            lo_x, hi_x = max(box_x[0], -L + radius), min(box_x[1], L - radius)
            lo_y, hi_y = max(box_y[0], -L + radius), min(box_y[1], L - radius)
            if count and not (lo_x <= hi_x and lo_y <= hi_y):
                raise ValueError(
                    f"the {what}' spawn box {box_x} x {box_y} has no room for a centre at least "
                    f"{radius} (the radius) from every wall"
                )
            fit = _oler_bound(hi_x - lo_x, hi_y - lo_y, 2 * radius + self.spawn_clearance)
            if count > fit:
                raise ValueError(
                    f"the {what}' spawn box {box_x} x {box_y} cannot hold {count} {what} "
                    f"{2 * radius + self.spawn_clearance:g} m apart (centre to centre): at most "
                    f"{fit} fit (Oler's packing bound); enlarge the box, lower the count or "
                    "spawn_clearance"
                )
        v_max, a_max = self.top_speed(), self.top_acceleration()
        if math.isinf(v_max):
            raise ValueError(
                "drag = 0 with max_speed = None: a constant action accelerates a robot without "
                "bound, so no substep is short enough for the contact solver; set drag > 0 or "
                "max_speed"
            )
        if v_max * self.substep_dt >= self.agent_radius:
            need = math.floor(v_max * self.dt / self.agent_radius) + 1
            raise ValueError(
                f"dt / substeps = {self.substep_dt:g} s is too long for the contact solver: at the "
                f"top speed {v_max:.3g} m/s (|a| = {a_max:.3g}) a robot moves "
                f"{v_max * self.substep_dt:.3g} m per substep, and two robots closing head-on pass "
                f"through each other unless that stays below agent_radius {self.agent_radius}; "
                f"use substeps >= {need}, a shorter dt or max_speed"
            )

    # --- derived quantities -----------------------------------------------------------------------
    @property
    def substep_dt(self) -> float:
        """h = dt / substeps, the integration step."""
        return self.dt / self.substeps

    @property
    def n_gibbs_actions(self) -> int:
        """|A_i| = m·l + 2: magnitudes x directions, plus -v_i and v_c - v_i (report §5.2.1)."""
        return len(self.gibbs_magnitudes) * self.lidar_rays + 2

    @property
    def simple_observation_dim(self) -> int:
        """dim of (p_i, v_i, p_i - p_c, o_io) = 2 + 2 + 2 + l (18 for l = 12, report §5.1.2)."""
        return 6 + self.lidar_rays

    def top_acceleration(self) -> float:
        """The largest |a| an action gives: a continuous action clipped to the box [-b, b]^2 has
        |a| <= b·sqrt(2); a discrete one M·e_k has |a| = M (its -v_i and v_c - v_i actions only slow a
        robot down towards the target's speed)."""
        return max(self.action_bound * math.sqrt(2.0), max(self.gibbs_magnitudes))

    def top_speed(self) -> float:
        """The fastest a robot can go: the terminal speed under `top_acceleration`, or max_speed."""
        v = self.terminal_speed(self.top_acceleration())
        return v if self.max_speed is None else min(v, self.max_speed)

    def terminal_speed(self, acceleration: float) -> float:
        """Speed a constant acceleration settles at: v = (1-drag)v + dt·a  =>  v = dt·a/drag."""
        if self.drag == 0:
            return math.inf
        return self.dt * acceleration / self.drag
