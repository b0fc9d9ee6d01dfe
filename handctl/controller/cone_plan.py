"""Passive forces inside friction cones about the measured normals (issue 25, low friction).

The paper's centroid plan points every passive force at the contacts' centroid; on the shipped
grasps those directions lean tan 0.35-0.41 off the contact normals, so at mu 0.3 the hold
slips whatever the grip. :class:`ConePlan` plans instead with the friction-cone QP of
:mod:`handctl.forces` (:class:`~handctl.forces.FrictionConePlanner`: min ``sum |f_i|^2`` with
``G f = -w_ext``, each force in the linearised cone of an assumed coefficient about its
measured inward normal, each normal component at least a floor) on what the controller senses:
the contact estimates' positions and normals. The external wrench is the planner's force
estimate (the mass estimate's weight plus the load slip revealed) acting at the contacts'
centroid, as the centroid plan assumes.

The grip is the floor: at grip factor ``g`` every normal force is at least ``g * cone_floor``
(rounded down to 0.05 N, one planner per floor kept), and at most the force limit over
``sqrt(1 + mu^2)`` (so no force exceeds the limit). Where those bounds leave no balance inside
the cones (the QP's relaxation answers), the floor is halved, at most three times; the last
answer stands (the relaxation's least-violating forces, inside the cones).

The coefficient may be estimated online (``SlipParams.cone_mu_from_slip``): when a passive
contact is first seen to slip, the tangential-to-normal ratio of its planned force bounds the
friction there from above, and the cone is narrowed below it.
"""

from __future__ import annotations

import math

import numpy as np

from handctl.controller.slip import SlipParams
from handctl.forces import STATUS_OPTIMAL, FrictionConeParams, FrictionConePlanner

_FLOOR_STEP = 0.05  # [N] the floors the planners are kept for
_FLOOR_TRIES = 4  # the floor halved at most this many times less one


class ConePlan:
    """The cone plan of the passive contacts, its coefficient and its planners.

    params: the slip parameters (``cone_mu``, ``cone_floor``, ``cone_mu_from_slip``,
    ``cone_mu_min``); f_limit: the largest planned magnitude [N].

    State: ``mu`` (the cone's coefficient now [-]), ``estimates`` (slip onsets that lowered
    it), ``status`` (the last QP's status), ``grip`` (the grip factor of the last plan: the
    monitor's, lowered where the force limit allows no more).
    """

    def __init__(self, params: SlipParams, f_limit: float):
        self.params = params
        self.f_limit = float(f_limit)
        self._planners: dict[tuple, FrictionConePlanner] = {}
        self.reset()

    def reset(self) -> None:
        self.mu = float(self.params.cone_mu)
        self.estimates = 0
        self.status = "none"
        self.grip = 1.0
        self._slipping: np.ndarray | None = None

    def _planner(self, floor: float, f_n_max: float) -> FrictionConePlanner:
        """The cone QP of the current coefficient with normal forces in ``[floor, f_n_max]``
        [N], the floor rounded down to ``_FLOOR_STEP`` (one planner, and its warm start, per
        rounded floor)."""
        floor = max(_FLOOR_STEP, math.floor(floor / _FLOOR_STEP + 1e-9) * _FLOOR_STEP)
        key = (round(self.mu, 4), round(floor, 4), round(f_n_max, 4))
        planner = self._planners.get(key)
        if planner is None:
            planner = self._planners[key] = FrictionConePlanner(
                FrictionConeParams(
                    mu=key[0], n_faces=8, f_n_min=min(key[1], key[2]), f_n_max=key[2]
                )
            )
        return planner

    def forces(
        self,
        p_world: np.ndarray,
        n_world: np.ndarray,
        rows: np.ndarray,
        f_ext: np.ndarray,
        grip: float,
    ) -> np.ndarray | None:
        """The planned forces on the object (k, 3) [N] of the contacts ``rows`` (>= 2), or None
        where it cannot plan (a normal not a unit vector, a zero force).

        p_world (nf, 3) [m], n_world (nf, 3) the contact estimates (normals from the object to
        the finger); f_ext (3,) [N] the external force; grip: the grip factor (>= 1, the
        floor's multiple)."""
        rows = np.asarray(rows, dtype=np.int64)
        if len(rows) < 2:
            return None
        n_in = -np.asarray(n_world, dtype=float)[rows]
        size = np.linalg.norm(n_in, axis=1)
        if not np.all(np.isfinite(size)) or size.min() < 0.5:
            return None
        n_in = n_in / size[:, None]
        p = np.ascontiguousarray(np.asarray(p_world, dtype=float)[rows])
        n_in = np.ascontiguousarray(n_in)
        w_ext = np.zeros(6)
        w_ext[:3] = np.asarray(f_ext, dtype=float)
        # the force limit on |f| as a bound of the normal force (|f| <= f_n sqrt(1 + mu^2))
        f_n_max = self.f_limit / math.sqrt(1.0 + self.mu * self.mu)
        floor = min(max(1.0, float(grip)) * self.params.cone_floor, f_n_max)
        f = None
        for _ in range(_FLOOR_TRIES):  # the floor halved until the cones can balance the load
            plan = self._planner(floor, f_n_max).plan(p, n_in, w_ext, check=False)
            self.status = plan.status
            f = np.asarray(plan.forces, dtype=float)
            if plan.status == STATUS_OPTIMAL:
                break
            floor *= 0.5
        mag = np.linalg.norm(f, axis=1)
        if not np.all(np.isfinite(mag)) or mag.min() < 1e-9:
            return None
        self.grip = floor / self.params.cone_floor
        return f

    def plan(
        self,
        p_world: np.ndarray,
        n_world: np.ndarray,
        passive: np.ndarray,
        f_ext: np.ndarray,
        grip: float,
        f_planned: np.ndarray,
        directions: np.ndarray,
        handoff: tuple[int, float, float] | None = None,
    ) -> bool:
        """Write the passive rows of ``f_planned`` (nf,) [N] and ``directions`` (nf, 3) (in
        place) from the cone QP (:meth:`forces`); returns False (nothing written) where it
        cannot plan.

        handoff: ``(i, w, active_force)``: finger ``i`` (active, in contact) is being released
        with weight ``w`` (0 holds, 1 released): the forces are the blend ``(1 - w) f_hold +
        w f_free`` of the plan holding with ``i`` among the passive contacts and the plan
        without it, ``i`` itself blending to ``active_force`` [N] along its normal. A blend of
        forces inside cones stays inside them, and both plans balance ``f_ext``."""
        passive = np.asarray(passive, dtype=np.int64)
        f = self.forces(p_world, n_world, passive, f_ext, grip)
        if f is None:
            return False
        rows = passive
        if handoff is not None:
            i, w, active_force = handoff
            rows = np.append(passive, i)
            hold = self.forces(p_world, n_world, rows, f_ext, grip)
            if hold is None:
                return False
            n_i = -np.asarray(n_world[i], dtype=float)
            free = np.vstack((f, (active_force / np.linalg.norm(n_i)) * n_i))
            f = (1.0 - w) * hold + w * free
        mag = np.linalg.norm(f, axis=1)
        if mag.min() < 1e-9:
            return False
        f_planned[rows] = mag
        directions[rows] = f / mag[:, None]
        return True

    def observe_slip(
        self,
        slipping: np.ndarray,
        n_world: np.ndarray,
        directions: np.ndarray,
        passive: np.ndarray,
    ) -> None:
        """Lower the cone's coefficient at slip onsets (``cone_mu_from_slip``; else nothing).

        slipping (nf,): the monitor's verdicts this cycle; n_world (nf, 3) the measured normals;
        directions (nf, 3) the planned force directions the contacts held with; passive: the
        planned rows. A passive contact that slips now and did not a cycle ago held with the
        ratio ``r = |d_t| / d_n`` of its planned direction: the coefficient becomes
        ``max(cone_mu_min, min(mu, cone_mu_from_slip * r))``."""
        frac = self.params.cone_mu_from_slip
        slipping = np.asarray(slipping, dtype=bool)
        before = self._slipping
        self._slipping = slipping.copy()
        if frac is None or before is None:
            return
        for i in np.asarray(passive, dtype=np.int64):
            if not slipping[i] or before[i]:
                continue
            n_in = -np.asarray(n_world[i], dtype=float)
            d = np.asarray(directions[i], dtype=float)
            dn = float(d @ n_in)
            if dn <= 1e-6:
                continue
            r = float(np.linalg.norm(d - dn * n_in)) / dn
            mu = max(self.params.cone_mu_min, min(self.mu, frac * r))
            if mu < self.mu:
                self.mu = mu
                self.estimates += 1
