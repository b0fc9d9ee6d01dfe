"""Compiled (numba) passes of the plants' per-cycle sensing: the contact merge, the drop test's
gap, the object pose and the sensor noise, each written once as its arithmetic.

A grasp has a handful of contacts and fingers: in numpy every step would be a ~1 µs call on a
(5, 3) array, in Python floats a few hundred bytecodes a finger. These kernels take MuJoCo's
arrays as they are (``data.contact``'s fields, ``data.efc_force``, ``data.xpos``) and write into
buffers the caller owns, so a cycle allocates only what it hands out. Sums run in the order of
the formulas (contact by contact, x then y then z), the same IEEE operations as the Python
floats they replace; no fused multiply-add (numba does not contract ``a * b + c`` unless asked).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handctl.resources import numba_cache_to_user_folder

# the kernels' numba cache in the user cache folder, not in site-packages (restored at the end)
_restore_numba_cache = numba_cache_to_user_folder()
_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_JIT)
def contact_force(efc_force, address, dim, friction, pyramidal, out):  # pragma: no cover
    """MuJoCo's ``mj_contactForce`` of one contact, its first three components: the force of
    geom1 on geom2 in the contact frame (normal, tangent 1, tangent 2) [N] into ``out`` (3,).

    efc_force: ``data.efc_force`` (nefc,); address, dim: the contact's ``efc_address`` and
    ``dim``; friction: its ``friction`` (5,) (pyramidal cones only). An elliptic cone stores
    the force itself; a pyramidal one the ``2 (dim - 1)`` edge forces (``mju_decodePyramid``:
    the normal is their sum, tangent i is ``mu_i (f_2i - f_2i+1)``).
    """
    out[0] = out[1] = out[2] = 0.0
    if address < 0:  # the contact is not a constraint (excluded, or beyond the margin)
        return
    if not pyramidal or dim == 1:
        for j in range(min(dim, 3)):
            out[j] = efc_force[address + j]
        return
    total = 0.0
    for j in range(2 * (dim - 1)):
        total += efc_force[address + j]
    out[0] = total
    for j in range(min(dim - 1, 2)):
        out[j + 1] = (efc_force[address + 2 * j] - efc_force[address + 2 * j + 1]) * friction[j]


@njit(**_JIT)
def merge_contacts(
    geom,
    frame,
    pos,
    efc_address,
    dim,
    friction,
    efc_force,
    pyramidal,
    obj_geom,
    geom_finger,
    geom_is_hand,
    in_contact,
    p_world_contact,
    n_world_contact,
    f_normal,
    f_world_contact,
):  # pragma: no cover
    """The contacts between the object and each finger's sensor geoms, merged per finger, into
    the (nf,) / (nf, 3) buffers ``in_contact``, ``p_world_contact``, ``n_world_contact``,
    ``f_normal`` and ``f_world_contact`` (the total contact force on the object [N]); returns
    the number of object contacts with other hand geoms.

    geom (ncon, 2), frame (ncon, 9), pos (ncon, 3), efc_address (ncon,), dim (ncon,),
    friction (ncon, 5): ``data.contact``'s fields (friction is read for a pyramidal cone only);
    efc_force: ``data.efc_force``; pyramidal: the model's cone. obj_geom: the object's geom
    id; geom_finger (ngeom,): the finger of a sensor geom, -1 for others; geom_is_hand
    (ngeom,): 1 for a hand geom.

    Per finger, over its contacts k with normal force ``fn_k = max(f_k . n_k, 0)`` [N]: the
    position is the force-weighted mean ``sum fn_k p_k / sum fn_k``, the normal (object to
    finger) ``m / |m|`` with ``m = sum fn_k n_k``, the normal force ``|m|``; a finger touches
    where ``sum fn_k > 0`` (NaN position and normal, 0 N elsewhere).
    """
    nf = in_contact.shape[0]
    acc = np.zeros((nf, 7))  # sum fn, sum fn p (3), sum fn n (3)
    f_world_contact[:] = 0.0
    f3 = np.empty(3)
    other = 0
    for k in range(geom.shape[0]):
        a, b = geom[k, 0], geom[k, 1]
        if a == obj_geom:
            partner, sign = b, -1.0  # the object is geom1: it receives -(force on geom2)
        elif b == obj_geom:
            partner, sign = a, 1.0
        else:
            continue
        i = geom_finger[partner]
        if i < 0:
            other += geom_is_hand[partner]
            continue
        contact_force(efc_force, efc_address[k], dim[k], friction[k], pyramidal, f3)
        f0, f1, f2 = f3[0], f3[1], f3[2]
        fr = frame[k]  # rows: normal (geom1 -> geom2), tangent 1, tangent 2
        fn = 0.0 if f0 < 0.0 else f0
        neg = -sign
        acc[i, 0] += fn
        for j in range(3):
            acc[i, 1 + j] += fn * pos[k, j]
            acc[i, 4 + j] += fn * (neg * fr[j])
            f_world_contact[i, j] += sign * (fr[j] * f0 + fr[3 + j] * f1 + fr[6 + j] * f2)
    for i in range(nf):
        total = acc[i, 0]
        if total > 0.0:
            nx, ny, nz = acc[i, 4], acc[i, 5], acc[i, 6]
            norm = math.sqrt(nx * nx + nz * nz + ny * ny)  # numpy's order of a 3-term sum
            in_contact[i] = True
            for j in range(3):
                p_world_contact[i, j] = acc[i, 1 + j] / total
            n_world_contact[i, 0] = nx / norm
            n_world_contact[i, 1] = ny / norm
            n_world_contact[i, 2] = nz / norm
            f_normal[i] = norm  # |sum fn_k n_k|: the force along the merged normal
        else:
            in_contact[i] = False
            p_world_contact[i, :] = np.nan
            n_world_contact[i, :] = np.nan
            f_normal[i] = 0.0
    return other


@njit(**_JIT)
def body_pose(xpos, xmat, body, out):  # pragma: no cover
    """``T_world_body`` (4, 4) into ``out`` from ``data.xpos`` (nbody, 3), ``data.xmat``
    (nbody, 9)."""
    for r in range(3):
        for c in range(3):
            out[r, c] = xmat[body, 3 * r + c]
        out[r, 3] = xpos[body, r]
        out[3, r] = 0.0
    out[3, 3] = 1.0


@njit(**_JIT)
def free_body_twist(qvel, dof, T_world_body, out):  # pragma: no cover
    """The twist (6,) [m/s, rad/s] of a free body in the world frame into ``out``: a free
    joint's ``qvel[dof : dof + 6]`` is its linear velocity (world) then its angular velocity
    (body frame), turned into the world by ``R_world_body`` (``T_world_body[:3, :3]``)."""
    for r in range(3):
        out[r] = qvel[dof + r]
    for r in range(3):
        out[3 + r] = (
            T_world_body[r, 0] * qvel[dof + 3]
            + T_world_body[r, 1] * qvel[dof + 4]
            + T_world_body[r, 2] * qvel[dof + 5]
        )


@njit(**_JIT)
def min_pad_gap(xpos, tip_bodies, tip_radii, x, y, z):  # pragma: no cover
    """The smallest distance [m] from a pad sphere's surface to the point (x, y, z) [m]:
    ``min_i |c_i - (x, y, z)| - r_i`` over the pad centres ``c_i = xpos[tip_bodies[i]]``."""
    gap = np.inf
    for i in range(tip_bodies.shape[0]):
        b = tip_bodies[i]
        dx, dy, dz = xpos[b, 0] - x, xpos[b, 1] - y, xpos[b, 2] - z
        g = math.sqrt(dx * dx + dy * dy + dz * dz) - tip_radii[i]
        if g < gap:
            gap = g
    return gap


@njit(**_JIT)
def rotate(T, x, y, z):  # pragma: no cover
    """``T[:3, :3] <- exp([w]x) T[:3, :3]`` in place for the rotation vector ``w = (x, y, z)``
    [rad] (T: (3, 3) or (4, 4)). Rodrigues: ``exp([w]x) = cos(t) I + sin(t) [k]x +
    (1 - cos(t)) k k^T`` with ``t = |w|``, ``k = w / t``; no change for ``t < 1e-12``."""
    t = math.sqrt(x * x + y * y + z * z)
    if t < 1e-12:
        return
    k = (x / t, y / t, z / t)
    s, c, v = math.sin(t), math.cos(t), 1.0 - math.cos(t)
    R = np.empty((3, 3))
    for r in range(3):
        for j in range(3):
            R[r, j] = v * k[r] * k[j]
        R[r, r] += c
    R[0, 1] -= s * k[2]
    R[0, 2] += s * k[1]
    R[1, 0] += s * k[2]
    R[1, 2] -= s * k[0]
    R[2, 0] -= s * k[1]
    R[2, 1] += s * k[0]
    M = T[:3, :3].copy()
    for r in range(3):
        for j in range(3):
            T[r, j] = R[r, 0] * M[0, j] + R[r, 1] * M[1, j] + R[r, 2] * M[2, j]


@njit(**_JIT)
def sense(
    in_contact,
    p_world_contact,
    n_world_contact,
    f_normal,
    T_world_object,
    z,
    noisy,
    s_position,
    s_force,
    s_object,
    s_rotation,
    c_out,
    p_out,
    n_out,
    f_out,
    T_out,
):  # pragma: no cover
    """A true reading as the sensors report it, into the ``*_out`` buffers: white noise on the
    touching fingers' contact positions (sigma ``s_position`` [m] per axis) and normal forces
    (``s_force`` [N]), on the object's position (``s_object`` [m]) and orientation (a random
    rotation vector, ``s_rotation`` [rad] per axis, applied in the world frame: :func:`rotate`);
    NaN position and normal, 0 N where a finger does not touch.

    z: one draw of ``7 nf + 6`` standard normals (``noisy``): 3 nf position, nf force, 3 nf
    normal (unused here), 3 object position and 3 object rotation values, whatever the contact
    state (one finger's contact does not shift another's noise).
    """
    nf = in_contact.shape[0]
    for i in range(nf):
        if in_contact[i]:
            c_out[i] = True
            for j in range(3):
                p = p_world_contact[i, j]
                p_out[i, j] = p + z[3 * i + j] * s_position if noisy else p
                n_out[i, j] = n_world_contact[i, j]
            f = f_normal[i]
            f_out[i] = f + z[3 * nf + i] * s_force if noisy else f
        else:
            c_out[i] = False
            for j in range(3):
                p_out[i, j] = np.nan
                n_out[i, j] = np.nan
            f_out[i] = 0.0
    T_out[:, :] = T_world_object
    if noisy:
        k = 7 * nf
        for j in range(3):
            T_out[j, 3] = T_world_object[j, 3] + z[k + j] * s_object
        if s_rotation > 0.0:
            rotate(T_out, z[k + 3] * s_rotation, z[k + 4] * s_rotation, z[k + 5] * s_rotation)


_restore_numba_cache()  # every kernel above is decorated: numba's setting back as it was
