"""The initial grasp that closes onto what is there (issue 16, item 1).

The paper assumes the grasp points are known. Here the grasp is synthesised on a sphere of a
rough size (the bounding sphere a camera would give, :mod:`handctl.model.synthesis`), the fingers
start off it and approach along their synthesised directions until each feels its contact (the
controller's approach of a contact it lacks, ``ControlParams.approach_speed``). The object
stays frozen (the paper's phase 1) until the grasp is accepted:

- every grasping finger is believed in contact (the tactile estimate) and presses with at least
  ``min_force``, and at least ``tracking`` times the controller's force set-point (the grip is
  established), for ``settle``;
- the measured contacts make a stable enough grasp: the paper's eq. 2,
  ``sqrt(det(G G^T))``, over the contacts actually found, for every group of fingers that will
  hold (all grasping fingers, and the ones left when the relaxing finger lets go), is at least
  ``stability_ratio`` times its value over the synthesised contacts (torques scaled by each
  configuration's own spread, so the ratio judges the contacts' arrangement, not the units or
  the object's size).

- no measured normal leans off the force the centroid plan puts at its contact more than
  ``lean_excess`` beyond the synthesised grasp's (a fingertip on a rounded edge): otherwise
  that finger backs off and approaches again ``shift`` along the surface, the way its normal
  must turn (back to its first place if it presses nowhere within ``retry_time``).

Otherwise the fingers adjust before the object is released: the finger whose measured contact
costs the failing group most (the group's eq. 2 with that finger's planned contact instead of
its measured one is highest) backs off to its pre-grasp posture and approaches again, aimed from
its planned contact at the tracked object's centre, up to ``max_adjustments`` times; after
``timeout`` the grasp is released as it is (and the reason logged).

Reads only the controller's estimates (contacts on the pads, the tracked pose), never the
object's shape.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from handctl import validation as check
from handctl.model.grasp import grasp_matrix, stability

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ClosingParams:
    """When a closing grasp is accepted, and how it adjusts.

    settle: every grasping finger believed in contact and pressing for this long [s].
    min_force: the filtered normal force a finger must read to count as pressing [N].
    stability_ratio: eq. 2 over the measured contacts / over the synthesised ones, per group [-].
    timeout: longest the grasp phase is extended past its scheduled end [s].
    max_adjustments: how often a finger may back off and approach again.
    tracking: a finger counts as pressing only when its filtered normal force is at least this
        fraction of the controller's force set-point too (the grip is established: released
        while the fingers still close in, the object drops before they press); 0: off.
    lean_excess: the measured normals are judged too: in each group, the angle between a
        contact's measured normal and the force the centroid plan puts there (towards the
        group's contacts' centroid) may exceed the same angle at the synthesised contacts by at
        most this [rad] (a fingertip on a rounded edge, its normal leaning off the grasp);
        otherwise the finger leaning most backs off and approaches again ``shift`` [m] along
        the surface the way its normal must turn. None: positions only.
    lean_cap: a contact leaning more than this [rad] beyond the synthesised one is not moved
        (measured on the tuning seeds: the cylinder across the fingers leans 0.65-0.77 rad and a
        shift made it worse; the rounded cube's edges 0.33-0.38 rad, fixed by one).
    shift: how far a leaning finger's new approach is moved along the surface [m].
    retry_time: a shifted finger that does not press again within this long [s] goes back to
        its first approach (the place it pressed at before), and the normals are not judged
        again.
    """

    settle: float = 0.1
    min_force: float = 0.15
    stability_ratio: float = 0.5
    timeout: float = 2.0
    max_adjustments: int = 2
    tracking: float = 0.5
    lean_excess: float | None = 0.32
    shift: float = 0.015
    retry_time: float = 0.8
    lean_cap: float = 0.5

    def __post_init__(self):
        owner = "ClosingParams"
        for name in ("settle", "min_force", "stability_ratio", "tracking"):
            check.number(owner, name, getattr(self, name))
        check.number(owner, "timeout", self.timeout, strict=True)
        check.number(owner, "shift", self.shift)
        check.number(owner, "retry_time", self.retry_time, strict=True)
        check.number(owner, "lean_cap", self.lean_cap, strict=True)
        if self.lean_excess is not None:
            check.number(owner, "lean_excess", self.lean_excess, strict=True)
        if isinstance(self.max_adjustments, bool) or not isinstance(self.max_adjustments, int):
            from handctl.errors import ParameterError

            raise ParameterError(
                f"ClosingParams.max_adjustments must be an integer >= 0, got "
                f"{self.max_adjustments!r}"
            )


def leans(p_world: np.ndarray, n_world: np.ndarray) -> np.ndarray:
    """Angles (k,) [rad] between each contact's normal (object to finger) and the force the
    centroid plan puts there (towards the contacts' centroid), for contacts (k, 3)."""
    p = np.asarray(p_world, dtype=float)
    n = np.asarray(n_world, dtype=float)
    d = p.mean(axis=0) - p
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return np.arccos(np.clip(-np.sum(n * d, axis=1), -1.0, 1.0))


def group_stability(p_world_contact: np.ndarray) -> float:
    """Eq. 2 of contacts (k, 3) [m] about their centroid, the torques scaled by the contacts'
    own spread (their rms distance from the centroid): the shape of the contact configuration,
    not its size (a smaller object's closing grasp is not less stable for being smaller)."""
    p = np.asarray(p_world_contact, dtype=float)
    centroid = p.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((p - centroid) ** 2, axis=1))))
    G = grasp_matrix(p, centroid, check=False)
    return stability(G, torque_scale=max(spread, 1e-6), check=False)


class ClosingGrasp:
    """Judges (and adjusts) a closing grasp from the controller's estimates.

    hand: the hand model. fingers: the grasping fingers. p_world_planned: their synthesised
    contacts (len(fingers), 3) [m]. length: the synthesised radius [m] (reported).
    groups: the finger groups that will hold (each a tuple of names among ``fingers``).
    q_open: joint targets (nq,) the fingers back off towards (the pre-grasp posture).
    """

    def __init__(
        self,
        hand,
        fingers,
        p_world_planned,
        length,
        groups,
        q_open,
        params=None,
        n_world_planned=None,
    ):
        self.hand = hand
        self.params = params or ClosingParams()
        self.fingers = tuple(fingers)
        self.rows = hand.finger_indices(self.fingers)
        self.planned = np.asarray(p_world_planned, dtype=float)
        self.length = float(length)
        self.groups = [tuple(self.fingers.index(f) for f in g) for g in groups]
        self.reference = [group_stability(self.planned[list(g)]) for g in self.groups]
        self.q_open = np.asarray(q_open, dtype=float)
        self.n_planned = None if n_world_planned is None else np.asarray(n_world_planned, float)
        self.lean_reference = (
            None
            if self.n_planned is None
            else [leans(self.planned[list(g)], self.n_planned[list(g)]) for g in self.groups]
        )
        self.lean_excesses: list[float] = []
        self._shifted: tuple[int, float] | None = None  # (finger k, time since the shift)
        self.reverted = False
        self.settled_for = 0.0
        self.adjustments = 0
        self.ratios: list[float] = []
        self.accepted = False
        self.reason = ""

    def ratios_of(self, p_world: np.ndarray) -> list[float]:
        """Eq. 2 of each group over the contacts ``p_world`` (len(fingers), 3), over its
        value at the synthesised contacts."""
        return [
            group_stability(p_world[list(g)]) / ref
            for g, ref in zip(self.groups, self.reference, strict=True)
        ]

    def update(self, dt: float, ctrl) -> bool:
        """One cycle of the grasp phase: True once the grasp is accepted."""
        if self.accepted:
            return True
        est = ctrl.estimator
        rows = self.rows
        force = est.force[rows]
        pressing = est.valid[rows] & (force >= self.params.min_force)
        if self.params.tracking > 0:
            pressing &= force >= self.params.tracking * ctrl.f_desired[rows]
        self.settled_for = self.settled_for + dt if pressing.all() else 0.0
        if self._shifted is not None:
            k, since = self._shifted
            since += dt
            self._shifted = (k, since)
            if self.settled_for <= 0.0 and since > self.params.retry_time:
                self._revert(ctrl, k)
                return False
        if self.settled_for < self.params.settle:
            return False
        self._shifted = None
        p = est.p_world[rows]
        self.ratios = self.ratios_of(p)
        worst = int(np.argmin(self.ratios))
        if self.ratios[worst] >= self.params.stability_ratio:
            leaning = self._leaning(p, est.n_world[rows])
            if leaning is not None and self.adjustments < self.params.max_adjustments:
                self._shift(ctrl, leaning, p, est.n_world[rows])
                return False
            self.accepted = True
            self.reason = "stable"
            return True
        if self.adjustments >= self.params.max_adjustments:
            return False
        self._adjust(ctrl, p, self.groups[worst])
        return False

    def _leaning(self, p, n):
        """The finger (index into ``fingers``) whose measured normal leans off its group's plan
        more than ``lean_excess`` beyond the synthesised grasp's (the most such), or None."""
        limit = self.params.lean_excess
        if (
            limit is None
            or self.reverted
            or self.lean_reference is None
            or not np.all(np.isfinite(n))
        ):
            return None
        best, worst = None, limit
        self.lean_excesses = []
        # the whole grasp only (its first group): the holding group's forces lean by design
        for g, ref in zip(self.groups[:1], self.lean_reference[:1], strict=True):
            excess = leans(p[list(g)], n[list(g)]) - ref
            self.lean_excesses.append(float(excess.max()))
            excess = np.where(excess > self.params.lean_cap, -np.inf, excess)
            k = int(np.argmax(excess))
            if excess[k] > worst:
                best, worst = g[k], float(excess[k])
        return best

    def _shift(self, ctrl, k: int, p, n) -> None:
        """Back finger ``k`` off to its pre-grasp posture moved ``shift`` along the surface the
        way its normal must turn (towards the plan's force: on a convex object the outward
        normal turns the way the contact moves), and let it approach again."""
        from handctl.run.scenarios import retract

        g = next(g for g in self.groups if k in g)
        d = p[list(g)].mean(axis=0) - p[k]
        d /= max(np.linalg.norm(d), 1e-12)
        nk = n[k] / max(np.linalg.norm(n[k]), 1e-12)
        t = -d - (-d @ nk) * nk  # the tangential part of the wanted outward normal
        finger = self.fingers[k]
        joints = self.hand.finger_joint_indices(finger)
        q_open = self.q_open
        if np.linalg.norm(t) > 1e-9:
            t /= np.linalg.norm(t)
            q_open = retract(self.hand, self.q_open, (finger,), t[None, :], self.params.shift)
        q = ctrl.q_cmd.copy()
        q[joints] = q_open[joints]
        ctrl.q_cmd = self.hand.clamp(q)
        if self.n_planned is not None:
            ctrl.set_approach(finger, self.n_planned[k])
        self.settled_for = 0.0
        self.adjustments += 1
        self._shifted = (k, 0.0)
        _log.info(
            "closing grasp: %s leans %.0f deg past the plan, backs off and approaches %.0f mm over",
            finger,
            np.rad2deg(max(self.lean_excesses)),
            1e3 * self.params.shift,
        )

    def _revert(self, ctrl, k: int) -> None:
        """The shifted finger ``k`` found no contact to press at: back to its first approach."""
        finger = self.fingers[k]
        joints = self.hand.finger_joint_indices(finger)
        q = ctrl.q_cmd.copy()
        q[joints] = self.q_open[joints]
        ctrl.q_cmd = self.hand.clamp(q)
        if self.n_planned is not None:
            ctrl.set_approach(finger, self.n_planned[k])
        self._shifted = None
        self.reverted = True
        self.settled_for = 0.0
        _log.info(
            "closing grasp: %s pressed nowhere after its shift, back to its first place", finger
        )

    def give_up(self) -> None:
        """The grasp phase ran out of time: release the grasp as it is."""
        self.reason = f"timeout (eq. 2 ratios {np.round(self.ratios, 2).tolist()})"
        _log.warning("closing grasp not accepted: %s", self.reason)

    def _adjust(self, ctrl, p_measured: np.ndarray, group: tuple[int, ...]) -> None:
        """Back the finger off that costs ``group`` most; let it approach the object again."""
        gains = []
        for k in group:
            p = p_measured.copy()
            p[k] = self.planned[k]
            gains.append(group_stability(p[list(group)]))
        k = group[int(np.argmax(gains))]
        finger = self.fingers[k]
        joints = self.hand.finger_joint_indices(finger)
        q = ctrl.q_cmd.copy()
        q[joints] = self.q_open[joints]
        ctrl.q_cmd = self.hand.clamp(q)
        T = ctrl.T_object
        if T is not None:
            n = self.planned[k] - T[:3, 3]
            if np.linalg.norm(n) > 1e-6:
                ctrl.set_approach(finger, n)
        self.settled_for = 0.0
        self.adjustments += 1
        _log.info(
            "closing grasp: eq. 2 ratios %s, %s backs off and approaches again",
            np.round(self.ratios, 2).tolist(),
            finger,
        )
