"""Write a small vendor-style ROS description package, to try ``qfb pose`` / ``qfb`` on an arm
that is not one of qfb_drake's own (README section "Your own arm").

The package looks like what arm vendors publish (ROS-Industrial style), with the traits the
model loader (:mod:`qfb_drake.robot.loading`) has to deal with::

    acme_arm_description/
      package.xml
      urdf/acme_arm.urdf.xacro        <- the file a user passes to --arm
      urdf/acme_arm_macro.xacro       <- xacro properties and macros, $(find ...) included
      meshes/visual/<link>.stl        <- a few thousand faces per link
      meshes/collision/<link>.stl     <- coarse copies (STL collisions: Drake refuses them)

* mesh URIs ``package://acme_arm_description/meshes/...``;
* root link ``base_link`` (with ROS-I's ``base`` frame link hanging from it, so a link called
  ``base`` exists but is not the root), no world joint;
* a 6-DOF chain (offset shoulder and elbow, spherical wrist), or with ``--dof 7`` an extra
  upper-arm roll joint; inertias of the link shapes (solid, stated mass); joint limits with
  velocity and effort; ``<dynamics damping friction>``; no ``<transmission>``;
* ROS-I's ``flange`` and ``tool0`` frame links (tool0: z out of the flange), a two-finger
  gripper on the flange (``finger_right`` is a ``<mimic>`` of ``finger_left``) and a ``tcp``
  link between the fingertips.

The output is deterministic (same bytes every time)::

    python tools/example_description.py                       # -> results/example_description
    python tools/example_description.py /tmp/desc --dof 7     # acme_arm7_description
    qfb pose --arm results/example_description/acme_arm_description/urdf/acme_arm.urdf.xacro \\
        --trust-xacro --ee-frame tool0

The arm is made up (no vendor's numbers); its sizes are those of a small industrial arm
(0.4 m upper arm, 0.3 m forearm, about 20 kg).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

DEFAULT_OUT = Path("results/example_description")


@dataclass(frozen=True)
class Shape:
    """A solid cylinder from ``a`` to ``b`` (base coordinates at the zero pose, m); rounded
    ends if ``caps``."""

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float
    caps: bool = False


@dataclass(frozen=True)
class Link:
    name: str
    origin: tuple[float, float, float]  # link frame (world-aligned at q = 0) in base coordinates
    mass: float  # kg
    shapes: tuple[Shape, ...]
    colour: str


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    axis: str
    limit_deg: tuple[float, float]
    velocity_deg: float  # deg/s, as data sheets give it
    effort: float  # N m
    damping: float  # N m s / rad


def y_housing(x, z, r, half):
    return Shape((x, -half, z), (x, half, z), r)


def arm(dof: int) -> tuple[list[Link], list[Joint]]:
    """The links and joints, base coordinates at the zero pose: upper arm up, forearm along x."""
    if dof not in (6, 7):
        raise ValueError(f"--dof must be 6 or 7, got {dof}")
    z_sh, z_el, x_wr, x_fl = 0.29, 0.69, 0.42, 0.49  # shoulder, elbow heights; wrist, flange
    links = [
        Link("base_link", (0, 0, 0), 6.0, (Shape((0, 0, 0), (0, 0, 0.02), 0.12),
                                           Shape((0, 0, 0.02), (0, 0, 0.15), 0.09)), "grey"),
        Link("link_1", (0, 0, 0.16), 4.5, (Shape((0, 0, 0.15), (0, 0, 0.26), 0.08),
                                            y_housing(0.04, z_sh, 0.07, 0.08)), "orange"),
    ]
    upper = [Shape((0.04, 0, z_sh), (0.04, 0, z_el), 0.05, caps=True)]
    if dof == 6:
        links.append(Link("link_2", (0.04, 0, z_sh), 3.8,
                          (y_housing(0.04, z_sh, 0.065, 0.075), *upper,
                           y_housing(0.04, z_el, 0.06, 0.07)), "orange"))
    else:  # the upper arm split by a roll joint at its middle
        z_mid = (z_sh + z_el) / 2
        links.append(Link("link_2", (0.04, 0, z_sh), 2.2,
                          (y_housing(0.04, z_sh, 0.065, 0.075),
                           Shape((0.04, 0, z_sh), (0.04, 0, z_mid), 0.05, caps=True)), "orange"))
        links.append(Link("link_2b", (0.04, 0, z_mid), 1.8,
                          (Shape((0.04, 0, z_mid), (0.04, 0, z_el), 0.048, caps=True),
                           y_housing(0.04, z_el, 0.06, 0.07)), "orange"))
    links += [
        Link("link_3", (0.04, 0, z_el), 2.6, (y_housing(0.04, z_el, 0.055, 0.065),
                                               Shape((0.04, 0, z_el), (0.04, 0, z_el + 0.04), 0.05),
                                               Shape((0.04, 0, z_el + 0.04), (0.12, 0, z_el + 0.04), 0.055, caps=True)),
             "orange"),
        Link("link_4", (0.12, 0, z_el + 0.04), 1.9, (Shape((0.12, 0, z_el + 0.04), (x_wr - 0.03, 0, z_el + 0.04), 0.045),
                                                      y_housing(x_wr - 0.02, z_el + 0.04, 0.03, 0.05)), "orange"),
        Link("link_5", (x_wr, 0, z_el + 0.04), 0.9, (y_housing(x_wr, z_el + 0.04, 0.04, 0.045),
                                                      Shape((x_wr, 0, z_el + 0.04), (x_fl - 0.01, 0, z_el + 0.04), 0.035)),
             "grey"),
        Link("link_6", (x_fl, 0, z_el + 0.04), 0.2, (Shape((x_fl - 0.012, 0, z_el + 0.04), (x_fl, 0, z_el + 0.04), 0.032),),
             "dark"),
    ]
    chain = ["base_link", "link_1", "link_2"] + (["link_2b"] if dof == 7 else []) + \
            ["link_3", "link_4", "link_5", "link_6"]
    axes = ["0 0 1", "0 1 0"] + (["0 0 1"] if dof == 7 else []) + ["0 1 0", "1 0 0", "0 1 0", "1 0 0"]
    # limits (deg), speed (deg/s), effort (N m), damping (N m s/rad), data-sheet style
    specs = [((-170, 170), 250, 120, 0.6), ((-110, 110), 250, 120, 0.6)]
    if dof == 7:
        specs.append(((-170, 170), 250, 60, 0.4))
    specs += [((-110, 70), 250, 60, 0.4), ((-160, 160), 320, 20, 0.1), ((-120, 120), 320, 20, 0.1),
              ((-400, 400), 420, 10, 0.05)]
    joints = [Joint(f"joint_{i + 1}", chain[i], chain[i + 1], axes[i], *specs[i]) for i in range(dof)]
    return links, joints


GRIPPER = [  # on the flange (world-aligned at q = 0); the fingers slide along y
    Link("gripper_base", (0.49, 0, 0.73), 0.45, (Shape((0.49, 0, 0.73), (0.55, 0, 0.73), 0.04),
                                                  Shape((0.55, 0, 0.73), (0.56, 0, 0.73), 0.05)), "dark"),
    Link("finger_left_link", (0.56, 0, 0.73), 0.06, (Shape((0.56, 0.012, 0.73), (0.61, 0.012, 0.73), 0.008, caps=True),), "grey"),
    Link("finger_right_link", (0.56, 0, 0.73), 0.06, (Shape((0.56, -0.012, 0.73), (0.61, -0.012, 0.73), 0.008, caps=True),), "grey"),
]
COLOURS = {"orange": "1.0 0.45 0.0 1.0", "grey": "0.75 0.75 0.75 1.0", "dark": "0.2 0.2 0.22 1.0"}


def shape_mesh(shape: Shape, detail: int) -> trimesh.Trimesh:
    """One watertight solid, in base coordinates. ``detail`` 2: visual, 0: collision."""
    sections = (16, 32, 256)[detail]
    parts = [trimesh.creation.cylinder(radius=shape.radius, segment=[shape.a, shape.b], sections=sections)]
    if shape.caps:
        for end in (shape.a, shape.b):
            ball = trimesh.creation.icosphere(subdivisions=detail + 1, radius=shape.radius)
            ball.apply_translation(end)
            parts.append(ball)
    return trimesh.util.concatenate(parts)


def link_mesh(link: Link, detail: int) -> trimesh.Trimesh:
    mesh = trimesh.util.concatenate([shape_mesh(s, detail) for s in link.shapes])
    mesh.apply_translation(-np.asarray(link.origin, float))
    return mesh


def inertial(link: Link) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (link frame) and the rotational inertia about it, of the link's solids at
    uniform density (overlaps counted twice, as a sum of parts), scaled to ``link.mass``."""
    mesh = link_mesh(link, 2)
    mesh.density = link.mass / mesh.volume
    return np.asarray(mesh.center_mass), np.asarray(mesh.moment_inertia)


def num(x: float) -> str:
    """Fixed formatting (deterministic files); -0 written as 0."""
    text = f"{x:.6g}"
    return "0" if text in ("-0", "0") else text


def vec(v) -> str:
    return " ".join(num(float(x)) for x in v)


def rel(link: Link, parent: Link) -> str:
    return vec(np.subtract(link.origin, parent.origin))


def macro_file(name: str, links: list[Link], joints: list[Joint], package: str) -> str:
    by_name = {link.name: link for link in links + GRIPPER}
    z_sh = by_name["link_2"].origin[2]  # the shoulder height
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- {name}: macro file (written by tools/example_description.py; made-up numbers) -->",
        '<robot xmlns:xacro="http://www.ros.org/wiki/xacro">',
        f'  <xacro:property name="mesh_root" value="package://{package}/meshes"/>',
        f'  <xacro:property name="shoulder_height" value="{num(z_sh)}"/>',
        '  <xacro:property name="shoulder_offset" value="0.04"/>',
        "",
        "  <!-- a link with its meshes and inertia -->",
        '  <xacro:macro name="acme_link" params="prefix name colour mass com ixx ixy ixz iyy iyz izz">',
        '    <link name="${prefix}${name}">',
        "      <inertial>",
        '        <origin xyz="${com}" rpy="0 0 0"/>',
        '        <mass value="${mass}"/>',
        '        <inertia ixx="${ixx}" ixy="${ixy}" ixz="${ixz}" iyy="${iyy}" iyz="${iyz}" izz="${izz}"/>',
        "      </inertial>",
        "      <visual>",
        '        <origin xyz="0 0 0" rpy="0 0 0"/>',
        '        <geometry><mesh filename="${mesh_root}/visual/${name}.stl"/></geometry>',
        '        <material name="acme_${colour}"/>',
        "      </visual>",
        "      <collision>",
        '        <origin xyz="0 0 0" rpy="0 0 0"/>',
        '        <geometry><mesh filename="${mesh_root}/collision/${name}.stl"/></geometry>',
        "      </collision>",
        "    </link>",
        "  </xacro:macro>",
        "",
        "  <!-- a revolute joint; limits in degrees and degrees per second as on the data sheet -->",
        '  <xacro:macro name="acme_joint" params="prefix name parent child xyz axis lower upper speed effort damping">',
        '    <joint name="${prefix}${name}" type="revolute">',
        '      <parent link="${prefix}${parent}"/>',
        '      <child link="${prefix}${child}"/>',
        '      <origin xyz="${xyz}" rpy="0 0 0"/>',
        '      <axis xyz="${axis}"/>',
        '      <limit lower="${radians(lower)}" upper="${radians(upper)}" velocity="${radians(speed)}" effort="${effort}"/>',
        '      <dynamics damping="${damping}" friction="0.0"/>',
        "    </joint>",
        "  </xacro:macro>",
        "",
        '  <xacro:macro name="acme_fixed" params="prefix name parent child xyz rpy">',
        '    <link name="${prefix}${child}"/>',
        '    <joint name="${prefix}${name}" type="fixed">',
        '      <parent link="${prefix}${parent}"/>',
        '      <child link="${prefix}${child}"/>',
        '      <origin xyz="${xyz}" rpy="${rpy}"/>',
        "    </joint>",
        "  </xacro:macro>",
        "",
        f'  <xacro:macro name="{name}" params="prefix">',
    ]
    for colour, rgba in COLOURS.items():
        lines.append(f'    <material name="acme_{colour}"><color rgba="{rgba}"/></material>')
    for link in links + GRIPPER:
        com, inertia = inertial(link)
        lines.append(
            f'    <xacro:acme_link prefix="${{prefix}}" name="{link.name}" colour="{link.colour}" '
            f'mass="{num(link.mass)}" com="{vec(com)}" ixx="{num(inertia[0, 0])}" ixy="{num(inertia[0, 1])}" '
            f'ixz="{num(inertia[0, 2])}" iyy="{num(inertia[1, 1])}" iyz="{num(inertia[1, 2])}" '
            f'izz="{num(inertia[2, 2])}"/>')
    for j in joints:
        child, parent = by_name[j.child], by_name[j.parent]
        xyz = rel(child, parent)
        if j.name == "joint_2":
            xyz = "${shoulder_offset} 0 ${shoulder_height - %s}" % num(parent.origin[2])
        lines.append(
            f'    <xacro:acme_joint prefix="${{prefix}}" name="{j.name}" parent="{j.parent}" child="{j.child}" '
            f'xyz="{xyz}" axis="{j.axis}" lower="{num(j.limit_deg[0])}" upper="{num(j.limit_deg[1])}" '
            f'speed="{num(j.velocity_deg)}" effort="{num(j.effort)}" damping="{num(j.damping)}"/>')
    last = by_name["link_6"]
    lines += [
        "    <!-- ROS-Industrial frames: base (on base_link), flange, tool0 (z out of the flange) -->",
        '    <xacro:acme_fixed prefix="${prefix}" name="base_link-base" parent="base_link" child="base" '
        'xyz="0 0 0" rpy="0 0 0"/>',
        '    <xacro:acme_fixed prefix="${prefix}" name="joint_6-flange" parent="link_6" child="flange" '
        'xyz="0 0 0" rpy="0 0 0"/>',
        '    <xacro:acme_fixed prefix="${prefix}" name="flange-tool0" parent="flange" child="tool0" '
        'xyz="0 0 0" rpy="0 ${pi/2} 0"/>',
        "    <!-- two-finger gripper on the flange; finger_right follows finger_left -->",
        '    <joint name="${prefix}gripper_mount" type="fixed">',
        '      <parent link="${prefix}flange"/><child link="${prefix}gripper_base"/>',
        f'      <origin xyz="{rel(by_name["gripper_base"], last)}" rpy="0 0 0"/>',
        "    </joint>",
    ]
    for finger, sign, mimic in (("finger_left", 1, ""), ("finger_right", -1, "finger_left")):
        link = by_name[f"{finger}_link"]
        lines += [
            f'    <joint name="${{prefix}}{finger}" type="prismatic">',
            f'      <parent link="${{prefix}}gripper_base"/><child link="${{prefix}}{finger}_link"/>',
            f'      <origin xyz="{rel(link, by_name["gripper_base"])}" rpy="0 0 0"/>',
            f'      <axis xyz="0 {sign} 0"/>',
            '      <limit lower="0.0" upper="0.03" velocity="0.1" effort="40"/>',
        ]
        if mimic:
            lines.append(f'      <mimic joint="${{prefix}}{mimic}" multiplier="1" offset="0"/>')
        lines.append("    </joint>")
    lines += [
        '    <xacro:acme_fixed prefix="${prefix}" name="tool0-tcp" parent="tool0" child="tcp" '
        'xyz="0 0 0.12" rpy="0 0 0"/>',
        "  </xacro:macro>",
        "</robot>",
    ]
    return "\n".join(lines) + "\n"


def top_file(name: str, package: str) -> str:
    return "\n".join([
        '<?xml version="1.0"?>',
        f'<robot name="{name}" xmlns:xacro="http://www.ros.org/wiki/xacro">',
        '  <xacro:arg name="prefix" default=""/>',
        f'  <xacro:include filename="$(find {package})/urdf/{name}_macro.xacro"/>',
        f'  <xacro:{name} prefix="$(arg prefix)"/>',
        "</robot>",
    ]) + "\n"


def package_xml(package: str, name: str) -> str:
    return "\n".join([
        '<?xml version="1.0"?>',
        '<package format="3">',
        f"  <name>{package}</name>",
        "  <version>0.1.0</version>",
        f"  <description>URDF description and meshes of the ACME {name} (an example made up for "
        "qfb_drake)</description>",
        '  <maintainer email="nobody@example.com">nobody</maintainer>',
        "  <license>BSD-3-Clause</license>",
        "  <buildtool_depend>ament_cmake</buildtool_depend>",
        "  <exec_depend>xacro</exec_depend>",
        "  <export><build_type>ament_cmake</build_type></export>",
        "</package>",
    ]) + "\n"


def write_description(out: Path = DEFAULT_OUT, dof: int = 6) -> Path:
    """Write the package into ``out``; return the path of its top ``.urdf.xacro`` file."""
    links, joints = arm(dof)
    name = "acme_arm" if dof == 6 else "acme_arm7"
    package = f"{name}_description"
    root = Path(out) / package
    for folder in ("urdf", "meshes/visual", "meshes/collision"):
        (root / folder).mkdir(parents=True, exist_ok=True)
    (root / "package.xml").write_text(package_xml(package, name))
    for link in links + GRIPPER:
        for kind, detail in (("visual", 2), ("collision", 0)):
            (root / "meshes" / kind / f"{link.name}.stl").write_bytes(link_mesh(link, detail).export(file_type="stl"))
    (root / "urdf" / f"{name}_macro.xacro").write_text(macro_file(name, links, joints, package))
    top = root / "urdf" / f"{name}.urdf.xacro"
    top.write_text(top_file(name, package))
    return top


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path, default=DEFAULT_OUT,
                        help=f"folder the package is written into (default {DEFAULT_OUT})")
    parser.add_argument("--dof", type=int, choices=(6, 7), default=6, help="6 (default) or 7 joints")
    args = parser.parse_args(argv)
    print(write_description(args.out, args.dof))
    return 0


if __name__ == "__main__":
    sys.exit(main())
