"""The composite position/force law: eq. (1)'s pose error and contact motion, the force PI, the
step clip.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handctl.controller.kernels._cache import JIT as _JIT
from handctl.controller.kernels._cache import numba_cache_for_the_package
from handctl.controller.kernels.linalg import (
    _dot3,
    _matmul4,
    _np_max,
    _np_min,
    _rigid_inverse,
    exp6,
    log6,
)

# the numba cache in the user cache folder, keyed by the package's sources (put back at the end)
_restore_numba_cache = numba_cache_for_the_package()


@njit(**_JIT)
def target_motion(T_target, T_target_prev, F):
    """``F = O'(t) O'(t - dt)^-1`` (4, 4): the target's rigid motion over the last cycle."""
    F[:, :] = _matmul4(T_target, _rigid_inverse(T_target_prev))


@njit(**_JIT)
def pose_error(T_target, T_object, M):
    """``M = O' O^-1`` (4, 4): the rigid motion from the object's pose to the target's; returns
    the cosine of its rotation angle."""
    M[:, :] = _matmul4(T_target, _rigid_inverse(T_object))
    return (M[0, 0] + M[1, 1] + M[2, 2] - 1.0) * 0.5


@njit(**_JIT)
def _contact_motion(
    M,
    T_object,
    T_target,
    T_target_prev,
    T_object_prev,
    has_target_prev,
    has_object_prev,
    kp_dt,
    kd,
    max_translation,
):
    """The affine map of the contact points of eq. (1) and the target's motion.

    M: ``O' O^-1`` (4, 4) with its rotation already clipped (see :func:`pose_error`); its
    translation is clipped here (in place) so that the object's centre moves at most
    ``max_translation`` [m]. Returns ``(A, F)``: ``A = kp dt (M - I) - kd (V - F)`` with ``V``
    the object's measured motion and ``F`` the target's motion over the last cycle (the damping
    term only when both are known and ``kd > 0``), and ``F`` (identity if unknown).
    """
    cx, cy, cz = T_object[0, 3], T_object[1, 3], T_object[2, 3]
    s0 = _dot3(M[0, 0], M[0, 1], M[0, 2], cx, cy, cz) + M[0, 3] - cx
    s1 = _dot3(M[1, 0], M[1, 1], M[1, 2], cx, cy, cz) + M[1, 3] - cy
    s2 = _dot3(M[2, 0], M[2, 1], M[2, 2], cx, cy, cz) + M[2, 3] - cz
    n = math.sqrt(_dot3(s0, s1, s2, s0, s1, s2))
    if n > max_translation:
        shrink = 1 - max_translation / n
        M[0, 3] -= s0 * shrink
        M[1, 3] -= s1 * shrink
        M[2, 3] -= s2 * shrink
    A = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            A[i, j] = kp_dt * (M[i, j] - (1.0 if i == j else 0.0))
    F = np.eye(4)
    if has_target_prev:
        F = _matmul4(T_target, _rigid_inverse(T_target_prev))
        if kd > 0 and has_object_prev:
            V = _matmul4(T_object, _rigid_inverse(T_object_prev))
            for i in range(4):
                for j in range(4):
                    A[i, j] -= kd * (V[i, j] - F[i, j])
    return A, F


@njit(**_JIT)
def lead_motion(F, twist_prev, has_twist_prev, gain, F_lead):
    """The feedforward's motion ``F_lead = exp6(xi + gain (xi - xi_prev))`` (4, 4) of the
    target's motion ``F`` (4, 4) of the last cycle, ``xi = log6(F)`` its twist and ``xi_prev``
    (``twist_prev`` (6,), if ``has_twist_prev``, else ``xi``) the last cycle's; ``gain`` =
    ``feedforward_lead / dt`` [-]. ``twist_prev`` becomes ``xi`` (in place)."""
    xi = np.empty(6)
    log6(F, xi)
    led = np.empty(6)
    for i in range(6):
        prev = twist_prev[i] if has_twist_prev else xi[i]
        led[i] = xi[i] + gain * (xi[i] - prev)
        twist_prev[i] = xi[i]
    exp6(led, F_lead)


#: indices of :func:`control_law`'s ``gains`` (built once from ``ControlParams`` and dt)
CONTROL_GAINS = (
    "step_f",  # largest change of a force set-point per cycle [N]
    "contact_compliance",  # [m/N]
    "servo_stiffness",  # [N m/rad]
    "kp_force",  # [-]
    "ki_dt",  # ki_force * dt [-]
    "dt",  # [s]
    "approach_step",  # approach_speed * dt [m]
    "max_step",  # max_contact_step [m]
    "kp_dt",  # kp_position * dt [-]
    "kd",  # kd_position [-]
    "max_translation",  # max_pose_error[0] [m]
    "cos_max_rotation",  # cos(max_pose_error[1]) [-]
    "feedforward",  # 1.0 or 0.0
    "feedforward_active",  # 1.0 or 0.0: the active finger's contact moves with the target too
)


@njit(**_JIT)
def control_law(
    roles,
    valid,
    engaged,
    engaged_prev,
    held_rows,
    J_held,
    directions,
    n_world,
    f_planned,
    f_desired_prev,
    force,
    err_prev,
    setpoint_prev,
    p_world,
    tangent_velocity,
    n_last,
    T_target,
    T_object,
    T_target_prev,
    T_object_prev,
    has_target_prev,
    has_object_prev,
    F_lead,
    given_F_lead,
    gains,
    f_desired,
    setpoint,
    err,
    dp,
    M,
    given_M,
):
    """Force set-points' slew limit, force PI, position law (eq. 1) and the step clip.

    The roles (nf,) (0 free, 1 passive, 2 active: explores), the contacts' validity, the
    engaged masks of this and the last cycle (a holding finger without contact seeks it); the
    held fingers (k,) and their contact Jacobians (k, 3, w); the force directions and the
    contact normals (object to finger) (nf, 3); the planned and the last force set-points (nf,)
    [N]; the filtered normal forces [N]; the last force errors and normal set-points (nf,);
    contact points (nf, 3) [m], the active finger's tangent velocity (nf, 3) [m/s], the last
    normals (nf, 3); the target's and the object's poses (4, 4), now and a cycle ago (if
    known); ``F_lead`` (4, 4): the target's motion the feedforward moves the contacts with if
    ``given_F_lead`` (the caller's lead of it, see ``ControlParams.feedforward_lead``), else the
    target's motion of the last cycle computed here; the ``gains`` of :data:`CONTROL_GAINS`; the
    outputs (below); ``M`` (4, 4): eq. (1)'s pose error ``O' O^-1``, computed here unless
    ``given_M``.

    Returns 1 if the pose error's rotation exceeds its limit, with ``M`` written and no output:
    the caller clips ``M``'s rotation (its angle, along its axis) and calls again with
    ``given_M``. Otherwise writes the force set-points after the slew limit ``f_desired`` [N],
    the normal set-points ``setpoint`` and the force errors ``err`` (nf,) (the last set-points
    and zero errors if no finger is engaged) and the effective contact displacements ``dp``
    (nf, 3) [m]; returns 0.
    """
    step_f, contact_compliance, servo_stiffness = gains[0], gains[1], gains[2]
    kp_force, ki_dt, dt, approach_step, max_step = gains[3], gains[4], gains[5], gains[6], gains[7]
    kp_dt, kd, max_translation, cos_max_rotation = gains[8], gains[9], gains[10], gains[11]
    any_engaged = False
    for i in range(engaged.shape[0]):
        if engaged[i]:
            any_engaged = True
    if any_engaged:
        if not given_M:
            if pose_error(T_target, T_object, M) < cos_max_rotation:
                return 1
        A, F = _contact_motion(
            M,
            T_object,
            T_target,
            T_target_prev,
            T_object_prev,
            has_target_prev,
            has_object_prev,
            kp_dt,
            kd,
            max_translation,
        )
    else:
        A = F = np.eye(4)  # not read: no finger is engaged
    use_ff = has_target_prev and gains[12] != 0.0
    ff_active = gains[13] != 0.0
    if use_ff and given_F_lead:
        F = F_lead
    nf = engaged.shape[0]
    # slew-rate limit: force set-points change smoothly across role changes; a contact just
    # made starts from what it measures
    for i in range(nf):
        f_prev = force[i] if (engaged[i] and not engaged_prev[i]) else f_desired_prev[i]
        f_desired[i] = _np_min(_np_max(f_planned[i], f_prev - step_f), f_prev + step_f)
    dp[:, :] = 0.0
    setpoint[:] = setpoint_prev
    err[:] = 0.0
    u = np.zeros((nf, 3))  # the force direction of each engaged finger, else 0
    if any_engaged:
        # force PI (velocity form) along the planned direction; the error is taken on the
        # normal reading, which sees the planned force's normal component
        for i in range(nf):
            if engaged[i]:
                d0, d1, d2 = directions[i, 0], directions[i, 1], directions[i, 2]
                n0, n1, n2 = -n_world[i, 0], -n_world[i, 1], -n_world[i, 2]  # into the object
                cos = d0 * n0 + d1 * n1 + d2 * n2
                cos = 0.2 if cos < 0.2 else cos
                cos = 1.0 if cos > 1.0 else cos
                f_expected = f_desired[i] * cos
                setpoint[i] = f_expected
                err[i] = f_expected - force[i]
                u[i, 0], u[i, 1], u[i, 2] = d0, d1, d2
            else:
                setpoint[i] = 0.0
        # gains per finger scaled by the finger's compliance along its force direction (servo
        # stiffness seen through the Jacobian, plus the contact's)
        compliance = np.empty(nf)
        compliance[:] = contact_compliance
        w = J_held.shape[2]
        for k in range(held_rows.shape[0]):
            i = held_rows[k]
            jtu_sq = 0.0  # |J^T u|^2
            for j in range(w):
                jtu = _dot3(
                    J_held[k, 0, j], J_held[k, 1, j], J_held[k, 2, j], u[i, 0], u[i, 1], u[i, 2]
                )
                jtu_sq += jtu * jtu
            compliance[i] += jtu_sq / servo_stiffness
        for i in range(nf):
            if not engaged[i]:
                continue
            if roles[i] == 2:  # active: the exploration velocity, no object-following
                x0 = tangent_velocity[i, 0] * dt
                x1 = tangent_velocity[i, 1] * dt
                x2 = tangent_velocity[i, 2] * dt
            else:
                p0, p1, p2 = p_world[i, 0], p_world[i, 1], p_world[i, 2]
                x0 = _dot3(p0, p1, p2, A[0, 0], A[0, 1], A[0, 2]) + A[0, 3]
                x1 = _dot3(p0, p1, p2, A[1, 0], A[1, 1], A[1, 2]) + A[1, 3]
                x2 = _dot3(p0, p1, p2, A[2, 0], A[2, 1], A[2, 2]) + A[2, 3]
            # hybrid: position feedback acts only in the plane orthogonal to the force direction
            u0, u1, u2 = u[i, 0], u[i, 1], u[i, 2]
            s = x0 * u0 + x1 * u1 + x2 * u2
            x0, x1, x2 = x0 - u0 * s, x1 - u1 * s, x2 - u2 * s
            if use_ff:
                if roles[i] == 2 and not ff_active:
                    x0, x1, x2 = x0 + 0.0, x1 + 0.0, x2 + 0.0
                else:
                    p0, p1, p2 = p_world[i, 0], p_world[i, 1], p_world[i, 2]
                    x0 += _dot3(p0, p1, p2, F[0, 0] - 1.0, F[0, 1], F[0, 2]) + F[0, 3]
                    x1 += _dot3(p0, p1, p2, F[1, 0], F[1, 1] - 1.0, F[1, 2]) + F[1, 3]
                    x2 += _dot3(p0, p1, p2, F[2, 0], F[2, 1], F[2, 2] - 1.0) + F[2, 3]
            e = err[i]
            push = compliance[i] * (kp_force * (e - err_prev[i]) + ki_dt * e)
            dp[i, 0], dp[i, 1], dp[i, 2] = x0 + u0 * push, x1 + u1 * push, x2 + u2 * push
    # lost or not yet made contacts of engaged roles: approach along the last normal
    for i in range(nf):
        if roles[i] != 0 and not valid[i]:
            dp[i, 0] = -n_last[i, 0] * approach_step
            dp[i, 1] = -n_last[i, 1] * approach_step
            dp[i, 2] = -n_last[i, 2] * approach_step
    for i in range(nf):
        x0, x1, x2 = dp[i, 0], dp[i, 1], dp[i, 2]
        step = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        step = 1e-15 if step < 1e-15 else step  # NaN stays NaN, as with np.maximum
        scale = max_step / step
        scale = 1.0 if scale > 1.0 else scale
        dp[i, 0], dp[i, 1], dp[i, 2] = x0 * scale, x1 * scale, x2 * scale
    return 0


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
