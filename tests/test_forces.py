"""Force planners: equilibrium, cones, known answers, solver agreement, infeasibility, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import qpsolvers

from handctl import forces as F
from handctl.errors import ForcePlanError, InputError

RADIUS = 0.025  # [m]
SOLVERS = sorted(
    set(qpsolvers.available_solvers) & {"osqp", "daqp", "quadprog", "proxqp", "clarabel"}
)
HAVE_PROXQP = "proxqp" in qpsolvers.available_solvers
DIRECT = ["daqp-direct"] if "daqp" in qpsolvers.available_solvers else []
DIRECT += ["proxqp-direct"] if HAVE_PROXQP else []
OBJECTIVES = ["min-norm", "max-margin"]


def on_sphere(azimuth_deg, elevation_deg, radius=RADIUS, center=(0.0, 0.0, 0.0)):
    az = np.radians(np.asarray(azimuth_deg, dtype=float))
    el = np.radians(np.asarray(elevation_deg, dtype=float))
    u = np.stack((np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1)
    return np.asarray(center) + radius * u, -u


def random_grasp(rng, nc=4):
    """nc contacts spread around a 5 cm sphere (azimuths about evenly spaced, +-35 deg band;
    4 contacts alternate above and below the equator, so they are far from coplanar)."""
    az = 360.0 * np.arange(nc) / nc + rng.uniform(-20, 20, nc)
    if nc == 4:
        el = np.array([1.0, -1.0, 1.0, -1.0]) * rng.uniform(15, 35, nc)
    else:
        el = rng.uniform(-35, 35, nc)
    return on_sphere(az, el, center=rng.uniform(-0.05, 0.05, 3))


def small_load(rng, size=0.3):
    return rng.uniform(-size, size, 3)


def assert_in_cones(plan, n, params, tol=1e-6):
    margins = F.pyramid_margins(
        plan.forces[plan.passive], n[plan.passive], params.mu, params.n_faces
    )
    assert margins.min() >= -tol
    fn = np.einsum("ij,ij->i", plan.forces, n)[plan.passive]
    assert fn.min() >= params.f_n_min - tol and fn.max() <= params.f_n_max + tol
    np.testing.assert_allclose(plan.magnitudes[plan.passive], fn, atol=1e-12)


# --- centroid planner -----------------------------------------------------------------------


@pytest.mark.parametrize("solver", ["osqp-persistent", "closed-form"])
def test_centroid_balances_load_on_random_grasps(solver):
    rng = np.random.default_rng(0)
    planner = F.CentroidForcePlanner(solver=solver)
    par = planner.params
    for _ in range(30):
        p, _ = random_grasp(rng, 4)
        f_ext = small_load(rng)
        plan = planner.plan(p, f_ext)
        assert plan.status == "optimal", plan.status
        assert plan.equilibrium_residual <= 1e-6
        np.testing.assert_allclose(plan.forces.sum(axis=0), -f_ext, atol=1e-6)
        assert plan.magnitudes.min() >= par.f_min - 1e-9
        assert plan.magnitudes.max() <= par.f_max + 1e-9
        # directions meet in the centroid
        c = p.mean(axis=0)
        np.testing.assert_allclose(
            plan.directions, (c - p) / np.linalg.norm(c - p, axis=1)[:, None], atol=1e-14
        )


def test_centroid_known_answer_two_antipodal_contacts_no_load():
    p, _ = on_sphere([0.0, 180.0], [10.0, -10.0])
    plan = F.CentroidForcePlanner().plan(p, np.zeros(3))
    assert plan.status == "optimal"
    np.testing.assert_allclose(plan.magnitudes, [1.0, 1.0], atol=1e-9)


def test_centroid_two_contacts_carry_a_load_along_their_line():
    p, _ = on_sphere([0.0, 180.0], [0.0, 0.0])
    plan = F.CentroidForcePlanner().plan(p, np.array([0.4, 0.0, 0.0]))
    # d_0 = -x, d_1 = +x: f_1 - f_0 = -0.4 and both as close to 1 N as possible
    np.testing.assert_allclose(plan.magnitudes, [1.2, 0.8], atol=1e-9)
    assert plan.status == "optimal"


@pytest.mark.parametrize("solver", ["osqp-persistent", "closed-form", *SOLVERS])
def test_centroid_known_answer_three_contacts_at_120_degrees(solver):
    p, _ = on_sphere([0.0, 120.0, 240.0], [0.0, 0.0, 0.0], center=(0.1, -0.2, 0.3))
    plan = F.CentroidForcePlanner(solver=solver).plan(p, np.zeros(3))
    assert plan.status == "optimal"
    np.testing.assert_allclose(plan.magnitudes, [1.0, 1.0, 1.0], atol=1e-6)
    # a scalene triangle: unequal magnitudes, still in equilibrium
    q, _ = on_sphere([0.0, 100.0, 230.0], [0.0, 0.0, 0.0])
    plan = F.CentroidForcePlanner(solver=solver).plan(q, np.zeros(3))
    assert plan.equilibrium_residual <= 1e-6
    assert np.ptp(plan.magnitudes) > 0.05


def test_centroid_three_contacts_leave_the_out_of_plane_load_as_residual():
    p, _ = on_sphere([0.0, 120.0, 240.0], [0.0, 0.0, 0.0])
    f_ext = np.array([0.2, -0.1, -0.5])  # z is normal to the contact plane
    for solver in ["osqp-persistent", "closed-form", *SOLVERS]:
        plan = F.CentroidForcePlanner(solver=solver).plan(p, f_ext)
        assert plan.status == "residual"
        assert plan.equilibrium_residual == pytest.approx(0.5, abs=1e-6)
        np.testing.assert_allclose(plan.forces.sum(axis=0)[:2], -f_ext[:2], atol=1e-6)


def test_centroid_infeasible_bounds_relax_without_raising():
    rng = np.random.default_rng(1)
    p, _ = random_grasp(rng, 4)
    f_ext = np.array([6.0, -3.0, -12.0])  # far beyond f_max = 5 N per contact
    solvers = ["osqp-persistent", *SOLVERS, *DIRECT]
    plans = {s: F.CentroidForcePlanner(solver=s).plan(p, f_ext) for s in solvers}
    for plan in plans.values():
        assert plan.status == "infeasible-relaxed"
        assert plan.magnitudes.min() >= 0.1 - 1e-6 and plan.magnitudes.max() <= 5.0 + 1e-6
        assert plan.equilibrium_residual > 0.1
    # the least-violating residual is the same whichever solver found it
    ref = plans["osqp-persistent"].equilibrium_residual
    for plan in plans.values():
        assert plan.equilibrium_residual == pytest.approx(ref, abs=1e-5)


@pytest.mark.parametrize("solver", SOLVERS + DIRECT)
def test_centroid_persistent_and_qpsolvers_agree(solver):
    rng = np.random.default_rng(2)
    persistent = F.CentroidForcePlanner()
    other = F.CentroidForcePlanner(solver=solver)
    for nc in (3, 4, 5, 3, 4):
        for _ in range(4):
            p, _ = random_grasp(rng, nc)
            f_ext = small_load(rng, 1.5)  # some plans have active bounds
            a, b = persistent.plan(p, f_ext), other.plan(p, f_ext)
            assert a.status == b.status
            np.testing.assert_allclose(a.magnitudes, b.magnitudes, atol=1e-5)


def test_centroid_closed_form_solves_bounded_plans_exactly_and_leaves_infeasible_to_osqp():
    rng = np.random.default_rng(3)
    cf, qp = F.CentroidForcePlanner(solver="closed-form"), F.CentroidForcePlanner()
    par = cf.params
    kinds = set()
    for _ in range(60):
        p, _ = random_grasp(rng, 4)
        f_ext = small_load(rng, 2.5)
        a, b = cf.plan(p, f_ext), qp.plan(p, f_ext)
        assert a.status == b.status
        np.testing.assert_allclose(a.magnitudes, b.magnitudes, atol=1e-6)
        bounded = bool(np.any((a.magnitudes == par.f_min) | (a.magnitudes == par.f_max)))
        if a.status == "infeasible-relaxed":
            kinds.add("relaxed")
            assert a.solver == "osqp-persistent"  # the active set gives up; OSQP relaxes
            continue
        assert a.solver == "closed-form" and a.status == "optimal"
        assert a.equilibrium_residual <= 1e-12
        assert (a.iterations > 0) == bounded  # active-set rounds only when a bound holds
        kinds.add("bounded" if bounded else "free")
    assert kinds == {"free", "bounded", "relaxed"}


def test_centroid_closed_form_is_the_kkt_solution():
    """Where no bound is active the plan is the QP's KKT solution, written here in numpy:
    directions ``d_i`` toward the centroid, ``f = f_nom 1 + D^+ (P b - D f_nom 1)`` with ``P``
    the projection of ``b = -f_ext`` onto span{d_i} (the least change of the nominal grip that
    balances what the directions can balance)."""
    rng = np.random.default_rng(31)
    planner = F.CentroidForcePlanner(solver="closed-form")
    par = planner.params
    compared = 0
    for nc in (2, 3, 4, 5):
        for _ in range(30):
            p, _ = random_grasp(rng, nc)
            f_ext = small_load(rng, 0.2)
            plan = planner.plan(p, f_ext)
            d = p.mean(axis=0) - p
            d /= np.linalg.norm(d, axis=1)[:, None]
            D = d.T
            U, s, _ = np.linalg.svd(D, full_matrices=False)
            span = U[:, s > 1e-9 * s.max()]
            nominal = np.full(nc, par.f_nominal)
            f = nominal + np.linalg.pinv(D, rcond=1e-9) @ (span @ span.T @ -f_ext - D @ nominal)
            if f.min() < par.f_min or f.max() > par.f_max:
                continue  # a bound is active: the active set's (test below)
            assert plan.iterations == 0 and plan.solver == "closed-form"
            np.testing.assert_allclose(plan.directions, d, rtol=0, atol=1e-9)
            np.testing.assert_allclose(plan.magnitudes, f, rtol=0, atol=1e-9)
            compared += 1
    assert compared > 60


def test_centroid_closed_form_on_coplanar_contacts_takes_the_numpy_rank_and_the_active_set():
    """Contacts in one plane (the directions' rank 2, which the compiled fast test leaves to
    numpy's): the same compiled active set on that geometry, equal to OSQP's plan."""
    rng = np.random.default_rng(33)
    cf, qp = F.CentroidForcePlanner(solver="closed-form"), F.CentroidForcePlanner()
    for nc in (4, 5):
        for _ in range(10):
            az = np.deg2rad(360.0 * np.arange(nc) / nc + rng.uniform(-20, 20, nc))
            p = 0.025 * np.c_[np.cos(az), np.sin(az), np.zeros(nc)]
            p[:, 2] += rng.normal(scale=1e-12, size=nc)  # coplanar to round-off
            f_ext = small_load(rng, 1.0)
            a, b = cf.plan(p, f_ext), qp.plan(p, f_ext)
            assert a.solver == "closed-form" and a.status == b.status
            np.testing.assert_allclose(a.magnitudes, b.magnitudes, atol=1e-6)
            assert a.magnitudes.min() >= cf.params.f_min - 1e-12


def test_centroid_active_set_satisfies_kkt_and_matches_the_reference_solvers():
    """Bounded plans of the active set: feasible, and the box multipliers have the right sign
    (the KKT conditions of the convex QP, hence its optimum), equal to quadprog's."""
    rng = np.random.default_rng(32)
    planner = F.CentroidForcePlanner(solver="closed-form")
    par = planner.params
    checked = 0
    for _ in range(80):
        nc = int(rng.integers(3, 6))
        p, _ = random_grasp(rng, nc)
        f_ext = small_load(rng, 1.5)
        plan = planner.plan(p, f_ext)
        if plan.solver != "closed-form" or plan.iterations == 0:
            continue
        problem = F.build_centroid_qp(p, f_ext)
        f = plan.magnitudes
        assert np.all(f >= par.f_min - 1e-15) and np.all(f <= par.f_max + 1e-15)
        A = problem.A  # (r, m): f - f_nom = A^T y + mu_lo - mu_hi
        y, *_ = np.linalg.lstsq(A.T, f - par.f_nominal, rcond=None)
        mu = f - par.f_nominal - A.T @ y
        free = (f > par.f_min + 1e-12) & (f < par.f_max - 1e-12)
        if free.sum() >= A.shape[0]:  # y is determined by the free contacts
            y, *_ = np.linalg.lstsq(A[:, free].T, (f - par.f_nominal)[free], rcond=None)
            mu = f - par.f_nominal - A.T @ y
            assert np.all(np.abs(mu[free]) <= 1e-9)
            assert np.all(mu[f <= par.f_min + 1e-12] >= -1e-9)
            assert np.all(mu[f >= par.f_max - 1e-12] <= 1e-9)
        if "quadprog" in qpsolvers.available_solvers:
            sol = F.solve(problem, "quadprog")
            np.testing.assert_allclose(sol.x, f, atol=1e-9)
        checked += 1
    assert checked >= 10


def test_centroid_passive_mask_leaves_the_exploring_finger_out():
    rng = np.random.default_rng(4)
    p, _ = random_grasp(rng, 4)
    f_ext = small_load(rng)
    mask = np.array([True, True, False, True])
    planner = F.CentroidForcePlanner()
    full = planner.plan(p, f_ext, passive=mask)
    sub = F.CentroidForcePlanner().plan(p[mask], f_ext)
    assert full.magnitudes[2] == 0.0 and np.all(full.forces[2] == 0.0)
    np.testing.assert_allclose(full.magnitudes[mask], sub.magnitudes, atol=1e-9)
    np.testing.assert_array_equal(full.passive, mask)
    # switching between 3 and 4 passive contacts reuses the right workspace
    for _ in range(3):
        np.testing.assert_allclose(
            planner.plan(p, f_ext).magnitudes,
            F.CentroidForcePlanner().plan(p, f_ext).magnitudes,
            atol=1e-9,
        )
        np.testing.assert_allclose(
            planner.plan(p, f_ext, passive=mask).magnitudes, full.magnitudes, atol=1e-9
        )


def test_centroid_too_few_or_degenerate_contacts_give_a_status():
    planner = F.CentroidForcePlanner()
    f_ext = np.array([0.0, 0.0, -0.5])
    one = planner.plan(np.zeros((1, 3)), f_ext)
    assert one.status == "too-few-contacts" and one.equilibrium_residual == pytest.approx(0.5)
    masked = planner.plan(np.eye(3) * 0.01, f_ext, passive=np.array([False, True, False]))
    assert masked.status == "too-few-contacts" and np.all(masked.magnitudes == 0.0)
    same = planner.plan(np.zeros((2, 3)), f_ext)  # both on the centroid: no direction
    assert same.status == "degenerate"
    with pytest.raises(ForcePlanError, match="2 passive contacts"):
        F.build_centroid_qp(np.zeros((1, 3)), f_ext)


def test_centroid_public_osqp_api_path_agrees_with_the_fast_bindings():
    rng = np.random.default_rng(5)
    fast = F.CentroidForcePlanner()
    slow = F.CentroidForcePlanner(osqp_settings=F.OSQPSettings(fast_bindings=False))
    for _ in range(5):
        p, _ = random_grasp(rng, 4)
        f_ext = small_load(rng)
        np.testing.assert_allclose(
            fast.plan(p, f_ext).magnitudes, slow.plan(p, f_ext).magnitudes, atol=1e-9
        )


def test_build_centroid_qp_is_the_planned_problem():
    rng = np.random.default_rng(6)
    p, _ = random_grasp(rng, 4)
    f_ext = small_load(rng)
    problem = F.build_centroid_qp(p, f_ext)
    assert problem.P.shape == (4, 4) and problem.A.shape == (3, 4) and problem.lb.shape == (4,)
    for solver in SOLVERS:
        sol = F.solve(problem, solver)
        assert sol.found
        np.testing.assert_allclose(problem.forces(sol.x).sum(axis=0), -f_ext, atol=1e-6)
        np.testing.assert_allclose(
            sol.x, F.CentroidForcePlanner().plan(p, f_ext).magnitudes, atol=1e-5
        )
    relax = F.build_centroid_relaxation_qp(p, f_ext)
    assert relax.A is None and relax.P.shape == (4, 4)


# --- friction-cone planner ------------------------------------------------------------------


@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("nc", [3, 4])
def test_cone_planner_balances_the_wrench_inside_the_cones(objective, nc):
    rng = np.random.default_rng(10 + nc)
    params = F.FrictionConeParams(objective=objective)
    planner = F.FrictionConePlanner(params)
    for _ in range(15):
        p, n = random_grasp(rng, nc)
        w_ext = np.concatenate((small_load(rng), rng.uniform(-2e-3, 2e-3, 3)))
        plan = planner.plan(p, n, w_ext)
        assert plan.status == "optimal", plan.status
        assert plan.equilibrium_residual <= 1e-6 and plan.torque_residual <= 1e-6
        c = p.mean(axis=0)
        wrench = np.concatenate((plan.forces.sum(0), np.cross(p - c, plan.forces).sum(0)))
        np.testing.assert_allclose(wrench, -w_ext, atol=1e-6)
        assert_in_cones(plan, n, params)
        assert plan.cone_margin == pytest.approx(
            F.pyramid_margins(plan.forces, n, params.mu, params.n_faces).min(), abs=1e-9
        )


def test_cone_planner_known_answer_squeeze_without_load():
    p, n = on_sphere([0.0, 120.0, 240.0], [0.0, 0.0, 0.0])
    plan = F.FrictionConePlanner().plan(p, n, np.zeros(6))
    # min-norm with no load: every contact at the minimum normal force, along its normal
    np.testing.assert_allclose(plan.forces, 0.1 * n, atol=1e-7)
    assert plan.cone_margin == pytest.approx(0.5 * np.cos(np.pi / 8), abs=1e-6)


def test_max_margin_has_at_least_the_margin_of_min_norm():
    rng = np.random.default_rng(20)
    mn = F.FrictionConePlanner()
    mm = F.FrictionConePlanner(F.FrictionConeParams(objective="max-margin"))
    assert F.FrictionConeParams().objective == "min-norm"  # the documented default
    for _ in range(5):
        p, n = random_grasp(rng, 4)
        w = np.concatenate((small_load(rng), np.zeros(3)))
        assert mm.plan(p, n, w).cone_margin >= mn.plan(p, n, w).cone_margin - 1e-6


@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("solver", SOLVERS + DIRECT)
def test_cone_persistent_and_qpsolvers_agree(solver, objective, request):
    if solver == "proxqp" and objective == "max-margin":
        # proxsuite 0.8's one-shot dense solve (qpsolvers' path) declares these QPs primal
        # infeasible after a few iterations, also at its defaults; "proxqp-direct" (init once,
        # update) solves them
        request.applymarker(pytest.mark.xfail(strict=True, reason="ProxQP one-shot solve"))
    rng = np.random.default_rng(30)
    params = F.FrictionConeParams(objective=objective)
    persistent = F.FrictionConePlanner(params)
    other = F.FrictionConePlanner(params, solver=solver)
    for nc in (4, 3, 4):
        for _ in range(3):
            p, n = random_grasp(rng, nc)
            w = np.concatenate((small_load(rng), np.zeros(3)))
            a, b = persistent.plan(p, n, w), other.plan(p, n, w)
            assert a.status == b.status == "optimal"
            np.testing.assert_allclose(a.forces, b.forces, atol=1e-5)


def test_cone_planner_infeasible_load_relaxes_inside_the_cones():
    rng = np.random.default_rng(40)
    p, n = random_grasp(rng, 4)
    params = F.FrictionConeParams()
    w = np.array([0.0, 0.0, -40.0, 0.0, 0.0, 0.0])  # > mu * 4 * f_n_max
    plans = [
        F.FrictionConePlanner(params, solver=s).plan(p, n, w)
        for s in ["osqp-persistent", *SOLVERS, *DIRECT]
    ]
    for plan in plans:
        assert plan.status == "infeasible-relaxed"
        assert_in_cones(plan, n, params)
        assert plan.equilibrium_residual > 1.0
        assert plan.equilibrium_residual == pytest.approx(plans[0].equilibrium_residual, abs=1e-4)


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_cone_planner_fingers_on_one_side_cannot_hold_the_weight(objective):
    # three fingers on one side (the thumb exploring): no squeeze, so the weight cannot be
    # carried inside the cones; the plan says so and keeps every force inside its cone
    p, n = on_sphere([-35.0, 0.0, 35.0], [0.0, 0.0, 0.0])
    params = F.FrictionConeParams(objective=objective)
    w = np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    plan = F.FrictionConePlanner(params).plan(p, n, w)
    assert plan.status == "infeasible-relaxed"
    assert_in_cones(plan, n, params)
    assert plan.cone_margin >= -1e-6


def test_cone_planner_passive_mask_and_too_few():
    rng = np.random.default_rng(50)
    p, n = random_grasp(rng, 4)
    w = np.array([0.0, 0.0, -0.3, 0.0, 0.0, 0.0])
    mask = np.array([True, False, True, True])
    planner = F.FrictionConePlanner()
    plan = planner.plan(p, n, w, passive=mask)
    sub = F.FrictionConePlanner().plan(p[mask], n[mask], w)
    np.testing.assert_allclose(plan.forces[mask], sub.forces, atol=1e-9)
    assert np.all(plan.forces[1] == 0.0) and np.isnan(plan.contact_margins[1])
    assert plan.cone_margin == pytest.approx(sub.cone_margin, abs=1e-9)
    few = planner.plan(p, n, w, passive=np.array([False, False, True, False]))
    assert few.status == "too-few-contacts" and np.all(few.forces == 0.0)


def test_build_friction_cone_qp_shapes():
    rng = np.random.default_rng(60)
    p, n = random_grasp(rng, 4)
    pr = F.build_friction_cone_qp(p, n, np.zeros(6))
    k = 8
    assert pr.P.shape == (12, 12) and pr.A.shape == (6, 12) and pr.G.shape == (2 * 4 + k * 4, 12)
    mm = F.build_friction_cone_qp(
        p, n, np.zeros(6), params=F.FrictionConeParams(objective="max-margin")
    )
    assert mm.P.shape == (13, 13) and mm.q[-1] == -1.0 and mm.G.shape == (2 * 4 + k * 4 + 1, 13)
    assert F.build_friction_cone_relaxation_qp(p, n, np.zeros(6)).A is None


# --- results, parameters, errors ------------------------------------------------------------


def test_force_plan_is_frozen():
    plan = F.CentroidForcePlanner().plan(on_sphere([0, 180], [0, 0])[0], np.zeros(3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.status = "optimal"
    assert plan.ok and plan.cone_margin is None and plan.iterations >= 0


@pytest.mark.parametrize(
    ("make", "names"),
    [
        (lambda: F.CentroidParams(f_min=2.0, f_max=1.0), ["f_min", "f_max"]),
        (lambda: F.CentroidParams(f_max=-1.0), ["f_max"]),
        (lambda: F.CentroidParams(f_nominal=float("nan")), ["f_nominal"]),
        (lambda: F.FrictionConeParams(mu=0.0), ["mu", "> 0"]),
        (lambda: F.FrictionConeParams(mu=-1.0), ["mu"]),
        (lambda: F.FrictionConeParams(n_faces=2), ["n_faces", ">= 3"]),
        (lambda: F.FrictionConeParams(f_n_min=3.0, f_n_max=2.0), ["f_n_min", "f_n_max"]),
        (lambda: F.FrictionConeParams(objective="max-grip"), ["objective", "min-norm"]),
        (lambda: F.CentroidForcePlanner(solver="gurobi"), ["solver", "osqp-persistent"]),
        (lambda: F.FrictionConePlanner(solver="closed-form"), ["solver"]),
    ],
)
def test_bad_parameters_raise_force_plan_error(make, names):
    with pytest.raises(ForcePlanError) as info:
        make()
    assert isinstance(info.value, InputError)
    for name in names:
        assert name in str(info.value)


P4, N4 = on_sphere([0, 90, 180, 270], [10, -10, 10, -10])


@pytest.mark.parametrize(
    ("call", "names"),
    [
        (
            lambda: F.CentroidForcePlanner().plan(P4[:, :2], np.zeros(3)),
            ["p_world_contact", "(nc, 3)"],
        ),
        (
            lambda: F.CentroidForcePlanner().plan(np.full((3, 3), np.nan), np.zeros(3)),
            ["p_world_contact", "NaN"],
        ),
        (lambda: F.CentroidForcePlanner().plan(P4, np.zeros(2)), ["f_ext", "(3,)"]),
        (lambda: F.CentroidForcePlanner().plan(P4, [0.0, np.inf, 0.0]), ["f_ext"]),
        (
            lambda: F.CentroidForcePlanner().plan(P4, np.zeros(3), passive=[1, 0, 1, 1]),
            ["passive", "(4,)"],
        ),
        (
            lambda: F.FrictionConePlanner().plan(P4, N4[:3], np.zeros(6)),
            ["n_world_contact", "(4, 3)"],
        ),
        (
            lambda: F.FrictionConePlanner().plan(P4, 2 * N4, np.zeros(6)),
            ["n_world_contact", "unit"],
        ),
        (lambda: F.FrictionConePlanner().plan(P4, N4, np.zeros(3)), ["w_ext", "(6,)"]),
        (
            lambda: F.FrictionConePlanner().plan(P4, N4, np.zeros(6), p_world_ref=np.zeros(4)),
            ["p_world_ref", "(3,)"],
        ),
        (lambda: F.solve(F.build_centroid_qp(P4, np.zeros(3)), "nosuchsolver"), ["nosuchsolver"]),
    ],
)
def test_bad_input_raises_force_plan_error_naming_the_argument(call, names):
    with pytest.raises(ForcePlanError) as info:
        call()
    for name in names:
        assert name in str(info.value)


def test_pyramid_margins_and_cone_angles():
    n = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    f = np.array([[0.3, 0.0, 1.0], [-1.0, 0.0, 0.0]])  # tilted 0.3; pulling
    m = F.pyramid_margins(f, n, 0.5, None)
    assert m[0] == pytest.approx(0.2) and m[1] == -np.inf
    assert F.pyramid_margins(f, n, 0.5, 8)[0] <= m[0]  # inscribed pyramid is conservative
    np.testing.assert_allclose(F.cone_angles(f, n), [np.arctan(0.3), np.pi])


# --- compiled kernels and the real-time OSQP path ---------------------------------------------


def test_cone_kernel_geometry_is_the_contact_frames_and_the_grasp_matrix():
    """The kernel's frames are :func:`handctl.model.grasp.contact_frames` (rows t1, t2, n: a
    right-handed orthonormal basis with the normal last), its columns ``[B_i[c]; (p_i - p_ref)
    x B_i[c]]`` (the grasp matrix in contact-frame variables), to 1e-12 (unit vectors)."""
    from handctl.forces import kernels
    from handctl.model.grasp import contact_frames

    rng = np.random.default_rng(41)
    for nc in (2, 3, 4, 5):
        p, n = random_grasp(rng, nc)
        n[0] = [0.0, 0.0, -1.0]  # the tangent basis' branch at z = -1 ...
        n[1] = [0.6, 0.0, 0.8]  # ... and a positive z
        for ref, use_ref in ((np.zeros(3), False), (rng.uniform(-0.05, 0.05, 3), True)):
            B, V = np.empty((nc, 3, 3)), np.empty((nc, 3, 6))
            z = np.zeros(6)
            kernels.cone_geometry(p, n, ref, use_ref, z, z, np.zeros(0, np.int64), z, z, B, V)
            np.testing.assert_allclose(B, contact_frames(n), rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                B @ B.transpose(0, 2, 1), np.broadcast_to(np.eye(3), B.shape), atol=1e-12
            )
            np.testing.assert_allclose(np.linalg.det(B), 1.0, atol=1e-12)
            np.testing.assert_array_equal(B[:, 2], n)
            r = (ref if use_ref else p.mean(axis=0)) - np.zeros(3)
            torque = np.cross((p - r)[:, None, :], B)
            np.testing.assert_allclose(V, np.concatenate((B, torque), axis=2), rtol=0, atol=1e-12)


def test_plans_built_without_the_dataclass_init_equal_the_dataclass():
    from handctl.forces.plan import _new_plan

    values = (np.ones(3), "optimal", 1e-9, 0.0, 1e-5, 4, "osqp-persistent",
              np.ones(3, bool), "centroid", None, np.eye(3), None)  # fmt: skip
    fast, slow = _new_plan(*values), F.ForcePlan(*values)
    assert fast == slow and repr(fast) == repr(slow)
    assert fast.__dict__.keys() == slow.__dict__.keys()
    np.testing.assert_array_equal(fast.forces, slow.forces)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.status = "residual"


def _slow_drift(rng, nc, steps):
    """A grasp moving slowly, cycle by cycle (contacts +-0.01 mm, normals +-0.03 deg, load
    +-0.2 %), like consecutive control cycles of filtered contact estimates."""
    p, n = random_grasp(rng, nc)
    f = np.array([0.0, 0.0, -0.5])
    for _ in range(steps):
        p = p + rng.normal(scale=1e-5, size=p.shape)
        n = n + rng.normal(scale=5e-4, size=n.shape)
        n /= np.linalg.norm(n, axis=1)[:, None]
        f = f * (1.0 + rng.normal(scale=0.002))
        yield p, n, f


@pytest.mark.skipif(not DIRECT, reason="needs daqp")
@pytest.mark.parametrize("planner_kind", ["centroid", "friction-cone"])
def test_warm_started_osqp_needs_few_iterations_on_a_slowly_moving_grasp(planner_kind):
    """Consecutive problems that differ little: the kept workspace warm-starts and converges
    in a handful of ADMM iterations (10-15 here, 5 on the recorded closed loop; cold, the same
    problems take 25-90), exact to the dense active-set solver."""
    rng = np.random.default_rng(42)
    if planner_kind == "centroid":
        osqp_pl, exact = F.CentroidForcePlanner(), F.CentroidForcePlanner(solver="daqp-direct")
    else:
        osqp_pl = F.FrictionConePlanner(solver="osqp-persistent")
        exact = F.FrictionConePlanner(solver="daqp-direct")
    iters, cold = [], []
    for k, (p, n, f) in enumerate(_slow_drift(rng, 4, 120)):
        if planner_kind == "centroid":
            a, b = osqp_pl.plan(p, f), exact.plan(p, f)
            c = F.CentroidForcePlanner().plan(p, f) if k % 20 == 0 else None
        else:
            w = np.concatenate((f, np.zeros(3)))
            a, b = osqp_pl.plan(p, n, w), exact.plan(p, n, w)
            c = None
            if k % 20 == 0:
                c = F.FrictionConePlanner(solver="osqp-persistent").plan(p, n, w)
        assert a.status == b.status == "optimal"
        np.testing.assert_allclose(a.forces, b.forces, atol=1e-7)
        if k:
            iters.append(a.iterations)
        if c is not None:
            cold.append(c.iterations)
    assert np.median(iters) <= 15 and np.median(iters) <= 0.7 * np.median(cold)


def test_a_solve_past_max_iter_continues_to_the_fallback_budget():
    rng = np.random.default_rng(43)
    p, n = random_grasp(rng, 4)
    w = np.concatenate((small_load(rng), np.zeros(3)))
    tight = F.OSQPSettings(max_iter=5, max_iter_fallback=4000)
    reference = F.FrictionConePlanner().plan(p, n, w)
    planner = F.FrictionConePlanner(solver="osqp-persistent", osqp_settings=tight)
    plan = planner.plan(p, n, w)  # cold: far more than 5 iterations
    assert plan.status == "optimal" and plan.iterations > 5
    np.testing.assert_allclose(plan.forces, reference.forces, atol=1e-7)
    assert planner._ws._main[4][0].continuations == 1
    # a solve that still stops without a verdict is relaxed (never raises), forces in bounds,
    # and the status says the plan is not the proven optimum
    capped = F.OSQPSettings(max_iter=5, max_iter_fallback=5, polishing=False)
    centroid = F.CentroidForcePlanner(osqp_settings=capped).plan(p, w[:3] * 8.0)
    assert centroid.status in ("infeasible-relaxed", "inaccurate")
    assert np.all((centroid.magnitudes >= 0.1) & (centroid.magnitudes <= 5.0))


def test_a_borderline_infeasible_plan_that_stalls_osqp_is_relaxed_like_daqp():
    """Random grasp 2506 of this stream: the bounds barely forbid equilibrium; ADMM reaches
    max_iter and the fallback budget without an infeasibility certificate, and the planner
    relaxes the plan as DAQP's exact path does, instead of returning a stalled iterate."""
    rng = np.random.default_rng(99)
    for _ in range(2507):
        nc = int(rng.integers(2, 6))
        p, _ = random_grasp(rng, nc)
        f_ext = rng.uniform(-3, 3, 3) * rng.uniform(0, 1)
    assert nc == 4
    plan = F.CentroidForcePlanner().plan(p, f_ext)
    exact = F.CentroidForcePlanner(solver="quadprog").plan(p, f_ext)
    assert exact.status == plan.status == "infeasible-relaxed"
    assert plan.iterations > 200  # it did stall past max_iter
    assert plan.equilibrium_residual == pytest.approx(exact.equilibrium_residual, abs=1e-6)
    np.testing.assert_allclose(plan.magnitudes, exact.magnitudes, atol=1e-6)


def test_refine_eps_is_a_tolerance_or_a_ladder_of_them():
    assert F.OSQPSettings().refine_eps == (1e-6, 1e-9)
    rng = np.random.default_rng(44)
    p, _ = random_grasp(rng, 4)
    f = small_load(rng)
    one = F.CentroidForcePlanner(osqp_settings=F.OSQPSettings(refine_eps=1e-9)).plan(p, f)
    np.testing.assert_allclose(one.magnitudes, F.CentroidForcePlanner().plan(p, f).magnitudes,
                               atol=1e-9)  # fmt: skip
    for bad in ((), (1e-6, -1.0), "1e-9"):
        with pytest.raises(F.ForcePlanParameterError, match="refine_eps"):
            F.OSQPSettings(refine_eps=bad)


def test_the_active_set_searches_the_bound_patterns_when_its_rounds_cycle():
    """Random grasp 659 of this stream (5 contacts, two bounds active): the round-by-round
    active set does not settle; the search over the 3^5 bound patterns finds the KKT point,
    equal to quadprog's."""
    rng = np.random.default_rng(99)
    for _ in range(660):
        nc = int(rng.integers(2, 6))
        p, _ = random_grasp(rng, nc)
        f_ext = rng.uniform(-3, 3, 3) * rng.uniform(0, 1)
    assert nc == 5
    plan = F.CentroidForcePlanner(solver="closed-form").plan(p, f_ext)
    assert plan.solver == "closed-form" and plan.status == "optimal"
    assert plan.iterations > 4 * nc + 3  # the rounds gave up, the pattern search did not
    exact = F.CentroidForcePlanner(solver="quadprog").plan(p, f_ext)
    np.testing.assert_allclose(plan.magnitudes, exact.magnitudes, atol=1e-9)


# --- the ProxQP backend (proxsuite's dense solver, warm-started) ----------------------------

needs_proxqp = pytest.mark.skipif(not HAVE_PROXQP, reason="needs proxsuite (handctl[bench])")


def _proxqp_tolerance(params=None) -> float:
    """ProxQP stops once its primal and dual residuals are within eps_abs; the distance of its
    iterate from the optimum is about that residual over the cost's curvature (1 for the
    min-norm and centroid costs, max-margin's regularisation eps = 0.01), times the
    conditioning of the active constraints (hand-like grasps: well below 1e2)."""
    from handctl.forces.proxqp_backend import EPS_ABS

    curvature = 1.0
    if params is not None and params.objective == "max-margin":
        curvature = params.margin_regularisation
    return 1e2 * EPS_ABS / curvature


@needs_proxqp
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_proxqp_direct_cone_forces_are_quadprogs_on_random_feasible_grasps(objective):
    rng = np.random.default_rng(50)
    params = F.FrictionConeParams(objective=objective)
    prox = F.FrictionConePlanner(params, solver="proxqp-direct")
    exact = F.FrictionConePlanner(params, solver="quadprog")
    tol = _proxqp_tolerance(params)
    for k in range(40):
        p, n = random_grasp(rng, (3, 4, 5)[k % 3])
        w = np.concatenate((small_load(rng), np.zeros(3)))
        a, b = prox.plan(p, n, w), exact.plan(p, n, w)
        assert a.status == b.status == "optimal"
        assert a.solver == "proxqp-direct"
        np.testing.assert_allclose(a.forces, b.forces, atol=tol)
        assert_in_cones(a, n, params, tol=tol)


@needs_proxqp
def test_proxqp_direct_centroid_magnitudes_are_quadprogs_on_random_grasps():
    rng = np.random.default_rng(51)
    prox = F.CentroidForcePlanner(solver="proxqp-direct")
    exact = F.CentroidForcePlanner(solver="quadprog")
    statuses = set()
    for k in range(60):
        p, _ = random_grasp(rng, (2, 3, 4, 5)[k % 4])
        f_ext = small_load(rng, 1.5)  # some plans have active bounds
        a, b = prox.plan(p, f_ext), exact.plan(p, f_ext)
        assert a.status == b.status
        statuses.add(a.status)
        if a.status != "infeasible-relaxed":
            assert a.solver == "proxqp-direct"
            np.testing.assert_allclose(a.magnitudes, b.magnitudes, atol=_proxqp_tolerance())
    assert {"optimal", "residual"} <= statuses


@needs_proxqp
def test_proxqp_direct_reports_an_infeasible_plan_through_the_relaxed_status():
    rng = np.random.default_rng(40)
    p, n = random_grasp(rng, 4)
    params = F.FrictionConeParams()
    w = np.array([0.0, 0.0, -40.0, 0.0, 0.0, 0.0])  # > mu * 4 * f_n_max
    plan = F.FrictionConePlanner(params, solver="proxqp-direct").plan(p, n, w)
    reference = F.FrictionConePlanner(params, solver="quadprog").plan(p, n, w)
    assert plan.status == "infeasible-relaxed"
    assert_in_cones(plan, n, params)
    assert plan.equilibrium_residual == pytest.approx(reference.equilibrium_residual, abs=1e-4)
    # the centroid planner: bounds too low for the load
    centroid = F.CentroidForcePlanner(
        F.CentroidParams(f_max=0.2, f_nominal=0.15), solver="proxqp-direct"
    )
    plan = centroid.plan(p, np.array([0.0, 0.0, -3.0]))
    assert plan.status == "infeasible-relaxed"
    assert np.all((plan.magnitudes >= 0.1 - 1e-9) & (plan.magnitudes <= 0.2 + 1e-9))


@needs_proxqp
def test_proxqp_direct_warm_starts_on_a_slowly_moving_grasp():
    """One dense QP per problem size, updated each call: consecutive close problems take a few
    ProxQP iterations (warm from the previous solution), fewer than a fresh planner's."""
    rng = np.random.default_rng(42)
    planner = F.FrictionConePlanner(solver="proxqp-direct")
    exact = F.FrictionConePlanner(solver="quadprog")
    warm, cold = [], []
    for k, (p, n, f) in enumerate(_slow_drift(rng, 4, 60)):
        w = np.concatenate((f, np.zeros(3)))
        a = planner.plan(p, n, w)
        np.testing.assert_allclose(a.forces, exact.plan(p, n, w).forces, atol=_proxqp_tolerance())
        if k:
            warm.append(a.iterations)
        if k % 10 == 0:
            cold.append(F.FrictionConePlanner(solver="proxqp-direct").plan(p, n, w).iterations)
    assert len(planner._proxqp) == 1  # one QP, built once
    assert np.median(warm) < np.median(cold)


def test_proxqp_direct_without_proxsuite_is_a_clean_error(monkeypatch):
    monkeypatch.setattr(
        qpsolvers, "available_solvers", [s for s in qpsolvers.available_solvers if s != "proxqp"]
    )
    for make in (F.CentroidForcePlanner, F.FrictionConePlanner):
        with pytest.raises(F.ForcePlanInputError, match="proxsuite"):
            make(solver="proxqp-direct")


# --- the cone planner's compiled active set (its default path) ------------------------------


def _kkt_reference(p, n, w, params):
    """The cone QP's optimum by quadprog (a dual active-set method, exact)."""
    return F.FrictionConePlanner(params, solver="quadprog").plan(p, n, w)


@pytest.mark.parametrize("nc", [3, 4, 5])
def test_cone_active_set_is_the_default_and_exact_on_a_slowly_moving_grasp(nc):
    """Consecutive close problems: the working set of the last plan is the next one's, one
    round verifies it (the KKT conditions), the forces are quadprog's to the KKT test's
    tolerance (1e-10 N on the rows, far inside OSQP's 1e-9)."""
    rng = np.random.default_rng(60 + nc)
    params = F.FrictionConeParams()
    planner = F.FrictionConePlanner(params)
    assert planner.solver == "active-set"
    rounds = []
    for k, (p, n, f) in enumerate(_slow_drift(rng, nc, 80)):
        w = np.concatenate((f, np.zeros(3)))
        a, b = planner.plan(p, n, w), _kkt_reference(p, n, w, params)
        assert a.status == b.status == "optimal"
        np.testing.assert_allclose(a.forces, b.forces, atol=1e-8)
        assert_in_cones(a, n, params, tol=1e-9)
        if k:
            rounds.append(a.iterations)
    assert np.median(rounds) == 1
    assert planner.active_set_fallbacks <= 2


def test_cone_active_set_agrees_with_quadprog_on_random_grasps_falling_back_to_osqp():
    """Unrelated random problems (a cold working set each time): where the rounds settle the
    answer passed the KKT test; where they do not (dependent rows, too many rounds) the
    persistent OSQP path answers. Either way the forces are the exact solver's."""
    rng = np.random.default_rng(61)
    params = F.FrictionConeParams()
    planner = F.FrictionConePlanner(params)
    statuses = []
    for k in range(60):
        p, n = random_grasp(rng, (2, 3, 4, 5)[k % 4])
        w = np.concatenate((small_load(rng), np.zeros(3)))
        a, b = planner.plan(p, n, w), _kkt_reference(p, n, w, params)
        assert a.status == b.status
        statuses.append(a.status)
        if a.status == "optimal":
            np.testing.assert_allclose(a.forces, b.forces, atol=1e-6)
    assert statuses.count("optimal") >= 40
    assert 0 < planner.active_set_fallbacks < 60  # both ways were taken


def test_cone_active_set_reports_an_infeasible_plan_through_the_relaxed_status():
    rng = np.random.default_rng(40)
    p, n = random_grasp(rng, 4)
    params = F.FrictionConeParams()
    planner = F.FrictionConePlanner(params)
    w = np.array([0.0, 0.0, -40.0, 0.0, 0.0, 0.0])  # > mu * 4 * f_n_max
    plan = planner.plan(p, n, w)
    assert plan.status == "infeasible-relaxed" and planner.active_set_fallbacks == 1
    assert_in_cones(plan, n, params)
    reference = _kkt_reference(p, n, w, params)
    assert plan.equilibrium_residual == pytest.approx(reference.equilibrium_residual, abs=1e-4)
    # and the next, feasible plan is the exact one again
    w = np.concatenate((small_load(rng), np.zeros(3)))
    np.testing.assert_allclose(
        planner.plan(p, n, w).forces, _kkt_reference(p, n, w, params).forces, atol=1e-8
    )


def test_cone_active_set_kernel_on_a_known_answer():
    """Three contacts 120 deg apart on the equator, no load: the smallest squeeze, f_n =
    f_n_min on each, no tangential force; the only active rows are the three normal lower
    bounds."""
    from handctl.forces import cone_active_set as CAS

    params = F.FrictionConeParams()
    planner = F.FrictionConePlanner(params)
    p, n = on_sphere([0.0, 120.0, 240.0], [0.0, 0.0, 0.0])
    plan = planner.plan(p, n, np.zeros(6))
    assert plan.status == "optimal" and plan.iterations >= 1
    np.testing.assert_allclose(plan.magnitudes, params.f_n_min, atol=1e-12)
    np.testing.assert_allclose(plan.forces, params.f_n_min * n, atol=1e-12)
    state = planner._active[3][5]
    assert (state[:3] == -1).all() and (state[3:] == 0).all()
    assert CAS.CODE_OPTIMAL == 0
