"""Closed form of the centroid QP while no bound is active (its KKT system)."""

from __future__ import annotations

from handctl.forces.centroid_geometry import _CentroidGeometry


def _centroid_closed_form(geo: _CentroidGeometry, f_nominal: float) -> list | None:
    """KKT solution of ``min |f - f_nom|^2 s.t. Dr f = rhs`` without bounds (list of m floats):
    ``f_i = f_nom + d_i . Q^T y`` with ``(Dr Dr^T) y = rhs - f_nom Q sum_i d_i``; None if
    ``Dr Dr^T`` is singular."""
    Q = geo.Q
    sx, sy, sz = geo.sd
    if Q is None:
        r0, r1, r2 = (v - f_nominal * s for v, s in zip(geo.rhs, geo.sd, strict=False))
    else:
        res = [
            v - f_nominal * (qx * sx + qy * sy + qz * sz)
            for v, (qx, qy, qz) in zip(geo.rhs, Q, strict=False)
        ]
    M = geo.M
    if len(M) == 6:  # r = 3: adjugate of [[a b c] [b e g] [c g k]]
        a, b, c, e, g, k = M
        A00 = e * k - g * g
        A01 = c * g - b * k
        A02 = b * g - c * e
        det = a * A00 + b * A01 + c * A02
        if not det > 0.0:
            return None
        A11 = a * k - c * c
        A12 = b * c - a * g
        A22 = a * e - b * b
        if Q is not None:
            r0, r1, r2 = res
        inv = 1.0 / det
        y = (
            (A00 * r0 + A01 * r1 + A02 * r2) * inv,
            (A01 * r0 + A11 * r1 + A12 * r2) * inv,
            (A02 * r0 + A12 * r1 + A22 * r2) * inv,
        )
    elif len(M) == 3:
        a, b, c = M
        det = a * c - b * b
        if not det > 0.0:
            return None
        y = ((c * res[0] - b * res[1]) / det, (a * res[1] - b * res[0]) / det)
    else:
        if not M[0] > 0.0:
            return None
        y = (res[0] / M[0],)
    if Q is None:
        gx, gy, gz = y
    else:
        gx = sum(yk * q[0] for yk, q in zip(y, Q, strict=False))
        gy = sum(yk * q[1] for yk, q in zip(y, Q, strict=False))
        gz = sum(yk * q[2] for yk, q in zip(y, Q, strict=False))
    return [f_nominal + gx * x + gy * y_ + gz * z for x, y_, z in geo.d]
