"""Sensing shared by every plant: the noise model, sensing faults, and the reading they corrupt.

A plant computes the *true* per-finger contact reading (:class:`ContactReading`) and the true
object pose; :class:`Sensors` turns them into what the controller sees (an
:class:`handctl.plant.Observation`), adding seeded white noise (:class:`SensorNoise`, the paper's
figures by default) and, if asked, sensing faults (:class:`SensingFaults`, all off by default).
Both plants use this one class, so a noise or fault setting means the same on every backend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handctl.errors import PlantError
from handctl.plant import Observation

from .kernels import rotate, sense


def _is_real(value) -> bool:
    """A real number (not a bool, not a string); may be NaN or infinite."""
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))


def _check_offset(name: str, value) -> None:
    """A :class:`PlantError` unless ``value`` is 3 finite numbers [m]."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.full(0, np.nan)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise PlantError(f"{name} must be 3 finite numbers [m], got {value!r}")


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian white noise on the sensor readings, independent per sample and per axis.

    Defaults are the paper's (sec. V): 3 mm on contact positions, 0.1 N on contact forces.

    contact_position: sigma [m] per world axis on each contact position (tactile resolution).
    normal_force: sigma [N] on each normal force magnitude (not clipped at 0, so the noise stays
        unbiased; a reading can be slightly negative at a light touch).
    contact_normal: sigma [rad] of a random tilt of each contact normal (0: the paper models no
        normal noise; tactile normals come from the known pad shape and the contact position).
    object_position: sigma [m] per world axis on the tracked object position. 0.5 mm: a good
        marker-based or model-based visual tracker at arm's length.
    object_rotation: sigma [rad] per axis of a random rotation applied to the tracked object
        orientation (0.005 rad ~ 0.3 deg, same tracker).
    joint_position: sigma [rad] on the joint encoders (0: the paper models none).
    scale: factor on every sigma above (for x0..x3 sweeps); 0 turns noise off.
    enabled: False turns all noise off whatever the sigmas (``SensorNoise.off()``).
    """

    contact_position: float = 0.003
    normal_force: float = 0.1
    contact_normal: float = 0.0
    object_position: float = 0.0005
    object_rotation: float = 0.005
    joint_position: float = 0.0
    scale: float = 1.0
    enabled: bool = True

    def __post_init__(self):
        for name in (
            "contact_position",
            "normal_force",
            "contact_normal",
            "object_position",
            "object_rotation",
            "joint_position",
            "scale",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise PlantError(f"SensorNoise.{name} must be a finite number >= 0, got {value!r}")
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise PlantError(f"SensorNoise.enabled must be True or False, got {self.enabled!r}")

    @classmethod
    def off(cls) -> SensorNoise:
        """No noise at all (ground-truth sensing)."""
        return cls(enabled=False)

    @property
    def active(self) -> bool:
        return self.enabled and self.scale > 0

    def sigma(self, name: str) -> float:
        """The effective sigma of a field (0 when noise is off)."""
        return getattr(self, name) * self.scale if self.active else 0.0


@dataclass(frozen=True)
class Dropout:
    """A finger's tactile sensor reports no contact during ``[t_start, t_end)`` [s]."""

    finger: str
    t_start: float
    t_end: float


@dataclass(frozen=True)
class SensingFaults:
    """Sensing faults for robustness studies; all off by default. They are not noise: ``scale``
    and ``enabled`` of :class:`SensorNoise` do not touch them.

    dropouts: time windows in which a finger reports no contact (:class:`Dropout`).
    dropout_rate: probability [-] per observation and finger in contact of a one-sample dropout.
    spike_rate: probability [-] per observation and finger in contact of a force spike.
    spike_magnitude: size [N] of a force spike (added to the normal force reading).
    position_bias: systematic offset [m] (3,) added to every contact position, world frame
        (an uncalibrated tactile sensor or hand kinematics).
    position_bias_by_finger: extra per-finger offsets ``((finger, (dx, dy, dz)), ...)`` [m].
    """

    dropouts: tuple[Dropout, ...] = ()
    dropout_rate: float = 0.0
    spike_rate: float = 0.0
    spike_magnitude: float = 2.0
    position_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_bias_by_finger: tuple[tuple[str, tuple[float, float, float]], ...] = ()

    def __post_init__(self):
        for name in ("dropout_rate", "spike_rate"):
            value = getattr(self, name)
            if not (_is_real(value) and 0.0 <= value <= 1.0):
                raise PlantError(f"SensingFaults.{name} must be in [0, 1], got {value!r}")
        if not (_is_real(self.spike_magnitude) and math.isfinite(self.spike_magnitude)):
            raise PlantError(
                f"SensingFaults.spike_magnitude must be finite [N], got {self.spike_magnitude!r}"
            )
        _check_offset("SensingFaults.position_bias", self.position_bias)
        if not isinstance(self.position_bias_by_finger, (tuple, list)):
            raise PlantError(
                "SensingFaults.position_bias_by_finger must be ((finger, (dx, dy, dz)), ...), "
                f"got {self.position_bias_by_finger!r}"
            )
        for entry in self.position_bias_by_finger:
            if not (isinstance(entry, (tuple, list)) and len(entry) == 2):
                raise PlantError(
                    "SensingFaults.position_bias_by_finger entries must be (finger, (dx, dy, dz)), "
                    f"got {entry!r}"
                )
            finger, offset = entry
            if not isinstance(finger, str):
                raise PlantError(f"position_bias_by_finger: finger must be a name, got {finger!r}")
            _check_offset(f"position_bias_by_finger[{finger!r}]", offset)
        if not isinstance(self.dropouts, (tuple, list)):
            raise PlantError(
                f"SensingFaults.dropouts must be a tuple of Dropout, got {self.dropouts!r}"
            )
        for d in self.dropouts:
            if not isinstance(d, Dropout):
                raise PlantError(f"SensingFaults.dropouts must hold Dropout, got {d!r}")
            if not isinstance(d.finger, str):
                raise PlantError(f"dropout finger must be a name, got {d.finger!r}")
            if not (_is_real(d.t_start) and math.isfinite(d.t_start)):
                raise PlantError(f"dropout t_start must be a finite time [s], got {d.t_start!r}")
            if not (_is_real(d.t_end) and d.t_end >= d.t_start):  # t_end = inf: never ends
                raise PlantError(f"dropout window must have t_end >= t_start, got {d}")

    @property
    def any(self) -> bool:
        return bool(
            self.dropouts
            or self.dropout_rate > 0
            or self.spike_rate > 0
            or any(self.position_bias)
            or self.position_bias_by_finger
        )


@dataclass
class ContactReading:
    """The true tactile reading of every finger (what a perfect sensor would report).

    in_contact: (nf,) bool.
    p_world_contact: (nf, 3) [m] (NaN where not in contact).
    n_world_contact: (nf, 3) unit, object to finger (NaN where not in contact).
    f_normal: (nf,) [N] (0 where not in contact).
    """

    in_contact: np.ndarray
    p_world_contact: np.ndarray
    n_world_contact: np.ndarray
    f_normal: np.ndarray

    @classmethod
    def empty(cls, nf: int) -> ContactReading:
        nan = np.empty((nf, 3))
        nan.fill(np.nan)
        return cls(np.zeros(nf, dtype=bool), nan, nan.copy(), np.zeros(nf))


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """The rotation matrix (3, 3) of the rotation vector ``w`` (3,) [rad] (Rodrigues,
    :func:`handctl.sim.kernels.rotate`)."""
    R = np.eye(3)
    rotate(R, float(w[0]), float(w[1]), float(w[2]))
    return R


def check_seed(seed) -> int:
    """``seed`` as a non-negative int (a seed of ``numpy.random.default_rng``), or a PlantError."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PlantError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


class Sensors:
    """Corrupts true readings into observations: seeded noise and faults.

    fingers: finger names, the order of the per-finger arrays.
    noise: the noise model. faults: the sensing faults.
    """

    def __init__(
        self,
        fingers: tuple[str, ...],
        noise: SensorNoise | None = None,
        faults: SensingFaults | None = None,
    ):
        self.fingers = tuple(fingers)
        self.noise = SensorNoise() if noise is None else noise
        self.faults = SensingFaults() if faults is None else faults
        if not isinstance(self.noise, SensorNoise):
            raise PlantError(f"noise must be a SensorNoise, got {type(self.noise).__name__}")
        if not isinstance(self.faults, SensingFaults):
            raise PlantError(f"faults must be a SensingFaults, got {type(self.faults).__name__}")
        nf = len(self.fingers)
        self._bias = np.tile(np.asarray(self.faults.position_bias, dtype=float), (nf, 1))
        for finger, offset in self.faults.position_bias_by_finger:
            if finger not in self.fingers:
                raise PlantError(
                    f"position_bias_by_finger names unknown finger {finger!r}; "
                    f"fingers: {', '.join(self.fingers)}"
                )
            self._bias[self.fingers.index(finger)] += np.asarray(offset, dtype=float)
        self._dropouts = []
        for d in self.faults.dropouts:
            if d.finger not in self.fingers:
                raise PlantError(
                    f"dropout names unknown finger {d.finger!r}; fingers: {', '.join(self.fingers)}"
                )
            self._dropouts.append((self.fingers.index(d.finger), d.t_start, d.t_end))
        self._sigma = {
            name: self.noise.sigma(name)
            for name in (
                "contact_position",
                "normal_force",
                "contact_normal",
                "object_position",
                "object_rotation",
                "joint_position",
            )
        }
        # no faults and no normal noise: the per-finger fast path of observe()
        self._plain = not self.faults.any and not (
            self.noise.active and self.noise.contact_normal > 0
        )
        self._z = np.zeros(7 * nf + 6)  # the noise draw of one observation (overwritten)
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(check_seed(seed))

    def observe(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        reading: ContactReading,
        T_world_object: np.ndarray,
        copy_q: bool = True,
    ) -> Observation:
        """The observation of a true reading at time ``t`` [s]: new arrays, the inputs are not
        touched (``copy_q=False``: ``q`` and ``dq`` are the caller's new float arrays, handed
        over without a copy)."""
        if self._plain:
            return self._observe_plain(t, q, dq, reading, T_world_object, copy_q)
        return self._observe_general(t, q, dq, reading, T_world_object)

    def _observe_plain(
        self, t, q, dq, reading: ContactReading, T_world_object, copy_q: bool = True
    ) -> Observation:
        """:meth:`_observe_general` without faults and normal noise (the common case): the
        same draws and the same arithmetic, in one compiled pass
        (:func:`handctl.sim.kernels.sense`) into the observation's new arrays."""
        nf = len(self.fingers)
        c = np.empty(nf, dtype=bool)
        p, n, f, T = np.empty((nf, 3)), np.empty((nf, 3)), np.empty(nf), np.empty((4, 4))
        noise, sig, z = self.noise, self._sigma, self._z
        noisy = noise.active
        if noisy:
            # one draw of a fixed size whatever the contact state (see _observe_general)
            self.rng.standard_normal(out=z)
        sense(
            reading.in_contact,
            reading.p_world_contact,
            reading.n_world_contact,
            reading.f_normal,
            T_world_object,
            z,
            noisy,
            sig["contact_position"],
            sig["normal_force"],
            sig["object_position"],
            sig["object_rotation"] if noise.object_rotation > 0 else 0.0,
            c,
            p,
            n,
            f,
            T,
        )
        if copy_q:
            q, dq = np.array(q, dtype=float), np.array(dq, dtype=float)
        if noisy and noise.joint_position > 0:
            q = q + self.rng.normal(0.0, sig["joint_position"], q.shape)
        return Observation(
            t=float(t),
            q=q,
            dq=dq,
            fingers=self.fingers,
            in_contact=c,
            p_world_contact=p,
            n_world_contact=n,
            f_normal=f,
            T_world_object=T,
        )

    def _observe_general(self, t, q, dq, reading: ContactReading, T_world_object) -> Observation:
        """Any noise and faults, on arrays."""
        c = reading.in_contact.copy()
        p = reading.p_world_contact.copy()
        n = reading.n_world_contact.copy()
        f = reading.f_normal.copy()
        T = np.array(T_world_object, dtype=float)
        q = np.array(q, dtype=float)
        noise, rng, nf = self.noise, self.rng, len(self.fingers)
        if noise.active:
            sig = self._sigma
            # One draw of a fixed size whatever the contact state, so one finger's contact
            # does not shift another's noise sequence (reproducible comparisons).
            z = rng.standard_normal(7 * nf + 6)
            dp = z[: 3 * nf].reshape(nf, 3) * sig["contact_position"]
            df = z[3 * nf : 4 * nf] * sig["normal_force"]
            p[c] += dp[c]
            f[c] += df[c]
            if noise.contact_normal > 0:
                dn = z[4 * nf : 7 * nf].reshape(nf, 3) * sig["contact_normal"]
                n[c] = _tilt(n[c], dn[c])
            T[:3, 3] += z[7 * nf : 7 * nf + 3] * sig["object_position"]
            if noise.object_rotation > 0:
                rx, ry, rz = (z[7 * nf + 3 :] * sig["object_rotation"]).tolist()
                rotate(T, rx, ry, rz)
            if noise.joint_position > 0:
                q = q + rng.normal(0.0, sig["joint_position"], q.shape)
        if self.faults.any:
            c, p, n, f = self._faults(t, c, p, n, f)
        p[~c] = np.nan
        n[~c] = np.nan
        f[~c] = 0.0
        return Observation(
            t=float(t),
            q=q,
            dq=np.array(dq, dtype=float),
            fingers=self.fingers,
            in_contact=c,
            p_world_contact=p,
            n_world_contact=n,
            f_normal=f,
            T_world_object=T,
        )

    def _faults(self, t, c, p, n, f):
        faults, rng, nf = self.faults, self.rng, len(self.fingers)
        p[c] += self._bias[c]
        u_drop, u_spike = rng.random(nf), rng.random(nf)
        drop = u_drop < faults.dropout_rate
        for i, t0, t1 in self._dropouts:
            if t0 <= t < t1:
                drop[i] = True
        spike = c & (u_spike < faults.spike_rate)
        f[spike] += faults.spike_magnitude
        return c & ~drop, p, n, f


def _tilt(n: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Unit normals (k, 3) tilted by the tangential part of the random vectors w (k, 3)."""
    w_t = w - np.sum(w * n, axis=1, keepdims=True) * n
    out = n + w_t  # small-angle tilt by |w_t| [rad]
    return out / np.linalg.norm(out, axis=1, keepdims=True)
