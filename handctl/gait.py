"""The regrasp planner of the paper (section III-C, Fig. 3): a static finger gait.

States: ``S_none`` (all grasp fingers hold) and ``S_X`` for each finger X (the other three hold
and move the object, X explores). An external process cycles S_none - S_R - S_none - S_M -
S_none - S_F - S_none - S_T - ... Each visit of S_X runs four steps:

1. ``release``: X hands its load over to the others (its planned force blends down to the light
   touch of the active finger; the force planner now plans over the three passive fingers);
2. ``move``: the passive fingers rotate the object by one step (minimum jerk);
3. ``explore``: X slides over the unknown surface, following the estimated gradient of the
   hierarchical objective (Algorithm 1): its manipulability while the stability of the grasp
   that will hold next stays above the threshold, otherwise that stability;
4. ``regrasp``: X takes its load back (the blend runs the other way) -> S_none.

Failure transitions: a regrasp that finds no contact within its timeout, or a grasp left with
fewer than two passive contacts, ends the gait (``failed``): every finger that still touches
holds, the object's target stays where it is, and the event says why. The gait also ends
(``done``) in S_none when the goal rotation is reached or a finger's joints are about to run
out of range. Every transition is recorded in :attr:`FingerGait.events`.

The gait reads only the controller's estimates (contacts, tracked pose), never the plant's
truth; it touches the plant only to freeze and release the object at the start.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handctl.control import LocalManipulationController
from handctl.errors import ParameterError
from handctl.exploration import (
    ExplorationParams,
    ExplorationState,
    HierarchicalObjective,
    HomeObjective,
    SurfaceExplorer,
    stability_value,
)
from handctl.hand import HandModel
from handctl.plant import Observation
from handctl.scenarios import min_jerk, palm_axis, rotation_about


@dataclass(frozen=True)
class GaitParams:
    """Parameters of the finger gait.

    order: the exploring fingers in turn (paper: R, M, F, T). Ours by default: R, M, F, M.
        Palm down, F, M and R alone cannot hold the sphere while the thumb explores (the
        paper's S_T dropped it at once), and the middle finger's joints drift to their limits
        fastest, so it explores twice per cycle (measured on seed 0: R, M, F reached 57° before
        a drop, R, M, F, M 70°; README "Finger gait").
    grasp_fingers: the fingers of the S_none grasp.
    step_angle: object rotation per state S_X [rad].
    axis: rotation axis in the hand's base frame (paper: x).
    grasp_time, stabilise_time: the paper's phases 1 and 2 before the gait [s].
    hold_time: time in S_none between two S_X [s].
    release_time, move_time, regrasp_time: durations of the steps of S_X [s].
    regrasp_timeout: extra time a regrasp may take to find its contact [s].
    explore_time: longest exploration [s] (Algorithm 1 also stops at N_max or ε).
    stability_threshold: the hierarchical switch's threshold, as a fraction of the stability
        of the grasp that holds in S_R, measured at the start of the gait [-].
    limit_exponent: joint-range penalty on the manipulability objective (beyond the paper, which
        uses 0; :func:`handctl.exploration.joint_limit_factor`).
    objective: what the exploring finger climbs while the next grasp is stable enough:
        ``"manipulability"`` (the paper) or ``"home"`` (its contact point of the initial grasp,
        :class:`handctl.exploration.HomeObjective`; beyond the paper).
    estimator: gradient estimator of the exploration (``"algorithm1"`` or ``"lsq"``).
    range_stop: the gait ends (``done``, holding the object) when, in S_none, a grasp finger's
        manipulability over its joints that are not at a limit falls below this fraction of its
        value at the start of the gait [-] (0: off): the fingers' ranges are used up and the
        next rotation step would cost a contact. Off by default: at 0.3 the demo never dropped
        the sphere on seeds 0-3 but stopped after 17-24°, where without it seed 0 went on to
        45° (fingers keep holding with a joint pressed into its limit), measured in README.
    exploration: parameters of Algorithm 1.
    """

    order: tuple[str, ...] = ("rf", "mf", "ff", "mf")
    grasp_fingers: tuple[str, ...] = ("th", "ff", "mf", "rf")
    step_angle: float = np.deg2rad(3.0)
    axis: str | tuple[float, float, float] = "x"
    grasp_time: float = 0.5
    stabilise_time: float = 0.7
    hold_time: float = 0.2
    release_time: float = 0.8
    move_time: float = 0.8
    regrasp_time: float = 0.6
    regrasp_timeout: float = 1.0
    explore_time: float = 2.0
    stability_threshold: float = 0.5
    limit_exponent: float = 0.25
    objective: str = "manipulability"
    estimator: str = "algorithm1"
    range_stop: float = 0.0
    exploration: ExplorationParams = field(
        default_factory=lambda: ExplorationParams(max_cycles=400, min_cycles=150)
    )

    def __post_init__(self):
        if self.objective not in ("manipulability", "home"):
            raise ParameterError(
                f"gait objective must be 'manipulability' or 'home', got {self.objective!r}"
            )
        if not self.order or any(f not in self.grasp_fingers for f in self.order):
            raise ParameterError(
                f"gait order {self.order} must name fingers of the grasp {self.grasp_fingers}"
            )
        for name in ("release_time", "move_time", "regrasp_time", "explore_time"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"GaitParams.{name} must be > 0 [s]")


@dataclass
class GaitEvent:
    """A transition of the gait: time [s], new state, step, finger, and a note."""

    t: float
    state: str
    step: str
    finger: str | None
    note: str = ""


class FingerGait:
    """The finger gait as a schedule for :class:`~handctl.episode.Episode`.

    The returned phase names are ``grasp``, ``stabilise``, ``S_none``, ``S_X/release``,
    ``S_X/move``, ``S_X/explore``, ``S_X/regrasp`` (X the finger's letter) and ``failed``.
    """

    LETTERS = {"th": "T", "ff": "F", "mf": "M", "rf": "R", "lf": "L"}

    def __init__(self, plant, hand: HandModel, params: GaitParams | None = None, rng=None):
        self.plant = plant
        self.hand = hand
        self.params = params or GaitParams()
        self.rng = rng or np.random.default_rng(0)
        self.axis_world = palm_axis(hand, self.params.axis)
        self.events: list[GaitEvent] = []
        self.cloud: list[tuple[float, int, np.ndarray]] = []  # (t, finger, p_object)
        self.explorations: list[dict] = []
        self.state = "start"
        self.step = ""
        self.finger: str | None = None
        self.k = -1  # index into order
        self.t_state = 0.0
        self.angle = 0.0  # accumulated commanded rotation [rad]
        self.angle_start = 0.0
        self.T_ref: np.ndarray | None = None
        self.explorer: SurfaceExplorer | None = None
        self.s_threshold: float | None = None
        self.regrasps = 0
        self.failure: str | None = None
        self.angle_goal: float | None = None  # stop in S_none once this rotation is reached
        self._m_ref: dict[str, float] = {}  # effective manipulability at the gait's start
        self.home: np.ndarray | None = None  # contact points at the gait's start (world)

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
                first = self.hand.finger_indices(self._passive(p.order[0]))
                est = ctrl.estimator
                if np.all(est.valid[first]):
                    G_state = self._state_for(ctrl, p.order[0], p.order[0])
                    self.s_threshold = p.stability_threshold * stability_value(G_state)
                self._enter(t, "S_none")
        elif self.state == "S_none":
            if self.angle_goal is not None and abs(self.angle) >= abs(self.angle_goal) - 1e-9:
                self._enter(t, "done", "", None, "rotation reached")
            elif (worst := self._range_left(ctrl)) is not None:
                finger, ratio = worst
                self._enter(t, "done", "", None, f"joint range exhausted: {finger} at {ratio:.2f}")
            elif t - self.t_state >= p.hold_time and self._all_held(ctrl):
                self.k += 1
                finger = p.order[self.k % len(p.order)]
                ctrl.set_roles(passive=self._passive(finger), active=finger)
                ctrl.set_handoff(finger, 0.0)
                self._enter(t, "S_X", "release", finger)
        elif self.state == "S_X":
            self._s_x(t, ctrl)
        if self.state not in ("failed", "done", "grasp", "stabilise", "start"):
            self._check_stability(t, ctrl)
        if self.state.startswith("S_"):
            self._record_cloud(t, ctrl)
        return self._label()

    def _all_held(self, ctrl) -> bool:
        rows = self.hand.finger_indices(self.params.grasp_fingers)
        return bool(np.all(ctrl.estimator.valid[rows]))

    def _s_x(self, t: float, ctrl: LocalManipulationController) -> None:
        p = self.params
        finger = self.finger
        dt = t - self.t_state
        passive = self.hand.finger_indices(self._passive(finger))
        if self.step in ("release", "move", "explore") and not np.all(
            ctrl.estimator.valid[passive]
        ):
            # a holding finger lost its contact: end the turn, the active finger comes back
            ctrl.set_tangent_velocity(finger, np.zeros(3))
            ctrl.set_handoff(finger, 1.0)
            self._enter(t, "S_X", "regrasp", finger, f"passive contact lost during {self.step}")
            return
        if self.step == "release":
            ctrl.set_handoff(finger, min_jerk(dt / p.release_time))
            if dt >= p.release_time:
                ctrl.set_handoff(None)
                self.angle_start = self.angle
                self._enter(t, "S_X", "move", finger)
        elif self.step == "move":
            s = min_jerk(dt / p.move_time)
            self.angle = self.angle_start + s * p.step_angle
            ctrl.set_target(self._target(self.angle))
            if dt >= p.move_time:
                nxt = p.order[(self.k + 1) % len(p.order)]
                primary = HomeObjective(self.home) if p.objective == "home" else None
                objective = HierarchicalObjective(
                    self.s_threshold or 0.0,
                    relative=False,
                    limit_exponent=p.limit_exponent,
                    primary=primary,
                )
                self.explorer = SurfaceExplorer(objective, p.exploration, p.estimator, self.rng)
                self._next_active = nxt
                self._enter(t, "S_X", "explore", finger)
        elif self.step == "explore":
            v = self.explorer.step(self._state_for(ctrl, finger, self._next_active))
            ctrl.set_tangent_velocity(finger, v)
            if self.explorer.done or dt >= p.explore_time:
                ctrl.set_tangent_velocity(finger, np.zeros(3))
                hist = self.explorer.history
                modes = [m for _, m in hist]
                self.explorations.append(
                    {
                        "t": t,
                        "finger": finger,
                        "cycles": self.explorer.cycles,
                        "stop": self.explorer.reason or "time",
                        "modes": {m: modes.count(m) for m in set(modes)},
                        "first": hist[0][0] if hist else None,
                        "last": hist[-1][0] if hist else None,
                    }
                )
                ctrl.set_handoff(finger, 1.0)
                self._enter(t, "S_X", "regrasp", finger, self.explorer.reason or "time")
        elif self.step == "regrasp":
            ctrl.set_handoff(finger, 1.0 - min_jerk(dt / p.regrasp_time))
            i = self.hand.finger_index(finger)
            if dt >= p.regrasp_time and ctrl.estimator.valid[i]:
                ctrl.set_handoff(None)
                ctrl.set_roles(passive=p.grasp_fingers)
                self.regrasps += 1
                self._enter(t, "S_none")
            elif dt >= p.regrasp_time + p.regrasp_timeout:
                self._fail(t, ctrl, f"regrasp of {finger} found no contact")

    def _effective_manipulability(self, ctrl, finger: str) -> float:
        """sqrt(det(J J^T)) of ``finger`` at its contact over the joints not at a limit.

        A joint whose commanded value is within 1 % of its range of a limit can no longer move
        one way; without it the finger may have lost a direction (0 when fewer than 3 remain).
        """
        hand = self.hand
        i = hand.finger_index(finger)
        idx = hand.finger_joint_indices(finger)
        rel = (ctrl.q_cmd[idx] - hand.lower[idx]) / (hand.upper[idx] - hand.lower[idx])
        free = np.minimum(rel, 1.0 - rel) > 0.01
        p = ctrl.estimator.p_world[i]
        if free.sum() < 3 or not np.all(np.isfinite(p)):
            return 0.0
        J = ctrl.cfg.finger_jacobian(finger, p)[:, free]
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

    def _check_stability(self, t: float, ctrl) -> None:
        holding = np.flatnonzero(ctrl.estimator.valid & (ctrl.roles == 1))
        if self.state != "failed" and len(holding) < 2:
            self._fail(t, ctrl, f"only {len(holding)} passive contacts left")

    def _fail(self, t: float, ctrl, why: str) -> None:
        self.failure = why
        ctrl.set_handoff(None)
        ctrl.set_roles(passive=self.params.grasp_fingers)
        if ctrl.T_object is not None:
            ctrl.set_target(ctrl.T_object)
        self._enter(t, "failed", "", None, why)
