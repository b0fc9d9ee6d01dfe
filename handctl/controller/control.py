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

import copy
import logging
import time
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np
import pinocchio as pin

from handctl import validation as check
from handctl.controller import kernels
from handctl.controller.estimation import (
    ContactEstimator,
    EstimatorParams,
    HeldContactMotion,
    PoseFilter,
    make_pose_filter,
)
from handctl.controller.slip import SlipMonitor, SlipParams, normals_meet_plan, raise_grip
from handctl.errors import ControlError, ParameterError
from handctl.model.hand import HandModel
from handctl.plant import Command, Observation

log = logging.getLogger(__name__)


class Role(IntEnum):
    FREE = 0
    PASSIVE = 1
    ACTIVE = 2


FREE, PASSIVE, ACTIVE = int(Role.FREE), int(Role.PASSIVE), int(Role.ACTIVE)


@dataclass(frozen=True)
class ControlParams:
    """Gains and limits of the local manipulation controller.

    kp_position: gain of the contact position error of eq. (1) [1/s].
    feedforward: move the contacts with the target's own motion each cycle (rigid motion of
        eq. (1) from O'(t - dt) to O'(t)), besides the feedback on the error.
    feedforward_lead: the feedforward leads the target by this much [s]: the target's motion
        of the last cycle plus this times its change (what the servos and the contacts' give lose).
    feedforward_active: the active finger's contact also moves with the target's motion (it
        rests on the surface the object turns under it), besides its exploration velocity.
    feedforward_retarget: a target set to the controller's own estimate (``set_target`` of
        ``T_object``: "hold where it is") is fed forward and predicted as a motion of the target
        (False: it is a new set-point, the target did not move).
    kd_position: damping on the object's measured motion [-]: each cycle the contacts move
        against the object's motion of the last cycle times this gain (0: the paper's pure P).
    kp_force: proportional gain of the force PI [-] (times the finger's compliance [m/N]).
    ki_force: integral gain of the force PI [1/s] (times the finger's compliance [m/N]).
    servo_stiffness: stiffness of the hand's joint position servos [N m/rad] (the hand's own
        figure, used to scale the force gains per finger).
    contact_compliance: assumed compliance of a fingertip contact [m/N].
    f_nominal: nominal grip force per passive contact [N].
    f_min, f_max: bounds of a passive contact's planned force [N].
    max_force_rate: largest change of a force set-point [N/s] (smooth role changes).
    f_active: normal force of the active (exploring) finger [N] (paper: 0.1).
    mass_estimate: the object mass the force planner compensates [kg] (an estimate, small).
    gravity_world: gravity (3,) [m/s^2] in the world frame (known from the hand's mount).
    force_direction: ``"centroid"`` (the paper: towards the contacts' centroid) or
        ``"normal"`` (along the estimated contact normal).
    ik_damping: damping of the least-squares inverse kinematics [m].
    ik_joint_limits: a joint the step would drive past its limit is left out and the finger's
        other joints solved again for the contact displacement (False: it is clipped at the
        limit and that share of the displacement is lost).
    posture_gain: null-space pull towards the rest posture [1/s].
    max_joint_step: largest change of a joint target per cycle [rad].
    max_contact_step: largest effective contact displacement per cycle [m].
    approach_speed: speed of a finger re-approaching a lost contact along its last normal [m/s].
    max_pose_error: the pose error fed to eq. (1) is clipped to this translation [m] and
        rotation [rad] (a large error is corrected over several cycles).
    slip: slip seen as the passive contacts' motion over the tracked object, and the grip
        raised while it is seen (:mod:`handctl.controller.slip`).
    """

    kp_position: float = 32.0
    kd_position: float = 2.0
    max_force_rate: float = 5.0
    feedforward: bool = True
    feedforward_lead: float = 0.02
    feedforward_active: bool = True
    feedforward_retarget: bool = False
    ik_joint_limits: bool = True
    kp_force: float = 0.5
    ki_force: float = 10.0
    servo_stiffness: float = 3.0
    contact_compliance: float = 0.0005
    f_nominal: float = 1.0
    f_min: float = 0.3
    f_max: float = 3.0
    f_active: float = 0.1
    mass_estimate: float = 0.01
    gravity_world: tuple[float, float, float] = (0.0, 0.0, -9.81)
    force_direction: str = "centroid"
    ik_damping: float = 0.005
    posture_gain: float = 0.5
    max_joint_step: float = 0.02
    max_contact_step: float = 0.002
    approach_speed: float = 0.02
    max_pose_error: tuple[float, float] = (0.005, 0.1)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    slip: SlipParams = field(default_factory=SlipParams)

    def __post_init__(self):
        owner = "ControlParams"
        if self.force_direction not in ("centroid", "normal"):
            raise ParameterError(
                f"force_direction must be 'centroid' or 'normal', got {self.force_direction!r}"
            )
        for name in (
            "kp_position",
            "kd_position",
            "kp_force",
            "ki_force",
            "f_active",
            "mass_estimate",
            "ik_damping",
            "posture_gain",
            "contact_compliance",
            "feedforward_lead",
        ):
            check.number(owner, name, getattr(self, name))
        for name in (
            "max_joint_step",
            "max_contact_step",
            "approach_speed",
            "max_force_rate",
            "servo_stiffness",
        ):
            check.number(owner, name, getattr(self, name), strict=True)
        for name in ("f_min", "f_nominal", "f_max"):
            check.number(owner, name, getattr(self, name))
        if not 0 <= self.f_min <= self.f_nominal <= self.f_max:
            raise ParameterError(
                "ControlParams needs 0 <= f_min <= f_nominal <= f_max, got "
                f"{self.f_min}, {self.f_nominal}, {self.f_max}"
            )
        check.vector(owner, "gravity_world", self.gravity_world, 3)
        limits = check.vector(owner, "max_pose_error", self.max_pose_error, 2)
        if min(limits) <= 0:
            raise ParameterError(f"ControlParams.max_pose_error must be > 0, got {limits}")
        flags = ("feedforward", "feedforward_active", "feedforward_retarget", "ik_joint_limits")
        for name in flags:
            check.flag(owner, name, getattr(self, name))
        if not isinstance(self.estimator, EstimatorParams):
            raise ParameterError(
                f"ControlParams.estimator must be EstimatorParams, got {self.estimator!r}"
            )
        if not isinstance(self.slip, SlipParams):
            raise ParameterError(f"ControlParams.slip must be SlipParams, got {self.slip!r}")


@dataclass(frozen=True)
class CycleRecord:
    """What one cycle decided beyond the controller's state (for the log).

    t: observation time [s]. plan_status: the force planner's status (``"none"`` if not run).
    """

    t: float
    plan_status: str


#: The phases of one cycle, as timed when ``controller.profile`` is True.
PHASES = ("kinematics", "estimation", "force_plan", "control_law", "inverse_kinematics")


_FLOAT = np.dtype(float)
_BOOL = np.dtype(bool)
_OBSERVATION_ARRAYS = (
    "q",
    "dq",
    "p_world_contact",
    "n_world_contact",
    "f_normal",
    "T_world_object",
)
#: dtype kinds a reading may come in (converted to float64; contact flags to bool): booleans,
#: integers, floats, and objects that numpy can make floats of. Strings and complex numbers are
#: no readings.
_NUMERIC_KINDS = "biufO"


def _as_float_observation(obs: Observation) -> Observation:
    """``obs`` with its readings as float64 arrays and bool contact flags (ValueError,
    TypeError: a reading is not a number)."""
    arrays = {}
    for name in (*_OBSERVATION_ARRAYS, "in_contact"):
        value = getattr(obs, name)
        if value.dtype.kind not in _NUMERIC_KINDS:
            raise TypeError(f"{name} of dtype {value.dtype} is no reading")
        arrays[name] = np.asarray(value, dtype=bool if name == "in_contact" else float)
    return replace(obs, **arrays)


def _checked_observation(obs: Observation, nq: int, nf: int) -> Observation | None:
    """``obs`` if its shapes are right, every reading that should be a number is one and the
    tracked pose has a rotation block (:func:`handctl.controller.kernels.observation_ok`: a singular
    rotation would make NaN in the pose filter); readings of other dtypes than float64 (and bool
    contact flags) converted first. None: refused."""
    try:
        q, c, T = obs.q, obs.in_contact, obs.T_world_object
        dq, p, n, f = obs.dq, obs.p_world_contact, obs.n_world_contact, obs.f_normal
        if (
            q.shape != (nq,)
            or dq.shape != (nq,)
            or c.shape != (nf,)
            or p.shape != (nf, 3)
            or n.shape != (nf, 3)
            or f.shape != (nf,)
            or T.shape != (4, 4)
        ):
            return None
        # identity: numpy keeps one instance of each builtin dtype (any other, e.g. a swapped
        # byte order, is converted, which is right for every numeric dtype)
        if not (
            q.dtype is _FLOAT
            and dq.dtype is _FLOAT
            and p.dtype is _FLOAT
            and n.dtype is _FLOAT
            and f.dtype is _FLOAT
            and T.dtype is _FLOAT
            and c.dtype is _BOOL
        ):
            obs = _as_float_observation(obs)
            q, c, T = obs.q, obs.in_contact, obs.T_world_object
            dq, p, n, f = obs.dq, obs.p_world_contact, obs.n_world_contact, obs.f_normal
        if kernels.observation_ok(float(obs.t), q, dq, f, c, p, n, T):
            return obs
        return None
    except (TypeError, ValueError, AttributeError):
        return None


_EYE4 = np.eye(4)
_NO_DIRECTIONS = np.zeros((0, 3))  # what the kernels read of the plan when no direction is used


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4, 4)."""
    out = _EYE4.copy()
    R = T[:3, :3].T
    out[:3, :3] = R
    out[:3, 3] = -R @ T[:3, 3]
    return out


class LocalManipulationController:
    """The composite position/force controller with inverse hand kinematics.

    hand: the hand model (its ``T_world_base`` is the plant's mount).
    dt: control period [s].
    planner: force planner with ``plan(p_world_contact (k, 3), f_ext (3,))`` returning an object
        with ``magnitudes (k,)``, ``directions (k, 3)`` and ``status``; by default the centroid
        planner of :mod:`handctl.forces` (closed form while no bound is active, its persistent
        OSQP workspace otherwise).
    q_rest: rest posture (nq,) [rad] the null space pulls towards (the grasp configuration).
    The cycle's per-finger passes are the compiled kernels of :mod:`handctl.controller.kernels`
    (numba):
    contact estimation, the force set-points, the control law and the inverse kinematics;
    Pinocchio the kinematics, the planner its plan.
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
        self.params = params or ControlParams()
        if planner is None:
            from handctl.forces import CentroidForcePlanner, CentroidParams

            p = self.params
            # closed form while no force bound is active (exact), the persistent OSQP
            # workspace when one is (OSQP's polish then has an active set to work on)
            planner = CentroidForcePlanner(
                CentroidParams(f_min=p.f_min, f_max=p.f_max, f_nominal=p.f_nominal),
                solver="closed-form",
            )
        self.planner = planner
        self._handoff_planner = copy.deepcopy(planner)  # its own workspace for nc + 1 contacts
        self.handoff: tuple[int, float] | None = None
        self.cfg = hand.configuration()
        nf = len(hand.finger_names)
        self.nf = nf
        self.roles = np.zeros(nf, dtype=int)
        self.q_rest = hand.neutral() if q_rest is None else hand.check_q(q_rest, "q_rest").copy()
        self.estimator = ContactEstimator(hand.tip_radii, self.dt, self.params.estimator)
        self.pose_filter = make_pose_filter(self.dt, self.params.estimator)
        self._pose_filter_predicts = not isinstance(self.pose_filter, PoseFilter)
        self.held_motion = HeldContactMotion()
        self.slip = SlipMonitor(nf, self.dt, self.params.slip)
        self.f_ext = self.params.mass_estimate * np.asarray(self.params.gravity_world, float)
        self.f_desired = np.zeros(nf)
        self.f_normal_setpoint = np.zeros(nf)  # what the normal sensor should read [N]
        self.force_error_prev = np.zeros(nf)
        self.tangent_velocity = np.zeros((nf, 3))
        self.T_target: np.ndarray | None = None
        self.T_target_prev: np.ndarray | None = None
        self._T_obj_prev: np.ndarray | None = None
        self._ff_twist_prev: np.ndarray | None = None  # the target's last twist (the lead)
        self._touching_prev = np.zeros(nf, dtype=bool)  # reported and believed, last cycle
        self.active_force = self.params.f_active  # [N], a schedule may ramp it
        self.q_cmd: np.ndarray | None = None
        self.stats = {"rejected_observations": 0, "lost_contacts": 0, "plan_status": {}}
        self.last_record: CycleRecord | None = None
        self._tip_ids = [int(f) for f in hand.tip_frame_ids]
        # the kernels' buffers (the controller's own: nobody else holds them) and constants
        self._work = {
            "held_rows": np.zeros(nf, dtype=np.int64),
            "points": np.zeros((nf, 3)),
            "passive": np.zeros(nf, dtype=np.int64),
            "engaged": np.zeros(nf, dtype=bool),
            "engaged_prev": np.zeros(nf, dtype=bool),
            "f_planned": np.zeros(nf),
            "directions": np.zeros((nf, 3)),
            "dp": np.zeros((nf, 3)),
            "M": np.eye(4),
        }
        # Coupled mode: the IK solves over the actuated coordinates q_a (q = C q_a + q0), with
        # the contact Jacobians through C and the actuated limits (the joint limits on q); the
        # commands stay full q vectors, exactly on the coupling. Without couplings, the full q.
        self._coupled = hand.coupled
        self._q_a: np.ndarray | None = None  # the commanded q_a (coupled mode) ...
        self._q_a_of: np.ndarray | None = None  # ... and the q_cmd it gave
        if self._coupled:
            self._ik_index = hand.finger_a_index
            self._ik_lower, self._ik_upper = hand.lower_a, hand.upper_a
        else:
            self._ik_index = hand.finger_v_index
            self._ik_lower, self._ik_upper = hand.lower, hand.upper
        self._gains_of = None
        self._control_gains()
        self.profile = False
        self.timing_ns: dict[str, list[int]] = {name: [] for name in PHASES}

    # -- setup ------------------------------------------------------------------------------

    def reset(self, q_cmd: np.ndarray, T_target: np.ndarray | None = None) -> None:
        """Start from joint targets ``q_cmd`` (nq,) [rad] (in coupled mode: the nearest the
        coupled hand can take, :meth:`HandModel.coupled_clamp`); the object target pose (4, 4)."""
        if self._coupled:
            self._q_a = np.clip(self.hand.actuated_q(q_cmd), self._ik_lower, self._ik_upper)
            self.q_cmd = self._q_a_of = self.hand.full_q(self._q_a)
        else:
            self.q_cmd = self.hand.clamp(q_cmd)
        self.estimator.reset()
        self.pose_filter.reset()
        self.held_motion.reset()
        self.slip.reset()
        self._touching_prev[:] = False
        self.force_error_prev[:] = 0.0
        self.tangent_velocity[:] = 0.0
        self.T_target = None if T_target is None else np.array(T_target, dtype=float)
        self.T_target_prev = None
        self._ff_twist_prev = None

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

    def set_approach(self, finger: str, n_world: np.ndarray) -> None:
        """The direction (3,) (object to finger) along which ``finger`` seeks a contact it lacks."""
        n = np.asarray(n_world, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise ControlError(f"approach normal must be a finite non-zero (3,), got {n!r}")
        self.estimator.n_last[self.hand.finger_index(finger)] = n / np.linalg.norm(n)

    @property
    def T_object(self) -> np.ndarray | None:
        """The filtered object pose estimate (4, 4)."""
        return self.pose_filter.T

    # -- the cycle --------------------------------------------------------------------------

    def step(self, obs: Observation) -> Command:
        """One control cycle: an observation in, joint targets out."""
        if self.q_cmd is None:
            raise ControlError("call reset(q_cmd) before step()")
        clock = time.perf_counter_ns
        t0 = clock()
        checked = _checked_observation(obs, self.hand.nq, self.nf)
        if checked is None:
            self.stats["rejected_observations"] += 1
            log.warning("observation at t=%r rejected (non-finite, wrong shape or type)", obs.t)
            return Command(self.q_cmd.copy())
        obs = checked
        p = self.params
        cfg = self.cfg
        cfg.update(obs.q)
        H = cfg.tip_transforms()
        centres = H[:, :3, 3]
        t1 = clock()

        # -- contact and pose estimates; who holds, who is planned ---------------------------
        est = self.estimator
        p_world_prev, n_world_prev = est.p_world, est.n_world  # the fold makes new arrays
        est.fold(
            H[:, :3, :3],
            centres,
            obs.in_contact,
            obs.p_world_contact,
            obs.n_world_contact,
            obs.f_normal,
        )
        buf = self._work
        # two masks in turn: last cycle's engaged fingers, and this cycle's (written now)
        engaged_prev, engaged = buf["engaged"], buf["engaged_prev"]
        buf["engaged"], buf["engaged_prev"] = engaged, engaged_prev
        f_planned, directions = buf["f_planned"], buf["directions"]
        passive_points = np.empty((self.nf, 3))  # new: the planner may keep its input
        k, m, n_engaged, lost = kernels.contact_sets(
            self.roles,
            est.was_valid,
            est.valid,
            est.p_world,
            est.n_world,
            centres,
            self.active_force,
            buf["held_rows"],
            buf["points"],
            buf["passive"],
            passive_points,
            engaged,
            f_planned,
            directions,
        )
        self.stats["lost_contacts"] += lost
        self._T_obj_prev = None if self.pose_filter.T is None else self.pose_filter.T.copy()
        motion = self._object_motion(H, p_world_prev, n_world_prev, obs.in_contact, est.valid)
        T_obj = self.pose_filter.update(obs.T_world_object, motion)
        if self.T_target is None:
            self.T_target = T_obj.copy()
        # contact Jacobians of every finger that holds or seeks: at the contact, else the pad
        held_rows = buf["held_rows"][:k]
        J_held = cfg.contact_jacobians(buf["points"][:k], held_rows)  # (k, 3, w)
        if self._coupled:  # over the actuated coordinates (the force gains' compliance, the IK)
            J_held = self.hand.actuated_blocks(J_held, held_rows)  # (k, 3, wa)
        t2 = clock()

        # -- force plan over the passive contacts (the active finger gets zero) --------------
        status = "none"
        if m >= 2:
            passive = buf["passive"][:m]
            f_ext = self.f_ext + self.slip.load  # the load slip revealed (0 until it does)
            plan = self.planner.plan(passive_points[:m], f_ext, check=False)
            status = plan.status
            self.stats["plan_status"][status] = self.stats["plan_status"].get(status, 0) + 1
            centroid = p.force_direction == "centroid"
            kernels.apply_plan(
                passive,
                plan.magnitudes,
                plan.directions if centroid else _NO_DIRECTIONS,
                centroid,
                f_planned,
                directions,
            )
            if self.handoff is not None and engaged[self.handoff[0]]:
                i, weight = self.handoff
                hold = self._handoff_planner.plan(
                    kernels.handoff_points(est.p_world, passive, i), f_ext, check=False
                )
                kernels.blend_handoff(
                    passive,
                    i,
                    weight,
                    hold.magnitudes,
                    hold.directions if centroid else _NO_DIRECTIONS,
                    self.active_force,
                    centroid,
                    f_planned,
                    directions,
                )
        if p.slip.enabled:
            self._answer_slip(
                T_obj, est, buf["passive"][:m] if m >= 2 else (), f_planned, directions
            )
        t3 = clock()

        # -- control law: force set-points' slew limit, force PI, position law (eq. 1) -------
        nf = self.nf
        f_desired, setpoint, err = np.empty(nf), np.empty(nf), np.empty(nf)
        dp = buf["dp"]
        T_target, T_prev, T_obj_prev = self.T_target, self.T_target_prev, self._T_obj_prev
        # the feedforward's lead (the twist's change of the last cycle: state, so taken only
        # when a finger is engaged, the cycles whose law reads it)
        F_lead = None
        if n_engaged and p.feedforward and p.feedforward_lead > 0 and T_prev is not None:
            F = np.empty((4, 4))
            kernels.target_motion(T_target, T_prev, F)
            F_lead = self._lead(F)
        args = [
            self.roles,
            est.valid,
            engaged,
            engaged_prev,
            held_rows,
            J_held,
            directions,
            est.n_world,
            f_planned,
            self.f_desired,
            est.force,
            self.force_error_prev,
            self.f_normal_setpoint,
            est.p_world,
            self.tangent_velocity,
            est.n_last,
            T_target,
            T_obj,
            _EYE4 if T_prev is None else T_prev,
            _EYE4 if T_obj_prev is None else T_obj_prev,
            T_prev is not None,
            T_obj_prev is not None,
            _EYE4 if F_lead is None else F_lead,
            F_lead is not None,
            self._slip_gains(),
            f_desired,
            setpoint,
            err,
            dp,
            buf["M"],
            False,  # given_M: the kernel computes eq. (1)'s pose error
        ]
        if kernels.control_law(*args):  # rare: a large rotation error, clip its angle
            M = buf["M"]
            rotation = pin.log3(M[:3, :3])
            M[:3, :3] = pin.exp3(rotation * (p.max_pose_error[1] / np.linalg.norm(rotation)))
            args[-1] = True  # given_M
            kernels.control_law(*args)
        self.f_desired, self.f_normal_setpoint, self.force_error_prev = f_desired, setpoint, err
        self.T_target_prev = T_target.copy()
        t4 = clock()

        # -- inverse kinematics --------------------------------------------------------------
        if k:
            self._ik(held_rows, dp, J_held)
        return self._finish(obs.t, status, (t0, t1, t2, t3, t4, clock()))

    def _finish(self, t: float, status, stamps) -> Command:
        """The end of a cycle: its record, the phases' times when profiling
        (``stamps``: the clock at each phase's start and the cycle's end), the command."""
        self.last_record = CycleRecord(t, status)
        if self.profile:
            for name, a, b in zip(PHASES, stamps[:-1], stamps[1:], strict=True):
                self.timing_ns[name].append(b - a)
        return Command(self.q_cmd.copy())

    def _control_gains(self) -> np.ndarray:
        """The constants of :func:`handctl.controller.kernels.control_law` (rebuilt if ``params`` is
        replaced), and of the IK in ``_ik_gains``."""
        p = self.params
        if self._gains_of is not p:
            dt = self.dt
            values = {
                "step_f": p.max_force_rate * dt,
                "contact_compliance": p.contact_compliance,
                "servo_stiffness": p.servo_stiffness,
                "kp_force": p.kp_force,
                "ki_dt": p.ki_force * dt,
                "dt": dt,
                "approach_step": p.approach_speed * dt,
                "max_step": p.max_contact_step,
                "kp_dt": p.kp_position * dt,
                "kd": p.kd_position,
                "max_translation": p.max_pose_error[0],
                "cos_max_rotation": float(np.cos(p.max_pose_error[1])),
                "feedforward": 1.0 if p.feedforward else 0.0,
                "feedforward_active": 1.0 if p.feedforward_active else 0.0,
            }
            self._gains = np.array([values[name] for name in kernels.CONTROL_GAINS])
            self._ik_gains = np.array(
                [
                    p.ik_damping**2,
                    p.posture_gain * dt,
                    p.max_joint_step,
                    1.0 if p.ik_joint_limits else 0.0,
                ]
            )
            self._gains_of = p
        return self._gains

    def set_handoff(self, finger: str | None, weight: float = 0.0) -> None:
        """Blend an active finger's force between holding and released.

        While set, the plan that holds the object with ``finger`` among the passive fingers and
        the plan without it are blended: ``weight`` 0 is holding, 1 is released (the active
        finger's light touch). A gait ramps the weight to hand the load over smoothly; the
        finger must be the active one. ``None`` ends the handoff.
        """
        if finger is None:
            self.handoff = None
            return
        if not 0.0 <= weight <= 1.0:
            raise ControlError(f"handoff weight must be in [0, 1], got {weight!r}")
        i = self.hand.finger_index(finger)
        if self.roles[i] != ACTIVE:
            raise ControlError(f"handoff finger {finger!r} must be the active finger")
        self.handoff = (i, float(weight))

    def _answer_slip(self, T_obj, est, passive, f_planned, directions) -> None:
        """Watch the passive contacts for slip over the tracked object and raise the grip of
        the plan (``f_planned`` (nf,), in place) by the factor the monitor asks for."""
        held = (self.roles == PASSIVE) & est.valid
        grip = self.slip.update(T_obj, est.p_world, held)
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
                    f_planned,
                    directions,
                )
            f_limit = p.f_max if p.slip.f_limit is None else p.slip.f_limit
            raise_grip(f_planned, directions, passive, grip, p.f_nominal, f_limit)

    def _slip_gains(self) -> np.ndarray:
        """The control law's constants, with the force set-points' slew limit raised to
        ``SlipParams.force_rate`` while a contact slips (the raised grip arrives in time)."""
        gains = self._control_gains()
        rate = self.params.slip.force_rate
        if rate is not None and self.params.slip.enabled and self.slip.slipping.any():
            gains = gains.copy()
            gains[0] = max(gains[0], rate * self.dt)
        return gains

    def _lead(self, F: np.ndarray) -> np.ndarray:
        """The target's motion ``F`` (4, 4) of the last cycle led by ``feedforward_lead``."""
        xi = pin.log6(F).vector
        xi_prev = xi if self._ff_twist_prev is None else self._ff_twist_prev
        self._ff_twist_prev = xi
        return pin.exp6(xi + (self.params.feedforward_lead / self.dt) * (xi - xi_prev)).homogeneous

    def _object_motion(self, H, p_world_prev, n_world_prev, in_contact, valid):
        """The object's motion (4, 4) over the last cycle the pose filter predicts with: as the
        holding fingertips measured it (``pose_prediction="fingers"``), else as the feedforward
        commanded it (the target's); None if neither is known or the filter takes no motion
        (the low-pass).

        H: the fingertip transforms now (nf, 4, 4); p_world_prev, n_world_prev: the contact
        estimates of the last cycle (nf, 3); in_contact: this cycle's tactile flags, valid: the
        contacts' validity after this cycle's estimate (nf,). (The fingertips' fit is
        :class:`~handctl.controller.estimation.HeldContactMotion`.)
        """
        touching = in_contact & valid  # reported and believed
        motion = None
        if self._pose_filter_predicts:
            if self.params.estimator.pose_prediction == "fingers":
                # passive, and touching by the tactile sensor at both ends of the cycle (a
                # bridged dropout's contact estimate is stale)
                held_both = self._touching_prev & touching & (self.roles == PASSIVE)
                motion = self.held_motion.update(H, p_world_prev, n_world_prev, held_both)
            if motion is None and self.T_target is not None and self.T_target_prev is not None:
                motion = self.T_target @ _rigid_inverse(self.T_target_prev)
        self._touching_prev = touching
        return motion

    @property
    def _q_rest_a(self) -> np.ndarray:
        """The rest posture's actuated coordinates (coupled mode), cached per q_rest."""
        if getattr(self, "_rest_a_of", None) is not self.q_rest:
            self._rest_a = self.hand.actuated_q(self.q_rest)
            self._rest_a_of = self.q_rest
        return self._rest_a

    @property
    def _q_cmd_a(self) -> np.ndarray:
        """The commanded actuated coordinates (coupled mode): the IK's own, or, if ``q_cmd`` was
        replaced from outside since, the nearest to it within the actuated limits."""
        if self._q_a_of is not self.q_cmd:
            self._q_a = np.clip(self.hand.actuated_q(self.q_cmd), self._ik_lower, self._ik_upper)
            self._q_a_of = self.q_cmd
        return self._q_a

    def _set_ik_result(self, q_new: np.ndarray) -> None:
        """The IK's new coordinates (full q, or q_a in coupled mode) as the joint targets."""
        if self._coupled:
            self._q_a = q_new
            self.q_cmd = self._q_a_of = self.hand.full_q(q_new)
        else:
            self.q_cmd = q_new

    def _ik(self, rows: np.ndarray, dp: np.ndarray, J: np.ndarray) -> None:
        """Joint targets moved by the steps that realise the contact displacements ``dp`` (nf, 3)
        [m] of the fingers ``rows`` (k,) (:func:`handctl.controller.kernels.inverse_kinematics`).

        J: their contact Jacobians (k, 3, w) (layout of ``HandConfiguration.contact_jacobians``;
        in coupled mode through C, (k, 3, wa), and the step is taken over q_a).
        """
        q_ik, rest = (self._q_cmd_a, self._q_rest_a) if self._coupled else (self.q_cmd, self.q_rest)
        q_new = np.empty(q_ik.shape[0])
        kernels.inverse_kinematics(
            rows,
            dp,
            J,
            self._ik_index,
            q_ik,
            rest,
            self._ik_lower,
            self._ik_upper,
            self._ik_gains,
            q_new,
        )
        self._set_ik_result(q_new)
