"""Our Shadow Hand URDF against the published MJCF kinematics (gymnasium-robotics 1.4.2).

The reference figures are committed in urdf/reference/shadow_published_anchors.json (made by
urdf/reference/make_reference.py); these tests need neither network nor the wheel.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "urdf" / "shadow_hand.urdf"
REFERENCE = ROOT / "urdf" / "reference" / "shadow_published_anchors.json"
FINGERS = ("ff", "mf", "rf", "lf", "th")
JOINT_NAMES = (
    ["rh_WRJ2", "rh_WRJ1"]
    + [f"rh_{f}J{i}" for f in ("FF", "MF", "RF") for i in (4, 3, 2, 1)]
    + [f"rh_LFJ{i}" for i in (5, 4, 3, 2, 1)]
    + [f"rh_THJ{i}" for i in (5, 4, 3, 2, 1)]
)
ANCHOR_TOL = 1e-3  # [m] agreement with the published model
CROSS_TOL = 1e-6  # [m] agreement Pinocchio <-> MuJoCo on the same URDF


def link_of(mjcf_body: str) -> str:
    """'robot0:ffproximal' -> 'rh_ffproximal'."""
    return "rh_" + mjcf_body.removeprefix("robot0:")


@pytest.fixture(scope="module")
def ref() -> dict:
    return json.loads(REFERENCE.read_text())


@pytest.fixture(scope="module")
def pin_model() -> pin.Model:
    return pin.buildModelFromUrdf(str(URDF))


@pytest.fixture(scope="module")
def pin_collision(pin_model) -> pin.GeometryModel:
    return pin.buildGeomFromUrdf(pin_model, str(URDF), pin.COLLISION)


@pytest.fixture(scope="module")
def mj_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(URDF))


def pin_q(model: pin.Model, q_by_name: dict) -> np.ndarray:
    q = np.zeros(model.nq)
    for name, value in q_by_name.items():
        q[model.joints[model.getJointId(name)].idx_q] = value
    return q


def pin_anchors(model, data, q_by_name) -> dict:
    """Joint placements (translation of oMi) in the root (forearm) frame [m], by joint name."""
    pin.forwardKinematics(model, data, pin_q(model, q_by_name))
    pin.updateFramePlacements(model, data)
    return {n: data.oMi[model.getJointId(n)].translation.copy() for n in JOINT_NAMES}


# (a) ------------------------------------------------------------------------------------------


def test_joint_names_and_limits(pin_model, ref):
    assert pin_model.njoints == 25  # universe + 24 revolute joints, nothing else moves
    assert sorted(pin_model.names[1:]) == sorted(JOINT_NAMES)
    assert pin_model.nq == pin_model.nv == 24
    assert sorted(ref["joint_names"]) == sorted(JOINT_NAMES)
    for name in JOINT_NAMES:
        j = pin_model.joints[pin_model.getJointId(name)]
        lower, upper = ref["joints"][name]["range"]
        assert pin_model.lowerPositionLimit[j.idx_q] == pytest.approx(lower, abs=1e-12), name
        assert pin_model.upperPositionLimit[j.idx_q] == pytest.approx(upper, abs=1e-12), name
        assert pin_model.damping[j.idx_v] == pytest.approx(ref["joints"][name]["damping"]), name
        assert pin_model.effortLimit[j.idx_v] > 0 and pin_model.velocityLimit[j.idx_v] > 0


def test_no_mimic_joints():
    assert ET.parse(URDF).getroot().find(".//mimic") is None


# (b) ------------------------------------------------------------------------------------------


def test_anchors_match_published_model(pin_model, ref):
    data = pin_model.createData()
    worst = 0.0
    for c in ref["configurations"]:
        mine = pin_anchors(pin_model, data, c["q"])
        for name in JOINT_NAMES:
            worst = max(worst, np.linalg.norm(mine[name] - c["p_forearm_anchor"][name]))
    print(f"max joint anchor error vs published MJCF: {worst:.3e} m")
    assert worst < ANCHOR_TOL


def test_axes_match_published_model(pin_model, ref):
    data = pin_model.createData()
    local = {n: joint_axis(pin_model, pin_model.getJointId(n)) for n in JOINT_NAMES}
    worst = 0.0
    for c in ref["configurations"]:
        pin.forwardKinematics(pin_model, data, pin_q(pin_model, c["q"]))
        for name in JOINT_NAMES:
            world = data.oMi[pin_model.getJointId(name)].rotation @ local[name]
            worst = max(worst, np.linalg.norm(world - c["axis_forearm"][name]))
    print(f"max joint axis error vs published MJCF: {worst:.3e}")
    assert worst < 1e-6


def joint_axis(model: pin.Model, jid: int) -> np.ndarray:
    """Unit rotation axis of a revolute joint in its own frame (from the motion subspace)."""
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    J = pin.getJointJacobian(model, data, jid, pin.LOCAL)
    return J[3:, model.joints[jid].idx_v].copy()


def test_tips_match_published_pad_centres(pin_model, ref):
    data = pin_model.createData()
    worst = 0.0
    for c in ref["configurations"]:
        pin.forwardKinematics(pin_model, data, pin_q(pin_model, c["q"]))
        pin.updateFramePlacements(pin_model, data)
        for f in FINGERS:
            p = data.oMf[pin_model.getFrameId(f"rh_{f}tip")].translation
            worst = max(worst, np.linalg.norm(p - c["p_forearm_pad_centre"][f]))
    print(f"max tip frame error vs published distal pad centre: {worst:.3e} m")
    assert worst < ANCHOR_TOL


# (c) ------------------------------------------------------------------------------------------


def test_mujoco_import_agrees_with_pinocchio(pin_model, mj_model, ref):
    assert sorted(mj_model.joint(i).name for i in range(mj_model.njnt)) == sorted(JOINT_NAMES)
    mj_data = mujoco.MjData(mj_model)
    pin_data = pin_model.createData()
    forearm = mj_model.body("rh_forearm").id
    worst = 0.0
    for c in ref["configurations"]:
        for name, value in c["q"].items():
            mj_data.qpos[mj_model.jnt_qposadr[mj_model.joint(name).id]] = value
        mujoco.mj_kinematics(mj_model, mj_data)
        R = mj_data.xmat[forearm].reshape(3, 3)
        mine = pin_anchors(pin_model, pin_data, c["q"])
        for name in JOINT_NAMES:
            p_mj = (mj_data.xanchor[mj_model.joint(name).id] - mj_data.xpos[forearm]) @ R
            worst = max(worst, np.linalg.norm(p_mj - mine[name]))
    print(f"max joint anchor difference MuJoCo vs Pinocchio: {worst:.3e} m")
    assert worst < CROSS_TOL


def test_mujoco_limits_and_tips(mj_model, ref):
    for name in JOINT_NAMES:
        j = mj_model.joint(name).id
        assert mj_model.jnt_limited[j]
        np.testing.assert_allclose(mj_model.jnt_range[j], ref["joints"][name]["range"], atol=1e-12)
    for f in FINGERS:
        body = mj_model.body(f"rh_{f}tip").id  # kept as a body: fusestatic="false" in the URDF
        spheres = [
            g
            for g in range(mj_model.ngeom)
            if mj_model.geom_bodyid[g] == body
            and mj_model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        ]
        assert len(spheres) == 1
        radius = ref["capsules"][f"robot0:C_{f}distal"]["radius"]
        assert mj_model.geom_size[spheres[0]][0] == pytest.approx(radius)


# (d) ------------------------------------------------------------------------------------------


def test_inertias_valid(pin_model, ref):
    root = ET.parse(URDF).getroot()
    for link in root.findall("link"):
        inertial = link.find("inertial")
        name = link.get("name")
        if inertial is None:
            assert name.endswith("tip"), f"{name} has no inertial"
            continue
        mass = float(inertial.find("mass").get("value"))
        mjcf = "robot0:" + name.removeprefix("rh_")
        assert mass == pytest.approx(ref["bodies"][mjcf]["mass"]), name
        a = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        inertia = np.array(
            [
                [a["ixx"], a["ixy"], a["ixz"]],
                [a["ixy"], a["iyy"], a["iyz"]],
                [a["ixz"], a["iyz"], a["izz"]],
            ]
        )
        check_inertia(name, mass, inertia)
    for jid in range(1, pin_model.njoints):
        inertia = pin_model.inertias[jid]
        check_inertia(pin_model.names[jid], inertia.mass, inertia.inertia)


def check_inertia(name: str, mass: float, inertia: np.ndarray) -> None:
    assert mass > 0, name
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-15, err_msg=name)
    p = np.linalg.eigvalsh(inertia)
    assert p.min() > 0, f"{name}: principal moments {p}"
    assert p[0] + p[1] >= p[2] * (1 - 1e-9), f"{name}: triangle inequality fails for {p}"


# (e) ------------------------------------------------------------------------------------------


def test_tip_frames_carry_their_sphere(pin_model, pin_collision, ref):
    """Each tip frame exists, and one sphere of the distal capsule's radius sits at its origin."""
    for f in FINGERS:
        name = f"rh_{f}tip"
        assert pin_model.existFrame(name), f"frame {name} missing"
        frame = pin_model.frames[pin_model.getFrameId(name)]
        on_tip = [
            g for g in pin_collision.geometryObjects if g.parentFrame == pin_model.getFrameId(name)
        ]
        assert [type(g.geometry).__name__ for g in on_tip] == ["Sphere"], name
        sphere = on_tip[0]
        radius = ref["capsules"][f"robot0:C_{f}distal"]["radius"]
        assert sphere.geometry.radius == pytest.approx(radius), name
        # geometry placements are relative to the parent joint, like frame placements
        assert sphere.parentJoint == frame.parentJoint
        assert sphere.placement.isApprox(frame.placement, 1e-12), name


def test_collision_capsules_match_published(pin_model, pin_collision, ref):
    by_link: dict[str, list] = {}
    for g in pin_collision.geometryObjects:
        by_link.setdefault(pin_model.frames[g.parentFrame].name, []).append(g.geometry)
    for geom_name, cap in ref["capsules"].items():
        link = link_of(cap["body"])
        caps = [g for g in by_link.get(link, []) if type(g).__name__ == "Capsule"]
        assert len(caps) == 1, f"{link}: expected one capsule for {geom_name}, got {caps}"
        assert caps[0].radius == pytest.approx(cap["radius"]), geom_name
        assert caps[0].halfLength == pytest.approx(cap["half_length"]), geom_name
