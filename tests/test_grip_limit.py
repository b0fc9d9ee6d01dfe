"""The raised grip's force limit of issue 25's option for the 200 g sphere.

The planner bounds a contact's force at ``ControlParams.f_max`` (3 N); the slip answer may raise
the grip beyond it up to ``SlipParams.f_limit``, the fingers' force limit. That limit must be
one the fingers can give: the joint torques that push each fingertip of the shipped Fig. 5
grasp along its inward contact normal with ``f_limit`` stay inside the URDF's effort limits.
"""

from __future__ import annotations

import numpy as np

from handctl.benchmarks.harness import FIG5_CONTROL_GRIP_5N, Setup, initial_grasp, setup_hand
from handctl.model.hand import HandConfiguration


def test_the_raised_grips_limit_is_above_the_plan_bound_and_inside_the_actuators():
    limit = FIG5_CONTROL_GRIP_5N.slip.f_limit
    assert limit is not None and limit > FIG5_CONTROL_GRIP_5N.f_max
    setup = Setup()
    hand = setup_hand(setup)
    grasp = initial_grasp(hand, setup)
    cfg = HandConfiguration(hand, grasp.q)
    contacts = zip(grasp.fingers, grasp.p_world_contact, grasp.n_world_contact, strict=True)
    for finger, p, n in contacts:
        cols = hand.finger_joint_indices(finger)
        tau = cfg.point_jacobian(finger, p)[:, cols].T @ (-limit * n)  # J^T f [N m]
        effort = hand.model.effortLimit[cols]
        assert np.all(np.abs(tau) <= 0.5 * effort), (finger, tau, effort)  # half: margin
