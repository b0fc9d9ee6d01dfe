"""handctl: in-hand manipulation of unknown objects with a multi-fingered hand.

A controller library implementing grasp point optimisation by online exploration
of an unknown object surface (see ``README.md`` and the paper in the repository's references).
"""

from handctl.errors import (
    ControlError,
    ExperimentError,
    ForcePlanError,
    GraspError,
    HandctlError,
    HandModelError,
    InputError,
    ParameterError,
    PlantError,
)

__version__ = "0.1.0"

__all__ = [
    "ControlError",
    "ExperimentError",
    "ForcePlanError",
    "GraspError",
    "HandModelError",
    "HandctlError",
    "InputError",
    "ParameterError",
    "PlantError",
    "__version__",
]
