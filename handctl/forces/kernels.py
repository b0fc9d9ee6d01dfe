"""Compiled kernels of the planners' hot paths (numba ``njit(cache=True)``).

Each kernel does in one call, over arrays the caller preallocates, the geometry the Python-float
code of :mod:`~handctl.forces.centroid_geometry` and :mod:`~handctl.forces.cone_geometry` builds
for the other backends (OSQP, DAQP, qpsolvers) and for the rare contacts whose rank the fast test
cannot settle; the centroid QP's closed form and its active set are written only here (the
Python path calls :func:`active_set` on its geometry). The tests hold the kernels to the QP's
KKT conditions and to the reference solvers (quadprog), not to one CPU's bits.

The centroid kernel also solves the bounded QP exactly: a small active-set loop over the box
``f_min <= f_i <= f_max`` (the closed form on the free contacts, the bounds' multipliers from the
KKT system), accepted only when the KKT conditions hold, otherwise left to OSQP.

The first call of each kernel in a fresh interpreter compiles it or loads it from numba's cache
(in the user cache folder, :func:`handctl.resources.cache_dir`, not next to this file);
:func:`warm_up` does that up front.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handctl.resources import numba_cache_to_user_folder

# the kernels' numba cache in the user cache folder, not in site-packages (restored at the end)
_restore_numba_cache = numba_cache_to_user_folder()

# codes returned by centroid_plan
CODE_FREE = 0  # no bound active: the closed form (exact)
CODE_BOUNDED = 1  # some bounds active: the active-set solution, KKT checked (exact)
CODE_GEOMETRY_ONLY = 2  # geometry done, QP not solved (solve=False) or the active set gave up
CODE_DEGENERATE = 3  # a contact within min_distance of the centroid
CODE_SLOW_RANK = 4  # the fast rank test failed: the caller takes the numpy (eigh) path


@njit(cache=True)
def _solve_small(r, M, res, y):
    """Solve ``M y = res`` for the symmetric r x r (r <= 3) M given as its upper triangle row by
    row (6, 3 or 1 entries), by the adjugate ``y = adj(M) res / det(M)``. False if singular
    (det <= 0)."""
    if r == 3:
        a, b, c, e, g, k = M[0], M[1], M[2], M[3], M[4], M[5]
        A00 = e * k - g * g
        A01 = c * g - b * k
        A02 = b * g - c * e
        det = a * A00 + b * A01 + c * A02
        if not det > 0.0:
            return False
        A11 = a * k - c * c
        A12 = b * c - a * g
        A22 = a * e - b * b
        r0, r1, r2 = res[0], res[1], res[2]
        inv = 1.0 / det
        y[0] = (A00 * r0 + A01 * r1 + A02 * r2) * inv
        y[1] = (A01 * r0 + A11 * r1 + A12 * r2) * inv
        y[2] = (A02 * r0 + A12 * r1 + A22 * r2) * inv
        return True
    if r == 2:
        a, b, c = M[0], M[1], M[2]
        det = a * c - b * b
        if not det > 0.0:
            return False
        y[0] = (c * res[0] - b * res[1]) / det
        y[1] = (a * res[1] - b * res[0]) / det
        return True
    if not M[0] > 0.0:
        return False
    y[0] = res[0] / M[0]
    return True


@njit(cache=True)
def _geometry(p, f_ext, rank_tol, min_distance, d, Q, Dr, rhs):
    """The centroid QP's geometry: unit directions ``d`` (m, 3) toward the contacts' centroid,
    the range basis ``Q`` of span{d_i} (its first r rows; the identity when r = 3), ``Dr = Q D``
    (first r rows of (3, m)) and ``rhs = Q b`` (first r of (3,)), ``b = -f_ext``. The rank by
    a fast test: two contacts r = 1; three, Gram-Schmidt (r = 2 unless the first two directions
    are parallel); four or more, r = 3 where ``det(D D^T) > 27 rank_tol^2 (tr/3)^3`` (which
    proves ``s_min / s_max > rank_tol``). Returns ``(code, r, identity, unreachable)``: code 0,
    ``CODE_DEGENERATE`` (a contact on the centroid) or ``CODE_SLOW_RANK`` (the test cannot
    settle the rank: the caller takes numpy's eigh); ``unreachable = |b - Q^T Q b|`` [N]."""
    m = p.shape[0]
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for i in range(m):
        cx += p[i, 0]
        cy += p[i, 1]
        cz += p[i, 2]
    inv = 1.0 / m
    cx *= inv
    cy *= inv
    cz *= inv
    sxx = sxy = sxz = syy = syz = szz = 0.0
    sdx = sdy = sdz = 0.0
    for i in range(m):
        x = cx - p[i, 0]
        y = cy - p[i, 1]
        z = cz - p[i, 2]
        dist = math.sqrt(x * x + y * y + z * z)
        if dist < min_distance:
            return CODE_DEGENERATE, 0, False, 0.0
        s = 1.0 / dist
        x *= s
        y *= s
        z *= s
        d[i, 0] = x
        d[i, 1] = y
        d[i, 2] = z
        sdx += x
        sdy += y
        sdz += z
        sxx += x * x
        sxy += x * y
        sxz += x * z
        syy += y * y
        syz += y * z
        szz += z * z
    # range basis Q (r rows); identity when r = 3
    identity = False
    if m == 2:
        r = 1
        Q[0, 0] = d[0, 0]
        Q[0, 1] = d[0, 1]
        Q[0, 2] = d[0, 2]
    elif m == 3:
        ex, ey, ez = d[0, 0], d[0, 1], d[0, 2]
        vx, vy, vz = d[1, 0], d[1, 1], d[1, 2]
        c = vx * ex + vy * ey + vz * ez
        vx -= c * ex
        vy -= c * ey
        vz -= c * ez
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        if not nv > rank_tol:
            return CODE_SLOW_RANK, 0, False, 0.0
        r = 2
        Q[0, 0] = ex
        Q[0, 1] = ey
        Q[0, 2] = ez
        Q[1, 0] = vx / nv
        Q[1, 1] = vy / nv
        Q[1, 2] = vz / nv
    else:
        det = (
            sxx * (syy * szz - syz * syz)
            - sxy * (sxy * szz - syz * sxz)
            + sxz * (sxy * syz - syy * sxz)
        )
        tr3 = (sxx + syy + szz) / 3.0
        if not det > 27.0 * rank_tol * rank_tol * tr3 * tr3 * tr3:
            return CODE_SLOW_RANK, 0, False, 0.0
        r = 3
        identity = True
        for a in range(3):
            for c in range(3):
                Q[a, c] = 1.0 if a == c else 0.0
    bx, by, bz = -f_ext[0], -f_ext[1], -f_ext[2]
    unreachable = 0.0
    if identity:
        for i in range(m):
            Dr[0, i] = d[i, 0]
            Dr[1, i] = d[i, 1]
            Dr[2, i] = d[i, 2]
        rhs[0] = bx
        rhs[1] = by
        rhs[2] = bz
    else:
        rr = 0.0
        for a in range(r):
            qx, qy, qz = Q[a, 0], Q[a, 1], Q[a, 2]
            for i in range(m):
                Dr[a, i] = qx * d[i, 0] + qy * d[i, 1] + qz * d[i, 2]
            rhs[a] = qx * bx + qy * by + qz * bz
            rr += rhs[a] * rhs[a]
        rest = bx * bx + by * by + bz * bz - rr
        unreachable = math.sqrt(rest) if rest > 0.0 else 0.0
    return 0, r, identity, unreachable


@njit(cache=True)
def centroid_geometry(p, f_ext, rank_tol, min_distance, d, Q, Dr, rhs):
    """:func:`_geometry` for the Python paths (OSQP, DAQP, qpsolvers; the QP builders)."""
    return _geometry(p, f_ext, rank_tol, min_distance, d, Q, Dr, rhs)


@njit(cache=True)
def centroid_closed_form(p, f_ext, par, d, f, Dr, rhs):
    """:func:`centroid_plan` solving the QP (the controller's hot path; few arguments, since
    the dispatcher's cost grows with them): ``par`` = (rank_tol, min_distance, f_min, f_max,
    f_nominal)."""
    none = np.empty(0)
    return centroid_plan(
        p, f_ext, par[0], par[1], par[2], par[3], par[4], True, d, Dr, rhs, f, none, none, none, -1
    )


@njit(cache=True)
def centroid_osqp_data(p, f_ext, par, d, Dr, rhs, Ax, l, u, r_ws):  # noqa: E741
    """:func:`centroid_plan`'s geometry only, filling the OSQP workspace data of rank ``r_ws``
    (``par`` as :func:`centroid_closed_form`)."""
    f = np.empty(0)
    return centroid_plan(
        p, f_ext, par[0], par[1], par[2], par[3], par[4], False, d, Dr, rhs, f, Ax, l, u, r_ws
    )


@njit(cache=True)
def centroid_plan(
    p,
    f_ext,
    rank_tol,
    min_distance,
    f_min,
    f_max,
    f_nominal,
    solve,
    d,
    Dr,
    rhs,
    f,
    Ax,
    l,  # noqa: E741
    u,
    r_ws,
):
    """Geometry of the centroid QP and (``solve``) its exact solution.

    Args:
        p: passive contact positions (m, 3) [m], m >= 2.
        f_ext: external force on the object (3,) [N]; ``b = -f_ext``.
        rank_tol, min_distance, f_min, f_max, f_nominal: as :class:`CentroidParams`.
        solve: also solve the QP (closed form, then the active set over the bounds).
        d: out (m, 3), unit directions toward the centroid.
        Dr: out (3, m), the first r rows hold ``Q D``.
        rhs: out (3,), the first r entries hold ``Q b``.
        f: out (m,), the magnitudes [N] (codes 0 and 1).
        Ax, l, u: the data and bounds of the OSQP workspace of rank ``r_ws`` (rows
            ``[Dr (r); I_m]``): when the rank found equals ``r_ws``, ``Dr`` goes into ``Ax`` and
            ``rhs`` into ``l[:r]``, ``u[:r]`` (the values the workspace needs this cycle).

    Returns:
        ``(code, r, unreachable, rx, ry, rz, iterations)``: a ``CODE_*`` value, the rank of the
        directions, the part of f_ext outside their span [N], the equilibrium residual
        ``sum f_i d_i - b`` (codes 0 and 1) and the active-set iterations.
    """
    m = p.shape[0]
    Q = np.empty((3, 3))
    code, r, identity, unreachable = _geometry(p, f_ext, rank_tol, min_distance, d, Q, Dr, rhs)
    if code != 0:
        return code, 0, 0.0, 0.0, 0.0, 0.0, 0
    bx, by, bz = -f_ext[0], -f_ext[1], -f_ext[2]
    if r == r_ws:
        for i in range(m):
            for a in range(r):
                Ax[i * (r + 1) + a] = Dr[a, i]
        for a in range(r):
            l[a] = rhs[a]
            u[a] = rhs[a]
    if not solve:
        return CODE_GEOMETRY_ONLY, r, unreachable, 0.0, 0.0, 0.0, 0
    code, iters = active_set(m, r, identity, Q, d, Dr, rhs, f_min, f_max, f_nominal, f)
    if code == CODE_GEOMETRY_ONLY:
        return code, r, unreachable, 0.0, 0.0, 0.0, iters
    rx = ry = rz = 0.0
    for i in range(m):
        rx += f[i] * d[i, 0]
        ry += f[i] * d[i, 1]
        rz += f[i] * d[i, 2]
    return code, r, unreachable, rx - bx, ry - by, rz - bz, iters


@njit(cache=True)
def _solve_state(state, r, identity, Q, d, Dr, rhs, f_min, f_max, f_nominal, f, M, res, y, tol):
    """The equality QP with the contacts of ``state`` (0 free, -1 at f_min, +1 at f_max) fixed:
    the closed form on the free contacts into ``f``. Returns ``(kind, worst_free, worst_fixed)``:
    kind 0 = the KKT conditions hold (the optimum), 1 = they do not (the free contact that
    violates its bound most, the fixed contact whose multiplier has the wrong sign most; -1 if
    none), 2 = no solution (fewer free contacts than the rank, or singular)."""
    m = d.shape[0]
    n_free = 0
    sdx = sdy = sdz = 0.0
    for i in range(m):
        if state[i] == 0:
            n_free += 1
            sdx += d[i, 0]
            sdy += d[i, 1]
            sdz += d[i, 2]
    if n_free < r:
        return 2, -1, -1
    # M = Dr_F Dr_F^T (upper triangle row by row), res = rhs - f_nom Q sd_F - Dr_W f_W
    k = 0
    for a in range(r):
        for c in range(a, r):
            s = 0.0
            for i in range(m):
                if state[i] == 0:
                    s += Dr[a, i] * Dr[c, i]
            M[k] = s
            k += 1
    for a in range(r):
        if identity:
            sa = sdx if a == 0 else (sdy if a == 1 else sdz)
        else:
            sa = Q[a, 0] * sdx + Q[a, 1] * sdy + Q[a, 2] * sdz
        fixed = 0.0
        for i in range(m):
            if state[i] != 0:
                fixed += Dr[a, i] * (f_min if state[i] < 0 else f_max)
        res[a] = rhs[a] - f_nominal * sa - fixed
    if not _solve_small(r, M, res, y):
        return 2, -1, -1
    if identity:
        gx, gy, gz = y[0], y[1], y[2]
    else:
        gx = gy = gz = 0.0
        for a in range(r):
            gx += y[a] * Q[a, 0]
            gy += y[a] * Q[a, 1]
            gz += y[a] * Q[a, 2]
    worst_free = -1
    worst_free_by = 0.0
    worst_fixed = -1
    worst_fixed_by = tol
    for i in range(m):
        # unconstrained value f_nom + d_i . g
        v = f_nominal + gx * d[i, 0] + gy * d[i, 1] + gz * d[i, 2]
        if state[i] == 0:
            f[i] = v
            if v < f_min and f_min - v > worst_free_by:
                worst_free, worst_free_by = i, f_min - v
            elif v > f_max and v - f_max > worst_free_by:
                worst_free, worst_free_by = i, v - f_max
        else:
            f[i] = f_min if state[i] < 0 else f_max
            # stationarity: f_i - (f_nom + d_i . g) = mu_lo - mu_hi
            mu = f[i] - v
            wrong = -mu if state[i] < 0 else mu
            if wrong > worst_fixed_by:
                worst_fixed, worst_fixed_by = i, wrong
    if worst_free < 0 and worst_fixed < 0:
        return 0, -1, -1
    return 1, worst_free, worst_fixed


#: largest contact count whose 3^m bound patterns the active set searches when its rounds fail
MAX_ENUMERATED = 6


@njit(cache=True)
def active_set(m, r, identity, Q, d, Dr, rhs, f_min, f_max, f_nominal, f):
    """``min |f - f_nom|^2 s.t. Dr f = rhs, f_min <= f <= f_max`` by an active set over the
    bounds: solve the equality QP on the free contacts in closed form, free the fixed contact
    whose bound multiplier has the wrong sign, or fix the free contact that violates its bound
    most, until the KKT conditions hold (the unique optimum of this strictly convex QP). If that
    does not settle in 4 m + 3 rounds (it can cycle), every pattern of free / lower / upper
    contacts is tried (3^m closed forms, m <= MAX_ENUMERATED); none satisfying the KKT
    conditions means the bounds make the plan infeasible (then OSQP relaxes it).
    Returns (code, rounds: closed forms solved)."""
    state = np.zeros(m, dtype=np.int8)  # 0 free, -1 at f_min, +1 at f_max
    M = np.empty(6)
    res = np.empty(3)
    y = np.empty(3)
    # multiplier tolerance: relative to the gradient's scale, far below any physical force
    tol = 1e-12 * (1.0 + abs(f_nominal) + abs(f_max))
    rounds = 0
    for _ in range(4 * m + 3):
        rounds += 1
        kind, worst_free, worst_fixed = _solve_state(
            state, r, identity, Q, d, Dr, rhs, f_min, f_max, f_nominal, f, M, res, y, tol
        )
        if kind == 0:
            return _code_of(state), rounds
        if kind == 2:
            break
        if worst_fixed >= 0:
            state[worst_fixed] = 0
        else:
            state[worst_free] = -1 if f[worst_free] < f_min else 1
    if m > MAX_ENUMERATED:
        return CODE_GEOMETRY_ONLY, rounds
    total = 3**m
    for pattern in range(total):
        x = pattern
        for i in range(m):
            state[i] = x % 3 - 1
            x //= 3
        rounds += 1
        kind, _, _ = _solve_state(
            state, r, identity, Q, d, Dr, rhs, f_min, f_max, f_nominal, f, M, res, y, tol
        )
        if kind == 0:
            return _code_of(state), rounds
    return CODE_GEOMETRY_ONLY, rounds


@njit(cache=True)
def _code_of(state):
    for i in range(state.shape[0]):
        if state[i] != 0:
            return CODE_BOUNDED
    return CODE_FREE


@njit(cache=True)
def centroid_residual(f, d, f_ext):
    """``sum_i f_i d_i + f_ext`` as (rx, ry, rz) [N] (the order of the Python ``_result``)."""
    rx = ry = rz = 0.0
    for i in range(d.shape[0]):
        rx += f[i] * d[i, 0]
        ry += f[i] * d[i, 1]
        rz += f[i] * d[i, 2]
    return rx + f_ext[0], ry + f_ext[1], rz + f_ext[2]


@njit(cache=True)
def cone_geometry(p, n, ref, use_ref, w_ext, Ax, g_pos, l, u, B, V):  # noqa: E741
    """Contact frames and grasp-matrix columns of the cone QP: per contact i and frame axis c
    in (t1, t2, n), the column ``[B_i[c]; (p_i - p_ref) x B_i[c]]`` of ``G_loc = G
    blockdiag(B_i^T)``. The tangents are Duff et al.'s branch-free basis (as
    :func:`handctl.model.grasp.contact_frames`): ``t1 = e_x - x w``, ``t2 = s (e_y - y w)``,
    ``w = (x k, y k, s)``, ``k = 1 / (1 + s z)``, ``s = sign(z)``.

    Args:
        p, n: passive contacts (m, 3) [m] and unit inward normals (m, 3).
        ref: torque reference (3,) [m]; used when ``use_ref``, else the centroid of ``p``.
        w_ext: external wrench (6,); ``-w_ext`` goes to ``l[:6]`` and ``u[:6]`` (the wrench
            balance's bounds) when ``g_pos`` is not empty.
        Ax: the workspace's A data; the 18 m grasp-matrix entries go to ``Ax[g_pos]``
            (``g_pos`` empty: neither ``Ax`` nor ``l``, ``u`` is written).
        B: out (m, 3, 3) frames, rows [t1, t2, n].
        V: out (m, 3, 6) columns ``[B_i[c]; (p_i - p_ref) x B_i[c]]``.
    """
    m = p.shape[0]
    if use_ref:
        px, py, pz = ref[0], ref[1], ref[2]
    else:
        px = py = pz = 0.0
        for i in range(m):
            px += p[i, 0]
        for i in range(m):
            py += p[i, 1]
        for i in range(m):
            pz += p[i, 2]
        px /= m
        py /= m
        pz /= m
    for i in range(m):
        x, y, z = n[i, 0], n[i, 1], n[i, 2]
        rx = p[i, 0] - px
        ry = p[i, 1] - py
        rz = p[i, 2] - pz
        s = math.copysign(1.0, z)
        k = 1.0 / (1.0 + s * z)
        wx = x * k
        wy = y * k
        ax, ay, az = 1.0 - x * wx, -x * wy, -x * s
        bx, by, bz = -s * y * wx, s * (1.0 - y * wy), -y
        B[i, 0, 0], B[i, 0, 1], B[i, 0, 2] = ax, ay, az
        B[i, 1, 0], B[i, 1, 1], B[i, 1, 2] = bx, by, bz
        B[i, 2, 0], B[i, 2, 1], B[i, 2, 2] = x, y, z
        for c in range(3):
            ux, uy, uz = B[i, c, 0], B[i, c, 1], B[i, c, 2]
            V[i, c, 0] = ux
            V[i, c, 1] = uy
            V[i, c, 2] = uz
            V[i, c, 3] = ry * uz - rz * uy
            V[i, c, 4] = rz * ux - rx * uz
            V[i, c, 5] = rx * uy - ry * ux
    if g_pos.shape[0]:
        flat = V.reshape(-1)
        for j in range(flat.shape[0]):
            Ax[g_pos[j]] = flat[j]
        for j in range(6):
            l[j] = -w_ext[j]
            u[j] = -w_ext[j]


@njit(cache=True)
def cone_result(x, B, V, w_ext, forces, fn):
    """World forces ``f_i = B_i^T lam_i`` into ``forces`` (m, 3), normal components into ``fn``
    (m,); returns the wrench residual ``G_loc lam + w_ext`` as (force, torque) norms' squares'
    components ``(w0, ..., w5)``."""
    m = B.shape[0]
    w = np.zeros(6)
    for i in range(m):
        a, b, c = x[3 * i], x[3 * i + 1], x[3 * i + 2]
        for j in range(3):
            forces[i, j] = a * B[i, 0, j] + b * B[i, 1, j] + c * B[i, 2, j]
        fn[i] = c
        for j in range(6):
            w[j] += a * V[i, 0, j] + b * V[i, 1, j] + c * V[i, 2, j]
    for j in range(6):
        w[j] += w_ext[j]
    return w[0], w[1], w[2], w[3], w[4], w[5]


@njit(cache=True)
def max_abs(a):
    """``max |a_i|`` of a contiguous 1-D float array (0 if empty); NaN if any entry is NaN (inf
    if any is infinite): one pass for the finiteness and range checks of the inputs."""
    s = 0.0
    for i in range(a.shape[0]):
        v = abs(a[i])
        if v != v:
            return np.nan
        if v > s:
            s = v
    return s


@njit(cache=True)
def first_non_unit_row(a, tol):
    """Index of the first row of ``a`` (m, 3) whose norm differs from 1 by more than ``tol``
    (as ``abs(sqrt(x.x) - 1) > tol``), -1 if none."""
    for i in range(a.shape[0]):
        x, y, z = a[i, 0], a[i, 1], a[i, 2]
        if abs(math.sqrt(x * x + y * y + z * z) - 1.0) > tol:
            return i
    return -1


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was

_warm = False


def warm_up() -> None:
    """Compile (or load from the cache) every kernel once, on tiny problems; the planners call
    it when they are built, so that no control cycle pays for it (~5 s to compile, ~0.2 s to
    load from the cache). Later calls return at once."""
    global _warm
    if _warm:
        return
    p = np.array([[0.02, 0.0, 0.0], [-0.01, 0.017, 0.0], [-0.01, -0.017, 0.003]])
    b = np.array([0.0, 0.0, -0.5])
    out = (np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3))
    par = np.array([1e-9, 1e-6, 0.1, 5.0, 1.0])
    d, Dr, rhs, f = out
    centroid_closed_form(p, b, par, d, f, Dr, rhs)
    z = np.zeros(12)
    centroid_osqp_data(p, b, par, d, Dr, rhs, z, z, z, 2)
    centroid_residual(out[3], out[0], b)
    n = -p / np.sqrt((p * p).sum(axis=1))[:, None]
    cone_geometry(
        p, n, np.zeros(3), False, np.zeros(6), np.zeros(1), np.zeros(0, np.int64),
        np.zeros(6), np.zeros(6), np.empty((3, 3, 3)), np.empty((3, 3, 6)),
    )  # fmt: skip
    cone_result(np.zeros(9), np.zeros((3, 3, 3)), np.zeros((3, 3, 6)), np.zeros(6),
                np.empty((3, 3)), np.empty(3))  # fmt: skip
    max_abs(np.zeros(3))
    first_non_unit_row(n, 1e-6)
    _warm = True
