"""Contact force planners: the centroid planner of the paper and a friction-cone planner.

Conventions (DESIGN.md): SI units; world-frame arrays; forces are those the fingers exert *on the
object*; normals ``n_world_contact`` are unit *inward* normals (the direction of a pushing force).

Centroid planner (paper section III-B, after Tahara et al.)
    Only scalar force magnitudes along fixed *contact directions* are planned. Each passive
    contact i pushes along ``d_i = (p_bar - p_i) / |p_bar - p_i|`` toward the centroid ``p_bar`` of
    the passive contacts, so all lines of action meet in ``p_bar`` and the torque about ``p_bar`` is
    zero by construction. The magnitudes solve the QP::

        minimise    sum_i (f_i - f_nominal)^2
        subject to  sum_i f_i d_i + f_ext = 0          (hard, on its achievable part, see below)
                    f_min <= f_i <= f_max

    The directions span only the affine hull of the contacts: with 3 contacts (or 4 coplanar ones)
    the component of ``f_ext`` normal to the contact plane can never be balanced (with 2 contacts
    only the component along their line can). The planner balances the achievable part exactly
    (it projects ``f_ext`` onto ``span{d_i}`` and imposes the equality there) and reports the rest
    as ``equilibrium_residual`` with status ``"residual"``. If the bounds make even that
    infeasible, it returns the lexicographic least-violating answer (status
    ``"infeasible-relaxed"``), computed in two stages: (1) ``min |sum f_i d_i + f_ext|^2 +
    eps sum (f_i - f_nominal)^2`` over the box, then (2) the QP above with the equality replaced by
    ``sum f_i d_i = sum f*_i d_i`` of stage 1 (always feasible). It never raises for infeasibility.

Friction-cone planner (the "conventional" planner the paper contrasts with)
    Full 3D forces, linearised friction pyramid with k faces inscribed in ``|f_t| <= mu f_n``,
    normal force bounds ``f_n_min <= n_i . f_i <= f_n_max`` and the full wrench balance
    ``G f = -w_ext`` about ``p_world_ref``. Objectives: ``"min-norm"`` (default; ``min |f|^2``,
    optionally weighting the tangential components by ``tangential_weight`` to prefer normal
    force) and ``"max-margin"`` (maximise t with ``a_j . f_t + t <= mu cos(pi/k) f_n`` on every
    face, i.e. ``min -t + eps/2 (|f|^2 + t^2)``). Infeasible balance -> the same two-stage
    relaxation.
    The QP variables are each force in its contact frame ``[t1, t2, n]`` (``f_i = B_i^T lam_i``),
    which makes the cone rows and the cost constant: only the 6 x 3nc grasp-matrix block changes
    from cycle to cycle.

Solvers
    ``"osqp-persistent"`` (default): one OSQP workspace per problem shape (number of passive
    contacts; for the centroid planner also the rank of the directions), set up once; each cycle
    only the changing values of ``A`` and ``l``/``u`` are pushed and the solver warm-starts from
    the previous solution. ``"closed-form"`` (centroid only): the KKT solution in numpy, exact
    when no bound is active, with the persistent OSQP path as fallback when one is.
    Any name in ``qpsolvers.available_solvers``: the QP of ``build_*`` solved by
    :func:`solve` (``qpsolvers.solve_problem``), for validation and comparison.

Errors
    Bad input (shape, NaN/inf, a position beyond :data:`MAX_POSITION`, bad mask) ->
    :class:`ForcePlanInputError`; bad parameters (``f_min > f_max``, ``mu <= 0``, ...) ->
    :class:`ForcePlanParameterError`; a solver exception -> :class:`ForcePlanError` with its
    text. All are :class:`~handctl.errors.ForcePlanError`.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, fields
from functools import cached_property

import numpy as np
import osqp
import scipy.sparse as sp

from handctl.errors import ForcePlanError, InputError, ParameterError
from handctl.grasp import _contact_frames_unchecked

__all__ = [
    "MAX_POSITION",
    "ForcePlanInputError",
    "ForcePlanParameterError",
    "STATUSES",
    "PERSISTENT",
    "CLOSED_FORM",
    "DAQP_DIRECT",
    "OBJECTIVES",
    "CentroidParams",
    "FrictionConeParams",
    "OSQPSettings",
    "QPProblem",
    "ForcePlan",
    "CentroidForcePlanner",
    "FrictionConePlanner",
    "build_centroid_qp",
    "build_centroid_relaxation_qp",
    "build_friction_cone_qp",
    "build_friction_cone_relaxation_qp",
    "solve",
    "available_solvers",
    "centroid_directions",
    "pyramid_margins",
    "cone_angles",
]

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
CLOSED_FORM = "closed-form"
DAQP_DIRECT = "daqp-direct"
OBJECTIVES = ("min-norm", "max-margin")

_INF = 1e30  # OSQP_INFTY: bounds beyond it are infinite
_EYE3 = np.eye(3)

# OSQP status values (osqp.SolverStatus), as ints for the hot path
_OSQP_SOLVED = 1
_OSQP_SOLVED_INACCURATE = 2
_OSQP_PRIMAL_INFEASIBLE = 3
_OSQP_PRIMAL_INFEASIBLE_INACCURATE = 4


class ForcePlanInputError(ForcePlanError, InputError):
    """A force planner got an argument of the wrong shape, non-finite, or out of range."""


class ForcePlanParameterError(ForcePlanError, ParameterError):
    """A force planner parameter dataclass field is invalid."""


# --------------------------------------------------------------------------------------------
# parameters


def _positive(name: str, value, allow_zero: bool = False) -> None:
    ok = isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)
    ok = ok and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ForcePlanParameterError(f"{name} must be a finite number {bound}; got {value!r}")


@dataclass(frozen=True)
class CentroidParams:
    """Parameters of the centroid force planner.

    Attributes:
        f_min: lower bound of each passive contact's force magnitude [N]. > 0 keeps every passive
            finger pressing (the paper lowers an exploring finger to 0.1 N).
        f_max: upper bound of each magnitude [N] (fingertip / sensor limit).
        f_nominal: grip each contact should carry [N]; the objective is
            ``sum_i (f_i - f_nominal)^2``. With no load, symmetric grasps get exactly this.
        residual_tol: equilibrium residual [N] up to which a plan counts as ``"optimal"``; above
            it (unbalanceable component of ``f_ext``) the status is ``"residual"``.
        rank_tol: relative tolerance [-] deciding that the contacts are collinear/coplanar (ratio
            of the smallest to the largest singular value of the direction matrix).
        min_distance: a contact closer than this to the centroid has no direction [m]; the plan
            is then ``"degenerate"`` (zero forces).
        relax_regularisation: weight eps [-] of ``sum (f_i - f_nominal)^2`` in the first stage of
            the infeasibility relaxation (makes it strictly convex; tiny, so the residual is
            minimised first).
    """

    f_min: float = 0.1
    f_max: float = 5.0
    f_nominal: float = 1.0
    residual_tol: float = 1e-6
    rank_tol: float = 1e-9
    min_distance: float = 1e-6
    relax_regularisation: float = 1e-8

    def __post_init__(self) -> None:
        _positive("f_min", self.f_min, allow_zero=True)
        _positive("f_max", self.f_max)
        _positive("f_nominal", self.f_nominal, allow_zero=True)
        _positive("residual_tol", self.residual_tol)
        _positive("rank_tol", self.rank_tol)
        if not self.rank_tol < 1.0:  # a ratio of singular values: >= 1 would drop every direction
            raise ForcePlanParameterError(f"rank_tol must be in (0, 1); got {self.rank_tol!r}")
        _positive("min_distance", self.min_distance)
        _positive("relax_regularisation", self.relax_regularisation)
        if self.f_min > self.f_max:
            raise ForcePlanParameterError(
                f"f_min must be <= f_max; got f_min={self.f_min!r} N > f_max={self.f_max!r} N"
            )
        if not self.f_min <= self.f_nominal <= self.f_max:
            raise ForcePlanParameterError(
                f"f_nominal must be in [f_min, f_max] = [{self.f_min!r}, {self.f_max!r}] N; "
                f"got {self.f_nominal!r} N"
            )


@dataclass(frozen=True)
class FrictionConeParams:
    """Parameters of the friction-cone force planner.

    Attributes:
        mu: friction coefficient [-] of the (assumed) cones, > 0.
        n_faces: faces k of the linearised pyramid, >= 3; inscribed, so conservative by
            cos(pi / k) (0.92 for k = 8).
        f_n_min: lower bound of each normal force ``n_i . f_i`` [N].
        f_n_max: upper bound of each normal force [N].
        objective: ``"min-norm"`` (default) or ``"max-margin"``.
        tangential_weight: min-norm cost weight of the tangential components relative to the
            normal one [-]; 1 = plain ``|f|^2``, > 1 prefers normal force (squeezes for margin).
        margin_regularisation: max-margin cost ``-t + eps/2 (|f|^2 + t^2)``: eps [1/N]; keeps the
            QP strictly convex and the forces bounded where the margin does not care.
        residual_tol: wrench residual [N] (force part; torque part [N m] likewise) up to which a
            plan counts as ``"optimal"``.
        relax_regularisation: weight eps [-] of ``|f|^2`` in the first relaxation stage.
    """

    mu: float = 0.5
    n_faces: int = 8
    f_n_min: float = 0.1
    f_n_max: float = 5.0
    objective: str = "min-norm"
    tangential_weight: float = 1.0
    margin_regularisation: float = 1e-2
    residual_tol: float = 1e-6
    relax_regularisation: float = 1e-8

    def __post_init__(self) -> None:
        _positive("mu", self.mu)
        if isinstance(self.n_faces, bool) or not isinstance(self.n_faces, (int, np.integer)):
            raise ForcePlanParameterError(f"n_faces must be an integer >= 3; got {self.n_faces!r}")
        if self.n_faces < 3:
            raise ForcePlanParameterError(f"n_faces must be an integer >= 3; got {self.n_faces!r}")
        _positive("f_n_min", self.f_n_min, allow_zero=True)
        _positive("f_n_max", self.f_n_max)
        if self.f_n_min > self.f_n_max:
            raise ForcePlanParameterError(
                f"f_n_min must be <= f_n_max; got f_n_min={self.f_n_min!r} N > "
                f"f_n_max={self.f_n_max!r} N"
            )
        if self.objective not in OBJECTIVES:
            raise ForcePlanParameterError(
                f"objective must be one of {', '.join(OBJECTIVES)}; got {self.objective!r}"
            )
        _positive("tangential_weight", self.tangential_weight)
        _positive("margin_regularisation", self.margin_regularisation)
        _positive("residual_tol", self.residual_tol)
        _positive("relax_regularisation", self.relax_regularisation)

    @property
    def face_coefficients(self) -> np.ndarray:
        """Face rows in contact-frame coordinates (k, 3): ``[cos phi_j, sin phi_j, -mu cos(pi/k)]``.

        ``C @ lam <= 0`` is the pyramid whose edges are at ``2 pi j / k`` (as
        :func:`handctl.grasp.friction_pyramid`); face j's tangent normal is at
        ``phi_j = 2 pi (j + 1/2) / k``.
        """
        k = int(self.n_faces)
        phi = 2.0 * np.pi * (np.arange(k) + 0.5) / k
        return np.stack((np.cos(phi), np.sin(phi), np.full(k, -self.mu * np.cos(np.pi / k))), 1)


@dataclass(frozen=True)
class OSQPSettings:
    """Settings of the persistent OSQP workspaces (see the OSQP documentation).

    Chosen by measurement on the planners' problems (warm-started, inputs changing slightly per
    call like a control loop; ``handctl bench forces``): loose ADMM tolerances (1e-4) with
    solution polishing, which recovers the exact active-set solution (residuals ~1e-15) in all
    but a few per cent of the calls; those few (primal residual after polishing above
    ``refine_prim_res``) are re-solved warm at ``refine_eps``, so the 1e-6 residual holds on every
    call. Termination is checked every 5 iterations (OSQP's default of 25 wastes iterations on
    warm-started problems); rho = 1 halves the iterations of the 4-contact cone QP; the
    adaptive-rho interval is fixed (OSQP's default is time-based, hence not reproducible).
    """

    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    eps_prim_inf: float = 1e-5
    eps_dual_inf: float = 1e-5
    max_iter: int = 4000
    polishing: bool = True
    polish_refine_iter: int = 3
    check_termination: int = 5
    adaptive_rho: bool = True
    adaptive_rho_interval: int = 25
    rho: float = 1.0
    sigma: float = 1e-6
    alpha: float = 1.6
    scaling: int = 10
    warm_starting: bool = True
    #: a solution with a primal residual above this [N] is re-solved at ``refine_eps``
    refine_prim_res: float = 1e-7
    refine_eps: float = 1e-9
    #: use OSQP's compiled solver object directly for updates and solves (skips ~15 us of
    #: Python bookkeeping of the ``osqp.OSQP`` wrapper per call); falls back to the public API
    #: if the installed osqp does not have it.
    fast_bindings: bool = True

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel"):
            _positive(name, getattr(self, name), allow_zero=True)
        for name in ("eps_prim_inf", "eps_dual_inf", "rho", "sigma", "refine_prim_res"):
            _positive(name, getattr(self, name))
        _positive("refine_eps", self.refine_eps)
        _positive("alpha", self.alpha)
        if not self.alpha < 2.0:
            raise ForcePlanParameterError(f"alpha must be in (0, 2); got {self.alpha!r}")
        for name, low in (
            ("max_iter", 1),
            ("polish_refine_iter", 0),
            ("check_termination", 0),
            ("adaptive_rho_interval", 0),
            ("scaling", 0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ForcePlanParameterError(f"{name} must be an integer >= {low}; got {value!r}")
        for name in ("polishing", "adaptive_rho", "warm_starting", "fast_bindings"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ForcePlanParameterError(f"{name} must be True or False; got {value!r}")

    def as_kwargs(self) -> dict:
        own = ("fast_bindings", "refine_prim_res", "refine_eps")
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in own}
        out["verbose"] = False
        return out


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
        iterations: solver iterations (sum over stages); 0 for the closed form; None where the
            solver does not report them.
        solver: the solver that produced the answer (``"closed-form"`` falls back to
            ``"osqp-persistent"`` when a bound is active).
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


_ALL_PASSIVE: dict[int, np.ndarray] = {}


def _all_passive(nc: int) -> np.ndarray:
    """A read-only all-True mask (nc,), shared between plans (saves an allocation per cycle)."""
    mask = _ALL_PASSIVE.get(nc)
    if mask is None:
        mask = np.ones(nc, dtype=bool)
        mask.flags.writeable = False
        _ALL_PASSIVE[nc] = mask
    return mask


def available_solvers() -> list[str]:
    """Solver names a planner accepts here: ``"osqp-persistent"`` then qpsolvers' installed ones."""
    import qpsolvers

    return [PERSISTENT, *qpsolvers.available_solvers]


def _default_solver_kwargs(solver: str) -> dict:
    if solver == "osqp":
        return {
            "eps_abs": 1e-9,
            "eps_rel": 1e-9,
            "polishing": True,
            "max_iter": 20000,
            "raise_error": False,
        }
    return {}


def solve(problem: QPProblem, solver: str = "osqp", **solver_kwargs):
    """Solve a :class:`QPProblem` with ``qpsolvers.solve_problem`` (a new solver each call).

    Args:
        problem: from a ``build_*`` function.
        solver: a name in ``qpsolvers.available_solvers``.
        **solver_kwargs: passed to the solver; defaults for ``"osqp"`` are tolerances 1e-9 with
            polishing (so it can serve as a reference).

    Returns:
        ``qpsolvers.Solution`` (``found``, ``x``, residuals, ``solve_time``...). An infeasible
        problem gives ``found = False``, not an exception; qpsolvers' warnings are silenced.

    Raises:
        ForcePlanError: unknown solver, or the solver raised (its text is kept).
    """
    import qpsolvers

    if solver not in qpsolvers.available_solvers:
        raise ForcePlanInputError(
            f"solver {solver!r} is not an installed qpsolvers solver; valid: "
            f"{', '.join(qpsolvers.available_solvers)}"
        )
    kwargs = {**_default_solver_kwargs(solver), **solver_kwargs}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return qpsolvers.solve_problem(problem.to_qpsolvers(), solver=solver, **kwargs)
    except Exception as exc:  # noqa: BLE001 - any backend error is re-raised as ours
        raise ForcePlanError(f"qpsolvers solver {solver!r} failed: {exc}") from exc


# --------------------------------------------------------------------------------------------
# input validation


def _as_array(value, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ForcePlanInputError(
            f"{name} must be a float array; got {type(value).__name__}"
        ) from exc


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        raise ForcePlanInputError(f"{name} contains NaN or inf: {arr!r}")


def _check_contacts(value, name: str = "p_world_contact") -> np.ndarray:
    arr = _as_array(value, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ForcePlanInputError(f"{name} must have shape (nc, 3); got shape {arr.shape}")
    _check_finite(arr, name)
    return arr


#: Largest contact or reference coordinate accepted [m]. Far beyond any hand (a position this
#: large is a unit or frame error), and far enough below float64's range (1e308) that squared
#: distances and the QP data built from them stay finite.
MAX_POSITION = 1e6


def _check_positions(value, name: str = "p_world_contact", shape: tuple | None = None):
    """Finite positions (nc, 3) (or ``shape``) [m], each coordinate within MAX_POSITION."""
    arr = _check_contacts(value, name) if shape is None else _check_vector(value, name, shape[0])
    if arr.size and not float(np.abs(arr).max()) <= MAX_POSITION:
        raise ForcePlanInputError(
            f"{name} has a coordinate beyond {MAX_POSITION:g} m (max |x| = "
            f"{float(np.abs(arr).max()):.3g} m): positions must be in metres, near the hand"
        )
    return arr


def _check_vector(value, name: str, size: int) -> np.ndarray:
    arr = _as_array(value, name)
    if arr.shape != (size,):
        raise ForcePlanInputError(f"{name} must have shape ({size},); got shape {arr.shape}")
    _check_finite(arr, name)
    return arr


def _check_normals(value, nc: int) -> np.ndarray:
    arr = _as_array(value, "n_world_contact")
    if arr.shape != (nc, 3):
        raise ForcePlanInputError(
            f"n_world_contact must have shape ({nc}, 3) like p_world_contact; got shape {arr.shape}"
        )
    _check_finite(arr, "n_world_contact")
    norms = np.sqrt(np.einsum("ij,ij->i", arr, arr))
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-6)
    if bad.size:
        raise ForcePlanInputError(
            f"n_world_contact rows must be unit vectors; rows {bad.tolist()} have norms "
            f"{norms[bad].tolist()}"
        )
    return arr


def _check_passive(value, nc: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.shape != (nc,) or arr.dtype != np.bool_:
        raise ForcePlanInputError(
            f"passive must be a bool array of shape ({nc},); got dtype {arr.dtype}, "
            f"shape {arr.shape}"
        )
    return arr


def _check_solver(solver: str, extra: tuple[str, ...] = ()) -> str:
    import qpsolvers

    valid = (PERSISTENT, *extra, *qpsolvers.available_solvers)
    if solver == DAQP_DIRECT and "daqp" not in qpsolvers.available_solvers:
        raise ForcePlanInputError("solver 'daqp-direct' needs the daqp package (pip install daqp)")
    if solver not in valid:
        raise ForcePlanInputError(f"solver must be one of {', '.join(valid)}; got {solver!r}")
    return solver


# --------------------------------------------------------------------------------------------
# the persistent OSQP workspace


class _OSQPWorkspace:
    """One OSQP problem of fixed sparsity, set up once; values are pushed and solved per cycle."""

    __slots__ = (
        "solver",
        "_ext",
        "_eps",
        "_refine_eps",
        "_refine_above",
        "_polishing",
        "refinements",
    )

    def __init__(self, P, q, A, l, u, settings: OSQPSettings) -> None:  # noqa: E741
        self._eps = (settings.eps_abs, settings.eps_rel)
        self._refine_eps = settings.refine_eps
        self._refine_above = settings.refine_prim_res
        self._polishing = bool(settings.polishing)
        self.refinements = 0  # how often the fast tolerance was not enough (for benchmarks)
        self.solver = osqp.OSQP()
        try:
            self.solver.setup(P, q, A, l, u, **settings.as_kwargs())
        except Exception as exc:  # noqa: BLE001 - OSQP's errors are re-raised as ours
            raise ForcePlanError(f"OSQP setup failed: {exc!r}") from exc
        ext = getattr(self.solver, "_solver", None) if settings.fast_bindings else None
        needed = ("update_data_vec", "update_data_mat", "solve", "solution", "info")
        self._ext = ext if ext is not None and all(hasattr(ext, a) for a in needed) else None

    def push(self, q=None, l=None, u=None, Px=None, Ax=None) -> None:  # noqa: E741
        """Update values (same sparsity as at setup); bounds must be clamped to +-1e30."""
        try:
            ext = self._ext
            if ext is not None:
                if q is not None or l is not None or u is not None:
                    ext.update_data_vec(q=q, l=l, u=u)
                if Px is not None or Ax is not None:
                    ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
            else:
                kwargs = {k: v for k, v in (("q", q), ("l", l), ("u", u), ("Px", Px), ("Ax", Ax))}
                self.solver.update(**{k: v for k, v in kwargs.items() if v is not None})
        except Exception as exc:  # noqa: BLE001
            raise ForcePlanError(f"OSQP update failed: {exc!r}") from exc

    def solve(self) -> tuple[np.ndarray, int, int]:
        """Solve (warm-started) -> (x, OSQP status value, iterations).

        A solution that polishing did not refine (or whose primal residual, the max constraint
        violation, exceeds ``refine_prim_res``) is solved again, warm, at the tolerance
        ``refine_eps``, so that the loose fast tolerances never show in the result.
        """
        x, status, iters, prim_res, polish = self._solve()
        if status in (_OSQP_SOLVED, _OSQP_SOLVED_INACCURATE) and (
            prim_res > self._refine_above or (self._polishing and polish != 1)
        ):
            x, status, it2, _, _ = self._refine()
            iters += it2
        return x, status, iters

    def _solve(self):
        try:
            ext = self._ext
            if ext is not None:
                ext.solve()
                info = ext.info
                return ext.solution.x, info.status_val, info.iter, info.prim_res, info.status_polish
            res = self.solver.solve(raise_error=False)
            info = res.info
            return res.x, info.status_val, info.iter, info.prim_res, info.status_polish
        except Exception as exc:  # noqa: BLE001
            raise ForcePlanError(f"OSQP solve failed: {exc!r}") from exc

    def _refine(self):
        self.refinements += 1
        solver = self.solver
        try:
            solver.update_settings(eps_abs=self._refine_eps, eps_rel=self._refine_eps)
            return self._solve()
        finally:
            solver.update_settings(eps_abs=self._eps[0], eps_rel=self._eps[1])


def _triu_pattern(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the upper triangle of an n x n matrix in CSC order (column by column)."""
    cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
    rows = np.concatenate([np.arange(j + 1) for j in range(n)])
    return rows, cols


def _triu_csc(M: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """Dense upper triangle of M as CSC keeping every entry (also zeros) -> (P, rows, cols)."""
    n = M.shape[0]
    rows, cols = _triu_pattern(n)
    indptr = np.concatenate(([0], np.cumsum(np.arange(1, n + 1))))
    P = sp.csc_matrix((M[rows, cols], rows, indptr), shape=(n, n))
    return P, rows, cols


def _diag_csc(diag: np.ndarray) -> sp.csc_matrix:
    n = diag.shape[0]
    return sp.csc_matrix((diag.astype(np.float64), np.arange(n), np.arange(n + 1)), shape=(n, n))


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


def _dot(u, v) -> float:
    # the order of sum(a * b for a, b in zip(u, v)) without the generator
    s = 0
    for a, b in zip(u, v, strict=False):
        s += a * b
    return s


class _CentroidWorkspaces:
    """The persistent OSQP workspaces of a centroid planner, one set per (rank, m)."""

    def __init__(self, params: CentroidParams, settings: OSQPSettings) -> None:
        self.params = params
        self.settings = settings
        self._main: dict[tuple[int, int], tuple] = {}
        self._relax: dict[int, tuple] = {}

    def main(self, geo: _CentroidGeometry):
        """Stage-A workspace: x = f (m,), rows [Dr (r); I_m].

        Returns (ws, Ax, Ax_Dr: view (r, m) of the Dr entries in Ax, l, u)."""
        r, m = geo.r, geo.m
        entry = self._main.get((r, m))
        if entry is None:
            par = self.params
            data = np.ones((m, r + 1))
            data[:, :r] = np.array(geo.Dr).T
            indices = np.empty((m, r + 1), dtype=np.int64)
            indices[:, :r] = np.arange(r)
            indices[:, r] = r + np.arange(m)
            A = sp.csc_matrix(
                (data.ravel(), indices.ravel(), np.arange(m + 1) * (r + 1)), shape=(r + m, m)
            )
            l = np.concatenate((geo.rhs, np.full(m, par.f_min)))  # noqa: E741
            u = np.concatenate((geo.rhs, np.full(m, par.f_max)))
            P = _diag_csc(np.ones(m))
            ws = _OSQPWorkspace(P, np.full(m, -par.f_nominal), A, l, u, self.settings)
            Ax = data.ravel().copy()
            entry = (ws, Ax, Ax.reshape(m, r + 1)[:, :r].T, l, u)
            self._main[(r, m)] = entry
        return entry

    def relax(self, m: int, D: np.ndarray):
        """Stage-1 relaxation workspace: x = f (m,), P = D^T D + eps I (dense triu), rows I_m."""
        entry = self._relax.get(m)
        if entry is None:
            par = self.params
            P, rows, cols = _triu_csc(D.T @ D + par.relax_regularisation * np.eye(m))
            A = _diag_csc(np.ones(m))
            lo, hi = np.full(m, par.f_min), np.full(m, par.f_max)
            ws = _OSQPWorkspace(P, np.zeros(m), A, lo, hi, self.settings)
            entry = (ws, rows, cols)
            self._relax[m] = entry
        return entry


# --------------------------------------------------------------------------------------------
# centroid planner: QPs in qpsolvers' form


def _centroid_qp(geo: _CentroidGeometry, params: CentroidParams, rhs=None) -> QPProblem:
    m = geo.m
    return QPProblem(
        P=np.eye(m),
        q=np.full(m, -params.f_nominal),
        G=None,
        h=None,
        A=np.array(geo.Dr, dtype=np.float64).reshape(geo.r, m),
        b=np.array(geo.rhs if rhs is None else rhs, dtype=np.float64),
        lb=np.full(m, params.f_min),
        ub=np.full(m, params.f_max),
        kind="centroid",
        directions=np.array(geo.d),
    )


def _centroid_relaxation_qp(geo: _CentroidGeometry, params: CentroidParams) -> QPProblem:
    m = geo.m
    D = np.array(geo.d).T
    eps = params.relax_regularisation
    return QPProblem(
        P=D.T @ D + eps * np.eye(m),
        q=-(D.T @ np.array(geo.b)) - eps * params.f_nominal,
        G=None,
        h=None,
        A=None,
        b=None,
        lb=np.full(m, params.f_min),
        ub=np.full(m, params.f_max),
        kind="centroid-relaxation",
        directions=np.array(geo.d),
    )


def _centroid_geometry_checked(p_world_contact, f_ext, params, passive) -> _CentroidGeometry:
    p = _check_positions(p_world_contact)
    f = _check_vector(f_ext, "f_ext", 3)
    mask = _check_passive(passive, p.shape[0])
    if mask is not None:
        p = p[mask]
    if p.shape[0] < 2:
        raise ForcePlanInputError(
            f"the centroid QP needs >= 2 passive contacts (nc, 3); got {p.shape[0]}"
        )
    geo = _centroid_geometry(p.tolist(), tuple((-f).tolist()), params.rank_tol, params.min_distance)
    if geo is None:
        raise ForcePlanInputError(
            f"a passive contact lies within min_distance={params.min_distance} m of the centroid"
        )
    return geo


def build_centroid_qp(
    p_world_contact, f_ext, params: CentroidParams | None = None, passive=None
) -> QPProblem:
    """The centroid planner's QP (the "hard" stage) in qpsolvers' form.

    Variables ``x = f`` (m,) [N], the magnitudes along ``directions`` of the m passive contacts.
    ``min 1/2 |f|^2 - f_nominal sum f`` (= ``1/2 sum (f_i - f_nominal)^2`` + const) s.t.
    ``Q D f = -Q f_ext`` (Q (r, 3): orthonormal basis of span{d_i}, r = its rank; the part of
    ``f_ext`` outside it cannot be balanced) and ``f_min <= f <= f_max``.

    Args:
        p_world_contact: contact positions (nc, 3) [m].
        f_ext: external force on the object to compensate (3,) [N] (e.g. ``m * g``).
        params: :class:`CentroidParams` (defaults if None).
        passive: optional bool mask (nc,) of the contacts to plan over (default all).

    Raises:
        ForcePlanError: bad input, fewer than 2 passive contacts, a contact on the centroid.
    """
    params = CentroidParams() if params is None else params
    return _centroid_qp(_centroid_geometry_checked(p_world_contact, f_ext, params, passive), params)


def build_centroid_relaxation_qp(
    p_world_contact, f_ext, params: CentroidParams | None = None, passive=None
) -> QPProblem:
    """Stage 1 of the infeasibility relaxation, in qpsolvers' form.

    ``min 1/2 |D f + f_ext|^2 + eps/2 |f - f_nominal|^2`` s.t. ``f_min <= f <= f_max``
    (``eps = params.relax_regularisation``). Arguments as :func:`build_centroid_qp`.
    """
    params = CentroidParams() if params is None else params
    geo = _centroid_geometry_checked(p_world_contact, f_ext, params, passive)
    return _centroid_relaxation_qp(geo, params)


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


class CentroidForcePlanner:
    """The paper's force planner (III-B): magnitudes along directions toward the contact centroid.

    Args:
        params: :class:`CentroidParams` (defaults: f_min 0.1 N, f_nominal 1 N, f_max 5 N).
        solver: ``"osqp-persistent"`` (default), ``"closed-form"`` (KKT solution in Python floats
            when no bound is active, the persistent OSQP path otherwise), ``"daqp-direct"``
            (dense DAQP, warm active set) or a qpsolvers name.
        osqp_settings: settings of the persistent workspaces.

    The planner keeps one OSQP workspace per (rank of the directions, number of passive
    contacts) and reuses it; a change of the contact count (a finger starts or ends exploring)
    switches workspaces transparently (each built on first use). See the module docstring.
    """

    def __init__(
        self,
        params: CentroidParams | None = None,
        solver: str = PERSISTENT,
        osqp_settings: OSQPSettings | None = None,
    ) -> None:
        self.params = CentroidParams() if params is None else params
        if not isinstance(self.params, CentroidParams):
            raise ForcePlanParameterError(
                f"params must be a CentroidParams; got {type(self.params).__name__}"
            )
        self.solver = _check_solver(solver, (CLOSED_FORM, DAQP_DIRECT))
        self.osqp_settings = OSQPSettings() if osqp_settings is None else osqp_settings
        self.reset()

    def reset(self) -> None:
        """Drop the workspaces (they are rebuilt on the next call)."""
        self._ws = _CentroidWorkspaces(self.params, self.osqp_settings)
        self._daqp: dict[tuple[int, int], _DAQPCentroid] = {}

    def plan(self, p_world_contact, f_ext, passive=None, *, check: bool = True) -> ForcePlan:
        """Plan the force magnitudes of the passive contacts.

        Args:
            p_world_contact: contact positions (nc, 3) [m], world frame.
            f_ext: external force on the object to compensate (3,) [N], e.g. ``m * g`` of an
                estimated mass; the planned forces satisfy ``sum f_i d_i = -f_ext`` (on the part
                of ``f_ext`` in span{d_i}).
            passive: optional bool mask (nc,): the contacts that hold the object. Non-passive
                (exploring) contacts get zero force and are left out of the centroid. None = all.
            check: validate the inputs (shape, finiteness, mask). ``False`` on a hot path whose
                inputs are known good (float64 arrays of the right shapes).

        Returns:
            :class:`ForcePlan` with ``magnitudes`` (nc,), ``directions`` (nc, 3), ``forces``
            (nc, 3). Infeasibility and degenerate geometry give a status, never an exception:
            fewer than 2 passive contacts -> ``"too-few-contacts"``, a contact on the centroid ->
            ``"degenerate"`` (zero forces, residual ``|f_ext|``).

        Raises:
            ForcePlanError: bad input (with ``check``) or an unexpected solver failure.
        """
        if check:
            p_world_contact = _check_positions(p_world_contact)
            f_ext = _check_vector(f_ext, "f_ext", 3)
            passive = _check_passive(passive, p_world_contact.shape[0])
        nc = p_world_contact.shape[0]
        p = p_world_contact if passive is None else p_world_contact[passive]
        fx, fy, fz = f_ext.tolist()
        if p.shape[0] < 2:
            resid = math.hypot(fx, fy, fz)
            return _zero_plan(nc, STATUS_TOO_FEW, resid, self.solver, passive, "centroid")
        par = self.params
        geo = _centroid_geometry(p.tolist(), (-fx, -fy, -fz), par.rank_tol, par.min_distance)
        if geo is None:
            resid = math.hypot(fx, fy, fz)
            return _zero_plan(nc, STATUS_DEGENERATE, resid, self.solver, passive, "centroid")
        if self.solver == PERSISTENT:
            f, status, t, iters, used = self._solve_persistent(geo)
        elif self.solver == CLOSED_FORM:
            f, status, t, iters, used = self._solve_closed_form(geo)
        elif self.solver == DAQP_DIRECT:
            f, status, t, iters, used = self._solve_daqp(geo)
        else:
            f, status, t, iters, used = self._solve_qpsolvers(geo, self.solver)
        return self._result(nc, passive, geo, f, status, t, iters, used)

    # -- solver paths: each returns (f (list or array, m), status, time, iterations, solver) --

    def _status_ok(self, geo: _CentroidGeometry) -> str:
        return STATUS_OPTIMAL if geo.unreachable <= self.params.residual_tol else STATUS_RESIDUAL

    def _solve_persistent(self, geo: _CentroidGeometry):
        ws, Ax, Ax_Dr, l, u = self._ws.main(geo)  # noqa: E741
        Ax_Dr[...] = geo.Dr
        r = geo.r
        l[:r] = geo.rhs
        u[:r] = geo.rhs
        t0 = time.perf_counter()
        # (pushing l and u even when unchanged, rank 3: skipping it changes OSQP's iterates in
        # the last bits, measured; the push is ~2 us)
        ws.push(l=l, u=u, Ax=Ax)
        x, status_val, iters = ws.solve()
        t = time.perf_counter() - t0
        if status_val == _OSQP_SOLVED:
            return x, self._status_ok(geo), t, iters, PERSISTENT
        if status_val in (_OSQP_PRIMAL_INFEASIBLE, _OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            x, t1, it1 = self._relax_persistent(geo, ws, l, u)
            return x, STATUS_RELAXED, t + t1, iters + it1, PERSISTENT
        return x, STATUS_INACCURATE, t, iters, PERSISTENT

    def _relax_persistent(self, geo: _CentroidGeometry, ws_main, l, u):  # noqa: E741
        par = self.params
        m = geo.m
        D = np.array(geo.d).T  # (3, m)
        ws, rows, cols = self._ws.relax(m, D)
        M = D.T @ D
        M.flat[:: m + 1] += par.relax_regularisation
        q = -(D.T @ np.array(geo.b)) - par.relax_regularisation * par.f_nominal
        t0 = time.perf_counter()
        ws.push(q=q, Px=np.ascontiguousarray(M[rows, cols]))
        x1, _, it1 = ws.solve()
        f1 = np.clip(x1, par.f_min, par.f_max)  # feasible for stage 2 by construction
        target = np.array(geo.Dr).reshape(geo.r, m) @ f1
        r = geo.r
        l[:r] = target
        u[:r] = target
        ws_main.push(l=l, u=u)
        x2, status2, it2 = ws_main.solve()
        t = time.perf_counter() - t0
        return (x2 if status2 == _OSQP_SOLVED else f1), t, it1 + it2

    def _solve_closed_form(self, geo: _CentroidGeometry):
        par = self.params
        t0 = time.perf_counter()
        f = _centroid_closed_form(geo, par.f_nominal)
        t = time.perf_counter() - t0
        if f is not None and min(f) >= par.f_min and max(f) <= par.f_max:
            return f, self._status_ok(geo), t, 0, CLOSED_FORM
        f, status, t1, iters, used = self._solve_persistent(geo)
        return f, status, t + t1, iters, used

    def _solve_daqp(self, geo: _CentroidGeometry):
        key = (geo.r, geo.m)
        ws = self._daqp.get(key)
        if ws is None:
            ws = self._daqp[key] = _DAQPCentroid(geo.r, geo.m, self.params)
        t0 = time.perf_counter()
        x, flag, iters = ws.solve(geo)
        t = time.perf_counter() - t0
        if flag == 1:
            return x, self._status_ok(geo), t, iters, DAQP_DIRECT
        # infeasible (or a DAQP failure): the relaxation through qpsolvers' DAQP
        f, status, t1, _, _ = self._solve_qpsolvers(geo, "daqp")
        return f, status, t + t1, iters, DAQP_DIRECT

    def _solve_qpsolvers(self, geo: _CentroidGeometry, solver: str):
        par = self.params
        sol = solve(_centroid_qp(geo, par), solver)
        t, iters = sol.solve_time, _iterations(sol)
        if sol.found and sol.x is not None:
            return sol.x, self._status_ok(geo), t, iters, solver
        sol1 = solve(_centroid_relaxation_qp(geo, par), solver)
        t += sol1.solve_time
        if not sol1.found or sol1.x is None:
            raise ForcePlanError(f"{solver} failed on the (always feasible) relaxation QP")
        f1 = np.clip(sol1.x, par.f_min, par.f_max)
        target = np.array(geo.Dr).reshape(geo.r, geo.m) @ f1
        sol2 = solve(_centroid_qp(geo, par, rhs=target), solver)
        t += sol2.solve_time
        f = sol2.x if sol2.found and sol2.x is not None else f1
        return f, STATUS_RELAXED, t, None, solver

    def _result(self, nc, passive, geo, f, status, t, iters, used) -> ForcePlan:
        f_list = f.tolist() if isinstance(f, np.ndarray) else f
        if status == STATUS_INACCURATE:
            # the solver stopped early: its iterate may lie outside the bounds (which are the
            # fingertips' limits) or not be a number at all; hold it to them
            lo, hi, nominal = self.params.f_min, self.params.f_max, self.params.f_nominal
            f_list = [min(max(v, lo), hi) if math.isfinite(v) else nominal for v in f_list]
        bx, by, bz = geo.b
        rx = ry = rz = 0.0
        for fi, (x, y, z) in zip(f_list, geo.d, strict=False):
            rx += fi * x
            ry += fi * y
            rz += fi * z
        rx -= bx
        ry -= by
        rz -= bz
        resid = math.hypot(rx, ry, rz)
        mags = np.array(f_list)
        dirs = np.array(geo.d)
        if passive is None:
            magnitudes, directions = mags, dirs
            mask = _all_passive(nc)
        else:
            magnitudes = np.zeros(nc)
            magnitudes[passive] = mags
            directions = np.zeros((nc, 3))
            directions[passive] = dirs
            mask = passive.copy()
        if status == STATUS_OPTIMAL and resid > self.params.residual_tol:
            status = STATUS_INACCURATE
        return ForcePlan(
            magnitudes=magnitudes,
            status=status,
            equilibrium_residual=resid,
            torque_residual=0.0,
            solve_time_s=t,
            iterations=iters,
            solver=used,
            passive=mask,
            planner="centroid",
            _directions=directions,
        )


def _iterations(sol) -> int | None:
    extras = getattr(sol, "extras", None) or {}
    info = extras.get("info")
    if info is not None and hasattr(info, "iter"):
        return int(info.iter)
    if "iterations" in extras:
        it = extras["iterations"]
        return int(np.sum(it)) if np.ndim(it) else int(it)
    return None


# --------------------------------------------------------------------------------------------
# friction-cone planner: geometry (pure Python on the hot path) and QPs


def _cone_geometry(pts: list, normals: list, ref: tuple):
    """Columns of the contact-frame grasp matrix and the frames, as Python floats.

    Returns ``(vals, frames)``: ``vals`` (18 m floats) = for each contact i and frame axis
    c in (t1, t2, n): ``[B_i[c]; (p_i - p_ref) x B_i[c]]`` (the column (i, c) of
    ``G_loc = G blockdiag(B_i^T)``); ``frames``: m tuples (t1, t2, n).

    The tangents are Duff et al.'s branch-free basis (as :func:`handctl.grasp.contact_frames`),
    written as ``t1 = e_x - x w``, ``t2 = s (e_y - y w)``, ``w = (x k, y k, s)``,
    ``k = 1 / (1 + s z)``, ``s = sign(z)``.
    """
    px, py, pz = ref
    vals = []
    frames = []
    for (x, y, z), (rx, ry, rz) in zip(normals, pts, strict=False):
        rx -= px
        ry -= py
        rz -= pz
        s = math.copysign(1.0, z)  # as numpy.copysign in grasp.contact_frames (-0.0 -> -1)
        k = 1.0 / (1.0 + s * z)
        wx = x * k
        wy = y * k
        ax, ay, az = 1.0 - x * wx, -x * wy, -x * s
        bx, by, bz = -s * y * wx, s * (1.0 - y * wy), -y
        vals += (
            ax, ay, az, ry * az - rz * ay, rz * ax - rx * az, rx * ay - ry * ax,
            bx, by, bz, ry * bz - rz * by, rz * bx - rx * bz, rx * by - ry * bx,
            x, y, z, ry * z - rz * y, rz * x - rx * z, rx * y - ry * x,
        )  # fmt: skip
        frames.append(((ax, ay, az), (bx, by, bz), (x, y, z)))
    return vals, frames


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


def _cone_qp(geo: _ConeGeometry, params: FrictionConeParams, rhs=None) -> QPProblem:
    m = geo.B.shape[0]
    margin = params.objective == "max-margin"
    diag, q = _cone_cost(m, params)
    rows, lo, hi = _cone_inequalities(m, params, margin)
    A = geo.G_loc
    if margin:
        A = np.concatenate((A, np.zeros((6, 1))), axis=1)
    # normal bounds as two-sided inequalities, faces one-sided (qpsolvers: G x <= h)
    G = np.concatenate((rows[:m], -rows[:m], rows[m:]))
    h = np.concatenate((hi[:m], -lo[:m], hi[m:]))
    if margin:  # -t <= 0: the margin may not go negative, the cones must hold
        G = np.concatenate((G, -np.eye(1, G.shape[1], G.shape[1] - 1)))
        h = np.concatenate((h, [0.0]))
    return QPProblem(
        P=np.diag(diag),
        q=q,
        G=G,
        h=h,
        A=np.array(A),
        b=np.array(geo.b if rhs is None else rhs, dtype=np.float64),
        lb=None,
        ub=None,
        kind="friction-cone",
        frames=geo.B,
    )


def _cone_relaxation_qp(geo: _ConeGeometry, params: FrictionConeParams) -> QPProblem:
    m = geo.B.shape[0]
    rows, lo, hi = _cone_inequalities(m, params, margin=False)
    Gl = geo.G_loc
    eps = params.relax_regularisation
    return QPProblem(
        P=Gl.T @ Gl + eps * np.eye(3 * m),
        q=-(Gl.T @ geo.b),
        G=np.concatenate((rows[:m], -rows[:m], rows[m:])),
        h=np.concatenate((hi[:m], -lo[:m], hi[m:])),
        A=None,
        b=None,
        lb=None,
        ub=None,
        kind="friction-cone-relaxation",
        frames=geo.B,
    )


def _cone_geometry_checked(p_world_contact, n_world_contact, w_ext, p_world_ref, passive):
    p = _check_positions(p_world_contact)
    n = _check_normals(n_world_contact, p.shape[0])
    w = _check_vector(w_ext, "w_ext", 6)
    mask = _check_passive(passive, p.shape[0])
    if mask is not None:
        p, n = p[mask], n[mask]
    if p.shape[0] < 2:
        raise ForcePlanInputError(
            f"the friction-cone QP needs >= 2 passive contacts (nc, 3); got {p.shape[0]}"
        )
    p_ref = (
        p.mean(axis=0)
        if p_world_ref is None
        else _check_positions(p_world_ref, "p_world_ref", (3,))
    )
    vals, frames = _cone_geometry(p.tolist(), n.tolist(), tuple(p_ref.tolist()))
    return _ConeGeometry(vals, frames, w)


def build_friction_cone_qp(
    p_world_contact,
    n_world_contact,
    w_ext,
    p_world_ref=None,
    params: FrictionConeParams | None = None,
    passive=None,
) -> QPProblem:
    """The friction-cone planner's QP in qpsolvers' form.

    Variables ``x = [lam_1, ..., lam_m]`` (+ ``t`` [N] for ``"max-margin"``): each passive
    contact's force in its frame ``[t1, t2, n]`` (``QPProblem.frames``). Constraints:
    ``G_loc x = -w_ext`` (wrench balance about ``p_world_ref``), ``f_n_min <= lam_n <= f_n_max``,
    ``C lam_i (+ t) <= 0`` (pyramid faces, :attr:`FrictionConeParams.face_coefficients`), and
    ``t >= 0`` (a free t would trade cone violations for a negative margin).

    Args:
        p_world_contact: contact positions (nc, 3) [m].
        n_world_contact: unit inward normals (nc, 3).
        w_ext: external wrench on the object (6,) = [force [N]; torque about p_world_ref [N m]].
        p_world_ref: torque reference (3,) [m]; default the centroid of the passive contacts.
        params: :class:`FrictionConeParams` (defaults if None).
        passive: optional bool mask (nc,).
    """
    params = FrictionConeParams() if params is None else params
    geo = _cone_geometry_checked(p_world_contact, n_world_contact, w_ext, p_world_ref, passive)
    return _cone_qp(geo, params)


def build_friction_cone_relaxation_qp(
    p_world_contact,
    n_world_contact,
    w_ext,
    p_world_ref=None,
    params: FrictionConeParams | None = None,
    passive=None,
) -> QPProblem:
    """Stage 1 of the cone planner's relaxation: ``min 1/2 |G f + w_ext|^2 + eps/2 |f|^2`` s.t.
    cones and normal bounds. Arguments as :func:`build_friction_cone_qp`."""
    params = FrictionConeParams() if params is None else params
    geo = _cone_geometry_checked(p_world_contact, n_world_contact, w_ext, p_world_ref, passive)
    return _cone_relaxation_qp(geo, params)


class _ConeWorkspaces:
    """The persistent OSQP workspaces of a friction-cone planner, one set per m."""

    def __init__(self, params: FrictionConeParams, settings: OSQPSettings) -> None:
        self.params = params
        self.settings = settings
        self._main: dict[int, tuple] = {}
        self._relax: dict[int, tuple] = {}

    def _structure(self, m: int, with_equality: bool, margin: bool):
        """CSC of rows [G_loc (6, if with_equality); normal (m); faces (k m)], the positions of
        the G_loc entries in its data (18 m, in the order of :func:`_cone_geometry`'s vals), and
        the bounds."""
        k = int(self.params.n_faces)
        C = self.params.face_coefficients
        off = 6 if with_equality else 0
        data, indices, indptr = [], [], [0]
        g_pos = []
        for i in range(m):
            for c in range(3):
                if with_equality:
                    g_pos.extend(range(len(data), len(data) + 6))
                    data.extend([0.0] * 6)
                    indices.extend(range(6))
                if c == 2:
                    data.append(1.0)
                    indices.append(off + i)
                data.extend(C[:, c].tolist())
                indices.extend(range(off + m + k * i, off + m + k * (i + 1)))
                indptr.append(len(data))
        if margin:  # t on every face row, and the row t >= 0 (the cones must hold)
            data.extend([1.0] * (k * m + 1))
            indices.extend(range(off + m, off + m + k * m + 1))
            indptr.append(len(data))
        n_rows = off + m + k * m + (1 if margin else 0)
        A = sp.csc_matrix(
            (np.array(data), np.array(indices), np.array(indptr)), shape=(n_rows, len(indptr) - 1)
        )
        lo = np.empty(n_rows)
        hi = np.empty(n_rows)
        lo[:off] = hi[:off] = 0.0
        lo[off : off + m], hi[off : off + m] = self.params.f_n_min, self.params.f_n_max
        lo[off + m :], hi[off + m :] = -_INF, 0.0
        if margin:
            lo[-1], hi[-1] = 0.0, _INF
        return A, np.array(g_pos, dtype=np.int64), lo, hi

    def main(self, m: int, vals: list, b: np.ndarray):
        """Stage-A workspace -> (ws, Ax, G positions, l, u)."""
        entry = self._main.get(m)
        if entry is None:
            margin = self.params.objective == "max-margin"
            A, g_pos, l, u = self._structure(m, True, margin)  # noqa: E741
            A.data[g_pos] = vals
            l[:6] = b
            u[:6] = b
            diag, q = _cone_cost(m, self.params)
            ws = _OSQPWorkspace(_diag_csc(diag), q, A, l, u, self.settings)
            entry = (ws, A.data.copy(), g_pos, l, u)
            self._main[m] = entry
        return entry

    def relax(self, Gl: np.ndarray):
        m = Gl.shape[1] // 3
        entry = self._relax.get(m)
        if entry is None:
            A, _, l, u = self._structure(m, False, False)  # noqa: E741
            M = Gl.T @ Gl + self.params.relax_regularisation * np.eye(3 * m)
            P, rows, cols = _triu_csc(M)
            ws = _OSQPWorkspace(P, np.zeros(3 * m), A, l, u, self.settings)
            entry = (ws, rows, cols)
            self._relax[m] = entry
        return entry


# --------------------------------------------------------------------------------------------
# direct DAQP workspaces (dense, warm-started with the previous active set)


def _daqp_solve(H, f, A, bu, bl, sense):
    import daqp

    try:
        return daqp.solve(H, f, A, bu, bl, sense)
    except Exception as exc:  # noqa: BLE001 - DAQP's errors are re-raised as ours
        raise ForcePlanError(f"DAQP failed: {exc!r}") from exc


class _DAQPCentroid:
    """Dense DAQP data of the centroid QP (bounds as DAQP simple bounds, then Dr f = rhs)."""

    def __init__(self, r: int, m: int, params: CentroidParams) -> None:
        self.m = m
        self.H = np.eye(m)
        self.f = np.full(m, -params.f_nominal)
        self.A = np.zeros((r, m))
        self.bu = np.concatenate((np.full(m, params.f_max), np.zeros(r)))
        self.bl = np.concatenate((np.full(m, params.f_min), np.zeros(r)))
        self.sense = np.zeros(m + r, dtype=np.int32)
        self.sense[m:] = 5  # equality

    def solve(self, geo: _CentroidGeometry):
        m = self.m
        self.A[...] = geo.Dr
        self.bu[m:] = geo.rhs
        self.bl[m:] = geo.rhs
        x, _, flag, info = _daqp_solve(self.H, self.f, self.A, self.bu, self.bl, self.sense)
        # warm start: the bounds active now are the guess for the next cycle (1 = active)
        self.sense[:m] = info["lam"][:m] != 0.0 if flag == 1 else 0
        return x, flag, info["iterations"]


class _DAQPCone:
    """Dense DAQP data of the friction-cone QP: rows [G_loc (6, equality); normal bounds; faces
    (; t >= 0)]."""

    def __init__(self, m: int, params: FrictionConeParams) -> None:
        margin = params.objective == "max-margin"
        diag, q = _cone_cost(m, params)
        rows, lo, hi = _cone_inequalities(m, params, margin)
        n = rows.shape[1]
        n_rows = 6 + rows.shape[0] + (1 if margin else 0)
        self.m = m
        self.H = np.diag(diag)
        self.f = q
        self.A = np.zeros((n_rows, n))
        self.A[6 : 6 + rows.shape[0]] = rows
        self.bu = np.zeros(n_rows)
        self.bl = np.zeros(n_rows)
        self.bu[6 : 6 + rows.shape[0]] = hi
        self.bl[6 : 6 + rows.shape[0]] = np.maximum(lo, -_INF)
        if margin:
            self.A[-1, -1] = 1.0
            self.bu[-1], self.bl[-1] = _INF, 0.0
        self.sense = np.zeros(n_rows, dtype=np.int32)
        self.sense[:6] = 5  # equality
        self._G = self.A[:6, : 3 * m]

    def solve(self, vals: np.ndarray, w_ext: np.ndarray):
        m = self.m
        self._G[...] = vals.reshape(3 * m, 6).T
        np.negative(w_ext, out=self.bu[:6])
        np.negative(w_ext, out=self.bl[:6])
        x, _, flag, info = _daqp_solve(self.H, self.f, self.A, self.bu, self.bl, self.sense)
        self.sense[6:] = info["lam"][6:] != 0.0 if flag == 1 else 0
        return x, flag, info["iterations"]


# --------------------------------------------------------------------------------------------
# checking forces against cones


def pyramid_margins(forces, n_world_contact, mu: float, n_faces: int | None = 8) -> np.ndarray:
    """Slack of contact forces to their friction cones per unit normal force (nc,) [-].

    ``n_faces = k``: the pyramid inscribed in the cone (edges at ``2 pi j / k`` in the contact
    frame of :func:`handctl.grasp.contact_frames`), margin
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


# --------------------------------------------------------------------------------------------
# friction-cone planner


class FrictionConePlanner:
    """Conventional force planner: 3D forces in linearised friction cones, full wrench balance.

    Args:
        params: :class:`FrictionConeParams` (defaults: mu 0.5, 8 faces, normal force in
            [0.1, 5] N, objective ``"min-norm"``).
        solver: ``"osqp-persistent"`` (default), ``"daqp-direct"`` (dense DAQP, warm active set;
            the fastest measured path) or a qpsolvers solver name.
        osqp_settings: settings of the persistent workspaces.

    One OSQP workspace per number of passive contacts, built on first use and reused.
    """

    def __init__(
        self,
        params: FrictionConeParams | None = None,
        solver: str = PERSISTENT,
        osqp_settings: OSQPSettings | None = None,
    ) -> None:
        self.params = FrictionConeParams() if params is None else params
        if not isinstance(self.params, FrictionConeParams):
            raise ForcePlanParameterError(
                f"params must be a FrictionConeParams; got {type(self.params).__name__}"
            )
        self.solver = _check_solver(solver, (DAQP_DIRECT,))
        self.osqp_settings = OSQPSettings() if osqp_settings is None else osqp_settings
        C = self.params.face_coefficients
        self._face_t = np.ascontiguousarray(C[:, :2].T)  # (2, k)
        self._mu_c = -float(C[0, 2])
        self.reset()

    def reset(self) -> None:
        """Drop the workspaces (they are rebuilt on the next call)."""
        self._ws = _ConeWorkspaces(self.params, self.osqp_settings)
        self._daqp: dict[int, _DAQPCone] = {}

    def plan(
        self,
        p_world_contact,
        n_world_contact,
        w_ext,
        p_world_ref=None,
        passive=None,
        *,
        check: bool = True,
    ) -> ForcePlan:
        """Plan 3D contact forces of the passive contacts.

        Args:
            p_world_contact: contact positions (nc, 3) [m], world frame.
            n_world_contact: unit inward normals (nc, 3).
            w_ext: external wrench on the object (6,) = [force [N]; torque about p_world_ref
                [N m]]; the plan satisfies ``G f = -w_ext``.
            p_world_ref: torque reference point (3,) [m]; default: centroid of the passive
                contacts.
            passive: optional bool mask (nc,); non-passive contacts get zero force.
            check: validate the inputs; ``False`` on a hot path with known-good float64 arrays.

        Returns:
            :class:`ForcePlan` (``forces`` (nc, 3), ``magnitudes`` = normal components,
            ``cone_margin``...). Infeasible balance -> ``"infeasible-relaxed"``; fewer than 2
            passive contacts -> ``"too-few-contacts"``.

        Raises:
            ForcePlanError: bad input (with ``check``) or an unexpected solver failure.
        """
        if check:
            p_world_contact = _check_positions(p_world_contact)
            n_world_contact = _check_normals(n_world_contact, p_world_contact.shape[0])
            w_ext = _check_vector(w_ext, "w_ext", 6)
            passive = _check_passive(passive, p_world_contact.shape[0])
            if p_world_ref is not None:
                p_world_ref = _check_positions(p_world_ref, "p_world_ref", (3,))
        nc = p_world_contact.shape[0]
        if passive is None:
            p, n = p_world_contact, n_world_contact
        else:
            p, n = p_world_contact[passive], n_world_contact[passive]
        m = p.shape[0]
        if m < 2:
            wx, wy, wz = w_ext[:3].tolist()
            resid = math.hypot(wx, wy, wz)
            return _zero_plan(nc, STATUS_TOO_FEW, resid, self.solver, passive, "friction-cone")
        pts = p.tolist()
        if p_world_ref is None:
            ref = (
                sum(v[0] for v in pts) / m,
                sum(v[1] for v in pts) / m,
                sum(v[2] for v in pts) / m,
            )
        else:
            ref = tuple(p_world_ref.tolist())
        vals, frames = _cone_geometry(pts, n.tolist(), ref)
        vals = np.array(vals)  # one conversion, shared by the solver update and the residual
        if self.solver == PERSISTENT:
            x, status, t, iters = self._solve_persistent(m, vals, frames, w_ext)
        elif self.solver == DAQP_DIRECT:
            x, status, t, iters = self._solve_daqp(m, vals, frames, w_ext)
        else:
            geo = _ConeGeometry(vals, frames, w_ext)
            x, status, t, iters = self._solve_qpsolvers(geo, self.solver)
        return self._result(nc, passive, vals, frames, w_ext, x, status, t, iters)

    def _solve_persistent(self, m: int, vals: np.ndarray, frames: list, w_ext: np.ndarray):
        b = -w_ext
        ws, Ax, g_pos, l, u = self._ws.main(m, vals, b)  # noqa: E741
        Ax[g_pos] = vals
        l[:6] = b
        u[:6] = b
        t0 = time.perf_counter()
        ws.push(l=l, u=u, Ax=Ax)
        x, status_val, iters = ws.solve()
        t = time.perf_counter() - t0
        if status_val == _OSQP_SOLVED:
            return x, STATUS_OPTIMAL, t, iters
        if status_val in (_OSQP_PRIMAL_INFEASIBLE, _OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            geo = _ConeGeometry(vals, frames, w_ext)
            x, t1, it1 = self._relax_persistent(geo, ws, l, u)
            return x, STATUS_RELAXED, t + t1, iters + it1
        return x, STATUS_INACCURATE, t, iters

    def _relax_persistent(self, geo: _ConeGeometry, ws_main, l, u):  # noqa: E741
        Gl = geo.G_loc
        m = Gl.shape[1] // 3
        ws, rows, cols = self._ws.relax(Gl)
        M = Gl.T @ Gl
        M.flat[:: 3 * m + 1] += self.params.relax_regularisation
        t0 = time.perf_counter()
        ws.push(q=-(Gl.T @ geo.b), Px=np.ascontiguousarray(M[rows, cols]))
        x1, _, it1 = ws.solve()
        lam1 = x1[: 3 * m]
        target = Gl @ lam1
        l[:6] = target
        u[:6] = target
        ws_main.push(l=l, u=u)
        x2, status2, it2 = ws_main.solve()
        t = time.perf_counter() - t0
        if status2 != _OSQP_SOLVED:
            x2 = np.concatenate((lam1, [0.0])) if self.params.objective == "max-margin" else lam1
        return x2, t, it1 + it2

    def _solve_daqp(self, m: int, vals: np.ndarray, frames: list, w_ext: np.ndarray):
        ws = self._daqp.get(m)
        if ws is None:
            ws = self._daqp[m] = _DAQPCone(m, self.params)
        t0 = time.perf_counter()
        x, flag, iters = ws.solve(vals, w_ext)
        t = time.perf_counter() - t0
        if flag == 1:
            return x, STATUS_OPTIMAL, t, iters
        # infeasible, or dependent equalities (2 contacts): the qpsolvers DAQP path, then OSQP
        geo = _ConeGeometry(vals, frames, w_ext)
        try:
            x, status, t1, _ = self._solve_qpsolvers(geo, "daqp")
        except ForcePlanError:
            x, status, t1, _ = self._solve_persistent(m, vals, frames, w_ext)
        return x, status, t + t1, iters

    def _solve_qpsolvers(self, geo: _ConeGeometry, solver: str):
        par = self.params
        m = geo.B.shape[0]
        sol = solve(_cone_qp(geo, par), solver)
        t, iters = sol.solve_time, _iterations(sol)
        if sol.found and sol.x is not None:
            return sol.x, STATUS_OPTIMAL, t, iters
        sol1 = solve(_cone_relaxation_qp(geo, par), solver)
        t += sol1.solve_time
        if not sol1.found or sol1.x is None:
            raise ForcePlanError(f"{solver} failed on the (always feasible) relaxation QP")
        lam1 = sol1.x[: 3 * m]
        sol2 = solve(_cone_qp(geo, par, rhs=geo.G_loc @ lam1), solver)
        t += sol2.solve_time
        x = sol2.x if sol2.found and sol2.x is not None else lam1
        return x, STATUS_RELAXED, t, None

    def _result(self, nc, passive, vals, frames, w_ext, x, status, t, iters) -> ForcePlan:
        m = len(frames)
        lam = x[: 3 * m]
        lam_l = lam.tolist()
        forces_l = []
        for i, (t1, t2, nn) in enumerate(frames):
            a, b, c = lam_l[3 * i : 3 * i + 3]
            forces_l.append(
                (
                    a * t1[0] + b * t2[0] + c * nn[0],
                    a * t1[1] + b * t2[1] + c * nn[1],
                    a * t1[2] + b * t2[2] + c * nn[2],
                )
            )
        w0, w1, w2, w3, w4, w5 = (lam @ vals.reshape(3 * m, 6) + w_ext).tolist()
        f_res = math.hypot(w0, w1, w2)
        t_res = math.hypot(w3, w4, w5)
        f = np.array(forces_l)
        fn = np.array(lam_l[2::3])
        if passive is None:
            forces, magnitudes = f, fn
            mask = _all_passive(nc)
        else:
            forces = np.zeros((nc, 3))
            forces[passive] = f
            magnitudes = np.zeros(nc)
            magnitudes[passive] = fn
            mask = passive.copy()
        tol = self.params.residual_tol
        if status == STATUS_OPTIMAL and (f_res > tol or t_res > tol):
            status = STATUS_INACCURATE
        return ForcePlan(
            magnitudes=magnitudes,
            status=status,
            equilibrium_residual=f_res,
            torque_residual=t_res,
            solve_time_s=t,
            iterations=iters,
            solver=self.solver,
            passive=mask,
            planner="friction-cone",
            _forces=forces,
            _cone=(lam.reshape(m, 3), self._face_t, self._mu_c),
        )
