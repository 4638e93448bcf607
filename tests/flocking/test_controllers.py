"""Tests of flocking.controllers: each batched term against a per-robot, per-pair Python loop written
from the papers' formulas, behaviour on small scenes, and the evaluation runner on tiny settings."""

from __future__ import annotations

import math

import pytest
import torch

from flocking.config import FlockingConfig
from flocking.controllers import (
    OlfatiSaber,
    Reynolds,
    bump,
    sigma_grad,
    sigma_norm,
)
from flocking.evaluation import ControllerActor, Evaluation, evaluate_controllers, format_table
from flocking.evaluation import rollout as evaluation_rollout


def rollout(controller, config, episodes, **kw):
    m = evaluation_rollout(ControllerActor(controller), config, episodes, **kw)
    return m.success, m.order


F64 = torch.float64


def scene(seed: int, n_envs: int = 2, n: int = 6, o: int = 4):
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n_envs, n, 2, generator=g, dtype=F64) * 1.5
    v = torch.randn(n_envs, n, 2, generator=g, dtype=F64) * 0.5
    obstacles = torch.rand(n_envs, o, 2, generator=g, dtype=F64) * 1.5
    pc = torch.randn(n_envs, 2, generator=g, dtype=F64)
    vc = torch.randn(n_envs, 2, generator=g, dtype=F64) * 0.1
    return p, v, obstacles, pc, vc


# --------------------------------------------------------------------------------------------------
# scalar oracles (Olfati-Saber 2006, eqs. 8-10, 16, 23, 53-57)


def o_sn(z, eps):
    return (math.sqrt(1 + eps * (z[0] ** 2 + z[1] ** 2)) - 1) / eps


def o_bump(z, h):
    if z < h:
        return 1.0
    if z <= 1:
        return 0.5 * (1 + math.cos(math.pi * (z - h) / (1 - h)))
    return 0.0


def o_s1(z):
    return z / math.sqrt(1 + z * z)


def o_grad(z, eps):
    s = math.sqrt(1 + eps * (z[0] ** 2 + z[1] ** 2))
    return (z[0] / s, z[1] / s)


def oracle_olfati(c: OlfatiSaber, p, v, obstacles, pc, vc):
    """u^alpha, u^beta, u^gamma per robot, one pair / obstacle at a time, in the law's units."""
    u = c.unit
    sn = lambda x: (math.sqrt(1 + c.eps * x * x) - 1) / c.eps  # noqa: E731
    r_a, d_a, d_b = sn(c.r / u), sn(c.d / u), sn(c.d_beta / u)
    cc = abs(c.a - c.b) / math.sqrt(4 * c.a * c.b)
    out = {"alpha": [], "beta": [], "gamma": []}
    for e in range(len(p)):
        rows = {k: [] for k in out}
        for i in range(len(p[e])):
            qi = (p[e][i][0] / u, p[e][i][1] / u)
            vi = (v[e][i][0] / u, v[e][i][1] / u)
            ax = ay = 0.0
            for j in range(len(p[e])):
                qj = (p[e][j][0] / u, p[e][j][1] / u)
                vj = (v[e][j][0] / u, v[e][j][1] / u)
                z = (qj[0] - qi[0], qj[1] - qi[1])
                if j == i or math.hypot(*z) >= c.r / u:
                    continue
                s = o_sn(z, c.eps)
                phi = 0.5 * ((c.a + c.b) * o_s1(s - d_a + cc) + (c.a - c.b))
                rho = o_bump(s / r_a, c.h_alpha)
                n_ij = o_grad(z, c.eps)
                ax += c.c1_alpha * rho * phi * n_ij[0] + c.c2_alpha * rho * (vj[0] - vi[0])
                ay += c.c1_alpha * rho * phi * n_ij[1] + c.c2_alpha * rho * (vj[1] - vi[1])
            rows["alpha"].append([u * ax, u * ay])
            bx = by = 0.0
            for k in range(len(obstacles[e])):
                y = (obstacles[e][k][0] / u, obstacles[e][k][1] / u)
                dist = math.hypot(qi[0] - y[0], qi[1] - y[1])
                mu = min(1.0, c.obstacle_radius / u / dist)
                a = ((qi[0] - y[0]) / dist, (qi[1] - y[1]) / dist)
                qh = (mu * qi[0] + (1 - mu) * y[0], mu * qi[1] + (1 - mu) * y[1])
                dot = vi[0] * a[0] + vi[1] * a[1]
                ph = (mu * (vi[0] - dot * a[0]), mu * (vi[1] - dot * a[1]))
                off = (qh[0] - qi[0], qh[1] - qi[1])
                if math.hypot(*off) >= c.r_beta / u:
                    continue
                s = o_sn(off, c.eps)
                rho = o_bump(s / d_b, c.h_beta)
                phi_b = rho * (o_s1(s - d_b) - 1)
                n_ik = o_grad(off, c.eps)
                bx += c.c1_beta * phi_b * n_ik[0] + c.c2_beta * rho * (ph[0] - vi[0])
                by += c.c1_beta * phi_b * n_ik[1] + c.c2_beta * rho * (ph[1] - vi[1])
            rows["beta"].append([u * bx, u * by])
            ex, ey = qi[0] - pc[e][0] / u, qi[1] - pc[e][1] / u
            norm = math.sqrt(1 + ex * ex + ey * ey)
            gx = -c.c1_gamma * ex / norm - c.c2_gamma * (vi[0] - vc[e][0] / u)
            gy = -c.c1_gamma * ey / norm - c.c2_gamma * (vi[1] - vc[e][1] / u)
            rows["gamma"].append([u * gx, u * gy])
        for key in out:
            out[key].append(rows[key])
    return {k: torch.tensor(val, dtype=F64) for k, val in out.items()}


def oracle_reynolds(c: Reynolds, p, v, obstacles, pc, vc):
    out = {k: [] for k in ("separation", "alignment", "cohesion", "seeking", "avoidance")}
    for e in range(len(p)):
        rows = {k: [] for k in out}
        for i in range(len(p[e])):
            sep = [0.0, 0.0]
            mv, mp, count = [0.0, 0.0], [0.0, 0.0], 0
            for j in range(len(p[e])):
                dx, dy = p[e][j][0] - p[e][i][0], p[e][j][1] - p[e][i][1]
                d = math.hypot(dx, dy)
                if j == i or d >= c.radius:
                    continue
                count += 1
                mv = [mv[0] + v[e][j][0], mv[1] + v[e][j][1]]
                mp = [mp[0] + dx, mp[1] + dy]
                if d < c.d_sep:
                    push = 1 / d - 1 / c.d_sep
                    sep = [sep[0] - dx / d * push, sep[1] - dy / d * push]
            if count:
                ali = [mv[0] / count - v[e][i][0], mv[1] / count - v[e][i][1]]
                coh = [mp[0] / count, mp[1] / count]
            else:
                ali = coh = [0.0, 0.0]
            tx, ty = pc[e][0] - p[e][i][0], pc[e][1] - p[e][i][1]
            scale = c.cruise_speed / max(math.hypot(tx, ty), c.cruise_speed * c.tau)
            seek = [scale * tx + vc[e][0] - v[e][i][0], scale * ty + vc[e][1] - v[e][i][1]]
            av = [0.0, 0.0]
            for k in range(len(obstacles[e])):
                dx, dy = obstacles[e][k][0] - p[e][i][0], obstacles[e][k][1] - p[e][i][1]
                d = math.hypot(dx, dy)
                gap = max(d - c.agent_radius - c.obstacle_radius, 1e-3)
                if gap < c.obstacle_range:
                    f = 1 / gap - 1 / c.obstacle_range
                    av = [av[0] - dx / d * f, av[1] - dy / d * f]
            for key, val in zip(out, (sep, ali, coh, seek, av), strict=True):
                rows[key].append(val)
        for key in out:
            out[key].append(rows[key])
    return {k: torch.tensor(val, dtype=F64) for k, val in out.items()}


# --------------------------------------------------------------------------------------------------
# the batched terms against the oracles


def test_sigma_norm_bump_and_gradient_match_their_formulas():
    z = torch.tensor([[0.0, 0.0], [3.0, 4.0], [-1.0, 0.5], [0.01, -0.02]], dtype=F64)
    for eps in (0.1, 1.0):
        assert sigma_norm(z, eps).tolist() == pytest.approx([o_sn(x, eps) for x in z.tolist()])
        grads = sigma_grad(z, eps).tolist()
        assert grads == [pytest.approx(o_grad(x, eps)) for x in z.tolist()]
        # sigma_grad is the gradient of the sigma-norm (finite differences)
        x = torch.tensor([0.7, -0.3], dtype=F64, requires_grad=True)
        sigma_norm(x, eps).backward()
        torch.testing.assert_close(x.grad, sigma_grad(x.detach(), eps))
    s = torch.linspace(-0.5, 1.5, 201, dtype=F64)
    for h in (0.2, 0.9):
        assert bump(s, h).tolist() == pytest.approx([o_bump(x, h) for x in s.tolist()])


@pytest.mark.parametrize("seed", [0, 1])
def test_olfati_saber_terms_match_the_oracle(seed):
    c = OlfatiSaber()
    p, v, obstacles, pc, vc = scene(seed)
    want = oracle_olfati(c, p.tolist(), v.tolist(), obstacles.tolist(), pc.tolist(), vc.tolist())
    got = {
        "alpha": c.alpha(p, v),
        "beta": c.beta(p, v, obstacles),
        "gamma": c.gamma(p, v, pc, vc),
    }
    for key in want:
        assert want[key].abs().max() > 0, key  # the scene exercises every term
        torch.testing.assert_close(got[key], want[key], rtol=1e-9, atol=1e-12, msg=key)
    total = got["alpha"] + got["beta"] + got["gamma"] + c.drag_compensation * v
    torch.testing.assert_close(c(p, v, obstacles, pc, vc), total.clamp(-3, 3))


@pytest.mark.parametrize("seed", [0, 1])
def test_reynolds_rules_match_the_oracle(seed):
    c = Reynolds()
    p, v, obstacles, pc, vc = scene(seed, n=7)
    want = oracle_reynolds(c, p.tolist(), v.tolist(), obstacles.tolist(), pc.tolist(), vc.tolist())
    got = c.rules(p, v, obstacles, pc, vc)
    for key in want:
        assert want[key].abs().max() > 0, key
        torch.testing.assert_close(got[key], want[key], rtol=1e-9, atol=1e-12, msg=key)


# --------------------------------------------------------------------------------------------------
# behaviour


def pair(distance: float) -> tuple[torch.Tensor, torch.Tensor]:
    p = torch.tensor([[[0.0, 0.0], [distance, 0.0]]], dtype=F64)
    return p, torch.zeros_like(p)


def test_olfati_saber_spacing_and_obstacle_repulsion():
    c = OlfatiSaber()
    for distance, sign in (
        (0.3, -1),
        (0.66, 1),
        (1.0, 0),
    ):  # closer than d, between d and r, beyond r
        p, v = pair(distance)
        ax = c.alpha(p, v)[0, 0, 0].item()  # robot 0's push along +x, towards robot 1
        assert (ax > 0) - (ax < 0) == sign, distance
    # a robot heading at an obstacle 0.1 m from its surface is pushed back and slowed
    p = torch.tensor([[[0.0, 0.0]]], dtype=F64)
    v = torch.tensor([[[1.0, 0.0]]], dtype=F64)
    obstacle = torch.tensor([[[0.2 + c.obstacle_radius, 0.0]]], dtype=F64)
    assert c.beta(p, v, obstacle)[0, 0, 0].item() < -1.0
    far = torch.tensor([[[5.0, 0.0]]], dtype=F64)
    assert c.beta(p, v, far).abs().max().item() == 0.0
    assert OlfatiSaber(obstacles=False)(p, v, obstacle, p[:, 0], v[:, 0])[0, 0, 0].item() > 0


def test_reynolds_separation_and_avoidance():
    c = Reynolds()
    p, v = pair(0.2)
    rules = c.rules(p, v, torch.zeros(1, 0, 2, dtype=F64), p[:, 0], v[:, 0])
    assert rules["separation"][0, 0, 0].item() < 0 < rules["separation"][0, 1, 0].item()
    assert rules["cohesion"][0, 0, 0].item() > 0
    p, v = pair(2.0)  # not neighbours: no separation, alignment or cohesion
    rules = c.rules(p, v, torch.zeros(1, 0, 2, dtype=F64), p[:, 0], v[:, 0])
    for key in ("separation", "alignment", "cohesion", "avoidance"):
        assert rules[key].abs().max().item() == 0.0, key
    robot = torch.zeros(1, 1, 2, dtype=F64)
    obstacle = torch.tensor([[[0.3, 0.0]]], dtype=F64)
    rules = c.rules(robot, robot, obstacle, robot[:, 0], robot[:, 0])
    assert rules["avoidance"][0, 0, 0].item() < 0


@pytest.mark.parametrize("make", [Reynolds, OlfatiSaber])
def test_actions_are_clipped_and_follow_dtype(make):
    c = make()
    p, v, obstacles, pc, vc = scene(3)
    pc = pc + 100.0  # far target: big accelerations
    a = c(p, v, obstacles, pc, vc)
    assert a.dtype == F64 and a.shape == p.shape
    assert a.abs().max().item() <= 3.0
    a32 = c(*(x.float() for x in (p, v, obstacles, pc, vc)))
    assert a32.dtype == torch.float32
    torch.testing.assert_close(a32, a.float(), rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="velocities"):
        c(p, v[:, :2], obstacles, pc, vc)
    with pytest.raises(ValueError, match="target_position"):
        c(p, v, obstacles, pc[:1], vc)
    bound = make.from_config(FlockingConfig(action_bound=1.0))(p, v, obstacles, pc, vc)
    assert bound.abs().max().item() == pytest.approx(1.0)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="d < r"):
        OlfatiSaber(d=1.0, r=0.5)
    with pytest.raises(ValueError, match="radius"):
        Reynolds(radius=0.0)


# --------------------------------------------------------------------------------------------------
# the evaluation runner


def test_evaluate_controllers_on_tiny_settings(capsys):
    results = evaluate_controllers(configurations=((3, 2), (4, 0)), episodes=2, steps=15, seed=1)
    assert [(r.method, r.n_agents, r.n_obstacles) for r in results] == [
        ("Reynolds", 3, 2),
        ("Olfati-Saber", 3, 2),
        ("Reynolds", 4, 0),
        ("Olfati-Saber", 4, 0),
    ]
    for r in results:
        assert 0.0 <= r.success_mean <= 1.0 and r.steps == 15 and r.episodes == 2
        assert -1.0 <= r.order_mean <= 1.0
    printed = capsys.readouterr().out
    assert "flocking order (Table 6.1)" in printed and "success rate (Table 6.2)" in printed
    assert "Olfati-Saber" in printed and "PPO-AA (report)" in printed
    # seeded: the same numbers again
    again = evaluate_controllers(
        configurations=((3, 2),), episodes=2, steps=15, seed=1, verbose=False
    )
    assert again == results[:2]


def test_rollout_avoids_what_pure_pursuit_hits():
    """On a crowded field, Olfati-Saber keeps every robot collision-free where a controller that
    only chases the target at full thrust does not."""
    config = FlockingConfig(n_agents=10, n_obstacles=50)

    def pursuit(positions, velocities, obstacles, target_position, target_velocity):
        to = target_position.unsqueeze(1) - positions
        return 3.0 * to / to.norm(dim=-1, keepdim=True).clamp_min(1e-9)

    chase, _ = rollout(pursuit, config, 4, steps=120, seed=0)
    success, order = rollout(OlfatiSaber.from_config(config), config, 4, steps=120, seed=0)
    assert success.mean().item() == 1.0
    assert chase.mean().item() < 1.0
    assert order.shape == (4,) and not order.isnan().any()
    with pytest.raises(ValueError, match="episodes"):
        rollout(pursuit, config, 0)


def test_format_table_marks_missing_cells():
    r = Evaluation("X", 5, 10, 1, 3, 1.0, 0.0, 0.5, 0.0)
    text = format_table([r])
    assert "1.00 ± 0.00" in text and "0.50 ± 0.00" in text
    assert "0.79 ± 0.05" in text  # the report's simple method at (5, 10)
    assert "X" in format_table([r], with_report=False).splitlines()[2]
