"""Chapter 2 — Undirected graphical models: every worked example, computed.

Run ``python -m book.chapter2``. Each row prints what the code computes beside what the report
prints, with ✓ for agreement and ERRATUM where the report is wrong. The script then runs Gibbs
sampling on an Ising grid and on the pixel MRF of Figure 2.4 and writes a Rerun recording
(``runs/chapter2.rrd``: the sampled images sweep by sweep, the running estimates of the marginals,
the exact marginals, and the estimation error falling over the sweeps).
"""

# %%
from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

import pgm
from book.common import Checks, cli_args, runs_dir
from flocking.render import Plot, figure_blueprint, log_description, series_colour, start_recording
from pgm.examples import FIGURE_2_2, FIGURE_2_3
from pgm.inference.gibbs_sampling import checkerboard_sweep

ABC = ("A", "B", "C")


# %% [markdown]
# ## Example 2.1 and Figure 2.2: mutually assured destruction


# %%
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


# %% [markdown]
# ## Example 2.2: is Figure 2.3 the product of Figure 2.2's factors?


# %%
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


# %% [markdown]
# ## Markov random fields: Definitions 2.4-2.10, Theorems 2.1-2.2


# %%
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


# %%
def notes_on_the_text() -> None:
    """Slips in Chapter 2's text that are not numbers (found while implementing it)."""
    print("\n  Notes on the text of Chapter 2:")
    for note in (
        "Definition 2.3 writes the cliques as C ⊆ V; C is a set of subsets of V (C ⊆ 2^V).",
        "Definition 2.3's Z = sum_x prod_c phi_c(x_c) dx has a stray 'dx' (it belongs to the integral).",
        "The proof of Theorem 2.1 ends 'the global property implies the pairwise, so P is an MRF';",
        "  an MRF is defined by the local property (Def. 2.5). Global implies local too, so it holds.",
        "Theorem 2.1 needs no positivity: Lemma 2.2 holds for factors with zeros (tested).",
        "Chapter 1 says 'the first chapter of this report' looks at MRFs and Gibbs distributions:",
        "  that is Chapter 2 (Chapter 1 is the introduction).",
    ):
        print(f"    - {note}")


# %% [markdown]
# ## Section 2.4: inference against exact elimination


# %%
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


# %% [markdown]
# ## The recording: Figures 2.1 and 2.4, Gibbs sampling (`runs/chapter2.rrd`)


# %%
def _to_image(p: np.ndarray) -> np.ndarray:
    return np.round(255 * np.asarray(p, dtype=np.float64)).astype(np.uint8)


# Figure 2.4's panel: each image's place (column, row) in a 3 x 2 grid and its title, input first
PIXEL_PANELS = {
    "noisy": ((0, 0), "noisy input (15% of pixels flipped)"),
    "sample": ((1, 0), "Gibbs sample, chain 1 (this sweep)"),
    "estimate": ((2, 0), "running estimate of P(x_i = 1)"),
    "exact": ((0, 1), "exact P(x_i = 1 | noisy) (elimination)"),
    "clean": ((1, 1), "clean image (the truth)"),
}
ISING_PANELS = {
    "sample": ((0, 0), "sample (chain 1)"),
    "estimate": ((1, 0), "running estimate"),
    "exact": ((2, 0), "exact P(x_i = 1)"),
}
GAP = 0.25  # of an image's width, between panels
MODEL_COLOURS = {"ising": series_colour(0), "pixel": series_colour(1)}


def _panel_offsets(panels: dict, shape: tuple[int, int]) -> dict[str, tuple[float, float]]:
    """Top-left corner of each image in a grid of ``shape = (rows, cols)`` pixel images."""
    h, w = shape
    step_x, step_y = w * (1 + GAP), h + max(6.0, 0.5 * h)
    return {name: (col * step_x, row * step_y) for name, ((col, row), _) in panels.items()}


def _log_panel_frames(rec, root: str, panels: dict, shape: tuple[int, int]) -> None:
    """Place each image of a panel grid (a static transform) and title it above its top edge."""
    import rerun as rr

    h, w = shape
    for name, (x, y) in _panel_offsets(panels, shape).items():
        rec.log(f"{root}/{name}", rr.Transform3D(translation=[x, y, 0.0]), static=True)
        rec.log(
            f"{root}/{name}/title",
            rr.Points2D(
                [[w / 2, -max(2.6, 0.22 * h)]],
                radii=0.0,
                colors=(220, 220, 220),
                labels=[panels[name][1]],
                show_labels=True,
            ),
            static=True,
        )


def _log_scale_bar(rec, path: str, x: float, y: float, width: float, height: float) -> None:
    """A grey-scale key: black = 0 to white = 1, the probability every image shows."""
    import rerun as rr

    ramp = np.tile(np.linspace(0, 255, 64).astype(np.uint8), (4, 1))
    rec.log(
        path,
        rr.Transform3D(translation=[x, y, 0.0], scale=[width / 64, height / 4, 1.0]),
        rr.Image(ramp),
        static=True,
    )
    rec.log(
        f"{path}_ticks",
        rr.Points2D(
            [[x + f * width, y + height + 0.3] for f in (0.0, 0.5, 1.0)]
            + [[x + width / 2, y - 2.6]],
            radii=0.0,
            colors=(220, 220, 220),
            labels=["0", "0.5", "1", "grey level = P(x_i = 1) (samples: 0 or 1)"],
            show_labels=True,
        ),
        static=True,
    )


def _log_graph(rec, path: str) -> None:
    """Figure 2.1: the Markov network of Example 2.1, the triangle A - B - C (edges: at war)."""
    import rerun as rr

    graph = pgm.mutually_assured_destruction().markov_network()
    where = {"A": (0.0, -0.9), "B": (-1.0, 0.8), "C": (1.0, 0.8)}
    nodes = sorted(graph.vertices)
    rec.log(
        f"{path}/edges",
        rr.LineStrips2D(
            [[where[a], where[b]] for a, b in graph.edges],
            colors=(200, 200, 200),
            radii=rr.Radius.ui_points(2.0),
        ),
        static=True,
    )
    rec.log(
        f"{path}/wars",
        rr.Points2D(
            [np.add(where[a], where[b]) / 2 - [0.0, 0.08] for a, b in graph.edges],
            radii=0.0,
            colors=(170, 170, 170),
            labels=["at war"] * len(graph.edges),
            show_labels=True,
        ),
        static=True,
    )
    rec.log(
        f"{path}/nodes",
        rr.Points2D([where[v] for v in nodes], radii=0.22, colors=series_colour(4)),
        static=True,
    )
    rec.log(
        f"{path}/names",
        rr.Points2D(
            [(x, y + 0.26) for x, y in (where[v] for v in nodes)],
            radii=0.0,
            colors=(230, 230, 230),
            labels=[f"country {v}" for v in nodes],
            show_labels=True,
        ),
        static=True,
    )


DESCRIPTION = """# Chapter 2: Gibbs sampling on two Markov random fields

**Figure 2.1** (top left): the Markov network of Example 2.1, the triangle A - B - C; an edge means
the two countries are at war (pgm's `markov_network()` of the factors of Figure 2.2).

**Figure 2.4** (bottom): the report's pixel MRF, here a 40 x 12 binary image denoised by Gibbs
sampling. Read it in order: the **noisy input**, a **sample** of the chain at this sweep, the
**running estimate** of each pixel's marginal, the **exact** posterior marginals and the
**clean** image. Grey level = P(x_i = 1) (scale bar).

Top middle: the same on a 12 x 12 Ising grid. Top right: the largest error of the running
estimate against the exact marginals, per sweep (one colour per model). Scrub `sweep` in the
time panel to watch the estimate converge.
"""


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
    h, w = clean.shape
    error_plot = Plot(
        "errors",
        x_range=(0, max(sweeps - 1, 1)),
        y_range=(0.0, 1.0),
        x_label="Gibbs sweep (16 chains)",
        y_label="max_i |P_est(x_i = 1) - P(x_i = 1)|",
        width=4.0,
        height=2.6,
        legend_width=1.3,
    )
    pixel_w, pixel_h = 3 * w * (1 + GAP), 2 * (h + 6.0)
    blueprint = figure_blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin="/figure_2_1",
                    name="Figure 2.1: Markov network",
                    visual_bounds=rrb.VisualBounds2D(x_range=[-1.6, 1.6], y_range=[-1.5, 1.5]),
                ),
                rrb.Spatial2DView(
                    origin="/ising",
                    name="Ising grid 12 x 12 (J = 0.35, h = 0.05)",
                    visual_bounds=rrb.VisualBounds2D(x_range=[-2, 3 * 12 * 1.25], y_range=[-6, 16]),
                ),
                rrb.Spatial2DView(
                    origin="/errors",
                    name="max marginal error per sweep",
                    visual_bounds=error_plot.bounds(),
                ),
                column_shares=[3, 4, 4],
            ),
            rrb.Spatial2DView(
                origin="/pixel",
                name="Figure 2.4: the pixel MRF, denoised by Gibbs sampling",
                visual_bounds=rrb.VisualBounds2D(x_range=[-2, pixel_w], y_range=[-6, pixel_h + 2]),
            ),
            row_shares=[2, 3],
        ),
        timeline="sweep",
        main_share=4.0,
    )
    rec = start_recording("gibbs_marl_chapter2", path, blueprint)
    log_description(rec, DESCRIPTION)
    _log_graph(rec, "figure_2_1")
    _log_panel_frames(rec, "pixel", PIXEL_PANELS, clean.shape)
    _log_panel_frames(rec, "ising", ISING_PANELS, models["ising"].shape)
    x, y = _panel_offsets(PIXEL_PANELS, clean.shape)["clean"]
    _log_scale_bar(rec, "pixel/scale", x + w * (1 + GAP), y + h / 2 - 1.5, w, 3.0)
    rec.log("pixel/clean/image", rr.Image(_to_image(clean)), static=True)
    rec.log("pixel/noisy/image", rr.Image(_to_image(noisy)), static=True)
    error_plot.log_axes(rec)
    rng = np.random.default_rng(seed)
    final = {}
    for name, model in models.items():
        exact = pgm.all_marginals(model.factors)
        p_exact = np.array(
            [[exact[r, c].values[1] for c in range(model.shape[1])] for r in range(model.shape[0])]
        )
        rec.log(f"{name}/exact/image", rr.Image(_to_image(p_exact)), static=True)
        state = rng.integers(0, 2, size=(chains, *model.shape))
        total = np.zeros(model.shape)
        errors = []
        for sweep in range(sweeps):
            checkerboard_sweep(model, state, rng)
            total += state.mean(axis=0)
            estimate = total / (sweep + 1)
            errors.append(float(np.abs(estimate - p_exact).max()))
            rec.set_time("sweep", sequence=sweep)
            rec.log(f"{name}/sample/image", rr.Image(_to_image(state[0])))
            rec.log(f"{name}/estimate/image", rr.Image(_to_image(estimate)))
        label = "Ising grid" if name == "ising" else "pixel MRF"
        error_plot.log_line(
            rec, name, np.arange(sweeps), np.array(errors), MODEL_COLOURS[name], label
        )
        final[name] = errors[-1]
        final[f"{name}_first"] = errors[0]
        if name == "pixel":
            final["noisy_accuracy"] = float((noisy == clean).mean())
            final["denoised_accuracy"] = float(((estimate > 0.5) == clean).mean())
            final["exact_accuracy"] = float(((p_exact > 0.5) == clean).mean())
    error_plot.log_legend(rec)
    rec.flush()
    rec.disconnect()
    return final


# %% [markdown]
# ## Run the chapter


# %%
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


# %%
if __name__ == "__main__":
    main()
