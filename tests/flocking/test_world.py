"""flocking.world against slow obvious oracles: VMAS's integrator as a loop, pairwise collision loops."""

from __future__ import annotations

import math

import pytest
import torch

from flocking.config import FlockingConfig
from flocking.world import World


def make(cfg: FlockingConfig, n_envs: int = 3, seed: int = 0) -> World:
    w = World(cfg, n_envs, generator=torch.Generator().manual_seed(seed))
    w.reset()
    return w


# ---------------------------------------------------------------- spawning
def test_spawn_within_boxes_and_apart():
    cfg = FlockingConfig(n_agents=30, n_obstacles=50)
    w = make(cfg, n_envs=8)
    p, o = w.positions, w.obstacles
    r, R, c = cfg.agent_radius, cfg.obstacle_radius, cfg.spawn_clearance
    assert (p[..., 0] >= -7.5 + r).all() and (p[..., 0] <= -4.5).all()
    assert (p[..., 1].abs() <= 7.5 - r).all()
    assert (o[..., 0].abs() <= 3.5).all() and (o[..., 1].abs() <= 7.5 - R).all()
    for e in range(p.shape[0]):  # the obvious loop oracle
        for i in range(cfg.n_agents):
            for j in range(i):
                assert torch.dist(p[e, i], p[e, j]) >= 2 * r + c - 1e-6
            for k in range(cfg.n_obstacles):
                assert torch.dist(p[e, i], o[e, k]) >= r + R + c - 1e-6
        for k in range(cfg.n_obstacles):
            for m in range(k):
                assert torch.dist(o[e, k], o[e, m]) >= 2 * R + c - 1e-6
    assert torch.equal(w.velocities, torch.zeros_like(w.velocities))
    assert torch.equal(w.target_pos, torch.zeros(8, 2))


def test_spawn_too_crowded_raises():
    # 7 robots fit in this box (Oler's bound lets the config pass), rejection sampling cannot
    # find such a tight packing
    cfg = FlockingConfig(n_agents=7, agent_spawn_x=(-7.5, -7.3), agent_spawn_y=(-0.2, 0.2))
    with pytest.raises(RuntimeError, match="too crowded"):
        World(cfg, 1, generator=torch.Generator().manual_seed(0)).reset()


def test_reset_mask_touches_only_masked_envs():
    cfg = FlockingConfig(n_agents=6, n_obstacles=5)
    w = make(cfg, n_envs=4)
    w.step(torch.ones(4, 6, 2))
    before = (w.positions.clone(), w.velocities.clone(), w.obstacles.clone())
    mask = torch.tensor([False, True, False, True])
    w.reset(mask)
    for t_before, t_after in zip(before, (w.positions, w.velocities, w.obstacles), strict=True):
        assert torch.equal(t_before[~mask], t_after[~mask])
        assert not torch.equal(t_before[mask], t_after[mask])
    assert torch.equal(w.velocities[mask], torch.zeros(2, 6, 2))


def test_seeded_runs_are_bitwise_repeatable():
    cfg = FlockingConfig(n_agents=12, n_obstacles=10)
    runs = []
    for _ in range(2):
        w = make(cfg, n_envs=5, seed=7)
        g = torch.Generator().manual_seed(3)
        for _ in range(20):
            w.step(torch.rand(5, 12, 2, generator=g) * 6 - 3)
        runs.append((w.positions, w.velocities, w.obstacles))
    for a, b in zip(*runs, strict=True):
        assert torch.equal(a, b)
    other = make(cfg, n_envs=5, seed=8)
    assert not torch.equal(other.positions, make(cfg, n_envs=5, seed=7).positions)


# ---------------------------------------------------------------- dynamics
def vmas_free_flight(p, v, a, cfg: FlockingConfig, steps: int):
    """VMAS's integrator (core.py _integrate_state) written as scalar loops: the oracle."""
    p, v = [list(x) for x in p], [list(x) for x in v]
    h = cfg.dt / cfg.substeps
    for _ in range(steps):
        for i in range(len(p)):
            for c in range(2):
                v[i][c] *= 1 - cfg.drag
                for _ in range(cfg.substeps):
                    v[i][c] += a[i][c] * h
                    p[i][c] += v[i][c] * h
    return p, v


def test_free_flight_matches_vmas_integrator_and_terminal_speed():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0, agent_spawn_y=(-1.0, 1.0))
    w = World(cfg, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    w.positions = torch.tensor([[[-6.0, -1.0], [-6.0, 0.0], [-6.0, 1.0]]], dtype=torch.float64)
    a = torch.tensor([[[1.0, 0.0], [0.0, 2.0], [-0.5, 0.5]]], dtype=torch.float64)
    p0 = w.positions[0].tolist()
    for _ in range(30):
        w.step(a)
    p, v = vmas_free_flight(p0, [[0, 0]] * 3, a[0].tolist(), cfg, 30)
    assert torch.allclose(w.positions[0], torch.tensor(p, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(w.velocities[0], torch.tensor(v, dtype=torch.float64), atol=1e-12)
    for _ in range(200):
        w.step(a)
    speed = torch.linalg.vector_norm(w.velocities[0, 0])
    assert abs(float(speed) - cfg.terminal_speed(1.0)) < 1e-6  # 0.4 |a|


def test_target_follows_the_same_dynamics():
    cfg = FlockingConfig(n_agents=1, n_obstacles=0)
    w = make(cfg, n_envs=2)
    for _ in range(500):
        w.step(torch.zeros(2, 1, 2))
    p, v = vmas_free_flight([[0.0, 0.0]], [[0.0, 0.0]], [[0.2, 0.0]], cfg, 500)
    assert torch.allclose(w.target_pos, torch.tensor(p * 2), atol=1e-3)
    assert abs(float(w.target_vel[0, 0]) - 0.08) < 1e-5 and float(w.target_vel[0, 1]) == 0.0
    assert 3.5 < float(w.target_pos[0, 0]) < 7.5  # stays inside the arena for T = 500


def pairwise_flags(p, o, cfg: FlockingConfig):
    """Collision flags by a double loop over robot pairs and robot-obstacle pairs."""
    E, N, _ = p.shape
    rr = torch.zeros(E, N, dtype=torch.bool)
    ro = torch.zeros(E, N, dtype=torch.bool)
    for e in range(E):
        for i in range(N):
            for j in range(N):
                if i != j and float(torch.dist(p[e, i], p[e, j])) - 2 * cfg.agent_radius < 0.005:
                    rr[e, i] = True
            for k in range(o.shape[1]):
                gap = float(torch.dist(p[e, i], o[e, k])) - cfg.agent_radius - cfg.obstacle_radius
                if gap < 0.005:
                    ro[e, i] = True
    return rr, ro


@pytest.mark.parametrize("n_agents", [6, 40])  # dense path and candidate-list path
def test_collision_flags_match_pairwise_loop(n_agents):
    cfg = FlockingConfig(n_agents=n_agents, n_obstacles=12, collision_iterations=0)
    w = make(cfg, n_envs=3)
    g = torch.Generator().manual_seed(1)
    # a crowded hand-made state: robots and obstacles scattered in a 1 m box
    w.positions = torch.rand(3, n_agents, 2, generator=g) * 1.0
    w.obstacles = torch.rand(3, 12, 2, generator=g) * 1.0
    w.velocities = torch.zeros(3, n_agents, 2)
    rr, ro = pairwise_flags(w.positions, w.obstacles, cfg)
    assert rr.any() and (~rr).any() and ro.any() and (~ro).any()
    c = w.step(torch.zeros(3, n_agents, 2))
    assert torch.equal(c.robot, rr) and torch.equal(c.obstacle, ro)
    assert torch.equal(c.collided, rr | ro)


def test_candidate_lists_equal_all_pairs():
    """The pruned contact search gives the same trajectory as examining every pair."""
    cfg = FlockingConfig(n_agents=40, n_obstacles=30, agent_spawn_x=(-7.5, -6.5))
    fast, slow = make(cfg, n_envs=4, seed=2), make(cfg, n_envs=4, seed=2)
    slow.exhaustive = True  # every pair at every substep
    g = torch.Generator().manual_seed(5)
    hits = 0
    for _ in range(40):
        a = torch.rand(4, 40, 2, generator=g) * 6 - 3
        cf, cs = fast.step(a), slow.step(a)
        assert torch.equal(cf.robot, cs.robot) and torch.equal(cf.obstacle, cs.obstacle)
        hits += int(cf.collided.sum())
        assert torch.allclose(fast.positions, slow.positions, atol=1e-5)
        assert torch.allclose(fast.velocities, slow.velocities, atol=1e-4)
    assert hits > 0  # the scenario really exercised contacts


def test_robots_do_not_pass_through_each_other():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    w = World(cfg, 1, generator=torch.Generator().manual_seed(0))
    w.positions = torch.tensor([[[-1.0, 0.0], [1.0, 0.0]]])
    a = torch.tensor([[[3.0, 0.0], [-3.0, 0.0]]])
    flagged = False
    for _ in range(60):
        c = w.step(a)
        flagged |= bool(c.robot.all())
        gap = float(torch.dist(w.positions[0, 0], w.positions[0, 1])) - 0.1
        assert gap > -1e-3
        assert float(w.positions[0, 0, 0]) < float(w.positions[0, 1, 0])  # order kept
    assert flagged
    assert torch.allclose(w.positions[0, 0], -w.positions[0, 1], atol=1e-5)  # symmetric


def test_robot_cannot_enter_an_obstacle_or_leave_the_arena():
    cfg = FlockingConfig(n_agents=2, n_obstacles=1)
    w = World(cfg, 1, generator=torch.Generator().manual_seed(0))
    w.positions = torch.tensor([[[-1.0, 0.0], [7.0, 3.0]]])
    w.obstacles = torch.tensor([[[0.0, 0.0]]])
    a = torch.tensor([[[3.0, 0.0], [3.0, 3.0]]])  # ram the obstacle / the corner
    for _ in range(100):
        c = w.step(a)
        d = float(torch.linalg.vector_norm(w.positions[0, 0] - w.obstacles[0, 0]))
        assert d > 0.15 - 1e-4
        assert float(w.positions[0, 0, 0]) < 0.0
    assert bool(c.obstacle[0, 0]) and not bool(c.obstacle[0, 1]) and not bool(c.robot.any())
    assert torch.allclose(w.positions[0, 1], torch.tensor([7.45, 7.45]))
    assert torch.equal(w.velocities[0, 1], torch.zeros(2))


def test_hundred_robots_spawn_and_step():
    cfg = FlockingConfig(n_agents=120, n_obstacles=50)
    w = make(cfg, n_envs=2)
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        c = w.step(torch.rand(2, 120, 2, generator=g) * 6 - 3)
    assert c.collided.shape == (2, 120) and torch.isfinite(w.positions).all()


def test_neighbours_are_the_interaction_ball():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0, interaction_range=1.0)
    w = World(cfg, 1)
    w.positions = torch.tensor([[[0.0, 0.0], [0.9, 0.0], [2.0, 0.0]]])
    expected = torch.tensor([[[False, True, False], [True, False, False], [False, False, False]]])
    assert torch.equal(w.neighbours(), expected)


def test_bad_accelerations_shape():
    w = make(FlockingConfig(n_agents=3, n_obstacles=0), n_envs=2)
    with pytest.raises(ValueError, match="shape"):
        w.step(torch.zeros(2, 3))


def test_budget_fallback_recomputes_over_all_pairs(monkeypatch):
    """If a robot leaves its displacement budget, the step is redone exhaustively."""
    cfg = FlockingConfig(n_agents=40, n_obstacles=30, agent_spawn_x=(-7.5, -6.5))
    fast, slow = make(cfg, n_envs=2, seed=4), make(cfg, n_envs=2, seed=4)
    fast.fused = False  # the plain path (test_fused.py checks the fused one's fallback)
    fast.compiled = slow.compiled = False  # test_kernels.py checks the kernel's fallback
    slow.exhaustive = True
    calls = []
    original = World._run_substeps

    def failing_first(self, start, a, plan, budget, walls):
        out = original(self, start, a, plan, budget, walls)
        calls.append(budget is None)
        return out._replace(within_budget=False) if budget is not None else out

    monkeypatch.setattr(World, "_run_substeps", failing_first)
    a = torch.rand(2, 40, 2, generator=torch.Generator().manual_seed(0)) * 6 - 3
    for _ in range(3):
        fast.step(a)
    assert calls[:2] == [False, True]  # pruned attempt rejected, then the all-pairs run
    monkeypatch.setattr(World, "_run_substeps", original)
    for _ in range(3):
        slow.step(a)
    assert torch.allclose(fast.positions, slow.positions, atol=1e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_same_code_on_cuda():
    cfg = FlockingConfig(n_agents=20, n_obstacles=20)
    w = World(cfg, 8, device="cuda", generator=torch.Generator("cuda").manual_seed(0))
    w.reset()
    g = torch.Generator("cuda").manual_seed(1)
    for _ in range(10):
        c = w.step(torch.rand(8, 20, 2, device="cuda", generator=g) * 6 - 3)
    assert w.positions.is_cuda and c.collided.is_cuda and torch.isfinite(w.positions).all()


# ---------------------------------------------------------------- walls inside the contact solver
def deepest_overlap(positions, obstacles, cfg: FlockingConfig) -> float:
    """The deepest overlap of any robot with a wall, a robot or an obstacle, by plain loops."""
    r, R, L = cfg.agent_radius, cfg.obstacle_radius, cfg.arena_half_size
    p, o = positions.tolist(), obstacles.tolist()
    worst = 0.0
    for e in range(len(p)):
        for i, (x, y) in enumerate(p[e]):
            worst = max(worst, abs(x) + r - L, abs(y) + r - L)
            for xj, yj in p[e][:i]:
                worst = max(worst, 2 * r - math.hypot(x - xj, y - yj))
            for xk, yk in o[e]:
                worst = max(worst, r + R - math.hypot(x - xk, y - yk))
    return worst


def run_recording_substeps(monkeypatch, w: World, action, steps: int) -> float:
    """Step ``w`` under ``action(w)``; the deepest overlap after every substep (loop oracle)."""
    seen = []
    w.compiled = False  # the torch paths, observed per substep (test_kernels.py: the kernel)
    if w.fused:  # the default: packed [2, bodies] state, robots first
        packed = World._project_packed

        def recording(self, p, v, plan, obstacles, walls):
            out = packed(self, p, v, plan, obstacles, walls)
            E, N = self.n_envs, self.config.n_agents
            seen.append(out[0][:, : E * N].T.reshape(E, N, 2))
            return out

        monkeypatch.setattr(World, "_project_packed", recording)
    else:
        plain = World._project_contacts

        def recording(self, b, plan, walls, far):
            out = plain(self, b, plan, walls, far)
            E, N = self.n_envs, self.config.n_agents
            seen.append(torch.stack((out[0].px, out[0].py), -1).view(E, N, 2))
            return out

        monkeypatch.setattr(World, "_project_contacts", recording)
    worst = 0.0
    for _ in range(steps):
        seen.clear()
        w.step(action(w))
        assert len(seen) >= w.config.substeps
        worst = max(worst, *(deepest_overlap(p, w.obstacles, w.config) for p in seen))
    return worst


def test_corner_crush_leaves_no_overlap(monkeypatch):
    """10 robots at full thrust into the north-east corner: the wall clamp used to run after the
    contacts and pushed robots back into each other (up to 37 mm deep, two robots at one point)."""
    cfg = FlockingConfig(n_agents=10, n_obstacles=0)
    w = make(cfg, n_envs=8)
    corner = torch.tensor([7.5, 7.5])

    def towards_corner(w):
        d = corner - w.positions
        return 3 * d / d.norm(dim=-1, keepdim=True)

    for _ in range(100):  # fly in unobserved (the loop oracle is slow)
        w.step(towards_corner(w))
    worst = run_recording_substeps(monkeypatch, w, towards_corner, 100)
    assert worst <= cfg.overlap_tolerance + 1e-5
    # they did pile up in the corner
    assert (w.positions > 6.5).all()
    assert float(w.surface_gaps()[0].amin()) < 0.0


def test_line_of_robots_against_a_wall(monkeypatch):
    """A line of 10 robots thrusting east into the wall: the push must travel the whole line."""
    cfg = FlockingConfig(n_agents=10, n_obstacles=0)
    w = World(cfg, 1)
    x = 7.45 - 0.11 * torch.arange(10.0)
    w.positions = torch.stack((x, torch.zeros(10)), -1).unsqueeze(0)
    push = torch.tensor([[[3.0, 0.0]]]).expand(1, 10, 2)
    worst = run_recording_substeps(monkeypatch, w, lambda w: push, 25)
    assert worst <= cfg.overlap_tolerance + 1e-5
    # the line is packed against the wall, held there (the residual speed is what the last
    # substep's thrust adds and the passes do not entirely remove), in order
    assert math.isclose(float(w.positions[0, 0, 0]), 7.45, abs_tol=1e-5)
    assert (w.positions[0, :, 0].diff() < 0).all()
    assert float(w.positions[0, :, 0].diff().max()) > -0.1 - 1e-3 - 1e-5
    assert float(w.velocities.abs().max()) < 0.2  # free, one step's thrust alone gives 0.3


def test_robots_between_an_obstacle_and_a_wall(monkeypatch):
    """Robots slide west along the north wall into an obstacle that touches the wall: the first is
    wedged between the two (the old order, contacts then walls, left them up to 8.5 mm deep)."""
    cfg = FlockingConfig(n_agents=5, n_obstacles=1)
    w = World(cfg, 1)
    w.positions = torch.tensor([[[0.16 + 0.11 * i, 7.45] for i in range(5)]])
    w.obstacles = torch.tensor([[[0.0, 7.4]]])  # its surface touches the wall y = 7.5
    push = torch.tensor([[[-3.0, 1.0]]]).expand(1, 5, 2)
    worst = run_recording_substeps(monkeypatch, w, lambda w: push, 60)
    assert worst <= cfg.overlap_tolerance + 1e-5
    # the first robot sits in the wedge: on the wall, touching the obstacle
    wedge = math.sqrt(0.15**2 - 0.05**2)
    assert abs(float(w.positions[0, 0, 0]) - wedge) < 2e-3
    assert math.isclose(float(w.positions[0, 0, 1]), 7.45, abs_tol=1e-6)


def test_a_crowd_in_the_obstacle_field_stays_within_the_tolerance(monkeypatch):
    """Everyone thrusts at full power towards one point inside the obstacle field."""
    cfg = FlockingConfig(n_agents=30, n_obstacles=50)
    w = make(cfg, n_envs=2, seed=0)

    def inwards(w):
        d = -w.positions
        return 3 * d / d.norm(dim=-1, keepdim=True)

    for _ in range(60):  # fly in unobserved (the loop oracle is slow)
        w.step(inwards(w))
    worst = run_recording_substeps(monkeypatch, w, inwards, 20)
    assert worst <= cfg.overlap_tolerance + 1e-5
    gap_rr, gap_ro = w.surface_gaps()
    assert float(gap_rr.min()) < 0.0 or float(gap_ro.min()) < 0.0  # in contact


# ---------------------------------------------------------------- the contact outcome
def test_overlapping_robots_at_rest_end_touching_each_moved_by_half():
    """Two robots at rest, 0.02 m inside each other, one step with no acceleration: each moves by
    δ/2 = 0.01 along the line of centres and they end exactly touching (a push of δ would open a
    0.02 m gap; issue 15)."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    w = World(cfg, 1, dtype=torch.float64)
    start = torch.tensor([[[0.0, 0.0], [0.06, 0.08]]], dtype=torch.float64)  # 0.1 apart: 0.08
    start[0, 1] = start[0, 1] * 0.08 / 0.1
    w.positions = start.clone()
    w.step(torch.zeros(1, 2, 2, dtype=torch.float64))
    gap = float(torch.dist(w.positions[0, 0], w.positions[0, 1])) - 2 * cfg.agent_radius
    assert abs(gap) < 1e-12
    n = (start[0, 1] - start[0, 0]) / 0.08
    assert torch.allclose(w.positions[0, 0], start[0, 0] - 0.01 * n, atol=1e-12)
    assert torch.allclose(w.positions[0, 1], start[0, 1] + 0.01 * n, atol=1e-12)
    assert torch.equal(w.velocities, torch.zeros_like(w.velocities))


def test_overlapping_an_obstacle_the_robot_takes_the_whole_push():
    cfg = FlockingConfig(n_agents=1, n_obstacles=1)
    w = World(cfg, 1, dtype=torch.float64)
    w.positions = torch.tensor([[[0.13, 0.0]]], dtype=torch.float64)  # 0.02 inside
    w.obstacles = torch.tensor([[[0.0, 0.0]]], dtype=torch.float64)
    w.step(torch.zeros(1, 1, 2, dtype=torch.float64))
    assert torch.allclose(w.positions[0, 0], torch.tensor([0.15, 0.0], dtype=torch.float64))
    assert torch.equal(w.obstacles, torch.zeros(1, 1, 2, dtype=torch.float64))


def test_world_refuses_bad_arguments():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    with pytest.raises(ValueError, match="n_envs must be an int >= 1, got True"):
        World(cfg, True)
    with pytest.raises(TypeError, match="config must be a FlockingConfig, got dict"):
        World({"n_agents": 2}, 1)
    w = World(cfg, 1)
    with pytest.raises(TypeError, match="accelerations must be a torch.Tensor, got list"):
        w.step([[[0.0, 0.0], [0.0, 0.0]]])
