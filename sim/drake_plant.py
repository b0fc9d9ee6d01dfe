"""The Drake plant: a :class:`handctl.plant.Plant` on a pydrake ``MultibodyPlant`` built from the
hand's URDF (the file Pinocchio reads), the mount and the object (the ``handctl[drake]`` extra).

A second engine behind the same adapter as :class:`handctl.sim.mujoco_plant.MujocoPlant`, with
the same figures where the engines share a concept (:class:`DrakeSettings`; sim/README.md "The
Drake plant" says what they are and what differs): a discrete plant of 1 ms steps solved by SAP
(the convex contact solver Drake recommends for manipulation; it also carries the PD servos, the
joint limits and the J1-J2 couplings as constraints), point contact between the hand's capsules
and the object's primitive (hydroelastic pads as an option), one implicit PD servo per
actuated joint (the MuJoCo plant's gain, critically damped on the same reflected inertia), the
hand's weight compensated.

Sensing: the contacts (pressure patches or points) between each finger's distal bodies and the
object, merged per finger as the MuJoCo plant merges them (force-weighted mean position and
normal, the merged normal force), from Drake's contact results; then the one noise and fault
model of :mod:`handctl.sim.sensing`. Freezing the object locks its floating joint (Drake's joint
locking: its velocity is held at zero while locked). Nothing in ``handctl/`` imports pydrake.

Drake conventions used here: ``PointPairContactInfo.contact_force()`` is the force on body B at
the contact point, world frame; ``point_pair().nhat_BA_W`` is the unit normal pointing from B
into A; ``contact_point()`` is the midpoint between the two surfaces' deepest points.
``HydroelasticContactInfo.F_Ac_W()`` is the spatial force on the body of the contact surface's
geometry M at the surface's centroid; the surface's face normals point out of N into M.
"""

from __future__ import annotations

import importlib.util
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handctl.errors import PlantError
from handctl.model.hand import HandModel
from handctl.plant import Command, GroundTruth, Observation, check_command
from handctl.sim.servos import count_uncoupled, servo_command, servo_targets

from .grasps import default_object_pose
from .mujoco_plant import check_control_dt, check_pose
from .objects import ObjectSpec, check_length, is_number
from .scene import SimHandSpec, sim_hand_spec
from .sensing import ContactReading, SensingFaults, SensorNoise, Sensors, check_seed

#: the pip extra that installs pydrake
EXTRA = "handctl[drake]"
#: the object shapes this plant builds (Drake primitives); a superquadric would need a mesh
SHAPES = ("sphere", "ellipsoid", "cylinder", "capsule")
OBJECT_BODY = "object"
#: Drake's discrete contact approximations of the SAP solver
#: (``MultibodyPlantConfig.discrete_contact_approximation``); not TAMSI: Drake's coupler
#: constraints need SAP, and TAMSI is deprecated in Drake 1.51
APPROXIMATIONS = ("sap", "similar", "lagged")
#: contact models of this plant (``MultibodyPlantConfig.contact_model``)
CONTACT_MODELS = ("point", "hydroelastic_with_fallback")


def require_pydrake() -> None:
    """A one-line :class:`PlantError` naming the extra unless pydrake is installed."""
    if importlib.util.find_spec("pydrake") is None:
        raise PlantError(
            f"the Drake plant needs the optional extra: pip install '{EXTRA}' "
            "(drake is not installed)"
        )


@dataclass(frozen=True)
class DrakeSettings:
    """Physics figures of the Drake plant, one place. Reasons: sim/README.md "The Drake plant".

    time_step: discrete step [s] (the MuJoCo plant's 1 ms).
    discrete_contact_approximation: ``"sap"`` (default) or SAP's cheaper approximations
        ``"similar"`` and ``"lagged"`` (:data:`APPROXIMATIONS`).
    contact_model: ``"point"`` (default: one contact point per geometry pair, as MuJoCo's
        primitives) or ``"hydroelastic_with_fallback"`` (the distal pads compliant, of
        ``hydroelastic_modulus``, the object rigid: a pressure patch per touch; the rest of the
        hand in point contact; ~7x slower). Measured on both: sim/README.md.
    point_contact_stiffness: [N/m] of every geometry in point contact; two in contact act in
        series, so a pad on the object is half of it: 1e4 N/m, 0.1 mm per 1 N, the MuJoCo
        plant's contact figure.
    relaxation_time: SAP's linear dissipation time scale [s] of every geometry (Kelvin-Voigt
        damping ``relaxation_time * stiffness``); 4 ms, the MuJoCo plant's contact time constant.
    hydroelastic_modulus: [Pa] of the compliant pads (hydroelastic only): 1e7 Pa squeezes the
        default grasp to about the point contact's forces (the pads' centroids 0.1 mm inside
        the sphere).
    resolution_hint: [m] edge length of the hydroelastic meshes (pads and object): 4 mm, the
        patches' normals within 0.6 deg of the sphere's radius; 2 mm costs twice the time.
    near_rigid_threshold: SAP's near-rigid regime (``sap_near_rigid_threshold``, Drake's
        default 1): a constraint stiffer than one time step can resolve is made as stiff as
        the step allows (0: the stiffness as given).
    kp: position servo gain [N m/rad] of every joint (the MuJoCo plant's).
    dampratio: servo damping as a fraction of critical on the joint's reflected inertia at
        q = 0 (as MuJoCo's ``dampratio``): ``kd = 2 dampratio sqrt(kp M_ii)``.
    joint_damping: passive joint damping [N m s/rad] (replaces the file's).
    armature: reflected rotor inertia [kg m^2] of every actuated joint (a coupled follower has
        no actuator, so none: Drake's reflected inertia belongs to an actuator).
    force_limit: servo torque limit [N m] for joints whose file gives no effort limit.
    gravity: (3,) [m/s^2].
    gravity_compensation: no gravity on the hand's links (as the MuJoCo plant compensates it);
        the object always has gravity.
    self_collision: let hand geometries collide with each other.
    """

    time_step: float = 0.001
    discrete_contact_approximation: str = "sap"
    contact_model: str = "point"
    point_contact_stiffness: float = 2.0e4
    relaxation_time: float = 0.004
    hydroelastic_modulus: float = 1.0e7
    resolution_hint: float = 0.004
    near_rigid_threshold: float = 1.0
    kp: float = 3.0
    dampratio: float = 1.0
    joint_damping: float = 0.05
    armature: float = 0.001
    force_limit: float = 5.0
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    gravity_compensation: bool = True
    self_collision: bool = False

    def __post_init__(self):
        if not (is_number(self.time_step) and self.time_step > 0):
            raise PlantError(f"time_step must be positive [s], got {self.time_step!r}")
        if self.discrete_contact_approximation not in APPROXIMATIONS:
            raise PlantError(
                f"unknown discrete_contact_approximation {self.discrete_contact_approximation!r}; "
                f"valid: {', '.join(APPROXIMATIONS)}"
            )
        if self.contact_model not in CONTACT_MODELS:
            raise PlantError(
                f"unknown contact_model {self.contact_model!r}; valid: {', '.join(CONTACT_MODELS)}"
            )
        for name in (
            "point_contact_stiffness",
            "relaxation_time",
            "hydroelastic_modulus",
            "resolution_hint",
            "kp",
            "force_limit",
        ):
            value = getattr(self, name)
            if not (is_number(value) and value > 0):
                raise PlantError(f"{name} must be a positive number, got {value!r}")
        for name in ("near_rigid_threshold", "dampratio", "joint_damping", "armature"):
            value = getattr(self, name)
            if not (is_number(value) and value >= 0):
                raise PlantError(f"{name} must be a number >= 0, got {value!r}")


# --------------------------------------------------------------------------------------------
# The URDF as Drake reads it
# --------------------------------------------------------------------------------------------


def _floats(text: str | None, n: int) -> np.ndarray:
    return np.zeros(n) if text is None else np.array([float(v) for v in text.split()])


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(element) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), p (3,)) of an element's ``<origin>`` (identity if absent)."""
    o = element.find("origin")
    if o is None:
        return np.eye(3), np.zeros(3)
    return _rpy_matrix(_floats(o.get("rpy"), 3)), _floats(o.get("xyz"), 3)


def _pad_inside_parent(root, tip_link, sphere_collision) -> bool:
    """Whether a welded tip link's collision sphere lies inside a capsule of its parent link
    (our Shadow URDF: the pad sphere is the distal capsule's end cap)."""
    joints = [j for j in root.iter("joint") if j.find("child").get("link") == tip_link.get("name")]
    if len(joints) != 1 or joints[0].get("type") != "fixed":
        return False
    R_pt, p_pt = _origin(joints[0])
    _, p_ts = _origin(sphere_collision)
    c = p_pt + R_pt @ p_ts
    r = float(sphere_collision.find("geometry/sphere").get("radius"))
    parent = next(
        (
            link
            for link in root.iter("link")
            if link.get("name") == joints[0].find("parent").get("link")
        ),
        None,
    )
    for coll in [] if parent is None else parent.findall("collision"):
        cap = coll.find("geometry/capsule")
        if cap is None:
            continue
        R, p = _origin(coll)
        half = 0.5 * float(cap.get("length"))
        a, b = p - half * R[:, 2], p + half * R[:, 2]
        ab = b - a
        t = float(np.clip((c - a) @ ab / (ab @ ab), 0.0, 1.0))
        if np.linalg.norm(c - (a + t * ab)) + r <= float(cap.get("radius")) + 1e-9:
            return True
    return False


def urdf_for_drake(hand: HandModel, hand_spec: SimHandSpec) -> str:
    """The hand's URDF as Drake reads it: visuals, mesh collisions, the other importers'
    elements and the joints' dry friction dropped; cylinders as capsules where the spec says so
    (our Shadow URDF writes its capsules as cylinders, urdf/README.md); the HandModel's locked
    joints fixed at their value; a pad sphere that is the end cap of its distal capsule not a
    second collision geometry (one touch would be two coincident contacts, as in the MuJoCo
    plant)."""
    path = Path(hand_spec.model_path or hand.description.urdf_path)
    if path.suffix.lower() != ".urdf":
        raise PlantError(f"the Drake plant reads URDF files, got {path}")
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise PlantError(f"cannot read URDF {path}: {exc}") from exc
    for extra in root.findall("mujoco"):
        root.remove(extra)
    for link in root.iter("link"):
        for tag in ("visual", "collision_checking"):
            for element in link.findall(tag):
                link.remove(element)
        for coll in link.findall("collision"):
            geometry = coll.find("geometry")
            if geometry is None or geometry.find("mesh") is not None:
                link.remove(coll)
                continue
            cyl = geometry.find("cylinder")
            if cyl is not None and hand_spec.cylinders_as_capsules:
                cyl.tag = "capsule"
    for link in root.iter("link"):
        for coll in link.findall("collision"):
            if coll.find("geometry/sphere") is not None and _pad_inside_parent(root, link, coll):
                link.remove(coll)
    for dynamics in root.iter("dynamics"):
        # MultibodyPlant has no dry joint friction (the MuJoCo plant sets it to 0 too)
        dynamics.attrib.pop("friction", None)
    locked = {hand_spec.mj_joint(j): v for j, v in hand.description.locked_joints.items()}
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name in locked:
            _fix_joint(joint, float(locked.pop(name)))
    if locked:
        raise PlantError(f"{path}: locked joints not found: {', '.join(sorted(locked))}")
    return ET.tostring(root, encoding="unicode")


def _fix_joint(joint, value: float) -> None:
    """Turn a revolute or prismatic joint into a fixed one at ``value`` [rad or m]."""
    if value != 0.0:
        axis = _floats(
            joint.find("axis").get("xyz") if joint.find("axis") is not None else "1 0 0", 3
        )
        axis = axis / np.linalg.norm(axis)
        R, p = _origin(joint)
        if joint.get("type") == "prismatic":
            p = p + R @ (value * axis)
        else:
            K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            R = R @ (np.eye(3) + math.sin(value) * K + (1 - math.cos(value)) * K @ K)
        rpy = (
            math.atan2(R[2, 1], R[2, 2]),
            math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2])),
            math.atan2(R[1, 0], R[0, 0]),
        )
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        origin.set("xyz", " ".join(f"{v:.17g}" for v in p))
        origin.set("rpy", " ".join(f"{v:.17g}" for v in rpy))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "dynamics", "mimic"):
        for element in joint.findall(tag):
            joint.remove(element)


def _effort_limits(urdf: str) -> dict[str, float]:
    """joint name -> the URDF's effort limit [N m] (where it gives a positive one)."""
    out = {}
    for joint in ET.fromstring(urdf).iter("joint"):
        limit = joint.find("limit")
        if limit is not None and float(limit.get("effort", 0.0)) > 0:
            out[joint.get("name")] = float(limit.get("effort"))
    return out


# --------------------------------------------------------------------------------------------
# The plant
# --------------------------------------------------------------------------------------------


class DrakePlant:
    """A hand and an object in Drake, behind the :class:`handctl.plant.Plant` protocol.

    The constructor takes :class:`handctl.sim.mujoco_plant.MujocoPlant`'s arguments, with
    ``settings`` a :class:`DrakeSettings`:

    hand: the mounted HandModel (its ``T_world_base`` welds the URDF's root link to the world).
    obj: the object (:class:`handctl.sim.objects.ObjectSpec`, a shape of :data:`SHAPES`).
    noise, faults: the sensing (:mod:`handctl.sim.sensing`, the same on every plant).
    control_dt: control period [s]; a whole multiple of ``settings.time_step``.
    hand_spec: the hand's sim description (the shipped one of ``hand.name`` by default).
    T_world_object: default object pose (4, 4) for :meth:`reset`.
    start_frozen: :meth:`reset` freezes the object.
    drop_fall, drop_gap: [m] the MuJoCo plant's drop criterion.
    """

    def __init__(
        self,
        hand: HandModel,
        obj: ObjectSpec | None = None,
        noise: SensorNoise | None = None,
        faults: SensingFaults | None = None,
        control_dt: float = 0.005,
        settings: DrakeSettings | None = None,
        hand_spec: SimHandSpec | None = None,
        T_world_object: np.ndarray | None = None,
        start_frozen: bool = True,
        drop_fall: float = 0.03,
        drop_gap: float = 0.02,
    ):
        require_pydrake()
        if not isinstance(hand, HandModel):
            raise PlantError(f"hand must be a HandModel, got {type(hand).__name__}")
        self.hand = hand
        self.object = ObjectSpec() if obj is None else obj
        if not isinstance(self.object, ObjectSpec):
            raise PlantError(f"obj must be an ObjectSpec, got {type(self.object).__name__}")
        if self.object.shape not in SHAPES:
            raise PlantError(
                f"the Drake plant has no {self.object.shape!r} object; supported shapes: "
                f"{', '.join(SHAPES)}"
            )
        self.settings = DrakeSettings() if settings is None else settings
        if not isinstance(self.settings, DrakeSettings):
            raise PlantError(
                f"settings must be a DrakeSettings, got {type(self.settings).__name__}"
            )
        self.hand_spec = sim_hand_spec(hand) if hand_spec is None else hand_spec
        self.n_substeps = check_control_dt(control_dt, self.settings.time_step)
        self.control_dt = float(control_dt)
        self.joint_names: tuple[str, ...] = hand.joint_names
        self.fingers: tuple[str, ...] = hand.finger_names
        self.start_frozen = bool(start_frozen)
        self.drop_fall = check_length("drop_fall", drop_fall)
        self.drop_gap = check_length("drop_gap", drop_gap)
        self.sensors = Sensors(self.fingers, noise, faults)
        self._lower = hand.lower.copy()
        self._upper = hand.upper.copy()
        try:
            self._build()
        except RuntimeError as exc:  # pydrake raises RuntimeError for a model it rejects
            raise PlantError(f"Drake cannot build the {hand.name} scene: {exc}") from exc
        if T_world_object is None:
            T_world_object = default_object_pose(hand, self.hand_spec)
        self.T_world_object0 = check_pose(T_world_object)
        self.stats: dict = {}
        self.reset(hand.neutral())

    # -- construction ----------------------------------------------------------------------

    def _build(self) -> None:
        from pydrake.geometry import (
            AddCompliantHydroelasticProperties,
            AddRigidHydroelasticProperties,
            Capsule,
            CollisionFilterDeclaration,
            Cylinder,
            Ellipsoid,
            GeometrySet,
            ProximityProperties,
            Sphere,
        )
        from pydrake.math import RigidTransform, RotationMatrix
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import (
            AddMultibodyPlant,
            CoulombFriction,
            MultibodyPlantConfig,
        )
        from pydrake.multibody.tree import PdControllerGains, SpatialInertia, UnitInertia
        from pydrake.systems.framework import DiagramBuilder

        s, hand, obj = self.settings, self.hand, self.object
        builder = DiagramBuilder()
        config = MultibodyPlantConfig(
            time_step=s.time_step,
            discrete_contact_approximation=s.discrete_contact_approximation,
            contact_model=s.contact_model,
            sap_near_rigid_threshold=s.near_rigid_threshold,
            # contact results of the present state (not of the last step's sampled one): an
            # observation after reset() or set_q() reads the contacts of the state it is in
            use_sampled_output_ports=False,
        )
        plant, scene_graph = AddMultibodyPlant(config, builder)
        urdf = urdf_for_drake(hand, self.hand_spec)
        parser = Parser(plant)
        (instance,) = parser.AddModelsFromString(urdf, "urdf")
        self._instance = instance

        # the mount: the URDF's root link welded to the world at T_world_base
        root_body = plant.GetBodyByName(self._root_link(urdf), instance)
        T = hand.T_world_base.homogeneous
        plant.WeldFrames(plant.world_frame(), root_body.body_frame(), RigidTransform(T))

        # joints: the HandModel's set, its limits; damping and armature from the settings
        joints = {}
        for name in hand.joint_names:
            urdf_name = self.hand_spec.mj_joint(name)
            if not plant.HasJointNamed(urdf_name, instance):
                raise PlantError(f"the URDF has no joint {urdf_name!r} of the HandModel")
            joints[name] = plant.GetJointByName(urdf_name, instance)
        extra = [
            plant.get_joint(j).name()
            for j in plant.GetJointIndices(instance)
            if plant.get_joint(j).num_positions() > 0
            and plant.get_joint(j).name()
            not in {self.hand_spec.mj_joint(n) for n in hand.joint_names}
        ]
        if extra:
            raise PlantError(f"the URDF's joints {extra} are not the HandModel's (lock them)")
        for name, joint in joints.items():
            i = hand.joint_index(name)
            lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
            if not np.allclose((lo, hi), (hand.lower[i], hand.upper[i]), atol=1e-6):
                raise PlantError(
                    f"joint {name!r} range ({lo}, {hi}) differs from the HandModel's "
                    f"({hand.lower[i]}, {hand.upper[i]})"
                )
            joint.set_default_damping(s.joint_damping)

        # one PD servo per actuated joint, in HandModel order (the desired-state port's order)
        efforts = _effort_limits(urdf)
        self._actuators = []
        for name in hand.actuated_names:
            joint = joints[name]
            limit = efforts.get(joint.name(), s.force_limit)
            act = plant.AddJointActuator(f"servo_{name}", joint, limit)
            act.set_default_rotor_inertia(s.armature)
            act.set_default_gear_ratio(1.0)
            self._actuators.append(act)
        for c in hand.description.couplings:
            # q_follower = ratio q_leader + offset (SAP's coupler constraint)
            plant.AddCouplerConstraint(joints[c.follower], joints[c.leader], c.ratio, c.offset)

        # the object: a free body of the spec's mass and inertia, one primitive geometry
        inertia = np.asarray(obj.inertia(), float)
        body = plant.AddRigidBody(
            OBJECT_BODY,
            plant.AddModelInstance(OBJECT_BODY),
            SpatialInertia(
                obj.mass, np.zeros(3), UnitInertia(*(inertia / obj.mass), 0.0, 0.0, 0.0)
            ),
        )
        self._obj_body = body
        size = obj.size
        shape = {
            "sphere": lambda: Sphere(size[0]),
            "ellipsoid": lambda: Ellipsoid(*size),
            "cylinder": lambda: Cylinder(size[0], 2 * size[1]),
            "capsule": lambda: Capsule(size[0], 2 * size[1]),
        }[obj.shape]()
        friction = CoulombFriction(obj.friction, obj.friction)

        hydroelastic = s.contact_model != "point"

        def contact_properties(role: str) -> ProximityProperties:
            """role: "object" (rigid hydroelastic), "pad" (compliant) or "hand" (point)."""
            props = ProximityProperties()
            props.AddProperty("material", "coulomb_friction", friction)
            props.AddProperty("material", "point_contact_stiffness", s.point_contact_stiffness)
            props.AddProperty("material", "relaxation_time", s.relaxation_time)
            if hydroelastic and role == "pad":
                AddCompliantHydroelasticProperties(s.resolution_hint, s.hydroelastic_modulus, props)
            elif hydroelastic and role == "object":
                AddRigidHydroelasticProperties(s.resolution_hint, props)
            return props

        obj_geom = plant.RegisterCollisionGeometry(
            body, RigidTransform(), shape, "object_geom", contact_properties("object")
        )
        # body index -> finger (absent: not a fingertip sensor)
        self._body_finger: dict[int, int] = {}
        self._tip_bodies = []
        for i, finger in enumerate(hand.fingers):
            tip_name = self.hand_spec.tip_bodies.get(finger.name, finger.tip_frame)
            if not plant.HasBodyNamed(tip_name, instance):
                raise PlantError(f"no tip body {tip_name!r} of finger {finger.name!r} in the URDF")
            tip = plant.GetBodyByName(tip_name, instance)
            self._tip_bodies.append(tip)
            self._body_finger[int(tip.index())] = i
            # the tactile sensor covers the distal phalanx: the tip and the body it is welded to
            joint = self._inboard_joint(plant, tip)
            if joint is not None and joint.num_velocities() == 0:
                self._body_finger[int(joint.parent_body().index())] = i
        # every hand geometry the object's friction (Drake combines two coefficients as
        # 2 a b / (a + b): equal ones give the object's, as MuJoCo's priority does);
        # hydroelastic: the pads compliant, the rest of the hand (which the object seldom
        # touches) in point contact with it, cheaper
        hand_geoms = []
        for b in plant.GetBodyIndices(instance):
            pad = int(b) in self._body_finger
            for g in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
                scene_graph.AssignRole(
                    plant.get_source_id(),
                    g,
                    contact_properties("pad" if pad else "hand"),
                    _replace_role(),
                )
                hand_geoms.append(g)

        plant.set_gravity_enabled(instance, not s.gravity_compensation)
        plant.mutable_gravity_field().set_gravity_vector(np.asarray(s.gravity, float))
        plant.Finalize()
        if not s.self_collision:
            scene_graph.collision_filter_manager().Apply(
                CollisionFilterDeclaration().ExcludeWithin(GeometrySet(hand_geoms))
            )
        self._obj_geom = obj_geom

        # servo damping: critical on each actuated joint's reflected inertia at q = 0
        context = plant.CreateDefaultContext()
        M = plant.CalcMassMatrix(context)
        for name, act in zip(hand.actuated_names, self._actuators, strict=True):
            v = joints[name].velocity_start()
            kd = 2.0 * s.dampratio * math.sqrt(s.kp * M[v, v])
            act.set_controller_gains(PdControllerGains(p=s.kp, d=kd))

        self._diagram = builder.Build()
        self._plant = plant
        self._context = self._diagram.CreateDefaultContext()
        self._plant_context = plant.GetMyMutableContextFromRoot(self._context)
        self._desired = plant.get_desired_state_input_port(instance)
        self._qidx = np.array([joints[n].position_start() for n in hand.joint_names], np.intp)
        self._vidx = np.array([joints[n].velocity_start() for n in hand.joint_names], np.intp)
        self._obj_joint = next(
            plant.get_joint(j)
            for j in plant.GetJointIndices(body.model_instance())
            if plant.get_joint(j).child_body().index() == body.index()
        )
        self._hand_bodies = {int(b) for b in plant.GetBodyIndices(instance)}
        self._tip_radii = np.array([f.tip_radius for f in hand.fingers])
        self._obj_index = int(body.index())
        inspector = scene_graph.model_inspector()
        self._geom_body = {
            g.get_value(): int(plant.GetBodyFromFrameId(inspector.GetFrameId(g)).index())
            for g in inspector.GetAllGeometryIds()
        }
        self._RigidTransform, self._RotationMatrix = RigidTransform, RotationMatrix

    @staticmethod
    def _root_link(urdf: str) -> str:
        root = ET.fromstring(urdf)
        children = {j.find("child").get("link") for j in root.iter("joint")}
        roots = [link.get("name") for link in root.iter("link") if link.get("name") not in children]
        if len(roots) != 1:
            raise PlantError(f"the URDF must have one root link, has {roots}")
        return roots[0]

    def _inboard_joint(self, plant, body):
        for j in plant.GetJointIndices(self._instance):
            joint = plant.get_joint(j)
            if joint.child_body().index() == body.index():
                return joint
        return None

    @property
    def tip_radii(self) -> np.ndarray:
        """Pad sphere radii (nf,) [m] (the HandModel's)."""
        return self._tip_radii.copy()

    # -- Plant protocol ---------------------------------------------------------------------

    def reset(self, q: np.ndarray, T_world_object: np.ndarray | None = None, seed: int = 0) -> None:
        """Hand at ``q`` (clamped into the limits), zero velocity, targets = q; object at its pose
        (the default one if None), at rest, frozen if ``start_frozen``; noise reseeded."""
        check_seed(seed)
        q, clamped = check_command(Command(q), self.hand.nq, self._lower, self._upper)
        T = self.T_world_object0 if T_world_object is None else check_pose(T_world_object)
        plant, ctx = self._plant, self._plant_context
        self._diagram.SetDefaultContext(self._context)
        self._context.SetTime(0.0)
        self._obj_joint.Unlock(ctx)
        q_servo, residual = servo_targets(self.hand, q)
        positions = plant.GetPositions(ctx)
        positions[self._qidx] = q if not self.hand.coupled else self.hand.full_q(q_servo)
        plant.SetPositions(ctx, positions)
        plant.SetVelocities(ctx, np.zeros(plant.num_velocities()))
        self._set_object_pose(T)
        self._set_targets(q_servo)
        self.stats = {
            "steps": 0,
            "clamped_targets": clamped,
            "clamped_commands": int(clamped > 0),
            "uncoupled_targets": 0,
            "coupling_residual_max": 0.0,
        }
        count_uncoupled(self.stats, residual)
        self._z_ref = float(T[2, 3])
        self.frozen = False
        if self.start_frozen:
            self.freeze_object()
        self.sensors.reset(seed)
        self._steps = 0
        self._contacts_cache = None

    def observe(self) -> Observation:
        reading, _ = self._contacts()
        x = self._plant.GetPositions(self._plant_context)
        v = self._plant.GetVelocities(self._plant_context)
        return self.sensors.observe(
            self._context.get_time(), x[self._qidx], v[self._vidx], reading, self.object_pose()
        )

    def apply(self, command: Command) -> None:
        """Joint targets (nq,) to the servos (a coupled hand's: the actuated joints' nearest
        ``q_a``, as :meth:`handctl.sim.mujoco_plant.MujocoPlant.apply`)."""
        self._set_targets(servo_command(self.hand, command, self._lower, self._upper, self.stats))

    def _set_targets(self, q_servo: np.ndarray) -> None:
        self._desired.FixValue(
            self._plant_context, np.concatenate((q_servo, np.zeros(len(q_servo))))
        )

    def step(self, command: Command | None = None) -> None:
        """Advance by ``control_dt`` (applying ``command`` first, if given)."""
        if command is not None:
            self.apply(command)
        plant, ctx = self._plant, self._plant_context
        h = self.settings.time_step
        try:
            for _ in range(self.n_substeps):
                # one discrete update of the plant (what a Simulator does at each period)
                x_next = plant.EvalUniquePeriodicDiscreteUpdate(ctx)
                ctx.SetDiscreteState(x_next)
                self._steps += 1
                self._context.SetTime(self._steps * h)
        except RuntimeError as exc:
            raise PlantError(f"Drake step failed: {exc}") from exc
        self._contacts_cache = None
        self.stats["steps"] += 1

    def freeze_object(self) -> None:
        """Lock the object's floating joint at its current pose (velocity held at zero)."""
        self._obj_joint.Lock(self._plant_context)
        self.frozen = True
        self._contacts_cache = None

    def release_object(self) -> None:
        self._obj_joint.Unlock(self._plant_context)
        self.frozen = False
        self._z_ref = float(self.object_pose()[2, 3])
        self._contacts_cache = None

    def truth(self) -> GroundTruth:
        reading, (f_obj, other) = self._contacts()
        T = self.object_pose()
        V = self._plant.EvalBodySpatialVelocityInWorld(self._plant_context, self._obj_body)
        v = np.concatenate((V.translational(), V.rotational()))
        return GroundTruth(
            t=float(self._context.get_time()),
            T_world_object=T,
            v_world_object=v,
            in_contact=reading.in_contact.copy(),
            p_world_contact=reading.p_world_contact.copy(),
            f_world_contact=f_obj.copy(),
            other_contacts=other,
            dropped=self._dropped(T),
            extra={
                "n_world_contact": reading.n_world_contact.copy(),
                "f_normal": reading.f_normal.copy(),
                "frozen": self.frozen,
                "ncon": self._ncon,
            },
        )

    # -- helpers ------------------------------------------------------------------------------

    def object_pose(self) -> np.ndarray:
        """True ``T_world_object`` (4, 4)."""
        X = self._plant.EvalBodyPoseInWorld(self._plant_context, self._obj_body)
        return X.GetAsMatrix4()

    def tip_positions(self) -> np.ndarray:
        """Drake's pad sphere centres (nf, 3) [m] (the tip bodies' origins)."""
        ctx = self._plant_context
        return np.array(
            [self._plant.EvalBodyPoseInWorld(ctx, b).translation() for b in self._tip_bodies]
        )

    def set_q(self, q: np.ndarray) -> None:
        """Set the joint positions (no dynamics) (for tests)."""
        positions = self._plant.GetPositions(self._plant_context)
        positions[self._qidx] = self.hand.check_q(q)
        self._plant.SetPositions(self._plant_context, positions)
        self._contacts_cache = None

    def _set_object_pose(self, T: np.ndarray) -> None:
        ctx = self._plant_context
        X = self._RigidTransform(self._RotationMatrix(T[:3, :3]), T[:3, 3])
        self._plant.SetFreeBodyPose(ctx, self._obj_body, X)
        from pydrake.multibody.math import SpatialVelocity

        self._plant.SetFreeBodySpatialVelocity(ctx, self._obj_body, SpatialVelocity.Zero())

    def _contacts(self):
        if self._contacts_cache is None:
            self._contacts_cache = self._merge_contacts()
        return self._contacts_cache

    def _merge_contacts(self):
        """The true per-finger reading, the contact force on the object per finger (nf, 3) [N]
        and the number of object contacts with non-fingertip hand bodies, from Drake's point
        contacts: per finger the force-weighted mean position, the force-weighted mean normal
        (object -> finger), its norm (the merged normal force), the total force (as the MuJoCo
        plant merges its contacts)."""
        nf = len(self.fingers)
        results = self._plant.get_contact_results_output_port().Eval(self._plant_context)
        other = 0
        fn_sum = np.zeros(nf)
        p_sum = np.zeros((nf, 3))
        n_sum = np.zeros((nf, 3))
        f_obj = np.zeros((nf, 3))
        touched = np.zeros(nf, dtype=bool)
        self._ncon = results.num_point_pair_contacts() + results.num_hydroelastic_contacts()
        for partner, p, n, f in self._object_contacts(results):
            i = self._body_finger.get(partner, -1)
            if i < 0:
                other += partner in self._hand_bodies
                continue
            fn = max(0.0, -float(f @ n))  # the finger pushes the object along -n
            touched[i] = True
            fn_sum[i] += fn
            p_sum[i] += fn * p
            n_sum[i] += fn * n
            f_obj[i] += f
        reading = ContactReading.empty(nf)
        for i in np.flatnonzero(touched & (fn_sum > 0.0)):
            norm = float(np.linalg.norm(n_sum[i]))
            reading.in_contact[i] = True
            reading.p_world_contact[i] = p_sum[i] / fn_sum[i]
            reading.n_world_contact[i] = n_sum[i] / norm
            reading.f_normal[i] = norm
        return reading, (f_obj, other)

    def _object_contacts(self, results):
        """(partner body index, point (3,) [m], unit normal object -> partner (3,), force on
        the object (3,) [N]) of every contact of the object, point pairs and hydroelastic
        patches alike (a patch: its centroid, its area-weighted mean normal, its total force)."""
        obj = self._obj_index
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            nhat = info.point_pair().nhat_BA_W  # from B into A
            f_B = info.contact_force()  # on B
            if b == obj:
                yield a, info.contact_point(), nhat, f_B
            elif a == obj:
                yield b, info.contact_point(), -nhat, -f_B
        for k in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(k)
            surface = info.contact_surface()
            # the body of geometry M is body A; the faces' normals point out of N into M
            m = self._geom_body[surface.id_M().get_value()]
            nb = self._geom_body[surface.id_N().get_value()]
            if obj not in (m, nb):
                continue
            normal = np.zeros(3)
            for face in range(surface.num_faces()):
                normal += surface.area(face) * surface.face_normal(face)
            normal /= np.linalg.norm(normal)
            f_A = info.F_Ac_W().translational()  # on body A (of M), at the centroid
            if m == obj:
                yield nb, surface.centroid(), -normal, f_A
            else:
                yield m, surface.centroid(), normal, -f_A

    def _dropped(self, T: np.ndarray) -> bool:
        if self.frozen:
            return False
        centre = T[:3, 3]
        if self._z_ref - centre[2] > self.drop_fall:
            return True
        gaps = np.linalg.norm(self.tip_positions() - centre, axis=1) - self._tip_radii
        return float(gaps.min()) - self.object.bounding_radius > self.drop_gap


def _replace_role():
    from pydrake.geometry import RoleAssign

    return RoleAssign.kReplace
