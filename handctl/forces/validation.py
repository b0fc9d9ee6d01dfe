"""Validation of the planners' public inputs (shape, finiteness, range, solver names)."""

from __future__ import annotations

import math

import numpy as np

from handctl.errors import ForcePlanError, InputError
from handctl.forces import kernels
from handctl.forces.plan import DAQP_DIRECT, PERSISTENT, PROXQP_DIRECT


class ForcePlanInputError(ForcePlanError, InputError):
    """A force planner got an argument of the wrong shape, non-finite, or out of range."""


# --------------------------------------------------------------------------------------------
# input validation


def _as_array(value, name: str) -> np.ndarray:
    try:
        # C order: the compiled kernels are specialised for contiguous arrays (another layout
        # would compile a new specialisation in the middle of a control cycle)
        return np.asarray(value, dtype=np.float64, order="C")
    except (TypeError, ValueError) as exc:
        raise ForcePlanInputError(
            f"{name} must be a float array; got {type(value).__name__}"
        ) from exc


def _max_abs(arr: np.ndarray) -> float:
    """max |x| over the array (NaN if any entry is NaN), in one compiled pass."""
    return kernels.max_abs(np.ascontiguousarray(arr).reshape(-1))


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not math.isfinite(_max_abs(arr)):
        raise ForcePlanInputError(f"{name} contains NaN or inf: {arr!r}")


def _check_contacts(value, name: str = "p_world_contact") -> np.ndarray:
    arr = _as_array(value, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ForcePlanInputError(f"{name} must have shape (nc, 3); got shape {arr.shape}")
    _check_finite(arr, name)
    return arr


#: Largest contact or reference coordinate accepted [m]. Far beyond any hand (a position this
#: large is a unit or frame error), and far enough below float64's range (1e308) that squared
#: distances and the QP data built from them stay finite.
MAX_POSITION = 1e6


def _check_positions(value, name: str = "p_world_contact", shape: tuple | None = None):
    """Finite positions (nc, 3) (or ``shape``) [m], each coordinate within MAX_POSITION."""
    arr = _as_array(value, name)
    if shape is None:
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ForcePlanInputError(f"{name} must have shape (nc, 3); got shape {arr.shape}")
    elif arr.shape != (shape[0],):
        raise ForcePlanInputError(f"{name} must have shape ({shape[0]},); got shape {arr.shape}")
    largest = _max_abs(arr)
    if not math.isfinite(largest):
        raise ForcePlanInputError(f"{name} contains NaN or inf: {arr!r}")
    if largest > MAX_POSITION:
        raise ForcePlanInputError(
            f"{name} has a coordinate beyond {MAX_POSITION:g} m (max |x| = "
            f"{largest:.3g} m): positions must be in metres, near the hand"
        )
    return arr


def _check_vector(value, name: str, size: int) -> np.ndarray:
    arr = _as_array(value, name)
    if arr.shape != (size,):
        raise ForcePlanInputError(f"{name} must have shape ({size},); got shape {arr.shape}")
    _check_finite(arr, name)
    return arr


def _check_normals(value, nc: int) -> np.ndarray:
    arr = _as_array(value, "n_world_contact")
    if arr.shape != (nc, 3):
        raise ForcePlanInputError(
            f"n_world_contact must have shape ({nc}, 3) like p_world_contact; got shape {arr.shape}"
        )
    _check_finite(arr, "n_world_contact")
    if kernels.first_non_unit_row(np.ascontiguousarray(arr), 1e-6) >= 0:
        norms = np.sqrt(np.einsum("ij,ij->i", arr, arr))
        bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-6)
        raise ForcePlanInputError(
            f"n_world_contact rows must be unit vectors; rows {bad.tolist()} have norms "
            f"{norms[bad].tolist()}"
        )
    return arr


def _check_passive(value, nc: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.shape != (nc,) or arr.dtype != np.bool_:
        raise ForcePlanInputError(
            f"passive must be a bool array of shape ({nc},); got dtype {arr.dtype}, "
            f"shape {arr.shape}"
        )
    return arr


def _check_solver(solver: str, extra: tuple[str, ...] = ()) -> str:
    import qpsolvers

    valid = (PERSISTENT, *extra, *qpsolvers.available_solvers)
    if solver == DAQP_DIRECT and "daqp" not in qpsolvers.available_solvers:
        raise ForcePlanInputError("solver 'daqp-direct' needs the daqp package (pip install daqp)")
    if solver == PROXQP_DIRECT and "proxqp" not in qpsolvers.available_solvers:
        raise ForcePlanInputError(
            "solver 'proxqp-direct' needs the proxsuite package (pip install 'handctl[bench]')"
        )
    if solver not in valid:
        raise ForcePlanInputError(f"solver must be one of {', '.join(valid)}; got {solver!r}")
    return solver
