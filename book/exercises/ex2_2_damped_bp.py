# %% [markdown]
# # Exercise 2.2 — Damped loopy belief propagation on a frustrated grid
#
# Section 2.4 lists message passing among the ways to do inference without the joint table. For a
# pairwise model P(x) ∝ prod_i exp(u_i(x_i)) prod_{(i,j)} exp(w_ij(x_i, x_j)) on binary variables,
# sum-product BP sends along every directed edge i -> j the message
#
#     m_{i->j}(x_j) ∝ sum_{x_i} exp(u_i(x_i) + w_ij(x_i, x_j)) prod_{k in N(i), k != j} m_{k->i}(x_i),
#
# and the beliefs are b_i(x_i) ∝ exp(u_i(x_i)) prod_{k in N(i)} m_{k->i}(x_i). On a tree this is
# exact. On a graph with loops it is *loopy* BP, and on a **frustrated** grid (couplings of both
# signs, so no assignment satisfies every edge) the parallel updates can oscillate for ever.
# *Damping* mixes each new message with the old one, m <- (1 - d) m_new + d m_old (normalised
# messages, in probability space), and often settles it.
#
# Write one parallel sweep of the damped update, vectorised over all directed edges. The loop
# around it is given. The check runs your BP on a tree (against the exact `pgm.all_marginals`)
# and on a frustrated 3 x 3 spin glass, undamped and with d = 0.5 (against
# `pgm.belief_propagation(..., damping=0.5)`).
#
# Arrays: directed edge k goes from `src[k]` to `dst[k]`, `rev[k]` is the edge going back;
# `log_pair[k, a, b]` = w(x_src = a, x_dst = b); `log_m[k, b]` = log m_{src[k] -> dst[k]}(b),
# normalised so that the messages sum to 1.
#
# Fill in the gaps marked `TODO(student)`: each ends in `raise NotImplementedError`, which your
# code replaces. Then run `python -m book.exercises check 2.2` (or `make exercise N=2.2`).

# %%
# ruff: noqa: F401, F841 - the set-up below is what the TODO(student) gaps will use
import numpy as np


def logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    """log sum exp along ``axis``, without overflow."""
    top = x.max(axis=axis, keepdims=True)
    return np.squeeze(top, axis) + np.log(np.exp(x - top).sum(axis=axis))


# %%
def update_messages(
    log_m: np.ndarray,
    log_unary: np.ndarray,
    log_pair: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    rev: np.ndarray,
    damping: float,
) -> np.ndarray:
    """One parallel sweep: every message from the previous ones, damped; returns new log_m [2E, 2]."""
    incoming = np.zeros_like(log_unary)
    np.add.at(incoming, dst, log_m)  # sum of the logs of every message into each variable
    # TODO(student): for each directed edge k: the cavity log_unary[src] + incoming[src] minus
    # the message that came back along rev[k]; add log_pair and sum out x_src (logsumexp, axis 1);
    # normalise; mix with the old messages in probability space; return the logs.
    raise NotImplementedError("TODO(student): the damped message update")


# %%
def loopy_bp(
    log_unary: np.ndarray,
    edges: np.ndarray,
    log_pair: np.ndarray,
    damping: float = 0.0,
    max_iters: int = 1000,
    tol: float = 1e-10,
) -> tuple[np.ndarray, bool, int]:
    """Beliefs [n, 2], whether the messages converged, and the sweeps run.

    ``edges`` [E, 2] lists each undirected edge (i, j) once with ``log_pair[e, x_i, x_j]``.
    """
    E = len(edges)
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    rev = np.concatenate([np.arange(E, 2 * E), np.arange(E)])
    pair = np.concatenate([log_pair, log_pair.transpose(0, 2, 1)])  # oriented (x_src, x_dst)
    log_m = np.full((2 * E, 2), np.log(0.5))
    converged, sweeps = False, 0
    for sweeps in range(1, max_iters + 1):  # noqa: B007 - returned after the loop
        new = update_messages(log_m, log_unary, pair, src, dst, rev, damping)
        change = np.abs(np.exp(new) - np.exp(log_m)).max()
        log_m = new
        if change < tol:
            converged = True
            break
    incoming = np.zeros_like(log_unary)
    np.add.at(incoming, dst, log_m)
    log_b = log_unary + incoming
    b = np.exp(log_b - log_b.max(axis=1, keepdims=True))
    return b / b.sum(axis=1, keepdims=True), converged, sweeps


# %%
if __name__ == "__main__":
    from book.exercises.checks.ch2 import FRUSTRATED, frustrated_grid

    model = frustrated_grid(**FRUSTRATED)
    for d in (0.0, 0.5):
        beliefs, converged, sweeps = loopy_bp(*model, damping=d)
        print(f"damping {d}: converged {converged} after {sweeps} sweeps")
        print(beliefs[:, 1].round(4))
