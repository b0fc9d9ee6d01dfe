"""Pose tracking: the Kalman filter's prediction and correction
(:class:`handctl.controller.pose.PoseKalmanFilter`) and the object's motion as the holding
fingertips measure it (:class:`handctl.controller.held_motion.HeldContactMotion`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handctl.controller.kernels._cache import JIT as _JIT
from handctl.controller.kernels._cache import numba_cache_for_the_package
from handctl.controller.kernels.linalg import (
    _dot3,
    _inverse3,
    _matmul3,
    _matmul4,
    exp3,
    log3,
    solve,
)

# the numba cache in the user cache folder, keyed by the package's sources (put back at the end)
_restore_numba_cache = numba_cache_for_the_package()


@njit(**_JIT)
def kalman_predict(T, motion, has_motion, rates, dt, v_world, E_rate, T_meas, e_p, X):
    """The Kalman filter's prediction, in place on the estimate ``T`` (4, 4): moved by
    ``motion`` (4, 4) if ``has_motion``; with ``rates``, by ``dt`` [s] times the departure rates
    (``v_world`` (3,) [m/s]; ``E_rate`` = exp3(dt w_world), (3, 3)). Writes the position
    innovation ``e_p`` (3,) [m] and ``X = R_meas R^T`` (3, 3), whose log3 is the orientation's."""
    if has_motion:
        T[:, :] = _matmul4(motion, T)
    if rates:
        for i in range(3):
            T[i, 3] += dt * v_world[i]
        T[:3, :3] = _matmul3(E_rate, T[:3, :3])
    for i in range(3):
        e_p[i] = T_meas[i, 3] - T[i, 3]
    X[:, :] = _matmul3(T_meas[:3, :3], T[:3, :3].T)


@njit(**_JIT)
def kalman_correct(T, e_p, e_r, kp0, kp1, kr1, E_gain, rates, v_world, w_world):
    """The Kalman filter's correction, in place: ``T``'s position by ``kp0 e_p``, its rotation
    ``E_gain R`` (``E_gain`` = exp3(kr0 e_r)) and one Newton step of the polar projection; with
    ``rates``, the departure rates by ``kp1 e_p`` and ``kr1 e_r`` (in place)."""
    for i in range(3):
        T[i, 3] += kp0 * e_p[i]
    R = _matmul3(E_gain, T[:3, :3])
    G = _matmul3(R.T, R)
    for i in range(3):
        for j in range(3):
            G[i, j] = (1.5 if i == j else 0.0) - 0.5 * G[i, j]
    T[:3, :3] = _matmul3(R, G)
    if rates:
        for i in range(3):
            v_world[i] += kp1 * e_p[i]
            w_world[i] += kr1 * e_r[i]


# -- the object's motion as the holding fingertips measure it (HeldContactMotion) -------------


@njit(**_JIT)
def held_contact_system(tips_prev, tips, p_world_prev, n_world_prev, rows, N, y, c):
    """The normal equations of the object's rigid motion over the last period from the fingers
    ``rows`` (k >= 3) that held it: their last contact points carried with the fingertips'
    motion (``tips_prev`` -> ``tips``, (nf, 4, 4)), compared in the contacts' tangent planes
    (normals ``n_world_prev``), linear in the Cayley parameters ``x = (w, g)`` (see
    :class:`handctl.controller.estimation.HeldContactMotion`): per contact, the carried point
    ``q = R_now R_prev^T (p - t_prev) + t_now``, ``d = q - p``, ``s = (p - c) + (q - c)``,
    ``E = [I, -[s]x]`` (3, 6), the tangent projector ``T = I - n n^T``; ``N = sum E^T T E``,
    ``y = sum E^T T d``. Writes ``N`` (6, 6), ``y`` (6, 1) and the contacts' centroid ``c``
    (3,); the caller solves ``N x = y`` and :func:`held_contact_finish` makes the motion."""
    k = rows.shape[0]
    P = np.empty((k, 3))
    Q = np.empty((k, 3))
    for r in range(k):
        i = rows[r]
        A, B = tips_prev[i], tips[i]
        C = np.empty((3, 3))  # R_now R_prev^T
        for a in range(3):
            for b in range(3):
                C[a, b] = B[a, 0] * A[b, 0] + B[a, 1] * A[b, 1] + B[a, 2] * A[b, 2]
        d0 = p_world_prev[i, 0] - A[0, 3]
        d1 = p_world_prev[i, 1] - A[1, 3]
        d2 = p_world_prev[i, 2] - A[2, 3]
        for a in range(3):
            P[r, a] = p_world_prev[i, a]
            Q[r, a] = _dot3(C[a, 0], C[a, 1], C[a, 2], d0, d1, d2) + B[a, 3]
    for a in range(3):
        sc = P[0, a]
        for r in range(1, k):
            sc += P[r, a]
        c[a] = sc / k
    E = np.zeros((3, 6))
    Tp = np.empty((3, 3))
    ET = np.empty((6, 3))
    for r in range(k):
        i = rows[r]
        s0 = (P[r, 0] - c[0]) + (Q[r, 0] - c[0])
        s1 = (P[r, 1] - c[1]) + (Q[r, 1] - c[1])
        s2 = (P[r, 2] - c[2]) + (Q[r, 2] - c[2])
        e0, e1, e2 = Q[r, 0] - P[r, 0], Q[r, 1] - P[r, 1], Q[r, 2] - P[r, 2]
        E[:, :] = 0.0
        E[0, 0] = E[1, 1] = E[2, 2] = 1.0
        E[0, 4], E[0, 5] = s2, -s1
        E[1, 3], E[1, 5] = -s2, s0
        E[2, 3], E[2, 4] = s1, -s0
        n0, n1, n2 = n_world_prev[i, 0], n_world_prev[i, 1], n_world_prev[i, 2]
        nn = (n0, n1, n2)
        for a in range(3):
            for b in range(3):
                Tp[a, b] = (1.0 if a == b else 0.0) - nn[a] * nn[b]
        for a in range(6):  # E^T T
            for b in range(3):
                ET[a, b] = E[0, a] * Tp[0, b] + E[1, a] * Tp[1, b] + E[2, a] * Tp[2, b]
        for a in range(6):  # N += E^T T E, y += E^T T e
            for b in range(6):
                s = ET[a, 0] * E[0, b] + ET[a, 1] * E[1, b] + ET[a, 2] * E[2, b]
                N[a, b] = s if r == 0 else N[a, b] + s
            s = _dot3(ET[a, 0], ET[a, 1], ET[a, 2], e0, e1, e2)
            y[a, 0] = s if r == 0 else y[a, 0] + s


@njit(**_JIT)
def held_contact_finish(x, c, max_step, M):
    """The rigid motion ``M`` (4, 4) of the Cayley parameters ``x`` (6, 1) (translation, g)
    about the centroid ``c`` (3,) (see :func:`held_contact_system`); True, or False where it is
    not plausible (non-finite, beyond ``max_step`` = (translation [m], rotation [rad]))."""
    for a in range(6):
        if not math.isfinite(x[a, 0]):
            return False
    g0, g1, g2 = x[3, 0], x[4, 0], x[5, 0]
    half = 0.5 * max_step[1]
    if not _dot3(g0, g1, g2, g0, g1, g2) < half * half:
        return False
    G = np.array([[0.0, -g2, g1], [g2, 0.0, -g0], [-g1, g0, 0.0]])
    Im = np.empty((3, 3))
    Ip = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            e = 1.0 if a == b else 0.0
            Im[a, b] = e - G[a, b]
            Ip[a, b] = e + G[a, b]
    inv = _inverse3(Im)
    R = _matmul3(inv, Ip)
    u0 = _dot3(inv[0, 0], inv[0, 1], inv[0, 2], x[0, 0], x[1, 0], x[2, 0])
    u1 = _dot3(inv[1, 0], inv[1, 1], inv[1, 2], x[0, 0], x[1, 0], x[2, 0])
    u2 = _dot3(inv[2, 0], inv[2, 1], inv[2, 2], x[0, 0], x[1, 0], x[2, 0])
    if _dot3(u0, u1, u2, u0, u1, u2) > max_step[0] * max_step[0]:
        return False
    M[:, :] = 0.0
    M[3, 3] = 1.0
    u = (u0, u1, u2)
    for a in range(3):
        for b in range(3):
            M[a, b] = R[a, b]
        M[a, 3] = c[a] + u[a] - _dot3(R[a, 0], R[a, 1], R[a, 2], c[0], c[1], c[2])
    return True


@njit(**_JIT)
def kalman_update(T, T_meas, motion, has_motion, rates, dt, v_world, w_world, gains):
    """One period of the pose Kalman filter, in place on ``T`` (4, 4) and the departure rates
    ``v_world``, ``w_world`` (3,) (see :class:`handctl.controller.pose.PoseKalmanFilter`):
    :func:`kalman_predict` with ``E_rate = exp3(dt w_world)``, then :func:`kalman_correct`
    with the orientation's innovation ``e_r = log3(R_meas R^T)`` and ``E_gain = exp3(kr0
    e_r)``. ``gains`` = (kp0, kp1, kr0, kr1), the Kalman gains of position and orientation."""
    kp0, kp1, kr0, kr1 = gains[0], gains[1], gains[2], gains[3]
    E_rate = np.eye(3)
    if rates:
        w = np.empty(3)
        for i in range(3):
            w[i] = dt * w_world[i]
        exp3(w, E_rate)
    e_p, X = np.empty(3), np.empty((3, 3))
    kalman_predict(T, motion, has_motion, rates, dt, v_world, E_rate, T_meas, e_p, X)
    e_r = np.empty(3)
    log3(X, e_r)  # world frame
    E_gain = np.empty((3, 3))
    exp3(kr0 * e_r, E_gain)
    kalman_correct(T, e_p, e_r, kp0, kp1, kr1, E_gain, rates, v_world, w_world)


@njit(**_JIT)
def held_contact_motion(tips_prev, tips, p_world_prev, n_world_prev, held, max_step, M):
    """The object's rigid motion ``M`` (4, 4) over the last period from the fingers ``held``
    (nf,) bool that held it (see :class:`handctl.controller.held_motion.HeldContactMotion`):
    the normal equations of :func:`held_contact_system`, solved (:func:`solve`), the motion of
    :func:`held_contact_finish`. False where fewer than three fingers held, the equations are
    singular or the motion is not plausible (``max_step``: translation [m], rotation [rad])."""
    k = 0
    for i in range(held.shape[0]):
        if held[i]:
            k += 1
    if k < 3:
        return False
    rows = np.empty(k, dtype=np.int64)
    k = 0
    for i in range(held.shape[0]):
        if held[i]:
            rows[k] = i
            k += 1
    N, y, c = np.empty((6, 6)), np.empty((6, 1)), np.empty(3)
    held_contact_system(tips_prev, tips, p_world_prev, n_world_prev, rows, N, y, c)
    x = np.empty((6, 1))
    if not solve(N, y[:, 0], x[:, 0]):
        return False
    return held_contact_finish(x, c, max_step, M)


@njit(**_JIT)
def held_over_period(in_contact, valid, roles, touching_prev, held):
    """``held`` (nf,) bool: the passive fingers (``roles`` 1) touching the object now and a
    period ago, touching meaning reported by the tactile sensor (``in_contact``) and believed
    (``valid``); ``touching_prev`` (nf,) bool becomes this period's touching (in place)."""
    for i in range(in_contact.shape[0]):
        touching = in_contact[i] and valid[i]
        held[i] = touching and touching_prev[i] and roles[i] == 1
        touching_prev[i] = touching


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
