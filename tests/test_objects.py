"""Objects nobody tuned for (issue 16): the closing grasp, slip seen and answered, the superquadric.

- The closing grasp on the geometric plant, for two sphere sizes smaller than the rough size the
  grasp was synthesised for: the grasp is accepted only once every finger presses on the real
  surface, and the contacts it accepts lie on it (not on the synthesised sphere).
- Slip on a low-friction MuJoCo hold: the monitor sees it and raises the grip; with the answer
  switched off the same hold drops the object.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from handctl.controller.control import ControlParams, LocalManipulationController
from handctl.controller.estimation import EstimatorParams
from handctl.controller.slip import SlipMonitor, SlipParams, raise_grip
from handctl.model.synthesis import synthesize_sphere_grasp
from handctl.planning.closing import ClosingGrasp, ClosingParams, group_stability
from handctl.run.scenarios import Fig5Params, Fig5Schedule, retract

GRASP = ("th", "ff", "mf", "rf")


@pytest.fixture(scope="module")
def mounted():
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow")
    return hand, synthesize_sphere_grasp(hand, 0.025)


@pytest.mark.parametrize("diameter", [0.045, 0.040])
def test_closing_grasp_closes_onto_a_smaller_sphere_on_the_geometric_plant(mounted, diameter):
    from handctl.benchmarks.harness import PREGRASP_GAP
    from handctl.sim.geometric import GeometricPlant
    from handctl.sim.objects import ObjectSpec
    from handctl.sim.sensing import SensorNoise

    hand, grasp = mounted  # synthesised on a 25 mm sphere: the rough size, larger than the object
    radius = diameter / 2
    T = grasp.T_world_object()
    plant = GeometricPlant(
        hand, ObjectSpec(size=(radius,)), noise=SensorNoise.off(), T_world_object=T
    )
    q_pre = retract(hand, grasp.q, grasp.fingers, grasp.n_world_contact, PREGRASP_GAP)
    plant.reset(q_pre, T, seed=0)
    params = ControlParams(estimator=EstimatorParams(pose_prediction="target"))
    ctrl = LocalManipulationController(hand, plant.control_dt, params, q_rest=grasp.q)
    ctrl.reset(q_pre)
    for finger, n in zip(grasp.fingers, grasp.n_world_contact, strict=True):
        ctrl.set_approach(finger, n)
    closing = ClosingGrasp(
        hand, GRASP, grasp.p_world_contact, grasp.radius, (GRASP, GRASP[:3]), q_pre
    )
    fig5 = Fig5Params()
    schedule = Fig5Schedule(plant, hand, fig5, closing)
    rows = hand.finger_indices(GRASP)
    touching_at_scheduled_end = None
    touching = []  # the true contacts, cycle by cycle
    t, phase = 0.0, "grasp"
    while phase == "grasp" and t < fig5.grasp_time + closing.params.timeout + 0.1:
        obs = plant.observe()
        touching.append(plant.truth().in_contact[rows])
        if touching_at_scheduled_end is None and obs.t >= fig5.grasp_time:
            touching_at_scheduled_end = touching[-1].copy()
        phase = schedule(obs.t, obs, ctrl)
        plant.apply(ctrl.step(obs))
        plant.step()
        t = obs.t
    assert closing.accepted and phase == "stabilise"
    # every finger on the real surface through the settle window before the release (the
    # frictionless plant lets the lightest-loaded pad flicker: 90 % of the window)
    window = np.array(touching[-int(closing.params.settle / plant.control_dt) :])
    assert np.all(window.mean(axis=0) >= 0.9)
    # the accepted contacts lie on the object's surface (the plant's pads press in ~0.5 mm at
    # 1 N), 2.5-5 mm inside the synthesised sphere
    r_measured = np.linalg.norm(ctrl.estimator.p_world[rows] - T[:3, 3], axis=1)
    np.testing.assert_allclose(r_measured, radius, atol=1e-3)
    assert np.all(grasp.radius - r_measured > 0.002)
    assert min(closing.ratios) >= closing.params.stability_ratio
    # released after the fingers had all closed: later than scheduled where they had not
    if not touching_at_scheduled_end.all():
        assert schedule.extension > 0


class _FakeEstimator:
    def __init__(self, p, force):
        self.p_world = p
        self.valid = np.ones(len(p), dtype=bool)
        self.force = force
        self.n_world = np.full((len(p), 3), np.nan)  # no normals measured unless a test sets them


class _FakeController:
    def __init__(self, hand, p):
        self.estimator = _FakeEstimator(p, np.full(len(p), 1.0))
        self.f_desired = np.full(len(p), 1.0)  # the set-points the measured forces track
        self.q_cmd = hand.neutral() + 0.1
        self.T_object = np.eye(4)
        self.approach = {}

    def set_approach(self, finger, n):
        self.approach[finger] = n / np.linalg.norm(n)


def test_closing_grasp_refuses_a_degenerate_grasp_and_adjusts_the_finger_that_costs_it(mounted):
    hand, grasp = mounted
    planned = grasp.p_world_contact
    measured = np.zeros((len(hand.finger_names), 3))
    rows = hand.finger_indices(GRASP)
    measured[rows] = planned
    # the middle finger found its contact on the line through the thumb's and the forefinger's:
    # three of the group's contacts collinear, eq. 2 of the group collapses
    th, ff = planned[0], planned[1]
    measured[rows[2]] = th + 0.5 * (ff - th)
    q_open = hand.neutral()
    closing = ClosingGrasp(hand, GRASP, planned, grasp.radius, (GRASP, GRASP[:3]), q_open)
    ctrl = _FakeController(hand, measured)
    for _ in range(int(closing.params.settle / 0.005) + 1):
        assert not closing.update(0.005, ctrl)
    assert closing.adjustments == 1 and min(closing.ratios) < closing.params.stability_ratio
    mf = hand.finger_joint_indices("mf")
    np.testing.assert_array_equal(ctrl.q_cmd[mf], q_open[mf])  # mf backed off, no other
    others = np.setdiff1d(np.arange(hand.nq), mf)
    np.testing.assert_array_equal(ctrl.q_cmd[others], hand.neutral()[others] + 0.1)
    assert set(ctrl.approach) == {"mf"}
    # the planned contacts themselves pass; a uniformly smaller copy of them passes too (the
    # measure judges the arrangement, not the size)
    assert group_stability(planned) == pytest.approx(group_stability(0.7 * planned), rel=1e-9)
    ok = ClosingGrasp(hand, GRASP, planned, grasp.radius, (GRASP, GRASP[:3]), q_open)
    good = _FakeController(hand, np.where(np.arange(len(measured))[:, None] == 4, 0.0, measured))
    good.estimator.p_world[rows] = planned
    for _ in range(int(ok.params.settle / 0.005) + 2):
        accepted = ok.update(0.005, good)
    assert accepted and ok.adjustments == 0


def test_closing_grasp_waits_until_every_finger_presses_as_planned(mounted):
    # the planned contacts found exactly (eq. 2 ratio 1), but one finger reads less than
    # ClosingParams.tracking of its set-point: not accepted, however long; once it tracks, it is
    hand, grasp = mounted
    rows = hand.finger_indices(GRASP)
    measured = np.zeros((len(hand.finger_names), 3))
    measured[rows] = grasp.p_world_contact
    ctrl = _FakeController(hand, measured)
    ctrl.f_desired[rows] = 1.5
    ctrl.f_desired[rows[2]] = 2.5  # reads 1.0 < 0.5 x 2.5
    closing = ClosingGrasp(
        hand, GRASP, grasp.p_world_contact, grasp.radius, (GRASP,), hand.neutral()
    )
    assert closing.params.tracking == 0.5
    for _ in range(100):
        assert not closing.update(0.005, ctrl)
    assert closing.adjustments == 0
    ctrl.f_desired[rows[2]] = 1.9  # 1.0 >= 0.5 x 1.9
    accepted = [closing.update(0.005, ctrl) for _ in range(30)]
    assert accepted[-1] and closing.reason == "stable"
    assert not accepted[0]  # it must press through the settle window first


def test_closing_grasp_moves_the_finger_whose_normal_leans_off_the_plan(mounted):
    # the synthesised contacts found, with their synthesised normals but ff's leaning 0.42 rad
    # further (a fingertip on a rounded edge): ff alone backs off, its pre-grasp posture moved
    # along the surface (its pad 15 mm away, tangent to its normal); the same grasp with the
    # synthesised normals is accepted at once
    from handctl.planning.closing import leans

    hand, grasp = mounted
    rows = hand.finger_indices(GRASP)
    p = np.zeros((len(hand.finger_names), 3))
    p[rows] = grasp.p_world_contact
    n_plan = grasp.n_world_contact
    assert leans(grasp.p_world_contact, n_plan).max() < np.pi / 2
    good = _FakeController(hand, p)
    good.estimator.n_world[rows] = n_plan
    q_open = retract(hand, grasp.q, grasp.fingers, n_plan, 0.003)  # the pre-grasp posture
    args = (hand, GRASP, grasp.p_world_contact, grasp.radius, (GRASP,), q_open)
    closing = ClosingGrasp(*args, n_world_planned=n_plan)
    assert closing.params.lean_excess == pytest.approx(0.32)
    assert any(closing.update(0.005, good) for _ in range(30)) and closing.adjustments == 0

    k = GRASP.index("ff")
    d = grasp.p_world_contact.mean(axis=0) - grasp.p_world_contact[k]  # the plan's force there
    axis = np.cross(-d, n_plan[k])  # turning n about it leans it further off -d
    axis /= np.linalg.norm(axis)
    import pinocchio as pin

    bad = _FakeController(hand, p)
    bad.estimator.n_world[rows] = n_plan
    bad.estimator.n_world[rows[k]] = pin.exp3(0.42 * axis) @ n_plan[k]
    closing = ClosingGrasp(*args, n_world_planned=n_plan)
    q_before = bad.q_cmd.copy()
    assert not any(closing.update(0.005, bad) for _ in range(30))
    assert closing.adjustments == 1 and set(bad.approach) == {"ff"}
    ff = hand.finger_joint_indices("ff")
    others = np.setdiff1d(np.arange(hand.nq), ff)
    np.testing.assert_array_equal(bad.q_cmd[others], q_before[others])
    cfg = hand.configuration(bad.q_cmd)
    moved = (
        cfg.tip_positions()[hand.finger_index("ff")]
        - hand.configuration(q_open).tip_positions()[hand.finger_index("ff")]
    )
    # the pad moves the shift (15 mm) along the surface, the way the leaning normal must turn
    # (the tangential part of -d), as far as ff's joints let it (retract clamps at the limits):
    # measured 12.2 mm along it on the shipped grasp, native kernel and Prescott alike
    n_bad = bad.estimator.n_world[rows[k]]
    t = -d / np.linalg.norm(d)
    t -= (t @ n_bad) * n_bad
    t /= np.linalg.norm(t)
    assert 0.6 * 0.015 <= moved @ t <= 0.015 + 2e-3
    assert np.linalg.norm(moved - (moved @ t) * t) < 3e-3  # little off that line
    assert abs(moved @ n_bad) < 3e-3  # along the surface


def test_closing_params_are_checked():
    from handctl.errors import ParameterError

    with pytest.raises(ParameterError, match="max_adjustments"):
        ClosingParams(max_adjustments=1.5)
    with pytest.raises(ParameterError, match="timeout"):
        ClosingParams(timeout=0.0)


def test_slip_monitor_sees_a_contact_moving_over_the_object_and_not_a_still_one():
    dt = 0.005
    monitor = SlipMonitor(5, dt)
    held = np.array([True, True, True, False, False])
    p = np.array([[0.02, 0, 0], [-0.02, 0, 0], [0, 0.02, 0], [0, 0, 0], [0, 0, 0]], float)
    rng = np.random.default_rng(0)
    T = np.eye(4)
    for _ in range(100):  # 0.5 s still (0.1 mm noise on the contacts)
        monitor.update(T, p + rng.normal(0, 1e-4, p.shape), held)
    assert monitor.grip == 1.0 and monitor.events == 0
    for k in range(40):  # the object slides 20 mm/s through the grip (world contacts still)
        T = np.eye(4)
        T[2, 3] = -0.02 * dt * k
        monitor.update(T, p, held)
    assert monitor.events > 0 and monitor.grip > 1.0
    assert monitor.slipping[:3].all() and not monitor.slipping[3:].any()
    assert monitor.grip <= SlipParams().grip_max


def test_raise_grip_adds_internal_force_only_and_respects_the_force_limit():
    from handctl.forces import CentroidForcePlanner, CentroidParams

    p = np.array([[0.02, 0.0, 0.0], [-0.015, 0.012, 0.003], [-0.01, -0.015, 0.004]])
    planner = CentroidForcePlanner(CentroidParams(f_min=0.3, f_max=3.0))
    f_ext = np.array([0.0, 0.0, -0.1])
    plan = planner.plan(p, f_ext)
    f = np.zeros(5)
    d = np.zeros((5, 3))
    passive = np.arange(3)
    f[passive], d[passive] = plan.magnitudes, plan.directions
    net_before = (f[passive, None] * d[passive]).sum(axis=0)
    raise_grip(f, d, passive, grip=2.0, f_nominal=1.0, f_max=3.0)
    net_after = (f[passive, None] * d[passive]).sum(axis=0)
    np.testing.assert_allclose(net_after, net_before, atol=5e-3)  # the balance is kept
    assert f[passive].mean() == pytest.approx(plan.magnitudes.mean() + 1.0, rel=1e-6)
    g = f.copy()
    raise_grip(g, d, passive, grip=50.0, f_nominal=1.0, f_max=3.0)
    assert g.max() == pytest.approx(3.0) and np.all(g[passive] >= f[passive])


class _SlipMath:
    """The monitor's law in numpy (the test's reference): each held contact's position in the
    object frame ``x = R^T (p - t)``, low-passed ``s <- s + a (x - s)`` (fresh: ``x``); its
    velocity over the window ``(s - s[k - n]) / (n dt)``, judged once held ``settle + window``;
    slipping above ``speed``, or all judged when the mean velocity of >= 2 exceeds
    ``common_speed`` (the load then grows along ``-R sum v``, bounded); the grip rises while any
    slips."""

    def __init__(self, nf, dt, p):
        self.p, self.dt, self.n = p, dt, max(1, round(p.window / dt))
        self.a = dt / (p.tau + dt)
        self.s = np.full((nf, 3), np.nan)
        self.age = np.zeros(nf)
        self.history = [np.full((nf, 3), np.nan) for _ in range(self.n + 1)]
        self.grip, self.events, self.load = 1.0, 0, np.zeros(3)

    def update(self, T, P, held):
        p, dt = self.p, self.dt
        x = (P - T[:3, 3]) @ T[:3, :3]
        fresh = held & (self.age <= 0.0)
        self.s = np.where(fresh[:, None], x, self.s + self.a * (x - self.s))
        self.s[~held] = np.nan
        self.age = np.where(held, self.age + dt, 0.0)
        self.history = [*self.history[1:], self.s.copy()]
        v = (self.s - self.history[0]) / (self.n * dt)
        judged = held & (self.age >= p.settle + p.window) & np.isfinite(v).all(axis=1)
        speed = np.where(judged, np.linalg.norm(np.where(judged[:, None], v, 0.0), axis=1), 0.0)
        slipping = speed > p.speed
        total = v[judged].sum(axis=0)
        common = np.linalg.norm(total) / judged.sum() if judged.sum() >= 2 else 0.0
        if common > p.common_speed:
            slipping |= self.age >= p.settle + p.window
            slide = -(T[:3, :3] @ total)
            self.load = self.load + p.load_rate * dt * slide / np.linalg.norm(slide)
            self.load *= min(1.0, p.load_max / np.linalg.norm(self.load))
        if slipping.any():
            self.events += 1
            self.grip = min(self.grip + p.grip_rate * dt, p.grip_max)
        return self.grip, slipping, speed, common


def test_slip_monitor_is_its_law():
    """SlipMonitor.update (one compiled call) against the law in numpy, step by step through
    holds, releases, noise, a common slide that moves the load and one contact sliding alone:
    the same judgement, speeds and load to 1e-9."""
    rng = np.random.default_rng(3)
    dt = 0.005
    params = SlipParams(enabled=True)
    monitor, law = SlipMonitor(5, dt, params), _SlipMath(5, dt, params)
    p = rng.uniform(-0.03, 0.03, size=(5, 3))
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.array([0.3, -0.2, 0.5]))
    alone = 0
    for k in range(600):
        held = rng.random(5) < (0.998 if k % 300 > 10 else 0.2)
        held[4] = False  # the active finger
        if 200 <= k < 320:
            T[2, 3] -= 0.01 * dt  # the object slides through the grip
        if 400 <= k < 480:
            p[1] += 0.02 * dt  # one contact slides over the object
        noisy = p + rng.normal(scale=2e-4, size=p.shape)
        grip = monitor.update(T, noisy, held)
        want_grip, slipping, speed, common = law.update(T, noisy, held)
        assert grip == pytest.approx(want_grip, abs=1e-9)
        np.testing.assert_array_equal(monitor.slipping, slipping, err_msg=f"k={k}")
        np.testing.assert_allclose(monitor.speed, speed, rtol=0, atol=1e-9)
        np.testing.assert_allclose(monitor.load, law.load, rtol=0, atol=1e-9)
        assert monitor.common_speed == pytest.approx(common, abs=1e-9)
        assert monitor.events == law.events
        alone += bool(slipping[1] and not slipping[0])
    assert monitor.events > 0 and monitor.grip > 1.0 and np.linalg.norm(monitor.load) > 0.0
    assert alone > 0  # the lone slide was seen on its own


def test_raise_grip_adds_the_least_net_internal_force():
    """The compiled raise_grip (Cholesky by hand) against its equation in numpy, on random
    plans (2-5 passive rows, blended directions, tight and loose force limits): the pattern
    ``w ~ (D^T D + 1e-3 I)^-1 1`` (>= 0, mean 1), the amount ``(grip - 1) f_nominal`` lowered
    so that no contact exceeds ``f_max``."""
    rng = np.random.default_rng(7)
    limited = 0
    for _ in range(300):
        m = int(rng.integers(2, 6))
        d = rng.normal(size=(5, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        passive = np.sort(rng.choice(5, size=m, replace=False))
        f = rng.uniform(0.1, 2.5, size=5)
        grip, f_max = float(rng.uniform(1.0, 3.0)), float(rng.uniform(2.5, 4.0))
        got = f.copy()
        raise_grip(got, d, passive, grip, 1.0, f_max)
        D = d[passive].T
        w = np.maximum(np.linalg.solve(D.T @ D + 1e-3 * np.eye(m), np.ones(m)), 0.0)
        w *= m / w.sum()
        room = [(f_max - f[i]) / wi for i, wi in zip(passive, w, strict=True) if wi > 1e-9]
        amount = max(0.0, min((grip - 1.0) * 1.0, *room))
        want = f.copy()
        want[passive] += amount * w
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        limited += amount < (grip - 1.0) - 1e-12
        assert np.all(got[passive] <= max(f_max, f[passive].max()) + 1e-9)
    assert limited > 0  # some plans met the force limit


def test_slip_is_seen_and_answered_on_a_low_friction_mujoco_hold():
    """Friction 0.4 (unknown to the controller): slip is seen, the grip rises where it is seen,
    and the answer holds the sphere longer than the same hold (seed) without it.

    Measured on the shipped grasp (native kernel and OPENBLAS_CORETYPE=Prescott alike, seed 0):
    with the answer 224 slip cycles, grip 3.0, dropped at 1.885 s; without it dropped at 0.86
    s. (From this grasp the answer delays the drop at mu 0.3-0.4 but does not prevent it; from
    the grasp the README's figures were first made with it did: issue 21.)"""
    from handctl.benchmarks.exp_fig5 import run_fig5
    from handctl.benchmarks.harness import Setup

    setup = Setup(friction=0.4)
    s = run_fig5(0, setup)
    assert s["slip_cycles"] > 0 and s["grip_factor"] > 1.5
    off = dataclasses.replace(setup.control, slip=SlipParams(enabled=False))
    s_off = run_fig5(0, dataclasses.replace(setup, control=off))
    assert s_off["slip_cycles"] == 0 and s_off["grip_factor"] == 1.0
    assert s_off["dropped"]  # the hold the answer is for
    held = s["dropped_at_s"] if s["dropped"] else s["sim_time_s"]
    assert held >= s_off["dropped_at_s"] + 0.5


def test_superquadric_surface_query_and_its_mujoco_mesh():
    from handctl.sim.objects import ObjectSpec, superquadric_points, surface_query

    spec = ObjectSpec("superquadric", (0.02, 0.02, 0.02, 4.0))
    rng = np.random.default_rng(3)
    p = rng.normal(size=(300, 3)) * 0.03
    d, x, n = surface_query(spec, p)
    np.testing.assert_allclose(np.sum((x / 0.02) ** 4, axis=1), 1.0, atol=1e-9)
    # the closest point: p - x along the normal, and no surface sample closer than it
    r = p - x
    assert np.linalg.norm(np.cross(r, n), axis=1).max() < 1e-5
    np.testing.assert_allclose(np.sign(d), np.sign(np.sum(r * n, axis=1)))
    dense = superquadric_points(spec, 120)
    brute = np.min(np.linalg.norm(p[:, None, :] - dense[None], axis=2), axis=1)
    assert np.all(np.abs(d) <= brute + 1e-6)
    assert spec.bounding_radius == pytest.approx(0.02 * 3**0.25, rel=1e-3)
    # the solid's inertia lies between the inscribed and the circumscribed spheres'
    inscribed, outer = 0.4 * 0.05 * 0.02**2, 0.4 * 0.05 * spec.bounding_radius**2
    assert np.all((spec.inertia() > inscribed) & (spec.inertia() < outer))
    with pytest.raises(Exception, match="exponent"):
        ObjectSpec("superquadric", (0.02, 0.02, 0.02, 1.5))


def test_superquadric_in_mujoco_rests_on_its_analytic_surface(mounted):
    """The MuJoCo plant's mesh: pads touching the cube are where the analytic surface is."""
    from handctl.sim import find_grasp
    from handctl.sim.mujoco_plant import MujocoPlant
    from handctl.sim.objects import ObjectSpec, surface_query
    from handctl.sim.sensing import SensorNoise

    hand, grasp = mounted
    spec = ObjectSpec("superquadric", (0.02, 0.02, 0.02, 4.0))
    T = grasp.T_world_object()
    g = find_grasp(hand, spec, T, fingers=GRASP, squeeze=0.0005, q0=grasp.q)
    plant = MujocoPlant(hand, spec, noise=SensorNoise.off(), T_world_object=T)
    plant.reset(g.q, T, seed=0)
    from handctl.plant import Command

    for _ in range(20):
        plant.step(Command(g.q))
    truth = plant.truth()
    rows = hand.finger_indices(GRASP)
    assert truth.in_contact[rows].all()
    d, _, _ = surface_query(spec, (truth.p_world_contact[rows] - T[:3, 3]) @ T[:3, :3])
    assert np.abs(d).max() < 1e-3  # the mesh's contacts on the analytic surface within 1 mm


def test_the_force_slew_limit_is_raised_only_while_a_contact_slips(mounted):
    hand, grasp = mounted
    params = ControlParams(slip=SlipParams(enabled=True, force_rate=10.0))
    ctrl = LocalManipulationController(hand, 0.005, params, q_rest=grasp.q)
    ctrl.reset(grasp.q)
    assert ctrl.law.gains(ctrl.slip)[0] == pytest.approx(params.max_force_rate * 0.005)
    ctrl.slip.slipping[1] = True
    assert ctrl.law.gains(ctrl.slip)[0] == pytest.approx(10.0 * 0.005)
    assert ctrl.law.gains()[0] == pytest.approx(params.max_force_rate * 0.005)  # kept
    plain = LocalManipulationController(hand, 0.005, ControlParams(), q_rest=grasp.q)
    plain.slip.slipping[1] = True  # slip off: never raised
    assert plain.law.gains(plain.slip)[0] == pytest.approx(params.max_force_rate * 0.005)
    with pytest.raises(Exception, match="force_rate"):
        SlipParams(force_rate=0.0)


def test_the_5n_grip_with_a_100g_prior_holds_the_200g_sphere_the_default_drops():
    """Issue 25, second round: the 200 g sphere (four times the paper's) on tuning seeds 1-4,
    where the default controller lets it turn 3-5 times the command out of the hold and drop
    in the turn (3.2-3.65 s, native kernel and OPENBLAS_CORETYPE=Prescott alike); the raised
    grip up to 5 N with the planner compensating 100 g held all four within 0.95-0.99 of the
    turn. The property asked: it holds at least three, the default at most one."""
    from handctl.benchmarks.exp_fig5 import run_fig5
    from handctl.benchmarks.harness import FIG5_CONTROL, FIG5_CONTROL_GRIP_5N_100G
    from handctl.benchmarks.trials import SUCCESS_FRACTION, setup_of
    from handctl.run.sweep import CONDITIONS

    def held(control) -> int:
        setup = dataclasses.replace(setup_of(CONDITIONS["mass_200g"]), control=control)
        count = 0
        for seed in (1, 2, 3, 4):
            s = run_fig5(seed, setup, Fig5Params(angle=np.deg2rad(5.0)))
            count += (not s["dropped"]) and s["rotation_rad"] >= SUCCESS_FRACTION * s["angle_rad"]
        return count

    assert FIG5_CONTROL_GRIP_5N_100G.mass_estimate == 0.1
    assert FIG5_CONTROL_GRIP_5N_100G.slip.f_limit == 5.0
    assert held(FIG5_CONTROL_GRIP_5N_100G) >= 3
    assert held(FIG5_CONTROL) <= 1
