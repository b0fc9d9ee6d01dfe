"""Pose tracking (Fig. 2): the object pose the controller believes, each cycle.

The tracked pose goes through the pose filter (:mod:`handctl.controller.pose`), which predicts
the object's motion over the last period: as the holding fingertips measured it
(:class:`~handctl.controller.held_motion.HeldContactMotion`, ``pose_prediction="fingers"``),
else as the feedforward commanded it (the target's motion).
"""

from __future__ import annotations

import numpy as np

from handctl.controller import kernels
from handctl.controller.estimation import EstimatorParams
from handctl.controller.held_motion import HeldContactMotion
from handctl.controller.pose import PoseFilter, make_pose_filter

_EYE4 = np.eye(4)


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4, 4)."""
    out = _EYE4.copy()
    R = T[:3, :3].T
    out[:3, :3] = R
    out[:3, 3] = -R @ T[:3, 3]
    return out


class PoseTracking:
    """The pose filter and what it predicts with.

    nf: number of fingers. dt: control period [s]. params: the filters' parameters.

    ``filter``: the pose filter (``T``: the estimate (4, 4), None before the first reading);
    ``held_motion``: the fingertips' fit; ``T_prev``: the estimate before the last update (None
    if there was none), which the law's damping differentiates.
    """

    def __init__(self, nf: int, dt: float, params: EstimatorParams):
        self.params = params
        self.filter = make_pose_filter(dt, params)
        self._predicts = not isinstance(self.filter, PoseFilter)  # the low-pass takes no motion
        self.held_motion = HeldContactMotion()
        self.T_prev: np.ndarray | None = None
        self._touching_prev = np.zeros(nf, dtype=bool)  # reported and believed, last cycle

    def reset(self) -> None:
        self.filter.reset()
        self.held_motion.reset()
        self._touching_prev[:] = False

    def update(
        self,
        T_meas: np.ndarray,
        tips: np.ndarray,
        p_world_prev: np.ndarray,
        n_world_prev: np.ndarray,
        in_contact: np.ndarray,
        valid: np.ndarray,
        roles: np.ndarray,
        T_target: np.ndarray | None,
        T_target_prev: np.ndarray | None,
    ) -> np.ndarray:
        """The estimate (4, 4) after the tracked pose ``T_meas`` (4, 4).

        tips: the fingertip transforms now (nf, 4, 4); p_world_prev, n_world_prev: the contact
        estimates of the last cycle (nf, 3); in_contact: this cycle's tactile flags, valid: the
        contacts' validity after this cycle's estimate (nf,); roles (nf,); the target now and a
        cycle ago (4, 4) (None if unknown).
        """
        T = self.filter.T
        self.T_prev = None if T is None else T.copy()
        motion = self._object_motion(
            tips, p_world_prev, n_world_prev, in_contact, valid, roles, T_target, T_target_prev
        )
        return self.filter.update(T_meas, motion)

    def _object_motion(
        self, tips, p_world_prev, n_world_prev, in_contact, valid, roles, T_target, T_target_prev
    ):
        """The object's motion (4, 4) over the last cycle the filter predicts with; None if
        neither the fingertips' nor the target's is known, or the filter takes no motion."""
        # passive, and touching (reported by the tactile sensor and believed) at both ends of
        # the cycle: a bridged dropout's contact estimate is stale
        held_both = np.empty(len(valid), dtype=bool)
        kernels.held_over_period(in_contact, valid, roles, self._touching_prev, held_both)
        motion = None
        if self._predicts:
            if self.params.pose_prediction == "fingers":
                motion = self.held_motion.update(tips, p_world_prev, n_world_prev, held_both)
            if motion is None and T_target is not None and T_target_prev is not None:
                motion = T_target @ rigid_inverse(T_target_prev)
        return motion
