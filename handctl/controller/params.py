"""The gains and limits of the local manipulation controller (:class:`ControlParams`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from handctl import validation as check
from handctl.controller.estimation import EstimatorParams
from handctl.controller.slip import SlipParams
from handctl.errors import ParameterError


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
