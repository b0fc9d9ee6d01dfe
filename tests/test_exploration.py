"""Algorithm 1 and the RLS estimator on a point sliding over a sphere (no hand, no simulator).

A contact point c on a sphere of radius R follows the commanded tangential velocity (then is
projected back onto the surface, as a finger kept in contact by force control would be); the
objective is a known smooth function of c, so its true tangent gradient is known.
"""

from __future__ import annotations

import numpy as np
import pytest

from handctl.errors import ParameterError
from handctl.planning.exploration import (
    P_TANGENT,
    Algorithm1,
    ExplorationParams,
    ExplorationState,
    Objective,
    SurfaceExplorer,
    contact_rotation,
)

R = 0.025  # sphere radius [m]
DT = 0.005  # control period [s]
A = np.array([0.3, -0.8, 0.5]) * 0.3  # phi = exp(A . c / L): ~30 % per cm, a known gradient


class KnownObjective(Objective):
    def __init__(self, length_scale):
        self.L = length_scale

    def value(self, state):
        c = state.p_world_contact[0]
        return float(np.exp(A @ c / self.L)), "known"

    def tangent_gradient(self, c):
        n = c / np.linalg.norm(c)
        g = A / self.L * np.exp(A @ c / self.L)
        return g - (g @ n) * n


def slide(explorer, c0, cycles, noise=0.0, rng=None):
    c = c0.copy()
    velocities, cs = [], []
    for _ in range(cycles):
        n = c / np.linalg.norm(c)
        p_meas = c + (rng.normal(scale=noise, size=3) if noise else 0.0)
        state = ExplorationState(
            cfg=None,
            p_world_contact=p_meas[None],
            n_world_contact=n[None],
            valid=np.array([True]),
            active=0,
            next_passive=np.array([], dtype=int),
        )
        v = explorer.step(state)
        velocities.append((v, n))
        c = c + v * DT
        c *= R / np.linalg.norm(c)
        cs.append(c.copy())
        if explorer.done:
            break
    return c, velocities, np.array(cs)


def start_point():
    c = np.array([1.0, 0.4, 0.2])
    return R * c / np.linalg.norm(c)


def alignment(estimator, seeds=range(10), cycles=400):
    """cos(angle) between the estimated and the true tangent gradient after ``cycles``."""
    params = ExplorationParams(max_cycles=3000, epsilon=0.0)
    obj = KnownObjective(params.length_scale)
    out = []
    for seed in seeds:
        explorer = SurfaceExplorer(obj, params, estimator, np.random.default_rng(seed))
        c, _, _ = slide(explorer, start_point(), cycles)
        Rc = contact_rotation(c / np.linalg.norm(c))
        g_est = Rc @ P_TANGENT @ Rc.T @ explorer.estimator.grad
        g_true = obj.tangent_gradient(c)
        out.append(g_est @ g_true / (np.linalg.norm(g_est) * np.linalg.norm(g_true)))
    return np.array(out)


def test_lsq_estimate_converges_to_true_gradient_direction():
    cos = alignment("lsq")
    assert np.all(cos > 0.9), f"cos to the true gradient {cos.round(2)}"


def test_algorithm1_estimate_points_uphill_but_is_biased():
    """Line 6 as printed: the estimate points uphill but does not settle on the true gradient."""
    cos = alignment("algorithm1")
    assert np.median(cos) > 0.2
    assert np.median(cos) < 0.9


@pytest.mark.parametrize("estimator", ["algorithm1", "lsq"])
def test_objective_climbs_from_random_starts(estimator):
    params = ExplorationParams(max_cycles=600)
    obj = KnownObjective(params.length_scale)
    for seed in range(10):
        explorer = SurfaceExplorer(obj, params, estimator, np.random.default_rng(100 + seed))
        c0 = start_point()
        c, _, _ = slide(explorer, c0, 600, noise=0.0005, rng=np.random.default_rng(seed))
        phi0 = np.exp(A @ c0 / params.length_scale)
        assert np.exp(A @ c / params.length_scale) > 1.1 * phi0


def test_commanded_velocity_is_tangent():
    params = ExplorationParams()
    explorer = SurfaceExplorer(KnownObjective(params.length_scale), params, "algorithm1")
    _, velocities, _ = slide(explorer, start_point(), 200)
    for v, n in velocities:
        assert abs(v @ n) <= 1e-12 * max(1.0, np.linalg.norm(v))


def test_terminates_at_max_cycles():
    params = ExplorationParams(max_cycles=37, epsilon=0.0)
    explorer = SurfaceExplorer(KnownObjective(params.length_scale), params, "algorithm1")
    slide(explorer, start_point(), 1000)
    assert explorer.done and explorer.reason == "max_cycles" and explorer.cycles == 37


def test_terminates_by_epsilon_at_a_maximum():
    """At the maximum of phi the tangent gradient vanishes: the estimate decays below epsilon."""

    class Peak(Objective):
        def value(self, state):
            c = state.p_world_contact[0]
            return float(np.exp(40.0 * (c / R) @ np.array([1.0, 0, 0]))), "peak"

    params = ExplorationParams(max_cycles=5000, epsilon=0.02)
    explorer = SurfaceExplorer(Peak(), params, "algorithm1", np.random.default_rng(3))
    c0 = R * np.array([1.0, 0.05, 0.0]) / np.linalg.norm([1.0, 0.05, 0.0])
    slide(explorer, c0, 5000)
    assert explorer.done and explorer.reason == "converged"


def test_algorithm1_line_by_line():
    """One update of lines 5-9 on hand-made numbers."""
    params = ExplorationParams(update_every=1, smoothing=0.9, grad_max=10.0)
    est = Algorithm1(params, np.random.default_rng(0))
    g0 = est.grad.copy()
    eye = np.eye(3)
    est.update(np.zeros(3), 1.0, eye)  # first sample: remembered only
    est.update(np.array([0.01, 0.02, 0.0]), 1.2, eye)  # moved 1 cm in x, 2 cm in y; phi +0.2
    expected_c = np.array([0.2 / 1.0, 0.2 / 2.0, 0.0])  # line 6 in [1/cm]
    np.testing.assert_allclose(est.grad, 0.9 * g0 + 0.1 * expected_c)


def test_gradient_norm_is_limited():
    params = ExplorationParams(update_every=1, smoothing=0.0, grad_max=0.5)
    est = Algorithm1(params, np.random.default_rng(0))
    est.update(np.zeros(3), 1.0, np.eye(3))
    est.update(np.array([1e-4, 0.0, 0.0]), 2.0, np.eye(3))
    assert np.linalg.norm(est.grad) == pytest.approx(0.5)


def test_bad_parameters_are_rejected():
    with pytest.raises(ParameterError, match="smoothing"):
        ExplorationParams(smoothing=1.5)
    with pytest.raises(ParameterError, match="estimator"):
        SurfaceExplorer(KnownObjective(0.01), estimator="magic")


def test_short_exploration_on_mujoco_climbs_the_manipulability():
    """The ring finger explores the real (simulated) sphere under the paper's noise."""
    from handctl.benchmarks.exp_fig6 import explore_run
    from handctl.planning.exploration import ManipulabilityObjective

    log, schedule, episode, explorer = explore_run(0, ManipulabilityObjective())
    assert episode.dropped_at is None
    phi = np.array([v for v, _ in explorer.history])
    assert explorer.cycles >= 300
    assert phi[-20:].mean() > 1.05 * phi[:20].mean()
    # a contact lost while sliding is counted, not hidden; the finger re-approached it
    lost = episode.controller.stats["lost_contacts"]
    active = schedule.active
    assert lost == 0 or log["valid"][-1][active]


def test_corrected_line6_returns_the_slope_along_the_motion():
    """For φ linear with gradient g and a displacement Δc, the corrected line 6 returns
    (g·u) u, u = Δc/|Δc|: the part of g the one measured change of φ can tell."""
    from handctl.planning.exploration import Algorithm1Corrected

    est = Algorithm1Corrected(ExplorationParams(), np.random.default_rng(0))
    g = np.array([0.3, -0.2, 0.0])
    dc = np.array([0.5, 1.5, 0.0])
    u = dc / np.linalg.norm(dc)
    assert np.allclose(est.slope(dc, g @ dc), (g @ u) * u)
    printed = Algorithm1(ExplorationParams(), np.random.default_rng(0)).slope(dc, g @ dc)
    assert np.allclose(printed[:2], (g @ dc) / dc[:2])  # as printed: one change / each component


def test_corrected_estimate_converges_to_true_gradient_direction():
    """With the dither the averaged slopes span the tangent plane: the estimate turns to the
    true gradient, which line 6 as printed does not (see above)."""
    cos = alignment("algorithm1-corrected")
    assert np.all(cos > 0.5) and np.median(cos) > 0.8, f"cos {cos.round(2)}"
    assert np.median(cos) > np.median(alignment("algorithm1")) + 0.3


def test_feasible_velocity_keeps_the_contact_on_the_surface_at_a_limit(shadow):
    """With a joint at its limit, the motion is projected onto what the other joints give
    without a normal component; with none at a limit it is unchanged."""
    from handctl.planning.exploration import feasible_tangent_velocity

    hand = shadow
    i = hand.finger_index("rf")
    idx = hand.finger_joint_indices("rf")
    q = hand.neutral()
    cfg = hand.configuration(q)
    tip = cfg.tip_positions()[i]
    n = -cfg.tip_pose("rf")[:3, :3] @ np.array(hand.finger("rf").pad_normal)
    p = np.full((len(hand.finger_names), 3), np.nan)
    p[i] = tip - hand.finger("rf").tip_radius * n
    normals = np.zeros_like(p)
    normals[i] = n
    state = ExplorationState(cfg, p, normals, np.isfinite(p[:, 0]), i, np.array([0]))
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    for v in (0.01 * t1, 0.01 * np.cross(n, t1)):
        assert np.allclose(feasible_tangent_velocity(state, v), v)  # no joint at a limit
    q = q.copy()
    q[idx[0]] = hand.upper[idx[0]]  # J4 at its upper limit
    q[idx[1]] = hand.lower[idx[1]]  # J3 at its lower limit
    cfg.update(q)
    p[i] = cfg.tip_positions()[i] - hand.finger("rf").tip_radius * n
    J = cfg.finger_jacobian("rf", p[i])
    rng = np.random.default_rng(5)
    projected = 0
    for ang in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        v = 0.01 * (np.cos(ang) * t1 + np.sin(ang) * np.cross(n, t1))
        w = feasible_tangent_velocity(state, v)
        assert abs(w @ n) < 1e-9 and np.linalg.norm(w) <= np.linalg.norm(v) + 1e-12
        dq = np.linalg.lstsq(J, v, rcond=None)[0]
        free = ~np.array([dq[0] > 0, dq[1] < 0, False, False])
        if free.all():
            continue
        projected += 1
        # w is made by the joints the motion does not push past a limit ...
        x = np.linalg.lstsq(J[:, free], w, rcond=None)[0]
        assert np.linalg.norm(J[:, free] @ x - w) < 1e-9
        # ... and no other such velocity without a normal component is closer to v
        Jf = J[:, free]
        Z = np.linalg.svd((n @ Jf)[None, :])[2][1:].T
        for _ in range(20):
            y = Jf @ Z @ rng.normal(size=Z.shape[1]) * 0.01
            assert np.linalg.norm(v - w) <= np.linalg.norm(v - y) + 1e-12
    assert projected > 0


@pytest.mark.parametrize("k", [1, 7])
def test_return_goes_to_the_centroid_of_the_best_points(k):
    """With ``return_to_best`` the finger returns to the mean position of the ``best_points``
    points of its path where the fit's smoothed φ was highest (1: the single best, as
    before), and slides towards it. The objective has its maximum 2 mm from the start, so the
    finger passes it and the best points are not simply the last ones."""
    from handctl.planning.exploration import HomeObjective

    c0 = start_point()
    t = np.cross(c0, [0.0, 0.0, 1.0])
    home = c0 + 0.002 * t / np.linalg.norm(t)
    home *= R / np.linalg.norm(home)
    params = ExplorationParams(
        gain=0.05, max_cycles=300, min_cycles=0, epsilon=0.0, return_to_best=True, best_points=k
    )
    explorer = SurfaceExplorer(
        HomeObjective(home[None], spread=0.004), params, "lsq", np.random.default_rng(3)
    )
    seen = []
    update = explorer.estimator.update

    def recording(c, phi, R_world_contact):
        update(c, phi, R_world_contact)
        if explorer.estimator.value is not None:
            seen.append((explorer.estimator.value, c.copy()))

    explorer.estimator.update = recording
    c, _, _ = slide(explorer, c0, params.max_cycles, noise=2e-4, rng=np.random.default_rng(1))
    assert explorer.returning >= 1 and not explorer.done
    values = np.array([v for v, _ in seen])
    top = np.argsort(values)[-k:]
    assert k == 1 or top.min() < len(seen) - k  # the best points are not the last k
    target = np.mean([seen[j][1] for j in top], axis=0)
    assert np.allclose(explorer.best[1], target)
    d0 = np.linalg.norm(c - target)
    c, _, _ = slide(explorer, c, 100)
    assert explorer.done and explorer.returning <= params.return_cycles  # not cut by the cap
    n = c / np.linalg.norm(c)
    off = (c - target) - ((c - target) @ n) * n  # the tangential distance the return closes
    assert np.linalg.norm(off) <= params.return_tolerance < d0
    with pytest.raises(ParameterError, match="best_points"):
        ExplorationParams(best_points=0)


def test_speed_cap_bounds_the_motion_and_leaves_slower_motion_alone():
    """``max_speed`` caps line 11's contact speed (with a gain that would exceed it), keeps its
    direction, and leaves a motion slower than the cap as ``η ∇̃φ``; the capped finger still
    climbs."""
    cap = 0.01
    params = ExplorationParams(gain=0.3, max_cycles=400, epsilon=0.0, max_speed=cap)
    free = ExplorationParams(gain=0.3, max_cycles=400, epsilon=0.0)
    obj = KnownObjective(params.length_scale)
    capped = SurfaceExplorer(obj, params, "lsq", np.random.default_rng(5))
    uncapped = SurfaceExplorer(obj, free, "lsq", np.random.default_rng(5))
    c0 = start_point()
    c = c0.copy()
    below = 0
    for _ in range(params.max_cycles):
        n = c / np.linalg.norm(c)
        state = ExplorationState(None, c[None], n[None], np.array([True]), 0, np.array([], int))
        v, v_free = capped.step(state), uncapped.step(state)  # the same estimate: same samples
        speed, free_speed = np.linalg.norm(v), np.linalg.norm(v_free)
        assert speed <= cap * (1 + 1e-12)
        if free_speed > cap:
            np.testing.assert_allclose(v, v_free * cap / free_speed, rtol=1e-12, atol=1e-15)
        else:
            below += 1
            np.testing.assert_allclose(v, v_free, rtol=0, atol=1e-15)
        c = c + v * DT
        c *= R / np.linalg.norm(c)
    assert below > 0  # both branches were met
    phi = lambda x: np.exp(A @ x / params.length_scale)  # noqa: E731
    assert phi(c) > 1.1 * phi(c0)
    for bad in (-0.01, float("nan"), "fast", None):
        with pytest.raises(ParameterError, match="max_speed"):
            ExplorationParams(max_speed=bad)


def test_value_delay_pairs_the_reading_with_the_finger_of_then(shadow):
    """``value_delay`` d: the objective sees the joints of d cycles ago, with the active
    finger's contact at the direction on the pad it has now, placed on the pad of then; the
    fit's slope point is the pad centre of then. Without it the objective sees the state as it
    is."""
    hand = shadow
    i = hand.finger_index("rf")
    idx = hand.finger_joint_indices("rf")
    seen = []

    class Recording(Objective):
        def value(self, state):
            seen.append((state.cfg.q.copy(), state.p_world_contact[i].copy()))
            return 1.0, "recording"

    d = 4
    for delay in (0, d):
        seen.clear()
        params = ExplorationParams(value_delay=delay, slope_point="pad", epsilon=0.0)
        explorer = SurfaceExplorer(Recording(), params, "lsq", np.random.default_rng(0))
        slope_points = []
        update = explorer.estimator.update

        def recording(c, phi, R_world_contact, update=update, slope_points=slope_points):
            slope_points.append(c.copy())
            update(c, phi, R_world_contact)

        explorer.estimator.update = recording
        qs, pads, tips = [], [], []
        for k in range(12):
            q = hand.neutral()
            q[idx] += 0.01 * k * np.array([1.0, 0.5, 0.8, 0.3])
            cfg = hand.configuration(q)
            T = cfg.tip_pose("rf")
            on_pad = np.array([0.0, -1.0, 1.0 + 0.05 * k])  # the contact rolls on the pad
            on_pad *= hand.finger("rf").tip_radius / np.linalg.norm(on_pad)
            p = np.full((len(hand.finger_names), 3), np.nan)
            p[i] = T[:3, 3] + T[:3, :3] @ on_pad
            n = np.zeros_like(p)
            n[i] = (T[:3, 3] - p[i]) / np.linalg.norm(T[:3, 3] - p[i])
            explorer.step(ExplorationState(cfg, p, n, np.isfinite(p[:, 0]), i, np.array([0])))
            qs.append(q)
            pads.append(on_pad)
            tips.append(T.copy())
        for k, ((q_seen, p_seen), c) in enumerate(zip(seen, slope_points, strict=True)):
            j = max(0, k - delay)  # the cycle the reading is paired with
            np.testing.assert_allclose(q_seen, qs[j], atol=1e-15)
            placed = tips[j][:3, 3] + tips[j][:3, :3] @ pads[k]  # the direction of now
            np.testing.assert_allclose(p_seen, placed, atol=1e-12)
            np.testing.assert_allclose(c, tips[j][:3, 3], atol=1e-15)
    with pytest.raises(ParameterError, match="value_delay"):
        ExplorationParams(value_delay=-1)
