"""Geometry of the centroid planner: directions toward the contact centroid, the range basis
of the directions and the projected load, in Python floats (a handful of contacts is far
cheaper in float arithmetic than in numpy calls of ~1 us each)."""

from __future__ import annotations

import math

import numpy as np

from handctl.forces.validation import ForcePlanInputError, _check_positions

# --------------------------------------------------------------------------------------------
# centroid planner: geometry (pure Python on the hot path: a handful of contacts is far cheaper
# in float arithmetic than in numpy calls of ~1 us each)


class _CentroidGeometry:
    """Per-cycle data of the centroid QP of m >= 2 passive contacts, as Python floats.

    Attributes:
        d: m unit directions (x, y, z) toward the centroid.
        Q: None (r = 3, Q = I) or r orthonormal (x, y, z) rows spanning span{d_i} (r = 1, 2).
        Dr: r rows of m floats, ``Q D`` (D = [d_1 ... d_m] (3, m)).
        rhs: r floats, ``Q b`` with ``b = -f_ext``.
        b: ``-f_ext`` (3 floats).
        unreachable: ``|b - Q^T Q b|`` [N], the part of f_ext no magnitudes can balance.
        M: ``Dr Dr^T`` entries, upper triangle row by row (r = 3: 6, r = 2: 3, r = 1: 1).
        sd: ``sum_i d_i`` (3 floats).
    """

    __slots__ = ("d", "Q", "Dr", "rhs", "b", "unreachable", "M", "sd")

    @property
    def m(self) -> int:
        return len(self.d)

    @property
    def r(self) -> int:
        return len(self.Dr)


def _centroid_geometry(pts: list, b: tuple, rank_tol: float, min_distance: float):
    """Directions, range basis and projected right-hand side; None if a contact is on the
    centroid. ``pts``: m >= 2 contact positions as (x, y, z) float tuples/lists; ``b = -f_ext``."""
    m = len(pts)
    cx = cy = cz = 0.0
    for x, y, z in pts:
        cx += x
        cy += y
        cz += z
    inv = 1.0 / m
    cx *= inv
    cy *= inv
    cz *= inv
    d = []
    sxx = sxy = sxz = syy = syz = szz = 0.0
    sdx = sdy = sdz = 0.0
    for x, y, z in pts:
        x = cx - x
        y = cy - y
        z = cz - z
        dist = math.sqrt(x * x + y * y + z * z)
        if dist < min_distance:
            return None
        s = 1.0 / dist
        x *= s
        y *= s
        z *= s
        d.append((x, y, z))
        sdx += x
        sdy += y
        sdz += z
        sxx += x * x
        sxy += x * y
        sxz += x * z
        syy += y * y
        syz += y * z
        szz += z * z
    geo = _CentroidGeometry()
    geo.d = d
    geo.b = b
    geo.sd = (sdx, sdy, sdz)
    Q = None
    if m == 2:  # d_1 = -d_0: the line through both contacts
        Q = [d[0]]
    elif m == 3:  # three points are coplanar: Gram-Schmidt in their plane
        ex, ey, ez = d[0]
        vx, vy, vz = d[1]
        c = vx * ex + vy * ey + vz * ez
        vx -= c * ex
        vy -= c * ey
        vz -= c * ez
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        Q = [d[0], (vx / nv, vy / nv, vz / nv)] if nv > rank_tol else _range_basis_eigh(d, rank_tol)
    else:
        det = (
            sxx * (syy * szz - syz * syz)
            - sxy * (sxy * szz - syz * sxz)
            + sxz * (sxy * syz - syy * sxz)
        )
        tr3 = (sxx + syy + szz) / 3.0
        # det / (tr/3)^3 <= 27 s_min^2 / s_max^2: passing proves s_min / s_max > rank_tol
        if not det > 27.0 * rank_tol * rank_tol * tr3 * tr3 * tr3:
            Q = _range_basis_eigh(d, rank_tol)
    bx, by, bz = b
    geo.Q = Q
    if Q is None:
        geo.Dr = [[v[0] for v in d], [v[1] for v in d], [v[2] for v in d]]
        geo.rhs = [bx, by, bz]
        geo.unreachable = 0.0
        geo.M = (sxx, sxy, sxz, syy, syz, szz)
        return geo
    Dr = [[qx * x + qy * y + qz * z for x, y, z in d] for qx, qy, qz in Q]
    geo.Dr = Dr
    geo.rhs = [qx * bx + qy * by + qz * bz for qx, qy, qz in Q]
    rest = bx * bx + by * by + bz * bz - _dot(geo.rhs, geo.rhs)
    geo.unreachable = math.sqrt(rest) if rest > 0.0 else 0.0
    if len(Dr) == 1:
        geo.M = (_dot(Dr[0], Dr[0]),)
    elif len(Dr) == 2:
        geo.M = (_dot(Dr[0], Dr[0]), _dot(Dr[0], Dr[1]), _dot(Dr[1], Dr[1]))
    else:  # r = 3 found by the slow path: Q is a rotation
        geo.M = tuple(_dot(Dr[i], Dr[j]) for i in range(3) for j in range(i, 3))
    return geo


def _range_basis_eigh(d: list, rank_tol: float) -> list:
    """Orthonormal basis (r tuples) of span{d_i} from the eigenvectors of D D^T (slow path)."""
    D = np.array(d)
    w, V = np.linalg.eigh(D.T @ D)  # ascending; singular values of D are sqrt(w)
    keep = w > (rank_tol * rank_tol) * w[-1]
    return [tuple(v) for v in V[:, keep][:, ::-1].T.tolist()]


def centroid_directions(p_world_contact, min_distance: float = 1e-6) -> np.ndarray:
    """Unit directions (nc, 3) from each contact toward the contact centroid (paper Fig. 1).

    Raises:
        ForcePlanError: fewer than 2 contacts, or a contact within ``min_distance`` [m] of the
            centroid (no direction).
    """
    p = _check_positions(p_world_contact)
    if p.shape[0] < 2:
        raise ForcePlanInputError(f"need >= 2 contacts (nc, 3); got shape {p.shape}")
    geo = _centroid_geometry(p.tolist(), (0.0, 0.0, 0.0), 1e-9, min_distance)
    if geo is None:
        raise ForcePlanInputError(f"a contact lies within {min_distance} m of the centroid")
    return np.array(geo.d)


def _dot(u, v) -> float:
    # the order of sum(a * b for a, b in zip(u, v)) without the generator
    s = 0
    for a, b in zip(u, v, strict=False):
        s += a * b
    return s
