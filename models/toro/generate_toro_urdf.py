"""Writes ``toro.urdf``: a TORO-like humanoid authored for teleop-drake.

No official model of DLR's TORO is public. Every number below comes from the
table in the project's ``shared/reference/toro-data.md`` (public descriptions of
the robot); where a figure is only inferred, the comment written into the URDF
says so. The published totals are kept exact: 25 actuated joints, 76.4 kg,
1.74 m from the soles to the top of the head with the legs straight.

Run from the repository root::

    python models/toro/generate_toro_urdf.py

A test (``tests/test_model.py``) fails when the committed ``toro.urdf`` differs
from what this script writes, so edit the numbers here, not in the URDF.

Frames (all links): x forward, y to the robot's left, z up, at the zero
configuration (legs straight, arms hanging). Right/left parts are mirror images
in y; roll (x) and yaw (z) axes are kept identical on both sides, so mirrored
motions have opposite roll and yaw angles and equal pitch angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

TOTAL_MASS_KG = 76.4  # published (IROS 2018 paper), hands included.

# Segment masses, "about", from toro-data.md; scaled below so that the total is
# exactly TOTAL_MASS_KG. The split inside a leg or an arm between the small
# joint links is inferred (drive housings of about 1.5 kg).
NOMINAL_MASS_KG = {
    "pelvis": 5.6,  # published estimate
    "torso": 19.3 + 2.0,  # trunk 19.3 kg + head and neck 2 kg (neck joints not used)
    # leg: thigh 5, shank 5.7, foot 1.4 (published estimates); hip and ankle
    # drive links take the rest of the leg's 15.4 kg (inferred).
    "hip_roll_link": 1.5,
    "hip_pitch_link": 1.5,
    "thigh": 5.0,
    "shank": 5.7,
    "ankle_roll_link": 0.3,
    "foot": 1.4,
    # arm: 9.1 kg in all (published estimate); split inferred.
    "shoulder_pitch_link": 1.5,
    "shoulder_roll_link": 1.5,
    "upper_arm": 2.5,
    "forearm": 2.0,
    "wrist_link": 0.8,
    "hand": 0.8,
}

# Geometry (m), from toro-data.md ("approximate" there).
HIP_LATERAL = 0.10
HIP_BELOW_PELVIS = 0.125
THIGH_LENGTH = 0.40
SHANK_LENGTH = 0.40
SOLE_BELOW_ANKLE = 0.10
SOLE_LENGTH = 0.20
SOLE_WIDTH = 0.10
SOLE_FORWARD_OF_ANKLE = 0.02  # inferred: the ankle sits slightly behind mid-sole
WAIST_ABOVE_PELVIS = 0.10  # inferred
SHOULDER_LATERAL = 0.26
SHOULDER_ABOVE_WAIST = 0.35
SHOULDER_AXIS_TILT_RAD = math.radians(30.0)
UPPER_ARM_LENGTH = 0.31
FOREARM_LENGTH = 0.31
WRIST_TO_HAND = 0.06
STANDING_HEIGHT = 1.74  # published; the head's top is placed to match it.
CONTACT_SPHERE_RADIUS = 0.002  # the sole's corner contact points

# Stiffness of the point contact model (N/m) and its dissipation. With 8
# corner points carrying 750 N, 1e6 N/m gives about 0.1 mm of penetration.
POINT_CONTACT_STIFFNESS = 1.0e6
HUNT_CROSSLEY_DISSIPATION = 20.0  # s/m
RELAXATION_TIME = 0.002  # s, used by SAP's linear dissipation model
FRICTION = 1.0  # mu = 1, as in the paper's setup

GEAR_RATIO = 100.0  # inferred: harmonic drives of about 100:1 in DLR's joints


@dataclass
class JointSpec:
    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float  # rad
    upper: float  # rad
    velocity: float  # rad/s
    effort: float  # N m
    rotor_inertia: float  # kg m^2 on the motor side; reflected = this * ratio^2
    note: str


@dataclass
class LinkSpec:
    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]  # principal moments about the CoM
    visuals: list[str] = field(default_factory=list)
    collisions: list[str] = field(default_factory=list)
    note: str = ""


def box_inertia(m: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    return (
        m * (sy**2 + sz**2) / 12.0,
        m * (sx**2 + sz**2) / 12.0,
        m * (sx**2 + sy**2) / 12.0,
    )


def cylinder_inertia(m: float, r: float, length: float) -> tuple[float, float, float]:
    """Solid cylinder along z."""
    ixx = m * (3 * r**2 + length**2) / 12.0
    return (ixx, ixx, m * r**2 / 2.0)


def fmt(v: float) -> str:
    s = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def xyz_str(v) -> str:
    return " ".join(fmt(x) for x in v)


def proximity() -> str:
    return (
        "<drake:proximity_properties>"
        f'<drake:point_contact_stiffness value="{fmt(POINT_CONTACT_STIFFNESS)}"/>'
        f'<drake:hunt_crossley_dissipation value="{fmt(HUNT_CROSSLEY_DISSIPATION)}"/>'
        f'<drake:relaxation_time value="{fmt(RELAXATION_TIME)}"/>'
        f'<drake:mu_dynamic value="{fmt(FRICTION)}"/>'
        f'<drake:mu_static value="{fmt(FRICTION)}"/>'
        "</drake:proximity_properties>"
    )


def visual(name: str, xyz, geometry: str, material: str, rpy=(0, 0, 0)) -> str:
    return (
        f'<visual name="{name}"><origin xyz="{xyz_str(xyz)}" rpy="{xyz_str(rpy)}"/>'
        f'<geometry>{geometry}</geometry><material name="{material}"/></visual>'
    )


def collision(name: str, xyz, geometry: str, rpy=(0, 0, 0)) -> str:
    return (
        f'<collision name="{name}"><origin xyz="{xyz_str(xyz)}" rpy="{xyz_str(rpy)}"/>'
        f"<geometry>{geometry}</geometry>{proximity()}</collision>"
    )


def box(sx, sy, sz) -> str:
    return f'<box size="{fmt(sx)} {fmt(sy)} {fmt(sz)}"/>'


def sphere(r) -> str:
    return f'<sphere radius="{fmt(r)}"/>'


def cylinder(r, length) -> str:
    return f'<cylinder radius="{fmt(r)}" length="{fmt(length)}"/>'


def capsule(r, length) -> str:
    return f'<capsule radius="{fmt(r)}" length="{fmt(length)}"/>'


def build() -> tuple[list[LinkSpec], list[JointSpec]]:
    scale = TOTAL_MASS_KG / (
        NOMINAL_MASS_KG["pelvis"]
        + NOMINAL_MASS_KG["torso"]
        + 2
        * sum(
            NOMINAL_MASS_KG[k]
            for k in (
                "hip_roll_link",
                "hip_pitch_link",
                "thigh",
                "shank",
                "ankle_roll_link",
                "foot",
                "shoulder_pitch_link",
                "shoulder_roll_link",
                "upper_arm",
                "forearm",
                "wrist_link",
                "hand",
            )
        )
    )

    def mass(key: str) -> float:
        return round(NOMINAL_MASS_KG[key] * scale, 6)

    links: list[LinkSpec] = []
    joints: list[JointSpec] = []

    # Pelvis: the floating base.
    m = mass("pelvis")
    links.append(
        LinkSpec(
            "pelvis",
            m,
            (0, 0, 0),
            box_inertia(m, 0.16, 0.28, 0.14),
            [visual("pelvis_visual", (0, 0, 0), box(0.16, 0.28, 0.14), "dark")],
            [collision("pelvis_collision", (0, 0, 0), box(0.16, 0.28, 0.14))],
            "pelvis: 5.6 kg (public estimate), scaled to the published total",
        )
    )
    # Torso with the head: the neck's two joints are not used (published), so
    # the head is part of this link.
    m = mass("torso")
    head_radius = 0.11
    head_center_z = STANDING_HEIGHT - (
        SOLE_BELOW_ANKLE + SHANK_LENGTH + THIGH_LENGTH + HIP_BELOW_PELVIS + WAIST_ABOVE_PELVIS
    ) - head_radius
    links.append(
        LinkSpec(
            "torso",
            m,
            (0, 0, 0.20),
            box_inertia(m, 0.22, 0.34, 0.40),
            [
                visual("torso_visual", (0, 0, 0.21), box(0.20, 0.34, 0.38), "silver"),
                visual("neck_visual", (0, 0, 0.42), cylinder(0.04, 0.08), "dark"),
                visual("head_visual", (0, 0, head_center_z), sphere(head_radius), "silver"),
                visual("visor_visual", (0.07, 0, head_center_z + 0.01), box(0.06, 0.14, 0.05), "dark"),
            ],
            [
                collision("torso_collision", (0, 0, 0.21), box(0.20, 0.34, 0.38)),
                collision("head_collision", (0, 0, head_center_z), sphere(head_radius)),
            ],
            "trunk 19.3 kg + head and neck 2 kg (public estimates), scaled; head top "
            "placed so that the standing height is the published 1.74 m",
        )
    )
    joints.append(
        JointSpec(
            "waist_yaw", "pelvis", "torso", (0, 0, WAIST_ABOVE_PELVIS), (0, 0, 1),
            -1.5, 1.5, 2.5, 100.0, 3.0e-5,
            "waist: 100 N m (public estimate); height above the pelvis inferred",
        )
    )

    for side, sign in (("r", -1.0), ("l", 1.0)):
        # Leg: hip roll (x), hip pitch (y), hip yaw (z), knee (y), ankle roll
        # (x), ankle pitch (y): the published axis order.
        p = f"{side}_"
        m = mass("hip_roll_link")
        links.append(
            LinkSpec(p + "hip_roll_link", m, (0, 0, 0), box_inertia(m, 0.10, 0.08, 0.08),
                     [visual(p + "hip_roll_visual", (0, 0, 0), sphere(0.06), "dark")],
                     [collision(p + "hip_roll_collision", (0, 0, 0), sphere(0.05))],
                     "hip drive housing (mass split inferred)")
        )
        m = mass("hip_pitch_link")
        links.append(
            LinkSpec(p + "hip_pitch_link", m, (0, 0, -0.03), box_inertia(m, 0.08, 0.08, 0.10),
                     [visual(p + "hip_pitch_visual", (0, 0, 0), cylinder(0.055, 0.10), "dark", rpy=(math.pi / 2, 0, 0))],
                     [collision(p + "hip_pitch_collision", (0, 0, -0.03), sphere(0.05))],
                     "hip drive housing (mass split inferred)")
        )
        m = mass("thigh")
        links.append(
            LinkSpec(p + "thigh", m, (0, 0, -0.17), cylinder_inertia(m, 0.06, 0.34),
                     [visual(p + "thigh_visual", (0, 0, -0.20), capsule(0.06, 0.26), "silver")],
                     [collision(p + "thigh_collision", (0, 0, -0.20), capsule(0.06, 0.26))],
                     "thigh 5 kg, length 0.40 m (public estimates)")
        )
        m = mass("shank")
        links.append(
            LinkSpec(p + "shank", m, (0, 0, -0.16), cylinder_inertia(m, 0.055, 0.34),
                     [visual(p + "shank_visual", (0, 0, -0.20), capsule(0.05, 0.28), "silver"),
                      visual(p + "knee_visual", (0, 0, 0), sphere(0.06), "dark")],
                     [collision(p + "shank_collision", (0, 0, -0.20), capsule(0.05, 0.28))],
                     "shank 5.7 kg, length 0.40 m (public estimates)")
        )
        m = mass("ankle_roll_link")
        links.append(
            LinkSpec(p + "ankle_roll_link", m, (0, 0, 0), box_inertia(m, 0.05, 0.05, 0.05),
                     [visual(p + "ankle_visual", (0, 0, 0), sphere(0.04), "dark")],
                     [collision(p + "ankle_roll_collision", (0, 0, 0), sphere(0.035))],
                     "ankle drive link (mass inferred)")
        )
        m = mass("foot")
        cx = SOLE_FORWARD_OF_ANKLE
        sole_z = -SOLE_BELOW_ANKLE
        corners = [
            (cx + sx * SOLE_LENGTH / 2, sy * SOLE_WIDTH / 2, sole_z + CONTACT_SPHERE_RADIUS)
            for sx in (1, -1)
            for sy in (1, -1)
        ]
        names = ["front_left", "front_right", "back_left", "back_right"]
        links.append(
            LinkSpec(
                p + "foot", m, (cx, 0, -0.07), box_inertia(m, SOLE_LENGTH, SOLE_WIDTH, 0.06),
                [visual(p + "foot_visual", (cx, 0, sole_z + 0.025), box(SOLE_LENGTH, SOLE_WIDTH, 0.05), "dark"),
                 visual(p + "foot_top_visual", (0, 0, -0.045), box(0.08, 0.08, 0.05), "silver")],
                [collision(f"{p}sole_{n}_collision", c, sphere(CONTACT_SPHERE_RADIUS))
                 for n, c in zip(names, corners)],
                "foot 1.4 kg; sole 0.20 x 0.10 m, 0.10 m below the ankle axes (public "
                "estimates); contact points: spheres at the four sole corners, their "
                "lowest points in the sole plane",
            )
        )
        hip = (0, sign * HIP_LATERAL, -HIP_BELOW_PELVIS)
        leg = [
            ("hip_roll", "pelvis", "hip_roll_link", hip, (1, 0, 0), -0.6, 0.6, 4.0, 176.0, 3.0e-5,
             "hip roll 176 N m (public estimate); hip 0.10 m lateral, 0.125 m below the pelvis"),
            ("hip_pitch", "hip_roll_link", "hip_pitch_link", (0, 0, 0), (0, 1, 0), -2.0, 0.6, 4.0, 100.0, 3.0e-5,
             "hip pitch 100 N m (public estimate)"),
            ("hip_yaw", "hip_pitch_link", "thigh", (0, 0, 0), (0, 0, 1), -0.8, 0.8, 4.0, 100.0, 2.0e-5,
             "hip yaw 100 N m (public estimate)"),
            ("knee", "thigh", "shank", (0, 0, -THIGH_LENGTH), (0, 1, 0), 0.0, 2.3, 4.0, 165.0, 3.0e-5,
             "knee 165 N m (public estimate); thigh 0.40 m"),
            ("ankle_roll", "shank", "ankle_roll_link", (0, 0, -SHANK_LENGTH), (1, 0, 0), -0.4, 0.4, 4.0, 50.0, 1.0e-5,
             "ankle roll 50 N m (public estimate); shank 0.40 m"),
            ("ankle_pitch", "ankle_roll_link", "foot", (0, 0, 0), (0, 1, 0), -0.9, 0.7, 4.0, 165.0, 2.0e-5,
             "ankle pitch 165 N m (public estimate)"),
        ]
        for name, parent, child, xyz, axis, lo, hi, vel, eff, rotor, note in leg:
            par = parent if parent == "pelvis" else p + parent
            joints.append(JointSpec(p + name, par, p + child, xyz, axis, lo, hi, vel, eff, rotor, note))

        # Arm: shoulder pitch (y, tilted 30 degrees about x), shoulder roll (x),
        # shoulder yaw (z), elbow (y), wrist yaw (z, forearm rotation), wrist
        # pitch (y). Joint set inferred from public pictures of TORO's arms.
        c, s = math.cos(SHOULDER_AXIS_TILT_RAD), math.sin(SHOULDER_AXIS_TILT_RAD)
        shoulder_axis = (0, c, -sign * s)
        for key, com, inertia, vis, col, note in (
            ("shoulder_pitch_link", (0, 0, 0), (0.002, 0.002, 0.002),
             [visual(p + "shoulder_visual", (0, 0, 0), sphere(0.065), "dark")],
             [collision(p + "shoulder_collision", (0, 0, 0), sphere(0.06))], "shoulder drive (mass split inferred)"),
            ("shoulder_roll_link", (0, 0, -0.02), (0.002, 0.002, 0.002),
             [visual(p + "shoulder_roll_visual", (0, 0, -0.04), cylinder(0.05, 0.08), "dark")],
             [collision(p + "shoulder_roll_collision", (0, 0, -0.04), sphere(0.05))], "shoulder drive (mass split inferred)"),
            ("upper_arm", (0, 0, -0.14), None,
             [visual(p + "upper_arm_visual", (0, 0, -0.16), capsule(0.045, 0.20), "silver")],
             [collision(p + "upper_arm_collision", (0, 0, -0.16), capsule(0.045, 0.20))], "upper arm 0.31 m (public estimate)"),
            ("forearm", (0, 0, -0.13), None,
             [visual(p + "forearm_visual", (0, 0, -0.16), capsule(0.04, 0.22), "silver"),
              visual(p + "elbow_visual", (0, 0, 0), sphere(0.05), "dark")],
             [collision(p + "forearm_collision", (0, 0, -0.16), capsule(0.04, 0.22))], "forearm 0.31 m (public estimate)"),
            ("wrist_link", (0, 0, 0), (0.0005, 0.0005, 0.0005),
             [visual(p + "wrist_visual", (0, 0, 0), sphere(0.035), "dark")],
             [collision(p + "wrist_collision", (0, 0, 0), sphere(0.03))], "wrist drive (mass inferred)"),
            ("hand", (0, 0, -WRIST_TO_HAND), None,
             [visual(p + "hand_visual", (0, 0, -WRIST_TO_HAND), box(0.04, 0.08, 0.10), "dark")],
             [collision(p + "hand_collision", (0, 0, -WRIST_TO_HAND), sphere(0.04))],
             "simple prosthetic hand; hand point 0.06 m beyond the wrist (public estimate)"),
        ):
            m = mass(key)
            if inertia is None:
                if key == "hand":
                    inertia = box_inertia(m, 0.04, 0.08, 0.10)
                else:
                    inertia = cylinder_inertia(m, 0.045, 0.28)
            links.append(LinkSpec(p + key, m, com, inertia, vis, col, note))
        arm = [
            ("shoulder_pitch", "torso", "shoulder_pitch_link", (0, sign * SHOULDER_LATERAL, SHOULDER_ABOVE_WAIST),
             shoulder_axis, -3.0, 1.0, 3.0, 100.0, 2.0e-5,
             "shoulder 100 N m; 0.26 m lateral of and 0.35 m above the waist; axis tilted 30 degrees (public estimates)"),
            ("shoulder_roll", "shoulder_pitch_link", "shoulder_roll_link", (0, 0, 0), (1, 0, 0), -1.6, 1.6, 3.0, 100.0,
             2.0e-5, "shoulder 100 N m (public estimate)"),
            ("shoulder_yaw", "shoulder_roll_link", "upper_arm", (0, 0, -0.05), (0, 0, 1), -2.5, 2.5, 3.0, 100.0, 1.5e-5,
             "shoulder 100 N m (public estimate)"),
            ("elbow", "upper_arm", "forearm", (0, 0, -(UPPER_ARM_LENGTH - 0.05)), (0, 1, 0), -2.4, 0.0, 3.0, 100.0,
             1.5e-5, "elbow: 100 N m inferred (same drive as the shoulder); upper arm 0.31 m from the shoulder centre"),
            ("wrist_yaw", "forearm", "wrist_link", (0, 0, -FOREARM_LENGTH), (0, 0, 1), -2.5, 2.5, 3.0, 40.0, 0.5e-5,
             "forearm rotation 40 N m (public estimate); forearm 0.31 m"),
            ("wrist_pitch", "wrist_link", "hand", (0, 0, 0), (0, 1, 0), -1.5, 1.5, 3.0, 40.0, 0.5e-5,
             "wrist 40 N m (public estimate)"),
        ]
        for name, parent, child, xyz, axis, lo, hi, vel, eff, rotor, note in arm:
            par = parent if parent == "torso" else p + parent
            joints.append(JointSpec(p + name, par, p + child, xyz, axis, lo, hi, vel, eff, rotor, note))
    return links, joints


def write_urdf(path: Path) -> None:
    links, joints = build()
    total = sum(link.mass for link in links)
    out = [
        '<?xml version="1.0"?>',
        "<!-- TORO-like humanoid for teleop-drake. GENERATED by generate_toro_urdf.py: edit that file. -->",
        "<!-- Sources: shared/reference/toro-data.md (public descriptions of DLR's TORO). Totals kept exact:",
        f"     {len(joints)} actuated revolute joints, {total:.4f} kg (published 76.4 kg), standing height",
        "     1.74 m (published) from the soles to the top of the head with legs straight.",
        f"     Segment masses are the public estimates scaled by one common factor to the total.",
        f"     Drives: reflected rotor inertia = rotor_inertia * gear_ratio^2, gear ratio {GEAR_RATIO:g} (inferred),",
        "     rotor inertias inferred (brushless rotors of DLR-style drives); they also keep light distal",
        "     links stable under stiff 1 kHz joint control (toro-data.md, practical note).",
        "     Velocity limits inferred (no public figure). Contact: point contact, stiffness",
        f"     {POINT_CONTACT_STIFFNESS:g} N/m, friction mu = {FRICTION:g} (the paper's mu = 1). -->",
        '<robot name="toro" xmlns:drake="http://drake.mit.edu">',
        '  <material name="silver"><color rgba="0.78 0.80 0.84 1"/></material>',
        '  <material name="dark"><color rgba="0.22 0.24 0.30 1"/></material>',
    ]
    for link in links:
        ixx, iyy, izz = link.inertia
        out.append(f"  <!-- {link.note} -->")
        out.append(f'  <link name="{link.name}">')
        out.append(
            f'    <inertial><origin xyz="{xyz_str(link.com)}"/><mass value="{fmt(link.mass)}"/>'
            f'<inertia ixx="{fmt(ixx)}" iyy="{fmt(iyy)}" izz="{fmt(izz)}" ixy="0" ixz="0" iyz="0"/></inertial>'
        )
        for v in link.visuals:
            out.append("    " + v)
        for c in link.collisions:
            out.append("    " + c)
        out.append("  </link>")
    for j in joints:
        out.append(f"  <!-- {j.note} -->")
        out.append(f'  <joint name="{j.name}" type="revolute">')
        out.append(f'    <parent link="{j.parent}"/><child link="{j.child}"/>')
        out.append(f'    <origin xyz="{xyz_str(j.xyz)}" rpy="0 0 0"/><axis xyz="{xyz_str(j.axis)}"/>')
        out.append(
            f'    <limit lower="{fmt(j.lower)}" upper="{fmt(j.upper)}" velocity="{fmt(j.velocity)}" effort="{fmt(j.effort)}"/>'
        )
        out.append('    <dynamics damping="0.0" friction="0.0"/>')
        out.append("  </joint>")
        out.append(f'  <transmission name="{j.name}_transmission">')
        out.append("    <type>transmission_interface/SimpleTransmission</type>")
        out.append(f'    <joint name="{j.name}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>')
        out.append(
            f'    <actuator name="{j.name}"><drake:rotor_inertia value="{fmt(j.rotor_inertia)}"/>'
            f'<drake:gear_ratio value="{fmt(GEAR_RATIO)}"/></actuator>'
        )
        out.append("  </transmission>")
    out.append("  <!-- The robot does not collide with itself (its links' primitives overlap at the joints). -->")
    out.append('  <drake:collision_filter_group name="toro_self">')
    for link in links:
        out.append(f'    <drake:member link="{link.name}"/>')
    out.append('    <drake:ignored_collision_filter_group name="toro_self"/>')
    out.append("  </drake:collision_filter_group>")
    out.append("</robot>")
    path.write_text("\n".join(out) + "\n")


if __name__ == "__main__":
    write_urdf(Path(__file__).with_name("toro.urdf"))
