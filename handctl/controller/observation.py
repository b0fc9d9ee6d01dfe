"""The observation's check at the controller's door: shapes, dtypes, finite readings, a rotation
block in the tracked pose (:func:`checked_observation`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from handctl.controller import kernels
from handctl.plant import Observation

_FLOAT = np.dtype(float)
_BOOL = np.dtype(bool)
_OBSERVATION_ARRAYS = (
    "q",
    "dq",
    "p_world_contact",
    "n_world_contact",
    "f_normal",
    "T_world_object",
)
#: dtype kinds a reading may come in (converted to float64; contact flags to bool): booleans,
#: integers, floats, and objects that numpy can make floats of. Strings and complex numbers are
#: no readings.
_NUMERIC_KINDS = "biufO"


def _as_float_observation(obs: Observation) -> Observation:
    """``obs`` with its readings as float64 arrays and bool contact flags (ValueError,
    TypeError: a reading is not a number)."""
    arrays = {}
    for name in (*_OBSERVATION_ARRAYS, "in_contact"):
        value = getattr(obs, name)
        if value.dtype.kind not in _NUMERIC_KINDS:
            raise TypeError(f"{name} of dtype {value.dtype} is no reading")
        arrays[name] = np.asarray(value, dtype=bool if name == "in_contact" else float)
    return replace(obs, **arrays)


def checked_observation(obs: Observation, nq: int, nf: int) -> Observation | None:
    """``obs`` if its shapes are right, every reading that should be a number is one and the
    tracked pose has a rotation block (:func:`handctl.controller.kernels.observation_ok`: a singular
    rotation would make NaN in the pose filter); readings of other dtypes than float64 (and bool
    contact flags) converted first. None: refused."""
    try:
        q, c, T = obs.q, obs.in_contact, obs.T_world_object
        dq, p, n, f = obs.dq, obs.p_world_contact, obs.n_world_contact, obs.f_normal
        if (
            q.shape != (nq,)
            or dq.shape != (nq,)
            or c.shape != (nf,)
            or p.shape != (nf, 3)
            or n.shape != (nf, 3)
            or f.shape != (nf,)
            or T.shape != (4, 4)
        ):
            return None
        # identity: numpy keeps one instance of each builtin dtype (any other, e.g. a swapped
        # byte order, is converted, which is right for every numeric dtype)
        if not (
            q.dtype is _FLOAT
            and dq.dtype is _FLOAT
            and p.dtype is _FLOAT
            and n.dtype is _FLOAT
            and f.dtype is _FLOAT
            and T.dtype is _FLOAT
            and c.dtype is _BOOL
        ):
            obs = _as_float_observation(obs)
            q, c, T = obs.q, obs.in_contact, obs.T_world_object
            dq, p, n, f = obs.dq, obs.p_world_contact, obs.n_world_contact, obs.f_normal
        if kernels.observation_ok(float(obs.t), q, dq, f, c, p, n, T):
            return obs
        return None
    except (TypeError, ValueError, AttributeError):
        return None


_checked_observation = checked_observation  # the name the controller's module had
