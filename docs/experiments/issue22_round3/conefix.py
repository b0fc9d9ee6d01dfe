"""Experiment: in force_direction='normal', plan the magnitudes for the directions applied.

Each passive contact's force f_i (world, 3D) in its friction cone (mu_plan, 8 faces) with the
normal component in [f_min, f_max]; the plan minimises
    sum_i (n_i . f_i - f_nominal)^2 + w_t |f_i,t|^2 + rho |sum_i f_i + f_ext|^2
                                                    + rho |sum_i (p_i - c) x f_i|^2 / L^2
(c the tracked object frame's origin, where the load is taken to act; the balance is a stiff
penalty so that an unbalanceable load still has a plan). The controller applies n_i . f_i along
the estimated normal. Import before the demo runs (as g2c.py does).
"""

import os

import numpy as np
import qpsolvers

from handctl.controller import control as C

MU = float(os.environ.get("CONEFIX_MU", "0.5"))
W_T = float(os.environ.get("CONEFIX_WT", "0.1"))
RHO = float(os.environ.get("CONEFIX_RHO", "1000"))
L = 0.025  # moment scale [m]
K = 8


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


class _Plan:
    def __init__(self, plan, mags, status):
        self._p = plan
        self.magnitudes = mags
        self.status = status

    def __getattr__(self, k):
        return getattr(self._p, k)


class ConeNormalPlanner:
    def __init__(self, inner, ctrl):
        self.inner, self.ctrl = inner, ctrl
        self.calls = 0
        self.unbalanced = []

    def plan(self, points, f_ext, check=True):
        plan = self.inner.plan(points, f_ext, check=check)
        c = self.ctrl
        est = c.estimator
        P = np.asarray(points)
        rows = [
            int(np.argmin(np.nan_to_num(np.linalg.norm(est.p_world - p, axis=1), nan=np.inf)))
            for p in P
        ]
        nu = -est.n_world[rows]  # inward: the direction a finger pushes
        T = c.pose_filter.T
        if not np.all(np.isfinite(nu)) or T is None:
            return plan
        centre = T[:3, 3]
        p = c.params
        m = len(rows)
        # per contact a frame [t1, t2, n] (columns), variables in it: x_i = B_i^T f_i
        Bs = []
        for n in nu:
            a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
            t1 = np.cross(n, a)
            t1 /= np.linalg.norm(t1)
            Bs.append(np.column_stack([t1, np.cross(n, t1), n]))
        # wrench map of x: force rows and moment rows / L
        G = np.zeros((6, 3 * m))
        for i, B in enumerate(Bs):
            G[:3, 3 * i : 3 * i + 3] = B
            G[3:, 3 * i : 3 * i + 3] = _skew(P[i] - centre) @ B / L
        w = np.concatenate([np.asarray(f_ext, float), np.zeros(3)])
        H = RHO * G.T @ G
        q = RHO * G.T @ w
        for i in range(m):
            H[3 * i, 3 * i] += W_T
            H[3 * i + 1, 3 * i + 1] += W_T
            H[3 * i + 2, 3 * i + 2] += 1.0
            q[3 * i + 2] -= p.f_nominal
        # cones: cos(a) t1 + sin(a) t2 <= mu cos(pi/K) n, and the normal bounds
        rows_g, h = [], []
        ang = 2 * np.pi * np.arange(K) / K
        for i in range(m):
            for a in ang:
                r = np.zeros(3 * m)
                r[3 * i : 3 * i + 3] = [np.cos(a), np.sin(a), -MU * np.cos(np.pi / K)]
                rows_g.append(r)
                h.append(0.0)
        lb = np.full(3 * m, -np.inf)
        ub = np.full(3 * m, np.inf)
        lb[2::3] = p.f_min
        ub[2::3] = p.f_max
        x = qpsolvers.solve_qp(H, q, np.array(rows_g), np.array(h), lb=lb, ub=ub, solver="daqp")
        self.calls += 1
        if x is None:
            return plan
        self.unbalanced.append(float(np.linalg.norm(G[:3] @ x + w[:3])))
        return _Plan(plan, x[2::3].copy(), plan.status)

    def __getattr__(self, k):
        return getattr(self.inner, k)


_orig_init = C.LocalManipulationController.__init__


def _init(self, *a, **k):
    _orig_init(self, *a, **k)
    if self.params.force_direction == "normal":
        self.planner = ConeNormalPlanner(self.planner, self)
        self._handoff_planner = ConeNormalPlanner(self._handoff_planner, self)


C.LocalManipulationController.__init__ = _init
