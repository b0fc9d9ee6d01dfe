"""Compiled kernels of the control cycle: the per-finger passes over small preallocated arrays.

A hand has a handful of fingers, so every numpy call on a (nf, 3) array costs about as much as
the arithmetic of all fingers; in plain Python floats the interpreter's cost per operation is what
remains. These functions are compiled once by numba (``njit(cache=True)``: the machine code is
cached on disk, so only the first run on a machine pays the compilation) and run the per-finger
loops at the speed of C. Python only orchestrates: Pinocchio computes the kinematics, the force
planner its plan, and these kernels the rest of the cycle.

Numerics. Each kernel is written as the equation it implements (plain loops over the fingers
and the three axes), and is the one implementation of its computation: the tests check it
against a numpy expression of the math, finite differences and known answers, to round-off
(1e-9), not to the bits of one CPU. No ``fastmath``: the compiled loops keep IEEE semantics (NaN
propagates, sums are taken in the order written), so an outcome never hinges on how a BLAS
kernel of the day orders its sums.

Clips follow ``np.minimum``/``np.maximum``: a NaN passes through (:func:`_np_max`,
:func:`_np_min`), so a fault upstream stays visible instead of being clipped into a number.

A kernel writes only the outputs its docstring names (arrays the caller passes for them, or
state it says it updates in place) and leaves its other arguments untouched (callers, e.g. the
episode's log, may hold the arrays of the previous cycle).

One module a stage of the cycle (the package re-exports every kernel under
``handctl.controller.kernels``): :mod:`.checks` (the observation's), :mod:`.contacts` (contact
estimation and who holds), :mod:`.pose` (pose tracking), :mod:`.plan` (the force plan's
set-points, the handoff), :mod:`.law` (the composite position/force law), :mod:`.ik` (the
inverse kinematics); :mod:`.linalg` holds the small algebra they share. Beside the cycle,
:mod:`.chain` holds the finger gait's hold prediction (a finger chain's kinematics and IK
steps along a path), which shares that algebra; it is imported from there, not re-exported
here, so the controller does not load it.
"""

from __future__ import annotations

from handctl.controller.kernels.checks import observation_ok, rigid_ok, rotation_ok
from handctl.controller.kernels.contacts import contact_sets, update_contacts
from handctl.controller.kernels.ik import _damped_pinv, inverse_kinematics
from handctl.controller.kernels.law import (
    CONTROL_GAINS,
    _contact_motion,
    control_law,
    lead_motion,
    pose_error,
    target_motion,
)
from handctl.controller.kernels.linalg import (
    _dot3,
    _inverse3,
    _matmul3,
    _matmul4,
    _np_max,
    _np_min,
    _rigid_inverse,
    exp3,
    exp6,
    log3,
    log6,
    solve,
)
from handctl.controller.kernels.plan import apply_plan, blend_handoff, handoff_points
from handctl.controller.kernels.pose import (
    held_contact_finish,
    held_contact_motion,
    held_contact_system,
    held_over_period,
    kalman_correct,
    kalman_predict,
    kalman_update,
)

__all__ = [
    "CONTROL_GAINS",
    "_contact_motion",
    "_damped_pinv",
    "_dot3",
    "_inverse3",
    "_matmul3",
    "_matmul4",
    "_np_max",
    "_np_min",
    "_rigid_inverse",
    "apply_plan",
    "blend_handoff",
    "contact_sets",
    "exp3",
    "exp6",
    "control_law",
    "handoff_points",
    "held_contact_finish",
    "held_contact_motion",
    "held_contact_system",
    "held_over_period",
    "inverse_kinematics",
    "kalman_correct",
    "kalman_predict",
    "kalman_update",
    "lead_motion",
    "log3",
    "log6",
    "observation_ok",
    "pose_error",
    "rigid_ok",
    "rotation_ok",
    "solve",
    "target_motion",
    "update_contacts",
]
