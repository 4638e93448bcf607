# %% [markdown]
# # Exercise 2.3 — The local Markov property: a site's conditional from its neighbours
#
# A Gibbs distribution is a Markov random field (Theorem 2.1), so the conditional of one variable
# given all the others depends only on its neighbours (the local Markov property, Definition 2.5):
#
#     P(x_i | x_{V - i}) = prod_{c : i in c} phi_c(x_c) / sum_{x_i'} prod_{c : i in c} phi_c(x_i', x_{c - i}).
#
# Every factor that does not contain i is a constant given x_{V - i} and cancels. Write this
# conditional using only the factors that touch the site. It is the inner step of every Gibbs
# sampler (`pgm.gibbs_sampling`). The check compares it with `P.conditional(site, others)`, which
# eliminates over the whole model, on Example 2.1, a model with a three-variable factor and
# variables of 3 states, and a 3 x 3 Ising grid.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 2.3` (or `make exercise N=2.3`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import numpy as np

import pgm
from pgm import GibbsDistribution


# %%
def site_conditional(P: GibbsDistribution, site, assignment: dict) -> np.ndarray:
    """P(x_site | every other variable at its value in ``assignment``), an array over the site.

    ``assignment`` gives every variable a value; the site's own value is ignored.
    """
    others = {v: x for v, x in assignment.items() if v != site}
    table = np.ones(P.cardinalities()[site])
    # TODO(student): for each factor f of P.factors whose f.variables contain the site,
    # f.reduce(...) it to the others' values (a factor over the site alone) and multiply its
    # .values into table; then normalise.
    raise NotImplementedError("TODO(student): the site's conditional")


# %%
if __name__ == "__main__":
    P = pgm.mutually_assured_destruction()
    print("P(C | A = 1, B = 0):", site_conditional(P, "C", {"A": 1, "B": 0, "C": 0}))
    print("by elimination:     ", P.conditional("C", {"A": 1, "B": 0}).values)
