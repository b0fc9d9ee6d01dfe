"""The error hierarchy of handctl.

Every error raised at a public boundary is a :class:`HandctlError`. A message names the bad value
and, where there is a finite set of valid choices (finger names, frame names, shapes), lists them.
Exceptions of a backend (Pinocchio, OSQP, MuJoCo) are caught and re-raised as ours, with the
backend's text kept in the message and the original exception chained (``raise ... from exc``).
"""

from __future__ import annotations


class HandctlError(Exception):
    """Base class of every error handctl raises on purpose."""


class InputError(HandctlError, ValueError):
    """An argument has the wrong shape, is not finite, or is out of its valid range."""


class ParameterError(InputError):
    """A parameter dataclass field is invalid (negative gain, empty range, ...)."""


class HandModelError(HandctlError):
    """The hand model cannot be built or queried (URDF, description, finger or frame names, q)."""


class GraspError(HandctlError):
    """A grasp measure was asked of contacts it is not defined for."""


class ForcePlanError(HandctlError):
    """A force planner was given bad input or its solver failed unexpectedly."""


class PlantError(HandctlError):
    """A plant (simulator or hardware adapter) was built or commanded wrongly."""


class ControlError(HandctlError):
    """The controller was configured or called wrongly."""


class ExperimentError(HandctlError):
    """An experiment, benchmark or sweep was asked for something it cannot do."""


class OutputError(ExperimentError):
    """A path a command is to write cannot be written, or writing it failed (the message names
    the path and says why)."""
