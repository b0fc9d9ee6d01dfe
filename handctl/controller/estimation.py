"""Filters between the noisy sensors and the controller: contacts on the fingertip, object pose.

The paper's noise (3 mm on contact positions, a tenth of the object's radius and about half a
fingertip radius) is far too large to feed the control law unfiltered. Two facts help:

- The contact lies on the fingertip's pad, a sphere of known radius whose centre the joint
  encoders place precisely. So the contact is estimated as a *direction on the pad*, in the tip
  frame, where it moves only as slowly as the finger rolls; the precise kinematics map it back to
  the world. The normal follows from the same direction (a sphere's normal is radial).
- The object moves as the fingertips that hold it move (where they do not slip), and those the
  encoders measure precisely: the tracked pose goes through a Kalman filter
  (:class:`PoseKalmanFilter`) that predicts the object's motion with the holding fingertips'
  (:class:`HeldContactMotion`), or with the target's, which the controller commands, and
  corrects it with the tracker's reading by the gains of the tracker's noise model.

The contact and force filters are first-order low-passes with time constant ``tau`` [s] at the
control period ``dt`` [s]: ``x <- x + a (z - x)``, ``a = dt / (tau + dt)`` (and so is the pose
filter :class:`PoseFilter`, the one before the Kalman filter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from handctl import validation as check
from handctl.controller import kernels
from handctl.errors import ParameterError

#: the pose filters :func:`make_pose_filter` builds (``EstimatorParams.pose_filter``)
POSE_FILTERS = ("kalman", "lowpass")
#: what the Kalman filter predicts the object's motion from (``EstimatorParams.pose_prediction``)
POSE_PREDICTIONS = ("target", "fingers")
_EYE3 = np.eye(3)
_EYE4 = np.eye(4)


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
        self._e_p, self._X = np.empty(3), np.empty((3, 3))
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
        and ``k_r1 e_r``. The arithmetic as compiled kernels
        (:func:`handctl.controller.kernels.kalman_predict`,
        :func:`~handctl.controller.kernels.kalman_correct`) around
        Pinocchio's exp3/log3."""
        T_meas = np.asarray(T_meas, dtype=float)
        if self.T is None:
            self.T = T_meas.copy()
            return self.T
        T, dt, e_p, X = self.T, self.dt, self._e_p, self._X
        rates = self._rates
        E_rate = pin.exp3(dt * self.w_world) if rates else _EYE3
        kernels.kalman_predict(
            T,
            _EYE4 if motion is None else motion,
            motion is not None,
            rates,
            dt,
            self.v_world,
            E_rate,
            T_meas,
            e_p,
            X,
        )
        kp0, kp1 = self._position.gains()
        kr0, kr1 = self._rotation.gains()
        e_r = pin.log3(X)  # world frame
        E_gain = pin.exp3(kr0 * e_r)
        kernels.kalman_correct(
            T, e_p, e_r, kp0, kp1, kr1, E_gain, rates, self.v_world, self.w_world
        )
        return T


def make_pose_filter(dt: float, params: EstimatorParams | None = None):
    """The pose filter ``params.pose_filter`` names, for control period ``dt`` [s]."""
    p = params or EstimatorParams()
    if p.pose_filter == "kalman":
        return PoseKalmanFilter(dt, p)
    return PoseFilter(dt, p.pose_tau)


def rigid_fit(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The rigid motion (4, 4) that best maps points ``P`` (k, 3) onto ``Q`` (k, 3), k >= 3,
    in least squares (Kabsch: the SVD of the centred cross-covariance, no reflection)."""
    k = len(P)
    p_mean = np.add.reduce(P, axis=0) / k
    q_mean = np.add.reduce(Q, axis=0) / k
    U, _, Vt = np.linalg.svd((P - p_mean).T @ (Q - q_mean))
    R = Vt.T @ U.T
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) < 0:
        Vt[2] = -Vt[2]  # the nearest rotation, not a reflection
        R = Vt.T @ U.T
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = q_mean - R @ p_mean
    return M


class HeldContactMotion:
    """The object's motion over the last period as the fingertips that hold it measure it.

    Where a fingertip holds the object without slipping, the object's point at the contact
    moves with the fingertip's material point there, in the contact's tangent plane; along the
    normal the fingertip also presses in or backs off (force control), which is no motion of
    the object. The joint encoders place the fingertips precisely. So the last period's contact
    points, carried with their fingertips' motion, are compared in their tangent planes only:
    three contacts give the six equations of the object's rigid motion (world frame), solved in
    least squares in the linear form of the Cayley parameters, exact for a rigid motion:
    ``d = w + g x s`` with ``d`` the carried point's displacement, ``s`` the sum of its positions
    before and after about the contacts' centroid, ``R = (I - [g])^-1 (I + [g])``.

    max_step: the motion over one period beyond which the fit is refused (a degenerate or
        sliding hold), translation [m] and rotation [rad].
    """

    def __init__(self, max_step: tuple[float, float] = (0.005, 0.05)):
        self.max_step = max_step
        self._tips_prev: np.ndarray | None = None

    def reset(self) -> None:
        self._tips_prev = None

    def update(
        self,
        tips: np.ndarray,
        p_world_prev: np.ndarray,
        n_world_prev: np.ndarray,
        held: np.ndarray,
    ):
        """The motion (4, 4) over the last period, or None (fewer than 3 holding contacts, or
        no plausible rigid motion fits them).

        tips: fingertip transforms now (nf, 4, 4) (``T_world_tip``).
        p_world_prev, n_world_prev: the contact estimates of the last period (nf, 3) [m], unit.
        held: (nf,) bool, the fingers that held the object over the whole period.

        The normal equations of the tangent-plane least squares and the motion of their solution
        are compiled kernels (:func:`handctl.controller.kernels.held_contact_system`,
        :func:`~handctl.controller.kernels.held_contact_finish`), numpy's solve between them."""
        tips_prev, self._tips_prev = self._tips_prev, np.array(tips, dtype=float)
        rows = np.flatnonzero(held)
        if tips_prev is None or len(rows) < 3:
            return None
        N, y, c = np.empty((6, 6)), np.empty((6, 1)), np.empty(3)
        kernels.held_contact_system(
            tips_prev,
            self._tips_prev,
            np.asarray(p_world_prev, dtype=float),
            np.asarray(n_world_prev, dtype=float),
            rows,
            N,
            y,
            c,
        )
        try:
            x = np.linalg.solve(N, y)
        except np.linalg.LinAlgError:
            return None
        M = np.empty((4, 4))
        if not kernels.held_contact_finish(x, c, np.asarray(self.max_step, dtype=float), M):
            return None
        return M
