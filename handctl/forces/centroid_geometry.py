"""Geometry of the centroid planner: directions toward the contact centroid, the range basis
of the directions and the projected load, as the Python paths (OSQP, DAQP, qpsolvers, the QP
builders) take them; computed by the compiled kernel of the hot path
(:func:`handctl.forces.kernels.centroid_geometry`), numpy's eigh where its rank test cannot
settle the rank."""

from __future__ import annotations

import math

import numpy as np

from handctl.forces import kernels
from handctl.forces.validation import ForcePlanInputError, _check_positions


class _CentroidGeometry:
    """Per-cycle data of the centroid QP of m >= 2 passive contacts, as Python floats.

    Attributes:
        d: m unit directions (x, y, z) toward the centroid.
        Q: None (r = 3, Q = I) or r orthonormal (x, y, z) rows spanning span{d_i} (r = 1, 2).
        Dr: r rows of m floats, ``Q D`` (D = [d_1 ... d_m] (3, m)).
        rhs: r floats, ``Q b`` with ``b = -f_ext``.
        b: ``-f_ext`` (3 floats).
        unreachable: ``|b - Q^T Q b|`` [N], the part of f_ext no magnitudes can balance.
    """

    __slots__ = ("d", "Q", "Dr", "rhs", "b", "unreachable")

    @property
    def m(self) -> int:
        return len(self.d)

    @property
    def r(self) -> int:
        return len(self.Dr)


def _centroid_geometry(pts, b: tuple, rank_tol: float, min_distance: float):
    """Directions, range basis and projected right-hand side; None if a contact is on the
    centroid. ``pts``: m >= 2 contact positions (m, 3) (an array or (x, y, z) rows);
    ``b = -f_ext``. The compiled :func:`handctl.forces.kernels.centroid_geometry` (the hot
    path's own geometry); numpy's eigh where its fast rank test cannot settle the rank."""
    p = np.ascontiguousarray(pts, dtype=np.float64)
    b_arr = np.array(b, dtype=np.float64)
    m = p.shape[0]
    d, Q, Dr, rhs = np.empty((m, 3)), np.empty((3, 3)), np.empty((3, m)), np.empty(3)
    code, r, identity, unreachable = kernels.centroid_geometry(
        p, -b_arr, rank_tol, min_distance, d, Q, Dr, rhs
    )
    if code == kernels.CODE_DEGENERATE:
        return None
    if code == kernels.CODE_SLOW_RANK:
        basis = _range_basis_eigh(d, rank_tol)  # (r, 3)
        r, identity = basis.shape[0], False
        Q[:r] = basis
        Dr[:r] = basis @ d.T
        rhs[:r] = basis @ b_arr
        rest = float(b_arr @ b_arr - rhs[:r] @ rhs[:r])
        unreachable = math.sqrt(rest) if rest > 0.0 else 0.0
    geo = _CentroidGeometry()
    geo.d = [tuple(row) for row in d.tolist()]
    geo.b = tuple(b_arr.tolist())
    geo.Q = None if identity else [tuple(row) for row in Q[:r].tolist()]
    geo.Dr = Dr[:r].tolist()
    geo.rhs = rhs[:r].tolist()
    geo.unreachable = float(unreachable)
    return geo


def _range_basis_eigh(d: np.ndarray, rank_tol: float) -> np.ndarray:
    """Orthonormal basis (r, 3) of span{d_i} from the eigenvectors of D D^T (slow path)."""
    w, V = np.linalg.eigh(d.T @ d)  # ascending; singular values of D are sqrt(w)
    keep = w > (rank_tol * rank_tol) * w[-1]
    return np.ascontiguousarray(V[:, keep][:, ::-1].T)


def centroid_directions(p_world_contact, min_distance: float = 1e-6) -> np.ndarray:
    """Unit directions (nc, 3) from each contact toward the contact centroid (paper Fig. 1).

    Raises:
        ForcePlanError: fewer than 2 contacts, or a contact within ``min_distance`` [m] of the
            centroid (no direction).
    """
    p = _check_positions(p_world_contact)
    if p.shape[0] < 2:
        raise ForcePlanInputError(f"need >= 2 contacts (nc, 3); got shape {p.shape}")
    geo = _centroid_geometry(p, (0.0, 0.0, 0.0), 1e-9, min_distance)
    if geo is None:
        raise ForcePlanInputError(f"a contact lies within {min_distance} m of the centroid")
    return np.array(geo.d)


def _dot(u, v) -> float:
    # the order of sum(a * b for a, b in zip(u, v)) without the generator
    s = 0
    for a, b in zip(u, v, strict=False):
        s += a * b
    return s
