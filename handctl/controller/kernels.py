"""Compiled kernels of the control cycle: the per-finger passes over small preallocated arrays.

A hand has a handful of fingers, so every numpy call on a (nf, 3) array costs about as much as
the arithmetic of all fingers; in plain Python floats the interpreter's cost per operation is what
remains. These functions are compiled once by numba (``njit(cache=True)``: the machine code is
cached on disk, so only the first run on a machine pays the compilation) and run the per-finger
loops at the speed of C. Python only orchestrates: Pinocchio computes the kinematics, the force
planner its plan, and these kernels the rest of the cycle.

Numerics. Each kernel is written as the equation it implements (plain loops over the fingers
and the three axes), and is the one implementation of its computation: the tests check it
against a numpy expression of the math, finite differences and known answers, to round-off
(1e-9), not to the bits of one CPU. No ``fastmath``: the compiled loops keep IEEE semantics (NaN
propagates, sums are taken in the order written), so an outcome never hinges on how a BLAS
kernel of the day orders its sums.

Clips follow ``np.minimum``/``np.maximum``: a NaN passes through (:func:`_np_max`,
:func:`_np_min`), so a fault upstream stays visible instead of being clipped into a number.

Every kernel is pure: it returns new arrays and leaves its inputs untouched (callers, e.g. the
episode's log, may hold the arrays of the previous cycle).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handctl.resources import numba_cache_to_user_folder

# cache: compile once per machine (numba stores the code in the user cache folder,
# handctl.resources.cache_dir("numba"), not next to this file in site-packages; the setting is
# put back at the end of this module); error_model "numpy": a division by zero
# gives inf/NaN as in numpy (then caught by the callers' checks) instead of raising.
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


# -- checks of the hot path -------------------------------------------------------------------


@njit(**_JIT)
def rotation_ok(T, tol):
    """True if the upper-left 3x3 block of ``T`` is orthonormal with det +1 (within ``tol``).

    The rows' Gram matrix ``R R^T`` within ``tol`` of ``I`` entry by entry, and ``det R > 0``."""
    a, b, c = T[0, 0], T[0, 1], T[0, 2]
    d, e, f = T[1, 0], T[1, 1], T[1, 2]
    g, h, i = T[2, 0], T[2, 1], T[2, 2]
    worst = abs(a * a + b * b + c * c - 1.0)
    worst = max(worst, abs(d * d + e * e + f * f - 1.0))
    worst = max(worst, abs(g * g + h * h + i * i - 1.0))
    worst = max(worst, abs(a * d + b * e + c * f))
    worst = max(worst, abs(a * g + b * h + c * i))
    worst = max(worst, abs(d * g + e * h + f * i))
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    # NaN: every comparison is False, so a NaN entry fails here (max() keeps the first NaN
    # only if it comes first, hence the explicit test)
    if worst != worst:
        return False
    return worst < tol and det > 0


@njit(**_JIT)
def rigid_ok(T, tol):
    """True if ``T`` (4, 4) is finite, its rotation block a rotation and its last row 0 0 0 1."""
    for i in range(4):
        for j in range(4):
            if not math.isfinite(T[i, j]):
                return False
    bottom = max(abs(T[3, 0]), abs(T[3, 1]), abs(T[3, 2]), abs(T[3, 3] - 1.0))
    return rotation_ok(T, tol) and bottom < tol


@njit(**_JIT)
def observation_ok(t, q, dq, f_normal, in_contact, p_contact, n_contact, T):
    """Every reading that should be a number is one (contact readings only where in contact;
    the sum of squares is finite, so a value beyond ~1e154 is refused too), and the tracked pose
    ``T`` (4, 4) has a rotation block. Shapes are the caller's to check."""
    acc = 0.0
    for x in q:
        acc += x * x
    for x in dq:
        acc += x * x
    for x in f_normal:
        acc += x * x
    for i in range(in_contact.shape[0]):
        if in_contact[i]:
            for k in range(3):
                v = p_contact[i, k] + n_contact[i, k]
                acc += v * v
    for i in range(4):
        for j in range(4):
            acc += T[i, j] * T[i, j]
    if not math.isfinite(acc + t):
        return False
    return rotation_ok(T, 1e-3)


# -- contact estimation -----------------------------------------------------------------------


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


# -- the controller's bookkeeping between estimation and force plan ---------------------------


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


# -- pose motions of eq. (1) ------------------------------------------------------------------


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


# -- the control law --------------------------------------------------------------------------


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


# -- inverse kinematics -----------------------------------------------------------------------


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


# -- the pose Kalman filter (handctl.controller.estimation.PoseKalmanFilter)
# -------------------------------


@njit(**_JIT)
def _matmul3(X, Y):
    """``X @ Y`` of (3, 3) arrays (or views)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = X[i, 0] * Y[0, j] + X[i, 1] * Y[1, j] + X[i, 2] * Y[2, j]
    return out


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


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
