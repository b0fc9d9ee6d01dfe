"""After the contact estimate: which fingers hold, are engaged, are planned (Fig. 2, between
contact estimation and the force plan).

A finger holds or seeks if its role is passive or active; it is engaged if its contact is
believed (``ContactEstimator.valid``). The engaged passive fingers are the force planner's
contacts; the fingers that hold or seek get a contact Jacobian, at the contact if it is known,
else at the pad centre (:func:`handctl.controller.kernels.contact_sets`).
"""

from __future__ import annotations

import numpy as np

from handctl.controller import kernels
from handctl.controller.estimation import ContactEstimator


class ContactSets:
    """The sets of one cycle and the set-points they start the force plan with.

    nf: number of fingers.

    After :meth:`update`: ``k`` fingers hold or seek (``held_rows[:k]``, their Jacobian points
    ``points[:k]`` (k, 3) [m]); ``m`` passive engaged fingers (``passive[:m]``, their contact
    points ``passive_points[:m]``, a new array each cycle: the planner may keep its input);
    ``n_engaged`` engaged fingers, ``engaged`` (nf,) bool now and ``engaged_prev`` a cycle ago;
    ``f_planned`` (nf,) [N] and ``directions`` (nf, 3) (into the object): the active finger's
    light touch along its normal, zero elsewhere, which the force plan completes.
    """

    def __init__(self, nf: int):
        self.nf = nf
        self.held_rows = np.zeros(nf, dtype=np.int64)
        self.points = np.zeros((nf, 3))
        self.passive = np.zeros(nf, dtype=np.int64)
        self.passive_points = np.zeros((nf, 3))
        self.engaged = np.zeros(nf, dtype=bool)
        self.engaged_prev = np.zeros(nf, dtype=bool)
        self.f_planned = np.zeros(nf)
        self.directions = np.zeros((nf, 3))
        self.k = self.m = self.n_engaged = 0

    def update(
        self,
        roles: np.ndarray,
        est: ContactEstimator,
        centres: np.ndarray,
        active_force: float,
    ) -> int:
        """The sets after this cycle's contact estimate ``est``; ``roles`` (nf,), ``centres``
        the pad centres (nf, 3) [m], ``active_force`` the active finger's force [N]. Returns the
        number of held contacts lost now."""
        # two masks in turn: last cycle's engaged fingers, and this cycle's (written now)
        self.engaged, self.engaged_prev = self.engaged_prev, self.engaged
        self.passive_points = np.empty((self.nf, 3))
        self.k, self.m, self.n_engaged, lost = kernels.contact_sets(
            roles,
            est.was_valid,
            est.valid,
            est.p_world,
            est.n_world,
            centres,
            active_force,
            self.held_rows,
            self.points,
            self.passive,
            self.passive_points,
            self.engaged,
            self.f_planned,
            self.directions,
        )
        return int(lost)

    @property
    def held(self) -> np.ndarray:
        """The fingers that hold or seek (k,), in order."""
        return self.held_rows[: self.k]
