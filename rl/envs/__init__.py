"""Gymnasium environments for Chapter 3: the treasure hunt (Example 3.1) and general grid worlds.

Importing this package registers (through :func:`gibbs_marl.register_envs`, which also registers
``gibbs_marl/Flocking-v0``) ``gibbs_marl/TreasureHunt-v0`` (keyword arguments ``actions``,
``slip``, ``horizon``, ``render_mode``) and ``gibbs_marl/GridWorld-v0`` (those of
:class:`GridWorld`, e.g. ``gym.make("gibbs_marl/GridWorld-v0", rows=4, cols=4)``).

>>> import gymnasium as gym
>>> env = gym.make("gibbs_marl/GridWorld-v0", rows=3, cols=3, horizon=20)
>>> env.unwrapped.mdp.n_states, env.reset(seed=0)[0]
(9, 0)
"""

import gibbs_marl
from rl.envs.gridworld import ACTION_NAMES, GridWorld
from rl.envs.treasure_hunt_env import TreasureHuntEnv

__all__ = ["GridWorld", "TreasureHuntEnv", "ACTION_NAMES"]

gibbs_marl.register_envs()  # idempotent: `import gibbs_marl` has registered them already

# The box-pushing Dec-POMDP of Examples 4.1-4.3 (a PettingZoo ParallelEnv), appended.
from rl.envs.box_pushing import BoxPushingEnv  # noqa: E402

__all__ += ["BoxPushingEnv"]
