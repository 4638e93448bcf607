# %% [markdown]
# # Exercise 5.3 — The simple method's distance reward is a potential reward
#
# Section 5.1.1's distance reward compares a potential at two consecutive steps,
#
#     S_i,t = sum_{j != i} (|p_i,t - p_j,t| - d_r)^2,
#     R^d_i = delta_d / (n - 1) (S_i,t-1 - S_i,t),
#
# so a robot is paid for every step that brings the flock's spacing closer to d_r. Rewards of this
# form are *potential rewards* (Müller and Kudenko 2025): summed over an episode they telescope to
# delta_d / (n - 1) (S_i,0 - S_i,T), whatever happened in between.
#
# Write the potential and the reward, batched over environments and robots (no loops; positions
# are [n_envs, n_agents, 2]). The check drives a flock with the Reynolds controller under the simple
# scheme and compares your reward with the one `FlockingEnv` computes
# (`info["reward_terms"]["distance"]`, from `flocking.rewards.SimpleReward`) at every step.

# %%
import torch

from flocking import FlockingConfig


# %%
def spacing_potential(positions: torch.Tensor, d_r: float) -> torch.Tensor:
    """S_i = sum_{j != i} (|p_i - p_j| - d_r)^2 per robot [n_envs, n_agents]."""
    d = torch.cdist(positions, positions)
    err = (d - d_r) ** 2
    eye = torch.eye(positions.shape[1], dtype=torch.bool)
    return err.masked_fill(eye, 0.0).sum(-1)


def distance_reward(
    prev_positions: torch.Tensor, positions: torch.Tensor, d_r: float, delta_d: float
) -> torch.Tensor:
    """R^d_i = delta_d / (n - 1) (S_i,t-1 - S_i,t) per robot [n_envs, n_agents]."""
    n = positions.shape[1]
    drop = spacing_potential(prev_positions, d_r) - spacing_potential(positions, d_r)
    return delta_d / (n - 1) * drop


# %%
if __name__ == "__main__":
    cfg = FlockingConfig()
    before = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])
    after = torch.tensor([[[0.4, 0.0], [1.0, 0.0]]])  # robot 0 moved 0.4 m closer
    print(distance_reward(before, after, cfg.desired_distance, cfg.delta_d))
