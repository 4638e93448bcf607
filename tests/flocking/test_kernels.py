"""Issue 12: the Numba kernels (flocking/kernels.py) against the torch code they replace.

Each kernel does the torch code's float operations in the same order; only the rounding of a
square root differs (torch's vectorised float32 sqrt is not always correctly rounded, and which
vector code torch and Numba run depends on the CPU), so results are compared to a tolerance and
flags exactly. Why each tolerance holds on any CPU (issue 24):

- LIDAR readings (at most 0.2 m): the two casts differ only in the rounding of one square root,
  at most a few ulps of a reading (float32: about 1e-8 m); 1e-5 is hundreds of times that.
- The world step, few contacts (random flights, crowds with 0 or 1 pass): a few ulps of the
  coordinates (float32 ulp at |x| <= 3 m: 2.4e-7); 1e-5 is 40 ulps.
- The world step, crowds with 64 contact passes: each pass pushes on positions the last pass
  moved, so a 1-ulp difference of a square root grows by the passes (here about 500 ulps in one
  step: 1.2e-4 m in float32 on an AVX-512 CPU, 1.7e-13 m in float64). That growth is a property of
  the crowd, not of a CPU, so these are compared in float64, to 1e-9 m: a growth of 2 million ulps
  would still pass, and a wrong pair, pass or push (millimetres) would not.

In float64 the world kernel is also held to the scalar-loop oracle by
tests/flocking/test_pinned_world.py (its "compiled" path). ``make test-portable`` reruns these
tests under other CPU code paths (MKL_CBWR=COMPATIBLE, ATEN_CPU_CAPABILITY=default,
NUMBA_CPU_NAME=generic), so that a tolerance tuned to one machine fails on a developer's machine.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from flocking import energies, kernels
from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
from flocking.geometry import distances, neighbourhoods
from flocking.rewards import RewardInputs, SimpleReward
from flocking.sensors import _cast, ray_directions
from flocking.world import World

STATE = ("positions", "velocities", "target_pos", "target_vel")
# the compiled functions of flocking.kernels (not its constants and checks)
KERNELS = [n for n in kernels.__all__ if n not in ("WORLD_CONSTANTS", "available", "usable")]


def state_of(w: World) -> tuple[torch.Tensor, ...]:
    return tuple(getattr(w, name) for name in STATE)


def set_state(w: World, state) -> None:
    for name, value in zip(STATE, state, strict=True):
        setattr(w, name, value)


def step_both(w: World, a: torch.Tensor, exhaustive: bool = False):
    """One step from the same state by the kernel and by the fused torch step; both outcomes."""
    start = state_of(w)
    out = {}
    for compiled in (True, False):
        set_state(w, start)
        w.compiled, w.exhaustive = compiled, exhaustive
        c = w.step(a)
        out[compiled] = (state_of(w), c)
    w.compiled, w.exhaustive = True, False
    set_state(w, out[True][0])
    return out[True], out[False]


def assert_close_step(kernel, torch_step, atol: float = 1e-5) -> None:
    (ks, kc), (ts, tc) = kernel, torch_step
    for name, x, y in zip(STATE, ks, ts, strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape, name
        torch.testing.assert_close(x, y, rtol=0, atol=atol, msg=name)
    assert torch.equal(kc.robot, tc.robot) and torch.equal(kc.obstacle, tc.obstacle)


def test_the_kernels_are_the_default_on_cpu():
    assert kernels.available()
    w = World(FlockingConfig(), 2)
    assert w.compiled is True and w.fused is True
    assert FlockingEnv(FlockingConfig(n_agents=3, n_obstacles=1), 2, seed=0).world.compiled


# ---------------------------------------------------------------- the world step
@pytest.mark.parametrize(
    ("n_agents", "n_obstacles", "n_envs"), [(10, 10, 64), (30, 50, 8), (4, 0, 16), (1, 3, 4)]
)
def test_world_kernel_equals_the_torch_step_on_random_flights(n_agents, n_obstacles, n_envs):
    cfg = FlockingConfig(n_agents=n_agents, n_obstacles=n_obstacles)
    w = World(cfg, n_envs, generator=torch.Generator().manual_seed(n_agents))
    w.reset()
    g = torch.Generator().manual_seed(1)
    hits = 0
    for _ in range(40):
        a = torch.rand(n_envs, n_agents, 2, generator=g) * 6 - 3
        kernel, torch_step = step_both(w, a)
        assert_close_step(kernel, torch_step)
        hits += int(kernel[1].collided.sum())
    if n_agents >= 10:
        assert hits > 0  # contacts happened


def crowd_world(
    cfg: FlockingConfig, n_envs: int, size: float, seed: int, dtype: torch.dtype = torch.float32
) -> World:
    """Robots and obstacles dropped overlapping into a ``size`` box at the arena's corner."""
    g = torch.Generator().manual_seed(seed)
    w = World(cfg, n_envs, generator=g, dtype=dtype)
    w.reset()
    L = cfg.arena_half_size - cfg.agent_radius
    corner = torch.tensor([L - size / 2, L - size / 2])
    w.positions = corner + (torch.rand(n_envs, cfg.n_agents, 2, generator=g) - 0.5) * size
    w.obstacles = corner + (torch.rand(n_envs, cfg.n_obstacles, 2, generator=g) - 0.5) * size
    w.velocities = torch.randn(n_envs, cfg.n_agents, 2, generator=g)
    w.positions = w.positions.clamp(-L, L)
    w.positions[0, 1] = w.positions[0, 0]  # coincident robots
    for name in ("positions", "obstacles", "velocities"):
        setattr(w, name, getattr(w, name).to(dtype))
    return w


@pytest.mark.parametrize(
    ("iterations", "max_speed", "dtype", "atol"),
    [
        (64, None, torch.float64, 1e-9),
        (64, 0.7, torch.float64, 1e-9),
        (1, None, torch.float64, 1e-9),
        (1, None, torch.float32, 1e-5),
        (0, None, torch.float32, 1e-5),
    ],
)
def test_world_kernel_equals_the_torch_step_in_crowds_at_the_walls(
    iterations, max_speed, dtype, atol
):
    """Overlapping crowds in a corner, coincident robots, many passes (or one, or flags only),
    with and without the speed cap; many passes in float64 (the module docstring says why)."""
    cfg = FlockingConfig(
        n_agents=12, n_obstacles=6, collision_iterations=iterations, max_speed=max_speed
    )
    w = crowd_world(cfg, 6, 0.5, seed=iterations, dtype=dtype)
    g = torch.Generator().manual_seed(2)
    for step in range(15):
        a = (torch.rand(6, 12, 2, generator=g) * 6 - 3).to(dtype)
        kernel, torch_step = step_both(w, a, exhaustive=step % 3 == 0)
        assert_close_step(kernel, torch_step, atol=atol)


def test_the_exhaustive_kernel_equals_the_pruned_one_bit_for_bit():
    """Pruning only leaves out pairs that cannot meet: the same floats, pair by pair."""
    cfg = FlockingConfig(n_agents=10, n_obstacles=10)
    a = torch.rand(32, 10, 2, generator=torch.Generator().manual_seed(3)) * 6 - 3
    pruned = World(cfg, 32, generator=torch.Generator().manual_seed(5))
    pruned.reset()
    full = World(cfg, 32, generator=torch.Generator().manual_seed(5))
    full.reset()
    full.exhaustive = True
    for _ in range(30):
        cp, cf = pruned.step(a), full.step(a)
        assert torch.equal(cp.robot, cf.robot) and torch.equal(cp.obstacle, cf.obstacle)
        for name in STATE:
            assert torch.equal(getattr(pruned, name), getattr(full, name)), name


def kernel_call(w: World, a: torch.Tensor, prune: bool):
    cfg = w.config
    r, R, tol, s = cfg.agent_radius, cfg.obstacle_radius, cfg.collision_tolerance, 0.05
    p, v, tp, tv = (t.clone() for t in state_of(w))
    E, N = w.n_envs, cfg.n_agents
    hit_r, hit_o = np.empty((E, N), np.bool_), np.empty((E, N), np.bool_)
    ok = kernels.world_step(
        p.numpy(), v.numpy(), a.numpy(), w.obstacles.numpy(), tp.numpy(), tv.numpy(),
        w._constants_for_kernel(), cfg.substeps, cfg.collision_iterations, cfg.dt,
        2 * r + tol + s, r + R + tol + s / 2, s, prune, hit_r, hit_o,
    )  # fmt: skip
    return ok, p


def test_a_robot_pushed_out_of_its_budget_makes_the_kernel_redo_the_step():
    """test_pinned_world.py's case: robots 1 and 2 sit (coincident) 1 mm from robot 0 and push it
    0.099 m, beyond its budget, onto robot 3, which its plan left out: the pruned kernel reports
    it, and World.step redoes the step over every pair."""
    cfg = FlockingConfig(n_agents=4, n_obstacles=1)
    w = World(cfg, 1)
    w.positions = torch.tensor([[[0.0, 0.0], [-0.001, 0.0], [-0.001, 0.0], [0.16, 0.0]]])
    w.obstacles = torch.tensor([[[-3.0, -3.0]]])
    a = torch.zeros(1, 4, 2)
    assert kernel_call(w, a, prune=True)[0] is False
    ok, p = kernel_call(w, a, prune=False)
    assert ok is True
    kernel, torch_step = step_both(w, a)
    assert_close_step(kernel, torch_step)
    torch.testing.assert_close(kernel[0][0], p, rtol=0, atol=0)  # World.step took the redo


def test_the_kernel_writes_new_tensors_and_keeps_the_dtype():
    cfg = FlockingConfig(n_agents=5, n_obstacles=2)
    for dtype in (torch.float32, torch.float64):
        w = World(cfg, 3, dtype=dtype, generator=torch.Generator().manual_seed(0))
        w.reset()
        before = [t.clone() for t in state_of(w)]
        held = state_of(w)
        w.step(torch.ones(3, 5, 2, dtype=dtype))
        for name, old, kept, new in zip(STATE, before, held, state_of(w), strict=True):
            assert torch.equal(old, kept), name  # what was handed out keeps its values
            assert new.dtype == dtype and new.is_contiguous(), name
        assert not torch.equal(w.positions, before[0])


def deepest_overlap(w: World) -> float:
    """The deepest overlap with a wall, a robot or an obstacle, by plain loops (float64)."""
    cfg = w.config
    r, R, L = cfg.agent_radius, cfg.obstacle_radius, cfg.arena_half_size
    worst = 0.0
    for pe, oe in zip(w.positions.tolist(), w.obstacles.tolist(), strict=True):
        for i, (x, y) in enumerate(pe):
            worst = max(worst, abs(x) + r - L, abs(y) + r - L)
            for xj, yj in pe[:i]:
                worst = max(worst, 2 * r - math.hypot(x - xj, y - yj))
            for xk, yk in oe:
                worst = max(worst, r + R - math.hypot(x - xk, y - yk))
    return worst


def test_the_kernel_holds_a_corner_crush_and_a_crowd_in_the_obstacles():
    """tests/flocking/test_world.py's crowds, stepped by the kernel: no overlap deeper than the
    tolerance after any step, and the torch step from each state agrees."""
    corner = FlockingConfig(n_agents=10, n_obstacles=0)
    field = FlockingConfig(n_agents=30, n_obstacles=50)
    for cfg, aim, n_envs in ((corner, torch.tensor([7.5, 7.5]), 4), (field, torch.zeros(2), 2)):
        w = World(cfg, n_envs, generator=torch.Generator().manual_seed(0))
        w.reset()
        for step in range(120):
            d = aim - w.positions
            a = 3 * d / d.norm(dim=-1, keepdim=True)
            if step % 10 == 9:
                kernel, torch_step = step_both(w, a)
                assert_close_step(kernel, torch_step, atol=1e-4)
            else:
                w.step(a)
            if step >= 60:
                assert deepest_overlap(w) <= cfg.overlap_tolerance + 1e-5
        gap_rr, gap_ro = w.surface_gaps()
        assert float(gap_rr.min()) < 0.0 or float(gap_ro.min()) < 0.0  # in contact


def test_compiled_without_numba_is_refused_by_name(monkeypatch):
    on = World(FlockingConfig(n_agents=2, n_obstacles=0), 1)
    monkeypatch.setenv("GIBBS_MARL_NO_NUMBA", "1")
    assert not kernels.available()
    w = World(FlockingConfig(n_agents=2, n_obstacles=0), 1)
    assert w.compiled is False  # the torch step where the kernels cannot run
    w.step(torch.zeros(1, 2, 2))
    with pytest.raises(RuntimeError, match="World.compiled needs Numba"):
        w.compiled = True
    assert w.compiled is False
    msg = "^World.compiled needs Numba and GIBBS_MARL_NO_NUMBA unset; set compiled = False$"
    with pytest.raises(RuntimeError, match=msg):
        on.step(torch.zeros(1, 2, 2))  # switched off after it was set: refused, not ignored
    env = FlockingEnv(FlockingConfig(n_agents=3, n_obstacles=1), 2, seed=0)
    assert env.world.compiled is False
    env.reset()
    env.step(torch.zeros(2, 3, 2))  # the whole env on the torch code


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_compiled_on_cuda_is_refused_by_name():
    w = World(FlockingConfig(n_agents=2, n_obstacles=0), 1, device="cuda")
    assert w.compiled is False
    with pytest.raises(ValueError, match="CPU only"):
        w.compiled = True


# ---------------------------------------------------------------- LIDAR
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("ray_start", [0.0, 0.05])
@pytest.mark.parametrize(("n", "o"), [(10, 10), (30, 50), (4, 0), (1, 3)])
def test_lidar_kernel_equals_the_tensor_cast(n, o, ray_start, dtype):
    g = torch.Generator().manual_seed(n + o)
    p = (torch.rand(6, n, 2, generator=g) * 1.5).to(dtype)  # crowded: much in reach
    obstacles = (torch.rand(6, o, 2, generator=g) * 1.5).to(dtype)
    if o:
        p[0, 0] = obstacles[0, 0]  # inside an obstacle: reads 0
    dirs = ray_directions(12, dtype=dtype)
    radii = torch.tensor([0.1] * o + [0.05] * n, dtype=torch.float64)
    circles = torch.cat((obstacles, p), 1)
    cases = [
        (obstacles, 0.1, False),  # obstacles only, one radius
        (p, 0.05, True),  # the robots themselves
        (circles, radii, o),  # both at once, a radius per circle
    ]
    seen = 0
    for centres, radius, exclude in cases:
        got = _cast(p, centres, radius, dirs, 0.2, ray_start, exclude, compiled=True)
        want = _cast(p, centres, radius, dirs, 0.2, ray_start, exclude, compiled=False)
        assert got.dtype == want.dtype == dtype and got.shape == want.shape
        torch.testing.assert_close(got, want, rtol=0, atol=1e-5)
        seen += int((want < 0.2).sum())
    assert seen > 0
    if o:
        got = _cast(p, obstacles, 0.1, dirs, 0.2, ray_start, False, compiled=True)
        assert (got[0, 0] == 0).all()


# ---------------------------------------------------------------- distances and simple rewards
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_env_distances_and_neighbours_equal_the_geometry_functions(dtype):
    cfg = FlockingConfig(n_agents=9, n_obstacles=2)
    env = FlockingEnv(cfg, 5, seed=0)
    g = torch.Generator().manual_seed(0)
    env.world.positions = (torch.rand(5, 9, 2, generator=g) * 2).to(dtype)
    env.world.positions[0, 3] = env.world.positions[0, 2]  # coincident
    dist, nbrs = env._distances()
    want = distances(env.world.positions)
    assert dist.dtype == dtype and nbrs.dtype == torch.bool
    torch.testing.assert_close(dist, want, rtol=0, atol=1e-6)
    assert torch.equal(nbrs, neighbourhoods(want, cfg.interaction_range))
    assert torch.equal(dist, dist.transpose(1, 2))  # each pair computed once


def test_simple_reward_kernel_equals_its_tensor_code():
    cfg = FlockingConfig(n_agents=7, n_obstacles=3)
    env = FlockingEnv(cfg, 8, seed=0)
    env.reset()
    g = torch.Generator().manual_seed(0)
    schemes = {c: SimpleReward(cfg) for c in (True, False)}
    for step in range(12):
        obs, _, _, _, info = env.step(torch.rand(8, 7, 2, generator=g) * 6 - 3)
        lidar = env._lidar.clone()
        lidar[0, 0, :3] = torch.tensor([0.0, -0.004, 0.0049])  # hits, one negative reading
        dist, nbrs = env._distances()
        inputs = RewardInputs(
            env.world.positions,
            env.world.velocities,
            env.world.target_pos,
            env.world.target_vel,
            info["accelerations"],
            lidar,
            dist,
            nbrs,
            info["collisions"],
        )
        with_ = {c: dataclasses.replace(inputs, compiled=c) for c in (True, False)}
        if step == 0:
            for c, scheme in schemes.items():
                scheme.reset(with_[c])
            continue
        pk = schemes[True]._potentials(with_[True])
        pt = schemes[False]._potentials(with_[False])
        for x, y in zip(pk, pt, strict=True):
            assert x.dtype == y.dtype
            torch.testing.assert_close(x, y, rtol=1e-6, atol=1e-6)  # sums of up to 1e3: ulps
        (rk, tk), (rt, tt) = schemes[True](with_[True]), schemes[False](with_[False])
        # R^d is a difference of such sums: a few of their ulps
        torch.testing.assert_close(rk, rt, rtol=0, atol=1e-4)
        for name in tt:
            assert tk[name].dtype == tt[name].dtype, name
            torch.testing.assert_close(tk[name], tt[name], rtol=0, atol=1e-4, msg=name)
        assert float(tk["collision"][0, 0]) == pytest.approx(-3 * cfg.delta_c)


def test_the_compiled_env_steps_like_the_torch_env():
    """Twin environments, one on the kernels and one on torch, from the same state each step."""
    cfg = FlockingConfig(n_agents=10, n_obstacles=10)
    envs = {c: FlockingEnv(cfg, 16, seed=3) for c in (True, False)}
    for c, env in envs.items():
        env.world.compiled = c
        env.reset()
    g = torch.Generator().manual_seed(4)
    for _ in range(20):
        a = torch.rand(16, 10, 2, generator=g) * 6 - 3
        (ok, rk, *_, ik), (ot, rt, *_, it) = (envs[c].step(a) for c in (True, False))
        torch.testing.assert_close(ok, ot, rtol=0, atol=1e-4)
        torch.testing.assert_close(rk, rt, rtol=0, atol=1e-4)
        assert torch.equal(ik["collisions"], it["collisions"])
        assert torch.equal(ik["neighbours"], it["neighbours"])
        for name in STATE:  # start the next step from one state
            setattr(envs[False].world, name, getattr(envs[True].world, name).clone())
        envs[False].reward_scheme._prev_target_dist = envs[True].reward_scheme._prev_target_dist
        envs[False].reward_scheme._prev_spacing = envs[True].reward_scheme._prev_spacing


# ---------------------------------------------------------------- Gibbs pairwise energies
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_pairwise_energy_kernel_equals_the_tensor_code(dtype):
    """Means of ψ_d and ψ_v over N_i, with coincident robots and robots without neighbours."""
    g = torch.Generator().manual_seed(7)
    E, N = 6, 9
    p = (torch.rand(E, N, 2, generator=g) * 2).to(dtype)
    p[0, 1] = p[0, 0]  # coincident: |p_ji|² floored at tiny, ψ_v = 0
    v = torch.randn(E, N, 2, generator=g).to(dtype)
    near = neighbourhoods(distances(p), 1.0)
    near[1, 2] = False  # a robot with no neighbours: 0, not 0/0
    near[1, :, 2] = False
    lidar = (torch.rand(E, N, 12, generator=g) * 0.2).to(dtype)
    inputs = energies.EnergyInputs(p, v, p[:, 0], v[:, 0], v, lidar, near, lidar_range=0.2)
    k = energies.GibbsCoefficients()
    got = energies.local_energy_terms(inputs, k, compiled=True)
    want = energies.local_energy_terms(inputs, k, compiled=False)
    assert got.keys() == want.keys()
    for name in want:
        assert got[name].dtype == want[name].dtype == dtype, name
        torch.testing.assert_close(got[name], want[name], rtol=1e-5, atol=1e-6, msg=name)
    assert float(got["psi_d"][1, 2]) == 0.0 and float(got["psi_v"][1, 2]) == 0.0
    assert float(got["psi_v"].abs().sum()) > 0 and float(got["psi_d"].abs().sum()) > 0


def test_the_compiled_gibbs_env_steps_like_the_torch_env():
    cfg = FlockingConfig(n_agents=10, n_obstacles=10)
    envs = {c: FlockingEnv(cfg, 8, reward="gibbs", seed=3) for c in (True, False)}
    for c, env in envs.items():
        env.world.compiled = c
        env.reset()
    g = torch.Generator().manual_seed(4)
    for _ in range(10):
        a = torch.randint(0, envs[True].n_actions, (8, 10), generator=g)
        (ok, rk, *_, ik), (ot, rt, *_, it) = (envs[c].step(a) for c in (True, False))
        for key in ot:
            if ot[key].is_floating_point():
                torch.testing.assert_close(ok[key], ot[key], rtol=0, atol=1e-4, msg=key)
            else:
                assert torch.equal(ok[key], ot[key]), key
        torch.testing.assert_close(rk, rt, rtol=1e-4, atol=1e-5)
        for name in STATE:  # start the next step from one state
            setattr(envs[False].world, name, getattr(envs[True].world, name).clone())


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_an_env_on_a_world_with_compiled_off_calls_no_kernel(monkeypatch, reward):
    """``world.compiled`` is the env's one switch: off, the world, LIDAR, distances, rewards and
    observations all run the torch code (every kernel here raises if called)."""

    def refuse(*args, **kwargs):
        raise AssertionError("a kernel ran")

    env = FlockingEnv(FlockingConfig(n_agents=5, n_obstacles=2), 3, reward=reward, seed=0)
    env.world.compiled = False
    for name in KERNELS:
        monkeypatch.setattr(kernels, name, refuse)
    env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        if env.discrete:
            env.step(torch.randint(0, env.n_actions, (3, 5), generator=g))
        else:
            env.step(torch.rand(3, 5, 2, generator=g) * 6 - 3)
    monkeypatch.undo()
    env.world.compiled = True
    with pytest.raises(AssertionError, match="a kernel ran"):
        for name in KERNELS:
            monkeypatch.setattr(kernels, name, refuse)
        env.step(torch.zeros(3, 5, dtype=torch.long) if env.discrete else torch.zeros(3, 5, 2))


def test_tensors_that_need_gradients_take_the_tensor_code():
    """A kernel's result has no autograd history, so inputs that need gradients (or sit on
    another device, or mix dtypes) keep the tensor code: gradients flow, values agree."""
    g = torch.Generator().manual_seed(9)
    p = (torch.rand(2, 5, 2, generator=g) * 0.6).requires_grad_()
    obstacles = torch.rand(2, 3, 2, generator=g) * 0.6
    assert not kernels.usable(p, obstacles)
    assert not kernels.usable(p.detach(), obstacles.double())
    assert kernels.usable(p.detach(), obstacles, torch.zeros(2, 5, dtype=torch.bool))
    dirs = ray_directions(12)
    reading = _cast(p, obstacles, 0.1, dirs, 0.2, 0.05, False)
    assert reading.requires_grad
    torch.testing.assert_close(
        reading.detach(),
        _cast(p.detach(), obstacles, 0.1, dirs, 0.2, 0.05, False),
        atol=1e-5,
        rtol=0,
    )
    v = torch.randn(2, 5, 2, generator=g)
    near = neighbourhoods(distances(p.detach()), 1.0)
    lidar = torch.rand(2, 5, 12, generator=g) * 0.2
    inputs = energies.EnergyInputs(p, v, p[:, 0].detach(), v[:, 0], v, lidar, near)
    terms = energies.local_energy_terms(inputs)
    total = sum(t.sum() for t in terms.values())
    total.backward()
    assert p.grad is not None and bool(p.grad.abs().sum() > 0)


# ---------------------------------------------------------------- when the kernels are chosen
def spy(monkeypatch, name: str) -> list:
    """Record the calls of ``flocking.kernels.<name>`` (still running it)."""
    calls = []
    real = getattr(kernels, name)

    def recording(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(kernels, name, recording)
    return calls


@pytest.mark.parametrize("odd", [None, "positions", "target", "distances", "lidar"])
def test_the_simple_scheme_chooses_the_kernel_only_for_tensors_it_can_take(monkeypatch, odd):
    """compiled=None: the kernel for CPU tensors of one dtype that need no gradients; any one
    input that needs gradients (or, for the LIDAR, has another dtype) keeps the tensor code."""
    calls = spy(monkeypatch, "simple_potentials")
    g = torch.Generator().manual_seed(0)
    p = torch.rand(2, 4, 2, generator=g)
    fields = {
        "positions": p,
        "target": torch.rand(2, 2, generator=g),
        "distances": distances(p),
        "lidar": torch.rand(2, 4, 12, generator=g) * 0.2,
    }
    if odd == "lidar":
        fields["lidar"] = fields["lidar"].double()
    elif odd is not None:
        fields[odd] = fields[odd].clone().requires_grad_()
    z = torch.zeros(2, 4, 2)
    inputs = RewardInputs(
        fields["positions"], z, fields["target"], torch.zeros(2, 2), z, fields["lidar"],
        fields["distances"], torch.zeros(2, 4, 4, dtype=torch.bool),
        torch.zeros(2, 4, dtype=torch.bool),
    )  # fmt: skip
    to_target, spacing, hits = SimpleReward(FlockingConfig(n_agents=4))._potentials(inputs)
    assert len(calls) == (1 if odd is None else 0)
    if odd in ("positions", "target"):
        assert to_target.requires_grad
    if odd == "distances":
        assert spacing.requires_grad


@pytest.mark.parametrize("odd", [None, "origins", "centres"])
def test_the_lidar_chooses_the_kernel_only_for_tensors_it_can_take(monkeypatch, odd):
    calls = spy(monkeypatch, "lidar_cast")
    g = torch.Generator().manual_seed(0)
    origins, centres = torch.rand(2, 4, 2, generator=g), torch.rand(2, 3, 2, generator=g)
    if odd == "origins":
        origins.requires_grad_()
    elif odd == "centres":
        centres.requires_grad_()
    reading = _cast(origins, centres, 0.1, ray_directions(12), 0.2, 0.05, False)
    assert len(calls) == (1 if odd is None else 0)
    assert reading.requires_grad == (odd is not None)


@pytest.mark.parametrize("odd", [None, "positions", "velocities", "actions", "lidar"])
def test_the_gibbs_energies_choose_the_kernels_only_for_tensors_they_can_take(monkeypatch, odd):
    unary, pairwise = spy(monkeypatch, "unary_terms"), spy(monkeypatch, "pairwise_means")
    g = torch.Generator().manual_seed(0)
    t = {
        "positions": torch.rand(2, 4, 2, generator=g),
        "velocities": torch.randn(2, 4, 2, generator=g),
        "actions": torch.randn(2, 4, 2, generator=g),
        "lidar": torch.rand(2, 4, 12, generator=g) * 0.2,
    }
    if odd is not None:
        t[odd].requires_grad_()
    near = neighbourhoods(distances(t["positions"].detach()), 1.0)
    inputs = energies.EnergyInputs(
        t["positions"], t["velocities"], torch.zeros(2, 2), torch.zeros(2, 2), t["actions"],
        t["lidar"], near, lidar_range=0.2,
    )  # fmt: skip
    terms = energies.local_energy_terms(inputs)
    assert (len(unary), len(pairwise)) == ((1, 1) if odd is None else (0, 0))
    assert any(v.requires_grad for v in terms.values()) == (odd is not None)


def test_the_world_kernel_prunes_first_and_redoes_the_step_over_every_pair(monkeypatch):
    """A default step asks the kernel for the pruned step (and for every pair only when a robot
    left its budget); an exhaustive world asks for every pair at once."""
    calls = spy(monkeypatch, "world_step")
    cfg = FlockingConfig(n_agents=4, n_obstacles=1)
    w = World(cfg, 1)
    w.positions = torch.tensor([[[0.0, 0.0], [-0.001, 0.0], [-0.001, 0.0], [0.16, 0.0]]])
    w.obstacles = torch.tensor([[[-3.0, -3.0]]])
    start = state_of(w)
    w.step(torch.zeros(1, 4, 2))  # pushed out of its budget: pruned, then every pair
    assert [c[13] for c in calls] == [True, False]
    calls.clear()
    set_state(w, start)
    w.positions = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]])
    w.step(torch.zeros(1, 4, 2))  # nothing in reach: the pruned step stands
    assert [c[13] for c in calls] == [True]
    calls.clear()
    w.exhaustive = True
    w.step(torch.zeros(1, 4, 2))
    assert [c[13] for c in calls] == [False]
