"""Chapter 5 — Flocking with a simple reward and with Gibbs energies: the worked examples, computed.

Run ``python -m book.chapter5``. Each row prints what the code computes beside what the report
prints, with ✓ for agreement and ERRATUM where the report is wrong: the simple scheme's constants
(Section 5.1 and 6.1), Proposition 5.1 and Figure 5.2 (the Morse position-alignment energy),
Example 5.1 (the velocity-alignment energy) and Proposition 5.2 (the normalised and approximate
pairwise energies). Figure 5.2 is written as a Rerun recording (``runs/figure_5_2.rrd``).
"""

# %%
from __future__ import annotations

import argparse
from pathlib import Path

import torch

from book.common import Checks, cli_args, runs_dir
from flocking.config import FlockingConfig
from flocking.energies import (
    GibbsCoefficients,
    approximate_pairwise_energy,
    normalised_pairwise_energy,
    position_alignment,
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


# %% [markdown]
# ## Run the chapter (Figure 5.2 goes to `runs/figure_5_2.rrd`)


# %%
def main(argv: list[str] | None = None) -> Checks:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="Figure 5.2 recording path")
    args = parser.parse_args(cli_args(argv))
    book = Checks("Chapter 5")
    simple_scheme(book)
    proposition_5_1(book)
    example_5_1(book)
    proposition_5_2(book)
    out = args.out or runs_dir() / "figure_5_2.rrd"
    energy_curve_recording(out)
    print(f"\nFigure 5.2 written to {out} (open it with: .venv/bin/rerun {out})\n")
    book.summary()
    return book


# %%
if __name__ == "__main__":
    main()
