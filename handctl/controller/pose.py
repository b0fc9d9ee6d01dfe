"""Pose tracking: the object pose the controller believes, from the tracker's noisy reading.

:class:`PoseKalmanFilter` (the default) predicts the object's motion over each period (with the
holding fingertips' measured motion, :class:`~handctl.controller.held_motion.HeldContactMotion`,
or with the target's, which the controller commands) and corrects it with the tracked pose by
the gains of the tracker's noise model; :class:`PoseFilter` is the first-order low-pass before
it (``EstimatorParams.pose_filter``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from handctl.controller import kernels
from handctl.controller.estimation import EstimatorParams, _gain

_EYE3 = np.eye(3)
_EYE4 = np.eye(4)


class PoseFilter:
    """First-order filter of a tracked pose (4, 4) on SE(3) (position and rotation apart)."""

    def __init__(self, dt: float, tau: float):
        self.a = _gain(dt, tau)
        self.T: np.ndarray | None = None

    def reset(self) -> None:
        self.T = None

    def update(self, T_meas: np.ndarray, motion: np.ndarray | None = None) -> np.ndarray:
        """Fold in a tracked pose (4, 4); ``motion`` is ignored (the low-pass has no model)."""
        if self.T is None:
            self.T = np.array(T_meas, dtype=float)
            return self.T
        T, a = self.T, self.a
        x, y, z = T[:3, 3].tolist()
        mx, my, mz = T_meas[:3, 3].tolist()
        T[:3, 3] = (x + a * (mx - x), y + a * (my - y), z + a * (mz - z))
        R = T[:3, :3]
        T[:3, :3] = R @ pin.exp3(a * pin.log3(R.T @ T_meas[:3, :3]))
        return T


class _OffsetCovariance:
    """Covariance of a Kalman filter's (offset, rate) state, shared by three isotropic axes.

    The offset is how far the object is from where the commanded motion alone would have put
    it, its rate how fast that grows. Process model over one period ``dt`` [s]: the offset
    integrates the rate and walks (``walk`` [unit/sqrt(s)]); the rate walks with a random
    acceleration (``accel`` [unit/s^(3/2)]). Measurement: the offset plus white noise
    ``sigma`` [unit]. Plain floats: the covariance does not depend on the data.
    """

    def __init__(self, dt: float, sigma: float, walk: float, accel: float):
        self.dt = dt
        self.r = sigma * sigma
        qa, qw = accel * accel, walk * walk
        self._q00 = qa * dt**3 / 3.0 + qw * dt
        self._q01 = qa * dt * dt / 2.0
        self._q11 = qa * dt
        self.p00 = self.r  # the first reading sets the offset; the rate starts known (rest)
        self.p01 = 0.0
        self.p11 = 0.0

    def reset(self) -> None:
        self.p00, self.p01, self.p11 = self.r, 0.0, 0.0

    def gains(self) -> tuple[float, float]:
        """Predict one period, then correct with one reading: the gains (offset, rate [1/s])."""
        dt = self.dt
        p00 = self.p00 + 2.0 * dt * self.p01 + dt * dt * self.p11 + self._q00
        p01 = self.p01 + dt * self.p11 + self._q01
        p11 = self.p11 + self._q11
        s = p00 + self.r
        k0, k1 = p00 / s, p01 / s
        self.p00 = (1.0 - k0) * p00
        self.p01 = (1.0 - k0) * p01
        self.p11 = p11 - k1 * p01
        return k0, k1


class PoseKalmanFilter:
    """Kalman filter of a tracked object pose (4, 4) that knows the motion it commanded.

    dt: control period [s].
    params: the noise model (``pose_position_sigma``, ``pose_rotation_sigma``: the tracker's
        noise per axis [m], [rad]) and the process model (``pose_*_walk``, ``pose_*_accel``: how
        the object departs from the commanded motion) of :class:`EstimatorParams`.

    Each period the estimate is first moved by ``motion``, the rigid motion (4, 4, world frame)
    the controller commanded the object over the last period, and by the estimated rate of
    departure from it; then corrected towards the tracked pose by the Kalman gains of the
    position and of the orientation (the orientation on SO(3): ``R <- exp(k log(R_meas R^T)) R``).
    Position and orientation are filtered apart, each with one covariance for its three axes
    (isotropic noise). Where the object moves as commanded, the estimate follows it without the
    lag of a low-pass, and the gains only need to follow the departures, which are slow.

    ``T``: the estimate (None before the first reading). ``v_world`` (3,) [m/s] and
    ``w_world`` (3,) [rad/s]: the estimated rates of departure from the commanded motion.
    """

    def __init__(self, dt: float, params: EstimatorParams | None = None):
        p = params or EstimatorParams()
        self.dt = float(dt)
        self.params = p
        self._gains = np.empty(4)  # kp0, kp1, kr0, kr1: the Kalman gains of the period
        self._position = _OffsetCovariance(
            self.dt, p.pose_position_sigma, p.pose_position_walk, p.pose_position_accel
        )
        self._rotation = _OffsetCovariance(
            self.dt, p.pose_rotation_sigma, p.pose_rotation_walk, p.pose_rotation_accel
        )
        self._rates = p.pose_position_accel > 0 or p.pose_rotation_accel > 0
        self.T: np.ndarray | None = None
        self.v_world = np.zeros(3)
        self.w_world = np.zeros(3)

    def reset(self) -> None:
        self.T = None
        self.v_world = np.zeros(3)
        self.w_world = np.zeros(3)
        self._position.reset()
        self._rotation.reset()

    @property
    def position_variance(self) -> float:
        """The filter's variance of its position estimate, per axis [m^2]."""
        return self._position.p00

    @property
    def rotation_variance(self) -> float:
        """The filter's variance of its orientation estimate, per axis [rad^2]."""
        return self._rotation.p00

    def update(self, T_meas: np.ndarray, motion: np.ndarray | None = None) -> np.ndarray:
        """Fold in a tracked pose ``T_meas`` (4, 4); ``motion`` (4, 4): the commanded rigid
        motion of the object over the last period, world frame (None: standing still).

        Predict: ``T <- motion T``, then by the departure rates, ``t += dt v``,
        ``R <- exp(dt w) R``; correct: ``t += k_p0 e_p``, ``R <- exp(k_r0 e_r) R`` with
        ``e_p = t_meas - t``, ``e_r = log(R_meas R^T)``, then one Newton step of the polar
        projection, ``R <- R (3 I - R^T R) / 2`` (a commanded motion made from poses that are
        rotations to round-off would otherwise compound their error); the rates by ``k_p1 e_p``
        and ``k_r1 e_r``. The arithmetic, exp3/log3 included, is one compiled kernel
        (:func:`handctl.controller.kernels.kalman_update`); the gains are plain floats."""
        T_meas = np.asarray(T_meas, dtype=float)
        if self.T is None:
            self.T = T_meas.copy()
            return self.T
        gains = self._gains
        gains[0], gains[1] = self._position.gains()
        gains[2], gains[3] = self._rotation.gains()
        kernels.kalman_update(
            self.T,
            T_meas,
            _EYE4 if motion is None else motion,
            motion is not None,
            self._rates,
            self.dt,
            self.v_world,
            self.w_world,
            gains,
        )
        return self.T


def make_pose_filter(dt: float, params: EstimatorParams | None = None):
    """The pose filter ``params.pose_filter`` names, for control period ``dt`` [s]."""
    p = params or EstimatorParams()
    if p.pose_filter == "kalman":
        return PoseKalmanFilter(dt, p)
    return PoseFilter(dt, p.pose_tau)
