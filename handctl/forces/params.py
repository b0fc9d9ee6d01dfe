"""The planners' parameters: :class:`CentroidParams`, :class:`FrictionConeParams` and the
persistent OSQP workspaces' :class:`OSQPSettings` (frozen dataclasses, validated)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from handctl.errors import ForcePlanError, ParameterError
from handctl.forces.plan import OBJECTIVES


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
        :func:`handctl.model.grasp.friction_pyramid`); face j's tangent normal is at
        ``phi_j = 2 pi (j + 1/2) / k``.
        """
        k = int(self.n_faces)
        phi = 2.0 * np.pi * (np.arange(k) + 0.5) / k
        return np.stack((np.cos(phi), np.sin(phi), np.full(k, -self.mu * np.cos(np.pi / k))), 1)


@dataclass(frozen=True)
class OSQPSettings:
    """Settings of the persistent OSQP workspaces (see the OSQP documentation).

    Chosen by measurement on a sequence of planner inputs recorded in the Fig. 5 closed loop
    (``handctl bench forces``, docs/forces.md), for a real-time loop where consecutive problems
    differ little and the workspace warm-starts from the previous cycle's solution:

    * ``scaling = 0``: OSQP recomputes its Ruiz scaling at every matrix update, which moves the
      scaled space under the warm start; without it a 4-contact cone solve takes 5 ADMM
      iterations instead of 18, and the update 2 us instead of 10 (these problems are well
      scaled: forces ~1 N, lever arms ~2 cm);
    * loose ADMM tolerances (``eps = 1e-3``) with solution polishing, which recovers the exact
      active-set solution (residuals ~1e-15) in 98 % of the calls; the others (polishing failed
      or primal residual above ``refine_prim_res``) are polished again with
      ``refine_polish_iter`` refinement steps, then re-solved warm at the tolerances of
      ``refine_eps`` in turn (1e-6, then 1e-9) until one polishes, so the 1e-6 residual holds
      on every call;
    * ``max_iter = 200`` per solve (~150 us on the 4-contact cone QP), never reached in the
      recorded closed loop; a solve that reaches it (a problem far from the last one: a new
      grasp) goes on warm up to ``max_iter_fallback``; one that stops there too (a
      borderline-infeasible problem can stall ADMM without an infeasibility certificate) is
      relaxed like an infeasible one (always feasible, never an exception): ``"optimal"`` if
      the relaxed plan balances, else ``"infeasible-relaxed"``;
    * termination checked every 5 iterations (OSQP's default of 25 wastes iterations on
      warm-started problems); rho = 1; the adaptive-rho interval is fixed (OSQP's default is
      time-based, hence not reproducible).
    """

    eps_abs: float = 1e-3
    eps_rel: float = 1e-3
    eps_prim_inf: float = 1e-5
    eps_dual_inf: float = 1e-5
    max_iter: int = 200
    max_iter_fallback: int = 4000
    polishing: bool = True
    polish_refine_iter: int = 3
    check_termination: int = 5
    adaptive_rho: bool = True
    adaptive_rho_interval: int = 25
    rho: float = 1.0
    sigma: float = 1e-6
    alpha: float = 1.6
    scaling: int = 0
    warm_starting: bool = True
    #: a solution with a primal residual above this [N] (or whose polishing failed) is re-solved
    #: warm at the tolerances ``refine_eps`` in turn until one polishes
    refine_prim_res: float = 1e-10
    refine_eps: float | tuple[float, ...] = (1e-6, 1e-9)
    #: iterative-refinement steps of the polishing in a refinement (3 in the fast solve)
    refine_polish_iter: int = 25
    #: use OSQP's compiled solver object directly for updates and solves (skips ~15 us of
    #: Python bookkeeping of the ``osqp.OSQP`` wrapper per call); falls back to the public API
    #: if the installed osqp does not have it.
    fast_bindings: bool = True

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel"):
            _positive(name, getattr(self, name), allow_zero=True)
        for name in ("eps_prim_inf", "eps_dual_inf", "rho", "sigma", "refine_prim_res"):
            _positive(name, getattr(self, name))
        ladder = (
            (self.refine_eps,) if isinstance(self.refine_eps, (int, float)) else self.refine_eps
        )
        if not isinstance(ladder, tuple) or not ladder:
            raise ForcePlanParameterError(
                f"refine_eps must be a number > 0 or a non-empty tuple of them; got "
                f"{self.refine_eps!r}"
            )
        for eps in ladder:
            _positive("refine_eps", eps)
        _positive("alpha", self.alpha)
        if not self.alpha < 2.0:
            raise ForcePlanParameterError(f"alpha must be in (0, 2); got {self.alpha!r}")
        for name, low in (
            ("max_iter", 1),
            ("max_iter_fallback", 1),
            ("polish_refine_iter", 0),
            ("refine_polish_iter", 0),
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
        own = (
            "fast_bindings",
            "refine_prim_res",
            "refine_eps",
            "max_iter_fallback",
            "refine_polish_iter",
        )
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in own}
        out["verbose"] = False
        return out
