"""Flocking for Gymnasium users: frames, one arena as a ``gym.Env``, and the vector entry point.

``gibbs_marl/Flocking-v0`` (registered by :mod:`gibbs_marl`) has two entry points:

- ``gym.make("gibbs_marl/Flocking-v0", ...)`` gives :class:`FlockingGymEnv`, one arena as a
  single-agent Gymnasium env whose agent is the whole team: observation ``[N, ...]`` (one row per
  robot; a ``Dict`` of ``[N, ...]`` arrays for the neighbourhood observation), action ``[N, 2]``
  accelerations or ``[N]`` Gibbs action indices, reward the mean of the N robots' rewards (each
  robot's in ``info["rewards"]``), numpy throughout.
- ``gym.make_vec("gibbs_marl/Flocking-v0", num_envs=1024, vectorization_mode="vector_entry_point",
  ...)`` gives :class:`FlockingVectorEnv`, the batched :class:`flocking.env.FlockingEnv` itself (torch
  tensors ``[E, N, ...]``, SAME_STEP autoreset, one robot's spaces as ``single_*_space``, as the
  conventions issue defines: not a ``gym.vector.VectorEnv``, whose single spaces would be one
  arena's).

Both take ``config`` (a :class:`FlockingConfig` or a dict of its fields), any of its fields as
keywords (``n_agents=5, n_obstacles=20``), and FlockingEnv's ``reward``, ``device``, ``seed``,
``coefficients``, ``actions``, ``observations``.

Frames (``render_mode="rgb_array"``; the PettingZoo view draws the same): :func:`flocking_frame`
draws one arena at ``pixels_per_metre`` (default 40: the 15 m arena is 600 x 600 pixels, a robot of
radius 0.05 m a disc of radius 2 px). World (x, y), y up, maps to pixel units
(x + L, L - y) * pixels_per_metre with L the arena's half size, so the arena is the whole frame and
its walls a grey border 2 pixels wide; obstacles grey discs, the target p_c a light-green disc of
radius 0.08 m, robots blue discs (red on a step they collided), drawn in that order.
``render_mode="human"`` streams the frame to a Rerun viewer at every reset and step
(:class:`gibbs_marl.raster.HumanStream`).

>>> import gymnasium as gym, gibbs_marl
>>> env = gym.make("gibbs_marl/Flocking-v0", n_agents=3, n_obstacles=2, render_mode="rgb_array")
>>> obs, info = env.reset(seed=0)
>>> obs.shape, env.action_space.shape, env.render().shape
((3, 18), (3, 2), (600, 600, 3))
>>> envs = gym.make_vec("gibbs_marl/Flocking-v0", num_envs=4, vectorization_mode="vector_entry_point")
>>> envs.reset(seed=0)[0].shape, envs.single_action_space
(torch.Size([4, 10, 18]), Box(-3.0, 3.0, (2,), float32))
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector.utils import batch_space

from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
from flocking.render import COLLIDED_COLOUR, OBSTACLE_COLOUR, ROBOT_COLOUR, TARGET_COLOUR
from gibbs_marl.raster import HumanStream, canvas, fill_discs

__all__ = [
    "FlockingGymEnv",
    "FlockingRenderer",
    "FlockingVectorEnv",
    "flocking_frame",
    "make_config",
    "one_env_numpy",
]

BACKGROUND, WALL = (250, 250, 250), (150, 150, 150)
TARGET_RADIUS = 0.08  # metres, as flocking.render draws p_c
RENDER_MODES = ["rgb_array", "human"]


def make_config(config: FlockingConfig | dict | None = None, **fields: Any) -> FlockingConfig:
    """``config`` (a FlockingConfig, a dict of its fields, or None: the defaults) with ``fields``."""
    if config is None:
        config = FlockingConfig()
    elif isinstance(config, dict):
        config = FlockingConfig(**config)
    elif not isinstance(config, FlockingConfig):
        raise TypeError(f"config must be a FlockingConfig or a dict, got {type(config).__name__}")
    known = {f.name for f in dataclasses.fields(FlockingConfig)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise TypeError(f"unknown arguments {unknown}: neither FlockingEnv's nor FlockingConfig's")
    return dataclasses.replace(config, **fields) if fields else config


def flocking_frame(
    config: FlockingConfig,
    positions: object,
    obstacles: object,
    target: object,
    collided: object | None = None,
    pixels_per_metre: float = 40.0,
) -> np.ndarray:
    """One arena as an ``H x W x 3`` ``uint8`` frame (the module docstring says what is drawn).

    ``positions [N, 2]``, ``obstacles [O, 2]``, ``target [2]`` in metres, ``collided [N]`` bool;
    tensors or arrays. ``H = W = round(2 L pixels_per_metre)``.
    """
    ppm = float(pixels_per_metre)
    if not (np.isfinite(ppm) and ppm > 0):
        raise ValueError(f"pixels_per_metre must be positive, got {pixels_per_metre!r}")
    L = config.arena_half_size
    side = max(1, round(2 * L * ppm))

    def px(xy: object) -> np.ndarray:
        a = torch.as_tensor(xy).detach().cpu().numpy().astype(np.float64).reshape(-1, 2)
        return np.stack([(a[:, 0] + L) * ppm, (L - a[:, 1]) * ppm], axis=1)

    img = canvas(side, side, BACKGROUND)
    b = min(2, side)
    img[:b], img[-b:], img[:, :b], img[:, -b:] = WALL, WALL, WALL, WALL
    fill_discs(img, px(obstacles), config.obstacle_radius * ppm, OBSTACLE_COLOUR)
    fill_discs(img, px(target), TARGET_RADIUS * ppm, TARGET_COLOUR)
    robots = px(positions)
    colours = np.tile(np.array(ROBOT_COLOUR, np.uint8), (len(robots), 1))
    if collided is not None:
        hit = torch.as_tensor(collided).detach().cpu().numpy().astype(bool).reshape(-1)
        colours[hit] = COLLIDED_COLOUR
    return fill_discs(img, robots, config.agent_radius * ppm, colours)


class FlockingRenderer:
    """``render_mode`` handling of the flocking views: arena ``env_index`` of a FlockingEnv.

    ``frame()`` draws it; ``render()`` returns the frame ("rgb_array") or streams it ("human",
    returning None); ``after_step(info)`` keeps the step's collision flags and streams in "human".
    """

    def __init__(
        self,
        env: FlockingEnv,
        render_mode: str | None,
        pixels_per_metre: float = 40.0,
        app_id: str = "gibbs_marl_flocking",
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}"
            )
        if not (np.isfinite(float(pixels_per_metre)) and float(pixels_per_metre) > 0):
            raise ValueError(f"pixels_per_metre must be positive, got {pixels_per_metre!r}")
        self.env, self.render_mode = env, render_mode
        self.pixels_per_metre = float(pixels_per_metre)
        self.collided: torch.Tensor | None = None
        self._human = HumanStream(app_id)

    def frame(self, env_index: int = 0) -> np.ndarray:
        w = self.env.world
        collided = None if self.collided is None else self.collided[env_index]
        return flocking_frame(
            self.env.config,
            w.positions[env_index],
            w.obstacles[env_index],
            w.target_pos[env_index],
            collided,
            self.pixels_per_metre,
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self.frame()
        if self.render_mode == "human":
            self._human.show(self.frame(), int(self.env.steps[0]))
        return None

    def after_reset(self) -> None:
        self.collided = None
        if self.render_mode == "human":
            self.render()

    def after_step(self, info: dict[str, Any]) -> None:
        self.collided = info["collisions"]
        if self.render_mode == "human":
            self.render()

    def close(self) -> None:
        self._human.close()


def one_env_numpy(obs: torch.Tensor | dict[str, torch.Tensor], row: int = 0) -> Any:
    """Arena ``row`` of a FlockingEnv observation as numpy ``[N, ...]`` in the spaces' dtypes."""
    if isinstance(obs, dict):
        out = {k: v[row].detach().cpu().numpy() for k, v in obs.items()}
        out["neighbour_mask"] = out["neighbour_mask"].astype(np.int8)
        out["neighbour_index"] = out["neighbour_index"].astype(np.int64)
        for k in ("ego", "neighbours", "neighbour_actions", "lidar"):
            out[k] = out[k].astype(np.float32)
        return out
    return obs[row].detach().cpu().numpy().astype(np.float32)


class FlockingGymEnv(gym.Env):
    """One flocking arena as a Gymnasium env; the team of N robots is its agent (module docstring).

    ``reset(seed=s)`` reseeds the underlying FlockingEnv, so equal seeds give equal episodes.
    The episode is truncated after ``config.episode_length`` steps (never terminated); the last
    observation is returned then, and ``step`` raises until ``reset`` is called.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 10}

    def __init__(
        self,
        config: FlockingConfig | dict | None = None,
        reward: str = "simple",
        device: str | torch.device = "cpu",
        seed: int | None = None,
        coefficients: Any = None,
        actions: str | None = None,
        observations: str | None = None,
        render_mode: str | None = None,
        pixels_per_metre: float = 40.0,
        **config_fields: Any,
    ) -> None:
        self.env = FlockingEnv(
            make_config(config, **config_fields),
            n_envs=1,
            reward=reward,
            device=device,
            seed=seed,
            coefficients=coefficients,
            actions=actions,
            observations=observations,
        )
        self.config = self.env.config
        self.metadata = {**self.metadata, "render_fps": round(1 / self.config.dt)}
        self.render_mode = render_mode
        self._renderer = FlockingRenderer(self.env, render_mode, pixels_per_metre)
        N = self.config.n_agents
        self.observation_space = batch_space(self.env.single_observation_space, N)
        self.action_space = batch_space(self.env.single_action_space, N)
        self._action_shape = (N, 2) if not self.env.discrete else (N,)
        self._needs_reset = True

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        obs, _ = self.env.reset(seed=seed, options=options)
        self._needs_reset = False
        self._renderer.after_reset()
        return one_env_numpy(obs), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        a = np.asarray(action)
        if a.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {a.shape}")
        obs, rew, term, trunc, info = self.env.step(torch.from_numpy(a.copy()).unsqueeze(0))
        terminated, truncated = bool(term[0]), bool(trunc[0])
        if terminated or truncated:
            obs = info["final_observations"]
            self._needs_reset = True
        rewards = rew[0].detach().cpu().numpy()
        out_info = {
            "rewards": rewards,
            "collisions": info["collisions"][0].cpu().numpy(),
            "reward_terms": {
                k: v[0].detach().cpu().numpy() for k, v in info["reward_terms"].items()
            },
        }
        self._renderer.after_step(info)
        return one_env_numpy(obs), float(rewards.mean()), terminated, truncated, out_info

    def render(self) -> np.ndarray | None:
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()


class FlockingVectorEnv(FlockingEnv):
    """The vector entry point of ``gibbs_marl/Flocking-v0``: a :class:`FlockingEnv` of ``num_envs``.

    Everything is FlockingEnv's (spaces, tensors, SAME_STEP autoreset); added are what
    ``gym.make_vec`` and users of Gymnasium's vector envs reach for: ``spec``, ``unwrapped``,
    ``render_mode`` (frames of arena 0), ``close``.
    """

    metadata: dict[str, Any] = {**FlockingEnv.metadata, "render_modes": RENDER_MODES}

    def __init__(
        self,
        num_envs: int = 1,
        config: FlockingConfig | dict | None = None,
        reward: str = "simple",
        device: str | torch.device = "cpu",
        seed: int | None = None,
        coefficients: Any = None,
        actions: str | None = None,
        observations: str | None = None,
        render_mode: str | None = None,
        pixels_per_metre: float = 40.0,
        **config_fields: Any,
    ) -> None:
        super().__init__(
            make_config(config, **config_fields),
            n_envs=num_envs,
            reward=reward,
            device=device,
            seed=seed,
            coefficients=coefficients,
            actions=actions,
            observations=observations,
        )
        self.metadata = {**self.metadata, "render_fps": round(1 / self.config.dt)}
        self.spec: gym.envs.registration.EnvSpec | None = None
        self.render_mode = render_mode
        self._renderer = FlockingRenderer(self, render_mode, pixels_per_metre)

    @property
    def unwrapped(self) -> FlockingVectorEnv:
        return self

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        out = super().reset(seed=seed, options=options)
        self._renderer.after_reset()
        return out

    def step(self, actions: Any, action_distributions: torch.Tensor | None = None):
        out = super().step(actions, action_distributions)
        self._renderer.after_step(out[4])
        return out

    def render(self) -> np.ndarray | None:
        """Arena 0's frame ("rgb_array"), or streamed to Rerun ("human")."""
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()
