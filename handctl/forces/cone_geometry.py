"""Geometry of the friction-cone planner: the numpy view of the contact frames and grasp-matrix
columns (computed by the compiled :func:`handctl.forces.kernels.cone_geometry`), the pyramid's
rows and cost, and checks of forces against cones."""

from __future__ import annotations

import numpy as np

from handctl.forces.params import FrictionConeParams, _positive
from handctl.forces.validation import _check_contacts, _check_normals
from handctl.model.grasp import _contact_frames_unchecked

# --------------------------------------------------------------------------------------------
# friction-cone planner: geometry and QPs


class _ConeGeometry:
    """numpy view of one cycle's data (for the QP builders and the relaxation path)."""

    __slots__ = ("B", "V", "b")

    def __init__(self, vals, frames: list, w_ext) -> None:
        m = len(frames)
        self.V = np.asarray(vals, dtype=np.float64).reshape(m, 3, 6)
        self.B = np.array(frames)  # (m, 3, 3), rows [t1, t2, n]
        self.b = -np.asarray(w_ext, dtype=np.float64)

    @property
    def G_loc(self) -> np.ndarray:
        """The grasp matrix in contact-frame variables (6, 3m): ``G @ blockdiag(B_i^T)``."""
        return self.V.reshape(-1, 6).T


def _cone_cost(m: int, params: FrictionConeParams) -> tuple[np.ndarray, np.ndarray]:
    """(diag of P, q) of the cone QP (1/2 x^T P x + q^T x)."""
    w = np.tile(np.array([params.tangential_weight, params.tangential_weight, 1.0]), m)
    if params.objective == "min-norm":
        return w, np.zeros(3 * m)
    eps = params.margin_regularisation
    diag = np.concatenate((eps * w, [eps]))
    q = np.zeros(3 * m + 1)
    q[-1] = -1.0
    return diag, q


def _cone_inequalities(m: int, params: FrictionConeParams, margin: bool):
    """Dense rows (m + k m, n) and bounds of normal-force bounds and pyramid faces."""
    k = int(params.n_faces)
    C = params.face_coefficients
    n = 3 * m + (1 if margin else 0)
    rows = np.zeros((m + k * m, n))
    lo = np.empty(m + k * m)
    hi = np.empty(m + k * m)
    for i in range(m):
        rows[i, 3 * i + 2] = 1.0
        rows[m + k * i : m + k * (i + 1), 3 * i : 3 * i + 3] = C
    if margin:
        rows[m:, -1] = 1.0
    lo[:m], hi[:m] = params.f_n_min, params.f_n_max
    lo[m:], hi[m:] = -np.inf, 0.0
    return rows, lo, hi


# --------------------------------------------------------------------------------------------
# checking forces against cones


def pyramid_margins(forces, n_world_contact, mu: float, n_faces: int | None = 8) -> np.ndarray:
    """Slack of contact forces to their friction cones per unit normal force (nc,) [-].

    ``n_faces = k``: the pyramid inscribed in the cone (edges at ``2 pi j / k`` in the contact
    frame of :func:`handctl.model.grasp.contact_frames`), margin
    ``min_j (mu cos(pi/k) f_n - a_j . f_t) / f_n`` as :attr:`ForcePlan.contact_margins`.
    ``n_faces = None``: the circular cone, ``mu - |f_t| / f_n``. A force with ``f_n <= 0`` gets
    ``-inf`` (pulling or tangential: outside). A force is inside its (linearised) cone iff its
    margin is >= 0.

    Args:
        forces: contact forces on the object (nc, 3) [N].
        n_world_contact: unit inward normals (nc, 3).
        mu: friction coefficient (> 0).
        n_faces: pyramid faces (>= 3) or None for the circular cone.
    """
    f = _check_contacts(forces, "forces")
    n = _check_normals(n_world_contact, f.shape[0])
    _positive("mu", mu)
    fn = np.einsum("ij,ij->i", f, n)
    B = _contact_frames_unchecked(n)
    ft = np.einsum("ijk,ik->ij", B[:, :2, :], f)  # (nc, 2) tangential components
    if n_faces is None:
        slack = mu * fn - np.sqrt(np.einsum("ij,ij->i", ft, ft))
    else:
        C = FrictionConeParams(mu=mu, n_faces=n_faces).face_coefficients
        slack = mu * np.cos(np.pi / n_faces) * fn - (ft @ C[:, :2].T).max(axis=1)
    positive = fn > 0.0
    return np.where(positive, slack / np.where(positive, fn, 1.0), -np.inf)


def cone_angles(directions, n_world_contact) -> np.ndarray:
    """Angle between each force direction and the inward normal (nc,) [rad].

    A force along ``d_i`` stays inside the circular friction cone of coefficient mu iff its
    angle is <= atan(mu).
    """
    d = _check_contacts(directions, "directions")
    n = _check_normals(n_world_contact, d.shape[0])
    dn = np.sqrt(np.einsum("ij,ij->i", d, d))
    cosang = np.einsum("ij,ij->i", d, n) / np.where(dn > 0, dn, 1.0)
    return np.arccos(np.clip(cosang, -1.0, 1.0))
