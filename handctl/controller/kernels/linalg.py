"""Small dense algebra the kernels share: 3-vectors by components, NaN-propagating clips, 3x3
and 4x4 products, the rigid inverse and the 3x3 inverse.

numba's cache does not see a change in another file: after editing a helper here, clear the
numba cache folder (``handctl.resources.cache_dir("numba")``) so that its callers recompile.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from handctl.resources import numba_cache_to_user_folder

# the numba cache in the user cache folder, not next to the source (put back at the end)
_restore_numba_cache = numba_cache_to_user_folder()
_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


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


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
