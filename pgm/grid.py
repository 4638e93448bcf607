"""Pairwise Markov random fields on a 4-neighbour grid (Section 2.2, Figure 2.4; the Ising model).

An image is a grid graph: pixel (r, c) is a vertex joined to its four adjacent pixels. A pairwise
grid MRF with K states per site is the Gibbs distribution

    P(x) = exp(-E(x)) / Z,
    E(x) = sum_{(r,c)} u[r, c, x_rc]
         + sum_{(r,c)} h[r, c, x_rc, x_r(c+1)]       (horizontal edges)
         + sum_{(r,c)} w[r, c, x_rc, x_(r+1)c]       (vertical edges),

held as three energy arrays instead of one Factor object per clique, so that a 512 x 512 grid costs a
few megabytes. ``factors`` builds the clique factors lazily when a generic algorithm (variable
elimination, belief propagation) asks for them; the checkerboard Gibbs sampler works on the arrays.
Variables are named by their ``(row, column)`` tuples.

>>> g = GridMRF(np.zeros((1, 2, 2)), horizontal=np.array([[[[0.0, 1.0], [1.0, 0.0]]]]))
>>> g.variables
((0, 0), (0, 1))
>>> float(g.energy_of(np.array([[0, 1]])))
1.0
>>> round(g.partition_function(), 6)  # 2 e^0 + 2 e^-1
2.735759
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from pgm.factor import Factor
from pgm.gibbs import GibbsDistribution
from pgm.inference.elimination import elimination_order


class GridMRF(GibbsDistribution):
    """A pairwise MRF on a ``rows x cols`` 4-neighbour grid with ``K`` states per site.

    Parameters
    ----------
    unary:
        Energies ``u``, shape ``[rows, cols, K]``.
    horizontal:
        Energies ``h`` of the edge (r, c) - (r, c+1), shape ``[rows, cols-1, K, K]`` (indexed by the
        left site's state, then the right site's); ``None`` for no horizontal edges.
    vertical:
        Energies ``w`` of the edge (r, c) - (r+1, c), shape ``[rows-1, cols, K, K]`` (upper site's
        state, then lower's); ``None`` for no vertical edges.
    """

    def __init__(
        self,
        unary: np.ndarray,
        horizontal: np.ndarray | None = None,
        vertical: np.ndarray | None = None,
    ) -> None:
        unary = np.asarray(unary, dtype=np.float64)
        if unary.ndim != 3:
            raise ValueError(f"unary energies must have shape [rows, cols, K]; got {unary.shape}")
        rows, cols, k = unary.shape
        if k < 1 or rows < 1 or cols < 1:
            raise ValueError(f"grid must have at least one site and one state; got {unary.shape}")
        if horizontal is None:
            horizontal = np.zeros((rows, cols - 1, k, k))
        if vertical is None:
            vertical = np.zeros((rows - 1, cols, k, k))
        horizontal = np.asarray(horizontal, dtype=np.float64)
        vertical = np.asarray(vertical, dtype=np.float64)
        for name, arr, shape in (
            ("horizontal", horizontal, (rows, cols - 1, k, k)),
            ("vertical", vertical, (rows - 1, cols, k, k)),
        ):
            if arr.shape != shape:
                raise ValueError(f"{name} energies must have shape {shape}; got {arr.shape}")
        for name, arr in (("unary", unary), ("horizontal", horizontal), ("vertical", vertical)):
            if not np.isfinite(arr).all():
                raise ValueError(f"{name} energies contain NaN or infinite values")
        for arr in (unary, horizontal, vertical):
            arr.setflags(write=False)
        self.unary = unary
        self.horizontal = horizontal
        self.vertical = vertical
        self.shape = (rows, cols)
        self.n_states = k
        self._cardinality = {(r, c): k for r in range(rows) for c in range(cols)}
        self._names: dict = {}  # grid sites have no state names
        self._log_z = None
        self._order = None
        self._table = None

    @cached_property
    def _factors(self) -> tuple[Factor, ...]:  # type: ignore[override]
        """One unary factor per site and one pairwise factor per edge (built on first use)."""
        rows, cols = self.shape
        k = self.n_states
        fs = [
            Factor.from_energy([(r, c)], [k], self.unary[r, c])
            for r in range(rows)
            for c in range(cols)
        ]
        fs += [
            Factor.from_energy([(r, c), (r, c + 1)], [k, k], self.horizontal[r, c])
            for r in range(rows)
            for c in range(cols - 1)
        ]
        fs += [
            Factor.from_energy([(r, c), (r + 1, c)], [k, k], self.vertical[r, c])
            for r in range(rows - 1)
            for c in range(cols)
        ]
        return tuple(fs)

    def band_orders(self) -> list[list[tuple[int, int]]]:
        """Row-by-row and column-by-column site orders: induced width cols and rows respectively."""
        rows, cols = self.shape
        return [
            [(r, c) for r in range(rows) for c in range(cols)],
            [(r, c) for c in range(cols) for r in range(rows)],
        ]

    def _find_order(self, eliminate, exclude) -> list:  # type: ignore[override]
        """The cheapest of min-fill and the two band orders (width min(rows, cols))."""
        return elimination_order(
            self.factors, eliminate, exclude=exclude, candidates=self.band_orders()
        )

    def energy_of(self, states: np.ndarray) -> np.ndarray:
        """E(x) for a batch of grid states ``[..., rows, cols]`` (vectorised)."""
        x = np.asarray(states)
        if x.shape[-2:] != self.shape:
            raise ValueError(f"states must end in the grid shape {self.shape}; got {x.shape}")
        rows, cols = self.shape
        r = np.arange(rows)[:, None]
        c = np.arange(cols)[None, :]
        e = self.unary[r, c, x].sum(axis=(-1, -2))
        e = e + self.horizontal[r, c[:, :-1], x[..., :, :-1], x[..., :, 1:]].sum(axis=(-1, -2))
        e = e + self.vertical[r[:-1], c, x[..., :-1, :], x[..., 1:, :]].sum(axis=(-1, -2))
        return e


def ising_energies(
    rows: int, cols: int, coupling: float | np.ndarray, field: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unary and pairwise energies of the Ising model with spins s = 2x - 1 in {-1, +1}.

    E(s) = -J sum_{i ~ j} s_i s_j - sum_i h_i s_i, with J = ``coupling`` (a number) and h = ``field``
    (a number or a ``[rows, cols]`` array).
    """
    spins = np.array([-1.0, 1.0])
    h = np.broadcast_to(np.asarray(field, dtype=np.float64), (rows, cols))
    unary = -h[:, :, None] * spins
    pair = -float(coupling) * np.outer(spins, spins)
    horizontal = np.broadcast_to(pair, (rows, cols - 1, 2, 2)).copy()
    vertical = np.broadcast_to(pair, (rows - 1, cols, 2, 2)).copy()
    return unary, horizontal, vertical
