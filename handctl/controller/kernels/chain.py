"""The finger gait's hold prediction, compiled: a finger chain's kinematics and the damped
least-squares steps of its contact along a path
(:class:`handctl.planning.prediction.HoldPredictor`).

The chain's placements and axes are read from the Pinocchio model
(:class:`handctl.planning.prediction._FingerChain`); these kernels only multiply them out.
Every product and the 3x3 solve are written out (the 3x3 product is :mod:`.linalg`'s): no BLAS
or LAPACK call, so a prediction has the same bits whichever BLAS kernel the process loaded.
The rotation about a joint's unit axis is formed from its cosine and sine directly
(:func:`.linalg.exp3` takes a rotation vector and rounds otherwise).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from handctl.controller.kernels._cache import JIT as _JIT
from handctl.controller.kernels._cache import numba_cache_for_the_package
from handctl.controller.kernels.linalg import _matmul3

# the numba cache in the user cache folder, keyed by the package's sources (put back at the end)
_restore_numba_cache = numba_cache_for_the_package()


@njit(**_JIT)
def _rotate_about(axis, angle, R):
    """``R`` (3, 3): the rotation about unit ``axis`` (3,) by ``angle`` [rad] (Rodrigues)."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = np.cos(angle), np.sin(angle)
    v = 1.0 - c
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * v, x * y * v - z * s, x * z * v + y * s
    R[1, 0], R[1, 1], R[1, 2] = y * x * v + z * s, c + y * y * v, y * z * v - x * s
    R[2, 0], R[2, 1], R[2, 2] = z * x * v - y * s, z * y * v + x * s, c + z * z * v


@njit(**_JIT)
def _vec3(A, x, out):
    """``out`` (3,) = A @ x, written out."""
    for r in range(3):
        out[r] = A[r, 0] * x[0] + A[r, 1] * x[1] + A[r, 2] * x[2]


@njit(**_JIT)
def _chain(root_R, root_t, R_plc, t_plc, axes, q, origins, waxes, R, t):
    """Forward kinematics of the chain: each joint's origin and WORLD axis (n, 3), and the
    last joint's frame (``R`` (3, 3), ``t`` (3,), written)."""
    R[:, :] = root_R
    t[:] = root_t
    Rq = np.empty((3, 3))
    v = np.empty(3)
    for j in range(q.shape[0]):
        _vec3(R, t_plc[j], v)
        t += v
        _rotate_about(axes[j], q[j], Rq)
        R[:, :] = _matmul3(R, _matmul3(R_plc[j], Rq))
        origins[j] = t
        _vec3(R, axes[j], waxes[j])


@njit(**_JIT)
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


@njit(**_JIT)
def _det3(M):
    return (
        M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
        - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
        + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
    )


@njit(**_JIT)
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


@njit(**_JIT)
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


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
