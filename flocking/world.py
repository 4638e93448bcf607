"""The physical world of the flocking task: point-mass dynamics, collisions, spawning (report §5.1.1, §6.1).

No rewards and no observations live here: ``World.step`` moves bodies and reports contacts; sensors,
rewards and observations are computed from its state by the other modules.

State (all batched over ``E = n_envs``; ``N = n_agents``, ``O = n_obstacles``)

============== ============ ==========================================================
name           shape        meaning
============== ============ ==========================================================
positions      [E, N, 2]    robot centres p_i
velocities     [E, N, 2]    robot velocities v_i
obstacles      [E, O, 2]    obstacle centres (fixed for an episode)
target_pos     [E, 2]       the flocking target p_c
target_vel     [E, 2]       its velocity v_c
============== ============ ==========================================================

Dynamics (report §5.1.1: Newtonian, actions are accelerations a_i; VMAS's integrator)::

    v ← (1 − drag) · v                          once per step (VMAS applies drag at substep 0)
    repeat `substeps` times, h = dt / substeps:
        integrate:  v ← v + a · h ;  p ← p + v · h          semi-implicit Euler
        walls:      clamp every centre into [−L + r, L − r]²
        contacts:   project overlapping bodies apart, walls included (below)
        walls:      zero each velocity component out through a wall the robot touches

The target follows the same equations with the constant acceleration ``config.target_acceleration``.

Collisions — positional projection, not VMAS's penalty force. VMAS pushes overlapping bodies apart
with a stiff force (collision_force 400), so a robot pressing on an obstacle at |a| = 3 sits about
7.5 mm inside it, and the 5 substeps exist to keep that stiff force stable. We instead project after
every substep, in passes; one pass applies three constraints, each to the result of the one before:

1. robots: with p_ji = p_j − p_i (the report's convention), an overlap δ = 2r − |p_ji| > 0 moves
   each robot by δ/2 along n = −p_ji/|p_ji| (away from the other) and removes the approaching part
   of the relative normal velocity (a perfectly inelastic contact, equal masses). All pairs are
   resolved simultaneously (Jacobi).
2. obstacles: an overlap δ = r + R − |p_oi| moves the robot by the whole δ (obstacles do not move)
   and removes its velocity into the obstacle.
3. walls: the centre is clamped to [−L + r, L − r]² and its velocity out through a wall it touches
   is zeroed. Walls act last, so the hard constraints (walls, obstacles) win over robot pushes.

Passes repeat until one finds no overlap deeper than ``overlap_tolerance`` (1 mm; the first pass
resolves any overlap, so an isolated pair ends exactly touching), at most ``collision_iterations``
(64) times. Because walls are part of every pass, a wall can no longer push a robot back into a
robot or an obstacle after the contacts were solved: a robot wedged between an obstacle and a wall,
or a crowd driven into a corner, ends within the tolerance of touching. Crowds need more passes
than isolated pairs (the push has to travel along the crowd): 10 robots thrusting at |a| = 3 into a
corner need up to 18, a line of 10 robots thrusting into a wall up to 46; a typical step needs one.
Bodies cannot pass through each other as long as a robot moves less than its radius per substep
(``FlockingConfig`` refuses a dt / substeps for which the top speed allows more).

Collision flags: a robot is marked collided in a step if at any substep (before projection) its
surface gap to another robot or an obstacle is below ``collision_tolerance`` (0.005). Taking the
minimum over the substeps catches brief contacts that the end-of-step state no longer shows.
Touching a wall is not a collision (Def. 6.1 counts robots and obstacles); LIDAR does not see walls
(report §5.1: it sees robots and obstacles).

Spawning: rejection sampling, vectorised over environments and bodies. All bodies of a kind are drawn
at once; each body that comes closer than ``r_i + r_j + spawn_clearance`` to a lower-indexed body of
its kind (or to any already placed body of another kind) is redrawn, round after round, until none
conflicts. The loop runs over rounds, never over agents or environments. Spawn boxes are shrunk by
the body's radius so every body starts inside the arena.

Three implementations of the same step. On CPU the default is the compiled one
(``World.compiled = True``): `flocking.kernels.world_step`, the step below written as loops over
environments, bodies and candidate pairs and compiled by Numba, one call per step instead of a few
hundred tensor operations (a small flock's step is bound by their dispatch). Elsewhere (CUDA), or
with ``compiled = False``, a torch step runs: the fused one (``World.fused = True``) keeps x and y
stacked in ``[2, bodies]`` tensors with the targets as extra columns, so one operation moves both
coordinates and the targets ride along with the robots; the plain one (``_run_substeps`` and
``_move_target``, on split coordinates) is kept beside it as the reference. The torch paths apply
the same float operations to every body, and tests (tests/flocking/test_fused.py) require
bit-equal results; the kernel applies them too, in float32 to within the rounding of torch's
vectorised square root (tests/flocking/test_kernels.py), and in float64 it meets the scalar-loop
oracle as the torch paths do (tests/flocking/test_pinned_world.py).

Randomness comes only from the ``torch.Generator`` passed in; equal seeds give bit-for-bit equal
runs on the same device (CPU and CUDA generators produce different streams).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from flocking import kernels
from flocking.config import FlockingConfig
from flocking.geometry import distances, near_mask, neighbourhoods

__all__ = ["World", "Contacts", "near_mask"]  # near_mask: from flocking.geometry

_EPS = 1e-9
_FAR = 1e6  # where empty candidate slots point: farther than anything can reach


class _Bodies(NamedTuple):
    """Centres and velocities split into x and y, each flat (``[E·N]``, or ``[A]`` for a subset).

    Splitting the coordinates keeps size-2 reductions out of the hot loop.
    """

    px: Tensor
    py: Tensor
    vx: Tensor
    vy: Tensor

    def take(self, rows: Tensor) -> _Bodies:
        return _Bodies(*(t.index_select(0, rows) for t in self))

    def put(self, rows: Tensor, sub: _Bodies) -> _Bodies:
        return _Bodies(*(t.index_copy(0, rows, s) for t, s in zip(self, sub, strict=True)))

    def stopped_at(self, limit: float) -> _Bodies:
        """The walls: centres clamped to [−limit, limit]², no velocity out through a wall touched."""
        px, py = self.px.clamp(-limit, limit), self.py.clamp(-limit, limit)
        return _Bodies(px, py, _stop(px, self.vx, limit), _stop(py, self.vy, limit))


def _stop(x: Tensor, v: Tensor, limit: float) -> Tensor:
    """Zero the velocity component v of the bodies at a wall (|x| = limit) that points out."""
    return torch.where((x.abs() >= limit) & (x * v > 0), 0.0, v)


class _Offsets(NamedTuple):
    """Offsets from an active robot's candidates to it, ``[A, K]`` each (see `World._project_contacts`)."""

    dx: Tensor
    dy: Tensor
    d2: Tensor  # dx² + dy²


class _Plan(NamedTuple):
    """The contacts a step examines (see `World._plan`)."""

    rows: Tensor  # [A] flat indices e·N + i of the robots with something in reach
    robots: Tensor  # [A, K_r] flat indices e·N + j of their candidate robots (sentinel E·N)
    obstacles: tuple[Tensor, Tensor] | None  # x and y [A, K_o] of their candidate obstacles


class _Outcome(NamedTuple):
    """What `World._run_substeps` returns."""

    bodies: _Bodies  # the state after the step, flat [E·N]
    robot_hits: Tensor  # [A] bool over plan.rows: came within collision_tolerance of a robot
    obstacle_hits: Tensor  # [A] bool: ... of an obstacle
    rows: Tensor  # plan.rows
    within_budget: bool  # False: a robot left its displacement budget; redo with all pairs

    def flags(self, hits: Tensor, n_envs: int, n_agents: int) -> Tensor:
        """Per-robot flags ``[E, N]`` from flags over the active rows."""
        out = torch.zeros(n_envs * n_agents, dtype=torch.bool, device=hits.device)
        return out.index_put((self.rows,), hits).view(n_envs, n_agents)


def _kw(world: World) -> dict:
    return {"device": world.device, "dtype": world.dtype}


def _take(flat: Tensor, index: Tensor) -> Tensor:
    """``flat[index]`` for a 1-D ``flat`` (index_select is several times faster than indexing on CPU)."""
    return flat.index_select(0, index.reshape(-1)).view(index.shape)


class Contacts:
    """What one ``World.step`` reports about contacts, per robot ``[E, N]``.

    Attributes:
        robot: bool, surface gap to some other robot < collision_tolerance at some substep.
        obstacle: bool, surface gap to some obstacle < collision_tolerance at some substep.
        collided: ``robot | obstacle`` (the collisions of Definition 6.1).
    """

    __slots__ = ("robot", "obstacle")

    def __init__(self, robot: Tensor, obstacle: Tensor) -> None:
        self.robot = robot
        self.obstacle = obstacle

    @property
    def collided(self) -> Tensor:
        return self.robot | self.obstacle


class World:
    """Batched flocking world of ``n_envs`` independent arenas (see the module docstring).

    Args:
        config: the scenario's constants.
        n_envs: number of environments E.
        device: torch device; the same code runs on CPU and CUDA.
        generator: source of all randomness (spawning). Default: a fresh unseeded one.

    >>> cfg = FlockingConfig(n_agents=4, n_obstacles=3)
    >>> g = torch.Generator().manual_seed(0)
    >>> w = World(cfg, n_envs=2, generator=g)
    >>> w.reset()
    >>> w.positions.shape, w.obstacles.shape
    (torch.Size([2, 4, 2]), torch.Size([2, 3, 2]))
    >>> c = w.step(torch.zeros(2, 4, 2))
    >>> c.collided.shape, bool(c.collided.any())
    (torch.Size([2, 4]), False)
    """

    def __init__(
        self,
        config: FlockingConfig,
        n_envs: int,
        device: str | torch.device = "cpu",
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if not isinstance(config, FlockingConfig):
            raise TypeError(f"config must be a FlockingConfig, got {type(config).__name__}")
        if isinstance(n_envs, bool) or not isinstance(n_envs, int | np.integer) or n_envs < 1:
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
        n_envs = int(n_envs)
        self.config = config
        self.n_envs = n_envs
        self.device = torch.device(device)
        self.dtype = dtype
        if generator is None:
            generator = torch.Generator(device=self.device)
        if torch.device(generator.device).type != self.device.type:
            raise ValueError(
                f"generator is on {generator.device} but the world is on {self.device}"
            )
        self.generator = generator
        E, N, O = n_envs, config.n_agents, config.n_obstacles
        kw = {"device": self.device, "dtype": dtype}
        self.positions = torch.zeros(E, N, 2, **kw)
        self.velocities = torch.zeros(E, N, 2, **kw)
        self.obstacles = torch.zeros(E, O, 2, **kw)
        self.target_pos = torch.zeros(E, 2, **kw)
        self.target_vel = torch.zeros(E, 2, **kw)
        self._eye = torch.eye(N, dtype=torch.bool, device=self.device)
        # True: examine every pair at every substep (the reference the pruned search must equal).
        self.exhaustive = False
        # True: the fused step on packed tensors (`_run_packed`); False: the plain one it replaces
        # (`_run_substeps` + `_move_target`), kept as the reference it is tested equal to.
        self.fused = True
        self._packed_constants: tuple[Tensor, Tensor, Tensor, Tensor] | None = None
        # the compiled kernels wherever they can run (see the `compiled` property)
        self._compiled = self.device.type == "cpu" and kernels.available()
        self._kernel_constants: np.ndarray | None = None

    @property
    def compiled(self) -> bool:
        """True: the step runs as one Numba-compiled kernel (`flocking.kernels.world_step`, the
        fused step's arithmetic in loops), and a `FlockingEnv` on this world uses the other
        kernels too. The default on CPU; False elsewhere (CUDA), where only the torch step runs.
        Setting it True where the kernels cannot run is refused at once, naming why."""
        return self._compiled

    @compiled.setter
    def compiled(self, value: bool) -> None:
        value = bool(value)
        if value and self.device.type != "cpu":
            raise ValueError(
                f"World.compiled runs on CPU only; this world is on {self.device} "
                "(the torch step runs there)"
            )
        if value and not kernels.available():
            raise RuntimeError(
                "World.compiled needs Numba (a dependency of gibbs-marl) and GIBBS_MARL_NO_NUMBA "
                "unset; the torch step runs without it"
            )
        self._compiled = value

    # ------------------------------------------------------------------ spawning
    def _uniform(self, shape: tuple[int, ...], box_x, box_y, radius: float) -> Tensor:
        u = torch.rand(*shape, 2, generator=self.generator, device=self.device, dtype=self.dtype)
        L = self.config.arena_half_size - radius
        lo_x, hi_x = max(box_x[0], -L), min(box_x[1], L)
        lo_y, hi_y = max(box_y[0], -L), min(box_y[1], L)
        lo = torch.tensor([lo_x, lo_y], device=self.device, dtype=self.dtype)
        hi = torch.tensor([hi_x, hi_y], device=self.device, dtype=self.dtype)
        return lo + u * (hi - lo)

    def _spawn(
        self,
        n_sel: int,
        count: int,
        box_x: tuple[float, float],
        box_y: tuple[float, float],
        radius: float,
        placed: Tensor | None,
        placed_radius: float,
        what: str,
    ) -> Tensor:
        """Rejection-sample ``[n_sel, count, 2]`` centres, pairwise and against ``placed`` apart."""
        cfg = self.config
        pos = self._uniform((n_sel, count), box_x, box_y, radius)
        if count == 0:
            return pos
        min_self = 2 * radius + cfg.spawn_clearance
        min_other = radius + placed_radius + cfg.spawn_clearance
        lower = torch.ones(count, count, dtype=torch.bool, device=self.device).tril(-1)  # j < i
        for _ in range(cfg.spawn_max_rounds):
            dist = distances(pos)  # [S, C, C]
            conflict = ((dist < min_self) & lower).any(-1)  # body i clashes with some j < i
            if placed is not None and placed.shape[1] > 0:
                d_o = distances(pos, placed)
                conflict = conflict | (d_o < min_other).any(-1)
            if not bool(conflict.any()):
                return pos
            fresh = self._uniform((n_sel, count), box_x, box_y, radius)
            pos = torch.where(conflict.unsqueeze(-1), fresh, pos)
        raise RuntimeError(
            f"could not place {count} {what} without overlap in {cfg.spawn_max_rounds} rounds: "
            "the spawn box is too crowded; enlarge it or lower spawn_clearance"
        )

    def reset(self, env_mask: Tensor | None = None) -> None:
        """Respawn the environments where ``env_mask`` ([E] bool) is True (all when None).

        Obstacles are drawn first (apart from each other), then robots (apart from each other and
        from the obstacles); velocities are zero; the target returns to ``target_start`` at rest.
        Environments outside the mask are untouched.
        """
        cfg = self.config
        if env_mask is None:
            idx = torch.arange(self.n_envs, device=self.device)
        else:
            if env_mask.shape != (self.n_envs,) or env_mask.dtype != torch.bool:
                raise ValueError(f"env_mask must be a bool tensor of shape ({self.n_envs},)")
            idx = env_mask.nonzero().squeeze(-1)
        S = int(idx.numel())
        if S == 0:
            return
        obstacles = self._spawn(
            S,
            cfg.n_obstacles,
            cfg.obstacle_spawn_x,
            cfg.obstacle_spawn_y,
            cfg.obstacle_radius,
            None,
            0.0,
            "obstacles",
        )
        robots = self._spawn(
            S,
            cfg.n_agents,
            cfg.agent_spawn_x,
            cfg.agent_spawn_y,
            cfg.agent_radius,
            obstacles,
            cfg.obstacle_radius,
            "robots",
        )
        # New tensors, not in-place writes: state handed out earlier (e.g. in an env's info) stays
        # valid after a partial reset.
        self.obstacles = self.obstacles.index_put((idx,), obstacles)
        self.positions = self.positions.index_put((idx,), robots)
        self.velocities = self.velocities.index_put((idx,), torch.zeros_like(robots))
        start = torch.tensor(cfg.target_start, device=self.device, dtype=self.dtype)
        self.target_pos = self.target_pos.index_put((idx,), start.expand(S, 2))
        self.target_vel = self.target_vel.index_put((idx,), torch.zeros(S, 2, **_kw(self)))

    # ------------------------------------------------------------------ dynamics
    def _plan(self, within_r: Tensor, within_o: Tensor | None) -> _Plan:
        """Which robots need contact checks this step, and against which bodies.

        ``within_r`` [E, N, N] / ``within_o`` [E, N, O] mark the robots / obstacles each robot can
        reach. The plan lists the robots with something in reach (flat indices e·N + i) and their
        candidates packed into K = (largest count) slots as flat indices into the robots
        (e·N + j) / obstacles (e·O + k), empty slots pointing at a far-away sentinel appended at
        the end. Reach is symmetric, so every candidate of an active robot is itself active.
        """
        E, N, _ = within_r.shape
        active = within_r.any(-1)
        if within_o is not None:
            active = active | within_o.any(-1)
        rows = active.reshape(-1).nonzero().squeeze(-1)
        env = rows // N
        robots = self._pack(within_r.reshape(E * N, -1).index_select(0, rows), env * N, E * N)
        obstacles = None
        if within_o is not None:
            O = within_o.shape[-1]
            packed = self._pack(within_o.reshape(E * N, -1).index_select(0, rows), env * O, E * O)
            if packed.shape[1]:
                far = torch.full((1,), _FAR, device=self.device, dtype=self.dtype)
                ox = torch.cat((self.obstacles[..., 0].reshape(-1), far))
                oy = torch.cat((self.obstacles[..., 1].reshape(-1), far))
                obstacles = (_take(ox, packed), _take(oy, packed))
        return _Plan(rows, robots, obstacles)

    def _all_pairs(self) -> _Plan:
        """The plan that examines every robot pair and every robot-obstacle pair."""
        E, N, O = self.n_envs, self.config.n_agents, self.config.n_obstacles
        everything = torch.ones(E, N, N, dtype=torch.bool, device=self.device) & ~self._eye
        obstacles = torch.ones(E, N, O, dtype=torch.bool, device=self.device) if O else None
        return self._plan(everything, obstacles)

    @staticmethod
    def _pack(within: Tensor, offset: Tensor, sentinel: int) -> Tensor:
        """Pack the True columns of ``within`` [A, M] into [A, K] flat indices (offset + column)."""
        A, M = within.shape
        k = int(within.sum(-1).max()) if A else 0
        packed = torch.full((A, k + 1), sentinel, dtype=torch.long, device=within.device)
        if A == 0 or k == 0:
            return packed[:, :k]
        slot = torch.where(within, within.cumsum(-1) - 1, k)  # slot k collects the rest; dropped
        cols = torch.arange(M, device=within.device).unsqueeze(0) + offset.unsqueeze(-1)
        packed.scatter_(-1, slot, cols)
        return packed[:, :k]

    # One substep, in the order the steps run (see the module docstring):
    #   _integrate -> walls (centres) -> _project_contacts: passes of
    #   {_separate_robots -> _separate_from_obstacles -> walls (centres)} -> walls (velocities)

    def _integrate(self, b: _Bodies, ax: Tensor | float, ay: Tensor | float) -> _Bodies:
        """Semi-implicit Euler over h = dt / substeps: v ← v + a·h (capped at max_speed), p ← p + v·h."""
        h = self.config.substep_dt
        vx, vy = self._speed_cap(b.vx + ax * h, b.vy + ay * h)
        return _Bodies(b.px + vx * h, b.py + vy * h, vx, vy)

    def _speed_cap(self, vx: Tensor, vy: Tensor) -> tuple[Tensor, Tensor]:
        vmax = self.config.max_speed
        if vmax is None:
            return vx, vy
        scale = torch.clamp(vmax / torch.sqrt(vx * vx + vy * vy).clamp_min(_EPS), max=1.0)
        return vx * scale, vy * scale

    def _separate_robots(self, q: _Bodies, b: _Bodies, plan: _Plan, d: _Offsets) -> _Bodies:
        """Robot–robot projection, Jacobi over the candidates j of each active robot i.

        ``d`` holds d_ij = p_i − p_j = −p_ji (from j to i) and |d_ij|². With the overlap
        δ = 2r − |d_ij| > 0 and the normal n = d_ij / |d_ij|: p_i ← p_i + (δ/2)·n, and
        v_i ← v_i − (w/2)·n with w = min(0, (v_i − v_j)·n), the approaching part of the relative
        normal velocity (inelastic contact, equal masses). Coincident robots are pushed apart
        along ±x, the smaller index towards +x: antisymmetric.
        """
        r = self.config.agent_radius
        dist = torch.sqrt(d.d2)
        overlap = (2 * r - dist).clamp_min(0.0)
        inv = 1.0 / dist.clamp_min(_EPS)
        nx, ny = d.dx * inv, d.dy * inv
        coincident = dist <= _EPS
        if bool(coincident.any()):
            sign = torch.sign((plan.robots - plan.rows.unsqueeze(1)).to(self.dtype))
            nx = torch.where(coincident, sign, nx)
        zero = torch.zeros(1, device=self.device, dtype=self.dtype)
        wx = q.vx.unsqueeze(1) - _take(torch.cat((b.vx, zero)), plan.robots)
        wy = q.vy.unsqueeze(1) - _take(torch.cat((b.vy, zero)), plan.robots)
        w = (wx * nx + wy * ny).clamp_max(0.0)
        w = torch.where(overlap > 0, w, 0.0)
        return _Bodies(
            q.px + 0.5 * (overlap * nx).sum(-1),
            q.py + 0.5 * (overlap * ny).sum(-1),
            q.vx - 0.5 * (w * nx).sum(-1),
            q.vy - 0.5 * (w * ny).sum(-1),
        )

    def _separate_from_obstacles(self, q: _Bodies, d: _Offsets) -> _Bodies:
        """Robot–obstacle projection: obstacles do not move, so the robot takes the whole δ.

        ``d`` holds d_io = p_i − o = −p_oi. With δ = r + R − |d_io| > 0 and n = d_io / |d_io|:
        p_i ← p_i + δ·n and v_i ← v_i − min(0, v_i·n)·n. A centre exactly on an obstacle's
        centre leaves along +x.
        """
        cfg = self.config
        dist = torch.sqrt(d.d2)
        overlap = (cfg.agent_radius + cfg.obstacle_radius - dist).clamp_min(0.0)
        inv = 1.0 / dist.clamp_min(_EPS)
        nx = torch.where(dist > _EPS, d.dx * inv, 1.0)
        ny = d.dy * inv
        w = (q.vx.unsqueeze(1) * nx + q.vy.unsqueeze(1) * ny).clamp_max(0.0)
        w = torch.where(overlap > 0, w, 0.0)
        return _Bodies(
            q.px + (overlap * nx).sum(-1),
            q.py + (overlap * ny).sum(-1),
            q.vx - (w * nx).sum(-1),
            q.vy - (w * ny).sum(-1),
        )

    def _project_contacts(
        self, b: _Bodies, plan: _Plan, walls: bool, far: Tensor
    ) -> tuple[_Bodies, Tensor | None, Tensor | None, bool]:
        """Up to ``collision_iterations`` Jacobi passes over the active robots' contacts.

        One pass: separate robots, then separate them from obstacles (on the updated centres, so
        obstacles win over robots), then clamp their centres inside the walls (walls win over
        both). Passes stop at the first that finds no overlap deeper than the tolerance (any
        overlap on the first pass, ``overlap_tolerance`` after). Returns the bodies and, over
        ``plan.rows``, which robots came within ``collision_tolerance`` of a robot / an obstacle
        before the projection (None: no such candidates), and whether any robot was moved.
        """
        cfg = self.config
        r, R, tol = cfg.agent_radius, cfg.obstacle_radius, cfg.collision_tolerance
        L = cfg.arena_half_size - r
        rows = plan.rows
        hit_r = hit_o = None
        pushed = False
        resolve = cfg.collision_iterations > 0
        for it in range(max(cfg.collision_iterations, 1)):
            slop = 0.0 if it == 0 else cfg.overlap_tolerance
            q = b.take(rows)
            moved = False
            if plan.robots.shape[1]:
                dx = q.px.unsqueeze(1) - _take(torch.cat((b.px, far)), plan.robots)  # p_i - p_j
                dy = q.py.unsqueeze(1) - _take(torch.cat((b.py, far)), plan.robots)
                d = _Offsets(dx, dy, dx * dx + dy * dy)
                if it == 0:
                    hit_r = (d.d2 < (2 * r + tol) ** 2).any(-1)
                if resolve and bool((d.d2 < (2 * r - slop) ** 2).any()):
                    q = self._separate_robots(q, b, plan, d)
                    moved = True
            if plan.obstacles is not None:
                dx = q.px.unsqueeze(1) - plan.obstacles[0]  # p_i - o
                dy = q.py.unsqueeze(1) - plan.obstacles[1]
                d = _Offsets(dx, dy, dx * dx + dy * dy)
                if it == 0:
                    hit_o = (d.d2 < (r + R + tol) ** 2).any(-1)
                if resolve and bool((d.d2 < (r + R - slop) ** 2).any()):
                    q = self._separate_from_obstacles(q, d)
                    moved = True
            if not moved:
                break  # flags only, or nothing overlaps any more
            if walls:
                q = q.stopped_at(L)
            b = b.put(rows, q)
            pushed = True
        return b, hit_r, hit_o, pushed

    def _run_substeps(
        self,
        start: _Bodies,
        a: tuple[Tensor, Tensor],
        plan: _Plan,
        budget: Tensor | None,
        walls: bool,
    ) -> _Outcome:
        """Integrate one step from ``start`` (flat [E·N] state, drag already applied).

        Each substep: integrate, clamp every centre inside the walls, project the active robots'
        contacts (`_project_contacts`), stop every robot's velocity out through a wall it touches.
        ``budget`` [E, 1] bounds each robot's distance from its start at every substep (None: no
        check); ``walls=False`` skips the walls (no robot can reach one this step).
        """
        cfg = self.config
        E, N = self.n_envs, cfg.n_agents
        L = cfg.arena_half_size - cfg.agent_radius
        far = torch.full((1,), _FAR, device=self.device, dtype=self.dtype)
        b = start
        no_hit = torch.zeros(plan.rows.shape[0], dtype=torch.bool, device=self.device)
        hit_r = hit_o = no_hit
        contacts = plan.rows.numel() > 0
        pushed = False
        for _ in range(cfg.substeps):
            b = self._integrate(b, *a)
            if walls:
                b = b._replace(px=b.px.clamp(-L, L), py=b.py.clamp(-L, L))
            if contacts:
                b, near_r, near_o, moved = self._project_contacts(b, plan, walls, far)
                pushed = pushed or moved
                hit_r = hit_r if near_r is None else hit_r | near_r
                hit_o = hit_o if near_o is None else hit_o | near_o
            if walls:  # the centres are inside already
                b = b._replace(vx=_stop(b.px, b.vx, L), vy=_stop(b.py, b.vy, L))
            # Free flight keeps every robot within its budget by construction; only contact
            # pushes (and the walls, which only ever hold a robot back) can move it further.
            if budget is not None and pushed:
                mx, my = (b.px - start.px).view(E, N), (b.py - start.py).view(E, N)
                if bool((mx * mx + my * my > budget * budget).any()):
                    return _Outcome(b, hit_r, hit_o, plan.rows, False)
        return _Outcome(b, hit_r, hit_o, plan.rows, True)

    def step(self, accelerations: Tensor) -> Contacts:
        """Advance every environment by one time step ``dt`` under accelerations ``[E, N, 2]``.

        The accelerations are used as given (the environment validates and clips actions).
        Returns the step's `Contacts`.

        Only pairs that can meet during the step are examined: the contact-free displacement of a
        robot in one step is at most D = dt·(|(1 − drag)·v| + dt·|a|), so with D_e the largest in
        environment e and a slack s = 0.05 m, a robot can touch only robots within
        2r + tol + 2·D_e + s and obstacles within r + R + tol + D_e + s/2 of its start. Robots
        with nothing in reach fly free; the others are checked against what is in their reach.
        Every substep checks that no robot strayed more than D_e + s/2 from its start (contacts
        can push it); if one did, the step is recomputed examining every pair. Results equal the
        all-pairs computation (tests compare the two; ``exhaustive = True`` forces it).
        """
        cfg = self.config
        E, N = self.n_envs, cfg.n_agents
        if not isinstance(accelerations, Tensor):
            raise TypeError(
                f"accelerations must be a torch.Tensor, got {type(accelerations).__name__}"
            )
        if tuple(accelerations.shape) != (E, N, 2):
            raise ValueError(
                f"accelerations must have shape {(E, N, 2)}, got {tuple(accelerations.shape)}"
            )
        a = accelerations.to(device=self.device, dtype=self.dtype)
        if self.compiled:
            return self._run_compiled(a)
        keep = 1.0 - cfg.drag
        ax, ay = a[..., 0].contiguous().view(-1), a[..., 1].contiguous().view(-1)
        start = _Bodies(
            self.positions[..., 0].reshape(-1),
            self.positions[..., 1].reshape(-1),
            keep * self.velocities[..., 0].reshape(-1),
            keep * self.velocities[..., 1].reshape(-1),
        )
        r, R, tol = cfg.agent_radius, cfg.obstacle_radius, cfg.collision_tolerance
        slack = 0.05
        walls = True
        if self.exhaustive:
            plan, budget = self._all_pairs(), None
        else:
            speed = torch.sqrt(start.vx * start.vx + start.vy * start.vy) + cfg.dt * torch.sqrt(
                ax * ax + ay * ay
            )
            D = cfg.dt * speed.view(E, N).amax(-1).view(E, 1, 1)  # [E, 1, 1]
            p0 = self.positions
            within_r = near_mask(p0, p0, 2 * r + tol + 2 * D + slack)
            within_o = None
            if cfg.n_obstacles:
                within_o = near_mask(p0, self.obstacles, r + R + tol + D + slack / 2)
            plan, budget = self._plan(within_r & ~self._eye, within_o), D.view(E, 1) + slack / 2
            margin = cfg.arena_half_size - r - budget.view(E, 1, 1)  # can a robot reach a wall?
            walls = bool((p0.abs() >= margin).any())
        if self.fused:
            state = self._pack_state(a)
            out, p, v = self._run_packed(state, plan, budget, walls)
            if not out.within_budget:
                out, p, v = self._run_packed(state, self._all_pairs(), None, True)
            M = E * N
            self.positions = p[:, :M].T.contiguous().view(E, N, 2)
            self.velocities = v[:, :M].T.contiguous().view(E, N, 2)
            self.target_pos = p[:, M + 1 :].T.contiguous()
            self.target_vel = v[:, M + 1 :].T.contiguous()
            return Contacts(out.flags(out.robot_hits, E, N), out.flags(out.obstacle_hits, E, N))
        out = self._run_substeps(start, (ax, ay), plan, budget, walls)
        if not out.within_budget:
            out = self._run_substeps(start, (ax, ay), self._all_pairs(), None, True)
        b = out.bodies
        self.positions = torch.stack((b.px, b.py), dim=-1).view(E, N, 2)
        self.velocities = torch.stack((b.vx, b.vy), dim=-1).view(E, N, 2)
        self._move_target()
        return Contacts(out.flags(out.robot_hits, E, N), out.flags(out.obstacle_hits, E, N))

    def _move_target(self) -> None:
        """The target: the robots' dynamics under ``target_acceleration``, walled, no contacts."""
        cfg = self.config
        keep = 1.0 - cfg.drag
        t = _Bodies(
            self.target_pos[:, 0],
            self.target_pos[:, 1],
            keep * self.target_vel[:, 0],
            keep * self.target_vel[:, 1],
        )
        acc_x, acc_y = cfg.target_acceleration
        for _ in range(cfg.substeps):
            t = self._integrate(t, acc_x, acc_y).stopped_at(cfg.arena_half_size)
        self.target_pos = torch.stack((t.px, t.py), dim=-1)
        self.target_vel = torch.stack((t.vx, t.vy), dim=-1)

    # ------------------------------------------------------------------ the fused (packed) step
    # The same step as `_run_substeps` + `_move_target`, on packed tensors: x and y stacked into
    # [2, B] so one operation moves both coordinates, and the bodies laid out as
    #     columns [0, E·N): robots | E·N: the far-away sentinel | (E·N, E·N + 1 + E): targets
    # so the targets are integrated and walled with the robots (no separate loop), and candidate
    # gathers need no sentinel appended per pass. Each column goes through exactly the operations
    # of the plain path (walls where a body cannot reach one leave it bit for bit unchanged), so
    # both give the same floats; tests/flocking/test_fused.py compares them. ``World.fused``
    # chooses (default True).

    def _pack_state(self, a: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Packed start ``(p, v, dv, lim)``: centres, velocities after drag, per-substep
        velocity increments a·h, and each column's wall limit, all [2, E·N + 1 + E]."""
        cfg = self.config
        E, N = self.n_envs, cfg.n_agents
        M, h, keep = E * N, cfg.substep_dt, 1.0 - cfg.drag
        if self._packed_constants is None:  # the same every step: made once
            kw = _kw(self)
            L = cfg.arena_half_size
            acc = torch.tensor(cfg.target_acceleration, dtype=torch.float64) * h  # as a float
            self._packed_constants = (
                torch.full((2, 1), _FAR, **kw),
                torch.zeros(2, 1, **kw),
                acc.to(self.dtype).view(2, 1).expand(2, E).to(self.device),
                torch.cat(
                    (
                        torch.full((M,), L - cfg.agent_radius, **kw),
                        torch.full((1,), 2 * _FAR, **kw),
                        torch.full((E,), L, **kw),
                    )
                ),
            )
        far, zero, dv_target, lim = self._packed_constants
        p = torch.cat((self.positions.reshape(M, 2).T, far, self.target_pos.T), 1)
        v = keep * torch.cat((self.velocities.reshape(M, 2).T, zero, self.target_vel.T), 1)
        dv = torch.cat((a.reshape(M, 2).T * h, zero, dv_target), 1)
        return p, v, dv, lim

    def _speed_cap_packed(self, v: Tensor) -> Tensor:
        vmax = self.config.max_speed
        if vmax is None:
            return v
        scale = torch.clamp(vmax / torch.sqrt(v[0] * v[0] + v[1] * v[1]).clamp_min(_EPS), max=1.0)
        return v * scale

    @staticmethod
    def _stop_packed(p: Tensor, v: Tensor, lim: Tensor | float) -> Tensor:
        """`_stop` of both coordinates at once."""
        return torch.where((p.abs() >= lim) & (p * v > 0), 0.0, v)

    def _project_packed(
        self, p: Tensor, v: Tensor, plan: _Plan, obstacles: Tensor | None, walls: bool
    ) -> tuple[Tensor, Tensor, Tensor | None, Tensor | None, bool]:
        """`_project_contacts` on packed [2, B] state; ``obstacles`` [2, A, K_o] or None."""
        cfg = self.config
        r, R, tol = cfg.agent_radius, cfg.obstacle_radius, cfg.collision_tolerance
        L = cfg.arena_half_size - r
        rows, robots = plan.rows, plan.robots
        A, K = robots.shape
        hit_r = hit_o = None
        pushed = False
        resolve = cfg.collision_iterations > 0
        flat = robots.reshape(-1)
        for it in range(max(cfg.collision_iterations, 1)):
            slop = 0.0 if it == 0 else cfg.overlap_tolerance
            qp, qv = p.index_select(1, rows), v.index_select(1, rows)  # [2, A]
            moved = False
            if K:
                d = qp.unsqueeze(2) - p.index_select(1, flat).view(2, A, K)  # p_i − p_j
                d2 = d[0] * d[0] + d[1] * d[1]
                if it == 0:
                    hit_r = (d2 < (2 * r + tol) ** 2).any(-1)
                if resolve and bool((d2 < (2 * r - slop) ** 2).any()):
                    dist = torch.sqrt(d2)
                    overlap = (2 * r - dist).clamp_min(0.0)
                    n = d * (1.0 / dist.clamp_min(_EPS))
                    coincident = dist <= _EPS
                    if bool(coincident.any()):
                        sign = torch.sign((robots - rows.unsqueeze(1)).to(self.dtype))
                        n = torch.stack((torch.where(coincident, sign, n[0]), n[1]))
                    rel = qv.unsqueeze(2) - v.index_select(1, flat).view(2, A, K)
                    w = (rel[0] * n[0] + rel[1] * n[1]).clamp_max(0.0)
                    w = torch.where(overlap > 0, w, 0.0)
                    qp = qp + 0.5 * (overlap * n).sum(-1)
                    qv = qv - 0.5 * (w * n).sum(-1)
                    moved = True
            if obstacles is not None:
                d = qp.unsqueeze(2) - obstacles  # p_i − o
                d2 = d[0] * d[0] + d[1] * d[1]
                if it == 0:
                    hit_o = (d2 < (r + R + tol) ** 2).any(-1)
                if resolve and bool((d2 < (r + R - slop) ** 2).any()):
                    dist = torch.sqrt(d2)
                    overlap = (r + R - dist).clamp_min(0.0)
                    inv = 1.0 / dist.clamp_min(_EPS)
                    n = torch.stack((torch.where(dist > _EPS, d[0] * inv, 1.0), d[1] * inv))
                    w = (qv[0].unsqueeze(1) * n[0] + qv[1].unsqueeze(1) * n[1]).clamp_max(0.0)
                    w = torch.where(overlap > 0, w, 0.0)
                    qp = qp + (overlap * n).sum(-1)
                    qv = qv - (w * n).sum(-1)
                    moved = True
            if not moved:
                break
            if walls:
                qp = qp.clamp(-L, L)
                qv = self._stop_packed(qp, qv, L)
            p, v = p.index_copy(1, rows, qp), v.index_copy(1, rows, qv)
            pushed = True
        return p, v, hit_r, hit_o, pushed

    def _run_packed(
        self, state: tuple[Tensor, Tensor, Tensor, Tensor], plan: _Plan, budget, walls: bool
    ) -> tuple[_Outcome, Tensor, Tensor]:
        """`_run_substeps` then `_move_target`, fused: the outcome and the packed (p, v)."""
        cfg = self.config
        E, N = self.n_envs, cfg.n_agents
        M, h = E * N, cfg.substep_dt
        p, v, dv, lim = state
        p0 = p
        obstacles = None if plan.obstacles is None else torch.stack(plan.obstacles)
        no_hit = torch.zeros(plan.rows.shape[0], dtype=torch.bool, device=self.device)
        hit_r = hit_o = no_hit
        contacts = plan.rows.numel() > 0
        pushed = False
        for _ in range(cfg.substeps):
            v = self._speed_cap_packed(v + dv)
            p = (p + v * h).clamp(-lim, lim)
            if contacts:
                p, v, near_r, near_o, moved = self._project_packed(p, v, plan, obstacles, walls)
                pushed = pushed or moved
                hit_r = hit_r if near_r is None else hit_r | near_r
                hit_o = hit_o if near_o is None else hit_o | near_o
            v = self._stop_packed(p, v, lim)
            if budget is not None and pushed:
                m = (p[:, :M] - p0[:, :M]).view(2, E, N)
                if bool((m[0] * m[0] + m[1] * m[1] > budget * budget).any()):
                    bodies = _Bodies(p[0, :M], p[1, :M], v[0, :M], v[1, :M])
                    return _Outcome(bodies, hit_r, hit_o, plan.rows, False), p, v
        bodies = _Bodies(p[0, :M], p[1, :M], v[0, :M], v[1, :M])
        return _Outcome(bodies, hit_r, hit_o, plan.rows, True), p, v

    # ------------------------------------------------------------------ the compiled step
    def _run_compiled(self, a: Tensor) -> Contacts:
        """`step` by `flocking.kernels.world_step`: the fused step's arithmetic in one call.

        The kernel plans the same candidate pairs as `step` and checks the same displacement
        budget; when a robot leaves it, the step is redone from the start over every pair. It
        writes into copies of the state, so tensors handed out earlier keep their values.
        """
        if not kernels.available():  # switched off since `compiled` was set
            raise RuntimeError(
                "World.compiled needs Numba and GIBBS_MARL_NO_NUMBA unset; set compiled = False"
            )
        cfg = self.config
        E, N = self.n_envs, cfg.n_agents
        r, R, tol, slack = cfg.agent_radius, cfg.obstacle_radius, cfg.collision_tolerance, 0.05
        c = self._constants_for_kernel()
        acc = a.detach().contiguous().numpy()
        obstacles = self.obstacles.detach().contiguous().numpy()
        hit_r = np.empty((E, N), dtype=np.bool_)
        hit_o = np.empty((E, N), dtype=np.bool_)
        for prune in (False,) if self.exhaustive else (True, False):
            p = self.positions.detach().clone(memory_format=torch.contiguous_format)
            v = self.velocities.detach().clone(memory_format=torch.contiguous_format)
            tp = self.target_pos.detach().clone(memory_format=torch.contiguous_format)
            tv = self.target_vel.detach().clone(memory_format=torch.contiguous_format)
            within_budget = kernels.world_step(
                p.numpy(), v.numpy(), acc, obstacles, tp.numpy(), tv.numpy(), c,
                cfg.substeps, cfg.collision_iterations, cfg.dt,
                2 * r + tol + slack, r + R + tol + slack / 2, slack, prune, hit_r, hit_o,
            )  # fmt: skip
            if within_budget:
                break
        self.positions, self.velocities, self.target_pos, self.target_vel = p, v, tp, tv
        return Contacts(torch.from_numpy(hit_r), torch.from_numpy(hit_o))

    def _constants_for_kernel(self) -> np.ndarray:
        """`flocking.kernels.WORLD_CONSTANTS` in the state's dtype (made once).

        Each is the Python float the torch step uses as a scalar, rounded to the state's dtype as
        torch rounds it; the target's increment is the fused step's (float64 product, rounded).
        """
        if self._kernel_constants is None:
            cfg = self.config
            r, R, tol, slop = (
                cfg.agent_radius,
                cfg.obstacle_radius,
                cfg.collision_tolerance,
                cfg.overlap_tolerance,
            )
            h = cfg.substep_dt
            values = {
                "keep": 1.0 - cfg.drag,
                "h": h,
                "two_r": 2 * r,
                "r_plus_R": r + R,
                "hit_rr": (2 * r + tol) ** 2,
                "hit_ro": (r + R + tol) ** 2,
                "deep_rr0": (2 * r) ** 2,
                "deep_ro0": (r + R) ** 2,
                "deep_rr": (2 * r - slop) ** 2,
                "deep_ro": (r + R - slop) ** 2,
                "eps": _EPS,
                "wall": cfg.arena_half_size - r,
                "target_wall": cfg.arena_half_size,
                "target_dvx": cfg.target_acceleration[0] * h,
                "target_dvy": cfg.target_acceleration[1] * h,
                "max_speed": -1.0 if cfg.max_speed is None else cfg.max_speed,
                "zero": 0.0,
                "one": 1.0,
                "half": 0.5,
            }
            dtype = torch.empty(0, dtype=self.dtype).numpy().dtype
            self._kernel_constants = np.array(
                [values[name] for name in kernels.WORLD_CONSTANTS], dtype=dtype
            )
        return self._kernel_constants

    # ------------------------------------------------------------------ queries
    def surface_gaps(self) -> tuple[Tensor, Tensor]:
        """Current surface gaps: robot–robot ``[E, N, N]`` (+inf on the diagonal), robot–obstacle ``[E, N, O]``."""
        cfg = self.config
        d_rr = distances(self.positions)
        d_ro = distances(self.positions, self.obstacles)
        gap_rr = (d_rr - 2 * cfg.agent_radius).masked_fill(self._eye, float("inf"))
        return gap_rr, d_ro - cfg.agent_radius - cfg.obstacle_radius

    def neighbours(self, interaction_range: float | None = None) -> Tensor:
        """N_i = {j ≠ i : |p_ji| < d_in} as a bool adjacency ``[E, N, N]`` (report §5.2.1).

        `flocking.geometry.neighbourhoods` of the current positions (d_in defaults to the
        config's ``interaction_range``); the environment's ``info["neighbours"]`` is the same.
        """
        d_in = self.config.interaction_range if interaction_range is None else interaction_range
        return neighbourhoods(distances(self.positions), d_in)
