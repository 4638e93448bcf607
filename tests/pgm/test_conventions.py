"""Issue 8's conventions for pgm: one rule for variable names, the same inputs accepted and refused
by every inference routine, no silent NaN, and imports that run downwards (no import circle)."""

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import pgm
from pgm import (
    Factor,
    GibbsDistribution,
    UndirectedGraph,
    all_marginals,
    belief_propagation,
    gibbs_sampling,
    log_partition_function,
    mean_field,
    variable_elimination,
)
from pgm.examples import ising_grid, mutually_assured_destruction
from pgm.factor import as_variables

# -- one rule for variable names -----------------------------------------------------------------


def test_a_single_string_is_one_variable_everywhere():
    f = Factor("X1", [2], [1.0, 3.0])
    assert f.variables == ("X1",) and f.cardinality == (2,)
    assert Factor.from_energy("X1", [2], [0.0, 1.0]).variables == ("X1",)
    g = Factor(["X1", "X2"], [2, 2], [[1.0, 2.0], [3.0, 4.0]])
    assert g.marginalize("X2").variables == ("X1",)
    assert g.maximize("X2").variables == ("X1",)
    assert g.keep("X2").variables == ("X2",)
    P = GibbsDistribution([f, g])
    want = variable_elimination([f, g], ["X1"])
    assert P.marginal("X1").allclose(want)
    assert variable_elimination([f, g], "X1").allclose(want)
    assert P.conditional("X1", {"X2": 1}).allclose(variable_elimination([f, g], ["X1"], {"X2": 1}))
    assert pgm.elimination_order([f, g], eliminate="X2") == ["X2"]
    graph = UndirectedGraph(["X1", "X2", "X3"], [("X1", "X2"), ("X2", "X3")])
    assert graph.separates("X1", "X3", "X2") and not graph.separates("X1", "X3", [])


def test_the_helper_reads_grid_sites_and_single_names():
    grid = ising_grid(2, 2)
    assert grid.marginal((0, 1)).variables == ((0, 1),)
    assert as_variables("AB") == ("AB",) and as_variables(list("AB")) == ("A", "B")
    assert as_variables(7) == (7,)


# -- the same models accepted, the same empty inputs refused --------------------------------------


def test_variable_elimination_accepts_a_gibbs_distribution_like_the_others():
    P = mutually_assured_destruction()
    want = variable_elimination(P.factors, ["A"], {"C": 0})
    assert variable_elimination(P, ["A"], {"C": 0}).allclose(want, rtol=1e-12)
    assert log_partition_function(P) == pytest.approx(math.log(406740.0), rel=1e-12)
    assert all_marginals(P)["A"].allclose(variable_elimination(P, ["A"]), rtol=1e-10)
    grid = ising_grid(3, 3, coupling=0.3)
    assert variable_elimination(grid, [(1, 1)]).allclose(grid.marginal([(1, 1)]), rtol=1e-12)


ROUTINES = {
    "variable elimination": lambda fs: variable_elimination(fs, []),
    "log_partition_function": log_partition_function,
    "all_marginals": all_marginals,
    "belief propagation": belief_propagation,
    "mean field": mean_field,
    "Gibbs": lambda fs: gibbs_sampling(fs, n_samples=1),
}


@pytest.mark.parametrize("name", list(ROUTINES))
def test_no_factors_is_refused_by_every_inference_routine(name):
    with pytest.raises(ValueError, match="needs at least one factor"):
        ROUTINES[name]([])


# -- no silent NaN --------------------------------------------------------------------------------


def test_products_beyond_the_float_range_give_the_right_probability():
    big = Factor(["A"], [2], [1e300, 3e300])
    also = Factor(["A", "B"], [2, 2], [[1e300, 1e300], [1e300, 2e300]])
    with pytest.raises(ValueError, match="overflows the float range"):
        big * also
    P = GibbsDistribution([big, also])
    # P(a, b) is proportional to big(a) also(a, b): weights 1, 1, 3, 6 (times 1e600)
    want = np.array([[1.0, 1.0], [3.0, 6.0]]) / 11.0
    assert P.joint().values == pytest.approx(want, rel=1e-12)
    assert P.probability({"A": 1, "B": 1}) == pytest.approx(6 / 11, rel=1e-12)
    assert P.marginal(["A"]).values == pytest.approx([2 / 11, 9 / 11], rel=1e-12)
    assert P.log_partition_function() == pytest.approx(math.log(11) + 600 * math.log(10))
    assert math.isinf(P.partition_function())  # Z itself is beyond the float range


def test_an_all_zero_model_has_no_probability():
    P = GibbsDistribution([Factor(["A", "B"], [2, 2], np.zeros((2, 2)), allow_zero=True)])
    with pytest.raises(ValueError, match="probability zero"):
        P.probability({"A": 0, "B": 1})
    with pytest.raises(ValueError, match="probability zero"):
        P.joint()
    with pytest.raises(ValueError, match="probability zero"):
        P.marginal("A")
    assert P.log_partition_function() == -math.inf


# -- imports run downwards ------------------------------------------------------------------------


def _module_name(path: Path, root: Path) -> str:
    return ".".join(path.relative_to(root.parent).with_suffix("").parts).removesuffix(".__init__")


def _pgm_imports(path: Path) -> tuple[set[str], list[str]]:
    """(pgm modules imported at the top of a file, pgm imports made inside functions)."""
    tree = ast.parse(path.read_text())
    top = {
        node.module
        for node in tree.body
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pgm")
    }
    local = [
        node.module
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom)
        and node.module
        and node.module.startswith("pgm")
        and node not in tree.body
    ]
    return top, local


def test_pgm_imports_are_at_the_top_and_form_no_circle():
    """The circle gibbs -> inference.elimination -> inference.common -> gibbs is gone, and no
    import hides one inside a function."""
    root = Path(pgm.__file__).parent
    graph = {}
    for path in sorted(root.rglob("*.py")):
        top, local = _pgm_imports(path)
        name = _module_name(path, root)
        assert not local, f"{name} imports {local} inside a function"
        graph[name] = {m for m in top if m not in ("pgm", "pgm.inference")}
    state: dict[str, str] = {}

    def visit(module: str, stack: list[str]) -> None:
        state[module] = "open"
        for other in graph.get(module, ()):
            assert state.get(other) != "open", f"import circle: {' -> '.join([*stack, other])}"
            if other not in state:
                visit(other, [*stack, other])
        state[module] = "done"

    for module in graph:
        if module not in state:
            visit(module, [module])
