"""Internal linear algebra on the successor form of a TabularMDP (no scipy).

* :func:`policy_coo` gives P_pi(s -> s', 1) (Definition 3.9) as coordinate lists, with the rows and
  columns of terminal states removed (the episode has ended there).
* :func:`solve_identity_minus` solves (I - gamma P) x = b, or its transpose, directly: a dense LU
  (``np.linalg.solve``) for small systems and a block-tridiagonal LU for large banded ones (grid
  worlds indexed row-major have bandwidth = number of columns). For a proper policy, I - gamma P is a
  non-singular M-matrix, so block elimination without pivoting between blocks is stable.
* :func:`reaches_terminal` finds the states from which the policy reaches a terminal state.
* :func:`strongly_connected` labels the strongly connected components of a transition graph
  (iterative Tarjan), so that the recurrent classes of a chain can be told from its transient
  states.
"""

from __future__ import annotations

import numpy as np

DENSE_MAX = 2048  # solve densely up to this many states
BLOCK_MAX = 1024  # largest block of the banded solver


def policy_coo(
    next_states: np.ndarray, used_probs: np.ndarray, terminal: np.ndarray, policy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns and values of P_pi restricted to non-terminal states (entries > 0 only).

    ``next_states``, ``used_probs`` [S, A, K] and ``terminal`` [S] are a TabularMDP's arrays.
    """
    S, A, K = next_states.shape
    w = policy[:, :, None] * used_probs  # [S, A, K]; zero on terminal rows already
    rows = np.broadcast_to(np.arange(S)[:, None, None], (S, A, K))
    keep = (w > 0) & ~terminal[next_states]
    return rows[keep], next_states[keep], w[keep]


def reaches_terminal(terminal: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Boolean [S]: states from which some terminal state is reached with positive probability.

    ``rows, cols`` are the positive entries of the full P_pi (terminal columns included).
    Frontier propagation, one vectorised pass per step of graph distance.
    """
    S = terminal.shape[0]
    reach = terminal.copy()
    while True:
        hit = np.bincount(rows, weights=reach[cols], minlength=S) > 0
        new = reach | hit
        if np.array_equal(new, reach):
            return reach
        reach = new


def strongly_connected(n: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Component label [n] of each node of the directed graph with edges rows[i] -> cols[i].

    Tarjan's algorithm on an explicit stack (no recursion limit), linear in nodes plus edges.
    Labels are 0, 1, ... in the order components are completed, so every edge between two
    components goes from a higher label to a lower one or the same (reverse topological order).
    """
    order = np.argsort(rows, kind="stable")
    succ = np.asarray(cols)[order]
    start = np.searchsorted(np.asarray(rows)[order], np.arange(n + 1))
    index = np.full(n, -1, dtype=np.int64)
    low = np.zeros(n, dtype=np.int64)
    on_stack = np.zeros(n, dtype=bool)
    label = np.full(n, -1, dtype=np.int64)
    stack: list[int] = []
    counter = n_labels = 0
    for root in range(n):
        if index[root] >= 0:
            continue
        work = [(root, int(start[root]))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack[root] = True
        while work:
            v, i = work[-1]
            if i < start[v + 1]:
                work[-1] = (v, i + 1)
                w = int(succ[i])
                if index[w] < 0:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack[w] = True
                    work.append((w, int(start[w])))
                elif on_stack[w]:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
            if low[v] == index[v]:
                while True:
                    w = stack.pop()
                    on_stack[w] = False
                    label[w] = n_labels
                    if w == v:
                        break
                n_labels += 1
    return label


def solve_identity_minus(
    n: int,
    rows: np.ndarray,
    cols: np.ndarray,
    vals: np.ndarray,
    gamma: float,
    b: np.ndarray,
    transpose: bool = False,
) -> np.ndarray:
    """Solve (I - gamma P) x = b (or (I - gamma P)^T x = b) for P given as coordinates."""
    if transpose:
        rows, cols = cols, rows
    coef = -gamma * vals
    if n <= DENSE_MAX:
        M = np.eye(n)
        np.add.at(M, (rows, cols), coef)
        return np.linalg.solve(M, b)
    bw = int(np.abs(rows - cols).max()) if rows.size else 0
    bsz = max(bw, 1)
    if bsz > BLOCK_MAX:
        raise ValueError(
            f"linear policy evaluation: {n} states with bandwidth {bw} is too large for the direct "
            "solver (dense up to 2048 states, banded up to bandwidth 1024); use method='iterative'"
        )
    return _block_tridiagonal_solve(n, rows, cols, coef, b, bsz)


def _block_tridiagonal_solve(n, rows, cols, coef, b, bsz):
    """Block LU (Thomas algorithm on b x b blocks) of I + sparse(coef)."""
    nb = -(-n // bsz)
    N = nb * bsz
    rhs = np.zeros(N)
    rhs[:n] = b
    rb = rows // bsz
    order = np.argsort(rb, kind="stable")
    rows, cols, coef, rb = rows[order], cols[order], coef[order], rb[order]
    starts = np.searchsorted(rb, np.arange(nb + 1))
    eye = np.eye(bsz)

    def blocks(i):
        """The sub-diagonal block as coordinates (it is sparse), the diagonal and upper as dense."""
        lo, hi = starts[i], starts[i + 1]
        r, c, v = rows[lo:hi] - i * bsz, cols[lo:hi], coef[lo:hi]
        off = c // bsz - i
        sel = off == -1
        lower = (r[sel], c[sel] - (i - 1) * bsz, v[sel])
        D = eye.copy()
        sel = off == 0
        np.add.at(D, (r[sel], c[sel] - i * bsz), v[sel])
        U = np.zeros((bsz, bsz))
        sel = off == 1
        np.add.at(U, (r[sel], c[sel] - (i + 1) * bsz), v[sel])
        return lower, D, U

    Cs = []
    ys = []
    C_prev = y_prev = None
    for i in range(nb):
        (lr, lc, lv), D, U = blocks(i)
        y = rhs[i * bsz : (i + 1) * bsz].copy()
        if i > 0 and lr.size:
            # D <- D - L C_prev and y <- y - L y_prev, with L sparse
            if np.unique(lr).size == lr.size:  # one entry per row (grid worlds): O(b^2)
                D[lr] -= lv[:, None] * C_prev[lc]
                y[lr] -= lv * y_prev[lc]
            else:
                L = np.zeros((bsz, bsz))
                np.add.at(L, (lr, lc), lv)
                D -= L @ C_prev
                y -= L @ y_prev
        sol = np.linalg.solve(D, np.column_stack([U, y]))
        C_prev, y_prev = sol[:, :bsz], sol[:, bsz]
        Cs.append(C_prev)
        ys.append(y_prev)
    x = np.empty(N)
    x_next = ys[-1]
    x[(nb - 1) * bsz :] = x_next
    for i in range(nb - 2, -1, -1):
        x_next = ys[i] - Cs[i] @ x_next
        x[i * bsz : (i + 1) * bsz] = x_next
    return x[:n]
