"""The published Shadow Hand MJCF as it ships, behind the :class:`handctl.plant.Plant` boundary.

The hand is gymnasium-robotics' Shadow Hand (``envs/assets/hand/robot.xml`` with its
``shared.xml`` and ``shared_asset.xml``, the files urdf/README.md takes its figures from), read
from the installed wheel (``pip install "handctl[published]"``) and loaded as it ships: its
bodies and inertias, its collision geometry and contact filtering, its joint damping, armature,
friction loss and limit margins, its 18 finger position actuators (gains, control and force
ranges) and its tendons, among them the band ``T_*J1c`` that couples J1 to J2. The controller
keeps our URDF; it runs in coupled mode against this hand (``shadow_hand(coupled=True)``).

handctl adds the mount, the object and the sensing, and changes only what sim/README.md
("The published Shadow Hand") lists with its reasons: the wrist is locked as the HandModel
locks it, the scene's physics options are the other plant's, a massless pad-centre body marks
each fingertip. The plant is :class:`handctl.sim.mujoco_plant.MujocoPlant` on that scene: the
same contact merge, the same :class:`handctl.sim.sensing.Sensors` (noise model and faults).
"""

from __future__ import annotations

import hashlib
import importlib.resources
import importlib.util
import re
from pathlib import Path

import mujoco
import numpy as np

from handctl.errors import PlantError
from handctl.model.hand import HandModel

from .mujoco_plant import MujocoPlant
from .objects import ObjectSpec
from .scene import (
    OBJECT_GEOM,
    MujocoSettings,
    SceneIndex,
    SimHandSpec,
    _add_object,
    _lock_joint,
    _mat_to_quat,
    _set_options,
    sim_hand_spec,
)

#: the pip extra that installs the published model
EXTRA = "handctl[published]"
#: the distribution and package that ship it, and the version the figures were measured with
PACKAGE = "gymnasium_robotics"
MEASURED_VERSION = "1.4.2"
#: the root body of robot.xml (a scene placement, replaced by handctl's mount) and the body
#: that is our URDF's root link ``rh_forearm``
MOUNT_BODY, FOREARM_BODY = "robot0:hand mount", "robot0:forearm"
#: the published hand's collision bit (class ``robot0:DC_Hand``: contype 1, conaffinity 0)
HAND_CONTYPE = 1
#: the MJCF's distal pad capsule of each finger (the pad sphere is its end cap)
PAD_GEOM = "robot0:C_{finger}distal"

_WRAPPER = """<mujoco model="handctl_shadow_published">
  <compiler angle="radian" meshdir="{meshdir}"/>
  <include file="{hand}/shared.xml"/>
  <asset><include file="{hand}/shared_asset.xml"/></asset>
  <worldbody><include file="{hand}/robot.xml"/></worldbody>
</mujoco>
"""


def mjcf_joint_name(joint: str) -> str:
    """Our joint name -> the MJCF's: ``rh_FFJ2`` -> ``robot0:FFJ1`` (the MJCF numbers each
    finger's joints one lower, urdf/README.md)."""
    m = re.fullmatch(r"rh_([A-Z]{2})J(\d)", joint)
    if m is None:
        raise PlantError(f"not a Shadow joint name: {joint!r} (expected rh_<XX>J<n>)")
    return f"robot0:{m.group(1)}J{int(m.group(2)) - 1}"


def assets_dir() -> Path:
    """The folder of the installed wheel's ``envs/assets`` (``hand/``, ``stls/hand/``).

    Found with importlib.resources on the package's module spec, without executing the package
    (importing gymnasium_robotics registers every gymnasium environment, ~0.6 s, and prints a
    notice to stdout). A :class:`PlantError` naming the extra if it is not installed.
    """
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        raise PlantError(
            f"the published Shadow Hand needs the optional extra: pip install '{EXTRA}' "
            f"({PACKAGE.replace('_', '-')} is not installed)"
        )
    package = importlib.util.module_from_spec(spec)  # a module object, not executed
    root = importlib.resources.files(package) / "envs" / "assets"
    with importlib.resources.as_file(root) as path:
        folder = Path(path)
    if not (folder / "hand" / "robot.xml").is_file():
        raise PlantError(f"{PACKAGE} at {folder.parent.parent} has no envs/assets/hand/robot.xml")
    return folder


def asset_record() -> dict:
    """Which published files a run used: the package version and the files' sha256."""
    from importlib.metadata import PackageNotFoundError, version

    hand = assets_dir() / "hand"
    try:
        ver = version(PACKAGE.replace("_", "-"))
    except PackageNotFoundError:
        ver = "unknown"
    files = ("robot.xml", "shared.xml", "shared_asset.xml")
    return {
        "package": PACKAGE,
        "version": ver,
        "sha256": {f: hashlib.sha256((hand / f).read_bytes()).hexdigest() for f in files},
    }


def published_hand_spec(hand: HandModel) -> SimHandSpec:
    """The :class:`SimHandSpec` of the published model: our Shadow spec's mount and default
    object, the MJCF's file, joint names and pad capsules."""
    ours = sim_hand_spec(hand)
    fingers = [f.name for f in hand.fingers]
    return SimHandSpec(
        "shadow",
        model_path=assets_dir() / "hand" / "robot.xml",
        palm_normal=ours.palm_normal,
        finger_direction=ours.finger_direction,
        joint_map={
            j: mjcf_joint_name(j) for j in (*hand.joint_names, *hand.description.locked_joints)
        },
        tip_bodies={f.name: f.tip_frame for f in hand.fingers},
        tip_geoms={f: PAD_GEOM.format(finger=f) for f in fingers},
        grasp_fingers=ours.grasp_fingers,
        object_position_base=ours.object_position_base,
        object_diameter=ours.object_diameter,
        gait_mount=ours.gait_mount,
        grasp_margin=ours.grasp_margin,
        gait_grasp_margin=ours.gait_grasp_margin,
        noise=ours.noise,
    )


def load_published_spec() -> mujoco.MjSpec:
    """The MjSpec of the three published files, unchanged (meshes from the wheel)."""
    assets = assets_dir()
    xml = _WRAPPER.format(meshdir=assets / "stls" / "hand", hand=assets / "hand")
    try:
        return mujoco.MjSpec.from_string(xml)
    except (ValueError, RuntimeError) as exc:
        raise PlantError(f"MuJoCo cannot load the published Shadow Hand ({assets}): {exc}") from exc


def build_published_scene(
    hand: HandModel,
    obj: ObjectSpec,
    hand_spec: SimHandSpec,
    settings: MujocoSettings,
    T_world_base: np.ndarray,
) -> tuple[mujoco.MjSpec, SceneIndex]:
    """The published hand + handctl's mount, object, freeze anchor and pad-centre bodies.

    From ``settings`` only the scene's options (timestep, integrator, cone, impratio,
    iterations, gravity) and the object's contact and weld figures are used: the hand's
    actuators, damping, armature and friction loss stay the file's.
    """
    spec = load_published_spec()
    spec.modelname = "handctl_shadow_published"
    _set_options(spec, settings)
    _lock_wrist(spec, hand, hand_spec)
    wanted = [hand_spec.mj_joint(j) for j in hand.joint_names]
    _check_joints(spec, hand, wanted)
    _mount(spec, T_world_base)
    tip_bodies, tip_geoms, sensor_bodies = _pad_centres(spec, hand, hand_spec)
    _add_object(spec, obj, settings)
    # the object meets the hand's collision filter as it ships (hand geoms: contype 1,
    # conaffinity 0, so they touch what has conaffinity 1)
    spec.geom(OBJECT_GEOM).conaffinity |= HAND_CONTYPE
    _check_actuators(spec, hand, hand_spec)
    index = SceneIndex(tuple(hand.joint_names), tuple(wanted), tip_bodies, tip_geoms, sensor_bodies)
    return spec, index


def _lock_wrist(spec: mujoco.MjSpec, hand: HandModel, hand_spec: SimHandSpec) -> None:
    """Lock the joints the HandModel locks (the wrist), with what drives or limits them: their
    actuators, their tendons and their joint sensors.

    A body that loses its joint is welded to the world, and MuJoCo's parent filter (no
    contacts between a body and its parent) does not apply to world-welded bodies: the
    published thumb base's 1 mm box, which lies inside the palm box and collides with
    everything (class ``robot0:asset_class``), would press on the palm. An exclude per
    parent-child pair of the bodies that lost their joints keeps the file's filtering.
    """
    for name, value in hand.description.locked_joints.items():
        mj_name = hand_spec.mj_joint(name)
        joint = spec.joint(mj_name)
        if joint is None:
            raise PlantError(f"the published model has no joint {mj_name!r} to lock ({name})")
        body = joint.parent
        for child in body.bodies:
            spec.add_exclude(bodyname1=body.name, bodyname2=child.name)
        if body.parent is not None and body.parent.name != "world":
            spec.add_exclude(bodyname1=body.parent.name, bodyname2=body.name)
        for act in [a for a in spec.actuators if a.target == mj_name]:
            spec.delete(act)
        for tendon in list(spec.tendons):
            if any(getattr(w.target, "name", None) == mj_name for w in tendon.path):
                spec.delete(tendon)
        for sensor in [s for s in spec.sensors if s.objname == mj_name]:
            spec.delete(sensor)
        _lock_joint(spec, joint, float(value))


def _check_joints(spec: mujoco.MjSpec, hand: HandModel, wanted: list[str]) -> None:
    by_name = {j.name: j for j in spec.joints}
    missing = [j for j in wanted if j not in by_name]
    extra = sorted(set(by_name) - set(wanted))
    if missing or extra:
        raise PlantError(
            f"the published model's joints do not match the HandModel: missing {missing}, "
            f"extra {extra}"
        )
    for i, name in enumerate(wanted):
        lo, hi = hand.lower[i], hand.upper[i]
        if not np.allclose(by_name[name].range, (lo, hi), atol=1e-6):
            raise PlantError(
                f"published joint {name!r} range {tuple(by_name[name].range)} differs from "
                f"the HandModel's ({lo}, {hi})"
            )


def _mount(spec: mujoco.MjSpec, T_world_base: np.ndarray) -> None:
    """Place the MJCF's mount body so that the forearm (our ``rh_forearm``) is at
    ``T_world_base``: the file's own placement of the mount is a scene's, replaced."""
    mount, forearm = spec.body(MOUNT_BODY), spec.body(FOREARM_BODY)
    if mount is None or forearm is None or forearm.parent.name != MOUNT_BODY:
        raise PlantError(f"the published model has no {FOREARM_BODY!r} inside {MOUNT_BODY!r}")
    if forearm.alt.type == mujoco.mjtOrientation.mjORIENTATION_EULER and np.any(forearm.alt.euler):
        raise PlantError(f"{FOREARM_BODY!r} is rotated in its mount; expected only an offset")
    R, p = T_world_base[:3, :3], T_world_base[:3, 3]
    mount.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
    mount.quat = _mat_to_quat(R)
    mount.pos = p - R @ np.asarray(forearm.pos, float)


def _pad_centres(spec: mujoco.MjSpec, hand: HandModel, hand_spec: SimHandSpec):
    """A massless body at the centre of each distal pad sphere (the capsule's end cap), named
    as the HandModel's tip frame: the point the plant measures tips and gaps from."""
    tip_bodies, tip_geoms, sensor_bodies = [], [], []
    for finger in hand.fingers:
        geom = spec.geom(hand_spec.tip_geoms[finger.name])
        if geom is None or geom.type != mujoco.mjtGeom.mjGEOM_CAPSULE:
            raise PlantError(
                f"no pad capsule {hand_spec.tip_geoms[finger.name]!r} for finger {finger.name!r}"
            )
        unrotated = geom.alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT and np.allclose(
            geom.quat, (1.0, 0.0, 0.0, 0.0)
        )
        if not unrotated or np.all(np.isfinite(geom.fromto)):
            raise PlantError(f"pad capsule {geom.name!r} is not along its body's z axis")
        distal = geom.parent
        half_length = float(geom.size[1])
        # the capsule runs along its body's z (checked above): the centre of its far end cap
        centre = np.asarray(geom.pos, float) + np.array([0.0, 0.0, half_length])
        name = hand_spec.tip_bodies[finger.name]
        distal.add_body(name=name, pos=centre)
        tip_bodies.append(name)
        tip_geoms.append(geom.name)
        sensor_bodies.append((distal.name,))
    return tuple(tip_bodies), tuple(tip_geoms), tuple(sensor_bodies)


def _check_actuators(spec: mujoco.MjSpec, hand: HandModel, hand_spec: SimHandSpec) -> None:
    targets = sorted(a.target for a in spec.actuators)
    wanted = sorted(hand_spec.mj_joint(j) for j in hand.actuated_names)
    if targets != wanted:
        raise PlantError(
            "the published model's actuators do not drive the coupled hand's actuated joints: "
            f"they drive {targets}, the HandModel actuates {wanted} (build the hand with "
            "shadow_hand(coupled=True))"
        )


class PublishedShadowPlant(MujocoPlant):
    """The published Shadow Hand MJCF (gymnasium-robotics) in MuJoCo, as a
    :class:`handctl.plant.Plant`: the same constructor as :class:`MujocoPlant` (``hand`` must
    be the coupled Shadow HandModel, ``hand_spec`` is the published one); ``settings`` gives
    the scene's options and the object's contact figures only."""

    #: how :func:`handctl.sim.make_plant` builds a shipped hand named by a string for it
    HAND_OPTIONS = {"coupled": True}

    def __init__(self, hand: HandModel, obj: ObjectSpec | None = None, **kwargs):
        assets_dir()  # first: without the extra, the error names it
        if not isinstance(hand, HandModel):
            raise PlantError(f"hand must be a HandModel, got {type(hand).__name__}")
        if hand.name != "shadow" or not hand.coupled:
            raise PlantError(
                "the published Shadow Hand couples J1 to J2: it needs the coupled Shadow "
                f"HandModel (shadow_hand(coupled=True), --coupled), got {hand.name!r} "
                f"{'coupled' if hand.coupled else 'uncoupled'}"
            )
        kwargs.setdefault("hand_spec", published_hand_spec(hand))
        super().__init__(hand, obj, **kwargs)
        self.assets = asset_record()

    def _build_scene(self, T_world_base: np.ndarray):
        return build_published_scene(
            self.hand, self.object, self.hand_spec, self.settings, T_world_base
        )
