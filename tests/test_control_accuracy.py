"""The controller's levers of Fig. 5's accuracy: limit-aware IK, feedforward lead, set-points.

Known answers on the Shadow Hand at its Fig. 5 grasp: a contact displacement that drives a
joint past its limit is still realised by the finger's other joints; the lead adds its multiple
of the target twist's change and nothing to a steady twist; re-targeting to the controller's own
estimate is not a motion of the target.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handctl.controller.control import ControlParams, LocalManipulationController
from handctl.model.synthesis import synthesize_sphere_grasp

DT = 0.005


@pytest.fixture(scope="module")
def mounted():
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow")
    return hand, synthesize_sphere_grasp(hand, 0.025)


def _realised(ctrl, hand, rows, q0, points):
    """Contact displacements (k, 3) [m] the joint step q_cmd - q0 makes at ``points``."""
    cfg = hand.configuration(q0)
    J = cfg.contact_jacobians(points, rows)
    idx = hand.finger_v_index[rows]
    dq = np.append(ctrl.q_cmd - q0, 0.0)[idx]
    return np.einsum("kij,kj->ki", J, dq)


def _error_past_the_limit(hand, grasp, limits: bool) -> float:
    """Relative error of the thumb's realised displacement when the IK asks THJ3, at its lower
    limit, for most of a displacement beyond it."""
    th = hand.finger_index("th")
    j3 = hand.joint_names.index("rh_THJ3")
    q0 = grasp.q.copy()
    q0[j3] = hand.lower[j3]  # the thumb's THJ3 at its limit, as in a 10 deg turn about x
    params = ControlParams(ik_joint_limits=limits, posture_gain=0.0)
    ctrl = LocalManipulationController(hand, DT, params, q_rest=q0)
    ctrl.reset(q0)
    rows = np.array([th])
    cfg = hand.configuration(q0)
    points = cfg.tip_positions()[rows]
    J = cfg.contact_jacobians(points, rows)
    col = list(hand.finger_v_index[th]).index(j3)
    # a displacement the unconstrained solution makes mostly with THJ3, downwards
    dp = -J[0][:, col] / np.linalg.norm(J[0][:, col]) * 2e-4
    dp_fingers = np.zeros((len(hand.finger_names), 3))
    dp_fingers[th] = dp
    ctrl.ik.solve(rows, dp_fingers, J)
    got = _realised(ctrl, hand, rows, q0, points)[0]
    assert ctrl.q_cmd[j3] == hand.lower[j3]  # the limit holds either way
    return float(np.linalg.norm(got - dp) / np.linalg.norm(dp))


def test_ik_realises_the_displacement_past_a_joint_limit(mounted):
    hand, grasp = mounted
    aware = _error_past_the_limit(hand, grasp, limits=True)
    clipped = _error_past_the_limit(hand, grasp, limits=False)
    # the other four joints take it over (measured 0.077 on the native OpenBLAS kernel and
    # under OPENBLAS_CORETYPE=Prescott, the shipped grasp; the damping keeps a few per cent)
    assert aware < 0.1
    # clipped at the limit, what THJ3 would have made is lost (measured 0.554 on both kernels;
    # 0.389 and 0.52 from the grasps two machines' searches gave before the grasp was
    # shipped): several times the limit-aware error
    assert clipped > 0.25 and clipped > 3 * aware


def test_lead_adds_the_change_of_the_target_twist(mounted):
    hand, grasp = mounted
    ctrl = LocalManipulationController(hand, DT, ControlParams(feedforward_lead=0.02))
    xi1 = np.array([1e-4, 0.0, -2e-4, 1e-3, 0.0, 5e-4])
    xi2 = np.array([2e-4, 1e-4, -2e-4, 2e-3, -1e-3, 5e-4])
    F1, F2 = pin.exp6(xi1).homogeneous, pin.exp6(xi2).homogeneous
    assert np.allclose(ctrl.law.lead(F1), F1, atol=1e-15)  # first: no change to lead by
    assert np.allclose(ctrl.law.lead(F1), F1, atol=1e-15)  # steady twist: the motion itself
    led = pin.log6(ctrl.law.lead(F2)).vector
    assert np.allclose(led, xi2 + (0.02 / DT) * (xi2 - xi1), atol=1e-15)


@pytest.mark.parametrize("retarget_is_motion", [False, True])
def test_retarget_to_the_estimate_is_a_set_point(mounted, retarget_is_motion):
    hand, grasp = mounted
    ctrl = LocalManipulationController(
        hand, DT, ControlParams(feedforward_retarget=retarget_is_motion), q_rest=grasp.q
    )
    ctrl.reset(grasp.q, grasp.T_world_object())
    ctrl.pose_filter.update(grasp.T_world_object())
    ctrl.T_target_prev = ctrl.T_target.copy()
    estimate = grasp.T_world_object()
    estimate[:3, 3] += (0.002, 0.0, -0.001)
    ctrl.pose_filter.T = estimate
    ctrl.set_target(ctrl.T_object)
    F = ctrl.T_target @ np.linalg.inv(ctrl.T_target_prev)
    if retarget_is_motion:
        assert np.allclose(F[:3, 3], (0.002, 0.0, -0.001), atol=1e-12)
    else:
        assert np.allclose(F, np.eye(4), atol=1e-15)
    # any other target is a motion of the target
    moved = ctrl.T_object.copy()
    moved[0, 3] += 1e-4
    ctrl.T_target_prev = ctrl.T_target.copy()
    ctrl.set_target(moved)
    F = ctrl.T_target @ np.linalg.inv(ctrl.T_target_prev)
    assert np.allclose(F[:3, 3], (1e-4, 0.0, 0.0), atol=1e-12)
