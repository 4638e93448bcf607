# %% [markdown]
# # Exercise 6.2 — Success rate over time
#
# The success rate (Definition 6.1) is the fraction of robots that never collided in the episode,
# Phi_s = n_s / |V|. It is one number per episode: a flock that loses a robot at the first step and
# one that loses it at the last score the same. Follow it through the episode instead:
#
#     S_t = (number of robots with no collision at steps 1..t) / |V|,
#
# a non-increasing curve that ends at Phi_s. Write it from the per-step collision flags
# `collided[e, t, i]` (True when robot i touched a robot or an obstacle at step t + 1), batched
# over episodes and without a loop over the steps. The check compares it with
# `flocking.metrics.success_rate` applied to every prefix of the episode, on random flags and on
# 80 steps of 10 untrained (randomly pushed) robots among 50 obstacles.

# %%
import torch


# %%
def survival_curve(collided: torch.Tensor) -> torch.Tensor:
    """S_t per episode and step [n_envs, T] from collision flags [n_envs, T, n_agents] (bool)."""
    failed = torch.cummax(collided.int(), dim=1).values.bool()  # collided at or before t
    return (~failed).float().mean(dim=-1)


# %%
if __name__ == "__main__":
    flags = torch.zeros(1, 4, 3, dtype=torch.bool)
    flags[0, 1, 0] = flags[0, 3, 2] = True  # robot 0 hits at step 2, robot 2 at step 4
    print(survival_curve(flags))  # 1, 2/3, 2/3, 1/3
