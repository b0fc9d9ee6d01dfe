"""Plants behind the :class:`handctl.plant.Plant` boundary: MuJoCo, a geometric quasi-static
one, MuJoCo on the published Shadow Hand MJCF (the ``handctl[published]`` extra), and Drake
on our URDF (the ``handctl[drake]`` extra; pydrake is imported only when a Drake plant is built).

Swap backends with one argument::

    from handctl.sim import make_plant
    plant = make_plant("mujoco", hand="shadow")      # or "geometric", "mujoco-published", "drake"
    plant.reset(q0, seed=1)

See sim/README.md for the physics settings, the noise model, the mount and bringing your own hand.
"""

from __future__ import annotations

from typing import Any

from handctl.errors import PlantError
from handctl.model.hand import HandModel

from .drake_plant import DrakePlant, DrakeSettings
from .geometric import GeometricPlant
from .grasps import Grasp, default_object_pose, find_grasp
from .mujoco_plant import MujocoPlant
from .objects import SHAPES, ObjectSpec
from .published import PublishedShadowPlant
from .scene import SIM_HANDS, MujocoSettings, SimHandSpec, default_mount, mounted_hand
from .sensing import Dropout, SensingFaults, SensorNoise

BACKENDS = {
    "mujoco": MujocoPlant,
    "geometric": GeometricPlant,
    "mujoco-published": PublishedShadowPlant,
    "drake": DrakePlant,
}

__all__ = [
    "BACKENDS",
    "SHAPES",
    "SIM_HANDS",
    "DrakePlant",
    "DrakeSettings",
    "Dropout",
    "GeometricPlant",
    "Grasp",
    "MujocoPlant",
    "MujocoSettings",
    "ObjectSpec",
    "PublishedShadowPlant",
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
) -> MujocoPlant | GeometricPlant | DrakePlant:
    """A plant of the named backend (``"mujoco"``, ``"geometric"``, ``"mujoco-published"`` or
    ``"drake"``; the last two need their extras, ``handctl[published]`` and ``handctl[drake]``).

    hand: a shipped hand's name (built with :func:`default_mount`; coupled for
        ``"mujoco-published"``, whose hand couples J1 to J2) or a mounted HandModel.
    object: the object (the 5 cm sphere by default). noise: the sensor noise (the paper's by
    default). Other keyword arguments go to the backend's constructor (``faults``,
    ``control_dt``, ``settings`` / ``stiffness``, ...; ``settings`` is a ``DrakeSettings`` for
    ``"drake"``).
    """
    if backend not in BACKENDS:
        raise PlantError(f"unknown plant backend {backend!r}; valid: {', '.join(BACKENDS)}")
    cls = BACKENDS[backend]
    if isinstance(hand, str):
        hand = mounted_hand(hand, **getattr(cls, "HAND_OPTIONS", {}))
    return cls(hand, object, noise=noise, **kwargs)
