"""Joint targets to a plant's position servos, the same for every plant that has them (MuJoCo,
the published MJCF, Drake).

A coupled hand's servos take only the actuated coordinates: a joint target is mapped to the
nearest actuated ``q_a`` (within the servos' ranges); a target off the coupling is not reached,
and the plant counts it (``stats["uncoupled_targets"]``, with its largest residual
``stats["coupling_residual_max"]`` [rad]).
"""

from __future__ import annotations

import numpy as np

from handctl.model.hand import HandModel
from handctl.plant import Command, check_command

#: a target further than this off the coupling counts as one the hand cannot follow [rad]
COUPLING_TOLERANCE = 1e-9


def servo_targets(hand: HandModel, q: np.ndarray) -> tuple[np.ndarray, float]:
    """The servo targets (nu,) of joint targets ``q`` (nq,), and how far [rad] the hand they
    reach is from ``q`` (0 without couplings)."""
    if not hand.coupled:
        return q, 0.0
    q_a = np.clip(hand.actuated_q(q), hand.lower_a, hand.upper_a)
    return q_a, float(np.max(np.abs(hand.full_q(q_a) - q)))


def count_uncoupled(stats: dict, residual: float) -> None:
    """Count a target ``residual`` [rad] off the coupling in the plant's ``stats``."""
    if residual > COUPLING_TOLERANCE:
        stats["uncoupled_targets"] += 1
        stats["coupling_residual_max"] = max(stats["coupling_residual_max"], residual)


def servo_command(
    hand: HandModel, command: Command, lower: np.ndarray, upper: np.ndarray, stats: dict
) -> np.ndarray:
    """The servo targets (nu,) of a plant's ``command``: checked and clamped into
    ``[lower, upper]`` (counted in ``stats["clamped_targets"]`` and ``["clamped_commands"]``),
    then mapped onto the servos (:func:`servo_targets`, counted by :func:`count_uncoupled`)."""
    q, clamped = check_command(command, hand.nq, lower, upper)
    if clamped:
        stats["clamped_targets"] += clamped
        stats["clamped_commands"] += 1
    q_servo, residual = servo_targets(hand, q)
    count_uncoupled(stats, residual)
    return q_servo
