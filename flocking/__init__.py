"""flocking: the vectorised multi-robot flocking simulator of Chapters 5–6.

Batched torch tensors ``[n_envs, n_agents, ...]`` throughout, the same code on CPU and CUDA.

- `FlockingConfig` (config.py): every constant, with its source.
- `World` (world.py): dynamics, contacts, spawning.  `lidar` (sensors.py): ray casting.
- `SimpleReward`, `GibbsReward`, `RewardScheme` (rewards.py): the two reward schemes.
- `FlockingEnv` (env.py): the batched environment; `FlockingParallelEnv` (pettingzoo_env.py) is
  a PettingZoo view of one of its environments.
- `success_rate`, `flocking_order` (metrics.py): Definitions 6.1 and 6.2.
- `MLPPolicy`, `AttentionPolicy` (policies.py): the actor-critics of §5.1.2 and §5.2.5 for PPO.
- `flocking.energies` (Gibbs energies), `flocking.geometry` (p_ji = p_j − p_i, N_i),
  `flocking.controllers` (Reynolds, Olfati-Saber), `flocking.evaluation` (the one evaluation path
  of Tables 6.1–6.2), `flocking.train` (``python -m flocking.train``), `flocking.evaluate` and
  `flocking.tables` (command lines) and `flocking.render` (Rerun recordings) are imported by name.
"""

from flocking.config import REPORT_CONFIGURATIONS, FlockingConfig
from flocking.env import FlockingEnv
from flocking.metrics import flocking_order, success_rate
from flocking.policies import (
    AttentionPolicy,
    MLPPolicy,
    gibbs_obs_scale,
    policy_from_config,
    simple_obs_scale,
)
from flocking.rewards import GibbsReward, RewardInputs, RewardScheme, SimpleReward
from flocking.sensors import lidar
from flocking.world import World


def __getattr__(name: str):
    # PettingZoo is imported only when its view is asked for.
    if name == "FlockingParallelEnv":
        from flocking.pettingzoo_env import FlockingParallelEnv

        return FlockingParallelEnv
    raise AttributeError(f"module 'flocking' has no attribute {name!r}")


__all__ = [
    "REPORT_CONFIGURATIONS",
    "AttentionPolicy",
    "FlockingConfig",
    "FlockingEnv",
    "FlockingParallelEnv",
    "GibbsReward",
    "MLPPolicy",
    "RewardInputs",
    "RewardScheme",
    "SimpleReward",
    "World",
    "flocking_order",
    "gibbs_obs_scale",
    "lidar",
    "policy_from_config",
    "simple_obs_scale",
    "success_rate",
]
