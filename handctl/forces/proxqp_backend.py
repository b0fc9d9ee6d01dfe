"""Direct ProxQP workspaces (proxsuite's dense ``proxqp.dense.QP``): one QP per problem size,
built once, its changing matrices pushed with ``update`` each call and solved warm from the
previous solution (primal and dual).

proxsuite is an optional dependency (the ``handctl[bench]`` and ``handctl[test]`` extras): the
controller never needs it; without it, ``solver="proxqp-direct"`` is refused by the planners'
solver check (:class:`~handctl.forces.ForcePlanInputError`, naming the extra).

The QPs are those of the DAQP and OSQP paths (same rows, same bounds): ProxQP takes equalities
``A x = b`` and two-sided inequalities ``l <= C x <= u`` separately. Its tolerance is absolute
(``eps_abs`` on the primal and dual residuals, ``eps_rel = 0``): :data:`EPS_ABS`.
"""

from __future__ import annotations

import numpy as np

from handctl.errors import ForcePlanError
from handctl.forces.centroid_geometry import _CentroidGeometry
from handctl.forces.cone_geometry import _cone_cost, _cone_inequalities
from handctl.forces.params import CentroidParams, FrictionConeParams

#: ProxQP's absolute tolerance on the primal and dual residuals (its ``eps_abs``): the forces
#: [N] and the multipliers of these well-scaled QPs; the planned forces then agree with an
#: exact solver's (quadprog) to ~1e-9 N
EPS_ABS = 1e-9
#: ProxQP's outer and inner iteration limits a call (warm solves of the replayed loop take 2-9
#: iterations, p50 to p95; its defaults are 10000 and 1500)
MAX_ITER = 1000
MAX_ITER_IN = 100
#: ProxQP's bound for an absent side of an inequality (its own is 1e20; our _INF of 1e30 would
#: do, a smaller one keeps the preconditioner's and the proximal steps' arithmetic tame)
_PROX_INF = 1e20


def _new_qp(n: int, n_eq: int, n_in: int):
    try:
        from proxsuite import proxqp
    except ImportError as exc:
        raise ForcePlanError(
            "solver 'proxqp-direct' needs proxsuite (pip install 'handctl[bench]')"
        ) from exc
    qp = proxqp.dense.QP(n, n_eq, n_in)
    s = qp.settings
    s.eps_abs = EPS_ABS
    s.eps_rel = 0.0
    s.verbose = False
    # bounded work a call: an infeasible or degenerate problem (coincident contacts) stops
    # here and the OSQP path relaxes it; ProxQP's defaults (10000 outer iterations of up to
    # 1500 inner ones) let such a call run for minutes (tests/test_properties.py found one)
    s.max_iter = MAX_ITER
    s.max_iter_in = MAX_ITER_IN
    # warm start: the previous call's x, y and z (the problem moves little from cycle to cycle)
    s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    return qp, int(proxqp.QPSolverOutput.PROXQP_SOLVED.value)


class _ProxQPBase:
    """One dense ProxQP problem of fixed size: ``init`` on the first call, then ``update``."""

    def __init__(self, H, g, A, b, C, l, u) -> None:  # noqa: E741
        self.qp, self._solved = _new_qp(H.shape[0], A.shape[0], C.shape[0])
        self.H, self.g, self.A, self.b, self.C, self.l, self.u = H, g, A, b, C, l, u
        self._ready = False

    def _solve(self):
        """(x, solved, iterations) of the problem in the kept arrays."""
        qp = self.qp
        try:
            if self._ready:
                qp.update(A=self.A, b=self.b)
            else:
                qp.init(self.H, self.g, self.A, self.b, self.C, self.l, self.u)
                self._ready = True
            qp.solve()
            res = qp.results
            info = res.info
            return res.x.copy(), int(info.status.value) == self._solved, int(info.iter)
        except Exception as exc:  # noqa: BLE001 - proxsuite's errors are re-raised as ours
            raise ForcePlanError(f"ProxQP failed: {exc!r}") from exc


class _ProxQPCentroid(_ProxQPBase):
    """Dense ProxQP data of the centroid QP: ``min 1/2 |f|^2 - f_nominal sum f`` s.t.
    ``Dr f = rhs`` (r rows) and ``f_min <= f <= f_max`` (as m inequality rows ``I f``)."""

    def __init__(self, r: int, m: int, params: CentroidParams) -> None:
        super().__init__(
            np.eye(m),
            np.full(m, -params.f_nominal),
            np.zeros((r, m)),
            np.zeros(r),
            np.eye(m),
            np.full(m, params.f_min),
            np.full(m, params.f_max),
        )

    def solve(self, geo: _CentroidGeometry):
        self.A[...] = geo.Dr
        self.b[...] = geo.rhs
        return self._solve()


class _ProxQPCone(_ProxQPBase):
    """Dense ProxQP data of the friction-cone QP: ``G_loc x = -w_ext`` (6 rows), inequality
    rows [normal bounds (m); faces (k m) (; t >= 0)], the cost of :func:`_cone_cost`."""

    def __init__(self, m: int, params: FrictionConeParams) -> None:
        margin = params.objective == "max-margin"
        diag, q = _cone_cost(m, params)
        rows, lo, hi = _cone_inequalities(m, params, margin)
        n = rows.shape[1]
        C, lo, hi = rows, np.maximum(lo, -_PROX_INF), np.minimum(hi, _PROX_INF)
        if margin:
            C = np.concatenate((C, np.eye(1, n, n - 1)))
            lo = np.concatenate((lo, [0.0]))
            hi = np.concatenate((hi, [_PROX_INF]))
        self.m = m
        super().__init__(np.diag(diag), q, np.zeros((6, n)), np.zeros(6), C, lo, hi)
        self._G = self.A[:, : 3 * m]

    def solve(self, vals: np.ndarray, w_ext: np.ndarray):
        self._G[...] = vals.reshape(3 * self.m, 6).T
        np.negative(w_ext, out=self.b)
        return self._solve()
