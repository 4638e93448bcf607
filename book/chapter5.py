"""Chapter 5 — Flocking with a simple reward and with Gibbs energies: the worked examples, computed.

Run ``python -m book.chapter5``. Each row prints what the code computes beside what the report
prints, with ✓ for agreement and ERRATUM where the report is wrong: the simple scheme's constants
(Section 5.1 and 6.1), the neighbourhood N_i (Section 5.2.1), Proposition 5.1 and its proof with
Figure 5.2 (the Morse position-alignment energy), Example 5.1 (the velocity-alignment energy), the
obstacle energies psi_o and psi_b (Section 5.2.3), the decentralised reward (Section 5.2.4) and
Proposition 5.2 and its proof (the normalised and approximate pairwise energies). Figure 5.2 is
written as a Rerun recording (``runs/figure_5_2.rrd``).
"""

# %%
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch

from book.common import Checks, cli_args, runs_dir
from flocking.config import FlockingConfig
from flocking.energies import (
    GibbsCoefficients,
    approximate_pairwise_energy,
    collision_aversion,
    normalised_pairwise_energy,
    obstacle_avoidance,
    pairwise_energy,
    position_alignment,
    position_tracking,
    velocity_alignment,
)
from flocking.render import energy_curve_recording

F64 = torch.float64


# %% [markdown]
# ## Section 5.1: the simple scheme's constants


# %%
def simple_scheme(book: Checks) -> None:
    """Section 5.1.1's reward and Section 6.1's constants."""
    book.section("Section 5.1: the simple scheme's constants (Section 6.1)")
    cfg = FlockingConfig()
    book.compare("delta_p", cfg.delta_p, 1.0)
    book.compare("delta_d", cfg.delta_d, 2.0)
    book.compare("desired distance d_r", cfg.desired_distance, 0.1)
    book.compare(
        "delta_c (R^c = -delta_c * #rays touching, delta_c > 0)",
        cfg.delta_c,
        -0.4,
        note=(
            "Section 6.1 lists delta_c = -0.4, but Section 5.1.1 defines R^c with a leading minus "
            "and delta_c > 0: -0.4 would reward collisions. -0.4 is VMAS's reward per hit, so "
            "the formula's constant is +0.4"
        ),
    )
    book.compare("LIDAR rays, range", (cfg.lidar_rays, cfg.lidar_range), (12, 0.2))
    book.show(
        "text slip, Section 5.1.1's indicator",
        "1(A) = 1 'if s is a true statement': the statement is A",
    )


# %% [markdown]
# ## Section 5.2.1: the neighbourhood N_i


# %%
def neighbourhoods(book: Checks) -> None:
    """Section 5.2.1's N_i = {j in V : |i - j| < d_in}: read over positions, it contains i."""
    book.section("Section 5.2.1: the neighbourhood N_i (6 robots at the desired spacing)")
    k = GibbsCoefficients()
    p = _spaced_flock(3, k.d_r)
    n = p.shape[1]
    d_in = 1.01 * k.d_r
    printed = torch.cdist(p, p) < d_in  # |p_i - p_j| < d_in, j = i included
    psi = pairwise_energy(p, torch.zeros_like(p), k)
    psi = psi + torch.eye(n, dtype=F64) * position_alignment(torch.tensor(0.0, dtype=F64), k)
    e_p = n * float(psi[printed].sum()) / int(printed.sum())  # (5.1) with the self-edges (i, i)
    book.compare(
        "Prop. 5.2's minimum -c_p1 |V| with N_i as printed (self-edges (i, i))",
        round(e_p, 6),
        -k.c_p1 * n,
        note="N_i = {j in V : |i - j| < d_in} compares indices, not positions, and even over "
        "positions it contains i itself (|p_i - p_i| = 0 < d_in): E gains the self-edges (i, i), "
        "psi_d(0) each, and Proposition 5.2's minimum -c_p1 |V| is lost. It should be "
        "{j in V, j != i : |p_i - p_j| < d_in} ('all other robots', Section 5.2.2); "
        "flocking.energies rejects a self-edge",
    )


# %% [markdown]
# ## Proposition 5.1 and Figure 5.2: the position alignment energy


# %%
def proposition_5_1(book: Checks) -> None:
    """Proposition 5.1 on a fine grid of distances, with Figure 5.2's coefficients."""
    book.section("Proposition 5.1 and Figure 5.2 (d_r = 0.6, c_p1 = 0.03, c_p2 = 1)")
    k = GibbsCoefficients(d_r=0.6, c_p1=0.03, c_p2=1.0)
    d = torch.linspace(0.0, 3.0, 30001, dtype=F64)
    psi = position_alignment(d, k)
    book.compare("1. argmin_d psi_d(d)", float(d[psi.argmin()]), k.d_r, rtol=1e-6)
    book.compare(
        "2. psi_d(d_r) = -c_p1",
        float(position_alignment(torch.tensor(k.d_r, dtype=F64), k)),
        -k.c_p1,
    )
    # The gap is about 2 c_p1 (c_p2 eps)^3 for small eps: from eps = 1e-4 it is 1e-13, far above
    # float64's resolution of psi_d (about 1e-17); below that it rounds to 0.
    eps = torch.linspace(1e-4, k.d_r - 1e-4, 10001, dtype=F64)
    gap = position_alignment(k.d_r - eps, k) - position_alignment(k.d_r + eps, k)
    book.compare(
        "3. psi_d(d_r - eps) > psi_d(d_r + eps) for all eps in (0, d_r)",
        bool((gap > 0).all()),
        True,
    )
    # The proof's step "e^x - 1 > 1 - e^-x iff x > 0": both sides at x = -1 and x = 1.
    x = np.array([-1.0, 1.0])
    holds = np.expm1(x) > -np.expm1(-x)
    book.compare(
        "proof of 3: 'e^x - 1 > 1 - e^-x iff x > 0': holds at x = -1",
        bool(holds[0]),
        False,
        note=f"at x = -1: e^x - 1 = {np.expm1(-1.0):.3f} > 1 - e^-x = {-np.expm1(1.0):.3f}. "
        "e^x - 1 - (1 - e^-x) = (e^(x/2) - e^(-x/2))^2 > 0 for every x != 0; the step "
        "'(e^x - 1)^2 > 0 <=> e^x > 1' is wrong. Statement 3 still holds: x = c_p2 eps > 0 "
        "is all the proof needs",
    )
    book.compare("  the same inequality at x = 1", bool(holds[1]), True)
    # The proof writes psi_p where it means psi_d: psi_p = psi_d + psi_v differs once the pair
    # closes in (here at 1 m/s, d = d_r - 0.1).
    eps = 0.1
    p_ji = torch.tensor([k.d_r - eps, 0.0], dtype=F64)
    v_ji = torch.tensor([-1.0, 0.0], dtype=F64)
    printed = k.c_p1 * (1 - math.exp(k.c_p2 * eps)) ** 2 - k.c_p1
    psi_p = float(position_alignment(p_ji.norm(), k) + velocity_alignment(p_ji, v_ji, k))
    book.compare(
        "proof of 3: psi_p|d_r - eps = c_p1 [1 - exp(c_p2 eps)]^2 - c_p1 (closing at 1 m/s)",
        round(psi_p, 6),
        round(printed, 6),
        note="that formula is psi_d (Proposition 5.1 is about psi_d); psi_p = psi_d + psi_v "
        f"adds psi_v = {psi_p - printed:.4f} for a closing pair: the proof's psi_p is psi_d",
    )
    psi0 = float(position_alignment(torch.tensor(0.0, dtype=F64), k))
    far = float(position_alignment(torch.tensor(50.0, dtype=F64), k))
    book.compare(
        "'energy increases sharply as robots close in': psi_d(0) > psi_d(far)",
        psi0 > far,
        True,
        note=(
            f"psi_d(0) = {psi0:.5f} but psi_d -> {far:.5f} far away: with c_p2 d_r = 0.6 < ln 2 "
            "the energy at contact is below the far plateau; psi_v does the collision avoidance"
        ),
    )


# %% [markdown]
# ## Example 5.1: the velocity alignment energy


# %%
def example_5_1(book: Checks) -> None:
    """Example 5.1: the velocity alignment energy of two robots on a collision course."""
    book.section("Example 5.1 (velocity alignment energy)")
    p_i, p_j = torch.tensor([-4.0, 0.8], dtype=F64), torch.tensor([-2.0, 2.5], dtype=F64)
    v_i, v_j = torch.tensor([0.0, 0.8], dtype=F64), torch.tensor([-1.0, 0.1], dtype=F64)
    p_ji, v_ji = p_j - p_i, v_j - v_i
    book.compare("p_ji = p_j - p_i", tuple(round(x, 10) for x in p_ji.tolist()), (2.0, 1.7))
    book.compare("|p_ji|^2", round(float(p_ji @ p_ji), 10), 6.89)
    book.compare(
        "v_ji = v_j - v_i",
        tuple(round(x, 10) for x in v_ji.tolist()),
        (-1.0, -0.9),
        note="v_j - v_i = (-1 - 0, 0.1 - 0.8) = (-1, -0.7)",
    )
    book.compare("v_ji . p_ji", round(float(v_ji @ p_ji), 10), -3.53, note="-2 - 1.19 = -3.19")
    psi = float(velocity_alignment(p_ji, v_ji, GibbsCoefficients(c_v=1.0)))
    book.compare(
        "psi_v / c_v (3 s.f.)",
        round(psi, 3),
        0.512,
        note="3.19 / 6.89 = 0.463; the printed 0.512 follows from the wrong v_ji",
    )
    book.compare(
        "'the relative velocity points along the relative position'",
        float(v_ji @ p_ji) > 0,
        True,
        note="v_ji . p_ji < 0: it points against it, which is why the robots close in",
    )


# %% [markdown]
# ## Section 5.2.3: the obstacle energies psi_o and psi_b


# %%
def obstacle_energies(book: Checks) -> None:
    """psi_o's two cases and psi_b's relative velocity, with the default coefficients."""
    book.section("Section 5.2.3: obstacle avoidance psi_o and collision aversion psi_b")
    k = GibbsCoefficients()
    gap = 0.05
    lidar = torch.tensor([[[k.d_or + gap], [k.d_or - gap]]], dtype=F64)  # one ray each
    far, near = obstacle_avoidance(lidar, k)[0].tolist()
    book.compare("psi_o = 0 for d_oi > d_or (the first case)", far, 0.0)
    book.compare(
        "psi_o > 0 'for d_oi > d_or, however' (the second case as printed)",
        far > 0,
        True,
        note=f"psi_o(d_or + {gap}) = {far:g} but psi_o(d_or - {gap}) = {near:.4f}: the second "
        "case is d_oi < d_or",
    )
    # A robot 0.1 m from an obstacle, heading straight at it at 1 m/s.
    p_oi = torch.tensor([[[0.1, 0.0]]], dtype=F64)
    v_i = torch.tensor([[[1.0, 0.0]]], dtype=F64)
    right = float(collision_aversion(v_i, p_oi, k))  # v_oi = 0 - v_i
    as_printed = float(collision_aversion(-p_oi, p_oi, k))  # v_oi = p_oi, 'the relative position'
    book.compare(
        "psi_b, heading at an obstacle 0.1 m away at 1 m/s: v_oi 'the relative position'",
        round(right, 6),
        round(as_printed, 6),
        note="read as printed, v_oi = p_oi gives -v_oi . p_oi / |p_oi|^2 = -1 and psi_b = 0 "
        "always; v_oi = v_o,min - v_i is the relative velocity, and v_o,min is the zero vector "
        "(printed 'o') since obstacles are fixed",
    )


# %% [markdown]
# ## Section 5.2.4: decentralising the reward


# %%
def decentralising(book: Checks) -> None:
    """'Maximising prod_i r_i is equivalent to maximising r_i for all i': two robots on a line."""
    book.section("Section 5.2.4: maximising prod r_i vs each r_i (2 robots on a line, target 0)")
    k = GibbsCoefficients()
    x = torch.linspace(-1.5, 1.5, 301, dtype=F64)
    x1, x2 = torch.meshgrid(x, x, indexing="ij")
    target = torch.zeros(1, 2, dtype=F64)

    def tracking(z: torch.Tensor) -> torch.Tensor:
        flat = torch.stack((z.reshape(1, -1), torch.zeros(1, z.numel(), dtype=F64)), -1)
        return position_tracking(flat, target, k).reshape(z.shape)

    pair = position_alignment((x1 - x2).abs(), k)  # each robot's one neighbour, at rest
    r1, r2 = torch.exp(-tracking(x1) - pair), torch.exp(-tracking(x2) - pair)
    tol = 1e-12
    common = bool(((r1 >= r1.max() * (1 - tol)) & (r2 >= r2.max() * (1 - tol))).any())
    best = int((r1 * r2).argmax())
    share = (float(r1.flatten()[best] / r1.max()), float(r2.flatten()[best] / r2.max()))
    i1 = int(r1.argmax())
    book.compare(
        "one joint o maximises r_1 and r_2 at once",
        common,
        True,
        note=f"r_1 is largest with robot 1 on the target and robot 2 at "
        f"{float(x2.flatten()[i1]):+.2f} (d_r away), r_2 the other way round; the product's "
        f"maximiser (distance {float((x1 - x2).abs().flatten()[best]):.2f}) gives r_1, r_2 "
        f"{share[0]:.3f}, {share[1]:.3f} of their maxima. Each r_i depends on the neighbours: "
        "the equivalence needs a common maximiser",
    )


# %% [markdown]
# ## Proposition 5.2: the normalised and approximate pairwise energies


# %%
def _spaced_flock(n_per_side: int, spacing: float) -> torch.Tensor:
    """Robots on a triangular lattice, every neighbour at exactly ``spacing``: ``[1, n, 2]``."""
    rows = []
    for r in range(n_per_side):
        for c in range(n_per_side - r):
            rows.append([spacing * (c + r / 2), spacing * r * (3**0.5) / 2])
    return torch.tensor([rows], dtype=F64)


def proposition_5_2(book: Checks) -> None:
    """Proposition 5.2: E_p and Ê_p share the minimum -c_p1 |V| at the desired spacing."""
    book.section("Proposition 5.2 (E_p of equation 5.1 and the approximation Ê_p)")
    k = GibbsCoefficients()
    p = _spaced_flock(3, k.d_r)  # 6 robots, neighbours exactly d_r apart
    n = p.shape[1]
    v = torch.zeros_like(p)
    d = torch.cdist(p, p)
    nb = (d < 1.01 * k.d_r) & ~torch.eye(n, dtype=torch.bool)
    book.compare(
        "E_p at the desired spacing (6 robots) = -c_p1 |V|",
        float(normalised_pairwise_energy(p, v, nb, k)),
        -k.c_p1 * n,
        rtol=1e-9,
    )
    book.compare(
        "Ê_p at the desired spacing = -c_p1 |V|",
        float(approximate_pairwise_energy(p, v, nb, k)),
        -k.c_p1 * n,
        rtol=1e-9,
    )
    far = torch.cat([p, torch.tensor([[[10.0, 10.0]]], dtype=F64)], dim=1)  # one robot alone
    d = torch.cdist(far, far)
    nb = (d < 1.01 * k.d_r) & ~torch.eye(n + 1, dtype=torch.bool)
    v = torch.zeros_like(far)
    book.compare(
        "E_p with a 7th, isolated robot = -c_p1 |V|",
        float(normalised_pairwise_energy(far, v, nb, k)),
        -k.c_p1 * (n + 1),
        rtol=1e-9,
    )
    book.compare(
        "Ê_p with a 7th, isolated robot = -c_p1 |V| (the proposition)",
        float(approximate_pairwise_energy(far, v, nb, k)),
        -k.c_p1 * (n + 1),
        rtol=1e-9,
        note="the proof's |N_i| / |N_i| = 1 needs N_i non-empty: Ê_p's minimum is -c_p1 |V'|, "
        "V' the robots with a neighbour",
    )
    alone = torch.tensor([[[0.0, 0.0], [5.0, 0.0]]], dtype=F64)  # no edges at all
    none = torch.zeros(1, 2, 2, dtype=torch.bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        printed = 2 / np.float64(0) * np.float64(0)  # |V| / |E| * (empty sum), as printed
    book.compare(
        "E_p (5.1) with no edges: the code's value vs |V| / |E| * sum as printed",
        float(normalised_pairwise_energy(alone, torch.zeros_like(alone), none, k)),
        float(printed),
        note="|E| = 0 makes (5.1) 0/0; normalised_pairwise_energy takes E_p = 0 (no pair, no "
        "pairwise energy), as Ê_p's empty sums give",
    )
    # The proof's two motion claims, for one pair d_r apart with the relative velocity held.
    p0 = torch.tensor([k.d_r, 0.0], dtype=F64)
    apart = torch.tensor([0.1, 0.05], dtype=F64)  # v_ji . p_ji > 0
    dt = 0.1
    book.compare(
        "v_ji . p_ji > 0: |p_ji| after dt = 0.1 below d_r ('move towards one another')",
        bool(float((p0 + apart * dt).norm()) < k.d_r),
        True,
        note=f"|p_ji| goes {k.d_r} -> {float((p0 + apart * dt).norm()):.4f}: d|p|^2/dt = "
        "2 v_ji . p_ji > 0, so the robots move apart (psi_d still rises: the conclusion stands)",
    )
    side = torch.tensor([0.0, 0.5], dtype=F64)  # v_ji . p_ji = 0
    book.compare(
        "v_ji . p_ji = 0: |p_ji| after 1 s, v_ji held ('kept constant')",
        round(float((p0 + side * 1.0).norm()), 4),
        k.d_r,
        note="|p + v t|^2 = |p|^2 + |v|^2 t^2: perpendicular keeps the distance for an instant "
        "only; circular motion needs v_ji to turn (an acceleration). Only v_ji = 0 keeps "
        "|p_ji| = d_r with the velocity held",
    )


# %% [markdown]
# ## Run the chapter (Figure 5.2 goes to `runs/figure_5_2.rrd`)


# %%
def main(argv: list[str] | None = None) -> Checks:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="Figure 5.2 recording path")
    args = parser.parse_args(cli_args(argv))
    book = Checks("Chapter 5")
    simple_scheme(book)
    neighbourhoods(book)
    proposition_5_1(book)
    example_5_1(book)
    obstacle_energies(book)
    decentralising(book)
    proposition_5_2(book)
    out = args.out or runs_dir() / "figure_5_2.rrd"
    energy_curve_recording(out)
    print(f"\nFigure 5.2 written to {out} (open it with: .venv/bin/rerun {out})\n")
    book.summary()
    return book


# %%
if __name__ == "__main__":
    main()
