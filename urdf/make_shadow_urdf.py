"""Emit urdf/shadow_hand.urdf (right Shadow Dexterous Hand) from a table of figures.

The figures below are transcribed by hand from the published MJCF of the ShadowHand in the
gymnasium-robotics wheel (1.4.2): ``gymnasium_robotics/envs/assets/hand/robot.xml`` and
``shared.xml`` (Apache-2.0). The table, the tree layout, the link/joint naming (Shadow/ROS
``rh_*``), the collision primitives and the fingertip links are our own writing; see
urdf/README.md for the derivation of every figure and tests/test_urdf.py for the check against
the published kinematics (urdf/reference/shadow_published_anchors.json).

Run ``python urdf/make_shadow_urdf.py`` to rewrite urdf/shadow_hand.urdf; the committed URDF is
what every consumer loads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

OUT = Path(__file__).with_name("shadow_hand.urdf")

WRIST_DAMPING = 0.5  # [N m s/rad] robot.xml WRJ1/WRJ0 damping
FINGER_DAMPING = 0.1  # [N m s/rad] shared.xml robot0:asset_class joint damping
FRICTIONLOSS = 0.001  # [N m] shared.xml robot0:asset_class joint frictionloss
VELOCITY = 2.0  # [rad/s] our choice: the MJCF gives no joint velocity limit


@dataclass(frozen=True)
class Inertial:
    """MJCF <inertial>: mass [kg], com pos [m], principal-axes quat (w x y z), diaginertia."""

    mass: float
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    diag: tuple[float, float, float] = (1e-5, 1e-5, 1e-5)


@dataclass(frozen=True)
class Geom:
    """A collision primitive in its link frame. kind: 'capsule' | 'box' | 'sphere'.

    capsule: size = (radius, half_length) along local z (MJCF convention); box: size = MJCF
    half-extents; sphere: size = (radius,).
    """

    name: str
    kind: str
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Joint:
    """Revolute joint: name, origin in the parent link frame, axis, range [rad]; effort [N m]."""

    name: str
    xyz: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    effort: float
    damping: float = FINGER_DAMPING
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Link:
    name: str
    parent: str | None
    joint: Joint | None
    inertial: Inertial | None
    geoms: tuple[Geom, ...] = field(default_factory=tuple)
    fixed_xyz: tuple[float, float, float] | None = None  # for fixed (tip) links
    note: str = ""


# ---------------------------------------------------------------------------------------------
# Figures from robot.xml. MJCF body pos -> joint origin xyz (every MJCF hinge has pos="0 0 0", so
# the joint frame is the body frame); MJCF body rotation -> origin rpy (only thbase carries one:
# axisangle="0 1 0 0.785" = rpy (0, 0.785, 0)). Joint numbers: ROS = MJCF + 1.
# Effort = |forcerange| of the MJCF position actuator on that joint (robot.xml <actuator>).
# ---------------------------------------------------------------------------------------------

KNUCKLE = Inertial(0.008, (0, 0, 0), (0.52, 0.854, 0.006, -0.003))
PROXIMAL = Inertial(0.014, (0, 0, 0.023), (0.707, -0.004, 0.004, 0.707))
DISTAL = Inertial(0.01, (0, 0, 0.015), (0.707, -0.003, 0.003, 0.707))

# capsules (radius, half-length) and their centres on the link z axis, robot.xml C_* geoms
PROXIMAL_CAPSULE = ((0.01, 0.0225), 0.0225)
MIDDLE_CAPSULE = ((0.00805, 0.0125), 0.0125)
DISTAL_CAPSULE = ((0.00705, 0.012), 0.012)
TH_PROXIMAL_CAPSULE = ((0.013, 0.019), 0.019)
TH_MIDDLE_CAPSULE = ((0.011, 0.016), 0.016)
TH_DISTAL_CAPSULE = ((0.00918, 0.013), 0.013)

# knuckle positions in the palm frame: robot.xml bodies ffknuckle, mfknuckle, rfknuckle
KNUCKLE_XYZ = {"ff": (0.033, 0, 0.095), "mf": (0.011, 0, 0.099), "rf": (-0.011, 0, 0.095)}
# middle-phalanx com z differs: ffmiddle 0.011, mf/rf/lfmiddle 0.012 (robot.xml)
MIDDLE_COM_Z = {"ff": 0.011, "mf": 0.012, "rf": 0.012, "lf": 0.012}

# LFJ5 (MJCF LFJ4) axis "0.571 0 0.821" is not unit length (|a| = 1.000041); MuJoCo normalises
# it, so do we.
_n = math.hypot(0.571, 0.821)
LF_METACARPAL_AXIS = (0.571 / _n, 0.0, 0.821 / _n)


def capsule(name: str, spec) -> Geom:
    (radius, half_length), z = spec
    return Geom(name, "capsule", (radius, half_length), (0, 0, z))


def tip_link(finger: str, distal_capsule) -> Link:
    """Fingertip link at the centre of the distal capsule's end sphere (centre z + half-length)."""
    (radius, half_length), z = distal_capsule
    centre = round(z + half_length, 9)
    return Link(
        f"rh_{finger}tip",
        f"rh_{finger}distal",
        None,
        None,
        (Geom(f"rh_{finger}tip_sphere", "sphere", (radius,)),),
        fixed_xyz=(0, 0, centre),
        note=f"centre of the distal pad sphere, radius {radius} m",
    )


def finger_chain(f: str, parent: str, knuckle_xyz) -> list[Link]:
    """Knuckle (J4, abduction about y), proximal (J3), middle (J2), distal (J1): flexion about x."""
    F = f.upper()
    return [
        Link(
            f"rh_{f}knuckle",
            parent,
            Joint(f"rh_{F}J4", knuckle_xyz, (0, 1, 0), -0.349, 0.349, 0.9),
            KNUCKLE,
        ),
        Link(
            f"rh_{f}proximal",
            f"rh_{f}knuckle",
            Joint(f"rh_{F}J3", (0, 0, 0), (1, 0, 0), 0.0, 1.571, 0.9),
            PROXIMAL,
            (capsule(f"rh_{f}proximal_capsule", PROXIMAL_CAPSULE),),
        ),
        Link(
            f"rh_{f}middle",
            f"rh_{f}proximal",
            Joint(f"rh_{F}J2", (0, 0, 0.045), (1, 0, 0), 0.0, 1.571, 0.7245),
            Inertial(0.012, (0, 0, MIDDLE_COM_Z[f]), (0.707, 0, 0, 0.707)),
            (capsule(f"rh_{f}middle_capsule", MIDDLE_CAPSULE),),
        ),
        Link(
            f"rh_{f}distal",
            f"rh_{f}middle",
            # J1 has no own actuator in the MJCF (tendon-coupled to J2); effort of the J2 actuator
            Joint(f"rh_{F}J1", (0, 0, 0.025), (1, 0, 0), 0.0, 1.571, 0.7245),
            DISTAL,
            (capsule(f"rh_{f}distal_capsule", DISTAL_CAPSULE),),
        ),
        tip_link(f, DISTAL_CAPSULE),
    ]


def build_links() -> list[Link]:
    links = [
        Link(
            "rh_forearm",
            None,
            None,
            Inertial(4.0, (0.001, -0.002, 0.29), (0.982, -0.016, 0, -0.188), (0.01, 0.01, 0.0075)),
            # the MJCF collides the forearm with a convex mesh (forearm_electric_cvx.stl); we use
            # its bounding box in the forearm frame (shadow_published_anchors.json:
            # forearm_collision_aabb), cut at z = 0.235 below the tapered wrist end so that it
            # cannot touch the palm boxes (palm1 starts at z = 0.265)
            (Geom("rh_forearm_box", "box", (0.0676, 0.0676, 0.0975), (0, 0.01, 0.1375)),),
        ),
        Link(
            "rh_wrist",
            "rh_forearm",
            Joint("rh_WRJ2", (0, 0, 0.256), (0, 1, 0), -0.489, 0.14, 4.785, WRIST_DAMPING),
            Inertial(0.3, (0.003, 0, 0.016), (0.504, 0.496, 0.495, 0.504), (0.001, 0.001, 0.001)),
            # C_wrist: capsule quat "0.707 0.707 0 0" = 90 deg about x, i.e. along the y axis
            (Geom("rh_wrist_capsule", "capsule", (0.015, 0.01), rpy=(math.pi / 2, 0, 0)),),
        ),
        Link(
            "rh_palm",
            "rh_wrist",
            Joint("rh_WRJ1", (0, 0, 0.034), (1, 0, 0), -0.698, 0.489, 2.175, WRIST_DAMPING),
            Inertial(0.3, (0.006, 0, 0.036), (0.716, 0.044, 0.075, 0.693), (0.001, 0.001, 0.001)),
            (
                Geom("rh_palm_box0", "box", (0.032, 0.0111, 0.049), (0.011, 0, 0.038)),
                Geom("rh_palm_box1", "box", (0.011, 0.0111, 0.025), (-0.032, 0, 0.014)),
            ),
        ),
    ]
    for f in ("ff", "mf", "rf"):
        links += finger_chain(f, "rh_palm", KNUCKLE_XYZ[f])
    links.append(
        Link(
            "rh_lfmetacarpal",
            "rh_palm",
            Joint("rh_LFJ5", (-0.017, 0, 0.044), LF_METACARPAL_AXIS, 0.0, 0.785, 0.9),
            Inertial(0.075, (-0.014, 0.001, 0.014), (0.709, -0.092, -0.063, 0.696)),
            (Geom("rh_lfmetacarpal_box", "box", (0.0095, 0.0111, 0.025), (-0.0165, 0, 0.01)),),
        )
    )
    links += finger_chain("lf", "rh_lfmetacarpal", (-0.017, 0, 0.044))
    links += [
        Link(
            "rh_thbase",
            "rh_palm",
            # thbase: pos "0.034 -0.009 0.029" axisangle "0 1 0 0.785"; THJ5 axis is -z
            Joint(
                "rh_THJ5",
                (0.034, -0.009, 0.029),
                (0, 0, -1),
                -1.047,
                1.047,
                2.3722,
                rpy=(0, 0.785, 0),
            ),
            Inertial(0.01),
        ),
        Link(
            "rh_thproximal",
            "rh_thbase",
            Joint("rh_THJ4", (0, 0, 0), (1, 0, 0), 0.0, 1.222, 1.45),
            Inertial(0.016, (0, 0, 0.017), (0.982, 0, 0.001, 0.191)),
            (capsule("rh_thproximal_capsule", TH_PROXIMAL_CAPSULE),),
        ),
        Link(
            "rh_thhub",
            "rh_thproximal",
            Joint("rh_THJ3", (0, 0, 0.038), (1, 0, 0), -0.209, 0.209, 0.99),
            Inertial(0.002),
        ),
        Link(
            "rh_thmiddle",
            "rh_thhub",
            Joint("rh_THJ2", (0, 0, 0), (0, 1, 0), -0.524, 0.524, 0.99),
            Inertial(0.016, (0, 0, 0.016), (1, -0.001, -0.007, 0.003)),
            (capsule("rh_thmiddle_capsule", TH_MIDDLE_CAPSULE),),
        ),
        Link(
            "rh_thdistal",
            "rh_thmiddle",
            Joint("rh_THJ1", (0, 0, 0.032), (0, 1, 0), -1.571, 0.0, 0.81),
            Inertial(0.016, (0, 0, 0.016), (0.999, -0.005, -0.047, 0.005)),
            (capsule("rh_thdistal_capsule", TH_DISTAL_CAPSULE),),
        ),
        tip_link("th", TH_DISTAL_CAPSULE),
    ]
    return links


# ---------------------------------------------------------------------------------------------
# URDF writing
# ---------------------------------------------------------------------------------------------


def fmt(*values: float) -> str:
    return " ".join(f"{v:.12g}" if abs(v) > 1e-15 else "0" for v in values)


def quat_to_rpy(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Unit quaternion (normalised here, as MuJoCo does) -> URDF rpy (fixed-axis X, Y, Z)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def geometry_xml(g: Geom) -> str:
    if g.kind == "capsule":
        # urdfdom (Pinocchio) rejects <capsule>; a cylinder of the capsule's straight part,
        # declared a capsule to Pinocchio in <collision_checking> (see README)
        return f'<cylinder radius="{fmt(g.size[0])}" length="{fmt(2 * g.size[1])}"/>'
    if g.kind == "box":
        return f'<box size="{fmt(*(2 * s for s in g.size))}"/>'
    if g.kind == "sphere":
        return f'<sphere radius="{fmt(g.size[0])}"/>'
    raise ValueError(f"unknown geom kind {g.kind!r}; valid: capsule, box, sphere")


def link_xml(link: Link) -> list[str]:
    out = [f'  <link name="{link.name}">']
    if link.note:
        out.append(f"    <!-- {link.note} -->")
    if link.inertial is not None:
        i = link.inertial
        out += [
            "    <inertial>",
            f'      <origin xyz="{fmt(*i.pos)}" rpy="{fmt(*quat_to_rpy(*i.quat))}"/>',
            f'      <mass value="{fmt(i.mass)}"/>',
            f'      <inertia ixx="{fmt(i.diag[0])}" ixy="0" ixz="0" iyy="{fmt(i.diag[1])}" '
            f'iyz="0" izz="{fmt(i.diag[2])}"/>',
            "    </inertial>",
        ]
    for tag in ("visual", "collision"):
        for g in link.geoms:
            name = g.name if tag == "collision" else f"{g.name}_visual"
            out += [
                f'    <{tag} name="{name}">',
                f'      <origin xyz="{fmt(*g.xyz)}" rpy="{fmt(*g.rpy)}"/>',
                f"      <geometry>{geometry_xml(g)}</geometry>",
                f"    </{tag}>",
            ]
    capsules = [g.name for g in link.geoms if g.kind == "capsule"]
    if capsules:
        out.append("    <collision_checking>")
        for name in capsules:
            out += [f'      <capsule name="{name}"/>', f'      <capsule name="{name}_visual"/>']
        out.append("    </collision_checking>")
    out.append("  </link>")
    return out


def joint_xml(link: Link) -> list[str]:
    if link.joint is None:
        return [
            f'  <joint name="{link.name}_joint" type="fixed">',
            f'    <parent link="{link.parent}"/>',
            f'    <child link="{link.name}"/>',
            f'    <origin xyz="{fmt(*link.fixed_xyz)}" rpy="0 0 0"/>',
            "  </joint>",
        ]
    j = link.joint
    return [
        f'  <joint name="{j.name}" type="revolute">',
        f'    <parent link="{link.parent}"/>',
        f'    <child link="{link.name}"/>',
        f'    <origin xyz="{fmt(*j.xyz)}" rpy="{fmt(*j.rpy)}"/>',
        f'    <axis xyz="{fmt(*j.axis)}"/>',
        f'    <limit lower="{fmt(j.lower)}" upper="{fmt(j.upper)}" effort="{fmt(j.effort)}" '
        f'velocity="{fmt(VELOCITY)}"/>',
        f'    <dynamics damping="{fmt(j.damping)}" friction="{fmt(FRICTIONLOSS)}"/>',
        "  </joint>",
    ]


HEADER = """<?xml version="1.0"?>
<!--
  Right Shadow Dexterous Hand for handctl. Written by the handctl authors (generated by
  urdf/make_shadow_urdf.py); figures (link offsets, joint axes, limits, masses, capsule sizes)
  from the ShadowHand MJCF of gymnasium-robotics 1.4.2 (envs/assets/hand/robot.xml, Apache-2.0).
  Derivation of every figure: urdf/README.md. Units SI [m, rad, kg, N m].

  Root link rh_forearm = MJCF body robot0:forearm. The MJCF's "hand mount" is not part of the
  hand: the mounting pose is a parameter of the plant.

  Collision primitives: capsules are written as <cylinder> (radius, length = straight part) and
  declared capsules to Pinocchio in each link's <collision_checking>; a MuJoCo importer must
  turn every <cylinder> of this file into a capsule of the same radius and half-length
  (MuJoCo reads <cylinder> as a cylinder). Boxes and spheres are meant as written.

  Coupling: the real hand couples J1 and J2 of FF/MF/RF/LF (one actuator, tendon). All 24
  joints are modelled here as independent revolute joints, deliberately without <mimic>; a
  coupled mode is a property of the hand description in handctl (a map q = C q_actuated), not
  of this file. See urdf/README.md "Coupled mode".
-->
<robot name="shadow_hand_right">
  <!-- read by MuJoCo's URDF importer only: keep the fixed tip links as bodies, take the
       inertials as written (no inertia from geoms for the massless tip links) -->
  <mujoco>
    <compiler fusestatic="false" discardvisual="true" inertiafromgeom="false"/>
  </mujoco>
"""


def render(links: list[Link]) -> str:
    lines = [HEADER.rstrip("\n")]
    for link in links:
        lines.append("")
        lines += link_xml(link)
        if link.parent is not None:
            lines += joint_xml(link)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def main() -> None:
    OUT.write_text(render(build_links()))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
