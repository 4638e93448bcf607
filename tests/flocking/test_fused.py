"""Issue 12's faster paths against the plain computations they replace (same seeds, same inputs).

Each fast routine is compared with the obvious form of the same formula: the coordinate-split
pairwise energies with the [..., 2] energy functions, the observation's one-gather neighbour
slots with a loop over robots, the scattered one-hot with ``one_hot``, and the fused world step
with the plain one.
"""

from __future__ import annotations

import pytest
import torch

from flocking import energies
from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
from flocking.geometry import relative


# ---------------------------------------------------------------- Gibbs energies
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_coordinate_split_pairwise_terms_equal_the_vector_forms(dtype):
    g = torch.Generator().manual_seed(3)
    p = torch.rand(4, 9, 2, generator=g, dtype=dtype) * 2
    p[0, 3] = p[0, 5]  # coincident robots: psi_v is 0 there, psi_d finite
    v = torch.randn(4, 9, 2, generator=g, dtype=dtype)
    k = energies.GibbsCoefficients()
    psi_d, psi_v = energies._pairwise_terms(p, v, k)
    p_ji, v_ji = relative(p), relative(v)
    want_d = energies.position_alignment(torch.sqrt(energies._safe_sq_norm(p_ji)), k)
    want_v = energies.velocity_alignment(p_ji, v_ji, k)
    assert torch.equal(psi_d, want_d) and torch.equal(psi_v, want_v)  # bit for bit
    assert psi_v[0, 3, 5] == 0 and torch.isfinite(psi_d).all()


def test_unary_terms_share_one_lidar_minimum():
    g = torch.Generator().manual_seed(1)
    p, v, a = (torch.randn(2, 5, 2, generator=g) for _ in range(3))
    lidar = (torch.rand(2, 5, 12, generator=g) * 0.3).clamp_max(0.2)
    inputs = energies.EnergyInputs(p, v, p[:, 0], v[:, 0], a, lidar, ray_start=0.05)
    k = energies.GibbsCoefficients()
    terms = energies._unary_terms(inputs, k)
    assert torch.equal(terms["psi_o"], energies.obstacle_avoidance(lidar, k))
    offsets, visible = energies.nearest_obstacle(lidar, 0.2, ray_start=0.05)
    assert torch.equal(terms["psi_b"], energies.collision_aversion(v, offsets, k, visible))


# ---------------------------------------------------------------- neighbourhood observation
def loop_observation(env: FlockingEnv, prev: torch.Tensor) -> dict[str, torch.Tensor]:
    """The neighbourhood observation robot by robot: the K nearest j ∈ N_i, zeros where empty."""
    w, cfg = env.world, env.config
    E, N, K, A = env.n_envs, cfg.n_agents, cfg.max_neighbours, prev.shape[-1]
    out = {
        "neighbours": torch.zeros(E, N, K, 4),
        "neighbour_mask": torch.zeros(E, N, K, dtype=torch.bool),
        "neighbour_index": torch.full((E, N, K), -1),
        "neighbour_actions": torch.zeros(E, N, K, A),
    }
    d = torch.cdist(w.positions, w.positions)
    for e in range(E):
        for i in range(N):
            near = sorted(
                (float(d[e, i, j]), j)
                for j in range(N)
                if j != i and d[e, i, j] < cfg.interaction_range
            )
            for slot, (_, j) in enumerate(near[:K]):
                out["neighbours"][e, i, slot, :2] = w.positions[e, j] - w.positions[e, i]
                out["neighbours"][e, i, slot, 2:] = w.velocities[e, j] - w.velocities[e, i]
                out["neighbour_mask"][e, i, slot] = True
                out["neighbour_index"][e, i, slot] = j
                out["neighbour_actions"][e, i, slot] = prev[e, j]
    return out


@pytest.mark.parametrize(
    ("n_agents", "max_neighbours", "actions"),
    [(7, 3, "discrete"), (4, 8, "discrete"), (6, 8, "continuous"), (1, 8, "discrete")],
)
@pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "torch"])
def test_neighbour_slots_equal_a_loop_over_robots(n_agents, max_neighbours, actions, compiled):
    cfg = FlockingConfig(
        n_agents=n_agents,
        n_obstacles=3,
        max_neighbours=max_neighbours,
        agent_spawn_x=(-7.5, -6.3),
        agent_spawn_y=(-0.8, 0.8),
    )
    env = FlockingEnv(cfg, 3, reward="gibbs", seed=2, actions=actions)
    env.world.compiled = compiled  # flocking.kernels.neighbourhood, or the gathers it replaces
    env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        if env.discrete:
            act = torch.randint(0, env.n_actions, (3, n_agents), generator=g)
        else:
            act = torch.rand(3, n_agents, 2, generator=g) * 6 - 3
        prev_in = env._accelerations(act) if not env.discrete else None
        obs, *_ = env.step(act)
        prev = env._prev_dist
        if env.discrete:  # no distributions given: the taken action's one-hot
            want_prev = torch.nn.functional.one_hot(act, env.n_actions).float()
            assert torch.equal(prev, want_prev) and prev.dtype == torch.float32
        else:
            assert torch.equal(prev, prev_in)
        want = loop_observation(env, prev)
        for key, value in want.items():
            assert obs[key].shape == value.shape and obs[key].dtype == value.dtype, key
            torch.testing.assert_close(obs[key], value, rtol=0, atol=1e-6, msg=key)
        assert torch.equal(obs["neighbour_actions"], want["neighbour_actions"])  # a gather


# ---------------------------------------------------------------- the fused world step
def twin_worlds(cfg: FlockingConfig, n_envs: int, seed: int):
    from flocking.world import World

    fused, plain = (World(cfg, n_envs, generator=torch.Generator().manual_seed(seed)) for _ in "ab")
    fused.reset()
    plain.reset()
    fused.compiled = plain.compiled = False  # the two torch paths (test_kernels.py: the kernel)
    plain.fused = False
    return fused, plain


def assert_same_step(fused, plain, a: torch.Tensor) -> int:
    cf, cp = fused.step(a), plain.step(a)
    assert torch.equal(cf.robot, cp.robot) and torch.equal(cf.obstacle, cp.obstacle)
    for name in ("positions", "velocities", "target_pos", "target_vel"):
        x, y = getattr(fused, name), getattr(plain, name)
        assert x.shape == y.shape and x.is_contiguous(), name
        assert torch.equal(x, y), name  # the same floats, not merely close
    return int(cf.collided.sum())


@pytest.mark.parametrize(
    "cfg",
    [
        FlockingConfig(),  # the 10 robots / 10 obstacles
        FlockingConfig(n_agents=40, n_obstacles=30, agent_spawn_x=(-7.5, -6.5)),  # crowded
        FlockingConfig(  # speed cap, no obstacles
            n_agents=6,
            n_obstacles=0,
            max_speed=0.5,
            agent_spawn_x=(-7.5, -7.0),
            agent_spawn_y=(-0.5, 0.5),
        ),
        FlockingConfig(n_agents=1, n_obstacles=4),  # no robot pairs
        FlockingConfig(n_agents=8, n_obstacles=5, collision_iterations=0),  # flags only
        FlockingConfig(n_agents=5, n_obstacles=3, target_acceleration=(3.0, -2.0)),  # target walled
    ],
    ids=["10-10", "crowd", "capped", "single", "no-solver", "target-wall"],
)
def test_fused_world_step_equals_the_plain_one(cfg):
    fused, plain = twin_worlds(cfg, n_envs=4, seed=2)
    g = torch.Generator().manual_seed(5)
    hits = 0
    for t in range(50):
        a = torch.rand(4, cfg.n_agents, 2, generator=g) * 6 - 3
        if t >= 25:
            a[..., 0] = -3.0  # everyone into the west wall, crowds and all
        hits += assert_same_step(fused, plain, a)
    if cfg.n_agents > 1:
        assert hits > 0  # contacts were really exercised


def test_fused_corner_crush_and_exhaustive_equal_the_plain_step():
    cfg = FlockingConfig(
        n_agents=10, n_obstacles=0, agent_spawn_x=(5.0, 7.5), agent_spawn_y=(5.0, 7.5)
    )
    for exhaustive in (False, True):
        fused, plain = twin_worlds(cfg, n_envs=2, seed=0)
        fused.exhaustive = plain.exhaustive = exhaustive
        for _ in range(30):
            assert_same_step(fused, plain, torch.full((2, 10, 2), 3.0))


def test_fused_budget_fallback_equals_the_plain_one(monkeypatch):
    """A rejected pruned attempt is redone over all pairs from the same packed start."""
    from flocking.world import World

    cfg = FlockingConfig(n_agents=40, n_obstacles=30, agent_spawn_x=(-7.5, -6.5))
    fused, plain = twin_worlds(cfg, n_envs=2, seed=4)
    calls = []
    original = World._run_packed

    def failing_first(self, state, plan, budget, walls):
        out, p, v = original(self, state, plan, budget, walls)
        calls.append(budget is None)
        return (out._replace(within_budget=False) if budget is not None else out), p, v

    monkeypatch.setattr(World, "_run_packed", failing_first)
    a = torch.rand(2, 40, 2, generator=torch.Generator().manual_seed(0)) * 6 - 3
    fused.step(a)
    assert calls == [False, True]
    plain.exhaustive = True  # what the fallback computes
    plain.step(a)
    assert torch.equal(fused.positions, plain.positions)
    assert torch.equal(fused.target_pos, plain.target_pos)


def test_the_fused_step_is_the_torch_default():
    """The fused step is the torch step used where the kernels do not run (test_kernels.py)."""
    from flocking.world import World

    w = World(FlockingConfig(), 1)
    assert w.fused is True
    w.compiled = False
    w.step(torch.zeros(1, w.config.n_agents, 2))  # runs the fused torch step


# ---------------------------------------------------------------- LIDAR: one cast for robots and obstacles
@pytest.mark.parametrize("ray_start", [0.0, 0.05])
@pytest.mark.parametrize(("n", "o"), [(10, 10), (30, 50), (4, 0), (1, 3)])
def test_one_cast_equals_the_minimum_of_two(n, o, ray_start):
    from flocking.sensors import cast_rays, lidar, ray_directions

    g = torch.Generator().manual_seed(n + o)
    p = torch.rand(6, n, 2, generator=g) * 1.5  # crowded: robots and obstacles in reach
    obstacles = torch.rand(6, o, 2, generator=g) * 1.5
    p[0, 0] = obstacles[0, 0] if o else p[0, 0]  # a robot inside an obstacle reads 0
    got = lidar(p, obstacles, 0.1, ray_start=ray_start, robot_radius=0.05, see_robots=True)
    dirs = ray_directions(12)
    want = torch.minimum(
        cast_rays(p, obstacles, 0.1, dirs, 0.2, ray_start),
        cast_rays(p, p, 0.05, dirs, 0.2, ray_start, exclude_self=True),
    )
    assert torch.equal(got, want)
    assert (got < 0.2).any() and (got == 0.2).any()


# ---------------------------------------------------------------- batched spaces on first use
def test_batched_spaces_are_built_on_first_use_and_equal_batch_space():
    from gymnasium.vector.utils import batch_space

    env = FlockingEnv(FlockingConfig(n_agents=3, n_obstacles=2), 4, reward="gibbs", seed=0)
    assert env._observation_space is None and env._action_space is None  # nothing built yet
    want = batch_space(batch_space(env.single_observation_space, 3), 4)
    assert env.observation_space == want
    assert env.observation_space is env.observation_space  # built once
    assert env.action_space == batch_space(batch_space(env.single_action_space, 3), 4)
    env.action_space = mine = batch_space(env.single_action_space, 12)  # still assignable
    assert env.action_space is mine
