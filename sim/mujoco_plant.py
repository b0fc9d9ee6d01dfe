"""The MuJoCo plant: a :class:`handctl.plant.Plant` on a MuJoCo scene built from the hand's URDF.

One control period (:attr:`MujocoPlant.control_dt`, 5 ms by default) is ``control_dt / timestep``
physics steps. Joint position targets go to one position servo per hand joint. Sensing:
contacts between each finger's distal geoms and the object, merged per finger (force-weighted
mean position, force-weighted mean normal, total normal force), then noise and faults from
:mod:`handctl.sim.sensing`. The object pose stands in for visual tracking. Everything the
controller must not see is in :meth:`MujocoPlant.truth`.

MuJoCo conventions used here (see the MuJoCo docs, "Contact" and ``mj_contactForce``): a
contact's ``frame[:3]`` is its normal, pointing from ``geom1`` to ``geom2``; ``mj_contactForce``
returns the force of ``geom1`` on ``geom2`` in the contact frame, normal component first
(positive: pushing the geoms apart). ``contact.pos`` is the midpoint between the two surfaces.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from handctl.errors import PlantError
from handctl.model.hand import HandModel
from handctl.plant import Command, GroundTruth, Observation, check_command
from handctl.sim.servos import count_uncoupled, servo_command, servo_targets

from .grasps import default_object_pose
from .kernels import body_pose, free_body_twist, merge_contacts, min_pad_gap
from .objects import ObjectSpec, check_length
from .scene import (
    ANCHOR_BODY,
    FREEZE_WELD,
    OBJECT_BODY,
    OBJECT_GEOM,
    OBJECT_JOINT,
    MujocoSettings,
    SimHandSpec,
    build_scene,
    sim_hand_spec,
)
from .sensing import ContactReading, SensingFaults, SensorNoise, Sensors, check_seed

_N_WARNING = int(mujoco.mjtWarning.mjNWARNING)
_WARNING_NAMES = [mujoco.mjtWarning(i).name.removeprefix("mjWARN_") for i in range(_N_WARNING)]


def check_pose(T: np.ndarray, name: str = "T_world_object") -> np.ndarray:
    """``T`` as a float (4, 4) rigid transform, or a :class:`PlantError`."""
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PlantError(f"{name} must be a (4, 4) transform, got {type(T).__name__}") from exc
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise PlantError(f"{name} must be a finite (4, 4) transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise PlantError(f"{name}[:3, :3] is not a rotation matrix")
    return T


def check_control_dt(control_dt: float, timestep: float) -> int:
    """Number of physics steps in a control period; the period must be a multiple of the step."""
    if not (isinstance(control_dt, (int, float)) and math.isfinite(control_dt) and control_dt > 0):
        raise PlantError(f"control_dt must be a positive number [s], got {control_dt!r}")
    n = round(control_dt / timestep)
    if n < 1 or abs(n * timestep - control_dt) > 1e-9:
        raise PlantError(
            f"control_dt {control_dt} s must be a whole multiple of the timestep {timestep} s"
        )
    return n


class MujocoPlant:
    """A hand and an object in MuJoCo, behind the :class:`handctl.plant.Plant` protocol.

    hand: the mounted HandModel (its ``T_world_base`` is the MuJoCo mount too; build it with
        :func:`handctl.sim.scene.mounted_hand` for the default palm-down mount).
    obj: the object (:class:`handctl.sim.objects.ObjectSpec`; the 5 cm sphere by default).
    noise: sensor noise (the paper's by default; ``SensorNoise.off()`` for none).
    faults: sensing faults (none by default).
    control_dt: control period [s]; a whole multiple of ``settings.timestep``.
    settings: physics figures (:class:`handctl.sim.scene.MujocoSettings`).
    hand_spec: how to build the hand in MuJoCo (the shipped spec of ``hand.name`` by default).
    T_world_object: default object pose (4, 4) for :meth:`reset`; by default the hand spec's
        grasp centre (:func:`handctl.sim.grasps.default_object_pose`).
    start_frozen: :meth:`reset` freezes the object (the paper's first phase: grasp a fixed
        object, then release it).
    on_warning: ``"raise"`` (a :class:`PlantError` after the step that raised a MuJoCo warning)
        or ``"count"`` (only counted in ``stats["mujoco_warnings"]``).
    drop_fall: [m] the object counts as dropped once its centre is this far below its pose at
        reset, or at release if released since ...
    drop_gap: [m] ... or once its surface is this far from every fingertip pad.
    """

    def __init__(
        self,
        hand: HandModel,
        obj: ObjectSpec | None = None,
        noise: SensorNoise | None = None,
        faults: SensingFaults | None = None,
        control_dt: float = 0.005,
        settings: MujocoSettings | None = None,
        hand_spec: SimHandSpec | None = None,
        T_world_object: np.ndarray | None = None,
        start_frozen: bool = True,
        on_warning: str = "raise",
        drop_fall: float = 0.03,
        drop_gap: float = 0.02,
    ):
        if not isinstance(hand, HandModel):
            raise PlantError(f"hand must be a HandModel, got {type(hand).__name__}")
        self.hand = hand
        self.object = ObjectSpec() if obj is None else obj
        if not isinstance(self.object, ObjectSpec):
            raise PlantError(f"obj must be an ObjectSpec, got {type(self.object).__name__}")
        self.settings = MujocoSettings() if settings is None else settings
        self.hand_spec = sim_hand_spec(hand) if hand_spec is None else hand_spec
        if on_warning not in ("raise", "count"):
            raise PlantError(f"on_warning must be 'raise' or 'count', got {on_warning!r}")
        self.on_warning = on_warning
        self.n_substeps = check_control_dt(control_dt, self.settings.timestep)
        self.control_dt = float(control_dt)
        self.joint_names: tuple[str, ...] = hand.joint_names
        self.fingers: tuple[str, ...] = hand.finger_names
        self.start_frozen = bool(start_frozen)
        self.drop_fall = check_length("drop_fall", drop_fall)
        self.drop_gap = check_length("drop_gap", drop_gap)
        self.sensors = Sensors(self.fingers, noise, faults)

        self.spec, self.index = self._build_scene(hand.T_world_base.homogeneous)
        try:
            self.model = self.spec.compile()
        except (ValueError, RuntimeError) as exc:
            raise PlantError(f"MuJoCo cannot compile the {hand.name} scene: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self._index_model()
        if T_world_object is None:
            T_world_object = default_object_pose(hand, self.hand_spec)
        self.T_world_object0 = check_pose(T_world_object)
        self.stats: dict = {}
        self.reset(hand.neutral())

    # -- construction ----------------------------------------------------------------------

    def _build_scene(self, T_world_base: np.ndarray):
        """The scene's MjSpec and name tables (a plant of another hand file overrides it)."""
        return build_scene(self.hand, self.object, self.hand_spec, self.settings, T_world_base)

    def _index_model(self) -> None:
        m = self.model
        jids = [m.joint(n).id for n in self.index.mj_joint_names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jids], dtype=np.intp)
        self._dadr = np.array([m.jnt_dofadr[j] for j in jids], dtype=np.intp)
        self._lower = self.hand.lower.copy()
        self._upper = self.hand.upper.copy()
        # the servos are the hand's actuated joints (all of them without couplings), in order
        self._coupled = self.hand.coupled
        if m.nu != self.hand.na:
            raise PlantError(f"{m.nu} servos in the scene for {self.hand.na} actuated joints")
        # the servo of each actuated joint, in HandModel order (a file's own actuators come in
        # its order; build_scene adds them in ours)
        servo_of = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)}
        actuated = [m.joint(self.hand_spec.mj_joint(j)).id for j in self.hand.actuated_names]
        ctrl = np.array([servo_of.get(j, -1) for j in actuated], dtype=np.intp)
        if np.any(ctrl < 0):
            raise PlantError("an actuated joint has no servo in the scene")
        self._ctrl = slice(None) if np.array_equal(ctrl, np.arange(m.nu)) else ctrl
        self._obj_body = m.body(OBJECT_BODY).id
        self._obj_geom = m.geom(OBJECT_GEOM).id
        oj = m.joint(OBJECT_JOINT).id
        self._obj_qadr = int(m.jnt_qposadr[oj])
        self._obj_dadr = int(m.jnt_dofadr[oj])
        self._mocap = int(m.body_mocapid[m.body(ANCHOR_BODY).id])
        self._weld = m.equality(FREEZE_WELD).id
        self._tip_bodies = np.array([m.body(b).id for b in self.index.tip_bodies], dtype=np.intp)
        self._tip_radii = np.array([m.geom_size[m.geom(g).id][0] for g in self.index.tip_geoms])
        # geom id -> finger index (-1: not a fingertip sensor), and the hand's geoms
        self._geom_finger = np.full(m.ngeom, -1, dtype=np.intp)
        for i, bodies in enumerate(self.index.sensor_bodies):
            for b in bodies:
                bid = m.body(b).id
                self._geom_finger[m.geom_bodyid == bid] = i
        hand_bodies = np.ones(m.nbody, dtype=bool)
        hand_bodies[[0, self._obj_body, m.body(ANCHOR_BODY).id]] = False
        self._geom_is_hand = hand_bodies[m.geom_bodyid].astype(np.intp)
        self._pyramidal = m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
        # what the current physics state is sensed as, written in place by _merge_contacts
        # (observe and truth copy from these)
        nf = len(self.fingers)
        self._reading = ContactReading.empty(nf)
        self._f_world_contact = np.zeros((nf, 3))
        self._other_contacts = 0
        self._T_world_object = np.eye(4)

    @property
    def tip_radii(self) -> np.ndarray:
        """Pad sphere radii (nf,) [m] of the MuJoCo tip geoms."""
        return self._tip_radii.copy()

    # -- Plant protocol ---------------------------------------------------------------------

    def reset(self, q: np.ndarray, T_world_object: np.ndarray | None = None, seed: int = 0) -> None:
        """Hand at ``q`` (clamped into the limits), zero velocity, targets = q; object at its pose
        (the default one if None), at rest, frozen if ``start_frozen``; noise reseeded."""
        check_seed(seed)  # before anything changes: a bad reset leaves the plant as it was
        q, clamped = check_command(Command(q), self.hand.nq, self._lower, self._upper)
        T = self.T_world_object0 if T_world_object is None else check_pose(T_world_object)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q_servo, residual = servo_targets(self.hand, q)
        d.qpos[self._qadr] = q if not self._coupled else self.hand.full_q(q_servo)
        d.ctrl[self._ctrl] = q_servo
        self._set_object_pose(T)
        d.eq_active[self._weld] = 0
        mujoco.mj_forward(m, d)
        self.stats = {
            "steps": 0,
            "clamped_targets": clamped,
            "clamped_commands": int(clamped > 0),
            "mujoco_warnings": 0,
            "warnings_by_type": {},
            "uncoupled_targets": 0,
            "coupling_residual_max": 0.0,
        }
        count_uncoupled(self.stats, residual)
        self._warnings_seen = np.zeros(_N_WARNING, dtype=np.int64)
        self._z_ref = float(T[2, 3])
        self.frozen = False
        if self.start_frozen:
            self.freeze_object()
        self.sensors.reset(seed)
        self._sensed = False

    def observe(self) -> Observation:
        d = self.data
        reading, _ = self._contacts()
        # qpos[...] and qvel[...] by an index array are new arrays: handed over, not copied
        return self.sensors.observe(
            d.time,
            d.qpos[self._qadr],
            d.qvel[self._dadr],
            reading,
            self._T_world_object,
            copy_q=False,
        )

    def apply(self, command: Command) -> None:
        """Joint targets (nq,) to the servos. A coupled hand's servos take only the actuated
        joints (the nearest q_a, :meth:`HandModel.actuated_q`): a target off the coupling is
        not reached, and counted in ``stats["uncoupled_targets"]`` with its largest residual
        ``stats["coupling_residual_max"]`` [rad]."""
        self.data.ctrl[self._ctrl] = servo_command(
            self.hand, command, self._lower, self._upper, self.stats
        )

    def step(self, command: Command | None = None) -> None:
        """Advance by ``control_dt`` (applying ``command`` first, if given)."""
        if command is not None:
            self.apply(command)
        try:
            mujoco.mj_step(self.model, self.data, self.n_substeps)
        except Exception as exc:  # MuJoCo raises on a fatal error (e.g. out of memory)
            raise PlantError(f"MuJoCo step failed: {exc}") from exc
        self._sensed = False
        self.stats["steps"] += 1
        self._check_warnings()

    def freeze_object(self) -> None:
        """Weld the object to a mocap anchor at its current pose, and stop it."""
        d = self.data
        d.mocap_pos[self._mocap] = d.xpos[self._obj_body]
        d.mocap_quat[self._mocap] = d.xquat[self._obj_body]
        d.qvel[self._obj_dadr : self._obj_dadr + 6] = 0.0
        d.eq_active[self._weld] = 1
        self.frozen = True

    def release_object(self) -> None:
        self.data.eq_active[self._weld] = 0
        self.frozen = False
        # the fall is measured from where it is let go
        self._z_ref = float(self.data.xpos[self._obj_body][2])

    def truth(self) -> GroundTruth:
        d = self.data
        reading, (f_obj, other) = self._contacts()
        T = self._T_world_object.copy()
        v = np.empty(6)
        free_body_twist(d.qvel, self._obj_dadr, T, v)
        return GroundTruth(
            t=float(d.time),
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
                "ncon": int(d.ncon),
            },
        )

    # -- helpers ------------------------------------------------------------------------------

    def object_pose(self) -> np.ndarray:
        """True ``T_world_object`` (4, 4)."""
        T = np.empty((4, 4))
        body_pose(self.data.xpos, self.data.xmat, self._obj_body, T)
        return T

    def tip_positions(self) -> np.ndarray:
        """MuJoCo's pad sphere centres (nf, 3) [m] (after the last step or forward)."""
        return self.data.xpos[self._tip_bodies].copy()

    def set_q(self, q: np.ndarray) -> None:
        """Set the joint positions (no dynamics) and run forward kinematics (for tests)."""
        self.data.qpos[self._qadr] = self.hand.check_q(q)
        mujoco.mj_kinematics(self.model, self.data)
        self._sensed = False  # the contacts themselves are only recomputed by the next step

    def _set_object_pose(self, T: np.ndarray) -> None:
        d, a = self.data, self._obj_qadr
        d.qpos[a : a + 3] = T[:3, 3]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, T[:3, :3].reshape(9))
        d.qpos[a + 3 : a + 7] = quat
        d.qvel[self._obj_dadr : self._obj_dadr + 6] = 0.0

    def _contacts(self):
        """The true per-finger reading, the contact force on the object per finger (nf, 3) [N]
        and the number of object contacts with non-fingertip hand geoms; the true object pose
        in ``_T_world_object``. Sensed once per physics state (an observe() and a truth() of the
        same cycle merge the contacts once) into the plant's buffers: callers copy."""
        if not self._sensed:
            self._merge_contacts()
        return self._reading, (self._f_world_contact, self._other_contacts)

    def _merge_contacts(self):
        """Sense the current state into the buffers (:func:`handctl.sim.kernels.merge_contacts`:
        per finger, the force-weighted mean position, the force-weighted normal, its norm as the
        merged normal force, the total contact force on the object); returns them."""
        d, r = self.data, self._reading
        con = d.contact
        self._other_contacts = int(
            merge_contacts(
                con.geom,
                con.frame,
                con.pos,
                con.efc_address,
                con.dim,
                con.friction,
                d.efc_force,
                self._pyramidal,
                self._obj_geom,
                self._geom_finger,
                self._geom_is_hand,
                r.in_contact,
                r.p_world_contact,
                r.n_world_contact,
                r.f_normal,
                self._f_world_contact,
            )
        )
        body_pose(d.xpos, d.xmat, self._obj_body, self._T_world_object)
        self._sensed = True
        return r, (self._f_world_contact, self._other_contacts)

    def _dropped(self, T: np.ndarray) -> bool:
        if self.frozen:
            return False
        x, y, z = T[0, 3], T[1, 3], T[2, 3]
        if self._z_ref - z > self.drop_fall:
            return True
        # the smallest gap between a pad sphere and the object's centre
        gap = min_pad_gap(self.data.xpos, self._tip_bodies, self._tip_radii, x, y, z)
        return bool(gap - self.object.bounding_radius > self.drop_gap)

    def _check_warnings(self) -> None:
        counts = self.data.warning.number  # (mjNWARNING,) counters since the last reset
        if counts.tolist() == self._warnings_seen.tolist():  # the common case, cheaply
            return
        new = counts - self._warnings_seen
        if new.any():
            self._warnings_seen = counts.copy()
            names = {_WARNING_NAMES[i]: int(new[i]) for i in np.flatnonzero(new > 0)}
            self.stats["mujoco_warnings"] += int(new.sum())
            for k, v in names.items():
                self.stats["warnings_by_type"][k] = self.stats["warnings_by_type"].get(k, 0) + v
            if self.on_warning == "raise":
                raise PlantError(f"MuJoCo warnings at t = {self.data.time:.4f} s: {names}")
