# %% [markdown]
# # Exercise 6.3 — Flocking order with a topological neighbourhood
#
# Definition 6.2 averages each robot's heading agreement over its neighbourhood N_i,t, and the
# report's N_i is *metric*: every robot within d_in (Section 5.2.1). Starlings, it turns out, follow
# a fixed *number* of nearest birds whatever their distance (Ballerini et al. 2008: six or seven):
# a **topological** neighbourhood, which no spread of the flock leaves empty.
#
# Write the k-nearest-neighbour mask, batched over episodes and steps and without loops: row i
# marks the k robots closest to robot i (never i itself). The check compares it with a loop on
# random points and on a Reynolds rollout (`flocking.evaluation.rollout`; nothing is trained), then
# feeds it to `flocking.metrics.flocking_order` beside the metric neighbourhood.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 6.3` (or `make exercise N=6.3`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import torch


# %%
def nearest_neighbours(positions: torch.Tensor, k: int) -> torch.Tensor:
    """Bool mask [..., N, N]: [..., i, j] is True when j is one of the k robots nearest to i.

    ``positions`` is [..., N, 2] (e.g. [n_envs, T, n_agents, 2]); ties go to the lower index.
    """
    n = positions.shape[-2]
    # TODO(student): all distances at once (torch.cdist), the robot itself excluded, the k
    # smallest per row (a stable sort keeps ties in index order), scattered into a bool mask.
    raise NotImplementedError("TODO(student): the k nearest neighbours")


# %%
if __name__ == "__main__":
    line = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [7.0, 0.0]]])
    print(nearest_neighbours(line, 1).int())  # 0 <-> 1, 2 -> 1, 3 -> 2
