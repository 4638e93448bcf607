"""Evaluation metrics of Section 6.2: success rate (Definition 6.1) and flocking order (Definition 6.2).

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

__all__ = ["success_rate", "flocking_order", "neighbour_alignment"]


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
