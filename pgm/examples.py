"""The models of Chapters 1-2, ready to use.

- :func:`mutually_assured_destruction` — Example 2.1, the three pairwise factors of Figure 2.2.
- :func:`mad_three_clique` — Example 2.2, the single 3-clique factor of Figure 2.3, exactly as printed.
- :func:`ising_grid` — the Ising model of Chapter 1 on a rows x cols grid.
- :func:`denoising_mrf`, :func:`binary_image`, :func:`add_noise` — the pixel-grid MRF of Figure 2.4:
  a clean binary image, a noisy copy, and the posterior MRF over the clean image given the noisy one.

>>> P = mutually_assured_destruction()
>>> print(P.factors[2].table())
B  C  phi(B, C)
0  0         10
0  1          1
1  0         50
1  1         20
>>> Q = mad_three_clique()
>>> Q.factors[0][{"A": 1, "B": 0, "C": 0}]  # Figure 2.3 prints 50; Figure 2.2's product gives 10
50.0
"""

from __future__ import annotations

import numpy as np

from pgm.factor import Factor
from pgm.gibbs import GibbsDistribution
from pgm.grid import GridMRF, ising_energies

# Figure 2.2, rows as printed: (first variable, second variable, value).
FIGURE_2_2 = {
    ("A", "B"): [(0, 0, 10), (1, 0, 1), (0, 1, 1), (1, 1, 100)],
    ("A", "C"): [(0, 0, 10), (1, 0, 1), (0, 1, 1), (1, 1, 200)],
    ("B", "C"): [(0, 0, 10), (1, 0, 50), (0, 1, 1), (1, 1, 20)],
}

# Figure 2.3, rows as printed: (a, b, c, phi(a, b, c)).
FIGURE_2_3 = [
    (0, 0, 0, 1000),
    (1, 0, 0, 50),
    (0, 1, 0, 500),
    (0, 0, 1, 10),
    (1, 1, 0, 5000),
    (1, 0, 1, 20),
    (0, 1, 1, 200),
    (1, 1, 1, 400000),
]


def _table(rows: list[tuple[int, ...]], n_vars: int) -> np.ndarray:
    values = np.zeros((2,) * n_vars)
    for row in rows:
        values[row[:n_vars]] = row[n_vars]
    return values


#: Example 2.1's states by name: 1 is "attack" (A = B = C = 1 is mutual destruction).
MAD_STATES = ("no attack", "attack")


def mutually_assured_destruction(state_names: bool = False) -> GibbsDistribution:
    """Example 2.1: P(a, b, c) = phi(a, b) phi(a, c) phi(b, c) / Z with Figure 2.2's factors.

    With ``state_names=True`` each variable's states are named ``MAD_STATES`` (0 = "no attack",
    1 = "attack"): tables print them and evidence may use them, the integers still work.

    >>> mutually_assured_destruction().partition_function()
    406740.0
    >>> from pgm.inference.elimination import variable_elimination
    >>> P = mutually_assured_destruction(state_names=True)
    >>> print(variable_elimination(P, "C", evidence={"A": "no attack", "B": "attack"}).table("P"))
            C      P(C)
    no attack  0.961538
       attack 0.0384615
    """
    names = {v: MAD_STATES for v in "ABC"} if state_names else None
    return GibbsDistribution(
        Factor(list(scope), [2, 2], _table(rows, 2), state_names=names)
        for scope, rows in FIGURE_2_2.items()
    )


def mad_three_clique() -> GibbsDistribution:
    """Example 2.2: one factor phi(A, B, C) over the 3-clique, Figure 2.3 exactly as printed.

    The report says these entries equal phi(a, b) phi(a, c) phi(b, c) of Figure 2.2; three of the
    eight do not (see ``book/chapter2.py``), so this is a slightly different distribution:

    >>> Q = mad_three_clique()
    >>> Q.partition_function()
    406780.0
    """
    return GibbsDistribution([Factor(["A", "B", "C"], [2, 2, 2], _table(FIGURE_2_3, 3))])


def ising_grid(
    rows: int, cols: int, coupling: float = 1.0, field: float | np.ndarray = 0.0
) -> GridMRF:
    """The Ising model (Chapter 1) on a rows x cols 4-neighbour grid, as a :class:`GridMRF`.

    Site (r, c) holds x in {0, 1}, read as the spin s = 2x - 1, and

        P(s) proportional to exp(J sum_{i ~ j} s_i s_j + sum_i h_i s_i),

    with J = ``coupling`` (> 0: neighbours like to agree) and h = ``field``.

    >>> m = ising_grid(2, 2, coupling=0.5)
    >>> round(float(m.marginal([(0, 0)]).values[1]), 12)   # no field: each spin is up with probability 1/2
    0.5
    """
    if rows < 1 or cols < 1:
        raise ValueError(f"an Ising grid needs at least one row and column; got {rows} x {cols}")
    if not np.isfinite(coupling):
        raise ValueError(f"coupling must be finite; got {coupling}")
    return GridMRF(*ising_energies(rows, cols, coupling, field))


def binary_image(rows: int = 12, cols: int = 40) -> np.ndarray:
    """A clean binary test picture, ``int`` array of 0s and 1s, shape ``[rows, cols]``.

    A ring, a bar and a disc side by side (drawn in units of the image height, so any aspect
    ratio works). The default 12 x 40 banner keeps exact inference cheap: the grid's treewidth is
    its shorter side.

    >>> img = binary_image()
    >>> img.shape, int(img.sum())
    ((12, 40), 132)
    """
    r, c = np.mgrid[0:rows, 0:cols]
    y = (r + 0.5) / rows - 0.5
    x = (c + 0.5) / rows
    width = cols / rows
    ring = np.abs(np.hypot(x - width / 6, y) - 0.3) < 0.1
    bar = (np.abs(x - width / 2) < 0.12) & (np.abs(y) < 0.4)
    disc = np.hypot(x - 5 * width / 6, y) < 0.35
    return (ring | bar | disc).astype(np.int64)


def add_noise(
    image: np.ndarray, flip: float, seed: int | np.random.Generator | None = None
) -> np.ndarray:
    """The image with each pixel flipped independently with probability ``flip``."""
    if not 0.0 <= flip < 0.5:
        raise ValueError(f"flip probability must be in [0, 0.5); got {flip}")
    rng = np.random.default_rng(seed)
    image = np.asarray(image)
    return np.where(rng.random(image.shape) < flip, 1 - image, image).astype(np.int64)


def denoising_mrf(noisy: np.ndarray, coupling: float = 1.0, flip: float = 0.1) -> GridMRF:
    """The posterior over the clean image x given a noisy image y (Figure 2.4).

    Prior: an Ising model with coupling J (neighbouring pixels tend to agree). Likelihood: each
    pixel flipped independently with probability ``flip``, so P(y_i | x_i) has the unary energy
    -log(1 - flip) if y_i = x_i and -log(flip) otherwise, an Ising field h_i = s(y_i) log((1-f)/f)/2.
    The posterior P(x | y) is again a grid MRF, whose marginals are the denoised picture.
    """
    noisy = np.asarray(noisy)
    if noisy.ndim != 2 or not np.isin(noisy, (0, 1)).all():
        raise ValueError("noisy image must be a 2-D array of 0s and 1s")
    if not 0.0 < flip < 0.5:
        raise ValueError(f"flip probability must be in (0, 0.5); got {flip}")
    field = (2.0 * noisy - 1.0) * 0.5 * np.log((1.0 - flip) / flip)
    return ising_grid(noisy.shape[0], noisy.shape[1], coupling, field)
