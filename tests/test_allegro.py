"""The Allegro hand in closed loop: its description's data, its MuJoCo plant, a short hold.

The Allegro's MuJoCo plant is built from example-robot-data's URDF by the same sim/ code as the
Shadow's (its fingertips against Pinocchio: tests/test_sim_mujoco.py, for both hands). Here: the
data that differ between the hands (pads, the hand frame, the experiments' defaults) and the
Allegro holding and turning its sphere on MuJoCo under the paper's noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from handctl.model.hand import R_base_hand


@pytest.mark.parametrize("name", ["shadow", "allegro"])
def test_pad_normal_is_where_the_distal_joint_moves_the_pad(request, name):
    """The pad faces the way the distal joint flexes the fingertip, on every finger (flexing:
    towards the larger side of the joint's range; the Shadow thumb's THJ1 flexes negative)."""
    hand = request.getfixturevalue(name)
    cfg = hand.configuration(hand.neutral())
    for finger in hand.finger_names:
        distal = hand.finger_joint_indices(finger)[-1]
        flex = np.sign(hand.upper[distal] + hand.lower[distal])
        v = flex * cfg.point_jacobian(finger)[:, distal]
        R = cfg.tip_pose(finger)[:3, :3]
        pad = np.asarray(hand.finger(finger).pad_normal)
        assert (R.T @ v) @ pad / np.linalg.norm(v) > 0.99, finger


@pytest.mark.parametrize("name", ["shadow", "allegro"])
def test_hand_frame_is_the_same_on_both_hands(request, name):
    """x runs across the fingers from the ring to the index finger, z along them, y out of the
    back of the hand; a rotation (Shadow: the URDF root's frame itself)."""
    hand = request.getfixturevalue(name)
    R = R_base_hand(hand.description)
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    straight = np.clip(np.zeros(hand.nq), hand.lower, hand.upper)
    tips = hand.configuration(straight).tip_positions() @ R  # in the hand frame
    ff, mf, rf = (tips[hand.finger_index(f)] for f in ("ff", "mf", "rf"))
    assert ff[0] - mf[0] > 0.01 and mf[0] - rf[0] > 0.01
    assert min(ff[2], mf[2], rf[2]) > 0.09  # the fingers point along +z of the hand frame
    if name == "shadow":
        assert np.array_equal(R, np.eye(3))


def test_each_hand_has_its_sphere_and_mount():
    from handctl.benchmarks.exp_demo import demo_setup
    from handctl.benchmarks.harness import Setup, hand_setup
    from handctl.sim.scene import SIM_HANDS

    assert hand_setup("shadow") == Setup()
    allegro = hand_setup("allegro")
    assert allegro.diameter == SIM_HANDS["allegro"].object_diameter > Setup().diameter
    assert demo_setup(hand="allegro").mount == SIM_HANDS["allegro"].gait_mount
    assert demo_setup().mount == "fingers-down"


def test_allegro_holds_its_sphere_on_mujoco():
    """Paper noise: grasp the frozen 6 cm sphere, release it, relax R to a light touch and hold
    it with T, F, M (Fig. 5 without the turn) on the Allegro: nothing dropped or lost, the
    sphere stays where it was.

    The grasp comes from 3 starts of the search, not the experiment's 12 (12 s of CPU, not
    50 s, on a cold cache): a worse grasp (seed 0 turning 5 deg: 0.020 rad, against 0.0048 from
    the experiment's; holding: 0.0094 rad measured), hence 1.5 x the paper's 0.01 rad here. The
    experiment's figures: ``handctl experiment fig5 --hand allegro`` (README)."""
    from handctl.benchmarks.exp_fig5 import run_fig5
    from handctl.benchmarks.harness import hand_setup

    s = run_fig5(0, hand_setup("allegro", noise="paper", grasp_starts=3), angle=0.0)
    assert s["hand"] == "allegro"
    assert not s["dropped"] and not s["true_contact_lost"] and s["contacts_lost"] == 0
    assert s["position_error_max_m"] < 1e-3
    assert s["orientation_error_max_rad"] < 0.015
