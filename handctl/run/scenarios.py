"""The paper's manipulation phases as schedules for :class:`~handctl.run.episode.Episode`.

Fig. 5 (section V-a): (1) grasp the object while it is frozen in the world, (2) release it and
stabilise the grasp with active force control, (3) relax one finger to 0.1 N (the force planner
re-distributes over the other three) and rotate the object with the three passive fingers.

A schedule only sets roles and targets on the controller; it reads the controller's estimates,
never the plant's truth.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from itertools import accumulate

import numpy as np
import pinocchio as pin

from handctl.controller.control import LocalManipulationController
from handctl.errors import ParameterError
from handctl.model.hand import HandModel, R_base_hand
from handctl.plant import Observation


def min_jerk(s: float) -> float:
    """Minimum-jerk profile 0 -> 1 over s in [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return min(max(s**3 * (10 - 15 * s + 6 * s**2), 0.0), 1.0)  # exactly 0 and 1 at the ends


def rotation_about(T_start: np.ndarray, axis_world: np.ndarray, angle: float) -> np.ndarray:
    """``T_start`` rotated by ``angle`` [rad] about ``axis_world`` through its own origin."""
    T = T_start.copy()
    T[:3, :3] = pin.exp3(np.asarray(axis_world, float) * angle) @ T_start[:3, :3]
    return T


def palm_axis(hand: HandModel, axis: str | np.ndarray) -> np.ndarray:
    """A unit axis (3,) in the world given in the hand frame (``"x"``: across the fingers, the
    flexion axis; ``"y"``: out of the back of the hand; ``"z"``: along the fingers; see
    :func:`handctl.model.hand.R_base_hand`)."""
    if isinstance(axis, str):
        if axis not in ("x", "y", "z"):
            raise ParameterError(f"axis must be 'x', 'y', 'z' or a 3-vector, got {axis!r}")
        axis = np.eye(3)["xyz".index(axis)]
    a = np.asarray(axis, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
        raise ParameterError(f"axis must be a finite non-zero 3-vector, got {axis!r}")
    return hand.T_world_base.rotation @ (R_base_hand(hand.description) @ (a / np.linalg.norm(a)))


@dataclass(frozen=True)
class Fig5Params:
    """Timing and motion of the Fig. 5 experiment.

    grasp_time: phase 1, object frozen [s].
    stabilise_time: phase 2, released, four fingers [s].
    relax_time: phase 3a, the relaxing finger goes to ``f_active`` [s].
    rotate_time: phase 3b, the rotation (minimum jerk) [s].
    hold_time: phase 3c, holding the rotated pose [s].
    angle: rotation [rad] (paper: 5 deg).
    axis: rotation axis in the hand's base frame (paper: x, the fingers' flexion axis).
    relax_finger: the finger that relaxes (paper: R).
    """

    grasp_time: float = 0.5
    stabilise_time: float = 0.7
    relax_time: float = 1.0
    rotate_time: float = 1.0
    hold_time: float = 0.5
    angle: float = np.deg2rad(5.0)
    axis: str | tuple[float, float, float] = "x"
    relax_finger: str = "rf"
    grasp_fingers: tuple[str, ...] = ("th", "ff", "mf", "rf")

    @property
    def duration(self) -> float:
        return (
            self.grasp_time
            + self.stabilise_time
            + self.relax_time
            + self.rotate_time
            + self.hold_time
        )


class Fig5Schedule:
    """The phases of Fig. 5 as a schedule; ``plant`` is used only to freeze/release the object.

    closing: a :class:`~handctl.planning.closing.ClosingGrasp` that must accept the grasp before the
        object is released: the grasp phase then lasts until it does (at least ``grasp_time``,
        at most ``grasp_time`` + its timeout) and the later phases shift by the extension
        (``extension`` [s]). None: the grasp phase lasts ``grasp_time``.
    """

    PHASES = ("grasp", "stabilise", "relax", "rotate", "hold")

    def __init__(self, plant, hand: HandModel, params: Fig5Params | None = None, closing=None):
        self.plant = plant
        self.hand = hand
        self.params = params or Fig5Params()
        self.closing = closing
        self.extension = 0.0  # [s] the grasp phase ran past grasp_time
        self._t_prev: float | None = None
        self.axis_world = palm_axis(hand, self.params.axis)
        self.phase: str | None = None
        self.T_hold: np.ndarray | None = None
        self.T_rotate_start: np.ndarray | None = None
        self._edges: list[float] = []
        self._edges_of: Fig5Params | None = None  # the params the edges were computed from

    def phase_at(self, t: float) -> str:
        p = self.params
        if self._edges_of is not p:
            # the phases' end times, summed in order (what np.cumsum gives), once per params
            self._edges = list(
                accumulate(
                    (p.grasp_time, p.stabilise_time, p.relax_time, p.rotate_time, p.hold_time)
                )
            )
            self._edges_of = p
        k = bisect_right(self._edges, t)  # = np.searchsorted(edges, t, side="right")
        return self.PHASES[min(k, len(self.PHASES) - 1)]

    def target_at(self, t: float) -> np.ndarray:
        """The object target pose at schedule time t (valid from the rotation phase on)."""
        p = self.params
        t0 = p.grasp_time + p.stabilise_time + p.relax_time
        s = min_jerk((t - t0) / p.rotate_time)
        return rotation_about(self.T_rotate_start, self.axis_world, p.angle * s)

    def _closing_phase(self, t: float, ctrl: LocalManipulationController) -> str:
        """The phase at t with the grasp phase held until the closing grasp accepts."""
        p = self.params
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        closing = self.closing
        phase = self.phase_at(t - self.extension)
        if closing is None or self.phase not in (None, "grasp"):
            return phase
        accepted = closing.update(dt, ctrl)
        if phase != "grasp" and not accepted:
            if t - p.grasp_time < closing.params.timeout:
                self.extension = t - p.grasp_time
                return "grasp"
            closing.give_up()
        return phase

    def __call__(self, t: float, obs: Observation, ctrl: LocalManipulationController) -> str:
        p = self.params
        phase = self._closing_phase(t, ctrl)
        t = t - self.extension  # the schedule's own time: the phases after the grasp shift
        entering = phase != self.phase
        if entering:
            if phase == "grasp":
                ctrl.set_roles(passive=p.grasp_fingers)
                self.plant.freeze_object()
            elif phase == "stabilise":
                self.plant.release_object()
                if ctrl.T_object is not None:
                    ctrl.set_target(ctrl.T_object)
            elif phase == "relax":
                passive = tuple(f for f in p.grasp_fingers if f != p.relax_finger)
                ctrl.set_roles(passive=passive, active=p.relax_finger)
                ctrl.set_handoff(p.relax_finger, 0.0)
                if ctrl.T_object is not None:
                    ctrl.set_target(ctrl.T_object)  # phase 3 starts where the object is
            elif phase == "rotate":
                ctrl.set_handoff(None)
                self.T_rotate_start = ctrl.T_target.copy()
            self.phase = phase
        if phase == "relax":
            # lower the relaxing finger's force smoothly over three quarters of the phase
            t_rel = t - p.grasp_time - p.stabilise_time
            ctrl.set_handoff(p.relax_finger, min_jerk(t_rel / (0.75 * p.relax_time)))
        if phase in ("rotate", "hold"):
            ctrl.set_target(self.target_at(t))
        elif phase == "grasp" and ctrl.T_object is not None:
            ctrl.set_target(ctrl.T_object)  # frozen: hold where it is
        return phase


def pose_errors(T_true: np.ndarray, T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and orientation [rad] errors of stacks of poses (k, 4, 4) -> (k,), (k,)."""
    dp = np.linalg.norm(T_true[:, :3, 3] - T_target[:, :3, 3], axis=1)
    dR = np.einsum("kji,kjl->kil", T_target[:, :3, :3], T_true[:, :3, :3])
    cos = np.clip((np.trace(dR, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return dp, np.arccos(cos)


def retract(hand: HandModel, q: np.ndarray, fingers, normals: np.ndarray, distance: float):
    """``q`` with each finger's pad moved ``distance`` [m] along its normal (n: object to finger).

    Damped least-squares on the pad centres; used for a pre-grasp posture. A coupled hand
    moves its actuated coordinates (the result is on the coupling).
    """
    if hand.coupled:
        return _retract_coupled(hand, q, fingers, normals, distance)
    q = hand.check_q(q).copy()
    cfg = hand.configuration(q)
    rows = hand.finger_indices(fingers)
    targets = cfg.tip_positions()[rows] + distance * np.asarray(normals)
    for _ in range(50):
        cfg.update(q)
        err = targets - cfg.tip_positions()[rows]
        if np.abs(err).max() < 1e-6:
            break
        J = cfg.contact_jacobians(None, rows)
        for k, i in enumerate(rows):
            cols = hand.finger_v_index[i]
            real = cols < hand.nv
            Jk = J[k][:, real]
            dq = Jk.T @ np.linalg.solve(Jk @ Jk.T + 1e-6 * np.eye(3), err[k])
            q[cols[real]] += dq
        q = hand.clamp(q)
    return q


def _retract_coupled(hand: HandModel, q, fingers, normals, distance) -> np.ndarray:
    """:func:`retract` over the actuated coordinates q_a (J_a = J C)."""
    q_a = hand.actuated_q(hand.coupled_clamp(q))
    cfg = hand.configuration(hand.full_q(q_a))
    rows = hand.finger_indices(fingers)
    targets = cfg.tip_positions()[rows] + distance * np.asarray(normals)
    for _ in range(50):
        cfg.update(hand.full_q(q_a))
        err = targets - cfg.tip_positions()[rows]
        if np.abs(err).max() < 1e-6:
            break
        J = hand.actuated_blocks(cfg.contact_jacobians(None, rows), rows)
        for k, i in enumerate(rows):
            cols = hand.finger_a_index[i]
            real = cols < hand.na
            Jk = J[k][:, real]
            q_a[cols[real]] += Jk.T @ np.linalg.solve(Jk @ Jk.T + 1e-6 * np.eye(3), err[k])
        q_a = np.clip(q_a, hand.lower_a, hand.upper_a)
    return hand.full_q(q_a)


@dataclass(frozen=True)
class ExploreParams:
    """Timing of an exploration experiment (Fig. 6): Fig. 5's first phases, then Algorithm 1.

    grasp_time, stabilise_time, relax_time: as in :class:`Fig5Params` [s].
    explore_time: longest exploration [s] (Algorithm 1 also stops at N_max cycles or ε).
    settle_time: holding after the exploration ends [s].
    finger: the exploring finger (paper: R).
    next_active: the finger that explores next; the fingers that hold next are the grasp
        fingers without it (they define the stability objective, eq. 2).
    explore_force: the exploring finger's normal force while it slides [N] (None: the
        controller's ``f_active``, the paper's 0.1 N, which it also keeps while relaxing).
    """

    grasp_time: float = 0.5
    stabilise_time: float = 0.7
    relax_time: float = 1.0
    explore_time: float = 4.5
    settle_time: float = 0.2
    finger: str = "rf"
    next_active: str = "mf"
    grasp_fingers: tuple[str, ...] = ("th", "ff", "mf", "rf")
    explore_force: float | None = None

    @property
    def duration(self) -> float:
        return (
            self.grasp_time
            + self.stabilise_time
            + self.relax_time
            + self.explore_time
            + self.settle_time
        )


class ExploreSchedule:
    """Grasp, release, relax ``finger``, then let it explore with a :class:`SurfaceExplorer`."""

    PHASES = ("grasp", "stabilise", "relax", "explore", "settle")

    def __init__(self, plant, hand: HandModel, explorer, params: ExploreParams | None = None):
        self.plant = plant
        self.hand = hand
        self.explorer = explorer
        self.params = params or ExploreParams()
        p = self.params
        self.fig5 = Fig5Schedule(
            plant,
            hand,
            Fig5Params(
                grasp_time=p.grasp_time,
                stabilise_time=p.stabilise_time,
                relax_time=p.relax_time,
                rotate_time=1e9,
                hold_time=0.0,
                relax_finger=p.finger,
                grasp_fingers=p.grasp_fingers,
            ),
        )
        self.active = hand.finger_index(p.finger)
        self.next_passive = hand.finger_indices([f for f in p.grasp_fingers if f != p.next_active])
        self.phase: str | None = None
        self.values: list[tuple[float, float, float, float]] = []  # t, m, s, sigma_min
        self.explore_end: float | None = None

    def state(self, ctrl: LocalManipulationController):
        from handctl.planning.exploration import ExplorationState

        return ExplorationState.of_controller(ctrl, self.active, self.next_passive)

    def __call__(self, t: float, obs: Observation, ctrl: LocalManipulationController) -> str:
        p = self.params
        t_explore = p.grasp_time + p.stabilise_time + p.relax_time
        if t < t_explore:
            phase = self.fig5(t, obs, ctrl)
        elif self.explore_end is None and t < t_explore + p.explore_time:
            phase = "explore"
            if self.phase != "explore":
                ctrl.set_handoff(None)
                if p.explore_force is not None:
                    ctrl.active_force = float(p.explore_force)
            v = self.explorer.step(self.state(ctrl))
            ctrl.set_tangent_velocity(p.finger, v)
            if self.explorer.done:
                self.explore_end = t
        else:
            phase = "settle"
            if self.explore_end is None:
                self.explore_end = t
            ctrl.set_tangent_velocity(p.finger, np.zeros(3))
        self.phase = phase
        return phase
