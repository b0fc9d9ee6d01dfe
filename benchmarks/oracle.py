"""The exploration's oracle: the objective over the exploring finger's reachable patch of the
*true* surface, and φ*, the maximum of the basin the finger starts in (issue 14).

This module judges the explorer; it belongs to the experiments and is never imported by the
controller (``handctl/``). It reads the simulator's truth: the object's shape and true pose.

What the oracle's φ is, exactly (so that it is the function the explorer climbs, evaluated at
the truth):

- A candidate contact ``c`` is a point of the true surface (the object's analytic surface,
  :func:`handctl.sim.objects.surface_query`, placed at the true object pose at the start of the
  exploration), in a patch of geodesic-like radius ``OracleParams.radius`` about the true start
  contact (points ``c0 + u e1 + v e2`` of the start's tangent plane projected onto the surface).
- The exploring finger's joints at ``c`` come from its inverse kinematics: the pad sphere's
  centre at ``c + r n(c)`` (r the pad radius, n the outward normal: the pad touches the surface
  at c), within the joint limits, and among the solutions (the ring finger has 4 joints for 3
  constraints) the one nearest the controller's rest posture ``q_rest`` (the grasp's q), which
  is where the controller's null-space posture pull takes the finger. The contact must lie on the
  pad: on the fingertip's end hemisphere (not on the distal link's cylinder) and on its pad half
  (not the nail's).
- All other joints are those measured at the start of the exploration; the other fingers'
  contacts are their true contact points there (where they hold).
- φ(c) is then ``objective.value(state)`` of the very objective the explorer climbs (e.g.
  :class:`handctl.planning.exploration.ManipulabilityObjective`, eq. 3 at the contact point), on an
  :class:`~handctl.planning.exploration.ExplorationState` built from those true quantities.

φ0 is φ at the true start contact, φ_end at the true final contact (expressed in the object
frame, so that a small drift of the held object does not move the patch), and φ* the maximum
reached from the start by steepest ascent on a coarse grid of the patch (8 neighbours), refined
by a finer local grid and a Nelder-Mead search in the patch's (u, v) coordinates. A maximum on
the patch's edge (joint limit, pad edge, patch radius) counts as the basin's maximum: it is the
best the finger can reach by sliding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handctl.model.hand import HandModel
from handctl.planning.exploration import ExplorationState

#: The pad of the finger: the contact's direction from the pad centre, in the tip frame, has
#: ``z >= PAD_MIN_AXIAL`` (the end hemisphere of the distal capsule, whose axis is the tip
#: frame's z, and 6 deg past its seam with the cylinder: the initial grasp puts the ring finger's
#: contact on that seam, z within +-0.03 over seeds 0-19, where the pad sphere's model and the
#: capsule agree to first order) and ``pad_normal . d >= PAD_MIN_PAD`` (the pad's half of it).
PAD_MIN_AXIAL = -0.1
PAD_MIN_PAD = 0.0


@dataclass(frozen=True)
class OracleParams:
    """Resolution of the oracle's search.

    radius: patch radius about the start contact, in its tangent plane [m].
    step: coarse grid step of the steepest ascent [m].
    fine_step: step of the local grid about the coarse maximum [m].
    ik_tol: pad-centre error below which the IK has reached a candidate [m].
    ik_iters: Gauss-Newton iterations of the IK at most [-].
    limit_slack: the joint limits are widened by this [rad]: the plant's limits are soft and a
        finger pressed at a limit sits slightly beyond it (measured: 0.5 mrad).
    """

    radius: float = 0.02
    step: float = 0.001
    fine_step: float = 0.00025
    ik_tol: float = 2e-6
    ik_iters: int = 80
    limit_slack: float = 0.002


class FingerIK:
    """The pad centre of one finger to a target: Newton steps on the finger's joints, with the
    remaining freedom moved to the solution nearest ``q_rest`` (full null-space steps)."""

    def __init__(self, hand: HandModel, finger: str, q_rest: np.ndarray, params: OracleParams):
        self.hand = hand
        self.finger = finger
        self.idx = hand.finger_joint_indices(finger)
        self.lo, self.hi = hand.lower[self.idx], hand.upper[self.idx]
        self.rest = np.asarray(q_rest, float)[self.idx]
        self.cfg = hand.configuration()
        self.params = params
        #: the plant's joint limits are soft: it was measured a few mrad beyond them
        self.limit_slack = params.limit_slack

    def solve(self, q_init: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, bool]:
        """(q (nq,), reached) with the finger's pad centre at ``target`` (3,) [m].

        An active set keeps the joint limits: a joint at a limit that the step would push
        beyond it is held there and the step solved again with the finger's other joints.
        """
        q = np.array(q_init, float)
        cfg, idx, p = self.cfg, self.idx, self.params
        lo, hi = self.lo - self.limit_slack, self.hi + self.limit_slack
        qi = np.clip(q[idx], lo, hi)
        eye = np.eye(len(idx))
        err = np.inf
        for _ in range(p.ik_iters):
            q[idx] = qi
            cfg.update(q)
            e = target - cfg.tip_position(self.finger)
            err = float(np.linalg.norm(e))
            J = cfg.finger_jacobian(self.finger)
            free = np.ones(len(idx), bool)
            for _pass in range(len(idx)):
                Jf = J * free
                pinv = Jf.T @ np.linalg.inv(Jf @ Jf.T + 1e-12 * np.eye(3))
                dq = (pinv @ e + (eye - pinv @ Jf) @ ((self.rest - qi) * free)) * free
                out = free & (((qi <= lo + 1e-12) & (dq < 0)) | ((qi >= hi - 1e-12) & (dq > 0)))
                if not out.any():
                    break
                free &= ~out
            q_new = np.clip(qi + dq, lo, hi)
            moved = float(np.abs(q_new - qi).max())
            qi = q_new
            if err < p.ik_tol and moved < 1e-8:
                break
        q[idx] = qi
        cfg.update(q)
        err = float(np.linalg.norm(target - cfg.tip_position(self.finger)))
        return q, err < p.ik_tol


class ExplorationOracle:
    """φ over the exploring finger's reachable patch of the true surface (module docstring).

    hand: the controller's hand model. spec: the object (``ObjectSpec``). T_world_object: the
    true object pose at the start of the exploration (4, 4). q_start: measured joints there
    (nq,). q_rest: the controller's rest posture (nq,). active: index of the exploring finger.
    next_passive: indices of the fingers that hold next (the stability objective's).
    p_world_others: true contact points (nf, 3) of all fingers at the start (NaN where none).
    objective: the explorer's objective (its ``value(state)`` is evaluated).
    """

    def __init__(
        self,
        hand: HandModel,
        spec,
        T_world_object: np.ndarray,
        q_start: np.ndarray,
        q_rest: np.ndarray,
        active: int,
        next_passive: np.ndarray,
        p_world_others: np.ndarray,
        objective,
        params: OracleParams | None = None,
    ):
        from handctl.sim.objects import surface_query

        self._surface_query = surface_query
        self.hand = hand
        self.spec = spec
        self.T = np.asarray(T_world_object, float)
        self.q_start = np.asarray(q_start, float)
        self.active = int(active)
        self.finger = hand.finger_names[self.active]
        self.next_passive = np.asarray(next_passive)
        self.p_others = np.asarray(p_world_others, float).copy()
        self.objective = objective
        self.params = params or OracleParams()
        self.ik = FingerIK(hand, self.finger, q_rest, self.params)
        self.radius_pad = hand.finger(self.finger).tip_radius
        self.pad_normal = np.asarray(hand.finger(self.finger).pad_normal, float)
        self.cfg = hand.configuration(self.q_start)
        self._cache: dict[tuple[int, int], tuple[float, np.ndarray]] = {}
        self.evaluations = 0
        # the patch: the start contact (object frame) and its tangent basis
        self.c0_obj: np.ndarray | None = None

    # -- geometry ------------------------------------------------------------------------

    def to_object(self, p_world: np.ndarray) -> np.ndarray:
        R, t = self.T[:3, :3], self.T[:3, 3]
        return (np.asarray(p_world, float) - t) @ R

    def surface_point(self, p_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest true surface point and outward normal (object frame) of points (k, 3)."""
        _, c, n = self._surface_query(self.spec, np.atleast_2d(p_obj))
        return c, n

    def contact_of_tip(self, T_world_object: np.ndarray, p_world_tip: np.ndarray) -> np.ndarray:
        """The true contact point (object frame) of a pad centred at ``p_world_tip`` (3,)."""
        R, t = T_world_object[:3, :3], T_world_object[:3, 3]
        c, _ = self.surface_point((p_world_tip - t) @ R)
        return c[0]

    def set_start(self, c0_obj: np.ndarray) -> None:
        """Centre the patch on the true start contact (object frame)."""
        c, n = self.surface_point(c0_obj)
        self.c0_obj, self.n0_obj = c[0], n[0]
        a = np.eye(3)[np.argmin(np.abs(self.n0_obj))]
        e1 = a - (a @ self.n0_obj) * self.n0_obj
        e1 /= np.linalg.norm(e1)
        self.E = np.column_stack([e1, np.cross(self.n0_obj, e1)])  # (3, 2) tangent basis
        self._cache.clear()
        self._q_near = self.q_start.copy()

    def uv_of(self, c_obj: np.ndarray) -> np.ndarray:
        return (np.asarray(c_obj) - self.c0_obj) @ self.E

    # -- the objective at the truth ---------------------------------------------------------

    def phi_at_contact(self, c_obj: np.ndarray, q_init: np.ndarray | None = None):
        """(φ, q) at true surface point ``c_obj`` (object frame); φ = NaN if not reachable."""
        c, n = self.surface_point(c_obj)
        c, n = c[0], n[0]
        R, t = self.T[:3, :3], self.T[:3, 3]
        c_w, n_w = R @ c + t, R @ n
        q, ok = self.ik.solve(
            self.q_start if q_init is None else q_init, c_w + self.radius_pad * n_w
        )
        self.evaluations += 1
        if not ok:
            return np.nan, q
        cfg = self.cfg
        cfg.update(q)
        R_tip = cfg.tip_pose(self.finger)[:3, :3]
        d_tip = R_tip.T @ (-n_w)  # from the pad centre to the contact, tip frame
        if d_tip[2] < PAD_MIN_AXIAL or d_tip @ self.pad_normal < PAD_MIN_PAD:
            return np.nan, q
        p = self.p_others.copy()
        p[self.active] = c_w
        normals = np.full_like(p, np.nan)
        normals[self.active] = n_w
        valid = np.all(np.isfinite(p), axis=1)
        state = ExplorationState(cfg, p, normals, valid, self.active, self.next_passive, self.T)
        value, _ = self.objective.value(state)
        return float(value), q

    def why_not(self, uv: np.ndarray) -> str:
        """Why patch point ``uv`` is out of reach: ``"patch"``, ``"joint limit"``, ``"pad"``,
        or ``""`` when it is not."""
        uv = np.asarray(uv, float)
        if np.hypot(*uv) > self.params.radius:
            return "patch"
        c, n = self.surface_point(self.c0_obj + self.E @ uv)
        R, t = self.T[:3, :3], self.T[:3, 3]
        c_w, n_w = R @ c[0] + t, R @ n[0]
        q, ok = self.ik.solve(self._q_near, c_w + self.radius_pad * n_w)
        if not ok:
            return "joint limit"
        self.cfg.update(q)
        d_tip = self.cfg.tip_pose(self.finger)[:3, :3].T @ (-n_w)
        if d_tip[2] < PAD_MIN_AXIAL or d_tip @ self.pad_normal < PAD_MIN_PAD:
            return "pad"
        return ""

    def pad_direction(self, c_obj: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The contact's direction from the pad centre in the tip frame (3,) at joints q."""
        _, n = self.surface_point(c_obj)
        self.cfg.update(q)
        return self.cfg.tip_pose(self.finger)[:3, :3].T @ (-(self.T[:3, :3] @ n[0]))

    def phi_uv(self, uv: np.ndarray) -> float:
        """φ at patch coordinates ``uv`` (2,) [m]; NaN outside the patch or not reachable."""
        uv = np.asarray(uv, float)
        if np.hypot(*uv) > self.params.radius:
            return np.nan
        value, q = self.phi_at_contact(self.c0_obj + self.E @ uv, self._q_near)
        if np.isfinite(value):
            self._q_near = q
        return value

    def _grid(self, key: tuple[int, int], step: float) -> float:
        k = (key[0], key[1], step)
        if k not in self._cache:
            self._cache[k] = self.phi_uv(np.array(key, float) * step)
        return self._cache[k]

    def climb(self) -> dict:
        """φ0 and φ*: steepest ascent from the start on the coarse grid, then refinement."""
        from scipy.optimize import minimize

        p = self.params
        phi0 = self.phi_uv(np.zeros(2))
        if not np.isfinite(phi0):
            return {
                "phi0": phi0,
                "phi_star": np.nan,
                "uv_star": [np.nan, np.nan],
                "distance_to_star_m": np.nan,
                "steps": 0,
                "on_edge": True,
                "edge": self.why_not(np.zeros(2)),
            }
        key, best, steps = (0, 0), phi0, 0
        moves = [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b]
        while True:
            cands = [((key[0] + a, key[1] + b)) for a, b in moves]
            vals = [self._grid(c, p.step) for c in cands]
            j = int(np.nanargmax(np.where(np.isfinite(vals), vals, -np.inf)))
            if not np.isfinite(vals[j]) or vals[j] <= best:
                break
            key, best, steps = cands[j], vals[j], steps + 1
        # finer grid about the coarse maximum, then a continuous search
        ratio = p.step / p.fine_step
        fine = (round(key[0] * ratio), round(key[1] * ratio))
        fkey, fbest = fine, best
        while True:
            cands = [((fkey[0] + a, fkey[1] + b)) for a, b in moves]
            vals = [self._grid(c, p.fine_step) for c in cands]
            j = int(np.nanargmax(np.where(np.isfinite(vals), vals, -np.inf)))
            if not np.isfinite(vals[j]) or vals[j] <= fbest:
                break
            fkey, fbest = cands[j], vals[j]
        uv = np.array(fkey, float) * p.fine_step

        def negative(x):
            v = self.phi_uv(x)
            return -v if np.isfinite(v) else -fbest + 1.0  # outside: worse than the best

        res = minimize(
            negative,
            uv,
            method="Nelder-Mead",
            options={"xatol": 2e-5, "fatol": 1e-9 * abs(fbest), "initial_simplex": None},
        )
        if -res.fun > fbest:
            uv, fbest = res.x, -res.fun
        on_edge = not all(np.isfinite(self.phi_uv(uv + d)) for d in p.fine_step * np.eye(2))
        on_edge = on_edge or not all(
            np.isfinite(self.phi_uv(uv - d)) for d in p.fine_step * np.eye(2)
        )
        edge = ""
        if on_edge:
            for d in list(p.fine_step * np.eye(2)) + list(-p.fine_step * np.eye(2)):
                edge = self.why_not(uv + d)
                if edge:
                    break
        return {
            "edge": edge,
            "phi0": float(phi0),
            "phi_star": float(fbest),
            "uv_star": [float(x) for x in uv],
            "distance_to_star_m": float(np.hypot(*uv)),
            "steps": steps,
            "on_edge": bool(on_edge),
        }

    def along(self, c_obj_path: np.ndarray) -> np.ndarray:
        """φ at each true contact (object frame) of a path (k, 3), warm-started along it."""
        out = np.full(len(c_obj_path), np.nan)
        q = self.q_start.copy()
        for k, c in enumerate(c_obj_path):
            value, q_new = self.phi_at_contact(c, q)
            out[k] = value
            if np.isfinite(value):
                q = q_new
        return out
