"""The object's motion over the last period as the fingertips that hold it measure it."""

from __future__ import annotations

import numpy as np

from handctl.controller import kernels


def rigid_fit(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The rigid motion (4, 4) that best maps points ``P`` (k, 3) onto ``Q`` (k, 3), k >= 3,
    in least squares (Kabsch: the SVD of the centred cross-covariance, no reflection)."""
    k = len(P)
    p_mean = np.add.reduce(P, axis=0) / k
    q_mean = np.add.reduce(Q, axis=0) / k
    U, _, Vt = np.linalg.svd((P - p_mean).T @ (Q - q_mean))
    R = Vt.T @ U.T
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) < 0:
        Vt[2] = -Vt[2]  # the nearest rotation, not a reflection
        R = Vt.T @ U.T
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = q_mean - R @ p_mean
    return M


class HeldContactMotion:
    """The object's motion over the last period as the fingertips that hold it measure it.

    Where a fingertip holds the object without slipping, the object's point at the contact
    moves with the fingertip's material point there, in the contact's tangent plane; along the
    normal the fingertip also presses in or backs off (force control), which is no motion of
    the object. The joint encoders place the fingertips precisely. So the last period's contact
    points, carried with their fingertips' motion, are compared in their tangent planes only:
    three contacts give the six equations of the object's rigid motion (world frame), solved in
    least squares in the linear form of the Cayley parameters, exact for a rigid motion:
    ``d = w + g x s`` with ``d`` the carried point's displacement, ``s`` the sum of its positions
    before and after about the contacts' centroid, ``R = (I - [g])^-1 (I + [g])``.

    max_step: the motion over one period beyond which the fit is refused (a degenerate or
        sliding hold), translation [m] and rotation [rad].
    """

    def __init__(self, max_step: tuple[float, float] = (0.005, 0.05)):
        self.max_step = max_step
        self._max_step = np.asarray(max_step, dtype=float)
        self._tips_prev: np.ndarray | None = None

    def reset(self) -> None:
        self._tips_prev = None

    def update(
        self,
        tips: np.ndarray,
        p_world_prev: np.ndarray,
        n_world_prev: np.ndarray,
        held: np.ndarray,
    ):
        """The motion (4, 4) over the last period, or None (fewer than 3 holding contacts, or
        no plausible rigid motion fits them).

        tips: fingertip transforms now (nf, 4, 4) (``T_world_tip``).
        p_world_prev, n_world_prev: the contact estimates of the last period (nf, 3) [m], unit.
        held: (nf,) bool, the fingers that held the object over the whole period.

        The fit is one compiled kernel
        (:func:`handctl.controller.kernels.held_contact_motion`: the normal equations of the
        tangent-plane least squares, their solution, its motion)."""
        tips_prev, self._tips_prev = self._tips_prev, np.array(tips, dtype=float)
        if tips_prev is None:
            return None
        M = np.empty((4, 4))
        if not kernels.held_contact_motion(
            tips_prev,
            self._tips_prev,
            np.asarray(p_world_prev, dtype=float),
            np.asarray(n_world_prev, dtype=float),
            np.asarray(held, dtype=bool),
            self._max_step,
            M,
        ):
            return None
        return M
