"""Numba-compiled CPU kernels for the hot loops of the flocking step (issue 12).

A step of a small flock is a few hundred tiny tensor operations, and on a CPU each costs a few
microseconds of dispatch however little it computes. These kernels do the same arithmetic as the
torch code in plain loops over environments, bodies and pairs, compiled by Numba to machine code:
one call per step instead of hundreds of operations, and only the pairs that can touch are visited.

==================  ============================================  ===============================
kernel              the torch code it equals                       used by
==================  ============================================  ===============================
`world_step`        `World._run_packed` (integration, contacts,   ``World.step`` when
                    walls, target, collision flags)                ``World.compiled`` (CPU default)
`lidar_cast`        `flocking.sensors._cast` (ray casting)         ``flocking.sensors._lidar``
`pair_distances`    `geometry.distances` and `neighbourhoods`     ``FlockingEnv._distances``
`simple_potentials` `SimpleReward`'s potentials and LIDAR hits     ``SimpleReward.terms``
`pairwise_means`    `energies._pairwise_terms`, averaged over N_i  ``energies.local_energy_terms``
`neighbourhood`     the neighbour slots of the observation        ``FlockingEnv._observe``
`unary_terms`       `energies._unary_terms`: ψ_t, ψ_k, ψ_c, ψ_o, ψ_b  ``energies.local_energy_terms``
`discrete_actions`  `FlockingEnv._accelerations` (discrete) and    ``FlockingEnv.step``
                    the one-hot A_j table
==================  ============================================  ===============================

Each kernel applies the same float operations in the same order as the torch code it replaces, in
the state's dtype. One thing differs: torch's vectorised float32 ``sqrt`` (and the LIDAR's matrix
product) is not always correctly rounded, while the compiled code's is, so float32 results agree
with the torch path to within a few ulps rather than bit for bit (tests/flocking/test_kernels.py
compares them over random and crowded states). In float64 both are exact IEEE arithmetic, and the
world kernel equals the scalar-loop oracle of tests/flocking/test_pinned_world.py.

The kernels run on CPU tensors only; on another device (CUDA), and for inputs that need gradients,
the torch code runs (`usable`). They are compiled on first use and cached on disk (Numba's
``cache=True``, beside this file or in the user's cache folder): about 10 s for all of them the
first time on this 2-core machine, under a second for each later process. Setting the environment
variable ``GIBBS_MARL_NO_NUMBA=1`` switches them off everywhere (`available`).
"""

from __future__ import annotations

import os

import numpy as np

__all__ = [
    "WORLD_CONSTANTS",
    "available",
    "usable",
    "discrete_actions",
    "lidar_cast",
    "neighbourhood",
    "pair_distances",
    "pairwise_means",
    "simple_potentials",
    "unary_terms",
    "world_step",
]

try:  # pragma: no cover - exercised by the import itself
    import numba as _nb
except ImportError:  # pragma: no cover - numba is a dependency; kept for a broken install
    _nb = None


def available() -> bool:
    """True when the kernels can run: Numba imports and ``GIBBS_MARL_NO_NUMBA`` is not set."""
    return _nb is not None and os.environ.get("GIBBS_MARL_NO_NUMBA", "") in ("", "0")


def usable(*tensors) -> bool:
    """Whether the kernels can take these tensors: `available`, all on CPU, none needing gradients
    (a kernel's result has no autograd history), and the floating ones of one dtype (the kernels
    compute in it). The callers' default when ``compiled`` is None."""
    if not available():
        return False
    floats = {t.dtype for t in tensors if t.is_floating_point()}
    return (
        len(floats) <= 1
        and all(t.device.type == "cpu" for t in tensors)
        and not any(t.requires_grad for t in tensors)
    )


def _jit(fn):
    if _nb is None:  # pragma: no cover
        return fn
    return _nb.njit(cache=True, nogil=True)(fn)


# Positions in the constants vector of `world_step` (all in the state's dtype, so float32 state
# is computed in float32 exactly as torch does with Python-float scalars).
WORLD_CONSTANTS = (
    "keep",  # 1 − drag
    "h",  # substep length dt / substeps
    "two_r",  # 2r: robot–robot contact distance
    "r_plus_R",  # r + R: robot–obstacle contact distance
    "hit_rr",  # (2r + collision_tolerance)²: a robot–robot collision flag
    "hit_ro",  # (r + R + collision_tolerance)²
    "deep_rr0",  # (2r)²: an overlap on the first pass
    "deep_ro0",  # (r + R)²
    "deep_rr",  # (2r − overlap_tolerance)²: an overlap worth another pass
    "deep_ro",  # (r + R − overlap_tolerance)²
    "eps",  # 1e-9: smallest distance divided by
    "wall",  # L − r: the robots' wall
    "target_wall",  # L: the target's wall
    "target_dvx",  # the target's velocity increment per substep, x
    "target_dvy",  # ... y
    "max_speed",  # the speed cap, or −1 for none
    "zero",
    "one",
    "half",
)
_C = {name: k for k, name in enumerate(WORLD_CONSTANTS)}
KEEP, H, TWO_R, R_PLUS_R, HIT_RR, HIT_RO = (_C[n] for n in WORLD_CONSTANTS[:6])
DEEP_RR0, DEEP_RO0, DEEP_RR, DEEP_RO, EPS, WALL = (_C[n] for n in WORLD_CONSTANTS[6:12])
TARGET_WALL, TARGET_DVX, TARGET_DVY, MAX_SPEED, ZERO, ONE, HALF = (
    _C[n] for n in WORLD_CONSTANTS[12:]
)


@_jit
def _stop(x, v, limit, zero):
    """The wall rule of `flocking.world._stop`: no velocity out through a wall the body touches."""
    if abs(x) >= limit and x * v > zero:
        return zero
    return v


@_jit
def _cap(vx, vy, c):
    """`World._speed_cap_packed` of one body: v · min(1, max_speed / |v|) (as torch: (1/|v|)·vmax)."""
    vmax = c[MAX_SPEED]
    if vmax < c[ZERO]:
        return vx, vy
    scale = min((c[ONE] / max(np.sqrt(vx * vx + vy * vy), c[EPS])) * vmax, c[ONE])
    return vx * scale, vy * scale


@_jit
def _pairs(p, obstacles, budget, reach_rr, reach_ro, prune, rr, ro, rr_start, ro_start, fill):
    """Count (``fill=False``: into ``rr_start[e + 1]``, ``ro_start[e + 1]``) or write the pairs."""
    E, N = p.shape[0], p.shape[1]
    O = obstacles.shape[1]
    for e in range(E):
        lim_r = (reach_rr + 2.0 * budget[e]) ** 2 + 1e-4
        lim_o = (reach_ro + budget[e]) ** 2 + 1e-4
        nr = rr_start[e] if fill else 0
        no = ro_start[e] if fill else 0
        for i in range(N):
            xi, yi = float(p[e, i, 0]), float(p[e, i, 1])
            for j in range(i + 1, N):
                dx, dy = xi - float(p[e, j, 0]), yi - float(p[e, j, 1])
                if not prune or dx * dx + dy * dy < lim_r:
                    if fill:
                        rr[nr, 0] = i
                        rr[nr, 1] = j
                    nr += 1
            for k in range(O):
                dx, dy = xi - float(obstacles[e, k, 0]), yi - float(obstacles[e, k, 1])
                if not prune or dx * dx + dy * dy < lim_o:
                    if fill:
                        ro[no, 0] = i
                        ro[no, 1] = k
                    no += 1
        if not fill:
            rr_start[e + 1] = nr
            ro_start[e + 1] = no


@_jit
def _candidates(p, v, a, obstacles, dt, reach_rr, reach_ro, slack, prune):
    """The pairs a step examines, as `World.step` plans them (see its docstring).

    With ``prune``, robot pairs within 2r + tol + 2·D_e + s and robot–obstacle pairs within
    r + R + tol + D_e + s/2 of the start, D_e = dt · max_i (|v_i| + dt·|a_i|) (velocities after drag)
    — the same superset test as `flocking.geometry.near_mask` (reach² + 1e-4), in float64 — and the
    budget D_e + s/2 each robot must stay within; without, every pair and no budget (inf). Pairs
    are in CSR form per environment, ordered (i, j) with i < j and (i, k), so each robot meets its
    partners in increasing index, as the torch code's candidate slots are ordered.
    """
    E, N = p.shape[0], p.shape[1]
    D = np.zeros(E)
    if prune:
        for e in range(E):
            best = 0.0
            for i in range(N):
                vx, vy = float(v[e, i, 0]), float(v[e, i, 1])
                ax, ay = float(a[e, i, 0]), float(a[e, i, 1])
                best = max(best, np.sqrt(vx * vx + vy * vy) + dt * np.sqrt(ax * ax + ay * ay))
            D[e] = dt * best
    rr_start = np.zeros(E + 1, np.int64)
    ro_start = np.zeros(E + 1, np.int64)
    rr = np.empty((0, 2), np.int32)
    ro = np.empty((0, 2), np.int32)
    _pairs(p, obstacles, D, reach_rr, reach_ro, prune, rr, ro, rr_start, ro_start, False)
    for e in range(E):
        rr_start[e + 1] += rr_start[e]
        ro_start[e + 1] += ro_start[e]
    rr = np.empty((rr_start[E], 2), np.int32)
    ro = np.empty((ro_start[E], 2), np.int32)
    _pairs(p, obstacles, D, reach_rr, reach_ro, prune, rr, ro, rr_start, ro_start, True)
    budget = np.full(E, np.inf)
    if prune:
        for e in range(E):
            budget[e] = D[e] + slack / 2
    return rr, rr_start, ro, ro_start, budget


@_jit
def world_step(
    p, v, a, obstacles, tp, tv, c, substeps, iterations, dt, reach_rr, reach_ro, slack, prune,
    hit_r, hit_o,
):  # fmt: skip
    """One step of `World._run_packed`, in place on ``p``, ``v`` [E, N, 2] and ``tp``, ``tv`` [E, 2].

    ``a`` [E, N, 2] are the accelerations, ``obstacles`` [E, O, 2] the obstacle centres, ``c`` the
    `WORLD_CONSTANTS` in the state's dtype; ``hit_r`` / ``hit_o`` [E, N] bool receive the collision
    flags. ``reach_rr`` = 2r + tol + s and ``reach_ro`` = r + R + tol + s/2 (float64) set the
    pruning (`_candidates`). Returns False when a robot left its displacement budget: the state is
    then partly advanced and the caller redoes the step with ``prune=False`` (every pair).

    Per substep: v ← cap(v + a·h), p ← clamp(p + v·h) for robots and target; then up to
    ``iterations`` Jacobi passes of robot pairs, robot–obstacle pairs and walls, stopping at the
    first pass that finds no overlap deeper than the pass's slop anywhere (0 on the first pass,
    ``overlap_tolerance`` after), exactly as the torch code decides over the whole batch; then no
    velocity out through a wall. An environment where a pass found no overlap at all is left out of
    the later passes of that substep: they cannot change it (its state is what that pass found).
    """
    E, N = p.shape[0], p.shape[1]
    zero, one, half = c[ZERO], c[ONE], c[HALF]
    keep, h, wall, twall = c[KEEP], c[H], c[WALL], c[TARGET_WALL]
    two_r, r_plus_R, eps = c[TWO_R], c[R_PLUS_R], c[EPS]
    for e in range(E):
        for i in range(N):
            hit_r[e, i] = False
            hit_o[e, i] = False
            v[e, i, 0] = keep * v[e, i, 0]
            v[e, i, 1] = keep * v[e, i, 1]
        tv[e, 0] = keep * tv[e, 0]
        tv[e, 1] = keep * tv[e, 1]
    rr, rr_start, ro, ro_start, budget = _candidates(
        p, v, a, obstacles, dt, reach_rr, reach_ro, slack, prune
    )
    p0 = p.copy()
    q = np.empty_like(p)  # centres and velocities during a pass
    u = np.empty_like(v)
    s = np.zeros_like(p)  # summed pushes of a pass
    w = np.zeros_like(v)  # summed velocity corrections
    active = np.empty(E, np.bool_)
    touched = np.empty(E, np.bool_)
    passes = max(iterations, 1)
    resolve = iterations > 0
    pushed = False
    for _ in range(substeps):
        for e in range(E):
            for i in range(N):
                vx, vy = _cap(v[e, i, 0] + a[e, i, 0] * h, v[e, i, 1] + a[e, i, 1] * h, c)
                v[e, i, 0] = vx
                v[e, i, 1] = vy
                p[e, i, 0] = min(max(p[e, i, 0] + vx * h, -wall), wall)
                p[e, i, 1] = min(max(p[e, i, 1] + vy * h, -wall), wall)
            vx, vy = _cap(tv[e, 0] + c[TARGET_DVX], tv[e, 1] + c[TARGET_DVY], c)
            x = min(max(tp[e, 0] + vx * h, -twall), twall)
            y = min(max(tp[e, 1] + vy * h, -twall), twall)
            tp[e, 0] = x
            tp[e, 1] = y
            tv[e, 0] = _stop(x, vx, twall, zero)
            tv[e, 1] = _stop(y, vy, twall, zero)
            active[e] = rr_start[e + 1] > rr_start[e] or ro_start[e + 1] > ro_start[e]
        for it in range(passes):
            first = it == 0
            deep_rr = c[DEEP_RR0] if first else c[DEEP_RR]
            deep_ro = c[DEEP_RO0] if first else c[DEEP_RO]
            # robots: every pair once, each robot's partners in increasing index (Jacobi)
            deep = False
            for e in range(E):
                if not active[e]:
                    continue
                touched[e] = False
                for i in range(N):
                    s[e, i, 0] = zero
                    s[e, i, 1] = zero
                    w[e, i, 0] = zero
                    w[e, i, 1] = zero
                for m in range(rr_start[e], rr_start[e + 1]):
                    i, j = rr[m, 0], rr[m, 1]
                    dx = p[e, i, 0] - p[e, j, 0]  # d_ij = p_i − p_j
                    dy = p[e, i, 1] - p[e, j, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < c[HIT_RR]:  # an overlap lies within this
                        if first:
                            hit_r[e, i] = True
                            hit_r[e, j] = True
                        if d2 < deep_rr:
                            deep = True
                        dist = np.sqrt(d2)
                        overlap = max(two_r - dist, zero)
                        if overlap > zero:
                            touched[e] = True
                            inv = one / max(dist, eps)
                            nx = dx * inv if dist > eps else one  # coincident: the smaller to +x
                            ny = dy * inv
                            rx = v[e, i, 0] - v[e, j, 0]
                            ry = v[e, i, 1] - v[e, j, 1]
                            wn = min(rx * nx + ry * ny, zero)
                            # robot j sees d_ji = −d_ij: the same terms negated, exactly
                            s[e, i, 0] += overlap * nx
                            s[e, i, 1] += overlap * ny
                            w[e, i, 0] += wn * nx
                            w[e, i, 1] += wn * ny
                            s[e, j, 0] -= overlap * nx
                            s[e, j, 1] -= overlap * ny
                            w[e, j, 0] -= wn * nx
                            w[e, j, 1] -= wn * ny
            moved = resolve and deep
            for e in range(E):
                if not active[e]:
                    continue
                for i in range(N):
                    if moved:
                        q[e, i, 0] = p[e, i, 0] + half * s[e, i, 0]
                        q[e, i, 1] = p[e, i, 1] + half * s[e, i, 1]
                        u[e, i, 0] = v[e, i, 0] - half * w[e, i, 0]
                        u[e, i, 1] = v[e, i, 1] - half * w[e, i, 1]
                    else:
                        q[e, i, 0] = p[e, i, 0]
                        q[e, i, 1] = p[e, i, 1]
                        u[e, i, 0] = v[e, i, 0]
                        u[e, i, 1] = v[e, i, 1]
                    s[e, i, 0] = zero
                    s[e, i, 1] = zero
                    w[e, i, 0] = zero
                    w[e, i, 1] = zero
            # obstacles, on the centres the robot pass left (obstacles win over robots)
            deep = False
            for e in range(E):
                if not active[e]:
                    continue
                for m in range(ro_start[e], ro_start[e + 1]):
                    i, k = ro[m, 0], ro[m, 1]
                    dx = q[e, i, 0] - obstacles[e, k, 0]  # d_io = p_i − o
                    dy = q[e, i, 1] - obstacles[e, k, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < c[HIT_RO]:
                        if first:
                            hit_o[e, i] = True
                        if d2 < deep_ro:
                            deep = True
                        dist = np.sqrt(d2)
                        overlap = max(r_plus_R - dist, zero)
                        if overlap > zero:
                            touched[e] = True
                            inv = one / max(dist, eps)
                            nx = dx * inv if dist > eps else one
                            ny = dy * inv
                            wn = min(u[e, i, 0] * nx + u[e, i, 1] * ny, zero)
                            s[e, i, 0] += overlap * nx
                            s[e, i, 1] += overlap * ny
                            w[e, i, 0] += wn * nx
                            w[e, i, 1] += wn * ny
            if resolve and deep:
                moved = True
                for e in range(E):
                    if not active[e]:
                        continue
                    for i in range(N):
                        q[e, i, 0] = q[e, i, 0] + s[e, i, 0]
                        q[e, i, 1] = q[e, i, 1] + s[e, i, 1]
                        u[e, i, 0] = u[e, i, 0] - w[e, i, 0]
                        u[e, i, 1] = u[e, i, 1] - w[e, i, 1]
            if not moved:
                break  # flags only, or nothing overlaps any more
            pushed = True
            for e in range(E):  # walls last: they win over both
                if not active[e]:
                    continue
                for i in range(N):
                    x = min(max(q[e, i, 0], -wall), wall)
                    y = min(max(q[e, i, 1], -wall), wall)
                    p[e, i, 0] = x
                    p[e, i, 1] = y
                    v[e, i, 0] = _stop(x, u[e, i, 0], wall, zero)
                    v[e, i, 1] = _stop(y, u[e, i, 1], wall, zero)
                active[e] = touched[e]
        for e in range(E):
            for i in range(N):
                v[e, i, 0] = _stop(p[e, i, 0], v[e, i, 0], wall, zero)
                v[e, i, 1] = _stop(p[e, i, 1], v[e, i, 1], wall, zero)
        if prune and pushed:  # free flight keeps every robot within budget; pushes may not
            for e in range(E):
                b2 = budget[e] * budget[e]
                for i in range(N):
                    mx = float(p[e, i, 0]) - float(p0[e, i, 0])
                    my = float(p[e, i, 1]) - float(p0[e, i, 1])
                    if mx * mx + my * my > b2:
                        return False
    return True


@_jit
def lidar_cast(
    origins, centres, radius2, directions, max_range, ray_start, first_self, reach2, out
):
    """`flocking.sensors._cast`: the readings ``out`` [E, N, L] of rays from ``origins`` [E, N, 2].

    ``centres`` [E, M, 2] are circles of squared radius ``radius2`` [M] (in the state's dtype, the
    float32 of the float64 square as `_cast` makes it); ``first_self`` ≥ 0 marks robot i as circle
    ``first_self + i`` (never seen by itself), −1 for none. ``reach2`` [M] (float64) is the superset
    test of `near_mask`, (ray_start + max_range + R_m)² + 1e-4. For each ray e_k and circle, with
    u = c − p_i and b = u·e_k: h² = R² − (|u|² − b²); the ray hits when h² ≥ 0 and b + h ≥ s, at
    clamp(b − h − s, 0, max_range); a reading is the nearest hit, max_range when none.
    """
    E, N = origins.shape[0], origins.shape[1]
    M = centres.shape[1]
    L = directions.shape[0]
    zero = max_range - max_range  # 0 in the state's dtype (max_range is given in it)
    for e in range(E):
        for i in range(N):
            for k in range(L):
                out[e, i, k] = max_range
            px, py = origins[e, i, 0], origins[e, i, 1]
            for m in range(M):
                if first_self >= 0 and m == first_self + i:
                    continue
                ux = centres[e, m, 0] - px
                uy = centres[e, m, 1] - py
                fx, fy = float(ux), float(uy)
                if fx * fx + fy * fy >= reach2[m]:
                    continue
                uu = ux * ux + uy * uy
                r2 = radius2[m]
                for k in range(L):
                    b = ux * directions[k, 0] + uy * directions[k, 1]
                    h2 = r2 - (uu - b * b)
                    if h2 >= zero:
                        hh = np.sqrt(h2)
                        if b + hh >= ray_start:
                            reading = min(max(b - hh - ray_start, zero), max_range)
                            if reading < out[e, i, k]:
                                out[e, i, k] = reading


@_jit
def pair_distances(p, interaction_range, dist, neighbours):
    """`flocking.geometry.distances` and `neighbourhoods` of ``p`` [E, N, 2] in one pass.

    dist[e, i, j] = |p_j − p_i| (from the coordinate differences, as `distances` computes it;
    0 on the diagonal) and neighbours[e, i, j] = dist < d_in for j ≠ i (``interaction_range`` in
    the state's dtype). Each pair is computed once: |p_j − p_i| and |p_i − p_j| are the same float.
    """
    E, N = p.shape[0], p.shape[1]
    for e in range(E):
        for i in range(N):
            dist[e, i, i] = p[e, i, 0] - p[e, i, 0]  # 0 in the state's dtype
            neighbours[e, i, i] = False
            for j in range(i + 1, N):
                dx = p[e, j, 0] - p[e, i, 0]
                dy = p[e, j, 1] - p[e, i, 1]
                d = np.sqrt(dx * dx + dy * dy)
                dist[e, i, j] = d
                dist[e, j, i] = d
                near = d < interaction_range
                neighbours[e, i, j] = near
                neighbours[e, j, i] = near


@_jit
def simple_potentials(p, target, dist, lidar, desired, tolerance, to_target, spacing, hits):
    """The per-robot parts of `flocking.rewards.SimpleReward`, in one pass.

    to_target[e, i] = |p_i − p_c|; spacing[e, i] = Σ_{j≠i} (d_ij − d_r)², summed in increasing j
    as torch sums a row; hits[e, i] = #{l : |o_il| < tol} (``desired`` = d_r and ``tolerance`` in
    the state's dtype).
    """
    E, N = p.shape[0], p.shape[1]
    L = lidar.shape[2]
    for e in range(E):
        tx, ty = target[e, 0], target[e, 1]
        for i in range(N):
            dx = p[e, i, 0] - tx
            dy = p[e, i, 1] - ty
            to_target[e, i] = np.sqrt(dx * dx + dy * dy)
            total = desired - desired  # 0 in the state's dtype
            for j in range(N):
                if j != i:
                    err = dist[e, i, j] - desired
                    total += err * err
            spacing[e, i] = total
            count = 0
            for k in range(L):
                if abs(lidar[e, i, k]) < tolerance:
                    count += 1
            hits[e, i] = count


@_jit
def neighbourhood(p, v, dist, neighbours, blank, mask, index, slot, rel):
    """The neighbour slots of `FlockingEnv._observe` (``observations="neighbourhood"``), filled.

    For robot i of environment e, the K = ``mask.shape[2]`` nearest j ∈ N_i (``neighbours``
    [E, N, N] bool, by ``dist`` [E, N, N]; ties to the lower index, as a sort of (d_ij, j)) take the
    slots in order: ``mask`` True, ``index`` j, ``slot`` the flat row e·N + j, ``rel``
    (p_j − p_i, v_j − v_i); the slots left get False, −1, ``blank`` (the zero row E·N of the
    actions table, which the caller gathers with one ``index_select``) and zeros.
    """
    E, N = p.shape[0], p.shape[1]
    K = mask.shape[2]
    near_d = np.empty(N, dist.dtype)
    near_j = np.empty(N, np.int64)
    for e in range(E):
        for i in range(N):
            n = 0
            for j in range(N):  # insertion in (d, j) order: j grows, so ties keep the lower j first
                if neighbours[e, i, j] and j != i:
                    d = dist[e, i, j]
                    m = n
                    while m > 0 and near_d[m - 1] > d:
                        near_d[m] = near_d[m - 1]
                        near_j[m] = near_j[m - 1]
                        m -= 1
                    near_d[m] = d
                    near_j[m] = j
                    n += 1
            for k in range(K):
                if k < n:
                    j = near_j[k]
                    mask[e, i, k] = True
                    index[e, i, k] = j
                    slot[e, i, k] = e * N + j
                    rel[e, i, k, 0] = p[e, j, 0] - p[e, i, 0]
                    rel[e, i, k, 1] = p[e, j, 1] - p[e, i, 1]
                    rel[e, i, k, 2] = v[e, j, 0] - v[e, i, 0]
                    rel[e, i, k, 3] = v[e, j, 1] - v[e, i, 1]
                else:
                    mask[e, i, k] = False
                    index[e, i, k] = -1
                    slot[e, i, k] = blank
                    for c in range(4):
                        rel[e, i, k, c] = 0.0  # stored in rel's dtype: exactly 0


@_jit
def pairwise_means(p, v, neighbours, c_p1, minus_c_p2, d_r, c_v, tiny, psi_d, psi_v):
    """`flocking.energies.local_energy_terms`' pairwise terms: the means over N_i of ψ_d and ψ_v.

    With p_ji, v_ji and s = max(|p_ji|², tiny): ψ_d = c_p1·expm1(−c_p2·(√s − d_r))² − c_p1 and
    ψ_v = c_v·max(0, −(v_ji·p_ji)/s), as `flocking.energies._pairwise_terms` computes them; each
    summed over j ∈ N_i in increasing j and divided by max(|N_i|, 1) (all scalars in the state's
    dtype; ``minus_c_p2`` = −c_p2).
    """
    E, N = p.shape[0], p.shape[1]
    zero = c_p1 - c_p1
    for e in range(E):
        for i in range(N):
            count = 0
            sd = zero
            sv = zero
            for j in range(N):
                if neighbours[e, i, j]:
                    dx = p[e, j, 0] - p[e, i, 0]
                    dy = p[e, j, 1] - p[e, i, 1]
                    dvx = v[e, j, 0] - v[e, i, 0]
                    dvy = v[e, j, 1] - v[e, i, 1]
                    sq = max(dx * dx + dy * dy, tiny)
                    well = np.expm1(minus_c_p2 * (np.sqrt(sq) - d_r))
                    sd += c_p1 * well * well - c_p1
                    closing = -(dvx * dx + dvy * dy) / sq
                    sv += c_v * max(closing, zero)
                    count += 1
            n = max(count, 1)
            psi_d[e, i] = sd / n
            psi_v[e, i] = sv / n


@_jit
def unary_terms(p, v, target, target_v, a, lidar, cos_k, sin_k, c, out):
    """`flocking.energies._unary_terms` in one pass: ``out[0..4]`` = ψ_t, ψ_k, ψ_c, ψ_o, ψ_b [E, N].

    ``c`` holds, in the state's dtype: c_t1, c_t2, c_k, c_c, c_o1, −c_o2, d_or, c_b, tiny, the
    LIDAR range and the ray start. As the tensor code: ψ_t = c_t1·(|p_i − p_c| − c_t2);
    ψ_k = c_k·|v_i − v_c|²; ψ_c = c_c·|a_i|²; with d_oi the shortest reading (its first ray k* on
    ties, as ``min`` picks it): ψ_o = c_o1·expm1(−c_o2·min(0, d_oi − d_or))² and, with
    p_oi = (d_oi + s)·e_k*, ψ_b = c_b·max(0, v_i·p_oi / max(|p_oi|², tiny)) where d_oi < range,
    else 0. ``cos_k``, ``sin_k`` [L] are cos and sin of the ray angles.
    """
    E, N = p.shape[0], p.shape[1]
    L = lidar.shape[2]
    c_t1, c_t2, c_k, c_cc, c_o1, minus_c_o2, d_or, c_b, tiny, reach_max, ray_start = (
        c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10],
    )  # fmt: skip
    zero = c_t1 - c_t1
    for e in range(E):
        for i in range(N):
            dx = p[e, i, 0] - target[e, 0]
            dy = p[e, i, 1] - target[e, 1]
            out[0, e, i] = c_t1 * (np.sqrt(dx * dx + dy * dy) - c_t2)
            ex = v[e, i, 0] - target_v[e, 0]
            ey = v[e, i, 1] - target_v[e, 1]
            out[1, e, i] = c_k * (ex * ex + ey * ey)
            out[2, e, i] = c_cc * (a[e, i, 0] * a[e, i, 0] + a[e, i, 1] * a[e, i, 1])
            best = lidar[e, i, 0]
            ray = 0
            for k in range(1, L):
                if lidar[e, i, k] < best:
                    best = lidar[e, i, k]
                    ray = k
            well = np.expm1(minus_c_o2 * min(best - d_or, zero))
            out[3, e, i] = c_o1 * well * well
            psi_b = zero
            if best < reach_max:
                reach = best + ray_start
                ox = cos_k[ray] * reach
                oy = sin_k[ray] * reach
                closing = (v[e, i, 0] * ox + v[e, i, 1] * oy) / max(ox * ox + oy * oy, tiny)
                psi_b = c_b * max(closing, zero)
            out[4, e, i] = psi_b


@_jit
def discrete_actions(idx, table, v, target_v, acc, one_hot):
    """`FlockingEnv`'s discrete actions: accelerations and the one-hot rows, in one pass.

    ``idx`` [E, N] are action indices into A_i = A_i,d ∪ A_i,c: below m·l (``table`` [m·l, 2])
    the acceleration M_q·e_k; m·l brakes (a = −v_i); m·l + 1 matches the target (a = v_c − v_i).
    ``acc`` [E, N, 2] receives them; ``one_hot`` [E·N + 1, |A|] the rows e·N + i = the one-hot of
    the action taken, and the last row zeros (the observation's empty slot). Returns False, with
    nothing promised about the outputs, when an index lies outside [0, |A|).
    """
    E, N = idx.shape[0], idx.shape[1]
    n_disc = table.shape[0]
    A = one_hot.shape[1]
    for c in range(A):
        one_hot[E * N, c] = 0.0
    for e in range(E):
        for i in range(N):
            q = idx[e, i]
            if q < 0 or q >= A:
                return False
            if q < n_disc:
                acc[e, i, 0] = table[q, 0]
                acc[e, i, 1] = table[q, 1]
            elif q == n_disc:
                acc[e, i, 0] = -v[e, i, 0]
                acc[e, i, 1] = -v[e, i, 1]
            else:
                acc[e, i, 0] = target_v[e, 0] - v[e, i, 0]
                acc[e, i, 1] = target_v[e, 1] - v[e, i, 1]
            row = e * N + i
            for c in range(A):
                one_hot[row, c] = 0.0
            one_hot[row, q] = 1.0
    return True
