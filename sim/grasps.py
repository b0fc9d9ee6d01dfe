"""Grasp postures for scenes, tests and benchmarks: joint angles that put fingertips on an object.

:func:`find_grasp` solves, with Pinocchio kinematics only (no simulator), for q such that the
pad spheres of the chosen fingers touch the object's analytic surface with a small squeeze, and
the other fingers stay open. It is a scene-setting tool (where the paper "assumes the object is
located in a suitable pose relative to the hand and desired grasp points are known"), not part of
the controller.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from handctl.errors import PlantError
from handctl.model.hand import HandModel

from .objects import ObjectSpec, surface_query
from .scene import SimHandSpec, sim_hand_spec

#: Where along the distal phalanx (0: pad centre, 1: distal joint) the side is checked.
_BACK_SAMPLES = (1.0,)


@dataclass(frozen=True)
class Grasp:
    """A grasp posture.

    q: (nq,) [rad] joint angles.
    T_world_object: (4, 4) object pose it was solved for.
    fingers: the fingers that touch.
    gap: (len(fingers),) [m] signed distance of each pad sphere to the surface (negative: the
        pad presses in by that much).
    """

    q: np.ndarray
    T_world_object: np.ndarray
    fingers: tuple[str, ...]
    gap: np.ndarray


def default_object_pose(hand: HandModel, hand_spec: SimHandSpec | None = None) -> np.ndarray:
    """``T_world_object`` (4, 4) of the default scene: object centre at the hand spec's
    ``object_position_base`` (mapped through the mount), axes aligned with the world."""
    spec = sim_hand_spec(hand) if hand_spec is None else hand_spec
    T = np.eye(4)
    if spec.object_position_base is not None:
        p_base = np.asarray(spec.object_position_base, float)
        T[:3, 3] = hand.T_world_base.act(p_base)
    else:
        fingers = spec.grasp_fingers or hand.finger_names
        tips = hand.configuration(hand.neutral()).tip_positions()
        T[:3, 3] = tips[hand.finger_indices(fingers)].mean(axis=0)
    return T


def find_grasp(
    hand: HandModel,
    obj: ObjectSpec,
    T_world_object: np.ndarray,
    fingers: Sequence[str] | None = None,
    squeeze: float = 0.0005,
    q0: np.ndarray | None = None,
    regularization: float = 1e-6,
    iterations: int = 200,
    hand_spec: SimHandSpec | None = None,
    starts: int = 8,
) -> Grasp:
    """Joint angles that put the pads of ``fingers`` on the object, pressed in by ``squeeze``.

    hand: the (mounted) hand model. obj, T_world_object: the object and its pose.
    fingers: touching fingers (the hand spec's ``grasp_fingers`` by default). The other fingers
        are put straight (their joints at the range value nearest 0), away from the object.
    squeeze: [m] how far each pad sphere sinks into the surface.
    q0: start (the middle of the joint ranges if None). regularization: weight of |q - q0|^2.
    starts: attempts: from q0, then from seeded random postures (deterministic).
    Damped Gauss-Newton on the pad-to-surface distances, projected onto the joint limits.
    """
    rng = np.random.default_rng(0)
    error = None
    for attempt in range(max(1, starts)):
        q_start = q0 if attempt == 0 else hand.random_q(rng, margin=0.1)
        try:
            return _solve(
                hand,
                obj,
                T_world_object,
                fingers,
                squeeze,
                q_start,
                regularization,
                iterations,
                hand_spec,
            )
        except PlantError as exc:
            error = exc
    raise error


def _solve(
    hand, obj, T_world_object, fingers, squeeze, q0, regularization, iterations, hand_spec
) -> Grasp:
    spec = sim_hand_spec(hand) if hand_spec is None else hand_spec
    fingers = tuple(fingers or spec.grasp_fingers or hand.finger_names)
    rows = hand.finger_indices(fingers)
    T = np.asarray(T_world_object, float)
    R, p0 = T[:3, :3], T[:3, 3]
    q_ref = hand.neutral() if q0 is None else hand.clamp(q0)
    q = q_ref.copy()
    # Open fingers: straight, out of the way.
    touching = set()
    for f in fingers:
        touching.update(hand.finger_joint_indices(f).tolist())
    open_joints = np.array([i for i in range(hand.nq) if i not in touching], dtype=np.intp)
    q[open_joints] = np.clip(0.0, hand.lower[open_joints], hand.upper[open_joints])
    q_ref = q.copy()
    cols = np.array(sorted(touching), dtype=np.intp)
    target = hand.tip_radii[rows] - squeeze
    # The distal phalanx behind the pad (points between the pad centre and the distal joint)
    # must not sink in deeper than the pad: otherwise a curled finger touches with its side.
    distal_joints = [hand.model.frames[int(hand.tip_frame_ids[i])].parentJoint for i in rows]
    conf = hand.configuration(q)
    lam = regularization
    for _ in range(iterations):
        conf.update(q)
        tips = conf.tip_positions()[rows]
        backs = np.array([conf.data.oMi[j].translation for j in distal_joints])
        points = np.concatenate([tips] + [tips + s * (backs - tips) for s in _BACK_SAMPLES])
        dist, _, n_obj = surface_query(obj, (points - p0) @ R)
        n = n_obj @ R.T
        k_rows = np.tile(np.arange(len(rows)), 1 + len(_BACK_SAMPLES))
        r = dist - target[k_rows]
        r[len(rows) :] = np.minimum(r[len(rows) :], 0.0)  # one-sided: only penetration counts
        active = np.flatnonzero((np.arange(len(r)) < len(rows)) | (r < 0))
        if np.max(np.abs(r)) < 1e-7:
            break
        A = np.zeros((len(active), hand.nv))
        for a, k in enumerate(active):
            finger = fingers[k_rows[k]]
            A[a] = n[k] @ conf.point_jacobian(finger, points[k])
        A = A[:, cols]
        ra = r[active]
        e = (q - q_ref)[cols]
        # Levenberg-Marquardt step (damping mu on dq) with a weak pull towards q_ref.
        mu = 1e-6 + float(ra @ ra)
        H = A.T @ A + (lam + mu) * np.eye(len(cols))
        g = A.T @ ra + lam * e
        dq = -np.linalg.solve(H, g)
        step = np.max(np.abs(dq))
        if step > 0.2:
            dq *= 0.2 / step
        q[cols] = np.clip(q[cols] + dq, hand.lower[cols], hand.upper[cols])
    conf.update(q)
    tips = conf.tip_positions()[rows]
    dist, _, _ = surface_query(obj, (tips - p0) @ R)
    gap = dist - hand.tip_radii[rows]
    if np.max(np.abs(gap + squeeze)) > 1e-4 or np.min(r) < -1e-4:
        raise PlantError(
            f"no grasp found for fingers {fingers} on the {obj.shape} at {np.round(p0, 4)}: "
            f"pad gaps {np.round(gap * 1e3, 2)} mm (move the object or pick other fingers)"
        )
    return Grasp(q, T.copy(), fingers, gap)
