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
def _mat3(A, B, out):
    """``out`` (3, 3) = A @ B, written out (no BLAS: the same bits on every BLAS kernel)."""
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]


@njit(cache=True, nogil=True, error_model="numpy")
def _vec3(A, x, out):
    """``out`` (3,) = A @ x, written out."""
    for r in range(3):
        out[r] = A[r, 0] * x[0] + A[r, 1] * x[1] + A[r, 2] * x[2]


@njit(cache=True, nogil=True, error_model="numpy")
def _chain(root_R, root_t, R_plc, t_plc, axes, q, origins, waxes, R, t):
    """Forward kinematics of the chain: each joint's origin and WORLD axis (n, 3), and the
    last joint's frame (``R`` (3, 3), ``t`` (3,), written)."""
    R[:, :] = root_R
    t[:] = root_t
    Rq = np.empty((3, 3))
    M = np.empty((3, 3))
    v = np.empty(3)
    for j in range(q.shape[0]):
        _vec3(R, t_plc[j], v)
        t += v
        _rotate_about(axes[j], q[j], Rq)
        _mat3(R_plc[j], Rq, M)
        _mat3(R, M, Rq)
        R[:, :] = Rq
        origins[j] = t
        _vec3(R, axes[j], waxes[j])


@njit(cache=True, nogil=True, error_model="numpy")
def chain_point_jacobian(root_R, root_t, R_plc, t_plc, axes, tip_R, tip_t, p_tip, q, J):
    """Forward kinematics of a serial chain of revolute joints and its point Jacobian.

    root_R (3, 3), root_t (3,): the pose of the chain's first joint's parent; R_plc (n, 3, 3),
    t_plc (n, 3): each joint's placement in its parent's frame at zero angle; axes (n, 3):
    each joint's unit axis in its own frame; tip_R (3, 3), tip_t (3,): the tip frame in the
    last joint's frame; p_tip (3,): a material point in the tip frame [m]; q (n,) [rad].
    Writes ``J`` (3, n), the point's velocity per joint rate ``w_j x (p - o_j)`` (WORLD
    axes), and returns the point (3,). Every product is written out: no BLAS call, so the
    result has the same bits whichever BLAS kernel the process loaded."""
    n = q.shape[0]
    origins = np.empty((n, 3))
    waxes = np.empty((n, 3))
    R = np.empty((3, 3))
    t = np.empty(3)
    _chain(root_R, root_t, R_plc, t_plc, axes, q, origins, waxes, R, t)
    local = np.empty(3)
    _vec3(tip_R, p_tip, local)
    local += tip_t
    p = np.empty(3)
    _vec3(R, local, p)
    p += t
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
def _solve3(M, e, y):
    """``y`` (3,) = M^-1 e of a symmetric positive definite (3, 3) ``M`` by Cramer's rule
    (the damped ``J J^T + lambda^2 I``: well conditioned), written out: no LAPACK call."""
    d = _det3(M)
    for k in range(3):
        c0 = e if k == 0 else M[:, 0]
        c1 = e if k == 1 else M[:, 1]
        c2 = e if k == 2 else M[:, 2]
        y[k] = (
            c0[0] * (c1[1] * c2[2] - c1[2] * c2[1])
            - c1[0] * (c0[1] * c2[2] - c0[2] * c2[1])
            + c2[0] * (c0[1] * c1[2] - c0[2] * c1[1])
        ) / d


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
    ``manip_out`` (K,) at the joints reached. No BLAS or LAPACK call: the same bits on every
    BLAS kernel."""
    n, na = C.shape
    q = q_start.copy()
    qa = qa_start.copy()
    J = np.empty((3, n))
    Ja = np.empty((3, na))
    M = np.empty((3, 3))
    e = np.empty(3)
    y = np.empty(3)
    for k in range(targets.shape[0]):
        for it in range(iterations + 1):
            p = chain_point_jacobian(root_R, root_t, R_plc, t_plc, axes, tip_R, tip_t, p_tip, q, J)
            for r in range(3):
                e[r] = targets[k, r] - p[r]
                for c in range(na):
                    acc = 0.0
                    for m in range(n):
                        acc += J[r, m] * C[m, c]
                    Ja[r, c] = acc
            for r in range(3):
                for c in range(3):
                    acc = 0.0
                    for m in range(na):
                        acc += Ja[r, m] * Ja[c, m]
                    M[r, c] = acc
            if it == iterations:
                break
            for r in range(3):
                M[r, r] += lam2
            _solve3(M, e, y)
            for c in range(na):
                qa[c] += Ja[0, c] * y[0] + Ja[1, c] * y[1] + Ja[2, c] * y[2]
            for m in range(n):
                acc = q0[m]
                for c in range(na):
                    acc += C[m, c] * qa[c]
                q[m] = acc
        q_out[k] = q
        resid_out[k] = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        manip_out[k] = np.sqrt(max(_det3(M), 0.0))


_restore_numba_cache()  # the kernel above is decorated: numba's setting back as it was
