"""The compiled kernels (handctl.kernels) against the float implementations they replaced.

The references are the implementations the controller ran before the kernels: the estimator's
``update_python``, the controller's ``step_python`` and ``_ik``, ``validation.is_rigid_python``
and ``control._finite_observation``. The kernels mirror their order of operations (and BLAS's and
einsum's, see the kernels' docstring), so on this stack the results are the same bits; the
assertions allow 1e-12, round-off on another BLAS.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from test_control import GRASP, geometric_loop, mounted  # noqa: F401 (fixture)
from test_estimation import _readings

from handctl import kernels, validation
from handctl.control import (
    ControlParams,
    LocalManipulationController,
    _finite_observation,
    _observation_ok,
)
from handctl.estimation import (
    ContactEstimator,
    EstimatorParams,
    HeldContactMotion,
    PoseKalmanFilter,
)

TOL = 1e-12
STATE = ("valid", "u_tip", "force", "missing", "p_world", "n_world", "n_last")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_contact_estimator_equals_the_float_one(seed):
    radii = np.array([0.00918, 0.00705, 0.00705, 0.00705, 0.00705])
    fast = ContactEstimator(radii, 0.005)
    ref = ContactEstimator(radii, 0.005, compiled=False)
    events = set()
    for reading in _readings(np.random.default_rng(seed), 300):
        was = fast.valid
        fast.update(*reading)
        ref.update(*reading)
        events.add((bool(was.any() and not fast.valid.all()), bool(fast.valid.any())))
        for name in STATE:
            a, b = getattr(fast, name), getattr(ref, name)
            assert a.dtype == b.dtype and a.shape == b.shape, name
            np.testing.assert_allclose(a, b, rtol=0, atol=TOL, err_msg=name)
            assert np.array_equal(np.isnan(a), np.isnan(b)), name
        assert fast.lost_events == ref.lost_events
    assert fast.lost_events > 0 and len(events) > 1  # the sequence lost and made contacts


@pytest.mark.parametrize(
    "params",
    [
        EstimatorParams(),
        EstimatorParams(pose_position_accel=0.01),
        EstimatorParams(pose_rotation_accel=0.0),  # no rate state
    ],
)
def test_compiled_pose_kalman_filter_equals_the_float_one(params):
    """The filter's kernels around Pinocchio's exp3/log3 against its numpy update, on a noisy
    moving pose with and without a predicted motion: the same estimate and rates to 1e-12."""
    fast = PoseKalmanFilter(0.005, params)
    ref = PoseKalmanFilter(0.005, params, compiled=False)
    rng = np.random.default_rng(9)
    T = np.eye(4)
    for k in range(500):
        T = T.copy()
        T[:3, :3] = pin.exp3(rng.normal(size=3) * 0.01) @ T[:3, :3]
        T[:3, 3] += rng.normal(size=3) * 1e-4
        meas = T.copy()
        meas[:3, 3] += rng.normal(size=3) * 5e-4
        meas[:3, :3] = pin.exp3(rng.normal(size=3) * 5e-3) @ meas[:3, :3]
        motion = None if k % 3 == 0 else pin.exp6(rng.normal(size=6) * 1e-3).homogeneous
        a, b = fast.update(meas, motion), ref.update(meas, motion)
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL, err_msg=f"k={k}")
        np.testing.assert_allclose(fast.v_world, ref.v_world, rtol=0, atol=TOL)
        np.testing.assert_allclose(fast.w_world, ref.w_world, rtol=0, atol=TOL)
    assert fast.position_variance == ref.position_variance


def test_compiled_held_contact_motion_equals_the_float_one():
    """The fingertips' tangent-plane fit (normal equations and motion compiled, numpy's solve
    between) against the numpy one: 3 to 5 holding fingers, motions from 1e-6 to 0.03, some
    refused as implausible: the same verdicts and motions to 1e-12."""
    rng = np.random.default_rng(10)
    fitted = refused = 0
    for k in range(600):
        tips_prev = np.array([pin.exp6(rng.normal(size=6) * 0.3).homogeneous for _ in range(5)])
        scale = 10.0 ** rng.uniform(-6, -1.5)
        obj = pin.exp6(rng.normal(size=6) * scale).homogeneous
        slip = [pin.exp6(rng.normal(size=6) * scale * 0.1).homogeneous for _ in range(5)]
        tips = np.array([obj @ s @ T for s, T in zip(slip, tips_prev, strict=True)])
        p = rng.normal(size=(5, 3)) * 0.03
        n = rng.normal(size=(5, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        held = rng.random(5) < 0.8
        fast, ref = HeldContactMotion(), HeldContactMotion(compiled=False)
        for motion in (fast, ref):
            motion.update(tips_prev, p, n, held)
        a, b = fast.update(tips, p, n, held), ref.update(tips, p, n, held)
        assert (a is None) == (b is None), k
        if a is not None:
            np.testing.assert_allclose(a, b, rtol=0, atol=TOL, err_msg=f"k={k}")
            fitted += 1
        elif held.sum() >= 3:
            refused += 1
    assert fitted > 300 and refused > 0


def _rotations(rng, n):
    return [pin.exp3(w) for w in rng.normal(size=(n, 3))]


def test_rigid_check_equals_the_float_one():
    rng = np.random.default_rng(4)
    cases = []
    for R in _rotations(rng, 200):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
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
    assert verdicts == [validation.is_rigid_python(T) for T in cases]
    assert any(verdicts) and not all(verdicts)


def test_observation_check_equals_the_float_one(mounted):  # noqa: F811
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
    cases.append(dataclasses.replace(obs, q=obs.q[:-1]))
    cases.append(dataclasses.replace(obs, t="0.1 s"))
    # other dtypes: judged by the float check (no kernel compiles for them, none raises)
    for dtype in (np.float32, np.int64, np.complex128, str, object):
        cases.append(dataclasses.replace(obs, q=obs.q.astype(dtype)))
    cases.append(dataclasses.replace(obs, in_contact=obs.in_contact.astype(np.int8)))
    cases.append(dataclasses.replace(obs, p_world_contact=obs.p_world_contact.astype(object)))
    verdicts = [bool(_observation_ok(o, nq, nf)) for o in cases]
    assert verdicts == [_finite_observation(o, nq, nf) for o in cases]
    assert verdicts[0] and not all(verdicts)


def test_observations_of_other_dtypes_give_the_float_ones_commands(mounted):  # noqa: F811
    """float32, integer readings or int8 contact flags are taken as the float implementation
    takes them (converted); strings are refused and counted, as there. A pose of dtype object is
    accepted by both checks; the float implementation then fails in Pinocchio (a
    Boost.Python.ArgumentError), the compiled one converts it."""
    plant, fast, ref = _twins(mounted, ControlParams())
    for _ in range(30):
        obs = plant.observe()
        cmd = fast.step(obs)
        ref.step(obs)
        plant.apply(cmd)
        plant.step()
    obs = plant.observe()
    odd = [
        dataclasses.replace(obs, q=obs.q.astype(np.float32)),
        dataclasses.replace(obs, in_contact=obs.in_contact.astype(np.int8)),
        dataclasses.replace(obs, f_normal=np.round(obs.f_normal).astype(int)),
        dataclasses.replace(obs, q=obs.q.astype(str)),
    ]
    for o in odd:
        a, b = fast.step(o), ref.step(o)
        np.testing.assert_allclose(a.q_target, b.q_target, rtol=0, atol=TOL)
    assert fast.stats == ref.stats and fast.stats["rejected_observations"] == 1
    pose = dataclasses.replace(obs, T_world_object=obs.T_world_object.astype(object))
    assert np.isfinite(fast.step(pose).q_target).all()


@pytest.mark.parametrize("limits", [True, False])
@pytest.mark.parametrize("name", ["shadow", "allegro"])
def test_compiled_inverse_kinematics_equals_the_float_one(request, name, limits):
    hand = request.getfixturevalue(name)
    rng = np.random.default_rng(6)
    params = ControlParams(ik_joint_limits=limits)
    ref = LocalManipulationController(
        hand, 0.005, params, compiled=False, q_rest=hand.random_q(rng)
    )
    nf = len(hand.finger_names)
    blocked = 0
    for trial in range(40):
        q = hand.random_q(rng)
        ref.q_cmd = hand.random_q(rng)
        cfg = hand.configuration(q)
        rows = np.sort(rng.choice(nf, size=rng.integers(1, nf + 1), replace=False))
        points = cfg.tip_positions()[rows] + rng.normal(scale=0.005, size=(rows.size, 3))
        J = cfg.contact_jacobians(points, rows)
        # steps from tiny to clipped (the joint step limit is 0.02 rad)
        dp = rng.normal(scale=10.0 ** rng.uniform(-5, -1), size=(nf, 3))
        q_before = ref.q_cmd.copy()
        q_kept = q_before.copy()
        p = ref.params
        fast = np.full(hand.nq, np.nan)
        gains = np.array(
            [p.ik_damping**2, p.posture_gain * ref.dt, p.max_joint_step, float(limits)]
        )
        # how often a plain step would cross a limit (the limit-aware IK's case)
        for k, row in enumerate(rows):
            idx = hand.finger_v_index[row]
            ok = idx < hand.nv
            JT = J[k].T
            step = JT @ np.linalg.solve(J[k] @ JT + p.ik_damping**2 * np.eye(3), dp[row])
            q_try = q_before[idx[ok]] + step[ok]
            blocked += bool(np.any((q_try < hand.lower[idx[ok]]) | (q_try > hand.upper[idx[ok]])))
        kernels.inverse_kinematics(
            rows,
            dp,
            J,
            hand.finger_v_index,
            q_before,
            ref.q_rest,
            hand.lower,
            hand.upper,
            gains,
            fast,
        )
        ref._ik(rows, dp[rows], J)
        np.testing.assert_allclose(fast, ref.q_cmd, rtol=0, atol=TOL, err_msg=f"trial {trial}")
        np.testing.assert_array_equal(q_before, q_kept)  # the kernel leaves its input alone
        assert not np.array_equal(fast, q_kept)
    assert blocked > 0  # the trials drive joints past their limits


def _twins(mounted, params):  # noqa: F811
    plant, first = geometric_loop(mounted)
    twins = [
        LocalManipulationController(
            first.hand, first.dt, params, q_rest=first.q_rest, compiled=compiled
        )
        for compiled in (True, False)
    ]
    for ctrl in twins:
        ctrl.reset(first.q_cmd)
        ctrl.estimator.n_last[:] = first.estimator.n_last
        ctrl.set_roles(passive=GRASP)
    return plant, *twins


#: the accuracy options off (the law before them) and each on alone; the defaults have all on
ACCURACY_OFF = {
    "kp_position": 16.0,
    "feedforward_lead": 0.0,
    "feedforward_active": False,
    "feedforward_retarget": False,
    "ik_joint_limits": False,
    "estimator": EstimatorParams(pose_filter="lowpass"),
}
LAW_OPTIONS = {
    "defaults": {},
    "accuracy-off": ACCURACY_OFF,
    "lead": {**ACCURACY_OFF, "feedforward_lead": 0.02},
    "active-ff": {**ACCURACY_OFF, "feedforward_active": True},
    "retarget": {**ACCURACY_OFF, "feedforward_retarget": True},
    "ik-limits": {**ACCURACY_OFF, "ik_joint_limits": True},
    "kalman-fingers": {**ACCURACY_OFF, "estimator": EstimatorParams()},
    "kalman-target": {**ACCURACY_OFF, "estimator": EstimatorParams(pose_prediction="target")},
    "no-feedforward": {"feedforward": False},
    "no-damping": {"kd_position": 0.0},
}


@pytest.mark.parametrize(
    "direction, options",
    [("centroid", name) for name in LAW_OPTIONS] + [("normal", "defaults")],
)
def test_compiled_controller_equals_the_float_one_in_the_loop(
    mounted,  # noqa: F811
    direction,
    options,
):
    """The compiled step and step_python fed the same observations, through role changes, an
    exploring finger, a handoff, a target that moves (feedforward and its lead), a large target
    rotation (the clip of eq. 1's error), a re-target where the object is, a bad observation and
    a lost contact, with the accuracy options on and off: the same commands and controller
    state to 1e-12."""
    params = ControlParams(force_direction=direction, **LAW_OPTIONS[options])
    plant, fast, ref = _twins(mounted, params)
    assert fast.compiled and not ref.compiled
    assert getattr(fast.pose_filter, "compiled", True) and not getattr(
        ref.pose_filter, "compiled", False
    )
    T0 = plant.observe().T_world_object.copy()
    turned = T0.copy()
    turned[:3, :3] = pin.exp3(np.array([0.0, 0.0, 0.4])) @ T0[:3, :3]  # beyond max_pose_error
    rf = fast.hand.finger_index("rf")
    checked = 0
    for k in range(360):
        obs = plant.observe()
        for ctrl in (fast, ref):
            if 20 <= k < 60:  # a turning target: the feedforward (and its lead) moves
                step = pin.exp3(np.array([0.0, 0.0, 0.002 * (k - 19)]))
                moving = T0.copy()
                moving[:3, :3] = step @ T0[:3, :3]
                ctrl.set_target(moving)
            if k == 60:
                ctrl.set_target(turned)
            if k == 100:  # hold where it is: a re-target to the controller's own estimate
                ctrl.set_target(ctrl.T_object)
            if k == 120:
                ctrl.set_target(T0)
                ctrl.set_roles(passive=("th", "ff", "mf"), active="rf")
                ctrl.set_tangent_velocity("rf", np.array([0.002, -0.001, 0.0005]))
            if 140 <= k < 180:  # the target turns while rf explores (its feedforward)
                moving = T0.copy()
                moving[:3, :3] = pin.exp3(np.array([0.002 * (k - 139), 0.0, 0.0])) @ T0[:3, :3]
                ctrl.set_target(moving)
            if k == 180:
                ctrl.set_target(T0)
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
        a, b = fast.step(obs), ref.step(obs)
        np.testing.assert_allclose(a.q_target, b.q_target, rtol=0, atol=TOL, err_msg=f"k={k}")
        np.testing.assert_allclose(fast.T_object, ref.T_object, rtol=0, atol=TOL, err_msg=f"k={k}")
        for name in ("f_desired", "f_normal_setpoint", "force_error_prev"):
            np.testing.assert_allclose(
                getattr(fast, name), getattr(ref, name), rtol=0, atol=TOL, err_msg=name
            )
        assert fast.last_record == ref.last_record
        checked += 1
        plant.apply(a)
        plant.step()
    assert fast.stats == ref.stats
    assert fast.stats["rejected_observations"] == 1 and fast.stats["lost_contacts"] >= 1
    assert checked == 360


def test_3x3_inverse_equals_numpys():
    """The IK's damped Gram matrices (and general ones) inverted as numpy's ``inv`` does."""
    from handctl.hand import batched_inv

    rng = np.random.default_rng(8)
    for _ in range(2000):
        J = rng.normal(size=(3, 5)) * 10.0 ** rng.uniform(-3, 0)
        G = J @ J.T + 0.005**2 * np.eye(3) if rng.random() < 0.7 else rng.normal(size=(3, 3))
        np.testing.assert_allclose(
            kernels._inverse3(G), batched_inv(G[None])[0], rtol=1e-12, atol=0
        )
    singular = np.ones((3, 3))
    assert np.isnan(kernels._inverse3(singular)).all()
