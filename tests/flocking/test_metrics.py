"""flocking.metrics against loops that follow Definitions 6.1 and 6.2 symbol by symbol."""

from __future__ import annotations

import math

import pytest
import torch

from flocking.metrics import (
    behaviour,
    cohesion,
    flocking_order,
    largest_component,
    success_rate,
)


def order_loop(v, nbrs, isolated="exclude"):
    E, T, N, _ = v.shape
    out = []
    for e in range(E):
        steps = []
        for t in range(T):
            robots = []
            for i in range(N):
                js = [j for j in range(N) if j != i and bool(nbrs[e, t, i, j])]
                if not js:
                    if isolated == "zero":
                        robots.append(0.0)
                    continue
                acc = 0.0
                for j in js:
                    ni, nj = float(v[e, t, i].norm()), float(v[e, t, j].norm())
                    if ni > 1e-8 and nj > 1e-8:
                        acc += float(v[e, t, i] @ v[e, t, j]) / (ni * nj)
                robots.append(acc / len(js))
            if robots:
                steps.append(
                    sum(robots) / len(robots) if isolated == "exclude" else sum(robots) / N
                )
            elif isolated == "zero":
                steps.append(0.0)
        out.append(sum(steps) / len(steps) if steps else math.nan)
    return torch.tensor(out)


@pytest.mark.parametrize("isolated", ["exclude", "zero"])
def test_flocking_order_matches_loop(isolated):
    g = torch.Generator().manual_seed(0)
    E, T, N = 3, 7, 6
    v = torch.randn(E, T, N, 2, generator=g)
    v[0, 2, 1] = 0.0  # a robot at rest
    nbrs = torch.rand(E, T, N, N, generator=g) < 0.35
    nbrs = nbrs | nbrs.transpose(-1, -2)
    nbrs[1, 3] = False  # a step with no neighbourhood at all
    nbrs[2, :, 4] = False  # a robot that never has a neighbour (row only: asymmetric is allowed)
    got = flocking_order(v, nbrs, isolated=isolated)
    assert torch.allclose(got, order_loop(v, nbrs, isolated), atol=1e-6)


def test_flocking_order_extremes():
    N = 5
    nbrs = ~torch.eye(N, dtype=torch.bool).expand(1, 4, N, N)
    aligned = torch.tensor([1.0, 2.0]).expand(1, 4, N, 2)
    assert torch.allclose(flocking_order(aligned, nbrs), torch.ones(1))
    opposed = torch.tensor([[[[1.0, 0.0], [-1.0, 0.0]]]])
    pair = torch.tensor([[[[False, True], [True, False]]]])
    assert torch.allclose(flocking_order(opposed, pair), -torch.ones(1))
    lonely = torch.zeros(1, 2, 2, 2, dtype=torch.bool)
    assert torch.isnan(flocking_order(torch.ones(1, 2, 2, 2), lonely)).all()
    assert torch.equal(
        flocking_order(torch.ones(1, 2, 2, 2), lonely, isolated="zero"), torch.zeros(1)
    )


def test_flocking_order_validates():
    with pytest.raises(ValueError, match="neighbours"):
        flocking_order(torch.zeros(1, 2, 3, 2), torch.zeros(1, 2, 3, 3))  # not bool
    with pytest.raises(ValueError, match="velocities"):
        flocking_order(torch.zeros(1, 2, 3), torch.zeros(1, 2, 3, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="isolated"):
        flocking_order(torch.zeros(1, 3, 2), torch.zeros(1, 3, 3, dtype=torch.bool), isolated="x")


def test_success_rate_matches_loop_and_reduces_time():
    g = torch.Generator().manual_seed(1)
    per_step = torch.rand(4, 50, 10, generator=g) < 0.01
    ever = per_step.any(1)
    expected = torch.tensor([sum(not bool(ever[e, i]) for i in range(10)) / 10 for e in range(4)])
    assert torch.allclose(success_rate(per_step), expected)
    assert torch.allclose(success_rate(ever), expected)
    assert torch.equal(success_rate(torch.zeros(2, 5, dtype=torch.bool)), torch.ones(2))
    with pytest.raises(ValueError, match="bool"):
        success_rate(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="shape"):
        success_rate(torch.zeros(5, dtype=torch.bool))


@pytest.mark.parametrize(
    "change, error, match",
    [
        ({"velocities": torch.full((1, 3, 2), float("nan"))}, ValueError, "velocities contain NaN"),
        ({"velocities": torch.full((1, 3, 2), float("inf"))}, ValueError, "velocities contain NaN"),
        ({"eps": float("nan")}, ValueError, "eps must be a finite number >= 0"),
        ({"eps": -1.0}, ValueError, "eps must be a finite number >= 0, got -1.0"),
        (
            {"velocities": torch.ones(1, 3, 2).numpy()},
            TypeError,
            "velocities must be a torch.Tensor",
        ),
        (
            {"neighbours": [[[False] * 3] * 3]},
            TypeError,
            "neighbours must be a torch.Tensor, got list",
        ),
    ],
)
def test_flocking_order_refuses_silent_wrong_numbers(change, error, match):
    """NaN velocities and a NaN eps used to give order 0, a negative eps -0.25 (a cosine of a
    zero vector counted as a heading)."""
    args = {
        "velocities": torch.tensor([[[1.0, 0.0], [0.0, 0.0], [-1.0, 0.1]]]),
        "neighbours": ~torch.eye(3, dtype=torch.bool).unsqueeze(0),
    }
    args.update(change)
    with pytest.raises(error, match=match):
        flocking_order(args.pop("velocities"), args.pop("neighbours"), **args)


def test_flocking_order_accepts_eps_zero_and_success_rate_refuses_numpy():
    v = torch.tensor([[[1.0, 0.0], [1.0, 0.0]]])
    assert float(flocking_order(v, ~torch.eye(2, dtype=torch.bool).unsqueeze(0), eps=0)) == 1.0
    with pytest.raises(TypeError, match="collided must be a torch.Tensor, got ndarray"):
        success_rate(torch.zeros(2, 3, dtype=torch.bool).numpy())


# ---------------------------------------------------------------- issue 21: cohesion, behaviour
def _largest_component_bfs(adj) -> int:
    """The oracle: breadth-first search from every unvisited robot, one graph."""
    n = len(adj)
    seen, best = set(), 0
    for start in range(n):
        if start in seen:
            continue
        queue, size = [start], 0
        seen.add(start)
        while queue:
            i = queue.pop()
            size += 1
            for j in range(n):
                if j != i and (adj[i][j] or adj[j][i]) and j not in seen:
                    seen.add(j)
                    queue.append(j)
        best = max(best, size)
    return best


@pytest.mark.parametrize("n", [1, 2, 7, 30])
def test_largest_component_matches_breadth_first_search(n):
    g = torch.Generator().manual_seed(n)
    for density in (0.02, 0.1, 0.3):
        a = torch.rand(40, n, n, generator=g) < density
        a = a | a.transpose(-1, -2)
        got = largest_component(a)
        want = [_largest_component_bfs(a[k].tolist()) for k in range(40)]
        assert got.tolist() == want
    # a path visited from its far end needs N - 1 rounds of propagation
    path = torch.zeros(1, n, n, dtype=torch.bool)
    for i in range(n - 1):
        path[0, i, i + 1] = path[0, i + 1, i] = True
    assert largest_component(path.flip(-1).flip(-2)).item() == n


def test_cohesion_averages_the_largest_share_over_the_second_half():
    g = torch.Generator().manual_seed(3)
    a = torch.rand(3, 9, 6, 6, generator=g) < 0.2
    a = a | a.transpose(-1, -2)
    got = cohesion(a)
    for e in range(3):
        shares = [_largest_component_bfs(a[e, t].tolist()) / 6 for t in range(4, 9)]
        assert got[e].item() == pytest.approx(sum(shares) / len(shares), rel=1e-6)
    with pytest.raises(ValueError, match="n_envs, T, N, N"):
        cohesion(a[0])


def test_behaviour_matches_a_loop():
    g = torch.Generator().manual_seed(5)
    E, T, N = 2, 6, 4
    p = torch.randn(E, T, N, 2, generator=g, dtype=torch.float64)
    v = torch.randn(E, T, N, 2, generator=g, dtype=torch.float64)
    v[0, 2, 1] = 0.0  # at rest: no heading at t = 2, left out of both angles it takes part in
    nb = torch.rand(E, T, N, N, generator=g) < 0.3
    got = behaviour(p, v, nb)
    for e in range(E):
        angles, nearest, alone = [], [], 0
        for t in range(T):
            for i in range(N):
                d = [
                    math.dist(p[e, t, i].tolist(), p[e, t, j].tolist()) for j in range(N) if j != i
                ]
                nearest.append(min(d))
                alone += not any(nb[e, t, i, j] for j in range(N) if j != i)
                if t == 0:
                    continue
                a, b = v[e, t - 1, i].tolist(), v[e, t, i].tolist()
                na, nb_ = math.hypot(*a), math.hypot(*b)
                if na > 1e-3 and nb_ > 1e-3:
                    c = (a[0] * b[0] + a[1] * b[1]) / (na * nb_)
                    angles.append(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
        assert got["heading_change"][e].item() == pytest.approx(sum(angles) / len(angles))
        assert got["nearest"][e].item() == pytest.approx(sum(nearest) / len(nearest))
        assert got["isolated"][e].item() == pytest.approx(alone / (T * N))
