"""The centroid force planner of the paper (III-B): its QPs, workspaces and solver paths."""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp

from handctl.errors import ForcePlanError
from handctl.forces import kernels
from handctl.forces.centroid_geometry import _centroid_geometry, _CentroidGeometry, _dot
from handctl.forces.daqp_backend import _DAQPCentroid
from handctl.forces.osqp_workspace import (
    _OSQP_PRIMAL_INFEASIBLE,
    _OSQP_PRIMAL_INFEASIBLE_INACCURATE,
    _OSQP_SOLVED,
    _diag_csc,
    _OSQPWorkspace,
    _triu_csc,
)
from handctl.forces.params import CentroidParams, ForcePlanParameterError, OSQPSettings
from handctl.forces.plan import (
    _ALL_PASSIVE,
    CLOSED_FORM,
    DAQP_DIRECT,
    PERSISTENT,
    PROXQP_DIRECT,
    STATUS_DEGENERATE,
    STATUS_INACCURATE,
    STATUS_OPTIMAL,
    STATUS_RELAXED,
    STATUS_RESIDUAL,
    STATUS_TOO_FEW,
    ForcePlan,
    QPProblem,
    _all_passive,
    _new_plan,
    _zero_plan,
)
from handctl.forces.proxqp_backend import _ProxQPCentroid
from handctl.forces.qpsolvers_backend import _iterations, solve
from handctl.forces.validation import (
    ForcePlanInputError,
    _check_passive,
    _check_positions,
    _check_solver,
    _check_vector,
)

_NO_DATA = np.zeros(0)  # no workspace data for the kernel to fill


class _CentroidWorkspaces:
    """The persistent OSQP workspaces of a centroid planner, one set per (rank, m)."""

    def __init__(self, params: CentroidParams, settings: OSQPSettings) -> None:
        self.params = params
        self.settings = settings
        self._main: dict[tuple[int, int], tuple] = {}
        self._relax: dict[int, tuple] = {}

    def main(self, r: int, m: int, Dr, rhs):
        """Stage-A workspace: x = f (m,), rows [Dr (r, m); I_m]; ``Dr``, ``rhs`` (r,) are this
        cycle's values (used when the workspace is built).

        Returns (ws, Ax, Ax_Dr: view (r, m) of the Dr entries in Ax, l, u)."""
        entry = self._main.get((r, m))
        if entry is None:
            par = self.params
            data = np.ones((m, r + 1))
            data[:, :r] = np.asarray(Dr, dtype=np.float64).reshape(r, m).T
            indices = np.empty((m, r + 1), dtype=np.int64)
            indices[:, :r] = np.arange(r)
            indices[:, r] = r + np.arange(m)
            A = sp.csc_matrix(
                (data.ravel(), indices.ravel(), np.arange(m + 1) * (r + 1)), shape=(r + m, m)
            )
            l = np.concatenate((rhs, np.full(m, par.f_min)))  # noqa: E741
            u = np.concatenate((rhs, np.full(m, par.f_max)))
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
    geo = _centroid_geometry(p, tuple((-f).tolist()), params.rank_tol, params.min_distance)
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


class CentroidForcePlanner:
    """The paper's force planner (III-B): magnitudes along directions toward the contact centroid.

    Args:
        params: :class:`CentroidParams` (defaults: f_min 0.1 N, f_nominal 1 N, f_max 5 N).
        solver: ``"osqp-persistent"`` (default), ``"closed-form"`` (compiled KKT solution with
            an exact active set over the bounds, the persistent OSQP path only when the bounds
            make the plan infeasible), ``"daqp-direct"`` (dense DAQP, warm active set),
            ``"proxqp-direct"`` (dense ProxQP, warm-started; needs proxsuite) or a qpsolvers
            name.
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
        self.solver = _check_solver(solver, (CLOSED_FORM, DAQP_DIRECT, PROXQP_DIRECT))
        self.osqp_settings = OSQPSettings() if osqp_settings is None else osqp_settings
        kernels.warm_up()  # compile or load the kernels now, not in a control cycle
        self.reset()

    def reset(self) -> None:
        """Drop the workspaces (they are rebuilt on the next call)."""
        self._ws = _CentroidWorkspaces(self.params, self.osqp_settings)
        self._daqp: dict[tuple[int, int], _DAQPCentroid] = {}
        self._proxqp: dict[tuple[int, int], _ProxQPCentroid] = {}
        self._slots: dict[int, list] = {}  # per contact count: the compiled path's state
        self._closed_form = self.solver == CLOSED_FORM
        par = self.params
        self._par = np.array([par.rank_tol, par.min_distance, par.f_min, par.f_max, par.f_nominal])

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
        m = p.shape[0]
        slot = self._slots.get(m) if self._closed_form else None
        if slot is not None:
            # the controller's hot path, inlined (each Python call costs ~1 us with the caches
            # a simulator step leaves): the compiled closed form with the exact active set
            d = np.empty((m, 3))
            f = np.empty(m)
            t0 = time.perf_counter()
            code, _, unreachable, rx, ry, rz, rounds = kernels.centroid_closed_form(
                p, f_ext, self._par, d, f, slot[0], slot[1]
            )
            if code <= kernels.CODE_BOUNDED and passive is None:
                t = time.perf_counter() - t0
                tol = self.params.residual_tol
                resid = math.hypot(rx, ry, rz)
                status = STATUS_OPTIMAL if unreachable <= tol else STATUS_RESIDUAL
                if resid > tol and status == STATUS_OPTIMAL:
                    status = STATUS_INACCURATE
                iters = 0 if code == kernels.CODE_FREE else rounds
                mask = _ALL_PASSIVE.get(nc)
                if mask is None:
                    mask = _all_passive(nc)
                return _new_plan(
                    f, status, resid, 0.0, t, iters, CLOSED_FORM, mask, "centroid", None, d, None
                )
        if m < 2:
            fx, fy, fz = f_ext.tolist()
            resid = math.hypot(fx, fy, fz)
            return _zero_plan(nc, STATUS_TOO_FEW, resid, self.solver, passive, "centroid")
        if self.solver in (PERSISTENT, CLOSED_FORM):
            plan = self._plan_compiled(nc, passive, p, f_ext)
            if plan is not None:
                return plan
        fx, fy, fz = f_ext.tolist()
        par = self.params
        geo = _centroid_geometry(p, (-fx, -fy, -fz), par.rank_tol, par.min_distance)
        if geo is None:
            resid = math.hypot(fx, fy, fz)
            return _zero_plan(nc, STATUS_DEGENERATE, resid, self.solver, passive, "centroid")
        if self.solver == PERSISTENT:
            f, status, t, iters, used = self._solve_persistent(geo)
        elif self.solver == CLOSED_FORM:
            f, status, t, iters, used = self._solve_closed_form(geo)
        elif self.solver == DAQP_DIRECT:
            f, status, t, iters, used = self._solve_daqp(geo)
        elif self.solver == PROXQP_DIRECT:
            f, status, t, iters, used = self._solve_proxqp(geo)
        else:
            f, status, t, iters, used = self._solve_qpsolvers(geo, self.solver)
        return self._result(nc, passive, geo, f, status, t, iters, used)

    def _plan_compiled(self, nc: int, passive, p: np.ndarray, f_ext: np.ndarray):
        """The hot path of ``"closed-form"`` and ``"osqp-persistent"``: geometry (and for the
        closed form the exact bounded solution) in one compiled call; OSQP on the kept
        workspace when the closed form does not apply. None: the kernel's fast rank test
        failed (near-collinear or near-coplanar contacts), the Python path takes over."""
        m = p.shape[0]
        slot = self._slots.get(m)
        if slot is None:  # scratch Dr (3, m), rhs (3,); the last workspace of m contacts
            slot = self._slots[m] = [np.empty((3, m)), np.empty(3), -1, None]
        Dr, rhs, r_ws, entry = slot
        d = np.empty((m, 3))
        if self.solver == CLOSED_FORM:
            f = np.empty(m)
            t0 = time.perf_counter()
            code, r, unreachable, rx, ry, rz, rounds = kernels.centroid_closed_form(
                p, f_ext, self._par, d, f, Dr, rhs
            )
            if code <= kernels.CODE_BOUNDED:  # solved exactly (free or with bounds)
                t = time.perf_counter() - t0
                par = self.params
                status = STATUS_OPTIMAL if unreachable <= par.residual_tol else STATUS_RESIDUAL
                resid = math.hypot(rx, ry, rz)
                iters = 0 if code == kernels.CODE_FREE else rounds
                return self._plan(nc, passive, d, f, status, resid, t, iters, CLOSED_FORM)
            # the active set gave up (infeasible bounds), or a degenerate geometry: below
        if entry is None:
            Ax = l = u = _NO_DATA  # noqa: E741
        else:
            ws, Ax, _, l, u = entry  # noqa: E741
        code, r, unreachable, _, _, _, _ = kernels.centroid_osqp_data(
            p, f_ext, self._par, d, Dr, rhs, Ax, l, u, r_ws
        )
        par = self.params
        status = STATUS_OPTIMAL if unreachable <= par.residual_tol else STATUS_RESIDUAL
        if code == kernels.CODE_DEGENERATE:
            fx, fy, fz = f_ext.tolist()
            resid = math.hypot(fx, fy, fz)
            return _zero_plan(nc, STATUS_DEGENERATE, resid, self.solver, passive, "centroid")
        if code == kernels.CODE_SLOW_RANK:
            return None
        # OSQP on the kept workspace of this (rank, contact count): only values change
        if r != r_ws:  # the kernel did not fill this workspace's data: another rank
            entry = self._ws.main(r, m, Dr[:r], rhs[:r])
            ws, Ax, Ax_Dr, l, u = entry  # noqa: E741
            Ax_Dr[...] = Dr[:r]
            l[:r] = rhs[:r]
            u[:r] = rhs[:r]
            slot[2], slot[3] = r, entry
        t0 = time.perf_counter()
        x, status_val, iters = ws.update_solve(l, u, Ax)
        t = time.perf_counter() - t0
        if status_val != _OSQP_SOLVED:
            # rare: infeasible, or stopped without a verdict (a borderline-infeasible problem
            # can stall ADMM): the relaxation, on the Python-float geometry, is always feasible
            fx, fy, fz = f_ext.tolist()
            geo = _centroid_geometry(p, (-fx, -fy, -fz), par.rank_tol, par.min_distance)
            x, t1, it1 = self._relax_persistent(geo, ws, l, u)
            status = self._relaxed_status(geo, x, status_val)
            return self._result(nc, passive, geo, x, status, t + t1, iters + it1, PERSISTENT)
        rx, ry, rz = kernels.centroid_residual(x, d, f_ext)
        return self._plan(nc, passive, d, x, status, math.hypot(rx, ry, rz), t, iters, PERSISTENT)

    def _plan(self, nc, passive, d, f, status, resid, t, iters, used) -> ForcePlan:
        """The ForcePlan of magnitudes ``f`` (m,) along ``d`` (m, 3) (arrays the plan keeps)."""
        if passive is None:
            magnitudes, directions = f, d
            mask = _all_passive(nc)
        else:
            magnitudes = np.zeros(nc)
            magnitudes[passive] = f
            directions = np.zeros((nc, 3))
            directions[passive] = d
            mask = passive.copy()
        if status == STATUS_OPTIMAL and resid > self.params.residual_tol:
            status = STATUS_INACCURATE
        return _new_plan(
            magnitudes, status, resid, 0.0, t, iters, used, mask, "centroid", None, directions, None
        )

    # -- solver paths: each returns (f (list or array, m), status, time, iterations, solver) --

    def _status_ok(self, geo: _CentroidGeometry) -> str:
        return STATUS_OPTIMAL if geo.unreachable <= self.params.residual_tol else STATUS_RESIDUAL

    def _solve_persistent(self, geo: _CentroidGeometry):
        ws, Ax, Ax_Dr, l, u = self._ws.main(geo.r, geo.m, geo.Dr, geo.rhs)  # noqa: E741
        Ax_Dr[...] = geo.Dr
        r = geo.r
        l[:r] = geo.rhs
        u[:r] = geo.rhs
        t0 = time.perf_counter()
        # (pushing l and u even when unchanged, rank 3: skipping it changes OSQP's iterates in
        # the last bits, measured; the push is ~2 us)
        x, status_val, iters = ws.update_solve(l, u, Ax)
        t = time.perf_counter() - t0
        if status_val == _OSQP_SOLVED:
            return x, self._status_ok(geo), t, iters, PERSISTENT
        x, t1, it1 = self._relax_persistent(geo, ws, l, u)  # infeasible, or stopped
        return x, self._relaxed_status(geo, x, status_val), t + t1, iters + it1, PERSISTENT

    def _relaxed_status(self, geo: _CentroidGeometry, f, status_val: int) -> str:
        """Status of a relaxed plan: ``"infeasible-relaxed"`` when OSQP proved the bounds
        infeasible; after a solve that stopped without a verdict, the plan's own balance decides
        (the relaxation's optimum balances whenever the QP is feasible)."""
        if status_val in (_OSQP_PRIMAL_INFEASIBLE, _OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            return STATUS_RELAXED
        f = f.tolist() if isinstance(f, np.ndarray) else f
        gap = max(abs(_dot(row, f) - v) for row, v in zip(geo.Dr, geo.rhs, strict=True))
        return self._status_ok(geo) if gap <= self.params.residual_tol else STATUS_RELAXED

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
        """The compiled closed form with its exact active set (the hot path's, on the geometry
        the numpy rank test found); OSQP where the bounds make the plan infeasible."""
        par = self.params
        m, r = geo.m, geo.r
        identity = geo.Q is None
        Q, Dr, rhs = np.eye(3), np.zeros((3, m)), np.zeros(3)
        if not identity:
            Q[:r] = geo.Q
        Dr[:r], rhs[:r] = geo.Dr, geo.rhs
        f = np.empty(m)
        t0 = time.perf_counter()
        code, rounds = kernels.active_set(
            m, r, identity, Q, np.array(geo.d), Dr, rhs, par.f_min, par.f_max, par.f_nominal, f
        )
        t = time.perf_counter() - t0
        if code <= kernels.CODE_BOUNDED:
            iters = 0 if code == kernels.CODE_FREE else rounds
            return f, self._status_ok(geo), t, iters, CLOSED_FORM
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

    def _solve_proxqp(self, geo: _CentroidGeometry):
        key = (geo.r, geo.m)
        ws = self._proxqp.get(key)
        if ws is None:
            ws = self._proxqp[key] = _ProxQPCentroid(geo.r, geo.m, self.params)
        t0 = time.perf_counter()
        x, solved, iters = ws.solve(geo)
        t = time.perf_counter() - t0
        if solved:
            return x, self._status_ok(geo), t, iters, PROXQP_DIRECT
        # infeasible (or stopped): the persistent OSQP path relaxes it (always feasible)
        f, status, t1, it1, used = self._solve_persistent(geo)
        return f, status, t + t1, iters + it1, used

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
