"""What a force planner returns: :class:`ForcePlan`, the statuses, the solver names, and the
QPs in qpsolvers' form (:class:`QPProblem`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

# statuses of a ForcePlan
STATUS_OPTIMAL = "optimal"  # all constraints hold, equilibrium residual <= residual_tol
STATUS_RESIDUAL = "residual"  # centroid: the part of f_ext outside span{d_i} is left unbalanced
STATUS_RELAXED = "infeasible-relaxed"  # bounds/cones forbid equilibrium: least-violating answer
STATUS_INACCURATE = "inaccurate"  # the solver stopped early (iteration limit, inaccurate)
STATUS_TOO_FEW = "too-few-contacts"  # fewer than 2 passive contacts: zero forces
STATUS_DEGENERATE = "degenerate"  # a contact sits on the centroid (no direction): zero forces
STATUSES = (
    STATUS_OPTIMAL,
    STATUS_RESIDUAL,
    STATUS_RELAXED,
    STATUS_INACCURATE,
    STATUS_TOO_FEW,
    STATUS_DEGENERATE,
)

PERSISTENT = "osqp-persistent"
ACTIVE_SET = "active-set"
CLOSED_FORM = "closed-form"
DAQP_DIRECT = "daqp-direct"
PROXQP_DIRECT = "proxqp-direct"
OBJECTIVES = ("min-norm", "max-margin")


# --------------------------------------------------------------------------------------------
# results and problems


@dataclass(frozen=True)
class ForcePlan:
    """A planned contact force distribution.

    Attributes:
        magnitudes: (nc,) [N]. Centroid planner: magnitude along ``directions``, always within
            ``[f_min, f_max]`` (an ``"inaccurate"`` solver iterate is clipped into them);
            friction-cone planner: normal component ``n_i . f_i`` (what a tactile sensor
            measures).
        status: one of :data:`STATUSES`.
        equilibrium_residual: ``|sum_i f_i + f_ext|`` [N] of the returned forces.
        torque_residual: ``|sum_i (p_i - p_ref) x f_i + tau_ext|`` [N m]; centroid planner: about
            the centroid, where it is 0 by construction (all lines of action meet there), so it
            is reported as 0.0 and not computed.
        solve_time_s: wall time of the solver call(s) [s] (not the geometry around them).
        iterations: solver iterations (sum over stages); for ``"closed-form"`` 0 when no bound
            is active, else the active-set rounds; None where the solver does not report them.
        solver: the solver that produced the answer (``"closed-form"`` falls back to
            ``"osqp-persistent"`` when the bounds make the plan infeasible).
        passive: (nc,) bool, the contacts the plan distributed force over.
        planner: ``"centroid"`` or ``"friction-cone"``.

    Computed on first access (not on the control loop's hot path):

        forces: contact forces on the object (nc, 3) [N], world frame; zero rows for contacts
            that are not passive.
        directions: unit force directions (nc, 3); centroid planner: toward the centroid of the
            passive contacts; cone planner: ``f_i / |f_i|``; zero rows for non-passive contacts.
        contact_margins: (nc,) friction-cone planner: per contact
            ``min_j (mu cos(pi/k) f_n - a_j . f_t) / f_n``, the slack to the nearest pyramid face
            per unit normal force [-] (0 on a face, ``mu cos(pi/k)`` along the normal, < 0 outside;
            the contact would hold for any friction coefficient >= mu - margin / cos(pi/k)); NaN
            for non-passive contacts. None for the centroid planner (use :func:`pyramid_margins`
            to check its forces against cones).
        cone_margin: ``min`` of ``contact_margins`` over the passive contacts (None: centroid;
            NaN when no forces were planned, fewer than 2 passive contacts).
    """

    magnitudes: np.ndarray
    status: str
    equilibrium_residual: float
    torque_residual: float
    solve_time_s: float
    iterations: int | None
    solver: str
    passive: np.ndarray
    planner: str
    _forces: np.ndarray | None = field(default=None, repr=False, compare=False)
    _directions: np.ndarray | None = field(default=None, repr=False, compare=False)
    _cone: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """True when the plan is ``"optimal"`` (every constraint and the equilibrium hold)."""
        return self.status == STATUS_OPTIMAL

    @cached_property
    def forces(self) -> np.ndarray:
        if self._forces is not None:
            return self._forces
        return self.magnitudes[:, None] * self._directions

    @property
    def directions(self) -> np.ndarray:
        # a plain property (read every control cycle): cached_property takes a lock per access
        d = self._directions
        if d is None:
            norm = np.sqrt(np.einsum("ij,ij->i", self.forces, self.forces))
            d = self.forces / np.where(norm > 0.0, norm, 1.0)[:, None]
            object.__setattr__(self, "_directions", d)  # cache (not a compared field)
        return d

    @cached_property
    def contact_margins(self) -> np.ndarray | None:
        if self._cone is None:
            return None
        lam, face_t, mu_c = self._cone  # (m, 3) contact-frame forces of the passive contacts
        if lam.shape[0] == 0:  # no plan (fewer than 2 passive contacts): no margins
            return np.full(self.passive.shape[0], np.nan)
        fn = lam[:, 2]
        margins = mu_c - (lam[:, :2] @ face_t).max(axis=1) / np.where(fn > 1e-12, fn, 1e-12)
        if lam.shape[0] == self.passive.shape[0]:
            return margins
        out = np.full(self.passive.shape[0], np.nan)
        out[self.passive] = margins
        return out

    @cached_property
    def cone_margin(self) -> float | None:
        margins = self.contact_margins
        if margins is None:
            return None
        margins = margins[~np.isnan(margins)]
        return float(margins.min()) if margins.size else float("nan")


@dataclass(frozen=True)
class QPProblem:
    """A force-planning QP in qpsolvers' form (dense arrays)::

        minimise 1/2 x^T P x + q^T x   s.t.   G x <= h,   A x = b,   lb <= x <= ub

    Attributes:
        P (n, n), q (n,), G (m_in, n) / h (m_in,), A (m_eq, n) / b (m_eq,), lb / ub (n,): the
            problem; unused parts are None.
        kind: ``"centroid"``, ``"centroid-relaxation"``, ``"friction-cone"`` or
            ``"friction-cone-relaxation"``.
        directions: centroid problems: the directions d_i (m, 3) of the variables ``x = f``.
        frames: friction-cone problems: contact frames (m, 3, 3), rows ``[t1, t2, n]``; the
            variables are ``x = [lam_1, ..., lam_m (, t)]`` with ``f_i = frames[i].T @ lam_i``.
    """

    P: np.ndarray
    q: np.ndarray
    G: np.ndarray | None
    h: np.ndarray | None
    A: np.ndarray | None
    b: np.ndarray | None
    lb: np.ndarray | None
    ub: np.ndarray | None
    kind: str
    directions: np.ndarray | None = None
    frames: np.ndarray | None = None

    def to_qpsolvers(self):
        """The problem as a ``qpsolvers.Problem``."""
        import qpsolvers

        return qpsolvers.Problem(self.P, self.q, self.G, self.h, self.A, self.b, self.lb, self.ub)

    def forces(self, x: np.ndarray) -> np.ndarray:
        """Contact forces (m, 3) [N] of a solution ``x`` of this problem."""
        x = np.asarray(x, dtype=np.float64)
        if self.directions is not None:
            return x[:, None] * self.directions
        m = self.frames.shape[0]
        return (x[: 3 * m].reshape(m, 1, 3) @ self.frames)[:, 0, :]


_object_new = object.__new__
_object_setattr = object.__setattr__


def _new_plan(
    magnitudes, status, equilibrium_residual, torque_residual, solve_time_s, iterations, solver,
    passive, planner, _forces, _directions, _cone,
) -> ForcePlan:  # fmt: skip
    """``ForcePlan(...)`` (every field, in order) without the frozen dataclass's ``__init__``,
    which sets each of its 12 fields through ``object.__setattr__``: 0.8 us instead of 1.4 us a
    plan (hot, measured). The instance is the same: equal, same ``__dict__``."""
    plan = _object_new(ForcePlan)
    _object_setattr(
        plan,
        "__dict__",
        {
            "magnitudes": magnitudes,
            "status": status,
            "equilibrium_residual": equilibrium_residual,
            "torque_residual": torque_residual,
            "solve_time_s": solve_time_s,
            "iterations": iterations,
            "solver": solver,
            "passive": passive,
            "planner": planner,
            "_forces": _forces,
            "_directions": _directions,
            "_cone": _cone,
        },
    )
    return plan


_ALL_PASSIVE: dict[int, np.ndarray] = {}


def _all_passive(nc: int) -> np.ndarray:
    """A read-only all-True mask (nc,), shared between plans (saves an allocation per cycle)."""
    mask = _ALL_PASSIVE.get(nc)
    if mask is None:
        mask = np.ones(nc, dtype=bool)
        mask.flags.writeable = False
        _ALL_PASSIVE[nc] = mask
    return mask


# --------------------------------------------------------------------------------------------
# centroid planner


def _zero_plan(nc: int, status: str, resid: float, solver: str, passive, planner: str):
    mask = _all_passive(nc) if passive is None else passive.copy()
    cone = None
    if planner == "friction-cone":
        cone = (np.zeros((0, 3)), np.zeros((2, 1)), 0.0)
    return ForcePlan(
        magnitudes=np.zeros(nc),
        status=status,
        equilibrium_residual=resid,
        torque_residual=0.0,
        solve_time_s=0.0,
        iterations=0,
        solver=solver,
        passive=mask,
        planner=planner,
        _forces=np.zeros((nc, 3)),
        _directions=np.zeros((nc, 3)),
        _cone=cone,
    )
