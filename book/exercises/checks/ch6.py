"""Checks of the Chapter 6 exercises (6.1 polarisation, 6.2 success rate over time).

Nothing is trained: the data are short rollouts of the classical controllers through
``flocking.evaluation.rollout`` (the evaluation path of Tables 6.1-6.2). The oracles are slow loops
written here and ``flocking.metrics.success_rate`` (Definition 6.1) and ``flocking_order`` (6.2).
"""

from __future__ import annotations

import math
from types import ModuleType

import torch

from book.exercises._checking import Wrong, call, expect_array, fmt
from flocking import FlockingConfig
from flocking.controllers import OlfatiSaber, Reynolds
from flocking.evaluation import ControllerActor, EpisodeMetrics, rollout
from flocking.metrics import success_rate


class RandomActor:
    """Untrained robots: accelerations drawn uniformly from the action box at every step."""

    actions, observations, reward = "continuous", "vector", "simple"

    def __call__(self, obs, env) -> tuple[torch.Tensor, dict]:
        bound = env.config.action_bound
        return (torch.rand(env.world.positions.shape) * 2 - 1) * bound, {}


def controller_rollout(
    controller: type | RandomActor, config: FlockingConfig, episodes: int, steps: int
) -> tuple[EpisodeMetrics, dict[str, torch.Tensor]]:
    """``rollout`` of a classical controller (or an actor), plus its per-step info as [E, T, ...]."""
    kept: dict[str, list[torch.Tensor]] = {"velocities": [], "neighbours": [], "collisions": []}

    def on_step(t, env, obs, actions, rewards, info) -> None:
        if t > 0:
            for key, values in kept.items():
                values.append(info[key].clone())

    actor = controller if isinstance(controller, RandomActor) else None
    actor = actor or ControllerActor(controller.from_config(config))
    metrics = rollout(actor, config, episodes, steps=steps, on_step=on_step)
    return metrics, {key: torch.stack(values, 1) for key, values in kept.items()}


# ------------------------------------------------------------------------------ 6.1 polarisation

POLAR_CONFIG = FlockingConfig(n_agents=6, n_obstacles=4)
POLAR_EPISODES, POLAR_STEPS = 3, 80


def polarisation_loop(velocities: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """The oracle: 1/T sum_t |1/N sum_i v_i,t / |v_i,t||, a robot at rest adding a zero vector."""
    E, T, N, _ = velocities.shape
    out = torch.zeros(E, dtype=torch.float64)
    for e in range(E):
        total = 0.0
        for t in range(T):
            sx = sy = 0.0
            for i in range(N):
                vx, vy = float(velocities[e, t, i, 0]), float(velocities[e, t, i, 1])
                speed = math.hypot(vx, vy)
                if speed > eps:
                    sx, sy = sx + vx / speed, sy + vy / speed
            total += math.hypot(sx / N, sy / N)
        out[e] = total / T
    return out


def _synthetic_headings() -> torch.Tensor:
    """Two episodes of 3 robots over 2 steps: aligned, opposed, one at rest."""
    v = torch.zeros(2, 2, 3, 2, dtype=torch.float64)
    v[0, 0] = torch.tensor([[1.0, 0.0], [2.0, 0.0], [0.5, 0.0]])  # aligned: 1
    v[0, 1] = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 3.0]])  # 1/3
    v[1, 0] = torch.tensor([[0.0, 0.0], [0.0, 1.0], [0.0, 1.0]])  # one at rest: 2/3
    v[1, 1] = torch.tensor([[1.0, 1.0], [1.0, 1.0], [-1.0, -1.0]])  # 1/3
    return v


def polarisation(module: ModuleType) -> str:
    synthetic = _synthetic_headings()
    got = call(module, "polarisation", synthetic.clone())
    expect_array(
        "polarisation of two hand-made episodes", polarisation_loop(synthetic), got,
        labels=["episode 0 (aligned, then one robot opposed)", "episode 1 (one robot at rest)"],
        hint="average the unit headings v_i / |v_i| over the N robots (a robot at rest adds 0 "
        "but still counts in N), take the length, then average over the steps",
    )  # fmt: skip
    results = {}
    for name, controller in (("Reynolds", Reynolds), ("Olfati-Saber", OlfatiSaber)):
        metrics, info = controller_rollout(controller, POLAR_CONFIG, POLAR_EPISODES, POLAR_STEPS)
        got = call(module, "polarisation", info["velocities"].clone())
        expect_array(
            f"polarisation of a {POLAR_STEPS}-step {name} rollout",
            polarisation_loop(info["velocities"]), got,
            labels=[f"episode {e}" for e in range(POLAR_EPISODES)], atol=1e-6,
            hint="velocities are [n_envs, T, n_agents, 2]; the result is one value per episode",
        )  # fmt: skip
        results[name] = (float(metrics.order.nanmean()), float(torch.as_tensor(got).mean()))
    text = "; ".join(
        f"{name}: flocking order {fmt(order)}, polarisation {fmt(polar)}"
        for name, (order, polar) in results.items()
    )
    return (
        f"your polarisation matches the loop on every episode. Over {POLAR_STEPS} steps of "
        f"{POLAR_CONFIG.n_agents} robots, {text}. Flocking order (Def. 6.2) asks whether "
        "neighbours agree; polarisation whether the whole flock does: a flock split into two "
        "groups heading apart keeps a high order and a low polarisation."
    )


# ------------------------------------------------------------------------------ 6.2 survival

SURVIVAL_CONFIG = FlockingConfig(n_agents=10, n_obstacles=50)
SURVIVAL_EPISODES, SURVIVAL_STEPS = 4, 80


def survival_loop(collided: torch.Tensor) -> torch.Tensor:
    """The oracle: [E, T], column t = success_rate of the episode cut after step t (Def. 6.1)."""
    return torch.stack([success_rate(collided[:, : t + 1]) for t in range(collided.shape[1])], 1)


def survival(module: ModuleType) -> str:
    g = torch.Generator().manual_seed(12)
    synthetic = torch.rand(4, 30, 5, generator=g) < 0.03
    got = call(module, "survival_curve", synthetic.clone())
    expect_array(
        "survival_curve of random collision flags [4 episodes, 30 steps, 5 robots]",
        survival_loop(synthetic), got, labels=lambda i: f"episode {i[0]}, step {i[1] + 1}",
        hint="a robot counts as failed from its first collision on, for every later step too "
        "(torch.cummax or cumsum over the time axis), then average over the robots",
    )  # fmt: skip
    metrics, info = controller_rollout(
        RandomActor(), SURVIVAL_CONFIG, SURVIVAL_EPISODES, SURVIVAL_STEPS
    )
    collided = info["collisions"]
    curve = call(module, "survival_curve", collided.clone())
    expect_array(
        f"survival_curve of {SURVIVAL_STEPS} steps of randomly pushed robots among "
        f"{SURVIVAL_CONFIG.n_obstacles} obstacles", survival_loop(collided), curve,
        labels=lambda i: f"episode {i[0]}, step {i[1] + 1}",
        hint="collided is [n_envs, T, n_agents], one flag per step: a robot that touched "
        "something at step t has failed at t and after",
    )  # fmt: skip
    curve = torch.as_tensor(curve)
    if not torch.equal(curve[:, -1].float(), metrics.success.float()):
        raise Wrong("the last step of survival_curve against rollout's success rate",
                    metrics.success, curve[:, -1])  # fmt: skip
    first = [int(torch.nonzero(c < 1.0)[0]) + 1 if bool((c < 1.0).any()) else None for c in curve]
    when = ", ".join("none" if f is None else f"step {f}" for f in first)
    return (
        f"your curve ends at each episode's success rate (Def. 6.1: {fmt(metrics.success)}); "
        f"for {SURVIVAL_CONFIG.n_agents} randomly pushed robots the first collision came at "
        f"{when}. A success rate alone does not say whether the robots failed at once or late "
        "in the episode; the curve does."
    )


# ------------------------------------------------------------------------------ 6.3 topological

TOPO_CONFIG = FlockingConfig(n_agents=8, n_obstacles=10)
TOPO_EPISODES, TOPO_STEPS, TOPO_K = 3, 60, 3


def nearest_neighbours_loop(positions: torch.Tensor, k: int) -> torch.Tensor:
    """The oracle: row i marks the k robots nearest to i (not i; ties to the lower index)."""
    *lead, N, _ = positions.shape
    flat = positions.reshape(-1, N, 2)
    out = torch.zeros(flat.shape[0], N, N, dtype=torch.bool)
    for b in range(flat.shape[0]):
        pts = flat[b].tolist()
        for i in range(N):
            others = sorted((math.dist(pts[i], pts[j]), j) for j in range(N) if j != i)
            for _, j in others[:k]:
                out[b, i, j] = True
    return out.reshape(*lead, N, N)


def topological(module: ModuleType) -> str:
    from flocking.metrics import flocking_order

    g = torch.Generator().manual_seed(13)
    pts = torch.rand(2, 4, 6, 2, generator=g, dtype=torch.float64)
    got = call(module, "nearest_neighbours", pts.clone(), 2)
    expect_array(
        "nearest_neighbours(random positions [2 episodes, 4 steps, 6 robots], k=2)",
        nearest_neighbours_loop(pts, 2).double(), torch.as_tensor(got).double(),
        labels=lambda i: f"episode {i[0]}, step {i[1] + 1}, robot {i[2]} -> {i[3]}",
        hint="row i is True at the k robots nearest to robot i, never at i itself "
        "(torch.cdist, then topk with largest=False on the distances with the diagonal at inf)",
    )  # fmt: skip
    kept: dict[str, list[torch.Tensor]] = {"positions": [], "velocities": [], "neighbours": []}

    def on_step(t, env, obs, actions, rewards, info) -> None:
        if t > 0:
            for key, values in kept.items():
                values.append(info[key].clone())

    actor = ControllerActor(Reynolds.from_config(TOPO_CONFIG))
    rollout(actor, TOPO_CONFIG, TOPO_EPISODES, steps=TOPO_STEPS, on_step=on_step)
    info = {key: torch.stack(v, 1) for key, v in kept.items()}
    topo = call(module, "nearest_neighbours", info["positions"].clone(), TOPO_K)
    expect_array(
        f"nearest_neighbours of a Reynolds rollout (k = {TOPO_K})",
        nearest_neighbours_loop(info["positions"], TOPO_K).double(),
        torch.as_tensor(topo).double(),
        labels=lambda i: f"episode {i[0]}, step {i[1] + 1}, robot {i[2]} -> {i[3]}",
        hint="positions are [n_envs, T, n_agents, 2]; the mask is [n_envs, T, n_agents, n_agents]",
    )  # fmt: skip
    metric = flocking_order(info["velocities"], info["neighbours"])
    topological_order = flocking_order(info["velocities"], torch.as_tensor(topo, dtype=torch.bool))
    isolated = float((~info["neighbours"].any(-1)).float().mean())
    return (
        f"with your {TOPO_K} nearest neighbours, flocking order (Def. 6.2) of the Reynolds "
        f"rollouts is {fmt(topological_order)}; with the metric neighbourhood of radius "
        f"{fmt(TOPO_CONFIG.interaction_range)} m it is {fmt(metric)}, where robots with nobody "
        f"within range ({fmt(100 * isolated)}% of robot-steps) are left out. A topological "
        "neighbourhood (Ballerini et al. 2008: starlings follow six or seven nearest birds) never "
        "leaves a robot alone, however spread out the flock is."
    )
