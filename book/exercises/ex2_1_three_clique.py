# %% [markdown]
# # Exercise 2.1 — A factor over a 3-clique: which Markov properties survive
#
# Take a pairwise Gibbs distribution on the 2 x 3 ladder graph
#
#     A - B - C
#     |   |   |
#     D - E - F
#
# (one positive factor per edge). By Theorem 2.1 it is a Markov random field on the ladder: for
# example A ⟂ C | B, D, E, F (the pairwise Markov property, Definition 2.6). Now multiply in one
# more factor, over (A, C, E) — use the report's Figure 2.3 table — as Example 2.2 does over
# (A, B, C).
#
# 1. `add_clique_factor`: the new Gibbs distribution.
# 2. `markov_graph_after`: the graph on which the new distribution is Markov (Theorem 2.1 again:
#    the graph whose cliques hold every factor's scope), built from the old graph alone.
# 3. `surviving_pairwise`: predict, **from the graphs alone**, which of the ladder's pairwise
#    independencies still hold.
#
# The check compares your joint with `pgm`'s, your graph with `GibbsDistribution.markov_network`
# and runs `pgm.markov_properties` on it, and tests every pairwise independence of the ladder on
# the new joint table (`pgm.pairwise_independencies(ladder)[k].holds_in(Q)`).
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 2.1` (or `make exercise N=2.1`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import numpy as np

import pgm
from pgm import Factor, GibbsDistribution, UndirectedGraph


# %%
def add_clique_factor(
    P: GibbsDistribution, scope: tuple[str, ...], table: np.ndarray
) -> GibbsDistribution:
    """P with one more factor phi(scope) = ``table`` multiplied in (Definition 2.3)."""
    # TODO(student): a pgm.Factor over the scope, and a GibbsDistribution of all the factors.
    raise NotImplementedError("TODO(student): add the factor")


def markov_graph_after(graph: UndirectedGraph, scope: tuple[str, ...]) -> UndirectedGraph:
    """``graph`` with an edge between every two variables of ``scope`` (made a clique)."""
    edges = set(map(tuple, graph.edges))
    # TODO(student): add the edges that make ``scope`` a clique.
    raise NotImplementedError("TODO(student): the new Markov network")


def surviving_pairwise(graph: UndirectedGraph, scope: tuple[str, ...]) -> list[tuple[str, str]]:
    """The non-adjacent pairs (i, j) of ``graph`` for which X_i ⟂ X_j | the rest still holds."""
    # TODO(student): use only the graphs (graph.has_edge, markov_graph_after), not the numbers.
    raise NotImplementedError("TODO(student): which pairwise independencies survive")


# %%
if __name__ == "__main__":
    from book.exercises.checks.ch2 import LADDER, LADDER_EDGES, figure_2_3_table, ladder_model

    ladder = UndirectedGraph(LADDER, LADDER_EDGES)
    print("the ladder's pairwise independencies:")
    print(pgm.pairwise_independencies(ladder))
    Q = add_clique_factor(ladder_model(), ("A", "C", "E"), figure_2_3_table())
    print("still holding after phi(A, C, E):", surviving_pairwise(ladder, ("A", "C", "E")))
    print(pgm.markov_properties(Q, ladder).failures()[0])
