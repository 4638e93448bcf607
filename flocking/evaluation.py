"""One evaluation path for every method of Tables 6.1-6.2: rollout, success rate, flocking order, tracking.

Classical controllers and learned policies are evaluated by the same code on the same episodes:
:func:`rollout` runs one episode in each of ``episodes`` parallel environments of `FlockingEnv`,
seeded with ``seed`` (default `EVALUATION_SEED`, which training never uses: `flocking.train` seeds
its environments below it), and returns per episode

- the success rate Φ_s (Definition 6.1): the fraction of robots that never collided;
- the flocking order Φ_order (Definition 6.2), with the neighbourhood N_i,t of radius
  ``config.interaction_range`` (1 m) for every method;
- the tracking distance: the mean distance |p_i,t − p_c,t| of the robots to the target over the
  second half of the episode (t > T/2). The two report metrics alone can be gamed (standing still
  gives Φ_s = 1, a constant action gives Φ_order ≈ 1), so every table also reports tracking.

An *actor* maps an observation to actions (:class:`Actor`): `ControllerActor` wraps a classical
controller, which reads the true state from ``env.world``; `PolicyActor` wraps a learned policy
(``rl.ppo``'s actor-critic interface), which sees only its observation. The actor says which action
set and observation it needs, and the environment is built with them.

>>> from flocking.controllers import Reynolds
>>> cfg = FlockingConfig(n_agents=4, n_obstacles=3)
>>> m = rollout(ControllerActor(Reynolds.from_config(cfg)), cfg, episodes=2, steps=20)
>>> m.success.shape, m.order.shape, m.tracking.shape
(torch.Size([2]), torch.Size([2]), torch.Size([2]))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Protocol

import torch
from torch import Tensor

from flocking.config import REPORT_CONFIGURATIONS, FlockingConfig
from flocking.controllers import Controller, OlfatiSaber, Reynolds
from flocking.env import FlockingEnv
from flocking.metrics import flocking_order, success_rate

__all__ = [
    "EVALUATION_SEED",
    "REPORT_TABLES",
    "Actor",
    "ControllerActor",
    "EpisodeMetrics",
    "Evaluation",
    "PolicyActor",
    "evaluate",
    "evaluate_controllers",
    "format_table",
    "rollout",
    "tracking_distance",
]

# Evaluation episodes are seeded from here; training seeds its environments below it, so no
# evaluation episode was seen in training (flocking.train refuses seeds that would reach it).
EVALUATION_SEED = 1_000_000

# The report's Tables 6.1 (flocking order) and 6.2 (success rate), mean and std over 10
# trajectories, for (robots, obstacles); None where the report has "-". The report's data, typed in
# from the report; every other row is computed.
REPORT_TABLES: dict[str, dict[tuple[int, int], tuple[tuple[float, float] | None, ...]]] = {
    # name: {(n, o): ((order mean, std) | None, (success mean, std) | None)}
    "PPO-AA (report)": {
        (5, 10): (None, None),
        (5, 20): (None, None),
        (5, 50): (None, None),
        (10, 10): ((0.77, 0.26), (1.00, 0.00)),
        (10, 20): ((0.74, 0.26), (1.00, 0.00)),
        (10, 50): ((0.54, 0.33), (1.00, 0.00)),
        (30, 50): ((0.57, 0.26), (1.00, 0.00)),
    },
    "Simple method (report)": {
        (5, 10): ((0.79, 0.05), (0.80, 0.00)),
        (5, 20): ((0.75, 0.08), (0.80, 0.00)),
        (5, 50): ((0.76, 0.06), (0.80, 0.00)),
        (10, 10): ((0.72, 0.06), (0.90, 0.00)),
        (10, 20): ((0.82, 0.03), (0.90, 0.00)),
        (10, 50): ((0.73, 0.03), (0.90, 0.00)),
        (30, 50): ((0.672, 0.013), (0.97, 0.00)),
    },
}


class Actor(Protocol):
    """What :func:`rollout` drives: ``actor(obs, env) -> (actions, step_kwargs)``.

    ``actions`` / ``observations`` name the `FlockingEnv` interface it needs ("continuous" or
    "discrete"; "vector" or "neighbourhood"); ``reward`` the scheme whose return is reported.
    """

    actions: str
    observations: str
    reward: str

    def __call__(self, obs: Any, env: FlockingEnv) -> tuple[Tensor, dict[str, Any]]: ...


class ControllerActor:
    """A classical controller (state -> accelerations) as an actor; it reads ``env.world``."""

    actions = "continuous"
    observations = "vector"
    reward = "simple"

    def __init__(self, controller: Controller) -> None:
        self.controller = controller

    def __call__(self, obs: Any, env: FlockingEnv) -> tuple[Tensor, dict[str, Any]]:
        w = env.world
        return self.controller(
            w.positions, w.velocities, w.obstacles, w.target_pos, w.target_vel
        ), {}


class PolicyActor:
    """A learned actor-critic (``rl.ppo`` interface: ``policy(obs) -> PolicyOutput``) as an actor.

    Args:
        policy: the module; it is put in eval mode and run without gradients.
        actions, observations, reward: the interface it was trained with.
        deterministic: act with the distribution's mode (``policy.mode(obs)``, when the policy has
            one) instead of sampling; sampling uses the generator seeded by :func:`rollout`.
    """

    def __init__(
        self,
        policy: torch.nn.Module,
        actions: str,
        observations: str,
        reward: str = "simple",
        deterministic: bool = False,
    ) -> None:
        self.policy = policy.eval()
        self.actions, self.observations, self.reward = actions, observations, reward
        self.deterministic = deterministic
        if deterministic and not hasattr(policy, "mode"):
            raise ValueError(f"{type(policy).__name__} has no mode(obs): use deterministic=False")

    @torch.no_grad()
    def __call__(self, obs: Any, env: FlockingEnv) -> tuple[Tensor, dict[str, Any]]:
        if self.deterministic:
            return self.policy.mode(obs)  # type: ignore[operator]
        out = self.policy(obs)
        return out.action, dict(out.env_kwargs)


@dataclass(frozen=True)
class EpisodeMetrics:
    """Per-episode results of :func:`rollout`, each ``[episodes]``."""

    success: Tensor
    order: Tensor
    tracking: Tensor
    returns: (
        Tensor  # mean over robots of the episode's undiscounted return under the actor's scheme
    )


def tracking_distance(positions: Tensor, target: Tensor) -> Tensor:
    """Mean |p_i,t − p_c,t| over robots and the second half of the steps (t > T/2).

    Args:
        positions: ``[E, T, N, 2]``; target: ``[E, T, 2]``. Returns ``[E]``.

    >>> p = torch.zeros(1, 4, 2, 2); p[0, 2:, :, 0] = 3.0
    >>> float(tracking_distance(p, torch.zeros(1, 4, 2)))
    3.0
    """
    if positions.ndim != 4 or target.shape != (*positions.shape[:2], 2):
        raise ValueError(
            f"positions [E, T, N, 2] and target [E, T, 2] expected, got "
            f"{tuple(positions.shape)} and {tuple(target.shape)}"
        )
    T = positions.shape[1]
    half = T // 2
    d = torch.linalg.vector_norm(positions[:, half:] - target[:, half:].unsqueeze(2), dim=-1)
    return d.mean(dim=(1, 2))


def rollout(
    actor: Actor,
    config: FlockingConfig,
    episodes: int,
    *,
    steps: int | None = None,
    seed: int = EVALUATION_SEED,
    device: str | torch.device = "cpu",
    on_step: Any = None,
) -> EpisodeMetrics:
    """Run ``actor`` for one episode in each of ``episodes`` parallel environments.

    Episodes last ``steps`` (default ``config.episode_length``, 500). ``seed`` seeds the
    environments and the actor's sampling, so equal seeds give every method the same starting
    states. ``on_step(t, env, obs, actions, rewards, info)``, if given, is called after the reset
    (t = 0, with ``actions`` and ``rewards`` None and the reset's info) and after every step t
    (the recorder of `flocking.render` uses it).
    """
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    steps = config.episode_length if steps is None else steps
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    # one step longer than run, so no autoreset happens inside the episode
    env = FlockingEnv(
        replace(config, episode_length=steps + 1),
        episodes,
        actor.reward,
        device,
        seed,
        actions=actor.actions,
        observations=actor.observations,
    )
    obs, info = env.reset(seed=seed)
    if on_step is not None:
        on_step(0, env, obs, None, None, info)
    rng_state = torch.get_rng_state()
    torch.manual_seed(seed)  # the actor's sampling, reproducible and apart from training
    try:
        collided, velocities, neighbours, positions, targets = [], [], [], [], []
        returns = torch.zeros(episodes, config.n_agents, device=env.device)
        for t in range(steps):
            actions, kwargs = actor(obs, env)
            obs, rewards, _, _, info = env.step(actions, **kwargs)
            returns += rewards
            collided.append(info["collisions"].clone())
            velocities.append(info["velocities"].clone())
            neighbours.append(info["neighbours"].clone())
            positions.append(info["positions"].clone())
            targets.append(info["target_position"].clone())
            if on_step is not None:
                on_step(t + 1, env, obs, actions, rewards, info)
    finally:
        torch.set_rng_state(rng_state)
    order = flocking_order(torch.stack(velocities, 1), torch.stack(neighbours, 1))
    tracking = tracking_distance(torch.stack(positions, 1), torch.stack(targets, 1))
    return EpisodeMetrics(success_rate(torch.stack(collided, 1)), order, tracking, returns.mean(-1))


@dataclass(frozen=True)
class Evaluation:
    """One cell of the tables: a method on one (robots, obstacles) configuration."""

    method: str
    n_agents: int
    n_obstacles: int
    episodes: int
    steps: int
    success_mean: float
    success_std: float
    order_mean: float
    order_std: float
    tracking_mean: float = math.nan
    tracking_std: float = math.nan
    seeds: int = 1  # training seeds pooled in the cell (1 for a controller)


def _std(x: Tensor) -> float:
    x = x[~x.isnan()]
    return float(x.std()) if x.numel() > 1 else 0.0


def summarise(method: str, n: int, o: int, metrics: list[EpisodeMetrics], steps: int) -> Evaluation:
    """Mean ± std over all episodes of all ``metrics`` (one per training seed)."""
    s = torch.cat([m.success for m in metrics]).cpu()
    r = torch.cat([m.order for m in metrics]).cpu()
    d = torch.cat([m.tracking for m in metrics]).cpu()
    return Evaluation(
        method,
        n,
        o,
        int(s.numel()),
        steps,
        float(s.mean()),
        _std(s),
        float(r.nanmean()),
        _std(r),
        float(d.mean()),
        _std(d),
        len(metrics),
    )


def evaluate(
    actors: dict[str, Actor | list[Actor]],
    configurations: tuple[tuple[int, int], ...] | None = None,
    *,
    base: FlockingConfig | None = None,
    episodes: int = 10,
    steps: int | None = None,
    seed: int = EVALUATION_SEED,
    device: str | torch.device = "cpu",
) -> list[Evaluation]:
    """Every actor (or list of actors: one per training seed, pooled) on every configuration.

    Every method meets the same ``episodes`` episodes per configuration (same ``seed``).
    """
    base = FlockingConfig() if base is None else base
    configurations = REPORT_CONFIGURATIONS if configurations is None else configurations
    results = []
    for n, o in configurations:
        config = replace(base, n_agents=n, n_obstacles=o)
        for name, group in actors.items():
            group = group if isinstance(group, list) else [group]
            metrics = [
                rollout(a, config, episodes, steps=steps, seed=seed, device=device) for a in group
            ]
            results.append(summarise(name, n, o, metrics, steps or config.episode_length))
    return results


def evaluate_controllers(
    controllers: dict[str, Controller] | None = None,
    configurations: tuple[tuple[int, int], ...] | None = None,
    *,
    episodes: int = 10,
    steps: int | None = None,
    seed: int = EVALUATION_SEED,
    device: str | torch.device = "cpu",
    verbose: bool = True,
) -> list[Evaluation]:
    """The classical controllers' rows: Reynolds and Olfati-Saber (algorithm 3) by default.

    On the report's seven configurations (Tables 6.1-6.2), 10 episodes each as in Section 6.2, of
    ``episode_length`` = 500 steps. With ``verbose`` the table is printed (:func:`format_table`).
    """
    base = FlockingConfig()
    if controllers is None:
        controllers = {
            "Reynolds": Reynolds.from_config(base),
            "Olfati-Saber": OlfatiSaber.from_config(base),
        }
    actors: dict[str, Actor | list[Actor]] = {
        name: ControllerActor(c) for name, c in controllers.items()
    }
    results = evaluate(
        actors, configurations, episodes=episodes, steps=steps, seed=seed, device=device
    )
    if verbose:
        print(format_table(results))
    return results


def _cell(mean: float, std: float, digits: int = 2) -> str:
    if math.isnan(mean):
        return "-"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def format_table(
    results: list[Evaluation], *, with_report: bool = True, notes: dict[str, str] | None = None
) -> str:
    """Tables 6.1 (flocking order), 6.2 (success rate) and the tracking distance as text.

    One row per method, mean ± std over episodes (pooled over training seeds); with
    ``with_report`` the report's published PPO-AA and simple-method rows, labelled as the report's
    data (it has no tracking distance). ``notes`` maps a method to a line printed under the tables
    (its training budget and seeds).
    """
    configs = list(dict.fromkeys((r.n_agents, r.n_obstacles) for r in results))
    names = list(dict.fromkeys(r.method for r in results))
    by = {(r.method, r.n_agents, r.n_obstacles): r for r in results}
    width = max([len(n) for n in names] + [len(n) for n in REPORT_TABLES] + [20])
    lines = []
    for title, field, index in (
        ("flocking order (Table 6.1)", "order", 0),
        ("success rate (Table 6.2)", "success", 1),
        ("tracking distance to the target, m (second half of each episode)", "tracking", None),
    ):
        lines.append(title)
        lines.append(
            f"{'(agents, obstacles)':<{width}}" + "".join(f"{str(c):>14}" for c in configs)
        )
        for name in names:
            cells = []
            for n, o in configs:
                r = by.get((name, n, o))
                cells.append(
                    "-"
                    if r is None
                    else _cell(getattr(r, field + "_mean"), getattr(r, field + "_std"))
                )
            lines.append(f"{name:<{width}}" + "".join(f"{c:>14}" for c in cells))
        if with_report and index is not None:
            for name, table in REPORT_TABLES.items():
                cells = []
                for c in configs:
                    value = table.get(c, (None, None))[index]
                    cells.append("-" if value is None else _cell(*value))
                lines.append(f"{name:<{width}}" + "".join(f"{c:>14}" for c in cells))
        lines.append("")
    r0 = results[0] if results else None
    if r0 is not None:
        lines.append(
            f"{r0.episodes // max(r0.seeds, 1)} episodes of {r0.steps} steps per cell and seed "
            "(mean ± std over episodes, pooled over training seeds)"
        )
    for name, note in (notes or {}).items():
        lines.append(f"  {name}: {note}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """``python -m flocking.evaluation [--episodes 10] [--steps 500] [--device cpu]``: the classical
    controllers' rows of the tables."""
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    evaluate_controllers(
        episodes=args.episodes, steps=args.steps, seed=args.seed, device=args.device
    )


if __name__ == "__main__":
    main()
