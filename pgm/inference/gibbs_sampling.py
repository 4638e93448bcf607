"""Gibbs sampling: Markov chain Monte Carlo for Gibbs distributions (Section 2.4, MCMC).

Section 2.4 of the report lists Markov chain Monte Carlo (Murphy 2012, ch. 24; Gelman 2013, ch. 11)
as a way round the intractable partition function Z of Definition 2.3. The Gibbs sampler is the MCMC
method that needs nothing but the factors: it resamples one variable at a time from its conditional
given all the others, and by the local Markov property (Definition 2.5, Theorem 2.1) that conditional
involves only the factors that mention the variable,

    P(x_i | x_rest) = exp(sum_{c : i in c} log phi_c(x_i, x_{c minus i})) / Z_i(x_rest),

with Z_i a sum over the K_i values of x_i alone (Z itself is never needed). A *sweep* updates every
free variable once; the chain's distribution converges to P, and averages over sweeps after a
burn-in estimate marginals.

Two kernels, chosen by the model:

- *generic* (any :class:`~pgm.gibbs.GibbsDistribution` or sequence of factors): a systematic scan
  over the variables; each update computes the conditional above for all chains at once (one
  gather per factor touching the variable, factor lists precomputed).
- *checkerboard* (a :class:`~pgm.grid.GridMRF`): on a 4-neighbour grid the "black" sites
  (r + c even) are conditionally independent given the "white" ones and vice versa, so a sweep is
  two fully vectorised half-steps. The conditional energy of site (r, c) taking state k is

      e(k) = u[r,c,k] + h[r,c-1, x_left, k] + h[r,c, k, x_right] + w[r-1,c, x_up, k] + w[r,c, k, x_down]

  (terms for missing neighbours omitted), and x_rc ~ softmax(-e). For K = 2 it is the logistic
  P(x_rc = 1) = 1 / (1 + exp(e(1) - e(0))), with e(1) - e(0) affine in the neighbours' states.

Evidence clamps variables: they keep their observed value and are never resampled, so the chain
samples P(x_rest | evidence). Unlike pgmpy's ``GibbsSampling`` (no evidence argument, its issue
#1713; a kernel that materialises the full conditional tables, #1051) nothing here grows with
anything but the number of variables and chains.

Example 2.1 (exact values: P(A = 1) = 0.99624, P(C = 1 | A = 0, B = 1) = 20/520 = 0.03846):

>>> from pgm.examples import mutually_assured_destruction
>>> P = mutually_assured_destruction()
>>> s = gibbs_sampling(P, n_samples=500, burn_in=50, n_chains=100, seed=0)
>>> s.samples.shape                       # [n_chains, n_samples, n_variables]
(100, 500, 3)
>>> bool(abs(s.marginal("A").values[1] - 0.99624) < 0.005)
True
>>> s = gibbs_sampling(P, n_samples=500, n_chains=100, evidence={"A": 0, "B": 1}, seed=0)
>>> bool(abs(s.marginal("C").values[1] - 0.03846) < 0.005)
True

On a grid, :func:`checkerboard_sweep` advances a batch of states in place:

>>> from pgm.examples import ising_grid
>>> rng = np.random.default_rng(0)
>>> state = np.ones((1, 64, 64), dtype=np.int8)           # all spins up
>>> state = checkerboard_sweep(ising_grid(64, 64, coupling=0.6), state, rng, n_sweeps=100)
>>> bool((2 * state - 1).mean() > 0.9)   # J = 0.6 > J_c = 0.44: the magnetisation persists
True
>>> state = checkerboard_sweep(ising_grid(64, 64, coupling=0.2), state, rng, n_sweeps=100)
>>> bool(abs((2 * state - 1).mean()) < 0.1)   # J = 0.2 < J_c: it melts away
True
"""

from __future__ import annotations

import math
import warnings
import weakref
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from pgm.factor import Factor, Variable, state_names
from pgm.gibbs import GibbsDistribution
from pgm.grid import GridMRF
from pgm.inference.common import check_evidence, has_zeros, zero_probability
from pgm.inference.elimination import check_possible, forward_sample, log_partition_function

Callback = Callable[[int, np.ndarray], None]

#: gibbs_sampling warns when several chains disagree by more than this (Gelman-Rubin R-hat),
#: once each chain has at least R_HAT_MIN_SAMPLES samples: with fewer, R-hat mostly measures how
#: correlated a chain's few samples are, not whether the chains agree.
R_HAT_WARN = 1.1
R_HAT_MIN_SAMPLES = 20
#: Most entries of one slice of samples that r_hat turns into state indicators at a time.
_R_HAT_CHUNK = 1 << 22


# -- the result ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class GibbsSamples:
    """The draws of :func:`gibbs_sampling`.

    Attributes
    ----------
    variables:
        The model's variables; column ``j`` of ``samples`` belongs to ``variables[j]``.
    samples:
        Integer array ``[n_chains, n_samples, n_variables]`` (the smallest integer dtype holding the
        largest cardinality, ``int8`` for K <= 127, to keep big grids small; upcast before doing
        arithmetic that can overflow). Evidence columns hold the observed value throughout.
    cardinality:
        Cardinality of each variable, aligned with ``variables``.
    grid_shape:
        ``(rows, cols)`` for a :class:`~pgm.grid.GridMRF` model (``variables`` are then the sites in
        row-major order), else ``None``.
    evidence:
        The clamped variables and their values.
    """

    variables: tuple[Variable, ...]
    samples: np.ndarray
    cardinality: tuple[int, ...]
    grid_shape: tuple[int, int] | None = None
    evidence: dict[Variable, int] = field(default_factory=dict)

    @property
    def n_chains(self) -> int:
        return int(self.samples.shape[0])

    @property
    def n_samples(self) -> int:
        return int(self.samples.shape[1])

    def _column(self, variable: Variable) -> int:
        try:
            return self.variables.index(variable)
        except ValueError:
            raise ValueError(f"{variable!r} is not a sampled variable") from None

    def marginal(self, variable: Variable) -> Factor:
        """The empirical marginal of one variable, pooled over chains and samples.

        A probability table (``allow_zero=True``): a state never visited gets probability 0 rather
        than a pseudo-count, so the table is exactly the visit frequencies.
        """
        j = self._column(variable)
        k = self.cardinality[j]
        counts = np.bincount(self.samples[:, :, j].ravel().astype(np.int64), minlength=k)
        return Factor._trusted((variable,), (k,), counts / counts.sum(), True)

    def marginals(self) -> dict[Variable, Factor]:
        """``{variable: empirical marginal}`` for every variable (see :meth:`marginal`)."""
        return {v: self.marginal(v) for v in self.variables}

    def marginal_array(self) -> np.ndarray:
        """Empirical marginals as one array ``[n_variables, K]`` (all cardinalities must equal K)."""
        ks = set(self.cardinality)
        if len(ks) != 1:
            raise ValueError(
                f"marginal_array needs equal cardinalities; got {sorted(ks)} (use marginals())"
            )
        k = ks.pop()
        return np.stack([(self.samples == s).mean(axis=(0, 1)) for s in range(k)], axis=-1)

    def r_hat(self) -> dict[Variable, float]:
        """Gelman-Rubin potential scale reduction R-hat of every sampled (non-evidence) variable.

        For each state k of a variable, the indicator [x = k] of chain j has mean p_j over its n
        samples and within-chain variance s_j^2 = n p_j (1 - p_j) / (n - 1). With W the mean of
        the s_j^2 and B = n Var_j(p_j) (the between-chain variance, ddof 1),

            R-hat = sqrt(((n - 1) / n W + B / n) / W),

        close to 1 when the chains agree; the variable's value is the largest over its states.
        Chains that each sit still (W = 0) give 1 if they agree and inf if they do not. Needs at
        least two chains of two samples (a ValueError otherwise).
        """
        m, n = self.n_chains, self.n_samples
        if m < 2 or n < 2:
            raise ValueError(
                f"r_hat needs at least 2 chains of 2 samples; got {m} chains of {n} samples"
            )
        free = [j for j, v in enumerate(self.variables) if v not in self.evidence]
        out: dict[Variable, float] = {}
        step = max(1, _R_HAT_CHUNK // (m * n))
        for lo in range(0, len(free), step):
            cols = free[lo : lo + step]
            x = self.samples[:, :, cols]
            worst = np.ones(len(cols))
            for k in range(max(self.cardinality[j] for j in cols)):
                p = (x == k).mean(axis=1)  # [m, cols]
                w = (n * p * (1.0 - p) / (n - 1)).mean(axis=0)
                b = n * p.var(axis=0, ddof=1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    r = np.sqrt(((n - 1) / n * w + b / n) / w)
                r = np.where(w > 0, r, np.where(b > 0, np.inf, 1.0))
                worst = np.maximum(worst, r)
            for j, r in zip(cols, worst, strict=True):
                out[self.variables[j]] = float(r)
        return out

    def grid(self) -> np.ndarray:
        """The samples as images, ``[n_chains, n_samples, rows, cols]`` (grid models only)."""
        if self.grid_shape is None:
            raise ValueError("grid() is only available for samples of a GridMRF")
        return self.samples.reshape(self.n_chains, self.n_samples, *self.grid_shape)


# -- the checkerboard kernel (GridMRF) -----------------------------------------------------------
class _GridKernel:
    """Precomputed, boundary-padded energies of a GridMRF for the checkerboard sweep.

    For every site and each of its four neighbour directions n, ``pair[n][r, c, s, k]`` is the edge
    energy when the neighbour is in state s and the site in state k (zero where there is no such
    neighbour), so the conditional energy of every site is ``unary + sum_n pair[n][r, c, x_n]``.
    """

    def __init__(self, model: GridMRF) -> None:
        rows, cols = model.shape
        k = model.n_states
        self.shape = (rows, cols)
        self.k = k
        left = np.zeros((rows, cols, k, k))
        right = np.zeros((rows, cols, k, k))
        up = np.zeros((rows, cols, k, k))
        down = np.zeros((rows, cols, k, k))
        h, w = model.horizontal, model.vertical
        left[:, 1:] = h  # neighbour (r, c-1) is the left end of edge h[r, c-1]
        right[:, :-1] = np.swapaxes(h, -1, -2)  # neighbour (r, c+1) is the right end of h[r, c]
        up[1:] = w
        down[:-1] = np.swapaxes(w, -1, -2)
        self.unary = np.array(model.unary)
        self.pairs = (left, right, up, down)
        r, c = np.indices((rows, cols))
        self.colours = ((r + c) % 2 == 0, (r + c) % 2 == 1)
        self.rr = np.arange(rows)[:, None]
        self.cc = np.arange(cols)[None, :]
        if k == 2:
            # e(1) - e(0) = A + sum_n B_n x_n, affine in the neighbours' states.
            a = self.unary[..., 1] - self.unary[..., 0]
            slopes = []
            for p in self.pairs:
                a = a + (p[..., 0, 1] - p[..., 0, 0])
                slopes.append((p[..., 1, 1] - p[..., 1, 0]) - (p[..., 0, 1] - p[..., 0, 0]))
            # The four sub-lattices (row parity a, column parity b); colour (a + b) % 2.
            self.sublattices = [
                (
                    i,
                    j,
                    np.ascontiguousarray(a[i::2, j::2], dtype=np.float32),
                    [np.ascontiguousarray(m[i::2, j::2], dtype=np.float32) for m in slopes],
                )
                for i in (0, 1)
                for j in (0, 1)
            ]

    def binary_sublattice_step(
        self, xp: np.ndarray, i: int, j: int, rng: np.random.Generator, free: np.ndarray | None
    ) -> None:
        """K = 2: resample every site (r, c) with r % 2 == i, c % 2 == j at once, in place.

        Works on strided views of the padded state, so it touches only the sites it updates:
        P(x_rc = 1) = 1 / (1 + exp(A + sum_n B_n x_n)), drawn as x = [u (1 + exp(z)) < 1]. The
        arithmetic is float32 (with float32 uniforms): a relative error of about 1e-7 in each
        probability, far below Monte Carlo error, for twice the speed of float64.
        """
        _, _, offset, (b_left, b_right, b_up, b_down) = self.sublattices[2 * i + j]
        rows, cols = self.shape
        rs = slice(1 + i, 1 + rows, 2)
        cs = slice(1 + j, 1 + cols, 2)
        z = b_left * xp[:, rs, j:cols:2]
        z += b_right * xp[:, rs, 2 + j : 2 + cols : 2]
        z += b_up * xp[:, i:rows:2, cs]
        z += b_down * xp[:, 2 + i : 2 + rows : 2, cs]
        z += offset
        with np.errstate(over="ignore"):  # exp(z) = inf means P(x = 1) = 0: still correct
            np.exp(z, out=z)
        z += 1.0
        z *= rng.random(z.shape, dtype=np.float32)
        centre = xp[:, rs, cs]
        if free is None:
            np.less(z, 1.0, out=centre, casting="unsafe")
        else:
            np.copyto(centre, z < 1.0, where=free[i::2, j::2], casting="unsafe")

    @staticmethod
    def neighbours(xp: np.ndarray) -> tuple[np.ndarray, ...]:
        """Views of the left, right, up and down neighbours' states of a padded state array."""
        return (xp[:, 1:-1, :-2], xp[:, 1:-1, 2:], xp[:, :-2, 1:-1], xp[:, 2:, 1:-1])

    def energies(self, xp: np.ndarray) -> np.ndarray:
        """Conditional energies e(k) of every site, ``[n_chains, rows, cols, K]``."""
        e = np.broadcast_to(self.unary, (xp.shape[0], *self.shape, self.k))
        for p, xn in zip(self.pairs, self.neighbours(xp), strict=True):
            e = e + p[self.rr, self.cc, xn]
        return e

    def half_step(self, xp: np.ndarray, update: np.ndarray, rng: np.random.Generator) -> None:
        """Resample, in place, every site of padded ``xp`` where ``update`` ([rows, cols]) is true
        (K > 2; binary grids take :meth:`binary_sublattice_step`)."""
        centre = xp[:, 1:-1, 1:-1]
        u = rng.random((xp.shape[0], *self.shape))
        e = self.energies(xp)
        p = np.exp(-(e - e.min(axis=-1, keepdims=True)))
        cdf = np.cumsum(p, axis=-1)
        new = (cdf < (u * cdf[..., -1])[..., None]).sum(axis=-1)
        np.minimum(new, self.k - 1, out=new)
        np.copyto(centre, new, where=update, casting="unsafe")

    def sweep(
        self,
        xp: np.ndarray,
        rng: np.random.Generator,
        n_sweeps: int,
        free: np.ndarray | None,
        callback: Callback | None = None,
        start: int = 0,
    ) -> None:
        masks = self.colours if free is None else tuple(m & free for m in self.colours)
        for t in range(n_sweeps):
            if self.k == 2:
                for i, j in ((0, 0), (1, 1), (0, 1), (1, 0)):  # black sites, then white
                    self.binary_sublattice_step(xp, i, j, rng, free)
            else:
                for m in masks:
                    self.half_step(xp, m, rng)
            if callback is not None:
                callback(start + t, xp[:, 1:-1, 1:-1])


_KERNELS: weakref.WeakKeyDictionary[GridMRF, _GridKernel] = weakref.WeakKeyDictionary()


def _grid_kernel(model: GridMRF) -> _GridKernel:
    kernel = _KERNELS.get(model)
    if kernel is None:
        kernel = _KERNELS[model] = _GridKernel(model)
    return kernel


def _padded(state: np.ndarray) -> np.ndarray:
    n, rows, cols = state.shape
    xp = np.zeros((n, rows + 2, cols + 2), dtype=state.dtype)
    xp[:, 1:-1, 1:-1] = state
    return xp


def checkerboard_sweep(
    model: GridMRF,
    state: np.ndarray,
    rng: np.random.Generator,
    n_sweeps: int = 1,
    *,
    clamped: np.ndarray | None = None,
    callback: Callback | None = None,
) -> np.ndarray:
    """Advance grid states by ``n_sweeps`` checkerboard Gibbs sweeps, **in place**.

    Parameters
    ----------
    model:
        The grid MRF.
    state:
        Integer array ``[n_chains, rows, cols]`` of site states in ``0..K-1``; it is overwritten
        with the new states and also returned.
    rng:
        The random generator (``np.random.default_rng(seed)``).
    n_sweeps:
        Sweeps to run; each updates all black sites (r + c even) at once, then all white ones.
    clamped:
        Optional boolean ``[rows, cols]``: sites that are never updated (evidence).
    callback:
        Optional ``callback(sweep, state)`` after each sweep (``sweep`` counts from 0); ``state`` is a
        live ``[n_chains, rows, cols]`` view, so copy it to keep it.

    The cost is a handful of numpy operations on ``[n_chains, rows, cols]`` arrays per half-sweep;
    there is no Python loop over sites or chains.
    """
    if not isinstance(model, GridMRF):
        raise TypeError(f"checkerboard_sweep needs a GridMRF; got {type(model).__name__}")
    state = _check_grid_state(model, state)
    _check_count(n_sweeps, "n_sweeps", minimum=0)
    free = None
    if clamped is not None:
        clamped = np.asarray(clamped, dtype=bool)
        if clamped.shape != model.shape:
            raise ValueError(f"clamped must have shape {model.shape}; got {clamped.shape}")
        free = ~clamped
    kernel = _grid_kernel(model)
    xp = _padded(state)
    kernel.sweep(xp, rng, int(n_sweeps), free, callback)
    state[...] = xp[:, 1:-1, 1:-1]
    return state


def _check_grid_state(model: GridMRF, state: np.ndarray) -> np.ndarray:
    if not isinstance(state, np.ndarray) or not np.issubdtype(state.dtype, np.integer):
        raise ValueError("state must be an integer numpy array [n_chains, rows, cols]")
    if state.ndim != 3 or state.shape[1:] != model.shape:
        raise ValueError(
            f"state must have shape [n_chains, {model.shape[0]}, {model.shape[1]}]; "
            f"got {state.shape}"
        )
    if state.size and (state.min() < 0 or state.max() >= model.n_states):
        raise ValueError(f"state values must be in 0..{model.n_states - 1}")
    return state


# -- the generic kernel --------------------------------------------------------------------------
class _GenericKernel:
    """Systematic-scan Gibbs over arbitrary discrete factors, vectorised over chains.

    For each variable i, ``tables[i]`` lists, for every factor touching i, its log table with i's axis
    moved last and the columns of its other variables; the conditional logits of x_i for all chains
    are the sum of the gathered rows ``log phi_c[x_others, :]``.
    """

    def __init__(
        self, factors: Sequence[Factor], variables: tuple[Variable, ...], card: Sequence[int]
    ) -> None:
        col = {v: j for j, v in enumerate(variables)}
        self.variables = variables
        self.card = tuple(card)
        self.has_zeros = has_zeros(factors)
        self.tables: list[list[tuple[np.ndarray, tuple[int, ...]]]] = [[] for _ in variables]
        for f in factors:
            log_t = f.log_values()
            for axis, v in enumerate(f.variables):
                t = np.ascontiguousarray(np.moveaxis(log_t, axis, -1))
                others = tuple(col[u] for u in f.variables if u != v)
                self.tables[col[v]].append((t, others))

    def sweep(self, x: np.ndarray, rng: np.random.Generator, free: Sequence[int]) -> None:
        n = x.shape[0]
        for j in free:
            k = self.card[j]
            logits = np.zeros((n, k))
            for t, others in self.tables[j]:
                logits += t[tuple(x[:, o] for o in others)] if others else t
            if self.has_zeros and np.isneginf(logits.max(axis=1)).any():
                raise ValueError(
                    f"Gibbs sampling: no value of {self.variables[j]!r} has positive probability "
                    "given the rest of the chain's state, so the chain is in a state of "
                    "probability zero; start it from one of positive probability (init)"
                )
            u = rng.random(n)
            if k == 2:
                with np.errstate(over="ignore"):
                    x[:, j] = u * (1.0 + np.exp(logits[:, 0] - logits[:, 1])) < 1.0
            else:
                p = np.exp(logits - logits.max(axis=1, keepdims=True))
                cdf = np.cumsum(p, axis=1)
                x[:, j] = np.minimum((cdf < (u * cdf[:, -1])[:, None]).sum(axis=1), k - 1)


# -- the sampler ---------------------------------------------------------------------------------
def _check_count(value: object, name: str, minimum: int) -> None:
    if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")


def _check_seed(seed: object) -> int | np.random.Generator | None:
    """A seed for ``np.random.default_rng``: None, a non-negative integer or a Generator."""
    if seed is None or isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, int | np.integer) and not isinstance(seed, bool) and seed >= 0:
        return int(seed)
    raise ValueError(
        f"seed must be a non-negative integer, a numpy Generator or None; got {seed!r}"
    )


def _as_model(model: GibbsDistribution | Iterable[Factor]) -> GibbsDistribution:
    if isinstance(model, GibbsDistribution):
        return model
    if isinstance(model, Factor):
        return GibbsDistribution([model])
    return GibbsDistribution(model)


def _initial_state(
    init: np.ndarray | Mapping[Variable, int] | None,
    variables: tuple[Variable, ...],
    card: np.ndarray,
    n_chains: int,
    rng: np.random.Generator,
    dtype: type,
) -> np.ndarray:
    n_vars = len(variables)
    x = (rng.random((n_chains, n_vars)) * card).astype(dtype)
    if init is None:
        return x
    if isinstance(init, Mapping):
        col = {v: j for j, v in enumerate(variables)}
        for v, value in init.items():
            if v not in col:
                raise ValueError(f"init names {v!r}, which is not a variable of the model")
            k = int(card[col[v]])
            if not isinstance(value, int | np.integer) or isinstance(value, bool):
                raise ValueError(
                    f"init value {value!r} of {v!r} is not an integer state 0..{k - 1}"
                )
            if not 0 <= value < k:
                raise ValueError(f"init value {value!r} of {v!r} is outside its range 0..{k - 1}")
            x[:, col[v]] = value
    else:
        a = np.asarray(init)
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"init must be an integer array; got dtype {a.dtype}")
        if a.shape[-1:] != (n_vars,) and a.ndim >= 2:  # a grid [.., rows, cols]
            a = a.reshape(*a.shape[:-2], -1)
        if a.shape not in ((n_vars,), (n_chains, n_vars)):
            raise ValueError(
                f"init must have shape [{n_vars}] or [{n_chains}, {n_vars}] "
                f"(or a grid [rows, cols] / [n_chains, rows, cols]); got {np.shape(init)}"
            )
        if (a < 0).any() or (a >= card).any():  # checked before the cast to a small dtype
            raise ValueError("init has a value outside its variable's range 0..K-1")
        x[...] = a
    return x


def _positive_start(
    factors: Sequence[Factor],
    variables: tuple[Variable, ...],
    x: np.ndarray,
    init: np.ndarray | Mapping[Variable, int] | None,
    evidence: Mapping[Variable, int],
    rng: np.random.Generator,
) -> None:
    """Redraw, in place, the randomly drawn part of every chain's start that has probability
    zero, exactly from P(x_random | x_given) by elimination and backward sampling (a model with
    zeros only: a uniformly random start may break one of its constraints, A = B = C by np.eye
    factors). What the caller gave (an ``init`` array, an ``init`` dict's values, the evidence)
    is kept as it is; such a start of probability zero is refused by the first update."""
    if isinstance(init, Mapping):
        given = {**dict(init), **dict(evidence)}
    elif init is None:
        given = dict(evidence)
    else:
        return  # the whole start is the caller's
    drawn = [v for v in variables if v not in given]
    if not drawn:
        return
    col = {v: j for j, v in enumerate(variables)}
    log_p = np.zeros(x.shape[0])
    with np.errstate(divide="ignore"):
        for f in factors:
            log_p += np.log(f.values[tuple(x[:, col[u]].astype(np.int64) for u in f.variables)])
    bad = np.flatnonzero(np.isneginf(log_p))
    if not bad.size:
        return
    reduced = [f.reduce(given) for f in factors]
    try:
        if log_partition_function(reduced) == -math.inf:
            if isinstance(init, Mapping):
                raise ValueError(
                    f"Gibbs sampling: init {dict(init)} has probability zero"
                    + (f" given the evidence {dict(evidence)}" if evidence else "")
                    + ": no state of the other variables completes it"
                )
            raise zero_probability("Gibbs sampling", evidence)
        draws = forward_sample(reduced, drawn, bad.size, rng)
    except ValueError as err:
        if "too large for exact inference" not in str(err) and "induced width" not in str(err):
            raise
        raise ValueError(
            f"Gibbs sampling: the random start of {bad.size} chain(s) has probability zero, and "
            "the model is too wide to draw one of positive probability exactly; pass init= "
            "with a state of positive probability"
        ) from None
    for i, v in enumerate(drawn):
        x[bad, col[v]] = draws[:, i]


def gibbs_sampling(
    model: GibbsDistribution | Iterable[Factor],
    n_samples: int,
    burn_in: int = 100,
    thin: int = 1,
    evidence: Mapping[Variable, int] | None = None,
    seed: int | np.random.Generator | None = None,
    n_chains: int = 1,
    init: np.ndarray | Mapping[Variable, int] | None = None,
    *,
    method: str = "auto",
    callback: Callback | None = None,
) -> GibbsSamples:
    """Draw ``n_samples`` states per chain from P(x | evidence) by Gibbs sampling.

    Parameters
    ----------
    model:
        A :class:`~pgm.gibbs.GibbsDistribution` (a :class:`~pgm.grid.GridMRF` included) or a sequence
        of factors.
    n_samples:
        Samples kept per chain (>= 1).
    burn_in:
        Sweeps discarded before the first kept sample.
    thin:
        Keep one sample every ``thin`` sweeps after the burn-in.
    evidence:
        ``{variable: value}``: clamped variables (never resampled; their columns are constant).
    seed:
        Seed or generator for ``np.random.default_rng``; the same seed gives the same samples.
    n_chains:
        Independent chains run side by side (vectorised).
    init:
        Initial state: ``None`` (uniformly random), an integer array ``[n_variables]`` or
        ``[n_chains, n_variables]`` (columns follow ``model.variables``; for a grid also
        ``[rows, cols]`` or ``[n_chains, rows, cols]``), or a dict of some variables' values (the rest
        random). Evidence overrides it. In a model with zeros, a chain whose random start has
        probability zero has its random part redrawn exactly from P(x_random | the rest), so the
        chain starts where the model puts mass.
    method:
        ``"auto"`` (checkerboard for a GridMRF, else generic), ``"generic"`` or ``"checkerboard"``.
    callback:
        Optional ``callback(sweep, state)`` called after every sweep, burn-in included (``sweep``
        counts from 0). ``state`` is a live view of the current states, ``[n_chains, rows, cols]``
        on the checkerboard path and ``[n_chains, n_variables]`` on the generic one; copy it to keep
        it. Use it to record images sweep by sweep.

    Returns
    -------
    GibbsSamples
        ``samples[chain, t, j]`` is the state of ``variables[j]`` in the t-th kept sample.

    With two chains or more, of ``R_HAT_MIN_SAMPLES`` = 20 samples or more, it warns
    (RuntimeWarning) when they disagree: when some variable's R-hat (:meth:`GibbsSamples.r_hat`)
    exceeds ``R_HAT_WARN`` = 1.1, as chains stuck in different modes do.
    """
    _check_count(n_samples, "n_samples", 1)
    _check_count(burn_in, "burn_in", 0)
    _check_count(thin, "thin", 1)
    _check_count(n_chains, "n_chains", 1)
    if method not in ("auto", "generic", "checkerboard"):
        raise ValueError(f"method must be 'auto', 'generic' or 'checkerboard'; got {method!r}")
    model = _as_model(model)
    is_grid = isinstance(model, GridMRF)
    if method == "checkerboard" and not is_grid:
        raise ValueError("the checkerboard method needs a GridMRF model")
    use_grid = is_grid and method != "generic"
    variables = model.variables
    card_map = model.cardinalities()
    card = np.array([card_map[v] for v in variables], dtype=np.int64)
    names = None if is_grid else state_names(model.factors)  # a grid has none (and lazy factors)
    evidence = check_evidence(evidence, card_map, names)
    if not use_grid:  # a GridMRF is positive: its evidence always has positive probability
        check_possible(model.factors, evidence, "Gibbs sampling")
    rng = np.random.default_rng(_check_seed(seed))
    k_max = int(card.max())
    dtype = np.int8 if k_max <= 127 else np.int16 if k_max <= 32767 else np.int32
    x = _initial_state(init, variables, card, n_chains, rng, dtype)
    col = {v: j for j, v in enumerate(variables)}
    for v, value in evidence.items():
        x[:, col[v]] = value
    if not use_grid and has_zeros(model.factors):
        _positive_start(model.factors, variables, x, init, evidence, rng)
    out = np.empty((n_chains, n_samples, len(variables)), dtype=dtype)
    grid_shape = model.shape if is_grid else None

    if use_grid:
        kernel = _grid_kernel(model)
        rows, cols = model.shape
        xp = _padded(x.reshape(n_chains, rows, cols))
        free = None
        if evidence:
            free = np.ones((rows, cols), dtype=bool)
            for r, c in evidence:
                free[r, c] = False
        kernel.sweep(xp, rng, burn_in, free, callback)
        for t in range(n_samples):
            kernel.sweep(xp, rng, thin, free, callback, start=burn_in + t * thin)
            out[:, t] = xp[:, 1:-1, 1:-1].reshape(n_chains, -1)
    else:
        kernel_g = _GenericKernel(model.factors, variables, card)
        free_cols = [j for j, v in enumerate(variables) if v not in evidence]
        sweep = 0
        for t in range(-burn_in, n_samples * thin):
            kernel_g.sweep(x, rng, free_cols)
            if callback is not None:
                callback(sweep, x)
            sweep += 1
            if t >= 0 and (t + 1) % thin == 0:
                out[:, t // thin] = x
    result = GibbsSamples(variables, out, tuple(int(k) for k in card), grid_shape, evidence)
    if n_chains >= 2 and n_samples >= R_HAT_MIN_SAMPLES and len(evidence) < len(variables):
        r_hat = result.r_hat()
        worst = max(r_hat, key=r_hat.__getitem__)
        if not r_hat[worst] <= R_HAT_WARN:
            warnings.warn(
                f"Gibbs sampling: the {n_chains} chains disagree (R-hat = {r_hat[worst]:.3g} for "
                f"{worst!r}, above {R_HAT_WARN}): they have not mixed, so the pooled marginals "
                "are not to be trusted; run longer, or the model has modes the sampler does not "
                "cross (GibbsSamples.r_hat() gives every variable's)",
                RuntimeWarning,
                stacklevel=2,
            )
    return result
