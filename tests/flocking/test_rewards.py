"""flocking.rewards: the simple scheme against loops over the report's formulas (§5.1.1)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from flocking import energies
from flocking.config import FlockingConfig
from flocking.energies import GibbsCoefficients
from flocking.env import FlockingEnv
from flocking.rewards import (
    GibbsReward,
    RewardInputs,
    RewardScheme,
    SimpleReward,
    make_reward_scheme,
)


def inputs(p, target, lidar):
    d = torch.cdist(p, p)
    z = torch.zeros_like(p)
    E, N, _ = p.shape
    return RewardInputs(
        p, z, target, torch.zeros(E, 2), z, lidar, d, d < 1, torch.zeros(E, N, dtype=torch.bool)
    )


def gibbs_inputs(p, velocities=None, collided=None, neighbours=None, radius=1.0):
    """One step's RewardInputs at positions p [E, N, 2]: target at rest at the origin, no
    action, LIDAR reading nothing, N_i by distance < radius unless ``neighbours`` is given."""
    E, N, _ = p.shape
    d = torch.cdist(p, p)
    nb = (d < radius) & ~torch.eye(N, dtype=torch.bool) if neighbours is None else neighbours
    z = torch.zeros_like(p)
    return RewardInputs(
        p,
        z if velocities is None else velocities,
        torch.zeros(E, 2),
        torch.zeros(E, 2),
        z,
        torch.full((E, N, 12), 0.2),
        d,
        nb,
        torch.zeros(E, N, dtype=torch.bool) if collided is None else collided,
    )


def simple_loop(p0, p1, c0, c1, lidar, cfg):
    E, N, _ = p1.shape
    out = torch.zeros(E, N, dtype=torch.float64)
    for e in range(E):
        for i in range(N):
            rc = -cfg.delta_c * sum(1 for o in lidar[e, i].tolist() if -0.005 < o < 0.005)
            rp = cfg.delta_p * (
                float(torch.dist(p0[e, i], c0[e])) - float(torch.dist(p1[e, i], c1[e]))
            )
            s0 = sum(
                (float(torch.dist(p0[e, i], p0[e, j])) - cfg.desired_distance) ** 2
                for j in range(N)
                if j != i
            )
            s1 = sum(
                (float(torch.dist(p1[e, i], p1[e, j])) - cfg.desired_distance) ** 2
                for j in range(N)
                if j != i
            )
            rd = cfg.delta_d / (N - 1) * (s0 - s1)
            out[e, i] = rc + rp + rd
    return out


def test_simple_reward_matches_loop():
    cfg = FlockingConfig(n_agents=5, n_obstacles=0)
    g = torch.Generator().manual_seed(0)
    p0 = torch.rand(2, 5, 2, generator=g, dtype=torch.float64)
    p1 = p0 + 0.1 * torch.randn(2, 5, 2, generator=g, dtype=torch.float64)
    c0 = torch.zeros(2, 2, dtype=torch.float64)
    c1 = torch.tensor([[0.05, 0.0], [0.1, 0.02]], dtype=torch.float64)
    lidar = torch.rand(2, 5, 12, generator=g, dtype=torch.float64) * 0.2
    lidar[0, 1, :3] = torch.tensor([0.0, 0.004, 0.0051])  # two hits, one just outside
    scheme = SimpleReward(cfg)
    scheme.reset(inputs(p0, c0, torch.full_like(lidar, 0.2)))
    got, _ = scheme(inputs(p1, c1, lidar))
    assert torch.allclose(got, simple_loop(p0, p1, c0, c1, lidar, cfg), atol=1e-10)


def test_collision_reward_is_a_penalty():
    """delta_c = 0.4 > 0 and R^c = -0.4 per LIDAR ray reading (almost) zero."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    p = torch.tensor([[[0.0, 0.0], [3.0, 0.0]]])
    scheme = SimpleReward(cfg)
    scheme.reset(inputs(p, torch.zeros(1, 2), torch.full((1, 2, 12), 0.2)))
    lidar = torch.full((1, 2, 12), 0.2)
    lidar[0, 0, [0, 5]] = 0.0
    terms = scheme.terms(inputs(p, torch.zeros(1, 2), lidar))
    assert torch.allclose(terms["collision"], torch.tensor([[-0.8, 0.0]]))
    assert torch.equal(terms["tracking"], torch.zeros(1, 2))
    assert torch.equal(terms["distance"], torch.zeros(1, 2))


def test_partial_reset_only_rebases_masked_envs():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    far = torch.tensor([[[-2.0, 0.0], [2.0, 0.0]]]).repeat(2, 1, 1)
    near = far / 2
    lid = torch.full((2, 2, 12), 0.2)
    s = SimpleReward(cfg)
    s.reset(inputs(far, torch.zeros(2, 2), lid))
    s.reset(inputs(near, torch.zeros(2, 2), lid), torch.tensor([False, True]))
    r, _ = s(inputs(near, torch.zeros(2, 2), lid))
    assert (r[0] > 0).all() and torch.equal(r[1], torch.zeros(2))


def test_single_robot_has_no_distance_term_and_reset_is_required():
    cfg = FlockingConfig(n_agents=1, n_obstacles=0)
    s = SimpleReward(cfg)
    p = torch.tensor([[[1.0, 0.0]]])
    with pytest.raises(RuntimeError, match="reset"):
        s(inputs(p, torch.zeros(1, 2), torch.full((1, 1, 12), 0.2)))
    s.reset(inputs(p, torch.zeros(1, 2), torch.full((1, 1, 12), 0.2)))
    assert torch.equal(
        s.terms(inputs(p, torch.zeros(1, 2), torch.full((1, 1, 12), 0.2)))["distance"],
        torch.zeros(1, 1),
    )


def test_make_reward_scheme():
    cfg = FlockingConfig()
    assert isinstance(make_reward_scheme("simple", cfg), SimpleReward)
    assert isinstance(make_reward_scheme("gibbs", cfg), GibbsReward)
    with pytest.raises(ValueError, match="reward must be"):
        make_reward_scheme("fancy", cfg)


def test_make_reward_scheme_refuses_misplaced_coefficients():
    cfg = FlockingConfig()
    with pytest.raises(ValueError, match="coefficients are for reward='gibbs'"):
        make_reward_scheme("simple", cfg, GibbsCoefficients())
    with pytest.raises(TypeError, match="GibbsCoefficients"):
        GibbsReward(cfg, coefficients={"c_v": 1.0})


def test_gibbs_reward_is_exp_of_minus_its_terms():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0)
    p = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [3.0, 3.0]]])
    inp = gibbs_inputs(p)
    nb, z = inp.neighbours, inp.velocities
    rewards, terms = GibbsReward(cfg)(inp)
    assert set(terms) == {"psi_t", "psi_k", "psi_c", "psi_o", "psi_b", "psi_d", "psi_v"}
    want = energies.local_rewards(
        energies.EnergyInputs(
            p, z, torch.zeros(1, 2), torch.zeros(1, 2), z, torch.full((1, 3, 12), 0.2), nb
        )
    )
    assert torch.allclose(rewards, want)
    assert torch.allclose(rewards, torch.exp(-sum(terms.values())))


class Spacing(RewardScheme):
    """A user-written scheme: terms only, combined by the default sum."""

    name = "spacing"

    def terms(self, inputs):
        d = inputs.distances.masked_fill(~inputs.neighbours, 0.0)
        return {"spacing": d.sum(-1), "collision": -inputs.collided.float()}


def test_user_scheme_terms_reach_info_like_the_builtin_ones():
    cfg = FlockingConfig(n_agents=4, n_obstacles=2)
    env = FlockingEnv(cfg, 2, reward=Spacing(cfg), seed=0)
    assert env.scheme == "spacing" and not env.discrete  # the base class's interface
    env.reset(seed=0)
    _, rew, _, _, info = env.step(torch.zeros(2, 4, 2))
    terms = info["reward_terms"]
    assert set(terms) == {"spacing", "collision"}
    assert torch.equal(rew, terms["spacing"] + terms["collision"])
    # the same positions give the same spacing term the scheme computes by itself
    d = torch.cdist(info["positions"], info["positions"])
    want = torch.where(info["neighbours"], d, 0.0).sum(-1)
    assert torch.allclose(terms["spacing"], want, atol=1e-5)


def test_a_scheme_must_return_terms():
    class Empty(RewardScheme):
        def terms(self, inputs):
            return {}

    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    env = FlockingEnv(cfg, 1, reward=Empty(cfg), seed=0)
    env.reset()
    with pytest.raises(ValueError, match="returned no terms"):
        env.step(torch.zeros(1, 2, 2))


def test_contact_energy_prices_exactly_the_colliding_robots():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0)
    p = torch.tensor([[[0.0, 0.0], [0.1, 0.0], [3.0, 3.0]]])
    hit = torch.tensor([[True, True, False]])
    inp = gibbs_inputs(p, collided=hit)
    plain, t0 = GibbsReward(cfg)(inp)
    priced, t1 = GibbsReward(cfg, contact_energy=2.0)(inp)
    assert "psi_x" not in t0 and torch.equal(t1["psi_x"], torch.tensor([[2.0, 2.0, 0.0]]))
    assert torch.allclose(priced, plain * torch.exp(-t1["psi_x"]))
    with pytest.raises(ValueError, match="contact_energy"):
        GibbsReward(cfg, contact_energy=-1.0)


def test_log_form_is_minus_the_energy_and_keeps_the_per_step_maximiser():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0)
    g = torch.Generator().manual_seed(1)
    p = torch.rand(4, 3, 2, generator=g)
    inp = gibbs_inputs(p)
    r_exp, terms = GibbsReward(cfg)(inp)
    r_log, _ = GibbsReward(cfg, form="log")(inp)
    assert torch.allclose(r_log, -sum(terms.values()))
    assert torch.allclose(r_log, torch.log(r_exp), atol=1e-6)
    # the global reward prod_i r_i and sum_i log r_i rank the four states alike
    assert torch.equal(r_exp.prod(-1).argsort(), r_log.sum(-1).argsort())
    with pytest.raises(ValueError, match="form"):
        GibbsReward(cfg, form="square")


def test_alignment_energy_is_the_heading_disagreement_of_definition_6_2():
    cfg = FlockingConfig(n_agents=3, n_obstacles=0)
    p = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [5.0, 5.0]]])
    v = torch.tensor([[[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]]])  # robots 0, 1 at right angles
    inp = gibbs_inputs(p, velocities=v)
    nb = inp.neighbours
    _, terms = GibbsReward(cfg, alignment_energy=0.5)(inp)
    assert torch.allclose(terms["psi_a"], torch.tensor([[0.5, 0.5, 0.0]]))  # 0.5 (1 - cos 90°)
    v2 = torch.tensor([[[1.0, 0.0], [3.0, 0.0], [1.0, 1.0]]])
    _, terms = GibbsReward(cfg, alignment_energy=0.5)(dataclasses.replace(inp, velocities=v2))
    assert torch.allclose(terms["psi_a"], torch.zeros(1, 3))
    # one code path with the metric: a step's order is the mean of 1 - psi_a / c_a over robots
    from flocking.metrics import flocking_order

    order = flocking_order(v.unsqueeze(1), nb.unsqueeze(1))
    _, terms = GibbsReward(cfg, alignment_energy=1.0)(inp)
    assert float(order) == pytest.approx(float(1 - terms["psi_a"][0, :2].mean()))


def test_tracking_floor_removes_the_pull_within_c_t2_only():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    p = torch.tensor([[[0.3, 0.0], [2.0, 0.0]]])  # 0.3 m and 2 m from the target at the origin
    inp = gibbs_inputs(p, neighbours=torch.zeros(1, 2, 2, dtype=torch.bool))
    k = GibbsCoefficients()
    _, plain = GibbsReward(cfg, k)(inp)
    _, floored = GibbsReward(cfg, k, tracking_floor=True)(inp)
    assert float(plain["psi_t"][0, 0]) == pytest.approx(k.c_t1 * (0.3 - k.c_t2))  # negative
    assert float(floored["psi_t"][0, 0]) == 0.0
    assert torch.equal(floored["psi_t"][0, 1], plain["psi_t"][0, 1])  # unchanged beyond c_t2


def test_isolation_energy_prices_a_robot_with_no_neighbour_only():
    """Issue 21: ψ_n = c_n 1[N_i = ∅]; robots 0 and 1 are neighbours, robot 2 is alone (a loop
    over the neighbourhoods is the oracle), and the reward pays it: log form, r = −Σ ψ."""
    cfg = FlockingConfig(n_agents=3, n_obstacles=0)
    p = torch.tensor([[[0.0, 0.0], [0.5, 0.0], [5.0, 5.0]]])
    inp = gibbs_inputs(p)
    nb = inp.neighbours[0].tolist()
    want = [0.7 * (not any(nb[i][j] for j in range(3) if j != i)) for i in range(3)]
    assert want == [0.0, 0.0, 0.7]
    r0, plain = GibbsReward(cfg, form="log")(inp)
    r1, terms = GibbsReward(cfg, form="log", isolation_energy=0.7)(inp)
    assert "psi_n" not in plain
    assert torch.allclose(terms["psi_n"], torch.tensor([want]))
    assert torch.allclose(r0 - r1, torch.tensor([want]))
    with pytest.raises(ValueError, match="isolation_energy"):
        GibbsReward(cfg, isolation_energy=-1.0)
