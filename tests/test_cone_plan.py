"""The cone plan (``SlipParams.cone_mu``, :class:`handctl.controller.cone_plan.ConePlan`): the
passive forces inside friction cones about the measured normals, balancing the external force,
each normal force at least the grip's floor; the handoff blended inside the cones; the
coefficient lowered at slip onsets."""

from __future__ import annotations

import numpy as np
import pytest

from handctl.controller.cone_plan import ConePlan
from handctl.controller.slip import SlipParams
from handctl.errors import ParameterError


def _sphere_grasp(rng, k: int, radius: float = 0.025):
    """k contacts on a sphere about the origin, around its equator and below or above it:
    positions (k, 3) [m] and normals from the object to the finger (k, 3)."""
    phi = np.linspace(0.0, 2 * np.pi, k, endpoint=False) + rng.uniform(-0.4, 0.4, size=k)
    z = rng.uniform(-0.3, 0.3, size=k)
    n = np.stack((np.cos(phi), np.sin(phi), z), axis=1)
    n /= np.linalg.norm(n, axis=1)[:, None]
    return radius * n, n


def _cone_ratio(f, n_out):
    """|f_t| / f_n of forces (k, 3) against inward normals -n_out, and f_n (k,)."""
    n_in = -n_out
    fn = np.einsum("ij,ij->i", f, n_in)
    ft = f - fn[:, None] * n_in
    return np.linalg.norm(ft, axis=1) / fn, fn


def test_every_passive_force_lies_in_its_cone_and_the_plan_balances_the_load():
    """Random 3-5 contact sphere grasps, loads up to 1 N, grips 1-3: every planned force is
    within the cone of ``cone_mu`` about its normal (the 8-face pyramid is inscribed in it), the
    forces sum to ``-f_ext``, the torque about the contacts' centroid is zero, and every normal
    force is at least ``grip * cone_floor`` (rounded down to the planners' 0.05 N step)."""
    rng = np.random.default_rng(3)
    mu, floor = 0.2, 0.6
    cone = ConePlan(SlipParams(cone_mu=mu, cone_floor=floor), f_limit=50.0)
    planned = 0
    for _ in range(60):
        k = int(rng.integers(3, 6))
        p, n = _sphere_grasp(rng, k)
        f_ext = rng.normal(size=3)
        f_ext *= rng.uniform(0.0, 1.0) / np.linalg.norm(f_ext)
        grip = float(rng.uniform(1.0, 3.0))
        f_planned, directions = np.zeros(k), np.zeros((k, 3))
        if not cone.plan(p, n, np.arange(k), f_ext, grip, f_planned, directions):
            continue
        if cone.status != "optimal":
            continue  # a load the cones cannot carry: the relaxation (checked below)
        planned += 1
        f = f_planned[:, None] * directions
        ratio, fn = _cone_ratio(f, n)
        assert np.all(ratio <= mu + 1e-7)
        assert cone.grip == pytest.approx(grip)  # the floor was not lowered (optimal)
        assert np.all(fn >= grip * floor - 0.05 - 1e-7)
        # to the planner's residual_tol (1e-6 N, N m)
        np.testing.assert_allclose(f.sum(axis=0), -f_ext, atol=1e-6)
        torque = np.cross(p - p.mean(axis=0), f).sum(axis=0)
        np.testing.assert_allclose(torque, 0.0, atol=1e-6)
    assert planned >= 40


def test_the_force_limit_bounds_every_force_and_lowers_the_floor_where_it_must():
    """No planned force exceeds ``f_limit`` (the normal bound ``f_limit / sqrt(1 + mu^2)``);
    where the grip's floor leaves no balance under that bound, the floor is halved (the
    effective grip ``ConePlan.grip`` below the monitor's) and the plan is again balanced inside
    the cones."""
    rng = np.random.default_rng(5)
    p, n = _sphere_grasp(rng, 4)
    f_ext = np.array([0.0, 0.0, -0.5])
    free = ConePlan(SlipParams(cone_mu=0.25), f_limit=100.0)
    f0, d0 = np.zeros(4), np.zeros((4, 3))
    assert free.plan(p, n, np.arange(4), f_ext, 3.0, f0, d0)
    assert free.grip == 3.0 and free.status == "optimal"
    limit = 0.8 * f0.max()  # the grip-3 floor asks more of one contact than this
    capped = ConePlan(SlipParams(cone_mu=0.25), f_limit=limit)
    f1, d1 = np.zeros(4), np.zeros((4, 3))
    assert capped.plan(p, n, np.arange(4), f_ext, 3.0, f1, d1)
    assert f1.max() <= limit + 1e-7
    assert capped.status == "optimal" and capped.grip < 3.0
    f = f1[:, None] * d1
    ratio, fn = _cone_ratio(f, n)
    assert np.all(ratio <= 0.25 + 1e-7)
    assert np.all(fn >= capped.grip * 1.0 - 0.05 - 1e-7)
    np.testing.assert_allclose(f.sum(axis=0), -f_ext, atol=1e-7)


def test_the_handoff_blends_inside_the_cones_and_balances():
    """A finger being released (weight 0.3): its force and the others' are the blend of the plan
    holding with it and the plan without it, every force inside its cone, the blend balancing
    the load; at weight 0 the hold, at 1 the others' plan and the active finger's light touch
    along its normal."""
    rng = np.random.default_rng(11)
    p, n = _sphere_grasp(rng, 4)
    f_ext = np.array([0.0, 0.0, -0.3])
    cone = ConePlan(SlipParams(cone_mu=0.3), f_limit=50.0)
    passive = np.array([0, 1, 2])
    for w in (0.0, 0.3, 1.0):
        assert cone.forces(p, n, np.arange(4), f_ext, 1.0) is not None
        assert cone.status == "optimal"
        f_planned, directions = np.zeros(4), np.zeros((4, 3))
        assert cone.plan(p, n, passive, f_ext, 1.0, f_planned, directions, (3, w, 0.1))
        f = f_planned[:, None] * directions
        ratio, _ = _cone_ratio(f, n)
        assert np.all(ratio <= 0.3 + 1e-7)
        np.testing.assert_allclose(f.sum(axis=0), -f_ext + w * 0.1 * (-n[3]), atol=1e-7)
    assert f_planned[3] == pytest.approx(0.1)
    np.testing.assert_allclose(directions[3], -n[3], atol=1e-12)


def test_slip_onsets_lower_the_cone_to_a_fraction_of_the_ratio_they_held_with():
    """At a passive contact's slip onset the coefficient becomes ``fraction * r`` (``r`` the
    tangential-to-normal ratio of the planned direction it held with) if that is lower, never
    below ``cone_mu_min``; a contact that goes on slipping or a raised ratio leaves it."""
    cone = ConePlan(SlipParams(cone_mu=0.3, cone_mu_from_slip=0.8, cone_mu_min=0.1), 3.0)
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    tilt = np.array([0.25, 0.0, -1.0])  # into the object along -n[0], tan 0.25
    directions = np.array([tilt / np.linalg.norm(tilt), [0.0, 0.0, 1.0]])
    passive = np.array([0, 1])
    cone.observe_slip(np.array([False, False]), n, directions, passive)
    assert cone.mu == 0.3
    cone.observe_slip(np.array([True, False]), n, directions, passive)
    assert cone.mu == pytest.approx(0.8 * 0.25) and cone.estimates == 1
    cone.observe_slip(np.array([True, False]), n, directions, passive)  # still slipping
    assert cone.mu == pytest.approx(0.2) and cone.estimates == 1
    cone.observe_slip(np.array([False, False]), n, directions, passive)
    cone.observe_slip(np.array([True, True]), n, directions, passive)  # 0.16; row 1: r = 0
    assert cone.mu == pytest.approx(0.1) and cone.estimates == 2
    cone.reset()
    assert cone.mu == 0.3 and cone.estimates == 0
    fixed = ConePlan(SlipParams(cone_mu=0.3), 3.0)
    fixed.observe_slip(np.array([False, False]), n, directions, passive)
    fixed.observe_slip(np.array([True, True]), n, directions, passive)
    assert fixed.mu == 0.3


@pytest.mark.parametrize(
    "change",
    [
        {"cone_mu": 0.0},
        {"cone_mu": -0.2},
        {"cone_mu": float("nan")},
        {"cone_mu": "0.3"},
        {"cone_floor": 0.0},
        {"cone_floor": None},
        {"cone_mu_min": float("inf")},
        {"cone_mu": 0.3, "cone_mu_from_slip": 1.5},
        {"cone_mu": 0.3, "cone_mu_from_slip": 0.0},
        {"cone_mu_from_slip": 0.8},  # without cone_mu
    ],
    ids=repr,
)
def test_cone_params_are_validated(change):
    with pytest.raises(ParameterError):
        SlipParams(**change)


def test_the_cone_plan_holds_a_low_friction_sphere_longer():
    """Friction 0.3 (unknown to the controller), the shipped Fig. 5 grasp, seed 0: with the
    cone plan (``FIG5_CONTROL_CONE``) the sphere stays in the hand at least 0.5 s longer than
    with the centroid plan and its slip answer (``FIG5_CONTROL``).

    Measured (native kernel, seed 0): dropped at 2.975 s with the cone plan, in the turn
    (2.2-3.2 s); without it at 0.95 s, 0.45 s after the object is released. Neither holds
    the turn (docs/robustness.md, issue 25, the cone plan)."""
    from handctl.benchmarks.exp_fig5 import run_fig5
    from handctl.benchmarks.harness import FIG5_CONTROL_CONE, Setup

    base = run_fig5(0, Setup(friction=0.3))
    cone = run_fig5(0, Setup(friction=0.3, control=FIG5_CONTROL_CONE))
    assert base["dropped"]  # the hold the option is for
    held = cone["dropped_at_s"] if cone["dropped"] else cone["sim_time_s"]
    assert held >= base["dropped_at_s"] + 0.5
