"""Checks of the Chapter 5 exercises (5.1 a new energy term, 5.2 E_p against Ê_p).

The oracles: ``flocking.rewards.GibbsReward`` (the report's terms, on the inputs the environment
hands the scheme), a loop over robots written here for the new term, and
``flocking.energies.normalised_pairwise_energy`` / ``approximate_pairwise_energy`` (5.1, §5.2.4).
Nothing is trained: the flock is driven by the Reynolds controller.
"""

from __future__ import annotations

import math
from types import ModuleType

import torch

from book.exercises._checking import Wrong, as_array, call, expect_array, expect_close, fmt, guard
from flocking import FlockingConfig, FlockingEnv
from flocking.controllers import Reynolds
from flocking.energies import (
    GibbsCoefficients,
    approximate_pairwise_energy,
    normalised_pairwise_energy,
    pairwise_energy,
)
from flocking.geometry import distances, neighbourhoods
from flocking.rewards import GibbsReward, RewardInputs, RewardScheme

# ------------------------------------------------------------------------------ 5.1 heading

HEADING_CONFIG = FlockingConfig(n_agents=5, n_obstacles=4)
HEADING_ENVS, HEADING_STEPS = 3, 25


class Recorder(RewardScheme):
    """Passes every call on to ``inner`` and keeps the inputs the environment hands it."""

    def __init__(self, inner: RewardScheme) -> None:
        super().__init__(inner.config)
        self.inner = inner
        self.name = inner.name
        self.lidar_sees_robots = inner.lidar_sees_robots
        self.inputs: list[RewardInputs] = []

    def reset(self, inputs: RewardInputs, env_mask: torch.Tensor | None = None) -> None:
        self.inner.reset(inputs, env_mask)

    def terms(self, inputs: RewardInputs) -> dict[str, torch.Tensor]:
        self.inputs.append(inputs)
        return self.inner.terms(inputs)

    def combine(self, terms: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.inner.combine(terms)


def heading_energy_loop(inputs: RewardInputs, c_h: float, eps: float = 1e-8) -> torch.Tensor:
    """The oracle: psi_h = c_h (1 - cos(v_i, p_c - p_i)), robot by robot (cos 0 without a heading)."""
    E, N, _ = inputs.positions.shape
    out = torch.zeros(E, N, dtype=torch.float64)
    for e in range(E):
        for i in range(N):
            v = [float(x) for x in inputs.velocities[e, i]]
            d = [float(inputs.target_position[e, k] - inputs.positions[e, i, k]) for k in range(2)]
            nv, nd = math.hypot(*v), math.hypot(*d)
            cos = 0.0 if nv <= eps or nd <= eps else (v[0] * d[0] + v[1] * d[1]) / (nv * nd)
            out[e, i] = c_h * (1.0 - cos)
    return out


def _flock_run(scheme: RewardScheme, random_actions: bool = False):
    """A short rollout with ``scheme`` as the reward, driven by the Reynolds controller (or by
    random accelerations); returns (recorder, rewards [T, E, N])."""
    cfg = HEADING_CONFIG
    recorder = Recorder(scheme)
    env = FlockingEnv(cfg, HEADING_ENVS, recorder, seed=0, actions="continuous",
                      observations="vector")  # fmt: skip
    env.reset(seed=0)
    controller = Reynolds.from_config(cfg)
    g = torch.Generator().manual_seed(11)
    rewards = []
    for _ in range(HEADING_STEPS):
        w = env.world
        if random_actions:
            actions = (torch.rand(w.positions.shape, generator=g) * 2 - 1) * cfg.action_bound
        else:
            actions = controller(w.positions, w.velocities, w.obstacles, w.target_pos, w.target_vel)
        _, r, _, _, _ = env.step(actions)
        rewards.append(r)
    return recorder, torch.stack(rewards)


def heading_energy(module: ModuleType) -> str:
    cls = getattr(module, "HeadingReward", None)
    if not (isinstance(cls, type) and issubclass(cls, GibbsReward)):
        raise Wrong("the starter's HeadingReward should be a subclass of flocking.GibbsReward",
                    hint="class HeadingReward(GibbsReward): ...")  # fmt: skip
    scheme = guard(module, "HeadingReward(config)", cls, HEADING_CONFIG)
    c_h = float(getattr(scheme, "c_h", float("nan")))
    if not c_h > 0:
        raise Wrong("HeadingReward.c_h should be a positive coefficient", got=c_h, expected="> 0")
    recorder, rewards = guard(module, "the rollout with HeadingReward", _flock_run, scheme)
    base = GibbsReward(HEADING_CONFIG)
    robot = lambda i: f"env {i[0]}, robot {i[1]}"  # noqa: E731
    for t, inputs in enumerate(recorder.inputs):
        terms = guard(module, "HeadingReward.terms", scheme.terms, inputs)
        if "psi_h" not in terms:
            raise Wrong(f"HeadingReward.terms(inputs) at step {t + 1} has no 'psi_h'; its terms "
                        f"are {sorted(terms)}", hint="add terms['psi_h'] = ... to super().terms()")  # fmt: skip
        want = base.terms(inputs)
        for name, value in want.items():
            if name not in terms:
                raise Wrong(f"HeadingReward.terms lost the report's term {name!r}",
                            hint="start from terms = super().terms(inputs)")  # fmt: skip
            expect_array(f"terms[{name!r}] at step {t + 1}", value, terms[name], robot,
                         hint="leave the report's terms as GibbsReward computes them")  # fmt: skip
        psi_h = heading_energy_loop(inputs, c_h)
        expect_array(
            f"terms['psi_h'] at step {t + 1}", psi_h, terms["psi_h"], robot, atol=1e-6,
            hint="psi_h = c_h (1 - cos), cos the angle between v_i and p_c - p_i; a robot at rest "
            "(or on the target) has no heading: cos = 0",
        )  # fmt: skip
        energy = sum(want.values()) + psi_h
        expect_array(f"the reward at step {t + 1}", torch.exp(-energy), rewards[t], robot,
                     atol=1e-6, hint="combine is GibbsReward's: r_i = exp(-sum of the terms)")  # fmt: skip
    _, plain = _flock_run(GibbsReward(HEADING_CONFIG))
    random_rec, random_rewards = guard(module, "a rollout with HeadingReward", _flock_run,
                                       cls(HEADING_CONFIG), True)  # fmt: skip
    _, random_plain = _flock_run(GibbsReward(HEADING_CONFIG), True)

    def mean_psi_h(rec: Recorder) -> float:
        return float(torch.stack([heading_energy_loop(i, c_h).mean() for i in rec.inputs]).mean())

    return (
        f"psi_h (c_h = {fmt(c_h)}) costs the Reynolds flock, which heads for the target, almost "
        f"nothing (mean psi_h {fmt(mean_psi_h(recorder))}; mean reward {fmt(float(plain.mean()))}"
        f" -> {fmt(float(rewards.mean()))}), but robots pushed at random pay about c_h (mean "
        f"psi_h {fmt(mean_psi_h(random_rec))}; reward {fmt(float(random_plain.mean()))} -> "
        f"{fmt(float(random_rewards.mean()))}). The report's terms are untouched: a new "
        "behaviour is one more energy in E_i, a factor exp(-psi_h) in r_i."
    )


# ------------------------------------------------------------------------------ 5.2 E_p vs Ê_p


def _configurations() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, list[str]]:
    """Six flocks of 5 robots: random clusters, one with an isolated robot, one with no edges."""
    g = torch.Generator().manual_seed(10)
    E, N = 6, 5
    p = torch.rand(E, N, 2, generator=g, dtype=torch.float64) * 1.5
    p[4, 0] += 10.0  # robot 0 of flock 4 far from the others
    p[5] *= 8.0  # flock 5 spread out
    p[5] += torch.arange(N, dtype=torch.float64)[:, None] * 2.0
    v = torch.randn(E, N, 2, generator=g, dtype=torch.float64) * 0.5
    nbrs = neighbourhoods(distances(p), 1.0)
    what = ["random flock"] * 4 + ["a flock with an isolated robot", "robots out of range"]
    return p, v, nbrs, [f"flock {e} ({w}, |E| = {int(nbrs[e].sum())})" for e, w in enumerate(what)]


def pairwise_energies(module: ModuleType) -> str:
    k = GibbsCoefficients()
    p, v, nbrs, labels = _configurations()
    psi = pairwise_energy(p, v, k)
    for fn, oracle, hint in (
        ("normalised_pairwise_energy", normalised_pairwise_energy,
         "E_p = |V| / |E| sum over ordered pairs (i, j) with j in N_i of psi_p[i, j]; 0 when "
         "there are no edges"),
        ("approximate_pairwise_energy", approximate_pairwise_energy,
         "Ê_p = sum_i (1 / |N_i|) sum_{j in N_i} psi_p[i, j]; a robot with no neighbours adds 0"),
    ):  # fmt: skip
        got = call(module, fn, psi.clone(), nbrs.clone())
        expect_array(fn, oracle(p, v, nbrs, k), got, labels, hint=hint)

    out = call(module, "minimum_flock")
    try:
        positions, velocities = (torch.as_tensor(x, dtype=torch.float64) for x in out)
    except (TypeError, ValueError):
        raise Wrong("minimum_flock() should return (positions, velocities)") from None
    as_array("minimum_flock()'s positions", positions, (1, 3, 2))
    as_array("minimum_flock()'s velocities", velocities, (1, 3, 2))
    n3 = neighbourhoods(distances(positions), 1.0)
    if int(n3.sum()) != 6:
        raise Wrong("the number of ordered neighbour pairs |E| in minimum_flock()", 6,
                    int(n3.sum()), hint="every robot needs the other two within d_in = 1 m")  # fmt: skip
    target = -k.c_p1 * 3
    for fn, oracle in (("E_p", normalised_pairwise_energy), ("Ê_p", approximate_pairwise_energy)):
        expect_close(
            f"{fn} of minimum_flock() (flocking.energies)", target,
            float(oracle(positions, velocities, n3, k)[0]), atol=1e-9,
            hint=f"Proposition 5.2: every pair at d_r = {k.d_r} (psi_d = -c_p1) and no robot "
            "closing on another (psi_v = 0); an equilateral triangle at rest",
        )  # fmt: skip
    ep = normalised_pairwise_energy(p, v, nbrs, k)
    eh = approximate_pairwise_energy(p, v, nbrs, k)
    return (
        f"at your flock both energies reach -c_p1 |V| = {fmt(target)} (Proposition 5.2). "
        f"Elsewhere they differ: on flock 4, with a robot out of range, E_p = {fmt(float(ep[4]))} "
        f"but Ê_p = {fmt(float(eh[4]))} (the isolated robot adds nothing to Ê_p, while E_p "
        "spreads |V| over the edges): the shared minimum needs every robot to have a neighbour."
    )


# ------------------------------------------------------------------------------ 5.3 potentials

POTENTIAL_CONFIG = FlockingConfig(n_agents=5, n_obstacles=4)
POTENTIAL_EPISODES, POTENTIAL_STEPS = 3, 40


def spacing_potential_loop(positions: torch.Tensor, d_r: float) -> torch.Tensor:
    """The oracle: S_i = sum_{j != i} (|p_i - p_j| - d_r)^2, robot by robot."""
    E, N, _ = positions.shape
    out = torch.zeros(E, N, dtype=torch.float64)
    for e in range(E):
        for i in range(N):
            for j in range(N):
                if j != i:
                    d = math.dist(positions[e, i].tolist(), positions[e, j].tolist())
                    out[e, i] += (d - d_r) ** 2
    return out


def simple_rollout(config: FlockingConfig, episodes: int, steps: int):
    """Reynolds under the simple scheme: positions [T + 1, E, N, 2] (reset first) and the env's
    R^d terms [T, E, N] (``info["reward_terms"]["distance"]``)."""
    from flocking.evaluation import ControllerActor, rollout

    positions, terms = [], []

    def on_step(t, env, obs, actions, rewards, info) -> None:
        positions.append(info["positions"].clone())
        if t > 0:
            terms.append(info["reward_terms"]["distance"].clone())

    rollout(ControllerActor(Reynolds.from_config(config)), config, episodes, steps=steps,
            on_step=on_step)  # fmt: skip
    return torch.stack(positions), torch.stack(terms)


def potential_reward(module: ModuleType) -> str:
    cfg = POTENTIAL_CONFIG
    d_r, delta = cfg.desired_distance, cfg.delta_d
    positions, env_terms = simple_rollout(cfg, POTENTIAL_EPISODES, POTENTIAL_STEPS)
    robot = lambda i: f"env {i[0]}, robot {i[1]}"  # noqa: E731
    got = call(module, "spacing_potential", positions[0].clone(), d_r)
    expect_array(
        "spacing_potential at the start of the episodes", spacing_potential_loop(positions[0], d_r),
        got, robot, atol=1e-6, rtol=1e-5,
        hint="S_i = sum over the other robots j of (|p_i - p_j| - d_r)^2: leave out j = i",
    )  # fmt: skip
    for t in range(POTENTIAL_STEPS):
        got = call(module, "distance_reward", positions[t].clone(), positions[t + 1].clone(),
                   d_r, delta)  # fmt: skip
        expect_array(
            f"distance_reward at step {t + 1} (against FlockingEnv's info['reward_terms']"
            "['distance'])", env_terms[t], got, robot, atol=1e-5, rtol=1e-4,
            hint="R^d_i = delta_d / (n - 1) (S_i,t-1 - S_i,t): the drop in the potential",
        )  # fmt: skip
    total = env_terms.sum(0)
    n = cfg.n_agents
    start = spacing_potential_loop(positions[0], d_r)
    end = spacing_potential_loop(positions[-1], d_r)
    telescoped = delta / (n - 1) * (start - end)
    gap = float((total.double() - telescoped).abs().max())
    return (
        f"your R^d matches the environment's at every step. Summed over the {POTENTIAL_STEPS} "
        f"steps, robot 0 of env 0 collected {fmt(float(total[0, 0]))}; delta_d / (n - 1) "
        f"(S_0 - S_T) = {fmt(float(telescoped[0, 0]))} (largest difference over all robots "
        f"{fmt(gap)}): a potential reward telescopes, so its return depends only on where the "
        "episode starts and ends, not on the path between."
    )
