"""The force plan into the per-finger set-points, and the handoff's blend of two plans."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handctl.controller.kernels._cache import JIT as _JIT
from handctl.controller.kernels._cache import numba_cache_for_the_package

# the numba cache in the user cache folder, keyed by the package's sources (put back at the end)
_restore_numba_cache = numba_cache_for_the_package()


@njit(**_JIT)
def apply_plan(passive, magnitudes, plan_directions, use_directions, f_desired, directions):
    """The plan into the per-finger set-points: ``f_desired[passive] = magnitudes`` and, if
    ``use_directions`` (the centroid law), ``directions[passive] = plan_directions`` (m, 3)."""
    for k in range(passive.shape[0]):
        i = passive[k]
        f_desired[i] = magnitudes[k]
        if use_directions:
            for j in range(3):
                directions[i, j] = plan_directions[k, j]


@njit(**_JIT)
def handoff_points(p_world, passive, i):
    """The contact points (m + 1, 3) of the passive fingers and of finger ``i``, in order (the
    plan that still holds with the finger being released)."""
    m = passive.shape[0]
    out = np.empty((m + 1, 3))
    for k in range(m + 1):
        row = passive[k] if k < m else i
        for j in range(3):
            out[k, j] = p_world[row, j]
    return out


@njit(**_JIT)
def blend_handoff(
    passive,
    i,
    w,
    magnitudes,
    plan_directions,
    active_force,
    use_directions,
    f_desired,
    directions,
):
    """Blend the plan that holds with finger ``i`` (``magnitudes`` (m + 1,), ``plan_directions``
    (m + 1, 3), rows: the passive fingers then ``i``) with the set-points without it (in
    ``f_desired``, ``directions``, changed in place): weight ``w`` 0 holds, 1 releases."""
    m = passive.shape[0]
    for k in range(m):
        row = passive[k]
        f_desired[row] = (1.0 - w) * magnitudes[k] + w * f_desired[row]
    f_desired[i] = (1.0 - w) * magnitudes[m] + w * active_force
    if use_directions:
        for k in range(m + 1):
            row = passive[k] if k < m else i
            d0 = (1.0 - w) * plan_directions[k, 0] + w * directions[row, 0]
            d1 = (1.0 - w) * plan_directions[k, 1] + w * directions[row, 1]
            d2 = (1.0 - w) * plan_directions[k, 2] + w * directions[row, 2]
            norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            directions[row, 0], directions[row, 1], directions[row, 2] = (
                d0 / norm,
                d1 / norm,
                d2 / norm,
            )


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
