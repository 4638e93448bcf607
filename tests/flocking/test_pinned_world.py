"""flocking.world's step, spawning and checks against plain-Python loop oracles (issue 15).

The first mutation campaign on flocking/world.py left survivors in the contact solver, the pruned
contact search, the walls, the speed cap, the target and the spawning: the module's tests compare
the fused step with the plain one and check invariants (no overlap, no tunnelling), so a mutant
made in both paths' shared code, or one that leaves the invariants intact, went unseen. The oracle
here is the module docstring's algorithm written as scalar loops over every pair (no pruning, no
packing, float64): every step of the world, from the same start, must match it to 1e-9, and the
contact flags exactly. Both the fused and the plain path are compared with it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from flocking.config import FlockingConfig
from flocking.world import Contacts, World

F64 = torch.float64
EPS = 1e-9


# ---------------------------------------------------------------- the loop oracle
def _cap(cfg: FlockingConfig, vx: float, vy: float) -> tuple[float, float]:
    if cfg.max_speed is None:
        return vx, vy
    scale = min(cfg.max_speed / max(math.sqrt(vx * vx + vy * vy), EPS), 1.0)
    return vx * scale, vy * scale


def _stop(x: float, v: float, limit: float) -> float:
    return 0.0 if abs(x) >= limit and x * v > 0 else v


def _project(cfg: FlockingConfig, p, v, obstacles, hit_r, hit_o) -> None:
    """The contact passes of one substep, in place over every robot of every environment."""
    r, R, tol = cfg.agent_radius, cfg.obstacle_radius, cfg.collision_tolerance
    L = cfg.arena_half_size - r
    E, N = len(p), cfg.n_agents
    for it in range(max(cfg.collision_iterations, 1)):
        slop = 0.0 if it == 0 else cfg.overlap_tolerance
        moved = False
        # robots, Jacobi: every push from the state at the start of the pass
        pairs = [(e, i, j) for e in range(E) for i in range(N) for j in range(N) if i != j]
        d = {}
        for e, i, j in pairs:
            dx, dy = p[e][i][0] - p[e][j][0], p[e][i][1] - p[e][j][1]
            d[e, i, j] = (dx, dy, dx * dx + dy * dy)
        if it == 0:
            for e, i, j in pairs:
                if d[e, i, j][2] < (2 * r + tol) ** 2:
                    hit_r[e][i] = True
        q = [[[*p[e][i], *v[e][i]] for i in range(N)] for e in range(E)]
        if cfg.collision_iterations > 0 and any(d[k][2] < (2 * r - slop) ** 2 for k in pairs):
            for e in range(E):
                for i in range(N):
                    sx = sy = wx = wy = 0.0
                    for j in range(N):
                        if j == i:
                            continue
                        dx, dy, d2 = d[e, i, j]
                        dist = math.sqrt(d2)
                        overlap = max(2 * r - dist, 0.0)
                        inv = 1.0 / max(dist, EPS)
                        nx, ny = dx * inv, dy * inv
                        if dist <= EPS:
                            nx = 1.0 if j > i else -1.0
                        rv = (v[e][i][0] - v[e][j][0]) * nx + (v[e][i][1] - v[e][j][1]) * ny
                        w = min(rv, 0.0) if overlap > 0 else 0.0
                        sx, sy = sx + overlap * nx, sy + overlap * ny
                        wx, wy = wx + w * nx, wy + w * ny
                    q[e][i] = [
                        p[e][i][0] + 0.5 * sx,
                        p[e][i][1] + 0.5 * sy,
                        v[e][i][0] - 0.5 * wx,
                        v[e][i][1] - 0.5 * wy,
                    ]
            moved = True
        # obstacles, on the centres the robot pass left
        if obstacles[0]:
            od = {}
            for e in range(E):
                for i in range(N):
                    for k, (ox, oy) in enumerate(obstacles[e]):
                        dx, dy = q[e][i][0] - ox, q[e][i][1] - oy
                        od[e, i, k] = (dx, dy, dx * dx + dy * dy)
            if it == 0:
                for (e, i, _), (_, _, d2) in od.items():
                    if d2 < (r + R + tol) ** 2:
                        hit_o[e][i] = True
            if cfg.collision_iterations > 0 and any(
                x[2] < (r + R - slop) ** 2 for x in od.values()
            ):
                for e in range(E):
                    for i in range(N):
                        px, py, vx, vy = q[e][i]
                        sx = sy = wx = wy = 0.0
                        for k in range(len(obstacles[e])):
                            dx, dy, d2 = od[e, i, k]
                            dist = math.sqrt(d2)
                            overlap = max(r + R - dist, 0.0)
                            inv = 1.0 / max(dist, EPS)
                            nx = dx * inv if dist > EPS else 1.0
                            ny = dy * inv
                            w = min(vx * nx + vy * ny, 0.0) if overlap > 0 else 0.0
                            sx, sy = sx + overlap * nx, sy + overlap * ny
                            wx, wy = wx + w * nx, wy + w * ny
                        q[e][i] = [px + sx, py + sy, vx - wx, vy - wy]
                moved = True
        if not moved:
            return
        for e in range(E):
            for i in range(N):
                px, py, vx, vy = q[e][i]
                px, py = min(max(px, -L), L), min(max(py, -L), L)
                p[e][i] = [px, py]
                v[e][i] = [_stop(px, vx, L), _stop(py, vy, L)]


def oracle_step(w: World, a: torch.Tensor):
    """One step of ``w``'s state under ``a`` by the module docstring, as scalar loops.

    Returns positions, velocities, target position and velocity (nested lists) and the robot and
    obstacle flags ([E][N] bools).
    """
    cfg = w.config
    E, N = w.n_envs, cfg.n_agents
    r, h, keep = cfg.agent_radius, cfg.substep_dt, 1.0 - cfg.drag
    L = cfg.arena_half_size - r
    p = w.positions.tolist()
    v = [[[keep * c for c in body] for body in env] for env in w.velocities.tolist()]
    acc = a.tolist()
    obstacles = w.obstacles.tolist()
    hit_r = [[False] * N for _ in range(E)]
    hit_o = [[False] * N for _ in range(E)]
    for _ in range(cfg.substeps):
        for e in range(E):
            for i in range(N):
                vx, vy = _cap(cfg, v[e][i][0] + acc[e][i][0] * h, v[e][i][1] + acc[e][i][1] * h)
                px, py = p[e][i][0] + vx * h, p[e][i][1] + vy * h
                p[e][i] = [min(max(px, -L), L), min(max(py, -L), L)]
                v[e][i] = [vx, vy]
        _project(cfg, p, v, obstacles, hit_r, hit_o)
        for e in range(E):
            for i in range(N):
                v[e][i] = [_stop(p[e][i][c], v[e][i][c], L) for c in range(2)]
    tp = w.target_pos.tolist()
    tv = [[keep * c for c in t] for t in w.target_vel.tolist()]
    ax, ay = cfg.target_acceleration
    Lt = cfg.arena_half_size
    for _ in range(cfg.substeps):
        for e in range(E):
            vx, vy = _cap(cfg, tv[e][0] + ax * h, tv[e][1] + ay * h)
            px = min(max(tp[e][0] + vx * h, -Lt), Lt)
            py = min(max(tp[e][1] + vy * h, -Lt), Lt)
            tp[e], tv[e] = [px, py], [_stop(px, vx, Lt), _stop(py, vy, Lt)]
    return p, v, tp, tv, hit_r, hit_o


def assert_step_matches_oracle(w: World, a: torch.Tensor) -> Contacts:
    p, v, tp, tv, hit_r, hit_o = oracle_step(w, a)
    c = w.step(a)
    for name, want in (("positions", p), ("velocities", v), ("target_pos", tp), ("target_vel", tv)):
        got = getattr(w, name)
        assert got.dtype == F64, name
        torch.testing.assert_close(got, torch.tensor(want, dtype=F64), rtol=0, atol=1e-9, msg=name)
    assert c.robot.tolist() == hit_r and c.obstacle.tolist() == hit_o
    assert c.collided.tolist() == [
        [x or y for x, y in zip(*t, strict=True)] for t in zip(hit_r, hit_o, strict=True)
    ]
    return c


def world(cfg: FlockingConfig, positions, obstacles=None, velocities=None, fused=True) -> World:
    """A float64 world in a hand-made state (``positions`` [E][N][2], ``obstacles`` [E][O][2])."""
    p = torch.tensor(positions, dtype=F64)
    w = World(cfg, p.shape[0], dtype=F64, generator=torch.Generator().manual_seed(0))
    w.compiled = fused == "compiled"  # flocking.kernels.world_step
    w.fused = fused is not False
    w.positions = p
    if obstacles is not None:
        w.obstacles = torch.tensor(obstacles, dtype=F64).reshape(p.shape[0], cfg.n_obstacles, 2)
    if velocities is not None:
        w.velocities = torch.tensor(velocities, dtype=F64)
    return w


PATHS = pytest.mark.parametrize(
    "fused", [True, False, "compiled"], ids=["fused", "plain", "compiled"]
)


def crowd(cfg: FlockingConfig, centres, size: float, seed: int, fused: bool, speed: float = 1.0):
    """Robots and obstacles scattered in a ``size`` box around each environment's centre."""
    g = torch.Generator().manual_seed(seed)
    E, N, O = len(centres), cfg.n_agents, cfg.n_obstacles
    c = torch.tensor(centres, dtype=F64).view(E, 1, 2)
    p = c + (torch.rand(E, N, 2, generator=g, dtype=F64) - 0.5) * size
    o = c + (torch.rand(E, O, 2, generator=g, dtype=F64) - 0.5) * size
    v = (torch.rand(E, N, 2, generator=g, dtype=F64) * 2 - 1) * speed
    L = cfg.arena_half_size - cfg.agent_radius
    return world(cfg, p.clamp(-L, L).tolist(), o.tolist(), v.tolist(), fused), g


@PATHS
def test_coincident_bodies_are_pushed_apart_along_x(fused):
    """Coincident robots separate along ±x, the smaller index towards +x (sign(j − i) is the
    normal of robot i), a robot on an obstacle's centre leaves along +x; in the second
    environment, so the flat indices e·N + i are the ones compared."""
    cfg = FlockingConfig(n_agents=3, n_obstacles=1)
    far = [[-5.0, -5.0], [-5.0, 5.0], [-4.0, 0.0]]
    w = world(
        cfg, [far, [[1.0, 2.0], [3.0, 3.0], [1.0, 2.0]]], [[[6.0, 6.0]], [[3.0, 3.0]]], None, fused
    )
    a = torch.zeros(2, 3, 2, dtype=F64)
    c = assert_step_matches_oracle(w, a)
    assert w.positions[1].tolist() == [[1.05, 2.0], [3.15, 3.0], [0.95, 2.0]]
    assert w.positions[0].tolist() == far
    assert c.robot.tolist() == [[False] * 3, [True, False, True]]
    assert c.obstacle.tolist() == [[False] * 3, [False, True, False]]
    # and with velocities into each other / into the obstacle, which the contact removes
    w = world(
        cfg, [far, [[1.0, 2.0], [3.0, 3.0], [1.0, 2.0]]], [[[6.0, 6.0]], [[3.0, 3.0]]], None, fused
    )
    w.velocities = torch.tensor(
        [[[0.0, 0.0]] * 3, [[-0.4, 0.3], [-0.5, 0.2], [0.4, -0.1]]], dtype=F64
    )
    assert_step_matches_oracle(w, a)


# ---------------------------------------------------------------- queries
def test_surface_gaps_are_centre_distances_less_the_radii():
    cfg = FlockingConfig(n_agents=3, n_obstacles=2, obstacle_radius=0.2)
    p = [[[0.0, 0.0], [0.3, 0.4], [-1.0, 2.0]], [[5.0, 5.0], [5.0, 5.08], [4.0, 4.0]]]
    o = [[[1.0, 0.0], [0.0, -0.25]], [[5.0, 5.3], [-3.0, -3.0]]]
    w = world(cfg, p, o)
    gap_rr, gap_ro = w.surface_gaps()
    assert gap_rr.shape == (2, 3, 3) and gap_ro.shape == (2, 3, 2)
    for e in range(2):
        for i in range(3):
            for j in range(3):
                want = math.inf if i == j else math.dist(p[e][i], p[e][j]) - 0.1
                assert float(gap_rr[e, i, j]) == pytest.approx(want, abs=1e-12)
            for k in range(2):
                want = math.dist(p[e][i], o[e][k]) - 0.05 - 0.2
                assert float(gap_ro[e, i, k]) == pytest.approx(want, abs=1e-12)
    assert float(gap_ro[0, 0, 1]) == pytest.approx(0.0, abs=1e-12)  # touching: gap 0
    assert float(gap_rr[1, 0, 1]) == pytest.approx(-0.02, abs=1e-12)  # overlapping: negative


def test_neighbours_take_an_explicit_interaction_range():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0, interaction_range=1.0)
    w = world(cfg, [[[0.0, 0.0], [0.4, 0.0], [0.0, 0.8]]])
    assert w.neighbours().tolist() == [
        [[False, True, True], [True, False, True], [True, True, False]]
    ]
    near = [[[False, True, False], [True, False, False], [False, False, False]]]
    assert w.neighbours(0.5).tolist() == near
    assert w.neighbours(interaction_range=0.5).tolist() == near


# ---------------------------------------------------------------- the pruned contact search
# A collision tolerance above the slack (0.05 / 0.025) and radii apart, so that every term of the
# reach 2r + tol + 2·D_e + s (robots) and r + R + tol + D_e + s/2 (obstacles) matters.
WIDE = FlockingConfig(
    n_agents=2, n_obstacles=1, agent_radius=0.1, obstacle_radius=0.2, collision_tolerance=0.06
)


def head_on(v0: float, acc: float, gap_rr: float, gap_ro: float, fused: bool):
    """Env 0: two robots closing head-on; env 1: a robot flying at an obstacle (the other robot
    idle far away). Centre distances ``gap_rr`` / ``gap_ro``: the contact is flagged only at the
    last substep, when a robot has covered all of its displacement."""
    p = [[[-gap_rr / 2, 0.0], [gap_rr / 2, 0.0]], [[-gap_ro, 3.0], [-4.0, -4.0]]]
    o = [[[5.0, 5.0]], [[0.0, 3.0]]]
    v = [[[v0, 0.0], [-v0, 0.0]], [[v0, 0.0], [0.0, 0.0]]]
    a = torch.tensor([[[acc, 0.0], [-acc, 0.0]], [[acc, 0.0], [0.0, 0.0]]], dtype=F64)
    return world(WIDE, p, o, v, fused), a


@PATHS
@pytest.mark.parametrize(
    ("v0", "acc", "gap_rr", "gap_ro"),
    [
        # coasting: keep·v0 = 1.2, each robot covers exactly D = 0.12; 2r + tol + 2D = 0.5
        (1.6, 0.0, 0.495, 0.475),
        # from rest under |a| = 10 (the world takes accelerations as given): each covers
        # h²·a·(1 + ... + 5) = 0.06 of its D = dt²·a = 0.1
        (0.0, 10.0, 0.375, 0.415),
    ],
    ids=["coasting", "accelerating"],
)
def test_contacts_at_the_edge_of_the_reach_are_found(v0, acc, gap_rr, gap_ro, fused):
    w, a = head_on(v0, acc, gap_rr, gap_ro, fused)
    c = assert_step_matches_oracle(w, a)
    assert c.robot.tolist() == [[True, True], [False, False]]
    assert c.obstacle.tolist() == [[False, False], [True, False]]
    # a little farther apart, nothing is flagged: the contacts really are at the edge
    w, a = head_on(v0, acc, gap_rr + 0.01, gap_ro + 0.01, fused)
    assert not assert_step_matches_oracle(w, a).collided.any()


@PATHS
@pytest.mark.parametrize("target", ["robot", "obstacle"])
def test_a_robot_pushed_out_of_its_budget_meets_what_the_plan_left_out(target, fused):
    """Robots 1 and 2 sit (coincident) 1 mm from robot 0: their pushes move it 0.099 m, beyond its
    budget D + s/2 = 0.025 (all at rest), onto a body outside its reach (robots 0.155 m,
    obstacles 0.18 m): the step must be redone over all pairs (the docstring's fallback)."""
    cfg = FlockingConfig(n_agents=4, n_obstacles=1)
    p = [
        [[0.0, 0.0], [-0.001, 0.0], [-0.001, 0.0], [0.16, 0.0] if target == "robot" else [3.0, 3.0]]
    ]
    o = [[[0.19, 0.0] if target == "obstacle" else [-3.0, -3.0]]]
    w = world(cfg, p, o, None, fused)
    c = assert_step_matches_oracle(w, torch.zeros(1, 4, 2, dtype=F64))
    x = w.positions[0, 0, 0]
    if target == "robot":
        assert float(w.positions[0, 3, 0] - x) == pytest.approx(0.1, abs=2e-3)  # pushed on
    else:
        assert float(0.19 - x) == pytest.approx(0.15, abs=2e-3)
    assert bool(c.robot[0, 0])


@PATHS
def test_walls_hold_robots_that_can_reach_them(fused):
    """Robots within D + s/2 of a wall's limit use the walls; one pushed into the wall by another
    stays inside (margin L − r − budget)."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    # env 0: coasting at keep·v = 1.2 from 7.34 would end at 7.46 > L − r = 7.45
    # env 1: at rest against the east wall, the other robot 0.01 inside it
    p = [[[7.34, 0.0], [-3.0, 0.0]], [[7.45, 2.0], [7.36, 2.0]]]
    v = [[[1.6, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]]
    w = world(cfg, p, None, v, fused)
    for _ in range(3):
        assert_step_matches_oracle(w, torch.zeros(2, 2, 2, dtype=F64))
    assert float(w.positions[0, 0, 0]) == 7.45 and float(w.velocities[0, 0, 0]) == 0.0
    assert float(w.positions[1, 0, 0]) == 7.45
    assert float(w.positions[1, 0, 0] - w.positions[1, 1, 0]) == pytest.approx(0.1, abs=1e-3)


@PATHS
def test_a_push_within_the_budget_finds_obstacles_within_its_reach(fused):
    """Robot 1 overlaps robot 0 by 0.048: each moves 0.024, within the budget D + s/2 = 0.025 (at
    rest), so there is no fallback; robot 0 then comes within 1 mm of an obstacle 0.175 m from
    its start, which must therefore be in its reach r + R + tol + D + s/2 = 0.18."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=1)
    w = world(cfg, [[[0.0, 0.0], [-0.052, 0.0]]], [[[0.175, 0.0]]], None, fused)
    c = assert_step_matches_oracle(w, torch.zeros(1, 2, 2, dtype=F64))
    assert c.obstacle.tolist() == [[True, False]] and c.robot.tolist() == [[True, True]]
    assert float(w.positions[0, 0, 0]) == pytest.approx(0.024, abs=1e-12)


# ---------------------------------------------------------------- spawning
def oracle_spawn(g: torch.Generator, cfg: FlockingConfig, S: int, dtype=F64):
    """reset()'s rejection sampling by loops, drawing from ``g`` exactly as the docstring says:
    all bodies of a kind at once, then, round after round, a fresh draw for all of them of which
    the bodies in conflict (with a lower-indexed body of their kind, or any body placed before)
    take their new centre."""
    L = cfg.arena_half_size

    def uniform(count, box_x, box_y, radius):
        u = torch.rand(S, count, 2, generator=g, dtype=dtype).tolist()
        lo = (max(box_x[0], -(L - radius)), max(box_y[0], -(L - radius)))
        hi = (min(box_x[1], L - radius), min(box_y[1], L - radius))
        return [[[lo[c] + x[c] * (hi[c] - lo[c]) for c in range(2)] for x in env] for env in u]

    def spawn(count, box_x, box_y, radius, placed, placed_radius):
        pos = uniform(count, box_x, box_y, radius)
        if count == 0:
            return pos
        for _ in range(cfg.spawn_max_rounds):
            conflict = [
                [
                    any(
                        math.dist(env[i], env[j]) < 2 * radius + cfg.spawn_clearance
                        for j in range(i)
                    )
                    or any(
                        math.dist(env[i], q) < radius + placed_radius + cfg.spawn_clearance
                        for q in (placed[s] if placed is not None else [])
                    )
                    for i in range(count)
                ]
                for s, env in enumerate(pos)
            ]
            if not any(map(any, conflict)):
                return pos
            fresh = uniform(count, box_x, box_y, radius)
            pos = [
                [fresh[s][i] if conflict[s][i] else pos[s][i] for i in range(count)]
                for s in range(S)
            ]
        raise AssertionError("the oracle ran out of rounds")

    R, r = cfg.obstacle_radius, cfg.agent_radius
    obstacles = spawn(cfg.n_obstacles, cfg.obstacle_spawn_x, cfg.obstacle_spawn_y, R, None, 0.0)
    robots = spawn(cfg.n_agents, cfg.agent_spawn_x, cfg.agent_spawn_y, r, obstacles, R)
    return robots, obstacles


# crowded boxes (several rounds of redraws) that reach past the shrunk arena on some sides
SPAWN = FlockingConfig(
    n_agents=9,
    n_obstacles=6,
    agent_spawn_x=(-7.5, -6.3),
    agent_spawn_y=(6.3, 7.5),
    obstacle_spawn_x=(-7.5, -5.8),
    obstacle_spawn_y=(5.5, 7.5),
    spawn_clearance=0.08,
    target_start=(1.5, -2.0),
)


def test_reset_draws_what_the_loop_oracle_draws():
    w = World(SPAWN, 3, dtype=F64, generator=torch.Generator().manual_seed(4))
    w.reset()
    robots, obstacles = oracle_spawn(torch.Generator().manual_seed(4), SPAWN, 3)
    torch.testing.assert_close(w.positions, torch.tensor(robots, dtype=F64), rtol=0, atol=1e-12)
    torch.testing.assert_close(w.obstacles, torch.tensor(obstacles, dtype=F64), rtol=0, atol=1e-12)
    assert torch.equal(w.velocities, torch.zeros(3, 9, 2, dtype=F64))
    assert w.target_pos.tolist() == [[1.5, -2.0]] * 3
    assert torch.equal(w.target_vel, torch.zeros(3, 2, dtype=F64))
    # the boxes reach past the arena shrunk by the radius: the centres stay inside it
    assert float(w.positions[..., 0].min()) >= -7.45 and float(w.positions[..., 1].max()) <= 7.45
    assert float(w.obstacles[..., 0].min()) >= -7.4 and float(w.obstacles[..., 1].max()) <= 7.4
    assert float(w.positions[..., 0].min()) < -7.3  # the boxes were really used to the edge


def test_a_partial_reset_draws_only_for_the_masked_envs():
    w = World(SPAWN, 3, dtype=F64, generator=torch.Generator().manual_seed(5))
    w.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(2):
        w.step(torch.rand(3, 9, 2, generator=g, dtype=F64) * 6 - 3)
    before = {
        k: getattr(w, k).clone()
        for k in ("positions", "velocities", "obstacles", "target_pos", "target_vel")
    }
    state = w.generator.get_state()
    mask = torch.tensor([False, True, False])
    w.reset(mask)
    twin = torch.Generator()
    twin.set_state(state)
    robots, obstacles = oracle_spawn(twin, SPAWN, 1)
    torch.testing.assert_close(
        w.positions[1], torch.tensor(robots[0], dtype=F64), rtol=0, atol=1e-12
    )
    torch.testing.assert_close(
        w.obstacles[1], torch.tensor(obstacles[0], dtype=F64), rtol=0, atol=1e-12
    )
    assert w.target_pos[1].tolist() == [1.5, -2.0] and w.target_vel[1].tolist() == [0.0, 0.0]
    assert torch.equal(w.velocities[1], torch.zeros(9, 2, dtype=F64))
    for k, t in before.items():
        assert torch.equal(getattr(w, k)[[0, 2]], t[[0, 2]]), k
        assert not torch.equal(getattr(w, k)[1], t[1]), k
    # an empty mask changes nothing and draws nothing
    state = w.generator.get_state()
    kept = {k: getattr(w, k) for k in before}
    w.reset(torch.zeros(3, dtype=torch.bool))
    assert torch.equal(w.generator.get_state(), state)
    assert all(getattr(w, k) is t for k, t in kept.items())


def test_reset_refuses_a_bad_mask():
    w = World(FlockingConfig(n_agents=2, n_obstacles=1), 3)
    msg = r"^env_mask must be a bool tensor of shape \(3,\)$"
    with pytest.raises(ValueError, match=msg):
        w.reset(torch.ones(3, dtype=torch.int64))
    with pytest.raises(ValueError, match=msg):
        w.reset(torch.ones(2, dtype=torch.bool))


@pytest.mark.parametrize(
    ("robots", "obstacles", "what"), [(7, 0, "7 robots"), (0, 5, "5 obstacles")]
)
def test_the_crowded_spawn_message(robots, obstacles, what):
    tight = {"agent_spawn_x": (-7.5, -7.3), "agent_spawn_y": (-0.2, 0.2)}
    if obstacles:
        tight = {"obstacle_spawn_x": (-0.4, 0.0), "obstacle_spawn_y": (-0.2, 0.2)}
    cfg = FlockingConfig(
        n_agents=max(robots, 1), n_obstacles=obstacles, spawn_max_rounds=3, **tight
    )
    msg = (
        f"could not place {what} without overlap in 3 rounds: the spawn box is too crowded; "
        "enlarge it or lower spawn_clearance"
    )
    with pytest.raises(RuntimeError, match="^" + msg.replace("(", r"\(") + "$"):
        World(cfg, 2, generator=torch.Generator().manual_seed(0)).reset()


# ---------------------------------------------------------------- construction
def test_a_new_world_is_float32_at_rest_at_the_origin_and_pruned():
    cfg = FlockingConfig(n_agents=3, n_obstacles=2)
    w = World(cfg, np.int64(2))
    assert w.n_envs == 2 and type(w.n_envs) is int and w.config is cfg
    assert w.device == torch.device("cpu") and w.dtype == torch.float32
    assert w.exhaustive is False and w.fused is True
    shapes = {
        "positions": (2, 3, 2),
        "velocities": (2, 3, 2),
        "obstacles": (2, 2, 2),
        "target_pos": (2, 2),
        "target_vel": (2, 2),
    }
    for name, shape in shapes.items():
        t = getattr(w, name)
        assert t.shape == shape and t.dtype == torch.float32 and not t.any(), name
    assert w.generator.device == torch.device("cpu")
    w.reset()  # the default generator works
    assert w.positions.dtype == torch.float32


@pytest.mark.parametrize("n_envs", [0, -1, 2.0, "2", None, False])
def test_n_envs_must_be_a_positive_int(n_envs):
    with pytest.raises(ValueError, match=rf"^n_envs must be an int >= 1, got {n_envs!r}$"):
        World(FlockingConfig(n_agents=2, n_obstacles=0), n_envs)


def test_a_generator_on_another_device_type_is_refused():
    with pytest.raises(ValueError, match=r"^generator is on cpu but the world is on meta$"):
        World(
            FlockingConfig(n_agents=2, n_obstacles=0), 1, device="meta", generator=torch.Generator()
        )


def test_step_messages():
    w = World(FlockingConfig(n_agents=3, n_obstacles=0), 2)
    with pytest.raises(
        ValueError, match=r"^accelerations must have shape \(2, 3, 2\), got \(2, 3, 3\)$"
    ):
        w.step(torch.zeros(2, 3, 3))
    with pytest.raises(TypeError, match=r"^accelerations must be a torch.Tensor, got ndarray$"):
        w.step(np.zeros((2, 3, 2)))


def test_accelerations_are_cast_to_the_worlds_dtype():
    """float32 accelerations drive a float64 world in float64 (the same step as float64 input)."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    a = torch.tensor([[[1.5, -0.5], [0.25, 2.0]]])
    ws = [world(cfg, [[[0.0, 0.0], [1.0, 1.0]]]) for _ in range(2)]
    ws[0].step(a)
    ws[1].step(a.double())
    assert ws[0].positions.dtype == F64 and torch.equal(ws[0].positions, ws[1].positions)


@PATHS
def test_a_lone_robot_against_an_obstacle(fused):
    """One active robot (no robot pairs at all): the obstacle pushes it out by the whole overlap
    and removes its velocity into the obstacle; the tangential part stays."""
    cfg = FlockingConfig(n_agents=1, n_obstacles=2)
    w = world(cfg, [[[0.13, 0.0]]], [[[0.0, 0.0], [-5.0, -5.0]]], [[[-0.4, 0.3]]], fused)
    c = assert_step_matches_oracle(w, torch.zeros(1, 1, 2, dtype=F64))
    assert c.obstacle.tolist() == [[True]] and c.robot.tolist() == [[False]]
    assert abs(float(w.velocities[0, 0, 0])) < 0.02  # keep·0.4 = 0.3 into it before
    assert float(w.velocities[0, 0, 1]) > 0.2


def test_a_lone_robot_is_drawn_clear_of_a_lone_obstacle():
    """One robot and one obstacle drawn in the same small corner box: the robot is redrawn
    until it is clear of the obstacle (a single body still goes through the rounds)."""
    cfg = FlockingConfig(
        n_agents=1,
        n_obstacles=1,
        agent_spawn_x=(-7.5, -7.0),
        agent_spawn_y=(7.0, 7.5),
        obstacle_spawn_x=(-7.5, -7.0),
        obstacle_spawn_y=(7.0, 7.5),
    )
    w = World(cfg, 6, dtype=F64, generator=torch.Generator().manual_seed(1))
    n = [0]
    draw = World._uniform

    def counting(self, *args):
        n[0] += 1
        return draw(self, *args)

    World._uniform = counting
    try:
        w.reset()
    finally:
        World._uniform = draw
    assert n[0] > 3  # the robot was redrawn
    robots, obstacles = oracle_spawn(torch.Generator().manual_seed(1), cfg, 6)
    torch.testing.assert_close(w.positions, torch.tensor(robots, dtype=F64), rtol=0, atol=1e-12)
    torch.testing.assert_close(w.obstacles, torch.tensor(obstacles, dtype=F64), rtol=0, atol=1e-12)
    gaps = torch.linalg.vector_norm(w.positions - w.obstacles, dim=-1) - 0.15
    assert bool((gaps >= 0.05).all())


def test_a_reset_of_two_of_three_envs():
    w = World(SPAWN, 3, dtype=F64, generator=torch.Generator().manual_seed(6))
    w.reset()
    kept = w.positions[1].clone()
    state = w.generator.get_state()
    w.reset(torch.tensor([True, False, True]))
    twin = torch.Generator()
    twin.set_state(state)
    robots, obstacles = oracle_spawn(twin, SPAWN, 2)
    torch.testing.assert_close(
        w.positions[[0, 2]], torch.tensor(robots, dtype=F64), rtol=0, atol=1e-12
    )
    torch.testing.assert_close(
        w.obstacles[[0, 2]], torch.tensor(obstacles, dtype=F64), rtol=0, atol=1e-12
    )
    assert torch.equal(w.positions[1], kept)
    assert w.target_pos.tolist() == [[1.5, -2.0]] * 3


def test_a_float64_world_keeps_all_of_its_state_in_float64():
    w = World(FlockingConfig(n_agents=3, n_obstacles=2), 2, dtype=F64)
    for name in ("positions", "velocities", "obstacles", "target_pos", "target_vel"):
        assert getattr(w, name).dtype == F64, name
    w.fused = w.compiled = False  # the plain path keeps the target's dtype too
    w.step(torch.zeros(2, 3, 2, dtype=F64))
    for name in ("positions", "velocities", "target_pos", "target_vel"):
        assert getattr(w, name).dtype == F64, name


@PATHS
def test_a_robot_at_the_origin_with_an_empty_candidate_slot(fused):
    """Robot 1 has two candidates, robot 0 one: robot 0's second slot is empty and points at the
    far-away sentinel, which must stay far away (not at the origin, next to robot 0)."""
    cfg = FlockingConfig(n_agents=3, n_obstacles=0)
    w = world(cfg, [[[0.0, 0.0], [0.12, 0.0], [0.24, 0.0]]], None, None, fused)
    c = assert_step_matches_oracle(w, torch.zeros(1, 3, 2, dtype=F64))
    assert w.positions[0].tolist() == [[0.0, 0.0], [0.12, 0.0], [0.24, 0.0]]
    assert not c.robot.any()


@PATHS
def test_a_robot_pushed_along_y_out_of_its_budget(fused):
    """The budget is a distance in the plane: the same push as above, along y."""
    cfg = FlockingConfig(n_agents=4, n_obstacles=1)
    p = [[[0.0, 0.0], [0.0, -0.001], [0.0, -0.001], [3.0, 3.0]]]
    w = world(cfg, p, [[[0.0, 0.19]]], None, fused)
    c = assert_step_matches_oracle(w, torch.zeros(1, 4, 2, dtype=F64))
    assert float(0.19 - w.positions[0, 0, 1]) == pytest.approx(0.15, abs=2e-3)
    assert bool(c.obstacle[0, 0])


@PATHS
def test_the_target_is_the_robots_integrator_walled_at_the_arena(fused):
    """The target: drag, then per substep v += a·h, p += v·h, clamped to [−L, L]² with its
    velocity out through the wall zeroed (the arena's wall, not the robots' L − r). The same
    float operations as the oracle, so the same floats."""
    cfg = FlockingConfig(
        n_agents=1, n_obstacles=0, target_acceleration=(0.7, -0.3), target_start=(7.3, -7.4)
    )
    w = World(cfg, 2, dtype=F64, generator=torch.Generator().manual_seed(0))
    w.compiled = fused == "compiled"
    w.fused = fused is not False
    w.reset()
    w.target_vel = torch.tensor([[1.1, 0.2], [-0.5, -1.0]], dtype=F64)
    for _ in range(4):
        want = oracle_step(w, torch.zeros(2, 1, 2, dtype=F64))
        w.step(torch.zeros(2, 1, 2, dtype=F64))
        assert w.target_pos.tolist() == want[2] and w.target_vel.tolist() == want[3]
    assert float(w.target_pos[0, 0]) == 7.5 and float(w.target_vel[0, 0]) == 0.0
    assert float(w.target_pos[1, 1]) == -7.5 and float(w.target_vel[1, 1]) == 0.0


@PATHS
def test_a_gap_of_exactly_the_tolerance_is_not_a_collision(fused):
    """Collided means a surface gap *below* collision_tolerance: at exactly the tolerance (centres
    2r + tol, or r + R + tol, apart: the squares compare equal) no flag, one ulp closer a flag."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=1)
    r, R, tol = cfg.agent_radius, cfg.obstacle_radius, cfg.collision_tolerance
    rr, ro = 2 * r + tol, r + R + tol
    assert rr * rr == rr**2 and ro * ro == ro**2  # the world's d² is the threshold itself
    for shrink, flagged in ((0.0, False), (1.0, True)):
        d_rr = math.nextafter(rr, 0.0) if shrink else rr
        d_ro = math.nextafter(ro, 0.0) if shrink else ro
        p = [[[0.0, 0.0], [d_rr, 0.0]], [[d_ro, 3.0], [-3.0, -3.0]]]  # differences exact
        w = world(cfg, p, [[[5.0, -5.0]], [[0.0, 3.0]]], None, fused)
        c = assert_step_matches_oracle(w, torch.zeros(2, 2, 2, dtype=F64))
        assert c.robot.tolist() == [[flagged, flagged], [False, False]]
        assert c.obstacle.tolist() == [[False, False], [flagged, False]]


@PATHS
def test_a_lone_robot_wedged_between_two_obstacles(fused):
    """One robot with two obstacles in reach, each in the reach of no other robot: both are its
    candidates (the candidate lists are sized by the robot with the most, not by the obstacle)."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=2)
    w = world(
        cfg,
        [[[0.0, 0.0], [-4.0, 4.0]]],
        [[[0.14, 0.0], [0.0, 0.14]]],
        [[[0.3, 0.2], [0.0, 0.0]]],
        fused,
    )
    c = assert_step_matches_oracle(w, torch.zeros(1, 2, 2, dtype=F64))
    assert c.obstacle.tolist() == [[True, False]]
    x, y = w.positions[0, 0].tolist()
    assert x < -0.005 and y < -0.005  # pushed out of both
    for o in ((0.14, 0.0), (0.0, 0.14)):
        assert math.dist((x, y), o) >= 0.15 - 1e-3


@PATHS
def test_the_all_pairs_recomputation_keeps_the_walls(fused):
    """The push out of the budget, next to the east wall: the first attempt runs without walls
    (no robot could reach one), the all-pairs recomputation must clamp robot 0 at L − r."""
    cfg = FlockingConfig(n_agents=3, n_obstacles=0)
    w = world(cfg, [[[7.4, 0.0], [7.399, 0.0], [7.399, 0.0]]], None, None, fused)
    assert_step_matches_oracle(w, torch.zeros(1, 3, 2, dtype=F64))
    assert float(w.positions[0, 0, 0]) == 7.45 and float(w.velocities[0, 0, 0]) == 0.0


# ---------------------------------------------------------------- crowds, every step against the oracle (last: the slowest)
CROWDS = {
    # the defaults: crowds in the open, at a wall, in a corner (walls inside the passes)
    "default": (FlockingConfig(n_agents=6, n_obstacles=4), 0.5),
    # one pass only, and flags only (no resolution, bodies pass through each other)
    "one-pass": (FlockingConfig(n_agents=6, n_obstacles=4, collision_iterations=1), 0.5),
    "no-solver": (FlockingConfig(n_agents=6, n_obstacles=4, collision_iterations=0), 0.5),
    # a speed cap below the speeds given, a looser and a tighter overlap tolerance
    "capped": (FlockingConfig(n_agents=6, n_obstacles=4, max_speed=0.7), 0.5),
    "tolerance": (FlockingConfig(n_agents=7, n_obstacles=3, overlap_tolerance=0.004), 0.45),
    # bigger obstacles, a smaller arena, other radii and tolerances: nothing hard-wired
    "other-sizes": (
        FlockingConfig(
            n_agents=5,
            n_obstacles=3,
            arena_half_size=5.0,
            agent_spawn_x=(-5.0, -3.0),
            agent_spawn_y=(-5.0, 5.0),
            obstacle_spawn_x=(-2.0, 2.0),
            obstacle_spawn_y=(-5.0, 5.0),
            agent_radius=0.07,
            obstacle_radius=0.2,
            collision_tolerance=0.02,
            drag=0.4,
            substeps=6,
        ),
        0.7,
    ),
}


@PATHS
@pytest.mark.parametrize("name", list(CROWDS))
def test_crowded_steps_match_the_loop_oracle(name, fused):
    cfg, size = CROWDS[name]
    L = cfg.arena_half_size
    centres = [(0.3, -0.2), (L - 0.2, 1.0), (-L + 0.25, -L + 0.25)]
    w, g = crowd(cfg, centres, size, seed=len(name), fused=fused)
    hits_r = hits_o = 0
    for t in range(6):
        a = torch.rand(3, cfg.n_agents, 2, generator=g, dtype=F64) * 6 - 3
        if t >= 3:  # press everyone towards its environment's wall or corner
            a[1, :, 0], a[2] = 3.0, -2.0
        c = assert_step_matches_oracle(w, a)
        hits_r, hits_o = hits_r + int(c.robot.sum()), hits_o + int(c.obstacle.sum())
    assert hits_r > 0 and hits_o > 0  # contacts of both kinds were exercised


@PATHS
def test_exhaustive_steps_match_the_loop_oracle(fused):
    """``exhaustive = True`` (every pair, obstacles included, at every substep) is the same step."""
    cfg = FlockingConfig(n_agents=6, n_obstacles=4)
    w, g = crowd(cfg, [(0.3, -0.2), (7.3, 1.0)], 0.5, seed=11, fused=fused)
    w.exhaustive = True
    hits = 0
    for _ in range(4):
        a = torch.rand(2, 6, 2, generator=g, dtype=F64) * 6 - 3
        hits += int(assert_step_matches_oracle(w, a).obstacle.sum())
    assert hits > 0
