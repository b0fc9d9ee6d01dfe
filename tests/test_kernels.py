"""The compiled kernels of the control cycle (handctl.controller.kernels) against the math they
implement.

Each kernel is the one implementation of its computation. Its reference here is the equation,
written as a small numpy expression in the test (or a known answer: a rigid motion recovered, a
matrix inverse), compared to round-off (1e-9): no assertion depends on the order in which one
CPU's BLAS sums. The controller's behaviour in the loop is checked on outcomes (finite commands
through every kind of event, the faults counted), and on MuJoCo by Fig. 5's figures
(tests/test_control.py).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from test_control import GRASP, geometric_loop, mounted  # noqa: F401 (fixture)

from handctl import validation
from handctl.controller import kernels
from handctl.controller.control import ControlParams, _checked_observation
from handctl.controller.estimation import EstimatorParams, PoseKalmanFilter

TOL = 1e-9


def _rigid(rng, angle=1.0, shift=0.1) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(size=3) * angle)
    T[:3, 3] = rng.normal(size=3) * shift
    return T


def _unit(rng, n) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


# -- small linear algebra ----------------------------------------------------------------------


def test_3x3_inverse_is_the_inverse():
    """``adj(G) / det(G)`` against numpy's LU inverse on damped Gram matrices and general ones;
    a singular matrix gives NaN."""
    rng = np.random.default_rng(8)
    for _ in range(2000):
        J = rng.normal(size=(3, 5)) * 10.0 ** rng.uniform(-3, 0)
        G = J @ J.T + 0.005**2 * np.eye(3) if rng.random() < 0.7 else rng.normal(size=(3, 3))
        inv = kernels._inverse3(G)
        scale = np.linalg.norm(np.linalg.inv(G))
        np.testing.assert_allclose(inv, np.linalg.inv(G), rtol=0, atol=TOL * scale)
        np.testing.assert_allclose(inv @ G, np.eye(3), rtol=0, atol=1e-6)
    assert np.isnan(kernels._inverse3(np.ones((3, 3)))).all()


def test_exp3_and_log3_are_rodrigues():
    """``exp3(w) = I + sin t / t [w]x + (1 - cos t) / t^2 [w]x^2`` (known answers: a turn about
    z; Pinocchio's exp3), and ``log3`` its inverse over angles in [0, pi], near 0 and near pi
    too (where ``R - R^T`` vanishes)."""
    R = np.empty((3, 3))
    w = np.empty(3)
    for angle in (0.0, 1e-9, 0.3, np.pi / 2, 3.0):
        kernels.exp3(np.array([0.0, 0.0, angle]), R)
        c, s = np.cos(angle), np.sin(angle)
        np.testing.assert_allclose(R, [[c, -s, 0], [s, c, 0], [0, 0, 1]], rtol=0, atol=1e-15)
    rng = np.random.default_rng(3)
    for angle in (0.0, 1e-9, 1e-6, 1e-4, 1e-3, 0.1, 1.0, 3.0, np.pi - 1e-2, np.pi - 1e-6):
        for _ in range(50):
            axis = _unit(rng, 1)[0]
            kernels.exp3(angle * axis, R)
            np.testing.assert_allclose(R, pin.exp3(angle * axis), rtol=0, atol=1e-15)
            kernels.log3(R, w)
            np.testing.assert_allclose(w, angle * axis, rtol=0, atol=1e-13)
    kernels.log3(np.diag([1.0, -1.0, -1.0]), w)  # a half turn about x: either sign
    np.testing.assert_allclose(np.abs(w), [np.pi, 0.0, 0.0], rtol=0, atol=1e-15)


def test_exp6_and_log6_are_the_rigid_motions_of_twists():
    """``exp6(v, w) = [exp3(w), V v]`` with ``V = I + (1 - cos t) / t^2 [w]x + (t - sin t) / t^3
    [w]x^2`` against Pinocchio's exp6, a known answer (a screw about z: turn and advance), and
    ``log6`` its inverse, on both sides of the series' threshold (t = 0.1)."""
    M = np.empty((4, 4))
    xi = np.empty(6)
    kernels.exp6(np.array([0.0, 0.0, 0.3, 0.0, 0.0, np.pi / 2]), M)  # a quarter turn, 0.3 up
    want = np.eye(4)
    want[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    want[2, 3] = 0.3
    np.testing.assert_allclose(M, want, rtol=0, atol=1e-15)
    rng = np.random.default_rng(5)
    for angle in (0.0, 1e-9, 1e-5, 1e-3, 0.0999, 0.1001, 1.0, 3.0):
        for _ in range(50):
            x = np.r_[rng.normal(size=3) * 0.1, angle * _unit(rng, 1)[0]]
            kernels.exp6(x, M)
            np.testing.assert_allclose(M, pin.exp6(x).homogeneous, rtol=0, atol=1e-14)
            kernels.log6(M, xi)
            np.testing.assert_allclose(xi, x, rtol=0, atol=1e-13)


def test_solve_is_the_inverse():
    """Gaussian elimination with partial pivoting against numpy's solve; a singular matrix is
    reported, not solved."""
    rng = np.random.default_rng(4)
    x = np.empty(6)
    for _ in range(200):
        A, b = rng.normal(size=(6, 6)), rng.normal(size=6)
        A_in, b_in = A.copy(), b.copy()
        assert kernels.solve(A, b, x)
        np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-9 * np.abs(b).max())
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(A, A_in)  # left as it was
        np.testing.assert_array_equal(b, b_in)
    singular = rng.normal(size=(6, 6))
    singular[3] = 0.0
    assert not kernels.solve(singular, rng.normal(size=6), x)


def test_rigid_motions_compose_as_matrices():
    rng = np.random.default_rng(11)
    for _ in range(100):
        A, B = _rigid(rng), _rigid(rng)
        F = np.empty((4, 4))
        kernels.target_motion(A, B, F)
        np.testing.assert_allclose(F, A @ np.linalg.inv(B), rtol=0, atol=TOL)
        M = np.empty((4, 4))
        cos = kernels.pose_error(A, B, M)
        np.testing.assert_allclose(M, A @ np.linalg.inv(B), rtol=0, atol=TOL)
        angle = np.linalg.norm(pin.log3(M[:3, :3]))
        assert cos == pytest.approx(np.cos(angle), abs=TOL)


# -- checks of the hot path ----------------------------------------------------------------


def _is_rigid(T, tol=1e-3) -> bool:
    """The definition: finite, ``R R^T = I`` and ``det R > 0`` within ``tol``, last row 0 0 0 1."""
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return False
    R = T[:3, :3]
    with np.errstate(over="ignore", invalid="ignore"):
        gram = R @ R.T
    return bool(
        np.abs(gram - np.eye(3)).max() < tol
        and np.linalg.det(R) > 0
        and np.abs(T[3] - (0, 0, 0, 1)).max() < tol
    )


def test_rigid_check_is_its_definition():
    rng = np.random.default_rng(4)
    cases = []
    for _ in range(200):
        T = _rigid(rng, shift=1.0)
        cases.append(T)
        bad = T.copy()
        bad[rng.integers(4), rng.integers(4)] += rng.choice([1e-4, 2e-3, -0.5, 10.0])
        cases.append(bad)
        mirrored = T.copy()
        mirrored[:3, 0] *= -1  # det -1
        cases.append(mirrored)
        broken = T.copy()
        broken[rng.integers(4), rng.integers(4)] = rng.choice([np.nan, np.inf, -np.inf])
        cases.append(broken)
    cases += [np.zeros((4, 4)), np.eye(4) * 1e200, np.eye(3)]
    verdicts = [validation.is_rigid(T) for T in cases]
    assert verdicts == [_is_rigid(T) for T in cases]
    assert any(verdicts) and not all(verdicts)


def _observation_is_good(obs, nq, nf) -> bool:
    """The definition: the shapes; q, dq, the forces, the contact readings where in contact and
    the pose are finite (their squares' sum too: beyond ~1e154 is refused), and the pose's
    rotation block a rotation (1e-3)."""
    if obs.q.shape != (nq,) or obs.in_contact.shape != (nf,):
        return False
    c = obs.in_contact
    readings = [obs.q, obs.dq, obs.f_normal, (obs.p_world_contact + obs.n_world_contact)[c]]
    v = np.concatenate([np.ravel(r) for r in readings] + [obs.T_world_object.ravel()])
    with np.errstate(over="ignore", invalid="ignore"):
        if not np.isfinite(v @ v + obs.t):
            return False
    R = obs.T_world_object[:3, :3]
    return bool(np.abs(R @ R.T - np.eye(3)).max() < 1e-3 and np.linalg.det(R) > 0)


def test_observation_check_is_its_definition(mounted):  # noqa: F811
    plant, ctrl = geometric_loop(mounted)
    obs = plant.observe()
    nq, nf = ctrl.hand.nq, ctrl.nf
    rng = np.random.default_rng(5)
    cases = [obs]
    fields = ("q", "dq", "p_world_contact", "n_world_contact", "f_normal", "T_world_object")
    for _ in range(300):
        field = fields[rng.integers(len(fields))]
        arr = np.array(getattr(obs, field), dtype=float, copy=True)
        flat = arr.reshape(-1)
        flat[rng.integers(flat.size)] = rng.choice([np.nan, np.inf, 1e200, 0.5, 3.0])
        cases.append(dataclasses.replace(obs, **{field: arr}))
    cases.append(dataclasses.replace(obs, t=np.nan))
    cases.append(dataclasses.replace(obs, in_contact=np.ones(nf, dtype=bool)))
    verdicts = [_checked_observation(o, nq, nf) is not None for o in cases]
    assert verdicts == [_observation_is_good(o, nq, nf) for o in cases]
    assert verdicts[0] and not all(verdicts)
    # refused whatever the numbers: a wrong shape, a time or readings that are no numbers
    for odd in (
        dataclasses.replace(obs, q=obs.q[:-1]),
        dataclasses.replace(obs, t="0.1 s"),
        dataclasses.replace(obs, q=obs.q.astype(str)),
        dataclasses.replace(obs, q=obs.q.astype(np.complex128)),
    ):
        assert _checked_observation(odd, nq, nf) is None


def test_observations_of_other_dtypes_are_taken_as_their_float_values(mounted):  # noqa: F811
    """float32, integer readings, int8 contact flags and a pose of dtype object are converted:
    the commands are those of the same values as float64 (and bool); strings are refused and
    counted."""
    plant, ctrl = geometric_loop(mounted)
    for _ in range(30):
        cmd = ctrl.step(plant.observe())
        plant.apply(cmd)
        plant.step()
    obs = plant.observe()
    f_int = np.round(obs.f_normal).astype(int)
    cases = [
        (
            dataclasses.replace(obs, q=obs.q.astype(np.float32)),
            dataclasses.replace(obs, q=obs.q.astype(np.float32).astype(float)),
        ),
        (dataclasses.replace(obs, in_contact=obs.in_contact.astype(np.int8)), obs),
        (
            dataclasses.replace(obs, f_normal=f_int),
            dataclasses.replace(obs, f_normal=f_int.astype(float)),
        ),
        (dataclasses.replace(obs, T_world_object=obs.T_world_object.astype(object)), obs),
    ]
    for odd, plain in cases:
        a, b = copy.deepcopy(ctrl), copy.deepcopy(ctrl)
        np.testing.assert_array_equal(a.step(odd).q_target, b.step(plain).q_target)
        assert a.stats["rejected_observations"] == 0
    held = ctrl.q_cmd.copy()
    assert np.array_equal(ctrl.step(dataclasses.replace(obs, q=obs.q.astype(str))).q_target, held)
    assert ctrl.stats["rejected_observations"] == 1


# -- the pose Kalman filter ----------------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [
        EstimatorParams(),
        EstimatorParams(pose_position_accel=0.01),
        EstimatorParams(pose_rotation_accel=0.0),  # no rate state
    ],
)
def test_pose_kalman_filter_is_its_predict_and_correct(params):
    """The filter's kernel against its equations in numpy (Pinocchio's exp3/log3), on a
    noisy moving pose with and without a predicted motion: predict ``T <- motion T``, ``t += dt
    v``, ``R <- exp(dt w) R``; correct ``t += k_p0 e_p``, ``R <- exp(k_r0 e_r) R`` and one
    Newton step of the polar projection, the rates by ``k_1 e``."""
    kf = PoseKalmanFilter(0.005, params)
    gains = PoseKalmanFilter(0.005, params)  # the same covariances, for their gains
    rng = np.random.default_rng(9)
    T = np.eye(4)
    want, v, w = None, np.zeros(3), np.zeros(3)
    dt, rates = 0.005, params.pose_position_accel > 0 or params.pose_rotation_accel > 0
    for k in range(500):
        T = T.copy()
        T[:3, :3] = pin.exp3(rng.normal(size=3) * 0.01) @ T[:3, :3]
        T[:3, 3] += rng.normal(size=3) * 1e-4
        meas = T.copy()
        meas[:3, 3] += rng.normal(size=3) * 5e-4
        meas[:3, :3] = pin.exp3(rng.normal(size=3) * 5e-3) @ meas[:3, :3]
        motion = None if k % 3 == 0 else pin.exp6(rng.normal(size=6) * 1e-3).homogeneous
        got = kf.update(meas, motion)
        if want is None:
            want = meas.copy()
        else:
            if motion is not None:
                want = motion @ want
            if rates:
                want[:3, 3] += dt * v
                want[:3, :3] = pin.exp3(dt * w) @ want[:3, :3]
            kp0, kp1 = gains._position.gains()
            kr0, kr1 = gains._rotation.gains()
            e_p = meas[:3, 3] - want[:3, 3]
            e_r = pin.log3(meas[:3, :3] @ want[:3, :3].T)
            want[:3, 3] += kp0 * e_p
            R = pin.exp3(kr0 * e_r) @ want[:3, :3]
            want[:3, :3] = R @ (1.5 * np.eye(3) - 0.5 * R.T @ R)
            if rates:
                v, w = v + kp1 * e_p, w + kr1 * e_r
        np.testing.assert_allclose(got, want, rtol=0, atol=TOL, err_msg=f"k={k}")
        np.testing.assert_allclose(kf.v_world, v, rtol=0, atol=TOL)
        np.testing.assert_allclose(kf.w_world, w, rtol=0, atol=TOL)
        np.testing.assert_allclose(got[:3, :3] @ got[:3, :3].T, np.eye(3), rtol=0, atol=1e-12)


# -- the fingertips' tangent-plane fit -------------------------------------------------------


def test_held_contact_normal_equations_are_the_tangent_plane_least_squares():
    """``N = sum E^T T E``, ``y = sum E^T T d`` with ``E = [I, -[s]x]``, ``T = I - n n^T``;
    and the motion of their solution is the Cayley map about the centroid: for a rigid motion
    of the object the tips moved with, the fit gives it back (a known answer)."""
    rng = np.random.default_rng(10)
    for _ in range(200):
        nf = 5
        tips_prev = np.array([_rigid(rng, shift=0.05) for _ in range(nf)])
        tips = np.array([_rigid(rng, 0.01, 0.001) @ T for T in tips_prev])
        p, n = rng.normal(size=(nf, 3)) * 0.03, _unit(rng, nf)
        rows = np.sort(rng.choice(nf, size=rng.integers(3, nf + 1), replace=False))
        N, y, c = np.empty((6, 6)), np.empty((6, 1)), np.empty(3)
        kernels.held_contact_system(tips_prev, tips, p, n, rows, N, y, c)
        P = p[rows]
        A, B = tips_prev[rows], tips[rows]
        Q = np.einsum(
            "kij,kjl,kl->ki", B[:, :3, :3], A[:, :3, :3].transpose(0, 2, 1), P - A[:, :3, 3]
        )
        Q += B[:, :3, 3]
        centroid = P.mean(axis=0)
        s, d = (P - centroid) + (Q - centroid), Q - P
        E = np.zeros((len(rows), 3, 6))
        E[:, :, :3] = np.eye(3)
        E[:, :, 3:] = -np.array([pin.skew(si) for si in s])
        T = np.eye(3) - np.einsum("ki,kj->kij", n[rows], n[rows])
        np.testing.assert_allclose(c, centroid, rtol=0, atol=TOL)
        np.testing.assert_allclose(N, np.einsum("kai,kab,kbj->ij", E, T, E), rtol=0, atol=TOL)
        np.testing.assert_allclose(y[:, 0], np.einsum("kai,kab,kb->i", E, T, d), rtol=0, atol=TOL)
    # the known answer: the Cayley parameters of a rigid motion give it back
    for _ in range(100):
        M_true = _rigid(rng, 0.02, 0.002)
        c = rng.normal(size=3) * 0.03
        R = M_true[:3, :3]
        G = (R - np.eye(3)) @ np.linalg.inv(R + np.eye(3))  # Cayley: R = (I - G)^-1 (I + G)
        g = np.array([G[2, 1], G[0, 2], G[1, 0]])
        u = M_true[:3, :3] @ c + M_true[:3, 3] - c  # where the centroid goes, relative to it
        w = (np.eye(3) - G) @ u
        M = np.empty((4, 4))
        assert kernels.held_contact_finish(np.r_[w, g][:, None], c, np.array([0.01, 0.1]), M)
        np.testing.assert_allclose(M, M_true, rtol=0, atol=TOL)
        assert not kernels.held_contact_finish(np.r_[w, g][:, None], c, np.array([1e-5, 0.1]), M)


def test_held_contact_motion_recovers_the_rigid_motion_of_the_holding_tips():
    """The whole fit (:func:`kernels.held_contact_motion`): tips that moved with the object give
    its motion back (a known answer: contacts fixed on the object, their tips carried rigidly
    with it), the same as the normal equations solved by numpy; fewer than three held fingers,
    or an implausible motion, give none."""
    rng = np.random.default_rng(11)
    max_step = np.array([0.005, 0.05])
    M = np.empty((4, 4))
    for _ in range(100):
        nf = 5
        tips_prev = np.array([_rigid(rng, shift=0.05) for _ in range(nf)])
        motion = _rigid(rng, 0.01, 0.001)
        tips = np.array([motion @ T for T in tips_prev])
        p, n = rng.normal(size=(nf, 3)) * 0.03, _unit(rng, nf)
        held = rng.random(nf) < 0.8
        ok = kernels.held_contact_motion(tips_prev, tips, p, n, held, max_step, M)
        if held.sum() < 3:
            assert not ok
            continue
        assert ok
        np.testing.assert_allclose(M, motion, rtol=0, atol=TOL)
        N, y, c = np.empty((6, 6)), np.empty((6, 1)), np.empty(3)
        kernels.held_contact_system(tips_prev, tips, p, n, np.flatnonzero(held), N, y, c)
        want = np.empty((4, 4))
        assert kernels.held_contact_finish(np.linalg.solve(N, y), c, max_step, want)
        np.testing.assert_allclose(M, want, rtol=0, atol=1e-12)
        assert not kernels.held_contact_motion(
            tips_prev, tips, p, n, held, np.array([1e-7, 0.05]), M
        )


def test_held_over_the_period_is_passive_and_touching_at_both_ends():
    """``held = touching & touching_prev & (roles == passive)``, touching = reported and
    believed; ``touching_prev`` becomes this period's touching."""
    rng = np.random.default_rng(12)
    touching_prev = np.zeros(5, dtype=bool)
    for _ in range(50):
        in_contact, valid = rng.random(5) < 0.7, rng.random(5) < 0.8
        roles = rng.integers(0, 3, size=5)
        want = in_contact & valid & touching_prev & (roles == 1)
        held = np.empty(5, dtype=bool)
        kernels.held_over_period(in_contact, valid, roles, touching_prev, held)
        np.testing.assert_array_equal(held, want)
        np.testing.assert_array_equal(touching_prev, in_contact & valid)


# -- contact sets, the plan's set-points, the handoff ----------------------------------------


def test_contact_sets_and_plan_set_points_are_the_role_masks():
    rng = np.random.default_rng(12)
    nf = 5
    for _ in range(200):
        roles = rng.integers(0, 3, size=nf)
        if (roles == 2).sum() > 1:
            roles[roles == 2] = 1
        was, valid = rng.random(nf) < 0.7, rng.random(nf) < 0.7
        p, centres = rng.normal(size=(nf, 3)), rng.normal(size=(nf, 3))
        n = np.where(valid[:, None], _unit(rng, nf), np.nan)
        p = np.where(valid[:, None], p, np.nan)
        held_rows, points = np.zeros(nf, np.int64), np.zeros((nf, 3))
        passive, passive_points = np.zeros(nf, np.int64), np.zeros((nf, 3))
        engaged, f_desired, directions = np.zeros(nf, bool), np.zeros(nf), np.zeros((nf, 3))
        k, m, n_engaged, lost = kernels.contact_sets(
            roles, was, valid, p, n, centres, 0.1, held_rows, points, passive, passive_points,
            engaged, f_desired, directions,
        )  # fmt: skip
        held = roles != 0
        want_engaged = held & valid
        assert list(held_rows[:k]) == list(np.flatnonzero(held))
        np.testing.assert_array_equal(points[:k], np.where(valid[:, None], p, centres)[held])
        assert list(passive[:m]) == list(np.flatnonzero(want_engaged & (roles == 1)))
        np.testing.assert_array_equal(passive_points[:m], p[passive[:m]])
        np.testing.assert_array_equal(engaged, want_engaged)
        assert n_engaged == want_engaged.sum() and lost == (held & was & ~valid).sum()
        np.testing.assert_array_equal(f_desired, np.where(want_engaged & (roles == 2), 0.1, 0.0))
        np.testing.assert_array_equal(directions, -n)
        # the plan into the set-points, and the handoff's blend with the plan that holds
        if m < 1:
            continue
        rows = passive[:m]
        mags, plan_dirs = rng.uniform(0.3, 3.0, m), _unit(rng, m)
        kernels.apply_plan(rows, mags, plan_dirs, True, f_desired, directions)
        np.testing.assert_array_equal(f_desired[rows], mags)
        np.testing.assert_array_equal(directions[rows], plan_dirs)
        free = np.flatnonzero(~held)
        if not len(free):
            continue
        i, wt = int(free[0]), float(rng.uniform())
        directions[i] = _unit(rng, 1)[0]
        hold_mags, hold_dirs = rng.uniform(0.3, 3.0, m + 1), _unit(rng, m + 1)
        f0, d0 = f_desired.copy(), directions.copy()
        kernels.blend_handoff(rows, i, wt, hold_mags, hold_dirs, 0.1, True, f_desired, directions)
        both = np.r_[rows, i]
        np.testing.assert_allclose(
            f_desired[both], (1 - wt) * hold_mags + wt * np.r_[f0[rows], 0.1], rtol=0, atol=TOL
        )
        blend = (1 - wt) * hold_dirs + wt * d0[both]
        want = blend / np.linalg.norm(blend, axis=1)[:, None]
        np.testing.assert_allclose(directions[both], want, rtol=0, atol=TOL)
        np.testing.assert_array_equal(kernels.handoff_points(p, rows, i), p[both])


# -- the control law -------------------------------------------------------------------------


def _law(x, gains):
    """The control law in numpy: the slew limit, the force PI along the planned direction
    scaled by the finger's compliance, eq. (1)'s affine map of the contacts projected off the
    force direction, the feedforward, the approach of the seeking fingers, the step clip."""
    g = dict(zip(kernels.CONTROL_GAINS, gains, strict=True))
    roles, valid, engaged = x["roles"], x["valid"], x["engaged"]
    f_prev = np.where(engaged & ~x["engaged_prev"], x["force"], x["f_desired_prev"])
    f_desired = np.clip(x["f_planned"], f_prev - g["step_f"], f_prev + g["step_f"])
    u = np.where(engaged[:, None], x["directions"], 0.0)
    cos = np.clip(np.einsum("ij,ij->i", u, -np.nan_to_num(x["n_world"])), 0.2, 1.0)
    setpoint = np.where(engaged, f_desired * cos, 0.0)
    err = np.where(engaged, setpoint - x["force"], 0.0)
    compliance = np.full(len(roles), g["contact_compliance"])
    JTu = np.einsum("kij,ki->kj", x["J_held"], u[x["held_rows"]])
    compliance[x["held_rows"]] += (JTu**2).sum(axis=1) / g["servo_stiffness"]
    # eq. (1): M = O' O^-1, the object's centre moved at most max_translation
    T_obj, c = x["T_object"], x["T_object"][:3, 3]
    M = x["T_target"] @ np.linalg.inv(T_obj)
    shift = M[:3, :3] @ c + M[:3, 3] - c
    if np.linalg.norm(shift) > g["max_translation"]:
        M[:3, 3] -= shift * (1 - g["max_translation"] / np.linalg.norm(shift))
    A = g["kp_dt"] * (M - np.eye(4))
    F = x["T_target"] @ np.linalg.inv(x["T_target_prev"])
    V = T_obj @ np.linalg.inv(x["T_object_prev"])
    A -= g["kd"] * (V - F)
    p = np.nan_to_num(x["p_world"])
    move = np.where(
        (roles == 2)[:, None], x["tangent_velocity"] * g["dt"], p @ A[:3, :3].T + A[:3, 3]
    )
    move -= u * np.einsum("ij,ij->i", move, u)[:, None]
    F_ff = x["F_lead"]
    follows = (roles != 2) | (g["feedforward_active"] != 0)
    move += np.where(follows[:, None], p @ (F_ff[:3, :3] - np.eye(3)).T + F_ff[:3, 3], 0.0)
    push = compliance * (g["kp_force"] * (err - x["err_prev"]) + g["ki_dt"] * err)
    dp = np.where(engaged[:, None], move + u * push[:, None], 0.0)
    seeking = (roles != 0) & ~valid
    dp[seeking] = -x["n_last"][seeking] * g["approach_step"]
    size = np.maximum(np.linalg.norm(dp, axis=1), 1e-15)
    dp *= np.minimum(1.0, g["max_step"] / size)[:, None]
    return f_desired, setpoint, err, dp


def test_control_law_is_its_equations(mounted):  # noqa: F811
    """The law's kernel against its equations in numpy on random states of the Shadow Hand's
    fingers (roles, contacts made and lost, targets and objects that move, the lead given);
    the rotation clip is the caller's: a pose error beyond it returns 1 and writes nothing
    else."""
    hand = mounted[0]
    ctrl_gains = _gains(hand)
    rng = np.random.default_rng(13)
    nf, checked = len(hand.finger_names), 0
    for trial in range(200):
        roles = rng.integers(0, 3, size=nf)
        if (roles == 2).sum() > 1:
            roles[roles == 2] = 1
        valid = rng.random(nf) < 0.8
        held = roles != 0
        engaged = held & valid
        held_rows = np.flatnonzero(held)
        cfg = hand.configuration(hand.random_q(rng))
        J_held = cfg.contact_jacobians(None, held_rows) if len(held_rows) else np.zeros((0, 3, 5))
        T_obj = _rigid(rng, shift=0.05)
        small = _rigid(rng, 0.02, 0.004)  # within the rotation limit (0.1 rad)
        x = {
            "roles": roles,
            "valid": valid,
            "engaged": engaged,
            "engaged_prev": engaged & (rng.random(nf) < 0.8),
            "held_rows": held_rows,
            "J_held": J_held,
            "directions": _unit(rng, nf),
            "n_world": np.where(valid[:, None], _unit(rng, nf), np.nan),
            "f_planned": rng.uniform(0.0, 3.0, nf),
            "f_desired_prev": rng.uniform(0.0, 3.0, nf),
            "force": rng.uniform(0.0, 3.0, nf),
            "err_prev": rng.normal(size=nf) * 0.1,
            "setpoint_prev": rng.uniform(0.0, 3.0, nf),
            "p_world": np.where(valid[:, None], rng.normal(size=(nf, 3)) * 0.05, np.nan),
            "tangent_velocity": rng.normal(size=(nf, 3)) * 0.005,
            "n_last": _unit(rng, nf),
            "T_target": small @ T_obj,
            "T_object": T_obj,
            "T_target_prev": _rigid(rng, 0.01, 0.001) @ small @ T_obj,
            "T_object_prev": _rigid(rng, 0.01, 0.001) @ T_obj,
            "F_lead": _rigid(rng, 0.01, 0.001),
        }
        gains = ctrl_gains.copy()
        gains[kernels.CONTROL_GAINS.index("feedforward_active")] = float(trial % 2)
        f_desired, setpoint, err = np.empty(nf), np.empty(nf), np.empty(nf)
        dp, M = np.empty((nf, 3)), np.empty((4, 4))
        code = kernels.control_law(
            x["roles"], x["valid"], x["engaged"], x["engaged_prev"], x["held_rows"], J_held,
            x["directions"], x["n_world"], x["f_planned"], x["f_desired_prev"], x["force"],
            x["err_prev"], x["setpoint_prev"], x["p_world"], x["tangent_velocity"], x["n_last"],
            x["T_target"], x["T_object"], x["T_target_prev"], x["T_object_prev"], True, True,
            x["F_lead"], True, gains, f_desired, setpoint, err, dp, M, False,
        )  # fmt: skip
        if not engaged.any():
            continue
        assert code == 0
        want = _law(x, gains)
        for name, got, expected in zip(
            ("f_desired", "setpoint", "err", "dp"),
            (f_desired, setpoint, err, dp),
            want,
            strict=True,
        ):
            np.testing.assert_allclose(got, expected, rtol=0, atol=TOL, err_msg=name)
        assert np.all(np.linalg.norm(dp, axis=1) <= ctrl_gains[7] * (1 + 1e-12))
        checked += 1
        last = x
    assert checked > 150
    # beyond the rotation limit: the caller clips eq. (1)'s error (code 1, M written)
    x = last
    x["T_target"] = pin.exp6(np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.5]).homogeneous @ x["T_object"]
    assert kernels.control_law(
        x["roles"], x["valid"], x["engaged"], x["engaged_prev"], x["held_rows"], x["J_held"],
        x["directions"], x["n_world"], x["f_planned"], x["f_desired_prev"], x["force"],
        x["err_prev"], x["setpoint_prev"], x["p_world"], x["tangent_velocity"], x["n_last"],
        x["T_target"], x["T_object"], x["T_target_prev"], x["T_object_prev"], True, True,
        x["F_lead"], True, gains, f_desired, setpoint, err, dp, M, False,
    ) == 1  # fmt: skip
    np.testing.assert_allclose(M, x["T_target"] @ np.linalg.inv(x["T_object"]), atol=TOL)


def _gains(hand):
    from handctl.controller.control import LocalManipulationController

    return LocalManipulationController(hand, 0.005).law.gains().copy()


# -- inverse kinematics ----------------------------------------------------------------------


def _pinv(J, damping_sq):
    return J.T @ np.linalg.inv(J @ J.T + damping_sq * np.eye(3))


def _ik(rows, dp, J, v_index, q, rest, lower, upper, gains):
    """Damped least squares per finger, ``dq = J^T (J J^T + d^2 I)^-1 dp``; with the limits, the
    joints the step would drive past one left out (their columns of J zeroed) and solved again;
    plus the posture pull ``(I - J^+ J) k (q_rest - q)``; each step clipped, the result clamped."""
    damping_sq, posture, max_step, limits = gains
    nv = len(q)
    q_ext, rest_ext = np.r_[q, 0.0], np.r_[rest, 0.0]
    lower_ext, upper_ext = np.r_[lower, -np.inf], np.r_[upper, np.inf]
    q_new = q.copy()
    for k, row in enumerate(rows):
        idx = v_index[row]
        Jk = J[k].copy()

        step = _pinv(Jk, damping_sq) @ dp[row]
        if limits:
            past = (q_ext[idx] + step < lower_ext[idx]) | (q_ext[idx] + step > upper_ext[idx])
            Jk[:, past & (idx < nv)] = 0.0
        Jp = _pinv(Jk, damping_sq)
        dq = Jp @ dp[row] + (np.eye(len(idx)) - Jp @ Jk) @ (posture * (rest_ext[idx] - q_ext[idx]))
        dq = np.clip(dq, -max_step, max_step)
        ok = idx < nv
        q_new[idx[ok]] = q[idx[ok]] + dq[ok]
    return np.clip(q_new, lower, upper)


@pytest.mark.parametrize("limits", [True, False])
@pytest.mark.parametrize("name", ["shadow", "allegro"])
def test_inverse_kinematics_is_damped_least_squares(request, name, limits):
    hand = request.getfixturevalue(name)
    rng = np.random.default_rng(6)
    params = ControlParams(ik_joint_limits=limits)
    gains = np.array([params.ik_damping**2, params.posture_gain * 0.005, 0.02, float(limits)])
    q_rest = hand.random_q(rng)
    nf = len(hand.finger_names)
    blocked = 0
    for trial in range(40):
        q_cmd = hand.random_q(rng)
        cfg = hand.configuration(hand.random_q(rng))
        rows = np.sort(rng.choice(nf, size=rng.integers(1, nf + 1), replace=False))
        points = cfg.tip_positions()[rows] + rng.normal(scale=0.005, size=(rows.size, 3))
        J = cfg.contact_jacobians(points, rows)
        # steps from tiny to clipped (the joint step limit is 0.02 rad)
        dp = rng.normal(scale=10.0 ** rng.uniform(-5, -1), size=(nf, 3))
        q_kept = q_cmd.copy()
        got = np.full(hand.nq, np.nan)
        args = (rows, dp, J, hand.finger_v_index, q_cmd, q_rest, hand.lower, hand.upper, gains)
        kernels.inverse_kinematics(*args, got)
        np.testing.assert_allclose(got, _ik(*args), rtol=0, atol=TOL, err_msg=f"trial {trial}")
        np.testing.assert_array_equal(q_cmd, q_kept)  # the kernel leaves its input alone
        assert not np.array_equal(got, q_kept)
        for k, row in enumerate(rows):
            idx = hand.finger_v_index[row]
            ok = idx < hand.nv
            step = J[k].T @ np.linalg.solve(J[k] @ J[k].T + gains[0] * np.eye(3), dp[row])
            q_try = q_cmd[idx[ok]] + step[ok]
            blocked += bool(np.any((q_try < hand.lower[idx[ok]]) | (q_try > hand.upper[idx[ok]])))
    assert blocked > 0  # the trials drive joints past their limits


def test_small_ik_step_realises_the_contact_displacement(shadow):
    """Finite differences: the joint step of a small displacement ``dp`` (1e-7 m, light
    damping, no posture, no limits) moves each contact point, a point of its tip body, by
    ``dp``, measured on the forward kinematics, not on the Jacobian the IK was given."""
    rng = np.random.default_rng(14)
    gains = np.array([1e-9**2, 0.0, 0.02, 0.0])
    nf, nq = len(shadow.finger_names), shadow.nq
    rows = np.arange(nf)
    free = np.full(nq, -np.inf), np.full(nq, np.inf)
    for _ in range(10):
        q = shadow.random_q(rng)
        cfg = shadow.configuration(q)
        H0 = cfg.tip_transforms()
        points = H0[:, :3, 3] + rng.normal(scale=0.005, size=(nf, 3))
        J = cfg.contact_jacobians(points, rows)
        dp = _unit(rng, nf) * 1e-7
        got = np.empty(nq)
        kernels.inverse_kinematics(rows, dp, J, shadow.finger_v_index, q, q, *free, gains, got)
        H1 = shadow.configuration(got).tip_transforms()
        carried = np.einsum("kij,kjl,kl->ki", H1, np.linalg.inv(H0), np.c_[points, np.ones(nf)])
        np.testing.assert_allclose(carried[:, :3] - points, dp, rtol=0, atol=1e-10)


# -- the cycle in the loop -------------------------------------------------------------------


def test_the_cycle_runs_through_every_event(mounted):  # noqa: F811
    """Role changes, an exploring finger, a handoff, a target that moves (feedforward and its
    lead), a large target rotation (the clip of eq. 1's error), a re-target where the object
    is, a bad observation and a lost contact: every command finite and within the joint
    limits, the faults counted, the holding contacts regulated again at the end."""
    plant, ctrl = geometric_loop(mounted)
    T0 = plant.observe().T_world_object.copy()
    turned = T0.copy()
    turned[:3, :3] = pin.exp3(np.array([0.0, 0.0, 0.4])) @ T0[:3, :3]  # beyond max_pose_error
    rf = ctrl.hand.finger_index("rf")
    hand = ctrl.hand
    for k in range(360):
        obs = plant.observe()
        if 20 <= k < 60:  # a turning target: the feedforward (and its lead) moves
            moving = T0.copy()
            moving[:3, :3] = pin.exp3(np.array([0.0, 0.0, 0.002 * (k - 19)])) @ T0[:3, :3]
            ctrl.set_target(moving)
        if k == 60:
            ctrl.set_target(turned)
        if k == 100:  # hold where it is: a re-target to the controller's own estimate
            ctrl.set_target(ctrl.T_object)
        if k == 120:
            ctrl.set_target(T0)
            ctrl.set_roles(passive=("th", "ff", "mf"), active="rf")
            ctrl.set_tangent_velocity("rf", np.array([0.002, -0.001, 0.0005]))
        if 120 <= k < 200:
            ctrl.set_handoff("rf", min(1.0, (k - 120) / 60))
        if k == 200:
            ctrl.set_handoff(None)
        if k == 260:  # rf let go: it becomes free, then seeks again
            ctrl.set_roles(passive=("th", "ff", "mf"))
        if k == 300:
            ctrl.set_roles(passive=GRASP)
        if k == 90:
            obs = dataclasses.replace(obs, f_normal=obs.f_normal * np.nan)
        if 230 <= k < 280:  # rf's sensor silent beyond the dropout grace: the contact is lost
            c = obs.in_contact.copy()
            c[rf] = False
            obs = dataclasses.replace(obs, in_contact=c)
        cmd = ctrl.step(obs)
        assert np.isfinite(cmd.q_target).all(), k
        assert hand.within_limits(cmd.q_target, tol=1e-12), k
        plant.apply(cmd)
        plant.step()
    assert ctrl.stats["rejected_observations"] == 1 and ctrl.stats["lost_contacts"] >= 1
    # the thumb lets go under the 0.4 rad target on this frictionless plant (as before the
    # kernels were the one implementation); ff, mf and rf hold and regulate their forces
    holding = hand.finger_indices(("ff", "mf", "rf"))
    assert ctrl.estimator.valid[holding].all()
    np.testing.assert_allclose(
        ctrl.f_normal_setpoint[holding], ctrl.estimator.force[holding], rtol=0, atol=0.1
    )
