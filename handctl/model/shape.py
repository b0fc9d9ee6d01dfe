"""What exploration reveals: fits of the contact point cloud collected in the object frame.

The contacts the fingers visit, expressed in the tracked object frame, sample the unknown
surface (paper Fig. 7a). A sphere fit gives centre and radius; beyond the paper, a general
quadric fit (ellipsoids and other smooth shapes) gives the centre and semi-axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handctl.errors import InputError


@dataclass(frozen=True)
class SphereFit:
    """centre (3,) [m], radius [m], rms residual [m], points used."""

    centre: np.ndarray
    radius: float
    rms: float
    n: int


@dataclass(frozen=True)
class QuadricFit:
    """Quadric ``x^T A x + b^T x + c = 0``; for an ellipsoid, centre (3,) [m] and semi-axes (3,)
    [m] (sorted, along ``axes`` columns); ``is_ellipsoid`` False for other quadrics."""

    A: np.ndarray
    b: np.ndarray
    c: float
    centre: np.ndarray
    semi_axes: np.ndarray
    axes: np.ndarray
    is_ellipsoid: bool
    rms: float
    n: int


def _points(points, minimum: int) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {p.shape}")
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < minimum:
        raise InputError(f"need at least {minimum} finite points for this fit, got {len(p)}")
    return p


def fit_sphere(points, iterations: int = 10) -> SphereFit:
    """Least-squares sphere: the algebraic fit, then Gauss-Newton on the geometric distance."""
    p = _points(points, 4)
    # |p|^2 = 2 c.p + (r^2 - |c|^2): linear in (c, k)
    A = np.column_stack([2 * p, np.ones(len(p))])
    sol, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", p, p), rcond=None)
    c = sol[:3]
    r = np.sqrt(max(sol[3] + c @ c, 1e-12))
    for _ in range(iterations):
        d = p - c
        dist = np.linalg.norm(d, axis=1)
        res = dist - r
        J = np.column_stack([-d / dist[:, None], -np.ones(len(p))])
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c, r = c + step[:3], r + step[3]
        if np.abs(step).max() < 1e-10:
            break
    res = np.linalg.norm(p - c, axis=1) - r
    return SphereFit(c, float(abs(r)), float(np.sqrt(np.mean(res**2))), len(p))


def fit_quadric(points) -> QuadricFit:
    """Algebraic fit of a general quadric (10 coefficients, unit norm) by SVD."""
    p = _points(points, 9)
    scale = np.abs(p).max() or 1.0
    x, y, z = (p / scale).T
    D = np.column_stack(
        [x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, x, y, z, np.ones_like(x)]
    )
    _, _, Vt = np.linalg.svd(D, full_matrices=False)
    a = Vt[-1]
    A = np.array([[a[0], a[3], a[4]], [a[3], a[1], a[5]], [a[4], a[5], a[2]]]) / scale**2
    b = a[6:9] / scale
    c = float(a[9])
    centre = -0.5 * np.linalg.solve(A, b) if abs(np.linalg.det(A)) > 1e-300 else np.full(3, np.nan)
    k = centre @ A @ centre - c if np.all(np.isfinite(centre)) else np.nan
    w, V = np.linalg.eigh(A)
    is_ellipsoid = bool(np.all(np.isfinite(centre)) and np.all(w * np.sign(k) > 0))
    semi = np.sqrt(k / w) if is_ellipsoid else np.full(3, np.nan)
    order = np.argsort(semi) if is_ellipsoid else np.arange(3)
    alg = np.einsum("ij,jk,ik->i", p, A, p) + p @ b + c
    grad = 2 * p @ A + b
    rms = float(np.sqrt(np.mean((alg / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)) ** 2)))
    return QuadricFit(A, b, c, centre, semi[order], V[:, order], is_ellipsoid, rms, len(p))
