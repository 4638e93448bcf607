"""Proximal Policy Optimization (Schulman et al. 2017), readable in one file, over torch vector envs.

The algorithm as in CleanRL's ``ppo.py`` / ``ppo_continuous_action.py``, with one correction: an
episode cut by a time limit (``truncated``) is bootstrapped from V(final observation), never treated
as a termination (CleanRL's issues #198 and #457). One iteration::

    collect   n_steps steps of E environments with π_old (no gradients)           PPO.collect
    GAE       δ_t = r_{t+1} + γ V(s_{t+1}) (1 − terminated_t) − V(s_t)             compute_gae
              Â_t = δ_t + γλ (1 − ended_t) Â_{t+1},   Â_T = 0
              R_t = Â_t + V(s_t)                                    (value targets)
    update    update_epochs passes over the B = n_steps · E rows in n_minibatches    PPO.update
              random minibatches; on each, one Adam step on
              L = −L^CLIP + c_V L^V − c_H H                                         ppo_loss

with the ratio ρ_t = π(a_t|o_t) / π_old(a_t|o_t) = exp(log π − log π_old), ε = clip_coef,
c_V = vf_coef, c_H = ent_coef and::

    L^CLIP = E[min(ρ Â, clip(ρ, 1−ε, 1+ε) Â)]                        (maximised)
    L^V    = 0.5 E[max((V − R)², (V_old + clip(V − V_old, −ε, ε) − R)²)]    (clip_vloss)
             0.5 E[(V − R)²]                                                (otherwise)
    H      = E[entropy of π(·|o_t)]

Options (``PPOConfig``): advantage normalisation per minibatch, A <- (A - mean A) / (std A + 1e-8)
(``norm_adv``); the learning rate annealed linearly, lr_k = lr (1 - k / total_iterations) at
iteration k = 0, 1, ... (``anneal_lr``); gradient-norm clipping to ``max_grad_norm``; early stop of
the epochs once the mean approximate KL of an epoch exceeds ``target_kl``; reward scaling by a
running standard deviation of the discounted return G_t = r_{t+1} + gamma G_{t-1} (1 - ended_{t-1})
(``normalize_rewards``, CleanRL's NormalizeReward: r <- r / sqrt(Var[G] + 1e-8), the statistics
updated once per rollout with all of its G_t; its state is in ``PPO.state_dict``).

Symbols and shapes (Spinning Up style; R = the reward shape of one env row: () for one agent, (N,)
for N agents; the policy always sees whole env rows so a centralised critic can look at all agents)::

    T = n_steps    rollout length          E = env.n_envs     environments
    B = T * E      batch rows              M = B / n_minibatches   minibatch rows
    obs            [T, E, ...]             o_t (a Tensor or a dict of Tensors)
    actions        [T, E, ...]             a_t
    log_probs      [T, E, *R]              log pi_old(a_t | o_t)
    values         [T, E, *R]              V(s_t)
    rewards        [T, E, *R]              r_{t+1} (after reward scaling, if on)
    terminated     [T, E, *R] bool         s_{t+1} terminal: no bootstrap
    truncated      [T, E, *R] bool         time limit at t+1: bootstrap from V(s_{t+1})
    ended          [T, E, *R] bool         terminated or truncated: the GAE trace is cut
    next_values    [T, E, *R]              V(s_{t+1}), s_{t+1} the true next state (the final
                                           observation of an episode that ended at t)
    advantages     [T, E, *R]              A_t (GAE)
    returns        [T, E, *R]              R_t = A_t + V(s_t)

Environments (:class:`TorchVecEnv`): ``reset(seed=None, options=None) -> (obs, info)``, ``step(
actions, **kwargs) -> (obs, rewards, terminated, truncated, info)``, torch tensors on one device,
rewards [E] or [E, N], terminated/truncated [E] (broadcast to the reward shape) or the reward shape.
Autoreset is Gymnasium's SAME_STEP mode: an env that finished at this step already returns the first
observation of its next episode in ``obs`` and the last one of the old episode in
``info["final_observations"]`` (batched like obs; only the finished rows matter; None when no env
finished). ``flocking.env.FlockingEnv`` follows this; :class:`GymVectorEnv` adapts a Gymnasium
vector env. PPO itself knows nothing about agents.

Actor-critics: any ``torch.nn.Module`` with ``forward(obs, action=None) -> PolicyOutput`` (samples
with torch's global RNG when ``action`` is None, otherwise evaluates ``action``) and ``get_value(
obs)``; :class:`MLPActorCritic` is the CleanRL one (tanh 64x64, orthogonal init) for Box/Discrete.

GAE on a tiny hand example (one env, rewards 1, V = 0, γ = λ = 0.5; the episode is truncated after
the third step with V(final observation) = 2, so the last δ bootstraps: 1 + 0.5 · 2 − 0 = 2)::

    δ = (1, 1, 2);   Â_2 = 2,   Â_1 = 1 + 0.25 · 2 = 1.5,   Â_0 = 1 + 0.25 · 1.5 = 1.375
    terminated instead: δ = (1, 1, 1);   Â = (1.3125, 1.25, 1)

>>> import torch
>>> r, v = torch.ones(3), torch.zeros(3)
>>> next_v = torch.tensor([0.0, 0.0, 2.0])
>>> term = torch.tensor([False, False, False])
>>> ended = torch.tensor([False, False, True])
>>> adv, ret = compute_gae(r, v, next_v, term, ended, gamma=0.5, gae_lambda=0.5)
>>> adv
tensor([1.3750, 1.5000, 2.0000])
>>> adv2, _ = compute_gae(r, v, next_v, ended, ended, gamma=0.5, gae_lambda=0.5)  # terminated
>>> adv2                                        # no bootstrap: delta_2 = 1
tensor([1.3125, 1.2500, 1.0000])

A short training run (CartPole, 4 envs):

>>> import gymnasium as gym
>>> from gymnasium.vector import AutoresetMode
>>> torch.manual_seed(0)  # doctest: +ELLIPSIS
<torch._C.Generator object at ...>
>>> genv = gym.make_vec("CartPole-v1", num_envs=4, vectorization_mode="sync",
...                     vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
>>> env = GymVectorEnv(genv)
>>> policy = MLPActorCritic.for_env(env)
>>> ppo = PPO(env, policy, PPOConfig(n_steps=16), total_iterations=2)
>>> ppo.reset(seed=0)
>>> stats = ppo.train_iteration()
>>> stats["iteration"], stats["global_step"], stats["agent_steps"]
(1, 64, 64)
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from torch import Tensor, nn
from torch.distributions import Normal

__all__ = [
    "PPOConfig",
    "PolicyOutput",
    "TorchVecEnv",
    "GymVectorEnv",
    "MLPActorCritic",
    "Rollout",
    "PPO",
    "NonFiniteLossError",
    "compute_gae",
    "clipped_surrogate_loss",
    "value_loss",
    "ppo_loss",
    "normalize_advantages",
    "explained_variance",
]

Obs = Tensor | dict[str, Tensor]


# --------------------------------------------------------------------------------------------
# Configuration and validation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PPOConfig:
    """PPO's hyperparameters (CleanRL's defaults for ``ppo_continuous_action.py``, ent_coef 0)."""

    n_steps: int = 128  # rollout length per environment per iteration
    gamma: float = 0.99
    gae_lambda: float = 0.95
    learning_rate: float = 3e-4
    anneal_lr: bool = True  # linear to 0 over total_iterations (PPO.__init__ gets total_iterations)
    update_epochs: int = 4
    n_minibatches: int = 4  # minibatches split over the (time x env) batch dimension B
    clip_coef: float = 0.2
    clip_vloss: bool = True
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    target_kl: float | None = None
    normalize_rewards: bool = False
    adam_eps: float = 1e-5

    def __post_init__(self) -> None:
        _check_int(self.n_steps, "n_steps")
        _check_int(self.update_epochs, "update_epochs")
        _check_int(self.n_minibatches, "n_minibatches")
        _check_unit(self.gamma, "gamma")
        _check_unit(self.gae_lambda, "gae_lambda")
        _check_positive(self.learning_rate, "learning_rate")
        _check_positive(self.clip_coef, "clip_coef")
        _check_positive(self.max_grad_norm, "max_grad_norm")
        _check_positive(self.adam_eps, "adam_eps")
        _check_nonnegative(self.ent_coef, "ent_coef")
        _check_nonnegative(self.vf_coef, "vf_coef")
        if self.target_kl is not None:
            _check_positive(self.target_kl, "target_kl")
        for name in ("anneal_lr", "clip_vloss", "norm_adv", "normalize_rewards"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        for f in dataclasses.fields(self):  # numpy scalars stored as Python numbers (asdict, JSON)
            value = getattr(self, f.name)
            if isinstance(value, np.integer | np.floating):
                object.__setattr__(self, f.name, value.item())


class NonFiniteLossError(RuntimeError):
    """The PPO loss or its gradient norm is NaN or infinite; raised BEFORE that optimizer step."""


def _is_number(x: Any) -> bool:
    """A real number: Python or numpy (``np.float32(3e-4)``, ``np.int64(2)``), not a bool."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool | np.bool_)


def _check_int(n: Any, name: str, minimum: int = 1) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {n!r}")
    return int(n)


def _check_unit(x: Any, name: str) -> float:
    if not (_is_number(x) and 0.0 <= x <= 1.0):
        raise ValueError(f"{name} must lie in [0, 1], got {x!r}")
    return float(x)


def _check_positive(x: Any, name: str) -> float:
    if not (_is_number(x) and math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a positive finite number, got {x!r}")
    return float(x)


def _check_nonnegative(x: Any, name: str) -> float:
    if not (_is_number(x) and math.isfinite(x) and x >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {x!r}")
    return float(x)


def _pad_to(x: Tensor, shape: torch.Size, name: str) -> Tensor:
    """Broadcast x (a leading prefix of ``shape``, e.g. [T, E] or [E]) to ``shape`` ([T, E, N])."""
    if x.shape == shape:
        return x
    k = x.dim()
    if tuple(x.shape) != tuple(shape[:k]):
        raise ValueError(
            f"{name} has shape {tuple(x.shape)}; it must be the reward shape {tuple(shape)} "
            f"or a leading part of it"
        )
    return x.reshape(*x.shape, *([1] * (len(shape) - k))).expand(shape)


# --------------------------------------------------------------------------------------------
# GAE and the losses
# --------------------------------------------------------------------------------------------


def compute_gae(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    ended: Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[Tensor, Tensor]:
    """Generalized advantage estimation (Schulman et al. 2016); returns (advantages, returns).

    All tensors are [T, ...] (``rewards[t]`` = r_{t+1}); ``terminated`` and ``ended`` may also be a
    leading part of the reward shape ([T, E] for rewards [T, E, N]) and are broadcast::

        δ_t = r_{t+1} + γ V(s_{t+1}) (1 − terminated_t) − V(s_t)
        Â_t = δ_t + γλ (1 − ended_t) Â_{t+1},      Â_T = 0
        R_t = Â_t + V(s_t)

    ``next_values[t]`` = V(s_{t+1}) with s_{t+1} the true next state: the final observation when
    the episode ended at t, so a truncated step bootstraps from it; a terminated step ignores it
    (it may even be NaN there). ``ended`` = terminated or truncated cuts the trace. Vectorised over
    everything but T (one backward loop over t).
    """
    gamma = _check_unit(gamma, "gamma")
    gae_lambda = _check_unit(gae_lambda, "gae_lambda")
    for name, x in (("rewards", rewards), ("values", values), ("next_values", next_values)):
        if not isinstance(x, Tensor):
            raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if rewards.dim() < 1:
        raise ValueError("rewards must have a time dimension [T, ...]")
    if values.shape != rewards.shape or next_values.shape != rewards.shape:
        raise ValueError(
            f"values {tuple(values.shape)} and next_values {tuple(next_values.shape)} must have "
            f"the shape of rewards {tuple(rewards.shape)}"
        )
    if not bool(torch.isfinite(rewards).all()):
        raise ValueError("rewards contain NaN or infinite entries")
    if not bool(torch.isfinite(values).all()):
        raise ValueError("values contain NaN or infinite entries")
    terminated = _pad_to(torch.as_tensor(terminated).bool(), rewards.shape, "terminated")
    ended = _pad_to(torch.as_tensor(ended).bool(), rewards.shape, "ended") | terminated
    # V(s_{t+1}) (1 - terminated_t), written with where so a NaN at a terminal state is harmless
    boot = torch.where(terminated, torch.zeros_like(next_values), next_values)
    deltas = rewards + gamma * boot - values
    if not bool(torch.isfinite(deltas).all()):
        raise ValueError("next_values are NaN or infinite at a step that was not terminated")
    carry = (gamma * gae_lambda) * (~ended).to(deltas.dtype)
    advantages = torch.empty_like(deltas)
    last = torch.zeros_like(deltas[0])
    for t in range(deltas.shape[0] - 1, -1, -1):
        last = deltas[t] + carry[t] * last  # A_t = delta_t + gamma lambda (1 - ended_t) A_{t+1}
        advantages[t] = last
    return advantages, advantages + values


def clipped_surrogate_loss(
    new_log_prob: Tensor, old_log_prob: Tensor, advantages: Tensor, clip_coef: float
) -> Tensor:
    """−L^CLIP = −E[min(ρ Â, clip(ρ, 1−ε, 1+ε) Â)], ρ = exp(log π − log π_old), ε = clip_coef.

    The negated clipped objective of Schulman et al. (2017, eq. 7), to be minimised; written as
    CleanRL's E[max(−Â ρ, −Â clip(ρ, 1−ε, 1+ε))]. In the example ρ = 1.5 with Â = 1 is clipped to
    1.2, and ρ = 0.5 with Â = −1 is clipped to 0.8 (min(−0.5, −0.8) = −0.8): −(1.2 − 0.8) / 2.

    >>> lp = torch.log(torch.tensor([1.5, 0.5]))
    >>> clipped_surrogate_loss(lp, torch.zeros(2), torch.tensor([1.0, -1.0]), 0.2)
    tensor(-0.2000)
    """
    _check_positive(clip_coef, "clip_coef")
    ratio = (new_log_prob - old_log_prob).exp()
    unclipped = -advantages * ratio
    clipped = -advantages * ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef)
    return torch.maximum(unclipped, clipped).mean()


def value_loss(
    new_values: Tensor, old_values: Tensor, returns: Tensor, clip_coef: float | None
) -> Tensor:
    """L^V = 0.5 E[(V − R)²], or with ``clip_coef`` = ε (CleanRL's clip_vloss)::

        V_clip = V_old + clip(V − V_old, −ε, ε)
        L^V    = 0.5 E[max((V − R)², (V_clip − R)²)]

    In the second example V_clip = 0.2 and max((2 − 1)², (0.2 − 1)²) = 1.

    >>> value_loss(torch.tensor([2.0]), torch.tensor([0.0]), torch.tensor([1.0]), None)
    tensor(0.5000)
    >>> value_loss(torch.tensor([2.0]), torch.tensor([0.0]), torch.tensor([1.0]), 0.2)
    tensor(0.5000)
    """
    unclipped = (new_values - returns) ** 2
    if clip_coef is None:
        return 0.5 * unclipped.mean()
    _check_positive(clip_coef, "clip_coef")
    v_clipped = old_values + (new_values - old_values).clamp(-clip_coef, clip_coef)
    return 0.5 * torch.maximum(unclipped, (v_clipped - returns) ** 2).mean()


def normalize_advantages(advantages: Tensor) -> Tensor:
    """(A - mean A) / (std A + 1e-8) over all entries (unbiased std, as CleanRL); unchanged if
    there is only one entry."""
    if advantages.numel() < 2:
        return advantages
    return (advantages - advantages.mean()) / (advantages.std() + 1e-8)


def ppo_loss(
    new_log_prob: Tensor,
    old_log_prob: Tensor,
    advantages: Tensor,
    new_values: Tensor,
    old_values: Tensor,
    returns: Tensor,
    entropy: Tensor,
    *,
    clip_coef: float,
    clip_vloss: bool = True,
    ent_coef: float = 0.0,
    vf_coef: float = 0.5,
) -> tuple[Tensor, dict[str, Tensor]]:
    """L = −L^CLIP + vf_coef L^V − ent_coef H, and its parts (detached 0-dim tensors).

    ``stats``: policy_loss (−L^CLIP), value_loss (L^V), entropy (H), approx_kl, the low-variance
    estimator E[(ρ − 1) − log ρ] of KL(π_old ‖ π), and clipfrac, the fraction of entries with
    |ρ − 1| > ε. The advantages are used as given (normalise them first if wanted).
    """
    pg = clipped_surrogate_loss(new_log_prob, old_log_prob, advantages, clip_coef)
    vl = value_loss(new_values, old_values, returns, clip_coef if clip_vloss else None)
    ent = entropy.mean()
    loss = pg + vf_coef * vl - ent_coef * ent
    with torch.no_grad():
        log_ratio = new_log_prob - old_log_prob
        ratio = log_ratio.exp()
        stats = {
            "policy_loss": pg.detach(),
            "value_loss": vl.detach(),
            "entropy": ent.detach(),
            "approx_kl": ((ratio - 1.0) - log_ratio).mean(),
            "clipfrac": ((ratio - 1.0).abs() > clip_coef).float().mean(),
        }
    return loss, stats


def explained_variance(predicted: Tensor, target: Tensor) -> float:
    """1 - Var[target - predicted] / Var[target] (NaN when Var[target] = 0)."""
    var = float(target.var()) if target.numel() > 1 else 0.0
    return math.nan if var == 0.0 else 1.0 - float((target - predicted).var()) / var


# --------------------------------------------------------------------------------------------
# Environments and actor-critics
# --------------------------------------------------------------------------------------------


class PolicyOutput(NamedTuple):
    """What an actor-critic's ``forward(obs, action=None)`` returns (shapes: R = reward shape)."""

    action: Tensor  # passed to env.step
    log_prob: Tensor  # log pi(a|o): [B] (single agent) or [B, N] (N agents)
    entropy: Tensor  # same shape as log_prob
    value: Tensor  # V(o), same shape as log_prob
    env_kwargs: dict  # extra keyword arguments for env.step; {} usually


@runtime_checkable
class TorchVecEnv(Protocol):
    """E environments stepped together, torch tensors in and out, SAME_STEP autoreset."""

    n_envs: int

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[Obs, dict]: ...

    def step(self, actions: Tensor, **kwargs: Any) -> tuple[Obs, Tensor, Tensor, Tensor, dict]: ...


class GymVectorEnv:
    """A Gymnasium vector env (SAME_STEP autoreset) as a :class:`TorchVecEnv`.

    Observations become float32 tensors (a dict of them for Dict spaces), rewards float32 [E],
    terminated/truncated bool [E]. Actions: a tensor; Discrete/MultiDiscrete ones are sent as int64,
    Box ones as float32 clipped to the space's bounds (CleanRL's ClipAction). Gymnasium's
    ``info["final_obs"]`` (an object array, None where unfinished) becomes
    ``info["final_observations"]``: the current obs with the finished rows replaced by their last
    observation (None when no env finished). Create the env with
    ``gym.make_vec(id, n, vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})``.
    """

    def __init__(self, env: gym.vector.VectorEnv, device: str | torch.device = "cpu") -> None:
        if not isinstance(env, gym.vector.VectorEnv):
            raise ValueError(f"env must be a gymnasium.vector.VectorEnv, got {type(env).__name__}")
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if not isinstance(mode, AutoresetMode):
            mode = AutoresetMode(mode)
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"GymVectorEnv needs autoreset_mode SAME_STEP, the env has {mode.name}; create it "
                'with gym.make_vec(..., vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})'
            )
        self.env = env
        self.device = torch.device(device)
        self.n_envs = int(env.num_envs)
        self.single_observation_space = env.single_observation_space
        self.single_action_space = env.single_action_space
        act = env.single_action_space
        self._int_actions = isinstance(act, spaces.Discrete | spaces.MultiDiscrete)
        self._box = isinstance(act, spaces.Box)
        if self._box:
            self._low = np.asarray(act.low, dtype=np.float32)
            self._high = np.asarray(act.high, dtype=np.float32)

    def _obs(self, o: Any) -> Obs:
        if isinstance(o, dict):
            return {k: self._obs(v) for k, v in o.items()}
        return torch.as_tensor(np.asarray(o, dtype=np.float32), device=self.device)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[Obs, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        return self._obs(obs), info

    def step(self, actions: Tensor, **kwargs: Any) -> tuple[Obs, Tensor, Tensor, Tensor, dict]:
        if kwargs:
            raise ValueError(f"GymVectorEnv.step takes no keyword arguments, got {sorted(kwargs)}")
        a = actions.detach().cpu().numpy() if isinstance(actions, Tensor) else np.asarray(actions)
        if self._int_actions:
            a = a.astype(np.int64)
        elif self._box:
            a = np.clip(a.astype(np.float32), self._low, self._high)
        obs, rew, term, trunc, info = self.env.step(a)
        done = np.logical_or(term, trunc)
        final = None
        if done.any():
            fo = info["final_obs"]
            final = _replace_rows(obs, fo, np.flatnonzero(done))
        info["final_observations"] = None if final is None else self._obs(final)
        return (
            self._obs(obs),
            torch.as_tensor(np.asarray(rew, dtype=np.float32), device=self.device),
            torch.as_tensor(np.asarray(term, dtype=bool), device=self.device),
            torch.as_tensor(np.asarray(trunc, dtype=bool), device=self.device),
            info,
        )

    def close(self) -> None:
        self.env.close()


def _replace_rows(obs: Any, final: Any, rows: np.ndarray, key: str | None = None) -> Any:
    """A copy of batched ``obs`` whose ``rows`` are replaced by the per-env objects ``final[e]``
    (``final[e][key]`` for the entry ``key`` of a Dict observation)."""
    if isinstance(obs, dict):
        return {k: _replace_rows(v, final, rows, k) for k, v in obs.items()}
    out = np.array(obs, copy=True)
    for e in rows:
        out[e] = final[e] if key is None else final[e][key]
    return out


def _layer(in_dim: int, out_dim: int, std: float) -> nn.Linear:
    layer = nn.Linear(in_dim, out_dim)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, 0.0)
    return layer


def _mlp(in_dim: int, out_dim: int, hidden: Sequence[int], out_std: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [_layer(d, int(h), math.sqrt(2.0)), nn.Tanh()]
        d = int(h)
    layers.append(_layer(d, out_dim, out_std))
    return nn.Sequential(*layers)


class MLPActorCritic(nn.Module):
    """CleanRL's actor-critic: separate tanh MLPs (64 x 64) for pi and V, orthogonal init (gain
    sqrt 2, actor head 0.01, critic head 1), zero biases.

    Discrete(n) actions: pi(a|o) = softmax(logits(o))_a, sampled by Gumbel-max with torch's global
    RNG. Box(d,) actions: pi(a|o) = prod_i
    N(a_i; mu_i(o), sigma_i^2), sigma = exp(log_std) a state-independent parameter (init 0);
    log_prob and entropy are summed over the d components. The networks act on the last dimension
    of obs, so obs [B, obs_dim] gives log_prob [B] and obs [B, N, obs_dim] (N agents sharing
    parameters, decentralised critic) gives [B, N].
    """

    def __init__(
        self, obs_dim: int, action_space: spaces.Space, hidden: Sequence[int] = (64, 64)
    ) -> None:
        super().__init__()
        obs_dim = _check_int(obs_dim, "obs_dim")
        hidden = tuple(_check_int(h, "hidden layer size") for h in hidden)
        if isinstance(action_space, spaces.Discrete):
            self.discrete = True
            self.action_start = int(action_space.start)
            out = int(action_space.n)
        elif isinstance(action_space, spaces.Box) and len(action_space.shape) == 1:
            self.discrete = False
            out = int(action_space.shape[0])
            self.log_std = nn.Parameter(torch.zeros(out))
        else:
            raise ValueError(f"action_space must be Discrete or a 1-d Box, got {action_space}")
        self.obs_dim, self.n_out = obs_dim, out
        self.actor = _mlp(obs_dim, out, hidden, 0.01)
        self.critic = _mlp(obs_dim, 1, hidden, 1.0)

    @classmethod
    def for_env(cls, env: Any, hidden: Sequence[int] = (64, 64)) -> MLPActorCritic:
        """Sized from ``env.single_observation_space`` (a flat Box) and ``single_action_space``."""
        obs_space = env.single_observation_space
        if not isinstance(obs_space, spaces.Box):
            raise ValueError(f"observation space must be a Box, got {obs_space}")
        return cls(int(np.prod(obs_space.shape)), env.single_action_space, hidden)

    def get_value(self, obs: Tensor) -> Tensor:
        return self.critic(obs).squeeze(-1)

    def forward(self, obs: Tensor, action: Tensor | None = None) -> PolicyOutput:
        h = self.actor(obs)
        if self.discrete:  # Categorical by hand: one log_softmax, Gumbel-max sampling
            logp_all = torch.log_softmax(h, -1)
            if action is None:  # argmax(log p − log E), E ~ Exp(1), is a sample of softmax(h)
                a = (logp_all - torch.empty_like(logp_all).exponential_().log()).argmax(-1)
                out_action = a + self.action_start if self.action_start else a
            else:
                out_action = action
                a = action.long() - self.action_start
            log_prob = logp_all.gather(-1, a.unsqueeze(-1)).squeeze(-1)
            entropy = -(logp_all.exp() * logp_all).sum(-1)
        else:
            dist = Normal(h, self.log_std.exp().expand_as(h), validate_args=False)
            out_action = dist.sample() if action is None else action
            log_prob = dist.log_prob(out_action).sum(-1)
            entropy = dist.entropy().sum(-1)
        return PolicyOutput(out_action, log_prob, entropy, self.get_value(obs), {})


# --------------------------------------------------------------------------------------------
# Observation trees (a Tensor or a dict of Tensors)
# --------------------------------------------------------------------------------------------


def _tmap(fn: Callable[..., Tensor], x: Obs, *rest: Obs) -> Obs:
    if isinstance(x, Tensor):
        return fn(x, *rest)
    if isinstance(x, dict):
        return {k: fn(v, *(r[k] for r in rest)) for k, v in x.items()}
    raise ValueError(f"observations must be a Tensor or a dict of Tensors, got {type(x).__name__}")


def _twrite(buf: Obs, t: int, x: Obs) -> None:
    if isinstance(buf, Tensor):
        buf[t] = x
    else:
        for k, v in buf.items():
            v[t] = x[k]


def _tleading(x: Obs) -> int:
    return (x if isinstance(x, Tensor) else next(iter(x.values()))).shape[0]


# --------------------------------------------------------------------------------------------
# Rollout storage and the reward normaliser
# --------------------------------------------------------------------------------------------


@dataclass
class Rollout:
    """One iteration's data, all [T, E, ...] (see the module docstring's table).

    ``rewards`` are those GAE used (scaled when ``normalize_rewards``); ``terminated`` and
    ``truncated`` are broadcast to the reward shape. Each ``collect`` allocates new tensors, so a
    Rollout stays valid after the next one. The policy's ``env_kwargs`` are not stored.
    """

    obs: Obs
    actions: Tensor
    log_probs: Tensor
    values: Tensor
    rewards: Tensor
    terminated: Tensor
    truncated: Tensor
    next_values: Tensor
    advantages: Tensor
    returns: Tensor

    @property
    def ended(self) -> Tensor:
        return self.terminated | self.truncated


class _RunningMeanStd:
    """Mean and variance of a stream of numbers (Chan et al.'s parallel update, as Gymnasium)."""

    def __init__(self) -> None:
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def update(self, x: Tensor) -> None:
        x = x.detach().double()
        n = x.numel()
        b_mean, b_var = float(x.mean()), float(x.var(unbiased=False))
        delta = b_mean - self.mean
        total = self.count + n
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        self.mean, self.var, self.count = self.mean + delta * n / total, m2 / total, total

    def state_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.mean, self.var, self.count = (float(state[k]) for k in ("mean", "var", "count"))


# --------------------------------------------------------------------------------------------
# The trainer
# --------------------------------------------------------------------------------------------


class PPO:
    """PPO on a :class:`TorchVecEnv` with an actor-critic ``policy`` (module docstring).

    ``total_iterations`` is needed for ``anneal_lr`` (lr reaches 0 after that many updates).
    ``env`` and ``policy`` must live on ``device``. Per finished episode the undiscounted return
    (raw rewards; for N agents the mean over agents of each agent's return) and length are
    appended to ``episode_returns`` / ``episode_lengths``; an env row counts as finished when all
    of its entries ended.

    Checkpoints: :meth:`state_dict` holds the policy, the optimizer, the counters, the reward
    normaliser and torch's global RNG state; ``torch.load(weights_only=True)`` reads it back. It
    does not hold the environment: after :meth:`load_state_dict` the next collect resets the env
    (call :meth:`reset` with a seed for a reproducible continuation). An environment with RNGs of
    its own (e.g. Gymnasium's numpy generators) is reproducible only through that seed.
    """

    def __init__(
        self,
        env: TorchVecEnv,
        policy: nn.Module,
        config: PPOConfig = PPOConfig(),  # noqa: B008 (frozen, so sharing the default is safe)
        total_iterations: int | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        if not isinstance(config, PPOConfig):
            raise ValueError(f"config must be a PPOConfig, got {type(config).__name__}")
        if not isinstance(policy, nn.Module) or not hasattr(policy, "get_value"):
            raise ValueError(
                "policy must be a torch.nn.Module with forward(obs, action) and get_value"
            )
        for name in ("reset", "step", "n_envs"):
            if not hasattr(env, name):
                raise ValueError(f"env must be a TorchVecEnv (it has no {name!r})")
        self.env, self.policy, self.config = env, policy, config
        self.device = torch.device(device)
        self.n_envs = _check_int(env.n_envs, "env.n_envs")
        self.batch_size = config.n_steps * self.n_envs
        if self.batch_size % config.n_minibatches:
            raise ValueError(
                f"n_minibatches = {config.n_minibatches} does not divide the batch "
                f"B = n_steps * n_envs = {config.n_steps} * {self.n_envs} = {self.batch_size}"
            )
        self.minibatch_size = self.batch_size // config.n_minibatches
        if total_iterations is not None:
            total_iterations = _check_int(total_iterations, "total_iterations")
        elif config.anneal_lr:
            raise ValueError("anneal_lr needs total_iterations (or PPOConfig(anneal_lr=False))")
        self.total_iterations = total_iterations
        params = [p for p in policy.parameters() if p.requires_grad]
        if not params:
            raise ValueError("policy has no trainable parameters")
        self.optimizer = torch.optim.Adam(params, lr=config.learning_rate, eps=config.adam_eps)
        self.iteration = 0  # updates done
        self.global_step = 0  # env steps (E per vector step)
        self.agent_steps = 0  # env steps times agents per env
        self.reward_rms = _RunningMeanStd()
        self.episode_returns: list[float] = []
        self.episode_lengths: list[int] = []
        self._obs: Obs | None = None

    # ---------------------------------------------------------------- collection
    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        """Reset the env (and the per-episode accumulators); the next collect starts from here."""
        out = self.env.reset(seed=seed) if options is None else self.env.reset(seed, options)
        self._obs = out[0] if isinstance(out, tuple) else out  # (obs, info); bare obs tolerated
        self._ep_return: Tensor | None = None  # [E, *R] raw return of the running episodes
        self._ep_length = torch.zeros(self.n_envs, dtype=torch.long, device=self.device)
        self._disc_return: Tensor | None = None  # [E, *R] G for reward scaling
        self._disc_ended: Tensor | None = None  # [E, *R] ended at the previous step

    def _check_first_step(
        self, out: PolicyOutput, rew: Tensor, term: Tensor, trunc: Tensor
    ) -> None:
        if not isinstance(out, PolicyOutput):
            raise ValueError(f"policy.forward must return a PolicyOutput, got {type(out).__name__}")
        E = self.n_envs
        if rew.dim() < 1 or rew.shape[0] != E:
            raise ValueError(
                f"env rewards have shape {tuple(rew.shape)}, expected [{E}] or [{E}, N]"
            )
        if rew.device != self.device:
            raise ValueError(f"env rewards are on {rew.device}, the trainer on {self.device}")
        for name, x in (("log_prob", out.log_prob), ("entropy", out.entropy), ("value", out.value)):
            if x.shape != rew.shape:
                raise ValueError(
                    f"policy {name} has shape {tuple(x.shape)}; it must match the env's reward "
                    f"shape {tuple(rew.shape)}"
                )
        for name, x in (("terminated", term), ("truncated", trunc)):
            _pad_to(x, rew.shape, name)
        if _tleading(out.action) != E:
            raise ValueError(
                f"policy actions have leading dimension {_tleading(out.action)}, not {E}"
            )

    def collect(self) -> Rollout:
        """Run n_steps steps of every env from the current observation; GAE; return the Rollout.

        The first call resets the env (unseeded) unless :meth:`reset` was called. Raises
        ValueError for NaN/inf rewards or values, and for a truncation without
        ``info["final_observations"]``.
        """
        if self._obs is None:
            self.reset()
        cfg, T, E = self.config, self.config.n_steps, self.n_envs
        policy, env = self.policy, self.env
        obs = self._obs
        t0 = time.perf_counter()
        with torch.no_grad():
            for t in range(T):
                out = policy(obs)
                next_obs, rew, term, trunc, info = env.step(out.action, **out.env_kwargs)
                if t == 0:
                    self._check_first_step(out, rew, term, trunc)
                    R = rew.shape
                    ob = _tmap(lambda x: x.new_empty((T, *x.shape)), obs)
                    actions = out.action.new_empty((T, *out.action.shape))
                    log_probs = out.log_prob.new_empty((T, *R))
                    values = out.value.new_empty((T + 1, *R))
                    final_values = out.value.new_empty((T, *R))
                    rewards = rew.new_empty((T, *R))
                    terminated = torch.empty((T, *R), dtype=torch.bool, device=self.device)
                    truncated = torch.empty_like(terminated)
                    ep_return_at = rew.new_empty((T, *R))
                    ep_length_at = torch.empty((T, E), dtype=torch.long, device=self.device)
                    if self._ep_return is None or self._ep_return.shape != R:
                        self._ep_return = torch.zeros(R, dtype=rew.dtype, device=self.device)
                    ep_ret, ep_len = self._ep_return, self._ep_length
                _twrite(ob, t, obs)
                actions[t] = out.action
                log_probs[t] = out.log_prob
                values[t] = out.value
                rewards[t] = rew
                terminated[t] = _pad_to(term, R, "terminated")
                truncated[t] = _pad_to(trunc, R, "truncated")
                fo = info.get("final_observations")
                if fo is None:  # no env ended (else V(final obs) is NaN: caught after the loop)
                    final_values[t] = math.nan
                else:
                    final_values[t] = policy.get_value(fo)
                ended_t = terminated[t] | truncated[t]
                ep_ret += rew
                ep_len += 1
                ep_return_at[t] = ep_ret
                ep_length_at[t] = ep_len
                ep_ret.masked_fill_(ended_t, 0)
                ep_len.masked_fill_(ended_t.reshape(E, -1).all(1), 0)
                obs = next_obs
            values[T] = policy.get_value(obs)
        self._obs = obs
        self._collect_time = time.perf_counter() - t0
        ended = terminated | truncated
        # V(s_{t+1}): the next step's value, or V(final observation) where the episode ended
        next_values = torch.where(ended, final_values, values[1:])
        values = values[:T]
        self._check_rollout(rewards, values, log_probs, next_values, terminated, truncated)
        self.global_step += T * E
        self.agent_steps += T * rewards[0].numel()
        env_done = ended.reshape(T, E, -1).all(-1)
        if bool(env_done.any()):
            rets = ep_return_at[env_done].reshape(int(env_done.sum()), -1).double().mean(-1)
            self._new_returns = rets.tolist()
            self._new_lengths = ep_length_at[env_done].tolist()
            self.episode_returns += self._new_returns
            self.episode_lengths += self._new_lengths
        else:
            self._new_returns, self._new_lengths = [], []
        if cfg.normalize_rewards:
            rewards = self._scale_rewards(rewards, ended)
        advantages, returns = compute_gae(
            rewards, values, next_values, terminated, ended, cfg.gamma, cfg.gae_lambda
        )
        return Rollout(
            ob, actions, log_probs, values, rewards, terminated, truncated, next_values,
            advantages, returns,
        )  # fmt: skip

    def _check_rollout(
        self, rewards: Tensor, values: Tensor, log_probs: Tensor, next_values: Tensor,
        terminated: Tensor, truncated: Tensor,
    ) -> None:  # fmt: skip
        """One pass of finiteness checks per rollout (not per step: no sync in the loop)."""
        for name, x in (("rewards", rewards), ("values", values), ("log_probs", log_probs)):
            bad = ~torch.isfinite(x)
            if bool(bad.any()):
                t, e = (int(i) for i in bad.nonzero()[0][:2])
                who = "env" if name == "rewards" else "policy"
                raise ValueError(f"{who} returned NaN or infinite {name} (step {t}, env {e})")
        bad = truncated & ~terminated & ~torch.isfinite(next_values)
        if bool(bad.any()):
            t, e = (int(i) for i in bad.nonzero()[0][:2])
            raise ValueError(
                f"env {e} was truncated at step {t} but V(final observation) is not finite: "
                'the env must give info["final_observations"] (SAME_STEP autoreset)'
            )

    def _scale_rewards(self, rewards: Tensor, ended: Tensor) -> Tensor:
        """r / sqrt(Var[G] + 1e-8), G_t = r_{t+1} + gamma G_{t-1} (1 - ended_{t-1}) per env."""
        gamma = self.config.gamma
        G = self._disc_return if self._disc_return is not None else torch.zeros_like(rewards[0])
        prev = self._disc_ended if self._disc_ended is not None else torch.zeros_like(ended[0])
        Gs = torch.empty_like(rewards)
        for t in range(rewards.shape[0]):
            G = rewards[t] + gamma * G * (~prev).to(G.dtype)
            Gs[t] = G
            prev = ended[t]
        self._disc_return, self._disc_ended = G, prev
        self.reward_rms.update(Gs)
        return rewards / math.sqrt(self.reward_rms.var + 1e-8)

    # ---------------------------------------------------------------- update
    def current_lr(self) -> float:
        """lr (1 - k / total_iterations) for update k = self.iteration (anneal_lr), else lr."""
        cfg = self.config
        if not cfg.anneal_lr:
            return cfg.learning_rate
        return cfg.learning_rate * max(0.0, 1.0 - self.iteration / self.total_iterations)

    def update(self, rollout: Rollout) -> dict[str, float]:
        """update_epochs passes of n_minibatches Adam steps on L (module docstring).

        Each epoch draws a permutation of the B rows with ``torch.randperm`` (global RNG); with
        ``target_kl`` the epochs stop once an epoch's mean approx_kl exceeds it. Raises
        :class:`NonFiniteLossError` before the optimizer step whose loss or gradient norm is not
        finite (earlier minibatches of this update have been applied: restore a checkpoint).
        """
        cfg = self.config
        T, E = rollout.rewards.shape[:2]
        B = T * E
        if B != self.batch_size:
            raise ValueError(f"rollout has {T} x {E} rows, the trainer expects {self.batch_size}")
        lr = self.current_lr()
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        flat = lambda x: x.reshape(B, *x.shape[2:])  # noqa: E731
        obs = _tmap(flat, rollout.obs)
        actions, old_logp = flat(rollout.actions), flat(rollout.log_probs)
        old_v, adv_all, ret = flat(rollout.values), flat(rollout.advantages), flat(rollout.returns)
        params = [p for g in self.optimizer.param_groups for p in g["params"]]
        sums: dict[str, Tensor] = {}
        n_mb = 0
        epochs = 0
        for _ in range(cfg.update_epochs):
            perm = torch.randperm(B, device=self.device)
            epoch_kl = []
            for start in range(0, B, self.minibatch_size):
                idx = perm[start : start + self.minibatch_size]
                out = self.policy(_tmap(lambda x, i=idx: x[i], obs), action=actions[idx])
                adv = normalize_advantages(adv_all[idx]) if cfg.norm_adv else adv_all[idx]
                loss, stats = ppo_loss(
                    out.log_prob, old_logp[idx], adv, out.value, old_v[idx], ret[idx],
                    out.entropy, clip_coef=cfg.clip_coef, clip_vloss=cfg.clip_vloss,
                    ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
                )  # fmt: skip
                if not bool(torch.isfinite(loss)):
                    raise NonFiniteLossError(
                        f"PPO loss is {float(loss.detach())} at iteration {self.iteration} (policy loss "
                        f"{float(stats['policy_loss'])}, value loss {float(stats['value_loss'])}, "
                        f"entropy {float(stats['entropy'])}); the optimizer was not stepped"
                    )
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                if not bool(torch.isfinite(grad_norm)):
                    raise NonFiniteLossError(
                        f"gradient norm is {float(grad_norm)} at iteration {self.iteration}; "
                        "the optimizer was not stepped"
                    )
                self.optimizer.step()
                stats["grad_norm"] = grad_norm.detach()
                for k, v in stats.items():
                    sums[k] = sums[k] + v if k in sums else v
                epoch_kl.append(stats["approx_kl"])
                n_mb += 1
            epochs += 1
            if cfg.target_kl is not None and float(torch.stack(epoch_kl).mean()) > cfg.target_kl:
                break
        self.iteration += 1
        result = {k: float(v) / n_mb for k, v in sums.items()}
        result.update(
            explained_variance=explained_variance(old_v, ret),
            lr=lr,
            epochs=float(epochs),
            iteration=float(self.iteration),
        )
        return result

    def train_iteration(self) -> dict[str, float]:
        """collect + update; the stats of :meth:`update` plus iteration, global_step, agent_steps,
        episode_return / episode_length (means over the episodes finished in this rollout, when
        any), n_episodes, sps (env steps per second of collect + update) and collect_sps."""
        t0 = time.perf_counter()
        rollout = self.collect()
        t1 = time.perf_counter()
        stats = self.update(rollout)
        dt = time.perf_counter() - t0
        steps = self.batch_size
        stats.update(
            iteration=self.iteration,
            global_step=self.global_step,
            agent_steps=self.agent_steps,
            n_episodes=len(self._new_returns),
            sps=steps / dt,
            collect_sps=steps / max(t1 - t0, 1e-12),
        )
        if self._new_returns:
            stats["episode_return"] = float(np.mean(self._new_returns))
            stats["episode_length"] = float(np.mean(self._new_lengths))
        return stats

    # ---------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training (tensors, numbers, dicts only).

        As with ``nn.Module.state_dict`` the tensors are the live ones: ``torch.save`` it (or
        ``copy.deepcopy`` it) before training on."""
        state: dict[str, Any] = {
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "iteration": self.iteration,
            "global_step": self.global_step,
            "agent_steps": self.agent_steps,
            "reward_rms": self.reward_rms.state_dict(),
            "config": dataclasses.asdict(self.config),
            "total_iterations": self.total_iterations,
            "torch_rng_state": torch.get_rng_state(),
        }
        if self.device.type == "cuda":
            state["cuda_rng_state"] = torch.cuda.get_rng_state(self.device)
        return state

    def load_state_dict(self, state: dict[str, Any], restore_rng: bool = True) -> None:
        """Restore :meth:`state_dict`'s contents (and torch's RNG, unless ``restore_rng=False``).

        The env is not part of it: the next collect resets it (or call :meth:`reset`)."""
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.iteration = int(state["iteration"])
        self.global_step = int(state["global_step"])
        self.agent_steps = int(state["agent_steps"])
        self.reward_rms.load_state_dict(state["reward_rms"])
        if restore_rng:
            torch.set_rng_state(state["torch_rng_state"])
            if "cuda_rng_state" in state and self.device.type == "cuda":
                torch.cuda.set_rng_state(state["cuda_rng_state"], self.device)
        self._obs = None
