"""The friction-cone force planner (the conventional planner the paper contrasts with)."""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp

from handctl.errors import ForcePlanError
from handctl.forces import cone_active_set, kernels
from handctl.forces.cone_geometry import (
    _cone_cost,
    _cone_inequalities,
    _ConeGeometry,
)
from handctl.forces.daqp_backend import _DAQPCone
from handctl.forces.osqp_workspace import (
    _INF,
    _OSQP_PRIMAL_INFEASIBLE,
    _OSQP_PRIMAL_INFEASIBLE_INACCURATE,
    _OSQP_SOLVED,
    _diag_csc,
    _OSQPWorkspace,
    _triu_csc,
)
from handctl.forces.params import ForcePlanParameterError, FrictionConeParams, OSQPSettings
from handctl.forces.plan import (
    ACTIVE_SET,
    DAQP_DIRECT,
    PERSISTENT,
    PROXQP_DIRECT,
    STATUS_INACCURATE,
    STATUS_OPTIMAL,
    STATUS_RELAXED,
    STATUS_TOO_FEW,
    ForcePlan,
    QPProblem,
    _all_passive,
    _new_plan,
    _zero_plan,
)
from handctl.forces.proxqp_backend import _ProxQPCone
from handctl.forces.qpsolvers_backend import _iterations, solve
from handctl.forces.validation import (
    ForcePlanInputError,
    _check_normals,
    _check_passive,
    _check_positions,
    _check_solver,
    _check_vector,
)

_NO_REF = np.zeros(3)  # placeholder reference when the centroid is the reference
_NO_AX = np.zeros(1)  # placeholder A data when the kernel is not to write it
_NO_POS = np.zeros(0, dtype=np.int64)
_STALLED = "stalled"  # internal: relaxed after a solve that stopped without a verdict
#: the active set's KKT test: rows within their bounds and multipliers of the right sign to
#: this [N] (forces ~1 N; OSQP's polished answers are exact to ~1e-12, the peers' to ~1e-9)
_ACTIVE_SET_TOL = 1e-10


def _geometry_only(p, n, ref, use_ref, w_ext, B, V) -> None:
    """The cone kernel filling only B and V (no workspace data)."""
    kernels.cone_geometry(p, n, ref, use_ref, w_ext, _NO_AX, _NO_POS, _NO_AX, _NO_AX, B, V)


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
    m = p.shape[0]
    B, V = np.empty((m, 3, 3)), np.empty((m, 3, 6))
    _geometry_only(p, n, p_ref, True, w, B, V)
    return _ConeGeometry(V.reshape(-1), B, w)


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
        the G_loc entries in its data (18 m, in the order of the ``V`` of
        :func:`~handctl.forces.kernels.cone_geometry`), and the bounds."""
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
# friction-cone planner


class FrictionConePlanner:
    """Conventional force planner: 3D forces in linearised friction cones, full wrench balance.

    Args:
        params: :class:`FrictionConeParams` (defaults: mu 0.5, 8 faces, normal force in
            [0.1, 5] N, objective ``"min-norm"``).
        solver: ``"active-set"`` (default: the compiled active set of
            :mod:`~handctl.forces.cone_active_set`, warm-started with the last plan's active
            rows and accepted only where the KKT conditions hold; the persistent OSQP workspace
            where it does not settle, for infeasible plans and for the max-margin objective),
            ``"osqp-persistent"`` (the OSQP workspace alone), ``"daqp-direct"`` (dense DAQP,
            warm active set), ``"proxqp-direct"`` (dense ProxQP, warm-started; needs
            proxsuite) or a qpsolvers solver name.
        osqp_settings: settings of the persistent workspaces.

    One OSQP workspace (and one working set) per number of passive contacts, built on first
    use and reused.
    """

    def __init__(
        self,
        params: FrictionConeParams | None = None,
        solver: str = ACTIVE_SET,
        osqp_settings: OSQPSettings | None = None,
    ) -> None:
        self.params = FrictionConeParams() if params is None else params
        if not isinstance(self.params, FrictionConeParams):
            raise ForcePlanParameterError(
                f"params must be a FrictionConeParams; got {type(self.params).__name__}"
            )
        self.solver = _check_solver(solver, (ACTIVE_SET, DAQP_DIRECT, PROXQP_DIRECT))
        self.osqp_settings = OSQPSettings() if osqp_settings is None else osqp_settings
        kernels.warm_up()  # compile or load the kernels now, not in a control cycle
        if self.solver == ACTIVE_SET:
            cone_active_set.warm_up()
        C = self.params.face_coefficients
        self._face_t = np.ascontiguousarray(C[:, :2].T)  # (2, k)
        self._mu_c = -float(C[0, 2])
        self.reset()

    def reset(self) -> None:
        """Drop the workspaces (they are rebuilt on the next call)."""
        self._ws = _ConeWorkspaces(self.params, self.osqp_settings)
        self._daqp: dict[int, _DAQPCone] = {}
        self._proxqp: dict[int, _ProxQPCone] = {}
        self._active: dict[int, tuple] = {}
        self.active_set_fallbacks = 0  # plans the active set left to OSQP (for benchmarks)
        self._geometry: dict[int, tuple[np.ndarray, np.ndarray]] = {}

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
        B, V = self._buffers(m)
        if p_world_ref is None:
            ref, use_ref = _NO_REF, False
        else:
            ref, use_ref = p_world_ref, True
        if self.solver == PERSISTENT:
            entry = self._ws._main.get(m)
            if entry is None:  # first use of this contact count: build the workspace
                kernels.cone_geometry(
                    p, n, ref, use_ref, w_ext, _NO_AX, _NO_POS, _NO_AX, _NO_AX, B, V
                )
                entry = self._ws.main(m, V.reshape(-1), -w_ext)
            else:
                ws, Ax, g_pos, l, u = entry  # noqa: E741
                kernels.cone_geometry(p, n, ref, use_ref, w_ext, Ax, g_pos, l, u, B, V)
            x, status, t, iters = self._solve_persistent(entry, V, B, w_ext)
        else:
            _geometry_only(p, n, ref, use_ref, w_ext, B, V)
            vals = V.reshape(-1)
            if self.solver == ACTIVE_SET:
                x, status, t, iters = self._solve_active_set(m, V, B, w_ext)
            elif self.solver == DAQP_DIRECT:
                x, status, t, iters = self._solve_daqp(m, vals, B, w_ext)
            elif self.solver == PROXQP_DIRECT:
                x, status, t, iters = self._solve_proxqp(m, vals, B, w_ext)
            else:
                geo = _ConeGeometry(vals, B, w_ext)
                x, status, t, iters = self._solve_qpsolvers(geo, self.solver)
        return self._result(nc, passive, V, B, w_ext, x, status, t, iters)

    def _buffers(self, m: int):
        """Per-cycle geometry arrays of m passive contacts, reused (no plan keeps them)."""
        buf = self._geometry.get(m)
        if buf is None:
            buf = self._geometry[m] = (np.empty((m, 3, 3)), np.empty((m, 3, 6)))
        return buf

    def _solve_persistent(self, entry, V: np.ndarray, B: np.ndarray, w_ext: np.ndarray):
        """Push the new values (A's grasp-matrix entries, the equality's bounds) into the kept
        workspace (same sparsity) and solve warm."""
        ws, Ax, _, l, u = entry  # noqa: E741
        t0 = time.perf_counter()
        x, status_val, iters = ws.update_solve(l, u, Ax)
        t = time.perf_counter() - t0
        if status_val == _OSQP_SOLVED:
            return x, STATUS_OPTIMAL, t, iters
        # infeasible, or stopped without a verdict (a borderline-infeasible problem can stall
        # ADMM): the relaxation is always feasible; after a stall its balance decides the status
        geo = _ConeGeometry(V.reshape(-1), B, w_ext)
        x, t1, it1 = self._relax_persistent(geo, ws, l, u)
        infeasible = status_val in (_OSQP_PRIMAL_INFEASIBLE, _OSQP_PRIMAL_INFEASIBLE_INACCURATE)
        return x, (STATUS_RELAXED if infeasible else _STALLED), t + t1, iters + it1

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

    def _solve_daqp(self, m: int, vals: np.ndarray, frames: np.ndarray, w_ext: np.ndarray):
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
            x, status, t1, _ = self._solve_persistent_values(m, vals, frames, w_ext)
        return x, status, t + t1, iters

    def _solve_persistent_values(self, m: int, vals, frames, w_ext):
        """The persistent OSQP path on geometry values computed elsewhere (a direct path's
        fallback): push them into the workspace of m contacts and solve (relaxing if needed)."""
        entry = self._ws.main(m, vals, -w_ext)
        ws, Ax, g_pos, l, u = entry  # noqa: E741
        Ax[g_pos] = vals
        np.negative(w_ext, out=l[:6])
        u[:6] = l[:6]
        return self._solve_persistent(entry, vals.reshape(m, 3, 6), frames, w_ext)

    def _active_data(self, m: int) -> tuple:
        """The constant data of the active set for m contacts (cost, inequality rows and bounds,
        a solution buffer) and its working set, kept between calls."""
        entry = self._active.get(m)
        if entry is None:
            margin = self.params.objective == "max-margin"
            h, q = _cone_cost(m, self.params)
            R, lo, hi = _cone_inequalities(m, self.params, margin)
            if margin:  # t >= 0: the margin may not go negative, the cones must hold
                R = np.concatenate((R, np.eye(1, R.shape[1], R.shape[1] - 1)))
                lo, hi = np.append(lo, 0.0), np.append(hi, np.inf)
            R = np.ascontiguousarray(R, dtype=np.float64)
            lo = np.where(lo <= -_INF, -np.inf, lo).astype(np.float64)
            hi = np.where(hi >= _INF, np.inf, hi).astype(np.float64)
            state = np.zeros(R.shape[0], dtype=np.int8)
            rounds = 2 * R.shape[1] + 8
            entry = (np.asarray(h, dtype=np.float64), np.asarray(q, dtype=np.float64), R, lo,
                     hi, state, rounds)  # fmt: skip
            self._active[m] = entry
        return entry

    def _solve_active_set(self, m: int, V: np.ndarray, frames: np.ndarray, w_ext: np.ndarray):
        if self.params.objective == "max-margin":
            # its optimum is degenerate (the margin evens out over more faces than there are
            # free variables): the working rows are dependent, OSQP solves it
            return self._solve_persistent_values(m, V.reshape(-1), frames, w_ext)
        h, q, R, lo, hi, state, rounds = self._active_data(m)
        x = np.empty(h.shape[0])
        t0 = time.perf_counter()
        code, iters = cone_active_set.cone_active_set(
            V, h, q, w_ext, R, lo, hi, state, x, rounds, _ACTIVE_SET_TOL
        )
        t = time.perf_counter() - t0
        if code == cone_active_set.CODE_OPTIMAL:
            return x, STATUS_OPTIMAL, t, iters
        # not settled, dependent rows (2 contacts, a degenerate optimum) or infeasible: the
        # persistent OSQP path (it relaxes an infeasible plan); its active set seeds the next
        self.active_set_fallbacks += 1
        vals = V.reshape(-1)
        x, status, t1, it1 = self._solve_persistent_values(m, vals, frames, w_ext)
        if status == STATUS_OPTIMAL:
            r = R @ x
            slack = 1e-7 * (1.0 + np.abs(r))
            state[:] = np.where(r >= hi - slack, 1, np.where(r <= lo + slack, -1, 0))
        else:
            state[:] = 0
        return x, status, t + t1, iters + it1

    def _solve_proxqp(self, m: int, vals: np.ndarray, frames: np.ndarray, w_ext: np.ndarray):
        ws = self._proxqp.get(m)
        if ws is None:
            ws = self._proxqp[m] = _ProxQPCone(m, self.params)
        t0 = time.perf_counter()
        x, solved, iters = ws.solve(vals, w_ext)
        t = time.perf_counter() - t0
        if solved:
            return x, STATUS_OPTIMAL, t, iters
        # infeasible (or stopped): the persistent OSQP path relaxes it (always feasible)
        x, status, t1, _ = self._solve_persistent_values(m, vals, frames, w_ext)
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

    def _result(self, nc, passive, V, B, w_ext, x, status, t, iters) -> ForcePlan:
        m = B.shape[0]
        lam = x[: 3 * m]
        f = np.empty((m, 3))
        fn = np.empty(m)
        w0, w1, w2, w3, w4, w5 = kernels.cone_result(lam, B, V, w_ext, f, fn)
        f_res = math.hypot(w0, w1, w2)
        t_res = math.hypot(w3, w4, w5)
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
        if status == _STALLED:  # relaxed after a stalled solve: balanced means it was feasible
            status = STATUS_OPTIMAL if f_res <= tol and t_res <= tol else STATUS_RELAXED
        elif status == STATUS_OPTIMAL and (f_res > tol or t_res > tol):
            status = STATUS_INACCURATE
        return _new_plan(
            magnitudes,
            status,
            f_res,
            t_res,
            t,
            iters,
            self.solver,
            mask,
            "friction-cone",
            forces,
            None,
            (lam.reshape(m, 3), self._face_t, self._mu_c),
        )
