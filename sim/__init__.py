"""Plants behind the :class:`handctl.plant.Plant` boundary: MuJoCo and a geometric quasi-static one.

Swap backends with one argument::

    from handctl.sim import make_plant
    plant = make_plant("mujoco", hand="shadow")      # or "geometric"
    plant.reset(q0, seed=1)

See sim/README.md for the physics settings, the noise model, the mount and bringing your own hand.
"""

from __future__ import annotations

from typing import Any

from handctl.errors import PlantError
from handctl.hand import HandModel

from .geometric import GeometricPlant
from .grasps import Grasp, default_object_pose, find_grasp
from .mujoco_plant import MujocoPlant
from .objects import SHAPES, ObjectSpec
from .scene import SIM_HANDS, MujocoSettings, SimHandSpec, default_mount, mounted_hand
from .sensing import Dropout, SensingFaults, SensorNoise

BACKENDS = {"mujoco": MujocoPlant, "geometric": GeometricPlant}

__all__ = [
    "BACKENDS",
    "SHAPES",
    "SIM_HANDS",
    "Dropout",
    "GeometricPlant",
    "Grasp",
    "MujocoPlant",
    "MujocoSettings",
    "ObjectSpec",
    "SensingFaults",
    "SensorNoise",
    "SimHandSpec",
    "default_mount",
    "default_object_pose",
    "find_grasp",
    "make_plant",
    "mounted_hand",
]


def make_plant(
    backend: str = "mujoco",
    hand: str | HandModel = "shadow",
    object: ObjectSpec | None = None,  # noqa: A002 - the brief's keyword
    noise: SensorNoise | None = None,
    **kwargs: Any,
) -> MujocoPlant | GeometricPlant:
    """A plant of the named backend (``"mujoco"`` or ``"geometric"``).

    hand: a shipped hand's name (built with :func:`default_mount`) or a mounted HandModel.
    object: the object (the 5 cm sphere by default). noise: the sensor noise (the paper's by
    default). Other keyword arguments go to the backend's constructor (``faults``,
    ``control_dt``, ``settings`` / ``stiffness``, ...).
    """
    if backend not in BACKENDS:
        raise PlantError(f"unknown plant backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if isinstance(hand, str):
        hand = mounted_hand(hand)
    return BACKENDS[backend](hand, object, noise=noise, **kwargs)
