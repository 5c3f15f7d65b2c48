"""Start poses (qfb_drake.task.start_pose) and the task's placement (qfb_drake.task.placement), checked against
Drake's plant (FK, Jacobian), numpy's SVD, the DesiredTrajectory system and Drake's rotations.

The user arm below is written here (a 6R arm with a spherical wrist, real inertias of solid
cylinders, finite joint limits, no registered q0); its geometry gives the expected start
position by hand: shoulder (joint 2) at (0, 0, 0.4), joint origins 0.5, 0.45, 0, 0 and 0.1 m
apart from there to the tool, so the reach from the shoulder is 1.05 m and the default
workspace point (half the reach in front of the base) is (0.525, 0, 0.4).
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
import yaml
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator

from qfb_drake.run import config as cfg
from qfb_drake.robot.arms import ARMS, load_arm
from qfb_drake.core.closed_form import dq_norm as closed_form_dq_norm
from qfb_drake.run.config import CircleConfig, SimulationConfig
from qfb_drake.core.choices import TaskFrame
from qfb_drake.run.simulate import simulate
from qfb_drake.task.fit import start_pose_for
from qfb_drake.task.start_pose import check_start_pose, find_start_pose
from qfb_drake.apps.pose import configure_parser, run
from qfb_drake.systems import DesiredTrajectory, constant_angular_velocity
from qfb_drake.task.placement import place_task, sample_task

SHOULDER = np.array([0.0, 0.0, 0.4])
REACH = 0.5 + 0.45 + 0.1
RADIUS = 0.15
POSITION_OFFSET = [0.01, 0.0, -0.02]
COND_BOUND = 30.0


def _cylinder(m, r, h, axis):
    along, across = m * r * r / 2.0, m * (3.0 * r * r + h * h) / 12.0
    return {"x": (along, across, across), "y": (across, along, across), "z": (across, across, along)}[axis]


def user_urdf(finger: bool = False) -> str:
    links = [("base", 10.0, 0.10, 0.40, "z", "0 0 0.2"), ("l1", 5.0, 0.08, 0.2, "z", "0 0 0"),
             ("l2", 4.0, 0.05, 0.50, "z", "0 0 0.25"), ("l3", 3.0, 0.04, 0.45, "x", "0.225 0 0"),
             ("l4", 1.0, 0.04, 0.05, "x", "0 0 0"), ("l5", 1.0, 0.04, 0.05, "y", "0 0 0"),
             ("l6", 0.5, 0.03, 0.05, "x", "0.03 0 0")]
    joints = [("j1", "base", "l1", "0 0 0.4", "0 0 1", 170), ("j2", "l1", "l2", "0 0 0", "0 1 0", 100),
              ("j3", "l2", "l3", "0 0 0.5", "0 1 0", 150), ("j4", "l3", "l4", "0.45 0 0", "1 0 0", 180),
              ("j5", "l4", "l5", "0 0 0", "0 1 0", 120), ("j6", "l5", "l6", "0 0 0", "1 0 0", 350)]
    text = ['<?xml version="1.0"?>', '<robot name="user6">']
    for name, m, r, h, axis, com in links:
        ixx, iyy, izz = _cylinder(m, r, h, axis)
        text.append(f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{m}"/>'
                    f'<inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/>'
                    '</inertial></link>')
    for name, parent, child, xyz, axis, limit in joints:
        text.append(f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                    f'<origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="{-math.radians(limit)}" '
                    f'upper="{math.radians(limit)}" velocity="2" effort="200"/></joint>')
    text.append('<link name="tool0"/><joint name="tool_joint" type="fixed"><parent link="l6"/>'
                '<child link="tool0"/><origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/></joint>')
    if finger:  # a gripper finger: off the chain from the world to tool0
        text.append('<link name="finger"><inertial><mass value="0.1"/><inertia ixx="1e-5" iyy="1e-5" '
                    'izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="finger_joint" '
                    'type="prismatic"><parent link="l6"/><child link="finger"/><origin xyz="0.08 0 0"/>'
                    '<axis xyz="0 1 0"/><limit lower="0" upper="0.04" velocity="0.1" effort="10"/></joint>')
    text.append("</robot>")
    return "\n".join(text)


def user_plant(path):
    """The user arm parsed directly (not through qfb_drake), base welded at the origin."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    return plant, plant.GetFrameByName("tool0")


def user_config(path, **fields) -> SimulationConfig:
    base = dict(arm=str(path), ee_frame="tool0", duration=6.0, control_period=0.0, log_period=0.02,
                offset_axis=[0.3, -0.5, 1.0], offset_angle_deg=60.0, position_offset=POSITION_OFFSET,
                circle=CircleConfig(radius=RADIUS))
    base.update(fields)
    return SimulationConfig(**base)


@pytest.fixture(scope="module")
def user_arm(tmp_path_factory):
    path = tmp_path_factory.mktemp("user_arm") / "user6.urdf"
    path.write_text(user_urdf())
    config = user_config(path)
    return path, config, find_start_pose(config, seeds=8)


def pose_and_cond(plant, frame_E, q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    world = plant.world_frame()
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame_E, np.zeros(3), world, world)
    s = np.linalg.svd(J, compute_uv=False)
    return frame_E.CalcPoseInWorld(context), s[0] / s[-1]


def test_found_q0_is_within_the_joint_limits(user_arm):
    path, _, found = user_arm
    assert found.feasible, found.table()
    plant, _ = user_plant(path)
    assert np.all(found.q0_plant >= plant.GetPositionLowerLimits())
    assert np.all(found.q0_plant <= plant.GetPositionUpperLimits())
    assert found.joint_names == ("j1", "j2", "j3", "j4", "j5", "j6")


def test_fk_at_q0_is_the_requested_start(user_arm):
    """Tool axis z_E down, hand at the circle's start point (centred at the workspace point)
    plus the position offset; IK residual is required below 1e-9."""
    path, _, found = user_arm
    plant, frame_E = user_plant(path)
    X, _ = pose_and_cond(plant, frame_E, found.q0_plant)
    workspace_point = SHOULDER + 0.5 * REACH * np.array([1.0, 0.0, 0.0])
    expected = workspace_point + RADIUS * np.array([1.0, 0.0, 0.0]) + POSITION_OFFSET
    np.testing.assert_allclose(X.translation(), expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [0.0, 0.0, -1.0], rtol=0, atol=1e-9)


def test_cond_along_the_sampled_task_is_below_the_bound(user_arm):
    """Every solved sample: FK on the target (Drake), cond(J) from numpy's SVD below the bound,
    and the samples end at the desired pose X_WD(T) of the run's task."""
    path, config, found = user_arm
    plant, frame_E = user_plant(path)
    check = found.check
    assert len(check.q_samples) == check.samples == len(check.X_samples) > 100
    conds = []
    for q, X_target in zip(check.q_samples, check.X_samples):
        X, c = pose_and_cond(plant, frame_E, q)
        assert np.linalg.norm(X.translation() - X_target.translation()) < 1e-8
        assert (X_target.rotation().inverse() @ X.rotation()).ToAngleAxis().angle() < 1e-8
        assert np.all(q >= plant.GetPositionLowerLimits()) and np.all(q <= plant.GetPositionUpperLimits())
        conds.append(c)
    assert max(conds) < COND_BOUND
    assert max(conds) == pytest.approx(check.max_cond, rel=1e-9)
    task = place_task(pose_and_cond(plant, frame_E, found.q0_plant)[0], config)
    end = task.desired_pose(config.duration)
    assert any(np.allclose(X.GetAsMatrix4(), end.GetAsMatrix4(), atol=1e-12) for X in check.X_samples)


def test_a_run_from_the_found_q0_stays_on_its_path(user_arm):
    """Rate law, continuous control (integrator accuracy 1e-8): e_p(t) = e^(−Kp t) e_p(0)
    (eq. 21) and ‖δq‖ on eq. 22's closed form to 1e-7, joints inside their limits and cond(J)
    below the bound along the logged run."""
    path, config, found = user_arm
    run_config = user_config(path, q0=list(found.q0_plant))
    result = simulate(run_config)
    assert result.completed, result.message
    e_p = result.vectors("e_p")
    np.testing.assert_allclose(e_p[0], POSITION_OFFSET, rtol=0, atol=1e-12)  # e_p = p − p_d
    np.testing.assert_allclose(e_p, np.outer(np.exp(-result.t), e_p[0]), rtol=0, atol=1e-7)
    plant, frame_E = user_plant(path)
    q = result.joint_positions()
    assert np.all(q >= plant.GetPositionLowerLimits()) and np.all(q <= plant.GetPositionUpperLimits())
    assert max(pose_and_cond(plant, frame_E, qk)[1] for qk in q[::10]) < COND_BOUND
    # and the orientation converges as eq. 22's closed form says (ω_d = 0, K0 = 0.2 I)
    expected = closed_form_dq_norm(result.t, math.radians(60.0), 0.2, run_config.feedback)
    np.testing.assert_allclose(result["dq_norm"], expected, rtol=0, atol=1e-7)


def test_start_pose_for_returns_the_plant_vector_or_says_why_not(user_arm):
    path, config, found = user_arm
    plant, frame_E = user_plant(path)
    np.testing.assert_array_equal(start_pose_for(config, plant, frame_E, seeds=8), found.q0_plant)
    with pytest.raises(ValueError, match=r"no start pose fits the task .* no placement fits \(45 tried\)"):
        start_pose_for(config, plant, frame_E, seeds=2, cond_bound=1.5)
    with pytest.raises(ValueError, match="no start pose: none of 2 seeds reaches"):
        start_pose_for(config, plant, frame_E, seeds=2, start_position_W=[3.0, 0.0, 0.4])


def test_qfb_pose_prints_saves_a_config_and_rejects_bad_input(user_arm, tmp_path, capsys):
    path, config, found = user_arm
    task = tmp_path / "task.yaml"
    task.write_text(yaml.safe_dump({k: v for k, v in cfg.to_dict(config).items()
                                    if k in ("duration", "offset_axis", "offset_angle_deg",
                                             "position_offset", "circle")}))
    parser = argparse.ArgumentParser()
    configure_parser(parser)
    argv = ["--arm", str(path), "--ee-frame", "tool0", "--config", str(task), "--seeds", "8",
            "--out", str(tmp_path / "out")]
    # K0 = 0.2 leaves φ = 33.5° after 6 s (eq. 22): no placement can make that run healthy
    assert run(parser.parse_args(argv)) == 2
    assert "the task does not converge in its duration: eq. 22 gives φ 33.5° at 6 s" in capsys.readouterr().err
    assert not (tmp_path / "out" / "start_pose.yaml").exists()
    argv += ["--K0", "2"]  # φ(6 s) = 0.1°
    assert run(parser.parse_args(argv)) == 0
    printed = capsys.readouterr().out
    assert "): FEASIBLE" in printed and "j6" in printed
    saved = cfg.load_yaml(tmp_path / "out" / "start_pose.yaml")  # a valid configuration
    assert saved.q0 == found.q0_by_name()
    assert saved.arm == str(path) and saved.ee_frame == "tool0"
    assert run(parser.parse_args(argv + ["--cond-bound", "0.5"])) == 2
    assert "cond(J) bound must be a finite number > 1" in capsys.readouterr().err
    assert run(parser.parse_args(["--arm", "free_hand", "--out", str(tmp_path / "x")])) == 2
    assert "free hand has no joints" in capsys.readouterr().err


def test_joints_off_the_chain_stay_at_their_defaults(tmp_path):
    """A finger joint on the wrist: locked by the loader at 0 (as the run locks it), so not
    searched and not in cond(J) (its column would be zero)."""
    path = tmp_path / "user6_finger.urdf"
    path.write_text(user_urdf(finger=True))
    found = find_start_pose(user_config(path, duration=2.0), seeds=4)
    assert found.feasible, found.table()
    plant, frame_E = user_plant(path)  # the file as written: 7 positions, the finger free
    finger = plant.GetJointByName("finger_joint").position_start()
    assert found.joint_names == ("j1", "j2", "j3", "j4", "j5", "j6")
    assert found.q0_plant.shape == (6,)  # the run's plant: the finger welded at 0
    q_full = np.insert(found.q0_plant, finger, 0.0) if finger < 6 else np.append(found.q0_plant, 0.0)
    X, _ = pose_and_cond(plant, frame_E, q_full)
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [0.0, 0.0, -1.0], rtol=0, atol=1e-9)


def test_sampled_desired_pose_is_the_desired_trajectory_system():
    """X_WD(t) of the samples = DesiredTrajectory's output (eq. 23 integrated on line)."""
    X_WE0 = RigidTransform(RotationMatrix.MakeXRotation(0.4) @ RotationMatrix.MakeZRotation(1.1),
                           [0.3, -0.2, 0.5])
    config = SimulationConfig(desired_angular_velocity=[0.2, -0.4, 0.3], offset_axis=[1.0, 2.0, -1.0],
                              offset_angle_deg=70.0)
    task = place_task(X_WE0, config)
    samples = sample_task(task, 3.0)
    system = DesiredTrajectory(task.circle, task.q_WD0, constant_angular_velocity(task.w_WD_W))
    simulator = Simulator(system)
    for t, X in list(zip(samples.times, samples.desired()))[::7]:
        simulator.AdvanceTo(t)
        expected = system.GetOutputPort("X_WE_desired").Eval(simulator.get_context())
        np.testing.assert_allclose(X.GetAsMatrix4(), expected.GetAsMatrix4(), rtol=0, atol=1e-12)
    # sampled finely enough: consecutive desired poses within 2 cm and 2.5 deg
    for a, b in zip(samples.desired(), samples.desired()[1:]):
        assert np.linalg.norm(a.translation() - b.translation()) <= 0.02 + 1e-12
        assert (a.rotation().inverse() @ b.rotation()).ToAngleAxis().angle() <= math.radians(2.5) + 1e-12


def test_closing_path_turns_about_the_error_axis_the_shortest_way():
    X_WE0 = RigidTransform(RotationMatrix.MakeYRotation(-0.7), [1.0, 0.0, 0.2])
    config = SimulationConfig(offset_axis=[0.2, 1.0, 0.4], offset_angle_deg=250.0,
                              position_offset=[0.05, 0.0, 0.0])
    samples = sample_task(place_task(X_WE0, config), 1.0)
    R_WD0 = samples.desired()[0].rotation()
    start_error = (R_WD0.inverse() @ X_WE0.rotation()).ToAngleAxis()
    assert start_error.angle() == pytest.approx(math.radians(110.0), abs=1e-12)  # 360 − 250
    np.testing.assert_allclose(samples.closing[0].GetAsMatrix4(), X_WE0.GetAsMatrix4(), atol=1e-12)
    for s, X in zip(samples.closing_fractions, samples.closing):
        np.testing.assert_allclose(X.translation(), samples.desired()[0].translation() + s * np.array(
            [0.05, 0.0, 0.0]), atol=1e-12)
        rest = (R_WD0.inverse() @ X.rotation()).ToAngleAxis()
        assert rest.angle() == pytest.approx(s * start_error.angle(), abs=1e-9)
        if s > 1e-6:
            np.testing.assert_allclose(rest.axis(), start_error.axis(), atol=1e-9)


def _hand_pose_at(arm, q0):
    plant = MultibodyPlant(0.0)
    load_arm(plant, arm)
    plant.Finalize()
    return pose_and_cond(plant, plant.GetFrameByName("hand"), np.asarray(q0))[0]


@pytest.mark.parametrize("centre_E", [None, [-0.1, 0.05, 0.02]])
def test_hand_frame_task_is_the_world_task_rotated_by_R_WE0(centre_E):
    arm = "t3_776"
    X_WE0 = _hand_pose_at(arm, ARMS[arm].q0)
    R = X_WE0.rotation().matrix()
    in_E = dict(offset_axis=[0.3, -0.4, 1.0], desired_angular_velocity=[0.05, 0.1, -0.2],
                position_offset=[0.01, -0.02, 0.005])
    circle_E = dict(normal=[0.0, 0.6, 0.8], first_direction=[1.0, 0.2, 0.0], radius=0.1)
    hand = SimulationConfig(arm=arm, task_frame=TaskFrame.HAND, duration=2.0, offset_angle_deg=50.0,
                            circle=CircleConfig(**circle_E, centre=centre_E), **in_E)
    world = SimulationConfig(
        arm=arm, duration=2.0, offset_angle_deg=50.0,
        circle=CircleConfig(normal=list(R @ circle_E["normal"]),
                            first_direction=list(R @ circle_E["first_direction"]), radius=0.1,
                            centre=None if centre_E is None else list(X_WE0.translation() + R @ centre_E)),
        **{k: list(R @ v) for k, v in in_E.items()})
    a, b = simulate(hand), simulate(world)
    assert a.completed and b.completed, (a.message, b.message)
    assert set(a.columns) == set(b.columns)
    for name in a.columns:
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_shipped_section_v_start_is_unchanged(arm):
    """Default task_frame world: at the registered q0 the desired orientation is tool down,
    RotY(pi), the circle centre is the registered one and p_d(0) = centre + (0.2, 0, 0)
    (models/README.md); and qfb pose reports the registered q0 as it is."""
    spec = ARMS[arm]
    config = SimulationConfig(arm=arm)
    assert config.task_frame == TaskFrame.WORLD
    task = place_task(_hand_pose_at(arm, spec.q0), config)
    R_WD0 = RotationMatrix(np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]]))
    from pydrake.common.eigen_geometry import Quaternion
    angle = (R_WD0.inverse() @ RotationMatrix(Quaternion(task.q_WD0))).ToAngleAxis().angle()
    assert angle < 1e-9
    np.testing.assert_allclose(task.circle.centre, spec.circle_centre, atol=1e-9)
    np.testing.assert_allclose(task.circle(0.0)[0], np.add(spec.circle_centre, [0.2, 0.0, 0.0]), atol=1e-9)
    checked = check_start_pose(config)
    assert checked.source == "registered" and checked.feasible, checked.table()
    assert tuple(checked.q0_plant) == spec.q0
    assert checked.check.max_cond < COND_BOUND


def test_a_run_without_q0_on_a_model_without_a_registered_start_finds_one(user_arm):
    """No q0 and no registered start: the run searches (start_pose_for, the same defaults as
    ``qfb pose``) and starts where ``qfb pose`` says: the same q0, so the same run."""
    path, config, found = user_arm
    result = simulate(user_config(path, duration=1.0))
    assert result.completed, result.message
    default_search = find_start_pose(user_config(path, duration=1.0))
    np.testing.assert_allclose(result.joint_positions()[0], default_search.q0_plant, rtol=0, atol=1e-12)
    assert np.max(np.linalg.norm(result.vectors("e_p") - result.vectors("e_p")[0] *
                                 np.exp(-result.t)[:, None], axis=1)) < 1e-7


def test_screened_starts_that_read_the_same_are_one_row_with_a_count(user_arm):
    """Starts 2π apart on a joint (or otherwise alike) screen identically: one row, counted."""
    from dataclasses import replace as with_fields

    _, _, found = user_arm
    same = with_fields(found, candidates=[found.check] * 3)
    table = same.table()
    assert "3 start solutions (distinct q0) screened, 1 distinct outcome(s):" in table
    assert sum(1 for line in table.splitlines() if line.strip().startswith("0      3")) == 1


def test_qfb_pose_on_a_registered_arm_without_an_ee_frame_saves_its_start(tmp_path, capsys):
    """A registered arm names its own hand frame, so no --ee-frame: the saved file (without an
    ee_frame) loads back as a configuration with the arm's q0 (was a KeyError: 'ee_frame')."""
    from qfb_drake.apps.cli import main
    from qfb_drake.robot.arms import ARMS

    assert main(["pose", "--duration", "0.05", "--out", str(tmp_path / "p")]) == 0
    saved = cfg.load_yaml(tmp_path / "p" / "start_pose.yaml")
    assert saved.arm == "t3_776" and saved.ee_frame is None
    np.testing.assert_allclose(list(saved.q0.values()), ARMS["t3_776"].q0, rtol=0, atol=1e-12)


def test_a_search_for_more_seeds_than_the_limit_is_refused_before_it_starts():
    """Each seed is an inverse-kinematics solve and a stored start: 10^15 of them grew memory
    without bound (a hostile-input audit); refused naming the limit."""
    from qfb_drake.task.start_pose import MAX_SEEDS, validate_search

    validate_search(30.0, MAX_SEEDS)
    for seeds in (MAX_SEEDS + 1, 10 ** 15, 0):
        with pytest.raises(ValueError, match=rf"seeds must be an integer in 1..{MAX_SEEDS}; got {seeds}"):
            validate_search(30.0, seeds)
    from qfb_drake.task.fit import fit_task

    for margin in (float("nan"), -0.1):  # a NaN searched for 13 s before failing
        with pytest.raises(ValueError, match=f"joint margin must be a finite number >= 0; got {margin}"):
            fit_task(SimulationConfig(), joint_margin=margin)
