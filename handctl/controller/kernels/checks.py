"""The hot path's checks: rotation and rigid-transform blocks, a whole observation."""

from __future__ import annotations

import math

from numba import njit

from handctl.controller.kernels._cache import JIT as _JIT
from handctl.controller.kernels._cache import numba_cache_for_the_package

# the numba cache in the user cache folder, keyed by the package's sources (put back at the end)
_restore_numba_cache = numba_cache_for_the_package()


@njit(**_JIT)
def rotation_ok(T, tol):
    """True if the upper-left 3x3 block of ``T`` is orthonormal with det +1 (within ``tol``).

    The rows' Gram matrix ``R R^T`` within ``tol`` of ``I`` entry by entry, and ``det R > 0``."""
    a, b, c = T[0, 0], T[0, 1], T[0, 2]
    d, e, f = T[1, 0], T[1, 1], T[1, 2]
    g, h, i = T[2, 0], T[2, 1], T[2, 2]
    worst = abs(a * a + b * b + c * c - 1.0)
    worst = max(worst, abs(d * d + e * e + f * f - 1.0))
    worst = max(worst, abs(g * g + h * h + i * i - 1.0))
    worst = max(worst, abs(a * d + b * e + c * f))
    worst = max(worst, abs(a * g + b * h + c * i))
    worst = max(worst, abs(d * g + e * h + f * i))
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    # NaN: every comparison is False, so a NaN entry fails here (max() keeps the first NaN
    # only if it comes first, hence the explicit test)
    if worst != worst:
        return False
    return worst < tol and det > 0


@njit(**_JIT)
def rigid_ok(T, tol):
    """True if ``T`` (4, 4) is finite, its rotation block a rotation and its last row 0 0 0 1."""
    for i in range(4):
        for j in range(4):
            if not math.isfinite(T[i, j]):
                return False
    bottom = max(abs(T[3, 0]), abs(T[3, 1]), abs(T[3, 2]), abs(T[3, 3] - 1.0))
    return rotation_ok(T, tol) and bottom < tol


@njit(**_JIT)
def observation_ok(t, q, dq, f_normal, in_contact, p_contact, n_contact, T):
    """Every reading that should be a number is one (contact readings only where in contact;
    the sum of squares is finite, so a value beyond ~1e154 is refused too), and the tracked pose
    ``T`` (4, 4) has a rotation block. Shapes are the caller's to check."""
    acc = 0.0
    for x in q:
        acc += x * x
    for x in dq:
        acc += x * x
    for x in f_normal:
        acc += x * x
    for i in range(in_contact.shape[0]):
        if in_contact[i]:
            for k in range(3):
                v = p_contact[i, k] + n_contact[i, k]
                acc += v * v
    for i in range(4):
        for j in range(4):
            acc += T[i, j] * T[i, j]
    if not math.isfinite(acc + t):
        return False
    return rotation_ok(T, 1e-3)


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
