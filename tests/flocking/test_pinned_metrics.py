"""flocking.metrics against loop oracles of Definitions 6.1 and 6.2 (issue 15)."""

import math
import re

import pytest
import torch

from flocking.metrics import flocking_order, neighbour_alignment, success_rate


def oracle_order(v, nb, eps):
    """Definition 6.2 with the module's conventions, by loops ("exclude" isolated robots)."""
    E, T, N, _ = v.shape
    out = []
    for e in range(E):
        steps = []
        for t in range(T):
            robots = []
            for i in range(N):
                js = [j for j in range(N) if j != i and nb[e, t, i, j]]
                if not js:
                    continue
                total = 0.0
                for j in js:
                    vi, vj = v[e, t, i].tolist(), v[e, t, j].tolist()
                    si, sj = math.hypot(*vi), math.hypot(*vj)
                    if si > eps and sj > eps:
                        total += (vi[0] * vj[0] + vi[1] * vj[1]) / (si * sj)
                robots.append(total / len(js))
            if robots:
                steps.append(sum(robots) / len(robots))
        out.append(sum(steps) / len(steps) if steps else math.nan)
    return out


def test_flocking_order_matches_the_oracle():
    g = torch.Generator().manual_seed(0)
    v = torch.randn(2, 3, 4, 2, generator=g)
    v[0, 1, 2] = torch.tensor([0.5, 0.0])  # speed exactly eps below: no heading
    v[1, 0, 1] = torch.tensor([0.3, 0.0])
    nb = torch.rand(2, 3, 4, 4, generator=g) < 0.4  # asymmetric: some robots alone
    nb[0, 2] = False
    nb[0, 2, 1, 3] = True  # one robot with a neighbour at that step
    nb[1, 1] = False  # a step with no neighbourhood at all
    nb[0, 1] = True  # everyone sees the robot at speed eps
    for eps in (1e-8, 0.5):
        kwargs = {} if eps == 1e-8 else {"eps": eps}
        got = flocking_order(v, nb, **kwargs)
        want = oracle_order(v, nb, eps)
        torch.testing.assert_close(got, torch.tensor(want), rtol=1e-5, atol=1e-6)
    nobody = flocking_order(v, torch.zeros(2, 3, 4, 4, dtype=torch.bool))
    assert torch.isnan(nobody).all()
    with pytest.raises(ValueError, match="^velocities contain NaN or infinite values$"):
        flocking_order(torch.full((1, 2, 2), math.inf), torch.ones(1, 2, 2, dtype=torch.bool))


def test_neighbour_alignment_of_one_step_and_its_default_eps():
    v = torch.tensor([[[1.0, 0.0], [0.5, 0.0], [0.0, 0.5]]])  # [E = 1, N = 3, 2], slow robots
    nb = torch.ones(1, 3, 3, dtype=torch.bool)
    c, has = neighbour_alignment(v, nb)  # eps 1e-8: all three have headings
    torch.testing.assert_close(c, torch.tensor([[0.5, 0.5, 0.0]]))
    assert has.all()


def test_success_rate_shapes_and_message():
    assert success_rate(torch.zeros((0, 3), dtype=torch.bool)).shape == (0,)
    torch.testing.assert_close(
        success_rate(torch.tensor([[True], [False]])), torch.tensor([0.0, 1.0])
    )
    message = (
        "collided must have shape [n_envs, n_agents] or [n_envs, T, n_agents] with n_agents >= 1, "
        "got (2, 0)"
    )
    with pytest.raises(ValueError, match="^" + re.escape(message) + "$"):
        success_rate(torch.zeros((2, 0), dtype=torch.bool))
