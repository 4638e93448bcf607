"""gibbs-marl's environments for Gymnasium users: importing this module registers all of them.

It imports only Gymnasium (the entry points are strings, loaded by ``gym.make``), so it is cheap, and
Gymnasium imports it for you when an id names it before a colon, Gymnasium 1.x's way of loading a
third-party package's environments (its plugin entry points were removed in 1.0)::

    import gymnasium as gym
    env = gym.make("gibbs_marl:gibbs_marl/TreasureHunt-v0")          # no other import needed
    envs = gym.make_vec("gibbs_marl:gibbs_marl/Flocking-v0", num_envs=1024,
                        vectorization_mode="vector_entry_point")     # the batched FlockingEnv

After ``import gibbs_marl`` (or ``import rl``, ``import flocking.gym_env``) the plain ids work too.

=============================  =====================================================================
id                             what
=============================  =====================================================================
``gibbs_marl/TreasureHunt-v0`` :class:`rl.envs.TreasureHuntEnv` (Example 3.1)
``gibbs_marl/GridWorld-v0``    :class:`rl.envs.GridWorld` (``rows``, ``cols``, ...)
``gibbs_marl/Flocking-v0``     ``gym.make``: :class:`flocking.gym_env.FlockingGymEnv`, one arena;
                               ``gym.make_vec``: :class:`flocking.gym_env.FlockingVectorEnv`, the
                               batched ``FlockingEnv`` (one robot's spaces as ``single_*_space``)
=============================  =====================================================================

>>> import gymnasium as gym
>>> "gibbs_marl/Flocking-v0" in gym.registry
True
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__all__ = ["ENV_IDS", "register_envs"]

ENV_IDS: dict[str, dict[str, str]] = {
    "gibbs_marl/TreasureHunt-v0": {"entry_point": "rl.envs.treasure_hunt_env:TreasureHuntEnv"},
    "gibbs_marl/GridWorld-v0": {"entry_point": "rl.envs.gridworld:GridWorld"},
    "gibbs_marl/Flocking-v0": {
        "entry_point": "flocking.gym_env:FlockingGymEnv",
        "vector_entry_point": "flocking.gym_env:FlockingVectorEnv",
    },
}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with Gymnasium (those already there are left alone)."""
    for env_id, entry_points in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, **entry_points)


register_envs()
