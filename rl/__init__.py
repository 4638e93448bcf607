"""Reinforcement learning for the report's Chapters 3-4 (tabular part: Sections 3.1-3.2.2).

Tabular MDPs (Definition 3.1), Bellman's equation (3.1), dynamic programming, the on-policy state
distribution (Definitions 3.9-3.11) and the policy gradient theorem (Theorem 3.1), all exact, plus
Gymnasium environments for the treasure hunt (Example 3.1) and larger grid worlds; parametrised
policies (Section 3.2.1, ``rl.policies``) and REINFORCE, with baseline and with synchronous data
collection (Algorithms 1-3, ``rl.reinforce_algorithms``).

>>> import rl
>>> mdp = rl.treasure_hunt()
>>> rl.policy_evaluation(mdp, rl.uniform_policy(mdp))      # Example 3.2
array([-9. , -9.5, -4.5,  0. ])
"""

from rl import envs, policies
from rl.bellman import (
    action_values,
    bellman_linear_system,
    finite_horizon_values,
    policy_evaluation,
    policy_reward,
)
from rl.dynamic_programming import policy_iteration, value_iteration
from rl.mdp import TabularMDP, check_policy, random_mdp
from rl.policy_gradient import (
    exact_policy_gradient,
    expected_return,
    k_step_transition,
    on_policy_distribution,
)
from rl.reinforce_algorithms import reinforce, reinforce_batched, reinforce_with_baseline
from rl.tabular_policies import greedy_policy, softmax_policy, uniform_policy
from rl.treasure_hunt import treasure_hunt

__all__ = [
    "TabularMDP",
    "action_values",
    "bellman_linear_system",
    "check_policy",
    "envs",
    "exact_policy_gradient",
    "expected_return",
    "finite_horizon_values",
    "greedy_policy",
    "k_step_transition",
    "on_policy_distribution",
    "policy_evaluation",
    "policies",
    "policy_iteration",
    "policy_reward",
    "random_mdp",
    "reinforce",
    "reinforce_batched",
    "reinforce_with_baseline",
    "softmax_policy",
    "treasure_hunt",
    "uniform_policy",
    "value_iteration",
]

# PPO (rl.ppo): appended here so the imports above stay untouched by this addition.
from rl import ppo  # noqa: E402
from rl.ppo import PPO, GymVectorEnv, MLPActorCritic, PPOConfig, compute_gae  # noqa: E402

__all__ += ["PPO", "GymVectorEnv", "MLPActorCritic", "PPOConfig", "compute_gae", "ppo"]

# Chapter 4 (rl.pomdp, rl.dec_pomdp): POMDPs and the Bayes filter, Dec-POMDPs solved exactly.
from rl import dec_pomdp, pomdp  # noqa: E402
from rl.dec_pomdp import DecPOMDP, dec_tiger, evaluate_joint_policy, maa_star  # noqa: E402
from rl.pomdp import TabularPOMDP, bayes_filter, belief_trajectory  # noqa: E402

__all__ += [
    "DecPOMDP",
    "TabularPOMDP",
    "bayes_filter",
    "belief_trajectory",
    "dec_pomdp",
    "dec_tiger",
    "evaluate_joint_policy",
    "maa_star",
    "pomdp",
]
