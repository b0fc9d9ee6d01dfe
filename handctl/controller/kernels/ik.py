"""The inverse kinematics: damped least squares per finger, joint limits, posture pull."""

from __future__ import annotations

import numpy as np
from numba import njit

from handctl.controller.kernels._cache import JIT as _JIT
from handctl.controller.kernels._cache import numba_cache_for_the_package
from handctl.controller.kernels.linalg import _dot3, _inverse3, _np_max, _np_min

# the numba cache in the user cache folder, keyed by the package's sources (put back at the end)
_restore_numba_cache = numba_cache_for_the_package()


@njit(**_JIT)
def _damped_pinv(J, damping_sq, pinv):
    """``pinv = J^T (J J^T + damping_sq I)^-1`` (w, 3) of a contact Jacobian ``J`` (3, w)."""
    w = J.shape[1]
    G = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            s = 0.0
            for j in range(w):
                s += J[a, j] * J[b, j]
            G[a, b] = s + (damping_sq if a == b else 0.0)
    Ginv = _inverse3(G)
    for j in range(w):
        for b in range(3):
            pinv[j, b] = _dot3(J[0, j], J[1, j], J[2, j], Ginv[0, b], Ginv[1, b], Ginv[2, b])


@njit(**_JIT)
def inverse_kinematics(held_rows, dp, J_held, v_index, q_cmd, q_rest, lower, upper, gains, q_new):
    """Joint targets after the steps that realise the contact displacements ``dp`` (nf, 3) [m].

    Per held finger k (row ``held_rows[k]``, Jacobian ``J_held[k]`` (3, w) over the joints
    ``v_index[row]``, padded with nv): damped least squares
    ``dq = J^T (J J^T + damping_sq I)^-1 dp``; with ``joint_limits``, a joint this step would
    drive past its limit is left out (its column of J zeroed) and the finger solved again; the
    posture pull ``posture_step (q_rest - q)`` in the null space of J, each step clipped to
    ``max_joint_step`` [rad]; ``gains`` = (damping_sq [m^2], posture_step [-], max_joint_step
    [rad], joint_limits (1.0 or 0.0)). Every finger's step is taken from the same ``q_cmd``
    (nq,) (a joint of two fingers gets the last one's), the result clamped to [lower, upper]
    and written to ``q_new`` (nq,) [rad] (not ``q_cmd``).
    """
    damping_sq, posture_step, max_joint_step = gains[0], gains[1], gains[2]
    joint_limits = gains[3] != 0.0
    nv = q_cmd.shape[0]
    w = J_held.shape[2]
    q_new[:] = q_cmd
    pinv = np.empty((w, 3))
    N = np.empty((w, w))
    post = np.empty(w)
    dq = np.empty(w)
    for k in range(held_rows.shape[0]):
        i = held_rows[k]
        J = J_held[k]
        _damped_pinv(J, damping_sq, pinv)
        if joint_limits:
            # the joints the plain step would drive past a limit (NaN: none)
            blocked = np.zeros(w, dtype=np.bool_)
            n_blocked = 0
            for j in range(w):
                v = v_index[i, j]
                if v < nv:
                    x = _dot3(pinv[j, 0], pinv[j, 1], pinv[j, 2], dp[i, 0], dp[i, 1], dp[i, 2])
                    q_try = q_cmd[v] + x
                    if q_try < lower[v] or q_try > upper[v]:
                        blocked[j] = True
                        n_blocked += 1
            if n_blocked:
                J = J.copy()
                for j in range(w):
                    if blocked[j]:
                        J[0, j] = J[1, j] = J[2, j] = 0.0
                _damped_pinv(J, damping_sq, pinv)
        for j in range(w):
            for m in range(w):
                pj = _dot3(pinv[j, 0], pinv[j, 1], pinv[j, 2], J[0, m], J[1, m], J[2, m])
                N[j, m] = (1.0 if j == m else 0.0) - pj
            v = v_index[i, j]
            post[j] = posture_step * (q_rest[v] - q_cmd[v]) if v < nv else 0.0
        for j in range(w):
            x = _dot3(pinv[j, 0], pinv[j, 1], pinv[j, 2], dp[i, 0], dp[i, 1], dp[i, 2])
            # plus the posture step in the null space of J
            for m in range(w):
                x += N[j, m] * post[m]
            dq[j] = _np_min(_np_max(x, -max_joint_step), max_joint_step)
        for j in range(w):
            v = v_index[i, j]
            if v < nv:
                q_new[v] = q_cmd[v] + dq[j]
    for v in range(nv):
        q_new[v] = _np_min(_np_max(q_new[v], lower[v]), upper[v])


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
