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
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import pinocchio as pin

from handctl.errors import ControlError, ParameterError
from handctl.estimation import ContactEstimator, EstimatorParams, PoseFilter
from handctl.hand import HandModel
from handctl.plant import Command, Observation

log = logging.getLogger(__name__)


class Role(IntEnum):
    FREE = 0
    PASSIVE = 1
    ACTIVE = 2


@dataclass(frozen=True)
class ControlParams:
    """Gains and limits of the local manipulation controller.

    kp_position: gain of the contact position error of eq. (1) [1/s].
    kp_force: proportional gain of the force PI [m/N].
    ki_force: integral gain of the force PI [m/(N s)].
    f_nominal: nominal grip force per passive contact [N].
    f_min, f_max: bounds of a passive contact's planned force [N].
    f_active: normal force of the active (exploring) finger [N] (paper: 0.1).
    mass_estimate: the object mass the force planner compensates [kg] (an estimate, small).
    gravity_world: gravity (3,) [m/s^2] in the world frame (known from the hand's mount).
    force_direction: ``"centroid"`` (the paper: towards the contacts' centroid) or
        ``"normal"`` (along the estimated contact normal).
    ik_damping: damping of the least-squares inverse kinematics [m].
    posture_gain: null-space pull towards the rest posture [1/s].
    max_joint_step: largest change of a joint target per cycle [rad].
    max_contact_step: largest effective contact displacement per cycle [m].
    approach_speed: speed of a finger re-approaching a lost contact along its last normal [m/s].
    max_pose_error: the pose error fed to eq. (1) is clipped to this translation [m] and
        rotation [rad] (a large error is corrected over several cycles).
    """

    kp_position: float = 8.0
    kp_force: float = 0.0015
    ki_force: float = 0.03
    f_nominal: float = 1.0
    f_min: float = 0.3
    f_max: float = 3.0
    f_active: float = 0.1
    mass_estimate: float = 0.03
    gravity_world: tuple[float, float, float] = (0.0, 0.0, -9.81)
    force_direction: str = "centroid"
    ik_damping: float = 0.005
    posture_gain: float = 0.5
    max_joint_step: float = 0.02
    max_contact_step: float = 0.002
    approach_speed: float = 0.02
    max_pose_error: tuple[float, float] = (0.005, 0.1)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)

    def __post_init__(self):
        if self.force_direction not in ("centroid", "normal"):
            raise ParameterError(
                f"force_direction must be 'centroid' or 'normal', got {self.force_direction!r}"
            )
        for name in (
            "kp_position",
            "kp_force",
            "ki_force",
            "f_active",
            "mass_estimate",
            "ik_damping",
            "posture_gain",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ParameterError(f"ControlParams.{name} must be finite and >= 0, got {value!r}")
        for name in ("max_joint_step", "max_contact_step", "approach_speed"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ParameterError(f"ControlParams.{name} must be > 0, got {value!r}")
        if not 0 <= self.f_min <= self.f_nominal <= self.f_max:
            raise ParameterError(
                "ControlParams needs 0 <= f_min <= f_nominal <= f_max, got "
                f"{self.f_min}, {self.f_nominal}, {self.f_max}"
            )


@dataclass
class CycleRecord:
    """What one cycle decided, for the log (arrays per finger, order of ``hand.finger_names``)."""

    t: float
    ok: bool
    f_desired: np.ndarray
    f_measured: np.ndarray
    p_world_contact: np.ndarray
    valid: np.ndarray
    plan_status: str
    T_world_object: np.ndarray
    q_target: np.ndarray


class LocalManipulationController:
    """The composite position/force controller with inverse hand kinematics.

    hand: the hand model (its ``T_world_base`` is the plant's mount).
    dt: control period [s].
    planner: force planner with ``plan(p_world_contact (k, 3), f_ext (3,))`` returning an object
        with ``magnitudes (k,)``, ``directions (k, 3)`` and ``status``; the centroid planner of
        :mod:`handctl.forces` by default.
    q_rest: rest posture (nq,) [rad] the null space pulls towards (the grasp configuration).
    """

    def __init__(
        self,
        hand: HandModel,
        dt: float,
        params: ControlParams | None = None,
        planner=None,
        q_rest: np.ndarray | None = None,
    ):
        if not np.isfinite(dt) or dt <= 0:
            raise ControlError(f"control period dt must be > 0 [s], got {dt!r}")
        self.hand = hand
        self.dt = float(dt)
        self.params = params or ControlParams()
        if planner is None:
            from handctl.forces import CentroidForcePlanner, CentroidParams

            p = self.params
            planner = CentroidForcePlanner(
                CentroidParams(f_min=p.f_min, f_max=p.f_max, f_nominal=p.f_nominal)
            )
        self.planner = planner
        self.cfg = hand.configuration()
        nf = len(hand.finger_names)
        self.nf = nf
        self.roles = np.zeros(nf, dtype=int)
        self.q_rest = hand.neutral() if q_rest is None else hand.check_q(q_rest, "q_rest").copy()
        self.estimator = ContactEstimator(hand.tip_radii, self.dt, self.params.estimator)
        self.pose_filter = PoseFilter(self.dt, self.params.estimator.pose_tau)
        self.f_ext = self.params.mass_estimate * np.asarray(self.params.gravity_world, float)
        self.f_desired = np.zeros(nf)
        self.force_error_prev = np.zeros(nf)
        self.tangent_velocity = np.zeros((nf, 3))
        self.T_target: np.ndarray | None = None
        self.T_target_prev: np.ndarray | None = None
        self.q_cmd: np.ndarray | None = None
        self.stats = {"rejected_observations": 0, "lost_contacts": 0, "plan_relaxed": 0}
        self.last_record: CycleRecord | None = None
        self._all = np.arange(nf)

    # -- setup ------------------------------------------------------------------------------

    def reset(self, q_cmd: np.ndarray, T_target: np.ndarray | None = None) -> None:
        """Start from joint targets ``q_cmd`` (nq,) [rad]; the object target pose (4, 4)."""
        self.q_cmd = self.hand.clamp(q_cmd)
        self.estimator.reset()
        self.pose_filter.reset()
        self.force_error_prev[:] = 0.0
        self.tangent_velocity[:] = 0.0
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
        T = np.asarray(T_world_object, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ControlError(f"target pose must be a finite (4, 4) transform, got {T.shape}")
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
        if not obs.is_finite() or obs.q.shape != (self.hand.nq,):
            self.stats["rejected_observations"] += 1
            log.warning("observation at t=%.3f rejected (non-finite or wrong shape)", obs.t)
            return Command(self.q_cmd.copy())
        p = self.params
        cfg = self.cfg
        cfg.update(obs.q)
        cfg._frames()
        oMf = cfg.data.oMf
        rotations = np.array([oMf[int(f)].rotation for f in self.hand.tip_frame_ids])
        centres = np.array([oMf[int(f)].translation for f in self.hand.tip_frame_ids])
        was_valid = self.estimator.valid.copy()
        self.estimator.update(
            rotations,
            centres,
            obs.in_contact,
            obs.p_world_contact,
            obs.n_world_contact,
            obs.f_normal,
        )
        est = self.estimator
        lost = was_valid & ~est.valid & (self.roles != Role.FREE)
        self.stats["lost_contacts"] += int(np.count_nonzero(lost))
        T_obj = self.pose_filter.update(obs.T_world_object)
        if self.T_target is None:
            self.T_target = T_obj.copy()

        roles = self.roles
        engaged = est.valid & (roles != Role.FREE)
        passive = np.flatnonzero(est.valid & (roles == Role.PASSIVE))

        # -- force plan over the passive contacts (the active finger gets zero) -----------------
        directions = np.zeros((self.nf, 3))
        self.f_desired[:] = 0.0
        status = "none"
        if len(passive) >= 2:
            plan = self.planner.plan(est.p_world[passive], self.f_ext)
            status = plan.status
            if status != "optimal":
                self.stats["plan_relaxed"] += 1
            self.f_desired[passive] = plan.magnitudes
            directions[passive] = plan.directions
        active = np.flatnonzero(engaged & (roles == Role.ACTIVE))
        self.f_desired[active] = p.f_active
        into = -est.n_world  # unit, into the object (NaN where no contact)
        if p.force_direction == "normal" or len(passive) < 2:
            directions[passive] = into[passive]
        directions[active] = into[active]

        # -- effective contact displacement -------------------------------------------------
        dp = np.zeros((self.nf, 3))
        rows = np.flatnonzero(engaged)
        if len(rows):
            # force PI (velocity form) along the planned direction, error on the normal reading:
            # the normal sensor sees the planned force's normal component.
            cos = np.einsum("ij,ij->i", directions[rows], into[rows])
            f_expected = self.f_desired[rows] * np.clip(cos, 0.2, 1.0)
            err = f_expected - est.force[rows]
            d_push = p.kp_force * (err - self.force_error_prev[rows]) + p.ki_force * self.dt * err
            self.force_error_prev[rows] = err
            dp[rows] = directions[rows] * d_push[:, None]
            # position part: eq. (1) closed on the tracked pose, P gain, plus the feedforward of
            # the target's own motion; only in the plane orthogonal to the force direction.
            M = self._pose_error(T_obj)
            p_now = est.p_world[rows]
            e_pos = p_now @ M[:3, :3].T + M[:3, 3] - p_now
            dp_pos = p.kp_position * self.dt * e_pos
            if self.T_target_prev is not None:
                F = self.T_target @ np.linalg.inv(self.T_target_prev)
                dp_pos += p_now @ F[:3, :3].T + F[:3, 3] - p_now
            is_active = roles[rows] == Role.ACTIVE
            dp_pos[is_active] = self.tangent_velocity[rows[is_active]] * self.dt
            u = directions[rows]
            dp_pos -= u * np.einsum("ij,ij->i", dp_pos, u)[:, None]
            dp[rows] += dp_pos
            self.force_error_prev[~engaged] = 0.0
        # lost or not yet made contacts of engaged roles: approach along the last normal
        seeking = np.flatnonzero(~est.valid & (roles != Role.FREE))
        for i in seeking:
            n_last = est.n_last[i]
            if np.linalg.norm(n_last) > 0.5:
                dp[i] = -n_last * p.approach_speed * self.dt
        step = np.linalg.norm(dp, axis=1)
        too_far = step > p.max_contact_step
        dp[too_far] *= (p.max_contact_step / step[too_far])[:, None]
        self.T_target_prev = self.T_target.copy()

        # -- inverse kinematics -------------------------------------------------------------
        moving = np.flatnonzero(np.linalg.norm(dp, axis=1) > 0) if len(rows) or len(seeking) else []
        if len(moving):
            self._ik(moving, dp[moving], est, centres)
        record = CycleRecord(
            t=obs.t,
            ok=True,
            f_desired=self.f_desired.copy(),
            f_measured=est.force.copy(),
            p_world_contact=est.p_world.copy(),
            valid=est.valid.copy(),
            plan_status=status,
            T_world_object=T_obj.copy(),
            q_target=self.q_cmd.copy(),
        )
        self.last_record = record
        return Command(self.q_cmd.copy())

    def _pose_error(self, T_obj: np.ndarray) -> np.ndarray:
        """``O' O^-1`` clipped to ``max_pose_error``: the rigid motion eq. (1) asks for."""
        M = self.T_target @ np.linalg.inv(T_obj)
        max_t, max_r = self.params.max_pose_error
        w = pin.log3(M[:3, :3])
        angle = np.linalg.norm(w)
        if angle > max_r:
            M[:3, :3] = pin.exp3(w * (max_r / angle))
        # the translation part of M moves the origin; clip the object's centre displacement
        c = T_obj[:3, 3]
        shift = M[:3, :3] @ c + M[:3, 3] - c
        n = np.linalg.norm(shift)
        if n > max_t:
            M[:3, 3] -= shift * (1 - max_t / n)
        return M

    def _ik(self, rows: np.ndarray, dp: np.ndarray, est, centres: np.ndarray) -> None:
        """Joint target steps realising contact displacements ``dp`` (k, 3) of fingers ``rows``."""
        p = self.params
        points = np.where(est.valid[rows, None], est.p_world[rows], centres[rows])
        J, _ = self.cfg.contact_kinematics(points, rows)  # (k, 3, w)
        JT = J.transpose(0, 2, 1)
        A = J @ JT + (p.ik_damping**2) * np.eye(3)
        idx = self.hand.finger_v_index[rows]  # (k, w), padded with nv
        nv = self.hand.nv
        q_ext = np.append(self.q_cmd, 0.0)
        rest_ext = np.append(self.q_rest, 0.0)
        x = np.linalg.solve(A, dp[:, :, None])  # (k, 3, 1)
        dq = (JT @ x)[..., 0]  # (k, w)
        # posture in the null space of each finger's contact Jacobian
        pinv = JT @ np.linalg.inv(A)  # (k, w, 3)
        N = np.eye(idx.shape[1]) - pinv @ J
        dq_posture = p.posture_gain * self.dt * (rest_ext[idx] - q_ext[idx])
        dq += (N @ dq_posture[:, :, None])[..., 0]
        dq = np.clip(dq, -p.max_joint_step, p.max_joint_step)
        q_ext[idx] += np.where(idx < nv, dq, 0.0)
        self.q_cmd = np.clip(q_ext[:nv], self.hand.lower, self.hand.upper)
