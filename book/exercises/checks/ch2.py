"""Checks of the Chapter 2 exercises (2.1 a 3-clique factor, 2.2 damped BP, 2.3 a site's conditional).

The oracles: the joint table of ``pgm.GibbsDistribution`` and its Markov network,
``pgm.pairwise_independencies(...).holds_in`` and ``pgm.markov_properties`` (exact, on the joint),
``pgm.all_marginals`` (exact marginals), ``pgm.belief_propagation`` (the project's loopy BP with
damping) and ``GibbsDistribution.conditional`` (exact, by elimination over every other variable).
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

import pgm
from book.exercises._checking import Wrong, as_array, call, expect_array, fmt
from pgm import Factor, GibbsDistribution, UndirectedGraph
from pgm.examples import FIGURE_2_3

# ------------------------------------------------------------------------------ 2.1 three-clique

LADDER = ["A", "B", "C", "D", "E", "F"]  # A - B - C over D - E - F, rungs A-D, B-E, C-F
LADDER_EDGES = [("A", "B"), ("B", "C"), ("D", "E"), ("E", "F"), ("A", "D"), ("B", "E"), ("C", "F")]
CLIQUE_SCOPE = ("A", "C", "E")


def ladder_model(seed: int = 0) -> GibbsDistribution:
    """A pairwise Gibbs distribution on the 2 x 3 ladder, random positive factors (one per edge)."""
    rng = np.random.default_rng(seed)
    return GibbsDistribution(
        Factor(list(e), [2, 2], rng.uniform(0.5, 3.0, size=(2, 2))) for e in LADDER_EDGES
    )


def figure_2_3_table() -> np.ndarray:
    """Figure 2.3's phi(A, B, C) as a [2, 2, 2] array (used here over any three variables)."""
    table = np.zeros((2, 2, 2))
    for a, b, c, value in FIGURE_2_3:
        table[a, b, c] = value
    return table


def _edge_set(graph: UndirectedGraph) -> set[frozenset]:
    return {frozenset(e) for e in graph.edges}


def _pair(p: frozenset) -> str:
    return " - ".join(sorted(map(str, p)))


def three_clique(module: ModuleType) -> str:
    P = ladder_model()
    table = figure_2_3_table()
    Q = call(module, "add_clique_factor", P, CLIQUE_SCOPE, table)
    if not isinstance(Q, GibbsDistribution):
        raise Wrong(
            f"add_clique_factor should return a pgm.GibbsDistribution; got {type(Q).__name__}",
            hint="pgm.GibbsDistribution([*P.factors, pgm.Factor(scope, [2, 2, 2], table)])",
        )
    ref = GibbsDistribution([*P.factors, Factor(list(CLIQUE_SCOPE), [2, 2, 2], table)])
    joint, got = ref.joint(), Q.joint()
    if set(got.variables) != set(joint.variables):
        raise Wrong("the variables of add_clique_factor(...)", sorted(joint.variables),
                    sorted(got.variables))  # fmt: skip
    got_values = got.aligned(joint.variables)
    expect_array(
        "the joint P(a, b, c, d, e, f) of add_clique_factor(P, ('A', 'C', 'E'), table)",
        joint.values, got_values, labels=lambda i: ", ".join(f"{v}={x}" for v, x in zip(
            joint.variables, i, strict=True)),
        hint="keep every factor of P and add one more, over the scope in the order given",
    )  # fmt: skip

    graph = UndirectedGraph(LADDER, LADDER_EDGES)
    new_graph = call(module, "markov_graph_after", graph, CLIQUE_SCOPE)
    if not isinstance(new_graph, UndirectedGraph):
        raise Wrong(
            f"markov_graph_after should return a pgm.UndirectedGraph; got {type(new_graph).__name__}"
        )
    want, have = _edge_set(ref.markov_network()), _edge_set(new_graph)
    if want != have:
        missing, extra = sorted(want - have, key=_pair), sorted(have - want, key=_pair)
        what = (
            f"edge {_pair(missing[0])} is missing"
            if missing
            else f"edge {_pair(extra[0])} is extra"
        )
        raise Wrong(
            f"markov_graph_after(ladder, {CLIQUE_SCOPE}): {what}",
            hint="a factor makes its scope a clique of the Markov network (Theorem 2.1): the "
            "new graph is the old one plus an edge between every two variables of the scope",
        )
    report = pgm.markov_properties(ref, new_graph)
    if not report.holds:
        raise Wrong("the new distribution should be Markov on markov_graph_after(...)",
                    hint=str(report.failures()[0]))  # fmt: skip

    expected = {
        frozenset((ind.event1[0], ind.event2[0]))
        for ind in pgm.pairwise_independencies(graph)
        if ind.holds_in(ref)
    }
    pairs = call(module, "surviving_pairwise", graph, CLIQUE_SCOPE)
    try:
        got_pairs = {frozenset(p) for p in pairs}
    except TypeError:
        raise Wrong(
            "surviving_pairwise should return pairs of variables, e.g. [('B', 'D')]"
        ) from None
    if got_pairs != expected:
        lost = sorted(got_pairs - expected, key=_pair)
        kept = sorted(expected - got_pairs, key=_pair)
        p = lost[0] if lost else kept[0]
        i, j = sorted(p)
        rest = ", ".join(v for v in LADDER if v not in p)
        raise Wrong(
            f"surviving_pairwise: ({i} ⟂ {j} | {rest}) in the new distribution",
            expected="holds" if p in expected else "fails",
            got="holds" if p in got_pairs else "fails (left out)",
            hint="predict from the graphs alone: a pairwise independence of the ladder survives "
            "exactly when its two variables are still non-adjacent after the new factor",
        )  # fmt: skip
    old = pgm.markov_properties(ref, graph)
    return (
        f"adding phi{CLIQUE_SCOPE} turns the ladder's {len(pgm.pairwise_independencies(graph))} "
        f"pairwise independencies into {len(expected)}: the distribution is no longer Markov on "
        f"the ladder (pairwise {old.pairwise}, local {old.local}, global {old.global_markov}; "
        f"worst: {old.failures()[0]}) but is on the ladder plus the triangle A - C - E."
    )


# ------------------------------------------------------------------------------ 2.2 damped BP

FRUSTRATED = {"rows": 3, "cols": 3, "coupling": 1.0, "field": 0.3, "seed": 2}
DAMPING = 0.5
BP_ITERS = 1000


def pairwise_model(
    log_unary: np.ndarray, edges: np.ndarray, log_pair: np.ndarray
) -> GibbsDistribution:
    """The Gibbs distribution prod_i exp(log_unary[i]) prod_e exp(log_pair[e]) over x_0..x_{n-1}."""
    factors = [Factor([i], [2], np.exp(u)) for i, u in enumerate(log_unary)]
    factors += [
        Factor([int(i), int(j)], [2, 2], np.exp(p))
        for (i, j), p in zip(edges, log_pair, strict=True)
    ]
    return GibbsDistribution(factors)


def frustrated_grid(
    rows: int, cols: int, coupling: float, field: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An Ising grid with couplings of random sign (a spin glass: frustrated loops) and a field.

    Returns (log_unary [n, 2], edges [E, 2], log_pair [E, 2, 2]), sites numbered r * cols + c;
    log_pair[e] = J_e s_i s_j with s = 2x - 1 and J_e = +-coupling, log_unary[i] = h_i s_i.
    """
    rng = np.random.default_rng(seed)
    s = np.array([-1.0, 1.0])
    log_unary, edges, log_pair = [], [], []
    for r in range(rows):
        for c in range(cols):
            log_unary.append(field * rng.normal() * s)
            for r2, c2 in ((r, c + 1), (r + 1, c)):
                if r2 < rows and c2 < cols:
                    edges.append((r * cols + c, r2 * cols + c2))
                    log_pair.append(coupling * rng.choice([-1.0, 1.0]) * np.outer(s, s))
    return np.array(log_unary), np.array(edges), np.array(log_pair)


def random_chain(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A chain x_0 - x_1 - ... (a tree), random log-potentials."""
    rng = np.random.default_rng(seed)
    edges = np.array([(i, i + 1) for i in range(n - 1)])
    return rng.normal(size=(n, 2)), edges, 1.5 * rng.normal(size=(n - 1, 2, 2))


def _run_bp(module: ModuleType, model, damping: float, what: str):
    out = call(module, "loopy_bp", *model, damping=damping, max_iters=BP_ITERS, tol=1e-10)
    try:
        beliefs, converged, iterations = out
    except (TypeError, ValueError):
        raise Wrong(f"loopy_bp should return (beliefs, converged, iterations) for {what}") from None
    return as_array(f"beliefs of {what}", beliefs, (len(model[0]), 2)), bool(converged), iterations


def damped_bp(module: ModuleType) -> str:
    chain = random_chain(5, seed=7)
    exact = pgm.all_marginals(pairwise_model(*chain))
    beliefs, converged, _ = _run_bp(module, chain, 0.0, "a 5-variable chain")
    if not converged:
        raise Wrong("loopy_bp on a 5-variable chain (a tree) with damping 0: converged",
                    expected=True, got=False,
                    hint="on a tree BP reaches its fixed point in a few sweeps")  # fmt: skip
    expect_array(
        "loopy_bp on a 5-variable chain (a tree): P(x_i = 1)",
        [exact[i].values[1] for i in range(5)], beliefs[:, 1], labels=[f"x_{i}" for i in range(5)],
        atol=1e-8,
        hint="m_{i->j}(x_j) = sum_{x_i} exp(log_unary_i(x_i) + log_pair(x_i, x_j)) prod over "
        "the other neighbours k of m_{k->i}(x_i): leave out the message from j itself",
    )  # fmt: skip

    grid = frustrated_grid(**FRUSTRATED)
    P = pairwise_model(*grid)
    n = len(grid[0])
    plain = pgm.belief_propagation(P, max_iters=BP_ITERS)
    damped = pgm.belief_propagation(P, max_iters=BP_ITERS, damping=DAMPING)
    _, plain_converged, _ = _run_bp(module, grid, 0.0, "the frustrated grid")
    beliefs, converged, iterations = _run_bp(module, grid, DAMPING, "the frustrated grid")
    if not converged:
        raise Wrong(
            f"loopy_bp on the frustrated 3 x 3 grid with damping {DAMPING}: converged",
            expected=damped.converged, got=False,
            detail=f"pgm.belief_propagation converges in {damped.iterations} iterations",
            hint="damping mixes in probability space: m <- (1 - d) m_new + d m_old, with "
            "normalised messages, then back to logs",
        )  # fmt: skip
    expect_array(
        f"loopy_bp on the frustrated grid, damping {DAMPING}: P(x_i = 1)",
        [damped.marginal(i).values[1] for i in range(n)], beliefs[:, 1],
        labels=[f"site {i}" for i in range(n)], atol=1e-6,
        hint="the damped fixed point should be pgm.belief_propagation's",
    )  # fmt: skip
    exact = pgm.all_marginals(P)
    err = max(abs(float(exact[i].values[1]) - float(beliefs[i, 1])) for i in range(n))
    return (
        f"on the frustrated grid plain BP {'converges' if plain_converged else 'does not converge'}"
        f" in {BP_ITERS} sweeps (pgm agrees: converged={plain.converged}, last change "
        f"{fmt(plain.max_residual)}); with damping {DAMPING} yours converges in {iterations} "
        f"(pgm: {damped.iterations}). The damped fixed point is still approximate: its marginals "
        f"are off the exact ones (pgm.all_marginals) by up to {fmt(err)}."
    )


# ------------------------------------------------------------------------------ 2.3 blanket


def _blanket_models() -> list[tuple[str, GibbsDistribution]]:
    rng = np.random.default_rng(8)
    three_way = GibbsDistribution(
        [
            Factor(["A", "B", "C"], [2, 3, 2], rng.uniform(0.2, 2.0, (2, 3, 2))),
            Factor(["C", "D"], [2, 2], rng.uniform(0.2, 2.0, (2, 2))),
            Factor(["D", "E"], [2, 3], rng.uniform(0.2, 2.0, (2, 3))),
            Factor(["B"], [3], rng.uniform(0.2, 2.0, 3)),
        ]
    )
    field = 0.5 * rng.normal(size=(3, 3))
    return [
        ("Example 2.1", pgm.mutually_assured_destruction()),
        ("a model with a 3-variable factor", three_way),
        ("a 3 x 3 Ising grid", pgm.ising_grid(3, 3, coupling=0.8, field=field)),
    ]


def markov_blanket(module: ModuleType) -> str:
    rng = np.random.default_rng(9)
    for name, P in _blanket_models():
        card = P.cardinalities()
        for _ in range(6):
            x = {v: int(rng.integers(card[v])) for v in P.variables}
            site = P.variables[int(rng.integers(len(P.variables)))]
            rest = {v: x[v] for v in P.variables if v != site}
            want = P.conditional(site, rest).values
            got = call(module, "site_conditional", P, site, dict(x))
            expect_array(
                f"site_conditional for {name}, site {site!r}, others at {rest}", want, got,
                labels=lambda i, s=site: f"{s!r}={i[0]}",
                hint="multiply only the factors whose scope contains the site, reduced to the "
                "others' values (Factor.reduce), then normalise: the rest cancel (Def. 2.5)",
            )  # fmt: skip
    grid = pgm.ising_grid(3, 3, coupling=0.8)
    used = sum((1, 1) in f.variables for f in grid.factors)
    return (
        "your conditionals match P.conditional, which eliminates every other variable. In the "
        f"3 x 3 Ising grid the centre's needs {used} of the {len(grid.factors)} factors (those "
        f"touching it; its neighbours {sorted(grid.markov_network().neighbours((1, 1)))}): this "
        "is the step every Gibbs sampler takes (pgm.gibbs_sampling)."
    )
