"""The MuJoCo plant's per-cycle sensing (the compiled passes of ``handctl.sim.kernels``) against
the vectorised forms and MuJoCo's own ``mj_contactForce``.

A short Fig. 5 run (grasp of the frozen sphere, release) provides real contact states; at each
cycle the plant's contact merge, drop test and observation must agree with the reference
implementations below (the specification): to the bit where a finger has one contact, as in
this scene, to round-off otherwise.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from handctl.plant import Command

pytest.importorskip("mujoco")


def reference_merge(plant):
    """The vectorised contact merge: (reading arrays, f_obj (nf, 3), other contacts)."""
    m, d = plant.model, plant.data
    nf = len(plant.fingers)
    in_contact = np.zeros(nf, dtype=bool)
    p_out, n_out, f_out = np.full((nf, 3), np.nan), np.full((nf, 3), np.nan), np.zeros(nf)
    f_obj = np.zeros((nf, 3))
    con = d.contact
    ks, fingers, signs, f3 = [], [], [], []
    other = 0
    f6 = np.zeros(6)
    for k in range(d.ncon):
        a, b = int(con.geom1[k]), int(con.geom2[k])
        if a == plant._obj_geom:
            partner, sign = b, -1.0
        elif b == plant._obj_geom:
            partner, sign = a, 1.0
        else:
            continue
        i = plant._geom_finger[partner]
        if i < 0:
            other += int(plant._geom_is_hand[partner])
            continue
        mujoco.mj_contactForce(m, d, k, f6)
        ks.append(k)
        fingers.append(i)
        signs.append(sign)
        f3.append(f6[:3].copy())
    if ks:
        f3 = np.array(f3)
        frames = con.frame[ks].reshape(-1, 3, 3)
        sign = np.array(signs)
        f_on_obj = sign[:, None] * np.einsum("kij,ki->kj", frames, f3)
        normals = -sign[:, None] * frames[:, 0]
        fn = np.maximum(f3[:, 0], 0.0)
        onehot = np.zeros((nf, len(ks)))
        onehot[fingers, np.arange(len(ks))] = 1.0
        f_sum = onehot @ fn
        f_obj = onehot @ f_on_obj
        touching = f_sum > 0.0
        if touching.any():
            weighted = onehot[touching] * fn
            p = weighted @ con.pos[ks] / f_sum[touching, None]
            n = weighted @ normals
            norm = np.sqrt(np.einsum("ij,ij->i", n, n))
            in_contact = touching
            p_out[touching] = p
            n_out[touching] = n / norm[:, None]
            f_out[touching] = norm
    return (in_contact, p_out, n_out, f_out), f_obj, other


def reference_dropped(plant, T):
    if plant.frozen:
        return False
    if plant._z_ref - T[2, 3] > plant.drop_fall:
        return True
    tips = plant.data.xpos[plant._tip_bodies]
    gap = np.linalg.norm(tips - T[:3, 3], axis=1) - plant._tip_radii
    return bool(np.min(gap) - plant.object.bounding_radius > plant.drop_gap)


@pytest.fixture(scope="module")
def fig5_states():
    """(plant, a list of per-cycle checks) over 0.8 s of the Fig. 5 scene."""
    from handctl.benchmarks.harness import Setup, build
    from handctl.run.scenarios import Fig5Params, Fig5Schedule

    hand, _, plant, ctrl = build(Setup(), 0)
    schedule = Fig5Schedule(plant, hand, Fig5Params(grasp_time=0.4))
    records = []
    for _ in range(160):
        reading, (f_obj, other) = plant._merge_contacts()  # the plant's buffers: copied
        ref_reading, ref_f_obj, ref_other = reference_merge(plant)
        T = plant.object_pose()
        records.append(
            (
                tuple(
                    x.copy()
                    for x in (reading.in_contact, reading.p_world_contact, reading.n_world_contact)
                ),
                (reading.f_normal.copy(), f_obj.copy(), other),
                ref_reading,
                (ref_f_obj, ref_other),
                (plant._dropped(T), reference_dropped(plant, T)),
            )
        )
        obs = plant.observe()
        schedule(obs.t, obs, ctrl)
        plant.step(ctrl.step(obs))
    return plant, records


def test_merge_matches_reference(fig5_states):
    _, records = fig5_states
    touched = 0
    for (c, p, n), (f, f_obj, other), (rc, rp, rn, rf), (ref_f_obj, ref_other), _ in records:
        assert np.array_equal(c, rc)
        assert c.dtype == bool and p.shape == rp.shape and n.shape == rn.shape
        # one contact per finger in this scene: the same bits
        assert np.array_equal(p, rp, equal_nan=True)
        assert np.array_equal(n, rn, equal_nan=True)
        assert np.array_equal(f, rf)
        assert np.array_equal(f_obj, ref_f_obj)
        assert other == ref_other
        touched += int(c.sum())
    assert touched > 300  # the run did make contacts


def test_dropped_matches_reference(fig5_states):
    plant, records = fig5_states
    assert all(fast == ref for *_, (fast, ref) in records)
    # and away from the frozen state: released, the object far from every pad
    plant.release_object()
    T = plant.object_pose()
    for shift in (0.0, 0.01, 0.05, 0.2):
        T2 = T.copy()
        T2[:3, 3] += (shift, 0.0, 0.0)
        assert plant._dropped(T2) == reference_dropped(plant, T2)
    T2 = T.copy()
    T2[2, 3] -= 0.1
    assert plant._dropped(T2) and reference_dropped(plant, T2)


def test_observation_copies_and_caches(fig5_states):
    plant, _ = fig5_states
    a, b = plant.observe(), plant.observe()
    assert a.p_world_contact is not b.p_world_contact
    truth = plant.truth()
    truth.T_world_object[:] = 0.0  # a caller's change does not reach the plant's cache
    assert np.array_equal(plant.truth().T_world_object, plant.object_pose())
    assert np.array_equal(plant.object_pose()[3], (0.0, 0.0, 0.0, 1.0))
    plant.step(Command(plant.observe().q))


def reference_rotation_exp(w):
    x, y, z = (float(v) for v in w)
    theta = np.sqrt(x * x + y * y + z * z)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]) / theta
    return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)


def test_rotation_exp_matches_matrix_form():
    from handctl.sim.sensing import rotation_exp

    rng = np.random.default_rng(5)
    for scale in (1e-3, 0.1, 2.0, 5.0):
        for w in rng.normal(scale=scale, size=(200, 3)):
            np.testing.assert_allclose(
                rotation_exp(w), reference_rotation_exp(w), rtol=0, atol=1e-15
            )
    assert np.array_equal(rotation_exp(np.zeros(3)), np.eye(3))


@pytest.mark.parametrize("noise", ["paper", "off", "joints"])
def test_sensors_plain_path_matches_general(noise):
    """The per-finger fast path of Sensors.observe against the array path: same draws, same
    observation."""
    from handctl.sim.sensing import ContactReading, SensorNoise, Sensors

    fingers = ("th", "ff", "mf", "rf", "lf")
    make = {
        "paper": SensorNoise,
        "off": SensorNoise.off,
        "joints": lambda: SensorNoise(joint_position=0.01),
    }[noise]
    fast, general = Sensors(fingers, make()), Sensors(fingers, make())
    assert fast._plain
    rng = np.random.default_rng(7)
    fast.reset(3)
    general.reset(3)
    for _ in range(50):
        c = rng.random(5) < 0.6
        reading = ContactReading.empty(5)
        reading.in_contact = c
        reading.p_world_contact[c] = rng.normal(size=(c.sum(), 3))
        n = rng.normal(size=(c.sum(), 3))
        reading.n_world_contact[c] = n / np.linalg.norm(n, axis=1)[:, None]
        reading.f_normal[c] = rng.random(c.sum())
        T = np.eye(4)
        T[:3, :3] = reference_rotation_exp(rng.normal(size=3))
        T[:3, 3] = rng.normal(size=3)
        q, dq = rng.normal(size=22), rng.normal(size=22)
        a = fast.observe(0.1, q, dq, reading, T)
        b = general._observe_general(0.1, q, dq, reading, T)
        for name in ("q", "dq", "in_contact", "p_world_contact", "n_world_contact", "f_normal"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.shape == y.shape, name
            assert np.array_equal(x, y, equal_nan=True), name
        np.testing.assert_allclose(a.T_world_object, b.T_world_object, rtol=0, atol=1e-15)
        assert a.t == b.t and a.fingers == b.fingers
        # the reading is not touched
        assert np.array_equal(reading.in_contact, c)


def test_merge_matches_reference_on_a_pyramidal_cone():
    """The compiled contact force decodes a pyramidal cone's edge forces as mj_contactForce."""
    from handctl.sim import MujocoPlant, MujocoSettings, find_grasp, mounted_hand

    hand = mounted_hand("shadow")
    plant = MujocoPlant(hand, settings=MujocoSettings(cone="pyramidal"))
    grasp = find_grasp(hand, plant.object, plant.T_world_object0, squeeze=0.001)
    plant.reset(grasp.q, seed=0)
    plant.apply(Command(grasp.q))
    touched = 0
    for _ in range(30):
        plant.step()
        reading, (f_obj, other) = plant._merge_contacts()
        (rc, rp, rn, rf), ref_f_obj, ref_other = reference_merge(plant)
        assert np.array_equal(reading.in_contact, rc)
        np.testing.assert_allclose(reading.p_world_contact, rp, rtol=0, atol=1e-15)
        np.testing.assert_allclose(reading.n_world_contact, rn, rtol=0, atol=1e-15)
        np.testing.assert_allclose(reading.f_normal, rf, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(f_obj, ref_f_obj, rtol=1e-14, atol=1e-15)
        assert other == ref_other
        touched += int(rc.sum())
    assert touched > 60


def test_free_body_twist_is_the_rotated_angular_velocity():
    from handctl.sim.kernels import free_body_twist

    rng = np.random.default_rng(3)
    for _ in range(50):
        qvel = rng.normal(size=13)
        T = np.eye(4)
        T[:3, :3] = reference_rotation_exp(rng.normal(size=3))
        out = np.empty(6)
        free_body_twist(qvel, 4, T, out)
        expected = np.concatenate((qvel[4:7], T[:3, :3] @ qvel[7:10]))
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-15)


def test_contact_force_known_answers():
    """Elliptic: the constraint's force as it is; pyramidal: mju_decodePyramid (the normal the
    sum of the edge forces, tangent i mu_i (f_2i - f_2i+1)); no constraint: zero."""
    from handctl.sim.kernels import contact_force

    efc = np.array([9.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    mu = np.array([0.5, 0.25, 0.1, 0.0, 0.0])
    out = np.full(3, np.nan)
    contact_force(efc, 1, 4, mu, False, out)
    assert out.tolist() == [1.0, 2.0, 3.0]
    contact_force(efc, 1, 3, mu, True, out)  # edges 1, 2, 3, 4
    assert out.tolist() == [10.0, (1.0 - 2.0) * 0.5, (3.0 - 4.0) * 0.25]
    contact_force(efc, 0, 1, mu, True, out)  # frictionless: the normal alone
    assert out.tolist() == [9.0, 0.0, 0.0]
    contact_force(efc, -1, 3, mu, False, out)
    assert out.tolist() == [0.0, 0.0, 0.0]
