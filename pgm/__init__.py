"""pgm — Chapter 2 of the report: factors, Gibbs distributions, Markov random fields, inference.

>>> import pgm
>>> round(pgm.mutually_assured_destruction().probability({"A": 1, "B": 1, "C": 1}), 5)
0.98343
"""

from pgm import examples
from pgm.examples import (
    add_noise,
    binary_image,
    denoising_mrf,
    ising_grid,
    mad_three_clique,
    mutually_assured_destruction,
)
from pgm.factor import Factor, product
from pgm.gibbs import GibbsDistribution
from pgm.graph import UndirectedGraph
from pgm.grid import GridMRF
from pgm.hammersley_clifford import hammersley_clifford
from pgm.independence import (
    Independence,
    Independencies,
    MarkovReport,
    Violation,
    is_independent,
    local_independencies,
    markov_properties,
    pairwise_independencies,
)
from pgm.inference.belief_propagation import BPResult, belief_propagation
from pgm.inference.elimination import (
    all_marginals,
    elimination_order,
    log_partition_function,
    variable_elimination,
)
from pgm.inference.gibbs_sampling import GibbsSamples, checkerboard_sweep, gibbs_sampling
from pgm.inference.junction_tree import JunctionTree
from pgm.inference.max_product import MAPResult, map_query, max_marginals
from pgm.inference.mean_field import MeanFieldResult, mean_field

__all__ = [
    "BPResult",
    "Factor",
    "GibbsDistribution",
    "GibbsSamples",
    "GridMRF",
    "Independence",
    "Independencies",
    "JunctionTree",
    "MAPResult",
    "MarkovReport",
    "MeanFieldResult",
    "UndirectedGraph",
    "Violation",
    "add_noise",
    "all_marginals",
    "belief_propagation",
    "binary_image",
    "checkerboard_sweep",
    "denoising_mrf",
    "elimination_order",
    "examples",
    "gibbs_sampling",
    "hammersley_clifford",
    "is_independent",
    "ising_grid",
    "local_independencies",
    "log_partition_function",
    "mad_three_clique",
    "map_query",
    "markov_properties",
    "max_marginals",
    "mean_field",
    "mutually_assured_destruction",
    "pairwise_independencies",
    "product",
    "variable_elimination",
]
