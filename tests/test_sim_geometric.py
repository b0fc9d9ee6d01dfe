"""The geometric plant and what it shares with the MuJoCo one: surfaces, sensing, the factory."""

from __future__ import annotations

import numpy as np
import pytest

from handctl.errors import PlantError
from handctl.plant import Command, Plant
from handctl.sim import (
    Dropout,
    GeometricPlant,
    MujocoPlant,
    ObjectSpec,
    SensingFaults,
    SensorNoise,
    find_grasp,
    make_plant,
    mounted_hand,
)
from handctl.sim.objects import surface_query
from handctl.sim.sensing import ContactReading, Sensors

SHAPE_SPECS = [
    ObjectSpec(),
    ObjectSpec("ellipsoid", (0.03, 0.02, 0.012)),
    ObjectSpec("cylinder", (0.02, 0.03)),
    ObjectSpec("capsule", (0.015, 0.02)),
]


@pytest.fixture(scope="module")
def shadow_mounted():
    return mounted_hand("shadow")


def _dense_surface(spec: ObjectSpec, n: int = 240) -> np.ndarray:
    """Many points on the surface (object frame), for brute-force nearest-point checks."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    u, v = u.ravel(), v.ravel()
    s = spec.size
    if spec.shape in ("sphere", "ellipsoid"):
        a = np.array(s * 3 if spec.shape == "sphere" else s)
        return np.c_[a[0] * np.cos(u) * np.sin(v), a[1] * np.sin(u) * np.sin(v), a[2] * np.cos(v)]
    r, h = s
    side_z = np.linspace(-h, h, n // 2)
    uu, zz = np.meshgrid(np.linspace(0, 2 * np.pi, n), side_z)
    side = np.c_[r * np.cos(uu.ravel()), r * np.sin(uu.ravel()), zz.ravel()]
    if spec.shape == "capsule":
        w = np.c_[np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)] * r
        caps = np.r_[w[w[:, 2] >= 0] + [0, 0, h], w[w[:, 2] <= 0] - [0, 0, h]]
        return np.r_[side, caps]
    rr, uu = np.meshgrid(np.linspace(0, r, n // 4), np.linspace(0, 2 * np.pi, n))
    disc = np.c_[rr.ravel() * np.cos(uu.ravel()), rr.ravel() * np.sin(uu.ravel())]
    caps = np.r_[np.c_[disc, np.full(len(disc), h)], np.c_[disc, np.full(len(disc), -h)]]
    return np.r_[side, caps]


@pytest.mark.parametrize("spec", SHAPE_SPECS, ids=lambda s: s.shape)
def test_surface_query_matches_brute_force(spec):
    rng = np.random.default_rng(1)
    points = rng.uniform(-1.6, 1.6, (100, 3)) * spec.bounding_radius
    dist, closest, normal = surface_query(spec, points)
    surface = _dense_surface(spec)
    d_brute = np.min(np.linalg.norm(points[:, None, :] - surface[None], axis=2), axis=1)
    assert np.allclose(np.abs(dist), d_brute, atol=5e-4)  # the sampling's resolution
    assert np.all(np.abs(dist) <= d_brute + 1e-9)  # never farther than a surface sample
    assert np.allclose(np.linalg.norm(points - closest, axis=1), np.abs(dist), atol=1e-9)
    # the closest point is on the surface (distance 0 there), the normal is unit and outward
    d_on, _, _ = surface_query(spec, closest)
    assert np.max(np.abs(d_on)) < 1e-9
    assert np.allclose(np.linalg.norm(normal, axis=1), 1.0)
    far = np.abs(dist) > 1e-6
    side = np.sign(dist[far])[:, None] * (points[far] - closest[far])
    assert np.allclose(side / np.linalg.norm(side, axis=1, keepdims=True), normal[far], atol=1e-6)


def test_geometric_plant_is_a_plant_and_swaps_with_one_argument(shadow_mounted):
    plants = [make_plant(b, hand=shadow_mounted) for b in ("geometric", "mujoco")]
    assert isinstance(plants[0], GeometricPlant) and isinstance(plants[1], MujocoPlant)
    for plant in plants:
        assert isinstance(plant, Plant)
        assert plant.joint_names == shadow_mounted.joint_names
        assert plant.fingers == shadow_mounted.finger_names
        plant.reset(shadow_mounted.neutral(), seed=1)
        plant.step(Command(shadow_mounted.neutral()))
        obs = plant.observe()
        assert obs.is_finite() and obs.q.shape == (shadow_mounted.nq,)


@pytest.mark.parametrize(
    "spec", [ObjectSpec(), ObjectSpec("ellipsoid", (0.03, 0.026, 0.023))], ids=lambda s: s.shape
)
def test_contact_force_is_stiffness_times_penetration(shadow_mounted, spec):
    plant = GeometricPlant(shadow_mounted, spec, noise=SensorNoise.off(), stiffness=800.0)
    grasp = find_grasp(shadow_mounted, spec, plant.T_world_object0, squeeze=0.001)
    plant.reset(grasp.q)
    obs = plant.observe()
    rows = shadow_mounted.finger_indices(grasp.fingers)
    assert np.all(obs.in_contact[rows]) and obs.in_contact.sum() == len(rows)
    assert np.allclose(grasp.gap, -0.001, atol=1e-4)
    assert np.allclose(obs.f_normal[rows], -800.0 * grasp.gap, rtol=1e-9)
    # the contact point is on the surface, the normal is the outward normal there
    p_obj = (obs.p_world_contact[rows] - plant.T_world_object0[:3, 3]) @ plant.T[:3, :3]
    dist, _, n_obj = surface_query(spec, p_obj)
    assert np.max(np.abs(dist)) < 1e-9
    assert np.allclose(obs.n_world_contact[rows], n_obj @ plant.T[:3, :3].T, atol=1e-9)


def test_joint_lag_is_first_order(shadow_mounted):
    plant = GeometricPlant(shadow_mounted, lag=0.02)
    q0 = shadow_mounted.neutral()
    plant.reset(q0)
    target = q0.copy()
    target[1] += 0.1
    for _ in range(4):  # 20 ms = one time constant
        plant.step(Command(target))
    assert plant.q[1] - q0[1] == pytest.approx(0.1 * (1 - np.exp(-1)), rel=1e-9)
    instant = GeometricPlant(shadow_mounted)
    instant.reset(q0)
    instant.step(Command(target))
    assert np.array_equal(instant.q, target)


def test_released_object_settles_where_the_contact_spring_carries_its_weight(shadow_mounted):
    """Known answer: gravity pulls the object onto one pad; at rest k * depth = m g."""
    probe = GeometricPlant(shadow_mounted, noise=SensorNoise.off())
    grasp = find_grasp(shadow_mounted, probe.object, probe.T_world_object0, fingers=("ff",))
    probe.reset(grasp.q)
    i = shadow_mounted.finger_index("ff")
    n = probe.observe().n_world_contact[i]  # object -> finger
    g = 9.81
    plant = GeometricPlant(shadow_mounted, noise=SensorNoise.off(), stiffness=500.0, gravity=g * n)
    plant.reset(grasp.q)
    plant.release_object()
    for _ in range(100):
        plant.step(Command(grasp.q))
    truth = plant.truth()
    assert not truth.dropped and list(np.flatnonzero(truth.in_contact)) == [i]
    m = plant.object.mass
    assert truth.extra["f_normal"][i] == pytest.approx(m * g, rel=1e-6)
    assert truth.f_world_contact[i] == pytest.approx(-m * g * n, abs=1e-6)
    assert np.linalg.norm(truth.v_world_object) < 1e-6
    # it moved towards the finger by the extra depth m g / k minus the grasp's squeeze
    moved = (truth.T_world_object[:3, 3] - plant.T_world_object0[:3, 3]) @ n
    assert moved == pytest.approx(m * g / 500.0 + grasp.gap[0], abs=2e-5)


def test_faults_dropout_spike_and_bias():
    fingers = ("th", "ff")
    reading = ContactReading(
        np.array([True, True]),
        np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]),
        np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
        np.array([1.0, 2.0]),
    )
    faults = SensingFaults(
        dropouts=(Dropout("ff", 0.1, 0.2),),
        spike_rate=1.0,
        spike_magnitude=5.0,
        position_bias=(0.001, 0.0, 0.0),
        position_bias_by_finger=(("th", (0.0, 0.002, 0.0)),),
    )
    sensors = Sensors(fingers, SensorNoise.off(), faults)
    q = np.zeros(2)
    obs = sensors.observe(0.15, q, q, reading, np.eye(4))
    assert list(obs.in_contact) == [True, False]
    assert np.isnan(obs.p_world_contact[1]).all() and obs.f_normal[1] == 0.0
    assert obs.f_normal[0] == pytest.approx(6.0)
    assert np.allclose(obs.p_world_contact[0], [0.001, 0.002, 0.0])
    later = sensors.observe(0.25, q, q, reading, np.eye(4))
    assert list(later.in_contact) == [True, True]
    assert np.allclose(later.p_world_contact[1], [0.011, 0.0, 0.0])
    with pytest.raises(PlantError, match="unknown finger"):
        Sensors(fingers, faults=SensingFaults(dropouts=(Dropout("lf", 0, 1),)))
    with pytest.raises(PlantError, match="dropout_rate"):
        SensingFaults(dropout_rate=1.5)


def test_noise_statistics_of_the_sensor_model():
    """Many samples of one true reading: mean and sigma of each noise channel."""
    fingers = ("th", "ff", "mf")
    n_true = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    reading = ContactReading(
        np.array([True, True, False]), np.zeros((3, 3)), n_true, np.array([1.0, 0.5, 0.0])
    )
    noise = SensorNoise(contact_normal=0.02, object_rotation=0.01, scale=1.5)
    sensors = Sensors(fingers, noise)
    sensors.reset(123)
    q = np.zeros(4)
    obs = [sensors.observe(0.0, q, q, reading, np.eye(4)) for _ in range(20000)]
    p = np.array([o.p_world_contact[:2] for o in obs])
    f = np.array([o.f_normal[:2] for o in obs]) - reading.f_normal[:2]
    n = np.array([o.n_world_contact[:2] for o in obs])
    R = np.array([o.T_world_object[:3, :3] for o in obs])
    assert np.abs(p.mean(axis=0)).max() < 1e-4
    assert p.std(axis=0) == pytest.approx(np.full((2, 3), 0.0045), rel=0.03)
    assert f.std(axis=0) == pytest.approx([0.15, 0.15], rel=0.03)
    assert np.abs(f.mean(axis=0)).max() < 0.005
    # normal tilt: angle ~ Rayleigh(sigma) (two tangential axes) -> rms angle = sigma sqrt(2)
    angles = np.arccos(np.clip(np.sum(n * n_true[:2], axis=2), -1, 1))
    assert np.sqrt(np.mean(angles**2)) == pytest.approx(0.03 * np.sqrt(2), rel=0.03)
    rot_angle = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.sqrt(np.mean(rot_angle**2)) == pytest.approx(0.015 * np.sqrt(3), rel=0.03)
    # a finger out of contact reports nothing, whatever the noise
    assert all(not o.in_contact[2] and np.isnan(o.p_world_contact[2]).all() for o in obs[:50])
    off = Sensors(fingers, SensorNoise(scale=0.0))
    clean = off.observe(0.0, q, q, reading, np.eye(4))
    assert np.array_equal(clean.f_normal, reading.f_normal)
    with pytest.raises(PlantError, match="normal_force"):
        SensorNoise(normal_force=-0.1)
