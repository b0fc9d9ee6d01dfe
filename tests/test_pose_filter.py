"""The pose Kalman filter, the fingertips' measure of the object's motion and the rigid fit.

Synthetic pose streams with a known truth: a constant-velocity screw motion of the object, the
tracker's white noise of the filter's noise model on top. Properties: exact without noise when
the motion is known; the error variance the filter predicts is the one it has, far below the
tracker's; a steady departure from the commanded motion is followed (the rate state) where a
pure random-walk model lags it; the gains are those of the steady-state Riccati equation.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handctl.controller.estimation import (
    EstimatorParams,
    HeldContactMotion,
    PoseFilter,
    PoseKalmanFilter,
    make_pose_filter,
    rigid_fit,
)
from handctl.errors import ParameterError

DT = 0.005
SIGMA_P, SIGMA_R = 0.0005, 0.005  # the paper's tracker noise [m], [rad]


def _pose(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(size=3))
    T[:3, 3] = rng.normal(scale=0.1, size=3)
    return T


def _motion(v: np.ndarray, w: np.ndarray, c: np.ndarray) -> np.ndarray:
    """World-frame rigid motion over one period: turn at w [rad/s] about the point c, move at
    v [m/s]."""
    M = np.eye(4)
    M[:3, :3] = pin.exp3(w * DT)
    M[:3, 3] = c - M[:3, :3] @ c + v * DT
    return M


def _noisy(T: np.ndarray, rng, scale: float = 1.0) -> np.ndarray:
    Z = T.copy()
    Z[:3, 3] += rng.normal(scale=SIGMA_P * scale, size=3)
    Z[:3, :3] = pin.exp3(rng.normal(scale=SIGMA_R * scale, size=3)) @ T[:3, :3]
    return Z


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis position [m] and orientation [rad] errors (world frame)."""
    return T_est[:3, 3] - T_true[:3, 3], pin.log3(T_est[:3, :3] @ T_true[:3, :3].T)


def _stream(seed: int, steps: int, scale: float, walk: tuple[float, float] = (0.0, 0.0)):
    """(commanded motion, truth, reading) of a constant-velocity screw motion; the truth departs
    from it by a random walk of ``walk`` ([m/sqrt(s)], [rad/sqrt(s)]) per axis."""
    rng = np.random.default_rng(seed)
    T = _pose(rng)
    M = _motion(np.array([0.01, -0.02, 0.005]), np.array([0.1, 0.25, -0.15]), T[:3, 3])
    for _ in range(steps):
        T = M @ T
        T[:3, 3] += rng.normal(scale=walk[0] * np.sqrt(DT), size=3)
        T[:3, :3] = pin.exp3(rng.normal(scale=walk[1] * np.sqrt(DT), size=3)) @ T[:3, :3]
        yield M, T.copy(), _noisy(T, rng, scale)


@pytest.mark.parametrize("accel", [0.0, 0.05])
def test_exact_without_noise_when_the_motion_is_known(accel):
    f = PoseKalmanFilter(DT, EstimatorParams(pose_rotation_accel=accel, pose_position_accel=accel))
    for k, (M, T, Z) in enumerate(_stream(0, 600, 0.0)):
        est = f.update(Z, None if k == 0 else M)
        dp, dr = _errors(est, T)
        assert np.abs(dp).max() < 1e-12 and np.abs(dr).max() < 1e-12, k
        assert np.allclose(est[:3, :3].T @ est[:3, :3], np.eye(3), atol=1e-13)


def test_error_variance_is_the_filters_and_far_below_the_trackers():
    p = EstimatorParams(pose_rotation_accel=0.0)
    f = PoseKalmanFilter(DT, p)
    ep, er = [], []
    walk = (p.pose_position_walk, p.pose_rotation_walk)  # the truth departs as modelled
    for k, (M, T, Z) in enumerate(_stream(1, 6000, 1.0, walk)):
        est = f.update(Z, None if k == 0 else M)
        if k >= 500:  # past the start-up
            dp, dr = _errors(est, T)
            ep.append(dp)
            er.append(dr)
    var_p, var_r = np.var(ep), np.var(er)
    # what the filter believes it has, to the sampling error of ~5500 correlated samples
    assert var_p == pytest.approx(f.position_variance, rel=0.25)
    assert var_r == pytest.approx(f.rotation_variance, rel=0.25)
    assert var_p < 0.1 * SIGMA_P**2 and var_r < 0.1 * SIGMA_R**2
    # unbiased: the mean error is within ~5 standard errors of 0 (~150 independent samples)
    assert np.abs(np.mean(er, axis=0)).max() < 0.4 * np.sqrt(var_r)


def test_gains_are_the_steady_state_riccati_solution():
    p = EstimatorParams(pose_rotation_accel=0.0, pose_position_accel=0.0)
    f = PoseKalmanFilter(DT, p)
    for q, r, cov in (
        (p.pose_position_walk**2 * DT, p.pose_position_sigma**2, f._position),
        (p.pose_rotation_walk**2 * DT, p.pose_rotation_sigma**2, f._rotation),
    ):
        for _ in range(5000):
            k0, k1 = cov.gains()
        p_prior = (q + np.sqrt(q * q + 4 * q * r)) / 2  # P- = P + q, P = (1 - K) P-
        assert k0 == pytest.approx(p_prior / (p_prior + r), rel=1e-9)
        assert k1 == 0.0


def test_a_steady_departure_is_followed_with_the_rate_state_and_lagged_without():
    """The object turns at 0.1 rad/s more than commanded: the rate state follows it."""
    rng = np.random.default_rng(2)
    T0 = _pose(rng)
    lag = {}
    for accel in (0.0, 0.05):
        f = PoseKalmanFilter(DT, EstimatorParams(pose_rotation_accel=accel))
        T = T0.copy()
        commanded = _motion(np.zeros(3), np.array([0.0, 0.3, 0.0]), T0[:3, 3])
        actual = _motion(np.zeros(3), np.array([0.0, 0.4, 0.0]), T0[:3, 3])
        for k in range(3000):
            T = actual @ T
            est = f.update(T, None if k == 0 else commanded)
        lag[accel] = np.linalg.norm(_errors(est, T)[1])
    assert lag[0.05] < 1e-6
    assert lag[0.0] > 1e-3


def test_lowpass_ignores_the_motion_and_the_factory_builds_both():
    assert isinstance(make_pose_filter(DT, EstimatorParams(pose_filter="lowpass")), PoseFilter)
    assert isinstance(make_pose_filter(DT), PoseKalmanFilter)
    T = _pose(np.random.default_rng(3))
    f = PoseFilter(DT, 0.05)
    assert np.array_equal(f.update(T, np.eye(4)), T)
    with pytest.raises(ParameterError, match="pose_filter"):
        EstimatorParams(pose_filter="ekf")
    with pytest.raises(ParameterError, match="pose_prediction"):
        EstimatorParams(pose_prediction="vision")
    with pytest.raises(ParameterError):
        EstimatorParams(pose_rotation_sigma=0.0)


def test_rigid_fit_recovers_a_motion_and_is_least_squares():
    rng = np.random.default_rng(4)
    M = _pose(rng)
    P = rng.normal(scale=0.03, size=(4, 3))
    Q = P @ M[:3, :3].T + M[:3, 3]
    assert np.allclose(rigid_fit(P, Q), M, atol=1e-12)
    # with noise, no other rotation about the fit fits better
    Qn = Q + rng.normal(scale=1e-3, size=Q.shape)
    F = rigid_fit(P, Qn)

    def cost(X):
        return np.sum((P @ X[:3, :3].T + X[:3, 3] - Qn) ** 2)

    for _ in range(20):
        X = F.copy()
        X[:3, :3] = pin.exp3(rng.normal(scale=1e-3, size=3)) @ F[:3, :3]
        X[:3, 3] = Qn.mean(0) - X[:3, :3] @ P.mean(0)  # best translation for that rotation
        assert cost(X) >= cost(F)


def _held_scene(rng):
    tips = np.array([_pose(rng) for _ in range(5)])
    contacts = tips[:, :3, 3] + rng.normal(scale=0.008, size=(5, 3))
    normals = rng.normal(size=(5, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    return tips, contacts, normals


def test_held_contacts_measure_the_objects_motion():
    """Fingertips that hold an object without slipping move with it: carried with their tips,
    the last contacts give the object's motion, whatever the tips' own orientation."""
    rng = np.random.default_rng(5)
    tips, contacts, normals = _held_scene(rng)
    M = _motion(np.array([0.02, 0.0, -0.01]), np.array([0.3, -0.2, 0.1]), contacts.mean(0))
    moved = np.einsum("ij,kjl->kil", M, tips)  # each tip rigidly with the object
    held = np.array([True, True, True, False, True])
    motion = HeldContactMotion()
    assert motion.update(tips, contacts, normals, held) is None  # no last period yet
    assert np.allclose(motion.update(moved, contacts, normals, held), M, atol=1e-14)
    two = np.array([True, True, False, False, False])
    assert motion.update(moved, contacts, normals, two) is None
    motion.reset()
    assert motion.update(moved, contacts, normals, held) is None


def test_pressing_along_the_normals_is_no_motion_of_the_object():
    """Force control moves each fingertip along its contact normal (pressing in, backing off):
    the object stands still. And a fit beyond the plausible step is refused."""
    rng = np.random.default_rng(6)
    tips, contacts, normals = _held_scene(rng)
    pressed = tips.copy()
    pressed[:, :3, 3] -= normals * rng.uniform(-2e-4, 2e-4, size=(5, 1))
    held = np.array([True, True, True, True, False])
    motion = HeldContactMotion()
    motion.update(tips, contacts, normals, held)
    assert np.allclose(motion.update(pressed, contacts, normals, held), np.eye(4), atol=1e-14)
    M = _motion(np.zeros(3), np.array([20.0, 0.0, 0.0]), contacts.mean(0))  # 0.1 rad a period
    motion.update(tips, contacts, normals, held)
    assert motion.update(np.einsum("ij,kjl->kil", M, tips), contacts, normals, held) is None
