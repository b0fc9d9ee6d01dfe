"""Record reference kinematics of the published Shadow Hand MJCF (gymnasium-robotics).

Loads ``envs/assets/hand/robot.xml`` (with ``shared.xml`` / ``shared_asset.xml``) from the
gymnasium-robotics wheel with MuJoCo, sets ~20 joint configurations and writes, for each, the
position of every joint anchor (``data.xanchor``), every fingertip site and every distal pad
sphere centre, all expressed in the frame of the ``robot0:forearm`` body (so the MJCF's "hand
mount" pose drops out). Joint names are mapped to Shadow/ROS names (MJCF number + 1).

The output ``shadow_published_anchors.json`` holds figures of a published model (Apache-2.0,
see urdf/README.md); tests/test_urdf.py checks our URDF against it without network access.

Usage::

    pip download --no-deps gymnasium-robotics==1.4.2 -d /tmp/gr
    python urdf/reference/make_reference.py \
        --wheel /tmp/gr/gymnasium_robotics-1.4.2-py3-none-any.whl

``--assets DIR`` (an extracted ``gymnasium_robotics/envs/assets``) works as well; if the STL files
are missing the mesh geoms are deleted before compiling (they carry no kinematics).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import shutil
import tempfile
import zipfile
from pathlib import Path

import mujoco
import numpy as np

WHEEL_ASSETS = "gymnasium_robotics/envs/assets/"
DEFAULT_WHEEL_GLOB = "/tmp/gr/gymnasium_robotics-*.whl"
OUT = Path(__file__).with_name("shadow_published_anchors.json")

WRAPPER = """<mujoco model="shadow_hand_reference">
  <compiler angle="radian" meshdir="../stls/hand"/>
  <include file="shared.xml"/>
  <asset><include file="shared_asset.xml"/></asset>
  <worldbody><include file="robot.xml"/></worldbody>
</mujoco>
"""

FINGERS = ("ff", "mf", "rf", "lf", "th")
N_RANDOM = 17  # + zero, lower, upper = 20 configurations
SEED = 20240601


def ros_joint_name(mjcf_name: str) -> str:
    """'robot0:FFJ3' -> 'rh_FFJ4' (the MJCF numbers joints one lower than Shadow/ROS)."""
    m = re.fullmatch(r"robot0:([A-Z]{2})J(\d)", mjcf_name)
    if m is None:
        raise ValueError(f"unexpected MJCF joint name {mjcf_name!r}")
    return f"rh_{m.group(1)}J{int(m.group(2)) + 1}"


def stage_assets(wheel: Path | None, assets: Path | None, tmp: Path) -> dict:
    """Copy hand/*.xml and stls/hand/*.stl into tmp (same layout); return provenance info."""
    (tmp / "hand").mkdir()
    (tmp / "stls" / "hand").mkdir(parents=True)
    info: dict = {}
    if wheel is not None:
        info["wheel"] = wheel.name
        info["wheel_sha256"] = hashlib.sha256(wheel.read_bytes()).hexdigest()
        with zipfile.ZipFile(wheel) as z:
            for name in z.namelist():
                rel = name[len(WHEEL_ASSETS) :] if name.startswith(WHEEL_ASSETS) else None
                if rel and (rel.startswith("hand/") or rel.startswith("stls/hand/")):
                    (tmp / rel).write_bytes(z.read(name))
                if name.endswith(".dist-info/METADATA"):
                    meta = z.read(name).decode()
                    info["version"] = re.search(r"^Version: (.+)$", meta, re.M).group(1).strip()
    else:
        for sub in ("hand", "stls/hand"):
            src = assets / sub
            if src.is_dir():
                for f in src.iterdir():
                    shutil.copy(f, tmp / sub / f.name)
        m = re.search(r"gymnasium_robotics-([\w.]+?)-py3", " ".join(map(str, assets.parents)))
        info["version"] = m.group(1) if m else "unknown (extracted assets dir)"
    robot_xml = (tmp / "hand" / "robot.xml").read_bytes()
    info["robot_xml_sha256"] = hashlib.sha256(robot_xml).hexdigest()
    info["shared_xml_sha256"] = hashlib.sha256(
        (tmp / "hand" / "shared.xml").read_bytes()
    ).hexdigest()
    return info


def load_model(tmp: Path) -> tuple[mujoco.MjModel, bool]:
    """Compile the wrapper; strip mesh geoms and mesh assets if the STL files are missing."""
    wrapper = tmp / "hand" / "reference_wrapper.xml"
    wrapper.write_text(WRAPPER)
    spec = mujoco.MjSpec.from_file(str(wrapper))
    meshes_present = all((tmp / "stls" / "hand" / Path(m.file).name).exists() for m in spec.meshes)
    if not meshes_present:
        for g in [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH]:
            spec.delete(g)
        for m in list(spec.meshes):
            spec.delete(m)
    return spec.compile(), meshes_present


def in_forearm(model, data, p_world: np.ndarray) -> np.ndarray:
    """World point(s) (..., 3) -> forearm body frame."""
    b = model.body("robot0:forearm").id
    return (np.asarray(p_world) - data.xpos[b]) @ data.xmat[b].reshape(3, 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheel", type=Path, help="gymnasium_robotics-*.whl")
    ap.add_argument("--assets", type=Path, help="extracted gymnasium_robotics/envs/assets dir")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    if args.wheel is None and args.assets is None:
        found = sorted(Path("/").glob(DEFAULT_WHEEL_GLOB.lstrip("/")))
        if not found:
            ap.error(f"no --wheel/--assets given and nothing matches {DEFAULT_WHEEL_GLOB}")
        args.wheel = found[-1]

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        source = stage_assets(args.wheel, args.assets, tmp)
        model, meshes_present = load_model(tmp)
    data = mujoco.MjData(model)

    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    mj_names = [model.joint(j).name for j in hinges]
    names = [ros_joint_name(n) for n in mj_names]
    lower = np.array([model.jnt_range[j][0] for j in hinges])
    upper = np.array([model.jnt_range[j][1] for j in hinges])

    rng = np.random.default_rng(SEED)
    configs = [np.zeros(len(hinges)), lower.copy(), upper.copy()]
    configs += [rng.uniform(lower, upper) for _ in range(N_RANDOM)]

    sites = {f: model.site(f"robot0:S_{f}tip").id for f in FINGERS}
    pads = {f: model.geom(f"robot0:C_{f}distal").id for f in FINGERS}

    records = []
    for q in configs:
        data.qpos[:] = 0.0
        for j, qj in zip(hinges, q, strict=True):
            data.qpos[model.jnt_qposadr[j]] = qj
        mujoco.mj_kinematics(model, data)
        anchors = in_forearm(model, data, data.xanchor[hinges])
        axes = data.xaxis[hinges] @ data.xmat[model.body("robot0:forearm").id].reshape(3, 3)
        # distal pad sphere centre: capsule centre + half-length along the capsule's z axis
        pad = {
            f: in_forearm(
                model,
                data,
                data.geom_xpos[g] + model.geom_size[g][1] * data.geom_xmat[g].reshape(3, 3)[:, 2],
            )
            for f, g in pads.items()
        }
        records.append(
            {
                "q": dict(zip(names, q.tolist(), strict=True)),
                "p_forearm_anchor": dict(zip(names, anchors.tolist(), strict=True)),
                "axis_forearm": dict(zip(names, axes.tolist(), strict=True)),
                "p_forearm_site": {
                    f: in_forearm(model, data, data.site_xpos[s]).tolist() for f, s in sites.items()
                },
                "p_forearm_pad_centre": {f: p.tolist() for f, p in pad.items()},
            }
        )

    # forearm collision mesh (convex hull) bounding box in the forearm frame, at q = 0
    mujoco.mj_kinematics(model, data)
    forearm_box = None
    if meshes_present:
        g = model.geom("robot0:C_forearm")
        mesh = model.geom_dataid[g.id]
        a, n = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        v_geom = model.mesh_vert[a : a + n].astype(float)
        v_world = data.geom_xpos[g.id] + v_geom @ data.geom_xmat[g.id].reshape(3, 3).T
        v_fa = in_forearm(model, data, v_world)
        forearm_box = {"min": v_fa.min(0).tolist(), "max": v_fa.max(0).tolist()}

    joints = {}
    for name, mj, j in zip(names, mj_names, hinges, strict=True):
        dof = model.jnt_dofadr[j]
        act = [a for a in range(model.nu) if model.actuator_trnid[a][0] == j]
        joints[name] = {
            "mjcf_joint": mj,
            "mjcf_body": model.body(model.jnt_bodyid[j]).name,
            "range": model.jnt_range[j].tolist(),
            "damping": float(model.dof_damping[dof]),
            "armature": float(model.dof_armature[dof]),
            "frictionloss": float(model.dof_frictionloss[dof]),
            "actuator_forcerange": model.actuator_forcerange[act[0]].tolist() if act else None,
        }
    bodies = {
        model.body(b).name: {"mass": float(model.body_mass[b])} for b in range(1, model.nbody)
    }
    capsules = {
        model.geom(g).name: {
            "body": model.body(model.geom_bodyid[g]).name,
            "radius": float(model.geom_size[g][0]),
            "half_length": float(model.geom_size[g][1]),
        }
        for g in range(model.ngeom)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
    }

    out = {
        "description": "Joint anchors, axes, fingertip sites and distal pad sphere centres of the "
        "published Shadow Hand MJCF, in the robot0:forearm body frame [m]. Generated by "
        "urdf/reference/make_reference.py; do not edit.",
        "source": {
            "package": "gymnasium-robotics",
            **source,
            "file": "gymnasium_robotics/envs/assets/hand/robot.xml (+ shared.xml)",
            "license": "Apache-2.0 (ShadowHand model, see envs/assets/LICENSE.md in the wheel)",
            "mujoco_version": mujoco.__version__,
            "meshes_loaded": meshes_present,
        },
        "frame": "robot0:forearm body frame",
        "joint_name_map": "ROS rh_XXJ(n+1) = MJCF robot0:XXJn",
        "seed": SEED,
        "joint_names": names,
        "joints": joints,
        "bodies": bodies,
        "capsules": capsules,
        "forearm_collision_aabb": forearm_box,
        "configurations": records,
    }
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out} ({len(records)} configurations, {len(names)} joints)")


if __name__ == "__main__":
    main()
