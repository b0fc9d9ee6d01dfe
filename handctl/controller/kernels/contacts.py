"""Contact estimation on the pads (:class:`handctl.controller.estimation.ContactEstimator`) and
the bookkeeping after it: which fingers hold, are engaged, are planned.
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
def update_contacts(
    rotations,
    centres,
    in_contact,
    p_meas,
    n_meas,
    f_meas,
    was_valid,
    u_old,
    force_old,
    missing_old,
    n_last_old,
    w_position,
    radii,
    gains,
    valid,
    u_tip,
    force,
    missing,
    p_world,
    n_world,
    n_last,
):
    """One reading folded into the contact estimates (see :class:`ContactEstimator.update`).

    rotations (nf, 3, 3) ``R_world_tip``, centres (nf, 3) [m]; the tactile readings; the state
    of the last cycle (valid, u_tip, force, missing, n_last); per-finger weight of the position
    reading and pad radius (nf,); ``gains`` = (normal's weight, contact and force filter gains,
    dt [s], dropout grace [s]). Writes the new state into ``valid`` (nf,) bool, ``u_tip``
    (nf, 3), ``force``, ``missing`` (nf,), ``p_world``, ``n_world``, ``n_last`` (nf, 3) (arrays
    other than the old state's); returns the number of contacts declared lost now.
    """
    w_normal, a_contact, a_force, dt, grace = gains[0], gains[1], gains[2], gains[3], gains[4]
    nf = rotations.shape[0]
    w_n_neg = -w_normal
    lost = 0
    for i in range(nf):
        r00, r01, r02 = rotations[i, 0, 0], rotations[i, 0, 1], rotations[i, 0, 2]
        r10, r11, r12 = rotations[i, 1, 0], rotations[i, 1, 1], rotations[i, 1, 2]
        r20, r21, r22 = rotations[i, 2, 0], rotations[i, 2, 1], rotations[i, 2, 2]
        cx, cy, cz = centres[i, 0], centres[i, 1], centres[i, 2]
        was = bool(was_valid[i])
        o0, o1, o2 = u_old[i, 0], u_old[i, 1], u_old[i, 2]
        fo = force_old[i]
        seen = bool(in_contact[i])
        u0 = u1 = u2 = un = 0.0
        if seen:
            # the direction from the pad centre to the reading, in the tip frame, fused with
            # the reading's normal (d = R^T (p - c), u = -w_n R^T n + w_p d / |d|)
            x, y, z = p_meas[i, 0] - cx, p_meas[i, 1] - cy, p_meas[i, 2] - cz
            d0 = r00 * x + r10 * y + r20 * z
            d1 = r01 * x + r11 * y + r21 * z
            d2 = r02 * x + r12 * y + r22 * z
            dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            nx, ny, nz = n_meas[i, 0], n_meas[i, 1], n_meas[i, 2]
            s = w_position[i] / (1e-9 if dn < 1e-9 else dn)
            u0 = (r00 * nx + r10 * ny + r20 * nz) * w_n_neg + d0 * s
            u1 = (r01 * nx + r11 * ny + r21 * nz) * w_n_neg + d1 * s
            u2 = (r02 * nx + r12 * ny + r22 * nz) * w_n_neg + d2 * s
            un = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            seen = un > 1e-12  # a reading that gives no direction is no reading
        if seen:
            u0, u1, u2 = u0 / un, u1 / un, u2 / un
            f = f_meas[i]
            if was:
                v0 = o0 + a_contact * (u0 - o0)
                v1 = o1 + a_contact * (u1 - o1)
                v2 = o2 + a_contact * (u2 - o2)
                vn = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                vn = 1e-12 if vn < 1e-12 else vn
                o0, o1, o2 = v0 / vn, v1 / vn, v2 / vn
                fo = fo + a_force * (f - fo)
            else:  # fresh: start from the reading
                o0, o1, o2 = u0, u1, u2
                fo = f
            gone = 0.0
            now = True
        else:
            fo = fo + a_force * (0.0 - fo)
            # readings missing: bridge short dropouts, then declare the contact lost
            gone = missing_old[i] + dt if was else 0.0
            now = was and not gone > grace
            if was and not now:
                lost += 1
        valid[i] = now
        u_tip[i, 0], u_tip[i, 1], u_tip[i, 2] = o0, o1, o2
        force[i] = fo
        missing[i] = gone
        if now:
            e0 = r00 * o0 + r01 * o1 + r02 * o2
            e1 = r10 * o0 + r11 * o1 + r12 * o2
            e2 = r20 * o0 + r21 * o1 + r22 * o2
            r = radii[i]
            p_world[i, 0], p_world[i, 1], p_world[i, 2] = cx + r * e0, cy + r * e1, cz + r * e2
            n_world[i, 0], n_world[i, 1], n_world[i, 2] = -e0, -e1, -e2
            n_last[i, 0], n_last[i, 1], n_last[i, 2] = -e0, -e1, -e2
        else:
            p_world[i, :] = np.nan
            n_world[i, :] = np.nan
            n_last[i, 0], n_last[i, 1], n_last[i, 2] = (
                n_last_old[i, 0],
                n_last_old[i, 1],
                n_last_old[i, 2],
            )
    return lost


@njit(**_JIT)
def contact_sets(
    roles,
    was_valid,
    valid,
    p_world,
    n_world,
    centres,
    active_force,
    held_rows,
    points,
    passive,
    passive_points,
    engaged,
    f_desired,
    directions,
):
    """Which fingers hold, are engaged, are planned; where their Jacobians are taken.

    roles (nf,) (0 free, 1 passive, 2 active); the contact validity before and after this
    cycle's estimate; contact points, normals and pad centres (nf, 3); the active finger's force
    [N]. Writes, in the leading rows of the buffers of nf rows: ``held_rows`` (the k fingers
    that hold or seek) and ``points`` (their Jacobian points: the contact if valid, else the pad
    centre), ``passive`` (the m passive engaged fingers, in order) and ``passive_points``
    (their contact points, the planner's input: pass a new array); and the whole of
    ``engaged`` (nf,) bool, ``f_desired`` (nf,) (the force set-points before the plan: the
    active finger's force where it is engaged, else 0) and ``directions`` (nf, 3) (into the
    object, NaN where no contact). Returns ``(k, m, engaged count, held contacts lost now)``.
    """
    nf = roles.shape[0]
    k = 0
    m = 0
    n_engaged = 0
    lost = 0
    for i in range(nf):
        for j in range(3):
            directions[i, j] = -n_world[i, j]
        engaged[i] = False
        f_desired[i] = 0.0
        if roles[i] == 0:
            continue
        held_rows[k] = i
        src = p_world if valid[i] else centres
        points[k, 0], points[k, 1], points[k, 2] = src[i, 0], src[i, 1], src[i, 2]
        k += 1
        if was_valid[i] and not valid[i]:
            lost += 1
        if valid[i]:
            engaged[i] = True
            n_engaged += 1
            if roles[i] == 1:
                passive[m] = i
                for j in range(3):
                    passive_points[m, j] = p_world[i, j]
                m += 1
            elif roles[i] == 2:
                f_desired[i] = active_force
    return k, m, n_engaged, lost


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
