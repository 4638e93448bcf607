# %% [markdown]
# # Exercise 5.2 — E_p against its approximation (Proposition 5.2)
#
# The robots' graph has the ordered-pair edges E = {(i, j) : j in N_i} (Section 5.2.2). Two
# pairwise energies are built on psi_p(o_i, o_j) = psi_d + psi_v:
#
#     E_p(o)  = |V| / |E| sum_{(i,j) in E} psi_p(o_i, o_j)           the normalised energy (5.1)
#     Ê_p(o)  = sum_i 1/|N_i| sum_{j in N_i} psi_p(o_i, o_j)         the approximation (§5.2.4)
#
# Ê_p splits into one term per robot, which is what makes the rewards local. Proposition 5.2 says
# the two share their minimum, -c_p1 |V|.
#
# 1. Write both from the matrix `psi[e, i, j] = psi_p(o_i, o_j)` and the neighbour mask
#    `neighbours[e, i, j] = (j in N_i)`, batched over flocks e, without loops. Take E_p = 0 for a
#    flock with no edges, and let a robot without neighbours add 0 to Ê_p.
# 2. Place three robots where both energies reach the minimum (the check uses d_in = 1 m and the
#    default `GibbsCoefficients`: d_r = 0.6).
#
# The check compares 1 with `flocking.energies` on six flocks and evaluates 2 with it.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 5.2` (or `make exercise N=5.2`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import math

import torch

from flocking.energies import GibbsCoefficients


# %%
def normalised_pairwise_energy(psi: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
    """E_p per flock [E] from psi [E, N, N] and the bool mask neighbours [E, N, N]."""
    n_agents = psi.shape[-1]
    # TODO(student): sum psi over the edges, count the edges, and mind flocks with none.
    raise NotImplementedError("TODO(student): E_p")


def approximate_pairwise_energy(psi: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
    """Ê_p per flock [E] from psi [E, N, N] and the bool mask neighbours [E, N, N]."""
    # TODO(student): each robot's mean over its neighbours (0 without any), summed over robots.
    raise NotImplementedError("TODO(student): the approximate pairwise energy")


def minimum_flock() -> tuple[torch.Tensor, torch.Tensor]:
    """Positions and velocities [1, 3, 2] of three robots at which E_p = Ê_p = -3 c_p1."""
    d = GibbsCoefficients().d_r
    # TODO(student): where must the robots be, and how must they move, for psi_d = -c_p1 and
    # psi_v = 0 on every edge?
    raise NotImplementedError("TODO(student): a flock at the minimum")


# %%
if __name__ == "__main__":
    from flocking.energies import pairwise_energy
    from flocking.geometry import distances, neighbourhoods

    p, v = minimum_flock()
    psi = pairwise_energy(p, v, GibbsCoefficients())
    nbrs = neighbourhoods(distances(p), 1.0)
    print(normalised_pairwise_energy(psi, nbrs), approximate_pairwise_energy(psi, nbrs))
