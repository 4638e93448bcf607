"""Evaluation metrics of Section 6.2: success rate (Definition 6.1) and flocking order (Definition 6.2),
and ours (issue 21): cohesion (the largest connected share of the flock) and the behaviour
diagnostics that show jitter and dispersal (heading change, nearest-neighbour distance, isolation).

Both are batched over environments: inputs carry a leading ``[n_envs]`` dimension and the result is
one value per environment, so a mean and standard deviation over episodes is one ``.mean()`` /
``.std()`` away (Tables 6.1 and 6.2 average 10 trajectories).

>>> import torch
>>> collided = torch.tensor([[False, True, False, False]])      # [n_envs=1, n_agents=4]
>>> success_rate(collided)
tensor([0.7500])
>>> v = torch.tensor([[[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]])  # [E=1, T=1, N=3, 2]
>>> nbrs = torch.tensor([[[[False, True, True], [True, False, False], [True, False, False]]]])
>>> flocking_order(v, nbrs)          # robot 0: (1 + 0)/2, robot 1: 1, robot 2: 0 -> mean 0.5
tensor([0.5000])
"""

from __future__ import annotations

import math
from numbers import Real
from typing import Literal

import torch
from torch import Tensor

from flocking.geometry import distances

__all__ = [
    "behaviour",
    "cohesion",
    "flocking_order",
    "largest_component",
    "neighbour_alignment",
    "success_rate",
]


def success_rate(collided: Tensor) -> Tensor:
    """Φ_s = n_s / |V|, the fraction of robots that never collided in the episode (Definition 6.1).

    Args:
        collided: bool, either per episode ``[n_envs, n_agents]`` (True = the robot collided at
            least once) or per step ``[n_envs, T, n_agents]`` (``info["collisions"]`` stacked over
            time; reduced with "any" over T).

    Returns:
        ``[n_envs]`` float: Φ_s of each environment's episode.
    """
    if not isinstance(collided, Tensor):
        raise TypeError(f"collided must be a torch.Tensor, got {type(collided).__name__}")
    if collided.dtype != torch.bool:
        raise ValueError(f"collided must be a bool tensor, got dtype {collided.dtype}")
    if collided.ndim == 3:
        collided = collided.any(dim=1)
    if collided.ndim != 2 or collided.shape[-1] == 0:
        raise ValueError(
            "collided must have shape [n_envs, n_agents] or [n_envs, T, n_agents] with "
            f"n_agents >= 1, got {tuple(collided.shape)}"
        )
    return (~collided).float().mean(dim=-1)


def flocking_order(
    velocities: Tensor,
    neighbours: Tensor,
    *,
    isolated: Literal["exclude", "zero"] = "exclude",
    eps: float = 1e-8,
) -> Tensor:
    """Φ_order of Definition 6.2 (Vásárhelyi et al. 2018, as used by Zhang et al. 2025)::

        Φ_order = 1/T Σ_t 1/|V| Σ_i 1/|N_i,t| Σ_{j ∈ N_i,t} (v_i,t · v_j,t) / (|v_i,t| |v_j,t|)

    Conventions where the definition divides by zero (the report does not say):

    - a robot with no neighbour at step t (|N_i,t| = 0) has no neighbourhood average. With
      ``isolated="exclude"`` (default) it is left out, and 1/|V| becomes 1/(number of robots with
      a neighbour); a step at which no robot has a neighbour is left out of the time average; an
      episode with no neighbourhood at all gives NaN. With ``isolated="zero"`` such a robot counts
      as 0 and the factors stay 1/|V| and 1/T.
    - a robot at (numerically) zero speed, |v| <= eps, has no heading: every cosine it takes part
      in counts as 0 (neither aligned nor opposed) while it still counts in |N_i,t|. At the start
      of an episode all robots are at rest, so the first step's order is 0.

    Args:
        velocities: ``[n_envs, T, n_agents, 2]`` (or ``[n_envs, n_agents, 2]`` for one step).
        neighbours: bool adjacency ``[n_envs, T, n_agents, n_agents]`` (or ``[n_envs, N, N]``);
            row i marks N_i,t, e.g. ``info["neighbours"]`` stacked over time. The diagonal is
            ignored (a robot is not its own neighbour).

        eps: speeds at or below this count as "no heading"; a finite number >= 0.

    Returns:
        ``[n_envs]`` float.

    Raises TypeError for inputs that are not tensors, ValueError for NaN or infinite velocities
    and for an eps that is NaN, infinite or negative.
    """
    for name, x in (("velocities", velocities), ("neighbours", neighbours)):
        if not isinstance(x, Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if not (
        isinstance(eps, Real) and not isinstance(eps, bool) and math.isfinite(eps) and eps >= 0
    ):
        raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
    if velocities.ndim == 3:
        velocities = velocities.unsqueeze(1)
    if neighbours.ndim == 3:
        neighbours = neighbours.unsqueeze(1)
    if velocities.ndim != 4 or velocities.shape[-1] != 2:
        raise ValueError(
            f"velocities must have shape [n_envs, T, n_agents, 2], got {tuple(velocities.shape)}"
        )
    E, T, N, _ = velocities.shape
    if neighbours.shape != (E, T, N, N) or neighbours.dtype != torch.bool:
        raise ValueError(
            f"neighbours must be a bool tensor of shape {(E, T, N, N)}, got "
            f"{tuple(neighbours.shape)} {neighbours.dtype}"
        )
    if isolated not in ("exclude", "zero"):
        raise ValueError(f"isolated must be 'exclude' or 'zero', got {isolated!r}")
    if not bool(torch.isfinite(velocities).all()):
        raise ValueError("velocities contain NaN or infinite values")
    per_robot, has = neighbour_alignment(velocities.float(), neighbours, eps=eps)  # [E, T, N]
    if isolated == "zero":
        return per_robot.mean(dim=(-1, -2))
    n_has = has.sum(-1)  # robots with a neighbour, [E, T]
    per_step = (per_robot * has).sum(-1) / n_has.clamp_min(1)
    valid = n_has > 0
    n_steps = valid.sum(-1)
    out = (per_step * valid).sum(-1) / n_steps.clamp_min(1)
    return torch.where(n_steps > 0, out, torch.full_like(out, float("nan")))


def neighbour_alignment(
    velocities: Tensor, neighbours: Tensor, eps: float = 1e-8
) -> tuple[Tensor, Tensor]:
    """Each robot's mean heading agreement with its neighbours, the inner average of Def. 6.2::

        c_i = 1/|N_i| Σ_{j ∈ N_i} (v_i · v_j) / (|v_i| |v_j|)

    with a cosine of 0 where a robot is at rest (|v| <= eps). Shapes ``[..., N, 2]`` and
    ``[..., N, N]`` (bool, the diagonal ignored); returns ``(c [..., N], has [..., N])`` where
    ``has`` marks robots with at least one neighbour (c = 0 for the others). `flocking_order`
    averages it; ``flocking.rewards.GibbsReward``'s alignment energy is built on it.
    """
    speed = torch.linalg.vector_norm(velocities, dim=-1, keepdim=True)
    unit = torch.where(speed > eps, velocities / speed.clamp_min(eps), torch.zeros_like(velocities))
    cos = unit @ unit.transpose(-1, -2)
    N = velocities.shape[-2]
    mask = neighbours & ~torch.eye(N, dtype=torch.bool, device=velocities.device)
    count = mask.sum(-1)
    return (cos * mask).sum(-1) / count.clamp_min(1).to(cos.dtype), count > 0


def largest_component(neighbours: Tensor) -> Tensor:
    """The size of the largest connected component of each interaction graph, ``[...]`` (long).

    ``neighbours`` is a bool adjacency ``[..., N, N]`` (symmetric; the diagonal is ignored).
    Components by min-label propagation: every robot starts with its own index as label and takes
    the smallest label among itself and its neighbours until nothing changes (at most N − 1
    rounds, all graphs at once); a component is a set of robots with the same label.

    >>> a = torch.zeros(1, 5, 5, dtype=torch.bool)
    >>> for i, j in ((0, 1), (1, 2), (3, 4)):
    ...     a[0, i, j] = a[0, j, i] = True
    >>> largest_component(a)              # {0, 1, 2} and {3, 4}
    tensor([3])
    """
    if not isinstance(neighbours, Tensor) or neighbours.dtype != torch.bool:
        raise ValueError("neighbours must be a bool tensor [..., N, N]")
    if neighbours.ndim < 2 or neighbours.shape[-1] != neighbours.shape[-2]:
        raise ValueError(f"neighbours must have shape [..., N, N], got {tuple(neighbours.shape)}")
    N = neighbours.shape[-1]
    lead = neighbours.shape[:-2]
    adj = neighbours.reshape(-1, N, N)
    adj = adj | adj.transpose(-1, -2) | torch.eye(N, dtype=torch.bool, device=adj.device)
    labels = torch.arange(N, device=adj.device).expand(adj.shape[0], N)
    big = torch.full((), N, device=adj.device)
    for _ in range(max(N - 1, 0)):
        new = torch.where(adj, labels.unsqueeze(-2), big).amin(-1)  # min over j ∈ N_i ∪ {i}
        if torch.equal(new, labels):
            break
        labels = new
    sizes = torch.zeros(adj.shape[0], N, dtype=torch.long, device=adj.device)
    sizes.scatter_add_(1, labels, torch.ones_like(labels))
    return sizes.amax(-1).reshape(lead)


def cohesion(neighbours: Tensor) -> Tensor:
    """Cohesion: the fraction of robots in the largest connected component of the interaction
    graph (edges j ∈ N_i,t, radius ``interaction_range``), averaged over the second half of the
    episode (t > T/2, as the tracking distance), ``[n_envs]``::

        Φ_coh = 1/|T_2| Σ_{t ∈ T_2} max_C |C_t| / |V|,    T_2 = {t : t > T/2}

    It is 1 for a flock that holds together and 1/|V| for robots that have all drifted apart:
    unlike Φ_order, which averages only over robots that have neighbours, it sees dispersal.

    Args:
        neighbours: bool ``[n_envs, T, N, N]`` (``info["neighbours"]`` stacked over time).

    >>> a = torch.zeros(1, 2, 4, 4, dtype=torch.bool)
    >>> a[0, 1, 0, 1] = a[0, 1, 1, 0] = True       # t = 1 (the second half): a pair and two alone
    >>> cohesion(a)
    tensor([0.5000])
    """
    if not isinstance(neighbours, Tensor) or neighbours.ndim != 4:
        raise ValueError("neighbours must be a bool tensor [n_envs, T, N, N]")
    N, T = neighbours.shape[-1], neighbours.shape[1]
    if N == 0 or T == 0:
        raise ValueError(f"cohesion needs N >= 1 robots and T >= 1 steps, got {N} and {T}")
    late = neighbours[:, T // 2 :]
    return (largest_component(late).float() / N).mean(-1)


def behaviour(positions: Tensor, velocities: Tensor, neighbours: Tensor) -> dict[str, Tensor]:
    """Diagnostics of how a flock moves, each ``[n_envs]`` (issue 21: jitter and dispersal):

    - ``heading_change``: the mean angle, in degrees, between a robot's velocity at t − 1 and at
      t, over robots and steps where both speeds exceed 1e-3 m/s (jitter; Reynolds: about 2°);
    - ``nearest``: the mean distance to the nearest other robot, m (over robots and steps);
    - ``isolated``: the share of robot-steps with no neighbour within ``interaction_range``.

    Args:
        positions, velocities: ``[n_envs, T, N, 2]``; neighbours: bool ``[n_envs, T, N, N]``.

    >>> v = torch.tensor([[[[1.0, 0.0]], [[0.0, 1.0]], [[0.0, 1.0]]]])    # E=1, T=3, N=1
    >>> b = behaviour(torch.zeros(1, 3, 1, 2), v, torch.zeros(1, 3, 1, 1, dtype=torch.bool))
    >>> float(b["heading_change"]), float(b["isolated"])                 # (90 + 0) / 2
    (45.0, 1.0)
    """
    if positions.ndim != 4 or velocities.shape != positions.shape:
        raise ValueError(
            f"positions and velocities must both be [n_envs, T, N, 2], got "
            f"{tuple(positions.shape)} and {tuple(velocities.shape)}"
        )
    E, T, N, _ = positions.shape
    if neighbours.shape != (E, T, N, N):
        raise ValueError(
            f"neighbours must have shape {(E, T, N, N)}, got {tuple(neighbours.shape)}"
        )
    v0, v1 = velocities[:, :-1], velocities[:, 1:]
    s0, s1 = torch.linalg.vector_norm(v0, dim=-1), torch.linalg.vector_norm(v1, dim=-1)
    moving = (s0 > 1e-3) & (s1 > 1e-3)
    cos = (v0 * v1).sum(-1) / (s0 * s1).clamp_min(1e-12)
    angle = torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0)))
    n_moving = moving.sum(dim=(1, 2))
    heading = torch.where(
        n_moving > 0,
        (angle * moving).sum(dim=(1, 2)) / n_moving.clamp_min(1),
        torch.full((E,), float("nan"), device=positions.device),
    )
    if N > 1:
        d = distances(positions.reshape(E * T, N, 2))
        d = d + torch.diag(torch.full((N,), float("inf"), device=d.device))
        nearest = d.amin(-1).reshape(E, T, N).mean(dim=(1, 2))
    else:
        nearest = torch.full((E,), float("nan"), device=positions.device)
    eye = torch.eye(N, dtype=torch.bool, device=neighbours.device)
    alone = ~(neighbours & ~eye).any(-1)
    return {"heading_change": heading, "nearest": nearest, "isolated": alone.float().mean((1, 2))}
