"""The initial grasp: the search's optima, the shipped table, perturbations, the search's name."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handctl.benchmarks import grasp_table
from handctl.errors import InputError
from handctl.model.hand import shadow_hand
from handctl.model.synthesis import (
    GraspSynthesisParams,
    _GraspProblem,
    _shipped,
    finger_clearance,
    grasp_optima,
    grasp_search_key,
    perturbed_grasp,
    support_margins,
    synthesize_sphere_grasp,
)
from handctl.sim.scene import mounted_hand

RADIUS = 0.025


def _demo_search():
    """The demo's grasp search (no support constraint, 12 starts)."""
    hand, radius, fingers, params = grasp_table.search_of(grasp_table.setups()["shadow/demo"])
    assert not params.support and params.starts == 12
    return hand, radius, fingers, params


def test_every_experiment_grasp_is_shipped():
    # a search an experiment, a grid condition or the demo runs that is not in the table would
    # start that figure from whatever local optimum this machine's round-off gives
    missing = {
        key: names for key, (names, _) in grasp_table.searches().items() if key not in _shipped()
    }
    assert not missing, (
        f"searches missing from handctl/data/grasps.json (python -m "
        f"handctl.benchmarks.grasp_table adds them): {missing}"
    )


@pytest.mark.parametrize("name", ["shadow/fig5", "shadow/demo", "allegro/fig5", "allegro/demo"])
def test_a_shipped_grasp_is_feasible_here_and_read_exactly(name):
    hand, radius, fingers, params = grasp_table.search_of(grasp_table.setups()[name])
    grasp = synthesize_sphere_grasp(hand, radius, fingers, params=params)
    entry = _shipped()[grasp.key]
    assert grasp.source == "shipped"
    np.testing.assert_array_equal(grasp.q, entry["q"])  # the same bits on every machine
    np.testing.assert_array_equal(grasp.center_world, entry["c"])
    # feasible on this machine's arithmetic: the pads on the sphere (to 1e-9 m), the contacts
    # on the pads, the clearance kept
    problem = _GraspProblem(hand, radius, fingers, None, params)
    assert problem.violation(problem.pack(grasp.q, grasp.center_world)) < 1e-9
    tips = hand.configuration(grasp.q).tip_positions()[hand.finger_indices(fingers)]
    gaps = np.linalg.norm(tips - grasp.center_world, axis=1) - radius
    np.testing.assert_allclose(gaps, hand.tip_radii[hand.finger_indices(fingers)], atol=1e-9)
    # the chosen grasp is the table's first optimum, and every optimum is feasible
    optima = grasp_optima(hand, radius, fingers, params=params)
    np.testing.assert_array_equal(optima[0].q, grasp.q)
    for g in optima:
        violation = problem.violation(problem.pack(g.q, g.center_world))
        assert violation < grasp_table.SHIPPED_FEASIBILITY


def test_the_search_name_ignores_the_last_bits_of_the_mount_and_names_the_rest():
    hand = mounted_hand("shadow")
    key = grasp_search_key(hand, RADIUS, ("th", "ff", "mf", "rf"))
    T = hand.T_world_base.homogeneous.copy()
    T[:3, 3] += 1e-13  # another BLAS kernel's mount
    nudged = mounted_hand("shadow", T_world_base=T)
    assert grasp_search_key(nudged, RADIUS, ("th", "ff", "mf", "rf")) == key
    T[0, 3] += 1e-6
    moved = mounted_hand("shadow", T_world_base=T)
    assert grasp_search_key(moved, RADIUS, ("th", "ff", "mf", "rf")) != key
    assert grasp_search_key(hand, 0.03, ("th", "ff", "mf", "rf")) != key
    wider = GraspSynthesisParams(limit_margin=0.1)
    assert grasp_search_key(hand, RADIUS, ("th", "ff", "mf", "rf"), wider) != key


def test_the_search_returns_distinct_feasible_optima_chosen_by_the_rule(tmp_path, monkeypatch):
    monkeypatch.setenv("HANDCTL_CACHE", str(tmp_path))
    hand = shadow_hand()
    params = GraspSynthesisParams(starts=3, max_iter=60, polish_iter=60)
    fingers = ("th", "ff", "mf", "rf")
    optima = grasp_optima(hand, RADIUS, fingers, params=params, shipped=False)
    assert optima and all(g.source == "search" for g in optima)
    problem = _GraspProblem(hand, RADIUS, fingers, None, params)
    for g in optima:
        assert problem.violation(problem.pack(g.q, g.center_world)) <= params.feasibility_tol
        assert g.objective == pytest.approx(problem.objective(problem.pack(g.q, g.center_world)))
    for i, a in enumerate(optima):  # distinct: apart by more than same_optimum
        for b in optima[i + 1 :]:
            apart = max(np.abs(a.q - b.q).max(), np.abs(a.center_world - b.center_world).max())
            assert apart > params.same_optimum
    best = min(g.objective for g in optima)
    band = [g for g in optima if g.objective <= best * (1 + params.choice_band)]
    assert optima[0].limit_margin == max(g.limit_margin for g in band)
    rest = [g.objective for g in optima[1:]]
    assert rest == sorted(rest)
    # the second call reads the cache: the same optima
    again = grasp_optima(hand, RADIUS, fingers, params=params, shipped=False)
    assert [g.source for g in again] == ["cache"] * len(optima)
    for a, b in zip(optima, again, strict=True):
        np.testing.assert_array_equal(a.q, b.q)


def test_a_perturbed_grasp_is_feasible_and_near_the_chosen_one():
    hand = mounted_hand("shadow")
    grasp = synthesize_sphere_grasp(hand, RADIUS)
    sigma = 0.05
    moved = perturbed_grasp(hand, grasp, sigma, seed=3)
    again = perturbed_grasp(hand, grasp, sigma, seed=3)
    np.testing.assert_array_equal(moved.q, again.q)  # seeded
    problem = _GraspProblem(hand, RADIUS, grasp.fingers, grasp.q, GraspSynthesisParams())
    assert problem.violation(problem.pack(moved.q, moved.center_world)) < 1e-5
    change = np.abs(moved.q - grasp.q)
    assert 0 < change.max() < 6 * sigma
    assert moved.source == "shipped+perturbed"
    unchanged = perturbed_grasp(hand, grasp, 0.0, seed=3)
    np.testing.assert_allclose(unchanged.q, grasp.q, atol=1e-6)
    with pytest.raises(InputError, match="sigma"):
        perturbed_grasp(hand, grasp, -1.0, seed=0)


def test_a_search_is_cached_and_shipped_grasps_are_not_searched(tmp_path, monkeypatch):
    monkeypatch.setenv("HANDCTL_CACHE", str(tmp_path))
    hand = mounted_hand("shadow")
    grasp = synthesize_sphere_grasp(hand, RADIUS)
    assert grasp.source == "shipped"
    assert not (tmp_path / "grasps").exists()  # nothing searched, nothing cached
    params = dataclasses.replace(GraspSynthesisParams(), starts=1, max_iter=40, polish_iter=40)
    searched = synthesize_sphere_grasp(hand, RADIUS, params=params)
    assert searched.source == "search"
    cached = synthesize_sphere_grasp(hand, RADIUS, params=params)
    assert cached.source == "cache"
    np.testing.assert_array_equal(cached.q, searched.q)


@pytest.mark.xfail(
    strict=True,
    reason="the search keeps the object clear of the hand but not the fingers of each other: "
    "the shipped Shadow grasps put M and R through each other (Fig. 5's 13.6 mm, the demo's "
    "18.3 mm deep; found by the published model's hand-hand contacts, issue 23; "
    "GraspSynthesisParams.finger_gap constrains it, not used by the shipped searches)",
)
@pytest.mark.parametrize("name", ["shadow/fig5", "shadow/demo"])
def test_a_shipped_grasp_keeps_the_fingers_apart(name):
    hand, radius, fingers, params = grasp_table.search_of(grasp_table.setups()[name])
    grasp = synthesize_sphere_grasp(hand, radius, fingers, params=params)
    assert finger_clearance(hand, grasp.q) > -1e-4  # no two fingers overlap by > 0.1 mm


def test_finger_clearance_measures_the_overlap_of_two_fingers():
    """The demo's grasp puts M and R 18.3 mm through each other
    (measured); spreading R away from M (its abduction J4 towards its other limit) takes the
    overlap back."""
    hand, radius, fingers, params = _demo_search()
    grasp = synthesize_sphere_grasp(hand, radius, fingers, params=params)
    overlap = finger_clearance(hand, grasp.q)
    assert -0.025 < overlap < -0.010
    q = grasp.q.copy()
    j4 = hand.finger_joint_indices("rf")[0]
    far = hand.lower[j4] if q[j4] - hand.lower[j4] > hand.upper[j4] - q[j4] else hand.upper[j4]
    q[j4] = far
    assert finger_clearance(hand, q) > overlap + 0.005


def test_a_finger_gap_makes_the_overlapping_grasp_infeasible_for_the_search():
    """With ``finger_gap`` the search's feasibility counts the fingers' overlap (and names
    another search); without it, the shipped grasp is feasible and keeps its name."""
    hand, radius, fingers, params = grasp_table.search_of(grasp_table.setups()["shadow/demo"])
    grasp = synthesize_sphere_grasp(hand, radius, fingers, params=params)
    apart = dataclasses.replace(params, finger_gap=0.001)
    assert grasp_search_key(hand, radius, fingers, params) == grasp.key
    assert grasp_search_key(hand, radius, fingers, apart) != grasp.key
    free = _GraspProblem(hand, radius, fingers, None, params)
    x = free.pack(grasp.q, grasp.center_world)
    assert free.violation(x) < 1e-4
    kept = _GraspProblem(hand, radius, fingers, None, apart)
    assert kept.violation(x) == pytest.approx(0.001 - finger_clearance(hand, grasp.q), abs=1e-9)
    with pytest.raises(InputError, match="finger_gap"):
        GraspSynthesisParams(finger_gap=-0.001)


def test_support_margins_are_the_distances_inside_the_triangle_seen_along_gravity():
    """An equilateral triangle of side s: its centroid stands s / (2 sqrt 3) inside every
    edge whatever the height of the points; a point beyond an edge is outside it (negative)."""
    s = 0.02
    tri = np.array([[0.0, 0.0, -0.02], [s, 0.0, -0.021], [s / 2, s * np.sqrt(3) / 2, -0.019]])
    centroid = tri.mean(axis=0) + [0.0, 0.0, 0.03]
    np.testing.assert_allclose(support_margins(tri, centroid), s / (2 * np.sqrt(3)), rtol=1e-12)
    out = support_margins(tri, [s / 2, -0.003, 0.0])  # 3 mm beyond the edge opposite point 2
    assert out[2] == pytest.approx(-0.003) and out[0] > 0 and out[1] > 0
    np.testing.assert_allclose(
        support_margins(tri[[2, 0, 1]], centroid), support_margins(tri, centroid)
    )


def test_the_support_constraint_measures_whether_f_m_r_can_carry_the_demo_sphere():
    """The demo's grasp: its sphere does not stand over F, M and
    R's contacts (they cannot carry it while the thumb explores); with ``support`` the search
    counts that as a violation and names another search; the parameters are checked."""
    hand, radius, fingers, params = _demo_search()
    grasp = synthesize_sphere_grasp(hand, radius, fingers, params=params)
    rows = [fingers.index(f) for f in ("ff", "mf", "rf")]
    inside = support_margins(grasp.p_world_contact[rows], grasp.center_world)
    assert inside.min() < 0
    carried = dataclasses.replace(params, support=("ff", "mf", "rf"), support_margin=0.004)
    assert grasp_search_key(hand, radius, fingers, carried) != grasp.key
    problem = _GraspProblem(hand, radius, fingers, None, carried)
    x = problem.pack(grasp.q, grasp.center_world)
    assert problem.violation(x) == pytest.approx(0.004 - inside.min(), abs=1e-9)
    with pytest.raises(InputError, match="support"):
        GraspSynthesisParams(support=("ff", "mf"))
    with pytest.raises(InputError, match="support_margin"):
        GraspSynthesisParams(support_margin=-0.001)
    with pytest.raises(InputError, match="support"):
        _GraspProblem(
            hand, radius, fingers, None, dataclasses.replace(carried, support=("ff", "mf", "lf"))
        )


def test_the_gait_grasp_lets_f_m_r_carry_the_sphere_while_the_thumb_explores():
    """The support grasp (issue 22's fourth round, an option; shipped) keeps the sphere's centre
    4 mm inside F, M and R's contact triangle seen along gravity, and those three alone carry
    its weight within the friction the gait assumes; the demo's search (without it) leaves the
    centre outside and F, M, R cannot."""
    from handctl.planning.prediction import FrictionNeed

    setups = grasp_table.setups()
    hand, radius, fingers, params = grasp_table.search_of(setups["shadow/demo/support"])
    assert params.support == ("ff", "mf", "rf") and params.support_margin == 0.004
    grasp = synthesize_sphere_grasp(hand, radius, fingers, params=params)
    assert grasp.source == "shipped"
    rows = [fingers.index(f) for f in params.support]
    p, n = grasp.p_world_contact[rows], grasp.n_world_contact[rows]
    assert support_margins(p, grasp.center_world).min() >= 0.004 - 1e-6
    weight = np.array([0.0, 0.0, -0.5])  # the gait's assumed load, along the world's gravity
    need = FrictionNeed()
    assert need(p, n, grasp.center_world, weight) < 0.5
    hand0, radius0, fingers0, params0 = _demo_search()
    old = synthesize_sphere_grasp(hand0, radius0, fingers0, params=params0)
    assert old.source == "shipped"
    q, c = old.p_world_contact[rows], old.center_world
    assert support_margins(q, c).min() < 0
    assert need(q, old.n_world_contact[rows], c, weight) > 0.5


def test_the_demo_option_grasp_support_names_the_shipped_support_search():
    """``handctl demo --grasp-support 4`` starts from the shipped support grasp (the same
    search as ``gait_trial_support``); without it, the demo's search."""
    import argparse

    from handctl.benchmarks import exp_demo, harness

    ap = argparse.ArgumentParser()
    exp_demo.add_arguments(ap)
    keys = {}
    for name, argv in (("support", ["--grasp-support", "4"]), ("demo", [])):
        setup, _ = exp_demo.setup_of(ap.parse_args(argv))
        hand = harness.setup_hand(setup)
        keys[name] = grasp_search_key(hand, *harness.grasp_search(hand, setup))
    setups = grasp_table.setups()
    for name, setup_name in (("support", "shadow/demo/support"), ("demo", "shadow/demo")):
        assert keys[name] == grasp_search_key(*grasp_table.search_of(setups[setup_name]))
        assert keys[name] in _shipped()
    assert keys["support"] != keys["demo"]
