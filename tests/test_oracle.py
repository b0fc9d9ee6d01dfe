"""The exploration's oracle (handctl.benchmarks.oracle): the objective on the true surface by the
finger's IK, and φ*, the maximum of the start's basin. No simulator: the shipped grasp of the 5 cm
sphere is the start."""

from __future__ import annotations

import numpy as np
import pytest

from handctl.benchmarks.oracle import ExplorationOracle, FingerIK, OracleParams
from handctl.planning.exploration import ExplorationState, ManipulabilityObjective


@pytest.fixture(scope="module")
def start():
    from handctl.model.synthesis import synthesize_sphere_grasp
    from handctl.sim.objects import ObjectSpec
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow")
    grasp = synthesize_sphere_grasp(hand, 0.025)
    return hand, grasp, ObjectSpec()


def make_oracle(start):
    hand, grasp, spec = start
    T = grasp.T_world_object()
    active = hand.finger_index("rf")
    others = np.full((len(hand.finger_names), 3), np.nan)
    oracle = ExplorationOracle(
        hand,
        spec,
        T,
        grasp.q,
        grasp.q,
        active,
        hand.finger_indices(["th", "ff", "rf"]),
        others,
        ManipulabilityObjective(),
    )
    tip = hand.configuration(grasp.q).tip_positions()[active]
    oracle.set_start(oracle.contact_of_tip(T, tip))
    return oracle


def test_ik_reaches_the_target_nearest_the_rest_posture(start, rng):
    """The solution puts the pad centre on the target and leaves no null-space motion towards
    the rest posture (the fixed point of the controller's posture pull)."""
    hand, grasp, _ = start
    ik = FingerIK(hand, "rf", grasp.q, OracleParams())
    cfg = hand.configuration(grasp.q)
    tip = cfg.tip_positions()[hand.finger_index("rf")]
    idx = hand.finger_joint_indices("rf")
    for _ in range(5):
        target = tip + rng.normal(scale=0.002, size=3)
        q, ok = ik.solve(grasp.q, target)
        assert ok
        cfg.update(q)
        assert np.linalg.norm(cfg.tip_positions()[hand.finger_index("rf")] - target) < 1e-5
        free = (q[idx] > hand.lower[idx] + 1e-6) & (q[idx] < hand.upper[idx] - 1e-6)
        if free.all():
            J = cfg.finger_jacobian("rf")
            N = np.eye(len(idx)) - np.linalg.pinv(J) @ J
            assert np.linalg.norm(N @ (q[idx] - grasp.q[idx])) < 1e-5


def test_oracle_phi_is_the_explorers_objective_at_the_truth(start):
    """At the start the grasp already touches the sphere, so the IK returns the grasp's joints
    and φ equals the objective the explorer evaluates there."""
    hand, grasp, _ = start
    oracle = make_oracle(start)
    phi0, q = oracle.phi_at_contact(oracle.c0_obj)
    assert np.abs(q - grasp.q).max() < 1e-4
    cfg = hand.configuration(q)
    p = np.full((len(hand.finger_names), 3), np.nan)
    p[oracle.active] = oracle.T[:3, :3] @ oracle.c0_obj + oracle.T[:3, 3]
    state = ExplorationState(cfg, p, p, np.isfinite(p[:, 0]), oracle.active, np.array([0]))
    assert phi0 == pytest.approx(ManipulabilityObjective().value(state)[0], rel=1e-9)


def test_phi_star_is_a_local_maximum_above_the_start(start):
    oracle = make_oracle(start)
    best = oracle.climb()
    assert best["phi_star"] >= best["phi0"]
    uv = np.array(best["uv_star"])
    h = oracle.params.fine_step
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            value = oracle.phi_uv(uv + h * np.array([a, b]))
            assert not value > best["phi_star"] * (1 + 1e-9), (a, b)


def test_trials_summary_has_the_three_estimators(tmp_path):
    """One seed of ``handctl experiment trials``: the summary's layout, and the oracle's φ at the
    exploration's end agrees with what the explorer measured there (same objective)."""
    import json

    from handctl.benchmarks.exp_trials import ESTIMATORS, run

    run(["--n", "1", "--seed", "0", "--out", str(tmp_path / "t")])
    summary = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert summary["n"] == 1 and set(summary["estimators"]) == set(ESTIMATORS)
    for figures in summary["estimators"].values():
        for key in ("success", "median_cycles_to_95", "median_regret", "contacts_lost"):
            assert key in figures
    for row in summary["trials"]:
        assert row["phi_star"] >= row["phi_end"] and row["regret"] >= 0
        assert row["phi_end_over_phi0"] == pytest.approx(row["measured_end_over_start"], rel=0.03)


def test_trials_lsq_climbs_to_the_corner_of_the_reach_on_a_tuning_seed(monkeypatch):
    """The trials' ``lsq`` (issue 25's fourth round: η 0.2 with the speed capped at 8 mm/s, φ
    paired with the finger of 10 cycles before) on tuning seed 3, where the setting before
    crawled along the edge of the reach and ended 0.85 of the way, never at 95 %: the oracle
    sees it reach 95 % of the way and end past 0.9, no contact lost; no command exceeded the
    cap."""
    from handctl.benchmarks import exp_trials
    from handctl.planning import exploration

    speeds = []
    step = exploration.SurfaceExplorer.step

    def recording(self, state):
        v = step(self, state)
        if not self.returning:
            speeds.append(float(np.linalg.norm(v)))
        return v

    monkeypatch.setattr(exploration.SurfaceExplorer, "step", recording)
    (row,) = exp_trials.trial_group(3, estimators=("lsq",))
    assert row["success"] and row["cycles_to_95"] is not None, row
    assert row["fraction_of_way"] > 0.9 and row["contacts_lost"] == 0
    cap = exp_trials.OPTIONS["lsq"]["max_speed"]
    assert max(speeds) <= cap * (1 + 1e-12) and max(speeds) > 0.9 * cap
