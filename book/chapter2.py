"""Chapter 2 — Undirected graphical models: every worked example, computed.

Run ``python -m book.chapter2``. Each row prints what the code computes beside what the report
prints, with ✓ for agreement and ERRATUM where the report is wrong. The script then runs Gibbs
sampling on an Ising grid and on the pixel MRF of Figure 2.4 and writes a Rerun recording
(``runs/chapter2.rrd``: the sampled images sweep by sweep, the running estimates of the marginals,
the exact marginals, and the estimation error falling over the sweeps).
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

import pgm
from book.common import Checks, cli_args, runs_dir
from flocking.render import start_recording
from pgm.examples import FIGURE_2_2, FIGURE_2_3
from pgm.inference.gibbs_sampling import checkerboard_sweep

ABC = ("A", "B", "C")


def example_2_1(book: Checks) -> None:
    """Example 2.1: the pairwise factors of Figure 2.2, Z and P(A=1, B=1, C=1)."""
    book.section("Example 2.1 (mutually assured destruction), Figure 2.2")
    P = pgm.mutually_assured_destruction()
    for f in P.factors:
        print("\n".join("    " + line for line in f.table().splitlines()))
    book.compare("Z = sum_abc phi(a,b) phi(a,c) phi(b,c)", P.partition_function(), 406740)
    book.compare(
        "P(A=1, B=1, C=1) = 100*200*20 / Z (report: ~0.9834)",
        P.probability({"A": 1, "B": 1, "C": 1}),
        0.9834,
        digits=4,
    )
    for v in ABC:
        book.show(f"P({v}=1)", float(P.marginal([v]).values[1]))
    book.compare(
        "Markov network of Example 2.1 = the triangle of Figure 2.1",
        P.markov_network() == pgm.UndirectedGraph(ABC, [("A", "B"), ("A", "C"), ("B", "C")]),
        True,
    )
    book.compare(
        "its maximal clique: the 3-clique {A, B, C}", P.markov_network().maximal_cliques(), [ABC]
    )


def _pairwise_product(transposed: tuple[bool, bool, bool], roles: tuple[str, ...]) -> np.ndarray:
    """Figure 2.2's product, with tables read transposed and Figure 2.3's columns relabelled."""
    tables = {}
    for (scope, rows), flip in zip(FIGURE_2_2.items(), transposed, strict=True):
        t = np.zeros((2, 2))
        for x, y, value in rows:
            t[(y, x) if flip else (x, y)] = value
        tables[scope] = t
    out = np.zeros((2, 2, 2))
    for a, b, c in itertools.product(range(2), repeat=3):
        x = dict(zip(roles, (a, b, c), strict=True))
        out[a, b, c] = (
            tables["A", "B"][x["A"], x["B"]]
            * tables["A", "C"][x["A"], x["C"]]
            * tables["B", "C"][x["B"], x["C"]]
        )
    return out


def example_2_2(book: Checks) -> None:
    """Example 2.2: is Figure 2.3 the product of Figure 2.2's factors, as the report says?"""
    book.section("Example 2.2 (the 3-clique factor), Figure 2.3 against Figure 2.2's product")
    P = pgm.mutually_assured_destruction()
    product = pgm.product(P.factors)
    Q = pgm.mad_three_clique()
    for a, b, c, printed in FIGURE_2_3:
        x = {"A": a, "B": b, "C": c}
        book.compare(
            f"phi(A={a}, B={b}, C={c}) = phi(a,b) phi(a,c) phi(b,c)",
            product[x],
            printed,
            note="" if product[x] == printed else "Figure 2.3 is not the product here",
        )
    book.compare(
        "Z of Figure 2.3's table (report: same distribution, Z = 406740)",
        Q.partition_function(),
        406740,
        note="Figure 2.3 sums to 406780, so it is a different distribution",
    )
    book.compare(
        "P(1,1,1) under Figure 2.3 (report: the same ~0.9834)",
        Q.probability({"A": 1, "B": 1, "C": 1}),
        0.9834,
        digits=4,
    )
    printed = Q.factors[0].values
    matches = [
        (flip, roles)
        for flip in itertools.product((False, True), repeat=3)
        for roles in itertools.permutations(ABC)
        if np.array_equal(_pairwise_product(flip, roles), printed)
    ]
    book.show(
        "readings of Figure 2.2 (48: tables transposed, columns relabelled) giving Figure 2.3",
        len(matches),
    )
    print(
        "           -> the rows (1,0,0), (1,0,1), (0,1,1) are wrong in Figure 2.3: they should read\n"
        "              10, 200, 20 (the printed 50, 20, 200 fit no reading of Figure 2.2)."
        if not matches
        else f"           -> Figure 2.3 matches the reading(s) {matches}"
    )


def markov_section(book: Checks) -> None:
    """Definitions 2.4-2.10, Theorem 2.1, Theorem 2.2 on small examples."""
    book.section("Markov random fields: Definitions 2.4-2.10, Theorems 2.1-2.2")
    chain = pgm.GibbsDistribution(
        [
            pgm.Factor(["A", "B"], [2, 2], [[5.0, 1.0], [1.0, 5.0]]),
            pgm.Factor(["B", "C"], [2, 2], [[3.0, 1.0], [1.0, 2.0]]),
            pgm.Factor(["C", "D"], [2, 2], [[1.0, 4.0], [4.0, 1.0]]),
        ]
    )
    g = chain.markov_network()
    book.show("chain A - B - C - D: N_B (Definition 2.4)", sorted(g.neighbours("B")))
    book.compare("sep({A}; {D} | {B}) (Definition 2.8)", g.separates({"A"}, {"D"}, {"B"}), True)
    book.compare(
        "A ⟂ D | B in the Gibbs distribution", pgm.is_independent(chain, "A", "D", ["B"]), True
    )
    book.compare(
        "A ⟂ D unconditionally (no: the path is active)", pgm.is_independent(chain, "A", "D"), False
    )
    report = pgm.markov_properties(chain.joint(), g)
    book.compare(
        "Theorem 2.1: pairwise, local and global properties hold",
        (report.pairwise, report.local, report.global_markov),
        (True, True, True),
    )
    rebuilt = pgm.hammersley_clifford(chain.joint(), g)
    book.compare(
        "Theorem 2.2: Hammersley-Clifford rebuilds the joint from clique factors",
        rebuilt.joint().allclose(chain.joint(), rtol=1e-9),
        True,
    )
    book.show("  its factors' scopes", [f.variables for f in rebuilt.factors])
    rng = np.random.default_rng(2)
    f = pgm.Factor(["A", "C"], [2, 3], rng.uniform(0.5, 2.0, (2, 3)))
    g = pgm.Factor(["B", "C"], [3, 3], rng.uniform(0.5, 2.0, (3, 3)))
    book.compare(
        "Lemma 2.2: P = f(a,c) g(b,c) (random f, g) gives A ⟂ B | C",
        pgm.is_independent((f * g).normalize(), "A", "B", ["C"]),
        True,
    )
    h = pgm.Factor(["B", "U", "C"], [3, 2, 3], rng.uniform(0.5, 2.0, (3, 2, 3)))
    joint = (f * h).normalize()  # A ⟂ (B, U) | C by Lemma 2.2 ...
    book.compare(
        "Lemma 2.1: A ⟂ B,U | C (from f(a,c) h(b,u,c)) implies A ⟂ B | C",
        (
            pgm.is_independent(joint, "A", ["B", "U"], ["C"]),
            pgm.is_independent(joint.marginalize(["U"]), "A", "B", ["C"]),
        ),
        (True, True),
    )
    mad = pgm.mutually_assured_destruction()
    wrong = pgm.markov_properties(mad.joint(), pgm.UndirectedGraph(ABC, [("A", "B"), ("B", "C")]))
    book.compare(
        "Example 2.1 is not Markov w.r.t. the chain A - B - C",
        wrong.holds,
        False,
        note=str(wrong.failures()[0]),
    )
    table = np.zeros((2, 2, 2, 2))
    table[0, 0, 0, 0] = table[1, 1, 1, 1] = 0.5
    equal = pgm.Factor(list("ABCD"), [2, 2, 2, 2], table, allow_zero=True)
    two_edges = pgm.UndirectedGraph(list("ABCD"), [("A", "B"), ("C", "D")])
    r = pgm.markov_properties(equal, two_edges)
    book.compare(
        "P(0000)=P(1111)=1/2 on A-B, C-D is an MRF (Def. 2.5) with the global property",
        r.local and r.global_markov,
        True,
        note=(
            "after Definition 2.5 the report says MRFs 'also exhibit' the pairwise and global "
            "properties; that needs positivity (Def. 2.10), as its later sentence says. Here the "
            "local property holds and the global fails: " + str(r.global_counterexample)
        ),
    )


def notes_on_the_text() -> None:
    """Slips in Chapter 2's text that are not numbers (found while implementing it)."""
    print("\n  Notes on the text of Chapter 2:")
    for note in (
        "Definition 2.3 writes the cliques as C ⊆ V; C is a set of subsets of V (C ⊆ 2^V).",
        "Definition 2.3's Z = sum_x prod_c phi_c(x_c) dx has a stray 'dx' (it belongs to the integral).",
        "The proof of Theorem 2.1 ends 'the global property implies the pairwise, so P is an MRF';",
        "  an MRF is defined by the local property (Def. 2.5). Global implies local too, so it holds.",
        "Theorem 2.1 needs no positivity: Lemma 2.2 holds for factors with zeros (tested).",
    ):
        print(f"    - {note}")


def inference_section(book: Checks) -> None:
    """The inference methods Section 2.4 names, on Example 2.1 and an Ising grid."""
    book.section("Section 2.4: inference methods against exact variable elimination")
    mad = pgm.mutually_assured_destruction()
    exact = pgm.all_marginals(mad.factors)
    samples = pgm.gibbs_sampling(mad, 20000, burn_in=500, seed=0)
    est = samples.marginals()
    bp = pgm.belief_propagation(mad)
    for v in ABC:
        book.show(
            f"P({v}=1): exact / Gibbs sampling / loopy BP",
            f"{exact[v].values[1]:.5f} / {est[v].values[1]:.5f} / {bp.marginal(v).values[1]:.5f}",
        )
    ising = pgm.ising_grid(8, 8, coupling=0.3, field=0.1)
    exact = pgm.all_marginals(ising.factors)
    bp = pgm.belief_propagation(ising)
    mf = pgm.mean_field(ising)
    err_bp = max(abs(bp.marginal(v).values[1] - exact[v].values[1]) for v in ising.variables)
    err_mf = max(abs(mf.marginals[v].values[1] - exact[v].values[1]) for v in ising.variables)
    book.show("8x8 Ising (J=0.3, h=0.1): max |BP - exact| marginal error", float(err_bp))
    book.show("8x8 Ising: max |mean field - exact| marginal error", float(err_mf))
    book.show(
        "8x8 Ising: log Z exact / Bethe (BP) / mean-field ELBO",
        (f"{ising.log_partition_function():.4f} / {bp.log_partition_function:.4f} / {mf.elbo:.4f}"),
    )


def _to_image(p: np.ndarray) -> np.ndarray:
    return np.round(255 * np.asarray(p, dtype=np.float64)).astype(np.uint8)


def record_sampling(path: Path, sweeps: int, seed: int, chains: int = 16) -> dict[str, float]:
    """Gibbs sampling on an Ising grid and the pixel MRF, written to a Rerun recording.

    Returns the final max marginal error of each model (for the printout and the tests).
    """
    import rerun as rr
    import rerun.blueprint as rrb

    clean = pgm.binary_image()
    noisy = pgm.add_noise(clean, flip=0.15, seed=seed)
    models = {
        "ising": pgm.ising_grid(12, 12, coupling=0.35, field=0.05),
        "pixel": pgm.denoising_mrf(noisy, coupling=0.6, flip=0.15),
    }

    def images(name: str) -> list:
        names = ["sample", "estimate", "exact"] + (["clean", "noisy"] if name == "pixel" else [])
        return [rrb.Spatial2DView(origin=f"{name}/{n}", name=f"{name}: {n}") for n in names]

    blueprint = rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                *images("ising"), rrb.TimeSeriesView(origin="ising/error", name="ising: max error")
            ),
            rrb.Horizontal(
                *images("pixel"), rrb.TimeSeriesView(origin="pixel/error", name="pixel: max error")
            ),
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )
    rec = start_recording("gibbs_marl_chapter2", path, blueprint)
    rec.log("pixel/clean", rr.Image(_to_image(clean)), static=True)
    rec.log("pixel/noisy", rr.Image(_to_image(noisy)), static=True)
    rng = np.random.default_rng(seed)
    final = {}
    for name, model in models.items():
        exact = pgm.all_marginals(model.factors)
        p_exact = np.array(
            [[exact[r, c].values[1] for c in range(model.shape[1])] for r in range(model.shape[0])]
        )
        rec.log(f"{name}/exact", rr.Image(_to_image(p_exact)), static=True)
        rec.log(f"{name}/error", rr.SeriesLines(names="max |P_est - P_exact|"), static=True)
        state = rng.integers(0, 2, size=(chains, *model.shape))
        total = np.zeros(model.shape)
        errors = []
        for sweep in range(sweeps):
            checkerboard_sweep(model, state, rng)
            total += state.mean(axis=0)
            estimate = total / (sweep + 1)
            errors.append(float(np.abs(estimate - p_exact).max()))
            rec.set_time("sweep", sequence=sweep)
            rec.log(f"{name}/sample", rr.Image(_to_image(state[0])))
            rec.log(f"{name}/estimate", rr.Image(_to_image(estimate)))
        rec.send_columns(
            f"{name}/error",
            indexes=[rr.TimeColumn("sweep", sequence=np.arange(sweeps))],
            columns=rr.Scalars.columns(scalars=np.array(errors)),
        )
        final[name] = errors[-1]
        final[f"{name}_first"] = errors[0]
        if name == "pixel":
            final["noisy_accuracy"] = float((noisy == clean).mean())
            final["denoised_accuracy"] = float(((estimate > 0.5) == clean).mean())
            final["exact_accuracy"] = float(((p_exact > 0.5) == clean).mean())
    rec.flush()
    rec.disconnect()
    return final


def main(argv: list[str] | None = None) -> Checks:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=None, help="recording path (default runs/chapter2.rrd)"
    )
    parser.add_argument("--sweeps", type=int, default=400, help="Gibbs sweeps per model")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(cli_args(argv))
    book = Checks("Chapter 2")
    example_2_1(book)
    example_2_2(book)
    markov_section(book)
    notes_on_the_text()
    inference_section(book)
    book.section(
        "Gibbs sampling (checkerboard sweeps, 16 chains) on the Ising grid and the pixel MRF"
    )
    out = args.out or runs_dir() / "chapter2.rrd"
    errors = record_sampling(out, args.sweeps, args.seed)
    for name in ("ising", "pixel"):
        book.show(
            f"{name}: max marginal error after 1 sweep -> after {args.sweeps}",
            f"{errors[name + '_first']:.3f} -> {errors[name]:.3f}",
        )
    book.show(
        "pixel MRF: pixels right in noisy / sampled-posterior / exact-posterior image",
        f"{errors['noisy_accuracy']:.3f} / {errors['denoised_accuracy']:.3f} / "
        f"{errors['exact_accuracy']:.3f}",
    )
    print(f"\nRecording written to {out} (open it with: .venv/bin/rerun {out})")
    print()
    book.summary()
    return book


if __name__ == "__main__":
    main()
