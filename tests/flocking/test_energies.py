"""Tests of flocking.energies: Propositions 5.1-5.2, Example 5.1, and every batched energy against a
slow per-robot, per-pair Python oracle written straight from the formulas of Section 5.2."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flocking.energies import (
    EnergyInputs,
    GibbsCoefficients,
    approximate_pairwise_energy,
    collision_aversion,
    control,
    local_energy_terms,
    local_pairwise_energy,
    local_rewards,
    motion_smoothness,
    nearest_obstacle,
    normalised_pairwise_energy,
    obstacle_avoidance,
    pairwise_energy,
    position_alignment,
    position_tracking,
    unary_energy,
    velocity_alignment,
)

F64 = torch.float64
FIGURE_5_2 = GibbsCoefficients(d_r=0.6, c_p1=0.03, c_p2=1.0)
LIDAR_RANGE = 0.2


def morse(x: float, k: GibbsCoefficients) -> float:
    """psi_d at distance x, straight from Section 5.2.3's formula."""
    return k.c_p1 * (1.0 - math.exp(-k.c_p2 * (x - k.d_r))) ** 2 - k.c_p1


# --------------------------------------------------------------------------------------------------
# slow oracles: one robot, one pair at a time, plain floats


def oracle_pair(p, v, e, i, j, k):
    pji = (p[e][j][0] - p[e][i][0], p[e][j][1] - p[e][i][1])
    vji = (v[e][j][0] - v[e][i][0], v[e][j][1] - v[e][i][1])
    d = math.hypot(*pji)
    sq = pji[0] ** 2 + pji[1] ** 2
    dot = vji[0] * pji[0] + vji[1] * pji[1]
    psi_v = k.c_v * max(0.0, -dot / sq) if sq > 0 else 0.0
    return morse(d, k), psi_v


def oracle_energies(p, v, pc, vc, a, lidar, nb, k, ray_start=0.0):
    """Per-robot terms, E_p and Ê_p per environment, from the report's formulas."""
    n_envs, n = len(p), len(p[0])
    terms, e_p, e_hat = [], [], []
    for e in range(n_envs):
        rows, edge_sum, n_edges, hat = [], 0.0, 0, 0.0
        for i in range(n):
            psi_t = k.c_t1 * (math.hypot(p[e][i][0] - pc[e][0], p[e][i][1] - pc[e][1]) - k.c_t2)
            psi_k = k.c_k * ((v[e][i][0] - vc[e][0]) ** 2 + (v[e][i][1] - vc[e][1]) ** 2)
            psi_c = k.c_c * (a[e][i][0] ** 2 + a[e][i][1] ** 2)
            rays = lidar[e][i]
            d_oi = min(rays)
            psi_o = k.c_o1 * (1.0 - math.exp(-k.c_o2 * min(0.0, d_oi - k.d_or))) ** 2
            ray = rays.index(d_oi)
            angle = 2 * math.pi * ray / len(rays)
            reach = ray_start + d_oi
            p_oi = (reach * math.cos(angle), reach * math.sin(angle))
            v_oi = (-v[e][i][0], -v[e][i][1])
            psi_b = 0.0
            if d_oi < LIDAR_RANGE:
                sq = p_oi[0] ** 2 + p_oi[1] ** 2
                psi_b = k.c_b * max(0.0, -(v_oi[0] * p_oi[0] + v_oi[1] * p_oi[1]) / sq)
            sd = sv = 0.0
            count = 0
            for j in range(n):
                if nb[e][i][j]:
                    d_, v_ = oracle_pair(p, v, e, i, j, k)
                    sd, sv, count = sd + d_, sv + v_, count + 1
                    edge_sum += d_ + v_
                    n_edges += 1
            mean_d = sd / count if count else 0.0
            mean_v = sv / count if count else 0.0
            hat += mean_d + mean_v
            rows.append(
                {
                    "psi_t": psi_t,
                    "psi_k": psi_k,
                    "psi_c": psi_c,
                    "psi_o": psi_o,
                    "psi_b": psi_b,
                    "psi_d": mean_d,
                    "psi_v": mean_v,
                }
            )
        terms.append(rows)
        e_p.append(n * edge_sum / n_edges if n_edges else 0.0)
        e_hat.append(hat)
    return terms, e_p, e_hat


def random_flock(seed: int, n_envs: int = 3, n: int = 7, n_rays: int = 12, d_in: float = 1.0):
    """Random robots in a 2 m box (so neighbourhoods are mixed), with LIDAR partly hitting."""
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n_envs, n, 2, generator=g, dtype=F64) * 2.0
    v = torch.randn(n_envs, n, 2, generator=g, dtype=F64)
    pc = torch.randn(n_envs, 2, generator=g, dtype=F64)
    vc = torch.randn(n_envs, 2, generator=g, dtype=F64)
    a = (torch.rand(n_envs, n, 2, generator=g, dtype=F64) - 0.5) * 6
    lidar = torch.rand(n_envs, n, n_rays, generator=g, dtype=F64) * 0.5
    lidar = lidar.clamp_max(LIDAR_RANGE)
    lidar[0, 0] = LIDAR_RANGE  # one robot sees nothing
    nb = neighbourhoods(p, d_in)
    return p, v, pc, vc, a, lidar, nb


def neighbourhoods(p: torch.Tensor, d_in: float) -> torch.Tensor:
    """N_i = {j != i : |p_i - p_j| < d_in} (Section 5.2.1)."""
    d = torch.cdist(p, p)
    eye = torch.eye(p.shape[1], dtype=torch.bool)
    return (d < d_in) & ~eye


# --------------------------------------------------------------------------------------------------
# Proposition 5.1


@pytest.mark.parametrize(
    "k",
    [
        FIGURE_5_2,
        GibbsCoefficients(d_r=0.1, c_p1=1.0, c_p2=20.0),
        GibbsCoefficients(d_r=3.0, c_p2=0.2),
    ],
)
def test_prop_5_1_minimum_is_minus_c_p1_at_d_r(k):
    assert position_alignment(torch.tensor(k.d_r, dtype=F64), k).item() == -k.c_p1
    d = torch.linspace(0.0, 4 * k.d_r + 5.0, 200_001, dtype=F64)
    psi = position_alignment(d, k)
    assert psi.min().item() >= -k.c_p1
    assert abs(d[psi.argmin()].item() - k.d_r) < 1e-4
    assert (psi[d != k.d_r] > -k.c_p1).all()


@pytest.mark.parametrize(
    "k", [FIGURE_5_2, GibbsCoefficients(d_r=0.1, c_p1=1.0, c_p2=20.0), GibbsCoefficients()]
)
def test_prop_5_1_asymmetry_on_a_dense_grid(k):
    eps = k.d_r * torch.linspace(1e-4, 1 - 1e-4, 20_001, dtype=F64)
    closer = position_alignment(k.d_r - eps, k)
    further = position_alignment(k.d_r + eps, k)
    assert (closer > further).all()


@settings(max_examples=300, deadline=None)
@given(
    d_r=st.floats(0.05, 5.0),
    c_p1=st.floats(1e-3, 10.0),
    c_p2=st.floats(0.1, 10.0),
    fraction=st.floats(1e-3, 1 - 1e-3),
)
def test_prop_5_1_asymmetry_for_every_eps(d_r, c_p1, c_p2, fraction):
    eps = fraction * d_r
    # below x = c_p2 eps ~ 1e-3 the gap, about 2 c_p1 x^3, falls under float64's resolution at c_p1
    assume(c_p2 * eps > 1e-3)
    k = GibbsCoefficients(d_r=d_r, c_p1=c_p1, c_p2=c_p2)
    pair = torch.tensor([d_r - eps, d_r + eps], dtype=F64)
    closer, further = position_alignment(pair, k).tolist()
    assert closer > further
    assert closer == pytest.approx(morse(d_r - eps, k), rel=1e-9, abs=1e-15)
    # the proof's equivalent form |1 - e^x| > |1 - e^-x| with x = c_p2 eps
    x = c_p2 * eps
    assert abs(1 - math.exp(x)) > abs(1 - math.exp(-x))


def test_figure_5_2_inner_wall_is_below_the_outer_plateau():
    """With Figure 5.2's values c_p2 d_r = 0.6 < ln 2, so psi_d(0) < lim psi_d = 0: Prop 5.1's
    asymmetry is local (eps < d_r); touching robots are not penalised more than distant ones."""
    k = FIGURE_5_2
    at_zero = position_alignment(torch.tensor(0.0, dtype=F64), k).item()
    assert at_zero == pytest.approx(k.c_p1 * ((math.exp(k.c_p2 * k.d_r) - 1) ** 2 - 1))
    assert at_zero == pytest.approx(-0.00972, abs=1e-5)
    far = position_alignment(torch.tensor(10.0, dtype=F64), k).item()
    assert at_zero < far < 0
    assert k.c_p2 * k.d_r < math.log(2)
    steep = GibbsCoefficients(d_r=0.6, c_p2=2.0)  # c_p2 d_r > ln 2: the wall tops the plateau
    assert position_alignment(torch.tensor(0.0, dtype=F64), steep).item() > 0


# --------------------------------------------------------------------------------------------------
# Example 5.1


def test_example_5_1_velocity_alignment():
    p_i, p_j = torch.tensor([-4.0, 0.8], dtype=F64), torch.tensor([-2.0, 2.5], dtype=F64)
    v_i, v_j = torch.tensor([0.0, 0.8], dtype=F64), torch.tensor([-1.0, 0.1], dtype=F64)
    p_ji, v_ji = p_j - p_i, v_j - v_i
    assert p_ji.tolist() == pytest.approx([2.0, 1.7])  # the report's p_ji: right
    assert (p_ji @ p_ji).item() == pytest.approx(6.89)  # the report's |p_ji|^2: right
    # ERRATUM: the report prints v_ji = (-1, -0.9); its own v_j - v_i is (-1, 0.1 - 0.8) = (-1, -0.7)
    assert v_ji.tolist() == pytest.approx([-1.0, -0.7])
    assert v_ji.tolist() != pytest.approx([-1.0, -0.9])
    # ... so v_ji . p_ji = -2 - 1.19 = -3.19, not the printed -3.53 (= -2 - 0.9 * 1.7)
    assert (v_ji @ p_ji).item() == pytest.approx(-3.19)
    assert (torch.tensor([-1.0, -0.9], dtype=F64) @ p_ji).item() == pytest.approx(-3.53)
    # ... and psi_v = c_v * 3.19 / 6.89 = 0.463 c_v (3 s.f.), not the printed 0.512 c_v
    for c_v in (1.0, 0.03):
        psi = velocity_alignment(p_ji, v_ji, GibbsCoefficients(c_v=c_v)).item()
        assert psi == pytest.approx(c_v * 3.19 / 6.89)
        assert round(psi / c_v, 3) == 0.463
    assert round(3.53 / 6.89, 3) == 0.512  # what the report's wrong v_ji gives
    # the robots are closing (dot < 0); the report's "pointing along the same direction" means
    # the relative velocity points *against* the relative position
    assert (v_ji @ p_ji).item() < 0


def test_velocity_alignment_is_zero_iff_not_closing():
    k = GibbsCoefficients(c_v=1.0)
    p = torch.tensor([[1.0, 0.0]] * 4, dtype=F64)
    v = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [-1.0, 5.0]], dtype=F64)
    assert velocity_alignment(p, v, k).tolist() == [0.0, 0.0, 1.0, 1.0]
    # coincident robots: no direction, no energy
    zero = torch.zeros(1, 2, dtype=F64)
    assert velocity_alignment(zero, torch.ones(1, 2, dtype=F64), k).item() == 0.0


# --------------------------------------------------------------------------------------------------
# Proposition 5.2


def triangular_lattice(rows: int, cols: int, spacing: float) -> torch.Tensor:
    """Points of a triangular lattice: every nearest neighbour at `spacing`, the next at sqrt 3 x."""
    pts = [
        ((c + 0.5 * (r % 2)) * spacing, r * spacing * math.sqrt(3) / 2)
        for r in range(rows)
        for c in range(cols)
    ]
    return torch.tensor([pts], dtype=F64)


@pytest.mark.parametrize("k", [FIGURE_5_2, GibbsCoefficients(), GibbsCoefficients(c_p1=0.5)])
def test_prop_5_2_shared_minimum_on_the_desired_spacing(k):
    p = triangular_lattice(3, 4, k.d_r)
    n = p.shape[1]
    nb = neighbourhoods(p, 1.2 * k.d_r)  # d_r < d_in < sqrt(3) d_r: nearest neighbours only
    assert nb.sum(-1).min() >= 1  # every robot has a neighbour
    v = torch.tensor([0.3, -0.2], dtype=F64).expand(1, n, 2).clone()  # equal velocities: psi_v = 0
    e_p = normalised_pairwise_energy(p, v, nb, k).item()
    e_hat = approximate_pairwise_energy(p, v, nb, k).item()
    assert e_p == pytest.approx(-k.c_p1 * n, rel=1e-12)
    assert e_hat == pytest.approx(-k.c_p1 * n, rel=1e-12)
    # v_ji perpendicular to p_ji (the proof's sustainable case) is also at the minimum
    v_rot = torch.zeros_like(p)
    v_rot[0, 1] = (p[0, 1] - p[0, 0]).flip(0) * torch.tensor([-1.0, 1.0], dtype=F64)
    two = neighbourhoods(p[:, :2], 1.2 * k.d_r)
    assert normalised_pairwise_energy(p[:, :2], v_rot[:, :2], two, k).item() == pytest.approx(
        -2 * k.c_p1
    )
    # any perturbation of the spacing (neighbourhoods kept) raises both above the minimum
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        q = p + 0.05 * k.d_r * torch.randn(p.shape, generator=g, dtype=F64)
        assert normalised_pairwise_energy(q, v, nb, k).item() > -k.c_p1 * n
        assert approximate_pairwise_energy(q, v, nb, k).item() > -k.c_p1 * n


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 9))
def test_prop_5_2_lower_bounds_on_random_flocks(seed, n):
    """E_p >= -c_p1 |V| whenever there is an edge; Ê_p >= -c_p1 |V'| (V': robots with neighbours)."""
    k = GibbsCoefficients()
    p, v, *_, nb = random_flock(seed, n_envs=4, n=n)
    e_p = normalised_pairwise_energy(p, v, nb, k)
    e_hat = approximate_pairwise_energy(p, v, nb, k)
    has_edge = nb.any(-1).any(-1)
    assert (e_p[has_edge] >= -k.c_p1 * n - 1e-12).all()
    assert (e_p[~has_edge] == 0).all()
    robots_with_neighbours = nb.any(-1).sum(-1).to(e_hat.dtype)  # not int * float: that is float32
    assert (e_hat >= -k.c_p1 * robots_with_neighbours - 1e-12).all()


def test_prop_5_2_fails_with_an_isolated_robot():
    """The proof's sum_i |N_i|/|N_i| = |V| needs |N_i| >= 1: with an isolated robot the two energies'
    minima differ. E_p keeps -c_p1 |V| (|V| counts the isolated robot) while Ê_p gives -c_p1 (|V|-1)."""
    k = GibbsCoefficients()
    lattice = triangular_lattice(2, 3, k.d_r)
    p = torch.cat([lattice, torch.tensor([[[50.0, 50.0]]], dtype=F64)], 1)
    n = p.shape[1]
    v = torch.zeros_like(p)
    nb = neighbourhoods(p, 1.2 * k.d_r)
    assert not nb[0, -1].any()
    assert normalised_pairwise_energy(p, v, nb, k).item() == pytest.approx(-k.c_p1 * n)
    assert approximate_pairwise_energy(p, v, nb, k).item() == pytest.approx(-k.c_p1 * (n - 1))
    # E_p reaches -c_p1 |V| even when only one pair of ten robots are neighbours
    q = torch.tensor([[[0.0, 0.0], [k.d_r, 0.0]] + [[10.0 * i, 30.0] for i in range(8)]], dtype=F64)
    nb = neighbourhoods(q, 1.2 * k.d_r)
    assert nb.sum().item() == 2
    assert normalised_pairwise_energy(q, torch.zeros_like(q), nb, k).item() == pytest.approx(
        -10 * k.c_p1
    )


def test_prop_5_2_positive_dot_means_moving_apart():
    """The proof says v_ji . p_ji > 0 makes the robots 'move towards one another'; they move apart:
    d|p_ji|/dt = v_ji . p_ji / |p_ji|. (Its conclusion, that d_ij leaves d_r, still holds.)"""
    p_ji = torch.tensor([0.6, 0.0], dtype=F64)
    v_ji = torch.tensor([0.2, 0.1], dtype=F64)
    assert (v_ji @ p_ji).item() > 0
    dt = 0.1
    assert torch.linalg.vector_norm(p_ji + dt * v_ji).item() > torch.linalg.vector_norm(p_ji).item()


# --------------------------------------------------------------------------------------------------
# the batched functions against the oracle


@pytest.mark.parametrize(("seed", "ray_start"), [(0, 0.0), (1, 0.05), (2, 0.0)])
def test_local_terms_and_energies_match_the_oracle(seed, ray_start):
    k = GibbsCoefficients(c_c=0.01)  # make psi_c visible in the comparison
    p, v, pc, vc, a, lidar, nb = random_flock(seed)
    assert nb.any()
    kw = {"lidar_range": LIDAR_RANGE, "ray_start": ray_start}
    terms = local_energy_terms(EnergyInputs(p, v, pc, vc, a, lidar, nb, **kw), k)
    lists = (x.tolist() for x in (p, v, pc, vc, a, lidar, nb))
    want, e_p, e_hat = oracle_energies(*lists, k, ray_start=ray_start)
    for name, got in terms.items():
        expect = torch.tensor([[row[name] for row in env] for env in want], dtype=F64)
        torch.testing.assert_close(got, expect, rtol=1e-10, atol=1e-12, msg=name)
    assert any(row["psi_b"] > 0 for env in want for row in env)
    assert any(row["psi_o"] > 0 for env in want for row in env)
    torch.testing.assert_close(
        normalised_pairwise_energy(p, v, nb, k), torch.tensor(e_p, dtype=F64), rtol=1e-10, atol=0
    )
    torch.testing.assert_close(
        approximate_pairwise_energy(p, v, nb, k), torch.tensor(e_hat, dtype=F64), rtol=1e-10, atol=0
    )
    total = sum(terms.values())
    r = local_rewards(EnergyInputs(p, v, pc, vc, a, lidar, nb, **kw), k)
    torch.testing.assert_close(r, torch.exp(-total))
    psi_u = unary_energy(EnergyInputs(p, v, pc, vc, a, lidar, **kw), k)
    pair = local_pairwise_energy(p, v, nb, k)
    torch.testing.assert_close(psi_u + pair, total)
    # Section 5.2.4: prod_i r_i = exp(-E_u - Ê_p)
    torch.testing.assert_close(
        r.log().sum(-1), -(psi_u.sum(-1) + approximate_pairwise_energy(p, v, nb, k))
    )


def test_pairwise_energy_matches_the_oracle_and_is_symmetric():
    k = GibbsCoefficients()
    p, v, *_ = random_flock(5, n_envs=2, n=6)
    psi = pairwise_energy(p, v, k)
    for e in range(2):
        for i in range(6):
            for j in range(6):
                want = 0.0 if i == j else sum(oracle_pair(p.tolist(), v.tolist(), e, i, j, k))
                assert psi[e, i, j].item() == pytest.approx(want, rel=1e-12, abs=1e-15)
    torch.testing.assert_close(psi, psi.transpose(1, 2))


def test_unary_energies_one_by_one():
    k = GibbsCoefficients()
    p = torch.tensor([[[3.0, 4.0], [0.0, 0.0]]], dtype=F64)
    pc = torch.zeros(1, 2, dtype=F64)
    assert position_tracking(p, pc, k)[0].tolist() == pytest.approx(
        [k.c_t1 * (5 - k.c_t2), -k.c_t1 * k.c_t2]
    )
    v = torch.tensor([[[1.0, 1.0], [0.5, 0.0]]], dtype=F64)
    vc = torch.tensor([[0.5, 0.0]], dtype=F64)
    assert motion_smoothness(v, vc, k)[0].tolist() == pytest.approx([k.c_k * 1.25, 0.0])
    assert control(torch.tensor([[[3.0, -3.0]]], dtype=F64), k).item() == pytest.approx(18e-5)
    # psi_o: 0 at or beyond d_or, the report's Morse wall below it
    d = torch.tensor([[[0.2, 0.2], [k.d_or, 0.3], [0.05, 0.2], [0.0, 0.1]]], dtype=F64)
    assert obstacle_avoidance(d, k)[0].tolist() == pytest.approx(
        [
            0.0,
            0.0,
            k.c_o1 * (math.exp(k.c_o2 * (k.d_or - 0.05)) - 1) ** 2,
            k.c_o1 * (math.e - 1) ** 2,
        ]
    )
    assert obstacle_avoidance(d, k)[0, 3].item() == pytest.approx(0.148, abs=1e-3)  # at contact


def test_nearest_obstacle_and_collision_aversion():
    k = GibbsCoefficients(c_b=1.0)
    lidar = torch.full((1, 3, 12), LIDAR_RANGE, dtype=F64)
    lidar[0, 0, 3] = 0.1  # robot 0: obstacle straight up (ray 3 of 12 at 90 degrees)
    lidar[0, 1, 6] = 0.05  # robot 1: obstacle to the left
    offsets, visible = nearest_obstacle(lidar, LIDAR_RANGE)
    torch.testing.assert_close(
        offsets[0, :2], torch.tensor([[0.0, 0.1], [-0.05, 0.0]], dtype=F64), atol=1e-12, rtol=0
    )
    assert visible.tolist() == [[True, True, False]]
    v = torch.tensor([[[0.0, 1.0], [1.0, 0.0], [1.0, 0.0]]], dtype=F64)
    psi = collision_aversion(v, offsets, k, visible)
    # robot 0 heads at its obstacle at 1 m/s from 0.1 m: 1 / 0.1; robot 1 moves away; 2 sees none
    assert psi[0].tolist() == pytest.approx([10.0, 0.0, 0.0])
    # surface-cast LIDAR: the hit point is a radius further from the centre
    offsets, _ = nearest_obstacle(lidar, LIDAR_RANGE, ray_start=0.05)
    assert offsets[0, 0].tolist() == pytest.approx([0.0, 0.15], abs=1e-12)
    assert collision_aversion(v, offsets, k, visible)[0, 0].item() == pytest.approx(1 / 0.15)
    # custom ray angles (e.g. the report's 2 pi k / l for k = 1..l) move the hit point
    angles = torch.arange(1, 13, dtype=F64) * 2 * math.pi / 12
    shifted, _ = nearest_obstacle(lidar, LIDAR_RANGE, angles)
    assert shifted[0, 0].tolist() == pytest.approx([-0.05, 0.1 * math.sqrt(3) / 2])


def test_local_rewards_with_isolated_robots():
    k = GibbsCoefficients()
    p, v, pc, vc, a, lidar, _ = random_flock(7, n_envs=2, n=5)
    alone = torch.zeros(2, 5, 5, dtype=torch.bool)
    r = local_rewards(EnergyInputs(p, v, pc, vc, a, lidar, alone), k)
    psi_u = unary_energy(EnergyInputs(p, v, pc, vc, a, lidar), k)
    torch.testing.assert_close(r, torch.exp(-psi_u))
    assert (normalised_pairwise_energy(p, v, alone, k) == 0).all()
    assert (approximate_pairwise_energy(p, v, alone, k) == 0).all()
    # one pair of neighbours: only those two robots' rewards change, by their pair's energy
    pair = alone.clone()
    pair[1, 2, 4] = pair[1, 4, 2] = True
    r2 = local_rewards(EnergyInputs(p, v, pc, vc, a, lidar, pair), k)
    changed = (r2 != r).nonzero().tolist()
    assert changed == [[1, 2], [1, 4]]
    psi_24 = pairwise_energy(p, v, k)[1, 2, 4]
    torch.testing.assert_close(r2[1, 2], r[1, 2] * torch.exp(-psi_24))


def test_batches_are_independent_and_follow_dtype():
    k = GibbsCoefficients()
    p, v, pc, vc, a, lidar, nb = random_flock(3, n_envs=4, n=6)
    whole = local_rewards(EnergyInputs(p, v, pc, vc, a, lidar, nb), k)
    for e in range(4):
        s = slice(e, e + 1)
        one = local_rewards(EnergyInputs(p[s], v[s], pc[s], vc[s], a[s], lidar[s], nb[s]), k)
        torch.testing.assert_close(one, whole[s])
    f32 = local_rewards(EnergyInputs(*(x.float() for x in (p, v, pc, vc, a, lidar)), nb), k)
    assert f32.dtype == torch.float32 and f32.device == p.device
    torch.testing.assert_close(f32, whole.float(), rtol=1e-5, atol=1e-6)
    assert whole.dtype == F64 and (whole > 0).all()


def test_bad_input_is_refused():
    k = GibbsCoefficients()
    p, v, pc, vc, a, lidar, nb = random_flock(0, n_envs=1, n=3)
    self_edge = nb.clone()
    self_edge[0, 1, 1] = True
    with pytest.raises(ValueError, match="self-edge"):
        local_rewards(EnergyInputs(p, v, pc, vc, a, lidar, self_edge), k)
    with pytest.raises(ValueError, match="bool"):
        normalised_pairwise_energy(p, v, nb.double(), k)
    with pytest.raises(ValueError, match=r"\[n_envs, n_agents, 2\]"):
        pairwise_energy(p[0], v[0], k)
    with pytest.raises(ValueError, match="velocities has shape"):
        pairwise_energy(p, v[:, :2], k)
    with pytest.raises(ValueError, match="target_position"):
        position_tracking(p, torch.zeros(2, 2, dtype=F64), k)
    with pytest.raises(ValueError, match="lidar"):
        local_rewards(EnergyInputs(p, v, pc, vc, a, lidar[:, :2], nb), k)
    with pytest.raises(ValueError, match="ray_angles"):
        nearest_obstacle(lidar, 0.2, torch.zeros(5))
    with pytest.raises(ValueError, match="c_v must be non-negative"):
        GibbsCoefficients(c_v=-0.1)
    with pytest.raises(ValueError, match="finite"):
        GibbsCoefficients(c_p1=float("nan"))
    with pytest.raises(ValueError, match="c_p2 must be positive"):
        GibbsCoefficients(c_p2=0.0)


def test_one_inputs_object():
    """The four local-energy functions take one EnergyInputs (not 11 arguments each)."""
    p, v, pc, vc, a, lidar, nb = random_flock(0, n_envs=1, n=3)
    inputs = EnergyInputs(p, v, pc, vc, a, lidar, nb)
    terms = local_energy_terms(inputs)
    assert torch.equal(local_rewards(inputs), torch.exp(-sum(terms.values())))
    unary = sum(terms[k] for k in ("psi_t", "psi_k", "psi_c", "psi_o", "psi_b"))
    torch.testing.assert_close(unary_energy(inputs), unary)
    with pytest.raises(TypeError, match="inputs must be an EnergyInputs, got Tensor"):
        local_rewards(p, v)
    with pytest.raises(ValueError, match="neighbours is needed"):
        local_rewards(EnergyInputs(p, v, pc, vc, a, lidar))
