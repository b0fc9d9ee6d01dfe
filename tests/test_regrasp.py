"""The regrasp planner: its terms from their definitions, its search against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

from handctl.errors import ParameterError
from handctl.planning.prediction import FrictionNeed, HoldPredictor, travelled_contacts
from handctl.planning.regrasp import CycleSchedule, GraspState, RegraspPlanner, candidate_points
from handctl.planning.surface import fit_local_surface

RADIUS = 0.025


@pytest.fixture(scope="module")
def setup():
    from handctl.model.synthesis import synthesize_sphere_grasp
    from handctl.run.scenarios import palm_axis
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow")
    g = synthesize_sphere_grasp(hand, RADIUS)
    T = g.T_world_object()
    state = GraspState(
        g.q,
        T,
        dict(zip(g.fingers, g.p_world_contact, strict=True)),
        dict(zip(g.fingers, g.n_world_contact, strict=True)),
    )
    axis = palm_axis(hand, "x")
    planner = RegraspPlanner(
        hand, axis, np.array([0.0, 0.0, -0.5]), {"th": 0.3, "ff": 0.1, "mf": 0.1, "rf": 0.1}
    )
    return hand, g, state, planner


def _sphere_candidates(state, finger, offsets_deg, axis_object):
    """Points of the sphere (the object, its centre at the object origin) at the finger's
    contact turned by each offset [deg] about an object-frame axis: (p, n) pairs."""
    T = state.T_world_object
    p0 = T[:3, :3].T @ (state.p_world[finger] - T[:3, 3])
    p0 = RADIUS * p0 / np.linalg.norm(p0)
    out = []
    for d in offsets_deg:
        p = pin.exp3(axis_object * np.deg2rad(d)) @ p0
        out.append((p, p / RADIUS))
    return out


def test_schedule_angles_and_holds():
    s = CycleSchedule(("rf", "mf", "ff", "th"), (0.1, 0.1, 0.1, 0.0))
    np.testing.assert_allclose(s.angles, [0, 0.1, 0.2, 0.3, 0.3])
    # rf regrasps at 0.1 and holds until its next turn starts (0.3 + 0): 0.1, 0.2, 0.3
    np.testing.assert_allclose(s.hold_angles(0), [0.1, 0.2, 0.3])
    # ff regrasps at 0.3 (the thumb's state is still), holds through R and M of the next cycle
    np.testing.assert_allclose(s.hold_angles(2), [0.3, 0.4, 0.5])
    with pytest.raises(ParameterError):
        CycleSchedule(("rf", "rf"), (0.1, 0.1))


def test_terms_are_their_definitions(setup):
    hand, g, state, planner = setup
    s = CycleSchedule(("rf", "mf", "ff", "th"), tuple(np.deg2rad([6.0, 6.0, 6.0, 0.0])))
    T = state.T_world_object
    p_rf = T[:3, :3].T @ (state.p_world["rf"] - T[:3, 3])
    # the margin term: the predicted hold's worst margin over the scale
    targets = travelled_contacts(state.p_world["rf"], T, planner.axis, s.hold_angles(0))
    pred = HoldPredictor(hand, iterations=4).predict("rf", g.q, state.p_world["rf"], targets)
    assert planner.margin_term(state, s, 0, p_rf) == pytest.approx(
        pred.worst_margin / planner.margin_scale, abs=1e-9
    )
    # the group term of M's state with R at its present point: F, T, R at the contacts turned
    # by A_1 (start) and A_2 (end), the load and M's touch
    n_rf = T[:3, :3].T @ state.n_world["rf"]
    terms = planner.group_terms(state, s, 1, {"rf": (p_rf, n_rf)})
    need = FrictionNeed(iterations=4)
    for a, term in zip(s.angles[1:3], terms, strict=True):
        rows = ["th", "ff", "rf"]
        P = np.array([travelled_contacts(state.p_world[f], T, planner.axis, [a])[0] for f in rows])
        Ra = pin.exp3(planner.axis * a)
        N = np.array([Ra @ state.n_world[f] for f in rows])
        p_m = travelled_contacts(state.p_world["mf"], T, planner.axis, [a])[0]
        n_m = Ra @ state.n_world["mf"]
        f_m = -0.1 * n_m
        force = np.array([0.0, 0.0, -0.5]) + f_m
        moment = np.cross(p_m - T[:3, 3], f_m)
        assert term == pytest.approx((0.5 - need(P, N, T[:3, 3], force, moment)) / 0.5)


def test_plan_is_the_best_combination_by_brute_force(setup):
    hand, g, state, planner = setup
    s = CycleSchedule(("rf", "mf", "ff", "th"), tuple(np.deg2rad([6.0, 6.0, 6.0, 0.0])))
    x = np.array([1.0, 0.0, 0.0])  # object-frame axes to offset the candidates about
    y = np.array([0.0, 1.0, 0.0])
    candidates = {
        "rf": _sphere_candidates(state, "rf", (0.0, -12.0, 12.0), x),
        "mf": _sphere_candidates(state, "mf", (0.0, -12.0), x),
        "ff": _sphere_candidates(state, "ff", (0.0, 10.0), y),
        "th": _sphere_candidates(state, "th", (0.0, 15.0), x),
    }
    plan = planner.plan(state, s, candidates)
    # brute force: every combination scored with every term, no bound, no cache
    scores = {}
    for combo in itertools.product(*(range(len(candidates[f])) for f in s.fingers)):
        terms = [
            planner.margin_term(state, s, j, candidates[f][i][0])
            for j, (f, i) in enumerate(zip(s.fingers, combo, strict=True))
        ]
        for k in range(1, 4):
            pts = {s.fingers[j]: candidates[s.fingers[j]][combo[j]] for j in range(k)}
            terms += planner.group_terms(state, s, k, pts)
        scores[combo] = min(terms)
    best = max(scores.values())
    assert plan.score == pytest.approx(best, abs=1e-12)
    chosen = tuple(plan.index[f] for f in s.fingers)
    assert scores[chosen] == pytest.approx(best, abs=1e-12)
    # the bound spared some of the friction needs (cached per group and members)
    assert plan.evaluated <= len(scores)
    for f in s.fingers:
        np.testing.assert_allclose(plan.p_object[f], candidates[f][plan.index[f]][0])


def test_candidates_lie_on_the_fitted_surface(setup):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(6000, 3))
    cloud = RADIUS * x / np.linalg.norm(x, axis=1)[:, None]
    c = np.array([0.0, 0.0, RADIUS])
    patch = fit_local_surface(cloud, c, 0.012, outward=c)
    cands = candidate_points(patch, c, 0.005, ring=6)
    assert len(cands) == 7
    for p, n in cands:
        assert np.linalg.norm(p) == pytest.approx(RADIUS, abs=1e-4)
        assert n @ (p / np.linalg.norm(p)) > 0.999
    d = [np.linalg.norm(p - cands[0][0]) for p, _ in cands[1:]]
    np.testing.assert_allclose(d, 0.005, rtol=0.05)


def test_a_term_no_choice_changes_does_not_cap_the_plan(setup):
    # the other fingers fixed (one candidate each, as the gait plans the exploring finger):
    # their terms are reported but the choice is the best of the exploring finger's own terms
    hand, g, state, planner = setup
    s = CycleSchedule(("rf", "mf", "ff", "th"), tuple(np.deg2rad([6.0, 6.0, 6.0, 0.0])))
    x = np.array([1.0, 0.0, 0.0])
    candidates = {"rf": _sphere_candidates(state, "rf", (0.0, -8.0, 8.0, -16.0), x)}
    for f in ("mf", "ff", "th"):
        candidates[f] = _sphere_candidates(state, f, (0.0,), x)
    plan = planner.plan(state, s, candidates)
    own = []
    for i in range(4):
        pts = {"rf": candidates["rf"][i]}
        terms = [planner.margin_term(state, s, 0, candidates["rf"][i][0])]
        for k in range(1, 4):
            terms += planner.group_terms(state, s, k, pts)
        own.append(min(terms))
    # a best of them (ties are the planner's to break: on the shipped grasp all four score
    # -3.0, a holding group's friction slack (mu - need) / mu with the need at its search's
    # bound 2.0 and mu 0.5, native kernel and Prescott alike)
    assert own[plan.index["rf"]] == max(own)
    assert plan.score == pytest.approx(max(own), abs=1e-12)
    assert {"margin mf", "margin ff", "margin th"} <= set(plan.terms)
