"""The gait's predictions from the estimates: holds that travel with the object, joint margins,
the friction a group needs, and the anticipating objective built on them."""

from __future__ import annotations

import numpy as np
import pytest

from handctl.model.synthesis import synthesize_sphere_grasp
from handctl.planning.exploration import AnticipatingObjective, ExplorationState
from handctl.planning.prediction import (
    FrictionNeed,
    HoldPredictor,
    joint_margin,
    range_factor,
    travelled_contacts,
)


@pytest.fixture(scope="module")
def grasp():
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow")
    return hand, synthesize_sphere_grasp(hand, 0.025)


def test_travelled_contacts_turn_rigidly_about_the_object_origin():
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.3)
    p = T[:3, 3] + np.array([0.025, 0.0, 0.0])
    out = travelled_contacts(p, T, np.array([0.0, 0.0, 1.0]), [0.0, np.pi / 2, np.pi])
    np.testing.assert_allclose(out[0], p, atol=1e-15)
    np.testing.assert_allclose(out[1], T[:3, 3] + (0.0, 0.025, 0.0), atol=1e-15)
    np.testing.assert_allclose(out[2], T[:3, 3] + (-0.025, 0.0, 0.0), atol=1e-15)
    # distances to the origin are kept
    np.testing.assert_allclose(np.linalg.norm(out - T[:3, 3], axis=1), 0.025, rtol=1e-12)


def test_predicted_joints_put_the_contact_where_it_travels(grasp):
    hand, g = grasp
    predictor = HoldPredictor(hand, iterations=3)
    cfg = hand.configuration()
    axis = hand.T_world_base.rotation[:, 0]
    for finger, p in zip(g.fingers, g.p_world_contact, strict=True):
        targets = travelled_contacts(p, g.T_world_object(), axis, np.deg2rad([2.0, 5.0, 10.0]))
        pred = predictor.predict(finger, g.q, p, targets)
        # the material point of the distal link that touches now, at the predicted joints
        cfg.update(g.q)
        T0 = cfg.tip_pose(finger)
        local = T0[:3, :3].T @ (p - T0[:3, 3])
        for qk, target, res in zip(pred.q, targets, pred.residual, strict=True):
            cfg.update(qk)
            Tk = cfg.tip_pose(finger)
            reached = Tk[:3, :3] @ local + Tk[:3, 3]
            assert np.linalg.norm(reached - target) == pytest.approx(res, abs=2e-5)
            assert res < 3e-4, (finger, res)
            # only the finger's own joints move
            others = np.setdiff1d(np.arange(hand.nq), hand.finger_joint_indices(finger))
            np.testing.assert_array_equal(qk[others], g.q[others])


def test_joint_margin_is_the_nearest_limit_as_a_fraction_of_the_range(grasp):
    hand, g = grasp
    idx = hand.finger_joint_indices("ff")
    q = g.q.copy()
    q[idx] = 0.5 * (hand.lower[idx] + hand.upper[idx])
    assert joint_margin(hand, "ff", q) == pytest.approx(0.5)
    q[idx[1]] = hand.lower[idx[1]]
    assert joint_margin(hand, "ff", q) == pytest.approx(0.0, abs=1e-12)
    q[idx[1]] = hand.lower[idx[1]] - 0.1 * (hand.upper[idx[1]] - hand.lower[idx[1]])
    assert joint_margin(hand, "ff", q) == pytest.approx(-0.1)


def test_range_factor_is_smooth_and_keeps_a_slope_past_a_limit():
    assert range_factor([0.05], knee=0.05, width=0.02) == pytest.approx(0.5)
    r = np.linspace(-0.2, 0.5, 50)
    f = np.array([range_factor([x]) for x in r])
    assert np.all(np.diff(f) > 0)  # strictly better further from a limit, also beyond it
    assert f[0] > 0
    assert range_factor([0.5, 0.5, 0.5]) > 0.99


def test_friction_need_known_answers():
    need = FrictionNeed(f_max=3.0, iterations=8)
    c = np.zeros(3)
    # two antipodal contacts on x, a 0.5 N load along -z: each carries 0.25 N tangentially
    # with at most 3 N normal force: mu = 0.25 / 3
    p = np.array([[0.025, 0.0, 0.0], [-0.025, 0.0, 0.0]])
    mu = need(p, p / 0.025, c, np.array([0.0, 0.0, -0.5]))
    assert 0.25 / 3.0 <= mu <= 0.25 / 3.0 + 2.0 / 2**8 + 1e-9
    # a tripod under the sphere, the load pressing it into the tripod: almost no friction
    a = np.deg2rad(30.0)
    tripod = np.array(
        [[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), -np.cos(a)] for b in (0, 2.1, 4.2)]
    )
    assert need(tripod * 0.025, tripod, c, np.array([0.0, 0.0, -0.5])) < 0.05
    # the same tripod over the sphere carries a load that pulls the sphere away from it only by
    # squeezing, with much friction
    over = tripod * (1, 1, -1)
    assert need(over * 0.025, over, c, np.array([0.0, 0.0, -0.5])) > 1.0
    # contacts in a line with the load cannot hold it at any friction
    line = np.array([[0.0, 0.0, 0.025], [0.0, 0.0, 0.03]])
    assert need(line, np.array([[0, 0, 1.0], [0, 0, 1.0]]), c, (0.0, 0.0, -0.5)) == need.mu_max
    # fewer than two contacts cannot hold
    assert need(p[:1], p[:1] / 0.025, c, np.zeros(3)) == need.mu_max


def _linprog_feasible(p, n, load, mu, f_min, f_max, n_faces):
    """The friction need's feasibility question as the linear program it is, through scipy's
    HiGHS: an independent check of the DAQP verdicts."""
    from scipy.optimize import linprog

    m = len(p)
    nu = -n / np.linalg.norm(n, axis=1)[:, None]
    t1 = np.cross(nu, np.where(np.abs(nu[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(nu, t1)
    A_eq = np.zeros((6, 3 * m))
    for i in range(m):
        for j, d in enumerate((nu[i], t1[i], t2[i])):
            A_eq[:3, 3 * i + j] = d
            A_eq[3:, 3 * i + j] = np.cross(p[i], d)
    a = 2 * np.pi * np.arange(n_faces) / n_faces
    faces = np.column_stack([np.cos(a), np.sin(a)])
    A_ub = np.zeros((m * n_faces, 3 * m))
    for i in range(m):
        A_ub[i * n_faces : (i + 1) * n_faces, 3 * i + 1 : 3 * i + 3] = faces
        A_ub[i * n_faces : (i + 1) * n_faces, 3 * i] = -mu
    bounds = [(f_min, f_max) if j == 0 else (None, None) for _ in range(m) for j in range(3)]
    res = linprog(
        np.zeros(3 * m),
        A_ub=A_ub,
        b_ub=np.zeros(m * n_faces),
        A_eq=A_eq,
        b_eq=-np.concatenate([load, np.zeros(3)]),
        bounds=bounds,
        method="highs",
    )
    return res.status == 0


def test_friction_need_agrees_with_the_linear_program_on_random_groups():
    # the bisection's last bracket [mu - step, mu]: the LP is feasible at mu and not below it
    rng = np.random.default_rng(7)
    need = FrictionNeed(iterations=6)
    step = need.mu_max / 2**need.iterations
    graded = 0
    for _ in range(60):
        m = int(rng.integers(2, 5))
        d = rng.normal(size=(m, 3))
        d[:, 2] -= 1.0  # mostly under the object, as a cradle
        d /= np.linalg.norm(d, axis=1)[:, None]
        load = np.array([0.0, 0.0, -0.5]) + rng.normal(scale=0.2, size=3)
        mu = need(0.025 * d, d, np.zeros(3), load)
        args = (0.025 * d, d, load)
        lp = (need.f_min, need.f_max, need.n_faces)
        if mu >= need.mu_max:
            assert not _linprog_feasible(*args, need.mu_max, *lp)
            continue
        graded += 1
        assert _linprog_feasible(*args, mu, *lp)
        if mu - step > 1e-12:
            assert not _linprog_feasible(*args, mu - step, *lp)
    assert graded >= 20  # the random groups are not all hopeless


def _state(hand, g, finger):
    cfg = hand.configuration(g.q)
    i = hand.finger_index(finger)
    p = np.full((len(hand.finger_names), 3), np.nan)
    n = np.full_like(p, np.nan)
    valid = np.zeros(len(hand.finger_names), dtype=bool)
    for f, pc, nc in zip(g.fingers, g.p_world_contact, g.n_world_contact, strict=True):
        k = hand.finger_index(f)
        p[k], n[k], valid[k] = pc, nc, True
    rest = hand.finger_indices([f for f in g.fingers if f != finger])
    return ExplorationState(cfg, p, n, valid, i, rest, g.T_world_object()), p[i]


def test_anticipating_objective_is_the_worst_over_the_predicted_hold(grasp):
    hand, g = grasp
    axis = hand.T_world_base.rotation[:, 0]
    predictor = HoldPredictor(hand)
    state, p = _state(hand, g, "rf")
    now = AnticipatingObjective(0.0, axis, [0.0], predictor)
    v0, mode = now.value(state)
    assert mode == "anticipating"
    # at angle 0 the prediction is the measured configuration: eq. (3) times the penalty
    cfg = hand.configuration(g.q)
    idx = hand.finger_joint_indices("rf")
    rel = (g.q[idx] - hand.lower[idx]) / (hand.upper[idx] - hand.lower[idx])
    m = cfg.manipulability("rf", p) * range_factor(np.minimum(rel, 1 - rel), 0.05, 0.02)
    assert v0 == pytest.approx(m, rel=1e-9)
    steps = np.deg2rad([0.0, 5.0, 10.0, 15.0])
    ahead = AnticipatingObjective(0.0, axis, steps, predictor)
    v, _ = ahead.value(state)
    pred = ahead.last_prediction
    assert v == pytest.approx(pred.manipulability.min()) and v <= v0 + 1e-15
    # the turn the other way is a different hold
    back = AnticipatingObjective(0.0, axis, -steps, predictor)
    assert back.value(state)[0] != pytest.approx(v)


def test_anticipating_objective_switches_hierarchically(grasp):
    hand, g = grasp
    axis = hand.T_world_base.rotation[:, 0]
    state, _ = _state(hand, g, "ff")
    predictor = HoldPredictor(hand)
    # the next group's stability below the threshold: its stability is followed
    high = AnticipatingObjective(1e3, axis, [0.0], predictor)
    assert high.value(state)[1] == "stability"
    # the next group needs more friction than assumed: the finger climbs 1 / (0.1 + need)
    hold = AnticipatingObjective(0.0, axis, [0.0], predictor, friction_need=lambda s: 0.9, mu=0.5)
    value, mode = hold.value(state)
    assert mode == "hold" and value == pytest.approx(1.0 / 1.0)
    ok = AnticipatingObjective(0.0, axis, [0.0], predictor, friction_need=lambda s: 0.2, mu=0.5)
    assert ok.value(state)[1] == "anticipating"


def test_each_point_of_a_hold_is_reached_from_the_point_before(grasp):
    # the gait's hold: 0, 6, 12, 18 deg of rotation, two IK steps a point (the default); each
    # point's joints must put the contact where it travels and agree with a converged
    # reference (many steps, 1 deg apart): the steps of a point are linearised at the joints
    # they change, starting from the point before's
    hand, g = grasp
    axis = hand.T_world_base.rotation[:, 0]
    fast, converged = HoldPredictor(hand), HoldPredictor(hand, iterations=30)
    T = g.T_world_object()
    fine = np.deg2rad(np.arange(0.0, 18.5, 1.0))
    for finger, p in zip(g.fingers, g.p_world_contact, strict=True):
        pred = fast.predict(
            finger, g.q, p, travelled_contacts(p, T, axis, np.deg2rad([0, 6, 12, 18]))
        )
        ref = converged.predict(finger, g.q, p, travelled_contacts(p, T, axis, fine))
        assert ref.residual.max() < 1e-6, finger  # the hold is within reach
        assert pred.residual.max() < 1e-4, (finger, pred.residual)
        # the margins [fraction of a joint's range] to well within a per cent of the range:
        # measured 3.2e-3 at worst on the shipped grasp (the thumb, 6-18 deg; the others 3e-4),
        # native kernel and Prescott alike; under 2e-3 on the grasp it was first written on
        np.testing.assert_allclose(pred.margin, ref.margin[[0, 6, 12, 18]], atol=5e-3)
    # a prediction does not depend on the one before it (the configuration is its own)
    p = g.p_world_contact[0]
    targets = travelled_contacts(p, T, axis, np.deg2rad([6.0, 12.0]))
    first = fast.predict(g.fingers[0], g.q, p, targets)
    fast.predict(g.fingers[1], g.q, g.p_world_contact[1], targets[::-1])
    again = fast.predict(g.fingers[0], g.q, p, targets)
    np.testing.assert_allclose(again.q, first.q, atol=1e-12)


def _predict_with_pinocchio(hand, finger, q, p_contact, targets, iterations=2, damping=0.005):
    """The hold predictor's steps written with Pinocchio's whole-hand kinematics (the reference
    of the compiled chain): joints, residuals and manipulabilities per target."""
    cfg = hand.configuration(q)
    idx = hand.finger_joint_indices(finger)
    idx_a = hand.finger_actuated_indices(finger) if hand.coupled else idx
    qk = np.array(q, float)
    q_a = hand.actuated_q(qk) if hand.coupled else None
    T = cfg.tip_pose(finger)
    p_tip = T[:3, :3].T @ (p_contact - T[:3, 3])
    out_q, out_r, out_m = [], [], []
    for target in targets:
        for it in range(iterations + 1):
            if it:
                cfg.update(qk)
            T = cfg.tip_pose(finger)
            p = T[:3, :3] @ p_tip + T[:3, 3]
            J = cfg.actuated_finger_jacobian(finger, p)
            e = target - p
            if it == iterations:
                break
            dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), e)
            if hand.coupled:
                q_a[idx_a] += dq
                qk = hand.full_q(q_a)
            else:
                qk[idx] += dq
        out_q.append(qk.copy())
        out_r.append(np.linalg.norm(e))
        out_m.append(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
    return np.array(out_q), np.array(out_r), np.array(out_m)


@pytest.mark.parametrize("name", ["shadow", "shadow-mounted", "shadow-coupled", "allegro"])
def test_compiled_hold_path_equals_pinocchio_kinematics(name):
    from handctl.model.hand import allegro_hand, shadow_hand
    from handctl.sim.scene import mounted_hand

    hand = {
        "shadow": shadow_hand,
        "shadow-mounted": lambda: mounted_hand("shadow"),  # the gait's, fingers down
        "shadow-coupled": lambda: shadow_hand(coupled=True),
        "allegro": allegro_hand,
    }[name]()
    rng = np.random.default_rng(3)
    predictor = HoldPredictor(hand)
    for finger in hand.finger_names:
        for _ in range(3):
            q = hand.lower + rng.uniform(0.2, 0.8, hand.nq) * (hand.upper - hand.lower)
            if hand.coupled:
                q = hand.full_q(hand.actuated_q(q)) + rng.normal(scale=1e-3, size=hand.nq)
            cfg = hand.configuration(q)
            T = cfg.tip_pose(finger)
            contact = T[:3, 3] + T[:3, :3] @ rng.normal(scale=0.005, size=3)
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            centre = contact + rng.normal(scale=0.03, size=3)
            T_obj = np.eye(4)
            T_obj[:3, 3] = centre
            targets = travelled_contacts(contact, T_obj, axis, np.deg2rad([3.0, 6.0, 12.0]))
            ref_q, ref_r, ref_m = _predict_with_pinocchio(hand, finger, q, contact, targets)
            pred = predictor.predict(finger, q, contact, targets)
            np.testing.assert_allclose(pred.q, ref_q, atol=1e-10)
            np.testing.assert_allclose(pred.residual, ref_r, atol=1e-10)
            np.testing.assert_allclose(pred.manipulability, ref_m, rtol=1e-8, atol=1e-14)
            idx = hand.finger_joint_indices(finger)
            rel = (ref_q[:, idx] - hand.lower[idx]) / (hand.upper[idx] - hand.lower[idx])
            np.testing.assert_allclose(pred.joint_margins, np.minimum(rel, 1 - rel), atol=1e-9)
            penalised = predictor.predict(finger, q, contact, targets, knee=0.08, width=0.03)
            factor = [range_factor(r, 0.08, 0.03) for r in pred.joint_margins]
            np.testing.assert_allclose(penalised.manipulability, ref_m * factor, rtol=1e-8)
