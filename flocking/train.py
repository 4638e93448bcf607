"""Train a flocking policy with PPO: ``python -m flocking.train --scheme simple|gibbs ...``.

One run = one method (reward scheme, policy, critic), one training configuration (robots,
obstacles) and one seed. It writes ``runs/<name>/``::

    run.json          the run's full configuration (TrainConfig, FlockingConfig, PPOConfig, policy)
    checkpoint.pt     the latest checkpoint: policy, optimiser, counters, RNG state, metrics so far
    policy.pt         the final policy alone (state_dict + its config), what evaluation loads
    metrics.csv       one row per PPO iteration: steps, time, return, success rate, flocking order,
                      tracking distance of the episodes finished in it, losses, reward terms
    training.rrd      the learning curves (Figure 6.1), a Rerun recording

and prints a progress line per iteration (iteration, agent-steps, agent-steps/s, metrics, time
left). Every episode starts from a seeded reset, seed ``train_seed(seed, k)`` for the k-th round of
episodes, always below ``flocking.evaluation.EVALUATION_SEED``, so no evaluation episode is seen in
training. Checkpoints are written at episode boundaries (``checkpoint_every`` rounds), so a killed
run resumes from its last checkpoint (run the same command again) and ends with the same numbers
as an uninterrupted run. A checkpoint of another configuration is refused, naming the fields that
differ; a damaged ``checkpoint.pt`` or ``policy.pt`` (empty, truncated, corrupted, keys missing) is
refused naming the file. ``--fresh`` ignores the checkpoint but refuses a directory that holds a
finished run (``policy.pt``) unless ``--overwrite``, which deletes the old run's files first, and
`load_policy` refuses a ``policy.pt`` whose description is not the directory's ``run.json`` (files
of two runs), so no evaluation scores another run's policy. ``--name`` is one directory name inside
``--runs``. A NaN or infinite loss stops the run with a message; the last good checkpoint stays.

The metrics per episode are those of the tables (``flocking.evaluation``): success rate (Def. 6.1),
flocking order (Def. 6.2, neighbourhoods of radius ``interaction_range``) and the tracking distance
(mean distance to the target over the second half of the episode), here of the training episodes
(sampled actions). Each reward term's per-robot episode sum is logged too (mean over robots), to
see which term drives learning.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
import typing
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from flocking.config import FlockingConfig
from flocking.controllers import Reynolds
from flocking.energies import GibbsCoefficients
from flocking.env import FlockingEnv, check_device
from flocking.evaluation import EVALUATION_SEED
from flocking.metrics import neighbour_alignment
from flocking.policies import AttentionPolicy, MLPPolicy, policy_from_config, simple_obs_scale
from flocking.rewards import GibbsReward, RewardScheme, SimpleReward
from rl.ppo import PPO, NonFiniteLossError, PPOConfig

__all__ = [
    "EpisodeMetricsEnv",
    "RunError",
    "TrainConfig",
    "load_policy",
    "main",
    "train",
    "train_seed",
]

BASES = ("none", "reynolds")  # the controllers a residual policy can correct
ROUND_SEEDS = 10_000  # rounds of episodes per training seed before seeds would collide


def train_seed(seed: int, round_index: int) -> int:
    """Seed of the k-th round of training episodes: ``seed · 10000 + k`` (< EVALUATION_SEED)."""
    if not 0 <= round_index < ROUND_SEEDS:
        raise ValueError(f"round {round_index} outside [0, {ROUND_SEEDS}): too many episodes")
    s = seed * ROUND_SEEDS + round_index
    if s >= EVALUATION_SEED:
        raise ValueError(
            f"training seed {seed} would reach the evaluation seeds ({EVALUATION_SEED}); "
            f"use a seed below {EVALUATION_SEED // ROUND_SEEDS}"
        )
    return s


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (the CLI's arguments)."""

    scheme: str = "gibbs"  # reward scheme: "simple" (§5.1.1) or "gibbs" (§5.2.4)
    policy: str = "attention"  # "mlp" (§5.1.2) or "attention" (§5.2.5)
    agents: int = 10
    obstacles: int = 20
    # Ours: a mix of (robots, obstacles) configurations for one size-agnostic (shared) policy; the
    # k-th round of episodes runs mix[k % len(mix)]. Empty: train on (agents, obstacles) only.
    mix: tuple[tuple[int, int], ...] = ()
    seed: int = 0
    n_envs: int = 32
    agent_steps: int = 20_000_000  # training budget, counted per robot
    critic: str = "local"  # "local" (DTDE) or "central" (CTDE, Chapter 7)
    shared: bool = True  # one network for every robot (False: per-robot parameters)
    coefficients: str = "tuned"  # Gibbs energies: "report" (GibbsCoefficients()) or "tuned"
    simple_constants: str = "report"  # simple scheme: "report" (§6.1) or "tuned"
    hidden: tuple[int, ...] = (64, 64)
    embed_dim: int = 64
    episode_length: int = 500  # T (report §6.1); shorter only for tests
    checkpoint_every: int = 2  # rounds of episodes between checkpoints
    ppo: dict[str, Any] = field(default_factory=dict)  # PPOConfig overrides
    # Residual actions (issue 21): "reynolds" makes the action a bounded correction of Reynolds'
    # (FlockingEnv(base=...), |δ| <= residual_bound per component), the MLP's mean starting at 0.
    base: str = "none"
    residual_bound: float = 1.0
    # Overrides of the Gibbs reward (issue 21's reward ablations): GibbsCoefficients fields and
    # GibbsReward's contact_energy, alignment_energy, tracking_floor, form; e.g. tracking_floor=False
    gibbs: dict[str, Any] = field(default_factory=dict)
    init_std: float = 1.0  # the Gaussian MLP's σ at initialisation (MLPPolicy(init_std=...))

    def __post_init__(self) -> None:
        choices = {
            "scheme": ("simple", "gibbs"),
            "policy": ("mlp", "attention"),
            "critic": ("local", "central"),
            "coefficients": ("report", "tuned"),
            "simple_constants": ("report", "tuned"),
            "base": BASES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in (
            "agents",
            "n_envs",
            "agent_steps",
            "checkpoint_every",
            "embed_dim",
            "episode_length",
        ):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if not isinstance(self.obstacles, int) or self.obstacles < 0:
            raise ValueError(f"obstacles must be an int >= 0, got {self.obstacles!r}")
        train_seed(self.seed, 0)  # refuses seeds that reach the evaluation seeds
        for pair in self.mix:
            if (
                len(pair) != 2
                or not all(isinstance(x, int) and x >= 0 for x in pair)
                or pair[0] < 1
            ):
                raise ValueError(f"mix entries must be (robots >= 1, obstacles >= 0), got {pair!r}")
        if self.mix and not self.shared:
            raise ValueError("a mix of flock sizes needs one shared policy (shared=True)")
        if self.base != "none" and self.policy != "mlp":
            raise ValueError(
                f"base={self.base!r} (residual actions) needs the continuous MLP policy, "
                f"got policy={self.policy!r}"
            )
        for name in ("residual_bound", "init_std"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or v <= 0
            ):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        unknown = set(self.ppo) - {f.name for f in dataclasses.fields(PPOConfig)}
        if unknown:
            raise ValueError(f"unknown PPO settings {sorted(unknown)}")
        unknown = set(self.gibbs) - set(GIBBS_OVERRIDES)
        if unknown:
            raise ValueError(
                f"unknown Gibbs reward settings {sorted(unknown)}; known: {sorted(GIBBS_OVERRIDES)}"
            )
        if self.gibbs and self.scheme != "gibbs":
            raise ValueError(f"Gibbs reward settings need scheme='gibbs', got {self.scheme!r}")

    # ------------------------------------------------------------------ derived
    @property
    def actions(self) -> str:
        return "discrete" if self.policy == "attention" else "continuous"

    @property
    def observations(self) -> str:
        return "neighbourhood" if self.policy == "attention" else "vector"

    def flocking_config(self) -> FlockingConfig:
        cfg = FlockingConfig(
            n_agents=self.agents, n_obstacles=self.obstacles, episode_length=self.episode_length
        )
        if self.scheme == "simple" and self.simple_constants == "tuned":
            cfg = dataclasses.replace(cfg, **TUNED_SIMPLE)
        return cfg

    def gibbs_coefficients(self) -> GibbsCoefficients | None:
        if self.scheme != "gibbs":
            return None
        return GibbsCoefficients() if self.coefficients == "report" else TUNED_GIBBS

    def ppo_config(self) -> PPOConfig:
        defaults = dict(DEFAULT_PPO)
        defaults.update(self.ppo)
        return PPOConfig(**defaults)

    def configurations(self) -> tuple[tuple[int, int], ...]:
        """The (robots, obstacles) pairs trained on, one per round in turn."""
        return self.mix or ((self.agents, self.obstacles),)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        d["mix"] = [list(p) for p in self.mix]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        d = dict(d)
        d["hidden"] = tuple(d.get("hidden", (64, 64)))
        d["mix"] = tuple(tuple(p) for p in d.get("mix", ()))
        return cls(**d)


# PPO settings for flocking (the report gives only α = 5e-4 and γ = 0.99, §6.1). n_steps divides
# T = 500 so that iterations end at episode boundaries (checkpoints, seeded resets).
DEFAULT_PPO: dict[str, Any] = dict(
    n_steps=100,
    gamma=0.99,
    gae_lambda=0.95,
    learning_rate=5e-4,
    update_epochs=4,
    n_minibatches=4,
    ent_coef=0.01,
    max_grad_norm=0.5,
    normalize_rewards=True,
)

# Ours: the simple scheme with its defects fixed (see the learning issue's first try): d_r = 0.1 is
# contact distance for two robots of radius 0.05, so R^d paid robots for touching; 0.35 keeps a gap.
TUNED_SIMPLE: dict[str, Any] = dict(desired_distance=0.35, delta_d=0.1, delta_c=2.0, delta_p=3.0)

# Ours, the Gibbs energies tuned for learning (see GibbsCoefficients for each meaning); the report's
# values are GibbsCoefficients() and train with --coefficients report. Why each change:
# - d_r 0.6 -> 0.3, c_p1 0.03 -> 0.05, c_p2 1 -> 8: with the report's well (c_p2 d_r < ln 2) two
#   touching robots cost less than two far apart; here contact (d = 0.1) costs 0.73 above the plateau
#   and the well sits at 0.3 m, the spacing of a flock packed around its target.
# - c_o1 0.05 -> 0.3, c_o2 10 -> 20: touching an obstacle costs 12, one gap of 0.05 m costs 0.9.
# - contact energy 20 (GibbsReward(contact_energy=...)): every contact, the event Def. 6.1 counts
#   (with 5, robot-robot contacts stayed at about one step per robot and episode).
# - alignment energy 0.1 (GibbsReward(alignment_energy=...)): heading disagreement with neighbours
#   (0.5 was worse in a 10M-step trial: more contacts at both sizes).
# - tracking floor (GibbsReward(tracking_floor=True)): no pull within c_t2 = 0.6 m of the target,
#   so a flock of 30 does not pile onto it.
# - reward log r_i = -E_i (GibbsReward(form="log")): exp(-E) in (0, 1] caps what a contact can cost
#   at one step's reward (about 0.7); the log keeps the energies' scale (first try: success ~0.45).
TUNED_GIBBS = GibbsCoefficients(d_r=0.3, c_p1=0.05, c_p2=8.0, c_t1=0.2, c_o1=0.3, c_o2=20.0)
TUNED_CONTACT_ENERGY = 20.0
TUNED_ALIGNMENT_ENERGY = 0.1
TUNED_TRACKING_FLOOR = True
TUNED_FORM = "log"


# What TrainConfig.gibbs may override, and each value's type
GIBBS_OVERRIDES: dict[str, type] = {
    **{f.name: float for f in dataclasses.fields(GibbsCoefficients)},
    "contact_energy": float,
    "alignment_energy": float,
    "tracking_floor": bool,
    "form": str,
    "isolation_energy": float,
}


class EpisodeMetricsEnv:
    """A `FlockingEnv` that also measures every finished episode (a `TorchVecEnv` for ``rl.ppo``).

    Per environment it accumulates the robots' collisions, the flocking order of each step
    (Definition 6.2's time average over the steps where some robot has a neighbour), the distance
    to the target over the second half of the episode, and each reward term's per-robot sum.
    ``pop_finished()`` returns the finished episodes' means since the last call.
    """

    def __init__(self, env: FlockingEnv) -> None:
        self.env = env
        self.n_envs = env.n_envs
        self._finished: list[dict[str, float]] = []
        self._zero()

    def _zero(self, mask: Tensor | None = None) -> None:
        env = self.env
        E, N, dev = env.n_envs, env.n_agents, env.device
        if mask is None:
            self._collided = torch.zeros(E, N, dtype=torch.bool, device=dev)
            self._order_sum = torch.zeros(E, device=dev)
            self._order_steps = torch.zeros(E, device=dev)
            self._track_sum = torch.zeros(E, device=dev)
            self._track_steps = torch.zeros(E, device=dev)
            self._terms: dict[str, Tensor] = {}
            return
        self._collided[mask] = False
        for t in (self._order_sum, self._order_steps, self._track_sum, self._track_steps):
            t[mask] = 0.0
        for t in self._terms.values():
            t[mask] = 0.0

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        out = self.env.reset(seed=seed, options=options)
        self._zero()
        return out

    def step(self, actions: Tensor, **kwargs: Any) -> tuple[Any, Tensor, Tensor, Tensor, dict]:
        obs, rew, term, trunc, info = self.env.step(actions, **kwargs)
        self._collided |= info["collisions"]
        # Def. 6.2 at this step over the robots with a neighbour (flocking_order's inner average,
        # without its input checks: they would cost a device sync per step)
        per_robot, has = neighbour_alignment(info["velocities"], info["neighbours"])
        n_has = has.sum(-1)
        ok = n_has > 0
        self._order_sum += (per_robot * has).sum(-1) / n_has.clamp_min(1)
        self._order_steps += ok.float()
        late = info["step"] > self.env.config.episode_length // 2
        d = torch.linalg.vector_norm(
            info["positions"] - info["target_position"].unsqueeze(1), dim=-1
        ).mean(-1)
        self._track_sum += torch.where(late, d, 0.0)
        self._track_steps += late.float()
        for name, value in info["reward_terms"].items():
            acc = self._terms.setdefault(name, torch.zeros_like(value))
            acc += value
        if info["final_observations"] is not None:  # the env's own "some episode ended" (no sync)
            self._record(term | trunc)
        return obs, rew, term, trunc, info

    def _record(self, done: Tensor) -> None:
        d = done
        n = int(d.sum())
        row = {
            "episodes": float(n),
            "success": float((~self._collided[d]).float().mean()),
            "order": float(
                (self._order_sum[d] / self._order_steps[d].clamp_min(1))[
                    self._order_steps[d] > 0
                ].mean()
            )
            if bool((self._order_steps[d] > 0).any())
            else math.nan,
            "tracking": float((self._track_sum[d] / self._track_steps[d].clamp_min(1)).mean()),
        }
        for name, acc in self._terms.items():
            per_robot = acc[d]  # [n, N] episode sums
            row[f"term_{name}"] = float(per_robot.mean())
            row[f"term_{name}_std"] = float(per_robot.std()) if per_robot.numel() > 1 else 0.0
        self._finished.append(row)
        self._zero(d)

    def pop_finished(self) -> dict[str, float]:
        """Episode-weighted means of the episodes finished since the last call ({} if none)."""
        rows, self._finished = self._finished, []
        if not rows:
            return {}
        total = sum(r["episodes"] for r in rows)
        out = {"episodes": total}
        for key in rows[0]:
            if key == "episodes":
                continue
            vals = [(r[key], r["episodes"]) for r in rows if not math.isnan(r.get(key, math.nan))]
            w = sum(n for _, n in vals)
            out[key] = sum(v * n for v, n in vals) / w if w else math.nan
        return out


def make_base(name: str, flock: FlockingConfig) -> Reynolds | None:
    """The controller a residual policy corrects (``TrainConfig.base``), or None for ``"none"``."""
    if name not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {name!r}")
    return Reynolds.from_config(flock) if name == "reynolds" else None


def build_policy(cfg: TrainConfig, flock: FlockingConfig) -> torch.nn.Module:
    common: dict[str, Any] = dict(critic=cfg.critic, shared=cfg.shared)
    if not cfg.shared:
        common["n_agents"] = cfg.agents
    if cfg.policy == "mlp" and cfg.base != "none":
        # the observation ends with the controller's action b_i, scaled by the bound as the
        # other inputs are; the correction's mean starts at exactly 0 (the controller itself)
        scale = torch.cat((simple_obs_scale(flock), torch.full((2,), 1 / flock.action_bound)))
        policy = MLPPolicy(
            obs_dim=flock.simple_observation_dim + 2,
            obs_scale=scale,
            hidden=cfg.hidden,
            init_std=cfg.init_std,
            **common,
        )
        last = policy.actor[-1]
        with torch.no_grad():
            last.weight[..., : policy.action_dim, :] = 0.0
            last.bias[..., : policy.action_dim] = 0.0
        return policy
    if cfg.policy == "mlp":
        return MLPPolicy.for_config(flock, hidden=cfg.hidden, init_std=cfg.init_std, **common)
    return AttentionPolicy.for_config(flock, embed_dim=cfg.embed_dim, hidden=cfg.hidden, **common)


def make_reward(cfg: TrainConfig, flock: FlockingConfig) -> RewardScheme:
    """The run's reward scheme: the simple one (its constants are in ``flock``) or Gibbs, with
    the run's overrides (``cfg.gibbs``) applied."""
    if cfg.scheme == "simple":
        return SimpleReward(flock)
    coefficients = cfg.gibbs_coefficients()
    assert coefficients is not None
    options: dict[str, Any] = {}
    if cfg.coefficients == "tuned":
        options = dict(
            contact_energy=TUNED_CONTACT_ENERGY,
            alignment_energy=TUNED_ALIGNMENT_ENERGY,
            tracking_floor=TUNED_TRACKING_FLOOR,
            form=TUNED_FORM,
        )
    fields = {f.name for f in dataclasses.fields(GibbsCoefficients)}
    coefficients = replace(coefficients, **{k: v for k, v in cfg.gibbs.items() if k in fields})
    options.update({k: v for k, v in cfg.gibbs.items() if k not in fields})
    return GibbsReward(flock, coefficients, **options)


def flocking_from_description(description: dict[str, Any]) -> FlockingConfig:
    """The run's scenario (``run.json``'s ``"flocking"``) as the FlockingConfig it trained in:
    JSON's lists back to tuples, fields a later version added at their defaults."""
    fields = {f.name for f in dataclasses.fields(FlockingConfig)}
    recorded = {
        k: tuple(v) if isinstance(v, list) else v
        for k, v in description["flocking"].items()
        if k in fields
    }
    return FlockingConfig(**recorded)


def reward_from_description(
    description: dict[str, Any], n_agents: int, n_obstacles: int
) -> RewardScheme:
    """The reward a run trained on, rebuilt from its ``run.json`` (not from today's defaults):
    the scheme, the run's scenario constants (the simple scheme's δ's, d_r), and for the Gibbs
    scheme its coefficients, contact and alignment energies, tracking floor and form; for a flock
    of ``n_agents`` robots among ``n_obstacles`` obstacles."""
    flock = replace(
        flocking_from_description(description), n_agents=n_agents, n_obstacles=n_obstacles
    )
    if description["train"]["scheme"] == "simple":
        return SimpleReward(flock)
    options = {
        name: description[key]
        for name, key in (
            ("contact_energy", "contact_energy"),
            ("form", "reward_form"),
            ("alignment_energy", "alignment_energy"),
            ("tracking_floor", "tracking_floor"),
            ("isolation_energy", "isolation_energy"),
        )
        if description.get(key) is not None
    }
    return GibbsReward(flock, GibbsCoefficients(**description["gibbs_coefficients"]), **options)


def make_env(
    cfg: TrainConfig,
    n_envs: int | None = None,
    device: str = "cpu",
    flock: FlockingConfig | None = None,
    seed: int | None = None,
) -> FlockingEnv:
    """The run's environment (``flock`` overrides robots/obstacles, e.g. for evaluation)."""
    flock = cfg.flocking_config() if flock is None else flock
    return FlockingEnv(
        flock,
        n_envs or cfg.n_envs,
        make_reward(cfg, flock),
        device,
        seed=train_seed(cfg.seed, 0) if seed is None else seed,
        actions=cfg.actions,
        observations=cfg.observations,
        base=make_base(cfg.base, flock),
        residual_bound=cfg.residual_bound,
    )


def _run_description(cfg: TrainConfig, policy: torch.nn.Module) -> dict[str, Any]:
    flock = cfg.flocking_config()
    coeffs = cfg.gibbs_coefficients()
    scheme = make_reward(cfg, flock)
    return {
        "train": cfg.to_dict(),
        "flocking": json.loads(json.dumps(dataclasses.asdict(flock))),
        "gibbs_coefficients": None if coeffs is None else dataclasses.asdict(coeffs),
        **{
            key: getattr(scheme, attr, None)
            for key, attr in (
                ("contact_energy", "contact_energy"),
                ("reward_form", "form"),
                ("alignment_energy", "alignment_energy"),
                ("tracking_floor", "tracking_floor"),
                ("isolation_energy", "isolation_energy"),
            )
        },
        "ppo": dataclasses.asdict(cfg.ppo_config()),
        "policy": policy.policy_config(),  # type: ignore[operator]
    }


def _differences(
    a: Any, b: Any, prefix: str = "", labels: tuple[str, str] = ("now", "checkpoint")
) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _differences(a.get(k), b.get(k), f"{prefix}{k}.", labels)
        return out
    return [] if a == b else [f"{prefix.rstrip('.')}: {labels[1]} {b!r}, {labels[0]} {a!r}"]


class RunError(ValueError):
    """A run directory that cannot be used as asked: a damaged ``checkpoint.pt`` or ``policy.pt``,
    a checkpoint of another configuration, files of two different runs, a finished run that
    ``--fresh`` would overwrite. The message names the file and what to do."""


# what each file of a run must hold (key: type), checked on loading
CHECKPOINT_KEYS: dict[str, type | tuple[type, ...]] = {
    "run": str,
    "trainer": dict,
    "rows": str,
    "wall_s": (float, int),
}
POLICY_KEYS: dict[str, type | tuple[type, ...]] = {"policy": dict, "config": str}
# the files a run writes (removed by --fresh --overwrite before the new run starts)
RUN_FILES = ("policy.pt", "checkpoint.pt", "metrics.csv", "training.rrd", "episode.rrd")


def _reason(exc: BaseException) -> str:
    """A short reason for a failed load, without torch's advice (it may suggest unsafe loading)."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if not text or "weights_only" in text or len(text) > 200:
        return type(exc).__name__
    return f"{type(exc).__name__}: {text}"


def _load_run_file(
    path: Path, keys: dict[str, type | tuple[type, ...]], remedy: str, device: str = "cpu"
) -> dict[str, Any]:
    """``torch.load(path, weights_only=True)`` of a run's file onto ``device`` (a checkpoint onto
    the CPU: loading puts its tensors where the run lives, so a run saved on a GPU resumes on
    any device), checked to hold ``keys``; a damaged file (empty, truncated, corrupted, not a
    dict, keys missing) is a RunError naming it, as is one that cannot be opened."""
    try:
        f = path.open("rb")
    except OSError as exc:
        raise RunError(f"{path} cannot be read ({exc.strerror or type(exc).__name__})") from None
    with f:
        if os.fstat(f.fileno()).st_size == 0:
            raise RunError(f"{path} is damaged: the file is empty; {remedy}")
        try:
            blob = torch.load(f, weights_only=True, map_location=device)
        except Exception as exc:  # torch raises many kinds (UnpicklingError, RuntimeError, ...)
            raise RunError(
                f"{path} is damaged: it is not a readable torch file ({_reason(exc)}); {remedy}"
            ) from None
    if not isinstance(blob, dict):
        raise RunError(f"{path} is damaged: it holds a {type(blob).__name__}, not a dict; {remedy}")
    missing = sorted(k for k in keys if k not in blob)
    if missing:
        raise RunError(f"{path} is damaged: it lacks {missing}; {remedy}")
    for key, kind in keys.items():
        if not isinstance(blob[key], kind) or isinstance(blob[key], bool):
            raise RunError(
                f"{path} is damaged: its {key!r} is a {type(blob[key]).__name__}; {remedy}"
            )
    return blob


def _json_field(blob: dict[str, Any], key: str, kind: type, path: Path, remedy: str) -> Any:
    try:
        value = json.loads(blob[key])
    except ValueError:
        raise RunError(f"{path} is damaged: its {key!r} is not valid JSON; {remedy}") from None
    if not isinstance(value, kind):
        raise RunError(
            f"{path} is damaged: its {key!r} holds a {type(value).__name__}, not a "
            f"{kind.__name__}; {remedy}"
        )
    return value


def _fresh_start(out: Path, overwrite: bool) -> None:
    """``--fresh``: refuse a directory holding a finished run unless ``overwrite``; with it,
    remove the old run's files first (a killed new run then never sits beside the old policy)."""
    if (out / "policy.pt").exists() and not overwrite:
        raise RunError(
            f"{out} holds a finished run ({out / 'policy.pt'}); --fresh would start another run "
            "beside it. Give another --name, or add --overwrite to delete the old run's files"
        )
    if overwrite:
        for name in RUN_FILES:  # the policy and checkpoint first: nothing of the old run resumes
            (out / name).unlink(missing_ok=True)


def _save_atomic(obj: Any, path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


CSV_HEAD = [
    "iteration",
    "agent_steps",
    "wall_s",
    "agent_steps_per_s",
    "episodes",
    "mean_return",
    "success",
    "order",
    "tracking",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "lr",
]


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    keys = list(CSV_HEAD)
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in keys})


def write_learning_curves(path: Path, rows: list[dict[str, Any]], name: str) -> Path:
    """Figure 6.1's learning curves (and success, order, tracking) as a Rerun recording."""
    import numpy as np
    import rerun as rr
    import rerun.blueprint as rrb

    from flocking.render import start_recording

    series = ["mean_return", "success", "order", "tracking"]
    blueprint = rrb.Blueprint(
        rrb.Grid(*[rrb.TimeSeriesView(origin=f"/training/{s}", name=s) for s in series]),
        rrb.TimePanel(state="collapsed"),
    )
    rec = start_recording(f"gibbs_marl_training_{name}", path, blueprint)
    steps = np.array([int(r["agent_steps"]) for r in rows], dtype=np.int64)
    for s in series:
        vals = np.array([float(r.get(s, math.nan) or math.nan) for r in rows])
        ok = ~np.isnan(vals)
        if not ok.any():
            continue
        rec.log(f"training/{s}", rr.SeriesLines(names=s), static=True)
        rec.send_columns(
            f"training/{s}",
            indexes=[rr.TimeColumn("agent_steps", sequence=steps[ok])],
            columns=rr.Scalars.columns(scalars=vals[ok]),
        )
    rec.flush()
    rec.disconnect()
    return path


def iterations(cfg: TrainConfig) -> int:
    """The run's PPO iterations: its budget in whole rounds of episodes (at least one round)."""
    ppo_cfg = cfg.ppo_config()
    T = cfg.episode_length
    per_round = max(T // ppo_cfg.n_steps, 1)
    mean_agents = sum(n for n, _ in cfg.configurations()) / len(cfg.configurations())
    return max(
        per_round,
        math.ceil(cfg.agent_steps / (ppo_cfg.n_steps * cfg.n_envs * mean_agents) / per_round)
        * per_round,
    )


def train(
    cfg: TrainConfig,
    out_dir: str | Path,
    *,
    device: str = "cpu",
    resume: bool = True,
    log: Any = print,
    stop_after: int | None = None,
    snapshot: bool = False,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Train (or resume) the run ``cfg`` into ``out_dir``; returns the last metrics row.

    ``resume=False`` (``--fresh``) ignores an existing checkpoint but refuses a directory holding
    a finished run (``policy.pt``) unless ``overwrite``, which deletes the old run's files first.
    A damaged checkpoint, or one of another configuration, is a `RunError` naming it.

    ``stop_after`` ends the process's work after that many iterations *of this call* (tests use it
    to simulate a killed run; the checkpoint then is the last one written). With ``snapshot`` a
    run stopped so also writes its policy so far to ``policy.pt`` (`flocking.tune` scores trials
    between pieces; the finished run overwrites it).
    """
    out = Path(out_dir)
    if overwrite and resume:
        raise ValueError("overwrite=True deletes a finished run: it needs resume=False (--fresh)")
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        _fresh_start(out, overwrite)
    flock = cfg.flocking_config()
    torch.manual_seed(cfg.seed)
    envs = [
        EpisodeMetricsEnv(
            make_env(cfg, device=device, flock=replace(flock, n_agents=n, n_obstacles=o))
        )
        for n, o in cfg.configurations()
    ]
    env = envs[0]
    policy = build_policy(cfg, flock).to(device)
    ppo_cfg = cfg.ppo_config()
    T = flock.episode_length
    if T % ppo_cfg.n_steps:
        raise ValueError(f"n_steps = {ppo_cfg.n_steps} must divide the episode length T = {T}")
    per_round = T // ppo_cfg.n_steps  # iterations per round of episodes
    total = iterations(cfg)
    ppo = PPO(env, policy, ppo_cfg, total_iterations=total, device=device)
    description = _run_description(cfg, policy)
    ckpt_path = out / "checkpoint.pt"
    rows: list[dict[str, Any]] = []
    wall = 0.0
    if resume and ckpt_path.exists():
        remedy = (
            "it cannot be resumed: run again with --fresh"
            + (" --overwrite" if (out / "policy.pt").exists() else "")
            + " to start the run over (or delete it)"
        )
        ckpt = _load_run_file(ckpt_path, CHECKPOINT_KEYS, remedy)
        diff = _differences(description, _json_field(ckpt, "run", dict, ckpt_path, remedy))
        if diff:
            raise RunError(
                f"{ckpt_path} is from another configuration; differences: " + "; ".join(diff)
            )
        rows = _json_field(ckpt, "rows", list, ckpt_path, remedy)
        wall = float(ckpt["wall_s"])
        try:
            ppo.load_state_dict(ckpt["trainer"])
        except Exception as exc:  # a trainer state that does not fit its own description
            raise RunError(
                f"{ckpt_path} is damaged: its trainer state does not load ({_reason(exc)}); "
                + remedy
            ) from None
        log(f"resumed {out} at iteration {ppo.iteration}/{total}")
    elif resume and (out / "policy.pt").exists():  # a finished run without its checkpoint
        remedy = "give another --name, or start over with --fresh --overwrite"
        old = _load_run_file(out / "policy.pt", POLICY_KEYS, remedy)
        diff = _differences(
            description, _json_field(old, "config", dict, out / "policy.pt", remedy)
        )
        if diff:
            raise RunError(
                f"{out / 'policy.pt'} is a finished run of another configuration; differences: "
                + "; ".join(diff)
                + f"; {remedy}"
            )
    (out / "run.json").write_text(json.dumps(description, indent=2))
    done_here = 0
    while ppo.iteration < total:
        if ppo.iteration % per_round == 0:
            k = ppo.iteration // per_round
            env = envs[k % len(envs)]  # the mix's configuration of this round
            ppo.env = env
            ppo.reset(seed=train_seed(cfg.seed, k))
            env.pop_finished()
        per_iter = ppo_cfg.n_steps * cfg.n_envs * env.env.n_agents
        t0 = time.perf_counter()
        try:
            stats = ppo.train_iteration()
        except NonFiniteLossError as exc:
            log(
                f"stopped at iteration {ppo.iteration}: {exc}. The last good checkpoint is "
                f"{ckpt_path if ckpt_path.exists() else '(none yet)'}"
            )
            raise
        dt = time.perf_counter() - t0
        wall += dt
        row: dict[str, Any] = {
            "iteration": ppo.iteration,
            "agent_steps": ppo.agent_steps,
            "wall_s": round(wall, 3),
            "agent_steps_per_s": round(per_iter / dt, 1),
            "robots": env.env.n_agents,
            "obstacles": env.env.config.n_obstacles,
        }
        ep = env.pop_finished()
        row["episodes"] = ep.pop("episodes", 0)
        row["mean_return"] = stats.get("episode_return", math.nan) if ep else math.nan
        for k in ("success", "order", "tracking"):
            row[k] = ep.pop(k, math.nan)
        for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "lr"):
            row[k] = stats.get(k, math.nan)
        row.update(ep)
        rows.append(row)
        left = (total - ppo.iteration) * wall / max(len(rows), 1)
        log(
            f"it {ppo.iteration:>5}/{total}  {ppo.agent_steps / 1e6:7.2f}M agent-steps  "
            f"{per_iter / dt / 1e3:6.1f}k/s  return {row['mean_return']:8.2f}  "
            f"success {row['success']:.2f}  order {row['order']:.2f}  "
            f"tracking {row['tracking']:.2f} m  left {left / 60:5.1f} min"
        )
        boundary = ppo.iteration % (per_round * cfg.checkpoint_every) == 0
        if boundary or ppo.iteration == total:
            _save_atomic(
                {
                    "run": json.dumps(description),
                    "trainer": ppo.state_dict(),
                    "rows": json.dumps(rows),
                    "wall_s": wall,
                },
                ckpt_path,
            )
            _write_csv(out / "metrics.csv", rows)
        done_here += 1
        if stop_after is not None and done_here >= stop_after and ppo.iteration < total:
            if snapshot:
                _save_atomic(
                    {"policy": policy.state_dict(), "config": json.dumps(description)},
                    out / "policy.pt",
                )
            return row
    _save_atomic(
        {"policy": policy.state_dict(), "config": json.dumps(description)}, out / "policy.pt"
    )
    _write_csv(out / "metrics.csv", rows)
    write_learning_curves(out / "training.rrd", rows, out.name)
    return rows[-1] if rows else {}


def load_policy(run: str | Path, device: str = "cpu") -> tuple[torch.nn.Module, dict[str, Any]]:
    """The trained policy of ``runs/<name>`` (its ``policy.pt``) and the run's description.

    A damaged ``policy.pt``, or one that is not the run's (its description differs from the
    directory's ``run.json``: files of two runs mixed), is a `RunError` naming the file."""
    path = Path(run) / "policy.pt"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: the run has not finished (or is not a run)")
    device = str(check_device(device))  # not a damaged file where the device is missing
    remedy = "retrain the run (python -m flocking.train with its arguments and --fresh --overwrite)"
    blob = _load_run_file(path, POLICY_KEYS, remedy, device)
    description = _json_field(blob, "config", dict, path, remedy)
    if not isinstance(description.get("policy"), dict):
        raise RunError(f"{path} is damaged: its description lacks the policy's config; {remedy}")
    try:
        policy = policy_from_config(description["policy"]).to(device)
        policy.load_state_dict(blob["policy"])
    except Exception as exc:  # weights that do not fit the policy they describe
        raise RunError(
            f"{path} is damaged: its weights do not load into the policy it describes "
            f"({_reason(exc)}); {remedy}"
        ) from None
    run_json = Path(run) / "run.json"
    if run_json.exists():  # policy.pt describes itself; run.json must be of the same run
        try:
            recorded = json.loads(run_json.read_text())
        except ValueError:
            raise RunError(f"{run_json} is damaged: it is not valid JSON; {remedy}") from None
        diff = _differences(description, recorded, labels=("policy.pt", "run.json"))
        if diff:
            raise RunError(
                f"{path} and {run_json} are of different runs (a run started beside a finished "
                f"one?); differences: "
                + "; ".join(diff[:6])
                + ("; ..." if len(diff) > 6 else "")
                + f". Evaluating it would score another run's policy; {remedy}"
            )
    return policy.eval(), description


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m flocking.train", description=__doc__.splitlines()[0]
    )
    d = TrainConfig()
    p.add_argument("--scheme", choices=("simple", "gibbs"), default=d.scheme)
    p.add_argument("--policy", choices=("mlp", "attention"), default=d.policy)
    p.add_argument("--agents", type=int, default=d.agents)
    p.add_argument("--obstacles", type=int, default=d.obstacles)
    p.add_argument(
        "--mix", default="", help="train one shared policy on a mix, e.g. '10,20 30,50' (per round)"
    )
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--envs", type=int, default=d.n_envs)
    p.add_argument(
        "--agent-steps",
        type=_budget,
        default=d.agent_steps,
        help="budget, e.g. 2e7 (a whole number)",
    )
    p.add_argument("--critic", choices=("local", "central"), default=d.critic)
    p.add_argument("--independent", action="store_true", help="per-robot parameters")
    p.add_argument("--coefficients", choices=("report", "tuned"), default=d.coefficients)
    p.add_argument("--simple-constants", choices=("report", "tuned"), default=d.simple_constants)
    p.add_argument("--hidden", type=int, nargs="+", default=list(d.hidden))
    p.add_argument("--embed-dim", type=int, default=d.embed_dim)
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every)
    p.add_argument("--episode-length", type=int, default=d.episode_length, help="T (tests only)")
    p.add_argument("--ppo", nargs="*", default=[], help="PPOConfig overrides, e.g. ent_coef=0.01")
    p.add_argument(
        "--base", choices=BASES, default=d.base, help="residual policy: correct this controller"
    )
    p.add_argument("--residual-bound", type=float, default=d.residual_bound)
    p.add_argument(
        "--gibbs",
        nargs="*",
        default=[],
        help="Gibbs reward overrides, e.g. tracking_floor=False c_t2=0.3 alignment_energy=0.5",
    )
    p.add_argument("--init-std", type=float, default=d.init_std, help="MLP σ at initialisation")
    p.add_argument("--name", default=None, help="run directory name (default: from the args)")
    p.add_argument("--runs", default="runs", help="parent directory of the run")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument(
        "--fresh",
        action="store_true",
        help="ignore an existing checkpoint (refused where a run has finished, see --overwrite)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="with --fresh: delete a finished run's files (policy.pt, checkpoint.pt, ...) first",
    )
    return p


def _budget(text: str) -> int:
    """``--agent-steps``: a finite whole number >= 1, given as an int or a float (``2e7``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number like 2e7, got {text!r}") from None
    if not math.isfinite(value) or value < 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"must be a finite whole number >= 1, got {text!r}")
    return int(value)


def _check_name(name: str) -> str:
    """``--name``: one plain path component, so that the run stays inside ``--runs``."""
    parts = Path(name).parts
    if (
        not name
        or name in (".", "..")
        or "\0" in name
        or "/" in name
        or (os.altsep is not None and os.altsep in name)
        or os.sep in name
        or len(parts) != 1
        or Path(name).is_absolute()
    ):
        raise ValueError(
            f"--name must be one plain directory name (no '/', '..' or '.'), got {name!r}; "
            "use --runs for the parent directory"
        )
    return name


def _parse_mix(text: str) -> tuple[tuple[int, ...], ...]:
    """``--mix '10,20 30,50'`` -> ((10, 20), (30, 50)); TrainConfig checks the values."""
    try:
        return tuple(tuple(int(x) for x in c.split(",")) for c in text.split())
    except ValueError:
        raise SystemExit(
            f"--mix expects robots,obstacles pairs like '10,20 30,50', got {text!r}"
        ) from None


def _parse_overrides(flag: str, items: list[str], types: dict[str, Any]) -> dict[str, Any]:
    """``--flag NAME=VALUE ...`` typed by ``types`` (a bool is True/False, an int a whole number,
    a float finite, a ``float | None`` also None, a str as given); every refusal names the flag
    and the key."""
    out: dict[str, Any] = {}
    for item in items:
        key, _, value = item.partition("=")
        if key not in types or not value:
            raise SystemExit(
                f"{flag} expects NAME=VALUE with NAME in {sorted(types)}, got {item!r}"
            )
        kind = types[key]
        if value == "None" and kind == (float | None):
            out[key] = None
        elif kind is bool:
            if value not in ("True", "False"):
                raise SystemExit(f"{flag} {key} must be True or False, got {value!r}")
            out[key] = value == "True"
        elif kind is int:
            try:
                out[key] = int(value)
            except ValueError:
                raise SystemExit(f"{flag} {key} must be a whole number, got {value!r}") from None
        elif kind is str:
            out[key] = value
        else:
            try:
                out[key] = float(value)
            except ValueError:
                raise SystemExit(f"{flag} {key} must be a number, got {value!r}") from None
            if not math.isfinite(out[key]):
                raise SystemExit(f"{flag} {key} must be finite, got {value!r}")
    return out


def _parse_ppo(items: list[str]) -> dict[str, Any]:
    """``--ppo NAME=VALUE ...`` as PPOConfig overrides, typed by PPOConfig's fields (``target_kl``
    also None) and checked by PPOConfig with the flocking defaults."""
    out = _parse_overrides("--ppo", items, typing.get_type_hints(PPOConfig))
    try:
        PPOConfig(**{**DEFAULT_PPO, **out})
    except ValueError as exc:
        raise SystemExit(f"--ppo: {exc}") from None
    return out


def _parse_gibbs(items: list[str]) -> dict[str, Any]:
    """``--gibbs NAME=VALUE ...`` as typed overrides of the Gibbs reward (GIBBS_OVERRIDES)."""
    return _parse_overrides("--gibbs", items, GIBBS_OVERRIDES)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(
        scheme=args.scheme,
        policy=args.policy,
        agents=args.agents,
        obstacles=args.obstacles,
        mix=_parse_mix(args.mix),
        seed=args.seed,
        n_envs=args.envs,
        agent_steps=int(args.agent_steps),
        critic=args.critic,
        shared=not args.independent,
        coefficients=args.coefficients,
        simple_constants=args.simple_constants,
        hidden=tuple(args.hidden),
        embed_dim=args.embed_dim,
        checkpoint_every=args.checkpoint_every,
        episode_length=args.episode_length,
        ppo=_parse_ppo(args.ppo),
        base=args.base,
        residual_bound=args.residual_bound,
        gibbs=_parse_gibbs(args.gibbs),
        init_std=args.init_std,
    )


def default_name(cfg: TrainConfig) -> str:
    sizes = "+".join(f"{n}x{o}" for n, o in cfg.configurations())
    parts = [cfg.scheme, cfg.policy, sizes, f"s{cfg.seed}"]
    if cfg.critic == "central":
        parts.insert(2, "central")
    if cfg.base != "none":
        parts.insert(2, f"residual_{cfg.base}")
    return "_".join(parts)


def _check_buildable(cfg: TrainConfig) -> None:
    """What `train` would refuse only after creating the run directory, refused before: each
    configuration's scenario, the reward with its --gibbs overrides, the policy (--hidden), and
    n_steps dividing the episode length (ValueError)."""
    flock = cfg.flocking_config()
    for n, o in cfg.configurations():
        replace(flock, n_agents=n, n_obstacles=o)
    make_reward(cfg, flock)
    build_policy(cfg, flock)
    n_steps = cfg.ppo_config().n_steps
    if cfg.episode_length % n_steps:
        raise ValueError(
            f"--ppo n_steps={n_steps} must divide the episode length "
            f"--episode-length {cfg.episode_length}"
        )
    rounds = iterations(cfg) // (cfg.episode_length // n_steps)
    if rounds > ROUND_SEEDS:  # train_seed would refuse round 10000 after hours of training
        raise ValueError(
            f"--agent-steps {cfg.agent_steps} needs {rounds} rounds of episodes, more than the "
            f"{ROUND_SEEDS} seeds a training seed has; lower --agent-steps or raise --envs"
        )


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    # every argument is checked before any work, each refusal one argparse-style line (exit 2)
    try:
        cfg = config_from_args(args)
        name = _check_name(args.name) if args.name is not None else default_name(cfg)
        check_device(args.device)
        _check_buildable(cfg)
    except SystemExit as exc:  # the --ppo, --gibbs, --mix parsers name their flag
        if not isinstance(exc.code, str):
            raise
        parser.error(exc.code)
    except ValueError as exc:  # TrainConfig's refusals, --name, --device
        parser.error(str(exc))
    if args.threads is not None and args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    if args.overwrite and not args.fresh:
        parser.error("--overwrite deletes a finished run's files: it goes with --fresh")
    for path in (Path(args.runs), Path(args.runs) / name):
        if path.exists() and not path.is_dir():
            parser.error(f"{path} exists and is not a directory (--runs, --name)")
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.runs) / name
    print(f"training {out}: {json.dumps(cfg.to_dict())}", flush=True)
    try:
        last = train(
            cfg,
            out,
            device=args.device,
            resume=not args.fresh,
            overwrite=args.overwrite,
            log=lambda s: print(s, flush=True),
        )
    except NonFiniteLossError:
        return 1
    except RunError as exc:  # a damaged checkpoint, another run's, a finished run (--fresh)
        parser.error(str(exc))
    print(f"done: {out} ({json.dumps(last)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
