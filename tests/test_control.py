"""The local manipulation controller: the control law on the geometric plant, faults, MuJoCo.

The geometric plant has no friction and no dynamics, so it tests the laws themselves (force
regulation, contact seeking, fault handling); the MuJoCo test asserts the paper's figures on a
short Fig. 5 run under the paper's noise.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handctl.benchmarks.harness import PREGRASP_GAP
from handctl.controller.control import ControlParams, LocalManipulationController
from handctl.controller.estimation import EstimatorParams
from handctl.errors import ControlError, ParameterError
from handctl.model.synthesis import synthesize_sphere_grasp
from handctl.plant import Observation
from handctl.run.scenarios import retract

GRASP = ("th", "ff", "mf", "rf")


@pytest.fixture(scope="module")
def mounted():
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow")
    return hand, synthesize_sphere_grasp(hand, 0.025)


def geometric_loop(mounted, noise=None, faults=None, seed=0, posture_gain=None):
    from handctl.sim.geometric import GeometricPlant
    from handctl.sim.sensing import SensingFaults, SensorNoise

    hand, grasp = mounted
    plant = GeometricPlant(
        hand,
        noise=noise or SensorNoise.off(),
        faults=faults or SensingFaults(),
        T_world_object=grasp.T_world_object(),
    )
    q_pre = retract(hand, grasp.q, grasp.fingers, grasp.n_world_contact, PREGRASP_GAP)
    plant.reset(q_pre, grasp.T_world_object(), seed=seed)
    # the plant has no friction: the fingertips slide over the frozen object, so the pose
    # filter predicts with the target's motion, not with the holding fingertips' (no slip)
    params = ControlParams(estimator=EstimatorParams(pose_prediction="target"))
    if posture_gain is not None:
        params = dataclasses.replace(params, posture_gain=posture_gain)
    ctrl = LocalManipulationController(hand, plant.control_dt, params, q_rest=grasp.q)
    ctrl.reset(q_pre)
    for finger, n in zip(grasp.fingers, grasp.n_world_contact, strict=True):
        ctrl.set_approach(finger, n)
    ctrl.set_roles(passive=GRASP)
    return plant, ctrl


def run(plant, ctrl, seconds):
    commands = []
    for _ in range(int(round(seconds / plant.control_dt))):
        obs = plant.observe()
        cmd = ctrl.step(obs)
        plant.apply(cmd)
        plant.step()
        commands.append(cmd.q_target)
    return np.array(commands)


def test_fingers_close_onto_the_object_and_regulate_the_planned_forces(mounted):
    plant, ctrl = geometric_loop(mounted)
    assert not plant.observe().in_contact.any()  # the pre-grasp leaves a gap
    run(plant, ctrl, 1.5)
    obs = plant.observe()
    rows = plant.hand.finger_indices(GRASP)
    assert obs.in_contact[rows].all()
    # the measured normal force matches the planned force's normal component within 5 %
    setpoint = ctrl.f_normal_setpoint[rows]
    assert np.all(ctrl.f_desired[rows] > 0) and np.all(setpoint > 0)
    np.testing.assert_allclose(obs.f_normal[rows], setpoint, rtol=0.05)


def test_force_error_decreases_and_output_vanishes_at_the_goal(mounted):
    # the force law alone: the posture's null-space pull (posture_gain, 0.5 by default) presses
    # a redundant finger against its contact where its null space is not exactly tangent, and
    # leaves a slowly decaying error (the shipped grasp's thumb: 3.6-4.0 mN over 1-2 s; 0.0 mN
    # without the pull, native kernel and Prescott alike)
    plant, ctrl = geometric_loop(mounted, posture_gain=0.0)
    rows = plant.hand.finger_indices(GRASP)
    errors, steps = [], []
    q_prev = None
    for _ in range(400):
        obs = plant.observe()
        cmd = ctrl.step(obs)
        plant.apply(cmd)
        plant.step()
        if ctrl.estimator.valid[rows].all():
            errors.append(np.abs(ctrl.f_normal_setpoint[rows] - obs.f_normal[rows]).max())
        if q_prev is not None:
            steps.append(np.abs(cmd.q_target - q_prev).max())
        q_prev = cmd.q_target
    errors, steps = np.array(errors), np.array(steps)
    windows = np.array([errors[k : k + 50].mean() for k in range(0, len(errors) - 49, 50)])
    # decreasing until converged, then below 1 mN
    above = windows[windows > 1e-3]
    assert np.all(np.diff(above) < 0), windows
    assert np.all(windows[len(above) :] < 1e-3) and len(above) < len(windows), windows
    # at the goal the output vanishes
    assert steps[-50:].max() < 0.02 * steps.max()
    assert np.all(np.diff(steps[-50:]) <= 1e-9)


def test_lost_contact_reapproaches_along_last_normal(mounted):
    from handctl.sim.sensing import Dropout, SensingFaults

    # the ring finger's sensor goes dark for 0.3 s (longer than the estimator's grace period)
    faults = SensingFaults(dropouts=(Dropout("rf", 1.0, 1.3),))
    plant, ctrl = geometric_loop(mounted, faults=faults)
    run(plant, ctrl, 1.0)
    i = plant.hand.finger_index("rf")
    tip_before = plant.tip_positions()[i].copy()
    n_last = ctrl.estimator.n_world[i].copy()
    run(plant, ctrl, 0.25)
    assert ctrl.stats["lost_contacts"] >= 1
    moved = plant.tip_positions()[i] - tip_before
    # it moved towards the object, along its last normal
    assert moved @ -n_last > 0.5 * np.linalg.norm(moved) > 0
    run(plant, ctrl, 0.8)
    assert ctrl.estimator.valid[i]  # contact re-established


def test_a_free_finger_moves_its_pad_at_the_free_velocity(mounted):
    # the ring finger lets go (free) and its pad is moved 4 mm out along its contact normal and
    # 3 mm sideways at up to 20 mm/s, by the IK at the pad: the pad ends within 0.5 mm of where
    # the velocity took it, off the surface
    plant, ctrl = geometric_loop(mounted)
    run(plant, ctrl, 1.0)
    hand = plant.hand
    i = hand.finger_index("rf")
    n = ctrl.estimator.n_world[i].copy()
    side = np.cross(n, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    ctrl.set_roles(passive=("th", "ff", "mf"))
    start = ctrl.cfg.tip_position("rf")
    goal = start + 0.004 * n + 0.003 * side
    with pytest.raises(ControlError, match="free velocity"):
        ctrl.set_free_velocity("rf", np.array([np.nan, 0.0, 0.0]))
    for _ in range(int(round(0.4 / plant.control_dt))):
        obs = plant.observe()
        ctrl.cfg.update(obs.q)
        d = goal - ctrl.cfg.tip_position("rf")
        dist = np.linalg.norm(d)
        ctrl.set_free_velocity("rf", d / dist * min(0.02, 20.0 * dist) if dist > 1e-6 else 0 * d)
        plant.apply(ctrl.step(obs))
        plant.step()
    ctrl.cfg.update(plant.observe().q)
    assert np.linalg.norm(ctrl.cfg.tip_position("rf") - goal) < 5e-4
    assert not ctrl.estimator.valid[i]  # it left the surface


def test_nan_observation_is_rejected_and_last_command_held(mounted):
    plant, ctrl = geometric_loop(mounted)
    run(plant, ctrl, 0.3)
    obs = plant.observe()
    good = ctrl.step(obs).q_target
    for field in ("q", "f_normal", "T_world_object"):
        bad_value = np.array(getattr(obs, field), dtype=float)
        bad_value.flat[0] = np.nan
        fields = {k: getattr(obs, k) for k in Observation.__dataclass_fields__}
        fields[field] = bad_value
        cmd = ctrl.step(Observation(**fields))
        assert np.all(np.isfinite(cmd.q_target))
        np.testing.assert_array_equal(cmd.q_target, good)
    assert ctrl.stats["rejected_observations"] == 3


def test_bad_parameters_and_calls():
    with pytest.raises(ParameterError, match="force_direction"):
        ControlParams(force_direction="sideways")
    with pytest.raises(ParameterError, match="f_min <= f_nominal"):
        ControlParams(f_min=2.0, f_nominal=1.0)
    with pytest.raises(ParameterError, match="kp_position"):
        ControlParams(kp_position=-1.0)


def test_roles_are_checked(mounted):
    hand, grasp = mounted
    ctrl = LocalManipulationController(hand, 0.005, q_rest=grasp.q)
    with pytest.raises(ControlError, match="cannot be passive and active"):
        ctrl.set_roles(passive=("th", "ff"), active="ff")
    with pytest.raises(Exception, match="unknown finger 'xx'"):
        ctrl.set_roles(passive=("xx",))
    with pytest.raises(ControlError, match="reset"):
        ctrl.step(None)


@pytest.fixture(scope="module")
def fig5_runs():
    """Fig. 5 (paper noise, gravity on, 50 g sphere) on seeds 0 and 1 from the shipped grasp."""
    from handctl.benchmarks.exp_fig5 import run_fig5
    from handctl.benchmarks.harness import Setup

    return [run_fig5(seed, Setup(noise="paper", mass=0.05)) for seed in (0, 1)]


def test_fig5_short_run_on_mujoco_holds_and_meets_the_papers_position_figure(fig5_runs):
    # measured on the shipped grasp, native kernel and Prescott alike: 0.311 and 0.312 mm (100
    # fresh seeds: 0.446 mm at worst)
    for s in fig5_runs:
        assert not s["dropped"]
        assert s["contacts_lost"] == 0 and not s["true_contact_lost"]
        assert s["position_error_max_m"] < 1e-3


@pytest.mark.xfail(
    strict=True,
    reason="issue 21: from the shipped grasp the paper's orientation figure (0.01 rad) is met on "
    "37 of 100 fresh seeds; seed 0 gives 0.0123 rad on both BLAS kernels (README)",
)
def test_fig5_short_run_on_mujoco_meets_the_papers_orientation_figure(fig5_runs):
    assert fig5_runs[0]["orientation_error_max_rad"] < 0.01
