"""The finger gait's state machine (on a scripted plant) and one short gait cycle on MuJoCo."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handctl.benchmarks.exp_demo import GAIT_CONTROL
from handctl.benchmarks.harness import PREGRASP_GAP
from handctl.controller.control import LocalManipulationController
from handctl.errors import ParameterError
from handctl.model.synthesis import synthesize_sphere_grasp
from handctl.planning.exploration import ExplorationParams
from handctl.planning.gait import FingerGait, GaitParams
from handctl.run.episode import Episode
from handctl.run.scenarios import retract

# the scripted plant's object does not move, so the gait's rotation steps are tiny here: the
# test is about the state machine, the MuJoCo test below about the rotation
FAST = GaitParams(
    guard=False,
    overlap=False,
    still=(),
    step_angle=1e-4,
    grasp_time=0.3,
    stabilise_time=0.2,
    hold_time=0.05,
    release_time=0.1,
    move_time=0.1,
    explore_time=0.15,
    regrasp_time=0.1,
    regrasp_timeout=0.2,
    exploration=ExplorationParams(max_cycles=20, min_cycles=5),
)


class ScriptedPlant:
    """A geometric plant whose object stays where it is: contacts persist whatever the gait
    does, so the test sees the state machine's own transitions (and scripted faults)."""

    def __init__(self, plant):
        self._plant = plant
        self.released = False

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def release_object(self):
        self.released = True  # the object stays frozen


@pytest.fixture(scope="module")
def mounted():
    from handctl.sim.scene import mounted_hand

    hand = mounted_hand("shadow")
    return hand, synthesize_sphere_grasp(hand, 0.025)


def scripted(mounted, faults=None):
    from handctl.sim.geometric import GeometricPlant
    from handctl.sim.sensing import SensingFaults, SensorNoise

    hand, grasp = mounted
    plant = GeometricPlant(
        hand,
        noise=SensorNoise.off(),
        faults=faults or SensingFaults(),
        T_world_object=grasp.T_world_object(),
    )
    q_pre = retract(hand, grasp.q, grasp.fingers, grasp.n_world_contact, PREGRASP_GAP)
    plant.reset(q_pre, grasp.T_world_object(), seed=0)
    plant = ScriptedPlant(plant)
    # the gait's controller (the demo's): the pose from the camera, not predicted from the
    # fingertips, which move here while the scripted object stays where it is
    ctrl = LocalManipulationController(hand, plant.control_dt, GAIT_CONTROL, q_rest=grasp.q)
    ctrl.reset(q_pre)
    for finger, n in zip(grasp.fingers, grasp.n_world_contact, strict=True):
        ctrl.set_approach(finger, n)
    return hand, plant, ctrl


def states(gait):
    return [(e.state, e.step, e.finger) for e in gait.events]


def test_gait_cycles_through_the_states_in_order(mounted):
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, FAST)
    Episode(plant, ctrl, gait).run(4.5)
    seen = states(gait)
    assert seen[:3] == [("grasp", "", None), ("stabilise", "", None), ("S_none", "", None)]
    assert plant.released
    turns = [f for s, step, f in seen if step == "release"]
    assert turns[:5] == list(FAST.order) + [FAST.order[0]]
    # each turn: release -> move -> explore -> regrasp -> S_none
    for k, (_, step, f) in enumerate(seen[:-4]):
        if step == "release":
            assert [x[1] for x in seen[k : k + 4]] == ["release", "move", "explore", "regrasp"]
            assert seen[k + 4][0] in ("S_none",)
            assert {x[2] for x in seen[k : k + 4]} == {f}
    moves = len([x for x in seen if x[1] == "move"])
    assert gait.angle == pytest.approx(moves * FAST.step_angle, abs=FAST.step_angle)


def test_roles_follow_the_state(mounted):
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, FAST)
    log = Episode(plant, ctrl, gait).run(2.0)
    for phase, roles in zip(log["phase"], log["roles"], strict=True):
        if phase.startswith("S_") and "/" in phase:
            letter = phase[2]
            finger = {v: k for k, v in FingerGait.LETTERS.items()}[letter]
            assert roles[hand.finger_index(finger)] == 2  # active
            passive = [hand.finger_index(f) for f in FAST.grasp_fingers if f != finger]
            assert np.all(roles[passive] == 1)


def test_regrasp_that_finds_no_contact_fails_the_gait(mounted):
    from handctl.sim.sensing import Dropout, SensingFaults

    # the ring finger (first in the order) reads nothing from its first regrasp on
    faults = SensingFaults(dropouts=(Dropout("rf", 0.7, 60.0),))
    hand, plant, ctrl = scripted(mounted, faults)
    gait = FingerGait(plant, hand, FAST)
    Episode(plant, ctrl, gait).run(3.0)
    assert gait.state == "failed"
    assert "rf" in gait.failure
    # after the failure every grasp finger is set to hold
    assert np.all(ctrl.roles[hand.finger_indices(FAST.grasp_fingers)] == 1)


def test_gait_stops_at_the_goal_rotation(mounted):
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, FAST)
    gait.angle_goal = 2 * FAST.step_angle
    Episode(plant, ctrl, gait).run(4.0)
    assert gait.state == "done" and gait.regrasps == 2
    assert gait.angle == pytest.approx(2 * FAST.step_angle)


def test_gait_parameters_are_checked():
    with pytest.raises(ParameterError, match="order"):
        GaitParams(order=("lf",))
    with pytest.raises(ParameterError, match="release_time"):
        GaitParams(release_time=0.0)


def test_guard_refuses_a_state_whose_holding_group_cannot_hold(mounted):
    # palm down, F, M and R alone need far more friction than assumed to carry the sphere
    # (all on one side of it): the thumb's state is refused, the ring finger's taken instead
    params = dataclasses.replace(FAST, guard=True, order=("th", "rf"), guard_margin=0.0)
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, params)
    Episode(plant, ctrl, gait).run(1.2)
    refused = [d for d in gait.decisions if not d["enter"]]
    assert refused and refused[0]["finger"] == "th"
    assert refused[0]["friction_need"] > params.assumed_mu
    assert "FMR" in refused[0]["reason"]
    entered = [(e.finger, e.step) for e in gait.events if e.step == "release"]
    assert entered[0] == ("rf", "release")
    assert any(e.step == "guard" and e.finger == "th" for e in gait.events)


def test_a_gait_that_cannot_go_on_stops_holding(mounted):
    params = dataclasses.replace(FAST, guard=True, order=("th",), guard_margin=0.0)
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, params)
    Episode(plant, ctrl, gait).run(1.0)
    assert gait.state == "stopped" and gait.failure is None
    assert "no state passes the guard" in gait.events[-1].note
    # every grasp finger holds, the object's target stays where the object is
    assert np.all(ctrl.roles[hand.finger_indices(FAST.grasp_fingers)] == 1)
    assert np.all(ctrl.estimator.valid[hand.finger_indices(FAST.grasp_fingers)])


def test_one_gait_cycle_on_mujoco_the_thumb_explores_without_a_drop():
    from handctl.benchmarks.exp_demo import run_demo

    # the demo's gait to 45 deg from the shipped grasp: R, M, F turn the sphere a step each
    # (the guard sends R again where F, M, R alone could not carry it), every finger explores,
    # the thumb too while F, M, R hold it, and the gait reaches its goal without a drop.
    # Measured on seed 0, native kernel and Prescott alike: done at 45.1 deg in 9 regrasps,
    # explorations R 3, M 3, F 2, T 1 (44 cycles, ended by the turn's pose guard)
    s = run_demo(0, degrees=45.0)
    assert not s["dropped"] and s["gait_end"] == "done"
    assert s["rotation_rad"] > 0.9 * np.deg2rad(45.0)
    explored = {e["finger"] for e in s["explorations"]}
    assert explored == {"rf", "mf", "ff", "th"}
    thumb = [e for e in s["explorations"] if e["finger"] == "th"]
    assert max(e["cycles"] for e in thumb) > 20


def test_a_holding_contact_lost_for_a_moment_pauses_the_move(mounted):
    from handctl.sim.sensing import Dropout, SensingFaults

    # the fore finger holds in S_R; its reading drops out for 200 ms during R's move (longer
    # than the estimator bridges)
    params = dataclasses.replace(FAST, move_time=0.3)
    t_move = params.grasp_time + params.stabilise_time + params.hold_time + params.release_time
    faults = SensingFaults(dropouts=(Dropout("ff", t_move + 0.02, t_move + 0.22),))
    hand, plant, ctrl = scripted(mounted, faults)
    gait = FingerGait(plant, hand, params)
    Episode(plant, ctrl, gait).run(t_move + 0.8)
    notes = [(e.step, e.note) for e in gait.events if e.finger == "rf"]
    lost = [k for k, (step, note) in enumerate(notes) if note.startswith("holding contact lost")]
    assert lost, notes
    assert notes[lost[0]][0] == "move" and notes[lost[0] + 1][1] == "holding contact back"
    # the turn went on: the move finished the whole step, the exploration followed
    steps = [step for step, _ in notes]
    assert steps.index("explore") > lost[0] and "regrasp" in steps
    assert gait.contact_pauses == 1 and gait.failure is None
    assert gait.angle >= params.step_angle - 1e-12


def test_true_rotation_is_unwrapped_past_half_a_turn():
    from types import SimpleNamespace

    from handctl.benchmarks.exp_demo import true_rotation
    from handctl.run.scenarios import rotation_about

    axis = np.array([0.0, 0.0, 1.0])
    T0 = np.eye(4)
    angles = np.linspace(0.0, 2.2 * np.pi, 400)
    log = {
        "T_true": np.array([rotation_about(T0, axis, a) for a in angles]),
        "phase": np.array(["S_none"] * len(angles)),
    }
    gait = SimpleNamespace(T_ref=T0, axis_world=axis)
    np.testing.assert_allclose(true_rotation(log, gait), angles, atol=1e-9)


def test_the_periodic_invariant_is_measured_every_cycle(mounted):
    # two cycles (each a visit of R, M, F and T) on the geometric plant, without noise: at each
    # cycle start the gait records, from its estimates, every finger's contact in the hand
    # frame, its joint margin and each holding group; the drift it reports between cycle starts
    # must be the contacts' true displacement (the plant's truth, read here only to judge)
    from handctl.planning.prediction import joint_margin

    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, FAST)
    truth_at_start = []

    def on_cycle(t):
        if len(gait.cycle_log.starts) > len(truth_at_start):
            truth_at_start.append(plant.truth().p_world_contact.copy())

    log = Episode(plant, ctrl, gait).run(5.0, progress=on_cycle)
    starts = gait.cycle_log.starts
    assert len(starts) >= 3
    R, o = hand.T_world_base.rotation, hand.T_world_base.translation
    rows = hand.finger_indices(FAST.grasp_fingers)
    for k, c in enumerate(starts):
        # a cycle visits every finger of the order once (the guard is off here)
        assert c.turns == k * len(FAST.order)
        at = int(np.argmin(np.abs(log["t"] - c.t)))
        assert log["phase"][at] in ("S_none", "stabilise")
        for f in FAST.grasp_fingers:
            # the controller's joints at that instant: the observation the cycle before
            q = log["q"][at - 1]
            assert c.joint_margin[f] == pytest.approx(joint_margin(hand, f, q), abs=1e-9)
            assert 0.0 < c.joint_margin[f] <= 0.5
        true_hand = (truth_at_start[k][rows] - o) @ R
        for f, p_true in zip(FAST.grasp_fingers, true_hand, strict=True):
            assert np.linalg.norm(c.p_hand[f] - p_true) < 1e-3, (k, f)
        # each holding group: positive stability (eq. 2), a friction need in the search's range
        assert set(c.groups) == {"TFM", "TFR", "TMR", "FMR"}
        for s, need in c.groups.values():
            assert s > 0 and 0.0 <= need <= gait.friction_need.mu_max
    for k in (1, 2):
        drift = gait.cycle_log.drift(k)
        p0, p1 = ((truth_at_start[j][rows] - o) @ R for j in (k - 1, k))
        true_drift = np.linalg.norm(p1 - p0, axis=1)
        np.testing.assert_allclose([drift[f] for f in FAST.grasp_fingers], true_drift, atol=1e-3)
    # the exploring fingers moved between cycles: the drift is seen, not zero
    assert max(gait.cycle_log.drift(1).values()) > 1e-4
    summary = gait.cycle_log.summary()
    assert summary["cycles_completed"] == len(starts) - 1
    records = gait.cycle_log.records()
    assert records[0]["drift_m"] is None and records[1]["drift_max_m"] > 0


def test_the_step_is_the_largest_for_which_the_predicted_margins_pass(mounted):
    # after the grasp, S_R's guard at a 12 deg step: with the guard's margin set between the
    # holding fingers' predicted margins after a quarter step and after the whole step, the
    # whole step is refused and the adaptive guard passes with a smaller one, whose predicted
    # margins pass. The turn's direction is the one that walks a holding finger towards a
    # limit (the grasp decides which: on the shipped grasp -12 deg, min margin 0.0085 after a
    # quarter step and -0.115 after the whole one; +12 deg leaves the margins where they are)
    params = dataclasses.replace(FAST, guard=True, step_angle=float(np.deg2rad(12.0)))
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, params)
    Episode(plant, ctrl, gait).run(params.grasp_time + params.stabilise_time + 0.02)
    holding = gait._passive("rf")

    def smallest(step):
        return min(gait.predicted_margins(ctrl, holding, step).values())

    step = max(
        (sign * params.step_angle for sign in (1.0, -1.0)),
        key=lambda s: smallest(0.25 * s) - smallest(s),
    )
    full, quarter = smallest(step), smallest(0.25 * step)
    assert quarter > max(full, 0.0)  # the rotation walks a holding finger towards a limit
    margin = 0.5 * (max(full, 0.0) + quarter)  # a guard margin is >= 0
    params = dataclasses.replace(params, step_angle=step, guard_margin=margin, assumed_mu=10.0)
    gait.params = params
    gait.s_threshold = 0.0
    fixed = gait.guard(ctrl, "rf")
    assert not fixed.ok and "joint margin" in fixed.reason
    gait.params = dataclasses.replace(gait.params, adaptive_step=True)
    adaptive = gait.guard(ctrl, "rf")
    assert adaptive.ok and 0.0 < abs(adaptive.step) < abs(step)
    assert min(adaptive.joint_margins.values()) >= margin
    # it is the largest fraction that passes
    fractions = [f for f in params.step_fractions if f * abs(step) > abs(adaptive.step)]
    for f in fractions:
        assert smallest(f * step) < margin


def test_turns_that_keep_aborting_stop_the_gait_holding(mounted):
    # the scripted object never turns: a step of 0.1 rad leaves its tracked pose behind the
    # target and each turn aborts; after max_aborts of them in a row the gait stops, holding
    params = dataclasses.replace(FAST, step_angle=0.1, max_aborts=3)
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, params)
    Episode(plant, ctrl, gait).run(4.0)
    assert gait.state == "stopped" and gait.failure is None
    assert gait.aborts == 3 and "3 turns in a row aborted" in gait.events[-1].note
    assert np.all(ctrl.roles[hand.finger_indices(FAST.grasp_fingers)] == 1)
    # without the rule the gait goes on aborting
    hand, plant, ctrl = scripted(mounted)
    gait = FingerGait(plant, hand, dataclasses.replace(params, max_aborts=0))
    Episode(plant, ctrl, gait).run(4.0)
    assert gait.aborts > 3 and gait.state != "stopped"


def test_planned_phase_puts_the_holders_home_at_the_still_state():
    # R, M, F turn 6 deg each, then the thumb explores still: from each finger's own turn, the
    # rotation until the thumb's state begins is when the three that hold alone must be home
    from handctl.planning.gait import _planned_phase
    from handctl.planning.regrasp import CycleSchedule

    order, steps = ("rf", "mf", "ff", "th"), {"rf": 6.0, "mf": 6.0, "ff": 6.0, "th": 0.0}
    expected = {"rf": 18.0, "mf": 12.0, "ff": 6.0, "th": 0.0}
    for k, finger in enumerate(order):
        fingers = order[k:] + order[:k]  # the exploring finger first, as the gait plans
        A = CycleSchedule(fingers, tuple(steps[f] for f in fingers)).angles
        assert _planned_phase("still", fingers, A, 0, ("th",)) == expected[finger]
        assert _planned_phase("regrasp", fingers, A, 0, ("th",)) == steps[finger]
        assert _planned_phase("turn", fingers, A, 0, ("th",)) == 18.0
        # without a still finger, the regrasp's phase
        assert _planned_phase("still", fingers, A, 0, ()) == steps[finger]
    # another finger of the plan (j > 0): its own next still state, across the cycle's end
    fingers = ("mf", "ff", "th", "rf")
    A = CycleSchedule(fingers, (6.0, 6.0, 0.0, 6.0)).angles
    assert _planned_phase("still", fingers, A, 3, ("th",)) == 18.0 + 12.0


def test_a_lift_on_mujoco_lands_on_its_planned_point():
    from handctl.benchmarks.exp_demo import run_demo
    from handctl.benchmarks.trials import gait_support_setup

    # the support grasp's gait to 20 deg with every plan farther than 3 mm reached by a lift
    # (on the regularised surface fit, whose normals the way down follows): the finger leaves
    # the sphere, moves over its planned point and comes down on it, the tracked sphere
    # turning under it. Measured on seed 0, native and Prescott alike: 5 lifts, touching down
    # 0.7-2.1 mm from the planned point, three settling to 1.11, 0.50 and 0.49 mm (the others
    # ran out of the exploration's time first)
    params = GaitParams(lift_distance=0.003, plan_fit="regularised")
    s = run_demo(0, 20.0, gait_support_setup(), params)
    assert not s["dropped"] and s["lifts"] >= 2
    landed = [p["landed_distance_m"] for p in s["regrasp_plans"] if "landed_distance_m" in p]
    touched = [p["touchdown_distance_m"] for p in s["regrasp_plans"] if "touchdown_distance_m" in p]
    assert len(landed) >= 2 and len(touched) >= len(landed)
    assert np.median(landed) < 1e-3 and max(landed) < 1.5e-3
    assert np.median(touched) < 3e-3  # the free move itself ends near the point
