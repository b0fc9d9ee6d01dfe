"""A geometric, quasi-static plant: fingertip spheres against an analytic object, no dynamics.

For fast tests of control laws, and to show the backends swap with one argument
(:func:`handctl.sim.make_plant`). What it models:

- Joints reach their targets at once (``lag=0``) or with a first-order lag of time constant
  ``lag`` [s]. Kinematics are the HandModel's (Pinocchio), so they equal MuJoCo's.
- Each finger is its pad sphere (centre and radius from the HandModel). A finger touches where
  its sphere penetrates the object's analytic surface (:func:`handctl.sim.objects.surface_query`):
  contact point = the surface point closest to the pad centre, normal = the outward surface
  normal there, normal force = ``stiffness`` x penetration depth.
- The object is frozen at its pose by default. Released, it translates (no rotation, no
  friction) quasi-statically: each control period it moves to the minimum of the contact-spring
  energy plus the gravity potential plus a proximal term ``m / (2 dt^2) |x - x_prev|^2``, which
  stands in for inertia: held, it settles where the contact forces balance its weight; unheld, it
  falls at about ``g dt`` per period (overdamped, ~5 cm/s at 5 ms). With no friction model a
  sideways-held object is carried by the normal forces' vertical components only.
- No contacts other than the pads (``GroundTruth.other_contacts`` is 0).
Noise and faults are the same :class:`handctl.sim.sensing.Sensors` as the MuJoCo plant's.
"""

from __future__ import annotations

import math

import numpy as np

from handctl.errors import PlantError
from handctl.model.hand import HandModel
from handctl.plant import Command, GroundTruth, Observation, check_command

from .grasps import default_object_pose
from .mujoco_plant import check_pose
from .objects import ObjectSpec, check_length, surface_query
from .scene import SimHandSpec
from .sensing import ContactReading, SensingFaults, SensorNoise, Sensors, check_seed


class GeometricPlant:
    """Pad spheres against an analytic object, behind the :class:`handctl.plant.Plant` protocol.

    hand: the mounted HandModel. obj: the object (the 5 cm sphere by default).
    noise, faults: as for :class:`handctl.sim.mujoco_plant.MujocoPlant`.
    control_dt: control period [s].
    stiffness: contact stiffness [N/m] (normal force per penetration depth). 2000 N/m: the
        fingertip stiffness of the MuJoCo plant's servoed Shadow fingers (~2 N per mm of
        commanded squeeze, sim/README.md), so force gains tuned on one plant suit the other.
    lag: joint time constant [s] (0: targets reached at once).
    T_world_object: default object pose for :meth:`reset` (as for MujocoPlant).
    start_frozen: :meth:`reset` freezes the object.
    gravity: (3,) [m/s^2], acts on the released object.
    iterations: Gauss-Newton iterations of the quasi-static update per period.
    drop_fall, drop_gap: the dropped criterion [m] (as for MujocoPlant).
    hand_spec: only for the default object pose of a hand that is not shipped.
    """

    def __init__(
        self,
        hand: HandModel,
        obj: ObjectSpec | None = None,
        noise: SensorNoise | None = None,
        faults: SensingFaults | None = None,
        control_dt: float = 0.005,
        stiffness: float = 2000.0,
        lag: float = 0.0,
        T_world_object: np.ndarray | None = None,
        start_frozen: bool = True,
        gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
        iterations: int = 5,
        drop_fall: float = 0.03,
        drop_gap: float = 0.02,
        hand_spec: SimHandSpec | None = None,
    ):
        if not isinstance(hand, HandModel):
            raise PlantError(f"hand must be a HandModel, got {type(hand).__name__}")
        self.hand = hand
        self.object = ObjectSpec() if obj is None else obj
        if not isinstance(self.object, ObjectSpec):
            raise PlantError(f"obj must be an ObjectSpec, got {type(self.object).__name__}")
        for name, value, lo in (("control_dt", control_dt, 0.0), ("stiffness", stiffness, 0.0)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > lo):
                raise PlantError(f"{name} must be a positive number, got {value!r}")
        if not (isinstance(lag, (int, float)) and math.isfinite(lag) and lag >= 0):
            raise PlantError(f"lag must be >= 0 [s], got {lag!r}")
        self.control_dt = float(control_dt)
        self.stiffness = float(stiffness)
        self.lag = float(lag)
        try:
            self.gravity = np.asarray(gravity, dtype=float)
        except (TypeError, ValueError):
            self.gravity = np.full(0, np.nan)
        if self.gravity.shape != (3,) or not np.all(np.isfinite(self.gravity)):
            raise PlantError(f"gravity must be 3 finite numbers [m/s^2], got {gravity!r}")
        if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)):
            raise PlantError(f"iterations must be an integer >= 1, got {iterations!r}")
        if iterations < 1:
            raise PlantError(f"iterations must be an integer >= 1, got {iterations!r}")
        self.iterations = int(iterations)
        self.start_frozen = bool(start_frozen)
        self.drop_fall = check_length("drop_fall", drop_fall)
        self.drop_gap = check_length("drop_gap", drop_gap)
        self.joint_names: tuple[str, ...] = hand.joint_names
        self.fingers: tuple[str, ...] = hand.finger_names
        self.sensors = Sensors(self.fingers, noise, faults)
        self._conf = hand.configuration()
        self._radii = hand.tip_radii.copy()
        if T_world_object is None:
            T_world_object = default_object_pose(hand, hand_spec)
        self.T_world_object0 = check_pose(T_world_object)
        self.stats: dict = {}
        self.reset(hand.neutral())

    # -- Plant protocol ---------------------------------------------------------------------

    def reset(self, q: np.ndarray, T_world_object: np.ndarray | None = None, seed: int = 0) -> None:
        check_seed(seed)  # before anything changes: a bad reset leaves the plant as it was
        q, clamped = check_command(Command(q), self.hand.nq, self.hand.lower, self.hand.upper)
        T = self.T_world_object0 if T_world_object is None else check_pose(T_world_object)
        self.t = 0.0
        self.q = q.copy()
        self.dq = np.zeros_like(q)
        self.q_target = q.copy()
        self.T = T.copy()
        self.v = np.zeros(6)
        self._conf.update(self.q)
        self._z_ref = float(T[2, 3])
        self.frozen = self.start_frozen
        self.sensors.reset(seed)
        self.stats = {"steps": 0, "clamped_targets": clamped, "clamped_commands": int(clamped > 0)}

    def observe(self) -> Observation:
        reading, _ = self._contacts(self.T[:3, 3])
        return self.sensors.observe(self.t, self.q, self.dq, reading, self.T)

    def apply(self, command: Command) -> None:
        q, clamped = check_command(command, self.hand.nq, self.hand.lower, self.hand.upper)
        if clamped:
            self.stats["clamped_targets"] += clamped
            self.stats["clamped_commands"] += 1
        self.q_target = q

    def step(self, command: Command | None = None) -> None:
        if command is not None:
            self.apply(command)
        dt = self.control_dt
        q_old = self.q
        if self.lag == 0.0:
            self.q = self.q_target.copy()
        else:
            self.q = q_old + (1.0 - math.exp(-dt / self.lag)) * (self.q_target - q_old)
        self.dq = (self.q - q_old) / dt
        self._conf.update(self.q)
        x_old = self.T[:3, 3].copy()
        if not self.frozen:
            self.T[:3, 3] = self._quasi_static(x_old)
        self.v = np.r_[(self.T[:3, 3] - x_old) / dt, np.zeros(3)]
        self.t += dt
        self.stats["steps"] += 1

    def freeze_object(self) -> None:
        self.frozen = True
        self.v = np.zeros(6)

    def release_object(self) -> None:
        self.frozen = False
        self._z_ref = float(self.T[2, 3])

    def truth(self) -> GroundTruth:
        reading, f_obj = self._contacts(self.T[:3, 3])
        return GroundTruth(
            t=self.t,
            T_world_object=self.T.copy(),
            v_world_object=self.v.copy(),
            in_contact=reading.in_contact,
            p_world_contact=reading.p_world_contact,
            f_world_contact=f_obj,
            other_contacts=0,
            dropped=self._dropped(),
            extra={
                "n_world_contact": reading.n_world_contact,
                "f_normal": reading.f_normal,
                "frozen": self.frozen,
            },
        )

    # -- helpers ------------------------------------------------------------------------------

    def tip_positions(self) -> np.ndarray:
        """Pad sphere centres (nf, 3) [m] at the current q."""
        return self._conf.tip_positions()

    def _query(self, x: np.ndarray):
        """Penetration (nf,) [m], world contact points (nf, 3) and normals (nf, 3) with the
        object centre at ``x`` (3,)."""
        R = self.T[:3, :3]
        tips = self._conf.tip_positions()
        dist, p_obj, n_obj = surface_query(self.object, (tips - x) @ R)
        return self._radii - dist, p_obj @ R.T + x, n_obj @ R.T

    def _contacts(self, x: np.ndarray):
        pen, p, n = self._query(x)
        touching = pen > 0.0
        reading = ContactReading.empty(len(self.fingers))
        reading.in_contact = touching
        reading.p_world_contact[touching] = p[touching]
        reading.n_world_contact[touching] = n[touching]
        reading.f_normal[touching] = self.stiffness * pen[touching]
        f_obj = np.zeros((len(self.fingers), 3))
        # the finger pushes the object along -n (n points from the object to the finger)
        f_obj[touching] = -(self.stiffness * pen[touching])[:, None] * n[touching]
        return reading, f_obj

    def _quasi_static(self, x_prev: np.ndarray) -> np.ndarray:
        """argmin_x sum_i k/2 pen_i(x)^2 - m g.x + m/(2 dt^2) |x - x_prev|^2 (Gauss-Newton)."""
        k, m, dt = self.stiffness, self.object.mass, self.control_dt
        inertia = m / (dt * dt)
        x = x_prev.copy()
        for _ in range(self.iterations):
            pen, _, n = self._query(x)
            c = pen > 0.0
            # d pen_i / dx = n_i (the object moving towards the finger presses it in)
            grad = k * (pen[c, None] * n[c]).sum(axis=0) - m * self.gravity + inertia * (x - x_prev)
            H = k * n[c].T @ n[c] + inertia * np.eye(3)
            dx = -np.linalg.solve(H, grad)
            x = x + dx
            if np.linalg.norm(dx) < 1e-9:
                break
        return x

    def _dropped(self) -> bool:
        if self.frozen:
            return False
        if self._z_ref - self.T[2, 3] > self.drop_fall:
            return True
        gap = np.linalg.norm(self.tip_positions() - self.T[:3, 3], axis=1) - self._radii
        return bool(np.min(gap) - self.object.bounding_radius > self.drop_gap)
