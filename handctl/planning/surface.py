"""A local fit of the unknown surface from the contact cloud the fingers have felt.

The contacts the gait records in the tracked object frame sample the object's surface where
the fingers have been (:meth:`handctl.planning.gait.FingerGait.contact_cloud`). The regrasp planner
needs the surface a few millimetres around a finger's contact, with its normal, so that it can
place a candidate point on the surface and predict the normal there (the paper's outlook: the
explored points serve shape reconstruction).

The choice: a **local quadric height field** (a Monge patch), fitted by weighted least squares
about the query point. In a frame whose z axis is the surface normal estimated from the
neighbourhood (the eigenvector of the smallest eigenvalue of its weighted covariance), the
surface is ``h(u, v) = a u^2 + b u v + c v^2 + d u + e v + f``. Why this and not the
alternatives:

- a sphere fit has one curvature: it cannot represent a cylinder (zero curvature along the
  axis) or an ellipsoid's two curvatures, and a global fit is wrong everywhere on a shape that
  is not one sphere; the local quadric has both principal curvatures and their directions;
- a global quadric (:func:`handctl.model.shape.fit_quadric`) needs the cloud to cover the object and
  is algebraic (its residual is not a distance); the local fit needs only the neighbourhood;
- a Gaussian process implicit surface models any shape but costs O(n^3) in the cloud's size
  (thousands of points), needs kernel hyper-parameters, and its normal is less direct;
- the height field is linear in its six coefficients (one small least squares), its normal and
  curvatures are closed-form, and with the cloud's noise (the paper's 3 mm raw, well under
  1 mm once filtered) a few hundred points in a ~1 cm patch fix it well.

The weights are Gaussian in the distance to the query (``sigma = radius / 2``), points beyond
``radius`` are left out, and the fit is done twice: the second time in the frame of the first
fit's normal at the query's foot, which removes the tilt of the PCA normal on a curved patch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handctl.errors import InputError


@dataclass(frozen=True)
class SurfacePatch:
    """A fitted local surface ``h(u, v)`` over a tangent frame.

    origin: the frame's origin (3,) [m] (the query's foot on the first fit). R: the frame's
    axes as columns (3, 3): tangents t1, t2 and the outward normal. coeffs: (a, b, c, d, e, f)
    of ``h`` [1/m, 1/m, 1/m, -, -, m]. rms: weighted residual of the fit along the normal [m].
    n: points used. radius: the neighbourhood's radius [m].
    """

    origin: np.ndarray
    R: np.ndarray
    coeffs: np.ndarray
    rms: float
    n: int
    radius: float

    def local(self, p: np.ndarray) -> np.ndarray:
        """Points (k, 3) [m] -> their (u, v, w) (k, 3) [m] in the patch frame."""
        return (np.atleast_2d(np.asarray(p, float)) - self.origin) @ self.R

    def height(self, uv: np.ndarray) -> np.ndarray:
        """h (k,) [m] at tangent coordinates (k, 2) [m]."""
        u, v = np.atleast_2d(np.asarray(uv, float)).T
        a, b, c, d, e, f = self.coeffs
        return a * u * u + b * u * v + c * v * v + d * u + e * v + f

    def point(self, uv: np.ndarray) -> np.ndarray:
        """Surface points (k, 3) [m] at tangent coordinates (k, 2) [m]."""
        uv = np.atleast_2d(np.asarray(uv, float))
        w = self.height(uv)
        return self.origin + np.column_stack([uv, w]) @ self.R.T

    def normal(self, uv: np.ndarray) -> np.ndarray:
        """Unit outward normals (k, 3) at tangent coordinates (k, 2) [m]:
        ``(-h_u, -h_v, 1)`` normalised, in the frame of the points."""
        u, v = np.atleast_2d(np.asarray(uv, float)).T
        a, b, c, d, e, _ = self.coeffs
        g = np.column_stack([-(2 * a * u + b * v + d), -(b * u + 2 * c * v + e), np.ones_like(u)])
        g /= np.linalg.norm(g, axis=1)[:, None]
        return g @ self.R.T

    def project(self, p: np.ndarray) -> np.ndarray:
        """The surface points (k, 3) [m] over ``p`` (k, 3) along the patch's normal (exact
        for a point on the patch, the foot of the normal to first order near it)."""
        return self.point(self.local(p)[:, :2])

    def curvatures(self) -> np.ndarray:
        """Principal curvatures (2,) [1/m] at the origin, ascending; positive where the surface
        bends away from its outward normal (convex: a sphere of radius r has 1/r, 1/r)."""
        a, b, c, d, e, _ = self.coeffs
        H = np.array([[2 * a, b], [b, 2 * c]])
        g2 = 1.0 + d * d + e * e
        # the shape operator of a graph at the origin: -H / sqrt(1 + |grad|^2) to first order
        return np.sort(np.linalg.eigvalsh(-H / np.sqrt(g2)))


def fit_local_surface(
    points: np.ndarray,
    query: np.ndarray,
    radius: float = 0.01,
    outward: np.ndarray | None = None,
    min_points: int = 12,
    regularised: bool = False,
    prior_curvature: float = 0.0,
) -> SurfacePatch:
    """Fit the surface within ``radius`` [m] of ``query`` (3,) [m] from ``points`` (n, 3) [m].

    outward: a direction (3,) the normal must point along (e.g. from the object's centre to the
    query, or a measured contact normal); without it, from the neighbourhood's centroid to
    ``query`` is not defined on a flat patch, so the normal's sign is the PCA's. min_points:
    fewer points within ``radius`` raise :class:`handctl.errors.InputError`.
    regularised: for a neighbourhood that may not span a plane (the path one finger slid
    along, a blob where it held): the frame is ``outward`` where the PCA normal is arbitrary
    (the second-smallest variance under ``_PLANAR_RATIO`` times the smallest, or the PCA normal
    over 45 degrees from ``outward``), and a ridge keeps the directions the points do not span
    at the prior's shape. Off: the plain weighted least squares (a line's fit is arbitrary
    across it).
    prior_curvature: with ``regularised``, the curvature [1/m] (positive convex) a direction
    the neighbourhood does not span takes (the ridge pulls the height field towards the
    umbilic ``-k/2 (u^2 + v^2)``; 0: a plane): e.g. that of a sphere fitted to the whole
    cloud, so that a patch along one finger's path bends across it as the object does.
    """
    p = np.asarray(points, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (n, 3), got {p.shape}")
    q = np.asarray(query, float)
    if q.shape != (3,) or not np.all(np.isfinite(q)):
        raise InputError(f"query must be a finite 3-vector, got {query!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise InputError(f"radius must be a positive distance [m], got {radius!r}")
    p = p[np.all(np.isfinite(p), axis=1)]
    d2 = np.einsum("ij,ij->i", p - q, p - q)
    near = p[d2 <= radius * radius]
    if len(near) < min_points:
        raise InputError(
            f"only {len(near)} points within {radius * 1e3:.1f} mm of the query, "
            f"need at least {min_points}"
        )
    w = np.exp(-d2[d2 <= radius * radius] / (2 * (0.5 * radius) ** 2))
    centroid = w @ near / w.sum()
    C = (near - centroid).T @ ((near - centroid) * w[:, None]) / w.sum()
    e, V = np.linalg.eigh(C)
    n = V[:, 0]
    if outward is not None and regularised:
        hint = np.asarray(outward, float) / np.linalg.norm(outward)
        # a neighbourhood that does not span a plane (the path one finger slid along, a blob
        # where it held) leaves the PCA normal arbitrary: the hint, a measured normal, is the
        # better frame, and the ridge below keeps the unseen directions flat in it
        if e[1] < _PLANAR_RATIO * e[0] or abs(n @ hint) < np.cos(np.deg2rad(45.0)):
            n = hint
        elif n @ hint < 0:
            n = -n
    elif outward is not None and np.dot(n, np.asarray(outward, float)) < 0:
        n = -n
    k = float(prior_curvature)
    if not np.isfinite(k):
        raise InputError(f"prior_curvature must be finite [1/m], got {prior_curvature!r}")
    ridge = _RIDGE if regularised else 0.0
    patch = _fit_in_frame(near, w, centroid, n, radius, k, ridge)
    # again, in the frame of the first fit's normal at the query's foot
    foot = patch.project(q[None])[0]
    n2 = patch.normal(patch.local(foot[None])[:, :2])[0]
    return _fit_in_frame(near, w, foot, n2, radius, k, ridge)


def _frame(n: np.ndarray) -> np.ndarray:
    """A right-handed frame (3, 3) whose third column is the unit ``n``."""
    n = n / np.linalg.norm(n)
    t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(n, t1), n])


#: the second-smallest variance of a neighbourhood over its smallest below which it spans no
#: plane (its PCA normal is arbitrary) [-]: a standard deviation ratio of 3
_PLANAR_RATIO = 9.0
#: the ridge on the height field's curvature and slope terms, relative to the fit's weight in
#: coordinates scaled to the neighbourhood (sigma = radius / 2), towards the prior (an umbilic
#: of ``prior_curvature``, no slope): a direction the points do not span takes the prior's
#: shape instead of the noise's (a well-spanned patch's coefficients move by ~1 % of their
#: spread)
_RIDGE = 1e-2


def _fit_in_frame(
    near, w, origin, n, radius, k_prior: float = 0.0, ridge_weight: float = 0.0
) -> SurfacePatch:
    R = _frame(n)
    u, v, h = ((near - origin) @ R).T
    A = np.column_stack([u * u, u * v, v * v, u, v, np.ones_like(u)])
    sw = np.sqrt(w)
    if ridge_weight:
        sigma = 0.5 * radius
        scale = np.array([sigma**2, sigma**2, sigma**2, sigma, sigma, 1.0])
        ridge = np.sqrt(ridge_weight * w.sum()) * np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
        prior = np.array([-0.5 * k_prior, 0.0, -0.5 * k_prior, 0.0, 0.0, 0.0]) * scale
        scaled, *_ = np.linalg.lstsq(
            np.vstack([A / scale * sw[:, None], ridge]),
            np.concatenate([h * sw, ridge @ prior]),
            rcond=None,
        )
        coeffs = scaled / scale
    else:
        coeffs, *_ = np.linalg.lstsq(A * sw[:, None], h * sw, rcond=None)
    res = A @ coeffs - h
    rms = float(np.sqrt(w @ res**2 / w.sum()))
    return SurfacePatch(np.asarray(origin, float), R, coeffs, rms, len(near), float(radius))
