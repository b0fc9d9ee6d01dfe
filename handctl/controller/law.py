"""The composite position/force law (Fig. 2; the paper's section III-A/B).

Per engaged finger, the effective contact displacement of one cycle
(:func:`handctl.controller.kernels.control_law`):

- along the planned force direction, the force PI in velocity form on the normal reading, its
  gains scaled by the finger's compliance along that direction (the servos' stiffness seen
  through the contact Jacobian, plus the contact's);
- in the plane orthogonal to it, eq. (1): the contact moved by ``kp dt (O' O^-1 - I)``, the
  pose error clipped to ``max_pose_error``, damped against the object's measured motion
  (``kd_position``), plus the target's own motion as feedforward (led by
  ``feedforward_lead``); the active finger moves by its exploration velocity instead;
- a finger that holds or seeks without a contact approaches along its last normal;

the force set-points slew-limited, each displacement clipped to ``max_contact_step``.
"""

from __future__ import annotations

import numpy as np

from handctl.controller import kernels
from handctl.controller.contact_sets import ContactSets
from handctl.controller.estimation import ContactEstimator
from handctl.controller.params import ControlParams
from handctl.controller.slip import SlipMonitor

_EYE4 = np.eye(4)
_KP_DT = kernels.CONTROL_GAINS.index("kp_dt")
_KD = kernels.CONTROL_GAINS.index("kd")


class CompositeLaw:
    """The law's constants and its state.

    params: the controller's gains; dt: control period [s]; nf: fingers.

    State: ``f_desired`` (nf,) [N] the force set-points after the slew limit,
    ``f_normal_setpoint`` (nf,) [N] what the normal sensor should read, ``force_error_prev``
    (nf,) [N] the PI's last errors; the target's last twist (the feedforward's lead).
    """

    def __init__(self, params: ControlParams, dt: float, nf: int):
        self.params = params
        self.dt = dt
        self.nf = nf
        self.f_desired = np.zeros(nf)
        self.f_normal_setpoint = np.zeros(nf)
        self.force_error_prev = np.zeros(nf)
        self.dp = np.zeros((nf, 3))  # the effective contact displacements [m]
        self._M = np.eye(4)  # eq. (1)'s pose error O' O^-1
        self._twist_prev = np.zeros(6)  # the target's last twist (v, w), if ...
        self._has_twist_prev = False  # ... there was one
        p = params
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

    def reset(self) -> None:
        self.force_error_prev[:] = 0.0
        self._has_twist_prev = False

    def gains(self, slip: SlipMonitor | None = None) -> np.ndarray:
        """The constants of :func:`handctl.controller.kernels.control_law`
        (:data:`~handctl.controller.kernels.CONTROL_GAINS`), with the force set-points' slew
        limit raised to ``SlipParams.force_rate`` while a contact of ``slip`` slips (the raised
        grip arrives in time), and eq. (1)'s gains replaced by
        ``SlipParams.kp_position_after_slip`` / ``kd_position_after_slip`` once slip has been
        seen (for ``cone_after_slip``, if set)."""
        gains = self._gains
        sp = self.params.slip
        if slip is None or not sp.enabled:
            return gains
        rate = sp.force_rate
        if rate is not None and slip.slipping.any():
            gains = gains.copy()
            gains[0] = max(gains[0], rate * self.dt)
        if (
            sp.kp_position_after_slip is not None or sp.kd_position_after_slip is not None
        ) and slip.seen_for(sp.cone_after_slip or 0.0):
            gains = gains.copy()
            if sp.kp_position_after_slip is not None:
                gains[_KP_DT] = sp.kp_position_after_slip * self.dt
            if sp.kd_position_after_slip is not None:
                gains[_KD] = sp.kd_position_after_slip
        return gains

    def lead(self, F: np.ndarray) -> np.ndarray:
        """The target's motion ``F`` (4, 4) of the last cycle led by ``feedforward_lead``: its
        twist plus the lead times the twist's change since the last call
        (:func:`handctl.controller.kernels.lead_motion`)."""
        F_lead = np.empty((4, 4))
        gain = self.params.feedforward_lead / self.dt
        kernels.lead_motion(F, self._twist_prev, self._has_twist_prev, gain, F_lead)
        self._has_twist_prev = True
        return F_lead

    def update(
        self,
        roles: np.ndarray,
        est: ContactEstimator,
        sets: ContactSets,
        J_held: np.ndarray,
        tangent_velocity: np.ndarray,
        T_target: np.ndarray,
        T_target_prev: np.ndarray | None,
        T_object: np.ndarray,
        T_object_prev: np.ndarray | None,
        slip: SlipMonitor,
    ) -> np.ndarray:
        """The effective contact displacements (nf, 3) [m] of one cycle.

        roles (nf,); the contact estimates; the sets and their force set-points; the contact
        Jacobians of the fingers that hold or seek (k, 3, w); the active finger's tangent
        velocity (nf, 3) [m/s]; the target and the object's estimate, now and a cycle ago
        (None if unknown); the slip monitor (the slew limit while a contact slips).
        """
        p, nf = self.params, self.nf
        f_desired, setpoint, err = np.empty(nf), np.empty(nf), np.empty(nf)
        # the feedforward's lead (the twist's change of the last cycle: state, so taken only
        # when a finger is engaged, the cycles whose law reads it)
        F_lead = None
        if (
            sets.n_engaged
            and p.feedforward
            and p.feedforward_lead > 0
            and T_target_prev is not None
        ):
            F = np.empty((4, 4))
            kernels.target_motion(T_target, T_target_prev, F)
            F_lead = self.lead(F)
        args = [
            roles,
            est.valid,
            sets.engaged,
            sets.engaged_prev,
            sets.held,
            J_held,
            sets.directions,
            est.n_world,
            sets.f_planned,
            self.f_desired,
            est.force,
            self.force_error_prev,
            self.f_normal_setpoint,
            est.p_world,
            tangent_velocity,
            est.n_last,
            T_target,
            T_object,
            _EYE4 if T_target_prev is None else T_target_prev,
            _EYE4 if T_object_prev is None else T_object_prev,
            T_target_prev is not None,
            T_object_prev is not None,
            _EYE4 if F_lead is None else F_lead,
            F_lead is not None,
            self.gains(slip),
            f_desired,
            setpoint,
            err,
            self.dp,
            self._M,
            False,  # given_M: the kernel computes eq. (1)'s pose error
        ]
        if kernels.control_law(*args):  # rare: a large rotation error, clip its angle
            M, rotation, R = self._M, np.empty(3), np.empty((3, 3))
            kernels.log3(M[:3, :3], rotation)
            kernels.exp3(rotation * (p.max_pose_error[1] / np.linalg.norm(rotation)), R)
            M[:3, :3] = R
            args[-1] = True  # given_M
            kernels.control_law(*args)
        self.f_desired, self.f_normal_setpoint, self.force_error_prev = f_desired, setpoint, err
        return self.dp
