"""Pairwise geometry of the flock in the report's convention: p_ji = p_j − p_i (§5.2.2, §5.2.3).

Every pairwise tensor in ``flocking`` is indexed ``[e, i, j]`` and describes robot (or obstacle) j
as robot i sees it::

    p_ji = p_j − p_i          relative position, [E, N, M, 2]     `relative(p)`, `offsets(p)`
    v_ji = v_j − v_i          relative velocity, [E, N, M, 2]     `relative(v)`
    d_ij = |p_ji|             distance, [E, N, M]                 `distances(p)`
    N_i  = {j ≠ i : d_ij < d_in}   neighbourhood, bool [E, N, N]  `neighbourhoods(d, d_in)`

so ``p_ji`` points from i towards j (the report's Example 5.1: ``v_ji · p_ji < 0`` means j and i are
closing). The second argument, when given, holds the bodies j (e.g. the obstacles: ``p_oi``);
by default the robots themselves. The environment (N_i, observations), the energies (ψ_d, ψ_v),
the controllers (separation, α-lattice) and the world (neighbours, surface gaps, spawning) all
use these functions; the world's contact solver works on gathered candidate lists instead and
names its offsets there.

>>> import torch
>>> p = torch.tensor([[[0.0, 0.0], [3.0, 4.0]]])      # one env, two robots
>>> relative(p)[0, 0, 1], distances(p)[0, 0, 1]       # robot 1 as robot 0 sees it
(tensor([3., 4.]), tensor(5.))
>>> neighbourhoods(distances(p), 6.0)                 # no robot is its own neighbour
tensor([[[False,  True],
         [ True, False]]])
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["distances", "near_mask", "neighbourhoods", "offsets", "relative"]


def relative(x: Tensor, y: Tensor | None = None) -> Tensor:
    """x_ji = y_j − x_i: ``[E, N, D]``, ``[E, M, D]`` → ``[E, N, M, D]`` (``y`` defaults to ``x``)."""
    y = x if y is None else y
    return y.unsqueeze(1) - x.unsqueeze(2)


def distances(p: Tensor, q: Tensor | None = None) -> Tensor:
    """d_ij = |q_j − p_i|: ``[E, N, 2]``, ``[E, M, 2]`` → ``[E, N, M]`` (``q`` defaults to ``p``).

    Computed coordinate by coordinate (no size-2 reduction: several times faster on CPU), exact.
    """
    q = p if q is None else q
    dx = q[..., 0].unsqueeze(1) - p[..., 0].unsqueeze(2)
    dy = q[..., 1].unsqueeze(1) - p[..., 1].unsqueeze(2)
    return torch.sqrt(dx * dx + dy * dy)


def offsets(p: Tensor, q: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """``(p_ji, |p_ji|)`` with p_ji = q_j − p_i: ``[E, N, M, 2]`` and ``[E, N, M]``."""
    d = relative(p, q)
    return d, torch.sqrt((d * d).sum(-1))


def neighbourhoods(distances: Tensor, interaction_range: float) -> Tensor:
    """N_i = {j ≠ i : d_ij < d_in} as a bool adjacency ``[E, N, N]`` (report §5.2.1).

    Row i holds robot i's neighbours; the ordered-pair edge set E = {(i, j) : j ∈ N_i} of §5.2.2
    is ``adjacency.nonzero()``. The relation is symmetric.
    """
    n = distances.shape[-1]
    eye = torch.eye(n, dtype=torch.bool, device=distances.device)
    return (distances < interaction_range) & ~eye


def near_mask(a: Tensor, b: Tensor, reach: Tensor | float) -> Tensor:
    """A superset of ``|b_j − a_i| < reach`` as bool ``[E, N, M]``, for pruning only.

    Uses |a|² + |b|² − 2 a·b (one batched matrix product, about twice as fast as differences on
    CPU). Its float32 rounding error is about 1e-5 m² for coordinates within the arena, so 1e-4 is
    added to reach²: a pair in reach is never missed; callers recompute kept pairs exactly.
    """
    aa = (a * a).sum(-1, keepdim=True)
    bb = (b * b).sum(-1).unsqueeze(1)
    d2 = torch.baddbmm(aa + bb, a, b.transpose(1, 2), alpha=-2.0)
    return d2 < reach * reach + 1e-4
