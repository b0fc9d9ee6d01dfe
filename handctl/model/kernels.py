"""Compiled kernels of the hand model: the contact Jacobians of the control cycle's hot path.

numba ``njit(cache=True)``, written as the equation (no ``fastmath``); the cache goes to the
user cache folder (:func:`handctl.resources.numba_cache_to_user_folder`), not next to the source.
"""

from __future__ import annotations

from numba import njit

from handctl.resources import numba_cache_to_user_folder

_restore_numba_cache = numba_cache_to_user_folder()


@njit(cache=True, nogil=True, error_model="numpy")
def contact_jacobians(JT, index, rows, points, J):
    """``J`` (nc, 3, w): the translational Jacobian of finger ``rows[k]``'s material point at
    ``points[k]`` (3,) [m], over its joints ``index[rows[k]]`` (w,) (padded with the zero row of
    ``JT``). ``JT`` (nv + 1, 6): per joint its twist in the WORLD convention, ``(v, omega)``
    (the joint Jacobian's columns, expressed at the world origin), so a point ``p`` moves by
    column ``v + omega x p``."""
    for k in range(rows.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        for j in range(index.shape[1]):
            r = index[rows[k], j]
            wx, wy, wz = JT[r, 3], JT[r, 4], JT[r, 5]
            J[k, 0, j] = JT[r, 0] + (wy * pz - wz * py)
            J[k, 1, j] = JT[r, 1] + (wz * px - wx * pz)
            J[k, 2, j] = JT[r, 2] + (wx * py - wy * px)


_restore_numba_cache()  # the kernel above is decorated: numba's setting back as it was
