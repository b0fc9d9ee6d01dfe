"""handctl: in-hand manipulation of unknown objects with a multi-fingered hand.

A controller library implementing grasp point optimisation by online exploration of an unknown
object surface (see ``README.md`` and the paper in the repository's references). The public
API, ``import handctl as hc``:

hands
    :func:`mounted_hand` (a shipped hand on the simulator's default palm-down mount),
    :func:`load_hand` (a shipped hand, ``"shadow"`` or ``"allegro"``, anywhere),
    :class:`HandModel`, :class:`HandConfiguration`; :func:`synthesize_sphere_grasp`,
    :class:`SphereGrasp`, :class:`GraspSynthesisParams` (the initial grasp).
controller
    :class:`LocalManipulationController`, :class:`ControlParams`,
    :class:`EstimatorParams`, :class:`SlipParams` (slip seen and answered);
    :class:`ClosingGrasp`, :class:`ClosingParams` (a grasp that closes onto the object).
force planners
    :class:`CentroidForcePlanner` (the paper's), :class:`FrictionConePlanner`,
    :class:`CentroidParams`, :class:`FrictionConeParams`, :class:`OSQPSettings`,
    :class:`ForcePlan`.
exploration
    :class:`SurfaceExplorer` (Algorithm 1 or windowed least squares),
    :class:`ExplorationParams`, the objectives :class:`ManipulabilityObjective`,
    :class:`StabilityObjective`, :class:`HierarchicalObjective`,
    :class:`SuperpositionObjective`.
finger gait
    :class:`FingerGait`, :class:`GaitParams`.
plants
    :class:`Plant` (the protocol), :class:`Observation`, :class:`Command`,
    :func:`make_plant` (``"mujoco"`` or ``"geometric"``); :class:`Episode` (closed loop of a
    controller, a plant and a schedule, with the per-cycle log).
errors
    :class:`HandctlError` and its subclasses.

Names are imported on first use, so ``import handctl`` is cheap and the controller never
imports MuJoCo unless a plant is asked for.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from handctl import _moved  # noqa: F401 - the modules' old names
from handctl.errors import (
    ControlError,
    ExperimentError,
    ForcePlanError,
    GraspError,
    HandctlError,
    HandModelError,
    InputError,
    OutputError,
    ParameterError,
    PlantError,
)

__version__ = "0.3.0"

if TYPE_CHECKING:  # what the lazy names below are, for type checkers and editors
    # (``X as X``: re-exported, the public API)
    from handctl.controller.control import ControlParams as ControlParams
    from handctl.controller.control import (
        LocalManipulationController as LocalManipulationController,
    )
    from handctl.controller.estimation import (
        EstimatorParams as EstimatorParams,
    )
    from handctl.controller.slip import (
        SlipParams as SlipParams,
    )
    from handctl.forces import CentroidForcePlanner as CentroidForcePlanner
    from handctl.forces import CentroidParams as CentroidParams
    from handctl.forces import ForcePlan as ForcePlan
    from handctl.forces import FrictionConeParams as FrictionConeParams
    from handctl.forces import FrictionConePlanner as FrictionConePlanner
    from handctl.forces import OSQPSettings as OSQPSettings
    from handctl.model.hand import HandConfiguration as HandConfiguration
    from handctl.model.hand import HandModel as HandModel
    from handctl.model.hand import load_hand as load_hand
    from handctl.model.synthesis import GraspSynthesisParams as GraspSynthesisParams
    from handctl.model.synthesis import SphereGrasp as SphereGrasp
    from handctl.model.synthesis import synthesize_sphere_grasp as synthesize_sphere_grasp
    from handctl.planning.closing import ClosingGrasp as ClosingGrasp
    from handctl.planning.closing import ClosingParams as ClosingParams
    from handctl.planning.exploration import ExplorationParams as ExplorationParams
    from handctl.planning.exploration import HierarchicalObjective as HierarchicalObjective
    from handctl.planning.exploration import ManipulabilityObjective as ManipulabilityObjective
    from handctl.planning.exploration import StabilityObjective as StabilityObjective
    from handctl.planning.exploration import SuperpositionObjective as SuperpositionObjective
    from handctl.planning.exploration import SurfaceExplorer as SurfaceExplorer
    from handctl.planning.gait import FingerGait as FingerGait
    from handctl.planning.gait import GaitParams as GaitParams
    from handctl.plant import Command as Command
    from handctl.plant import Observation as Observation
    from handctl.plant import Plant as Plant
    from handctl.run.episode import (
        Episode as Episode,
    )
    from handctl.sim import (
        make_plant as make_plant,
    )
    from handctl.sim.scene import (
        mounted_hand as mounted_hand,
    )


def _source_checkout_path() -> None:
    """In the source checkout, the subpackages ``handctl.sim``, ``handctl.benchmarks`` and
    ``handctl.urdf`` are the folders ``sim/``, ``benchmarks/`` and ``urdf/`` beside ``handctl/``
    (pyproject.toml maps them so; an install puts them inside ``handctl/``). When this package is
    imported from the checkout itself without the install's mapping (``python -m pytest`` or
    ``PYTHONPATH=.`` with a non-editable install), the checkout's root joins ``__path__`` so
    they are found there too."""
    from pathlib import Path

    here = Path(__file__).resolve().parent
    root = here.parent
    if (
        not (here / "sim").is_dir()
        and (root / "pyproject.toml").is_file()
        and (root / "sim" / "__init__.py").is_file()
        and (root / "benchmarks" / "__init__.py").is_file()
    ):
        __path__.append(str(root))


_source_checkout_path()

#: the simulator package (the plants behind :class:`Plant`)
_SIM = "handctl.sim"

#: public name -> module it lives in
_LAZY = {
    # hands and the initial grasp
    "HandModel": "handctl.model.hand",
    "HandConfiguration": "handctl.model.hand",
    "load_hand": "handctl.model.hand",
    "mounted_hand": f"{_SIM}.scene",
    "synthesize_sphere_grasp": "handctl.model.synthesis",
    "SphereGrasp": "handctl.model.synthesis",
    "GraspSynthesisParams": "handctl.model.synthesis",
    # the controller
    "LocalManipulationController": "handctl.controller.control",
    "ControlParams": "handctl.controller.control",
    "EstimatorParams": "handctl.controller.estimation",
    "SlipParams": "handctl.controller.slip",
    "ClosingGrasp": "handctl.planning.closing",
    "ClosingParams": "handctl.planning.closing",
    # force planners
    "CentroidForcePlanner": "handctl.forces",
    "FrictionConePlanner": "handctl.forces",
    "CentroidParams": "handctl.forces",
    "FrictionConeParams": "handctl.forces",
    "OSQPSettings": "handctl.forces",
    "ForcePlan": "handctl.forces",
    # exploration
    "SurfaceExplorer": "handctl.planning.exploration",
    "ExplorationParams": "handctl.planning.exploration",
    "ManipulabilityObjective": "handctl.planning.exploration",
    "StabilityObjective": "handctl.planning.exploration",
    "HierarchicalObjective": "handctl.planning.exploration",
    "SuperpositionObjective": "handctl.planning.exploration",
    # the finger gait
    "FingerGait": "handctl.planning.gait",
    "GaitParams": "handctl.planning.gait",
    # plants and the closed loop
    "Plant": "handctl.plant",
    "Observation": "handctl.plant",
    "Command": "handctl.plant",
    "make_plant": _SIM,
    "Episode": "handctl.run.episode",
}

__all__ = [
    "ControlError",
    "ExperimentError",
    "ForcePlanError",
    "GraspError",
    "HandModelError",
    "HandctlError",
    "InputError",
    "OutputError",
    "ParameterError",
    "PlantError",
    "__version__",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'handctl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
