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
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 5.3` (or `make exercise N=5.3`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import torch

from flocking import FlockingConfig


# %%
def spacing_potential(positions: torch.Tensor, d_r: float) -> torch.Tensor:
    """S_i = sum_{j != i} (|p_i - p_j| - d_r)^2 per robot [n_envs, n_agents]."""
    # TODO(student): all pairwise distances at once (torch.cdist), the squared error to d_r,
    # and the sum over j != i.
    raise NotImplementedError("TODO(student): the spacing potential")


def distance_reward(
    prev_positions: torch.Tensor, positions: torch.Tensor, d_r: float, delta_d: float
) -> torch.Tensor:
    """R^d_i = delta_d / (n - 1) (S_i,t-1 - S_i,t) per robot [n_envs, n_agents]."""
    n = positions.shape[1]
    # TODO(student): the drop in the potential from the previous step, scaled.
    raise NotImplementedError("TODO(student): the distance reward")


# %%
if __name__ == "__main__":
    cfg = FlockingConfig()
    before = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])
    after = torch.tensor([[[0.4, 0.0], [1.0, 0.0]]])  # robot 0 moved 0.4 m closer
    print(distance_reward(before, after, cfg.desired_distance, cfg.delta_d))
