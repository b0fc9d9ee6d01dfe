"""The local manipulation controller of the paper (section III-A/B, Fig. 2).

One cycle::

    observation -> HandConfiguration.update(q) -> contact and pose estimates
      -> centroid force plan over the passive fingers
      -> force errors (PI, along the planned force direction)
         + position errors (eq. 1, P, in the plane orthogonal to it) + the target's feedforward
      -> effective contact displacement per finger
      -> inverse kinematics (damped least squares per finger, posture in the null space)
      -> joint position targets -> Command

The joints are position servos, so force is exerted through the offset between commanded and
actual joint positions. The controller therefore integrates: every cycle it moves the commanded
joint targets by the joint step that realises the effective contact displacement. Along the
force direction this makes the force law a PI in velocity form; in the tangent plane it is the
paper's P law on the contact position error (a resolved-rate law).

Roles per finger (set by the caller, e.g. the gait): ``PASSIVE`` fingers hold and move the
object (force from the planner), the ``ACTIVE`` finger touches it with a small force and may be
given a tangential velocity (exploration), ``FREE`` fingers hold their joint targets.

The controller reads only the :class:`~handctl.plant.Observation`: noisy contacts, joint angles,
the tracked object pose. It never sees the object's shape, mass or friction.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from handctl import validation as check
from handctl.controller.contact_sets import ContactSets
from handctl.controller.estimation import ContactEstimator
from handctl.controller.force_plan import ForcePlan
from handctl.controller.held_motion import HeldContactMotion
from handctl.controller.ik import InverseKinematics
from handctl.controller.law import CompositeLaw
from handctl.controller.observation import _checked_observation, checked_observation
from handctl.controller.params import ControlParams
from handctl.controller.pose import PoseFilter, PoseKalmanFilter
from handctl.controller.roles import ACTIVE, FREE, PASSIVE, Role
from handctl.controller.slip import SlipMonitor
from handctl.controller.tracking import PoseTracking
from handctl.errors import ControlError
from handctl.model.hand import HandModel
from handctl.plant import Command, Observation

__all__ = [
    "ACTIVE",
    "FREE",
    "PASSIVE",
    "PHASES",
    "ControlParams",
    "CycleRecord",
    "LocalManipulationController",
    "Role",
    "_checked_observation",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CycleRecord:
    """What one cycle decided beyond the controller's state (for the log).

    t: observation time [s]. plan_status: the force planner's status (``"none"`` if not run).
    """

    t: float
    plan_status: str


#: The phases of one cycle, as timed when ``controller.profile`` is True.
PHASES = ("kinematics", "estimation", "force_plan", "control_law", "inverse_kinematics")


class LocalManipulationController:
    """The composite position/force controller with inverse hand kinematics.

    hand: the hand model (its ``T_world_base`` is the plant's mount).
    dt: control period [s].
    params: gains and limits (fixed for the controller's life: its stages are built from them).
    planner: force planner with ``plan(p_world_contact (k, 3), f_ext (3,))`` returning an object
        with ``magnitudes (k,)``, ``directions (k, 3)`` and ``status``; by default the centroid
        planner of :mod:`handctl.forces` (closed form while no bound is active, its persistent
        OSQP workspace otherwise).
    q_rest: rest posture (nq,) [rad] the null space pulls towards (the grasp configuration).

    The cycle is the paper's Fig. 2, one stage an object: contact estimation (``estimator``,
    :class:`~handctl.controller.estimation.ContactEstimator`, and ``contact_sets``), pose
    tracking (``tracking``, :class:`~handctl.controller.tracking.PoseTracking`), force planning
    (``force_plan``, :class:`~handctl.controller.force_plan.ForcePlan`: the planner, the
    handoff, the slip answer), the composite position/force law (``law``,
    :class:`~handctl.controller.law.CompositeLaw`) and the inverse kinematics (``ik``,
    :class:`~handctl.controller.ik.InverseKinematics`); Pinocchio the kinematics.
    """

    def __init__(
        self,
        hand: HandModel,
        dt: float,
        params: ControlParams | None = None,
        planner=None,
        q_rest: np.ndarray | None = None,
    ):
        if (
            isinstance(dt, bool)
            or not isinstance(dt, int | float)
            or not np.isfinite(dt)
            or dt <= 0
        ):
            raise ControlError(f"control period dt must be a number > 0 [s], got {dt!r}")
        self.hand = hand
        self.dt = float(dt)
        self._params = p = params or ControlParams()
        if planner is None:
            from handctl.forces import CentroidForcePlanner, CentroidParams

            # closed form while no force bound is active (exact), the persistent OSQP
            # workspace when one is (OSQP's polish then has an active set to work on)
            planner = CentroidForcePlanner(
                CentroidParams(f_min=p.f_min, f_max=p.f_max, f_nominal=p.f_nominal),
                solver="closed-form",
            )
        self.cfg = hand.configuration()
        nf = len(hand.finger_names)
        self.nf = nf
        self.roles = np.zeros(nf, dtype=int)
        q_rest = hand.neutral() if q_rest is None else hand.check_q(q_rest, "q_rest").copy()
        # the stages of Fig. 2
        self.estimator = ContactEstimator(hand.tip_radii, self.dt, p.estimator)
        self.contact_sets = ContactSets(nf)
        self.tracking = PoseTracking(nf, self.dt, p.estimator)
        self.force_plan = ForcePlan(planner, p, nf, self.dt)
        self.law = CompositeLaw(p, self.dt, nf)
        self.ik = InverseKinematics(hand, p, self.dt, q_rest)
        # what the planners above set
        self.tangent_velocity = np.zeros((nf, 3))
        #: per finger, a velocity (3,) [m/s] of the pad centre while the finger is FREE (a
        #: relocation through free space, :meth:`set_free_velocity`); zero: it holds its joints
        self.free_velocity = np.zeros((nf, 3))
        self.T_target: np.ndarray | None = None
        self.T_target_prev: np.ndarray | None = None
        self.active_force = p.f_active  # [N], a schedule may ramp it
        self.stats = {
            "rejected_observations": 0,
            "lost_contacts": 0,
            "plan_status": self.force_plan.status_counts,
        }
        self.last_record: CycleRecord | None = None
        self.profile = False
        self.timing_ns: dict[str, list[int]] = {name: [] for name in PHASES}

    # -- the stages' state, under the names the controller has always had -------------------

    @property
    def params(self) -> ControlParams:
        """The gains and limits (read-only: the stages were built from them)."""
        return self._params

    @property
    def q_cmd(self) -> np.ndarray | None:
        """The joint targets (nq,) [rad] (None before :meth:`reset`; may be replaced)."""
        return self.ik.q_cmd

    @q_cmd.setter
    def q_cmd(self, q: np.ndarray) -> None:
        self.ik.q_cmd = q

    @property
    def q_rest(self) -> np.ndarray:
        """The rest posture (nq,) [rad] the null space pulls towards (may be replaced)."""
        return self.ik.q_rest

    @q_rest.setter
    def q_rest(self, q: np.ndarray) -> None:
        self.ik.q_rest = q

    @property
    def planner(self):
        """The force planner of the passive contacts (may be replaced)."""
        return self.force_plan.planner

    @planner.setter
    def planner(self, planner) -> None:
        self.force_plan.planner = planner

    @property
    def _handoff_planner(self):
        return self.force_plan.handoff_planner

    @property
    def handoff(self) -> tuple[int, float] | None:
        """The finger being handed off and the weight (see :meth:`set_handoff`), or None."""
        return self.force_plan.handoff

    @property
    def slip(self) -> SlipMonitor:
        return self.force_plan.slip

    @property
    def f_ext(self) -> np.ndarray:
        """The external force (3,) [N] the planner balances (the mass estimate's weight)."""
        return self.force_plan.f_ext

    @property
    def pose_filter(self) -> PoseKalmanFilter | PoseFilter:
        return self.tracking.filter

    @property
    def held_motion(self) -> HeldContactMotion:
        return self.tracking.held_motion

    @property
    def f_desired(self) -> np.ndarray:
        """The force set-points (nf,) [N] after the slew limit."""
        return self.law.f_desired

    @property
    def f_normal_setpoint(self) -> np.ndarray:
        """What the normal sensors should read (nf,) [N]."""
        return self.law.f_normal_setpoint

    @property
    def force_error_prev(self) -> np.ndarray:
        """The force PI's last errors (nf,) [N]."""
        return self.law.force_error_prev

    @property
    def T_object(self) -> np.ndarray | None:
        """The filtered object pose estimate (4, 4)."""
        return self.tracking.filter.T

    # -- setup ------------------------------------------------------------------------------

    def reset(self, q_cmd: np.ndarray, T_target: np.ndarray | None = None) -> None:
        """Start from joint targets ``q_cmd`` (nq,) [rad] (in coupled mode: the nearest the
        coupled hand can take, :meth:`HandModel.coupled_clamp`); the object target pose (4, 4)."""
        self.ik.reset(q_cmd)
        self.estimator.reset()
        self.tracking.reset()
        self.force_plan.reset()
        self.law.reset()
        self.tangent_velocity[:] = 0.0
        self.free_velocity[:] = 0.0
        self.T_target = None if T_target is None else np.array(T_target, dtype=float)
        self.T_target_prev = None

    def set_roles(self, passive=(), active=None) -> None:
        """Fingers that hold (passive), the one that explores (active); all others are free."""
        self.roles[:] = Role.FREE
        for f in passive:
            self.roles[self.hand.finger_index(f)] = Role.PASSIVE
        if active is not None:
            i = self.hand.finger_index(active)
            if self.roles[i] == Role.PASSIVE:
                raise ControlError(f"finger {active!r} cannot be passive and active at once")
            self.roles[i] = Role.ACTIVE

    def set_target(self, T_world_object: np.ndarray) -> None:
        """The object pose (4, 4) the passive fingers should realise (eq. 1's O')."""
        try:
            T = np.asarray(T_world_object, dtype=float)
        except (TypeError, ValueError):
            raise ControlError(
                f"target pose must be a (4, 4) transform, got {T_world_object!r}"
            ) from None
        if not check.is_rigid(T):
            raise ControlError(f"target pose must be a finite rigid (4, 4) transform, got {T!r}")
        if (
            not self.params.feedforward_retarget
            and self.T_target_prev is not None
            and self.pose_filter.T is not None
            and np.array_equal(T, self.pose_filter.T)
        ):
            self.T_target_prev = T.copy()  # a new set-point where the object is: no motion
        self.T_target = T.copy()

    def set_tangent_velocity(self, finger: str, v_world: np.ndarray) -> None:
        """Tangential contact velocity (3,) [m/s] of the active finger (exploration)."""
        v = np.asarray(v_world, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ControlError(f"tangent velocity must be finite with shape (3,), got {v!r}")
        self.tangent_velocity[self.hand.finger_index(finger)] = v

    def set_free_velocity(self, finger: str, v_world: np.ndarray) -> None:
        """The velocity (3,) [m/s] of ``finger``'s pad centre while it is FREE: a move through
        free space (a gait's lift), realised by the same inverse kinematics (damped least
        squares at the pad centre, the posture in the null space); zero holds its joints. Not
        applied while the finger holds or explores."""
        v = np.asarray(v_world, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ControlError(f"free velocity must be finite with shape (3,), got {v!r}")
        self.free_velocity[self.hand.finger_index(finger)] = v

    def set_approach(self, finger: str, n_world: np.ndarray) -> None:
        """The direction (3,) (object to finger) along which ``finger`` seeks a contact it lacks."""
        n = np.asarray(n_world, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise ControlError(f"approach normal must be a finite non-zero (3,), got {n!r}")
        self.estimator.n_last[self.hand.finger_index(finger)] = n / np.linalg.norm(n)

    def set_handoff(self, finger: str | None, weight: float = 0.0) -> None:
        """Blend an active finger's force between holding and released.

        While set, the plan that holds the object with ``finger`` among the passive fingers and
        the plan without it are blended: ``weight`` 0 is holding, 1 is released (the active
        finger's light touch). A gait ramps the weight to hand the load over smoothly; the
        finger must be the active one. ``None`` ends the handoff.
        """
        if finger is None:
            self.force_plan.handoff = None
            return
        if not 0.0 <= weight <= 1.0:
            raise ControlError(f"handoff weight must be in [0, 1], got {weight!r}")
        i = self.hand.finger_index(finger)
        if self.roles[i] != ACTIVE:
            raise ControlError(f"handoff finger {finger!r} must be the active finger")
        self.force_plan.handoff = (i, float(weight))

    # -- the cycle --------------------------------------------------------------------------

    def step(self, obs: Observation) -> Command:
        """One control cycle (Fig. 2): an observation in, joint targets out."""
        if self.q_cmd is None:
            raise ControlError("call reset(q_cmd) before step()")
        clock = time.perf_counter_ns
        t0 = clock()
        checked = checked_observation(obs, self.hand.nq, self.nf)
        if checked is None:
            self.stats["rejected_observations"] += 1
            log.warning("observation at t=%r rejected (non-finite, wrong shape or type)", obs.t)
            return Command(self.q_cmd.copy())
        obs = checked
        # kinematics: the fingertips' poses (the pad centres) from the joint encoders
        self.cfg.update(obs.q)
        H = self.cfg.tip_transforms()
        centres = H[:, :3, 3]
        t1 = clock()

        # contact estimation: the contacts on the pads; who holds, who is planned
        est, sets = self.estimator, self.contact_sets
        p_world_prev, n_world_prev = est.p_world, est.n_world  # the fold makes new arrays
        in_contact = obs.in_contact
        est.fold(
            H[:, :3, :3],
            centres,
            in_contact,
            obs.p_world_contact,
            obs.n_world_contact,
            obs.f_normal,
        )
        self.stats["lost_contacts"] += sets.update(self.roles, est, centres, self.active_force)
        # pose tracking
        T_obj = self.tracking.update(
            obs.T_world_object,
            H,
            p_world_prev,
            n_world_prev,
            in_contact,
            est.valid,
            self.roles,
            self.T_target,
            self.T_target_prev,
        )
        if self.T_target is None:
            self.T_target = T_obj.copy()
        J_held = self._contact_jacobians(sets)
        t2 = clock()

        # force planning: the passive contacts' forces, the handoff, the slip answer
        status = self.force_plan.update(sets, est, T_obj, self.roles, self.active_force)
        t3 = clock()

        # the composite position/force law: the effective contact displacements
        dp = self.law.update(
            self.roles,
            est,
            sets,
            J_held,
            self.tangent_velocity,
            self.T_target,
            self.T_target_prev,
            T_obj,
            self.tracking.T_prev,
            self.slip,
        )
        self.T_target_prev = self.T_target.copy()
        t4 = clock()

        # inverse kinematics: the joint targets that realise them
        if sets.k:
            self.ik.solve(sets.held, dp, J_held)
        if self.free_velocity.any():
            self._move_free(centres)
        return self._finish(obs.t, status, (t0, t1, t2, t3, t4, clock()))

    def _move_free(self, centres: np.ndarray) -> None:
        """The FREE fingers given a free velocity: their pad centres moved by it over one
        period, through the IK (after the holding fingers' step, which it leaves as it is)."""
        rows = np.flatnonzero((self.roles == FREE) & self.free_velocity.any(axis=1))
        if not len(rows):
            return
        J = self.cfg.contact_jacobians(centres[rows], rows)
        if self.ik.coupled:
            J = self.hand.actuated_blocks(J, rows)
        self.ik.solve(rows, self.free_velocity * self.dt, J)

    def _contact_jacobians(self, sets: ContactSets) -> np.ndarray:
        """The contact Jacobians (k, 3, w) of every finger that holds or seeks: at the contact,
        else the pad (in coupled mode over the actuated coordinates, (k, 3, wa): the force
        gains' compliance and the IK take them there)."""
        J = self.cfg.contact_jacobians(sets.points[: sets.k], sets.held)
        if self.ik.coupled:
            J = self.hand.actuated_blocks(J, sets.held)
        return J

    def _finish(self, t: float, status, stamps) -> Command:
        """The end of a cycle: its record, the phases' times when profiling
        (``stamps``: the clock at each phase's start and the cycle's end), the command."""
        self.last_record = CycleRecord(t, status)
        if self.profile:
            for name, a, b in zip(PHASES, stamps[:-1], stamps[1:], strict=True):
                self.timing_ns[name].append(b - a)
        assert self.q_cmd is not None
        return Command(self.q_cmd.copy())
