"""Parametrised policies pi_theta(a|s) and value functions V_pi(s, w) as torch modules (Section 3.2.1).

Both policies are one network h(s, theta) (an MLP; "no hidden layer" makes it linear) turned into a
probability distribution over actions:

* :class:`SoftmaxPolicy` -- finite action sets, pi(a|s) = softmax(h(s, theta))_a (Definition 3.8).
* :class:`GaussianPolicy` -- A subset of R^d, one network with 2d outputs: the first d are the
  means mu_i, the last d pass through f = softplus or exp to give the standard deviations
  sigma_i = f(h_{d+i}), and pi(a|s) = prod_i N(a_i; mu_i, sigma_i^2).

  The report writes "the first d/2 components ... correspond to the mean, and the last d/2 ... the
  variance" of an output with 2d components; it means the first d and the last d (one mean and one
  deviation per action component). It also squares f(h), so f gives the standard deviation, not
  the variance; that is what is implemented.

:class:`ValueFunction` is the baseline V_pi(s, w) of Section 3.2.3 (Algorithms 2 and 3).

Symbols and shapes (B = batch of observations, possibly empty)::

    obs        [..., obs_dim]   float; a Discrete observation is one-hot encoded (see one_hot)
    logits h   [..., n_actions] SoftmaxPolicy preferences
    action     [...]            int64 (SoftmaxPolicy) or [..., action_dim] float (GaussianPolicy)
    log_prob   [...]            log pi(a|s), summed over action components for the Gaussian
    V(s, w)    [...]            ValueFunction

The tabular special case: a one-hot observation e_s and no hidden layer and no bias make
h(s, theta) = theta[s, :], so ``SoftmaxPolicy.tabular(S, A)`` is exactly the tabular softmax
:func:`rl.softmax_policy` with ``logits = policy.table()``.

>>> import torch
>>> pi = SoftmaxPolicy.tabular(4, 4)
>>> pi.probs(one_hot([0, 3], 4)).detach()   # theta = 0: the uniform policy of Example 3.2
tensor([[0.2500, 0.2500, 0.2500, 0.2500],
        [0.2500, 0.2500, 0.2500, 0.2500]])
>>> action, log_prob = pi.act(one_hot(0, 4), generator=torch.Generator().manual_seed(0))
>>> action.shape, round(float(log_prob.exp()), 4)
(torch.Size([]), 0.25)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical, Independent, Normal

__all__ = ["SoftmaxPolicy", "GaussianPolicy", "ValueFunction", "mlp", "one_hot"]


def _check_hidden(hidden: Sequence[int]) -> tuple[int, ...]:
    hidden = tuple(hidden)
    if any(int(h) != h or h < 1 for h in hidden):
        raise ValueError(f"hidden layer sizes must be positive integers, got {hidden}")
    return tuple(int(h) for h in hidden)


def _check_dim(n: int, name: str) -> int:
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"{name} must be a positive integer, got {n!r}")
    return int(n)


def mlp(
    in_dim: int,
    out_dim: int,
    hidden: Sequence[int] = (64, 64),
    activation: Callable[[], nn.Module] = nn.Tanh,
    bias: bool = True,
) -> nn.Sequential:
    """Linear -> activation -> ... -> Linear; with ``hidden=()`` one linear map (a perceptron).

    >>> mlp(3, 2, hidden=(8,))
    Sequential(
      (0): Linear(in_features=3, out_features=8, bias=True)
      (1): Tanh()
      (2): Linear(in_features=8, out_features=2, bias=True)
    )
    """
    sizes = (_check_dim(in_dim, "in_dim"), *_check_hidden(hidden), _check_dim(out_dim, "out_dim"))
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1], bias=bias))
        if i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


def one_hot(s: Any, n: int) -> torch.Tensor:
    """e_s as float32 [..., n]: the observation of state s in the tabular special case.

    >>> one_hot([2, 0], 3)
    tensor([[0., 0., 1.],
            [1., 0., 0.]])
    """
    s = torch.as_tensor(np.asarray(s), dtype=torch.int64)
    if s.numel() and (int(s.min()) < 0 or int(s.max()) >= n):
        raise ValueError(f"states must lie in [0, {n}), got {s.tolist()}")
    return nn.functional.one_hot(s, n).to(torch.float32)


class _Module(nn.Module):
    """Shared input checking: obs -> float32 tensor [..., obs_dim] with finite entries."""

    obs_dim: int

    def _obs(self, obs: Any) -> torch.Tensor:
        if isinstance(obs, torch.Tensor):
            x = obs.to(torch.float32)
        else:
            try:
                x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
            except (TypeError, ValueError) as err:
                raise ValueError(f"observation must be an array of numbers ({err})") from None
        if x.ndim == 0 or x.shape[-1] != self.obs_dim:
            raise ValueError(
                f"observation must have shape [..., {self.obs_dim}], got {tuple(x.shape)}"
            )
        if not torch.isfinite(x).all():
            raise ValueError("observation contains NaN or infinite entries")
        return x


class SoftmaxPolicy(_Module):
    """pi_theta(a|s) = softmax(h(s, theta))_a with h an MLP (Definition 3.8, Section 3.2.1).

    Parameters
    ----------
    obs_dim, n_actions : int
        Sizes of the observation vector and of the action set A = {0, ..., n_actions - 1}.
    hidden : sequence of int
        Hidden layer widths of h; ``()`` makes h linear.
    activation : callable returning an nn.Module
        Non-linearity between layers (default tanh).
    bias : bool
        Whether the linear layers have biases (``False`` with ``hidden=()`` is the tabular case).

    ``distribution(obs, mask)`` accepts an optional boolean ``mask`` [..., n_actions] of available
    actions A(s) (``info["action_mask"]`` of the grid worlds); masked actions get probability 0.

    >>> pi = SoftmaxPolicy(4, 2, hidden=(16,))
    >>> pi.probs(torch.zeros(3, 4)).shape
    torch.Size([3, 2])
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        hidden: Sequence[int] = (64, 64),
        activation: Callable[[], nn.Module] = nn.Tanh,
        bias: bool = True,
    ) -> None:
        super().__init__()
        self.obs_dim = _check_dim(obs_dim, "obs_dim")
        self.n_actions = _check_dim(n_actions, "n_actions")
        self.h = mlp(self.obs_dim, self.n_actions, hidden, activation, bias)

    @classmethod
    def tabular(cls, n_states: int, n_actions: int, logits: Any = None) -> SoftmaxPolicy:
        """The tabular softmax pi(a|s) = softmax(theta[s, :]): one-hot input, one bias-free layer.

        ``logits`` [S, A] sets theta (zeros, the uniform policy, by default).

        >>> pi = SoftmaxPolicy.tabular(2, 2, logits=[[0.0, math.log(3.0)], [0.0, 0.0]])
        >>> pi.probs(one_hot(0, 2)).detach()
        tensor([0.2500, 0.7500])
        """
        policy = cls(n_states, n_actions, hidden=(), bias=False)
        theta = np.zeros((n_states, n_actions)) if logits is None else np.asarray(logits, float)
        policy.set_table(theta)
        return policy

    def _linear(self) -> nn.Linear:
        if len(self.h) != 1 or self.h[0].bias is not None:
            raise ValueError("table() needs the tabular case (hidden=(), bias=False)")
        return self.h[0]

    def table(self) -> np.ndarray:
        """theta [S, A] of the tabular case: h(e_s) = theta[s, :] (float64 copy)."""
        return self._linear().weight.detach().T.to(torch.float64).numpy().copy()

    def set_table(self, logits: Any) -> None:
        """Set theta [S, A] of the tabular case."""
        theta = torch.as_tensor(np.asarray(logits, dtype=np.float32))
        lin = self._linear()
        if tuple(theta.shape) != (self.obs_dim, self.n_actions):
            raise ValueError(
                f"logits must have shape ({self.obs_dim}, {self.n_actions}), got {tuple(theta.shape)}"
            )
        if not torch.isfinite(theta).all():
            raise ValueError("logits contain NaN or infinite entries")
        with torch.no_grad():
            lin.weight.copy_(theta.T)

    def logits(self, obs: Any, mask: Any = None) -> torch.Tensor:
        """h(s, theta) [..., n_actions]; -inf on actions outside the mask."""
        h = self.h(self._obs(obs))
        if mask is not None:
            m = torch.as_tensor(np.asarray(mask)).to(torch.bool)
            try:
                ok = torch.broadcast_shapes(m.shape, h.shape) == h.shape
            except RuntimeError:
                ok = False
            if not ok:
                raise ValueError(f"mask must have shape {tuple(h.shape)}, got {tuple(m.shape)}")
            if not m.any(dim=-1).all():
                raise ValueError("mask must allow at least one action in every state")
            h = h.masked_fill(~m, -math.inf)
        return h

    def distribution(self, obs: Any, mask: Any = None) -> Categorical:
        """The categorical distribution pi(.|s) for a batch of observations."""
        return Categorical(logits=self.logits(obs, mask))

    def probs(self, obs: Any, mask: Any = None) -> torch.Tensor:
        """pi(.|s) [..., n_actions]."""
        return torch.softmax(self.logits(obs, mask), dim=-1)

    def _action(self, action: Any, batch_shape: torch.Size) -> torch.Tensor:
        a = torch.as_tensor(np.asarray(action) if not isinstance(action, torch.Tensor) else action)
        if a.is_floating_point():
            if not torch.isfinite(a).all():
                raise ValueError("action contains NaN or infinite entries")
            if not torch.equal(a, a.round()):
                raise ValueError("actions of a SoftmaxPolicy must be integers")
        a = a.to(torch.int64)
        if a.shape != batch_shape:
            raise ValueError(f"action must have shape {tuple(batch_shape)}, got {tuple(a.shape)}")
        if a.numel() and (int(a.min()) < 0 or int(a.max()) >= self.n_actions):
            raise ValueError(f"actions must lie in [0, {self.n_actions}), got {a.tolist()}")
        return a

    def log_prob(self, obs: Any, action: Any, mask: Any = None) -> torch.Tensor:
        """log pi(a|s) [...] (differentiable in theta)."""
        logp = torch.log_softmax(self.logits(obs, mask), dim=-1)
        a = self._action(action, logp.shape[:-1])
        out = logp.gather(-1, a.unsqueeze(-1)).squeeze(-1)
        if not torch.isfinite(out).all():
            raise ValueError("action outside the mask (probability zero)")
        return out

    def act(
        self, obs: Any, mask: Any = None, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample a ~ pi(.|s); returns (action [...] int64, log pi(a|s) [...] differentiable)."""
        logp = torch.log_softmax(self.logits(obs, mask), dim=-1)
        flat = logp.detach().exp().reshape(-1, self.n_actions)
        a = torch.multinomial(flat, 1, generator=generator).reshape(logp.shape[:-1])
        return a, logp.gather(-1, a.unsqueeze(-1)).squeeze(-1)


class GaussianPolicy(_Module):
    """pi_theta(a|s) = prod_i N(a_i; mu_i(s), sigma_i(s)^2), one network with 2d outputs (3.2.1).

    h(s, theta) in R^{2d}: mu = h[:d], sigma = f(h[d:]) with f = softplus (f(x) = log(1 + e^x),
    the default) or exp. ``min_std`` is added to sigma to keep log pi finite.

    Parameters
    ----------
    obs_dim, action_dim : int
        Sizes of the observation and of the action vector (d).
    hidden, activation, bias : as for :class:`SoftmaxPolicy` (``hidden=(), bias=False`` with
        one-hot observations gives a table of means and pre-deviations per state, ``table()``).
    std : "softplus" or "exp"
        The positive map f.
    init_std : float
        The initial sigma where the last layer's pre-deviation output is zero: the bias of the
        deviation half of the last layer (or, without bias, nothing) is set so f(b) = init_std.

    >>> pi = GaussianPolicy(3, 1, hidden=(8,))
    >>> a, logp = pi.act(torch.zeros(5, 3), generator=torch.Generator().manual_seed(0))
    >>> a.shape, logp.shape
    (torch.Size([5, 1]), torch.Size([5]))
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden: Sequence[int] = (64, 64),
        std: Literal["softplus", "exp"] = "softplus",
        activation: Callable[[], nn.Module] = nn.Tanh,
        bias: bool = True,
        init_std: float = 1.0,
        min_std: float = 1e-4,
    ) -> None:
        super().__init__()
        if std not in ("softplus", "exp"):
            raise ValueError(f"std must be 'softplus' or 'exp', got {std!r}")
        if not (init_std > min_std >= 0.0) or not math.isfinite(init_std):
            raise ValueError(f"need init_std > min_std >= 0, got {init_std}, {min_std}")
        self.obs_dim = _check_dim(obs_dim, "obs_dim")
        self.action_dim = _check_dim(action_dim, "action_dim")
        self.std_kind = std
        self.min_std = float(min_std)
        self.h = mlp(self.obs_dim, 2 * self.action_dim, hidden, activation, bias)
        last = self.h[-1]
        if last.bias is not None:
            target = init_std - min_std
            pre = math.log(target) if std == "exp" else math.log(math.expm1(target))
            with torch.no_grad():
                last.bias[self.action_dim :] = pre

    def _f(self, x: torch.Tensor) -> torch.Tensor:
        f = nn.functional.softplus(x) if self.std_kind == "softplus" else torch.exp(x)
        return f + self.min_std

    def mean_std(self, obs: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu [..., d], sigma [..., d])."""
        h = self.h(self._obs(obs))
        d = self.action_dim
        return h[..., :d], self._f(h[..., d:])

    def distribution(self, obs: Any) -> Independent:
        """prod_i N(mu_i, sigma_i^2) as a torch distribution with event shape [d]."""
        mu, sigma = self.mean_std(obs)
        return Independent(Normal(mu, sigma), 1)

    def table(self) -> np.ndarray:
        """The tabular case's [S, 2d] table h(e_s) (means then pre-deviations)."""
        if len(self.h) != 1 or self.h[0].bias is not None:
            raise ValueError("table() needs the tabular case (hidden=(), bias=False)")
        return self.h[0].weight.detach().T.to(torch.float64).numpy().copy()

    def _action(self, action: Any, batch_shape: torch.Size) -> torch.Tensor:
        a = (
            torch.as_tensor(np.asarray(action, dtype=np.float32))
            if not isinstance(action, torch.Tensor)
            else action.to(torch.float32)
        )
        if not torch.isfinite(a).all():
            raise ValueError("action contains NaN or infinite entries")
        want = (*batch_shape, self.action_dim)
        if tuple(a.shape) != want:
            raise ValueError(f"action must have shape {want}, got {tuple(a.shape)}")
        return a

    def log_prob(self, obs: Any, action: Any) -> torch.Tensor:
        """log pi(a|s) = sum_i log N(a_i; mu_i, sigma_i^2), shape [...]."""
        mu, sigma = self.mean_std(obs)
        a = self._action(action, mu.shape[:-1])
        return Normal(mu, sigma).log_prob(a).sum(-1)

    def act(
        self, obs: Any, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample a = mu + sigma * eps, eps ~ N(0, I); returns (action [..., d], log pi(a|s) [...])."""
        mu, sigma = self.mean_std(obs)
        eps = torch.randn(mu.shape, generator=generator)
        a = (mu + sigma * eps).detach()
        return a, Normal(mu, sigma).log_prob(a).sum(-1)


class ValueFunction(_Module):
    """The baseline V_pi(s, w): an MLP R^obs_dim -> R (Section 3.2.3).

    ``ValueFunction.tabular(S)`` (one-hot input, one bias-free layer) is a table w[s] = V(s).

    >>> V = ValueFunction.tabular(3)
    >>> V(one_hot([0, 2], 3))
    tensor([0., 0.], grad_fn=<SqueezeBackward1>)
    """

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: Callable[[], nn.Module] = nn.Tanh,
        bias: bool = True,
    ) -> None:
        super().__init__()
        self.obs_dim = _check_dim(obs_dim, "obs_dim")
        self.v = mlp(self.obs_dim, 1, hidden, activation, bias)

    @classmethod
    def tabular(cls, n_states: int, values: Any = None) -> ValueFunction:
        """A table V(s) = w[s] (zeros by default); ``values`` must be finite."""
        V = cls(n_states, hidden=(), bias=False)
        w = np.zeros(n_states) if values is None else np.asarray(values, dtype=np.float32)
        if w.shape != (n_states,):
            raise ValueError(f"values must have shape ({n_states},), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("values contain NaN or infinite entries")
        with torch.no_grad():
            V.v[0].weight.copy_(torch.as_tensor(w, dtype=torch.float32)[None, :])
        return V

    def forward(self, obs: Any) -> torch.Tensor:
        """V(s, w) [...]."""
        return self.v(self._obs(obs)).squeeze(-1)
