"""Direct DAQP workspaces: dense arrays kept between calls, warm-started active set."""

from __future__ import annotations

import numpy as np

from handctl.errors import ForcePlanError
from handctl.forces.centroid_geometry import _CentroidGeometry
from handctl.forces.cone_geometry import _cone_cost, _cone_inequalities
from handctl.forces.osqp_workspace import _INF
from handctl.forces.params import CentroidParams, FrictionConeParams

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
