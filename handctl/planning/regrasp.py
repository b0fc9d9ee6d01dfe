"""Regrasp points planned over the coming cycle of the finger gait, from what the fingers felt.

A finger that regrasps holds through the states that follow until its next turn, its contact
travelling with the object. Whether the gait can go on depends on where it regrasps: there its
joints must keep their range through that hold, and every holding group it belongs to must
carry the load within the friction the gait may assume. This module chooses the regrasp point
of each finger, in the object frame, over one cycle of the gait's planned rotation, jointly for
the fingers (a group's need depends on all its members' points).

The cycle (:class:`CycleSchedule`): the states in the order they come, ``fingers[0]`` first
(the finger that explores now), each with its rotation step. State k runs from the cumulated
angle ``A_k`` to ``A_(k+1)`` (relative to now, about ``axis_world`` through the tracked object
origin); finger ``fingers[j]`` regrasps at ``A_(j+1)``, the end of its state, and holds from
there through the rest of the cycle and the next one up to its own turn (to ``A_n + A_j``).
Before its regrasp a finger holds at its present contact.

The plan maximises the smallest of these normalised terms (a maximin: the weakest link of the
cycle decides whether the gait can go on):

- per finger, the smallest joint margin over its predicted hold (fraction of the range [-],
  :class:`handctl.planning.prediction.HoldPredictor`, the finger sliding to the candidate from its
  measured joints first) over ``margin_scale`` [-]; a candidate out of reach (IK residual over
  ``max_residual`` [m]) scores -1;
- per state whose holding group has a planned member, at the state's start and end, the
  friction the group needs to carry the load (:class:`handctl.planning.prediction.FrictionNeed`; the
  assumed weight along gravity and the exploring finger's touch along its normal) as the slack
  ``(mu - need) / mu`` [-].

The search is exact over the candidates given (one point list per finger): branch and bound on
the margin terms, which bound a combination's score from above and cost only IK; the friction
needs (a few linear programs each) are computed for the combinations that can still beat the
best found, and cached per group and members' candidates.

Everything here reads estimates: the tracked pose, the estimated contacts and normals, the
measured joints, and the surface the contact cloud shows (:mod:`handctl.planning.surface`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from handctl.errors import ParameterError
from handctl.planning.prediction import FrictionNeed, HoldPredictor


@dataclass(frozen=True)
class CycleSchedule:
    """The coming cycle: ``fingers`` (n,) in the order their states come (the exploring finger
    first) and ``steps`` (n,) the rotation each state commands [rad]."""

    fingers: tuple[str, ...]
    steps: tuple[float, ...]

    def __post_init__(self):
        if len(self.fingers) != len(self.steps) or not self.fingers:
            raise ParameterError(
                f"CycleSchedule needs one step per finger, got {self.fingers} and {self.steps}"
            )
        if len(set(self.fingers)) != len(self.fingers):
            raise ParameterError(f"CycleSchedule visits each finger once, got {self.fingers}")

    @property
    def angles(self) -> np.ndarray:
        """``A_0 .. A_n`` (n + 1,) [rad]: the cumulated rotation at each state's start."""
        return np.concatenate([[0.0], np.cumsum(self.steps)])

    def hold_angles(self, j: int) -> np.ndarray:
        """The rotations [rad] at which ``fingers[j]`` holds after its regrasp: from the end of
        its state to the start of its next (the state boundaries between)."""
        A, n = self.angles, len(self.fingers)
        ahead = np.concatenate([A[j + 1 :], A[n] + A[1 : j + 1]])
        keep = np.concatenate([[True], np.diff(ahead) != 0])  # a still state adds no point
        return ahead[keep]


@dataclass(frozen=True)
class GraspState:
    """What the planner starts from (estimates only). q: measured joints (nq,) [rad].
    T_world_object: tracked pose (4, 4). p_world, n_world: per finger its estimated contact
    (3,) [m] and outward normal (3,) (object to finger), dicts by finger name."""

    q: np.ndarray
    T_world_object: np.ndarray
    p_world: dict
    n_world: dict


@dataclass(frozen=True)
class RegraspPlan:
    """The chosen point of each finger: ``p_object``, ``n_object`` dicts of (3,) in the object
    frame [m]; ``index`` the chosen candidate per finger; ``score`` the smallest normalised
    term [-]; ``terms`` the chosen combination's terms by name; ``evaluated`` how many
    combinations were scored in full; ``needs`` friction needs computed."""

    p_object: dict
    n_object: dict
    index: dict
    score: float
    terms: dict
    evaluated: int
    needs: int


class RegraspPlanner:
    """Chooses regrasp points for the coming cycle (see the module's docstring).

    hand: the hand model. axis_world: the gait's rotation axis (3,). load_world: the assumed
    load along gravity (3,) [N]. touch_forces: per finger its exploring touch [N] (dict).
    mu: the assumed friction coefficient [-]. margin_scale: the joint margin that counts as
    one [-]. max_residual: IK residual beyond which a candidate is out of reach [m].
    predictor, friction_need: as in :mod:`handctl.planning.prediction` (defaults: 4 IK steps a
    point,
    4 bisection steps).
    """

    def __init__(
        self,
        hand,
        axis_world,
        load_world,
        touch_forces: dict,
        mu: float = 0.5,
        margin_scale: float = 0.1,
        max_residual: float = 0.001,
        predictor: HoldPredictor | None = None,
        friction_need: FrictionNeed | None = None,
    ):
        self.hand = hand
        self.axis = np.asarray(axis_world, float) / np.linalg.norm(axis_world)
        self.load = np.asarray(load_world, float)
        self.touch = dict(touch_forces)
        if not mu > 0 or not margin_scale > 0 or not max_residual > 0:
            raise ParameterError(
                "RegraspPlanner: mu, margin_scale and max_residual must be > 0, got "
                f"{mu}, {margin_scale}, {max_residual}"
            )
        self.mu, self.margin_scale, self.max_residual = mu, margin_scale, max_residual
        self.predictor = predictor or HoldPredictor(hand, iterations=4)
        self.friction_need = friction_need or FrictionNeed(iterations=4)

    # -- the terms ----------------------------------------------------------------------------

    def _world(self, T, p_object, angle) -> np.ndarray:
        """An object-frame point (3,) [m] -> the world after the object turns by ``angle``."""
        R = pin.exp3(self.axis * angle) @ T[:3, :3]
        return T[:3, 3] + R @ p_object

    def _rotate(self, T, v_object, angle) -> np.ndarray:
        return pin.exp3(self.axis * angle) @ T[:3, :3] @ v_object

    def margin_term(self, state: GraspState, schedule, j: int, p_object) -> float:
        """Finger ``fingers[j]``'s smallest predicted joint margin over its hold from
        ``p_object`` (3,) [m, object frame], over ``margin_scale``; -1 out of reach."""
        finger = schedule.fingers[j]
        T = state.T_world_object
        angles = schedule.hold_angles(j)
        targets = np.array([self._world(T, p_object, a) for a in angles])
        pred = self.predictor.predict(finger, state.q, state.p_world[finger], targets)
        if pred.residual.max() > self.max_residual:
            return -1.0
        return float(pred.worst_margin / self.margin_scale)

    def group_terms(self, state: GraspState, schedule, k: int, points: dict) -> list[float]:
        """The friction slack ``(mu - need) / mu`` [-] of state k's holding group at its
        start and end; ``points`` maps each finger that regrasped before state k to its
        (p_object, n_object); the others hold at their present contacts."""
        T = state.T_world_object
        explorer = schedule.fingers[k]
        holding = [f for f in schedule.fingers if f != explorer]
        A = schedule.angles
        out = []
        for a in (A[k], A[k + 1]) if A[k + 1] != A[k] else (A[k],):
            P, N = [], []
            for f in holding:
                if f in points:
                    p_obj, n_obj = points[f]
                    P.append(self._world(T, p_obj, a))
                    N.append(self._rotate(T, n_obj, a))
                else:  # travels with the object from where it is
                    p_obj = T[:3, :3].T @ (state.p_world[f] - T[:3, 3])
                    P.append(self._world(T, p_obj, a))
                    N.append(pin.exp3(self.axis * a) @ state.n_world[f])
            force, moment = self.load.copy(), np.zeros(3)
            touch = self.touch.get(explorer, 0.0)
            if touch > 0:  # the exploring finger pushes at its contact where it is now
                p_x = self._world(T, T[:3, :3].T @ (state.p_world[explorer] - T[:3, 3]), a)
                f_x = -touch * (pin.exp3(self.axis * a) @ state.n_world[explorer])
                force += f_x
                moment += np.cross(p_x - T[:3, 3], f_x)
            need = self.friction_need(np.array(P), np.array(N), T[:3, 3], force, moment)
            out.append((self.mu - need) / self.mu)
        return out

    # -- the search ---------------------------------------------------------------------------

    def plan(self, state: GraspState, schedule: CycleSchedule, candidates: dict) -> RegraspPlan:
        """The best combination of ``candidates``: per finger of the schedule a list of
        (p_object (3,) [m], n_object (3,)) in the object frame (a finger with one candidate
        is fixed)."""
        fingers = schedule.fingers
        missing = [f for f in fingers if not candidates.get(f)]
        if missing:
            raise ParameterError(f"RegraspPlanner.plan needs candidates for {missing}")
        margins = [
            [self.margin_term(state, schedule, j, p) for p, _ in candidates[f]]
            for j, f in enumerate(fingers)
        ]
        # a term no choice changes (a finger with one candidate; a group whose members before
        # it have one each) is left out of the score: it would only cap it, and tie choices
        # that differ in the terms the plan does change (reported in ``terms`` all the same);
        # with no choice at all every term counts
        free = [len(candidates[f]) > 1 for f in fingers]
        if not any(free):
            free = [True] * len(fingers)
        combos = sorted(
            itertools.product(*(range(len(candidates[f])) for f in fingers)),
            key=lambda c: -min((margins[j][i] for j, i in enumerate(c) if free[j]), default=np.inf),
        )
        cache: dict = {}
        best, best_terms, best_combo, evaluated = -np.inf, None, None, 0
        for combo in combos:
            scored = [margins[j][i] for j, i in enumerate(combo) if free[j]]
            bound = min(scored, default=np.inf)
            if bound <= best:
                break  # sorted: no later combination can do better
            terms = {
                f"margin {f}": margins[j][i]
                for j, (f, i) in enumerate(zip(fingers, combo, strict=True))
            }
            score = bound
            for k in range(1, len(fingers)):
                # the members that regrasped before state k (fingers[0 .. k-1]) set its group
                key = (k, combo[:k])
                if key not in cache:
                    pts = {fingers[j]: candidates[fingers[j]][combo[j]] for j in range(k)}
                    cache[key] = self.group_terms(state, schedule, k, pts)
                slack = min(cache[key])
                terms[f"friction state {fingers[k]}"] = slack
                if any(free[:k]):
                    score = min(score, slack)
                if score <= best:
                    break
            evaluated += 1
            if score > best:
                best, best_terms, best_combo = score, terms, combo
        chosen = {f: candidates[f][i] for f, i in zip(fingers, best_combo, strict=True)}
        return RegraspPlan(
            {f: np.asarray(c[0], float) for f, c in chosen.items()},
            {f: np.asarray(c[1], float) for f, c in chosen.items()},
            dict(zip(fingers, best_combo, strict=True)),
            float(best),
            best_terms,
            evaluated,
            len(cache),
        )


def candidate_points(patch, centre_object, radius: float, ring: int = 6) -> list:
    """Candidate regrasp points on a fitted surface patch
    (:class:`handctl.planning.surface.SurfacePatch` in the object frame): the foot of
    ``centre_object`` (3,) [m] and ``ring`` points at ``radius`` [m] around it in the patch's
    tangent plane, each with the patch's normal there; a list of (p_object (3,) [m],
    n_object (3,))."""
    c = patch.local(np.asarray(centre_object, float)[None])[0, :2]
    a = 2 * np.pi * np.arange(ring) / max(ring, 1)
    uv = np.vstack([c, c + radius * np.column_stack([np.cos(a), np.sin(a)])])
    return list(zip(patch.point(uv), patch.normal(uv), strict=True))
