"""Experiment: in force_direction='normal', re-solve the magnitudes along the estimated normals."""

import numpy as np
from scipy.optimize import lsq_linear

from handctl.controller import control as C


class _Plan:
    def __init__(self, plan, mags):
        self._p = plan
        self.magnitudes = mags

    def __getattr__(self, k):
        return getattr(self._p, k)


class NormalPlanner:
    def __init__(self, inner, ctrl, lam=0.05):
        self.inner, self.ctrl, self.lam = inner, ctrl, lam

    def plan(self, points, f_ext, check=True):
        plan = self.inner.plan(points, f_ext, check=check)
        est = self.ctrl.estimator
        P = np.asarray(points)
        rows = [
            int(np.argmin(np.nan_to_num(np.linalg.norm(est.p_world - p, axis=1), nan=np.inf)))
            for p in P
        ]
        nu = -est.n_world[rows]
        if not np.all(np.isfinite(nu)):
            return plan
        p = self.ctrl.params
        m = len(rows)
        A = np.vstack([nu.T, np.sqrt(self.lam) * np.eye(m)])
        b = np.concatenate([-np.asarray(f_ext, float), np.sqrt(self.lam) * plan.magnitudes])
        r = lsq_linear(A, b, bounds=(p.f_min, p.f_max))
        return _Plan(plan, r.x)

    def __getattr__(self, k):
        return getattr(self.inner, k)


_orig_init = C.LocalManipulationController.__init__


def _init(self, *a, **k):
    _orig_init(self, *a, **k)
    if self.params.force_direction == "normal":
        self.planner = NormalPlanner(self.planner, self)
        self._handoff_planner = NormalPlanner(self._handoff_planner, self)


C.LocalManipulationController.__init__ = _init
