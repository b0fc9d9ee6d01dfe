"""Filters between the noisy sensors and the controller: contacts on the fingertip, object pose.

The paper's noise (3 mm on contact positions, a tenth of the object's radius and about half a
fingertip radius) is far too large to feed the control law unfiltered. Two facts help:

- The contact lies on the fingertip's pad, a sphere of known radius whose centre the joint
  encoders place precisely. So the contact is estimated as a *direction on the pad*, in the tip
  frame, where it moves only as slowly as the finger rolls; the precise kinematics map it back to
  the world. The normal follows from the same direction (a sphere's normal is radial).
- The object moves slowly relative to the control rate: a first-order filter on the tracked pose.

Every filter here is a first-order low-pass with time constant ``tau`` [s] at the control period
``dt`` [s]: ``x <- x + a (z - x)``, ``a = dt / (tau + dt)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from handctl.errors import ParameterError


@dataclass(frozen=True)
class EstimatorParams:
    """Parameters of the contact and pose filters.

    contact_tau: time constant of the contact direction on the pad [s].
    force_tau: time constant of the normal force [s].
    pose_tau: time constant of the tracked object pose [s].
    position_sigma: contact position noise the fusion assumes [m] (the paper's 3 mm).
    normal_sigma: contact normal noise the fusion assumes [rad].
    dropout_grace: a contact that goes unreported for at most this long is bridged [s].
    """

    contact_tau: float = 0.10
    force_tau: float = 0.03
    pose_tau: float = 0.05
    position_sigma: float = 0.003
    normal_sigma: float = 0.1
    dropout_grace: float = 0.12

    def __post_init__(self):
        for name in ("contact_tau", "force_tau", "pose_tau", "dropout_grace"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ParameterError(f"EstimatorParams.{name} must be >= 0 [s], got {value!r}")
        for name in ("position_sigma", "normal_sigma"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ParameterError(f"EstimatorParams.{name} must be > 0, got {value!r}")


def _gain(dt: float, tau: float) -> float:
    return dt / (tau + dt)


class ContactEstimator:
    """Per-finger contact estimates from tactile readings and the fingertip's kinematics.

    radii: pad sphere radius per finger (nf,) [m].
    dt: control period [s].

    State per finger: ``valid`` (a contact is believed to exist), ``u_tip`` (unit direction from
    the pad centre to the contact, in the tip frame), ``force`` (filtered normal force [N]) and
    ``missing`` (how long the sensor has not reported it [s]).
    """

    def __init__(self, radii: np.ndarray, dt: float, params: EstimatorParams | None = None):
        self.params = params or EstimatorParams()
        self.radii = np.asarray(radii, dtype=float)
        self.dt = float(dt)
        nf = len(self.radii)
        self.valid = np.zeros(nf, dtype=bool)
        self.u_tip = np.zeros((nf, 3))
        self.force = np.zeros(nf)
        self.missing = np.zeros(nf)
        self.p_world = np.full((nf, 3), np.nan)
        self.n_world = np.full((nf, 3), np.nan)
        self.n_last = np.zeros((nf, 3))  # last believed normal, kept after a loss (re-approach)
        r_over_sigma = self.radii / self.params.position_sigma
        self._w_position = r_over_sigma**2  # weight of the position-derived direction
        self._w_normal = 1.0 / self.params.normal_sigma**2
        self._a_contact = _gain(self.dt, self.params.contact_tau)
        self._a_force = _gain(self.dt, self.params.force_tau)
        self.lost_events = 0

    def reset(self) -> None:
        self.valid[:] = False
        self.force[:] = 0.0
        self.missing[:] = 0.0
        self.p_world[:] = np.nan
        self.n_world[:] = np.nan

    def update(
        self,
        rotations: np.ndarray,
        centres: np.ndarray,
        in_contact: np.ndarray,
        p_meas: np.ndarray,
        n_meas: np.ndarray,
        f_meas: np.ndarray,
    ) -> None:
        """Fold in one reading.

        rotations: tip frame orientations (nf, 3, 3) (``R_world_tip``).
        centres: pad sphere centres (nf, 3) [m].
        in_contact, p_meas (nf, 3), n_meas (nf, 3), f_meas (nf,): the tactile readings.
        """
        c = np.asarray(in_contact, dtype=bool)
        fresh = c & ~self.valid
        # contact direction on the pad from the reading: normal and position, fused by weight
        d = np.einsum("nji,nj->ni", rotations, np.where(c[:, None], p_meas - centres, 0.0))
        dn = np.sqrt(np.einsum("ni,ni->n", d, d))
        u = np.einsum("nji,nj->ni", rotations, np.where(c[:, None], n_meas, 0.0))
        u *= -self._w_normal
        u += d * (self._w_position / np.maximum(dn, 1e-9))[:, None]
        u_norm = np.sqrt(np.einsum("ni,ni->n", u, u))
        c &= u_norm > 1e-12  # a reading that gives no direction is no reading
        fresh &= c
        u /= np.maximum(u_norm, 1e-12)[:, None]
        v = self.u_tip + self._a_contact * (u - self.u_tip)
        v /= np.maximum(np.sqrt(np.einsum("ni,ni->n", v, v)), 1e-12)[:, None]
        self.u_tip = np.where(fresh[:, None], u, np.where(c[:, None], v, self.u_tip))
        f = np.where(c, f_meas, 0.0)
        self.force = np.where(fresh, f, self.force + self._a_force * (f - self.force))
        # readings missing: bridge short dropouts, then declare the contact lost
        self.missing = np.where(c, 0.0, np.where(self.valid, self.missing + self.dt, 0.0))
        expired = self.valid & ~c & (self.missing > self.params.dropout_grace)
        self.lost_events += int(np.count_nonzero(expired))
        self.valid = (self.valid | c) & ~expired
        dirs = np.einsum("nij,nj->ni", rotations, self.u_tip)
        self.p_world = np.where(self.valid[:, None], centres + self.radii[:, None] * dirs, np.nan)
        self.n_world = np.where(self.valid[:, None], -dirs, np.nan)
        self.n_last = np.where(self.valid[:, None], -dirs, self.n_last)


class PoseFilter:
    """First-order filter of a tracked pose (4, 4) on SE(3) (position and rotation apart)."""

    def __init__(self, dt: float, tau: float):
        self.a = _gain(dt, tau)
        self.T: np.ndarray | None = None

    def reset(self) -> None:
        self.T = None

    def update(self, T_meas: np.ndarray) -> np.ndarray:
        if self.T is None:
            self.T = np.array(T_meas, dtype=float)
            return self.T
        T = self.T
        T[:3, 3] += self.a * (T_meas[:3, 3] - T[:3, 3])
        dR = pin.exp3(self.a * pin.log3(T[:3, :3].T @ T_meas[:3, :3]))
        T[:3, :3] = T[:3, :3] @ dR
        return T
