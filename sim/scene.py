"""The MuJoCo scene: a hand (from the URDF Pinocchio reads, or an MJCF), its mount, the object.

:class:`SimHandSpec` says what MuJoCo needs beyond a :class:`handctl.model.hand.HandModel`: which
file to load (the HandModel's URDF by default), how handctl's joint names map to the file's,
which bodies and geoms are the fingertips, which way the palm faces (for the default mount).
:data:`SIM_HANDS` ships the Shadow and Allegro hands. :func:`default_mount` gives the palm-down
mount, and :func:`mounted_hand` builds the HandModel with it, so Pinocchio and MuJoCo agree.
:class:`MujocoSettings` holds every physics figure (timestep, contact, actuators) in one place;
:func:`build_scene` assembles the ``mujoco.MjSpec`` and returns the name -> id tables the plant
reads. Why each setting is what it is: sim/README.md.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from handctl.errors import PlantError
from handctl.model.hand import HandModel, load_hand

from .objects import ObjectSpec, is_number, superquadric_points
from .sensing import SensorNoise

#: Collision bits: hand geoms collide with the object only (no self-collision by default).
OBJECT_BIT, HAND_BIT = 1, 2
OBJECT_BODY, OBJECT_GEOM, OBJECT_JOINT = "object", "object_geom", "object_free"
ANCHOR_BODY, FREEZE_WELD = "object_anchor", "object_freeze"


@dataclass(frozen=True)
class SimHandSpec:
    """What MuJoCo needs to know about a hand beyond its :class:`HandModel`.

    name: the hand's label (the HandModel's ``name`` for the shipped hands).
    model_path: URDF (``.urdf``) or MJCF (``.xml``) to load; None: the HandModel's URDF.
    palm_normal: (3,) unit vector out of the palm, in the frame of the model's root body.
    finger_direction: (3,) unit vector from the wrist towards the fingertips, same frame.
    joint_map: handctl joint name -> joint name in the file (missing: the same name).
    tip_bodies: finger -> body whose origin is the pad sphere centre (missing: the finger's
        ``tip_frame``, which is a body of that name when MuJoCo imports the same URDF).
    tip_geoms: finger -> pad sphere geom (missing: the first sphere geom of the tip body).
    cylinders_as_capsules: turn every cylinder geom into a capsule of the same radius and
        half-length (our Shadow URDF writes capsules as cylinders, see urdf/README.md).
    grasp_fingers: the fingers of the default grasp (:func:`handctl.sim.grasps.find_grasp`).
    object_position_base: (3,) [m] centre of the default object in the root body's frame;
        None: the centroid of the grasp fingers' tips at the middle of the joint ranges.
    kp: position servo gain [N m/rad] of this hand's joints; None: ``MujocoSettings.kp``.

    The experiments' defaults for this hand (``handctl experiment``, ``handctl demo``; the
    options override them):

    object_diameter: diameter [m] of the sphere the experiments hand it.
    gait_mount: the mount of the finger gait (``handctl demo``, ``experiment fig7``): a name of
        :data:`handctl.benchmarks.harness.MOUNTS`.
    grasp_margin: the initial grasp's joint-limit margin, a fraction of each range
        (:class:`handctl.model.synthesis.GraspSynthesisParams` ``limit_margin``) [-].
    gait_grasp_margin: the same for the finger gait, whose regrasps walk the joints over
        their ranges (None: ``grasp_margin``) [-].
    noise: the sensor noise ``--noise paper`` means on this hand (a factor scales it).
    """

    name: str
    model_path: Path | None = None
    palm_normal: tuple[float, float, float] = (0.0, -1.0, 0.0)
    finger_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    joint_map: Mapping[str, str] = field(default_factory=dict)
    tip_bodies: Mapping[str, str] = field(default_factory=dict)
    tip_geoms: Mapping[str, str] = field(default_factory=dict)
    cylinders_as_capsules: bool = False
    grasp_fingers: tuple[str, ...] = ()
    object_position_base: tuple[float, float, float] | None = None
    kp: float | None = None
    object_diameter: float = 0.05
    gait_mount: str = "fingers-down"
    grasp_margin: float = 0.05
    gait_grasp_margin: float | None = None
    noise: SensorNoise = field(default_factory=SensorNoise)

    def __post_init__(self):
        if self.kp is not None and not (is_number(self.kp) and self.kp > 0):
            raise PlantError(f"{self.name}: kp must be a positive gain [N m/rad], got {self.kp!r}")
        if not (is_number(self.object_diameter) and self.object_diameter > 0):
            raise PlantError(
                f"{self.name}: object_diameter must be a positive length [m], "
                f"got {self.object_diameter!r}"
            )
        for name in ("grasp_margin", "gait_grasp_margin"):
            value = getattr(self, name)
            if name == "gait_grasp_margin" and value is None:
                continue
            if not (is_number(value) and 0 <= value < 0.5):
                raise PlantError(f"{self.name}: {name} must be in [0, 0.5), got {value!r}")
        if not isinstance(self.noise, SensorNoise):
            raise PlantError(f"{self.name}: noise must be a SensorNoise, got {self.noise!r}")
        n, f = np.asarray(self.palm_normal, float), np.asarray(self.finger_direction, float)
        if (
            n.shape != (3,)
            or f.shape != (3,)
            or not (np.all(np.isfinite(n)) and np.all(np.isfinite(f)))
        ):
            raise PlantError(
                f"{self.name}: palm_normal and finger_direction must be finite (3,) vectors"
            )
        if np.linalg.norm(np.cross(n, f)) < 1e-6 * np.linalg.norm(n) * np.linalg.norm(f) + 1e-12:
            raise PlantError(f"{self.name}: palm_normal and finger_direction must not be parallel")

    def mj_joint(self, joint: str) -> str:
        return self.joint_map.get(joint, joint)


#: The shipped hands. Shadow (urdf/shadow_hand.urdf): fingers along +z of rh_forearm, they
#: flex towards -y, so the palm faces -y. Allegro (example-robot-data): fingers along +z of
#: palm_link, they flex towards +x. The Allegro's figures and why (README "The Allegro hand"):
#: kp 6 N m/rad, the Shadow's 3 times the square of the finger-length ratio (135.5 / 94 mm
#: from knuckle to pad centre), so that a pad is about as stiff as a Shadow pad; a 6 cm
#: sphere for its 12 mm pads (Shadow: 5 cm, 7 mm); the gait palm down (hanging fingers down
#: it dropped the sphere in 5 of the tuning seeds 0-9, palm down in 1 of 0-19) from a grasp
#: 15 % of every joint range off its limits (at 5 % the gait's joint margins ran out after
#: 2-4 regrasps). The Shadow's gait grasp is the search's without a support constraint: one
#: that lets F, M and R carry the sphere (``Setup.grasp_support``, 4 mm) turned further at the
#: paper's noise but less far at twice the noise, and the thumb explored in fewer runs (issue
#: 22's fourth round, docs/robustness.md).
SIM_HANDS: dict[str, SimHandSpec] = {
    "shadow": SimHandSpec(
        "shadow",
        palm_normal=(0.0, -1.0, 0.0),
        finger_direction=(0.0, 0.0, 1.0),
        cylinders_as_capsules=True,
        grasp_fingers=("th", "ff", "mf", "rf"),
        object_position_base=(0.012, -0.055, 0.39),
    ),
    "allegro": SimHandSpec(
        "allegro",
        palm_normal=(1.0, 0.0, 0.0),
        finger_direction=(0.0, 0.0, 1.0),
        grasp_fingers=("th", "ff", "mf", "rf"),
        object_position_base=(0.0925, 0.0143, 0.0313),
        kp=6.0,
        object_diameter=0.06,
        gait_mount="palm-down",
        gait_grasp_margin=0.15,
    ),
}


def sim_hand_spec(hand: str | HandModel | SimHandSpec) -> SimHandSpec:
    """The :class:`SimHandSpec` of a shipped hand (by name or HandModel), or ``hand`` itself."""
    if isinstance(hand, SimHandSpec):
        return hand
    name = hand if isinstance(hand, str) else hand.name
    if name not in SIM_HANDS:
        raise PlantError(
            f"no MuJoCo description for hand {name!r}; shipped: {', '.join(SIM_HANDS)} "
            "(pass hand_spec=SimHandSpec(...) to bring your own)"
        )
    return SIM_HANDS[name]


def default_mount(hand: str | HandModel | SimHandSpec = "shadow") -> np.ndarray:
    """``T_world_base`` (4, 4): palm facing down (-z), fingers pointing along +x, root at 0.

    Palm down, gravity pulls the object away from the palm, so the fingers must hold it by
    opposition and friction: the harder and more honest test of a grasp controller (a prototype
    held a sphere palm-down with T, F, M, R and dropped it palm-up when the object rolled).
    """
    spec = sim_hand_spec(hand)
    n = np.asarray(spec.palm_normal, float)
    f = np.asarray(spec.finger_direction, float)
    n /= np.linalg.norm(n)
    f = f - (f @ n) * n
    f /= np.linalg.norm(f)
    base = np.column_stack([f, np.cross(n, f), n])  # base-frame axes of (x', y', z')
    world = np.column_stack([[1.0, 0, 0], np.cross([0, 0, -1.0], [1.0, 0, 0]), [0, 0, -1.0]])
    T = np.eye(4)
    T[:3, :3] = world @ base.T
    return T


def mounted_hand(name: str = "shadow", **kwargs) -> HandModel:
    """A shipped HandModel built with :func:`default_mount` (extra kwargs go to its builder)."""
    kwargs.setdefault("T_world_base", default_mount(name))
    return load_hand(name, **kwargs)


@dataclass(frozen=True)
class MujocoSettings:
    """Physics figures of the MuJoCo plant, one place. Reasons: sim/README.md.

    timestep: physics step [s]. 1 ms: fingertip contacts (7 mm pads, ~10 g links) need it.
    cone: friction cone, ``"elliptic"`` (exact Coulomb cone; with impratio it stops the creep
        pyramidal cones show under a sustained squeeze) or ``"pyramidal"``.
    impratio: frictional-to-normal constraint impedance ratio. Soft MuJoCo friction lets a
        held object creep; palm down, a constant-target T/F/M/R grasp of the default sphere
        crept ~0.4 mm/s and dropped after 10-15 s at 10, and crept ~0.15 mm/s and held 25 s at
        30, for no measurable cost (noslip iterations held it better but doubled the step).
    integrator: ``"implicitfast"`` (stable with the servo damping) or ``"Euler"``/``"RK4"``.
    iterations: solver iterations (Newton).
    contact_solref: (timeconst [s], dampratio) of the object's contacts; 4 ms = 4 steps, stiffer
        than MuJoCo's 20 ms default so a 1 N squeeze penetrates ~0.1 mm, not millimetres.
    contact_solimp: impedance (dmin, dmax, width [m], midpoint, power) of the object's contacts.
    weld_solref, weld_solimp: the freeze weld (object to the mocap anchor); 2 ms = 2 steps.
    kp: position servo gain [N m/rad] of every joint.
    dampratio: servo damping as a fraction of critical (MuJoCo computes kv from the joint's
        reflected inertia); 1 = critically damped: no bounce, no contact flicker.
    joint_damping: passive joint damping [N m s/rad] (replaces the file's).
    armature: reflected rotor inertia [kg m^2] of every joint (replaces the file's); 0.001 is
        the published Shadow MJCF's finger armature, tuned with its inertias (urdf/README.md);
        it bounds the joints' tiny link inertia away from zero, which keeps 1 ms stable.
    frictionloss: dry joint friction [N m] (replaces the file's; the Allegro URDF's 5..12 N m
        would lock its joints).
    force_limit: servo torque limit [N m] for joints whose file gives none (the file's joint
        effort limits are kept where present: Shadow 0.72..4.8 N m, Allegro 15 N m).
    gravity: (3,) [m/s^2].
    gravity_compensation: compensate the hand links' weight (as the real hands' controllers
        do), so a joint reaches its target in free space; the object always has gravity.
    self_collision: let hand geoms collide with each other (off: the controller keeps fingers
        apart and self-contacts would only add contact pairs).
    coupling_solref, coupling_solimp: the joint equality ``q_follower = ratio q_leader +
        offset`` of a coupled hand (:class:`handctl.model.hand.JointCoupling`: the follower has no
        servo); 2 ms = 2 steps and impedance 0.99..0.999, as the freeze weld: measured, a static
        torque on a Shadow J1 moves it off the coupling by 0.80 urad per 0.01 N m (1.26e4 N m/rad,
        4000 times the servos' 3 N m/rad; the torque goes on to the J2 servo, sim/README.md).
    """

    timestep: float = 0.001
    cone: str = "elliptic"
    impratio: float = 30.0
    integrator: str = "implicitfast"
    iterations: int = 50
    contact_solref: tuple[float, float] = (0.004, 1.0)
    contact_solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    weld_solref: tuple[float, float] = (0.002, 1.0)
    weld_solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.001, 0.5, 2.0)
    kp: float = 3.0
    dampratio: float = 1.0
    joint_damping: float = 0.05
    armature: float = 0.001
    frictionloss: float = 0.0
    force_limit: float = 5.0
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    gravity_compensation: bool = True
    self_collision: bool = False
    coupling_solref: tuple[float, float] = (0.002, 1.0)
    coupling_solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.001, 0.5, 2.0)

    def __post_init__(self):
        if not (self.timestep > 0 and math.isfinite(self.timestep)):
            raise PlantError(f"timestep must be positive [s], got {self.timestep}")
        if self.cone not in _CONES:
            raise PlantError(f"unknown cone {self.cone!r}; valid: {', '.join(_CONES)}")
        if self.integrator not in _INTEGRATORS:
            raise PlantError(
                f"unknown integrator {self.integrator!r}; valid: {', '.join(_INTEGRATORS)}"
            )
        for name in ("impratio", "kp", "force_limit"):
            if not getattr(self, name) > 0:
                raise PlantError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("dampratio", "joint_damping", "armature", "frictionloss"):
            if not getattr(self, name) >= 0:
                raise PlantError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("contact_solref", "weld_solref", "coupling_solref"):
            tc = getattr(self, name)[0]
            if tc < 2 * self.timestep:
                raise PlantError(
                    f"{name} time constant {tc} s is below 2 x timestep ({2 * self.timestep} s); "
                    "MuJoCo would silently raise it"
                )


_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}
_INTEGRATORS = {
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
}
_SHAPE_TYPES = {
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
}


# --------------------------------------------------------------------------------------------
# Loading the hand
# --------------------------------------------------------------------------------------------


def _urdf_for_mujoco(path: Path) -> str:
    """The URDF's text without visuals and mesh collisions, with compiler settings MuJoCo needs.

    Meshes are dropped (package:// paths do not resolve, and handctl's contacts are primitive).
    ``fusestatic="false"`` keeps the fixed tip links as bodies (their origin is the pad centre);
    ``balanceinertia`` repairs the Allegro URDF's inertias that violate the triangle inequality
    (Pinocchio does not check it; the kinematics are unaffected).
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise PlantError(f"cannot read URDF {path}: {exc}") from exc
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for collision in link.findall("collision"):
            if collision.find("geometry/mesh") is not None:
                link.remove(collision)
    mj = root.find("mujoco")
    if mj is None:
        mj = ET.SubElement(root, "mujoco")
    compiler = mj.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(mj, "compiler")
    compiler.set("fusestatic", "false")
    compiler.set("discardvisual", "true")
    compiler.set("balanceinertia", "true")
    compiler.set("inertiafromgeom", "false")
    return ET.tostring(root, encoding="unicode")


def load_hand_spec(path: Path) -> mujoco.MjSpec:
    """The MjSpec of a hand file: a URDF (meshes dropped) or an MJCF."""
    path = Path(path)
    if not path.is_file():
        raise PlantError(f"hand model file not found: {path}")
    try:
        if path.suffix.lower() == ".urdf":
            spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(path))
        else:
            spec = mujoco.MjSpec.from_file(str(path))
    except (ValueError, RuntimeError) as exc:
        raise PlantError(f"MuJoCo cannot load {path}: {exc}") from exc
    return spec


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, float))
    return R.reshape(3, 3)


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, float).reshape(9))
    return q


def _lock_joint(spec: mujoco.MjSpec, joint: mujoco.MjsJoint, value: float) -> None:
    """Delete ``joint`` and bake its locked ``value`` into its body's pose in the parent."""
    body = joint.parent
    if value != 0.0:
        axis = np.asarray(joint.axis, float)
        axis /= np.linalg.norm(axis)
        p = np.asarray(joint.pos, float)
        T_pb = np.eye(4)
        T_pb[:3, :3], T_pb[:3, 3] = _quat_to_mat(body.quat), np.asarray(body.pos, float)
        T_j = np.eye(4)
        if joint.type == mujoco.mjtJoint.mjJNT_HINGE:
            rot = np.empty(4)
            mujoco.mju_axisAngle2Quat(rot, axis, value)
            T_j[:3, :3] = _quat_to_mat(rot)
            T_j[:3, 3] = p - T_j[:3, :3] @ p  # rotation about the joint's anchor point
        else:
            T_j[:3, 3] = value * axis
        T_new = T_pb @ T_j
        body.pos = T_new[:3, 3]
        body.quat = _mat_to_quat(T_new[:3, :3])
    spec.delete(joint)


@dataclass
class SceneIndex:
    """Name -> id tables of a compiled scene (filled by
    :class:`handctl.sim.mujoco_plant.MujocoPlant`)."""

    joint_names: tuple[str, ...]  # handctl names, in HandModel order
    mj_joint_names: tuple[str, ...]  # the same joints' names in MuJoCo
    tip_bodies: tuple[str, ...]  # per finger
    tip_geoms: tuple[str, ...]  # per finger
    sensor_bodies: tuple[tuple[str, ...], ...]  # per finger: bodies whose geoms are its sensor


def build_scene(
    hand: HandModel,
    obj: ObjectSpec,
    hand_spec: SimHandSpec,
    settings: MujocoSettings,
    T_world_base: np.ndarray,
) -> tuple[mujoco.MjSpec, SceneIndex]:
    """The MjSpec of hand + mount + object + freeze anchor + actuators, and its name tables."""
    path = Path(hand_spec.model_path or hand.description.urdf_path)
    spec = load_hand_spec(path)
    spec.modelname = f"handctl_{hand_spec.name}"
    # keep non-colliding marker geoms (the pad spheres inside the distal capsules)
    spec.compiler.discardvisual = False
    _set_options(spec, settings)

    # Joints: lock what the HandModel locks, check the rest is exactly the HandModel's set.
    by_name = {j.name: j for j in spec.joints}
    for name, value in hand.description.locked_joints.items():
        mj_name = hand_spec.mj_joint(name)
        if mj_name not in by_name:
            raise PlantError(
                f"{path}: locked joint {mj_name!r} not found; joints: {', '.join(sorted(by_name))}"
            )
        _lock_joint(spec, by_name.pop(mj_name), float(value))
    wanted = [hand_spec.mj_joint(j) for j in hand.joint_names]
    missing = [j for j in wanted if j not in by_name]
    extra = sorted(set(by_name) - set(wanted))
    if missing or extra:
        raise PlantError(
            f"{path}: joints do not match the HandModel {hand.name!r}: missing {missing}, "
            f"extra {extra} (map names with SimHandSpec.joint_map; lock extras in the "
            "HandDescription)"
        )
    for i, name in enumerate(wanted):
        j = by_name[name]
        if j.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise PlantError(f"{path}: joint {name!r} is not a hinge or slide joint")
        lo, hi = hand.lower[i], hand.upper[i]
        if not np.allclose(j.range, (lo, hi), atol=1e-6):
            raise PlantError(
                f"{path}: joint {name!r} range {tuple(j.range)} differs from the HandModel's "
                f"({lo}, {hi})"
            )
        j.damping = np.array([settings.joint_damping, 0.0, 0.0])  # MuJoCo 4: (linear, ...)
        j.armature = settings.armature
        j.frictionloss = settings.frictionloss

    bodies = [b for b in spec.bodies if b.name != "world"]
    for b in bodies:
        b.gravcomp = 1.0 if settings.gravity_compensation else 0.0
    for g in spec.geoms:
        if hand_spec.cylinders_as_capsules and g.type == mujoco.mjtGeom.mjGEOM_CYLINDER:
            g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        if g.contype == 0 and g.conaffinity == 0:
            continue  # a visual geom of an MJCF
        # contact iff (contype1 & conaffinity2) or (contype2 & conaffinity1)
        g.contype = HAND_BIT
        g.conaffinity = OBJECT_BIT | (HAND_BIT if settings.self_collision else 0)

    _mount(spec, T_world_base)
    tip_bodies, tip_geoms, sensor_bodies = _fingertips(spec, hand, hand_spec, path)
    _add_object(spec, obj, settings)
    kp = settings.kp if hand_spec.kp is None else hand_spec.kp
    # one servo per actuated joint; a coupled follower moves with its leader (joint equality)
    _add_actuators(spec, [hand_spec.mj_joint(j) for j in hand.actuated_names], settings, kp)
    _add_couplings(spec, hand, hand_spec, settings)
    index = SceneIndex(tuple(hand.joint_names), tuple(wanted), tip_bodies, tip_geoms, sensor_bodies)
    return spec, index


def _set_options(spec: mujoco.MjSpec, s: MujocoSettings) -> None:
    o = spec.option
    o.timestep = s.timestep
    o.cone = _CONES[s.cone]
    o.impratio = s.impratio
    o.integrator = _INTEGRATORS[s.integrator]
    o.iterations = s.iterations
    o.gravity = np.asarray(s.gravity, float)
    spec.compiler.autolimits = True


def _mount(spec: mujoco.MjSpec, T_world_base: np.ndarray) -> None:
    """Pre-multiply the pose of every body attached to the world by the mount."""
    R, p = T_world_base[:3, :3], T_world_base[:3, 3]
    q_mount = _mat_to_quat(R)
    for body in spec.worldbody.bodies:
        if body.name in (OBJECT_BODY, ANCHOR_BODY):
            continue
        body.pos = p + R @ np.asarray(body.pos, float)
        body.quat = _quat_mul(q_mount, np.asarray(body.quat, float))


def _fingertips(spec, hand: HandModel, hand_spec: SimHandSpec, path: Path):
    tip_bodies, tip_geoms, sensor_bodies = [], [], []
    names = {b.name for b in spec.bodies}
    for finger in hand.fingers:
        body_name = hand_spec.tip_bodies.get(finger.name, finger.tip_frame)
        if body_name not in names:
            raise PlantError(
                f"{path}: tip body {body_name!r} of finger {finger.name!r} not found; bodies: "
                f"{', '.join(sorted(names))} (set SimHandSpec.tip_bodies)"
            )
        body = spec.body(body_name)
        geom_name = hand_spec.tip_geoms.get(finger.name)
        if geom_name is None:
            spheres = [g for g in body.geoms if g.type == mujoco.mjtGeom.mjGEOM_SPHERE]
            if not spheres:
                raise PlantError(
                    f"{path}: tip body {body_name!r} has no sphere geom (set SimHandSpec.tip_geoms)"
                )
            geom = spheres[0]
            if not geom.name:
                geom.name = f"{finger.name}_tip_pad"
            geom_name = geom.name
        elif spec.geom(geom_name) is None:
            raise PlantError(f"{path}: tip geom {geom_name!r} of finger {finger.name!r} not found")
        # The tactile sensor covers the distal phalanx: the tip body and, when the tip body is
        # welded to its parent (no joint), the parent's geoms too.
        sensors = [body_name]
        if not list(body.joints) and body.parent is not None and body.parent.name != "world":
            sensors.append(body.parent.name)
            if _sphere_inside_parent(body, spec.geom(geom_name)):
                # The pad sphere is the end cap of the distal capsule (our Shadow URDF): let
                # only the capsule collide, or each touch would be two coincident contacts.
                g = spec.geom(geom_name)
                g.contype = g.conaffinity = 0
        tip_bodies.append(body_name)
        tip_geoms.append(geom_name)
        sensor_bodies.append(tuple(sensors))
    return tuple(tip_bodies), tuple(tip_geoms), tuple(sensor_bodies)


def _sphere_inside_parent(tip_body, sphere) -> bool:
    """Whether the tip body's pad sphere lies inside a capsule or sphere of its parent body."""
    if tip_body.alt.type != mujoco.mjtOrientation.mjORIENTATION_QUAT:
        return False
    R_pt = _quat_to_mat(tip_body.quat)
    c = np.asarray(tip_body.pos, float) + R_pt @ np.asarray(sphere.pos, float)
    r = float(sphere.size[0])
    for g in tip_body.parent.geoms:
        if g.contype == 0 and g.conaffinity == 0:
            continue
        if g.type == mujoco.mjtGeom.mjGEOM_SPHERE:
            a = b = np.asarray(g.pos, float)
        elif g.type == mujoco.mjtGeom.mjGEOM_CAPSULE:
            fromto = np.asarray(g.fromto, float)
            if np.all(np.isfinite(fromto)):
                a, b = fromto[:3], fromto[3:]
            elif g.alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT:
                axis = _quat_to_mat(g.quat)[:, 2] * float(g.size[1])
                a, b = np.asarray(g.pos, float) - axis, np.asarray(g.pos, float) + axis
            else:
                continue
        else:
            continue
        ab = b - a
        t = 0.0 if ab @ ab == 0 else float(np.clip((c - a) @ ab / (ab @ ab), 0.0, 1.0))
        if np.linalg.norm(c - (a + t * ab)) + r <= float(g.size[0]) + 1e-9:
            return True
    return False


def _add_object(spec: mujoco.MjSpec, obj: ObjectSpec, s: MujocoSettings) -> None:
    body = spec.worldbody.add_body(name=OBJECT_BODY)
    body.add_freejoint(name=OBJECT_JOINT)
    body.explicitinertial = True
    body.mass = obj.mass
    body.inertia = obj.inertia()
    body.ipos = np.zeros(3)
    body.iquat = np.array([1.0, 0, 0, 0])
    geom = body.add_geom(name=OBJECT_GEOM)
    if obj.shape == "superquadric":
        # MuJoCo has no superquadric primitive: a mesh of surface points. MuJoCo collides a
        # mesh as its convex hull, and a superquadric of exponent >= 2 is convex, so the hull
        # is the shape up to the tessellation (32 latitudes: the facets' chords sag < 0.1 mm
        # on a 4 cm rounded cube), with MuJoCo's exact convex-convex contact (no SDF plugin,
        # whose contacts are sampled and slower).
        mesh = spec.add_mesh(name=f"{OBJECT_GEOM}_mesh")
        mesh.uservert = superquadric_points(obj, 32).ravel()
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
    else:
        geom.type = _SHAPE_TYPES[obj.shape]
        size = np.zeros(3)
        size[: len(obj.size)] = obj.size
        geom.size = size
    geom.contype, geom.conaffinity = OBJECT_BIT, HAND_BIT
    geom.condim = obj.condim
    geom.friction = np.array([obj.friction, obj.torsional_friction, 0.0001])
    # priority: the object's friction, solref and solimp govern its contacts (MuJoCo would
    # otherwise mix them with the hand's, taking the larger friction).
    geom.priority = 1
    geom.solref = np.asarray(s.contact_solref, float)
    geom.solimp = np.asarray(s.contact_solimp, float)
    geom.margin = 0.0
    geom.rgba = np.array([0.9, 0.4, 0.1, 1.0])
    geom.mass = 0.0
    anchor = spec.worldbody.add_body(name=ANCHOR_BODY, mocap=True)
    weld = spec.add_equality(name=FREEZE_WELD)
    weld.type = mujoco.mjtEq.mjEQ_WELD
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    weld.name1, weld.name2 = OBJECT_BODY, anchor.name
    # data = anchor point (3), relative pose (pos 3, quat 4), torquescale: the object's frame
    # is held on the anchor's frame.
    data = np.zeros(len(weld.data))
    data[6], data[10] = 1.0, 1.0
    weld.data = data
    weld.solref = np.asarray(s.weld_solref, float)
    weld.solimp = np.asarray(s.weld_solimp, float)
    weld.active = False


def _add_actuators(spec: mujoco.MjSpec, mj_joints: list[str], s: MujocoSettings, kp: float) -> None:
    for name in mj_joints:
        joint = spec.joint(name)
        act = spec.add_actuator(name=f"servo_{name}", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=kp, dampratio=s.dampratio)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = np.asarray(joint.range, float)
        lim = np.asarray(joint.actfrcrange, float)
        if not (lim[1] > lim[0]):
            lim = np.array([-s.force_limit, s.force_limit])
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = lim


def _add_couplings(
    spec: mujoco.MjSpec, hand: HandModel, hand_spec: SimHandSpec, s: MujocoSettings
) -> None:
    """A joint equality per coupling of the hand description, ``q_follower = offset + ratio
    q_leader`` (MuJoCo's polynomial joint equality; both joints' qpos0 is 0).

    An equality and not the published MJCF's tendon limit (0.00705 q_J1 - 0.00805 q_J2 within
    +-0.001, urdf/README.md): that band leaves J1 0.28 rad of free play with no servo on it, a
    finger the coupled controller (and the hand's own J0 = J1 + J2 command) does not describe.
    """
    for c in hand.description.couplings:
        eq = spec.add_equality(name=f"coupling_{c.follower}")
        eq.type = mujoco.mjtEq.mjEQ_JOINT
        eq.objtype = mujoco.mjtObj.mjOBJ_JOINT
        eq.name1, eq.name2 = hand_spec.mj_joint(c.follower), hand_spec.mj_joint(c.leader)
        data = np.zeros(len(eq.data))
        data[0], data[1] = c.offset, c.ratio
        eq.data = data
        eq.solref = np.asarray(s.coupling_solref, float)
        eq.solimp = np.asarray(s.coupling_solimp, float)
        eq.active = True
