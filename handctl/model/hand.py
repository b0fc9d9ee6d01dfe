"""Hand models on Pinocchio: a URDF plus a small hand description, and a configuration wrapper.

:class:`HandModel` turns a URDF and a :class:`HandDescription` (fingers, their tip frames, the
fingertip radius, which joints are locked) into a Pinocchio model. Nothing here is specific to one
hand: :func:`shadow_hand` (our URDF in ``urdf/``) and :func:`allegro_hand` (the URDF shipped by
``example-robot-data``) are two descriptions of the same kind.

:class:`HandConfiguration` wraps model, data and q in the manner of pink and mink: kinematics runs
once per :meth:`HandConfiguration.update`, and every query after that (fingertip poses, the
translational Jacobian of a contact point, the manipulability of eq. (3) of the paper) reads the
cached result.

Frames: ``world`` is the frame the hand is mounted in (``T_world_base`` places the URDF root in
it). Contact Jacobians are expressed in ``world`` and map joint velocities [rad/s] to the
velocity [m/s] of the finger's material point at the contact.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np
import pinocchio as pin

from handctl.errors import HandModelError
from handctl.model import kernels
from handctl.resources import urdf_dir, urdf_path  # noqa: F401 - urdf_dir kept importable here

FloatArray = np.ndarray


@dataclass(frozen=True)
class FingerSpec:
    """One finger of a hand description.

    name: short name used everywhere in handctl (``"th"``, ``"ff"``, ...).
    tip_frame: URDF frame at the centre of the fingertip's pad sphere.
    tip_radius: radius of the fingertip's pad sphere [m].
    pad_normal: unit vector (3,) in the tip frame from the pad sphere's centre out through the
        middle of the tactile pad (the side that touches an object in a fingertip grasp).
    role: what the finger is to a grasp, one of :data:`ROLES` (``""``: none); experiments
        choose fingers by role (the paper's thumb, index, middle and ring), not by name.
    """

    name: str
    tip_frame: str
    tip_radius: float
    pad_normal: tuple[float, float, float] = (0.0, -1.0, 0.0)
    role: str = ""


#: The fingers' roles (:attr:`FingerSpec.role`).
ROLES = ("thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class JointCoupling:
    """A linear joint coupling ``q[follower] = ratio * q[leader] + offset`` (e.g. the Shadow
    J1/J2 tendon): the follower has no actuator of its own, the leader's actuator drives both.

    Declared in the description, not in the URDF, so one URDF serves coupled and independent modes.
    :class:`HandModel` turns the couplings into the map ``q = C q_a + q0`` from the actuated
    coordinates (every joint but the followers, each at its leader's value) to the full q.

    leader, follower: joint names. ratio: [rad/rad], non-zero. offset: [rad].
    """

    leader: str
    follower: str
    ratio: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class HandDescription:
    """What handctl needs to know about a hand beyond its URDF.

    name: a label (``"shadow"``, ``"allegro"``).
    urdf_path: path of the URDF file.
    fingers: the fingers, in the order handctl reports them.
    locked_joints: joints removed from the model, held at the given value [rad].
    couplings: joint couplings (empty: all joints independent).
    palm_normal: (3,) unit vector out of the palm, in the URDF root's frame.
    finger_direction: (3,) unit vector from the wrist towards the fingertips, same frame.
        With ``palm_normal`` it fixes the hand frame every hand shares (:func:`R_base_hand`):
        z along the fingers, y out of the back of the hand, x = y x z across the fingers
        (the fingers' flexion axis, pointing from the little-finger side to the index side).
    """

    name: str
    urdf_path: Path
    fingers: tuple[FingerSpec, ...]
    locked_joints: Mapping[str, float] = field(default_factory=dict)
    couplings: tuple[JointCoupling, ...] = ()
    palm_normal: tuple[float, float, float] = (0.0, -1.0, 0.0)
    finger_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)


def fingers_by_role(description: HandDescription, roles: Sequence[str]) -> tuple[str, ...]:
    """The names of the fingers that have ``roles``, in that order."""
    by_role = {f.role: f.name for f in description.fingers if f.role}
    missing = [r for r in roles if r not in by_role]
    if missing:
        raise HandModelError(
            f"hand {description.name!r} has no finger of role {', '.join(missing)}; roles: "
            f"{', '.join(f'{r} ({n})' for r, n in by_role.items())}"
        )
    return tuple(by_role[r] for r in roles)


def R_base_hand(description: HandDescription) -> np.ndarray:
    """``R_base_hand`` (3, 3): the hand frame's axes (see :class:`HandDescription`) in the URDF
    root's frame, as columns. Identity for the Shadow Hand."""
    n = np.asarray(description.palm_normal, float)
    f = np.asarray(description.finger_direction, float)
    z = f / np.linalg.norm(f)
    y = -(n - (n @ z) * z)
    norm = np.linalg.norm(y)
    if not (np.isfinite(norm) and norm > 1e-9):
        raise HandModelError(
            f"hand {description.name!r}: palm_normal and finger_direction must be finite and "
            "not parallel"
        )
    y /= norm
    return np.column_stack([np.cross(y, z), y, z])


# --------------------------------------------------------------------------------------------
# Shipped descriptions
# --------------------------------------------------------------------------------------------

SHADOW_FINGERS = ("th", "ff", "mf", "rf", "lf")
SHADOW_ROLES = {"th": "thumb", "ff": "index", "mf": "middle", "rf": "ring", "lf": "little"}
#: Fingertip pad radius of our Shadow URDF [m] (the distal capsule's radius, see urdf/README.md).
SHADOW_TIP_RADIUS = {"th": 0.00918, "ff": 0.00705, "mf": 0.00705, "rf": 0.00705, "lf": 0.00705}
SHADOW_WRIST_JOINTS = ("rh_WRJ2", "rh_WRJ1")
#: Pad normal in the tip frame: fingers flex towards -y of their distal link; the thumb's distal
#: joint (rh_THJ1, range [-pi/2, 0]) flexes its tip towards -x of its distal link.
SHADOW_PAD_NORMAL = {
    "th": (-1.0, 0.0, 0.0),
    "ff": (0.0, -1.0, 0.0),
    "mf": (0.0, -1.0, 0.0),
    "rf": (0.0, -1.0, 0.0),
    "lf": (0.0, -1.0, 0.0),
}


#: The J1/J2 coupling of the Shadow fingers FF, MF, RF and LF [rad/rad]: the published MJCF's
#: fixed tendon ``T_*J1c`` keeps 0.00705 q_J1 - 0.00805 q_J2 within +-0.001 (urdf/README.md,
#: "Coupled mode"), i.e. q_J1 = (0.00805 / 0.00705) q_J2 at the middle of its band.
SHADOW_J1_J2_RATIO = 0.00805 / 0.00705


def shadow_couplings() -> tuple[JointCoupling, ...]:
    """The Shadow Hand as it is built: one actuator for J1 and J2 of FF, MF, RF and LF (J1
    follows J2 at :data:`SHADOW_J1_J2_RATIO`)."""
    return tuple(
        JointCoupling(f"rh_{f}J2", f"rh_{f}J1", SHADOW_J1_J2_RATIO)
        for f in ("FF", "MF", "RF", "LF")
    )


def shadow_description(free_wrist: bool = False, coupled: bool = False) -> HandDescription:
    """The right Shadow Dexterous Hand of ``urdf/shadow_hand.urdf`` (shipped as package data).

    free_wrist: keep ``rh_WRJ2`` and ``rh_WRJ1`` in the model (default: locked at 0, leaving the
        paper's 22 finger joints).
    coupled: the hand as it is built (:func:`shadow_couplings`): J1 follows J2 in FF, MF, RF
        and LF, 18 actuated finger joints (20 with the wrist); default: 22 independent joints,
        as the paper's simulation has them.
    """
    fingers = tuple(
        FingerSpec(
            name,
            f"rh_{name}tip",
            SHADOW_TIP_RADIUS[name],
            SHADOW_PAD_NORMAL[name],
            SHADOW_ROLES[name],
        )
        for name in SHADOW_FINGERS
    )
    locked = {} if free_wrist else dict.fromkeys(SHADOW_WRIST_JOINTS, 0.0)
    couplings = shadow_couplings() if coupled else ()
    return HandDescription("shadow", urdf_path("shadow_hand.urdf"), fingers, locked, couplings)


def example_robot_data_file(relative: str) -> Path:
    """A file of the installed ``example-robot-data`` package, by its path below ``robots/``."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:
        raise HandModelError(
            "the Allegro hand needs the package example-robot-data (pip install example-robot-data)"
        ) from exc
    suffix = "example-robot-data/robots/" + relative
    for entry in dist.files or ():
        if str(entry).replace(os.sep, "/").endswith(suffix):
            return Path(dist.locate_file(entry))
    raise HandModelError(f"example-robot-data {dist.version} has no file robots/{relative}")


#: Allegro fingertip collision sphere radius in example-robot-data's URDF [m].
ALLEGRO_TIP_RADIUS = 0.012
#: Pad normal in the tip frame: every Allegro finger, the thumb too, flexes its distal link
#: towards +x of that link (the distal joint's positive direction), so its pad faces +x.
ALLEGRO_PAD_NORMAL = (1.0, 0.0, 0.0)


def allegro_description() -> HandDescription:
    """The right Allegro hand of ``example-robot-data`` (16 joints, fingers th, ff, mf, rf)."""
    path = example_robot_data_file("allegro_hand_description/urdf/allegro_right_hand.urdf")
    # name: (tip frame, role); the Allegro's fingers take the Shadow's names of their roles
    tips = {
        "th": ("link_15.0_tip", "thumb"),
        "ff": ("link_3.0_tip", "index"),
        "mf": ("link_7.0_tip", "middle"),
        "rf": ("link_11.0_tip", "ring"),
    }
    fingers = tuple(
        FingerSpec(n, frame, ALLEGRO_TIP_RADIUS, ALLEGRO_PAD_NORMAL, role)
        for n, (frame, role) in tips.items()
    )
    # the fingers run along +z of palm_link and flex towards +x: the palm faces +x
    return HandDescription(
        "allegro", path, fingers, palm_normal=(1.0, 0.0, 0.0), finger_direction=(0.0, 0.0, 1.0)
    )


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------


def _as_se3(T: FloatArray | pin.SE3 | None) -> pin.SE3:
    if T is None:
        return pin.SE3.Identity()
    if isinstance(T, pin.SE3):
        return T
    T = _as_float_array(T, "T_world_base")
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise HandModelError(f"T_world_base must be a finite (4, 4) transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise HandModelError("T_world_base[:3, :3] is not a rotation matrix")
    return pin.SE3(R, T[:3, 3])


class HandModel:
    """A hand: Pinocchio model of the URDF (locked joints removed), fingers and their tips.

    description: the hand description (URDF path, fingers, locked joints).
    T_world_base: pose (4, 4) of the URDF root in the world frame (the hand mount); identity
        by default.
    """

    def __init__(self, description: HandDescription, T_world_base: FloatArray | None = None):
        self.description = description
        self.T_world_base = _as_se3(T_world_base)
        full = self._load_urdf(Path(description.urdf_path))
        self.full_model = full
        self.model = self._reduce(full, description.locked_joints)
        self._mount(self.model, self.T_world_base)
        self._collision_model: pin.GeometryModel | None = None
        m = self.model
        self.joint_names: tuple[str, ...] = tuple(m.names[j] for j in range(1, m.njoints))
        if m.nq != m.nv or any(m.joints[j].nq != 1 for j in range(1, m.njoints)):
            raise HandModelError(
                f"{description.urdf_path}: only revolute/prismatic joints are supported"
            )
        self.lower = np.array(m.lowerPositionLimit, dtype=float)
        self.upper = np.array(m.upperPositionLimit, dtype=float)
        self.fingers: tuple[FingerSpec, ...] = tuple(description.fingers)
        for spec in self.fingers:
            _check_finger_spec(spec)
        self.finger_names: tuple[str, ...] = tuple(f.name for f in description.fingers)
        if len(set(self.finger_names)) != len(self.finger_names):
            raise HandModelError(f"finger names repeat: {self.finger_names}")
        roles = [f.role for f in self.fingers if f.role]
        if len(set(roles)) != len(roles):
            raise HandModelError(f"finger roles repeat: {roles}")
        self.tip_frame_ids = np.array([self._frame_id(f.tip_frame) for f in self.fingers])
        self._tip_ids = [int(f) for f in self.tip_frame_ids]
        self.tip_radii = np.array([f.tip_radius for f in self.fingers], dtype=float)
        self._finger_joints = tuple(self._chain(fid) for fid in self.tip_frame_ids)
        # Padded index table for batched contact Jacobians: row i lists finger i's velocity
        # indices, padded with index nv, which points at a column of zeros appended to J.
        width = max(len(c) for c in self._finger_joints)
        self.finger_v_index = np.full((len(self.fingers), width), m.nv, dtype=np.intp)
        for i, chain in enumerate(self._finger_joints):
            self.finger_v_index[i, : len(chain)] = chain
        self._check_couplings(description.couplings)
        self._actuation(description.couplings)

    # -- construction helpers ---------------------------------------------------------------

    @staticmethod
    def _load_urdf(path: Path) -> pin.Model:
        if not path.is_file():
            raise HandModelError(f"URDF not found: {path}")
        try:
            return pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with the parser text
            raise HandModelError(f"cannot parse URDF {path}: {exc}") from exc

    @staticmethod
    def _reduce(full: pin.Model, locked: Mapping[str, float]) -> pin.Model:
        if not locked:
            return full
        names = list(full.names)
        unknown = [j for j in locked if j not in names]
        if unknown:
            raise HandModelError(
                f"locked joints {unknown} are not in the URDF; joints: {', '.join(names[1:])}"
            )
        q_ref = pin.neutral(full)
        ids = []
        for name, value in locked.items():
            jid = full.getJointId(name)
            q_ref[full.joints[jid].idx_q] = value
            ids.append(jid)
        return pin.buildReducedModel(full, sorted(ids), q_ref)

    @staticmethod
    def _mount(model: pin.Model, T_world_base: pin.SE3) -> None:
        """Pre-multiply the placements of everything attached to the universe by the mount."""
        for j in range(1, model.njoints):
            if model.parents[j] == 0:
                model.jointPlacements[j] = T_world_base * model.jointPlacements[j]
        for frame in model.frames:
            if frame.parentJoint == 0 and frame.name != "universe":
                frame.placement = T_world_base * frame.placement

    def _frame_id(self, name: str) -> int:
        if not isinstance(name, str) or not self.model.existFrame(name):
            valid = sorted({f.name for f in self.model.frames})
            raise HandModelError(f"unknown frame {name!r}; frames: {', '.join(valid)}")
        return self.model.getFrameId(name)

    def _chain(self, frame_id: int) -> tuple[int, ...]:
        """Velocity indices of the joints that move a frame, root first."""
        joint = self.model.frames[int(frame_id)].parentJoint
        chain = []
        while joint > 0:
            chain.append(self.model.joints[joint].idx_v)
            joint = self.model.parents[joint]
        return tuple(reversed(chain))

    def _check_couplings(self, couplings: Sequence[JointCoupling]) -> None:
        followers = [c.follower for c in couplings]
        for c in couplings:
            if not isinstance(c, JointCoupling):
                raise HandModelError(f"couplings must be JointCoupling, got {type(c).__name__}")
            for name in (c.leader, c.follower):
                if name not in self.joint_names:
                    raise HandModelError(
                        f"coupled joint {name!r} is not in the model; joints: "
                        f"{', '.join(self.joint_names)}"
                    )
            for name in ("ratio", "offset"):
                v = getattr(c, name)
                if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                    raise HandModelError(f"coupling {c.follower!r}: {name} must be a number")
                if not math.isfinite(v):
                    raise HandModelError(f"coupling {c.follower!r}: {name} must be finite, got {v}")
            if c.ratio == 0:
                raise HandModelError(f"coupling {c.follower!r}: ratio must be non-zero")
            if c.leader == c.follower or c.leader in followers:
                raise HandModelError(
                    f"coupling {c.follower!r}: its leader {c.leader!r} must be an actuated joint "
                    f"(not a follower); followers: {', '.join(followers)}"
                )
        if len(set(followers)) != len(followers):
            raise HandModelError(f"a joint follows two leaders: followers {followers}")

    def _actuation(self, couplings: Sequence[JointCoupling]) -> None:
        """The map ``q = C q_a + q0`` (C (nv, na), q0 (nv,)), the actuated limits and the
        per-finger tables of the actuated coordinates (see :attr:`finger_a_index`)."""
        nv = self.nv
        follows = {self.joint_index(c.follower): c for c in couplings}
        self.coupled = bool(couplings)
        actuated = [v for v in range(nv) if v not in follows]
        self.actuated_indices = np.array(actuated, dtype=np.intp)  # q index of each q_a entry
        self.actuated_names: tuple[str, ...] = tuple(self.joint_names[v] for v in actuated)
        na = len(actuated)
        column = {v: a for a, v in enumerate(actuated)}
        C, q0 = np.zeros((nv, na)), np.zeros(nv)
        for v in range(nv):
            if v in follows:
                c = follows[v]
                C[v, column[self.joint_index(c.leader)]] = c.ratio
                q0[v] = c.offset
            else:
                C[v, column[v]] = 1.0
        self.C, self.q0 = C, q0
        # Every row of C has one non-zero: a box on q_a is exactly the joint limits on q.
        lower_a, upper_a = np.full(na, -np.inf), np.full(na, np.inf)
        for v in range(nv):
            a = int(np.flatnonzero(C[v])[0])
            lo, hi = sorted(((self.lower[v] - q0[v]) / C[v, a], (self.upper[v] - q0[v]) / C[v, a]))
            lower_a[a], upper_a[a] = max(lower_a[a], lo), min(upper_a[a], hi)
        empty = [self.actuated_names[a] for a in range(na) if not lower_a[a] <= upper_a[a]]
        if empty:
            raise HandModelError(f"the couplings leave no range within the limits for {empty}")
        self.lower_a, self.upper_a = lower_a, upper_a
        self._column_norm2 = np.einsum("va,va->a", C, C)
        # Per finger: its actuated coordinates (the columns of C its joints use), padded with
        # na, and the block (w, wa) of C that maps them to its joints (zero where padded).
        chains_a = []
        for chain in self._finger_joints:
            cols = sorted({int(np.flatnonzero(C[v])[0]) for v in chain})
            chains_a.append(cols)
        wa = max(len(c) for c in chains_a)
        nf, w = self.finger_v_index.shape
        self.finger_a_index = np.full((nf, wa), na, dtype=np.intp)
        self.finger_C = np.zeros((nf, w, wa))
        C_ext = np.zeros((nv + 1, na + 1))
        C_ext[:nv, :na] = C
        for i, cols in enumerate(chains_a):
            self.finger_a_index[i, : len(cols)] = cols
            self.finger_C[i] = C_ext[np.ix_(self.finger_v_index[i], self.finger_a_index[i])]

    def collision_model(self) -> pin.GeometryModel:
        """The URDF's collision geometry on :attr:`model` (locked joints removed, mounted)."""
        if self._collision_model is None:
            path = str(self.description.urdf_path)
            try:
                geom = pin.buildGeomFromUrdf(self.full_model, path, pin.COLLISION)
            except Exception as exc:
                raise HandModelError(f"cannot read collision geometry of {path}: {exc}") from exc
            locked = self.description.locked_joints
            if locked:
                ids = sorted(self.full_model.getJointId(j) for j in locked)
                q_ref = pin.neutral(self.full_model)
                for name, value in locked.items():
                    q_ref[self.full_model.joints[self.full_model.getJointId(name)].idx_q] = value
                _, (geom,) = pin.buildReducedModel(self.full_model, [geom], ids, q_ref)
            for obj in geom.geometryObjects:
                if obj.parentJoint == 0:
                    obj.placement = self.T_world_base * obj.placement
            self._collision_model = geom
        return self._collision_model

    # -- queries ----------------------------------------------------------------------------

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def name(self) -> str:
        return self.description.name

    def finger_index(self, finger: str) -> int:
        """Index of ``finger`` in :attr:`finger_names`."""
        try:
            return self.finger_names.index(finger)
        except ValueError:
            raise HandModelError(
                f"unknown finger {finger!r}; fingers: {', '.join(self.finger_names)}"
            ) from None

    def finger_indices(self, fingers: Sequence[str]) -> np.ndarray:
        """Indices (k,) of several fingers in :attr:`finger_names`, for the batched queries."""
        return np.array([self.finger_index(f) for f in fingers], dtype=np.intp)

    def finger(self, finger: str) -> FingerSpec:
        return self.fingers[self.finger_index(finger)]

    def finger_joint_indices(self, finger: str) -> np.ndarray:
        """Indices into q (= v) of the joints of ``finger``, root first, shape (n_i,)."""
        return np.array(self._finger_joints[self.finger_index(finger)], dtype=np.intp)

    def finger_joint_names(self, finger: str) -> tuple[str, ...]:
        return tuple(self.joint_names[i] for i in self.finger_joint_indices(finger))

    def joint_index(self, joint: str) -> int:
        """Index into q of the joint called ``joint``."""
        if joint not in self.joint_names:
            raise HandModelError(f"unknown joint {joint!r}; joints: {', '.join(self.joint_names)}")
        return self.model.joints[self.model.getJointId(joint)].idx_q

    def neutral(self) -> np.ndarray:
        """The middle of the joint ranges, shape (nq,) [rad]."""
        return 0.5 * (self.lower + self.upper)

    def check_q(self, q: FloatArray, name: str = "q") -> np.ndarray:
        """``q`` as a float64 array of shape (nq,), or a :class:`HandModelError` saying why not."""
        q = _as_float_array(q, name)
        if q.shape != (self.nq,):
            raise HandModelError(
                f"{name} must have shape ({self.nq},) for the {self.name} hand, got {q.shape}"
            )
        # q @ q is finite iff every entry is finite (and below 1e154 [rad], far beyond any
        # joint); it is the cheapest full check, and this runs every control cycle.
        if not math.isfinite(q @ q):
            bad = [self.joint_names[i] for i in np.flatnonzero(~(np.abs(q) < 1e150))]
            raise HandModelError(f"{name} is not finite at joints {bad}")
        return q

    def within_limits(self, q: FloatArray, tol: float = 1e-9) -> bool:
        q = self.check_q(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # -- coupled mode: q = C q_a + q0 ---------------------------------------------------------

    @property
    def na(self) -> int:
        """Number of actuated coordinates (nv without couplings)."""
        return self.C.shape[1]

    def full_q(self, q_a: FloatArray) -> np.ndarray:
        """``q = C q_a + q0`` (nq,) [rad] of actuated coordinates ``q_a`` (na,) [rad]."""
        q_a = _as_float_array(q_a, "q_a")
        if q_a.shape != (self.na,) or not np.all(np.isfinite(q_a)):
            raise HandModelError(
                f"q_a must be finite with shape ({self.na},) for the {self.name} hand "
                f"(actuated: {', '.join(self.actuated_names)}), got shape {q_a.shape}"
            )
        return self.C @ q_a + self.q0

    def actuated_q(self, q: FloatArray) -> np.ndarray:
        """The actuated coordinates (na,) [rad] nearest ``q`` (nq,) (least squares through C:
        its columns are orthogonal, so each is a weighted mean of the joints it drives)."""
        q = self.check_q(q)
        return ((q - self.q0) @ self.C) / self._column_norm2

    def coupling_residual(self, q: FloatArray) -> float:
        """Largest |q - C q_a - q0| [rad] of ``q`` (nq,) with its nearest q_a: 0 for a q the
        coupled hand can take."""
        q = self.check_q(q)
        if not self.coupled:
            return 0.0
        return float(np.max(np.abs(q - self.full_q(self.actuated_q(q)))))

    def coupled_clamp(self, q: FloatArray) -> np.ndarray:
        """The q (nq,) the hand can take nearest ``q``: projected onto the coupling, with q_a
        clamped so that every joint is within its limits (:meth:`clamp` without couplings)."""
        if not self.coupled:
            return self.clamp(q)
        q_a = np.clip(self.actuated_q(q), self.lower_a, self.upper_a)
        return self.full_q(q_a)

    def actuated_jacobian(self, J: FloatArray) -> np.ndarray:
        """``J_a = J C`` (..., na) of Jacobians ``J`` (..., nv) over the full q."""
        J = np.asarray(J, dtype=float)
        if J.shape[-1] != self.nv:
            raise HandModelError(f"J must have {self.nv} columns (nv), got shape {J.shape}")
        return J @ self.C

    def actuated_blocks(self, J: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Batched contact Jacobians (k, 3, w) (layout of
        :meth:`HandConfiguration.contact_jacobians`) through C: (k, 3, wa), block k's columns
        are ``finger_a_index[rows[k]]`` (zero where padded). Not validated (hot path).

        Laid out as the contact Jacobians are (the transpose of a C-contiguous (k, wa, 3))."""
        blocks = self.finger_C if rows is None else self.finger_C.take(rows, axis=0)
        return (blocks.transpose(0, 2, 1) @ J.transpose(0, 2, 1)).transpose(0, 2, 1)

    def finger_actuated_indices(self, finger: str) -> np.ndarray:
        """Indices into q_a of the actuated coordinates that move ``finger`` (n_a_i,)."""
        row = self.finger_a_index[self.finger_index(finger)]
        return row[row < self.na]

    def clamp(self, q: FloatArray) -> np.ndarray:
        """``q`` clamped into the joint limits, shape (nq,)."""
        return np.clip(self.check_q(q), self.lower, self.upper)

    def random_q(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """A uniformly random q within the limits shrunk by ``margin`` [rad] on each side."""
        return rng.uniform(self.lower + margin, self.upper - margin)

    def configuration(self, q: FloatArray | None = None) -> HandConfiguration:
        return HandConfiguration(self, q)

    def __repr__(self) -> str:
        return (
            f"HandModel({self.name!r}, nq={self.nq}, fingers={self.finger_names}, "
            f"urdf={str(self.description.urdf_path)!r})"
        )


def shadow_hand(
    free_wrist: bool = False, coupled: bool = False, T_world_base: FloatArray | None = None
) -> HandModel:
    """The Shadow Hand model (see :func:`shadow_description`)."""
    return HandModel(shadow_description(free_wrist, coupled), T_world_base)


def allegro_hand(T_world_base: FloatArray | None = None) -> HandModel:
    """The Allegro hand model of example-robot-data."""
    return HandModel(allegro_description(), T_world_base)


HANDS = {"shadow": shadow_hand, "allegro": allegro_hand}


def load_hand(name: str, **kwargs) -> HandModel:
    """A shipped hand by name (``"shadow"`` or ``"allegro"``)."""
    if name not in HANDS:
        raise HandModelError(f"unknown hand {name!r}; hands: {', '.join(HANDS)}")
    return HANDS[name](**kwargs)


# --------------------------------------------------------------------------------------------
# The configuration
# --------------------------------------------------------------------------------------------


class HandConfiguration:
    """Model + data + q; kinematics and joint Jacobians computed once per :meth:`update`.

    hand: the hand model.
    q: joint positions (nq,) [rad]; the middle of the ranges if None.
    """

    def __init__(self, hand: HandModel, q: FloatArray | None = None):
        self.hand = hand
        self.model = hand.model
        self.data = hand.model.createData()
        nv = hand.nv
        # _JT_ext is data.J transposed (nv x 6, WORLD frame: rows [v_origin, omega] per joint)
        # plus one zero row, which the padded index table of HandModel points at.
        self._JT_ext = np.zeros((nv + 1, 6))
        self._frames_fresh = False
        self.update(hand.neutral() if q is None else q)

    def update(self, q: FloatArray) -> None:
        """Set q (nq,) [rad] and run forward kinematics and the joint Jacobians once."""
        q = self.hand.check_q(q)
        self.q = q.copy()
        pin.computeJointJacobians(self.model, self.data, self.q)
        self._JT_ext[:-1] = self.data.J.T
        self._frames_fresh = False

    # -- poses ------------------------------------------------------------------------------

    def _frames(self) -> None:
        if not self._frames_fresh:
            pin.updateFramePlacements(self.model, self.data)
            self._frames_fresh = True

    def frame_pose(self, frame: str) -> np.ndarray:
        """``T_world_frame`` (4, 4) of any frame of the model."""
        fid = self.hand._frame_id(frame)
        self._frames()
        return self.data.oMf[fid].homogeneous

    def tip_pose(self, finger: str) -> np.ndarray:
        """``T_world_tip`` (4, 4): the pad sphere's centre and the distal link's orientation."""
        return self.frame_pose(self.hand.finger(finger).tip_frame)

    def tip_position(self, finger: str) -> np.ndarray:
        """``p_world_tip`` (3,) [m]: centre of the fingertip's pad sphere."""
        i = self.hand.finger_index(finger)
        self._frames()
        return self.data.oMf[int(self.hand.tip_frame_ids[i])].translation.copy()

    def tip_transforms(self) -> np.ndarray:
        """``T_world_tip`` (nf, 4, 4) of all fingers (order of ``hand.finger_names``)."""
        model, data = self.model, self.data
        update = pin.updateFramePlacement
        return np.array([update(model, data, f).homogeneous for f in self.hand._tip_ids])

    def tip_positions(self) -> np.ndarray:
        """``p_world_tip`` (nf, 3) [m] of all fingers, in the order of ``hand.finger_names``."""
        self._frames()
        oMf = self.data.oMf
        return np.array([oMf[int(f)].translation for f in self.hand.tip_frame_ids])

    # -- Jacobians --------------------------------------------------------------------------

    def point_jacobian(self, finger: str, p_world: FloatArray | None = None) -> np.ndarray:
        """``J_world_point`` (3, nv): velocity [m/s] of ``finger``'s material point at ``p_world``.

        p_world: a point (3,) [m] rigidly attached to the finger's distal link (e.g. the contact);
            the pad sphere's centre if None.
        """
        p = self.tip_position(finger) if p_world is None else _check_point(p_world, "p_world")
        cols = self.hand.finger_joint_indices(finger)
        X = self._JT_ext[cols]  # (n_i, 6)
        J = np.zeros((3, self.hand.nv))
        # v_point = v_origin + omega x p (WORLD convention: the twist is expressed at the world
        # origin); as rows: v_origin^T + omega^T skew(p).
        J[:, cols] = (X[:, :3] + X[:, 3:] @ _skew(p)).T
        return J

    def finger_jacobian(self, finger: str, p_world: FloatArray | None = None) -> np.ndarray:
        """``J_i`` (3, n_i): :meth:`point_jacobian` restricted to the finger's own joints."""
        return self.point_jacobian(finger, p_world)[:, self.hand.finger_joint_indices(finger)]

    def contact_jacobians(
        self, p_world_contact: FloatArray | None = None, rows: np.ndarray | None = None
    ) -> np.ndarray:
        """Translational Jacobians of fingers at their contact points, batched.

        p_world_contact: (nc, 3) [m] one point per finger of ``rows`` (all fingers, in the order
            of ``hand.finger_names``, if ``rows`` is None); the pad sphere centres if None.
            Not validated (hot path): pass finite (nc, 3).
        rows: finger indices (nc,) from :meth:`HandModel.finger_indices`, or None for all.
        Returns (nc, 3, w): block k's columns are ``hand.finger_v_index[rows[k]]`` (zero where
        padded).
        """
        table = self.hand.finger_v_index
        rows = np.arange(len(table)) if rows is None else np.asarray(rows, dtype=np.int64)
        if p_world_contact is None:
            p_world_contact = self.tip_positions()[rows]
        J = np.empty((len(rows), 3, table.shape[1]))
        kernels.contact_jacobians(self._JT_ext, table, rows, p_world_contact, J)
        return J

    # -- manipulability (paper eq. 3) -------------------------------------------------------

    def manipulabilities(
        self, p_world_contact: FloatArray | None = None, rows: np.ndarray | None = None
    ) -> np.ndarray:
        """``sqrt(det(J_i J_i^T))`` (nc,) of fingers at their contact points (or tip centres)."""
        return self.contact_kinematics(p_world_contact, rows)[1]

    def contact_kinematics(
        self, p_world_contact: FloatArray | None = None, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Contact Jacobians (nc, 3, w) and manipulabilities (nc,) in one pass (the hot path);
        the manipulabilities are over the actuated coordinates (``J_a = J C``) in coupled mode.

        See :meth:`contact_jacobians` for the arguments and the layout.
        """
        J = self.contact_jacobians(p_world_contact, rows)
        JT = J.transpose(0, 2, 1)
        if self.hand.coupled:  # over the actuated coordinates: J_a = J C
            Ja = self.hand.actuated_blocks(J, rows)
            return J, _sqrt_det(Ja @ Ja.transpose(0, 2, 1))
        return J, _sqrt_det(J @ JT)

    def actuated_finger_jacobian(
        self, finger: str, p_world: FloatArray | None = None
    ) -> np.ndarray:
        """``J_a,i = J_i C_i`` (3, n_a_i): :meth:`point_jacobian` through C, restricted to the
        actuated coordinates that move the finger (:meth:`finger_jacobian` without couplings)."""
        if not self.hand.coupled:
            return self.finger_jacobian(finger, p_world)
        J = self.hand.actuated_jacobian(self.point_jacobian(finger, p_world))
        return J[:, self.hand.finger_actuated_indices(finger)]

    def manipulability(self, finger: str, p_world: FloatArray | None = None) -> float:
        """``sqrt(det(J_i J_i^T))`` of one finger at ``p_world`` (its pad centre if None), over
        the actuated coordinates in coupled mode."""
        return float(manipulability_of(self.actuated_finger_jacobian(finger, p_world)[None])[0])


def manipulability_of(J: np.ndarray) -> np.ndarray:
    """Yoshikawa's measure ``sqrt(det(J J^T))`` of a stack of Jacobians (k, 3, n) -> (k,)."""
    return _sqrt_det(J @ J.transpose(0, 2, 1))


try:  # numpy's gufuncs without the wrappers' per-call checks (a third of their cost here)
    from numpy.linalg import _umath_linalg as _ul

    def batched_det(M: np.ndarray) -> np.ndarray:
        """det of a stack of square matrices (k, n, n) -> (k,)."""
        return _ul.det(M, signature="d->d")

except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    batched_det = np.linalg.det


def _sqrt_det(M: np.ndarray) -> np.ndarray:
    # det(J J^T) >= 0; abs() only folds round-off negatives of a singular J into ~0.
    return np.sqrt(np.abs(batched_det(M)))


#: p @ _SKEW_BASIS, reshaped to (3, 3), is the cross-product matrix skew(p).
_SKEW_BASIS = np.zeros((3, 9))
_SKEW_BASIS[2, 1], _SKEW_BASIS[1, 2] = -1.0, 1.0
_SKEW_BASIS[2, 3], _SKEW_BASIS[0, 5] = 1.0, -1.0
_SKEW_BASIS[1, 6], _SKEW_BASIS[0, 7] = -1.0, 1.0


def _skew(p: np.ndarray) -> np.ndarray:
    """The cross-product matrix (3, 3) of p (3,): skew(p) @ x == cross(p, x)."""
    return (p @ _SKEW_BASIS).reshape(3, 3)


def _check_finger_spec(spec: FingerSpec) -> None:
    """A :class:`HandModelError` unless ``spec`` has a name, a tip frame name, a finite pad
    radius > 0 [m] and a unit pad normal (3,)."""
    if not isinstance(spec, FingerSpec):
        raise HandModelError(f"fingers must be FingerSpec, got {type(spec).__name__}")
    if not isinstance(spec.name, str) or not spec.name:
        raise HandModelError(f"finger name must be a non-empty string, got {spec.name!r}")
    if not isinstance(spec.tip_frame, str):
        raise HandModelError(f"finger {spec.name!r}: tip_frame must be a frame name (str)")
    r = spec.tip_radius
    if isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)):
        raise HandModelError(f"finger {spec.name!r}: tip_radius must be a number [m], got {r!r}")
    if not (math.isfinite(r) and r > 0):
        raise HandModelError(
            f"finger {spec.name!r}: tip_radius must be finite and > 0 [m], got {r}"
        )
    if spec.role not in ("", *ROLES):
        raise HandModelError(
            f"finger {spec.name!r}: unknown role {spec.role!r}; roles: {', '.join(ROLES)} or ''"
        )
    n = _as_float_array(spec.pad_normal, f"finger {spec.name!r} pad_normal")
    if n.shape != (3,) or not np.all(np.isfinite(n)) or abs(math.sqrt(n @ n) - 1.0) > 1e-6:
        raise HandModelError(
            f"finger {spec.name!r}: pad_normal must be a finite unit vector (3,), got {n!r}"
        )


def _as_float_array(value, name: str) -> np.ndarray:
    """``value`` as a float64 array, or a :class:`HandModelError` naming ``name``."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        text = repr(value)
        text = text if len(text) <= 60 else text[:57] + "..."
        raise HandModelError(f"{name} must be an array of numbers, got {text}") from exc


def _check_point(p: FloatArray, name: str) -> np.ndarray:
    p = _as_float_array(p, name)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise HandModelError(f"{name} must be a finite point of shape (3,), got {p!r}")
    return p
