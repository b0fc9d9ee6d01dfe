"""The regrasp planner of the paper (section III-C, Fig. 3): a finger gait, with guards.

States: ``S_none`` (all grasp fingers hold) and ``S_X`` for each finger X (the other three hold
and move the object, X explores). The paper's external process cycles S_none - S_R - S_none -
S_M - S_none - S_F - S_none - S_T - ... Each visit of S_X runs these steps:

1. ``release``: X hands its load over to the others (its planned force blends down to the light
   touch of the active finger; the force planner now plans over the three passive fingers);
2. ``move``: the passive fingers rotate the object by one step (minimum jerk);
3. ``explore``: X slides over the unknown surface, following the estimated gradient of the
   hierarchical objective (Algorithm 1): while the grasp that holds next is stable enough, the
   joint-range-aware manipulability of X *over its predicted hold* (the contact travelling with
   the object through the coming steps,
   :class:`handctl.planning.exploration.AnticipatingObjective`);
   otherwise that grasp's stability (eq. 2). With ``overlap`` (the default) X explores while
   the others move the object, the paper's steps 2 and 3 at once;
4. ``regrasp``: X takes its load back (the blend runs the other way) -> S_none.

Beyond the paper, the gait enters a state only when it can succeed (``guard``). Before S_X it
predicts from the estimates (never the simulator's truth) whether the group that will hold can
hold and move: the group's stability (eq. 2) over the threshold, the friction it needs to
carry an assumed load along gravity below an assumed coefficient
(:class:`handctl.planning.prediction.FrictionNeed`), and each
holding finger's joint margin after the coming step, its contact travelling with the object
(:class:`handctl.planning.prediction.HoldPredictor`). A finger whose state fails the guard is
skipped
for the next one in the order (an adaptive order), and the decision is an event. When no
finger can go on, the gait stops (``stopped``): every finger holds, the object stays where it
is.

Faults: a holding contact lost during the move pauses the rotation until the controller's
re-approach finds it again (``contact_wait``), after which the turn goes on; a contact that does
not come back ends the turn (X regrasps). A drop is detected from the estimates (fewer than
two contacts, or the tracked pose far from its target) and reported with its time
(``failed``, :attr:`FingerGait.drop_detected_at`).

The gait reads only the controller's estimates (contacts, tracked pose, measured joints), never
the plant's truth; it touches the plant only to freeze and release the object at the start.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from handctl import validation as check
from handctl.controller.control import LocalManipulationController
from handctl.errors import ParameterError
from handctl.model.hand import HandModel
from handctl.planning.cycles import CycleLog, hand_frame_points
from handctl.planning.exploration import (
    AnticipatingObjective,
    ExplorationParams,
    ExplorationState,
    HierarchicalObjective,
    HomeObjective,
    SurfaceExplorer,
    stability_value,
)
from handctl.planning.prediction import (
    FrictionNeed,
    HoldPredictor,
    joint_margin,
    travelled_contacts,
)
from handctl.plant import Observation
from handctl.run.scenarios import min_jerk, palm_axis, rotation_about

OBJECTIVES = ("anticipating", "manipulability", "home")
PLAN_PHASES = ("regrasp", "turn", "still", "mid")
PLAN_FITS = ("plain", "regularised", "prior")


@dataclass(frozen=True)
class GaitParams:
    """Parameters of the finger gait.

    order: the exploring fingers in turn (the paper: R, M, F, T).
    grasp_fingers: the fingers of the S_none grasp.
    step_angle: object rotation per state S_X [rad].
    axis: rotation axis in the hand's base frame (paper: x).
    grasp_time, stabilise_time: the paper's phases 1 and 2 before the gait [s].
    hold_time: time in S_none between two S_X [s].
    release_time, move_time, regrasp_time: durations of the steps of S_X [s].
    regrasp_timeout: extra time a regrasp may take to find its contact [s].
    explore_time: longest exploration [s] (Algorithm 1 also stops at N_max or ε); with
        ``overlap`` it includes the move.
    overlap: the active finger explores while the others move the object (else after).
    stability_threshold: the hierarchical switch's threshold, as a fraction of the stability
        of the weakest holding group of the order (for R, M, F, T: F, M, R), measured at the
        start of the gait [-].
    limit_exponent: joint-range penalty on the ``"manipulability"`` objective (beyond the paper,
        which uses 0; :func:`handctl.planning.exploration.joint_limit_factor`).
    range_knee, range_width: the anticipating objective's smooth joint-range penalty
        (:func:`handctl.planning.prediction.range_factor`; relative joint margins [-]).
    objective: what the exploring finger climbs while the next grasp is stable enough:
        ``"anticipating"`` (the joint-range-aware manipulability over the predicted hold),
        ``"manipulability"`` (the paper's, at the current contact) or ``"home"`` (the contact
        point of the initial grasp, :class:`handctl.planning.exploration.HomeObjective`).
    hold_groups: which holding groups the anticipating objective's friction need covers:
        ``"next"`` (the paper's: the group that holds while the next finger explores) or
        ``"all"`` (every group the exploring finger will hold in until its next turn).
    hold_steps: rotation steps the anticipating objective predicts (0: the number of grasp
        fingers minus one, the steps a finger holds between two of its explorations) [-].
    estimator: gradient estimator of the exploration (``"algorithm1"`` or ``"lsq"``).
    guard: check a state's holding group before entering it (see the module docstring).
    guard_margin: smallest joint margin (fraction of the range) a holding finger must keep
        after the coming step [-].
    assumed_mu: friction coefficient the guard assumes (the true one is unknown): a holding
        group that needs more cannot hold; the finger that explores before it climbs to a grasp
        that needs less (mode ``"hold"`` of the anticipating objective).
    assumed_load: weight [N] the guard's holding group must carry along gravity (an estimate;
        0.5 N is a 50 g object).
    contact_wait: how long the move waits for a lost holding contact to come back [s].
    drop_distance, drop_angle: the tracked pose this far from its target [m], [rad] is a drop.
    abort_angle, abort_distance: in S_X, a tracked pose this far off its target [rad], [m] ends
        the turn at once (the active finger regrasps): the holding group is losing the object.
    reanchor_angle, reanchor_distance: in S_none, a tracked pose this far off its target [rad],
        [m] restarts the target from the object's pose (after a slip; 0: never). Half the
        turn's abort thresholds: a pose left between the two would abort every turn at once
        (with 0.15 rad / 5 mm the gait went on aborting turns until the guard stopped it).
    drop_wait: fewer than two holding contacts for this long is a drop [s] (a contact's
        reading may drop out for a moment).
    touch_forces: per finger, the normal force of its exploration [N] where it is not the
        controller's ``f_active`` (the paper's 0.1 N), e.g. ``(("th", 0.4),)``.
    still: the fingers whose state holds the object where it is instead of moving it (the
        finger explores while the others only hold).
    repair: when no state that moves the object passes the guard, take one whose holding group
        only holds still while the finger explores (a repair turn, no joint travels).
    range_stop: the gait ends (``done``) in S_none when a grasp finger's manipulability over
        its joints not at a limit falls below this fraction of its start value [-] (0: off).
    max_aborts: the gait stops (holding) after this many turns in a row were aborted (the
        tracked pose left its target: the holding groups are losing the object; 0: never).
    adaptive_step: each state's rotation is the largest of ``step_fractions`` times
        ``step_angle`` (tried in that order, largest first) for which the guard's predicted
        joint margins pass (the guard's other predictions do not depend on the step); off, the
        whole ``step_angle`` or no state.
    step_fractions: the fractions of ``step_angle`` tried [-], descending, each in (0, 1].
    plan_regrasp: plan the exploring finger's regrasp point over the coming cycle
        (:class:`handctl.planning.regrasp.RegraspPlanner`, on the surface fitted from the contact
        cloud, :func:`handctl.planning.surface.fit_local_surface`) when its exploration starts; the
        exploration then refines the point within ``refine_radius`` of the plan.
    plan_radius: the candidates' ring around the planned centre [m] (the centre: where the
        finger's contact was in the hand frame at the gait's start, at the pose of its regrasp).
    plan_phase: when the planned centre is at the finger's contact of the gait's start (hand
        frame): ``"regrasp"``, at the regrasp; ``"turn"``, when the finger's next turn begins
        (a cycle on: the periodic grasp); ``"mid"``, half way between the two (the contact
        swings about it over its hold); ``"still"``, when the next still state begins (the
        fingers that hold alone while the thumb explores are then where the grasp had them).
    plan_others: the other fingers' points in the plan: ``"contact"``, where they are;
        ``"centre"``, their periodic centres (where they are expected to regrasp).
    plan_fit_radius: the neighbourhood of the local surface fit [m].
    plan_fit: the local surface fit (:func:`handctl.planning.surface.fit_local_surface`):
        ``"plain"`` (weighted least squares; a neighbourhood that spans one direction only, a
        finger's path, is fitted arbitrarily across it), ``"regularised"`` (the measured normal
        as the frame where the neighbourhood spans no plane, the unseen directions kept flat)
        or ``"prior"`` (regularised towards the curvature of a sphere fitted to the whole
        cloud).
    refine_radius: beyond this distance from the planned point [m] the finger slides towards
        it at ``slide_speed`` [m/s] (a feed-forward velocity at the light touch) instead of
        following the exploration's gradient.
    lift_distance: a planned point farther than this from the contact [m] (in its tangent
        plane) is reached by a lift instead of a slide (0: always a slide): the finger leaves
        the surface along its normal by ``lift_height`` [m] (plus the sagitta of the fitted
        surface between the two points, from their normals), its pad moves in free space at
        ``lift_speed`` [m/s] to that height over the planned point, and it re-approaches along
        the planned point's normal (the controller's approach); ``lift_timeout`` [s] bounds
        the free move, after which it re-approaches from where it is.
    exploration: parameters of Algorithm 1.
    """

    order: tuple[str, ...] = ("rf", "mf", "ff", "th")
    grasp_fingers: tuple[str, ...] = ("th", "ff", "mf", "rf")
    step_angle: float = float(np.deg2rad(6.0))
    axis: str | tuple[float, float, float] = "x"
    grasp_time: float = 0.5
    stabilise_time: float = 0.7
    hold_time: float = 0.1
    release_time: float = 0.3
    move_time: float = 0.6
    regrasp_time: float = 0.3
    regrasp_timeout: float = 1.0
    explore_time: float = 1.0
    overlap: bool = True
    stability_threshold: float = 0.5
    limit_exponent: float = 0.25
    range_knee: float = 0.08
    range_width: float = 0.03
    objective: str = "anticipating"
    hold_groups: str = "next"
    hold_steps: int = 0
    estimator: str = "lsq"
    guard: bool = True
    guard_margin: float = 0.0
    assumed_mu: float = 0.5
    assumed_load: float = 0.5
    contact_wait: float = 0.5
    drop_distance: float = 0.015
    drop_angle: float = 0.5
    drop_wait: float = 0.1
    abort_angle: float = 0.06
    abort_distance: float = 0.003
    reanchor_angle: float = 0.03
    reanchor_distance: float = 0.0015
    touch_forces: tuple[tuple[str, float], ...] = (("th", 0.3),)
    still: tuple[str, ...] = ("th",)
    repair: bool = True
    max_repairs: int = 4
    range_stop: float = 0.0
    max_aborts: int = 3
    adaptive_step: bool = False
    step_fractions: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25)
    plan_regrasp: bool = True
    plan_radius: float = 0.004
    plan_phase: str = "regrasp"
    plan_others: str = "contact"
    plan_fit_radius: float = 0.012
    plan_fit: str = "plain"
    refine_radius: float = 0.003
    slide_speed: float = 0.02
    lift_distance: float = 0.0
    lift_height: float = 0.004
    lift_speed: float = 0.05
    lift_timeout: float = 0.6
    exploration: ExplorationParams = field(
        default_factory=lambda: ExplorationParams(gain=0.05, max_cycles=200, min_cycles=80)
    )

    def __post_init__(self):
        owner = "GaitParams"
        if self.hold_groups not in ("next", "all"):
            raise ParameterError(f"hold_groups must be 'next' or 'all', got {self.hold_groups!r}")
        if self.objective not in OBJECTIVES:
            raise ParameterError(
                f"gait objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}"
            )
        for name in ("order", "grasp_fingers", "still", "touch_forces"):
            if not isinstance(getattr(self, name), tuple):
                raise ParameterError(
                    f"GaitParams.{name} must be a tuple, got {getattr(self, name)!r}"
                )
        for entry in self.touch_forces:
            if not (isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[0], str)):
                raise ParameterError(
                    "GaitParams.touch_forces must be (finger, force [N]) pairs, got "
                    f"{self.touch_forces!r}"
                )
            check.number(owner, "touch_forces", entry[1], strict=True)
        for name in ("order", "grasp_fingers", "still"):
            if not all(isinstance(f, str) for f in getattr(self, name)):
                raise ParameterError(
                    f"GaitParams.{name} must name fingers, got {getattr(self, name)!r}"
                )
        named = self.order + self.still + tuple(f for f, _ in self.touch_forces)
        if not self.order or any(f not in self.grasp_fingers for f in named):
            raise ParameterError(
                f"GaitParams.order {self.order}, still {self.still} and touch_forces "
                f"{self.touch_forces} must name fingers of GaitParams.grasp_fingers "
                f"{self.grasp_fingers}"
            )
        for name in ("release_time", "move_time", "regrasp_time", "explore_time"):
            check.number(owner, name, getattr(self, name), strict=True)
        for name in (
            "grasp_time",
            "stabilise_time",
            "hold_time",
            "regrasp_timeout",
            "stability_threshold",
            "limit_exponent",
            "range_knee",
            "guard_margin",
            "assumed_load",
            "contact_wait",
            "drop_wait",
            "reanchor_angle",
            "reanchor_distance",
            "range_stop",
        ):
            check.number(owner, name, getattr(self, name))
        for name in (
            "assumed_mu",
            "drop_distance",
            "drop_angle",
            "range_width",
            "abort_angle",
            "abort_distance",
        ):
            check.number(owner, name, getattr(self, name), strict=True)
        check.number(owner, "step_angle", self.step_angle, minimum=-np.inf)  # either sense
        check.integer(owner, "hold_steps", self.hold_steps)
        check.integer(owner, "max_repairs", self.max_repairs)
        check.integer(owner, "max_aborts", self.max_aborts)
        check.flag(owner, "overlap", self.overlap)
        check.flag(owner, "guard", self.guard)
        check.flag(owner, "repair", self.repair)
        check.flag(owner, "plan_regrasp", self.plan_regrasp)
        if self.plan_fit not in PLAN_FITS:
            raise ParameterError(
                f"GaitParams.plan_fit must be one of {', '.join(PLAN_FITS)}, got {self.plan_fit!r}"
            )
        if self.plan_others not in ("contact", "centre"):
            raise ParameterError(
                f"GaitParams.plan_others must be 'contact' or 'centre', got {self.plan_others!r}"
            )
        if self.plan_phase not in PLAN_PHASES:
            raise ParameterError(
                f"GaitParams.plan_phase must be one of {', '.join(PLAN_PHASES)}, got "
                f"{self.plan_phase!r}"
            )
        check.flag(owner, "adaptive_step", self.adaptive_step)
        fr = self.step_fractions
        if (
            not isinstance(fr, tuple)
            or not fr
            or any(isinstance(f, bool) or not isinstance(f, int | float) for f in fr)
            or any(not (0.0 < f <= 1.0) for f in fr)
            or list(fr) != sorted(fr, reverse=True)
        ):
            raise ParameterError(
                f"GaitParams.step_fractions must be a descending tuple in (0, 1], got {fr!r}"
            )
        for name in (
            "plan_radius",
            "plan_fit_radius",
            "refine_radius",
            "slide_speed",
            "lift_height",
            "lift_speed",
            "lift_timeout",
        ):
            check.number(owner, name, getattr(self, name), strict=True)
        check.number(owner, "lift_distance", self.lift_distance)
        if self.overlap and self.explore_time < self.move_time:
            raise ParameterError(
                "GaitParams.explore_time must be >= move_time with overlap (the exploration "
                f"runs through the move), got {self.explore_time} < {self.move_time}"
            )


@dataclass
class GaitEvent:
    """A transition or decision of the gait: time [s], state, step, finger, and a note."""

    t: float
    state: str
    step: str
    finger: str | None
    note: str = ""


@dataclass(frozen=True)
class GuardVerdict:
    """The guard's prediction for one state S_X: ``ok``, why not, and what it predicted
    (holding group's stability, the friction it needs [-], worst predicted joint margin [-] per
    finger) and the step it passes with [rad]."""

    finger: str
    ok: bool
    reason: str
    stability: float
    friction_need: float
    joint_margins: dict
    step: float = 0.0  # the rotation [rad] the state may command (``adaptive_step``)


class FingerGait:
    """The finger gait as a schedule for :class:`~handctl.run.episode.Episode`.

    The returned phase names are ``grasp``, ``stabilise``, ``S_none``, ``S_X/release``,
    ``S_X/move``, ``S_X/explore``, ``S_X/regrasp`` (X the finger's letter), ``done``,
    ``stopped`` and ``failed``.
    """

    LETTERS = {"th": "T", "ff": "F", "mf": "M", "rf": "R", "lf": "L"}

    def __init__(self, plant, hand: HandModel, params: GaitParams | None = None, rng=None):
        self.plant = plant
        self.hand = hand
        self.params = params or GaitParams()
        self.rng = rng or np.random.default_rng(0)
        self.axis_world = palm_axis(hand, self.params.axis)
        self.predictor = HoldPredictor(hand)
        self.friction_need = FrictionNeed(iterations=5)
        self.events: list[GaitEvent] = []
        self.cloud: list[tuple[float, int, np.ndarray]] = []  # (t, finger, p_object)
        self.explorations: list[dict] = []
        self.margins: list[dict] = []  # joint margins of every finger at each regrasp
        self.decisions: list[dict] = []  # the guard's verdicts that changed the plan
        self.cycle_log = CycleLog(self.params.order)  # the grasp at each cycle's start
        self.plans: list[dict] = []  # the regrasp plans (plan_regrasp)
        self.slides = 0  # turns whose finger slid to its planned point
        self.lifts = 0  # turns whose finger lifted off and moved through free space to it
        self._lift: _Lift | None = None  # the lift under way
        # (finger, planned point, its normal), object frame
        self._plan: tuple[str, np.ndarray, np.ndarray] | None = None
        self._sliding = False
        self._explored = False  # the turn under way reached its exploration
        self._planner = None
        self._aborted_turn = False  # the turn under way was aborted
        self._aborts_in_row = 0  # consecutive aborted turns
        self._step_now: float | None = None  # the step of the state being visited [rad]
        self.state = "start"
        self.step = ""
        self.finger: str | None = None
        self.k = -1  # index into order of the last state entered
        self.t_state = 0.0
        self.angle = 0.0  # accumulated commanded rotation [rad]
        self.angle_start = 0.0
        self.move_clock = 0.0  # time the move has run (it pauses while a contact is lost) [s]
        self.lost_since: float | None = None
        self.T_ref: np.ndarray | None = None
        self.explorer: SurfaceExplorer | None = None
        self.s_threshold: float | None = None
        self.regrasps = 0
        self.failure: str | None = None
        self.drop_detected_at: float | None = None
        self.contact_pauses = 0
        self.reanchors = 0
        self.aborts = 0
        self.angle_goal: float | None = None  # stop in S_none once this rotation is reached
        self.turns_goal: int | None = None  # ... or once this many states S_X were visited
        self.turns = 0
        self._m_ref: dict[str, float] = {}  # effective manipulability at the gait's start
        self.home: np.ndarray | None = None  # contact points at the gait's start (world)
        self._next_active: str | None = None  # the finger after the one exploring
        self._t_explore = 0.0  # when the exploration started [s]
        self._t_prev = 0.0
        self._load = None
        self._few_since: float | None = None
        self._still_turn = False
        self._repairs = 0  # consecutive repair turns

    # -- helpers ----------------------------------------------------------------------------

    def _enter(self, t, state, step="", finger=None, note=""):
        self.state, self.step, self.finger, self.t_state = state, step, finger, t
        self.events.append(GaitEvent(t, state, step, finger, note))

    def _label(self) -> str:
        if self.state in ("S_X",):
            return f"S_{self.LETTERS[self.finger]}/{self.step}"
        return self.state

    def _passive(self, finger):
        return tuple(f for f in self.params.grasp_fingers if f != finger)

    def _target(self, angle):
        return rotation_about(self.T_ref, self.axis_world, angle)

    def _state_for(self, ctrl, active: str, next_active: str) -> ExplorationState:
        nxt = self.hand.finger_indices(self._passive(next_active))
        return ExplorationState.of_controller(ctrl, self.hand.finger_index(active), nxt)

    def _record_cloud(self, t, ctrl) -> None:
        T = ctrl.T_object
        if T is None:
            return
        est = ctrl.estimator
        R, c = T[:3, :3], T[:3, 3]
        for i in np.flatnonzero(est.valid & (ctrl.roles != 0)):
            self.cloud.append((t, int(i), R.T @ (est.p_world[i] - c)))

    def contact_cloud(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact points in the object frame (N, 3) [m] and their finger indices (N,)."""
        if not self.cloud:
            return np.zeros((0, 3)), np.zeros(0, dtype=int)
        return np.array([p for _, _, p in self.cloud]), np.array([i for _, i, _ in self.cloud])

    def _load_world(self, ctrl) -> np.ndarray:
        if self._load is None:
            g = np.asarray(ctrl.params.gravity_world, float)
            ng = np.linalg.norm(g)
            self._load = self.params.assumed_load * (g / ng if ng > 0 else g)
        return self._load

    def _step_of(self, finger: str) -> float:
        """The rotation [rad] the state S_finger commands."""
        return 0.0 if finger in self.params.still else self.params.step_angle

    def _turn_step(self, finger: str) -> float:
        """The rotation [rad] of the state being visited (0 for a repair turn)."""
        if self._still_turn:
            return 0.0
        return self._step_of(finger) if self._step_now is None else self._step_now

    def _hold_angles(self) -> list[float]:
        """The rotations [rad] a finger that regrasps now holds through: 0 and the cumulated
        steps of the states that follow in the order (``hold_steps`` of them)."""
        p = self.params
        steps = p.hold_steps or (len(p.grasp_fingers) - 1)
        angles, a = [0.0], 0.0
        for j in range(1, steps + 1):
            a += self._step_of(p.order[(self.k + j) % len(p.order)])
            angles.append(a)
        return angles

    # -- predictions from the estimates -----------------------------------------------------

    def touch_force(self, ctrl, finger: str) -> float:
        """The normal force [N] ``finger`` touches with while it explores."""
        return dict(self.params.touch_forces).get(finger, ctrl.params.f_active)

    def group_load(self, ctrl, p_world, n_world, toucher: str | None):
        """(force (3,) [N], moment about the tracked origin (3,) [N m]) a holding group
        carries: the assumed weight along gravity, and the push of the finger ``toucher``
        exploring meanwhile (its touch force into the object at its estimated contact)."""
        force = self._load_world(ctrl).copy()
        moment = np.zeros(3)
        if toucher is not None:
            i = self.hand.finger_index(toucher)
            n = n_world[i]
            if np.all(np.isfinite(n)) and np.all(np.isfinite(p_world[i])):
                f = -self.touch_force(ctrl, toucher) * n
                force += f
                moment += np.cross(p_world[i] - ctrl.T_object[:3, 3], f)
        return force, moment

    def group_hold(self, ctrl, fingers, toucher: str | None = None) -> tuple[float, float]:
        """(stability (eq. 2), friction needed to carry the load of :meth:`group_load` [-]) of
        the contacts of ``fingers`` as the controller estimates them."""
        est = ctrl.estimator
        rows = self.hand.finger_indices(fingers)
        if not np.all(est.valid[rows]) or ctrl.T_object is None:
            return 0.0, self.friction_need.mu_max
        G_state = ExplorationState(
            ctrl.cfg, est.p_world, est.n_world, est.valid, int(rows[0]), rows, ctrl.T_object
        )
        s = stability_value(G_state)
        force, moment = self.group_load(ctrl, est.p_world, est.n_world, toucher)
        need = self.friction_need(
            est.p_world[rows], est.n_world[rows], ctrl.T_object[:3, 3], force, moment
        )
        return s, need

    def predicted_margins(self, ctrl, fingers, angle: float) -> dict[str, float]:
        """Each finger's worst joint margin [-] while its contact travels with the object by
        ``angle`` [rad] about the gait's axis (predicted by IK from the measured joints)."""
        est = ctrl.estimator
        q = ctrl.cfg.q
        out = {}
        for f in fingers:
            i = self.hand.finger_index(f)
            p = est.p_world[i]
            if not est.valid[i] or ctrl.T_object is None:
                out[f] = joint_margin(self.hand, f, q)
                continue
            angles = np.linspace(0.0, angle, 3)[1:]
            targets = travelled_contacts(p, ctrl.T_object, self.axis_world, angles)
            pred = self.predictor.predict(f, q, p, targets)
            out[f] = min(pred.worst_margin, joint_margin(self.hand, f, q))
        return out

    def guard(self, ctrl, finger: str, still: bool = False) -> GuardVerdict:
        """Can the state S_finger succeed (``still``: without a move)? Predicted from the
        estimates only."""
        p = self.params
        holding = self._passive(finger)
        s, need = self.group_hold(ctrl, holding, toucher=finger)
        full = 0.0 if still else self._step_of(finger)
        # the largest step (of the fractions tried) whose predicted joint margins pass
        fractions = p.step_fractions if (p.adaptive_step and full != 0.0) else (1.0,)
        for fraction in fractions:
            step = fraction * full
            joints = self.predicted_margins(ctrl, holding, step)
            if min(joints.values()) >= p.guard_margin:
                break
        threshold = self.s_threshold or 0.0
        group = "".join(self.LETTERS[f] for f in holding)
        if s < threshold:
            reason = f"stability {s:.3g} of {group} below {threshold:.3g}"
        elif need > p.assumed_mu:
            reason = f"{group} needs mu {need:.2f} > {p.assumed_mu} to hold {p.assumed_load} N"
        elif min(joints.values()) < p.guard_margin:
            worst = min(joints, key=joints.get)
            reason = f"{worst} joint margin {joints[worst]:.3f} < {p.guard_margin} after the step"
        else:
            reason = ""
        return GuardVerdict(finger, not reason, reason, s, need, joints, step)

    def joint_margins(self, ctrl) -> dict[str, float]:
        """Every grasp finger's joint margin [-] at the measured joints."""
        return {f: joint_margin(self.hand, f, ctrl.cfg.q) for f in self.params.grasp_fingers}

    def _cycle_start(self, t: float, ctrl) -> None:
        """Record the grasp at a cycle's start (:mod:`handctl.planning.cycles`), from the
        estimates."""
        est, hand = ctrl.estimator, self.hand
        fingers = self.params.grasp_fingers
        rows = hand.finger_indices(fingers)
        p = np.where(est.valid[rows, None], est.p_world[rows], np.nan)
        p_hand = dict(zip(fingers, hand_frame_points(hand.T_world_base, p), strict=True))
        groups = {}
        for x in dict.fromkeys(self.params.order):
            holding = self._passive(x)
            groups["".join(self.LETTERS[f] for f in holding)] = self.group_hold(ctrl, holding, x)
        self.cycle_log.start(t, self.angle, self.turns, p_hand, self.joint_margins(ctrl), groups)

    # -- the schedule -----------------------------------------------------------------------

    def __call__(self, t: float, obs: Observation, ctrl: LocalManipulationController) -> str:
        p = self.params
        if self.state == "start":
            ctrl.set_roles(passive=p.grasp_fingers)
            self.plant.freeze_object()
            self._enter(t, "grasp")
        if self.state == "grasp":
            if ctrl.T_object is not None:
                ctrl.set_target(ctrl.T_object)
            if t - self.t_state >= p.grasp_time:
                self.plant.release_object()
                ctrl.set_target(ctrl.T_object)
                self._enter(t, "stabilise")
        elif self.state == "stabilise":
            if t - self.t_state >= p.stabilise_time:
                self.T_ref = ctrl.T_object.copy()
                self.home = ctrl.estimator.p_world.copy()
                ctrl.set_target(self.T_ref)
                weakest = min(
                    stability_value(self._state_for(ctrl, f, f)) for f in dict.fromkeys(p.order)
                )
                if weakest > 0:
                    self.s_threshold = p.stability_threshold * weakest
                self.margins.append({"t": t, "finger": None, **self.joint_margins(ctrl)})
                self._cycle_start(t, ctrl)
                self._enter(t, "S_none")
        elif self.state == "S_none":
            self._s_none(t, ctrl)
        elif self.state == "S_X":
            self._s_x(t, ctrl)
        if self.state in ("S_none", "S_X"):
            self._check_drop(t, ctrl)
        if self.state.startswith("S_"):
            self._record_cloud(t, ctrl)
        self._t_prev = t
        return self._label()

    def _s_none(self, t: float, ctrl) -> None:
        p = self.params
        if self.angle_goal is not None and abs(self.angle) >= abs(self.angle_goal) - 1e-9:
            self._enter(t, "done", "", None, "rotation reached")
            return
        if self.turns_goal is not None and self.turns >= self.turns_goal:
            self._enter(t, "done", "", None, f"{self.turns} states visited")
            return
        if (worst := self._range_left(ctrl)) is not None:
            finger, ratio = worst
            self._enter(t, "done", "", None, f"joint range exhausted: {finger} at {ratio:.2f}")
            return
        if p.max_aborts and self._aborts_in_row >= p.max_aborts:
            self._stop(t, ctrl, f"{self._aborts_in_row} turns in a row aborted (the object slips)")
            return
        self._reanchor(t, ctrl)
        if t - self.t_state < p.hold_time or not self._all_held(ctrl):
            return
        n = len(p.order)
        # a state that moves the object; else, with ``repair``, one that only explores (its
        # holding group holds still: no joint travels) so that a finger can reposition
        repair = p.repair and p.guard and self._repairs < p.max_repairs
        passes = (False, True) if repair else (False,)
        tried = []  # the guard's reasons, in the order judged
        for still in passes:
            for j in range(1, n + 1):
                finger = p.order[(self.k + j) % n]
                if still and finger in p.still:
                    continue  # its state is still anyway: judged in the first pass
                if p.guard:
                    verdict = self.guard(ctrl, finger, still)
                    tried.append(("repair: " if still else "") + verdict.reason)
                    self.decisions.append(
                        {
                            "t": t,
                            "finger": finger,
                            "still": still,
                            "enter": verdict.ok,
                            "reason": verdict.reason,
                            "stability": verdict.stability,
                            "friction_need": verdict.friction_need,
                            "joint_margins": verdict.joint_margins,
                            "step": verdict.step,
                        }
                    )
                    if not verdict.ok:
                        note = ("repair: " if still else "") + verdict.reason
                        self.events.append(GaitEvent(t, "S_none", "guard", finger, note))
                        continue
                self.k += j
                self.turns += 1
                self._still_turn = still
                self._step_now = verdict.step if p.guard else self._step_of(finger)
                self._repairs = self._repairs + 1 if still else 0
                ctrl.active_force = self.touch_force(ctrl, finger)
                ctrl.set_roles(passive=self._passive(finger), active=finger)
                ctrl.set_handoff(finger, 0.0)
                self._explored = False
                self._enter(t, "S_X", "release", finger, "repair (no move)" if still else "")
                return
        self._stop(t, ctrl, "no state passes the guard: " + "; ".join(tried))

    def _all_held(self, ctrl) -> bool:
        rows = self.hand.finger_indices(self.params.grasp_fingers)
        return bool(np.all(ctrl.estimator.valid[rows]))

    def _start_explorer(self, t, finger, ctrl) -> None:
        p = self.params
        self._next_active = p.order[(self.k + 1) % len(p.order)]
        threshold = self.s_threshold or 0.0
        if p.objective == "anticipating":
            angles = self._hold_angles()
            need = None
            if p.guard:
                if p.hold_groups == "all":  # every group the finger holds in until its next turn
                    touchers = [f for f in dict.fromkeys(p.order) if f != finger]
                else:
                    touchers = [self._next_active]
                need = _GroupFrictionNeed(self, ctrl, touchers)
            objective = AnticipatingObjective(
                threshold,
                self.axis_world,
                angles,
                self.predictor,
                knee=p.range_knee,
                width=p.range_width,
                friction_need=need,
                mu=p.assumed_mu,
            )
        else:
            primary = HomeObjective(self.home) if p.objective == "home" else None
            objective = HierarchicalObjective(
                threshold, relative=False, limit_exponent=p.limit_exponent, primary=primary
            )
        self.explorer = SurfaceExplorer(objective, p.exploration, p.estimator, self.rng)
        self._t_explore = t
        self._explored = True
        self._plan = self._plan_regrasp(t, finger, ctrl) if p.plan_regrasp else None
        self._sliding = False
        self._lift = None
        if self._plan is not None and p.lift_distance > 0:
            self._lift = _Lift.start(self, ctrl, finger, t)

    def _s_x(self, t: float, ctrl: LocalManipulationController) -> None:
        p = self.params
        finger = self.finger
        dt = t - self.t_state
        passive = self.hand.finger_indices(self._passive(finger))
        held = bool(np.all(ctrl.estimator.valid[passive]))
        if self.step in ("release", "move", "explore") and not held:
            # a holding finger lost its contact: pause (the controller re-approaches it)
            if self.lost_since is None:
                self.lost_since = t
                self.contact_pauses += 1
                lost = [self.hand.finger_names[i] for i in passive if not ctrl.estimator.valid[i]]
                self.events.append(
                    GaitEvent(t, "S_X", self.step, finger, f"holding contact lost: {lost}")
                )
            if t - self.lost_since > p.contact_wait:
                self.lost_since = None
                self._end_exploration(t, ctrl, f"holding contact lost during {self.step}")
                return
        elif self.lost_since is not None:
            self.events.append(GaitEvent(t, "S_X", self.step, finger, "holding contact back"))
            self.lost_since = None
        paused = self.lost_since is not None
        if self.step in ("release", "move", "explore") and (off := self._pose_off(ctrl)):
            d, a = off
            if d > p.abort_distance or a > p.abort_angle:
                self.aborts += 1
                self._aborted_turn = True
                self._end_exploration(
                    t, ctrl, f"aborted: tracked pose {d * 1000:.1f} mm / {a:.3f} rad off"
                )
                return
        if self.step == "release":
            ctrl.set_handoff(finger, min_jerk(dt / p.release_time))
            if dt >= p.release_time and not paused:
                ctrl.set_handoff(None)
                self.angle_start = self.angle
                self.move_clock = 0.0
                self._enter(t, "S_X", "move", finger)
                if p.overlap:
                    self._start_explorer(t, finger, ctrl)
        elif self.step == "move":
            if not paused:
                self.move_clock += t - self._t_prev
            s = min_jerk(self.move_clock / p.move_time)
            self.angle = self.angle_start + s * self._turn_step(finger)
            ctrl.set_target(self._target(self.angle))
            if p.overlap:
                self._explore_step(t, ctrl, finger, paused)
            if self.move_clock >= p.move_time:
                if not p.overlap:
                    self._start_explorer(t, finger, ctrl)
                self._enter(t, "S_X", "explore", finger)
        elif self.step == "explore":
            self._explore_step(t, ctrl, finger, paused)
            if (self.explorer.done and not self._sliding) or t - self._t_explore >= p.explore_time:
                self._end_exploration(t, ctrl, self.explorer.reason or "time")
        elif self.step == "regrasp":
            ctrl.set_handoff(finger, 1.0 - min_jerk(dt / p.regrasp_time))
            i = self.hand.finger_index(finger)
            if dt >= p.regrasp_time and ctrl.estimator.valid[i]:
                ctrl.set_handoff(None)
                ctrl.set_roles(passive=p.grasp_fingers)
                self.regrasps += 1
                self._aborts_in_row = self._aborts_in_row + 1 if self._aborted_turn else 0
                self._aborted_turn = False
                self.margins.append({"t": t, "finger": finger, **self.joint_margins(ctrl)})
                if self._explored and self.cycle_log.visited(finger):
                    self._cycle_start(t, ctrl)
                self._enter(t, "S_none")
            elif dt >= p.regrasp_time + p.regrasp_timeout:
                self._stop(t, ctrl, f"regrasp of {finger} found no contact", failed=True)

    def _explore_step(self, t: float, ctrl, finger, paused: bool) -> None:
        if self._lift is not None:
            if self._lift.step(self, ctrl, t):
                self._lift = None  # touched down: the exploration refines from here
                p = self.params
                self.explorer = SurfaceExplorer(
                    self.explorer.objective, p.exploration, p.estimator, self.rng
                )
            return
        if paused or self.explorer.done:
            ctrl.set_tangent_velocity(finger, np.zeros(3))
            return
        v = self.explorer.step(self._state_for(ctrl, finger, self._next_active))
        if self._plan is not None:
            v = self._towards_plan(ctrl, finger, v)
        ctrl.set_tangent_velocity(finger, v)

    def _towards_plan(self, ctrl, finger: str, v: np.ndarray) -> np.ndarray:
        """The exploring velocity (3,) [m/s] bounded to the plan: within ``refine_radius`` of
        the planned point the exploration's own; beyond it a slide towards the point at
        ``slide_speed`` (tangential, at the light touch)."""
        p = self.params
        i = self.hand.finger_index(finger)
        T = ctrl.T_object
        c, n = ctrl.estimator.p_world[i], ctrl.estimator.n_world[i]
        if T is None or not (np.all(np.isfinite(c)) and np.all(np.isfinite(n))):
            return v
        d = T[:3, :3] @ self._plan[1] + T[:3, 3] - c
        d -= (d @ n) * n  # in the tangent plane
        dist = float(np.linalg.norm(d))
        if dist <= p.refine_radius:
            self._sliding = False
            return v
        if not self._sliding:
            self.slides += 1
        self._sliding = True
        return p.slide_speed * d / dist

    def _plan_regrasp(self, t, finger: str, ctrl) -> tuple[str, np.ndarray] | None:
        """Plan ``finger``'s regrasp point (object frame) for the coming cycle, from the
        contact cloud's local surface (:mod:`handctl.planning.regrasp`); None without a tracked pose
        or
        enough cloud around the contact."""
        from handctl.errors import InputError
        from handctl.planning.regrasp import (
            CycleSchedule,
            GraspState,
            RegraspPlanner,
            candidate_points,
        )
        from handctl.planning.surface import fit_local_surface

        p, hand, est = self.params, self.hand, ctrl.estimator
        T = ctrl.T_object
        fingers = [p.order[(self.k + j) % len(p.order)] for j in range(len(p.order))]
        fingers = list(dict.fromkeys(fingers))
        rows = hand.finger_indices(p.grasp_fingers)
        if T is None or self.home is None or not np.all(est.valid[rows]):
            return None
        steps = [self._turn_step(finger)] + [self._step_of(f) for f in fingers[1:]]
        schedule = CycleSchedule(tuple(fingers), tuple(steps))
        R, o = T[:3, :3], T[:3, 3]
        cloud = self.contact_cloud()[0][-4000:]
        k_prior = _cloud_curvature(cloud) if p.plan_fit == "prior" else 0.0
        A = schedule.angles
        candidates = {}
        for j, f in enumerate(fingers):
            i = hand.finger_index(f)
            now = (R.T @ (est.p_world[i] - o), R.T @ est.n_world[i])
            if j and p.plan_others == "contact":
                candidates[f] = [now]
                continue
            try:
                patch = fit_local_surface(
                    cloud,
                    now[0],
                    p.plan_fit_radius,
                    outward=now[1],
                    regularised=p.plan_fit != "plain",
                    prior_curvature=k_prior,
                )
            except InputError:
                if not j:
                    return None
                candidates[f] = [now]
                continue
            # the periodic centre: the object point at the finger's hand-frame contact of
            # the gait's start when the finger regrasps (``plan_phase="regrasp"``) or when its
            # next turn begins (``"turn"``: the grasp comes back every cycle)
            ahead = _planned_phase(p.plan_phase, fingers, A, j, p.still)
            R_then = rotation_about(T, self.axis_world, ahead)[:3, :3]
            centre = R_then.T @ (self.home[i] - o)
            if j:  # another finger: where it is expected to regrasp (its own plan comes later)
                candidates[f] = candidate_points(patch, centre, p.plan_radius, ring=0)
            else:
                candidates[f] = [now] + candidate_points(patch, centre, p.plan_radius)
        state = GraspState(
            ctrl.cfg.q.copy(),
            T.copy(),
            {f: est.p_world[hand.finger_index(f)] for f in fingers},
            {f: est.n_world[hand.finger_index(f)] for f in fingers},
        )
        if self._planner is None:
            touch = {f: self.touch_force(ctrl, f) for f in p.grasp_fingers}
            self._planner = RegraspPlanner(
                hand, self.axis_world, self._load_world(ctrl), touch, mu=p.assumed_mu
            )
        wall0 = time.perf_counter()
        plan = self._planner.plan(state, schedule, candidates)
        wall = time.perf_counter() - wall0
        self.plans.append(
            {
                "t": t,
                "finger": finger,
                "index": plan.index[finger],
                "score": plan.score,
                "terms": plan.terms,
                "distance_m": float(
                    np.linalg.norm(plan.p_object[finger] - candidates[finger][0][0])
                ),
                "needs": plan.needs,
                "wall_s": wall,  # the plan's cost on this machine [s] (not a control input)
            }
        )
        return finger, plan.p_object[finger], plan.n_object[finger]

    def _end_exploration(self, t, ctrl, why: str) -> None:
        finger = self.finger
        ctrl.set_tangent_velocity(finger, np.zeros(3))
        if self._lift is not None:  # ended in the air: re-approach from where it is
            self._lift.touch_down(self, ctrl)
            self._lift = None
        if self._plan is not None and self.plans and ctrl.T_object is not None:
            # how far from its planned point the finger ends its exploration [m]
            T, i = ctrl.T_object, self.hand.finger_index(finger)
            off = T[:3, :3] @ self._plan[1] + T[:3, 3] - ctrl.estimator.p_world[i]
            self.plans[-1]["end_distance_m"] = float(np.linalg.norm(off))
            self._plan = None
        if self.explorer is not None and self.step in ("move", "explore"):
            hist = self.explorer.history
            modes = [m for _, m in hist]
            self.explorations.append(
                {
                    "t": t,
                    "finger": finger,
                    "cycles": self.explorer.cycles,
                    "stop": why,
                    "modes": {m: modes.count(m) for m in set(modes)},
                    "first": hist[0][0] if hist else None,
                    "last": hist[-1][0] if hist else None,
                }
            )
        ctrl.set_handoff(finger, 1.0)
        self._enter(t, "S_X", "regrasp", finger, why)

    def _effective_manipulability(self, ctrl, finger: str) -> float:
        """sqrt(det(J J^T)) of ``finger`` at its contact over the joints not at a limit.

        A joint whose commanded value is within 1 % of its range of a limit can no longer move
        one way; without it the finger may have lost a direction (0 when fewer than 3 remain).
        """
        hand = self.hand
        i = hand.finger_index(finger)
        if hand.coupled:  # over the actuated coordinates and their ranges
            idx = hand.finger_actuated_indices(finger)
            q, lo, hi = hand.actuated_q(ctrl.q_cmd)[idx], hand.lower_a[idx], hand.upper_a[idx]
        else:
            idx = hand.finger_joint_indices(finger)
            q, lo, hi = ctrl.q_cmd[idx], hand.lower[idx], hand.upper[idx]
        rel = (q - lo) / (hi - lo)
        free = np.minimum(rel, 1.0 - rel) > 0.01
        p = ctrl.estimator.p_world[i]
        if free.sum() < 3 or not np.all(np.isfinite(p)):
            return 0.0
        J = ctrl.cfg.actuated_finger_jacobian(finger, p)[:, free]
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def _range_left(self, ctrl):
        """(finger, ratio) of the first grasp finger whose effective manipulability fell below
        ``range_stop`` times its value at the start of the gait, else None."""
        p = self.params
        if p.range_stop <= 0:
            return None
        for finger in p.grasp_fingers:
            m = self._effective_manipulability(ctrl, finger)
            ref = self._m_ref.setdefault(finger, m)
            if ref > 0 and m < p.range_stop * ref:
                return finger, m / ref
        return None

    @staticmethod
    def _pose_off(ctrl) -> tuple[float, float] | None:
        """(distance [m], angle [rad]) of the tracked pose from its target, None if unknown."""
        if ctrl.T_object is None or ctrl.T_target is None:
            return None
        T, Tt = ctrl.T_object, ctrl.T_target
        d = float(np.linalg.norm(T[:3, 3] - Tt[:3, 3]))
        return d, float(np.linalg.norm(pin.log3(Tt[:3, :3].T @ T[:3, :3])))

    def _reanchor(self, t: float, ctrl) -> None:
        """After a slip (the tracked pose more than ``reanchor_angle`` or ``reanchor_distance``
        off its target while all four hold), the target restarts from where the object is: the
        gait goes on from there instead of forcing the fingers after a pose they lost."""
        p = self.params
        off = self._pose_off(ctrl) if p.reanchor_angle > 0 else None
        if off is None:
            return
        d, a = off
        T = ctrl.T_object
        if a > p.reanchor_angle or d > p.reanchor_distance:
            # T_ref such that the target at the current commanded angle is the object's pose
            self.T_ref = rotation_about(T, self.axis_world, -self.angle)
            ctrl.set_target(self._target(self.angle))
            self.reanchors += 1
            self.events.append(
                GaitEvent(t, "S_none", "reanchor", None, f"{d * 1000:.1f} mm / {a:.3f} rad off")
            )

    def _check_drop(self, t: float, ctrl) -> None:
        """A drop, seen in the estimates: too few holding contacts, or the tracked pose far
        from its target."""
        p = self.params
        holding = np.flatnonzero(ctrl.estimator.valid & (ctrl.roles == 1))
        why = None
        if len(holding) >= 2:
            self._few_since = None
        elif self._few_since is None:
            self._few_since = t
        if self._few_since is not None and t - self._few_since >= p.drop_wait:
            why = f"only {len(holding)} passive contacts left for {p.drop_wait} s"
        elif (off := self._pose_off(ctrl)) is not None:
            d, a = off
            if d > p.drop_distance or a > p.drop_angle:
                why = f"tracked pose {d * 1000:.1f} mm / {a:.2f} rad off its target"
        if why is not None:
            self.drop_detected_at = t
            self._stop(t, ctrl, f"drop detected: {why}", failed=True)

    def _stop(self, t: float, ctrl, why: str, failed: bool = False) -> None:
        """End the gait holding with every finger that still touches, the object where it is."""
        if failed:
            self.failure = why
        ctrl.set_handoff(None)
        if self.finger is not None:
            ctrl.set_tangent_velocity(self.finger, np.zeros(3))
        ctrl.set_roles(passive=self.params.grasp_fingers)
        if ctrl.T_object is not None:
            ctrl.set_target(ctrl.T_object)
        self._enter(t, "failed" if failed else "stopped", "", None, why)


@dataclass
class _Lift:
    """A relocation through free space to the planned point (``GaitParams.lift_distance``):
    ``"up"`` along the contact's normal, ``"over"`` to the clearance height above the planned
    point, ``"down"`` onto it along its normal until the touch is felt, then ``"settle"``: a
    slide at the light touch onto the planned point (at most ``_SETTLE_TIME``); the planned
    point travels with the tracked object all the while. A phase that outlasts
    ``lift_timeout`` hands over to the controller's approach along the planned normal
    (``"approach"``), then settles.
    Everything from the estimates: the contact, the tracked pose, the pad centre from the
    measured joints, the planned point and normal on the surface fitted from the contact
    cloud."""

    finger: str
    p_object: np.ndarray
    n_object: np.ndarray
    height: float
    pad_start: np.ndarray
    n_start: np.ndarray
    t_phase: float
    phase: str = "up"
    left: bool = False  # the contact estimate has let go since the lift began

    _REACHED = 0.0005  # a waypoint within this of the pad [m] is reached
    _INTO = 0.001  # the way down aims this far into the surface [m]
    _SETTLE_TIME = 0.3  # the longest slide onto the planned point after the touch-down [s]
    _GAIN = 20.0  # the free move's speed per distance left [1/s] (bounded by lift_speed)

    @classmethod
    def start(cls, gait: FingerGait, ctrl, finger: str, t: float) -> _Lift | None:
        """A lift if ``finger``'s planned point is farther than ``lift_distance`` from its
        contact (tangent plane), else None (the finger slides)."""
        p = gait.params
        i = gait.hand.finger_index(finger)
        T, est = ctrl.T_object, ctrl.estimator
        c, n = est.p_world[i], est.n_world[i]
        if T is None or gait._plan is None or not (est.valid[i] and np.all(np.isfinite(n))):
            return None
        _, p_obj, n_obj = gait._plan
        d = T[:3, :3] @ p_obj + T[:3, 3] - c
        dist = float(np.linalg.norm(d - (d @ n) * n))
        if dist <= p.lift_distance:
            return None
        # the surface between the two points bulges by the sagitta of the arc their normals
        # span (chord d, angle phi): clear it as well as the lift height
        phi = float(np.arccos(np.clip(n @ (T[:3, :3] @ n_obj), -1.0, 1.0)))
        chord = float(np.linalg.norm(d))
        sagitta = 0.0 if phi < 1e-6 else chord / (2 * np.sin(phi / 2)) * (1 - np.cos(phi / 2))
        gait.lifts += 1
        gait.events.append(GaitEvent(t, "S_X", "lift", finger, f"{dist * 1e3:.1f} mm"))
        ctrl.set_tangent_velocity(finger, np.zeros(3))
        ctrl.set_roles(passive=gait._passive(finger))  # the finger is free
        return cls(
            finger,
            p_obj,
            n_obj,
            p.lift_height + sagitta,
            ctrl.cfg.tip_position(finger),
            n.copy(),
            t,
        )

    def step(self, gait: FingerGait, ctrl, t: float) -> bool:
        """One control cycle of the lift; True once the finger is back on the surface."""
        p = gait.params
        i = gait.hand.finger_index(self.finger)
        est = ctrl.estimator
        self.left = self.left or not est.valid[i]
        if self.phase == "down" and self.left and est.valid[i]:
            self.touch_down(gait, ctrl)
            self.phase, self.t_phase = "settle", t
        if self.phase in ("settle", "approach") and est.valid[i]:
            # on the surface again: a short slide at the light touch onto the planned point
            T = ctrl.T_object
            n = est.n_world[i]
            d = T[:3, :3] @ self.p_object + T[:3, 3] - est.p_world[i]
            if self.phase == "approach":
                self.phase, self.t_phase = "settle", t
            if gait.plans:  # where it touched down, from its planned point
                gait.plans[-1].setdefault("touchdown_distance_m", float(np.linalg.norm(d)))
            d -= (d @ n) * n
            dist = float(np.linalg.norm(d))
            if dist < self._REACHED or t - self.t_phase > self._SETTLE_TIME:
                ctrl.set_tangent_velocity(self.finger, np.zeros(3))
                if gait.plans:
                    gait.plans[-1]["landed_distance_m"] = dist
                return True
            speed = min(p.slide_speed, self._GAIN * dist)
            ctrl.set_tangent_velocity(self.finger, d / dist * speed)
            return False
        if self.phase == "approach":  # the controller's approach, after a timed-out move
            return False
        pad = ctrl.cfg.tip_position(self.finger)
        if self.phase == "up":
            goal = self.pad_start + self.height * self.n_start
        else:  # over the planned point, then down onto it (1 mm in: the touch stops it)
            T = ctrl.T_object
            n_t = T[:3, :3] @ self.n_object
            clearance = self.height if self.phase == "over" else -self._INTO
            goal = T[:3, :3] @ self.p_object + T[:3, 3] + (gait.hand.tip_radii[i] + clearance) * n_t
        v = goal - pad
        dist = float(np.linalg.norm(v))
        late = t - self.t_phase > p.lift_timeout
        if late:
            gait.events.append(GaitEvent(t, "S_X", "lift", self.finger, f"{self.phase} timed out"))
            self.touch_down(gait, ctrl)
            self.phase = "approach"
            return False
        if self.phase != "down" and dist < self._REACHED:
            self.phase, self.t_phase = ("over" if self.phase == "up" else "down"), t
            return False
        ctrl.set_free_velocity(self.finger, v / dist * min(p.lift_speed, self._GAIN * dist))
        return False

    def touch_down(self, gait: FingerGait, ctrl) -> None:
        """Stop the free move; the finger explores again (from a move that did not end on the
        surface: approaching along the planned normal, the controller's approach of a finger
        without a contact)."""
        ctrl.set_free_velocity(self.finger, np.zeros(3))
        ctrl.set_roles(passive=gait._passive(self.finger), active=self.finger)
        T = ctrl.T_object
        if T is not None:
            ctrl.set_approach(self.finger, T[:3, :3] @ self.n_object)


def _cloud_curvature(cloud: np.ndarray) -> float:
    """The curvature [1/m] of a sphere fitted to the whole contact cloud (object frame): the
    local fits' prior where a neighbourhood spans one direction only (a finger's path); 0 (a
    plane) when the cloud does not look like one convex body (a fit off by more than 2 mm rms,
    or a radius outside 5-200 mm)."""
    from handctl.errors import InputError
    from handctl.model.shape import fit_sphere

    try:
        fit = fit_sphere(cloud)
    except InputError:
        return 0.0
    if not (0.005 < fit.radius < 0.2 and fit.rms < 0.002):
        return 0.0
    return 1.0 / fit.radius


def _planned_phase(phase: str, fingers, A: np.ndarray, j: int, still) -> float:
    """The rotation from now [rad] at which ``fingers[j]``'s planned point is to be at its
    contact of the gait's start (hand frame): its regrasp (``"regrasp"``, ``A_(j+1)``); its
    next turn (``"turn"``, ``A_n + A_j``); half way between the two (``"mid"``); or the start
    of the next still state after its regrasp (``"still"``: the fingers that hold alone while a
    still finger explores are then all where the grasp had them; a still finger, or an order
    without one, as ``"regrasp"``)."""
    n = len(fingers)
    if phase == "turn":
        return float(A[-1] + A[j])
    if phase == "mid":
        return float(0.5 * (A[j + 1] + A[-1] + A[j]))
    if phase == "still" and fingers[j] not in still:
        for s in range(j + 1, j + n):
            if fingers[s % n] in still:
                return float(A[s] if s < n else A[-1] + A[s - n])
    return float(A[j + 1])


class _GroupFrictionNeed:
    """``friction_need(state)`` for the anticipating objective: the most friction any of the
    groups that hold while one of ``touchers`` explores needs to carry the weight and that
    finger's touch (:meth:`FingerGait.group_load`), with the exploring finger's contact where
    it is now; re-evaluated every ``every`` cycles (each costs a few linear programs)."""

    def __init__(self, gait: FingerGait, ctrl, touchers, every: int = 10):
        self.gait = gait
        self.ctrl = ctrl
        self.touchers = list(touchers)
        self.groups = [gait.hand.finger_indices(gait._passive(f)) for f in self.touchers]
        self.every = every
        self._k = 0
        self._last = gait.friction_need.mu_max

    def __call__(self, state: ExplorationState) -> float:
        if self._k % self.every == 0:
            g = self.gait
            worst = 0.0
            for toucher, rows in zip(self.touchers, self.groups, strict=True):
                if state.T_world_object is None or not np.all(state.valid[rows]):
                    worst = g.friction_need.mu_max
                    break
                P, N = state.p_world_contact, state.n_world_contact
                force, moment = g.group_load(self.ctrl, P, N, toucher)
                need = g.friction_need(P[rows], N[rows], state.T_world_object[:3, 3], force, moment)
                worst = max(worst, need)
            self._last = worst
        self._k += 1
        return self._last
