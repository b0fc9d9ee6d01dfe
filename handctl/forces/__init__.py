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
    ``"active-set"`` (the friction-cone planner's default): one compiled call
    (:mod:`~handctl.forces.cone_active_set`) solves the QP on the working set of the last plan
    and accepts the answer only where the KKT conditions hold (rows within bounds, multipliers
    of the right sign, to 1e-10); otherwise it adds the worst violated row or drops the worst
    multiplier and solves again. Where it does not settle (dependent rows, an infeasible
    plan) and for the max-margin objective (a degenerate optimum), the persistent OSQP path.
    ``"osqp-persistent"`` (the centroid planner's default): one OSQP workspace per problem
    shape (number of passive contacts; for the centroid planner also the rank of the
    directions), set up once; each cycle
    only the changing values of ``A`` and ``l``/``u`` are pushed and the solver warm-starts from
    the previous solution (settings for a real-time loop: :class:`OSQPSettings`).
    ``"closed-form"`` (centroid only): one compiled call (:mod:`~handctl.forces.kernels`) for the
    geometry, the KKT solution and, when a bound is violated, an exact active set over the force
    bounds; the persistent OSQP path only when the bounds make the plan infeasible.
    ``"daqp-direct"``: dense DAQP on kept arrays with a warm active set.
    ``"proxqp-direct"``: dense ProxQP (proxsuite, optional) built once per problem size, its
    matrices updated each call, warm-started from the previous solution (``eps_abs`` 1e-9).
    Any name in ``qpsolvers.available_solvers``: the QP of ``build_*`` solved by
    :func:`solve` (``qpsolvers.solve_problem``), for validation and comparison.

Errors
    Bad input (shape, NaN/inf, a position beyond :data:`MAX_POSITION`, bad mask) ->
    :class:`ForcePlanInputError`; bad parameters (``f_min > f_max``, ``mu <= 0``, ...) ->
    :class:`ForcePlanParameterError`; a solver exception -> :class:`ForcePlanError` with its
    text. All are :class:`~handctl.errors.ForcePlanError`.

Layout (one concept a module; every public name is importable from ``handctl.forces``)
    ``plan``               :class:`ForcePlan`, :class:`QPProblem`, the statuses and solver names
    ``params``             :class:`CentroidParams`, :class:`FrictionConeParams`,
                           :class:`OSQPSettings`
    ``validation``         checks of the public inputs, :data:`MAX_POSITION`
    ``centroid_geometry``  directions toward the centroid, range basis, :func:`centroid_directions`
    ``centroid``           :class:`CentroidForcePlanner`, :func:`build_centroid_qp` and its
                           relaxation
    ``cone_geometry``      contact frames and grasp-matrix columns, pyramid rows,
                           :func:`pyramid_margins`, :func:`cone_angles`
    ``cone``               :class:`FrictionConePlanner`, :func:`build_friction_cone_qp` and its
                           relaxation
    ``cone_active_set``    the cone QP by a warm-started active set, compiled, KKT-verified
    ``osqp_workspace``     the persistent OSQP workspace (fixed sparsity, values pushed per cycle)
    ``daqp_backend``       dense DAQP workspaces with a warm active set
    ``proxqp_backend``     dense ProxQP workspaces, warm-started from the previous solution
    ``qpsolvers_backend``  any qpsolvers solver on a :class:`QPProblem`: :func:`solve`,
                           :func:`available_solvers`
"""

from __future__ import annotations

from handctl.errors import ForcePlanError
from handctl.forces.centroid import (
    CentroidForcePlanner,
    build_centroid_qp,
    build_centroid_relaxation_qp,
)
from handctl.forces.centroid_geometry import centroid_directions
from handctl.forces.cone import (
    FrictionConePlanner,
    build_friction_cone_qp,
    build_friction_cone_relaxation_qp,
)
from handctl.forces.cone_geometry import cone_angles, pyramid_margins
from handctl.forces.params import (
    CentroidParams,
    ForcePlanParameterError,
    FrictionConeParams,
    OSQPSettings,
)
from handctl.forces.plan import (
    ACTIVE_SET,
    CLOSED_FORM,
    DAQP_DIRECT,
    OBJECTIVES,
    PERSISTENT,
    PROXQP_DIRECT,
    STATUS_DEGENERATE,
    STATUS_INACCURATE,
    STATUS_OPTIMAL,
    STATUS_RELAXED,
    STATUS_RESIDUAL,
    STATUS_TOO_FEW,
    STATUSES,
    ForcePlan,
    QPProblem,
)
from handctl.forces.qpsolvers_backend import available_solvers, solve
from handctl.forces.validation import MAX_POSITION, ForcePlanInputError

__all__ = [
    "MAX_POSITION",
    "ForcePlanError",
    "ForcePlanInputError",
    "ForcePlanParameterError",
    "STATUSES",
    "STATUS_OPTIMAL",
    "STATUS_RESIDUAL",
    "STATUS_RELAXED",
    "STATUS_INACCURATE",
    "STATUS_TOO_FEW",
    "STATUS_DEGENERATE",
    "PERSISTENT",
    "ACTIVE_SET",
    "CLOSED_FORM",
    "DAQP_DIRECT",
    "PROXQP_DIRECT",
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
