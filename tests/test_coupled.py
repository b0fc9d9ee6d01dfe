"""Coupled mode (issue 17): the Shadow Hand as it is built, J1 following J2 in F, M, R and L.

The map q = C q_a + q0 of the hand description, the actuated Jacobians J_a = J C against finite
differences through C, the controller's IK over q_a keeping its commands on
the coupling, and a MuJoCo plant that cannot follow a target off the coupling and says so.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_control import GRASP

from handctl.controller.control import ControlParams, LocalManipulationController
from handctl.errors import HandModelError
from handctl.model.hand import (
    SHADOW_J1_J2_RATIO,
    HandDescription,
    HandModel,
    JointCoupling,
    shadow_description,
    shadow_hand,
)
from handctl.planning.prediction import HoldPredictor
from handctl.plant import Command
from handctl.run.scenarios import retract

COUPLED = ("FF", "MF", "RF", "LF")


@pytest.fixture(scope="module")
def coupled():
    return shadow_hand(coupled=True)


@pytest.fixture(scope="module")
def coupled_mounted():
    from handctl.model.synthesis import GraspSynthesisParams, synthesize_sphere_grasp
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow", coupled=True)
    # two starts (the experiments' twelve take ~20 s uncached): a grasp, not the best one
    return hand, synthesize_sphere_grasp(hand, 0.025, params=GraspSynthesisParams(starts=2))


def random_q_a(hand, rng, margin=0.05):
    """A uniform q_a (na,) in the actuated ranges shrunk by ``margin`` of each range a side."""
    span = hand.upper_a - hand.lower_a
    return rng.uniform(hand.lower_a + margin * span, hand.upper_a - margin * span)


def test_without_couplings_the_map_is_the_identity(shadow):
    assert not shadow.coupled and shadow.na == shadow.nv
    np.testing.assert_array_equal(shadow.C, np.eye(shadow.nv))
    np.testing.assert_array_equal(shadow.finger_a_index, shadow.finger_v_index)
    np.testing.assert_array_equal(shadow.lower_a, shadow.lower)
    np.testing.assert_array_equal(shadow.upper_a, shadow.upper)


def test_coupled_shadow_has_18_actuated_finger_joints(coupled):
    assert coupled.coupled and coupled.nv == 22 and coupled.na == 18
    for f in COUPLED:
        assert f"rh_{f}J1" not in coupled.actuated_names
        j1, j2 = coupled.joint_index(f"rh_{f}J1"), coupled.joint_index(f"rh_{f}J2")
        a = coupled.actuated_names.index(f"rh_{f}J2")
        assert coupled.C[j2, a] == 1.0 and coupled.C[j1, a] == SHADOW_J1_J2_RATIO
        # J1 reaches its upper limit first: J2's actuated range ends at 1.571 / ratio
        assert coupled.upper_a[a] == pytest.approx(1.571 / SHADOW_J1_J2_RATIO)
    # every fore/middle/ring finger moves by 3 actuated coordinates, the little finger by 4
    for finger, n in (("ff", 3), ("mf", 3), ("rf", 3), ("lf", 4), ("th", 5)):
        assert len(coupled.finger_actuated_indices(finger)) == n


def test_actuated_limits_are_the_joint_limits_on_q(coupled, rng):
    """A box on q_a is exactly the joint limits on q = C q_a: inside it every joint is within its
    limits, and a step past one of its ends takes some joint past its limit."""
    for _ in range(50):
        q_a = random_q_a(coupled, rng, margin=0.0)
        q = coupled.full_q(q_a)
        assert coupled.within_limits(q) and coupled.coupling_residual(q) < 1e-15
        np.testing.assert_allclose(coupled.actuated_q(q), q_a, rtol=0, atol=1e-15)
    for a in range(coupled.na):
        for end, step in ((coupled.lower_a, -1e-6), (coupled.upper_a, 1e-6)):
            q_a = 0.5 * (coupled.lower_a + coupled.upper_a)
            q_a[a] = end[a]
            assert coupled.within_limits(coupled.full_q(q_a), tol=0.0)
            q_a[a] = end[a] + step
            assert not coupled.within_limits(coupled.full_q(q_a), tol=0.0)


def test_actuated_jacobians_against_finite_differences_through_C(coupled, rng):
    """J_a = J C of a material point on each distal link against central differences of that
    point's position over q = C q_a (h = 1e-6): the batched blocks, the per-finger Jacobian and
    ``actuated_jacobian`` of the full point Jacobian."""
    h = 1e-6
    cfg, probe = coupled.configuration(), coupled.configuration()
    worst = 0.0
    for _ in range(8):
        q_a = random_q_a(coupled, rng)
        cfg.update(coupled.full_q(q_a))
        T = cfg.tip_transforms()
        offsets = rng.normal(scale=0.005, size=(len(coupled.finger_names), 3))
        points = T[:, :3, 3] + offsets  # one material point per finger, off the pad centre
        local = np.einsum("kji,kj->ki", T[:, :3, :3], offsets)  # in the tip frame
        blocks = coupled.actuated_blocks(cfg.contact_jacobians(points))  # (nf, 3, wa)
        fd = np.zeros((len(coupled.finger_names), 3, coupled.na))
        for a in range(coupled.na):
            moved = []
            for sign in (1.0, -1.0):
                dq_a = q_a.copy()
                dq_a[a] += sign * h
                probe.update(coupled.full_q(dq_a))
                Tp = probe.tip_transforms()
                moved.append(Tp[:, :3, 3] + np.einsum("kij,kj->ki", Tp[:, :3, :3], local))
            fd[:, :, a] = (moved[0] - moved[1]) / (2 * h)
        for i, finger in enumerate(coupled.finger_names):
            cols = coupled.finger_actuated_indices(finger)
            J_full = coupled.actuated_jacobian(cfg.point_jacobian(finger, points[i]))
            np.testing.assert_allclose(J_full, fd[i], rtol=0, atol=1e-8)
            np.testing.assert_allclose(blocks[i][:, : len(cols)], fd[i][:, cols], atol=1e-8)
            np.testing.assert_array_equal(blocks[i][:, len(cols) :], 0.0)
            J_i = cfg.actuated_finger_jacobian(finger, points[i])
            np.testing.assert_allclose(J_i, fd[i][:, cols], rtol=0, atol=1e-8)
            worst = max(worst, np.abs(J_i).max())
    assert worst > 0.05  # the Jacobians are not trivially small [m/rad]


def test_manipulability_is_over_the_actuated_coordinates(coupled, shadow, rng):
    q = coupled.full_q(random_q_a(coupled, rng))
    cc, cu = coupled.configuration(q), shadow.configuration(q)
    m_c, m_u = cc.manipulabilities(), cu.manipulabilities()
    for i, finger in enumerate(coupled.finger_names):
        J = cc.actuated_finger_jacobian(finger)
        assert m_c[i] == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-12)
        assert m_c[i] == pytest.approx(cc.manipulability(finger), rel=1e-12)
    # the thumb is the same finger in both modes; a coupled finger's measure is another one
    th = coupled.finger_index("th")
    assert m_c[th] == pytest.approx(m_u[th], rel=1e-12)
    for f in ("ff", "mf", "rf", "lf"):
        i = coupled.finger_index(f)
        assert abs(m_c[i] - m_u[i]) > 1e-3 * m_u[i]


def test_coupled_ik_respects_the_coupling_and_is_damped_least_squares(coupled, rng):
    """The IK over q_a from random targets and steps: commands on the coupling to 1e-9 rad and
    within the joint limits, the step the damped least squares over the finger's actuated
    coordinates plus the posture pull in its null space (its equation in numpy, 1e-9)."""
    params = ControlParams()
    ctrl = LocalManipulationController(coupled, 0.005, params)
    nf = len(coupled.finger_names)
    damping_sq, posture = params.ik_damping**2, params.posture_gain * 0.005
    checked = 0
    for trial in range(40):
        ctrl.q_rest = coupled.full_q(random_q_a(coupled, rng))
        if trial % 2:
            ctrl.reset(coupled.random_q(rng))  # off the coupling: reset projects it
            assert coupled.coupling_residual(ctrl.q_cmd) < 1e-9
        else:  # targets replaced from outside, off the coupling: the IK starts from the nearest
            ctrl.q_cmd = coupled.random_q(rng)
        cfg = coupled.configuration(coupled.full_q(random_q_a(coupled, rng)))
        rows = np.sort(rng.choice(nf, size=rng.integers(1, nf + 1), replace=False))
        J = coupled.actuated_blocks(cfg.contact_jacobians(None, rows), rows)
        dp = rng.normal(scale=10.0 ** rng.uniform(-5, -2), size=(nf, 3))
        q_a = ctrl.ik.q_cmd_a.copy()
        ctrl.ik.solve(rows, dp, J)
        assert coupled.coupling_residual(ctrl.q_cmd) < 1e-9
        assert coupled.within_limits(ctrl.q_cmd, tol=0.0)
        # known answer where nothing is blocked or clipped: the damped least-squares step over
        # the finger's actuated coordinates, plus the posture pull in its null space
        for k, row in enumerate(rows):
            idx = coupled.finger_a_index[row]
            idx = idx[idx < coupled.na]
            Jk = J[k][:, : len(idx)]
            pinv = Jk.T @ np.linalg.inv(Jk @ Jk.T + damping_sq * np.eye(3))
            step = pinv @ dp[row]
            step += (np.eye(len(idx)) - pinv @ Jk) @ (posture * (ctrl.ik.q_rest_a - q_a)[idx])
            inside = np.all(q_a[idx] + pinv @ dp[row] > coupled.lower_a[idx])
            inside &= np.all(q_a[idx] + pinv @ dp[row] < coupled.upper_a[idx])
            if inside and np.abs(step).max() < 0.02:
                np.testing.assert_allclose(ctrl.ik.q_cmd_a[idx] - q_a[idx], step, rtol=0, atol=1e-9)
                checked += 1
    assert checked > 20


def test_coupled_controller_in_the_loop_stays_on_the_coupling(coupled_mounted):
    """The coupled controller holding and exploring on the geometric plant: every command on
    the coupling to 1e-9 rad; the fingers close and keep their contacts."""
    from handctl.benchmarks.harness import PREGRASP_GAP
    from handctl.sim.geometric import GeometricPlant
    from handctl.sim.sensing import SensorNoise

    hand, grasp = coupled_mounted
    assert hand.coupling_residual(grasp.q) < 1e-12
    plant = GeometricPlant(hand, noise=SensorNoise.off(), T_world_object=grasp.T_world_object())
    q_pre = retract(hand, grasp.q, grasp.fingers, grasp.n_world_contact, PREGRASP_GAP)
    assert hand.coupling_residual(q_pre) < 1e-12
    plant.reset(q_pre, grasp.T_world_object())
    ctrl = LocalManipulationController(hand, plant.control_dt, q_rest=grasp.q)
    ctrl.reset(q_pre)
    for finger, n in zip(grasp.fingers, grasp.n_world_contact, strict=True):
        ctrl.set_approach(finger, n)
    ctrl.set_roles(passive=GRASP)
    moved = 0.0
    for k in range(200):
        obs = plant.observe()
        if k == 100:
            ctrl.set_roles(passive=("th", "ff", "mf"), active="rf")
            ctrl.set_tangent_velocity("rf", np.array([0.002, -0.001, 0.0005]))
        cmd = ctrl.step(obs)
        assert hand.coupling_residual(cmd.q_target) < 1e-9
        moved = max(moved, float(np.abs(cmd.q_target - q_pre).max()))
        plant.step(cmd)
    assert moved > 0.01  # the fingers closed and moved [rad]
    assert all(plant.observe().in_contact[hand.finger_indices(GRASP)])


def test_hold_prediction_moves_the_actuated_coordinates(coupled, rng):
    q = coupled.full_q(random_q_a(coupled, rng, margin=0.25))
    cfg = coupled.configuration(q)
    p = cfg.tip_position("ff")
    targets = p + rng.normal(scale=0.002, size=(4, 3))
    pred = HoldPredictor(coupled, iterations=4).predict("ff", q, p, targets)
    assert pred.residual.max() < 2e-4  # reached (3 actuated coordinates, a 3-D point)
    for qk in pred.q:
        assert coupled.coupling_residual(qk) < 1e-12


def test_coupling_errors_name_what_is_wrong():
    d = shadow_description()

    def build(*couplings):
        return HandModel(
            HandDescription(d.name, d.urdf_path, d.fingers, d.locked_joints, couplings)
        )

    with pytest.raises(HandModelError, match="not in the model"):
        build(JointCoupling("rh_FFJ2", "rh_XXJ1"))
    with pytest.raises(HandModelError, match="non-zero"):
        build(JointCoupling("rh_FFJ2", "rh_FFJ1", 0.0))
    with pytest.raises(HandModelError, match="not a follower"):
        build(JointCoupling("rh_FFJ3", "rh_FFJ2"), JointCoupling("rh_FFJ2", "rh_FFJ1"))
    with pytest.raises(HandModelError, match="two leaders"):
        build(JointCoupling("rh_FFJ2", "rh_FFJ1"), JointCoupling("rh_FFJ3", "rh_FFJ1"))
    with pytest.raises(HandModelError, match="no range"):
        build(JointCoupling("rh_FFJ2", "rh_FFJ1", 1.0, 5.0))
    with pytest.raises(HandModelError, match="q_a must be"):
        shadow_hand(coupled=True).full_q(np.zeros(22))


def test_coupled_mujoco_plant_cannot_reach_an_uncoupled_target_and_reports_it():
    """Servos on the 18 actuated joints, J1 held on the coupling by a joint equality: a coupled
    target is reached, one with J1 off the coupling is not (the hand goes to the nearest coupled
    posture), and every such command is counted with its residual."""
    from handctl.sim.mujoco_plant import MujocoPlant
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow", coupled=True)
    plant = MujocoPlant(hand, on_warning="raise")
    assert plant.model.nu == 18
    q = hand.coupled_clamp(hand.neutral())
    plant.reset(q)
    plant.release_object()
    j1, j2 = hand.joint_index("rh_FFJ1"), hand.joint_index("rh_FFJ2")
    reachable = q.copy()
    reachable[j2] = 0.8
    reachable[j1] = SHADOW_J1_J2_RATIO * 0.8
    for _ in range(100):
        plant.step(Command(reachable))
    reached = plant.observe().q
    assert abs(reached[j1] - reachable[j1]) < 2e-3 and abs(reached[j2] - 0.8) < 2e-3
    assert plant.stats["uncoupled_targets"] == 0
    off = reachable.copy()
    off[j1] = 0.1  # J1 straight while J2 is bent: no Shadow finger can do that
    for _ in range(100):
        plant.step(Command(off))
    reached = plant.observe().q
    nearest = hand.coupled_clamp(off)  # the coupled posture nearest the target
    assert np.abs(reached - off).max() > 0.3  # not followed
    assert np.abs(reached - nearest).max() < 2e-3  # the nearest the hand can do
    assert abs(reached[j1] - SHADOW_J1_J2_RATIO * reached[j2]) < 1e-4  # on the coupling
    assert plant.stats["uncoupled_targets"] == 100
    expected = hand.coupling_residual(off)
    assert plant.stats["coupling_residual_max"] == pytest.approx(expected, rel=1e-9)
    assert expected > 0.3
