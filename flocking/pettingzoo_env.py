"""A PettingZoo ``ParallelEnv`` view of one flocking environment (report §4.2's Dec-POMDP interface).

The batched `FlockingEnv` stays the primary API; this wrapper runs it with ``n_envs = 1`` and
translates tensors to the dicts of numpy arrays keyed by agent name that PettingZoo expects
(``possible_agents = ["agent_0", ...]``). Spaces:

- simple scheme: observation ``Box(18,)`` float32 — (p_i, v_i, p_i − p_c) unbounded, LIDAR in
  [0, range]; action ``Box(-3, 3, (2,))`` float32 (values outside are clipped by the env).
- Gibbs scheme: observation ``Dict(ego, neighbours, neighbour_mask, neighbour_index,
  neighbour_actions, lidar)`` with the shapes of `FlockingEnv` less the batch dimensions;
  action ``Discrete(m·l + 2)``.

Every agent has its own space objects (seeding one agent's action space leaves the others' alone,
as PettingZoo's seed test needs). ``state()`` is the global state, ``state_space`` its
``Box(4N + 4,)``: the robots' positions (within the arena, [-L, L]), their velocities, then the
target's position and velocity (unbounded).

The episode ends for every agent at once after T steps (``truncations`` all True, ``agents``
empty); there is no termination. ``infos[agent]`` holds the robot's ``collided`` flag.

``render_mode="rgb_array"``: ``render()`` returns the arena as :func:`flocking.gym_env.flocking_frame`
draws it (``pixels_per_metre``, default 40: 600 x 600); ``"human"`` streams that frame to a Rerun
viewer at every reset and step.

>>> from flocking.config import FlockingConfig
>>> env = FlockingParallelEnv(FlockingConfig(n_agents=2, n_obstacles=1, episode_length=3))
>>> obs, infos = env.reset(seed=0)
>>> sorted(obs), obs["agent_0"].shape
(['agent_0', 'agent_1'], (18,))
>>> for _ in range(3):
...     obs, rew, term, trunc, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
>>> trunc, env.agents
({'agent_0': True, 'agent_1': True}, [])
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from flocking.config import FlockingConfig
from flocking.env import FlockingEnv
from flocking.gym_env import RENDER_MODES, FlockingRenderer, one_env_numpy

__all__ = ["FlockingParallelEnv"]


class FlockingParallelEnv(ParallelEnv):
    """PettingZoo parallel view of a single `FlockingEnv` environment.

    Args:
        config: scenario constants (default ``FlockingConfig()``).
        reward: ``"simple"`` or ``"gibbs"``.
        seed: seed for the first reset when ``reset`` gets none.
        device: torch device of the underlying env.
        render_mode: None, ``"rgb_array"`` or ``"human"`` (module docstring).
        pixels_per_metre: scale of the frames.
    """

    metadata = {"name": "flocking_v0", "render_modes": RENDER_MODES, "render_fps": 10}

    def __init__(
        self,
        config: FlockingConfig | None = None,
        reward: str = "simple",
        seed: int | None = None,
        device: str | torch.device = "cpu",
        render_mode: str | None = None,
        pixels_per_metre: float = 40.0,
    ) -> None:
        self.config = config if config is not None else FlockingConfig()
        self.env = FlockingEnv(self.config, n_envs=1, reward=reward, device=device, seed=seed)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1 / self.config.dt)}
        self._renderer = FlockingRenderer(self.env, render_mode, pixels_per_metre)
        self.possible_agents = [f"agent_{i}" for i in range(self.config.n_agents)]
        self.agents: list[str] = []
        # one robot's spaces, as FlockingEnv defines them; each agent its own objects
        obs_space = self.env.single_observation_space
        act_space = self.env.single_action_space
        self._obs_spaces = {a: copy.deepcopy(obs_space) for a in self.possible_agents}
        self._act_spaces = {a: copy.deepcopy(act_space) for a in self.possible_agents}
        N, L, inf = self.config.n_agents, self.config.arena_half_size, np.inf
        low = np.concatenate([np.full(2 * N, -L), np.full(2 * N + 4, -inf)]).astype(np.float32)
        self.state_space = spaces.Box(low, -low, dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[agent]

    def _split(self, obs: torch.Tensor | dict[str, torch.Tensor]) -> dict[str, Any]:
        arrays = one_env_numpy(obs)
        if isinstance(arrays, dict):
            return {
                a: {k: v[i] for k, v in arrays.items()} for i, a in enumerate(self.possible_agents)
            }
        return {a: arrays[i] for i, a in enumerate(self.possible_agents)}

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, dict]]:
        obs, _ = self.env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._renderer.after_reset()
        return self._split(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"actions missing for agents {sorted(missing)}")
        if self.env.discrete:
            acts = torch.tensor([[int(actions[a]) for a in self.agents]], dtype=torch.long)
        else:
            acts = torch.as_tensor(
                np.stack([np.asarray(actions[a], dtype=np.float32) for a in self.agents])
            ).unsqueeze(0)
        obs, rew, term, trunc, info = self.env.step(acts)
        done = bool(term[0] or trunc[0])
        if done:
            obs = info["final_observations"]
        agents = self.agents
        observations = self._split(obs)
        rewards = {a: float(rew[0, i]) for i, a in enumerate(agents)}
        terminations = {a: bool(term[0]) for a in agents}
        truncations = {a: bool(trunc[0]) for a in agents}
        collided = info["collisions"][0]
        infos = {a: {"collided": bool(collided[i])} for i, a in enumerate(agents)}
        if done:
            self.agents = []
        self._renderer.after_step(info)
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state: positions and velocities of all robots, then the target's (4N + 4)."""
        w = self.env.world
        parts = [w.positions[0], w.velocities[0], w.target_pos, w.target_vel]
        return torch.cat([p.reshape(-1) for p in parts]).cpu().numpy().astype(np.float32)

    def render(self) -> np.ndarray | None:
        """The arena's frame ("rgb_array"), streamed to Rerun ("human"), or None."""
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()
