"""Arm descriptions as vendors publish them load and run (issue 9 point 1, issue 11 point 2).

Each test writes a small 6-DOF arm (a PUMA-like chain with a spherical wrist and real
inertias) into ``tmp_path`` carrying one published trait, loads it through
``qfb_drake.run.simulate`` and checks the closed loop against eq. 22's fixed-axis closed form
(rate law, ideal servos or computed torque, continuous-time control): a loader that cut the
chain wrongly, left a coupler constraint in, or lost an actuator cannot pass that. Geometry
checks compare Drake's forward kinematics with poses composed independently.
"""

from __future__ import annotations

import base64
import logging
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake import SimulationConfig, simulate
from qfb_drake.robot.arms import load_arm
from qfb_drake.core.closed_form import dq_norm as closed_form_dq_norm
from qfb_drake.run.diagram import build_diagram
from qfb_drake.robot.loading import LoadOptions

# Joint name, parent, child, origin xyz, axis, lower, upper, effort, velocity.
CHAIN = [
    ("joint1", "{root}", "link1", "0 0 0.4", "0 0 1", -2.9, 2.9, 150, 2.0),
    ("joint2", "link1", "link2", "0 0 0.1", "0 1 0", -2.0, 2.0, 150, 2.0),
    ("joint3", "link2", "link3", "0 0 0.45", "0 1 0", -2.5, 2.5, 80, 2.5),
    ("joint4", "link3", "link4", "0 0 0.4", "0 0 1", -3.0, 3.0, 30, 3.0),
    ("joint5", "link4", "link5", "0 0 0.05", "0 1 0", -2.0, 2.0, 30, 3.0),
    ("joint6", "link5", "link6", "0 0 0.05", "0 0 1", -3.0, 3.0, 20, 3.0),
]
JOINTS = tuple(j[0] for j in CHAIN)
Q0 = [0.3, 0.6, 1.2, 0.4, 0.9, -0.3]  # elbow bent, wrist away from 4/6 alignment
K0 = 0.5
DURATION = 0.5


@pytest.fixture(autouse=True)
def mesh_cache(tmp_path, monkeypatch):
    """Converted meshes go to a cache inside the test's folder, not the user's."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def inertial(mass: float, length: float, radius: float = 0.05) -> str:
    i_xx = mass * (3 * radius**2 + length**2) / 12
    return (f'<inertial><origin xyz="0 0 {length / 2}"/><mass value="{mass}"/>'
            f'<inertia ixx="{i_xx:.6g}" iyy="{i_xx:.6g}" izz="{mass * radius**2 / 2:.6g}" '
            'ixy="0" ixz="0" iyz="0"/></inertial>')


def link(name: str, visual: str = "", collision: str = "", mass: float = 4.0, length: float = 0.3) -> str:
    return f'<link name="{name}">{inertial(mass, length)}{visual}{collision}</link>'


def box_visual(material="grey"):
    return f'<visual><geometry><box size="0.08 0.08 0.2"/></geometry><material name="{material}"/></visual>'


def arm_urdf(root="base_link", visual=lambda name: box_visual(), collision=lambda name: "",
             transmissions=(), gripper=False, world_joint=None, joint_extra="", head="",
             name="vendor_arm") -> str:
    """A 6-DOF arm; ``tool0`` 0.1 m out from link6 (a fixed joint), optional two-finger gripper
    (``finger_left`` prismatic, ``finger_right`` its <mimic>), optional ``world`` joint."""
    parts = [f'<robot name="{name}">', '<material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>', head]
    parts.append(link(root, visual(root), collision(root), mass=20.0, length=0.4))
    for joint, parent, child, xyz, axis, lo, up, effort, velocity in CHAIN:
        parts.append(link(child, visual(child), collision(child)))
        parts.append(
            f'<joint name="{joint}" type="revolute"><parent link="{parent.format(root=root)}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>'
            f'<limit lower="{lo}" upper="{up}" effort="{effort}" velocity="{velocity}"/>'
            f'{joint_extra}</joint>')
    parts.append('<link name="tool0"/><joint name="tool0_joint" type="fixed"><parent link="link6"/>'
                 '<child link="tool0"/><origin xyz="0 0 0.1"/></joint>')
    if gripper:
        for finger, sign, mimic in (("finger_left", 1, ""),
                                    ("finger_right", -1, '<mimic joint="finger_left" multiplier="1" offset="0.001"/>')):
            parts.append(link(f"{finger}_link", visual(finger), collision(finger), mass=0.1, length=0.05))
            parts.append(
                f'<joint name="{finger}" type="prismatic"><parent link="link6"/><child link="{finger}_link"/>'
                f'<origin xyz="0 0 0.08"/><axis xyz="0 {sign} 0"/>'
                f'<limit lower="0.0" upper="0.04" effort="20" velocity="0.1"/>{mimic}</joint>')
    for joint in transmissions:
        parts.append(
            f'<transmission name="{joint}_tr"><type>transmission_interface/SimpleTransmission</type>'
            f'<joint name="{joint}"><hardwareInterface>hardware_interface/EffortJointInterface'
            f'</hardwareInterface></joint><actuator name="{joint}_motor">'
            f'<mechanicalReduction>1</mechanicalReduction></actuator></transmission>')
    if world_joint:
        parts.append(f'<link name="world"/><joint name="world_joint" type="{world_joint}">'
                     f'<parent link="world"/><child link="{root}"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def package_xml(folder: Path, name: str) -> None:
    write(folder / "package.xml", f'<?xml version="1.0"?><package format="2"><name>{name}</name>'
                                  '<version>1.0.0</version><description>test</description></package>')


def stl_meshes(folder: Path, names) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        trimesh.creation.box((0.08, 0.08, 0.2)).export(str(folder / f"{name}.stl"))


def mesh_visual(uri_prefix: str, scale: str = ""):
    scale_attr = f' scale="{scale}"' if scale else ""
    return lambda name: (f'<visual><geometry><mesh filename="{uri_prefix}/{name}.stl"{scale_attr}/>'
                         '</geometry><material name="grey"/></visual>')


def run(path: Path, joint_level="kinematic", q0=None, **fields):
    """Rate law, continuous control, a 40° error about a tilted axis: ‖δq‖ must follow eq. 22's
    closed form and e_p decay as e^(−t) (tolerances as in tests/test_closed_loop.py)."""
    config = SimulationConfig(
        arm=str(path), ee_frame=fields.pop("ee_frame", "tool0"), q0=Q0 if q0 is None else q0,
        joint_level=joint_level, K0=K0, offset_axis=[0.3, -0.5, 0.8], offset_angle_deg=40.0,
        position_offset=[0.005, -0.003, 0.004], control_period=0.0, duration=DURATION,
        log_period=0.02, **fields)
    result = simulate(config)
    assert result.completed, result.message
    expected = closed_form_dq_norm(result.t, np.radians(40.0), K0, config.feedback)
    np.testing.assert_allclose(result["dq_norm"], expected, rtol=0, atol=1e-7)
    e_p = result.vectors("e_p")
    np.testing.assert_allclose(e_p, np.outer(np.exp(-result.t), e_p[0]), rtol=0, atol=1e-7)
    return result


def loaded(path: Path, **options):
    plant = MultibodyPlant(0.0)
    arm = load_arm(plant, str(path), LoadOptions(**{"ee_frame": "tool0", **options}))
    plant.Finalize()
    arm.check_finalized(plant)
    return plant, arm


def pose(plant, frame: str, q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return plant.CalcRelativeTransform(context, plant.world_frame(), plant.GetFrameByName(frame))


# ----------------------------------------------------------------------------- packages


def test_package_uris_resolve_from_the_package_xml_above_the_model(tmp_path):
    package = tmp_path / "my_description"
    package_xml(package, "my_description")
    stl_meshes(package / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    urdf = write(package / "urdf" / "arm.urdf", arm_urdf(visual=mesh_visual("package://my_description/meshes")))
    run(urdf)


def test_a_package_name_that_differs_from_package_xml_is_mapped_and_reported(tmp_path):
    package = tmp_path / "vendor_ws" / "arm_description"
    package_xml(package, "arm_description_v2")  # the URIs below say arm_description
    stl_meshes(package / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    urdf = write(package / "urdf" / "arm.urdf", arm_urdf(visual=mesh_visual("package://arm_description/meshes")))
    _, arm = loaded(urdf)
    assert any("package 'arm_description' mapped to" in n and "arm_description_v2" in n
               for n in arm.summary.notes), arm.summary.notes
    assert "arm_description" in arm.summary.line()
    run(urdf)


@pytest.mark.parametrize("source", ["ROS_PACKAGE_PATH", "AMENT_PREFIX_PATH", "packages"])
def test_package_uris_resolve_from_ros_environments_and_the_packages_field(tmp_path, monkeypatch, source):
    """The meshes live in another package, away from the model file."""
    if source == "AMENT_PREFIX_PATH":
        meshes_pkg = tmp_path / "install" / "share" / "arm_meshes"
        monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    else:
        meshes_pkg = tmp_path / "ws" / "src" / "arm_meshes"
        if source == "ROS_PACKAGE_PATH":
            monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws" / "src"))
    package_xml(meshes_pkg, "arm_meshes")
    stl_meshes(meshes_pkg / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    urdf = write(tmp_path / "model" / "arm.urdf", arm_urdf(visual=mesh_visual("package://arm_meshes/meshes")))
    fields = {"packages": {"arm_meshes": str(meshes_pkg)}} if source == "packages" else {}
    run(urdf, **fields)


def test_an_unknown_package_is_an_error_naming_it_and_the_packages_field(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(visual=mesh_visual("package://nowhere_pkg/meshes")))
    _, arm = loaded(urdf)  # a visual mesh is not essential: dropped, and said so
    assert any("not shown" in n and "nowhere_pkg" in n for n in arm.summary.notes)
    with pytest.raises(ValueError, match=r"unknown package 'nowhere_pkg'.*'packages' field"):
        build_diagram(SimulationConfig(arm="package://nowhere_pkg/arm.urdf", ee_frame="tool0", q0=Q0))


def test_xacro_with_a_property_and_a_macro_is_expanded(tmp_path):
    links = "\n".join(f'<xacro:arm_link name="link{i}"/>' for i in range(1, 7))
    joints = "\n".join(
        f'<joint name="{j}" type="revolute"><parent link="{p.format(root="base_link")}"/><child link="{c}"/>'
        f'<origin xyz="{xyz}"/><axis xyz="{axis}"/>'
        f'<limit lower="{lo}" upper="{up}" effort="${{effort}}" velocity="{v}"/></joint>'
        for j, p, c, xyz, axis, lo, up, _, v in CHAIN)
    text = f"""<?xml version="1.0"?>
    <robot name="xacro_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
      <xacro:property name="effort" value="400"/>
      <xacro:property name="link_mass" value="4.0"/>
      <xacro:macro name="arm_link" params="name">
        <link name="${{name}}">
          <inertial><origin xyz="0 0 0.15"/><mass value="${{link_mass}}"/>
            <inertia ixx="0.0325" iyy="0.0325" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>
          <visual><geometry><mesh filename="$(find xacro_arm_pkg)/meshes/link.stl"/></geometry></visual>
        </link>
      </xacro:macro>
      <xacro:arm_link name="base_link"/>
      {links}
      {joints}
      <link name="tool0"/>
      <joint name="tool0_joint" type="fixed"><parent link="link6"/><child link="tool0"/>
        <origin xyz="0 0 0.1"/></joint>
    </robot>"""
    package_xml(tmp_path, "xacro_arm_pkg")  # $(find xacro_arm_pkg) resolves from it
    stl_meshes(tmp_path / "meshes", ["link"])
    path = write(tmp_path / "urdf" / "arm.urdf.xacro", textwrap.dedent(text))
    plant, arm = loaded(path, trust_xacro=True)
    assert "converted 1 STL visual mesh(es) to OBJ for meshcat" in arm.summary.notes
    np.testing.assert_array_equal(arm.effort_limit, np.full(6, 400.0))  # the property, expanded
    assert plant.GetBodyByName("link3").default_mass() == 4.0  # the macro, expanded
    run(path, joint_level="computed_torque", trust_xacro=True)
    # Without the package.xml, $(find xacro_arm_pkg) is unknown: one plain message that says
    # which flag fixes it.
    (tmp_path / "package.xml").unlink()
    with pytest.raises(ValueError) as error:
        loaded(path, trust_xacro=True)
    message = str(error.value)
    assert message.count("unknown package") == 1 and "<class" not in message
    assert "--package xacro_arm_pkg=PATH" in message


# ----------------------------------------------------------------------------- geometry


def test_stl_collision_meshes_are_dropped_and_stl_visuals_converted_with_their_scale(tmp_path):
    names = ["base_link"] + [f"link{i}" for i in range(1, 7)]
    stl_meshes(tmp_path / "meshes", names)  # relative paths, as many URDFs have
    collision = lambda name: (f'<collision><geometry><mesh filename="meshes/{name}.stl"/></geometry>'  # noqa: E731
                              '</collision><collision><geometry><mesh filename="meshes/missing.dae"/>'
                              '</geometry></collision>')
    urdf = write(tmp_path / "arm.urdf", arm_urdf(visual=mesh_visual("meshes", scale="0.5 0.5 0.5"),
                                                 collision=collision))
    built = build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=Q0))
    notes = built.loaded_arm.summary.notes
    assert f"dropped {2 * len(names)} <collision> element(s) (the control loop uses no contact)" in notes
    assert f"converted {len(names)} STL visual mesh(es) to OBJ for meshcat" in notes
    inspector = built.scene_graph.model_inspector()
    shapes = [inspector.GetShape(g) for g in inspector.GetAllGeometryIds()]
    meshes = [s for s in shapes if type(s).__name__ == "Mesh"]
    assert len(meshes) == len(names)
    for mesh in meshes:
        obj = Path(mesh.source().path())
        assert obj.suffix == ".obj" and obj.parent == tmp_path / "cache" / "qfb_drake" / "meshes"
        np.testing.assert_array_equal(mesh.scale3(), [0.5, 0.5, 0.5])
        converted = trimesh.load(str(obj), force="mesh")
        np.testing.assert_allclose(converted.bounds, [[-0.04, -0.04, -0.1], [0.04, 0.04, 0.1]], atol=1e-6)
    run(urdf)


def arm_sdf(mesh_uri: str) -> str:
    """The same arm as SDF 1.9 (link poses relative to their parent link), with STL visuals and
    collisions given as ``model://`` URIs."""
    def sdf_link(name, parent, xyz, mass=4.0, length=0.3):
        i_xx = mass * (3 * 0.05**2 + length**2) / 12
        pose = f'<pose relative_to="{parent}">{xyz} 0 0 0</pose>' if parent else ""
        mesh = f"<geometry><mesh><uri>{mesh_uri}/{name}.stl</uri></mesh></geometry>"
        return (f'<link name="{name}">{pose}<inertial><pose>0 0 {length / 2} 0 0 0</pose><mass>{mass}</mass>'
                f'<inertia><ixx>{i_xx:.6g}</ixx><iyy>{i_xx:.6g}</iyy><izz>{mass * 0.05**2 / 2:.6g}</izz>'
                f'<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>'
                f'<visual name="v">{mesh}</visual><collision name="c">{mesh}</collision></link>')
    parts = ['<?xml version="1.0"?><sdf version="1.9"><model name="sdf_arm">',
             sdf_link("base_link", None, "", mass=20.0, length=0.4)]
    for joint, parent, child, xyz, axis, lo, up, effort, velocity in CHAIN:
        parent = parent.format(root="base_link")
        parts.append(sdf_link(child, parent, xyz))
        parts.append(f'<joint name="{joint}" type="revolute"><parent>{parent}</parent><child>{child}</child>'
                     f'<axis><xyz>{axis}</xyz><limit><lower>{lo}</lower><upper>{up}</upper>'
                     f'<effort>{effort}</effort><velocity>{velocity}</velocity></limit></axis></joint>')
    parts.append('<frame name="tool0" attached_to="link6"><pose>0 0 0.1 0 0 0</pose></frame></model></sdf>')
    return "".join(parts)


def test_sdf_with_stl_collisions_and_model_uris_loads(tmp_path):
    package = tmp_path / "sdf_arm"
    package_xml(package, "sdf_arm")
    stl_meshes(package / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    sdf = write(package / "models" / "arm.sdf", arm_sdf("model://sdf_arm/meshes"))
    plant, arm = loaded(sdf)
    assert "dropped 7 <collision> element(s) (the control loop uses no contact)" in arm.summary.notes
    assert "converted 7 STL visual mesh(es) to OBJ for meshcat" in arm.summary.notes
    np.testing.assert_array_equal(arm.effort_limit, [j[7] for j in CHAIN])
    urdf = write(tmp_path / "arm.urdf", arm_urdf())  # the same arm: the same hand pose
    assert pose(plant, "tool0", Q0).IsNearlyEqualTo(pose(loaded(urdf)[0], "tool0", Q0), 1e-12)
    run(sdf, joint_level="computed_torque")


def test_a_mesh_that_cannot_be_converted_is_dropped_and_reported(tmp_path):
    stl_meshes(tmp_path / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    (tmp_path / "meshes" / "link3.stl").write_text("solid broken\nthis is not an STL\n")
    urdf = write(tmp_path / "arm.urdf", arm_urdf(visual=mesh_visual("meshes")))
    plant, arm = loaded(urdf)
    assert "converted 6 STL visual mesh(es) to OBJ for meshcat" in arm.summary.notes
    assert any(n.startswith("1 visual mesh(es) not shown: meshes/link3.stl") for n in arm.summary.notes), \
        arm.summary.notes
    run(urdf)


def test_a_material_defined_twice_with_different_colours_is_renamed(tmp_path):
    head = '<material name="grey"><color rgba="0.2 0.2 0.2 1"/></material>'  # the URDF also defines grey
    urdf = write(tmp_path / "arm.urdf", arm_urdf(head=head))
    _, arm = loaded(urdf)
    assert "material(s) defined twice with different colours renamed: 'grey' -> 'grey_2'" in arm.summary.notes
    run(urdf)


def test_parser_warnings_reach_the_summary_when_drakes_logger_is_silenced(tmp_path, capfd):
    """A script that set Drake's logger to ERROR (experiments/error_forms.py did, in process,
    which once emptied the summary of every later load in the test run) still gets the model's
    parser warnings in the summary, none on the terminal, and its own level back."""
    extra = '<safety_controller k_velocity="10"/>'
    urdf = write(tmp_path / "arm.urdf", arm_urdf(joint_extra=extra, transmissions=JOINTS))
    drake = logging.getLogger("drake")
    before = drake.level
    drake.setLevel(logging.ERROR)
    try:
        _, arm = loaded(urdf)
        assert sum("safety_controller" in w for w in arm.summary.parser_warnings) == 6
        assert drake.level == logging.ERROR
    finally:
        drake.setLevel(before)
    assert "safety_controller" not in capfd.readouterr().err


def test_overlapping_loads_in_threads_each_get_their_own_warnings():
    """Two loads that overlap in two threads (a sweep's threaded worker): A starts, B starts, B
    warns, A ends, B warns again, B ends. Each load gets only its own thread's warnings, none
    is lost when A ends first, and the user's level (ERROR) is back after the last one."""
    import threading

    from qfb_drake.robot.drake_log import collected_drake_warnings

    drake = logging.getLogger("drake")
    before = drake.level
    drake.setLevel(logging.ERROR)
    got, steps = {}, [threading.Event() for _ in range(4)]

    def load_a():
        with collected_drake_warnings() as messages:
            steps[0].set()
            steps[1].wait(5)
        got["A"] = list(messages)
        steps[2].set()

    def load_b():
        steps[0].wait(5)
        with collected_drake_warnings() as messages:
            drake.warning("warning of B's model")
            steps[1].set()
            steps[2].wait(5)
            drake.warning("second warning of B's model")
        got["B"] = list(messages)

    try:
        threads = [threading.Thread(target=load_a), threading.Thread(target=load_b)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        assert got == {"A": [], "B": ["warning of B's model", "second warning of B's model"]}
        assert drake.level == logging.ERROR and not drake.filters
    finally:
        drake.setLevel(before)


def test_parser_warnings_go_to_the_summary_not_the_terminal(tmp_path, capfd, caplog):
    extra = '<safety_controller k_velocity="10"/><dynamics damping="0.2" friction="0.3"/>'
    urdf = write(tmp_path / "arm.urdf", arm_urdf(joint_extra=extra, transmissions=JOINTS))
    with caplog.at_level(logging.DEBUG):
        _, arm = loaded(urdf)
    warnings = arm.summary.parser_warnings
    assert sum("safety_controller" in w for w in warnings) == 6
    assert sum("friction" in w for w in warnings) == 6
    assert "12 parser warning(s) ignored (safety_controller x6, friction x6)" in arm.summary.line()
    # Only Drake's records matter: in a full suite, threads left by earlier tests (a dask
    # Client's event loop) log at DEBUG while this test holds the root logger at DEBUG.
    leaked = [r for r in caplog.records if r.name.split(".")[0] == "drake"
              or "safety_controller" in r.getMessage() or "friction" in r.getMessage()]
    assert "safety_controller" not in capfd.readouterr().err and not leaked, leaked
    np.testing.assert_array_equal(arm.damping, np.full(6, 0.2))  # kept in the plant, and said so
    assert any(n.startswith("joint damping in the model") for n in arm.summary.notes)


def test_root_not_named_base_is_welded_at_the_base_pose(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(root="link0"))
    position, rpy = [0.3, -0.2, 0.1], [5.0, -10.0, 30.0]
    plant, arm = loaded(urdf, base_position=position, base_rpy_deg=rpy)
    reference, _ = loaded(urdf)
    X_WB = RigidTransform(RollPitchYaw(np.radians(rpy)), position)
    assert arm.root == "link0"
    assert pose(plant, "link0", Q0).IsNearlyEqualTo(X_WB, 1e-14)
    assert pose(plant, "tool0", Q0).IsNearlyEqualTo(X_WB @ pose(reference, "tool0", Q0), 1e-12)
    run(urdf, base_position=position, base_rpy_deg=rpy)


def test_a_file_weld_to_the_world_is_kept_and_moved_by_the_base_pose(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(world_joint="fixed"))
    plant, arm = loaded(urdf, base_position=[0.0, 0.0, 0.5])
    assert pose(plant, "base_link", Q0).IsNearlyEqualTo(RigidTransform([0.0, 0.0, 0.5]), 1e-14)
    run(urdf)


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_an_explicit_floating_or_planar_joint_is_refused_naming_it(tmp_path, kind):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(world_joint=kind))
    with pytest.raises(ValueError, match=rf"joint 'world_joint' is a {kind} joint.*base_position"):
        build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=Q0))


def test_a_tcp_not_in_the_file_is_added_as_an_offset_frame(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf())
    offset, rpy = [0.01, -0.02, 0.15], [0.0, 90.0, 45.0]
    plant, arm = loaded(urdf, ee_frame="tcp", ee_parent="tool0", ee_offset=offset, ee_rpy_deg=rpy)
    expected = pose(plant, "tool0", Q0) @ RigidTransform(RollPitchYaw(np.radians(rpy)), offset)
    assert arm.ee_frame == "tcp" and pose(plant, "tcp", Q0).IsNearlyEqualTo(expected, 1e-12)
    run(urdf, ee_frame=None, ee_parent="tool0", ee_offset=offset, ee_rpy_deg=rpy)


# ----------------------------------------------------------------------------- joints


@pytest.mark.parametrize("joint_level", ["kinematic", "computed_torque"])
def test_gripper_with_a_mimic_joint_is_locked_and_never_stops_the_run(tmp_path, joint_level):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(gripper=True))
    q0 = {**dict(zip(JOINTS, Q0)), "finger_left": 0.02}
    plant, arm = loaded(urdf, q0=q0)
    assert arm.joint_names == JOINTS and plant.num_positions() == 6
    assert arm.locked == pytest.approx({"finger_left": 0.02, "finger_right": 0.021})  # mimic: q + 0.001
    X_W6 = pose(plant, "link6", Q0)
    for finger, sign, q in (("finger_left", 1, 0.02), ("finger_right", -1, 0.021)):
        expected = X_W6 @ RigidTransform([0.0, sign * q, 0.08])
        assert pose(plant, f"{finger}_link", Q0).IsNearlyEqualTo(expected, 1e-12)
    assert plant.num_constraints() == 0
    run(urdf, joint_level=joint_level, q0=q0)


def test_locked_joints_default_to_zero_clamped_to_their_limits(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(gripper=True).replace('lower="0.0" upper="0.04"',
                                                                       'lower="0.01" upper="0.04"'))
    _, arm = loaded(urdf)
    assert arm.locked == pytest.approx({"finger_left": 0.01, "finger_right": 0.011})
    assert any("locked joint(s) off the chain" in n for n in arm.summary.notes)


def test_no_transmissions_still_gives_computed_torque_with_the_urdf_effort_limits(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf())
    plant, arm = loaded(urdf)
    np.testing.assert_array_equal(plant.MakeActuationMatrix(), np.eye(6))
    np.testing.assert_array_equal(arm.effort_limit, [j[7] for j in CHAIN])
    np.testing.assert_array_equal(arm.velocity_limit, [j[8] for j in CHAIN])
    np.testing.assert_array_equal(arm.position_lower, [j[5] for j in CHAIN])
    np.testing.assert_array_equal(arm.position_upper, [j[6] for j in CHAIN])
    assert arm.continuous == (False,) * 6
    assert f"added actuator(s) for {', '.join(JOINTS)} (no <transmission>)" in arm.summary.notes
    run(urdf, joint_level="computed_torque")


def test_transmissions_for_some_joints_out_of_order_are_redeclared_in_joint_order(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(transmissions=("joint5", "joint2")))
    plant, arm = loaded(urdf)
    np.testing.assert_array_equal(plant.MakeActuationMatrix(), np.eye(6))
    np.testing.assert_array_equal(arm.effort_limit, [j[7] for j in CHAIN])
    run(urdf, joint_level="computed_torque")


def test_q0_by_name_and_wrong_q0_errors_list_the_controlled_joints(tmp_path):
    urdf = write(tmp_path / "arm.urdf", arm_urdf(gripper=True))
    built = build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=dict(zip(JOINTS, Q0))))
    np.testing.assert_array_equal(built.q0, Q0)
    assert built.joint_names == JOINTS
    with pytest.raises(ValueError, match=r"'q0' has 7 entries .* 6 controlled joints, in this order: "
                                         r"joint1, joint2, joint3, joint4, joint5, joint6"):
        build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=Q0 + [0.0]))
    with pytest.raises(ValueError, match=r"no joint named 'elbow'.*controlled joints: \['joint1'.*locked: "
                                         r"\['finger_left', 'finger_right'\]"):
        build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0={"elbow": 0.1}))


@pytest.mark.parametrize("fields,message", [
    ({"ee_frame": "gripper_tip"}, r"'ee_frame': no frame named 'gripper_tip'.*'tool0'.*ee_parent"),
    ({"ee_frame": "link3"}, r"chain from 'base_link' to the EE frame 'link3' has 3 controlled joint"),
    ({"locked_joints": ["joint9"]}, r"'locked_joints': no movable joint named \['joint9'\]"),
    ({"ee_parent": "flange"}, r"'ee_parent': no body or frame named 'flange'"),
    ({"base_frame": "link2"}, r"'base_frame': frame 'link2' is on body 'link2', which joint 'joint2'"),
])
def test_an_unusable_model_or_option_is_an_error_naming_the_element(tmp_path, fields, message):
    urdf = write(tmp_path / "arm.urdf", arm_urdf())
    with pytest.raises(ValueError, match=message):
        build_diagram(SimulationConfig(arm=str(urdf), **{"ee_frame": "tool0", "q0": Q0, **fields}))


def test_two_root_bodies_need_base_frame(tmp_path):
    text = arm_urdf().replace("</robot>", link("camera_stand") + "</robot>")
    urdf = write(tmp_path / "arm.urdf", text)
    with pytest.raises(ValueError, match=r"2 bodies are no joint's child.*'base_frame'"):
        build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=Q0))
    with pytest.raises(ValueError, match=r"no chain of joints from the base 'camera_stand' to the EE frame 'tool0'"):
        build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=Q0, base_frame="camera_stand"))
    run(urdf, base_frame="base_link")


def test_mimic_joints_both_on_the_chain_are_refused(tmp_path):
    head, joint5, tail = arm_urdf().partition('<joint name="joint5"')
    text = head + joint5 + tail.replace("</joint>", '<mimic joint="joint4"/></joint>', 1)
    urdf = write(tmp_path / "arm.urdf", text)  # joint5 mimics joint4
    with pytest.raises(ValueError, match=r"joint 'joint5' mimics 'joint4'.*'locked_joints'"):
        build_diagram(SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=Q0))


def test_the_replay_sends_converted_meshes_as_obj(tmp_path):
    from qfb_drake.output.replay import start_meshcat

    stl_meshes(tmp_path / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    urdf = write(tmp_path / "arm.urdf", arm_urdf(visual=mesh_visual("meshes")))
    meshcat = start_meshcat()
    config = SimulationConfig(arm=str(urdf), ee_frame="tool0", q0=Q0, duration=0.2, log_period=0.05)
    assert simulate(config, meshcat=meshcat, record=True).completed
    html = meshcat.StaticHtml()
    blob = b"".join(base64.b64decode(c) for c in
                    re.findall(r'fetch\("data:application/octet-binary;base64,([^"]*)"\)', html))
    formats = re.findall(rb"format\xa3(\w{3})", blob)  # msgpack: 'format', a 3-letter string
    assert formats.count(b"obj") == 7 and b"stl" not in formats


# ----------------------------------------------------------------------------- traits (issue 15)


def test_a_urdf_that_is_really_xacro_is_expanded_with_the_notice(tmp_path, capfd):
    """Some vendors ship xacro under a .urdf name: Drake alone finds no frames in it."""
    text = arm_urdf().replace(
        '<robot name="vendor_arm">',
        '<robot name="vendor_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:property name="wrist_effort" value="33"/>').replace('effort="20"', 'effort="${wrist_effort}"')
    urdf = write(tmp_path / "arm.urdf", text)
    with pytest.raises(ValueError, match="is a xacro file: .* pass --trust-xacro"):
        loaded(urdf)  # xacro under a .urdf name is still xacro: refused unless trusted
    plant, arm = loaded(urdf, trust_xacro=True)
    assert f"qfb: expanding xacro file {urdf}" in capfd.readouterr().err
    assert arm.effort_limit[5] == 33.0  # the property, expanded
    plain, _ = loaded(write(tmp_path / "plain" / "arm.urdf", arm_urdf()))
    assert pose(plant, "tool0", Q0).IsNearlyEqualTo(pose(plain, "tool0", Q0), 1e-14)


def test_a_fixed_joint_with_a_mimic_loads(tmp_path):
    """Drake refuses a 0-DOF joint that mimics another; a fixed joint does not move anyway."""
    text = arm_urdf().replace('<child link="tool0"/>', '<child link="tool0"/><mimic joint="joint6"/>')
    plant, arm = loaded(write(tmp_path / "arm.urdf", text))
    assert "dropped <mimic> of fixed joint(s) tool0_joint (a fixed joint does not move)" in arm.summary.notes
    plain, _ = loaded(write(tmp_path / "plain" / "arm.urdf", arm_urdf()))
    assert pose(plant, "tool0", Q0).IsNearlyEqualTo(pose(plain, "tool0", Q0), 1e-14)


def five_joint_urdf() -> str:
    """The arm without joint6: tool0 hangs from link5."""
    text = arm_urdf()
    text = re.sub(r'<link name="link6">.*?</link>', "", text)
    text = re.sub(r'<joint name="joint6".*?</joint>', "", text)
    return text.replace('<parent link="link6"/><child link="tool0"/>', '<parent link="link5"/><child link="tool0"/>')


def test_a_five_joint_arm_is_refused_without_advice_that_cannot_help(tmp_path):
    with pytest.raises(ValueError) as error:
        loaded(write(tmp_path / "arm.urdf", five_joint_urdf()))
    message = str(error.value)
    assert "has 5 controlled joint(s)" in message and "no frame of the model has that many (5 at most)" in message
    assert "further out" not in message


def test_a_frame_short_of_the_hand_names_the_frames_further_out(tmp_path):
    with pytest.raises(ValueError, match=r"'link3' has 3 controlled joint.*further out, e\.g\. \['link6', 'tool0'\]"):
        loaded(write(tmp_path / "arm.urdf", arm_urdf()), ee_frame="link3")


def test_qfb_arms_describes_any_model_file(tmp_path, capsys):
    from qfb_drake.apps.cli import main

    urdf = write(tmp_path / "arm.urdf", arm_urdf(gripper=True))
    assert main(["arms", str(urdf)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    for joint, _, _, _, _, lo, up, _, velocity in CHAIN:  # the file's own numbers, in deg
        line = next(x for x in lines if x.strip().startswith(joint + " "))
        assert f"[{np.degrees(lo):8.1f}, {np.degrees(up):8.1f}] deg" in line
        assert f"|v| ≤ {np.degrees(velocity):.1f} deg/s" in line
    finger = next(x for x in lines if x.strip().startswith("finger_left "))
    assert "prismatic" in finger and "[   0.000,    0.040] m" in finger
    assert "hand frame: tool0 (on body tool0)" in out
    assert f"controls {list(JOINTS)}" in out and "finger_left = 0, finger_right = 0.001" in out


def test_qfb_arms_lists_candidates_or_says_the_chain_is_too_short(tmp_path, capsys):
    from qfb_drake.apps.cli import main

    camera = ('<link name="camera"/><joint name="camera_joint" type="fixed"><parent link="link6"/>'
              '<child link="camera"/><origin xyz="0 0.05 0"/></joint>')
    two_tools = write(tmp_path / "two" / "arm.urdf", arm_urdf().replace("</robot>", camera + "</robot>"))
    assert main(["arms", str(two_tools)]) == 0
    out = capsys.readouterr().out
    assert "hand frame: none suggested; candidates at the end of the serial chain ['camera', 'link6', 'tool0']" in out
    short = write(tmp_path / "five" / "arm.urdf", five_joint_urdf())
    assert main(["arms", str(short)]) == 0
    out = capsys.readouterr().out
    assert "the serial chain has 5 movable joint(s)" in out and "cannot be used with hand frame tool0" in out
    stl_meshes(tmp_path / "sdf" / "meshes", ["base_link"] + [f"link{i}" for i in range(1, 7)])
    sdf = write(tmp_path / "sdf" / "arm.sdf", arm_sdf("meshes"))  # tool0 is an SDF <frame> on link6
    assert main(["arms", str(sdf)]) == 0
    assert "hand frame: tool0 (on body link6)" in capsys.readouterr().out
