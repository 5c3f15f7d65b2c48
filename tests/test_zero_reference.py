"""Zero-reference-position kinematics (qfb_drake.robot.zero_reference) against MultibodyPlant.

Tolerance 1e-12. Both sides are exact algorithms in double precision (a product of exact
rotations; Drake's recursive kinematics), so they differ by rounding only: a chain of n ≤ 7
rotation products has relative error ~n·eps per entry, times the reach (≤ 3 m) for positions
and Jacobian rows, times |v|² (≤ 7, v uniform in [−1, 1]) for J̇v: ≲ 7·2.2e-16·3·7 ≈ 3e-14.
Measured: ≤ 4e-15 (3.5e-15 of it in R_WE from the 14-digit rpy of the URDF hand joint, which
the data files round to 0). 1e-12 keeps a 250× margin over the measurement, yet any modelling
slip (a wrong sign, a zero-position axis or point used where the current one belongs, a
missing term in J̇v or ω_{<i} taken as ω_i) shows up at the 1e-2 level; those slips were
tried and each fails test_fk_jacobian_and_bias_match_the_plant.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, PrismaticJoint, RevoluteJoint, SpatialInertia

from qfb_drake import SimulationConfig, simulate
from qfb_drake.robot import zero_reference as zr
from qfb_drake.robot.arms import ARMS, load_arm
from qfb_drake.apps.cli import main as qfb_main
from qfb_drake.run.config import from_dict
from qfb_drake.run.diagram import build_diagram
from qfb_drake.systems import HandKinematics, ZeroReferenceKinematics

REPO = Path(__file__).resolve().parents[1]
TIGHT = 1e-12
ARM_NAMES = sorted(ARMS)


class Arm:
    """A finalised plant of one shipped arm, its hand frame and a context."""

    def __init__(self, name):
        self.plant = MultibodyPlant(0.0)
        model = load_arm(self.plant, name).model
        self.plant.Finalize()
        self.frame = self.plant.GetFrameByName(ARMS[name].ee_frame, model)
        self.world = self.plant.world_frame()
        self.context = self.plant.CreateDefaultContext()
        self.n = self.plant.num_positions()

    def kinematics(self, q, v):
        """(X_WE, J, J̇v) from the plant."""
        self.plant.SetPositions(self.context, q)
        self.plant.SetVelocities(self.context, v)
        args = (self.context, JacobianWrtVariable.kV, self.frame, np.zeros(3), self.world, self.world)
        X = self.plant.CalcRelativeTransform(self.context, self.world, self.frame)
        return (X, self.plant.CalcJacobianSpatialVelocity(*args),
                self.plant.CalcBiasSpatialAcceleration(*args).get_coeffs())


@pytest.fixture(scope="module")
def arms():
    return {name: Arm(name) for name in ARM_NAMES}


def random_states(n, count, seed):
    rng = np.random.default_rng(seed)
    # Angles over two full turns each way: the continuous wrist joints roll without limit.
    return [(rng.uniform(-2 * np.pi, 2 * np.pi, n), rng.uniform(-1.0, 1.0, n)) for _ in range(count)]


def assert_matches_plant(arm: Arm, desc, states):
    for q, v in states:
        X, J, bias = arm.kinematics(q, v)
        R, p, axes, points = zr.forward_kinematics(desc, q)
        np.testing.assert_allclose(R, X.rotation().matrix(), rtol=0, atol=TIGHT)
        np.testing.assert_allclose(p, X.translation(), rtol=0, atol=TIGHT)
        np.testing.assert_allclose(zr.jacobian(desc, q), J, rtol=0, atol=TIGHT)
        np.testing.assert_allclose(zr.bias_acceleration(desc, q, v), bias, rtol=0, atol=TIGHT)
        # The current axes are the plant's angular Jacobian columns; each current point lies
        # on its axis (its column's moment about p is u' × (p − r')).
        np.testing.assert_allclose(axes.T, J[:3], rtol=0, atol=TIGHT)
        np.testing.assert_allclose(np.cross(axes, p - points).T, J[3:], rtol=0, atol=TIGHT)
        e = zr.evaluate(desc, q, v)  # the one-pass form the LeafSystem uses: the same numbers
        np.testing.assert_array_equal(e.Jv_V_WE_W, zr.jacobian(desc, q))
        np.testing.assert_array_equal(e.AsBias_WE_W, zr.bias_acceleration(desc, q, v))
        np.testing.assert_allclose(e.V_WE_W, J @ v, rtol=0, atol=TIGHT)


# ----------------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("name", ARM_NAMES)
def test_fk_jacobian_and_bias_match_the_plant(arms, name):
    arm = arms[name]
    desc = zr.from_plant(arm.plant, arm.frame, name)
    assert desc.num_joints == arm.n
    assert_matches_plant(arm, desc, random_states(arm.n, 40, seed=1))


@pytest.mark.parametrize("name", ARM_NAMES)
def test_data_file_round_trip(arms, name, tmp_path):
    """plant → description → data file → description → FK equals the plant."""
    arm = arms[name]
    from_plant = zr.from_plant(arm.plant, arm.frame, name)
    shipped = zr.load(zr.data_file(name))  # models/<name>.zrp.yaml
    written = zr.load(zr.dump(from_plant, tmp_path / "d.zrp.yaml"))
    for desc in (shipped, written):
        assert desc.name == name and desc.joint_names == from_plant.joint_names
        # Entries below 1e-14 are written as 0, everything else to the last bit.
        for field in ("axes", "points", "hand_point", "hand_normal", "hand_approach"):
            np.testing.assert_allclose(getattr(desc, field), getattr(from_plant, field),
                                       rtol=0, atol=zr.WRITE_ZERO_BELOW, err_msg=field)
        assert_matches_plant(arm, desc, random_states(arm.n, 10, seed=2))
    assert zr.dumps(zr.load(zr.data_file(name))) == zr.dumps(shipped)  # writing is idempotent


def test_shipped_data_files_are_up_to_date():
    assert zr.stale_data_files() == []
    result = subprocess.run([sys.executable, str(REPO / "tools" / "write_zero_reference.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_offset_wrist_description_is_the_t3_776_md_table():
    """T3-776.md, "Nonspherical orthogonal continuous-roll wrist", s = 0.10 m."""
    desc = zr.load(zr.data_file("t3_776_offset"))
    W, s, S6 = np.array([1.397, 0.0, 1.1176]), 0.10, 0.1524
    B = W + [0.0, s, 0.0]
    x, y = np.eye(3)[0], np.eye(3)[1]
    np.testing.assert_allclose(desc.axes[3:], [x, y, x], atol=1e-15)
    np.testing.assert_allclose(desc.points[3:], [W, W, B], atol=1e-15)
    np.testing.assert_allclose(desc.hand_point, B + S6 * x, atol=1e-15)
    np.testing.assert_allclose(desc.hand_approach, x, atol=1e-15)
    # The arm is the T3-776's: joints 1–3 and the line of axis 4 are the same.
    t3 = zr.load(zr.data_file("t3_776"))
    np.testing.assert_array_equal(desc.axes[:4], t3.axes[:4])
    np.testing.assert_array_equal(desc.points[:3], t3.points[:3])
    assert np.linalg.norm(np.cross(desc.points[3] - t3.points[3], t3.axes[3])) < 1e-15
    # Axes 4 ⟂ 5 ⟂ 6; 4 and 5 meet at W, 5 and 6 at B: the offset is |B − W| = s along axis 5.
    assert desc.axes[3] @ desc.axes[4] == 0.0 and desc.axes[4] @ desc.axes[5] == 0.0
    assert abs(np.linalg.norm(desc.points[5] - desc.points[4]) - s) < 1e-15


def test_offset_wrist_joints_are_continuous(arms):
    plant = arms["t3_776_offset"].plant
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    assert np.all(np.isinf(lower[3:])) and np.all(np.isinf(upper[3:]))
    assert np.all(np.isfinite(lower[:3])) and np.all(np.isfinite(upper[:3]))


# ----------------------------------------------------------------------------- the LeafSystem


def _fix_and_eval(system, value):
    context = system.CreateDefaultContext()
    system.get_input_port().FixValue(context, value)
    return {system.get_output_port(i).get_name(): system.get_output_port(i).Eval(context)
            for i in range(system.num_output_ports())}


@pytest.mark.parametrize("name", ARM_NAMES)
@pytest.mark.parametrize("with_velocity", [False, True])
def test_leaf_system_ports_match_hand_kinematics(arms, name, with_velocity):
    arm = arms[name]
    plant_system = HandKinematics(arm.plant, arm.frame, with_velocity=with_velocity)
    zrp_system = ZeroReferenceKinematics(zr.from_plant(arm.plant, arm.frame), with_velocity=with_velocity)
    assert zrp_system.get_input_port().get_name() == plant_system.get_input_port().get_name()
    names = [plant_system.get_output_port(i).get_name() for i in range(plant_system.num_output_ports())]
    assert names == [zrp_system.get_output_port(i).get_name() for i in range(zrp_system.num_output_ports())]
    for q, v in random_states(arm.n, 5, seed=3):
        x = np.concatenate((q, v)) if with_velocity else q
        expected, actual = _fix_and_eval(plant_system, x), _fix_and_eval(zrp_system, x)
        for port in names:
            a, b = actual[port], expected[port]
            if port == "X_WE":
                a, b = a.GetAsMatrix4(), b.GetAsMatrix4()
            np.testing.assert_allclose(a, b, rtol=0, atol=TIGHT, err_msg=port)


# ----------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("law,joint_level", [
    ("rate", "kinematic"), ("acceleration", "kinematic"),
    ("rate", "computed_torque"), ("acceleration", "computed_torque"),
])
def test_closed_loop_is_the_same_with_either_backend(law, joint_level):
    """Same config, kinematics plant vs zero_reference: every logged column to 1e-9 (measured
    ≲ 1e-15: the kinematics agree to rounding, and the loop over 1 s does not amplify it)."""
    logs = {}
    for backend in ("plant", "zero_reference"):
        config = SimulationConfig(arm="t3_776_offset", law=law, joint_level=joint_level,
                                  kinematics=backend, duration=1.0, desired_angular_velocity=[0, 0, 0.5])
        result = simulate(config)
        assert result.completed, result.message
        logs[backend] = result
    a, b = logs["plant"], logs["zero_reference"]
    assert set(a.columns) == set(b.columns)
    for column in a.columns:
        np.testing.assert_allclose(b[column], a[column], rtol=0, atol=1e-9, err_msg=column)


def test_closed_loop_same_on_the_redundant_arm():
    runs = [simulate(SimulationConfig(arm="srs7", kinematics=k, duration=1.0)) for k in ("plant", "zero_reference")]
    for column in runs[0].columns:
        np.testing.assert_allclose(runs[1][column], runs[0][column], rtol=0, atol=1e-9, err_msg=column)


def test_cli_kinematics_flag(tmp_path):
    out = tmp_path / "run"
    assert qfb_main(["--arm", "t3_776_offset", "--kinematics", "zero_reference", "--duration", "0.5",
                     "--out", str(out), "--no-replay", "--quiet"]) == 0
    assert "kinematics: zero_reference" in (out / "run.yaml").read_text()


# ----------------------------------------------------------------------------- bad input


def _good():
    return dict(axes=[[0, 0, 1], [0, 1, 0]], points=[[0, 0, 0], [0, 0, 1]], hand_point=[1, 0, 1],
                hand_normal=[0, 0, -1], hand_approach=[1, 0, 0])


@pytest.mark.parametrize("change,message", [
    ({"axes": [[0, 0, 2], [0, 1, 0]]}, "field 'axes': axis 1 must be a unit vector"),
    ({"axes": [[0, 0, 1]]}, "field 'points' must have shape (1, 3)"),
    ({"axes": []}, "field 'axes' must be an (n, 3) array"),
    ({"points": [[0, 0, 0], [0, np.nan, 1]]}, "field 'points' has a non-finite entry"),
    ({"points": [[0, 0, 0], [0, "a", 1]]}, "field 'points' must be numbers"),
    ({"hand_point": [1, 0]}, "field 'hand_point' must have shape (3,)"),
    ({"hand_normal": [0, 0, -1.1]}, "field 'hand_normal' must be a unit vector"),
    ({"hand_approach": [np.inf, 0, 0]}, "field 'hand_approach' has a non-finite entry"),
    ({"hand_approach": [0.6, 0, -0.8]}, "'hand_normal' and 'hand_approach' must be orthogonal"),
    ({"joint_names": ("a", "b", "c")}, "field 'joint_names' has 3 names for 2 joints"),
])
def test_bad_descriptions_are_rejected(change, message):
    zr.ZeroReferenceDescription(**_good())  # the unchanged one is fine
    with pytest.raises(ValueError) as info:
        zr.ZeroReferenceDescription(**{**_good(), **change})
    assert message in str(info.value)


def test_wrong_joint_vector_lengths_are_rejected():
    desc = zr.ZeroReferenceDescription(**_good())
    with pytest.raises(ValueError, match="q must have 2 entries"):
        zr.forward_kinematics(desc, np.zeros(3))
    with pytest.raises(ValueError, match="v must have 2 entries"):
        zr.bias_acceleration(desc, np.zeros(2), np.zeros(1))


@pytest.mark.parametrize("text,message", [
    ("- 1\n- 2\n", "must be a mapping with 'joints' and 'hand'"),
    ("joints: []\nhand: {point: [0,0,0], normal: [1,0,0], approach: [0,0,1]}\n", "'joints' must be a non-empty list"),
    ("joints: [{axis: [0,0,1]}]\nhand: {point: [0,0,0], normal: [1,0,0], approach: [0,0,1]}\n", "'joints[0]' must be a mapping with axis, point"),
    ("joints: [{axis: [0,0,1], point: [0,0,0]}]\nhand: {point: [0,0,0], normal: [1,0,0]}\n", "'hand' must be a mapping with point, normal, approach"),
    ("joints: [{axis: [0,0,1], point: [0,0,0]}]\nhand: {point: [0,0,0], normal: [1,0,0], approach: [0,0,1]}\ncolour: red\n", "unknown field(s) ['colour']"),
    ("joints: [{axis: [0,0,3], point: [0,0,0]}]\nhand: {point: [0,0,0], normal: [1,0,0], approach: [0,0,1]}\n", "axis 1 must be a unit vector"),
    ("joints: [\n", "not valid YAML"),
])
def test_bad_data_files_are_rejected(tmp_path, text, message):
    path = tmp_path / "bad.zrp.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as info:
        zr.load(path)
    assert message in str(info.value) and str(path) in str(info.value)
    with pytest.raises(ValueError, match="does not exist"):
        zr.load(tmp_path / "missing.yaml")


def _two_joint_plant(second_joint: str, finalize: bool = True):
    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1)
    a, b = plant.AddRigidBody("a", inertia), plant.AddRigidBody("b", inertia)
    plant.AddJoint(RevoluteJoint("j1", plant.world_frame(), a.body_frame(), [0, 0, 1]))
    if second_joint == "prismatic":
        plant.AddJoint(PrismaticJoint("j2", a.body_frame(), b.body_frame(), [1, 0, 0]))
    elif second_joint == "revolute":
        plant.AddJoint(RevoluteJoint("j2", a.body_frame(), b.body_frame(), [1, 0, 0]))
    if finalize:
        plant.Finalize()
    return plant


@pytest.mark.parametrize("case,message", [
    ("prismatic", "joint 'j2' is a prismatic joint"),
    ("floating", "the plant's 8 positions must be exactly the revolute joints"),
    ("frame off the chain", "the plant's 2 positions must be exactly the revolute joints"),
    ("not finalized", "needs a finalized MultibodyPlant"),
])
def test_from_plant_rejects_what_it_cannot_describe(case, message):
    if case == "not finalized":
        plant = _two_joint_plant("revolute", finalize=False)
        frame = plant.GetFrameByName("b")
    elif case == "floating":  # body b is free: j1 and a 7-position quaternion floating joint
        plant = _two_joint_plant("none")
        frame = plant.GetFrameByName("a")
    elif case == "frame off the chain":  # frame a: the path has j1 only, the plant j1 and j2
        plant = _two_joint_plant("revolute")
        frame = plant.GetFrameByName("a")
    else:
        plant = _two_joint_plant(case)
        frame = plant.GetFrameByName("b")
    with pytest.raises(ValueError) as info:
        zr.from_plant(plant, frame)
    assert message in str(info.value)
    if case == "frame off the chain":  # the last body is fine
        zr.from_plant(plant, plant.GetFrameByName("b"))


def test_bad_kinematics_config_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="config field 'kinematics' must be one of plant, zero_reference"):
        from_dict({"kinematics": "denavit_hartenberg"})
    # An arm the description cannot hold is rejected when the diagram is built, naming the field.
    link = '<link name="{}"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
    urdf = tmp_path / "slider.urdf"
    revolute = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
        f'<origin xyz="0 0 0.3"/><axis xyz="{"0 0 1" if i % 2 else "0 1 0"}"/></joint>' for i in range(1, 6))
    urdf.write_text(  # five revolute joints and a prismatic one (the loader needs six joints)
        '<robot name="slider">' + "".join(link.format(f"l{i}") for i in range(6)) + link.format("carriage")
        + '<link name="hand"/>' + revolute +
        '<joint name="slide" type="prismatic"><parent link="l5"/><child link="carriage"/>'
        '<axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>'
        '<joint name="hand_joint" type="fixed"><parent link="carriage"/><child link="hand"/></joint></robot>')
    with pytest.raises(ValueError, match="config field 'kinematics': joint 'slide' is a prismatic joint"):
        build_diagram(SimulationConfig(arm=str(urdf), kinematics="zero_reference", q0=[0.0] * 6))


# ----------------------------------------------------------------------------- the experiment


def _load_experiment():
    path = REPO / "experiments" / "continuous_roll_wrist.py"
    spec = importlib.util.spec_from_file_location("continuous_roll_wrist", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_continuous_roll_wrist_short_mode(tmp_path, capsys):
    """Short mode: 4 s of section V per form, one full spin turn, IK every 0.5 s."""
    experiment = _load_experiment()
    out = tmp_path / "crw"
    assert experiment.main(["--short", "--out", str(out), "--no-replay", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "joint6: closed loop" in printed and "InverseKinematics" in printed
    summary = json.loads((out / "summary.json").read_text())
    turns = summary["wrist_turns"]["joint6"]
    # The hand spun once about world z (= −approach): joint 6 rolls one turn backwards, less
    # the little that joint 1 turns along half the circle.
    assert -1.05 < turns["closed_loop_net"] < -0.95 and abs(turns["ik_net"] - turns["closed_loop_net"]) < 1e-3
    with open(out / "table.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    by = {(r["task"], r["method"].split(",")[0].split(" (")[0]): r for r in rows}
    ik_spin, cl_spin = by[("spin", "InverseKinematics")], by[("spin", "closed loop")]
    assert float(ik_spin["pos_err_max_mm"]) < 1e-3 and float(ik_spin["ori_err_max_deg"]) < 1e-3
    assert float(cl_spin["pos_err_max_mm"]) < 0.1 and float(cl_spin["ori_err_max_deg"]) < 1e-6
    # Section V: the closed loop starts 90° off and converges; IK solves each pose outright.
    cl_sv = by[("section_v_quaternion", "closed loop")]
    assert abs(float(cl_sv["ori_err_max_deg"]) - 90.0) < 1e-6
    assert float(cl_sv["ori_err_final_deg"]) < 70.0
    # (SNOPT may report "cannot improve" at a few poses; the pose errors above are what count.)
    assert summary["ik_solver"] in ("SNOPT", "IPOPT")
    for name in ("section_v_quaternion", "section_v_euler", "spin"):
        for suffix in (".csv", ".npz", ".png", ".yaml"):
            assert (out / f"{name}{suffix}").stat().st_size > 0
    for name in ("ik_spin.csv", "ik_spin.npz", "wrist_turns.png", "ik_vs_closed_loop.png", "table.md"):
        assert (out / name).stat().st_size > 0
