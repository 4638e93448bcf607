# %% [markdown]
# # Exercise 6.1 — A flock metric of your own: polarisation
#
# Flocking order (Definition 6.2) averages, robot by robot, how well each velocity agrees with its
# *neighbours'*. A global counterpart, common in the collective-motion literature (Vicsek et al.
# 1995), is the **polarisation**: the length of the flock's mean heading,
#
#     Phi_pol = 1/T sum_t | 1/|V| sum_i v_i,t / |v_i,t| |,
#
# 1 when every robot heads the same way, near 0 when headings cancel. A robot at rest has no
# heading: it adds a zero vector (but still counts in |V|), as in `flocking.metrics`.
#
# Write it, batched over episodes and vectorised (no loops over robots or steps). The check runs
# it on hand-made headings and on short rollouts of the Reynolds and Olfati-Saber controllers
# (`flocking.evaluation.rollout`, nothing is trained), against a loop, and prints it beside the
# flocking order of the same episodes.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 6.1` (or `make exercise N=6.1`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import torch


# %%
def polarisation(velocities: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Phi_pol per episode [n_envs] from velocities [n_envs, T, n_agents, 2]."""
    # TODO(student): unit headings (zero where the speed is at most eps), their mean over the
    # robots, its length, and the mean over the steps.
    raise NotImplementedError("TODO(student): the polarisation")


# %%
if __name__ == "__main__":
    from book.exercises.checks.ch6 import POLAR_CONFIG, controller_rollout
    from flocking.controllers import Reynolds

    metrics, info = controller_rollout(Reynolds, POLAR_CONFIG, episodes=2, steps=80)
    print("flocking order:", metrics.order, " polarisation:", polarisation(info["velocities"]))
