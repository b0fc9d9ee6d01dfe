"""HandModel and HandConfiguration: Jacobians against finite differences, manipulability, limits."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handctl.errors import HandModelError
from handctl.model.hand import FingerSpec, HandDescription, HandModel, shadow_hand

H = 1e-6  # finite-difference step on the manifold [rad]


def material_point_velocity_fd(hand, q, finger, p_world, k):
    """Finite-difference velocity of the finger's material point at p_world for dq = e_k."""
    cfg = hand.configuration(q)
    T_world_tip = cfg.tip_pose(finger)
    p_tip = np.linalg.solve(T_world_tip, np.r_[p_world, 1.0])
    dq = np.zeros(hand.nv)
    dq[k] = H
    moved = hand.configuration(pin.integrate(hand.model, q, dq)).tip_pose(finger)
    return ((moved @ p_tip)[:3] - p_world) / H


def test_both_hands_load(shadow, allegro):
    assert shadow.nq == 22  # the paper's 22 finger joints; the wrist is locked by default
    assert shadow.finger_names == ("th", "ff", "mf", "rf", "lf")
    assert allegro.nq == 16
    assert allegro.finger_names == ("th", "ff", "mf", "rf")
    assert shadow_hand(free_wrist=True).nq == 24


def test_point_jacobian_matches_finite_differences(hand, rng):
    for _ in range(3):
        q = hand.random_q(rng)
        cfg = hand.configuration(q)
        for finger in hand.finger_names:
            p = cfg.tip_position(finger) + rng.normal(scale=0.01, size=3)
            J = cfg.point_jacobian(finger, p)
            J_fd = np.column_stack(
                [material_point_velocity_fd(hand, q, finger, p, k) for k in range(hand.nv)]
            )
            np.testing.assert_allclose(J, J_fd, atol=1e-6)


def test_jacobian_only_moves_with_own_joints(hand, rng):
    cfg = hand.configuration(hand.random_q(rng))
    for finger in hand.finger_names:
        J = cfg.point_jacobian(finger)
        others = np.setdiff1d(np.arange(hand.nv), hand.finger_joint_indices(finger))
        assert np.all(J[:, others] == 0.0)
        np.testing.assert_array_equal(
            cfg.finger_jacobian(finger), J[:, hand.finger_joint_indices(finger)]
        )


def test_batched_contact_jacobians_equal_per_finger(hand, rng):
    cfg = hand.configuration(hand.random_q(rng))
    p = cfg.tip_positions() + rng.normal(scale=0.005, size=(len(hand.finger_names), 3))
    J_batch, m_batch = cfg.contact_kinematics(p)
    rows = hand.finger_indices(hand.finger_names[1:])
    J_sub, m_sub = cfg.contact_kinematics(p[1:], rows)
    np.testing.assert_array_equal(J_sub, J_batch[1:])
    np.testing.assert_array_equal(m_sub, m_batch[1:])
    for i, finger in enumerate(hand.finger_names):
        cols = hand.finger_v_index[i]
        real = cols < hand.nv
        np.testing.assert_allclose(J_batch[i][:, real], cfg.finger_jacobian(finger, p[i]))
        assert np.all(J_batch[i][:, ~real] == 0.0)
        J_i = cfg.finger_jacobian(finger, p[i])
        # sqrt(det(J J^T)) is the product of J's singular values
        assert m_batch[i] == pytest.approx(np.prod(np.linalg.svd(J_i, compute_uv=False)), rel=1e-9)
        assert cfg.manipulability(finger, p[i]) == pytest.approx(m_batch[i], rel=1e-12)


def test_manipulability_vanishes_for_a_stretched_finger(hand):
    """All flexion joints at 0 put the finger's flexion velocities on one line: rank 2."""
    q = np.clip(np.zeros(hand.nq), hand.lower, hand.upper)
    cfg = hand.configuration(q)
    bent = hand.configuration(np.clip(np.full(hand.nq, 0.5), hand.lower, hand.upper))
    finger = "ff"
    assert cfg.manipulability(finger) < 1e-9
    assert bent.manipulability(finger) > 1e-6


def test_mount_transform_moves_every_tip(rng):
    R = pin.utils.rpyToMatrix(0.3, -1.2, 2.0)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.1, -0.2, 0.3]
    base, mounted = shadow_hand(), shadow_hand(T_world_base=T)
    q = base.random_q(rng)
    p0 = base.configuration(q).tip_positions()
    p1 = mounted.configuration(q).tip_positions()
    np.testing.assert_allclose(p1, p0 @ R.T + T[:3, 3], atol=1e-12)
    # Jacobians rotate with the mount as well
    J0 = base.configuration(q).point_jacobian("th")
    J1 = mounted.configuration(q).point_jacobian("th")
    np.testing.assert_allclose(J1, R @ J0, atol=1e-12)


def test_joint_limits_checked_and_clamped(hand, rng):
    q = hand.random_q(rng)
    assert hand.within_limits(q)
    wild = q + rng.choice([-5.0, 5.0], size=hand.nq)
    assert not hand.within_limits(wild)
    clamped = hand.clamp(wild)
    assert hand.within_limits(clamped)
    assert np.all((clamped == hand.lower) | (clamped == hand.upper))
    assert np.all(hand.lower < hand.upper)


def test_shadow_joint_names_follow_ros_convention():
    full = shadow_hand(free_wrist=True)
    expected = ["rh_WRJ2", "rh_WRJ1"]
    for f in ("FF", "MF", "RF"):
        expected += [f"rh_{f}J{k}" for k in (4, 3, 2, 1)]
    expected += [f"rh_LFJ{k}" for k in (5, 4, 3, 2, 1)]
    expected += [f"rh_THJ{k}" for k in (5, 4, 3, 2, 1)]
    assert sorted(full.joint_names) == sorted(expected)
    hand = shadow_hand()
    assert hand.finger_joint_names("ff") == ("rh_FFJ4", "rh_FFJ3", "rh_FFJ2", "rh_FFJ1")
    assert hand.finger_joint_names("th") == tuple(f"rh_THJ{k}" for k in (5, 4, 3, 2, 1))


# -- bad input ------------------------------------------------------------------------------


def test_missing_urdf_names_the_path(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(HandModelError, match="nope.urdf"):
        HandModel(HandDescription("x", path, (FingerSpec("ff", "tip", 0.01),)))


def test_malformed_urdf_gives_parser_message(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text("<robot name='r'><link name='a'></robot>")
    with pytest.raises(HandModelError, match="cannot parse URDF .*bad.urdf"):
        HandModel(HandDescription("x", path, (FingerSpec("ff", "tip", 0.01),)))


def test_unknown_finger_and_frame_list_valid_names(shadow):
    with pytest.raises(HandModelError, match="unknown finger 'pinky'.*th, ff, mf, rf, lf"):
        shadow.configuration().tip_position("pinky")
    with pytest.raises(HandModelError, match="unknown frame 'nowhere'.*rh_fftip"):
        shadow.configuration().frame_pose("nowhere")
    desc = HandDescription("x", shadow.description.urdf_path, (FingerSpec("ff", "missing", 0.01),))
    with pytest.raises(HandModelError, match="unknown frame 'missing'"):
        HandModel(desc)


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((22, 1)), np.full(22, np.nan)])
def test_bad_q_is_rejected(shadow, bad):
    cfg = shadow.configuration()
    with pytest.raises(HandModelError, match="q "):
        cfg.update(bad)


def test_inf_q_names_the_joint(shadow):
    q = shadow.neutral()
    q[shadow.joint_index("rh_MFJ2")] = np.inf
    with pytest.raises(HandModelError, match="rh_MFJ2"):
        shadow.configuration(q)


def test_declared_tip_radius_is_the_urdf_pad_sphere(hand):
    geom = hand.collision_model()
    cfg = hand.configuration()
    import pinocchio as pin

    gdata = pin.GeometryData(geom)
    pin.updateGeometryPlacements(hand.model, cfg.data, geom, gdata)
    tips = cfg.tip_positions()
    for i, finger in enumerate(hand.fingers):
        spheres = [
            (k, o)
            for k, o in enumerate(geom.geometryObjects)
            if type(o.geometry).__name__ == "Sphere"
            and np.linalg.norm(gdata.oMg[k].translation - tips[i]) < 1e-9
        ]
        assert len(spheres) == 1, finger.name
        assert spheres[0][1].geometry.radius == pytest.approx(finger.tip_radius)
