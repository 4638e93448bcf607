"""Values and messages of flocking.rewards that surviving mutants changed (issue 15).

A first campaign on flocking/rewards.py (252 mutants, 200 killed = 79.4 %) left survivors where
tests/flocking/test_rewards.py never looked: the simple scheme's resets (a first reset that is
partial, a second full one), its open tolerance interval, dtypes, two robots and a tiny spacing
change; the Gibbs scheme's argument checks, its coefficients (only defaults were used), and its
reading of the LIDAR (the tests' LIDAR saw nothing, so the ray angles, the range and the ray start
were never used); make_reward_scheme's messages and the config and coefficients it passes on.
These tests pin them, against loops and closed forms over the formulas of the module docstring.
"""

from __future__ import annotations

import math

import pytest
import torch

from flocking.config import FlockingConfig
from flocking.energies import EnergyInputs, GibbsCoefficients, local_energy_terms
from flocking.rewards import GibbsReward, RewardInputs, SimpleReward, make_reward_scheme


def _inputs(
    p, *, lidar=None, velocities=None, distances=None, collided=None, neighbours=None, compiled=None
):
    """One step's RewardInputs at positions p [E, N, 2] (target at rest at the origin);
    ``compiled``: the kernels (True), the tensor code (False), or either as they can run."""
    E, N, _ = p.shape
    d = torch.cdist(p, p) if distances is None else distances
    z = torch.zeros_like(p)
    return RewardInputs(
        p,
        z if velocities is None else velocities,
        torch.zeros(E, 2, dtype=p.dtype, device=p.device),
        torch.zeros(E, 2, dtype=p.dtype, device=p.device),
        z,
        torch.full((E, N, 12), 0.2, dtype=p.dtype) if lidar is None else lidar,
        d,
        torch.zeros(E, N, N, dtype=torch.bool) if neighbours is None else neighbours,
        torch.zeros(E, N, dtype=torch.bool) if collided is None else collided,
        compiled,
    )


# both computations of the simple scheme's potentials: flocking.kernels and the tensor code
PATHS = pytest.mark.parametrize("compiled", [True, False], ids=["kernel", "tensor"])


# ------------------------------------------------------------------------------ the simple scheme
def test_a_first_reset_may_be_partial_and_a_later_full_reset_rebases_every_env():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    far = torch.tensor([[[-2.0, 0.0], [2.0, 0.0]]]).repeat(2, 1, 1)
    near = far / 2
    s = SimpleReward(cfg)
    # nothing stored yet: a masked reset stores every env (there is nothing to keep)
    s.reset(_inputs(far), torch.tensor([False, True]))
    r, _ = s(_inputs(far))
    assert torch.equal(r, torch.zeros(2, 2))
    s(_inputs(near))  # the robots moved; a new episode begins everywhere
    s.reset(_inputs(far))
    r, _ = s(_inputs(far))
    assert torch.equal(r, torch.zeros(2, 2))


def test_stepping_before_reset_says_so():
    s = SimpleReward(FlockingConfig(n_agents=2, n_obstacles=0))
    msg = r"^SimpleReward.reset must be called before the first step$"
    with pytest.raises(RuntimeError, match=msg):
        s.terms(_inputs(torch.zeros(1, 2, 2)))


@PATHS
def test_a_collision_reading_is_strictly_inside_the_tolerance(compiled):
    """o_il ∈ (−tol, tol), tol = 0.005: an open interval, so ±0.005 itself is no collision."""
    cfg = FlockingConfig(n_agents=1, n_obstacles=0)
    p = torch.zeros(1, 1, 2, dtype=torch.float64)
    s = SimpleReward(cfg)
    s.reset(_inputs(p, compiled=compiled))
    lidar = torch.full((1, 1, 12), 0.2, dtype=torch.float64)
    lidar[0, 0, :5] = torch.tensor([0.005, -0.005, 0.0049, -0.0049, 0.0], dtype=torch.float64)
    collision = s.terms(_inputs(p, lidar=lidar, compiled=compiled))["collision"]
    assert collision.dtype == torch.float64
    assert collision.item() == -cfg.delta_c * 3


@PATHS
def test_two_robots_have_a_distance_term(compiled):
    """n = 2: R^d_i = δ_d/(n−1) (Σ_{j≠i} (d_ij,t−1 − d_r)² − Σ_{j≠i} (d_ij,t − d_r)²)."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    p0 = torch.tensor([[[0.0, 0.0], [0.5, 0.0]]], dtype=torch.float64)
    p1 = torch.tensor([[[0.0, 0.0], [0.3, 0.0]]], dtype=torch.float64)
    s = SimpleReward(cfg)
    s.reset(_inputs(p0, compiled=compiled))
    terms = s.terms(_inputs(p1, compiled=compiled))
    want = cfg.delta_d / 1 * ((0.5 - cfg.desired_distance) ** 2 - (0.3 - cfg.desired_distance) ** 2)
    assert terms["distance"].dtype == torch.float64
    assert terms["distance"][0].tolist() == pytest.approx([want, want], rel=1e-12)
    assert terms["tracking"][0].tolist() == pytest.approx([0.0, 0.2], rel=1e-12)


@PATHS
def test_a_tiny_spacing_change_is_rewarded_in_single_precision(compiled):
    """The sums run over j ≠ i only: the diagonal adds exactly nothing, so a change of 1e-8 in
    Σ (d_ij − d_r)² is not lost next to a constant (float32 has 7 digits)."""
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    p = torch.tensor([[[0.0, 0.0], [0.1, 0.0]]])

    def dist(d):
        return torch.tensor([[[0.0, d], [d, 0.0]]])

    s = SimpleReward(cfg)
    s.reset(_inputs(p, distances=dist(0.1001), compiled=compiled))
    r_d = s.terms(_inputs(p, distances=dist(0.1), compiled=compiled))["distance"]
    d0 = float(torch.tensor(0.1001)) - float(torch.tensor(0.1))
    want = cfg.delta_d * d0 * d0
    assert want > 1e-8
    assert r_d[0].tolist() == pytest.approx([want, want], rel=1e-2)


def test_the_simple_scheme_runs_on_the_positions_device():
    """On the meta device (shapes, dtypes and a device, no data): a tensor made on the CPU
    instead of the inputs' device fails; on CPU the two are the same."""
    p = torch.zeros(2, 3, 2, device="meta")
    inp = RewardInputs(
        p,
        torch.zeros_like(p),
        torch.zeros(2, 2, device="meta"),
        torch.zeros(2, 2, device="meta"),
        torch.zeros_like(p),
        torch.zeros(2, 3, 12, device="meta"),
        torch.zeros(2, 3, 3, device="meta"),
        torch.zeros(2, 3, 3, dtype=torch.bool, device="meta"),
        torch.zeros(2, 3, dtype=torch.bool, device="meta"),
    )
    s = SimpleReward(FlockingConfig(n_agents=3, n_obstacles=0))
    s.reset(inp)
    r, terms = s(inp)
    assert r.device.type == "meta" and r.shape == (2, 3)
    assert all(t.device.type == "meta" for t in terms.values())


# ------------------------------------------------------------------------------- the Gibbs scheme
@pytest.mark.parametrize("name", ["alignment_energy", "contact_energy"])
@pytest.mark.parametrize("value", [-1, math.inf, math.nan, "a"])
def test_gibbs_energies_must_be_finite_and_non_negative(name, value):
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    msg = rf"^{name} must be finite and >= 0, got {value!r}$"
    with pytest.raises(ValueError, match=msg):
        GibbsReward(cfg, **{name: value})


def test_gibbs_coefficients_of_the_wrong_type_are_named():
    with pytest.raises(TypeError, match=r"^coefficients must be a GibbsCoefficients, got dict$"):
        GibbsReward(FlockingConfig(), coefficients={"c_v": 1.0})


def test_the_gibbs_scheme_uses_its_coefficients():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    k = GibbsCoefficients(c_t1=0.2, c_t2=0.5)
    assert GibbsReward(cfg).coefficients == GibbsCoefficients()
    scheme = GibbsReward(cfg, k)
    assert scheme.coefficients is k
    p = torch.tensor([[[3.0, 4.0], [0.0, 1.0]]], dtype=torch.float64)  # 5 m and 1 m away
    _, terms = scheme(_inputs(p))
    assert terms["psi_t"][0].tolist() == pytest.approx([0.2 * (5 - 0.5), 0.2 * (1 - 0.5)])
    _, default = GibbsReward(cfg)(_inputs(p))
    k0 = GibbsCoefficients()
    assert default["psi_t"][0].tolist() == pytest.approx(
        [k0.c_t1 * (5 - k0.c_t2), k0.c_t1 * (1 - k0.c_t2)]
    )


def _one_reading(n_rays, ray, reading, other, dtype=torch.float64):
    lidar = torch.full((1, 1, n_rays), other, dtype=dtype)
    lidar[0, 0, ray] = reading
    return lidar


@pytest.mark.parametrize("surface", [True, False])
def test_psi_b_reads_the_nearest_ray_at_its_angle_range_and_start(surface):
    """The nearest obstacle is at (s + d) e_k, e_k at θ_k = 2πk/l, s = the robot radius for
    surface-cast LIDAR (0 from the centre), visible iff d < the range; so for a robot moving at
    v, ψ_b = c_b max(0, v·e_k) / (s + d) (Section 5.2.3)."""
    cfg = FlockingConfig(n_agents=1, n_obstacles=0, lidar_range=0.3, lidar_from_surface=surface)
    k = GibbsCoefficients()
    s = cfg.agent_radius if surface else 0.0
    scheme = GibbsReward(cfg)
    p = torch.zeros(1, 1, 2, dtype=torch.float64)
    v = torch.tensor([[[0.6, 0.8]]], dtype=torch.float64)
    for ray in range(12):
        theta = 2 * math.pi * ray / 12
        lidar = _one_reading(12, ray, 0.25, 0.3)  # 0.25: beyond 0.2, within this range
        _, terms = scheme(_inputs(p, lidar=lidar, velocities=v))
        closing = max(0.0, 0.6 * math.cos(theta) + 0.8 * math.sin(theta))
        want = k.c_b * closing / (s + 0.25)
        assert terms["psi_b"].item() == pytest.approx(want, rel=1e-12, abs=1e-300), ray
    # at the range itself, nothing is seen
    _, terms = scheme(
        _inputs(p, lidar=torch.full((1, 1, 12), 0.3, dtype=torch.float64), velocities=v)
    )
    assert terms["psi_b"].item() == 0.0


def test_ray_angles_are_rounded_once_to_single_precision():
    """In float32 the angles are 2πk/l computed in double and rounded once (as in
    flocking.sensors.ray_directions), not multiplied out in float32 (rays 7 and 11 of 12 differ)."""
    cfg = FlockingConfig(n_agents=1, n_obstacles=0)
    scheme = GibbsReward(cfg)
    angles = (torch.arange(12, dtype=torch.float64) * (2 * math.pi / 12)).float()
    p = torch.zeros(1, 1, 2)
    v = torch.tensor([[[0.0, -1.0]]])  # towards rays 7 and 11 (210° and 330°)
    for ray in (7, 11):
        inp = _inputs(p, lidar=_one_reading(12, ray, 0.05, 0.2, torch.float32), velocities=v)
        _, terms = scheme(inp)
        want = local_energy_terms(
            EnergyInputs(
                p,
                v,
                inp.target_position,
                inp.target_velocity,
                inp.accelerations,
                inp.lidar,
                inp.neighbours,
                lidar_range=0.2,
                ray_angles=angles,
                ray_start=cfg.agent_radius,
            )
        )
        assert terms["psi_b"].item() > 0
        assert torch.equal(terms["psi_b"], want["psi_b"]), ray


def test_contact_energy_is_in_the_positions_dtype():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    p = torch.tensor([[[0.0, 0.0], [0.1, 0.0]]], dtype=torch.float64)
    hit = torch.tensor([[True, False]])
    _, terms = GibbsReward(cfg, contact_energy=1.5)(_inputs(p, collided=hit))
    assert terms["psi_x"].dtype == torch.float64
    assert terms["psi_x"].tolist() == [[1.5, 0.0]]


# ----------------------------------------------------------------------------- make_reward_scheme
def test_make_reward_scheme_passes_the_config_and_coefficients_on():
    cfg = FlockingConfig(n_agents=2, n_obstacles=0)
    simple = make_reward_scheme("simple", cfg)
    assert simple.config is cfg
    p = torch.zeros(1, 2, 2)
    simple.reset(_inputs(p))
    assert torch.equal(simple(_inputs(p))[0], torch.zeros(1, 2))
    k = GibbsCoefficients(c_t1=0.2)
    gibbs = make_reward_scheme("gibbs", cfg, k)
    assert gibbs.config is cfg and gibbs.coefficients is k


def test_make_reward_scheme_messages():
    cfg = FlockingConfig()
    k = GibbsCoefficients()
    with pytest.raises(
        ValueError, match=r"^coefficients are for reward='gibbs'; a RewardScheme carries its own$"
    ):
        make_reward_scheme(SimpleReward(cfg), cfg, k)
    with pytest.raises(
        ValueError, match=r"^coefficients are for reward='gibbs', not the simple scheme$"
    ):
        make_reward_scheme("simple", cfg, k)
    scheme = GibbsReward(cfg)
    assert make_reward_scheme(scheme, cfg) is scheme
    with pytest.raises(
        ValueError, match=r"^reward must be 'simple', 'gibbs' or a RewardScheme, got 'fancy'$"
    ):
        make_reward_scheme("fancy", cfg)
