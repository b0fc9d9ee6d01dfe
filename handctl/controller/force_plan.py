"""Force planning (Fig. 2): the passive contacts' forces, the handoff and the slip answer.

The planner (by default the paper's centroid planner, :mod:`handctl.forces`) balances the
external force over the engaged passive contacts; the active finger keeps its light touch. While
a handoff is set, the plan that still holds with the active finger and the plan without it are
blended by the handoff's weight (a gait ramps it to hand the load over). While a passive contact
slips over the tracked object (:class:`~handctl.controller.slip.SlipMonitor`), the grip of the
plan is raised (:func:`~handctl.controller.slip.raise_grip`). With ``SlipParams.cone_mu`` the
passive forces are planned inside friction cones about the measured normals instead
(:class:`~handctl.controller.cone_plan.ConePlan`), the raised grip lifting their floor.
"""

from __future__ import annotations

import copy

import numpy as np

from handctl.controller import kernels
from handctl.controller.cone_plan import ConePlan
from handctl.controller.contact_sets import ContactSets
from handctl.controller.estimation import ContactEstimator
from handctl.controller.params import ControlParams
from handctl.controller.roles import PASSIVE
from handctl.controller.slip import SlipMonitor, normals_meet_plan, raise_grip

_NO_DIRECTIONS = np.zeros((0, 3))  # what the kernels read of the plan when no direction is used


class ForcePlan:
    """The force set-points of the passive contacts, in the sets' ``f_planned`` and
    ``directions`` (in place).

    planner: force planner with ``plan(p_world_contact (k, 3), f_ext (3,), check=False)``
        returning an object with ``magnitudes (k,)``, ``directions (k, 3)`` and ``status``.
    params: the controller's (``force_direction``, the force bounds, ``slip``, the external
        force ``f_ext = mass_estimate gravity_world``). nf: fingers; dt: control period [s].

    State: ``handoff`` (the finger being released and the weight, or None), ``slip`` (the
    monitor, with the load it revealed), ``status_counts`` (plans by the planner's status).
    """

    def __init__(self, planner, params: ControlParams, nf: int, dt: float):
        self.params = params
        self.planner = planner
        self.handoff_planner = copy.deepcopy(planner)  # its own workspace for m + 1 contacts
        self.handoff: tuple[int, float] | None = None
        self.slip = SlipMonitor(nf, dt, params.slip)
        self.f_ext = params.mass_estimate * np.asarray(params.gravity_world, float)
        self.status_counts: dict[str, int] = {}
        self.f_limit = params.f_max if params.slip.f_limit is None else params.slip.f_limit
        self.cone = None if params.slip.cone_mu is None else ConePlan(params.slip, self.f_limit)

    def reset(self) -> None:
        self.slip.reset()
        if self.cone is not None:
            self.cone.reset()

    def update(
        self,
        sets: ContactSets,
        est: ContactEstimator,
        T_object: np.ndarray,
        roles: np.ndarray,
        active_force: float,
    ) -> str:
        """Plan the passive contacts of ``sets`` (at least two) and answer slip; returns the
        planner's status (``"none"`` if it did not run)."""
        p = self.params
        f_planned, directions = sets.f_planned, sets.directions
        status = "none"
        m = sets.m
        passive = sets.passive[:m]
        if self._cone_applies(m):
            return self._plan_in_cones(T_object, est, roles, passive, sets, active_force)
        if m >= 2:
            f_ext = self.f_ext + self.slip.load  # the load slip revealed (0 until it does)
            plan = self.planner.plan(sets.passive_points[:m], f_ext, check=False)
            status = plan.status
            self.status_counts[status] = self.status_counts.get(status, 0) + 1
            centroid = p.force_direction == "centroid"
            kernels.apply_plan(
                passive,
                plan.magnitudes,
                plan.directions if centroid else _NO_DIRECTIONS,
                centroid,
                f_planned,
                directions,
            )
            if self.handoff is not None and sets.engaged[self.handoff[0]]:
                i, weight = self.handoff
                hold = self.handoff_planner.plan(
                    kernels.handoff_points(est.p_world, passive, i), f_ext, check=False
                )
                kernels.blend_handoff(
                    passive,
                    i,
                    weight,
                    hold.magnitudes,
                    hold.directions if centroid else _NO_DIRECTIONS,
                    active_force,
                    centroid,
                    f_planned,
                    directions,
                )
        if p.slip.enabled:
            self._answer_slip(T_object, est, roles, passive if m >= 2 else (), sets)
        return status

    def _cone_applies(self, m: int) -> bool:
        """The cone plan replaces the centroid plan: on (``cone_mu``), the centroid law (its
        directions are planned), at least two passive contacts, and slip seen for as long as
        it waits (``cone_after_slip``)."""
        return (
            self.cone is not None
            and m >= 2
            and self.params.force_direction == "centroid"
            and self.slip.seen_for(self.params.slip.cone_after_slip)
        )

    def _plan_in_cones(
        self, T_object, est: ContactEstimator, roles, passive, sets, active_force: float
    ) -> str:
        """The passive rows of the sets from the cone QP at the monitor's grip factor (the
        monitor updated first; its slip onsets lower the cone's coefficient, judged against
        the directions the contacts held with, the last cycle's); returns the QP's status."""
        cone = self.cone
        grip = 1.0
        if self.params.slip.enabled:
            held = (roles == PASSIVE) & est.valid
            grip = self.slip.update(T_object, est.p_world, held)
            cone.observe_slip(self.slip.slipping, est.n_world, sets.directions, passive)
        f_ext = self.f_ext + self.slip.load
        handoff = None
        if self.handoff is not None and sets.engaged[self.handoff[0]]:
            handoff = (*self.handoff, active_force)
        done = cone.plan(
            est.p_world,
            est.n_world,
            passive,
            f_ext,
            grip,
            sets.f_planned,
            sets.directions,
            handoff,
        )
        if not done:  # no usable normals or plan: the centroid plan, its grip raised
            plan = self.planner.plan(sets.passive_points[: len(passive)], f_ext, check=False)
            kernels.apply_plan(
                passive, plan.magnitudes, plan.directions, True, sets.f_planned, sets.directions
            )
            p = self.params
            raise_grip(sets.f_planned, sets.directions, passive, grip, p.f_nominal, self.f_limit)
        status = "cone-" + (cone.status if done else "fallback")
        self.status_counts[status] = self.status_counts.get(status, 0) + 1
        return status

    def _answer_slip(self, T_object, est, roles, passive, sets: ContactSets) -> None:
        """Watch the passive contacts for slip over the tracked object and raise the grip of
        the plan (in place) by the factor the monitor asks for."""
        held = (roles == PASSIVE) & est.valid
        grip = self.slip.update(T_object, est.p_world, held)
        if (grip > 1.0 or self.params.slip.normals_meet_at_once) and len(passive) >= 2:
            p = self.params
            passive = np.asarray(passive)
            if p.slip.normals_meet > 0 and p.force_direction == "centroid":
                normals_meet_plan(
                    p.slip.normals_meet,
                    est.p_world,
                    est.n_world,
                    passive,
                    self.f_ext + self.slip.load,
                    p.f_nominal,
                    p.f_min,
                    p.f_max,
                    sets.f_planned,
                    sets.directions,
                )
            raise_grip(sets.f_planned, sets.directions, passive, grip, p.f_nominal, self.f_limit)
