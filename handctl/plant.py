"""The adapter boundary between the controller and the world (a simulator or a real hand).

handctl talks to a hand only through a :class:`Plant`: it reads an :class:`Observation`, the
things a real hand with tactile fingertips and a camera would give (joint angles; per finger:
in contact or not, contact position, contact normal, normal force magnitude; the tracked object
pose), and sends a :class:`Command` (joint position targets). No object shape, no friction
coefficient, no true contact force vector crosses this boundary. What the simulator knows beyond
that is :class:`GroundTruth`, which goes only into logs and the figures that judge the controller.

Conventions: positions [m], angles [rad], forces [N], time [s], everything in the world frame
(the frame the hand is mounted in). Contact normals point from the object towards the finger
(the object's outward surface normal at the contact), so the finger pushes along ``-n``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from handctl.errors import PlantError


@dataclass(frozen=True)
class Observation:
    """What the hand senses at one instant.

    t: time [s].
    q: joint positions (nq,) [rad], in the order of ``Plant.joint_names``.
    dq: joint velocities (nq,) [rad/s].
    fingers: finger names (nf,), the order of the per-finger arrays.
    in_contact: (nf,) bool, the fingertip's tactile sensor reports contact.
    p_world_contact: (nf, 3) [m] contact position (NaN where not in contact).
    n_world_contact: (nf, 3) unit contact normal, object to finger (NaN where not in contact).
    f_normal: (nf,) [N] normal force magnitude (0 where not in contact).
    T_world_object: (4, 4) tracked object pose (vision).
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    fingers: tuple[str, ...]
    in_contact: np.ndarray
    p_world_contact: np.ndarray
    n_world_contact: np.ndarray
    f_normal: np.ndarray
    T_world_object: np.ndarray

    def finger_index(self, finger: str) -> int:
        try:
            return self.fingers.index(finger)
        except ValueError:
            raise PlantError(
                f"unknown finger {finger!r}; fingers: {', '.join(self.fingers)}"
            ) from None

    def is_finite(self) -> bool:
        """True if every reading that should be a number is one (contacts only where in contact)."""
        c = self.in_contact
        return bool(
            np.isfinite(self.t)
            and np.all(np.isfinite(self.q))
            and np.all(np.isfinite(self.dq))
            and np.all(np.isfinite(self.p_world_contact[c]))
            and np.all(np.isfinite(self.n_world_contact[c]))
            and np.all(np.isfinite(self.f_normal))
            and np.all(np.isfinite(self.T_world_object))
        )


@dataclass(frozen=True)
class Command:
    """Joint position targets for every actuated joint.

    q_target: (nq,) [rad], in the order of ``Plant.joint_names``.
    """

    q_target: np.ndarray


@dataclass(frozen=True)
class GroundTruth:
    """What only a simulator knows; for logs and judging, never for control.

    t: time [s].
    T_world_object: (4, 4) true object pose.
    v_world_object: (6,) true object twist [m/s, rad/s] (linear, angular; world frame).
    in_contact: (nf,) bool, fingertip touches the object.
    p_world_contact: (nf, 3) [m] true contact positions (NaN where none).
    f_world_contact: (nf, 3) [N] true contact force on the object (zero where none).
    other_contacts: number of contacts between the object and hand links other than fingertips.
    dropped: the object left the hand (plant-specific criterion, e.g. fell below the palm).
    """

    t: float
    T_world_object: np.ndarray
    v_world_object: np.ndarray
    in_contact: np.ndarray
    p_world_contact: np.ndarray
    f_world_contact: np.ndarray
    other_contacts: int
    dropped: bool
    extra: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Plant(Protocol):
    """A hand with sensors: the one thing the controller talks to.

    joint_names: the order of q in observations and commands.
    fingers: the order of the per-finger arrays of observations.
    control_dt: the control period [s]; :meth:`step` advances the world by this much.
    """

    joint_names: tuple[str, ...]
    fingers: tuple[str, ...]
    control_dt: float

    def reset(self, q: np.ndarray, T_world_object: np.ndarray | None = None, seed: int = 0) -> None:
        """Put the hand at ``q`` [rad] and the object at its pose; reseed the sensor noise."""
        ...

    def observe(self) -> Observation:
        """The sensors' reading now (noise included, if the plant models any)."""
        ...

    def apply(self, command: Command) -> None:
        """Set the joint position targets held from now on."""
        ...

    def step(self) -> None:
        """Advance the world by ``control_dt``."""
        ...

    def freeze_object(self) -> None:
        """Hold the object fixed in the world at its current pose."""
        ...

    def release_object(self) -> None:
        """Let the object move freely again."""
        ...

    def truth(self) -> GroundTruth:
        """The simulator's ground truth (for logs and judging only)."""
        ...


def check_command(
    command: Command, nq: int, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, int]:
    """Validate a command at a plant's boundary.

    Returns (q_target clamped into [lower, upper] (nq,), number of clamped joints). Raises
    :class:`PlantError` for what is not a :class:`Command`, a target that is not numbers, a wrong
    length or a non-finite target, before it reaches a backend.
    """
    if not isinstance(command, Command):
        raise PlantError(f"command must be a handctl.plant.Command, got {type(command).__name__}")
    try:
        q = np.asarray(command.q_target, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PlantError(
            f"command q_target must be ({nq},) numbers [rad], got {type(command.q_target).__name__}"
        ) from exc
    if q.shape != (nq,):
        raise PlantError(f"command q_target must have shape ({nq},), got {q.shape}")
    clamped = np.minimum(np.maximum(q, lower), upper)
    n_clamped = int(np.count_nonzero(clamped != q))
    # a NaN or an infinity is never equal to its clamp: finiteness needs checking only then
    if n_clamped and not np.isfinite(q).all():
        raise PlantError(
            f"command q_target is not finite at indices {np.flatnonzero(~np.isfinite(q))}"
        )
    return clamped, n_clamped
