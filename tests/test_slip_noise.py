"""The slip monitor's thresholds that follow the measured noise of its readings (issue 25).

The readings are made as the controller makes them: the tracked object pose through the pose
filter (:func:`handctl.controller.estimation.make_pose_filter`), whose noise is most of what
the monitor sees, and contacts held still on a 5 cm sphere in the world. The noise figures are
the plant's (:class:`handctl.sim.sensing.SensorNoise`, the paper's) times a factor.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handctl.controller.estimation import EstimatorParams, make_pose_filter
from handctl.controller.slip import SlipMonitor, SlipParams
from handctl.errors import ParameterError
from handctl.sim.sensing import SensorNoise

DT = 0.005  # the experiments' control period [s]
#: the contacts on the sphere (object frame) [m]: T, F, M held, R and L not
P_OBJECT = np.array(
    [[0.0, -0.025, 0.0], [0.0177, 0.0177, 0.0], [-0.0177, 0.0177, 0.0], [0, 0, 0], [0, 0, 0]]
)
HELD = np.array([True, True, True, False, False])
FOLLOWING = SlipParams(enabled=True, noise_speed=1.5, noise_common=1.0)


def _run(params, scale, seconds, slide=0.0, seed=0, monitor=None):
    """Feed a monitor ``seconds`` of readings at ``scale`` x the paper's noise while the object
    slides through the still grip at ``slide`` [m/s] along world z (the last part of the run:
    ``seconds`` of noise first if ``slide`` is 0). Returns the monitor."""
    rng = np.random.default_rng(seed)
    noise = SensorNoise(scale=scale)
    pose = make_pose_filter(DT, EstimatorParams())
    monitor = monitor or SlipMonitor(5, DT, params)
    t_true = np.zeros(3)
    p_world = P_OBJECT.copy()  # the fingertips stay where they are in the world
    for _ in range(int(round(seconds / DT))):
        t_true = t_true + np.array([0.0, 0.0, -slide * DT])
        T_meas = np.eye(4)
        T_meas[:3, :3] = pin.exp3(rng.normal(0.0, noise.sigma("object_rotation"), 3))
        T_meas[:3, 3] = t_true + rng.normal(0.0, noise.sigma("object_position"), 3)
        T = pose.update(T_meas)
        # the contact estimates: nearly still (the pad's filter and geometry smooth them)
        contacts = p_world + rng.normal(0.0, 2e-5 * scale, p_world.shape)
        monitor.update(T, contacts, HELD)
    return monitor


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_following_thresholds_do_not_fire_on_noise_of_3x_the_papers(seed):
    fixed = _run(SlipParams(enabled=True), 3.0, 3.0, seed=seed)
    assert fixed.events > 0  # the fixed thresholds take this noise for slip
    following = _run(FOLLOWING, 3.0, 3.0, seed=seed)
    assert following.events == 0 and following.grip == 1.0
    speed, common = following.thresholds()
    assert speed > FOLLOWING.speed and common is not None and common > FOLLOWING.common_speed


@pytest.mark.parametrize("slide", [0.03, 0.05])
def test_noise_following_thresholds_fire_on_a_real_slip_at_3x_the_papers_noise(slide):
    monitor = _run(FOLLOWING, 3.0, 2.0)
    assert monitor.events == 0
    _run(FOLLOWING, 3.0, 0.4, slide=slide, seed=5, monitor=monitor)
    assert monitor.events > 0 and monitor.grip > 1.0
    assert monitor.slipping[:3].any() or monitor.events > 5


def test_the_noise_measured_grows_with_the_noise_and_a_slide_does_not_inflate_it():
    noise = [_run(FOLLOWING, s, 2.0).noise for s in (1.0, 2.0, 3.0)]
    assert noise[0] > 0 and noise[1] == pytest.approx(2 * noise[0], rel=0.15)
    assert noise[2] == pytest.approx(3 * noise[0], rel=0.15)
    sliding = _run(FOLLOWING, 3.0, 2.0, slide=0.05)
    assert sliding.noise == pytest.approx(noise[2], rel=0.15)


def test_at_the_papers_noise_the_thresholds_stay_near_the_tuned_ones():
    """In the closed loop at 1x they are the tuned ones (noise ~0.022 mm: 6.6 and 4.4 mm/s
    below 7 and 4.5); these open-loop readings are a little noisier (~0.028 mm)."""
    monitor = _run(FOLLOWING, 1.0, 3.0)
    speed, common = monitor.thresholds()
    assert FOLLOWING.speed <= speed <= 1.3 * FOLLOWING.speed
    assert FOLLOWING.common_speed is not None and common is not None
    assert FOLLOWING.common_speed <= common <= 1.3 * FOLLOWING.common_speed
    assert monitor.events == 0


def test_without_noise_following_the_thresholds_are_the_parameters():
    monitor = _run(SlipParams(enabled=True), 3.0, 0.5)
    assert monitor.thresholds() == (SlipParams().speed, SlipParams().common_speed)


@pytest.mark.parametrize(
    "change", [{"noise_speed": 0.0}, {"noise_common": -1.0}, {"noise_tau": 0.0}]
)
def test_noise_following_parameters_are_checked(change):
    with pytest.raises(ParameterError, match=next(iter(change))):
        SlipParams(**change)
