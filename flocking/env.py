"""FlockingEnv: world + sensors + one reward scheme + observations, batched over environments.

The Dec-POMDP of Chapter 5 as a vectorised environment in the manner of Gymnasium's ``VectorEnv``
(``E = n_envs`` arenas of ``N`` robots each, all tensors ``[E, N, ...]``). One ``step``::

    actions ──► accelerations (validated; continuous: clipped to [−3, 3]², discrete: looked up)
            ──► World.step (dynamics, contacts)         flocking.world
            ──► LIDAR                                   flocking.sensors
            ──► rewards, named terms                    flocking.rewards
            ──► observations, info; finished envs reset themselves

The reward scheme (``reward=``) decides what the robots are paid; the action set (``actions=``) and
the observation (``observations=``) default to the scheme's own (its ``actions`` / ``observations``
attributes) and can be chosen apart from it:

``actions="continuous"`` (the simple scheme, §5.1) — float ``[E, N, 2]`` accelerations, clipped to
[−3, 3]² (a Gaussian policy's samples leave the box; VMAS clips too).

``actions="discrete"`` (the Gibbs scheme, §5.2.1) — integer indices ``[E, N]`` into
A_i = A_i,d ∪ A_i,c::

    index q·l + k (q < m, k < l)  →  a_i = M_q · e_k,  e_k at angle 2πk/l     (A_i,d)
    index m·l                     →  a_i = −v_i                               (A_i,c: brake)
    index m·l + 1                 →  a_i = v_c − v_i                          (A_i,c: match)

``observations="vector"`` (§5.1.1) — ``[E, N, 6 + l]`` = (p_i, v_i, p_i − p_c, o_io), o_io the l = 12
LIDAR readings (seeing robots and obstacles for the simple scheme, the scheme's ``lidar_sees_robots``).

``observations="neighbourhood"`` (§5.2.1) — a dict of tensors, padded to K = ``max_neighbours`` with
a mask so batches stay tensors: ``ego`` [E, N, 8] = (p_i, v_i, p_c, v_c); ``neighbours``
[E, N, K, 4] = (p_j − p_i, v_j − v_i) of the K nearest j ∈ N_i (zeros where padded);
``neighbour_mask`` [E, N, K] bool; ``neighbour_index`` [E, N, K] long (−1 where padded);
``neighbour_actions`` [E, N, K, |A|] = A_j, the previous action distributions of those neighbours
(discrete actions; with continuous actions the neighbours' previous accelerations, [E, N, K, 2]);
``lidar`` [E, N, l]. ``step(actions, action_distributions)`` takes the policy's distributions
π(·|o_j,t) ``[E, N, |A|]`` to pass on as the next A_j; without them the taken action's one-hot is
used. After a reset A_j is uniform (there is no previous action; zeros for continuous actions).

Residual actions (``base=`` a classical controller, `flocking.controllers`; issue 21): the action
is a correction δ_i added to the controller's acceleration b_i, bounded and clipped::

    a_i = clip(b_i + clip(δ_i, −β, β), −3, 3),     β = ``residual_bound`` (default 1)

so δ = 0 is the controller itself (a residual policy, Silver et al. 2018). b_i is computed from
the state each observation describes, and the vector observation carries it:
``[E, N, 6 + l + 2]`` = (p_i, v_i, p_i − p_c, o_io, b_i). Continuous actions and the vector
observation only.

Spaces (Gymnasium): ``single_action_space`` / ``single_observation_space`` describe ONE robot
(``Box(−3, 3, (2,))`` or ``Discrete(|A|)``; ``Box(6 + l,)`` or a ``Dict`` of the shapes above less
the batch dimensions) — the spaces of the PettingZoo view; ``action_space`` / ``observation_space``
are batched over ``[E, N]``, and ``env.action_space.sample()`` (a numpy array) is a valid ``step``
argument.

Episodes: there is no terminal state in the report (``terminated`` is always False); every episode
is truncated after T = 500 steps. ``reset(seed=None, options=None)`` returns ``(obs, info)``;
``options={"reset_mask": mask}`` ([E] bool, Gymnasium's name) resets only those environments.
``step`` returns ``(obs, rewards [E, N], terminated [E], truncated [E], info)``. Autoreset is
Gymnasium's ``AutoresetMode.SAME_STEP``: environments that finished are reset inside ``step``
(others untouched), so ``obs`` holds their first observation and ``info["final_observations"]`` (in
Gymnasium: ``final_obs``) the batched observation before the reset, of which the finished rows are
the last of their episodes (None when no env finished). ``info`` describes the step just taken
(before any reset): ``reward_terms`` (the scheme's named terms, ``{name: [E, N]}``: R^c, R^p, R^d
for the simple scheme, the energies ψ for the Gibbs scheme), ``accelerations`` [E, N, 2] (the
accelerations applied: clipped, or looked up from the discrete indices), ``collisions`` [E, N] bool (plus
``robot_collisions`` and ``obstacle_collisions``), ``positions``, ``velocities`` [E, N, 2],
``target_position``, ``target_velocity`` [E, 2], ``neighbours`` [E, N, N] bool (N_i, the metric
neighbourhood of §5.2.1, never truncated), ``step`` [E] (steps done in the episode).

>>> env = FlockingEnv(FlockingConfig(n_agents=3, n_obstacles=2), n_envs=2, seed=0)
>>> obs, info = env.reset()
>>> obs.shape, env.single_observation_space.shape, env.action_space.shape
(torch.Size([2, 3, 18]), (18,), (2, 3, 2))
>>> obs, rew, term, trunc, info = env.step(env.action_space.sample())
>>> rew.shape, term.shape, info["collisions"].shape, sorted(info["reward_terms"])
(torch.Size([2, 3]), torch.Size([2]), torch.Size([2, 3]), ['collision', 'distance', 'tracking'])
>>> env.step(torch.full((2, 3, 2), float("nan")))
Traceback (most recent call last):
...
ValueError: actions contain NaN or infinite values
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from torch import Tensor

from flocking import kernels
from flocking.config import FlockingConfig
from flocking.energies import GibbsCoefficients
from flocking.geometry import distances, neighbourhoods
from flocking.rewards import RewardInputs, RewardScheme, make_reward_scheme
from flocking.sensors import _lidar, ray_directions
from flocking.world import World

__all__ = ["FlockingEnv", "check_device"]


def check_device(device: str | torch.device) -> torch.device:
    """``device`` as a ``torch.device`` that can hold the simulation's data, or a ValueError
    naming the problem (an unknown name, CUDA or MPS not available here, the data-less meta)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device {device!r} is not a torch device ({exc})") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        build = (
            "this torch build has no CUDA support"
            if torch.version.cuda is None
            else f"torch built for CUDA {torch.version.cuda} finds no GPU"
        )
        raise ValueError(
            f"device {str(device)!r}: CUDA is not available on this machine ({build}); "
            "use device='cpu'"
        )
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(
            f"device {str(device)!r}: this machine has {torch.cuda.device_count()} CUDA device(s)"
        )
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"device {str(device)!r}: MPS is not available on this machine")
    if dev.type == "meta":
        raise ValueError("device 'meta' holds shapes only, no values: the simulation needs data")
    return dev


Observation = Tensor | dict[str, Tensor]


ACTION_SETS = ("continuous", "discrete")
OBSERVATIONS = ("vector", "neighbourhood")


class _Buffers:
    """Output memory for a large observation tensor, reused once nobody but this pool holds it.

    ``neighbour_actions`` [E, N, K, |A|] is 100 MB at 8192 environments of 10 robots. Allocated
    afresh each step, memory of that size comes straight from the operating system (it is above
    the C allocator's mmap threshold), and first writes to it page-fault: at that size the faults
    cost more than the gather that fills it. ``take`` hands back a pooled buffer of the right shape
    whose storage no tensor, view, numpy array or observation dict outside the pool refers to,
    else allocates a new one (kept for later steps, at most ``size`` of them). A caller who keeps
    an observation, or any view of it, therefore keeps its values: the memory is reused only after
    the last reference outside the pool is gone. ``size = 2`` covers the usual loop, where the
    previous step's observation is still bound to a variable while the next step runs.
    """

    def __init__(self, size: int = 2) -> None:
        self.size = size
        self._pool: list[Tensor] = []
        self._alone: tuple[int, int] | None = None

    @staticmethod
    def _holders(buffer: Tensor) -> tuple[int, int] | None:
        """(references to the storage's Python object, tensors on the storage), or None where
        this torch cannot say. A view, a numpy array or a kept storage object raises one of them."""
        use_count = getattr(torch._C, "_storage_Use_Count", None)  # torch's own (StorageWeakRef)
        if use_count is None:
            return None
        storage = buffer.untyped_storage()
        return sys.getrefcount(storage), use_count(storage._cdata)

    def _free(self, buffer: Tensor) -> bool:
        if self._alone is None:  # the counts of a tensor nobody else refers to, measured once
            self._alone = self._holders(torch.empty(1))
        return self._alone is not None and self._holders(buffer) == self._alone

    def take(self, shape: tuple[int, ...], like: Tensor) -> Tensor:
        """A tensor of ``shape`` with ``like``'s dtype and device, free for this step to fill.

        Hand out a view of it, never the tensor itself: a caller who holds the pooled tensor
        object adds no reference to its storage, so the pool could not see it taken.
        """
        for buffer in self._pool:
            if (
                buffer.shape == shape
                and buffer.dtype == like.dtype
                and buffer.device == like.device
            ):
                if self._free(buffer):
                    return buffer
        buffer = torch.empty(shape, dtype=like.dtype, device=like.device)
        same = [b for b in self._pool if b.shape == shape]
        self._pool = [*same, buffer][-self.size :]  # at most size, the newest kept
        return buffer


class FlockingEnv:
    """Batched flocking environment (see the module docstring).

    Args:
        config: scenario constants (default ``FlockingConfig()``: 10 robots, 10 obstacles).
        n_envs: number of parallel environments E.
        reward: ``"simple"``, ``"gibbs"`` or a `RewardScheme` instance.
        device: torch device; everything lives there (one that cannot hold the data is refused
            by name: CUDA or MPS not available, ``meta``; see `check_device`).
        seed: seeds the environment's ``torch.Generator``; None draws a fresh seed.
        coefficients: ``flocking.energies.GibbsCoefficients`` for ``reward="gibbs"``.
        actions: ``"continuous"`` or ``"discrete"``; default: the scheme's (``scheme.actions``).
        observations: ``"vector"`` or ``"neighbourhood"``; default: the scheme's.
        base: a controller (``flocking.controllers.Controller``) whose action the policy's
            corrects (residual actions, see the module docstring); None: plain actions.
        residual_bound: β, the bound of each component of the correction (``base`` only).
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        config: FlockingConfig | None = None,
        n_envs: int = 1,
        reward: str | RewardScheme = "simple",
        device: str | torch.device = "cpu",
        seed: int | None = None,
        coefficients: GibbsCoefficients | None = None,
        actions: str | None = None,
        observations: str | None = None,
        base: Any = None,
        residual_bound: float = 1.0,
    ) -> None:
        if config is not None and not isinstance(config, FlockingConfig):
            raise TypeError(
                f"config must be a FlockingConfig (FlockingConfig(**d) from a dict d), got "
                f"{type(config).__name__}"
            )
        if isinstance(n_envs, bool) or not isinstance(n_envs, int | np.integer) or n_envs < 1:
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        n_envs = int(n_envs)
        self.config = config if config is not None else FlockingConfig()
        self.device = check_device(device)
        self.n_envs = n_envs
        self.num_envs = n_envs  # Gymnasium's name
        self.generator = torch.Generator(device=self.device)
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))
        self.world = World(self.config, n_envs, self.device, self.generator)
        self.reward_scheme = make_reward_scheme(reward, self.config, coefficients)
        self.scheme = self.reward_scheme.name
        self.action_set = self.reward_scheme.actions if actions is None else actions
        self.observation_kind = (
            self.reward_scheme.observations if observations is None else observations
        )
        if self.action_set not in ACTION_SETS:
            raise ValueError(f"actions must be one of {ACTION_SETS}, got {self.action_set!r}")
        if self.observation_kind not in OBSERVATIONS:
            raise ValueError(
                f"observations must be one of {OBSERVATIONS}, got {self.observation_kind!r}"
            )
        self.discrete = self.action_set == "discrete"  # the finite action set A_i of §5.2.1
        if base is not None:
            if not callable(base):
                raise TypeError(f"base must be a controller (callable), got {type(base).__name__}")
            if self.discrete or self.observation_kind != "vector":
                raise ValueError(
                    "residual actions (base=...) need actions='continuous' and "
                    f"observations='vector', got {self.action_set!r} and {self.observation_kind!r}"
                )
            bound = residual_bound
            if isinstance(bound, bool) or not isinstance(bound, int | float | np.floating):
                raise ValueError(f"residual_bound must be a number > 0, got {bound!r}")
            if not (np.isfinite(bound) and bound > 0):
                raise ValueError(f"residual_bound must be finite and > 0, got {bound!r}")
        self.base = base
        self.residual_bound = float(residual_bound)
        self._base_action: Tensor | None = None  # b_i of the state the last observation shows
        cfg = self.config
        self.n_agents = cfg.n_agents
        self.n_actions = cfg.n_gibbs_actions
        self.max_neighbours = cfg.max_neighbours
        self._steps = torch.zeros(n_envs, dtype=torch.long, device=self.device)
        dirs = ray_directions(cfg.lidar_rays, self.device)
        self._ray_directions = dirs
        mags = torch.tensor(cfg.gibbs_magnitudes, device=self.device, dtype=torch.float32)
        self._discrete_table = (mags.view(-1, 1, 1) * dirs.unsqueeze(0)).reshape(-1, 2)  # [m·l, 2]
        self._prev_dist = self._initial_dist(n_envs)
        # _prev_dist's rows with a zero row appended (the observation's gather table), when
        # step built it that way (one-hot actions); None: the observation appends it itself.
        self._prev_table: Tensor | None = None
        self._lidar: Tensor | None = None
        # the neighbour actions' output memory, reused once nobody else holds it (_Buffers)
        self._actions_buffers = _Buffers()
        # the compiled path's other large outputs, pooled the same way (page faults otherwise
        # cost more than the passes that fill them), and its slots, which nobody else sees
        self._rel_buffers, self._index_buffers, self._one_hot_buffers = (
            _Buffers(),
            _Buffers(),
            _Buffers(),
        )
        self._slots: Tensor | None = None
        self._ready = False
        self._build_spaces()

    # ------------------------------------------------------------------ spaces
    def _build_spaces(self) -> None:
        cfg = self.config
        l, K, N = cfg.lidar_rays, cfg.max_neighbours, cfg.n_agents
        inf = np.float32(np.inf)
        b = cfg.action_bound
        if self.discrete:
            self.single_action_space: spaces.Space = spaces.Discrete(self.n_actions)
        else:
            self.single_action_space = spaces.Box(-b, b, (2,), np.float32)
        if self.observation_kind == "neighbourhood":
            self.single_observation_space: spaces.Space = spaces.Dict(
                {
                    "ego": spaces.Box(-inf, inf, (8,), np.float32),
                    "neighbours": spaces.Box(-inf, inf, (K, 4), np.float32),
                    "neighbour_mask": spaces.MultiBinary(K),
                    "neighbour_index": spaces.Box(-1, N - 1, (K,), np.int64),
                    "neighbour_actions": (
                        spaces.Box(0.0, 1.0, (K, self.n_actions), np.float32)
                        if self.discrete
                        else spaces.Box(-b, b, (K, 2), np.float32)
                    ),
                    "lidar": spaces.Box(0.0, cfg.lidar_range, (l,), np.float32),
                }
            )
        else:
            low = np.concatenate([np.full(6, -inf), np.zeros(l)]).astype(np.float32)
            high = np.concatenate([np.full(6, inf), np.full(l, cfg.lidar_range)]).astype(np.float32)
            if self.base is not None:  # the controller's action b_i, in the action bound
                low = np.concatenate([low, np.full(2, -b, np.float32)])
                high = np.concatenate([high, np.full(2, b, np.float32)])
            self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        # The batched spaces are built on first use (the `action_space` / `observation_space`
        # properties): Gymnasium's batch_space stores full-size low/high bounds, 200 MB for the
        # neighbour actions alone at 8192 envs of 10 robots, which a run that never asks for
        # them should not pay for (it was most of the Gibbs scheme's peak memory).
        self._action_space: spaces.Space | None = None
        self._observation_space: spaces.Space | None = None

    def _batched(self, single: spaces.Space) -> spaces.Space:
        """``single`` batched over robots, then environments: [E, N, ...]."""
        return batch_space(batch_space(single, self.config.n_agents), self.n_envs)

    @property
    def action_space(self) -> spaces.Space:
        """The batched action space ``[E, N, ...]`` (built on first access)."""
        if self._action_space is None:
            self._action_space = self._batched(self.single_action_space)
        return self._action_space

    @action_space.setter
    def action_space(self, space: spaces.Space) -> None:
        self._action_space = space

    @property
    def observation_space(self) -> spaces.Space:
        """The batched observation space ``[E, N, ...]`` (built on first access)."""
        if self._observation_space is None:
            self._observation_space = self._batched(self.single_observation_space)
        return self._observation_space

    @observation_space.setter
    def observation_space(self, space: spaces.Space) -> None:
        self._observation_space = space

    # ------------------------------------------------------------------ helpers
    def _initial_dist(self, n: int) -> Tensor:
        """A_j after a reset: uniform over A (discrete), zero acceleration (continuous)."""
        if self.discrete:
            A = self.config.n_gibbs_actions
            return torch.full((n, self.config.n_agents, A), 1.0 / A, device=self.device)
        return torch.zeros(n, self.config.n_agents, 2, device=self.device)

    def _sense(self) -> Tensor:
        """`flocking.sensors.lidar` of the world's state, without its input checks (the world's
        centres are finite tensors of the right shapes) and with the ray directions made once."""
        cfg, w = self.config, self.world
        return _lidar(
            w.positions,
            w.obstacles,
            cfg.obstacle_radius,
            self._ray_directions,
            cfg.lidar_range,
            cfg.agent_radius if cfg.lidar_from_surface else 0.0,
            cfg.agent_radius if self.reward_scheme.lidar_sees_robots else None,
            self.world.compiled,
        )

    def _distances(self) -> tuple[Tensor, Tensor]:
        """d_ij = |p_ji| (exact: R^d and N_i need it) and N_i; compiled with the world."""
        p, d_in = self.world.positions, self.config.interaction_range
        if self.world.compiled:
            E, N = p.shape[:2]
            dist = torch.empty(E, N, N, dtype=p.dtype)
            nbrs = torch.empty(E, N, N, dtype=torch.bool)
            scalar = dist.numpy().dtype.type
            kernels.pair_distances(p.contiguous().numpy(), scalar(d_in), dist.numpy(), nbrs.numpy())
            return dist, nbrs
        dist = distances(p)
        return dist, neighbourhoods(dist, d_in)

    def _reward_inputs(
        self, accelerations: Tensor, collided: Tensor, dist: Tensor, nbrs: Tensor
    ) -> RewardInputs:
        w = self.world
        assert self._lidar is not None
        return RewardInputs(
            w.positions,
            w.velocities,
            w.target_pos,
            w.target_vel,
            accelerations,
            self._lidar,
            dist,
            nbrs,
            collided,
            w.compiled,
        )

    def _observe(self, dist: Tensor, nbrs: Tensor) -> Observation:
        w = self.world
        assert self._lidar is not None
        if self.observation_kind == "vector":
            rel = w.positions - w.target_pos.unsqueeze(1)
            parts = [w.positions, w.velocities, rel, self._lidar]
            if self.base is not None:
                b = self.config.action_bound
                base = self.base(w.positions, w.velocities, w.obstacles, w.target_pos, w.target_vel)
                self._base_action = base.to(self.device, torch.float32).clamp(-b, b)
                parts.append(self._base_action)
            return torch.cat(parts, dim=-1)
        E, N, K = self.n_envs, self.config.n_agents, self.max_neighbours
        ego = torch.cat(
            (
                w.positions,
                w.velocities,
                w.target_pos.unsqueeze(1).expand(E, N, 2),
                w.target_vel.unsqueeze(1).expand(E, N, 2),
            ),
            dim=-1,
        )
        # Each of the K slots holds the flat index e·N + j of a neighbour's row, an empty slot
        # the index E·N of an appended zero row: one gather per output, no zero-fill and no
        # masking pass over the neighbour actions [E, N, K, |A|] (most of a Gibbs step's memory
        # traffic: 100 MB at 8192 envs of 10 robots).
        blank = E * N
        prev = self._prev_dist
        n_a = prev.shape[-1]
        table = self._prev_table  # A_j with the zero row appended, when step made it so
        if table is None:
            table = torch.cat((prev.reshape(E * N, n_a), prev.new_zeros(1, n_a)))
        out = self._actions_buffers.take((E * N * K, n_a), table)
        if w.compiled:  # one pass of flocking.kernels.neighbourhood fills the slots
            mask = torch.empty(E, N, K, dtype=torch.bool)
            # views, not the pooled tensors: a caller holding one raises the storage's use count,
            # which is what tells the pool the memory is taken (see _Buffers)
            index = self._index_buffers.take((E, N, K), torch.empty(0, dtype=torch.long)).view(
                E, N, K
            )
            rel = self._rel_buffers.take((E, N, K, 4), w.positions).view(E, N, K, 4)
            if self._slots is None or self._slots.shape != (E, N, K):
                self._slots = torch.empty(E, N, K, dtype=torch.long)
            slot = self._slots
            kernels.neighbourhood(
                w.positions.contiguous().numpy(),
                w.velocities.contiguous().numpy(),
                dist.contiguous().numpy(),
                nbrs.contiguous().numpy(),
                blank,
                mask.numpy(),
                index.numpy(),
                slot.numpy(),
                rel.numpy(),
            )
        else:
            mask, slot, index = self._neighbour_slots(dist, nbrs, blank)  # temporaries freed
            own = torch.cat((w.positions, w.velocities), -1)  # (p_i, v_i) [E, N, 4]
            rows = torch.cat((own.view(E * N, 4), own.new_zeros(1, 4)))
            rel = rows.index_select(0, slot.view(-1)).view(E, N, K, 4)  # (p_j, v_j), fresh
            rel.sub_(own.unsqueeze(2)).masked_fill_(~mask.unsqueeze(-1), 0.0)  # (p_ji, v_ji)
        # the actions: one gather (as fast as memory allows: the bulk of a Gibbs observation)
        acts = torch.index_select(table, 0, slot.view(-1), out=out).view(E, N, K, n_a)
        return {
            "ego": ego,
            "neighbours": rel,
            "neighbour_mask": mask,
            "neighbour_index": index,
            "neighbour_actions": acts,
            "lidar": self._lidar,
        }

    def _neighbour_slots(self, dist: Tensor, nbrs: Tensor, blank: int) -> tuple[Tensor, ...]:
        """``(mask, slot, index)`` [E, N, K] of the K nearest neighbours, nearest first: flat
        row e·N + j in ``slot`` (``blank`` where empty), j in ``index`` (−1 where empty)."""
        E, N, K = self.n_envs, self.config.n_agents, self.max_neighbours
        k = min(K, N - 1)
        dev = self.device
        mask = torch.zeros(E, N, 0, dtype=torch.bool, device=dev)
        slot = index = torch.zeros(E, N, 0, dtype=torch.long, device=dev)
        if k > 0:
            masked = dist.masked_fill(~nbrs, float("inf"))
            vals, idx = torch.topk(masked, k, dim=-1, largest=False, sorted=True)  # nearest first
            mask = torch.isfinite(vals)
            offset = (torch.arange(E, device=dev) * N).view(E, 1, 1)
            slot = torch.where(mask, idx + offset, blank)
            index = torch.where(mask, idx, -1)
        if k < K:  # fewer robots than slots: the rest are empty
            pad = (E, N, K - k)
            mask = torch.cat((mask, torch.zeros(pad, dtype=torch.bool, device=dev)), -1)
            slot = torch.cat((slot, torch.full(pad, blank, device=dev)), -1)
            index = torch.cat((index, torch.full(pad, -1, device=dev)), -1)
        return mask, slot, index

    def _accelerations(self, actions: Tensor) -> Tensor:
        E, N = self.n_envs, self.config.n_agents
        if not self.discrete:
            if tuple(actions.shape) != (E, N, 2):
                raise ValueError(
                    f"actions must have shape {(E, N, 2)} (accelerations), got "
                    f"{tuple(actions.shape)}"
                )
            if not actions.is_floating_point():
                raise ValueError(f"actions must be floating point, got {actions.dtype}")
            if not bool(torch.isfinite(actions).all()):
                raise ValueError("actions contain NaN or infinite values")
            b = self.config.action_bound
            a = actions.to(self.device, torch.float32)
            if self.base is not None:  # a_i = b_i + clip(δ_i, −β, β)
                assert self._base_action is not None
                a = self._base_action + a.clamp(-self.residual_bound, self.residual_bound)
            return a.clamp(-b, b)
        self._check_indices(actions)
        idx = actions.to(self.device, torch.long)
        if bool(((idx < 0) | (idx >= self.n_actions)).any()):
            raise ValueError(self._INDEX_RANGE.format(self.n_actions))
        n_disc = self._discrete_table.shape[0]
        w = self.world
        disc = self._discrete_table[idx.clamp_max(n_disc - 1)]
        brake = -w.velocities
        match = w.target_vel.unsqueeze(1) - w.velocities
        sel = idx.unsqueeze(-1)
        return torch.where(sel < n_disc, disc, torch.where(sel == n_disc, brake, match))

    _INDEX_RANGE = "Gibbs action indices must be in [0, {})"

    def _check_indices(self, actions: Tensor) -> None:
        E, N = self.n_envs, self.config.n_agents
        if tuple(actions.shape) != (E, N):
            raise ValueError(
                f"actions must have shape {(E, N)} (action indices), got {tuple(actions.shape)}"
            )
        if actions.is_floating_point() or actions.is_complex() or actions.dtype == torch.bool:
            raise ValueError(f"Gibbs actions must be integer indices, got {actions.dtype}")

    def _discrete_compiled(self, actions: Tensor) -> tuple[Tensor, Tensor]:
        """`_accelerations` of discrete actions and the one-hot table `step` builds from them
        (rows e·N + i, then the zero row), by one pass of `flocking.kernels.discrete_actions`."""
        self._check_indices(actions)
        E, N, w = self.n_envs, self.config.n_agents, self.world
        table = self._discrete_table
        acc = torch.empty(E, N, 2, dtype=torch.promote_types(table.dtype, w.velocities.dtype))
        one_hot = self._one_hot_buffers.take((E * N + 1, self.n_actions), acc)
        one_hot = one_hot.view(one_hot.shape)  # held as A_j: a view, so the pool sees it taken
        ok = kernels.discrete_actions(
            actions.to(torch.long).contiguous().numpy(),
            table.contiguous().numpy(),
            w.velocities.contiguous().numpy(),
            w.target_vel.contiguous().numpy(),
            acc.numpy(),
            one_hot.numpy(),
        )
        if not ok:
            raise ValueError(self._INDEX_RANGE.format(self.n_actions))
        return acc, one_hot

    def _check_distributions(self, dists: Tensor, actions: Tensor) -> Tensor:
        shape = (self.n_envs, self.config.n_agents, self.n_actions)
        if tuple(dists.shape) != shape:
            raise ValueError(
                f"action_distributions must have shape {shape}, got {tuple(dists.shape)}"
            )
        d = dists.to(self.device, torch.float32)
        if not bool(torch.isfinite(d).all()) or bool((d < 0).any()):
            raise ValueError("action_distributions must be finite and non-negative")
        if not torch.allclose(d.sum(-1), torch.ones(shape[:2], device=self.device), atol=1e-4):
            raise ValueError("action_distributions must sum to 1 over the last dimension")
        return d

    def _as_actions(self, actions: Any, name: str = "actions") -> Tensor:
        if isinstance(actions, np.ndarray):  # e.g. env.action_space.sample()
            if actions.dtype == object:
                raise ValueError(f"{name} must be a numeric array, got dtype object")
            return torch.from_numpy(actions).to(self.device)
        if not isinstance(actions, Tensor):
            raise TypeError(
                f"{name} must be a torch.Tensor or numpy array, got {type(actions).__name__}"
            )
        if actions.device.type == "meta":
            raise ValueError(
                f"{name} are on the meta device (shapes only, no values); give them on "
                f"{self.device}"
            )
        return actions

    def _state_info(self, nbrs: Tensor) -> dict[str, Any]:
        w = self.world
        return dict(
            positions=w.positions,
            velocities=w.velocities,
            target_position=w.target_pos,
            target_velocity=w.target_vel,
            neighbours=nbrs,
            step=self._steps.clone(),
        )

    def _reset_envs(self, env_mask: Tensor) -> tuple[Tensor, Tensor]:
        """Respawn the environments in ``env_mask``; returns the new (distances, neighbours)."""
        if not self._ready:
            env_mask = torch.ones_like(env_mask)
        self.world.reset(env_mask)
        self._steps = torch.where(env_mask, 0, self._steps)
        self._prev_table = None
        self._prev_dist = torch.where(
            env_mask.view(-1, 1, 1), self._initial_dist(self.n_envs), self._prev_dist
        )
        self._lidar = self._sense()
        dist, nbrs = self._distances()
        zeros = torch.zeros_like(self.world.positions)
        collided = torch.zeros(
            self.n_envs, self.config.n_agents, dtype=torch.bool, device=self.device
        )
        inputs = self._reward_inputs(zeros, collided, dist, nbrs)
        self.reward_scheme.reset(inputs, None if not self._ready else env_mask)
        self._ready = True
        return dist, nbrs

    # ------------------------------------------------------------------ API
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        """Start new episodes; return ``(obs, info)`` as Gymnasium's ``VectorEnv.reset`` does.

        ``seed`` reseeds the generator first, so ``reset(seed=s)`` always gives the same episodes
        (one generator drives all E environments: environment e's episode depends on s and E).
        ``options={"reset_mask": mask}`` ([E] bool) resets only those environments (all of them
        on the first reset). ``info`` holds the state keys of ``step``'s info (positions,
        velocities, target, neighbours, step).
        """
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
                raise ValueError(f"seed must be an int or None, got {seed!r}")
            self.generator.manual_seed(int(seed))
        options = {} if options is None else dict(options)
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; known: ['reset_mask']")
        if mask is None:
            mask = torch.ones(self.n_envs, dtype=torch.bool, device=self.device)
        else:
            mask = torch.as_tensor(mask, device=self.device)
            if mask.shape != (self.n_envs,) or mask.dtype != torch.bool:
                raise ValueError(f"reset_mask must be a bool tensor of shape ({self.n_envs},)")
        dist, nbrs = self._reset_envs(mask)
        return self._observe(dist, nbrs), self._state_info(nbrs)

    def step(
        self, actions: Tensor | np.ndarray, action_distributions: Tensor | np.ndarray | None = None
    ) -> tuple[Observation, Tensor, Tensor, Tensor, dict[str, Any]]:
        """One step of every environment; see the module docstring for shapes and autoreset."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        actions = self._as_actions(actions)
        next_table = None
        if self.discrete and action_distributions is None:
            # the taken actions' one-hots, in float, built in the observation's gather table
            # (a zero row below), which keeps them; compiled: accelerations and table in one pass
            if self.world.compiled:
                acc, next_table = self._discrete_compiled(actions)
            else:
                acc = self._accelerations(actions)
                idx = actions.to(self.device, torch.long).reshape(-1, 1)
                next_table = torch.zeros(idx.shape[0] + 1, self.n_actions, device=self.device)
                next_table[:-1].scatter_(-1, idx, 1.0)
            next_dist = next_table[:-1].view(*actions.shape, self.n_actions)
        elif self.discrete:
            acc = self._accelerations(actions)
            dists = self._as_actions(action_distributions, "action_distributions")
            next_dist = self._check_distributions(dists, actions)
        else:
            acc = self._accelerations(actions)
            if action_distributions is not None:
                raise ValueError("action_distributions are for discrete actions only")
            next_dist = acc
        contacts = self.world.step(acc)
        self._steps = self._steps + 1
        self._lidar = self._sense()
        dist, nbrs = self._distances()
        collided = contacts.collided
        inputs = self._reward_inputs(acc, collided, dist, nbrs)
        rewards, terms = self.reward_scheme(inputs)
        self._prev_dist, self._prev_table = next_dist, next_table
        info: dict[str, Any] = {
            "reward_terms": terms,
            "accelerations": acc,
            "collisions": collided,
            "robot_collisions": contacts.robot,
            "obstacle_collisions": contacts.obstacle,
        }
        info.update(self._state_info(nbrs))
        terminated = torch.zeros(self.n_envs, dtype=torch.bool, device=self.device)
        truncated = self._steps >= self.config.episode_length
        done = terminated | truncated
        if bool(done.any()):
            info["final_observations"] = self._observe(dist, nbrs)
            dist, nbrs = self._reset_envs(done)
        else:
            info["final_observations"] = None
        obs = self._observe(dist, nbrs)
        return obs, rewards, terminated, truncated, info

    @property
    def steps(self) -> Tensor:
        """Steps taken in each environment's current episode, ``[E]``."""
        return self._steps.clone()
