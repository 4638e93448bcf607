"""Benchmark: pgm's exact inference and Gibbs sampling against pgmpy, in one run (``make bench``).

1. Variable elimination, all 64 single-variable marginals of an 8 x 8 Ising grid: pgmpy's
   ``VariableElimination.query`` once per variable, against ours once per variable (the same
   algorithm) and against ``all_marginals`` (elimination forwards and backwards on its clique tree);
   the same on a 6 x 6 grid of three-variable factors (two triangles per cell, issue 13).
1b. Junction trees: pgmpy's ``BeliefPropagation`` (build, ``calibrate``, each marginal from a clique
   belief) against ``pgm.JunctionTree`` (triangulate, build, calibrate, every marginal), on both
   models. (pgmpy's ``BeliefPropagation.query`` of all variables at once, ``joint=False``, hands
   them to one variable elimination over the joint, 32 GiB on the 8 x 8 grid: not timed.)
2. Gibbs sampling on the largest grid pgmpy samples within a minute (its ``GibbsSampling`` builds a
   transition kernel from the full joint, so it grows as 2^(sites)): wall time to draw the same
   number of samples, ours through the generic sampler and through the checkerboard sweep.
3. Site updates per second of the checkerboard sampler on a 512 x 512 grid.

Every comparison checks that the results agree (exact marginals to 1e-9; sampled marginals to within
a statistical tolerance of the exact ones) before printing a ratio. Run:

    make bench            # or: .venv/bin/python tests/bench/bench_pgm.py
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

import pgm
from pgm.inference.gibbs_sampling import checkerboard_sweep

PGMPY_TIME_LIMIT = 60.0  # seconds, per grid size
PGMPY_MEMORY_LIMIT = 8 << 30  # bytes of address space for the pgmpy child process


def _name(v: tuple[int, int]) -> str:
    return f"x{v[0]}_{v[1]}"


def to_pgmpy(model: pgm.GibbsDistribution):
    """The same model as a pgmpy DiscreteMarkovNetwork (same factors, same table layout)."""
    from pgmpy.factors.discrete import DiscreteFactor
    from pgmpy.models import DiscreteMarkovNetwork

    net = DiscreteMarkovNetwork()
    net.add_nodes_from([_name(v) for v in model.variables])
    factors = []
    for f in model.factors:
        names = [_name(v) for v in f.variables]
        net.add_edges_from((a, b) for i, a in enumerate(names) for b in names[i + 1 :])
        factors.append(
            DiscreteFactor([_name(v) for v in f.variables], list(f.cardinality), f.values.copy())
        )
    net.add_factors(*factors)
    return net


def best_of(fn, repeats: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def triangle_grid(n: int, seed: int = 0) -> pgm.GibbsDistribution:
    """An n x n grid of binary sites with a random three-variable factor on each of the two
    triangles of every cell, (r, c) (r, c+1) (r+1, c) and (r+1, c+1) (r, c+1) (r+1, c), and a
    random unary factor on every site: a model whose factors are not all pairwise."""
    rng = np.random.default_rng(seed)
    factors = [
        pgm.Factor([(r, c)], [2], rng.uniform(0.5, 2.0, 2)) for r in range(n) for c in range(n)
    ]
    for r in range(n - 1):
        for c in range(n - 1):
            for tri in (
                [(r, c), (r, c + 1), (r + 1, c)],
                [(r + 1, c + 1), (r, c + 1), (r + 1, c)],
            ):
                factors.append(pgm.Factor(tri, [2, 2, 2], rng.uniform(0.5, 2.0, (2, 2, 2))))
    return pgm.GibbsDistribution(factors)


def bench_elimination() -> dict[str, float]:
    ising = _bench_elimination(pgm.ising_grid(8, 8, coupling=0.4, field=0.1), "8x8 Ising grid")
    _bench_elimination(triangle_grid(6), "6x6 grid of three-variable factors")
    return ising


def bench_junction_tree() -> None:
    _bench_junction_tree(pgm.ising_grid(8, 8, coupling=0.4, field=0.1), "8x8 Ising grid")
    _bench_junction_tree(triangle_grid(6), "6x6 grid of three-variable factors")


def _bench_junction_tree(model: pgm.GibbsDistribution, label: str) -> None:
    from pgmpy.inference import BeliefPropagation

    net = to_pgmpy(model)
    names = [_name(v) for v in model.variables]

    def pgmpy_calibrate():
        bp = BeliefPropagation(net)
        bp.calibrate()
        beliefs = bp.get_clique_beliefs()
        out = {}
        for v in names:  # each variable's marginal from one clique that holds it
            clique = next(c for c in beliefs if v in c)
            f = beliefs[clique].marginalize([u for u in clique if u != v], inplace=False)
            out[v] = f.values / f.values.sum()
        return out

    t_cal, ref = best_of(pgmpy_calibrate, 2)
    t_ours, ours = best_of(lambda: pgm.JunctionTree(model).marginals())
    t_all, both = best_of(lambda: pgm.all_marginals(model))
    err = max(
        max(
            np.abs(ours[v].values - ref[_name(v)]).max(),
            np.abs(both[v].values - ref[_name(v)]).max(),
        )
        for v in model.variables
    )
    assert err < 1e-9, f"junction-tree marginals disagree with pgmpy by {err}"
    jt = pgm.JunctionTree(model)
    n = len(model.variables)
    print(
        f"{label}, junction tree: {len(jt.cliques)} cliques of up to "
        f"{max(map(len, jt.cliques))} variables; all {n} marginals (results agree to {err:.1e})"
    )
    print(f"  pgmpy BeliefPropagation calibrate        {t_cal * 1e3:9.1f} ms")
    print(
        f"  pgm.JunctionTree (build + calibrate)     {t_ours * 1e3:9.1f} ms   "
        f"{t_cal / t_ours:6.1f}x pgmpy"
    )
    print(
        f"  pgm.all_marginals (elimination tree)     {t_all * 1e3:9.1f} ms   "
        f"{t_cal / t_all:6.1f}x pgmpy"
    )


def _bench_elimination(model: pgm.GibbsDistribution, label: str) -> dict[str, float]:
    """Every single-variable marginal, pgmpy's way and ours; returns the times (seconds)."""
    from pgmpy.inference import VariableElimination

    ve = VariableElimination(to_pgmpy(model))

    def pgmpy_all():
        out = {}
        for v in model.variables:
            q = ve.query([_name(v)], show_progress=False)
            out[v] = q.values / q.values.sum()
        return out

    def queries(fresh: bool):
        """Every single-variable query through pgm.variable_elimination (on a list of factors) and
        through GibbsDistribution.marginal; ``fresh``: on a new copy of the model, so that the
        first query finds its order and every query plans its steps (cold caches)."""
        m = _copy(model) if fresh else model
        factors = list(m.factors)
        t = time.perf_counter()
        by_list = {v: pgm.variable_elimination(factors, [v]) for v in m.variables}
        t_list = time.perf_counter() - t
        t = time.perf_counter()
        by_model = {v: m.marginal([v]) for v in m.variables}
        t_model = time.perf_counter() - t
        return (t_list, t_model), (by_list, by_model)

    t_pgmpy, ref = best_of(pgmpy_all, 2)
    (cold_list, cold_model), _ = queries(fresh=True)
    warm = [queries(fresh=False) for _ in range(3)]
    t_ours = min(w[0][0] for w in warm)
    t_model = min(w[0][1] for w in warm)
    ours, by_model = warm[-1][1]
    t_all, both = best_of(lambda: pgm.all_marginals(model.factors))
    t_batch, batch = best_of(lambda: model.marginals())
    err = max(
        max(np.abs(r[v].values - ref[v]).max() for r in (ours, by_model, both, batch))
        for v in model.variables
    )
    assert err < 1e-9, f"marginals disagree with pgmpy by {err}"
    n = len(model.variables)
    print(f"{label}, all {n} single-variable marginals (results agree to {err:.1e})")
    print(f"  pgmpy VariableElimination, {n} queries   {t_pgmpy * 1e3:9.1f} ms")
    print(
        f"  pgm.variable_elimination, {n} queries    {t_ours * 1e3:9.1f} ms   "
        f"{t_pgmpy / t_ours:6.1f}x pgmpy   (cached order and plans; "
        f"{cold_list * 1e3:.1f} ms = {t_pgmpy / cold_list:.1f}x on a new model)"
    )
    print(
        f"  GibbsDistribution.marginal, {n} queries  {t_model * 1e3:9.1f} ms   "
        f"{t_pgmpy / t_model:6.1f}x pgmpy   (cached order and plans; "
        f"{cold_model * 1e3:.1f} ms = {t_pgmpy / cold_model:.1f}x on a new model)"
    )
    print(
        f"  pgm.all_marginals (one two-pass run)    {t_all * 1e3:9.1f} ms   {t_pgmpy / t_all:6.1f}x pgmpy"
    )
    print(
        f"  GibbsDistribution.marginals (batch)     {t_batch * 1e3:9.1f} ms   "
        f"{t_pgmpy / t_batch:6.1f}x pgmpy"
    )
    return {
        "pgmpy": t_pgmpy,
        "list": t_ours,
        "list_cold": cold_list,
        "model": t_model,
        "model_cold": cold_model,
        "batch": t_batch,
    }


def _copy(model: pgm.GibbsDistribution) -> pgm.GibbsDistribution:
    """The same model with new Factor objects (so no cache of the original applies)."""
    if isinstance(model, pgm.GridMRF):
        return pgm.GridMRF(model.unary, model.horizontal, model.vertical)
    return pgm.GibbsDistribution(
        [pgm.Factor(f.variables, f.cardinality, f.values) for f in model.factors]
    )


#: Issue 12's rows: (measure, key of our time, aim as a ratio to pgmpy).
ISSUE_12 = [
    ("8x8 Ising, 64 single-variable queries, `pgm.variable_elimination`", "list", 10.0),
    ("same through `GibbsDistribution.marginal` (order cached)", "model", 20.0),
]
ISSUE_12_JSON = "runs/bench/pgm_issue12.json"


def issue_12_table(times: dict[str, float]) -> list[dict]:
    """Print issue 12's rows (measured above, in this process) and write them to ISSUE_12_JSON."""
    rows = []
    print("| measure | ours | pgmpy | ratio | aim | met? |")
    print("|---|---|---|---|---|---|")
    for measure, key, aim in ISSUE_12:
        ours, ref = times[key], times["pgmpy"]
        ratio = ref / ours
        print(
            f"| {measure} | {ours * 1e3:.1f} ms | {ref * 1e3:.1f} ms | {ratio:.1f}x | "
            f">= {aim:g}x | {'yes' if ratio >= aim else 'NO'} |"
        )
        rows.append(
            {
                "measure": measure,
                "ours_ms": round(ours * 1e3, 3),
                "reference_ms": round(ref * 1e3, 3),
                "ratio": round(ratio, 2),
                "aim": aim,
                # the same 64 queries on a new copy of the model (order found, steps planned)
                "ours_cold_ms": round(times[key + "_cold"] * 1e3, 3),
                "ratio_cold": round(ref / times[key + "_cold"], 2),
            }
        )
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.path.join(root, ISSUE_12_JSON)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(rows, f, indent=1)
    print(f"(written to {ISSUE_12_JSON}; cold = the same queries on a new copy of the model)")
    return rows


def profile_issue_12(top: int = 12) -> None:
    """Where the time of issue 12's two rows goes: cProfile's top functions, warm caches."""
    import cProfile
    import pstats

    model = pgm.ising_grid(8, 8, coupling=0.4, field=0.1)
    factors = list(model.factors)
    for label, fn in (
        (
            "pgm.variable_elimination",
            lambda: [pgm.variable_elimination(factors, [v]) for v in model.variables],
        ),
        ("GibbsDistribution.marginal", lambda: [model.marginal([v]) for v in model.variables]),
    ):
        fn()  # fill the caches
        prof = cProfile.Profile()
        prof.enable()
        fn()
        prof.disable()
        print(f"-- profile: 64 queries through {label} (warm), top {top} by own time")
        pstats.Stats(prof).sort_stats("tottime").print_stats(top)


_PGMPY_CHILD = r"""
import json, resource, sys, time, warnings
warnings.filterwarnings("ignore")
resource.setrlimit(resource.RLIMIT_AS, ({mem}, {mem}))
sys.path.insert(0, {root!r})
import numpy as np
import pgm
from tests.bench.bench_pgm import to_pgmpy, _name
from pgmpy.sampling import GibbsSampling
model = pgm.ising_grid({n}, {n}, coupling=0.3, field=0.2)
t = time.perf_counter()
sampler = GibbsSampling(to_pgmpy(model))
setup = time.perf_counter() - t
t = time.perf_counter()
samples = sampler.sample(size={size}, seed=0)
draw = time.perf_counter() - t
means = {{_name(v): float(samples[_name(v)].to_numpy().mean()) for v in model.variables}}
print(json.dumps({{"setup": setup, "draw": draw, "means": means}}))
"""


def run_pgmpy_gibbs(n: int, size: int) -> dict | None:
    """pgmpy's Gibbs sampler on an n x n grid in a child process; None if over time or memory."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    code = _PGMPY_CHILD.format(mem=PGMPY_MEMORY_LIMIT, root=root, n=n, size=size)
    try:
        done = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=PGMPY_TIME_LIMIT,
            cwd=root,
        )
    except subprocess.TimeoutExpired:
        return None
    if done.returncode != 0:
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_sampling() -> None:
    size = 2000
    largest, result = None, None
    for n in range(2, 8):
        t = time.perf_counter()
        r = run_pgmpy_gibbs(n, size)
        wall = time.perf_counter() - t
        if r is None:
            print(
                f"  pgmpy GibbsSampling on {n}x{n}: gave up (over {PGMPY_TIME_LIMIT:.0f} s or out of memory)"
            )
            break
        print(
            f"  pgmpy GibbsSampling on {n}x{n}: {r['setup']:.2f} s to build its kernel, {r['draw']:.2f} s to draw {size} ({wall:.1f} s wall)"
        )
        largest, result = n, r
    if largest is None:
        print("  pgmpy could not sample any grid; nothing to compare")
        return
    n = largest
    model = pgm.ising_grid(n, n, coupling=0.3, field=0.2)
    exact = pgm.all_marginals(model.factors)
    p_exact = np.array([exact[v].values[1] for v in model.variables])
    t_generic, generic = best_of(
        lambda: pgm.gibbs_sampling(model.factors, size, burn_in=0, seed=0), 3
    )
    state = np.zeros((1, n, n), dtype=np.int64)

    def checkerboard():
        rng = np.random.default_rng(0)
        out = np.empty((size, n, n), dtype=np.int64)
        checkerboard_sweep(model, state, rng, size, callback=lambda k, s: out.__setitem__(k, s[0]))
        return out

    t_grid, grid = best_of(checkerboard, 3)
    burn = 50

    def parallel_chains():  # the same number of samples, as the end states of independent chains
        rng = np.random.default_rng(1)
        chains = rng.integers(0, 2, size=(size, n, n))
        return checkerboard_sweep(model, chains, rng, burn)

    t_par, par = best_of(parallel_chains, 3)
    p_pgmpy = np.array([result["means"][_name(v)] for v in model.variables])
    p_generic = generic.samples[0].mean(axis=0)
    p_grid = grid.reshape(size, -1).mean(axis=0)
    p_par = par.reshape(size, -1).mean(axis=0)
    tol = 0.1  # ~ 4 standard errors of a mean of 2000 correlated binary samples
    for label, p in (
        ("pgmpy", p_pgmpy),
        ("generic", p_generic),
        ("checkerboard", p_grid),
        ("parallel chains", p_par),
    ):
        err = np.abs(p - p_exact).max()
        assert err < tol, f"{label} sampled marginals are off by {err}"
    t_pgmpy = result["setup"] + result["draw"]
    print(f"{n}x{n} Ising grid, {size} Gibbs sweeps (all sampled marginals within {tol} of exact)")
    print(f"  pgmpy GibbsSampling (kernel + draw)     {t_pgmpy * 1e3:10.1f} ms")
    print(f"  pgmpy draw only (kernel excluded)       {result['draw'] * 1e3:10.1f} ms")
    print(
        f"  pgm.gibbs_sampling (generic scan)       {t_generic * 1e3:10.1f} ms   {t_pgmpy / t_generic:8.0f}x pgmpy   ({result['draw'] / t_generic:.0f}x its draw alone)"
    )
    print(
        f"  pgm checkerboard_sweep                  {t_grid * 1e3:10.1f} ms   {t_pgmpy / t_grid:8.0f}x pgmpy   ({result['draw'] / t_grid:.0f}x its draw alone)"
    )
    _parallel_line(t_pgmpy, result["draw"], t_par, size, burn, n * n)


def _parallel_line(
    t_pgmpy: float, draw: float, t_par: float, size: int, burn: int, sites: int
) -> None:
    print(
        f"  pgm checkerboard, {size} chains x {burn} sweeps {t_par * 1e3:8.1f} ms   "
        f"{t_pgmpy / t_par:8.0f}x pgmpy   ({draw / t_par:.0f}x its draw alone; "
        f"{size} independent samples, {burn}x the site updates)"
    )
    pgmpy_rate = size * sites / draw
    ours_rate = size * burn * sites / t_par
    print(
        f"  site updates/s: pgmpy {pgmpy_rate:,.0f}, pgm parallel chains {ours_rate:,.0f} "
        f"({ours_rate / pgmpy_rate:,.0f}x)"
    )


def bench_checkerboard_512() -> None:
    model = pgm.ising_grid(512, 512, coupling=0.4, field=0.0)
    rng = np.random.default_rng(0)
    for chains in (1, 8):
        state = rng.integers(0, 2, size=(chains, 512, 512))
        checkerboard_sweep(model, state, rng, 1)  # warm-up
        sweeps = 20 if chains == 1 else 5
        t, _ = best_of(
            lambda state=state, sweeps=sweeps: checkerboard_sweep(model, state, rng, sweeps), 2
        )
        rate = sweeps * chains * 512 * 512 / t
        print(
            f"512x512 Ising grid, {chains} chain(s): {rate / 1e6:7.1f} M site updates/s ({t / sweeps * 1e3:.1f} ms per sweep)"
        )


def main() -> None:
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    print("== exact inference ==")
    ising = bench_elimination()
    print("\n== issue 12: single-query elimination against pgmpy (8x8 Ising, this process) ==")
    issue_12_table(ising)
    if "--profile" in sys.argv:
        profile_issue_12()
    print("\n== junction trees against pgmpy's BeliefPropagation ==")
    bench_junction_tree()
    print("\n== Gibbs sampling against pgmpy ==")
    bench_sampling()
    print("\n== checkerboard sampler ==")
    bench_checkerboard_512()


if __name__ == "__main__":
    main()
