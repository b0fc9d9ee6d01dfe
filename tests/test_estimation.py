"""The contact estimator and the pose filter against their equations.

The estimator is a compiled kernel run per finger
(:func:`handctl.controller.kernels.update_contacts`);
the reference below is the filter's equations written with numpy on (nf, 3) arrays. Both agree
to round-off (1e-9) on sequences with contacts made, held, dropped out briefly, lost, and
readings that give no direction.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handctl.controller.estimation import ContactEstimator, EstimatorParams, PoseFilter

NF = 5
DT = 0.005


class ReferenceEstimator(ContactEstimator):
    """The update's equations in numpy (the estimator's specification)."""

    def update(self, rotations, centres, in_contact, p_meas, n_meas, f_meas):
        c = np.asarray(in_contact, dtype=bool).copy()
        fresh = c & ~self.valid
        d = np.einsum("nji,nj->ni", rotations, np.where(c[:, None], p_meas - centres, 0.0))
        dn = np.sqrt(np.einsum("ni,ni->n", d, d))
        u = np.einsum("nji,nj->ni", rotations, np.where(c[:, None], n_meas, 0.0))
        u *= -self._w_normal
        u += d * (self._w_position / np.maximum(dn, 1e-9))[:, None]
        u_norm = np.sqrt(np.einsum("ni,ni->n", u, u))
        c &= u_norm > 1e-12
        fresh &= c
        u /= np.maximum(u_norm, 1e-12)[:, None]
        v = self.u_tip + self._a_contact * (u - self.u_tip)
        v /= np.maximum(np.sqrt(np.einsum("ni,ni->n", v, v)), 1e-12)[:, None]
        self.u_tip = np.where(fresh[:, None], u, np.where(c[:, None], v, self.u_tip))
        f = np.where(c, f_meas, 0.0)
        self.force = np.where(fresh, f, self.force + self._a_force * (f - self.force))
        self.missing = np.where(c, 0.0, np.where(self.valid, self.missing + self.dt, 0.0))
        expired = self.valid & ~c & (self.missing > self.params.dropout_grace)
        self.lost_events += int(np.count_nonzero(expired))
        self.valid = (self.valid | c) & ~expired
        dirs = np.einsum("nij,nj->ni", rotations, self.u_tip)
        self.p_world = np.where(self.valid[:, None], centres + self.radii[:, None] * dirs, np.nan)
        self.n_world = np.where(self.valid[:, None], -dirs, np.nan)
        self.n_last = np.where(self.valid[:, None], -dirs, self.n_last)


def _readings(rng, steps):
    """A random walk of fingertip frames and tactile readings with every kind of event."""
    radii = np.array([0.00918, 0.00705, 0.00705, 0.00705, 0.00705])
    w = rng.normal(size=(NF, 3))
    centres = rng.normal(scale=0.05, size=(NF, 3))
    contact = rng.random(NF) < 0.5
    for k in range(steps):
        w += rng.normal(scale=0.02, size=(NF, 3))
        centres += rng.normal(scale=1e-4, size=(NF, 3))
        H = np.zeros((NF, 4, 4))  # the controller passes views of (nf, 4, 4) transforms
        H[:, :3, :3] = [pin.exp3(wi) for wi in w]
        H[:, :3, 3] = centres
        flip = rng.random(NF) < 0.05
        contact = contact ^ flip
        # a dropout of a few cycles, and a long one (beyond the grace period) on finger 0
        c = contact & ~(rng.random(NF) < 0.1)
        if 100 <= k < 140:
            c[0] = False
        n = rng.normal(size=(NF, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        p = centres + radii[:, None] * -n + rng.normal(scale=0.003, size=(NF, 3))
        f = np.abs(rng.normal(1.0, 0.3, NF))
        if k % 37 == 5:  # a reading that gives no direction: p on the centre, no normal
            p[1], n[1] = centres[1], 0.0
        p[~c], n[~c], f[~c] = np.nan, np.nan, 0.0
        yield H[:, :3, :3], H[:, :3, 3], c, p, n, f


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_contact_estimator_matches_reference(seed):
    radii = np.array([0.00918, 0.00705, 0.00705, 0.00705, 0.00705])
    params = EstimatorParams()
    fast, ref = ContactEstimator(radii, DT, params), ReferenceEstimator(radii, DT, params)
    for est in (fast, ref):
        est.n_last[2] = (0.0, 0.0, 1.0)  # an approach direction set from outside
    rng = np.random.default_rng(seed)
    for k, reading in enumerate(_readings(rng, 300)):
        was_valid = fast.valid
        fast.update(*reading)
        ref.update(*reading)
        assert fast.valid is not was_valid  # callers keep the previous mask
        for name in ("valid", "u_tip", "force", "missing", "p_world", "n_world", "n_last"):
            a, b = getattr(fast, name), getattr(ref, name)
            assert a.dtype == b.dtype and a.shape == b.shape, name
            if a.dtype == bool:
                assert np.array_equal(a, b), (k, name)
            else:
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=f"{k} {name}")
        assert fast.lost_events == ref.lost_events
        if k == 150:
            fast.reset()
            ref.reset()
    assert ref.lost_events > 0


def test_pose_filter_converges_and_matches_first_order_law():
    rng = np.random.default_rng(3)
    f = PoseFilter(DT, 0.05)
    T0 = np.eye(4)
    T0[:3, :3] = pin.exp3(rng.normal(size=3))
    T0[:3, 3] = rng.normal(size=3)
    assert np.array_equal(f.update(T0), T0)
    T1 = T0.copy()
    T1[:3, :3] = pin.exp3(np.array([0.1, -0.05, 0.02])) @ T0[:3, :3]
    T1[:3, 3] += (0.01, 0.0, -0.02)
    a = DT / (0.05 + DT)
    expected = T0.copy()
    expected[:3, 3] += a * (T1[:3, 3] - T0[:3, 3])
    expected[:3, :3] = T0[:3, :3] @ pin.exp3(a * pin.log3(T0[:3, :3].T @ T1[:3, :3]))
    assert np.allclose(f.update(T1), expected, atol=1e-15)
    for _ in range(2000):
        T = f.update(T1)
    assert np.allclose(T, T1, atol=1e-12)
