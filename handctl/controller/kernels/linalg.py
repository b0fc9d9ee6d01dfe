"""Small dense algebra the kernels share: 3-vectors by components, NaN-propagating clips, 3x3
and 4x4 products, the rigid inverse, the 3x3 inverse and a small solve; exp/log on SO(3) and
SE(3).

The kernels of the other modules call these across files; numba would not see a change here
in their cache, so the package's cache is keyed by all its sources (:mod:`._cache`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handctl.controller.kernels._cache import JIT as _JIT
from handctl.controller.kernels._cache import numba_cache_for_the_package

# the numba cache in the user cache folder, keyed by the package's sources (put back at the end)
_restore_numba_cache = numba_cache_for_the_package()


@njit(**_JIT)
def _dot3(x0, x1, x2, y0, y1, y2):
    """``x . y`` of two 3-vectors given by their components."""
    return x0 * y0 + x1 * y1 + x2 * y2


@njit(**_JIT)
def _np_max(a, b):
    """``np.maximum(a, b)`` of two floats (NaN in either gives NaN, as numpy)."""
    return a if (a >= b or a != a) else b


@njit(**_JIT)
def _np_min(a, b):
    """``np.minimum(a, b)`` of two floats (NaN in either gives NaN, as numpy)."""
    return a if (a <= b or a != a) else b


@njit(**_JIT)
def _rigid_inverse(T):
    """Inverse of a rigid transform (4, 4): ``[R^T, -R^T t; 0 0 0 1]``."""
    out = np.zeros((4, 4))
    for i in range(3):
        for j in range(3):
            out[i, j] = T[j, i]
    for i in range(3):
        out[i, 3] = _dot3(-T[0, i], -T[1, i], -T[2, i], T[0, 3], T[1, 3], T[2, 3])
    out[3, 3] = 1.0
    return out


@njit(**_JIT)
def _matmul4(X, Y):
    """``X @ Y`` of (4, 4) arrays."""
    out = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            out[i, j] = (
                X[i, 0] * Y[0, j] + X[i, 1] * Y[1, j] + X[i, 2] * Y[2, j] + X[i, 3] * Y[3, j]
            )
    return out


@njit(**_JIT)
def _inverse3(G):
    """The inverse of a 3x3 matrix, ``adj(G) / det(G)`` (the cofactors' transpose); NaN if ``G``
    is singular (``det = 0``). The IK inverts damped Gram matrices ``J J^T + d^2 I``, whose
    determinant is at least ``d^6``."""
    a, b, c = G[0, 0], G[0, 1], G[0, 2]
    d, e, f = G[1, 0], G[1, 1], G[1, 2]
    g, h, i = G[2, 0], G[2, 1], G[2, 2]
    A00, A01, A02 = e * i - f * h, c * h - b * i, b * f - c * e
    A10, A11, A12 = f * g - d * i, a * i - c * g, c * d - a * f
    A20, A21, A22 = d * h - e * g, b * g - a * h, a * e - b * d
    det = a * A00 + b * A10 + c * A20
    if det == 0.0:
        return np.full((3, 3), np.nan)
    s = 1.0 / det
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = A00 * s, A01 * s, A02 * s
    out[1, 0], out[1, 1], out[1, 2] = A10 * s, A11 * s, A12 * s
    out[2, 0], out[2, 1], out[2, 2] = A20 * s, A21 * s, A22 * s
    return out


@njit(**_JIT)
def _matmul3(X, Y):
    """``X @ Y`` of (3, 3) arrays (or views)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = X[i, 0] * Y[0, j] + X[i, 1] * Y[1, j] + X[i, 2] * Y[2, j]
    return out


@njit(**_JIT)
def solve(A, b, x):
    """``x = A^-1 b`` (n,) of a square ``A`` (n, n) and ``b`` (n,), by Gaussian elimination with
    partial pivoting (on copies: ``A`` and ``b`` are left as they are); False, with ``x``
    undefined, if ``A`` is singular (a zero pivot, as LAPACK's ``getrf`` reports it)."""
    n = A.shape[0]
    U = A.copy()
    z = b.copy()
    for col in range(n):
        pivot = col  # the row with the largest entry of the column, from the diagonal down
        for row in range(col + 1, n):
            if abs(U[row, col]) > abs(U[pivot, col]):
                pivot = row
        if U[pivot, col] == 0.0:
            return False
        if pivot != col:
            for j in range(n):
                U[col, j], U[pivot, j] = U[pivot, j], U[col, j]
            z[col], z[pivot] = z[pivot], z[col]
        for row in range(col + 1, n):
            f = U[row, col] / U[col, col]
            for j in range(col, n):
                U[row, j] -= f * U[col, j]
            z[row] -= f * z[col]
    for row in range(n - 1, -1, -1):  # back substitution
        s = z[row]
        for j in range(row + 1, n):
            s -= U[row, j] * x[j]
        x[row] = s / U[row, row]
    return True


@njit(**_JIT)
def exp3(w, R):
    """``R = exp([w]x)`` (3, 3), the rotation of the rotation vector ``w`` (3,) [rad]
    (Rodrigues): ``I + (sin t / t) [w]x + ((1 - cos t) / t^2) [w]x^2``, ``t = |w|``; the two
    coefficients by their Taylor series where t is small."""
    x, y, z = w[0], w[1], w[2]
    t2 = x * x + y * y + z * z
    if t2 < 1e-8:  # t < 1e-4: the series' next terms are below 1e-20
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        h = math.sin(0.5 * t) / t
        b = 2.0 * h * h  # (1 - cos t) / t^2 without the cancellation of 1 - cos t
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1] = b * x * y - a * z
    R[1, 0] = b * x * y + a * z
    R[0, 2] = b * x * z + a * y
    R[2, 0] = b * x * z - a * y
    R[1, 2] = b * y * z - a * x
    R[2, 1] = b * y * z + a * x


@njit(**_JIT)
def log3(R, w):
    """``w`` (3,) [rad], the rotation vector of the rotation ``R`` (3, 3) (``exp3(w) = R``,
    angle t in [0, pi]): ``t / (2 sin t) vee(R - R^T)`` with ``cos t = (tr R - 1) / 2``; the
    coefficient by its series where t is small; near pi, where ``vee(R - R^T)`` vanishes, the
    axis from the symmetric part, ``R + R^T = 2 cos t I + 2 (1 - cos t) a a^T``."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    # sin t = |vee(R - R^T)| / 2: the angle by atan2, well conditioned at 0 and pi (acos is not)
    t = math.atan2(0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), c)
    if t < 1e-4:  # t / sin t = 1 + t^2 / 6 + 7 t^4 / 360
        k = 0.5 * (1.0 + t * t / 6.0)
        w[0], w[1], w[2] = k * v0, k * v1, k * v2
    elif t < math.pi - 1e-2:
        k = 0.5 * t / math.sin(t)
        w[0], w[1], w[2] = k * v0, k * v1, k * v2
    else:
        # a_i^2 = (R_ii - cos t) / (1 - cos t); the largest, then a_j = (R_ij + R_ji) / (2 (1 -
        # cos t) a_i); the sign that agrees with vee(R - R^T) = 2 sin t a
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        s = 1.0 - c
        ai = math.sqrt(max((R[i, i] - c) / s, 0.0))
        a = np.empty(3)
        for j in range(3):
            a[j] = ai if j == i else (R[i, j] + R[j, i]) / (2.0 * s * ai)
        if a[0] * v0 + a[1] * v1 + a[2] * v2 < 0.0:
            for j in range(3):
                a[j] = -a[j]
        w[0], w[1], w[2] = t * a[0], t * a[1], t * a[2]


@njit(**_JIT)
def exp6(xi, M):
    """``M = exp(xi)`` (4, 4), the rigid motion of the twist ``xi`` = (v [m], w [rad]) (6,):
    ``R = exp3(w)``, ``t = V v`` with ``V = I + (1 - cos t) / t^2 [w]x + (t - sin t) / t^3
    [w]x^2`` (``t = |w|``; the coefficients by their series where t is small)."""
    w = xi[3:]
    R = np.empty((3, 3))
    exp3(w, R)
    t2 = _dot3(w[0], w[1], w[2], w[0], w[1], w[2])
    if t2 < 1e-2:  # t < 0.1: t - sin t cancels; the series' next term is below 3e-16
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0 - t2 * t2 * t2 / 40320.0
        c = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2 * t2 * t2 / 362880.0
    else:
        t = math.sqrt(t2)
        h = math.sin(0.5 * t) / t
        b = 2.0 * h * h
        c = (t - math.sin(t)) / (t2 * t)
    wv = _cross(w, xi[:3])
    wwv = _cross(w, wv)
    M[:, :] = 0.0
    M[3, 3] = 1.0
    for i in range(3):
        for j in range(3):
            M[i, j] = R[i, j]
        M[i, 3] = xi[i] + b * wv[i] + c * wwv[i]


@njit(**_JIT)
def log6(M, xi):
    """``xi`` = (v [m], w [rad]) (6,), the twist of the rigid motion ``M`` (4, 4) (``exp6(xi) =
    M``): ``w = log3(R)``, ``v = V^-1 t`` with ``V^-1 = I - [w]x / 2 + (1 - (t / 2) cot(t / 2))
    / t^2 [w]x^2`` (the coefficient by its series, 1/12 + t^2/720 + ..., where t is small)."""
    w = np.empty(3)
    log3(M[:3, :3], w)
    t2 = _dot3(w[0], w[1], w[2], w[0], w[1], w[2])
    if t2 < 1e-2:  # t < 0.1: 1 - (t / 2) cot(t / 2) cancels; the next term is below 1e-16
        c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2 * t2 * t2 / 1209600.0
    else:
        t = math.sqrt(t2)
        h = 0.5 * t
        c = (1.0 - h * math.cos(h) / math.sin(h)) / t2
    p = M[:3, 3].copy()
    wp = _cross(w, p)
    wwp = _cross(w, wp)
    for i in range(3):
        xi[i] = p[i] - 0.5 * wp[i] + c * wwp[i]
        xi[3 + i] = w[i]


@njit(**_JIT)
def _cross(a, b):
    """``a x b`` of two 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
