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


# -- evidence of probability zero: the same error from all four routines --------------------------


def _impossible_model():
    """A = B is forced by phi(A, B); phi(B) rules out B = 1; so the evidence A = 1 is impossible."""
    same = Factor(["A", "B"], [2, 2], [[1.0, 0.0], [0.0, 1.0]], allow_zero=True)
    not_one = Factor(["B"], [2], [1.0, 0.0], allow_zero=True)
    return [same, not_one, Factor(["B", "C"], [2, 2], [[1.0, 2.0], [3.0, 4.0]])]


ZERO_EVIDENCE = {
    "variable elimination": lambda fs, e: variable_elimination(fs, ["C"], e),
    "all_marginals": lambda fs, e: all_marginals(fs, e),
    "belief propagation": lambda fs, e: belief_propagation(fs, e),
    "mean field": lambda fs, e: mean_field(fs, e),
    "Gibbs sampling": lambda fs, e: gibbs_sampling(fs, 10, evidence=e, seed=0),
}


@pytest.mark.parametrize("name", list(ZERO_EVIDENCE))
def test_evidence_of_probability_zero_is_the_same_error_everywhere(name):
    factors = _impossible_model()
    with pytest.raises(ValueError, match=r"the evidence \{'A': 1\} has probability zero"):
        ZERO_EVIDENCE[name](factors, {"A": 1})
    # possible evidence still gives numbers
    result = ZERO_EVIDENCE[name](factors, {"A": 0})
    assert result is not None


def test_belief_propagation_guard_without_the_exact_check(monkeypatch):
    """Where elimination is skipped (too wide), BP's own guard still refuses: a message that is
    zero at every state can only come from evidence of probability zero."""
    import pgm.inference.belief_propagation as bp_module

    monkeypatch.setattr(bp_module, "check_possible", lambda *args: None)
    with pytest.raises(ValueError, match="has probability zero"):
        belief_propagation(_impossible_model(), {"A": 1})


def test_gibbs_guard_names_a_chain_stuck_in_a_state_of_probability_zero():
    """A = B and A = C, started at B = 0, C = 1: A has no possible value (the model itself is fine)."""
    fs = [
        Factor(["A", "B"], [2, 2], [[1.0, 0.0], [0.0, 1.0]], allow_zero=True),
        Factor(["A", "C"], [2, 2], [[1.0, 0.0], [0.0, 1.0]], allow_zero=True),
    ]
    with pytest.raises(ValueError, match="probability zero; start it from one"):
        gibbs_sampling(fs, 5, burn_in=0, init={"A": 0, "B": 0, "C": 1}, seed=0)
    s = gibbs_sampling(fs, 50, burn_in=0, init={"A": 1, "B": 1, "C": 1}, seed=0, n_chains=4)
    assert (s.samples == 1).all()


def test_zeros_on_a_tree_give_exact_bp_and_finite_mean_field():
    """Issue 13: exact zeros made BP's log Z and marginals NaN (-inf - -inf), mean field's too."""
    f = Factor(["A", "B"], [2, 2], [[2.0, 0.0], [0.0, 2.0]], allow_zero=True)
    bp = belief_propagation([f])
    assert bp.log_partition_function == pytest.approx(math.log(4.0), rel=1e-12)
    assert bp.marginal("A").values == pytest.approx([0.5, 0.5])
    unary = Factor(["B"], [2], [0.0, 3.0], allow_zero=True)
    chain = [f, unary, Factor(["B", "C"], [2, 2], [[1.0, 2.0], [3.0, 1.0]])]
    bp = belief_propagation(chain)
    for v in "ABC":
        assert bp.marginal(v).values == pytest.approx(variable_elimination(chain, [v]).values)
    assert bp.log_partition_function == pytest.approx(log_partition_function(chain), rel=1e-10)
    mf = mean_field([unary, Factor(["B", "C"], [2, 2], [[1.0, 2.0], [3.0, 1.0]])])
    assert mf.marginal("B").values == pytest.approx([0.0, 1.0])
    assert math.isfinite(mf.elbo)


# -- Gibbs sampling's init and seeds --------------------------------------------------------------


@pytest.mark.parametrize("bad", [1.7, 256, -1, 2, True])
def test_gibbs_init_refuses_states_it_would_wrap(bad):
    P = mutually_assured_destruction()
    with pytest.raises(ValueError, match="init"):
        gibbs_sampling(P, 5, init={"A": bad}, seed=0)


def test_gibbs_init_array_out_of_range_is_refused_before_the_cast():
    P = mutually_assured_destruction()
    with pytest.raises(ValueError, match="outside"):
        gibbs_sampling(P, 5, init=np.array([256, 0, 0]), seed=0)


@pytest.mark.parametrize("seed", [1.5, -1, "0"])
def test_seed_must_be_an_integer(seed):
    P = mutually_assured_destruction()
    with pytest.raises(ValueError, match="seed"):
        gibbs_sampling(P, 5, seed=seed)
    with pytest.raises(ValueError, match="seed"):
        mean_field(P, seed=seed)


def test_numpy_scalars_are_accepted_as_options():
    P = mutually_assured_destruction()
    a = belief_propagation(P, tol=np.float32(1e-8), damping=np.float64(0.1), max_iters=np.int64(50))
    assert a.converged
    m = mean_field(P, tol=np.float32(1e-8), max_iters=np.int64(50), seed=np.int64(3))
    assert m.converged
    s = gibbs_sampling(P, np.int64(5), burn_in=np.int64(2), n_chains=np.int64(2), seed=np.int64(0))
    assert s.samples.shape == (2, 5, 3)


@pytest.mark.parametrize("tol", [math.nan, -1.0])
def test_tol_nan_is_refused(tol):
    P = mutually_assured_destruction()
    with pytest.raises(ValueError, match="tol"):
        belief_propagation(P, tol=tol)
    with pytest.raises(ValueError, match="tol"):
        mean_field(P, tol=tol)


# -- belief propagation's damping, pinned (issue 15) ----------------------------------------------


@pytest.mark.parametrize("damping", [0.2, 0.7])
@pytest.mark.parametrize("schedule", ["parallel", "sequential"])
def test_damping_scales_the_first_residual_by_one_minus_d(damping, schedule):
    """From uniform messages, one damped update moves each message (1 - d) of the way to the
    undamped one: m = (1 - d) m_new + d m_old, so the residual is (1 - d) times the undamped."""
    grid = ising_grid(3, 3, coupling=0.4, field=0.3)
    if schedule == "sequential":  # one factor only: later factors see earlier damped messages
        factors = [grid.factors[0]]  # the unary factor of site (0, 0)
    else:
        factors = grid.factors
    plain = belief_propagation(factors, max_iters=1, schedule=schedule)
    damped = belief_propagation(factors, max_iters=1, damping=damping, schedule=schedule)
    assert plain.max_residual > 1e-3
    assert damped.max_residual == pytest.approx((1 - damping) * plain.max_residual, rel=1e-9)
