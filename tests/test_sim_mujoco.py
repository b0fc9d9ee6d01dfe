"""The MuJoCo plant (and, where a test makes sense on both, the geometric one).

Scenes compile and step under random commands without MuJoCo warnings; MuJoCo's kinematics equal
Pinocchio's; a pressed fingertip reports a contact on the surface with the radial normal and a
force that grows with the push; frozen objects stay, released ones fall; noise is seeded and has
the stated statistics; bad input raises PlantError.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from handctl.errors import PlantError
from handctl.plant import Command, Plant
from handctl.sim import (
    SHAPES,
    MujocoPlant,
    MujocoSettings,
    ObjectSpec,
    SensorNoise,
    SimHandSpec,
    find_grasp,
    make_plant,
    mounted_hand,
)
from handctl.sim.objects import surface_query
from handctl.sim.scene import _urdf_for_mujoco, sim_hand_spec

BACKENDS = ["mujoco", "geometric"]
OBJECTS = {
    "sphere": ObjectSpec(),
    "ellipsoid": ObjectSpec("ellipsoid", (0.03, 0.025, 0.02)),
    "cylinder": ObjectSpec("cylinder", (0.02, 0.012)),
    "capsule": ObjectSpec("capsule", (0.02, 0.015)),
    "superquadric": ObjectSpec("superquadric", (0.02, 0.02, 0.02, 4.0)),
}


@pytest.fixture(scope="module")
def hands():
    return {name: mounted_hand(name) for name in ("shadow", "allegro")}


@pytest.fixture(scope="module")
def quiet_plants(hands):
    """One noise-free plant per backend on the Shadow hand and the default sphere."""
    return {b: make_plant(b, hand=hands["shadow"], noise=SensorNoise.off()) for b in BACKENDS}


def warnings_of(plant: MujocoPlant) -> np.ndarray:
    return np.array([w.number for w in plant.data.warning])


# -- scenes ------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", sorted(SHAPES))
@pytest.mark.parametrize("hand_name", ["shadow", "allegro"])
def test_scene_steps_one_second_of_random_commands_without_warnings(hands, hand_name, shape):
    hand = hands[hand_name]
    plant = MujocoPlant(hand, OBJECTS[shape])
    assert isinstance(plant, Plant)
    assert plant.joint_names == hand.joint_names
    rng = np.random.default_rng(7)
    plant.reset(hand.neutral(), seed=3)
    steps = round(1.0 / plant.control_dt)
    for k in range(steps):
        if k % 10 == 0:  # a new random target every 50 ms
            target = hand.random_q(rng)
        if k == steps // 2:
            plant.release_object()
        plant.step(Command(target))
        assert plant.observe().is_finite()
    assert plant.stats["mujoco_warnings"] == 0
    assert not np.any(warnings_of(plant))
    assert np.isclose(plant.data.time, 1.0)


def test_locked_wrist_is_not_a_mujoco_joint(hands):
    plant = MujocoPlant(hands["shadow"])
    names = {plant.model.joint(i).name for i in range(plant.model.njnt)}
    assert "rh_WRJ1" not in names and "rh_WRJ2" not in names
    assert plant.model.nu == hands["shadow"].nq == 22
    # every cylinder of our URDF is a capsule in MuJoCo (urdf/README.md)
    hand_geoms = plant.model.geom_bodyid != plant.model.body("object").id
    assert not np.any(plant.model.geom_type[hand_geoms] == mujoco.mjtGeom.mjGEOM_CYLINDER)


@pytest.mark.parametrize("hand_name", ["shadow", "allegro"])
def test_mujoco_tips_equal_pinocchio_tips(hands, hand_name):
    hand = hands[hand_name]
    plant = MujocoPlant(hand)
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = hand.random_q(rng)
        plant.set_q(q)
        expected = hand.configuration(q).tip_positions()
        assert np.max(np.abs(plant.tip_positions() - expected)) <= 1e-6
    assert np.allclose(plant.tip_radii, hand.tip_radii)


def test_bring_your_own_hand_as_mjcf(hands, tmp_path):
    """An MJCF with other joint names, a joint map and the tip bodies: same kinematics."""
    hand = hands["shadow"]
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(hand.description.urdf_path))
    for joint in spec.joints:
        joint.name = "my_" + joint.name
    path = tmp_path / "my_hand.xml"
    path.write_text(spec.to_xml())
    mine = SimHandSpec(
        "my_hand",
        model_path=path,
        palm_normal=(0.0, -1.0, 0.0),
        finger_direction=(0.0, 0.0, 1.0),
        joint_map={j: "my_" + j for j in list(hand.joint_names) + ["rh_WRJ1", "rh_WRJ2"]},
        cylinders_as_capsules=True,
        grasp_fingers=("th", "ff", "mf", "rf"),
        object_position_base=(0.012, -0.055, 0.39),
    )
    plant = MujocoPlant(hand, hand_spec=mine)
    q = hand.random_q(np.random.default_rng(2))
    plant.set_q(q)
    assert np.max(np.abs(plant.tip_positions() - hand.configuration(q).tip_positions())) <= 1e-6
    plant.reset(hand.neutral())
    for _ in range(20):
        plant.step(Command(hand.neutral()))
    assert plant.stats["mujoco_warnings"] == 0


# -- contacts ------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_pressed_fingertip_reports_surface_contact_normal_and_growing_force(quiet_plants, backend):
    plant = quiet_plants[backend]
    hand, obj = plant.hand, plant.object
    centre = plant.T_world_object0[:3, 3]
    i = hand.finger_index("ff")
    forces = []
    for squeeze in (0.0005, 0.001, 0.002):
        grasp = find_grasp(hand, obj, plant.T_world_object0, fingers=("ff",), squeeze=squeeze)
        plant.reset(grasp.q)
        for _ in range(60):  # 0.3 s: the finger settles on the frozen object
            plant.step(Command(grasp.q))
        obs = plant.observe()
        assert obs.in_contact[i] and obs.in_contact.sum() == 1
        p, n = obs.p_world_contact[i], obs.n_world_contact[i]
        assert abs(np.linalg.norm(p - centre) - obj.size[0]) <= 1e-3
        radial = (p - centre) / np.linalg.norm(p - centre)
        assert np.degrees(np.arccos(np.clip(n @ radial, -1, 1))) <= 2.0
        forces.append(obs.f_normal[i])
        truth = plant.truth()
        # the true force on the object pushes it inwards, along -n
        f = truth.f_world_contact[i]
        assert f @ n < 0 and np.linalg.norm(f) >= 0.99 * obs.f_normal[i]
        assert truth.other_contacts == 0
    assert forces[0] > 0 and forces[0] < forces[1] < forces[2]


@pytest.mark.parametrize("shape", ["ellipsoid", "cylinder", "capsule"])
def test_contacts_on_other_shapes_lie_on_their_analytic_surface(hands, shape):
    obj = OBJECTS[shape]
    plant = MujocoPlant(hands["shadow"], obj, noise=SensorNoise.off())
    T = plant.T_world_object0
    grasp = find_grasp(plant.hand, obj, T, squeeze=0.001)
    plant.reset(grasp.q)
    for _ in range(60):
        plant.step(Command(grasp.q))
    obs = plant.observe()
    c = obs.in_contact
    assert c.sum() >= 3
    # reference: the surface point nearest to each finger's distal capsule (the segment from
    # the distal link's origin to the pad centre, sampled), and the normal there (on a rim,
    # the direction to the segment, as MuJoCo's contact normal)
    m, d = plant.model, plant.data
    tips = plant.tip_positions()[c]
    tip_ids = np.array([m.body(b).id for b in plant.index.tip_bodies])[c]
    backs = d.xpos[m.body_parentid[tip_ids]]
    s = np.linspace(0.0, 1.0, 97)[:, None, None]
    segment = tips + s * (backs - tips)  # (97, nc, 3)
    local = (segment.reshape(-1, 3) - T[:3, 3]) @ T[:3, :3]
    dist, near, normal = surface_query(obj, local)
    best = np.argmin(dist.reshape(97, -1), axis=0)
    cols = np.arange(c.sum())
    nearest = near.reshape(97, -1, 3)[best, cols]
    n_obj = normal.reshape(97, -1, 3)[best, cols]
    p_obj = (obs.p_world_contact[c] - T[:3, 3]) @ T[:3, :3]
    assert np.max(np.linalg.norm(p_obj - nearest, axis=1)) <= 1e-3
    cosines = np.sum(obs.n_world_contact[c] * (n_obj @ T[:3, :3].T), axis=1)
    assert np.degrees(np.arccos(np.clip(cosines, -1, 1))).max() <= 2.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_frozen_object_stays_put_while_fingers_push(quiet_plants, backend):
    plant = quiet_plants[backend]
    grasp = find_grasp(plant.hand, plant.object, plant.T_world_object0, squeeze=0.002)
    plant.reset(grasp.q)
    start = plant.truth().T_world_object
    states = []
    for _ in range(round(1.0 / plant.control_dt)):
        plant.step(Command(grasp.q))
        states.append(plant.truth().in_contact)
    truth = plant.truth()
    assert truth.in_contact.sum() >= 3
    # damped servos: once the reset's bounce has settled (0.2 s), no finger's contact flickers
    assert all(np.array_equal(s, states[-1]) for s in states[40:])
    assert np.linalg.norm(truth.T_world_object[:3, 3] - start[:3, 3]) < 1e-4
    assert not truth.dropped


@pytest.mark.parametrize("backend", BACKENDS)
def test_released_object_falls_when_not_held(quiet_plants, backend):
    plant = quiet_plants[backend]
    hand = plant.hand
    q_open = np.clip(np.zeros(hand.nq), hand.lower, hand.upper)
    plant.reset(q_open)
    z0 = plant.truth().T_world_object[2, 3]
    for _ in range(20):
        plant.step(Command(q_open))
    assert plant.truth().T_world_object[2, 3] == pytest.approx(z0, abs=1e-6)  # still frozen
    plant.release_object()
    for _ in range(round(1.0 / plant.control_dt)):
        plant.step(Command(q_open))
    truth = plant.truth()
    assert z0 - truth.T_world_object[2, 3] > 0.03
    assert truth.v_world_object[2] < 0
    assert truth.dropped


def test_released_sphere_is_held_palm_down_by_four_fingers(hands):
    plant = MujocoPlant(hands["shadow"], noise=SensorNoise.off())
    grasp = find_grasp(plant.hand, plant.object, plant.T_world_object0, squeeze=0.001)
    plant.reset(grasp.q)
    for _ in range(40):
        plant.step(Command(grasp.q))
    plant.release_object()
    for _ in range(round(1.0 / plant.control_dt)):
        plant.step(Command(grasp.q))
    truth = plant.truth()
    assert not truth.dropped
    assert np.linalg.norm(truth.T_world_object[:3, 3] - plant.T_world_object0[:3, 3]) < 0.005
    # at rest, the fingers carry the weight: the contact forces sum to m g upwards
    total = truth.f_world_contact.sum(axis=0)
    assert total == pytest.approx([0.0, 0.0, plant.object.mass * 9.81], abs=0.02)


# -- noise and seeding ---------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_noise_is_seeded_and_matches_its_parameters(hands, backend):
    noise = SensorNoise(contact_position=0.003, normal_force=0.1, scale=2.0)
    plant = make_plant(backend, hand=hands["shadow"], noise=noise)
    grasp = find_grasp(plant.hand, plant.object, plant.T_world_object0, squeeze=0.001)
    plant.reset(grasp.q, seed=5)
    for _ in range(40):
        plant.step(Command(grasp.q))
    truth = plant.truth()
    c = truth.in_contact
    assert c.sum() >= 3
    samples = [plant.observe() for _ in range(3000)]  # the state is unchanged: only noise varies
    dp = np.array([o.p_world_contact[c] for o in samples]) - truth.p_world_contact[c]
    df = np.array([o.f_normal[c] for o in samples]) - truth.extra["f_normal"][c]
    assert np.abs(dp.mean(axis=0)).max() < 0.0003
    assert dp.std(axis=(0, 1)) == pytest.approx([0.006] * 3, rel=0.05)
    assert np.abs(df.mean(axis=0)).max() < 0.01
    assert df.std() == pytest.approx(0.2, rel=0.05)
    pos = np.array([o.T_world_object[:3, 3] for o in samples]) - truth.T_world_object[:3, 3]
    assert pos.std(axis=0) == pytest.approx([0.001] * 3, rel=0.05)
    # the same seed gives the same readings
    plant.reset(grasp.q, seed=5)
    first = plant.observe()
    plant.reset(grasp.q, seed=5)
    again = plant.observe()
    plant.reset(grasp.q, seed=6)
    other = plant.observe()
    assert np.array_equal(first.T_world_object, again.T_world_object)
    assert not np.array_equal(first.T_world_object, other.T_world_object)


# -- bad input -----------------------------------------------------------------------------------


def test_bad_objects_raise_plant_error():
    with pytest.raises(PlantError, match="sphere, ellipsoid, cylinder, capsule"):
        ObjectSpec("cube")
    for bad in ((0.0,), (-0.01,), (float("nan"),)):
        with pytest.raises(PlantError, match="positive"):
            ObjectSpec(size=bad)
    with pytest.raises(PlantError, match="3 size"):
        ObjectSpec("ellipsoid", (0.02,))
    for mass in (0.0, -1.0, float("inf")):
        with pytest.raises(PlantError, match="mass"):
            ObjectSpec(mass=mass)
    with pytest.raises(PlantError, match="mujoco, geometric"):
        make_plant("bullet")


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_commands_raise_and_out_of_range_targets_are_clamped(quiet_plants, backend):
    plant = quiet_plants[backend]
    hand = plant.hand
    plant.reset(hand.neutral())
    with pytest.raises(PlantError, match="shape"):
        plant.apply(Command(np.zeros(hand.nq + 1)))
    q = hand.neutral()
    q[3] = np.nan
    with pytest.raises(PlantError, match="not finite"):
        plant.step(Command(q))
    q = hand.neutral()
    q[0], q[1] = hand.upper[0] + 1.0, hand.lower[1] - 1.0
    plant.step(Command(q))
    assert plant.stats["clamped_targets"] == 2
    assert plant.stats["clamped_commands"] == 1
    if backend == "mujoco":
        assert np.all(plant.data.ctrl <= hand.upper + 1e-12)
        assert np.all(plant.data.ctrl >= hand.lower - 1e-12)


def test_bad_plant_parameters_raise(hands):
    hand = hands["shadow"]
    with pytest.raises(PlantError, match="multiple"):
        MujocoPlant(hand, control_dt=0.0025)
    with pytest.raises(PlantError, match="elliptic, pyramidal"):
        MujocoSettings(cone="round")
    with pytest.raises(PlantError, match="2 x timestep"):
        MujocoSettings(contact_solref=(0.001, 1.0))
    with pytest.raises(PlantError, match="rotation"):
        MujocoPlant(hand).reset(hand.neutral(), T_world_object=2 * np.eye(4))
    with pytest.raises(PlantError, match="shadow, allegro"):
        sim_hand_spec("unknown_hand")


def test_warnings_are_reported(hands, tmp_path, monkeypatch):
    """A MuJoCo warning after a step raises PlantError (or is counted with on_warning="count")."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    plant = MujocoPlant(hands["allegro"], on_warning="count")
    plant.reset(plant.hand.neutral())
    plant.data.qvel[0] = np.inf  # provokes mjWARN_BADQVEL and MuJoCo's automatic reset
    plant.step()
    assert plant.stats["mujoco_warnings"] >= 1
    assert "BADQVEL" in plant.stats["warnings_by_type"]
    strict = MujocoPlant(hands["allegro"])
    strict.reset(strict.hand.neutral())
    strict.data.qvel[0] = np.inf
    with pytest.raises(PlantError, match="BADQVEL"):
        strict.step()
