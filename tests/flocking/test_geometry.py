"""flocking.geometry against loops: the one convention p_ji = p_j − p_i, distances, N_i."""

from __future__ import annotations

import math

import torch

from flocking.geometry import distances, near_mask, neighbourhoods, offsets, relative


def test_relative_and_offsets_are_p_j_minus_p_i():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(2, 4, 2, generator=g, dtype=torch.float64)
    o = torch.rand(2, 3, 2, generator=g, dtype=torch.float64)
    rel, dist = offsets(p, o)
    for e in range(2):
        for i in range(4):
            for k in range(3):
                want = o[e, k] - p[e, i]  # obstacle k as robot i sees it
                assert torch.equal(rel[e, i, k], want)
                assert math.isclose(float(dist[e, i, k]), math.hypot(*want.tolist()), rel_tol=1e-12)
                assert math.isclose(float(distances(p, o)[e, i, k]), float(dist[e, i, k]))
            for j in range(4):
                assert torch.equal(relative(p)[e, i, j], p[e, j] - p[e, i])


def test_neighbourhoods_match_a_loop_and_exclude_self():
    g = torch.Generator().manual_seed(1)
    p = torch.rand(3, 6, 2, generator=g) * 2
    nb = neighbourhoods(distances(p), 0.8)
    for e in range(3):
        for i in range(6):
            for j in range(6):
                want = i != j and float(torch.dist(p[e, i], p[e, j])) < 0.8
                assert bool(nb[e, i, j]) == want
    # coincident robots are neighbours of each other, never of themselves
    same = torch.zeros(1, 2, 2)
    assert torch.equal(neighbourhoods(distances(same), 1.0), ~torch.eye(2, dtype=torch.bool)[None])


def test_near_mask_never_misses_a_pair_in_reach():
    g = torch.Generator().manual_seed(2)
    a = torch.rand(4, 30, 2, generator=g) * 15 - 7.5
    b = torch.rand(4, 20, 2, generator=g) * 15 - 7.5
    exact = distances(a, b) < 0.5
    assert (near_mask(a, b, 0.5) | ~exact).all()
