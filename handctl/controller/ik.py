"""The inverse kinematics (Fig. 2): joint targets that realise the contact displacements.

Per finger that holds or seeks, damped least squares on its contact Jacobian, a joint the step
would drive past its limit left out and the finger solved again, the posture pull towards the
rest posture in the null space, each joint step clipped
(:func:`handctl.controller.kernels.inverse_kinematics`). The joints are position servos, so the
targets integrate: every cycle they move by the step that realises the displacement.

Coupled mode (a hand with coupled joints, ``HandModel.coupled``): the IK solves over the
actuated coordinates ``q_a`` (``q = C q_a + q0``), with the contact Jacobians through ``C`` and
the actuated limits; the commands stay full q vectors, exactly on the coupling.
"""

from __future__ import annotations

import numpy as np

from handctl.controller import kernels
from handctl.controller.params import ControlParams
from handctl.model.hand import HandModel


class InverseKinematics:
    """The joint targets and the step that moves them.

    hand: the hand model; params: the controller's (``ik_damping``, ``posture_gain``,
    ``max_joint_step``, ``ik_joint_limits``); dt: control period [s]; q_rest: the rest posture
    (nq,) [rad] the null space pulls towards.

    State: ``q_cmd`` (nq,) [rad] the joint targets (None before :meth:`reset`; may be replaced
    from outside), ``q_rest``.
    """

    def __init__(self, hand: HandModel, params: ControlParams, dt: float, q_rest: np.ndarray):
        self.hand = hand
        self.q_cmd: np.ndarray | None = None
        self.q_rest = q_rest
        self.coupled = hand.coupled
        self._q_a: np.ndarray | None = None  # the commanded q_a (coupled mode) ...
        self._q_a_of: np.ndarray | None = None  # ... and the q_cmd it gave
        if self.coupled:
            self._index = hand.finger_a_index
            self.lower, self.upper = hand.lower_a, hand.upper_a
        else:
            self._index = hand.finger_v_index
            self.lower, self.upper = hand.lower, hand.upper
        self._gains = np.array(
            [
                params.ik_damping**2,
                params.posture_gain * dt,
                params.max_joint_step,
                1.0 if params.ik_joint_limits else 0.0,
            ]
        )

    def reset(self, q_cmd: np.ndarray) -> None:
        """Start from joint targets ``q_cmd`` (nq,) [rad] (in coupled mode: the nearest the
        coupled hand can take)."""
        if self.coupled:
            self._q_a = np.clip(self.hand.actuated_q(q_cmd), self.lower, self.upper)
            self.q_cmd = self._q_a_of = self.hand.full_q(self._q_a)
        else:
            self.q_cmd = self.hand.clamp(q_cmd)

    @property
    def q_rest_a(self) -> np.ndarray:
        """The rest posture's actuated coordinates (coupled mode), cached per q_rest."""
        if getattr(self, "_rest_a_of", None) is not self.q_rest:
            self._rest_a = self.hand.actuated_q(self.q_rest)
            self._rest_a_of = self.q_rest
        return self._rest_a

    @property
    def q_cmd_a(self) -> np.ndarray:
        """The commanded actuated coordinates (coupled mode): the IK's own, or, if ``q_cmd`` was
        replaced from outside since, the nearest to it within the actuated limits."""
        if self._q_a_of is not self.q_cmd:
            self._q_a = np.clip(self.hand.actuated_q(self.q_cmd), self.lower, self.upper)
            self._q_a_of = self.q_cmd
        assert self._q_a is not None
        return self._q_a

    def solve(self, rows: np.ndarray, dp: np.ndarray, J: np.ndarray) -> None:
        """Joint targets moved by the steps that realise the contact displacements ``dp``
        (nf, 3) [m] of the fingers ``rows`` (k,).

        J: their contact Jacobians (k, 3, w) (layout of ``HandConfiguration.contact_jacobians``;
        in coupled mode through C, (k, 3, wa), and the step is taken over q_a).
        """
        q_ik, rest = (self.q_cmd_a, self.q_rest_a) if self.coupled else (self.q_cmd, self.q_rest)
        q_new = np.empty(q_ik.shape[0])
        kernels.inverse_kinematics(
            rows, dp, J, self._index, q_ik, rest, self.lower, self.upper, self._gains, q_new
        )
        if self.coupled:
            self._q_a = q_new
            self.q_cmd = self._q_a_of = self.hand.full_q(q_new)
        else:
            self.q_cmd = q_new
