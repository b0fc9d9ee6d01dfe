"""Checks of parameter values at the public boundary, raising our errors with clear messages."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from handctl.controller import kernels
from handctl.errors import ParameterError


def number(owner: str, name: str, value, minimum: float = 0.0, strict: bool = False) -> float:
    """``value`` as a finite float >= ``minimum`` (> if ``strict``), or a ParameterError."""
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ParameterError(f"{owner}.{name} must be a finite number, got {value!r}")
    if value < minimum or (strict and value == minimum):
        op = ">" if strict else ">="
        raise ParameterError(f"{owner}.{name} must be {op} {minimum}, got {value!r}")
    return float(value)


def integer(owner: str, name: str, value, minimum: int = 0) -> int:
    """``value`` as an int >= ``minimum``, or a ParameterError."""
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ParameterError(f"{owner}.{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def vector(owner: str, name: str, value, length: int) -> tuple[float, ...]:
    """``value`` as a tuple of ``length`` finite floats, or a ParameterError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (length,) or not np.all(np.isfinite(arr)):
        raise ParameterError(f"{owner}.{name} must be {length} finite numbers, got {value!r}")
    return tuple(float(v) for v in arr)


def flag(owner: str, name: str, value) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ParameterError(f"{owner}.{name} must be True or False, got {value!r}")
    return bool(value)


def is_rigid(T: np.ndarray, tol: float = 1e-3) -> bool:
    """True if T (4, 4) is a finite rigid transform (rotation block orthonormal, det +1).

    The hot path (every ``set_target``): one compiled check
    (:func:`handctl.controller.kernels.rigid_ok`):
    every entry finite, ``|R R^T - I| < tol`` entry by entry, ``det R > 0``, the last row
    ``0 0 0 1`` within ``tol``."""
    if T.shape != (4, 4):
        return False
    return bool(kernels.rigid_ok(np.asarray(T, dtype=float), float(tol)))
