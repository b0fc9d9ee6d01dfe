"""Filters between the noisy sensors and the controller: contacts on the fingertip, object pose.

The paper's noise (3 mm on contact positions, a tenth of the object's radius and about half a
fingertip radius) is far too large to feed the control law unfiltered. Two facts help:

- The contact lies on the fingertip's pad, a sphere of known radius whose centre the joint
  encoders place precisely. So the contact is estimated as a *direction on the pad*, in the tip
  frame, where it moves only as slowly as the finger rolls; the precise kinematics map it back to
  the world. The normal follows from the same direction (a sphere's normal is radial).
- The object moves as the fingertips that hold it move (where they do not slip), and those the
  encoders measure precisely: the tracked pose goes through a Kalman filter
  (:class:`~handctl.controller.pose.PoseKalmanFilter`) that predicts the object's motion with
  the holding fingertips' (:class:`~handctl.controller.held_motion.HeldContactMotion`), or with
  the target's, which the controller commands, and corrects it with the tracker's reading by
  the gains of the tracker's noise model (the stage: :mod:`handctl.controller.tracking`).

The contact and force filters are first-order low-passes with time constant ``tau`` [s] at the
control period ``dt`` [s]: ``x <- x + a (z - x)``, ``a = dt / (tau + dt)`` (and so is the pose
filter :class:`~handctl.controller.pose.PoseFilter`, the one before the Kalman filter).

This module: the filters' parameters (:class:`EstimatorParams`) and the contact estimate
(:class:`ContactEstimator`); the pose filters live in :mod:`handctl.controller.pose`, the
fingertips' fit in :mod:`handctl.controller.held_motion` (their names still import from here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handctl import validation as check
from handctl.controller import kernels
from handctl.errors import ParameterError

#: the pose filters :func:`make_pose_filter` builds (``EstimatorParams.pose_filter``)
POSE_FILTERS = ("kalman", "lowpass")
#: what the Kalman filter predicts the object's motion from (``EstimatorParams.pose_prediction``)
POSE_PREDICTIONS = ("target", "fingers")


@dataclass(frozen=True)
class EstimatorParams:
    """Parameters of the contact and pose filters.

    contact_tau: time constant of the contact direction on the pad [s].
    force_tau: time constant of the normal force [s].
    pose_tau: time constant of the tracked object pose [s] (``pose_filter="lowpass"``).
    position_sigma: contact position noise the fusion assumes [m] (the paper's 3 mm).
    normal_sigma: contact normal noise the fusion assumes [rad].
    dropout_grace: a contact that goes unreported for at most this long is bridged [s].
    pose_filter: ``"kalman"`` (:class:`PoseKalmanFilter`: predicts with the commanded object
        motion, corrects with the tracked pose by the gains of its noise model) or
        ``"lowpass"`` (:class:`PoseFilter`, first order with ``pose_tau``).
    pose_position_sigma: noise of the tracked object position the Kalman filter assumes, per
        axis [m] (the tracker's specification; the paper's 0.5 mm).
    pose_rotation_sigma: noise of the tracked object orientation, per axis [rad] (0.005 rad).
    pose_position_walk: how fast the object's position departs from the commanded motion, as a
        random walk [m/sqrt(s)] (the Kalman filter's process noise).
    pose_rotation_walk: the same for the orientation [rad/sqrt(s)].
    pose_position_accel: random acceleration of that departure [m/s^(3/2)] (0: no velocity
        state, the departure is a pure random walk).
    pose_rotation_accel: the same for the orientation [rad/s^(3/2)].
    pose_prediction: the object's motion over a period the Kalman filter predicts with:
        ``"target"`` (the target's motion, which the feedforward commands) or ``"fingers"``
        (:class:`HeldContactMotion`: the motion the holding fingertips measured through the
        joint encoders; the target's where fewer than three fingers hold).
    """

    contact_tau: float = 0.10
    force_tau: float = 0.03
    pose_tau: float = 0.05
    position_sigma: float = 0.003
    normal_sigma: float = 0.1
    dropout_grace: float = 0.12
    pose_filter: str = "kalman"
    pose_position_sigma: float = 0.0005
    pose_rotation_sigma: float = 0.005
    pose_position_walk: float = 0.0005
    pose_rotation_walk: float = 0.002
    pose_position_accel: float = 0.0
    pose_rotation_accel: float = 0.05
    pose_prediction: str = "fingers"

    def __post_init__(self):
        for name in (
            "contact_tau",
            "force_tau",
            "pose_tau",
            "dropout_grace",
            "pose_position_walk",
            "pose_rotation_walk",
            "pose_position_accel",
            "pose_rotation_accel",
        ):
            check.number("EstimatorParams", name, getattr(self, name))
        sigmas = ("position_sigma", "normal_sigma", "pose_position_sigma", "pose_rotation_sigma")
        for name in sigmas:
            check.number("EstimatorParams", name, getattr(self, name), strict=True)
        if self.pose_prediction not in POSE_PREDICTIONS:
            raise ParameterError(
                f"EstimatorParams.pose_prediction must be one of {', '.join(POSE_PREDICTIONS)}, "
                f"got {self.pose_prediction!r}"
            )
        if self.pose_filter not in POSE_FILTERS:
            raise ParameterError(
                f"EstimatorParams.pose_filter must be one of {', '.join(POSE_FILTERS)}, "
                f"got {self.pose_filter!r}"
            )


def _gain(dt: float, tau: float) -> float:
    return dt / (tau + dt)


class ContactEstimator:
    """Per-finger contact estimates from tactile readings and the fingertip's kinematics.

    radii: pad sphere radius per finger (nf,) [m].
    dt: control period [s].

    State per finger: ``valid`` (a contact is believed to exist), ``u_tip`` (unit direction from
    the pad centre to the contact, in the tip frame), ``force`` (filtered normal force [N]) and
    ``missing`` (how long the sensor has not reported it [s]); the estimates ``p_world``,
    ``n_world`` (NaN where no contact), ``n_last`` (the last believed normal) and ``was_valid``
    (``valid`` before the last update). Each update makes new arrays (callers may keep the last
    ones).
    """

    def __init__(
        self,
        radii: np.ndarray,
        dt: float,
        params: EstimatorParams | None = None,
    ):
        self.params = params or EstimatorParams()
        self.radii = np.asarray(radii, dtype=float)
        self.dt = float(dt)
        nf = len(self.radii)
        self.valid = np.zeros(nf, dtype=bool)
        self.was_valid = np.zeros(nf, dtype=bool)  # ``valid`` before the last update
        self.u_tip = np.zeros((nf, 3))
        self.force = np.zeros(nf)
        self.missing = np.zeros(nf)
        self.p_world = np.full((nf, 3), np.nan)
        self.n_world = np.full((nf, 3), np.nan)
        self.n_last = np.zeros((nf, 3))  # last believed normal, kept after a loss (re-approach)
        r_over_sigma = self.radii / self.params.position_sigma
        self._w_position = r_over_sigma**2  # weight of the position-derived direction
        self._w_normal = 1.0 / self.params.normal_sigma**2
        self._a_contact = _gain(self.dt, self.params.contact_tau)
        self._a_force = _gain(self.dt, self.params.force_tau)
        self._nf = nf
        self._gains = np.array(
            [self._w_normal, self._a_contact, self._a_force, self.dt, self.params.dropout_grace]
        )
        self.lost_events = 0

    def reset(self) -> None:
        self.valid[:] = False
        self.force[:] = 0.0
        self.missing[:] = 0.0
        self.p_world[:] = np.nan
        self.n_world[:] = np.nan

    def update(
        self,
        rotations: np.ndarray,
        centres: np.ndarray,
        in_contact: np.ndarray,
        p_meas: np.ndarray,
        n_meas: np.ndarray,
        f_meas: np.ndarray,
    ) -> None:
        """Fold in one reading.

        rotations: tip frame orientations (nf, 3, 3) (``R_world_tip``).
        centres: pad sphere centres (nf, 3) [m].
        in_contact, p_meas (nf, 3), n_meas (nf, 3), f_meas (nf,): the tactile readings.

        Per finger seen (:func:`handctl.controller.kernels.update_contacts`): ``d = R^T (p - c)``,
        the
        direction ``u = normalise(-w_n R^T n + w_p d / |d|)`` (no direction: no reading);
        ``u_tip <- u`` (fresh) or ``normalise(u_tip + a (u - u_tip))``; the force low-passed
        (fresh: the reading); ``p_world = c + r R u_tip``, ``n_world = -R u_tip``. Unseen: the
        force decays, a short dropout is bridged, a longer one loses the contact.
        """
        self.fold(
            np.asarray(rotations, dtype=float),
            np.asarray(centres, dtype=float),
            np.asarray(in_contact, dtype=bool),
            np.asarray(p_meas, dtype=float),
            np.asarray(n_meas, dtype=float),
            np.asarray(f_meas, dtype=float),
        )

    def fold(self, rotations, centres, in_contact, p_meas, n_meas, f_meas) -> None:
        """:meth:`update` on arrays already of the right dtypes (the controller's hot path):
        float64 (nf, 3, 3), (nf, 3), bool (nf,), (nf, 3), (nf, 3), (nf,). New state arrays every
        cycle (callers may hold the previous ones, e.g. the last valid mask)."""
        nf = self._nf
        empty = np.empty
        valid, u_tip, force, missing = empty(nf, bool), empty((nf, 3)), empty(nf), empty(nf)
        p_world, n_world, n_last = empty((nf, 3)), empty((nf, 3)), empty((nf, 3))
        self.lost_events += kernels.update_contacts(
            rotations,
            centres,
            in_contact,
            p_meas,
            n_meas,
            f_meas,
            self.valid,
            self.u_tip,
            self.force,
            self.missing,
            self.n_last,
            self._w_position,
            self.radii,
            self._gains,
            valid,
            u_tip,
            force,
            missing,
            p_world,
            n_world,
            n_last,
        )
        self.was_valid = self.valid
        self.valid, self.u_tip, self.force, self.missing = valid, u_tip, force, missing
        self.p_world, self.n_world, self.n_last = p_world, n_world, n_last


#: names that lived here before the pose filters and the fingertips' fit had modules of their own
_MOVED = {
    "PoseFilter": "handctl.controller.pose",
    "PoseKalmanFilter": "handctl.controller.pose",
    "make_pose_filter": "handctl.controller.pose",
    "HeldContactMotion": "handctl.controller.held_motion",
    "rigid_fit": "handctl.controller.held_motion",
}


def __getattr__(name: str):
    """``PoseKalmanFilter`` and the others of :data:`_MOVED`, from their modules (imported on
    first use: those modules import this one)."""
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
