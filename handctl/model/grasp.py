"""Grasp matrix and grasp quality measures (paper section IV-A).

Conventions (DESIGN.md): SI units, world-frame arrays named ``*_world_*``, numpy float64.

* Contact forces are stacked ``f = [f_1; ...; f_nc]`` (3*nc,), each in the world frame, and are the
  forces the fingers exert *on the object*. The object wrench is ``w = G @ f`` with
  ``w = [force (3,) [N]; torque about p_world_ref (3,) [N m]]``.
* Contact normals ``n_world_contact`` are unit *inward* normals: the direction a pushing finger
  exerts force on the object.

Every measure derived from ``G`` depends on two modelling choices that the paper leaves implicit:

1. the reference point ``p_world_ref`` the torques are taken about. Use the contact centroid
   (``p_world_contact.mean(axis=0)``): then the measures are invariant under rotations *and*
   translations of the whole grasp. (About a fixed point they are only rotation-invariant about
   that point.)
2. the length unit mixing forces [N] and torques [N m]. The paper uses the raw matrix (metres), so
   torque rows of a 5 cm object are ~40x smaller than force rows and dominate ``det``.
   ``torque_scale`` (a characteristic length L [m], e.g. the object radius) divides the torque rows
   by L, which makes the measures unit-consistent (and, for ``stability``, multiplies it by L**-3).

The fast functions (grasp matrix, stability, singular values) run every control cycle; they are
pure numpy without Python loops over contacts. Validate once with the public functions, or pass
``check=False`` / use :func:`_grasp_matrix_unchecked` on a hot path whose inputs are known good.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from handctl.errors import GraspError, InputError

__all__ = [
    "GraspInputError",
    "CONTACT_MODELS",
    "grasp_matrix",
    "stability",
    "singular_values",
    "sigma_min",
    "isotropy",
    "contact_frames",
    "friction_pyramid",
    "primitive_wrenches",
    "ferrari_canny_l1",
    "is_force_closure",
]

CONTACT_MODELS = ("point-friction", "frictionless")

#: Tolerance on ``| |n| - 1 |`` for an array to count as unit normals.
UNIT_NORMAL_TOL = 1e-6

#: Below ``det(G G^T) / prod(diag(G G^T))`` of this, :func:`stability` recomputes via the SVD.
_HADAMARD_RATIO = 1e-10


class GraspInputError(GraspError, InputError):
    """A grasp function got an argument of the wrong shape, non-finite, or out of range."""


# --------------------------------------------------------------------------------------------
# validation helpers (public boundary only)


def _as_array(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GraspInputError(f"{name} must be a float array; got {type(value).__name__}") from exc
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        raise GraspInputError(f"{name} contains NaN or inf: {arr!r}")


def _check_points(value, name: str, min_rows: int = 1) -> np.ndarray:
    arr = _as_array(value, name)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < min_rows:
        raise GraspInputError(
            f"{name} must have shape (nc, 3) with nc >= {min_rows}; got shape {arr.shape}"
        )
    _check_finite(arr, name)
    return arr


def _check_normals(value, name: str, nc: int) -> np.ndarray:
    arr = _check_points(value, name)
    if arr.shape[0] != nc:
        raise GraspInputError(
            f"{name} must have shape ({nc}, 3) like p_world_contact; got shape {arr.shape}"
        )
    norms = np.sqrt(np.einsum("ij,ij->i", arr, arr))
    bad = np.flatnonzero(np.abs(norms - 1.0) > UNIT_NORMAL_TOL)
    if bad.size:
        raise GraspInputError(
            f"{name} rows must be unit vectors; rows {bad.tolist()} have norms "
            f"{norms[bad].tolist()}"
        )
    return arr


def _check_vector3(value, name: str) -> np.ndarray:
    arr = _as_array(value, name)
    if arr.shape != (3,):
        raise GraspInputError(f"{name} must have shape (3,); got shape {arr.shape}")
    _check_finite(arr, name)
    return arr


def _check_G(value) -> np.ndarray:
    G = _as_array(value, "G")
    if G.ndim != 2 or G.shape[0] != 6 or G.shape[1] < 1:
        raise GraspInputError(f"G must have shape (6, m) with m >= 1; got shape {G.shape}")
    _check_finite(G, "G")
    return G


def _check_mu(mu) -> float:
    try:
        mu = float(mu)
    except (TypeError, ValueError) as exc:
        raise GraspInputError(f"mu must be a positive float; got {mu!r}") from exc
    if not np.isfinite(mu) or mu <= 0.0:
        raise GraspInputError(f"mu must be a finite friction coefficient > 0; got {mu!r}")
    return mu


def _check_n_faces(n_faces) -> int:
    if isinstance(n_faces, bool) or not isinstance(n_faces, (int, np.integer)) or n_faces < 3:
        raise GraspInputError(f"n_faces must be an integer >= 3; got {n_faces!r}")
    return int(n_faces)


def _check_torque_scale(torque_scale) -> float | None:
    if torque_scale is None:
        return None
    try:
        value = float(torque_scale)
    except (TypeError, ValueError) as exc:
        raise GraspInputError(
            f"torque_scale must be None or a length > 0 [m]; got {torque_scale!r}"
        ) from exc
    if not np.isfinite(value) or value <= 0.0:
        raise GraspInputError(
            f"torque_scale must be None or a length > 0 [m]; got {torque_scale!r}"
        )
    return value


# --------------------------------------------------------------------------------------------
# grasp matrix


def _grasp_matrix_unchecked(p_world_contact: np.ndarray, p_world_ref: np.ndarray) -> np.ndarray:
    """Point-contact-with-friction grasp matrix, no validation. (nc, 3), (3,) -> (6, 3*nc).

    Column block i is ``[I3; skew(p_i - p_ref)]``, so ``tau = sum_i (p_i - p_ref) x f_i``.
    """
    r = p_world_contact - p_world_ref
    nc = r.shape[0]
    G = np.zeros((6, nc, 3))
    G[0, :, 0] = 1.0
    G[1, :, 1] = 1.0
    G[2, :, 2] = 1.0
    # tau_x = r_y f_z - r_z f_y ; tau_y = r_z f_x - r_x f_z ; tau_z = r_x f_y - r_y f_x
    G[3, :, 1] = -r[:, 2]
    G[3, :, 2] = r[:, 1]
    G[4, :, 0] = r[:, 2]
    G[4, :, 2] = -r[:, 0]
    G[5, :, 0] = -r[:, 1]
    G[5, :, 1] = r[:, 0]
    return G.reshape(6, 3 * nc)


def _grasp_matrix_frictionless_unchecked(
    p_world_contact: np.ndarray, p_world_ref: np.ndarray, n_world_contact: np.ndarray
) -> np.ndarray:
    """Frictionless grasp matrix, no validation. (nc, 3), (3,), (nc, 3) -> (6, nc).

    Column i is ``[n_i; (p_i - p_ref) x n_i]``.
    """
    r = p_world_contact - p_world_ref
    return np.concatenate((n_world_contact.T, np.cross(r, n_world_contact).T), axis=0)


def grasp_matrix(
    p_world_contact,
    p_world_ref,
    contact_model: str = "point-friction",
    n_world_contact=None,
    *,
    check: bool = True,
) -> np.ndarray:
    """Grasp matrix G mapping stacked contact forces to the object wrench about ``p_world_ref``.

    Args:
        p_world_contact: contact positions (nc, 3) [m], world frame.
        p_world_ref: reference point (3,) [m] the torques are taken about (use the contact
            centroid for rotation/translation-invariant measures).
        contact_model: ``"point-friction"`` (3 force components per contact) or
            ``"frictionless"`` (force along the normal only; needs ``n_world_contact``).
        n_world_contact: unit inward normals (nc, 3), only for ``"frictionless"``.
        check: validate the inputs (shapes, finiteness, unit normals). ``False`` skips it on a
            hot path whose inputs were validated once.

    Returns:
        ``"point-friction"``: (6, 3*nc), column block i = ``[I3; skew(p_i - p_ref)]``;
        ``"frictionless"``: (6, nc), column i = ``[n_i; (p_i - p_ref) x n_i]``.
        The wrench on the object is ``G @ f`` with ``f`` the stacked forces (3*nc,) [N] or the
        normal force magnitudes (nc,) [N].
    """
    if contact_model not in CONTACT_MODELS:
        raise GraspInputError(
            f"contact_model must be one of {', '.join(CONTACT_MODELS)}; got {contact_model!r}"
        )
    if check:
        p = _check_points(p_world_contact, "p_world_contact")
        p_ref = _check_vector3(p_world_ref, "p_world_ref")
    else:
        p = np.asarray(p_world_contact, dtype=np.float64)
        p_ref = np.asarray(p_world_ref, dtype=np.float64)
    if contact_model == "point-friction":
        if n_world_contact is not None and check:
            _check_normals(n_world_contact, "n_world_contact", p.shape[0])
        return _grasp_matrix_unchecked(p, p_ref)
    if n_world_contact is None:
        raise GraspInputError(
            "contact_model='frictionless' needs n_world_contact of shape (nc, 3) "
            f"with nc = {p.shape[0]}"
        )
    if check:
        n = _check_normals(n_world_contact, "n_world_contact", p.shape[0])
    else:
        n = np.asarray(n_world_contact, dtype=np.float64)
    return _grasp_matrix_frictionless_unchecked(p, p_ref, n)


# --------------------------------------------------------------------------------------------
# measures of G


def _scaled(G: np.ndarray, torque_scale: float | None) -> np.ndarray:
    if torque_scale is None:
        return G
    Gs = G.copy()
    Gs[3:] /= torque_scale
    return Gs


def _svd(Gs: np.ndarray) -> np.ndarray:
    """Singular values of Gs, descending; LAPACK's failure re-raised as a :class:`GraspError`."""
    try:
        return np.linalg.svd(Gs, compute_uv=False)
    except np.linalg.LinAlgError as exc:
        raise GraspError(f"the SVD of G failed: {exc}") from exc


def _overflow(G: np.ndarray, torque_scale: float | None) -> None:
    """Raise for a G whose measure is beyond float range (contacts far beyond any hand)."""
    raise GraspInputError(
        f"G is too large for a finite measure: max |G| = {float(np.abs(G).max()):.3g}"
        f"{'' if torque_scale is None else f' with torque_scale = {torque_scale:.3g} m'}; "
        "are the contact positions in metres, about a nearby reference point?"
    )


def stability(G, torque_scale: float | None = None, *, check: bool = True) -> float:
    """Grasp stability ``sqrt(det(G G^T))`` (paper eq. 2), the volume measure of the wrench space.

    Args:
        G: grasp matrix (6, m) of the passive contacts (:func:`grasp_matrix`).
        torque_scale: optional characteristic length L [m]; the torque rows are divided by L
            before the measure (unit-consistent; the result scales with L**-3). ``None`` = raw
            matrix as in the paper.
        check: validate ``G`` (shape (6, m), finite).

    Returns:
        ``sqrt(max(det(G G^T), 0))`` (the product of the singular values of G; raw mixed units:
        m^3 with torque rows in [m], dimensionless with ``torque_scale``). A tiny negative
        determinant from rounding is clamped to 0, and when det is ill-determined (below 1e-10 of
        its Hadamard bound, a near rank-deficient G) the product of the singular values is
        returned instead, which is accurate down to ~1e-16 relative: exactly rank-deficient
        grasps (collinear contacts) give ~0, not rounding noise.

    The value depends on the reference point of G (use the contact centroid) and on the length
    unit (see the module docstring).
    """
    if check:
        G = _check_G(G)
        torque_scale = _check_torque_scale(torque_scale)
    Gs = _scaled(G, torque_scale)
    M = Gs @ Gs.T
    det = float(np.linalg.det(M))
    # Hadamard: 0 <= det(M) <= prod(diag(M)). Far below the bound, det is rounding noise of a
    # (near) rank-deficient G (~1e-16 relative); the product of singular values is exact there.
    if det < _HADAMARD_RATIO * float(np.prod(np.diagonal(M))):
        value = float(np.prod(_svd(Gs))) if Gs.shape[1] >= 6 else 0.0
    else:
        value = float(np.sqrt(det))
    if check and not np.isfinite(value):
        _overflow(G, torque_scale)
    return value


def singular_values(G, torque_scale: float | None = None, *, check: bool = True) -> np.ndarray:
    """The 6 singular values of G (6,), descending; zeros padded when G has fewer than 6 columns."""
    if check:
        G = _check_G(G)
        torque_scale = _check_torque_scale(torque_scale)
    s = _svd(_scaled(G, torque_scale))
    if check and not np.all(np.isfinite(s)):
        _overflow(G, torque_scale)
    if s.shape[0] < 6:
        s = np.concatenate((s, np.zeros(6 - s.shape[0])))
    return s


def sigma_min(G, torque_scale: float | None = None, *, check: bool = True) -> float:
    """Smallest singular value of G (the worst-direction measure of paper IV-A (i)).

    Zero when G has rank < 6 (e.g. fewer than 6 columns, collinear contacts). Depends on the
    reference point (use the contact centroid) and on ``torque_scale`` (L [m]; torque rows / L).
    """
    return float(singular_values(G, torque_scale, check=check)[-1])


def isotropy(G, torque_scale: float | None = None, *, check: bool = True) -> float:
    """Isotropy index ``sigma_min / sigma_max`` in [0, 1] (0 for a zero or rank-deficient G).

    Depends on the reference point (use the contact centroid) and on ``torque_scale``.
    """
    s = singular_values(G, torque_scale, check=check)
    return float(s[-1] / s[0]) if s[0] > 0.0 else 0.0


# --------------------------------------------------------------------------------------------
# friction cones and the Ferrari-Canny measure


def _contact_frames_unchecked(n: np.ndarray) -> np.ndarray:
    """Orthonormal right-handed frames (nc, 3, 3) with rows ``[t1, t2, n]``; branch-free.

    Duff et al., "Building an orthonormal basis, revisited", JCGT 6(1), 2017.
    """
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    s = np.copysign(1.0, z)
    a = -1.0 / (s + z)
    b = x * y * a
    frames = np.empty((n.shape[0], 3, 3))
    frames[:, 0, 0] = 1.0 + s * x * x * a
    frames[:, 0, 1] = s * b
    frames[:, 0, 2] = -s * x
    frames[:, 1, 0] = b
    frames[:, 1, 1] = s + y * y * a
    frames[:, 1, 2] = -y
    frames[:, 2, :] = n
    return frames


def contact_frames(n_world_contact, *, check: bool = True) -> np.ndarray:
    """Contact frames (nc, 3, 3): rows ``[t1, t2, n]`` (unit tangents t1, t2; ``t1 x t2 = n``).

    Args:
        n_world_contact: unit inward normals (nc, 3).
    """
    if check:
        n = _check_points(n_world_contact, "n_world_contact")
        n = _check_normals(n, "n_world_contact", n.shape[0])
    else:
        n = np.asarray(n_world_contact, dtype=np.float64)
    return _contact_frames_unchecked(n)


def _pyramid_unchecked(n: np.ndarray, mu: float, n_faces: int) -> np.ndarray:
    theta = 2.0 * np.pi * np.arange(n_faces) / n_faces
    coeff = np.stack((mu * np.cos(theta), mu * np.sin(theta), np.ones(n_faces)), axis=1)  # (k, 3)
    return coeff @ _contact_frames_unchecked(n)  # (nc, k, 3)


def friction_pyramid(n_world_contact, mu: float, n_faces: int = 8) -> np.ndarray:
    """Edge generators of the linearised friction cones, inscribed in the circular cones.

    Args:
        n_world_contact: unit inward normals (nc, 3).
        mu: friction coefficient (> 0).
        n_faces: number of pyramid faces (= edges), >= 3.

    Returns:
        edges (nc, n_faces, 3): ``e_ij = n_i + mu (cos(th_j) t1_i + sin(th_j) t2_i)``,
        ``th_j = 2 pi j / n_faces``; each edge has unit normal component (|e| = sqrt(1 + mu^2)),
        lies on the circular cone ``|f_t| <= mu f_n``, and the cone of the edges is the inscribed
        pyramid (conservative by the factor cos(pi / n_faces) between edges).
    """
    n = _check_points(n_world_contact, "n_world_contact")
    n = _check_normals(n, "n_world_contact", n.shape[0])
    return _pyramid_unchecked(n, _check_mu(mu), _check_n_faces(n_faces))


def _check_contacts(p_world_contact, n_world_contact, p_world_ref):
    p = _check_points(p_world_contact, "p_world_contact")
    n = _check_normals(n_world_contact, "n_world_contact", p.shape[0])
    if p_world_ref is None:
        p_ref = p.mean(axis=0)
    else:
        p_ref = _check_vector3(p_world_ref, "p_world_ref")
    return p, n, p_ref


def primitive_wrenches(
    p_world_contact,
    n_world_contact,
    mu: float,
    n_faces: int = 8,
    p_world_ref=None,
    torque_scale: float | None = None,
) -> np.ndarray:
    """Primitive contact wrenches (nc * n_faces, 6): ``[e_ij; (p_i - p_ref) x e_ij / L]``.

    ``e_ij`` are the pyramid edges of :func:`friction_pyramid` (unit normal component);
    ``p_world_ref`` defaults to the contact centroid; ``L = torque_scale`` [m] (1 if None).
    """
    p, n, p_ref = _check_contacts(p_world_contact, n_world_contact, p_world_ref)
    mu = _check_mu(mu)
    n_faces = _check_n_faces(n_faces)
    scale = _check_torque_scale(torque_scale)
    edges = _pyramid_unchecked(n, mu, n_faces)  # (nc, k, 3)
    r = np.broadcast_to((p - p_ref)[:, None, :], edges.shape)
    torques = np.cross(r, edges)
    if scale is not None:
        torques = torques / scale
    return np.concatenate((edges, torques), axis=2).reshape(-1, 6)


def ferrari_canny_l1(
    p_world_contact,
    n_world_contact,
    mu: float,
    n_faces: int = 8,
    torque_scale: float | None = None,
    p_world_ref=None,
) -> float:
    """Ferrari-Canny L1 epsilon quality of a grasp of point contacts with friction.

    The radius of the largest ball about the origin of wrench space inside the convex hull of the
    primitive wrenches (:func:`primitive_wrenches`, i.e. unit normal force per contact, sum over
    contacts <= 1: the L1 version). The hull is computed by Qhull (scipy.spatial.ConvexHull) on
    the 6D points.

    Args:
        p_world_contact: contact positions (nc, 3) [m].
        n_world_contact: unit inward normals (nc, 3).
        mu: friction coefficient (> 0).
        n_faces: pyramid faces per contact (>= 3).
        torque_scale: characteristic length L [m] dividing the torques (None = raw, as the paper).
        p_world_ref: torque reference (3,) [m]; default the contact centroid (invariant measure).

    The pyramids are oriented about each normal by :func:`contact_frames`, which does not rotate
    with the grasp; so epsilon is invariant under rigid motions (with the centroid reference)
    only up to the pyramid approximation, a relative 1 - cos(pi / n_faces).

    Returns:
        epsilon >= 0 [N, in the mixed units of the scaled wrench]. 0 when the origin is not
        strictly inside the hull, including degenerate hulls (fewer than 7 points, wrenches in a
        lower-dimensional subspace: Qhull raises, e.g. two contacts or one contact).
    """
    W = primitive_wrenches(p_world_contact, n_world_contact, mu, n_faces, p_world_ref, torque_scale)
    if W.shape[0] < 7:
        return 0.0
    try:
        hull = ConvexHull(W)
    except QhullError:
        return 0.0
    # facets: normal . x + offset <= 0 inside (unit normals); distance of the origin = -offset
    eps = float(-hull.equations[:, -1].max())
    tol = 1e-12 * float(np.abs(W).max())
    return eps if eps > tol else 0.0


def is_force_closure(
    p_world_contact,
    n_world_contact,
    mu: float,
    n_faces: int = 8,
    p_world_ref=None,
) -> bool:
    """Whether the grasp is force closure under the linearised (inscribed) friction pyramids.

    True iff the origin is strictly inside the convex hull of the primitive wrenches, i.e.
    :func:`ferrari_canny_l1` > 0 (decided with a relative tolerance of 1e-12). Force closure
    does not depend on the reference point or the torque scale.
    """
    return ferrari_canny_l1(p_world_contact, n_world_contact, mu, n_faces, None, p_world_ref) > 0.0
