"""flocking.env: observations, actions, determinism, autoreset independence, large flocks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flocking import energies
from flocking.config import FlockingConfig
from flocking.env import FlockingEnv

CFG = FlockingConfig(
    n_agents=6,
    n_obstacles=8,
    agent_spawn_x=(-7.5, -6.5),
    agent_spawn_y=(-1.0, 1.0),
    obstacle_spawn_x=(-6.4, -5.5),
    obstacle_spawn_y=(-1.0, 1.0),
)


def random_actions(env, g):
    if env.discrete:
        return torch.randint(0, env.n_actions, (env.n_envs, env.n_agents), generator=g)
    return torch.rand(env.n_envs, env.n_agents, 2, generator=g) * 8 - 4


def test_simple_observation_is_the_reports_tuple():
    env = FlockingEnv(CFG, n_envs=2, seed=0)
    env.reset()
    obs, rew, term, trunc, info = env.step(torch.full((2, 6, 2), 1.0))
    p, v, c = info["positions"], info["velocities"], info["target_position"]
    assert obs.shape == (2, 6, 18)
    assert torch.equal(obs[..., :2], p) and torch.equal(obs[..., 2:4], v)
    assert torch.equal(obs[..., 4:6], p - c.unsqueeze(1))
    assert (obs[..., 6:] >= 0).all() and (obs[..., 6:] <= 0.2).all()
    assert rew.shape == (2, 6) and not term.any() and not trunc.any()
    terms = info["reward_terms"]
    assert torch.allclose(rew, terms["collision"] + terms["tracking"] + terms["distance"])


def test_actions_are_clipped_and_validated():
    a, b = FlockingEnv(CFG, 1, seed=1), FlockingEnv(CFG, 1, seed=1)
    a.reset(), b.reset()
    oa = a.step(torch.full((1, 6, 2), 10.0))[0]
    ob = b.step(torch.full((1, 6, 2), 3.0))[0]
    assert torch.equal(oa, ob)
    for bad, match in [
        (torch.full((1, 6, 2), float("inf")), "NaN or infinite"),
        (torch.zeros(1, 6), "shape"),
        (torch.zeros(1, 6, 2, dtype=torch.long), "floating point"),
    ]:
        with pytest.raises(ValueError, match=match):
            a.step(bad)
    with pytest.raises(TypeError, match="torch.Tensor or numpy array"):
        a.step([[0.0, 0.0]] * 6)
    g = FlockingEnv(CFG, 1, reward="gibbs", seed=0)
    g.reset()
    for bad, match in [
        (torch.zeros(1, 6), "integer"),
        (torch.full((1, 6), g.n_actions), r"\[0, 38\)"),
        (torch.zeros(1, 6, 2, dtype=torch.long), "shape"),
    ]:
        with pytest.raises(ValueError, match=match):
            g.step(bad)
    with pytest.raises(ValueError, match="sum to 1"):
        g.step(torch.zeros(1, 6, dtype=torch.long), torch.ones(1, 6, g.n_actions))


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        FlockingEnv(CFG, 1).step(torch.zeros(1, 6, 2))


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_seeded_runs_are_bitwise_repeatable(reward):
    cfg = FlockingConfig(n_agents=6, n_obstacles=8, episode_length=7)
    outs = []
    for _ in range(2):
        env = FlockingEnv(cfg, 3, reward=reward, seed=11)
        g = torch.Generator().manual_seed(2)
        env.reset()
        traj = []
        for _ in range(10):  # crosses an autoreset
            obs, rew, *_, info = env.step(random_actions(env, g))
            traj += [info["positions"], rew]
        outs.append(traj)
    for x, y in zip(*outs, strict=True):
        assert torch.equal(x, y)
    assert torch.equal(
        FlockingEnv(cfg, 3, seed=5).reset()[0], FlockingEnv(cfg, 3, seed=5).reset()[0]
    )
    env = FlockingEnv(cfg, 3, seed=5)
    first, _ = env.reset()
    env.step(torch.zeros(3, 6, 2))
    assert torch.equal(env.reset(seed=5)[0], first)  # reset(seed) reseeds


def test_autoreset_does_not_disturb_other_envs():
    cfg = FlockingConfig(n_agents=5, n_obstacles=6, episode_length=6)
    a, b = FlockingEnv(cfg, 3, seed=3), FlockingEnv(cfg, 3, seed=3)
    a.reset(), b.reset()
    g = torch.Generator().manual_seed(0)
    for t in range(1, 9):
        act = random_actions(a, g)
        if t == 3:  # restart env 0 of `a` only
            a.reset(options={"reset_mask": torch.tensor([True, False, False])})
        oa, ra, _, ta, ia = a.step(act)
        ob, rb, _, tb, ib = b.step(act)
        if t <= 6:  # envs 1 and 2 of `a` follow `b` exactly, untouched by env 0's reset
            assert torch.equal(ia["positions"][1:], ib["positions"][1:])
            assert torch.equal(ra[1:], rb[1:])
        if t == 6:
            assert ta.tolist() == [False, True, True] and tb.all()
            fin = ia["final_observations"]
            assert torch.equal(fin[1:, :, :2], ia["positions"][1:])  # last obs of the episode
            assert torch.equal(oa[1:, :, 2:4], torch.zeros(2, 5, 2))  # new episodes at rest
            assert torch.equal(oa[0], fin[0])  # env 0 carries on
            assert a.steps.tolist() == [4, 0, 0]
        elif t == 8:
            assert ta.tolist() == [True, False, False]
        else:
            assert ia["final_observations"] is None and not ta.any()


def test_gibbs_actions_map_to_the_reports_action_set():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0, gibbs_magnitudes=(1.0, 2.0), lidar_rays=4)
    env = FlockingEnv(cfg, 1, reward="gibbs", seed=0)
    env.reset()
    env.world.velocities = torch.tensor([[[0.5, 0.0], [0.0, -1.0], [0.2, 0.2]]])
    env.world.target_vel = torch.tensor([[0.1, 0.0]])
    acc = env._accelerations(torch.tensor([[5, 8, 9]]))  # 2·e_1, -v_i, v_c - v_i
    assert torch.allclose(acc[0, 0], torch.tensor([0.0, 2.0]), atol=1e-6)
    assert torch.allclose(acc[0, 1], torch.tensor([0.0, 1.0]))
    assert torch.allclose(acc[0, 2], torch.tensor([-0.1, -0.2]))
    assert env.n_actions == 2 * 4 + 2


def test_gibbs_observation_matches_loop_and_reward_matches_energies():
    cfg = FlockingConfig(
        n_agents=7,
        n_obstacles=6,
        max_neighbours=3,
        agent_spawn_x=(-7.5, -6.5),
        agent_spawn_y=(-0.8, 0.8),
        obstacle_spawn_x=(-6.4, -5.5),
        obstacle_spawn_y=(-1.0, 1.0),
    )
    env = FlockingEnv(cfg, 2, reward="gibbs", seed=4)
    env.reset()
    g = torch.Generator().manual_seed(0)
    probs = torch.softmax(torch.randn(2, 7, env.n_actions, generator=g), -1)
    act = torch.randint(0, env.n_actions, (2, 7), generator=g)
    p0, v0 = env.world.positions.clone(), env.world.velocities.clone()
    obs, rew, _, _, info = env.step(act, probs)
    p, v = info["positions"], info["velocities"]
    for e in range(2):
        for i in range(7):
            d = [(float(torch.dist(p[e, i], p[e, j])), j) for j in range(7) if j != i]
            nbrs = sorted((dd, j) for dd, j in d if dd < cfg.interaction_range)[:3]
            assert obs["neighbour_mask"][e, i].sum() == len(nbrs)
            for k, (_, j) in enumerate(nbrs):
                assert obs["neighbour_index"][e, i, k] == j
                assert torch.allclose(obs["neighbours"][e, i, k, :2], p[e, j] - p[e, i])
                assert torch.allclose(obs["neighbours"][e, i, k, 2:], v[e, j] - v[e, i])
                assert torch.equal(obs["neighbour_actions"][e, i, k], probs[e, j])
            for k in range(len(nbrs), 3):
                assert obs["neighbour_index"][e, i, k] == -1
                assert not obs["neighbour_actions"][e, i, k].any()
            assert bool(info["neighbours"][e, i].sum()) == bool(len(nbrs))
    assert torch.equal(obs["ego"][..., :2], p) and torch.equal(
        obs["ego"][..., 6:], info["target_velocity"].unsqueeze(1).expand(2, 7, 2)
    )
    acc = env._discrete_table[act.clamp_max(35)]  # recompute what the step applied
    acc = torch.where((act == 36).unsqueeze(-1), -v0, acc)
    want = energies.local_rewards(
        energies.EnergyInputs(
            p,
            v,
            info["target_position"],
            info["target_velocity"],
            torch.where((act == 37).unsqueeze(-1), torch.zeros(2, 2).unsqueeze(1) - v0, acc),
            obs["lidar"],
            info["neighbours"],
            ray_start=cfg.agent_radius,
        )
    )
    assert torch.allclose(rew, want)
    del p0


def test_gibbs_lidar_sees_obstacles_only_simple_sees_robots():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    for reward, expect_hit in [("simple", True), ("gibbs", False)]:
        env = FlockingEnv(cfg, 1, reward=reward, seed=0)
        env.reset()
        env.world.positions = torch.tensor([[[-6.0, 0.0], [-5.85, 0.0]]])
        obs, *_ = env.step(torch.zeros(1, 2, 2) if reward == "simple" else torch.full((1, 2), 36))
        lid = obs[..., 6:] if reward == "simple" else obs["lidar"]
        assert bool((lid < 0.2).any()) == expect_hit


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_hundred_robots(reward):
    cfg = FlockingConfig(n_agents=110, n_obstacles=50)
    env = FlockingEnv(cfg, 2, reward=reward, seed=0)
    env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        obs, rew, *_ = env.step(random_actions(env, g))
    assert rew.shape == (2, 110) and torch.isfinite(rew).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_env_on_cuda(reward):
    env = FlockingEnv(
        FlockingConfig(n_agents=8, n_obstacles=6), 4, reward=reward, device="cuda", seed=0
    )
    env.reset()
    g = torch.Generator().manual_seed(0)
    obs, rew, *_ = env.step(random_actions(env, g).cuda())
    assert rew.is_cuda and torch.isfinite(rew).all()


@pytest.mark.parametrize("reward", ["simple", "gibbs"])
def test_spaces_follow_gymnasium_and_sampled_actions_step(reward):
    from gymnasium import spaces

    env = FlockingEnv(CFG, n_envs=3, reward=reward, seed=0)
    obs, info = env.reset(seed=0)
    assert set(info) >= {"positions", "velocities", "target_position", "neighbours", "step"}
    assert env.num_envs == 3 and env.metadata["autoreset_mode"].name == "SAME_STEP"
    if reward == "simple":
        assert env.single_action_space == spaces.Box(-3.0, 3.0, (2,), np.float32)
        assert env.single_observation_space.shape == (18,)
        assert env.observation_space.shape == (3, 6, 18) == tuple(obs.shape)
        assert env.action_space.shape == (3, 6, 2)
    else:
        assert env.single_action_space == spaces.Discrete(38)
        assert isinstance(env.single_observation_space, spaces.Dict)
        for key, space in env.observation_space.items():
            assert space.shape == tuple(obs[key].shape), key
            assert env.single_observation_space[key].shape == tuple(obs[key].shape[2:]), key
        assert env.action_space.shape == (3, 6)
    env.action_space.seed(0)
    for _ in range(3):
        sample = env.action_space.sample()
        assert env.action_space.contains(sample)
        obs, rew, *_ = env.step(sample)  # numpy batches are valid actions
        assert rew.shape == (3, 6) and bool(torch.isfinite(rew).all())
    # one robot's observation lies in the single space
    if reward == "simple":
        assert env.single_observation_space.contains(obs[0, 0].numpy())


def test_pettingzoo_view_uses_the_envs_single_spaces():
    from flocking.pettingzoo_env import FlockingParallelEnv

    for reward in ("simple", "gibbs"):
        pz = FlockingParallelEnv(CFG, reward=reward, seed=0)
        assert pz.action_space("agent_0") == pz.env.single_action_space
        assert pz.observation_space("agent_0") == pz.env.single_observation_space


def test_reset_options_and_seed_are_validated():
    env = FlockingEnv(CFG, 2, seed=0)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"mask": None})
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": torch.tensor([1, 0])})
    with pytest.raises(ValueError, match="seed must be an int"):
        env.reset(seed=1.5)


def test_interface_can_be_chosen_apart_from_the_scheme():
    """The Gibbs scheme's rewards with continuous actions; the simple scheme's with neighbourhoods."""
    env = FlockingEnv(CFG, 2, reward="gibbs", actions="continuous", seed=0)
    obs, _ = env.reset()
    assert not env.discrete and set(obs) >= {"ego", "neighbours", "neighbour_actions"}
    assert obs["neighbour_actions"].shape == (2, 6, CFG.max_neighbours, 2)
    obs, rew, *_, info = env.step(torch.full((2, 6, 2), 0.5))
    m = obs["neighbour_mask"]
    # the neighbours' previous accelerations are what they applied (all 0.5 here)
    assert torch.equal(obs["neighbour_actions"][m], torch.full((int(m.sum()), 2), 0.5))
    assert set(info["reward_terms"]) >= {"psi_d", "psi_v"}
    env = FlockingEnv(CFG, 2, reward="simple", observations="neighbourhood", seed=0)
    obs, _ = env.reset()
    assert isinstance(obs, dict) and not env.discrete
    with pytest.raises(ValueError, match="actions must be one of"):
        FlockingEnv(CFG, 1, actions="joystick")
    with pytest.raises(ValueError, match="observations must be one of"):
        FlockingEnv(CFG, 1, observations="pixels")


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"n_envs": True}, ValueError, "n_envs must be an int >= 1, got True"),
        ({"n_envs": 0}, ValueError, "n_envs must be an int >= 1"),
        ({"n_envs": 2.0}, ValueError, "n_envs must be an int >= 1"),
        ({"config": {"n_agents": 3}}, TypeError, r"config must be a FlockingConfig \(Flocking"),
        ({"seed": 1.5}, ValueError, "seed must be an int or None, got 1.5"),
        ({"seed": True}, ValueError, "seed must be an int or None"),
    ],
)
def test_constructor_refuses_bad_arguments(kwargs, error, match):
    """n_envs=True failed inside torch.zeros, a dict config with AttributeError, seed=1.5 inside
    the generator (issue 8 §4)."""
    with pytest.raises(error, match=match):
        FlockingEnv(**kwargs)


def test_constructor_accepts_numpy_integers():
    env = FlockingEnv(
        FlockingConfig(n_agents=2, n_obstacles=0), n_envs=np.int64(2), seed=np.int64(3)
    )
    assert env.n_envs == 2 and isinstance(env.n_envs, int)
    obs, _ = env.reset()
    assert obs.shape[0] == 2
