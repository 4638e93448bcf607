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
  gives Φ_s = 1, a constant action gives Φ_order ≈ 1), so every table also reports tracking;
- cohesion (`flocking.metrics.cohesion`): the share of robots in the largest connected component
  of the interaction graph over the second half, which sees a flock that disperses (Φ_order
  averages only over robots that have neighbours);
- diagnostics of jitter and dispersal (`flocking.metrics.behaviour`): heading change per step,
  nearest-neighbour distance, and the share of robot-steps with no neighbour.

Statistics (issue 21's protocol): every cell is the mean over episodes (pooled over training
seeds) with a 95 % bootstrap confidence interval (:func:`bootstrap_ci`), and a learned row is
compared with a reference row (Reynolds) on the same episodes by the paired difference
(:func:`paired_difference`): it is significantly better or worse where that difference's 95 %
interval excludes 0 (marked ▲ / ▼ in :func:`format_table`). rliable (Agarwal et al. 2021) is the
field's library for such intervals, but it is built for aggregate scores over many tasks and
brings scipy, pandas and seaborn (matplotlib), none of which we use; a paired, two-level
bootstrap over training seeds and episodes is forty lines here.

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
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from flocking.config import REPORT_CONFIGURATIONS, FlockingConfig
from flocking.controllers import Controller, OlfatiSaber, Reynolds
from flocking.env import FlockingEnv
from flocking.metrics import behaviour, cohesion, flocking_order, success_rate

__all__ = [
    "EVALUATION_SEED",
    "METRIC_NAMES",
    "REPORT_TABLES",
    "VALIDATION_SEED",
    "Actor",
    "ControllerActor",
    "EpisodeMetrics",
    "Evaluation",
    "PolicyActor",
    "bootstrap_ci",
    "compare",
    "evaluate",
    "evaluate_controllers",
    "format_table",
    "paired_difference",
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
    "discrete"; "vector" or "neighbourhood"); ``reward`` the scheme whose return is reported: a
    scheme's name, or a function ``config -> RewardScheme`` (a learned run's own training reward,
    built for each evaluated configuration).
    """

    actions: str
    observations: str
    reward: str

    def __call__(self, obs: Any, env: FlockingEnv) -> tuple[Tensor, dict[str, Any]]: ...


def env_options(actor: Actor) -> dict[str, Any]:
    """Further `FlockingEnv` arguments the actor needs (``actor.env_options``, default none):
    a residual policy's ``base`` controller and ``residual_bound``."""
    return dict(getattr(actor, "env_options", None) or {})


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
        actions, observations, reward: the interface it was trained with (``reward``: a scheme's
            name or a function ``config -> RewardScheme``, see :class:`Actor`).
        deterministic: act with the distribution's mode (``policy.mode(obs)``, when the policy has
            one) instead of sampling; sampling uses the generator seeded by :func:`rollout`.
        env_options: further `FlockingEnv` arguments of the policy's training env (a residual
            policy's ``base`` controller and ``residual_bound``), used by :func:`rollout`.
    """

    def __init__(
        self,
        policy: torch.nn.Module,
        actions: str,
        observations: str,
        reward: Any = "simple",
        deterministic: bool = False,
        env_options: dict[str, Any] | None = None,
    ) -> None:
        self.policy = policy.eval()
        self.actions, self.observations, self.reward = actions, observations, reward
        self.deterministic = deterministic
        self.env_options = dict(env_options or {})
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
    """Per-episode results of :func:`rollout`, each ``[episodes]``: the tables' four metrics, the
    return, and the behaviour diagnostics of `flocking.metrics.behaviour`."""

    success: Tensor
    order: Tensor
    tracking: Tensor
    returns: (
        Tensor  # mean over robots of the episode's undiscounted return under the actor's scheme
    )
    cohesion: Tensor
    heading_change: Tensor  # degrees per step
    nearest: Tensor  # m
    isolated: Tensor  # share of robot-steps with no neighbour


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
    config = replace(config, episode_length=steps + 1)
    reward = actor.reward(config) if callable(actor.reward) else actor.reward
    env = FlockingEnv(
        config,
        episodes,
        reward,
        device,
        seed,
        actions=actor.actions,
        observations=actor.observations,
        **env_options(actor),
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
    v, nb, p = torch.stack(velocities, 1), torch.stack(neighbours, 1), torch.stack(positions, 1)
    order = flocking_order(v, nb)
    tracking = tracking_distance(p, torch.stack(targets, 1))
    return EpisodeMetrics(
        success_rate(torch.stack(collided, 1)),
        order,
        tracking,
        returns.mean(-1),
        cohesion(nb),
        **behaviour(p, v, nb),
    )


METRIC_NAMES = ("success", "order", "cohesion", "tracking")  # the tables, in their order
HIGHER_IS_BETTER = {"success": True, "order": True, "cohesion": True, "tracking": False}
DIAGNOSTICS = ("heading_change", "nearest", "isolated")
VALIDATION_SEED = 2_000_000  # design selection (flocking.tune); neither training nor the tables


@dataclass(frozen=True)
class Evaluation:
    """One cell of the tables: a method on one (robots, obstacles) configuration.

    ``values`` keeps every episode's value of each metric and diagnostic, per training seed
    (``values[name][s][e]``; episode e is the same start for every seed and method), from which
    ``ci`` (95 % bootstrap interval of the mean) and ``vs`` (the paired difference to a reference
    row, :func:`compare`) are computed.
    """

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
    cohesion_mean: float = math.nan
    cohesion_std: float = math.nan
    ci: dict[str, tuple[float, float]] = field(default_factory=dict)
    diagnostics: dict[str, float] = field(default_factory=dict)
    # compare=False: NaN != NaN would make equal evaluations unequal; ci is computed from it
    values: dict[str, list[list[float]]] = field(default_factory=dict, repr=False, compare=False)
    vs: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # (mean, lo, hi)
    reference: str | None = None


def _std(x: Tensor) -> float:
    x = x[~x.isnan()]
    return float(x.std()) if x.numel() > 1 else 0.0


def _bootstrap_means(x: np.ndarray, resamples: int, seed: int) -> np.ndarray:
    """Means of ``x`` [S, E] over two-level resamples: S seeds with replacement, then E episodes
    with replacement (the same episode indices for every seed: episode e is one start state)."""
    S, E = x.shape
    rng = np.random.default_rng(seed)
    out = np.empty(resamples)
    for b in range(resamples // 500):  # 500 resamples a block: [500, S, E] at a time
        s_idx = rng.integers(0, S, (500, S)) if S > 1 else np.zeros((500, 1), np.int64)
        e_idx = rng.integers(0, E, (500, E))
        picked = x[s_idx[:, :, None], e_idx[:, None, :]]  # [500, S, E]
        with warnings.catch_warnings():  # a resample of NaNs only: its mean is NaN, dropped
            warnings.simplefilter("ignore", RuntimeWarning)
            out[b * 500 : (b + 1) * 500] = np.nanmean(picked.reshape(500, -1), axis=1)
    return out


def bootstrap_ci(
    values: Any, *, level: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` [S seeds, E episodes] (or [E]).

    Seeds and episodes are resampled with replacement (two levels; one level for one seed); NaN
    entries (an order with no neighbourhood) are left out of each mean. Seeded: the same values
    give the same interval. A constant sample c has the interval [c, c] (to rounding).

    >>> lo, hi = bootstrap_ci([0.0, 1.0] * 50)
    >>> 0.39 < lo < 0.45 < 0.55 < hi < 0.61
    True
    """
    x = np.asarray(values, dtype=np.float64)
    x = x.reshape(1, -1) if x.ndim == 1 else x
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"values must be [seeds, episodes] or [episodes], got shape {x.shape}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if resamples < 500 or resamples % 500:
        raise ValueError(f"resamples must be a positive multiple of 500, got {resamples}")
    if np.isnan(x).all():
        return (math.nan, math.nan)
    means = _bootstrap_means(x, resamples, seed)
    means = means[~np.isnan(means)]
    a = (1 - level) / 2
    return (float(np.quantile(means, a)), float(np.quantile(means, 1 - a)))


def paired_difference(
    values: Any, reference: Any, *, level: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float, float]:
    """The mean of ``values − reference`` on the same episodes, with its bootstrap interval.

    ``values`` [S, E] (a learned row's seeds and episodes), ``reference`` [E] (a controller on the
    same E episodes) or [S, E]. Episodes NaN in either are left out. Returns (mean, lo, hi): the
    row is significantly above the reference where lo > 0, below where hi < 0.

    >>> ref = np.linspace(0.0, 1.0, 40)
    >>> m, lo, hi = paired_difference(ref + 0.1, ref)   # the same episodes, each 0.1 better
    >>> round(m, 6), round(lo, 6), round(hi, 6)
    (0.1, 0.1, 0.1)
    """
    x = np.asarray(values, dtype=np.float64)
    x = x.reshape(1, -1) if x.ndim == 1 else x
    r = np.asarray(reference, dtype=np.float64)
    if r.shape[-1] != x.shape[-1]:
        raise ValueError(
            f"values and reference must cover the same episodes, got {x.shape[-1]} and "
            f"{r.shape[-1]}"
        )
    d = x - (r.reshape(1, -1) if r.ndim == 1 else r)
    lo, hi = bootstrap_ci(d, level=level, resamples=resamples, seed=seed)
    return (float(np.nanmean(d)), lo, hi)


def summarise(method: str, n: int, o: int, metrics: list[EpisodeMetrics], steps: int) -> Evaluation:
    """Mean ± std, 95 % bootstrap intervals and diagnostics over all episodes of all ``metrics``
    (one per training seed, the same episodes each)."""
    values = {
        k: [getattr(m, k).detach().cpu().double().tolist() for m in metrics]
        for k in (*METRIC_NAMES, *DIAGNOSTICS)
    }
    flat = {k: torch.tensor(sum(v, []), dtype=torch.float64) for k, v in values.items()}
    s, r, d, c = flat["success"], flat["order"], flat["tracking"], flat["cohesion"]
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
        float(c.mean()),
        _std(c),
        ci={k: bootstrap_ci(values[k]) for k in METRIC_NAMES},
        diagnostics={k: float(flat[k].nanmean()) for k in DIAGNOSTICS},
        values=values,
    )


def compare(results: list[Evaluation], reference: str = "Reynolds") -> list[Evaluation]:
    """Each row with its paired difference to the ``reference`` row of the same configuration
    (``vs``: metric -> (mean, lo, hi)); rows without per-episode values are left as they are."""
    ref = {(r.n_agents, r.n_obstacles): r for r in results if r.method == reference}
    out = []
    for r in results:
        base = ref.get((r.n_agents, r.n_obstacles))
        if r.method == reference or base is None or not r.values or not base.values:
            out.append(r)
            continue
        if len(base.values["success"]) != 1 or len(base.values["success"][0]) != len(
            r.values["success"][0]
        ):
            raise ValueError(
                f"{r.method} and {reference} on {(r.n_agents, r.n_obstacles)} do not share "
                "episodes (evaluate them with the same seed and episodes)"
            )
        vs = {k: paired_difference(r.values[k], base.values[k][0]) for k in METRIC_NAMES}
        out.append(replace(r, vs=vs, reference=reference))
    return out


def evaluate(
    actors: dict[str, Actor | list[Actor]],
    configurations: tuple[tuple[int, int], ...] | None = None,
    *,
    base: FlockingConfig | None = None,
    episodes: int = 10,
    steps: int | None = None,
    seed: int = EVALUATION_SEED,
    device: str | torch.device = "cpu",
    paired: bool = True,
) -> list[Evaluation]:
    """Every actor (or list of actors: one per training seed, pooled) on every configuration.

    Every method meets the same ``episodes`` episodes per configuration (same ``seed``); with
    ``paired``, rows are compared with a "Reynolds" row among them (:func:`compare`).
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
    return compare(results) if paired else results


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


def _ci_cell(r: Evaluation, name: str) -> str:
    """``mean [lo, hi]`` and ▲ / ▼ where the paired difference to the reference excludes 0."""
    mean = getattr(r, name + "_mean")
    if name not in r.ci:  # a row without per-episode values
        return _cell(mean, getattr(r, name + "_std"))
    if math.isnan(mean):
        return "-"
    lo, hi = r.ci[name]
    mark = " "
    if name in r.vs:
        _, dlo, dhi = r.vs[name]
        up = HIGHER_IS_BETTER[name]
        if dlo > 0 or dhi < 0:
            mark = "▲" if (dlo > 0) == up else "▼"
    return f"{mean:.2f} [{lo:.2f},{hi:.2f}]{mark}"


TABLES = (
    ("flocking order (Table 6.1)", "order", 0),
    ("success rate (Table 6.2)", "success", 1),
    ("cohesion: share of robots in the largest connected group (second half)", "cohesion", None),
    ("tracking distance to the target, m (second half of each episode)", "tracking", None),
)


def format_table(
    results: list[Evaluation],
    *,
    with_report: bool = True,
    notes: dict[str, str] | None = None,
    diagnostics: bool = True,
) -> str:
    """Tables 6.1 (flocking order), 6.2 (success rate), cohesion and tracking distance as text.

    One row per method: the mean over episodes (pooled over training seeds) with its 95 %
    bootstrap interval, ``mean [lo,hi]``, and ▲ (▼) where the paired difference to the reference
    row (:func:`compare`, Reynolds) is significantly better (worse); rows without per-episode
    values print mean ± std. With ``with_report`` the report's published PPO-AA and
    simple-method rows, labelled as the report's data (mean ± std; no cohesion or tracking).
    ``notes`` maps a method to a line printed under the tables (its training budget and seeds);
    ``diagnostics`` adds the behaviour table (heading change, nearest robot, isolation).
    """
    configs = list(dict.fromkeys((r.n_agents, r.n_obstacles) for r in results))
    names = list(dict.fromkeys(r.method for r in results))
    by = {(r.method, r.n_agents, r.n_obstacles): r for r in results}
    width = max([len(n) for n in names] + [len(n) for n in REPORT_TABLES] + [20])
    col = 20

    def row(label: str, cells: list[str]) -> str:
        return f"{label:<{width}}" + "".join(f"{c:>{col}}" for c in cells)

    header = row("(agents, obstacles)", [str(c) for c in configs])
    lines = []
    for title, name, index in TABLES:
        lines += [title, header]
        for method in names:
            cells = []
            for n, o in configs:
                r = by.get((method, n, o))
                cells.append("-" if r is None else _ci_cell(r, name))
            lines.append(row(method, cells))
        if with_report and index is not None:
            for method, table in REPORT_TABLES.items():
                cells = []
                for c in configs:
                    value = table.get(c, (None, None))[index]
                    cells.append("-" if value is None else _cell(*value) + " ")
                lines.append(row(method, cells))
        lines.append("")
    if diagnostics and any(r.diagnostics for r in results):
        lines.append(
            "behaviour: heading change per step (deg) / nearest robot (m) / share of robot-steps "
            "with no neighbour"
        )
        lines.append(header)
        for method in names:
            cells = []
            for n, o in configs:
                r = by.get((method, n, o))
                dg = {} if r is None else r.diagnostics
                cells.append(
                    "-"
                    if not dg
                    else f"{dg['heading_change']:.1f} / {dg['nearest']:.2f} / {dg['isolated']:.2f}"
                )
            lines.append(row(method, cells))
        lines.append("")
    r0 = results[0] if results else None
    if r0 is not None:
        lines.append(
            f"{r0.episodes // max(r0.seeds, 1)} episodes of {r0.steps} steps per cell and seed; "
            "mean [95 % bootstrap interval] over episodes, pooled over training seeds"
        )
        refs = sorted({r.reference for r in results if r.reference})
        if refs:
            lines.append(
                f"▲ / ▼: significantly better / worse than {', '.join(refs)} on the same "
                "episodes (the 95 % interval of the paired difference excludes 0)"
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
