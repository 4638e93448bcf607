"""Values and messages of flocking.energies that surviving mutants changed (issue 15).

A first campaign on flocking/energies.py (693 mutants, 560 killed = 80.8 %) left survivors in the
input checks and their messages, in sums over the wrong robot axis (invisible with the symmetric
neighbourhoods of the other tests), in E_p's edge count, in custom ray angles and in devices.
These tests pin them: exact messages, asymmetric neighbourhoods against a loop oracle, a single
directed edge, and the meta device standing in for a non-CPU one ("results keep the input's dtype
and device", the module's conventions). Since issue 12 every case runs on the compiled terms (the
CPU default of `local_energy_terms`) and on the tensor code (``energy_path``); the last cases pin
the compiled branch's own checks.
"""

from __future__ import annotations

import math
import re
from dataclasses import fields

import pytest
import torch

from flocking import kernels
from flocking.energies import (
    EnergyInputs,
    GibbsCoefficients,
    collision_aversion,
    control,
    local_energy_terms,
    local_pairwise_energy,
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
K = GibbsCoefficients()


@pytest.fixture(autouse=True, params=["kernel", "tensor"])
def energy_path(request, monkeypatch):
    """Every case on both computations of the local terms: the compiled passes and the tensor
    code (what runs on other devices, and for inputs that need gradients)."""
    if request.param == "tensor":
        monkeypatch.setattr(kernels, "usable", lambda *tensors: False)
    return request.param


def raises(message: str):
    """pytest.raises(ValueError) matching the whole message exactly."""
    return pytest.raises(ValueError, match=f"^{re.escape(message)}$")


def flock(n_envs: int = 1, n: int = 3, n_rays: int = 4, seed: int = 0):
    """A valid EnergyInputs' tensors: positions, velocities, targets, actions, LIDAR."""
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n_envs, n, 2, generator=g, dtype=F64) * 2
    v = torch.randn(n_envs, n, 2, generator=g, dtype=F64)
    pc = torch.randn(n_envs, 2, generator=g, dtype=F64)
    vc = torch.randn(n_envs, 2, generator=g, dtype=F64)
    a = torch.randn(n_envs, n, 2, generator=g, dtype=F64)
    lidar = (torch.rand(n_envs, n, n_rays, generator=g, dtype=F64) * 0.3).clamp_max(0.2)
    return p, v, pc, vc, a, lidar


# --------------------------------------------------------------------------------------------------
# coefficients


def test_every_coefficient_but_the_positive_ones_may_be_zero():
    positive = {"d_r", "c_p2", "c_o2", "d_or"}
    names = [f.name for f in fields(GibbsCoefficients)]
    assert positive < set(names)
    for name in names:
        if name in positive:
            with raises(f"GibbsCoefficients.{name} must be positive, got 0.0"):
                GibbsCoefficients(**{name: 0.0})
        else:
            assert getattr(GibbsCoefficients(**{name: 0.0}), name) == 0.0
            with raises(
                f"GibbsCoefficients.{name} must be non-negative (energies penalise), got -0.5"
            ):
                GibbsCoefficients(**{name: -0.5})


# --------------------------------------------------------------------------------------------------
# pairwise energies over asymmetric neighbourhoods, against loops


def oracle_psi(p, v, e, i, j, k):
    """psi_d and psi_v of the ordered pair (i, j), from Section 5.2.3's formulas."""
    pji = (p[e][j][0] - p[e][i][0], p[e][j][1] - p[e][i][1])
    vji = (v[e][j][0] - v[e][i][0], v[e][j][1] - v[e][i][1])
    d = math.hypot(*pji)
    psi_d = k.c_p1 * (1 - math.exp(-k.c_p2 * (d - k.d_r))) ** 2 - k.c_p1
    dot = vji[0] * pji[0] + vji[1] * pji[1]
    return psi_d, k.c_v * max(0.0, -dot / (d * d))


def test_pairwise_means_are_over_each_robots_own_neighbours():
    """N_i is row i of the mask; with an asymmetric mask row sums and column sums differ."""
    k = GibbsCoefficients(c_v=0.5)
    p, v, pc, vc, a, lidar = flock(n_envs=2, n=4, seed=1)
    nb = torch.zeros(2, 4, 4, dtype=torch.bool)
    nb[0, 0, 1] = nb[0, 0, 2] = nb[0, 0, 3] = True  # robot 0 sees everyone, nobody sees it
    nb[0, 1, 2] = True
    nb[0, 3, 2] = True
    nb[1, 2, 0] = True  # env 1: a single directed edge
    nb[1, 1, 3] = nb[1, 3, 1] = True
    nb[1, 1, 0] = True
    assert not torch.equal(nb.sum(-1), nb.sum(-2))
    P, V, NB = p.tolist(), v.tolist(), nb.tolist()
    want_d, want_v = [], []
    for e in range(2):
        rows_d, rows_v = [], []
        for i in range(4):
            js = [j for j in range(4) if NB[e][i][j]]
            pairs = [oracle_psi(P, V, e, i, j, k) for j in js]
            rows_d.append(sum(d for d, _ in pairs) / len(js) if js else 0.0)
            rows_v.append(sum(w for _, w in pairs) / len(js) if js else 0.0)
        want_d.append(rows_d)
        want_v.append(rows_v)
    want_d, want_v = torch.tensor(want_d, dtype=F64), torch.tensor(want_v, dtype=F64)
    assert (want_v > 0).any()
    terms = local_energy_terms(EnergyInputs(p, v, pc, vc, a, lidar, nb), k)
    torch.testing.assert_close(terms["psi_d"], want_d, rtol=1e-12, atol=1e-15)
    torch.testing.assert_close(terms["psi_v"], want_v, rtol=1e-12, atol=1e-15)
    torch.testing.assert_close(
        local_pairwise_energy(p, v, nb, k), want_d + want_v, rtol=1e-12, atol=1e-15
    )


def test_normalised_pairwise_energy_of_a_single_directed_edge():
    """|E| = 1: E_p = |V| psi_p of that edge (equation 5.1), not half of it."""
    p, v, *_ = flock(n_envs=1, n=3, seed=2)
    nb = torch.zeros(1, 3, 3, dtype=torch.bool)
    nb[0, 2, 0] = True
    d, w = oracle_psi(p.tolist(), v.tolist(), 0, 2, 0, K)
    got = normalised_pairwise_energy(p, v, nb, K)
    assert got.tolist() == pytest.approx([3 * (d + w)], rel=1e-12)


# --------------------------------------------------------------------------------------------------
# LIDAR: custom ray angles, their precision, one ray, and the checks


def test_custom_ray_angles_reach_the_unary_terms():
    """psi_b uses the ray angles given in EnergyInputs, not the default 2 pi k / n_rays."""
    k = GibbsCoefficients(c_b=1.0)
    p = torch.zeros(1, 1, 2, dtype=F64)
    v = torch.tensor([[[0.0, 1.0]]], dtype=F64)  # heading +y at 1 m/s
    lidar = torch.tensor([[[0.1, 0.2, 0.2, 0.2]]], dtype=F64)  # ray 0 hits at 0.1
    angles = torch.tensor([math.pi / 2, math.pi, 3 * math.pi / 2, 0.0], dtype=F64)  # ray 0: +y
    zeros, alone = torch.zeros(1, 2, dtype=F64), torch.zeros(1, 1, 1, dtype=torch.bool)

    def psi_b(ray_angles):
        inputs = EnergyInputs(p, v, zeros, zeros, p, lidar, alone, ray_angles=ray_angles)
        return local_energy_terms(inputs, k)["psi_b"].item()

    assert psi_b(angles) == pytest.approx(1 / 0.1, rel=1e-12)  # closing at 1 m/s from 0.1 m
    assert psi_b(None) == 0.0  # ray 0 along +x: moving sideways, not closing


def test_ray_angles_given_as_a_list_are_read_in_the_lidars_precision():
    lidar = torch.tensor([[[0.2, 0.15, 0.2]]], dtype=F64)
    angles = [0.1, 1.3, 2.9]  # not representable in float32
    offsets, visible = nearest_obstacle(lidar, 0.2, angles)
    assert offsets.dtype == F64 and visible.tolist() == [[True]]
    assert offsets[0, 0].tolist() == pytest.approx(
        [0.15 * math.cos(1.3), 0.15 * math.sin(1.3)], rel=1e-14, abs=0
    )


def test_one_ray_is_enough():
    lidar = torch.tensor([[[0.05], [0.2]]], dtype=F64)
    offsets, visible = nearest_obstacle(lidar, 0.2)
    assert offsets[0].tolist() == [[0.05, 0.0], [0.2, 0.0]]
    assert visible.tolist() == [[True, False]]
    wall = K.c_o1 * math.expm1(K.c_o2 * (K.d_or - 0.05)) ** 2
    assert obstacle_avoidance(lidar, K)[0].tolist() == pytest.approx([wall, 0.0], rel=1e-12)
    p, v, pc, vc, a, _ = flock(n=2)
    terms = local_energy_terms(EnergyInputs(p, v, pc, vc, a, lidar, torch.zeros(1, 2, 2) > 0))
    assert terms["psi_o"][0].tolist() == pytest.approx([wall, 0.0], rel=1e-12)


def test_obstacle_avoidance_takes_any_leading_shape():
    """``lidar`` is ``[..., n_rays]``: one robot's rays, or an empty batch."""
    one = obstacle_avoidance(torch.tensor([0.2, 0.05, 0.3], dtype=F64), K)
    assert one.shape == () and one.item() == pytest.approx(
        K.c_o1 * math.expm1(K.c_o2 * (K.d_or - 0.05)) ** 2
    )
    assert obstacle_avoidance(torch.zeros(2, 0, 3), K).shape == (2, 0)
    message = "lidar must be a tensor [..., n_rays] with at least one ray"
    for bad in ([0.1, 0.2], torch.tensor(0.1), torch.zeros(3, 0), torch.zeros(0)):
        with raises(message):
            obstacle_avoidance(bad, K)


def test_nearest_obstacle_checks_its_arguments():
    message = "lidar must be a tensor [n_envs, n_agents, n_rays] with at least one ray"
    for bad in ([[[0.1]]], torch.zeros(3, 4), torch.zeros(1, 3, 0), torch.zeros(1, 2, 3, 1)):
        with raises(message):
            nearest_obstacle(bad, 0.2)
    lidar = torch.full((1, 2, 4), 0.1)
    for bad_range in (0.0, -1.0, float("nan")):
        with raises(f"lidar_range must be positive, got {bad_range!r}"):
            nearest_obstacle(lidar, bad_range)
    with raises("ray_start must be non-negative, got -0.1"):
        nearest_obstacle(lidar, 0.2, ray_start=-0.1)
    with raises("ray_angles must have shape (4,), got (5,)"):
        nearest_obstacle(lidar, 0.2, torch.zeros(5))


def test_the_local_energies_check_the_lidar():
    p, v, pc, vc, a, lidar = flock(n=3)
    nb = torch.zeros(1, 3, 3, dtype=torch.bool)

    def terms(scan):
        return local_energy_terms(EnergyInputs(p, v, pc, vc, a, scan, nb))

    shape = "lidar must have shape [n_envs, n_agents, n_rays] = (1, 3) + [n_rays], got "
    with raises(shape + "list"):
        terms(lidar.tolist())
    with raises(shape + "(1, 3)"):
        terms(lidar[..., 0])
    with raises(shape + "(1, 2, 4)"):
        terms(lidar[:, :2])
    with raises("lidar has no rays"):
        terms(lidar[..., :0])
    with raises("lidar_range must be positive, got 0.0"):
        local_energy_terms(EnergyInputs(p, v, pc, vc, a, lidar, nb, lidar_range=0.0))


# --------------------------------------------------------------------------------------------------
# the other input checks, message by message


def test_the_vector_checks_name_the_argument():
    p, v, pc, vc, a, lidar = flock(n=3)
    as_list = p.tolist()
    with raises("positions must be a torch.Tensor, got list"):
        pairwise_energy(as_list, v, K)
    with raises("positions must have shape [n_envs, n_agents, 2], got (3, 2)"):
        pairwise_energy(p[0], v, K)
    with raises("positions must be a torch.Tensor, got list"):
        position_tracking(as_list, pc, K)
    with raises("velocities must be a torch.Tensor, got list"):
        motion_smoothness(as_list, vc, K)
    with raises("actions must be a torch.Tensor, got list"):
        control(as_list, K)
    with raises("distances must be a torch.Tensor, got list"):
        position_alignment([0.1, 0.2], K)
    with raises("velocities must be a torch.Tensor, got list"):
        collision_aversion(as_list, v, K)
    with raises("obstacle_offsets must be a torch.Tensor, got list"):
        collision_aversion(v, as_list, K)
    with raises("obstacle_offsets has shape (1, 1, 2), expected (1, 3, 2)"):
        collision_aversion(v, v[:, :1], K)  # would broadcast
    with raises("obstacle_offsets must have shape [n_envs, n_agents, 2], got (1, 3)"):
        collision_aversion(v, v[..., 0], K)


def test_the_target_checks():
    p, v, pc, vc, *_ = flock(n_envs=2, n=3)
    with raises("target_position must be a torch.Tensor, got list"):
        position_tracking(p, pc.tolist(), K)
    with raises("target_velocity must be a torch.Tensor, got list"):
        motion_smoothness(v, vc.tolist(), K)
    for bad in (torch.zeros(2, 1, 3), torch.zeros(2, 1, 2, 1), torch.zeros(3, 1, 2)):
        with raises(
            f"target_position must have shape [n_envs, 2] with n_envs = 2, got {tuple(bad.shape)}"
        ):
            position_tracking(p, bad, K)
        with raises(
            f"target_velocity must have shape [n_envs, 2] with n_envs = 2, got {tuple(bad.shape)}"
        ):
            motion_smoothness(v, bad, K)
    # a target given as [n_envs, 1, 2] is the same as [n_envs, 2]
    torch.testing.assert_close(position_tracking(p, pc[:, None], K), position_tracking(p, pc, K))


def test_the_unary_terms_check_every_vector_against_the_positions():
    p, v, pc, vc, a, lidar = flock(n=3)

    def unary(**change):
        fields_ = {"positions": p, "velocities": v, "actions": a} | change
        return unary_energy(
            EnergyInputs(
                fields_["positions"], fields_["velocities"], pc, vc, fields_["actions"], lidar
            )
        )

    with raises("positions must be a torch.Tensor, got list"):
        unary(positions=p.tolist())
    with raises("velocities must be a torch.Tensor, got list"):
        unary(velocities=v.tolist())
    with raises("velocities has shape (1, 2, 2), expected (1, 3, 2)"):
        unary(velocities=v[:, :2])
    with raises("velocities has shape (1, 1, 2), expected (1, 3, 2)"):
        unary(velocities=v[:, :1])
    with raises("actions must be a torch.Tensor, got list"):
        unary(actions=a.tolist())
    with raises("actions has shape (1, 2, 2), expected (1, 3, 2)"):
        unary(actions=a[:, :2])
    with raises("actions has shape (1, 1, 2), expected (1, 3, 2)"):
        unary(actions=a[:, :1])


def test_the_neighbour_checks():
    p, v, pc, vc, a, lidar = flock(n=3)
    nb = torch.zeros(1, 3, 3, dtype=torch.bool)
    with raises("inputs.neighbours is needed for the pairwise terms"):
        local_energy_terms(EnergyInputs(p, v, pc, vc, a, lidar))
    with raises("neighbours must be a bool tensor [n_envs, n_agents, n_agents]"):
        local_pairwise_energy(p, v, nb.int(), K)
    with raises("neighbours must have shape (1, 3, 3), got (1, 3, 2)"):
        local_pairwise_energy(p, v, nb[..., :2], K)
    nb[0, 2, 2] = True
    with raises("neighbours has a self-edge: a robot is never its own neighbour (j != i)"):
        normalised_pairwise_energy(p, v, nb, K)


def test_velocity_alignment_checks_both_arguments():
    x = torch.ones(3, 2)
    both = "relative_positions and relative_velocities must be torch.Tensors"
    with raises(both):
        velocity_alignment(x, x.tolist(), K)
    with raises(both):
        velocity_alignment(x.tolist(), x, K)
    shape = "relative_positions and relative_velocities must share a shape [..., 2], got "
    with raises(shape + "(3, 2) and (1, 2)"):
        velocity_alignment(x, x[:1], K)  # would broadcast
    with raises(shape + "(1, 2) and (3, 2)"):
        velocity_alignment(x[:1], x, K)
    with raises(shape + "(3, 3) and (3, 3)"):
        velocity_alignment(torch.ones(3, 3), torch.ones(3, 3), K)


def test_visible_must_match_the_energies_shape():
    v = torch.ones(1, 3, 2)
    for bad in (torch.ones(1, 1, dtype=torch.bool), [[True, True, True]]):
        with raises("visible must be a bool tensor of shape (1, 3)"):
            collision_aversion(v, v, K, bad)


# --------------------------------------------------------------------------------------------------
# devices: the meta device stands in for an accelerator (shapes and devices, no data)


def test_pairwise_energy_stays_on_the_inputs_device():
    p = torch.zeros(2, 4, 2, device="meta")
    psi = pairwise_energy(p, p, K)
    assert psi.device.type == "meta" and psi.shape == (2, 4, 4)


def test_nearest_obstacle_stays_on_the_lidars_device():
    lidar = torch.zeros(2, 3, 4, device="meta")
    for angles in (None, [0.0, 1.0, 2.0, 3.0], torch.arange(4.0)):
        offsets, visible = nearest_obstacle(lidar, 0.2, angles)
        assert offsets.device.type == "meta" and offsets.shape == (2, 3, 2)
        assert visible.device.type == "meta" and visible.shape == (2, 3)


def test_the_compiled_terms_name_a_target_of_the_wrong_shape(energy_path):
    p = torch.zeros(2, 3, 2)
    lidar = torch.full((2, 3, 12), 0.2)
    nb = torch.zeros(2, 3, 3, dtype=torch.bool)
    for name, bad in (("target_position", 0), ("target_velocity", 1)):
        targets = [torch.zeros(2, 2), torch.zeros(2, 2)]
        targets[bad] = torch.zeros(3, 2)  # another number of envs
        inputs = EnergyInputs(p, p, targets[0], targets[1], p, lidar, nb)
        with pytest.raises(ValueError, match=f"^{name} must have shape"):
            local_energy_terms(inputs)


def test_the_unary_energy_keeps_gradients(energy_path):
    """`unary_energy` is the tensor code (the compiled terms have no autograd history)."""
    p = torch.tensor([[[0.3, 0.4], [1.0, 0.0]]], requires_grad=True)
    v = torch.zeros(1, 2, 2)
    inputs = EnergyInputs(p, v, torch.zeros(1, 2), torch.zeros(1, 2), v, torch.full((1, 2, 4), 0.2))
    energy = unary_energy(inputs)
    assert energy.requires_grad
    energy.sum().backward()
    assert p.grad is not None and float(p.grad.abs().sum()) > 0
