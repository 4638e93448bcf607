"""Actor-critic policies for the two flocking methods of Chapter 5, ready for PPO (``rl.ppo``).

Both are ``nn.Module`` s with ``forward(obs, action=None) -> PolicyOutput`` and
``get_value(obs) -> Tensor``. Observations arrive batched ``[B, N, ...]`` (B = environments, or a
minibatch of (time, env) rows during updates; N robots in dim 1, always whole). ``action=None``
samples from torch's global RNG; otherwise the given action is evaluated. ``log_prob``,
``entropy`` and ``value`` are ``[B, N]``.

`MLPPolicy` — the simple method (report §5.1.2). Observation o_i ∈ R^18 = (p_i, v_i, p_i − p_c,
12 LIDAR readings), scaled by a fixed vector (`simple_obs_scale`). Actor and critic are separate
MLPs. The report uses 2 hidden layers of 256 (``hidden=(256, 256)``); the default here is (64, 64)
with tanh, for training throughput. Gaussian head, per action component c ∈ {x, y}::

    std="state" (default, the report's 4 outputs + "normal parameter extractor", §3.2.1):
        (μ_x, μ_y, s_x, s_y) = h(o_i),  σ_c = softplus(s_c + b) + σ_min,
        b = softplus⁻¹(init_std − σ_min)    (torchrl's NormalParamExtractor, biased_softplus_1.0)
    std="param": (μ_x, μ_y) = h(o_i),  σ_c = exp(log_std_c), a free parameter (CleanRL)
    log π(a|o_i) = Σ_c [ −(a_c − μ_c)²/(2σ_c²) − log σ_c − ½ log 2π ]
    H = Σ_c [ ½ + ½ log 2π + log σ_c ]

Actions are unclipped samples; the environment clips them to [−3, 3]².

`AttentionPolicy` — the action-attention structure of Zhang et al. (report §5.2.5) for the Gibbs
method's dict observation (§5.2.1) with its discrete actions (A_j ∈ Δ^|A|); categorical head over
|A| = m·l + 2 actions. Inputs, scaled by
fixed constants (`gibbs_obs_scale`): the relative states o_ij = (p_j − p_i, v_j − v_i) and previous
action distributions A_j of the K (padded) neighbours, the ego state used as
(p_c − p_i, v_c − v_i, v_i, p_i) (relative quantities first, so the policy generalises over the
arena; the absolute position is kept, scaled by the half-size, for the walls) and the LIDAR.

``attention="report"`` (default; the report's reading of §5.2.5), per neighbour j ∈ N_i::

    q_j = ReLU(W_q o_ij + b_q),  v_j = ReLU(W_v o_ij + b_v)     (two separate embeddings of o_ij)
    k_j = ReLU(W_k A_j + b_k)                                     (key: the neighbour's A_j)
    w_j = softmax_{j ∈ N_i}(q_j·k_j / √d)                         (padded slots: w_j = 0)
    att_i = Σ_j w_j v_j                                           (no neighbour: att_i = 0)
    e_i = ReLU(W_e [ego_i, lidar_i] + b_e)
    logits_i = MLP([att_i, e_i])  ∈ R^|A|,   π(a|o_i) = softmax(logits_i)_a

``attention="ego"`` (standard multi-head attention, ``n_heads`` heads of size d/H): the query comes
from the ego embedding, keys and values from an embedding of the pair [o_ij, A_j]::

    h_ij = ReLU(W_o o_ij + W_a A_j + b),  Q_i = W_Q e_i,  K_j = W_K h_ij,  V_j = W_V h_ij
    w_hj = softmax_j(Q_ih·K_jh / √(d/H)),  att_i = W_out concat_h(Σ_j w_hj V_jh)

The embedding size d is not given by the report or Zhang et al.; the report notes that 64 or 128
are common in robotics (Yan et al. 2024). Default ``embed_dim=64`` for every embedding (q, k, v, e)
and for the head's hidden layers ``hidden=(64, 64)``. The critic (the report gives no value
network for this method) is by default a value head on the actor's features [att_i, e_i]
(``share_trunk=True``, the shared-trunk PPO agent of CleanRL's Atari script: the trunk is learnt
from both losses, weighted by PPO's value coefficient) — about half the update cost of a separate
critic, which matters on CPU; ``share_trunk=False`` gives the critic its own trunk of the same structure.
Only the real neighbour slots are embedded (see `_AttentionTrunk`), so the cost follows the
neighbourhood sizes, not K. ``env_kwargs={"action_distributions": probs}`` hands π(·|o_i)
(detached) to ``FlockingEnv.step``, which passes it on as the neighbours' next A_j. Sampling is by
inverse CDF (one uniform per robot from torch's global RNG).

Parameter sharing (default ``shared=True``): one network for every robot, so one policy drives
flocks of any size N. ``shared=False, n_agents=N`` gives each robot its own parameters (the
report's DTDE setting, §5.1.2): every weight is stacked ``[N, out, in]`` and applied in one einsum
over the agent dim (`AgentLinear`); `agent_policy` extracts robot i's network as a shared module.

Critic (``critic=``): ``"local"`` (default) — V(o_i), the report's independent learning;
``"central"`` — the CTDE extension of Chapter 7: robot i's value sees its own features f_i plus
the permutation-invariant pooling over all robots of its environment::

    V_i = MLP([f_i, mean_j f_j, max_j f_j])        (f_j: the critic's per-robot features: the
                                                    MLP critic's first hidden layer, the
                                                    attention critic's [att_j, e_j])

The actors use local information only, so execution stays decentralised.

Checkpoints: everything (weights, scales) is in ``state_dict()`` and loads with
``torch.load(..., weights_only=True)``; ``policy_config()`` is a JSON-serialisable dict of the
constructor arguments and ``from_config`` (or `policy_from_config`) rebuilds the module.

>>> import torch
>>> from flocking.config import FlockingConfig
>>> cfg = FlockingConfig(n_agents=4, n_obstacles=3)
>>> policy = MLPPolicy.for_config(cfg)
>>> out = policy(torch.zeros(2, 4, cfg.simple_observation_dim))     # 2 envs, 4 robots
>>> out.action.shape, out.log_prob.shape, out.value.shape, out.env_kwargs
(torch.Size([2, 4, 2]), torch.Size([2, 4]), torch.Size([2, 4]), {})
>>> attn = AttentionPolicy.for_config(cfg)
>>> obs = {
...     "ego": torch.zeros(2, 4, 8),
...     "neighbours": torch.zeros(2, 4, 8, 4),
...     "neighbour_mask": torch.zeros(2, 4, 8, dtype=torch.bool),   # nobody in range
...     "neighbour_actions": torch.zeros(2, 4, 8, 38),
...     "lidar": torch.full((2, 4, 12), 0.2),
... }
>>> out = attn(obs)
>>> out.action.dtype, out.action.shape, out.env_kwargs["action_distributions"].shape
(torch.int64, torch.Size([2, 4]), torch.Size([2, 4, 38]))
>>> MLPPolicy.from_config(policy.policy_config()).policy_config() == policy.policy_config()
True
>>> policy(torch.zeros(2, 4, 5))
Traceback (most recent call last):
...
ValueError: obs must have shape [B, N, 18] (B batch, N robots), got (2, 4, 5)
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flocking.config import FlockingConfig
from rl.ppo import PolicyOutput

__all__ = [
    "AgentLinear",
    "AttentionPolicy",
    "MLPPolicy",
    "gibbs_obs_scale",
    "policy_from_config",
    "simple_obs_scale",
]

_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
GIBBS_KEYS = ("ego", "neighbours", "neighbour_mask", "neighbour_actions", "lidar")


# ---------------------------------------------------------------------------- input scaling
def simple_obs_scale(config: FlockingConfig) -> Tensor:
    """Multipliers [6 + l] for the simple observation (p_i, v_i, p_i − p_c, LIDAR).

    Positions / arena half-size, velocities / terminal speed at the action bound (1.2 m/s),
    p_i − p_c / arena size, LIDAR / range: every input roughly in [−1, 1] (LIDAR in [0, 1]).

    >>> simple_obs_scale(FlockingConfig())[:6]
    tensor([0.1333, 0.1333, 0.8333, 0.8333, 0.0667, 0.0667])
    """
    half = config.arena_half_size
    v = config.terminal_speed(config.action_bound)
    v_scale = 1.0 / v if math.isfinite(v) else 1.0
    head = [1.0 / half] * 2 + [v_scale] * 2 + [1.0 / (2 * half)] * 2
    return torch.tensor(head + [1.0 / config.lidar_range] * config.lidar_rays)


def gibbs_obs_scale(config: FlockingConfig) -> dict[str, float]:
    """Multipliers for the Gibbs observation's parts (see `AttentionPolicy`).

    ``position`` (p_i, / arena half-size), ``target_offset`` (p_c − p_i, / arena size),
    ``velocity`` (v_i, v_c − v_i, v_j − v_i, / terminal speed at the largest Gibbs magnitude),
    ``neighbour_position`` (p_j − p_i, / interaction range) and ``lidar`` (/ LIDAR range).
    """
    v = config.terminal_speed(max(config.gibbs_magnitudes))
    return {
        "position": 1.0 / config.arena_half_size,
        "target_offset": 1.0 / (2 * config.arena_half_size),
        "velocity": 1.0 / v if math.isfinite(v) else 1.0,
        "neighbour_position": 1.0 / config.interaction_range,
        "lidar": 1.0 / config.lidar_range,
    }


# ---------------------------------------------------------------------------- building blocks
class AgentLinear(nn.Module):
    """A linear layer over inputs ``[B, N, ..., in]``, shared by all robots or one per robot.

    ``n_agents=None``: one weight ``[out, in]`` (``F.linear``, exactly ``nn.Linear``).
    ``n_agents=N``: stacked weights ``[N, out, in]`` and biases ``[N, out]``; robot n's rows use
    slice n, in one einsum over the agent dim (no loop over robots).
    """

    def __init__(
        self, in_features: int, out_features: int, n_agents: int | None = None, bias: bool = True
    ) -> None:
        super().__init__()
        self.in_features, self.out_features, self.n_agents = in_features, out_features, n_agents
        lead = () if n_agents is None else (n_agents,)
        self.weight = nn.Parameter(torch.empty(*lead, out_features, in_features))
        self.bias = nn.Parameter(torch.zeros(*lead, out_features)) if bias else None
        self.reset_parameters()

    def reset_parameters(self, gain: float = math.sqrt(2)) -> None:
        """Orthogonal weights with ``gain`` (per robot's slice), zero bias (CleanRL's init)."""
        with torch.no_grad():
            if self.n_agents is None:
                nn.init.orthogonal_(self.weight, gain)
            else:
                for w in self.weight:  # init only, never in forward
                    nn.init.orthogonal_(w, gain)
            if self.bias is not None:
                self.bias.zero_()

    def forward(self, x: Tensor) -> Tensor:
        if self.n_agents is None:
            return F.linear(x, self.weight, self.bias)
        B, N = x.shape[0], x.shape[1]
        if N != self.n_agents:
            raise ValueError(f"independent parameters for {self.n_agents} robots, got N = {N}")
        x3 = x.reshape(B, N, -1, self.in_features)
        y = torch.einsum("bnmi,noi->bnmo", x3, self.weight)
        if self.bias is not None:
            y = y + self.bias.unsqueeze(1)
        return y.reshape(*x.shape[:-1], self.out_features)

    def extra_repr(self) -> str:
        return f"{self.in_features}, {self.out_features}, n_agents={self.n_agents}"


def _mlp(
    sizes: Sequence[int], n_agents: int | None, activation: str, out_gain: float
) -> nn.Sequential:
    """Linear layers ``sizes[0] → … → sizes[-1]`` with ``activation`` between, orthogonal init."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = AgentLinear(sizes[i], sizes[i + 1], n_agents)
        last = i == len(sizes) - 2
        lin.reset_parameters(out_gain if last else math.sqrt(2))
        layers.append(lin)
        if not last:
            layers.append(_ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


def _pool(f: Tensor) -> Tensor:
    """[f_i, mean_j f_j, max_j f_j] over the robots (dim 1): permutation-equivariant per robot."""
    n = f.shape[1]
    mean = f.mean(1, keepdim=True).expand(-1, n, -1)
    mx = f.amax(1, keepdim=True).expand(-1, n, -1)
    return torch.cat((f, mean, mx), dim=-1)


def _check_hidden(hidden: Sequence[int], name: str = "hidden") -> tuple[int, ...]:
    out = tuple(hidden)
    if not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in out):
        raise ValueError(f"{name} must be positive integers, got {hidden!r}")
    return out


def _check_choice(name: str, value: Any, choices: Sequence[str]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")


def _check_agents(shared: bool, n_agents: int | None) -> int | None:
    if not isinstance(shared, bool):
        raise ValueError(f"shared must be a bool, got {shared!r}")
    if n_agents is not None and (
        not isinstance(n_agents, int) or isinstance(n_agents, bool) or n_agents < 1
    ):
        raise ValueError(f"n_agents must be None or a positive int, got {n_agents!r}")
    if not shared and n_agents is None:
        raise ValueError("shared=False (one network per robot) needs n_agents")
    return None if shared else n_agents


def _has_nan(t: Tensor) -> bool:
    """Any NaN in t? One fast reduction; the elementwise test only when the sum is not finite."""
    return not bool(torch.isfinite(t.sum())) and bool(torch.isnan(t).any())


def _check_finite_scale(name: str, t: Tensor) -> None:
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name} must be finite")


class _PolicyBase(nn.Module):
    """Config round trip and per-robot extraction, shared by both policies."""

    _config: dict[str, Any]

    def policy_config(self) -> dict[str, Any]:
        """The constructor arguments as a plain JSON-serialisable dict (plus ``"class"``)."""
        return {"class": type(self).__name__, **_jsonable(self._config)}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> _PolicyBase:
        """Rebuild a module from `policy_config` output (weights freshly initialised)."""
        cfg = dict(config)
        name = cfg.pop("class", cls.__name__)
        if name != cls.__name__:
            raise ValueError(f"config is for {name}, not {cls.__name__}")
        known = set(inspect.signature(cls.__init__).parameters) - {"self"}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"unknown {cls.__name__} arguments {sorted(unknown)}")
        return cls(**cfg)

    def agent_policy(self, i: int) -> _PolicyBase:
        """Robot i's network of an independent-parameter policy, as a shared-parameter module."""
        if self._config["shared"]:
            raise ValueError("agent_policy needs shared=False (the shared policy is every robot's)")
        n = self._config["n_agents"]
        if not 0 <= i < n:
            raise ValueError(f"robot index must be in [0, {n}), got {i}")
        cfg = self.policy_config()
        cfg.update(shared=True, n_agents=None)
        one = type(self).from_config(cfg)
        params = dict(self.named_parameters())
        state = {k: (v[i] if k in params else v) for k, v in self.state_dict().items()}
        one.load_state_dict(state)
        return one


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    if isinstance(x, Tensor):
        return [float(v) for v in x.reshape(-1)]
    return x


def policy_from_config(config: dict[str, Any]) -> MLPPolicy | AttentionPolicy:
    """Rebuild `MLPPolicy` or `AttentionPolicy` from ``policy_config()`` (its ``"class"`` key)."""
    classes = {"MLPPolicy": MLPPolicy, "AttentionPolicy": AttentionPolicy}
    name = config.get("class")
    if name not in classes:
        raise ValueError(f"config['class'] must be one of {tuple(classes)}, got {name!r}")
    return classes[name].from_config(config)  # type: ignore[return-value]


# ---------------------------------------------------------------------------- simple method
class MLPPolicy(_PolicyBase):
    """Gaussian actor and MLP critic for the simple scheme (report §5.1.2; module docstring).

    Args:
        obs_dim: D, the observation size (18 for the report's observation).
        hidden: hidden layer sizes of actor and critic; the report's is ``(256, 256)``.
        activation: ``"tanh"`` (default, CleanRL) or ``"relu"``.
        std: ``"state"`` (σ from the actor's 4 outputs through a biased softplus, the report's)
            or ``"param"`` (state-independent log σ parameter).
        init_std: σ at initialisation (both modes).
        min_std: σ_min, the lower bound of the biased softplus (``std="state"``).
        critic: ``"local"`` (V(o_i)) or ``"central"`` (CTDE: own features + mean/max pooling over
            the robots of the environment).
        shared: one network for every robot (default) or, with ``n_agents``, one per robot.
        n_agents: N, needed for ``shared=False`` (recorded, not enforced, when shared).
        obs_scale: multipliers ``[D]`` applied to the observation (``simple_obs_scale(config)``);
            None = no scaling. Kept as a buffer, so it is in the state_dict.
        action_dim: 2 (accelerations).
    """

    def __init__(
        self,
        obs_dim: int = 18,
        hidden: Sequence[int] = (64, 64),
        activation: str = "tanh",
        std: str = "state",
        init_std: float = 1.0,
        min_std: float = 1e-4,
        critic: str = "local",
        shared: bool = True,
        n_agents: int | None = None,
        obs_scale: Tensor | Sequence[float] | None = None,
        action_dim: int = 2,
    ) -> None:
        super().__init__()
        if not isinstance(obs_dim, int) or obs_dim < 1:
            raise ValueError(f"obs_dim must be a positive int, got {obs_dim!r}")
        if not isinstance(action_dim, int) or action_dim < 1:
            raise ValueError(f"action_dim must be a positive int, got {action_dim!r}")
        hidden = _check_hidden(hidden)
        _check_choice("activation", activation, tuple(_ACTIVATIONS))
        _check_choice("std", std, ("state", "param"))
        _check_choice("critic", critic, ("local", "central"))
        if not (math.isfinite(min_std) and min_std > 0):
            raise ValueError(f"min_std must be finite and > 0, got {min_std}")
        if not (math.isfinite(init_std) and init_std > min_std):
            raise ValueError(f"init_std must be finite and > min_std ({min_std}), got {init_std}")
        if not hidden and critic == "central":
            raise ValueError("critic='central' needs at least one hidden layer")
        groups = _check_agents(shared, n_agents)
        scale = torch.ones(obs_dim) if obs_scale is None else torch.as_tensor(obs_scale).float()
        if tuple(scale.shape) != (obs_dim,):
            raise ValueError(f"obs_scale must have shape [{obs_dim}], got {tuple(scale.shape)}")
        _check_finite_scale("obs_scale", scale)
        self._config = dict(
            obs_dim=obs_dim,
            hidden=hidden,
            activation=activation,
            std=std,
            init_std=float(init_std),
            min_std=float(min_std),
            critic=critic,
            shared=shared,
            n_agents=n_agents,
            obs_scale=None if obs_scale is None else scale,
            action_dim=action_dim,
        )
        self.obs_dim, self.action_dim, self.std_mode, self.critic_mode = (
            obs_dim,
            action_dim,
            std,
            critic,
        )
        self.shared, self.n_agents = shared, n_agents
        self.register_buffer("obs_scale", scale)
        n_out = 2 * action_dim if std == "state" else action_dim
        self.actor = _mlp((obs_dim, *hidden, n_out), groups, activation, 0.01)
        if std == "param":
            lead = () if groups is None else (groups,)
            self.log_std = nn.Parameter(torch.full((*lead, action_dim), math.log(init_std)))
        self._min_std = float(min_std)
        self._std_bias = math.log(math.expm1(init_std - min_std))  # softplus⁻¹(init − min)
        if critic == "local":
            self.critic = _mlp((obs_dim, *hidden, 1), groups, activation, 1.0)
        else:
            h0 = hidden[0]
            self.critic_encoder = _mlp((obs_dim, h0), groups, activation, math.sqrt(2))
            self.critic_encoder.append(_ACTIVATIONS[activation]())
            self.critic = _mlp((3 * h0, *hidden[1:], 1), groups, activation, 1.0)

    @classmethod
    def for_config(cls, config: FlockingConfig, **kwargs: Any) -> MLPPolicy:
        """A policy for ``config``'s simple observation, scaled by `simple_obs_scale`."""
        kwargs.setdefault("obs_dim", config.simple_observation_dim)
        kwargs.setdefault("obs_scale", simple_obs_scale(config))
        if not kwargs.get("shared", True):
            kwargs.setdefault("n_agents", config.n_agents)
        return cls(**kwargs)

    def _check(self, obs: Any) -> Tensor:
        if not isinstance(obs, Tensor):
            raise ValueError(
                f"obs must be a Tensor [B, N, {self.obs_dim}] (the simple scheme), got "
                f"{type(obs).__name__}"
            )
        if obs.dim() != 3 or obs.shape[-1] != self.obs_dim:
            raise ValueError(
                f"obs must have shape [B, N, {self.obs_dim}] (B batch, N robots), got "
                f"{tuple(obs.shape)}"
            )
        if not obs.is_floating_point():
            raise ValueError(f"obs must be floating point, got {obs.dtype}")
        if _has_nan(obs):
            raise ValueError("obs contains NaN")
        if not self.shared and obs.shape[1] != self.n_agents:
            raise ValueError(
                f"obs must have N = {self.n_agents} robots (independent parameters), got "
                f"{obs.shape[1]}"
            )
        return obs * self.obs_scale

    def _value(self, x: Tensor) -> Tensor:
        if self.critic_mode == "local":
            return self.critic(x).squeeze(-1)
        return self.critic(_pool(self.critic_encoder(x))).squeeze(-1)

    def distribution_params(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """(μ, σ), each ``[B, N, action_dim]``."""
        return self._params(self._check(obs))

    def _params(self, x: Tensor) -> tuple[Tensor, Tensor]:
        out = self.actor(x)
        if self.std_mode == "state":
            mean, s = out.split(self.action_dim, dim=-1)
            std = F.softplus(s + self._std_bias) + self._min_std
        else:
            mean = out
            log_std = self.log_std if self.shared else self.log_std.unsqueeze(0)
            std = log_std.exp().expand_as(mean)
        return mean, std

    @torch.no_grad()
    def mode(self, obs: Tensor) -> tuple[Tensor, dict[str, Any]]:
        """The distribution's mode μ(o_i) (deterministic evaluation) and no env kwargs."""
        return self._params(self._check(obs))[0], {}

    def forward(self, obs: Tensor, action: Tensor | None = None) -> PolicyOutput:
        x = self._check(obs)
        mean, std = self._params(x)
        if action is None:
            with torch.no_grad():
                action = mean + std * torch.randn_like(mean)
        elif tuple(action.shape) != tuple(mean.shape):
            raise ValueError(
                f"action must have shape {tuple(mean.shape)}, got {tuple(action.shape)}"
            )
        log_std = std.log()
        z = (action - mean) / std
        log_prob = (-0.5 * z * z - log_std - _LOG_SQRT_2PI).sum(-1)
        entropy = (0.5 + _LOG_SQRT_2PI + log_std).sum(-1)
        return PolicyOutput(action, log_prob, entropy, self._value(x), {})

    def get_value(self, obs: Tensor) -> Tensor:
        """V ``[B, N]``."""
        return self._value(self._check(obs))


# ---------------------------------------------------------------------------- Gibbs method
class _Packed(NamedTuple):
    """The real neighbour slots of a batch, packed: flat slot ids, their robot rows, inputs."""

    sel: Tensor  # [S] ids of the True slots in the flattened [B·N·K] mask
    row: Tensor  # [S] the robot row (in [B·N]) each slot belongs to
    o: Tensor  # [S, 4] relative states o_ij
    a: Tensor  # [S, |A|] A_j


def _pack(o: Tensor, a: Tensor, mask: Tensor) -> _Packed:
    K = mask.shape[-1]
    sel = mask.reshape(-1).nonzero().squeeze(1)
    return _Packed(
        sel,
        torch.div(sel, K, rounding_mode="floor"),
        o.reshape(-1, o.shape[-1]).index_select(0, sel),
        a.reshape(-1, a.shape[-1]).index_select(0, sel),
    )


class _AttentionTrunk(nn.Module):
    """Per-robot features [att_i, e_i] ``[B, N, 2d]`` from the scaled Gibbs inputs.

    Two exact evaluations of the same formulas: ``packed`` (shared parameters) embeds only the
    real neighbour slots (S of the B·N·K; the softmax runs on the dense [B·N, K] scores, padded
    slots at −∞, and Σ_j w_j v_j is an index_add), so the cost follows the actual neighbourhood
    sizes; the dense path (independent parameters) runs every slot through the per-robot einsum
    and masks. Both give w_j = 0 for padded slots and att_i = 0 for a robot without neighbours.
    """

    def __init__(
        self,
        n_actions: int,
        n_lidar: int,
        d: int,
        attention: str,
        n_heads: int,
        groups: int | None,
    ) -> None:
        super().__init__()
        self.attention, self.d, self.n_heads = attention, d, n_heads
        self.packed = groups is None
        self.embed_self = AgentLinear(8 + n_lidar, d, groups)  # e_i from [ego_i, lidar_i]
        if attention == "report":
            self.embed_q = AgentLinear(4, d, groups)
            self.embed_v = AgentLinear(4, d, groups)
            self.embed_k = AgentLinear(n_actions, d, groups)
        else:
            self.embed_o = AgentLinear(4, d, groups)
            self.embed_a = AgentLinear(n_actions, d, groups, bias=False)  # one bias for h_ij
            self.query = AgentLinear(d, d, groups)
            self.key_value = AgentLinear(d, 2 * d, groups)
            self.out = AgentLinear(d, d, groups)
            for lin in (self.query, self.key_value, self.out):
                lin.reset_parameters(1.0)
        self.scale = 1.0 / math.sqrt(d if attention == "report" else d // n_heads)

    def forward(
        self, me: Tensor, o: Tensor, a: Tensor, mask: Tensor, packed: _Packed | None = None
    ) -> Tensor:
        e = F.relu_(self.embed_self(me))  # [B, N, d]
        if self.packed:
            att = self._attend_packed(e, mask, packed if packed is not None else _pack(o, a, mask))
        else:
            att = self._attend_dense(e, o, a, mask)
        return torch.cat((att, e), dim=-1)

    def _attend_dense(self, e: Tensor, o: Tensor, a: Tensor, mask: Tensor) -> Tensor:
        neg = torch.finfo(o.dtype).min
        if self.attention == "report":
            q, v = F.relu_(self.embed_q(o)), F.relu_(self.embed_v(o))  # [B, N, K, d]
            k = F.relu_(self.embed_k(a))
            s = torch.linalg.vecdot(q, k) * self.scale  # [B, N, K]
            w = torch.softmax(s.masked_fill(~mask, neg), dim=-1) * mask  # no neighbour: w = 0
            return torch.matmul(w.unsqueeze(-2), v).squeeze(-2)  # Σ_j w_j v_j, [B, N, d]
        B, N, K = o.shape[:3]
        H, dh = self.n_heads, self.d // self.n_heads
        h = F.relu_(self.embed_o(o) + self.embed_a(a))  # [B, N, K, d]
        kk, vv = self.key_value(h).view(B, N, K, 2, H, dh).unbind(3)  # [B, N, K, H, dh]
        q = self.query(e).view(B, N, H, 1, dh)
        s = torch.matmul(q, kk.permute(0, 1, 3, 4, 2)).squeeze(-2) * self.scale  # [B, N, H, K]
        m = mask.unsqueeze(2)
        w = torch.softmax(s.masked_fill(~m, neg), dim=-1) * m
        att = torch.matmul(w.unsqueeze(-2), vv.transpose(2, 3)).reshape(B, N, self.d)
        return self.out(att)

    def _attend_packed(self, e: Tensor, mask: Tensor, p: _Packed) -> Tensor:
        B, N, K = mask.shape
        neg = torch.finfo(e.dtype).min
        if self.attention == "report":
            q, v = F.relu_(self.embed_q(p.o)), F.relu_(self.embed_v(p.o))  # [S, d]
            k = F.relu_(self.embed_k(p.a))
            s = torch.linalg.vecdot(q, k) * self.scale  # [S]
            dense = e.new_full((B * N * K,), neg).index_put((p.sel,), s)
            w = torch.softmax(dense.view(B * N, K), dim=-1).view(-1).index_select(0, p.sel)
            att = e.new_zeros(B * N, self.d).index_add(0, p.row, w.unsqueeze(-1) * v)
            return att.view(B, N, self.d)
        H, dh = self.n_heads, self.d // self.n_heads
        S = p.sel.shape[0]
        h = F.relu_(self.embed_o(p.o) + self.embed_a(p.a))  # [S, d]
        kk, vv = self.key_value(h).view(S, 2, H, dh).unbind(1)  # [S, H, dh]
        q = self.query(e).view(B * N, H, dh).index_select(0, p.row)
        s = torch.linalg.vecdot(q, kk) * self.scale  # [S, H]
        dense = e.new_full((B * N * K, H), neg).index_put((p.sel,), s)
        w = torch.softmax(dense.view(B * N, K, H), dim=1).view(-1, H).index_select(0, p.sel)
        att = e.new_zeros(B * N, H, dh).index_add(0, p.row, w.unsqueeze(-1) * vv)
        return self.out(att.view(B, N, self.d))


class AttentionPolicy(_PolicyBase):
    """Action-attention actor-critic for the Gibbs scheme (report §5.2.5; module docstring).

    Args:
        n_actions: |A| = m·l + 2 (``config.n_gibbs_actions``, 38 by default).
        n_lidar: l, the LIDAR readings per robot (12).
        embed_dim: d, the embedding size (64; the report gives none, 64 or 128 are common).
        hidden: hidden layer sizes of the MLP from [att_i, e_i] to the logits (and to V).
        activation: the head MLP's activation, ``"relu"`` (default) or ``"tanh"``; the
            embeddings are linear + ReLU as in the report.
        attention: ``"report"`` (q, v from o_ij, k from A_j) or ``"ego"`` (multi-head, query from
            the ego embedding, keys/values from [o_ij, A_j]).
        n_heads: heads of ``attention="ego"`` (must divide ``embed_dim``).
        critic: ``"local"`` or ``"central"`` (CTDE pooling over the robots, see the module).
        share_trunk: the value head reads the actor's features [att_i, e_i] (default) instead
            of a trunk of its own.
        shared, n_agents: parameter sharing (default) or one network per robot (``n_agents``).
        obs_scale: `gibbs_obs_scale(config)`'s dict; None = no scaling. Kept as buffers.
    """

    def __init__(
        self,
        n_actions: int = 38,
        n_lidar: int = 12,
        embed_dim: int = 64,
        hidden: Sequence[int] = (64, 64),
        activation: str = "relu",
        attention: str = "report",
        n_heads: int = 4,
        critic: str = "local",
        share_trunk: bool = True,
        shared: bool = True,
        n_agents: int | None = None,
        obs_scale: dict[str, float] | None = None,
    ) -> None:
        super().__init__()
        for name, val in (("n_actions", n_actions), ("n_lidar", n_lidar), ("embed_dim", embed_dim)):
            if not isinstance(val, int) or isinstance(val, bool) or val < 1:
                raise ValueError(f"{name} must be a positive int, got {val!r}")
        hidden = _check_hidden(hidden)
        _check_choice("activation", activation, tuple(_ACTIVATIONS))
        _check_choice("attention", attention, ("report", "ego"))
        _check_choice("critic", critic, ("local", "central"))
        if attention == "ego" and (
            not isinstance(n_heads, int) or n_heads < 1 or embed_dim % n_heads
        ):
            raise ValueError(f"n_heads must divide embed_dim={embed_dim}, got {n_heads!r}")
        groups = _check_agents(shared, n_agents)
        keys = ("position", "target_offset", "velocity", "neighbour_position", "lidar")
        scales = dict.fromkeys(keys, 1.0)
        if obs_scale is not None:
            unknown = set(obs_scale) - set(keys)
            if unknown:
                raise ValueError(f"obs_scale keys must be among {keys}, got {sorted(unknown)}")
            scales.update({k: float(v) for k, v in obs_scale.items()})
            if not all(math.isfinite(v) for v in scales.values()):
                raise ValueError("obs_scale values must be finite")
        self._config = dict(
            n_actions=n_actions,
            n_lidar=n_lidar,
            embed_dim=embed_dim,
            hidden=hidden,
            activation=activation,
            attention=attention,
            n_heads=n_heads,
            critic=critic,
            share_trunk=bool(share_trunk),
            shared=shared,
            n_agents=n_agents,
            obs_scale=None if obs_scale is None else scales,
        )
        self.n_actions, self.n_lidar, self.critic_mode = n_actions, n_lidar, critic
        self.shared, self.n_agents, self.share_trunk = shared, n_agents, bool(share_trunk)
        # ego (p_i, v_i, p_c, v_c) → (p_c − p_i, v_c − v_i, v_i, p_i), scaled: one fixed matrix
        t = torch.zeros(8, 8)
        eye = torch.eye(2)
        t[0:2, 0:2], t[4:6, 0:2] = -eye, eye  # p_c − p_i
        t[2:4, 2:4], t[6:8, 2:4] = -eye, eye  # v_c − v_i
        t[2:4, 4:6] = eye  # v_i
        t[0:2, 6:8] = eye  # p_i
        col = torch.tensor([scales["target_offset"]] * 2 + [scales["velocity"]] * 4)
        col = torch.cat((col, torch.full((2,), scales["position"])))
        self.register_buffer("ego_transform", t * col)  # features = ego @ ego_transform
        nb = [scales["neighbour_position"]] * 2 + [scales["velocity"]] * 2
        self.register_buffer("neighbour_scale", torch.tensor(nb))
        self.register_buffer("lidar_scale", torch.tensor(scales["lidar"]))
        d = embed_dim
        self.actor_trunk = _AttentionTrunk(n_actions, n_lidar, d, attention, n_heads, groups)
        self.actor_head = _mlp((2 * d, *hidden, n_actions), groups, activation, 0.01)
        if not share_trunk:
            self.critic_trunk = _AttentionTrunk(n_actions, n_lidar, d, attention, n_heads, groups)
        f = 2 * d if critic == "local" else 6 * d
        self.critic_head = _mlp((f, *hidden, 1), groups, activation, 1.0)

    @classmethod
    def for_config(cls, config: FlockingConfig, **kwargs: Any) -> AttentionPolicy:
        """A policy for ``config``'s Gibbs observation and action set, scaled by `gibbs_obs_scale`."""
        kwargs.setdefault("n_actions", config.n_gibbs_actions)
        kwargs.setdefault("n_lidar", config.lidar_rays)
        kwargs.setdefault("obs_scale", gibbs_obs_scale(config))
        if not kwargs.get("shared", True):
            kwargs.setdefault("n_agents", config.n_agents)
        return cls(**kwargs)

    def _check(self, obs: Any) -> tuple[Tensor, Tensor, Tensor, Tensor, _Packed | None]:
        """Validate the dict; return the scaled (self inputs, o_ij, A_j, mask, packed slots)."""
        A, L = self.n_actions, self.n_lidar
        expected = (
            f"ego [B, N, 8], neighbours [B, N, K, 4], neighbour_mask [B, N, K] bool, "
            f"neighbour_actions [B, N, K, {A}], lidar [B, N, {L}]"
        )
        if not isinstance(obs, dict) or not all(k in obs for k in GIBBS_KEYS):
            got = sorted(obs) if isinstance(obs, dict) else type(obs).__name__
            raise ValueError(f"obs must be the Gibbs dict with {expected}; got {got}")
        ego, nb, mask, acts, lid = (obs[k] for k in GIBBS_KEYS)
        if not all(isinstance(t, Tensor) for t in (ego, nb, mask, acts, lid)):
            raise ValueError(f"obs values must be Tensors: {expected}")
        ok = ego.dim() == 3 and ego.shape[-1] == 8
        if ok:
            B, N = ego.shape[:2]
            K = nb.shape[2] if nb.dim() == 4 else -1
            ok = (
                tuple(nb.shape) == (B, N, K, 4)
                and tuple(mask.shape) == (B, N, K)
                and tuple(acts.shape) == (B, N, K, A)
                and tuple(lid.shape) == (B, N, L)
            )
        if not ok:
            shapes = {k: tuple(obs[k].shape) for k in GIBBS_KEYS}
            raise ValueError(f"obs must have {expected}; got {shapes}")
        if mask.dtype != torch.bool:
            raise ValueError(f"neighbour_mask must be bool, got {mask.dtype}")
        for k, t in (("ego", ego), ("neighbours", nb), ("neighbour_actions", acts), ("lidar", lid)):
            if not t.is_floating_point():
                raise ValueError(f"obs[{k!r}] must be floating point, got {t.dtype}")
            if _has_nan(t):
                raise ValueError(f"obs[{k!r}] contains NaN")
        if not self.shared and N != self.n_agents:
            raise ValueError(
                f"obs must have N = {self.n_agents} robots (independent parameters), got {N}"
            )
        me = torch.cat((ego @ self.ego_transform, lid * self.lidar_scale), dim=-1)
        o = nb * self.neighbour_scale
        packed = _pack(o, acts, mask) if self.shared else None  # once for actor and critic
        return me, o, acts, mask, packed

    def _value(self, inputs: tuple[Any, ...], actor_features: Tensor | None) -> Tensor:
        if self.share_trunk:
            f = actor_features if actor_features is not None else self.actor_trunk(*inputs)
        else:
            f = self.critic_trunk(*inputs)
        if self.critic_mode == "central":
            f = _pool(f)
        return self.critic_head(f).squeeze(-1)

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        """Action preferences ``[B, N, |A|]`` (π = softmax)."""
        return self.actor_head(self.actor_trunk(*self._check(obs)))

    @torch.no_grad()
    def mode(self, obs: dict[str, Tensor]) -> tuple[Tensor, dict[str, Any]]:
        """The most probable action argmax_a π(a|o_i), and π passed on to the neighbours as A_j."""
        probs = torch.softmax(self.logits(obs), dim=-1)
        return probs.argmax(-1), {"action_distributions": probs}

    def forward(self, obs: dict[str, Tensor], action: Tensor | None = None) -> PolicyOutput:
        inputs = self._check(obs)
        feats = self.actor_trunk(*inputs)
        logp_all = torch.log_softmax(self.actor_head(feats), dim=-1)  # [B, N, |A|]
        probs = logp_all.exp()
        if action is None:
            with torch.no_grad():  # inverse CDF: one uniform per robot (multinomial draws |A|)
                u = torch.rand(*probs.shape[:-1], 1, dtype=probs.dtype, device=probs.device)
                action = torch.searchsorted(probs.cumsum(-1), u, right=True).squeeze(-1)
                action = action.clamp_max_(self.n_actions - 1)
        else:
            if tuple(action.shape) != tuple(probs.shape[:-1]):
                raise ValueError(
                    f"action must have shape {tuple(probs.shape[:-1])} (indices), got "
                    f"{tuple(action.shape)}"
                )
            action = action.long()
        log_prob = logp_all.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        entropy = -(probs * logp_all).sum(-1)
        value = self._value(inputs, feats)
        return PolicyOutput(
            action, log_prob, entropy, value, {"action_distributions": probs.detach()}
        )

    def get_value(self, obs: dict[str, Tensor]) -> Tensor:
        """V ``[B, N]``."""
        return self._value(self._check(obs), None)
