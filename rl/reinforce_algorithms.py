"""REINFORCE, REINFORCE with baseline, and synchronous data collection (Sections 3.2.3-3.2.4).

Indexing: the report writes an episode as s_0, a_0, s_1, r_1, a_1, ..., s_{T-1}, a_{T-1}, r_T, so
r_{t+1} is the reward received for a_t. In code ``rewards[t]`` holds r_{t+1}; the return-to-go of
Algorithms 1-2 is::

    g_t = sum_{k=t+1}^{T} gamma^{k-t-1} r_k  =  sum_{j=t}^{T-1} gamma^{j-t} rewards[j]
        = rewards[t] + gamma * g_{t+1},   g_T = 0               (equation 3.2)

Symbols and shapes (Spinning Up style)::

    T          episode length (steps actually taken)
    K          number of synchronous environments (Algorithm 3)
    obs        [T, obs_dim] or [T, K, obs_dim]   s_t (a Discrete observation is one-hot encoded)
    actions    [T] / [T, K] (discrete) or [T, (K,) d] (continuous)          a_t
    rewards    [T] / [T, K]                                                 r_{t+1}
    g          [T] / [T, K]   returns-to-go g_t
    A          [T] / [T, K]   advantages g_t - V(s_t, w)

The three algorithms (each with ``update="per_step"``, as printed, or ``update="episode"``):

* :func:`reinforce` -- Algorithm 1: theta <- theta + alpha g_t grad log pi(a_t|s_t, theta) at every
  t = 0..T-1, each gradient taken at the current (already updated) theta.
* :func:`reinforce_with_baseline` -- Algorithm 2: A = g_t - V(s_t, w);
  theta <- theta + alpha_theta A grad log pi(a_t|s_t, theta); w <- w + alpha_w A grad V(s_t, w).
* :func:`reinforce_batched` -- Algorithm 3: K environments stepped together; at every t the two
  updates use (1/K) sum_k of the per-environment terms.

``update="episode"`` is the common "sum the episode's terms, one step" form: one gradient step
theta <- theta + alpha sum_t g_t grad log pi(a_t|s_t, theta), all gradients at the theta that
collected the episode. It is an unbiased estimate of grad J (Theorem 3.1, for gamma = 1; for
gamma < 1 with ``discount_weight=True``) and costs one backward pass per episode; the per-step
form takes T smaller steps whose later gradients are evaluated at parameters that did not collect
the data, and agrees with it to first order in alpha.

Discounting: the report's update has no gamma^t factor. Sutton and Barto (2018, Section 13.3)
multiply the term for step t by gamma^t; only with it is E[sum_t gamma^t g_t grad log pi] equal to
grad J = sum_s eta(s) sum_a q(s, a) grad pi(a|s) with the discounted eta of Definition 3.10 when
gamma < 1. ``discount_weight=True`` adds the factor; the default follows the report.

Termination and truncation are kept apart (Gymnasium's ``terminated`` / ``truncated``): a terminated
episode's return ends with its last reward (v = 0 at terminal states). A truncated one (a time
limit) would have continued; where a value function exists (Algorithms 2-3) its return is
bootstrapped, g_t = sum_{j=t}^{T-1} gamma^{j-t} rewards[j] + gamma^{T-t} V(s_T, w), unless
``bootstrap_truncated=False``. Algorithm 1 has no value function and treats truncation as the end.

Algorithm 2 sign: the text above it writes w <- w - alpha_w (g - V) grad V, which climbs the
squared error; grad L(w) = -2 (g - V) grad V, so descent is w <- w + alpha_w (g - V) grad V, as
Algorithm 2 prints. Implemented as SGD on 0.5 (g - V(s_t, w))^2 with g fixed.

Algorithm 3 indexing: it writes "receive rewards (r_{t,1} ... r_{t,K})" at step t but sums
g_k = sum_{l=t+1}^{T} gamma^{l-t-1} r_{l,k}; read literally this drops the reward for a_{t,k} and
uses an r_{T,k} never received. As in Algorithms 1-2 the reward received at step t is
r_{t+1,k}, stored in ``rewards[t, k]``.

The plain SGD optimiser (``optimizer="sgd"``) is the update as written; ``optimizer="adam"`` swaps
in Adam with the same learning rates (not in the report; used by the benchmarks).
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from rl._checks import check_count, check_finite, check_positive, check_seed
from rl.policies import GaussianPolicy, SoftmaxPolicy, ValueFunction

__all__ = [
    "History",
    "Settings",
    "Episode",
    "Batch",
    "discounted_returns",
    "collect_episode",
    "collect_synchronous",
    "batch_returns",
    "reinforce",
    "reinforce_with_baseline",
    "reinforce_batched",
]

Policy = SoftmaxPolicy | GaussianPolicy
Update = Literal["per_step", "episode"]


# --------------------------------------------------------------------------------------------
# Training history
# --------------------------------------------------------------------------------------------


@dataclass
class History:
    """What a training run returns.

    Per finished episode: ``episode_returns`` (undiscounted sum of rewards), ``episode_lengths``,
    ``episode_truncated``, ``episode_steps`` (environment steps taken so far, over all
    environments, when the episode's iteration ended). Per iteration (one episode, or one batch
    of K): ``policy_losses`` = mean over terms of -A_t log pi(a_t|s_t) (-g_t log pi without a
    baseline) and ``value_losses`` = mean of 0.5 (g_t - V(s_t, w))^2, both before the update.
    """

    algorithm: str
    episode_returns: list[float] = field(default_factory=list)
    episode_lengths: list[int] = field(default_factory=list)
    episode_truncated: list[bool] = field(default_factory=list)
    episode_steps: list[int] = field(default_factory=list)
    policy_losses: list[float] = field(default_factory=list)
    value_losses: list[float] = field(default_factory=list)
    env_steps: int = 0
    wall_time: float = 0.0
    solved_at_step: int | None = None
    solved_at_time: float | None = None

    def running_mean(self, window: int = 20) -> np.ndarray:
        """Mean of the last ``window`` episode returns after each episode (fewer at the start)."""
        r = np.asarray(self.episode_returns, dtype=float)
        c = np.concatenate([[0.0], np.cumsum(r)])
        i = np.arange(1, len(r) + 1)
        lo = np.maximum(i - window, 0)
        return (c[i] - c[lo]) / (i - lo)

    def best_mean(self, window: int = 20) -> float:
        """The best mean return over ``window`` consecutive episodes (-inf if fewer episodes)."""
        if len(self.episode_returns) < window:
            return -math.inf
        return float(self.running_mean(window)[window - 1 :].max())

    def log_to_rerun(self, rec: Any, path: str, window: int = 20) -> None:
        """Write the learning curve to a Rerun recording: ``{path}/return`` and
        ``{path}/mean_return`` against the timelines ``episode`` and ``env_steps``."""
        import rerun as rr

        n = len(self.episode_returns)
        if n == 0:
            return
        idx = [
            rr.TimeColumn("episode", sequence=np.arange(n)),
            rr.TimeColumn("env_steps", sequence=np.asarray(self.episode_steps)),
        ]
        rec.send_columns(
            f"{path}/return",
            indexes=idx,
            columns=rr.Scalars.columns(scalars=np.asarray(self.episode_returns, float)),
        )
        rec.send_columns(
            f"{path}/mean_return",
            indexes=idx,
            columns=rr.Scalars.columns(scalars=self.running_mean(window)),
        )


class _Tracker:
    """Bookkeeping shared by the three loops: stopping, progress lines, timing."""

    def __init__(
        self,
        history: History,
        target_return: float | None,
        window: int,
        max_env_steps: int | None,
        progress_every: int,
    ) -> None:
        self.h = history
        self.target = target_return
        self.window = int(window)
        self.max_env_steps = max_env_steps
        self.progress_every = int(progress_every)
        self.t0 = time.perf_counter()
        self._next_print = self.progress_every

    def episode(self, ret: float, length: int, truncated: bool) -> None:
        h = self.h
        h.episode_returns.append(float(ret))
        h.episode_lengths.append(int(length))
        h.episode_truncated.append(bool(truncated))
        h.episode_steps.append(h.env_steps)

    def done(self) -> bool:
        """After an iteration: print progress, check the target and the step budget."""
        h = self.h
        h.wall_time = time.perf_counter() - self.t0
        n = len(h.episode_returns)
        if self.progress_every and n >= self._next_print:
            m = float(np.mean(h.episode_returns[-self.window :]))
            print(
                f"[{h.algorithm}] episode {n:6d}  env steps {h.env_steps:8d}  "
                f"mean return (last {self.window}) {m:10.2f}  {h.wall_time:7.1f}s",
                flush=True,
            )
            self._next_print = n + self.progress_every
        if self.target is not None and h.solved_at_step is None and n >= self.window:
            if float(np.mean(h.episode_returns[-self.window :])) >= self.target:
                h.solved_at_step = h.env_steps
                h.solved_at_time = h.wall_time
                return True
        return self.max_env_steps is not None and h.env_steps >= self.max_env_steps


# --------------------------------------------------------------------------------------------
# Validation and encoding
# --------------------------------------------------------------------------------------------


def _check_gamma(gamma: Any) -> float:
    if not (
        isinstance(gamma, numbers.Real) and not isinstance(gamma, bool) and 0.0 <= gamma <= 1.0
    ):
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
    return float(gamma)


def _optimizer(params: Any, lr: float, kind: str) -> torch.optim.Optimizer:
    if kind == "sgd":
        return torch.optim.SGD(params, lr=lr)
    if kind == "adam":
        return torch.optim.Adam(params, lr=lr)
    raise ValueError(f"optimizer must be 'sgd' or 'adam', got {kind!r}")


class _Encoder:
    """Observation -> float32 tensor (one-hot for Discrete), action tensor -> env action."""

    def __init__(self, obs_space: spaces.Space, act_space: spaces.Space, policy: Any) -> None:
        if isinstance(obs_space, spaces.Discrete):
            self.n = int(obs_space.n)
            self.start = int(obs_space.start)
            self.dim = self.n
        elif isinstance(obs_space, spaces.Box):
            self.n = None
            self.obs_shape = tuple(obs_space.shape)
            self.dim = int(np.prod(obs_space.shape))
        else:
            raise ValueError(f"observation space must be Discrete or Box, got {obs_space}")
        if getattr(policy, "obs_dim", None) != self.dim:
            raise ValueError(
                f"policy.obs_dim = {getattr(policy, 'obs_dim', None)} but observations have "
                f"{self.dim} components"
            )
        if isinstance(act_space, spaces.Discrete):
            if not isinstance(policy, SoftmaxPolicy) or policy.n_actions != act_space.n:
                raise ValueError(
                    f"a Discrete({act_space.n}) action space needs a SoftmaxPolicy "
                    f"with n_actions = {act_space.n}"
                )
            self.discrete = True
            self.act_start = int(act_space.start)
        elif isinstance(act_space, spaces.Box):
            d = int(np.prod(act_space.shape))
            if not isinstance(policy, GaussianPolicy) or policy.action_dim != d:
                raise ValueError(
                    f"a Box action space of size {d} needs a GaussianPolicy with action_dim = {d}"
                )
            self.discrete = False
            self.low, self.high, self.shape = act_space.low, act_space.high, act_space.shape
        else:
            raise ValueError(f"action space must be Discrete or Box, got {act_space}")

    def obs(self, o: Any) -> torch.Tensor:
        """[..., dim] float32."""
        if self.n is not None:
            s = np.asarray(o, dtype=np.int64) - self.start
            return torch.nn.functional.one_hot(torch.as_tensor(s), self.n).to(torch.float32)
        a = np.asarray(o, dtype=np.float32)
        batch = a.shape[: a.ndim - len(self.obs_shape)]
        return torch.as_tensor(a.reshape(*batch, self.dim))

    def env_action(self, a: torch.Tensor, batched: bool) -> Any:
        """Discrete: int (or int array); Box: clipped to the space's bounds (log pi uses the
        unclipped sample)."""
        x = a.numpy()
        if self.discrete:
            x = x + self.act_start
            return x.astype(np.int64) if batched else int(x)
        shape = (x.shape[0], *self.shape) if batched else self.shape
        return np.clip(x.reshape(shape), self.low, self.high).astype(np.float32)


def _mask(info: dict, index: int | None = None) -> np.ndarray | None:
    m = info.get("action_mask") if isinstance(info, dict) else None
    if m is None:
        return None
    m = np.asarray(m, dtype=bool)
    return m if index is None else m[index]


def _policy_act(policy: Policy, obs: torch.Tensor, mask: Any, gen: torch.Generator):
    if isinstance(policy, SoftmaxPolicy):
        return policy.act(obs, mask=mask, generator=gen)
    return policy.act(obs, generator=gen)


def _policy_log_prob(policy: Policy, obs: torch.Tensor, actions: torch.Tensor, mask: Any):
    if isinstance(policy, SoftmaxPolicy):
        return policy.log_prob(obs, actions, mask=mask)
    return policy.log_prob(obs, actions)


# --------------------------------------------------------------------------------------------
# Returns-to-go
# --------------------------------------------------------------------------------------------


def discounted_returns(rewards: Any, gamma: float, last_value: Any = 0.0) -> np.ndarray:
    """Returns-to-go g_t = sum_{j=t}^{T-1} gamma^{j-t} rewards[j] + gamma^{T-t} last_value.

    ``rewards`` is [T] or [T, K] (``rewards[t]`` = r_{t+1}); ``last_value`` (scalar or [K]) is the
    bootstrap V(s_T) of a truncated episode (0 when it terminated). Computed backwards by
    g_t = rewards[t] + gamma g_{t+1} (equation 3.2), vectorised over K, in float64.

    >>> discounted_returns([1.0, 1.0, 1.0], 0.5)
    array([1.75, 1.5 , 1.  ])
    >>> discounted_returns([0.0, 0.0], 0.5, last_value=4.0)
    array([2., 1.])
    """
    r = np.asarray(rewards, dtype=np.float64)
    gamma = _check_gamma(gamma)
    if r.ndim not in (1, 2):
        raise ValueError(f"rewards must have shape [T] or [T, K], got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("rewards contain NaN or infinite entries")
    last = check_finite(last_value, "last_value")
    g = np.empty_like(r)
    acc = np.broadcast_to(last, r.shape[1:]).copy()
    for t in range(r.shape[0] - 1, -1, -1):
        acc = r[t] + gamma * acc
        g[t] = acc
    return g


# --------------------------------------------------------------------------------------------
# Data collection
# --------------------------------------------------------------------------------------------


@dataclass
class Episode:
    """One episode s_0, a_0, r_1, ..., s_{T-1}, a_{T-1}, r_T (plus s_T, for bootstrapping)."""

    obs: torch.Tensor  # [T, obs_dim]
    actions: torch.Tensor  # [T] or [T, d]
    rewards: np.ndarray  # [T], rewards[t] = r_{t+1}
    masks: np.ndarray | None  # [T, n_actions] action masks, if the env gives them
    final_obs: torch.Tensor  # [obs_dim], s_T
    terminated: bool
    truncated: bool

    def __len__(self) -> int:
        return len(self.rewards)


def collect_episode(
    env: gym.Env,
    policy: Policy,
    generator: torch.Generator,
    seed: int | None = None,
    max_steps: int | None = None,
    encoder: _Encoder | None = None,
) -> Episode:
    """Run pi in ``env`` until terminated or truncated (or ``max_steps``, counted as truncated).

    >>> import gymnasium as gym, rl
    >>> env = gym.make("gibbs_marl/TreasureHunt-v0")
    >>> ep = collect_episode(env, SoftmaxPolicy.tabular(4, 4), torch.Generator().manual_seed(0), 0)
    >>> ep.obs.shape[1], ep.terminated or ep.truncated, len(ep) <= 10
    (4, True, True)
    """
    enc = encoder or _Encoder(env.observation_space, env.action_space, policy)
    o, info = env.reset(seed=seed)
    obs, acts, rews, masks = [], [], [], []
    terminated = truncated = False
    with torch.no_grad():
        while not (terminated or truncated):
            x = enc.obs(o)
            m = _mask(info)
            a, _ = _policy_act(policy, x, m, generator)
            o, r, terminated, truncated, info = env.step(enc.env_action(a, batched=False))
            obs.append(x)
            acts.append(a)
            rews.append(float(r))
            masks.append(m)
            if max_steps is not None and len(rews) >= max_steps and not terminated:
                truncated = True
    mask_arr = None if masks[0] is None else np.stack(masks)
    return Episode(
        torch.stack(obs),
        torch.stack(acts),
        np.asarray(rews),
        mask_arr,
        enc.obs(o),
        bool(terminated),
        bool(truncated) and not terminated,
    )


@dataclass
class Batch:
    """One synchronous round of Algorithm 3: each of K environments plays one episode.

    ``valid[t, k]`` is True for t < lengths[k]; entries after an episode's end (steps of the
    autoreset next episode, which are discarded) are zero.
    """

    obs: torch.Tensor  # [T, K, obs_dim]
    actions: torch.Tensor  # [T, K] or [T, K, d]
    rewards: np.ndarray  # [T, K]
    valid: np.ndarray  # [T, K] bool
    masks: np.ndarray | None  # [T, K, n_actions]
    lengths: np.ndarray  # [K]
    final_obs: torch.Tensor  # [K, obs_dim], s_{T_k}
    terminated: np.ndarray  # [K] bool
    truncated: np.ndarray  # [K] bool
    env_steps: int  # environment steps actually taken (K per vector step)


def collect_synchronous(
    envs: gym.vector.VectorEnv,
    policy: Policy,
    generator: torch.Generator,
    seed: int | None = None,
    max_steps: int | None = None,
    encoder: _Encoder | None = None,
) -> Batch:
    """Reset the K environments and step them together until each has finished one episode.

    Autoreset: in Gymnasium's default NEXT_STEP mode the step that ends an episode returns its
    true last observation s_T, and the following step resets that environment (reward 0, action
    ignored); in SAME_STEP mode the ending step already returns the reset observation and s_T
    is ``info["final_obs"][k]``. Either way everything after an environment's end is marked
    invalid and dropped; DISABLED mode is also accepted. An episode still running after
    ``max_steps`` vector steps is counted as truncated.
    """
    mode = envs.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    mode = AutoresetMode(mode) if not isinstance(mode, AutoresetMode) else mode
    enc = encoder or _Encoder(envs.single_observation_space, envs.single_action_space, policy)
    K = envs.num_envs
    o, info = envs.reset(seed=seed)
    active = np.ones(K, dtype=bool)
    lengths = np.zeros(K, dtype=np.int64)
    term = np.zeros(K, dtype=bool)
    trunc = np.zeros(K, dtype=bool)
    final = torch.zeros(K, enc.dim)
    obs, acts, rews, valid, masks = [], [], [], [], []
    steps = 0
    with torch.no_grad():
        while active.any():
            x = enc.obs(o)
            m = _mask(info)
            a, _ = _policy_act(policy, x, m, generator)
            o, r, te, tr, info = envs.step(enc.env_action(a, batched=True))
            steps += K
            obs.append(x)
            acts.append(a)
            rews.append(np.where(active, np.asarray(r, dtype=np.float64), 0.0))
            valid.append(active.copy())
            masks.append(m)
            lengths += active
            te, tr = np.asarray(te, bool), np.asarray(tr, bool)
            reset = te | tr  # the environments that ended (and, in SAME_STEP mode, reset) this step
            if max_steps is not None and len(rews) >= max_steps:
                tr = tr | ~te
            ended = active & (te | tr)
            if ended.any():
                if mode == AutoresetMode.SAME_STEP:  # o[k] is s_T where only max_steps ended k
                    rows = [
                        info["final_obs"][k] if reset[k] else o[k] for k in np.flatnonzero(ended)
                    ]
                    last = enc.obs(np.stack(rows))
                else:
                    last = enc.obs(o)[ended]
                final[torch.as_tensor(ended)] = last
                term[ended] = te[ended]
                trunc[ended] = tr[ended] & ~te[ended]
                active &= ~ended
    return Batch(
        torch.stack(obs),
        torch.stack(acts),
        np.stack(rews),
        np.stack(valid),
        None if masks[0] is None else np.stack(masks),
        lengths,
        final,
        term,
        trunc,
        steps,
    )


def batch_returns(
    batch: Batch, gamma: float, value_fn: ValueFunction | None, bootstrap_truncated: bool = True
) -> np.ndarray:
    """g [T, K]: each column's returns-to-go over its own episode, zero where invalid.

    A truncated episode k (with ``bootstrap_truncated`` and a value function) adds
    gamma^{T_k - t} V(s_{T_k}, w): the bootstrap is folded into its last reward,
    rewards[T_k - 1, k] += gamma V(s_{T_k}), before the backward recursion.
    """
    r = np.where(batch.valid, batch.rewards, 0.0).astype(np.float64)
    if value_fn is not None and bootstrap_truncated and batch.truncated.any():
        with torch.no_grad():
            v = value_fn(batch.final_obs).double().numpy()
        k = np.flatnonzero(batch.truncated)
        r[batch.lengths[k] - 1, k] += gamma * v[k]
    return np.where(batch.valid, discounted_returns(r, gamma), 0.0)


# --------------------------------------------------------------------------------------------
# One loop and one update for Algorithms 1-3
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Settings:
    """What Algorithms 1-3 share: their keyword arguments, validated once (see their docstrings).

    ``n_iterations`` counts episodes (Algorithms 1-2) or rounds of K episodes (Algorithm 3);
    ``lr_value`` is None without a value function (Algorithm 1). Build one with :meth:`of`.
    """

    n_iterations: int
    lr_policy: float
    gamma: float
    lr_value: float | None = None
    update: str = "per_step"
    discount_weight: bool = False
    bootstrap_truncated: bool = False
    optimizer: str = "sgd"
    seed: int = 0
    max_env_steps: int | None = None
    max_episode_steps: int | None = None
    target_return: float | None = None
    window: int = 20
    progress_every: int = 0
    recording: Any = None
    log_path: str | None = None

    @classmethod
    def of(
        cls, args: Mapping[str, Any], *, iterations: str, lr_policy: str = "lr_policy"
    ) -> Settings:
        """Settings from a public function's arguments (``locals()``), every error naming the
        argument as that function spells it (``n_episodes``, ``lr``)."""
        kw = {f.name: args[f.name] for f in fields(cls) if f.name in args}
        kw["n_iterations"] = check_count(args[iterations], iterations)
        kw["lr_policy"] = check_positive(args[lr_policy], lr_policy)
        return cls(**kw)

    def __post_init__(self) -> None:
        checked = {
            "n_iterations": check_count(self.n_iterations, "n_iterations"),
            "lr_policy": check_positive(self.lr_policy, "lr_policy"),
            "gamma": _check_gamma(self.gamma),
            "lr_value": None
            if self.lr_value is None
            else check_positive(self.lr_value, "lr_value"),
            "seed": check_seed(self.seed),
            "max_env_steps": check_count(self.max_env_steps, "max_env_steps", allow_none=True),
            "max_episode_steps": check_count(
                self.max_episode_steps, "max_episode_steps", allow_none=True
            ),
            "window": check_count(self.window, "window"),
            "progress_every": check_count(self.progress_every, "progress_every", minimum=0),
        }
        if self.update not in ("per_step", "episode"):
            raise ValueError(f"update must be 'per_step' or 'episode', got {self.update!r}")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")
        if self.target_return is not None:
            target = self.target_return
            if not (isinstance(target, numbers.Real) and math.isfinite(target)):
                raise ValueError(f"target_return must be a finite number or None, got {target!r}")
            checked["target_return"] = float(target)
        for name, value in checked.items():
            object.__setattr__(self, name, value)


def _weights(T: int, gamma: float, discount_weight: bool) -> np.ndarray:
    return gamma ** np.arange(T, dtype=np.float64) if discount_weight else np.ones(T)


def _episode_as_batch(ep: Episode) -> Batch:
    """A single episode (Algorithms 1-2) as a batch of K = 1 (Algorithm 3's layout)."""
    T = len(ep)
    return Batch(
        obs=ep.obs[:, None],
        actions=ep.actions[:, None],
        rewards=ep.rewards[:, None],
        valid=np.ones((T, 1), dtype=bool),
        masks=None if ep.masks is None else ep.masks[:, None],
        lengths=np.array([T]),
        final_obs=ep.final_obs[None],
        terminated=np.array([ep.terminated]),
        truncated=np.array([ep.truncated]),
        env_steps=T,
    )


def _step(opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    opt.zero_grad()
    loss.backward()
    opt.step()


def _update(
    b: Batch,
    g: torch.Tensor,
    policy: Policy,
    value_fn: ValueFunction | None,
    opt_p: torch.optim.Optimizer,
    opt_v: torch.optim.Optimizer | None,
    s: Settings,
) -> tuple[float, float | None]:
    """The update of Algorithms 1-3 on one batch (one episode is a batch of K = 1)::

        A_{t,k} = g_{t,k} - V(s_{t,k}, w)   (g_{t,k} without a value function, Algorithm 1)
        theta  <- theta + alpha_theta (1/K) sum_k w_t A_{t,k} grad log pi(a_{t,k} | s_{t,k}, theta)
        w      <- w + alpha_w (1/K) sum_k A_{t,k} grad V(s_{t,k}, w)

    at every t with the current parameters (``per_step``, as printed), or once with every t's
    terms summed (``episode``); w_t = gamma^t with ``discount_weight``, else 1. Terms after an
    episode's end count zero; the 1/K stays. Returns the mean policy and value losses per term.
    """
    K = b.rewards.shape[1]
    T = b.rewards.shape[0]
    valid = torch.as_tensor(b.valid, dtype=torch.float32)
    w = torch.as_tensor(_weights(T, s.gamma, s.discount_weight), dtype=torch.float32)
    n_terms = float(valid.sum())
    if s.update == "episode":
        v_mean = None
        if value_fn is not None:
            v = value_fn(b.obs)
            adv = (g - v.detach()) * valid
            v_loss = 0.5 * (((g - v) ** 2) * valid).sum() / K
            _step(opt_v, v_loss)
            v_mean = v_loss.item() * K / n_terms
        else:
            adv = g * valid
        logp = _policy_log_prob(policy, b.obs, b.actions, b.masks)
        p_loss = -(w[:, None] * adv * logp).sum() / K
        _step(opt_p, p_loss)
        return p_loss.item() * K / n_terms, v_mean
    p_sum = v_sum = 0.0
    for t in range(T):
        if not b.valid[t].any():
            continue
        if value_fn is not None:
            v = value_fn(b.obs[t])
            adv = (g[t] - v.detach()) * valid[t]  # A <- g - V(s_t, w), before either update
            v_loss = 0.5 * (((g[t] - v) ** 2) * valid[t]).sum() / K
            _step(opt_v, v_loss)
            v_sum += v_loss.item() * K
        else:
            adv = g[t] * valid[t]
        m_t = None if b.masks is None else b.masks[t]
        logp = _policy_log_prob(policy, b.obs[t], b.actions[t], m_t)
        p_loss = -(w[t] * adv * logp).sum() / K
        _step(opt_p, p_loss)
        p_sum += p_loss.item() * K
    return p_sum / n_terms, (v_sum / n_terms if value_fn is not None else None)


Collect = Callable[[torch.Generator, int | None], Batch]


def _train(
    name: str,
    collect: Collect,
    obs_dim: int,
    policy: Policy,
    value_fn: ValueFunction | None,
    s: Settings,
) -> History:
    """The loop of Algorithms 1-3: collect a batch, compute g, update, track, stop."""
    opt_p = _optimizer(policy.parameters(), s.lr_policy, s.optimizer)
    opt_v = None
    if value_fn is not None:
        if value_fn.obs_dim != obs_dim:
            raise ValueError(f"value_fn.obs_dim = {value_fn.obs_dim}, observations have {obs_dim}")
        opt_v = _optimizer(value_fn.parameters(), s.lr_value, s.optimizer)
    gen = torch.Generator().manual_seed(s.seed)
    hist = History(name)
    track = _Tracker(hist, s.target_return, s.window, s.max_env_steps, s.progress_every)
    for i in range(s.n_iterations):
        b = collect(gen, s.seed if i == 0 else None)
        hist.env_steps += b.env_steps
        returns = batch_returns(b, s.gamma, value_fn, s.bootstrap_truncated)
        g = torch.as_tensor(returns, dtype=torch.float32)
        p_loss, v_loss = _update(b, g, policy, value_fn, opt_p, opt_v, s)
        hist.policy_losses.append(p_loss)
        if v_loss is not None:
            hist.value_losses.append(v_loss)
        for k in range(b.rewards.shape[1]):
            track.episode(float(b.rewards[:, k].sum()), int(b.lengths[k]), bool(b.truncated[k]))
        if track.done():
            break
    if s.recording is not None:
        hist.log_to_rerun(s.recording, s.log_path or name, s.window)
    return hist


def _check_value_fn(value_fn: Any) -> None:
    if not isinstance(value_fn, torch.nn.Module):
        raise ValueError("value_fn must be a torch.nn.Module such as rl.policies.ValueFunction")


def _episodes(env: gym.Env, policy: Policy, max_steps: int | None) -> tuple[Collect, int]:
    enc = _Encoder(env.observation_space, env.action_space, policy)

    def collect(gen: torch.Generator, seed: int | None) -> Batch:
        return _episode_as_batch(collect_episode(env, policy, gen, seed, max_steps, enc))

    return collect, enc.dim


# --------------------------------------------------------------------------------------------
# Algorithms 1-3
# --------------------------------------------------------------------------------------------


def reinforce(
    env: gym.Env,
    policy: Policy,
    *,
    n_episodes: int = 1000,
    lr: float = 0.01,
    gamma: float = 0.99,
    update: Update = "per_step",
    discount_weight: bool = False,
    optimizer: Literal["sgd", "adam"] = "sgd",
    seed: int = 0,
    max_env_steps: int | None = None,
    max_episode_steps: int | None = None,
    target_return: float | None = None,
    window: int = 20,
    progress_every: int = 0,
    recording: Any = None,
    log_path: str | None = None,
) -> History:
    """REINFORCE (Algorithm 1): one episode per iteration, then for t = 0..T-1::

        g     <- sum_{k=t+1}^{T} gamma^{k-t-1} r_k          (discounted_returns)
        theta <- theta + alpha g grad log pi(a_t | s_t, theta)

    ``update="per_step"`` (default) is that loop exactly (with ``optimizer="sgd"``, lr = alpha);
    ``update="episode"`` takes the single summed step (module docstring). ``discount_weight``
    multiplies term t by gamma^t. Truncated episodes end their return at T (no value function).

    Stops after ``n_episodes``, or ``max_env_steps`` environment steps, or once the mean return
    of the last ``window`` episodes reaches ``target_return`` (``History.solved_at_step``).
    ``seed`` seeds the first ``env.reset`` and the action sampler. ``progress_every = N`` prints
    a line every N episodes. ``recording`` (a Rerun stream) receives the learning curve under
    ``log_path`` (default "reinforce").

    >>> import gymnasium as gym
    >>> env = gym.make("gibbs_marl/TreasureHunt-v0")
    >>> h = reinforce(env, SoftmaxPolicy.tabular(4, 4), n_episodes=5, lr=0.1, gamma=1.0)
    >>> len(h.episode_returns), len(h.policy_losses)
    (5, 5)
    """
    s = Settings.of(locals(), iterations="n_episodes", lr_policy="lr")
    collect, dim = _episodes(env, policy, s.max_episode_steps)
    return _train("reinforce", collect, dim, policy, None, s)


def reinforce_with_baseline(
    env: gym.Env,
    policy: Policy,
    value_fn: ValueFunction,
    *,
    n_episodes: int = 1000,
    lr_policy: float = 0.01,
    lr_value: float = 0.01,
    gamma: float = 0.99,
    update: Update = "per_step",
    discount_weight: bool = False,
    bootstrap_truncated: bool = True,
    optimizer: Literal["sgd", "adam"] = "sgd",
    seed: int = 0,
    max_env_steps: int | None = None,
    max_episode_steps: int | None = None,
    target_return: float | None = None,
    window: int = 20,
    progress_every: int = 0,
    recording: Any = None,
    log_path: str | None = None,
) -> History:
    """REINFORCE with baseline (Algorithm 2): one episode per iteration, then for t = 0..T-1::

        g     <- sum_{k=t+1}^{T} gamma^{k-t-1} r_k  (+ gamma^{T-t} V(s_T, w) if truncated)
        A     <- g - V(s_t, w)
        theta <- theta + alpha_theta A grad_theta log pi(a_t | s_t, theta)
        w     <- w + alpha_w A grad_w V(s_t, w)

    ``lr_policy`` = alpha_theta, ``lr_value`` = alpha_w (each with its own optimiser). A is
    computed once per t, before either update. The bootstrap V(s_T, w) of a truncated episode is
    evaluated once, with the w that ended the episode. Other arguments as :func:`reinforce`.

    >>> import gymnasium as gym
    >>> env = gym.make("gibbs_marl/TreasureHunt-v0")
    >>> h = reinforce_with_baseline(env, SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4),
    ...                             n_episodes=3, gamma=1.0)
    >>> len(h.value_losses)
    3
    """
    _check_value_fn(value_fn)
    s = Settings.of(locals(), iterations="n_episodes")
    collect, dim = _episodes(env, policy, s.max_episode_steps)
    return _train("reinforce_with_baseline", collect, dim, policy, value_fn, s)


def reinforce_batched(
    envs: gym.vector.VectorEnv,
    policy: Policy,
    value_fn: ValueFunction,
    *,
    n_iterations: int = 100,
    lr_policy: float = 0.01,
    lr_value: float = 0.01,
    gamma: float = 0.99,
    update: Update = "per_step",
    discount_weight: bool = False,
    bootstrap_truncated: bool = True,
    optimizer: Literal["sgd", "adam"] = "sgd",
    seed: int = 0,
    max_env_steps: int | None = None,
    max_episode_steps: int | None = None,
    target_return: float | None = None,
    window: int = 20,
    progress_every: int = 0,
    recording: Any = None,
    log_path: str | None = None,
) -> History:
    """REINFORCE with baseline and synchronous data collection (Algorithm 3).

    Each iteration resets the K environments of ``envs`` (a Gymnasium vector env, e.g.
    ``gymnasium.vector.SyncVectorEnv``) and steps them together until every one has finished an
    episode (:func:`collect_synchronous`; T = the longest episode), then for t = 0..T-1::

        g_k   <- sum_{l=t+1}^{T_k} gamma^{l-t-1} r_{l,k}  (+ gamma^{T_k-t} V(s_{T_k,k}, w) if
                 episode k was truncated)                         for k = 1..K
        A_k   <- g_k - V(s_{t,k}, w)
        theta <- theta + alpha_theta (1/K) sum_k A_k grad_theta log pi(a_{t,k} | s_{t,k}, theta)
        w     <- w + alpha_w (1/K) sum_k A_k grad_w V(s_{t,k}, w)

    Environments whose episode ended before t contribute zero to the sums (the 1/K stays, as
    printed). Steps taken by an environment after its episode ended (autoreset) are discarded
    but counted in ``History.env_steps``. With ``update="episode"`` one step per iteration uses
    (1/K) sum_t sum_k. ``n_iterations`` counts rounds of K episodes; other arguments as
    :func:`reinforce_with_baseline`.

    >>> import gymnasium as gym
    >>> envs = gym.make_vec("gibbs_marl/TreasureHunt-v0", num_envs=4, vectorization_mode="sync")
    >>> h = reinforce_batched(envs, SoftmaxPolicy.tabular(4, 4), ValueFunction.tabular(4),
    ...                       n_iterations=2, gamma=1.0)
    >>> len(h.episode_returns), len(h.policy_losses)
    (8, 2)
    """
    if not isinstance(envs, gym.vector.VectorEnv):
        raise ValueError("envs must be a gymnasium.vector.VectorEnv (e.g. SyncVectorEnv)")
    _check_value_fn(value_fn)
    s = Settings.of(locals(), iterations="n_iterations")
    enc = _Encoder(envs.single_observation_space, envs.single_action_space, policy)

    def collect(gen: torch.Generator, seed: int | None) -> Batch:
        return collect_synchronous(envs, policy, gen, seed, s.max_episode_steps, enc)

    return _train("reinforce_batched", collect, enc.dim, policy, value_fn, s)
