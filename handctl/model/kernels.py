"""Compiled kernels of the hand model: the contact Jacobians of the control cycle's hot path.

numba ``njit(cache=True)``, written as the equation (no ``fastmath``); the cache goes to the
user cache folder (:func:`handctl.resources.numba_cache_to_user_folder`), not next to the source.
"""

from __future__ import annotations

import numpy as np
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


@njit(cache=True, nogil=True, error_model="numpy")
def _rotate_about(axis, angle, R):
    """``R`` (3, 3): the rotation about unit ``axis`` (3,) by ``angle`` [rad] (Rodrigues)."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = np.cos(angle), np.sin(angle)
    v = 1.0 - c
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * v, x * y * v - z * s, x * z * v + y * s
    R[1, 0], R[1, 1], R[1, 2] = y * x * v + z * s, c + y * y * v, y * z * v - x * s
    R[2, 0], R[2, 1], R[2, 2] = z * x * v - y * s, z * y * v + x * s, c + z * z * v


@njit(cache=True, nogil=True, error_model="numpy")
def chain_point_jacobian(root_R, root_t, R_plc, t_plc, axes, tip_R, tip_t, p_tip, q, J):
    """Forward kinematics of a serial chain of revolute joints and its point Jacobian.

    root_R (3, 3), root_t (3,): the pose of the chain's first joint's parent; R_plc (n, 3, 3),
    t_plc (n, 3): each joint's placement in its parent's frame at zero angle; axes (n, 3):
    each joint's unit axis in its own frame; tip_R (3, 3), tip_t (3,): the tip frame in the
    last joint's frame; p_tip (3,): a material point in the tip frame [m]; q (n,) [rad].
    Writes ``J`` (3, n), the point's velocity per joint rate ``w_j x (p - o_j)`` (WORLD
    axes), and returns the point (3,)."""
    n = q.shape[0]
    R = root_R.copy()
    t = root_t.copy()
    Rq = np.empty((3, 3))
    origins = np.empty((n, 3))
    waxes = np.empty((n, 3))
    for j in range(n):
        t = R @ t_plc[j] + t
        _rotate_about(axes[j], q[j], Rq)
        R = R @ (R_plc[j] @ Rq)
        origins[j] = t
        waxes[j] = R @ axes[j]
    p = R @ (tip_R @ p_tip + tip_t) + t
    for j in range(n):
        d0, d1, d2 = p[0] - origins[j, 0], p[1] - origins[j, 1], p[2] - origins[j, 2]
        w0, w1, w2 = waxes[j, 0], waxes[j, 1], waxes[j, 2]
        J[0, j] = w1 * d2 - w2 * d1
        J[1, j] = w2 * d0 - w0 * d2
        J[2, j] = w0 * d1 - w1 * d0
    return p


@njit(cache=True, nogil=True, error_model="numpy")
def _det3(M):
    return (
        M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
        - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
        + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
    )


@njit(cache=True, nogil=True, error_model="numpy")
def hold_path(
    root_R,
    root_t,
    R_plc,
    t_plc,
    axes,
    tip_R,
    tip_t,
    p_tip,
    C,
    q0,
    q_start,
    qa_start,
    targets,
    iterations,
    lam2,
    q_out,
    resid_out,
    manip_out,
):
    """Damped least-squares IK of a chain's material point along a path of targets (the hold
    predictor's, :class:`handctl.planning.prediction.HoldPredictor`).

    The chain's arguments are :func:`chain_point_jacobian`'s. Its joints are
    ``q = C q_a + q0`` of its actuated coordinates ``q_a`` (the identity and zero for a hand
    without couplings). Each target (K, 3) [m] is reached by
    ``iterations`` steps ``dq_a = J_a^T (J_a J_a^T + lam2 I)^-1 e`` starting from the joints of
    the target before (the first from ``q_start`` (n,), whose actuated coordinates are
    ``qa_start`` (n_a,)), each linearised at the joints it changes. Writes per target the
    joints ``q_out`` (K, n), the residual ``resid_out`` (K,) [m] and ``sqrt(det(J_a J_a^T))``
    ``manip_out`` (K,) at the joints reached."""
    n, na = C.shape
    q = q_start.copy()
    qa = qa_start.copy()
    J = np.empty((3, n))
    M = np.empty((3, 3))
    for k in range(targets.shape[0]):
        for it in range(iterations + 1):
            p = chain_point_jacobian(root_R, root_t, R_plc, t_plc, axes, tip_R, tip_t, p_tip, q, J)
            Ja = J @ C
            e = targets[k] - p
            M[:, :] = Ja @ Ja.T
            if it == iterations:
                break
            for r in range(3):
                M[r, r] += lam2
            y = np.linalg.solve(M, e)
            qa += Ja.T @ y
            q = C @ qa + q0
        q_out[k] = q
        resid_out[k] = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        manip_out[k] = np.sqrt(max(_det3(M), 0.0))


_restore_numba_cache()  # the kernel above is decorated: numba's setting back as it was
