"""A task that fits the arm (qfb_drake.task.fit) and the first-hour output around it, on
vendor-style descriptions written here: the README's example package (tools/example_description.py:
xacro, package://, STL meshes, a mimic finger, no transmissions) and a TIAGo-like arm whose chain
starts with a prismatic torso lift. The published arms are measured by
experiments/published_arms.py (README, "Your own arm").
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.apps.cli import main
from qfb_drake.apps.pose import configure_parser, fixed_by_user
from qfb_drake.run.config import CircleConfig, SimulationConfig, load_yaml
from qfb_drake.run.health import JointLimits, RunHealth
from qfb_drake.robot.arms import load_arm
from qfb_drake.robot.loading import LoadOptions
from qfb_drake.task.fit import PLANES, Placement, placed_config, placements

TOOL = Path(__file__).resolve().parents[1] / "tools" / "example_description.py"


@pytest.fixture(autouse=True)
def mesh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def write_acme(folder, dof: int = 6) -> Path:
    spec = importlib.util.spec_from_file_location("example_description", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module.write_description(folder, dof)


@pytest.fixture(scope="module")
def acme(tmp_path_factory):
    return write_acme(tmp_path_factory.mktemp("acme"))


def pose_args(argv):
    parser = argparse.ArgumentParser()
    configure_parser(parser)
    return parser.parse_args(argv)


# ----------------------------------------------------------------------------- the order


def test_placements_never_change_what_the_user_fixed():
    config = SimulationConfig()
    every = placements(config)
    assert every[0] == Placement()  # the task as asked first
    changed = [sum(x is not None for x in (p.reach_fraction, p.tilt_deg, p.plane)) for p in every]
    assert changed == sorted(changed)  # fewer changes first
    for fixed, field in (({"start_position"}, "reach_fraction"), ({"tool_direction"}, "tilt_deg"),
                         ({"circle.normal"}, "plane")):
        assert all(getattr(p, field) is None for p in placements(config, fixed)), fixed
    # a given centre fixes the start; a hand-frame task keeps its plane (it turns with the tool)
    centred = SimulationConfig(circle=CircleConfig(centre=[0.5, 0.0, 0.4]))
    assert all(p.reach_fraction is None for p in placements(centred))
    assert all(p.plane is None for p in placements(SimulationConfig(task_frame="hand")))
    assert placements(config, {"start_position", "tool_direction", "circle.normal"}) == [Placement()]


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, -30.0])
def test_a_changed_plane_is_orthonormal_and_turns_with_the_base(yaw_deg):
    yaw = math.radians(yaw_deg)
    forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    for plane, (normal_B, first_B) in PLANES.items():
        c = placed_config(SimulationConfig(), Placement(plane=plane), forward).circle
        n, d = np.array(c.normal), np.array(c.first_direction)
        assert np.linalg.norm(n) == pytest.approx(1.0) and np.dot(n, d) == pytest.approx(0.0, abs=1e-12)
        # the base's frame: x forward, z up
        R = np.column_stack((forward, np.cross([0.0, 0.0, 1.0], forward), [0.0, 0.0, 1.0]))
        np.testing.assert_allclose(R.T @ n, normal_B, atol=1e-12)


def test_what_the_user_gave_is_read_from_every_layer(tmp_path):
    task = tmp_path / "task.yaml"
    task.write_text("circle: {normal: [0, 0, 1]}\n")
    assert fixed_by_user(pose_args([])) == set()
    assert fixed_by_user(pose_args(["--config", str(task)])) == {"circle.normal"}
    assert fixed_by_user(pose_args(["--set", "circle.first_direction=[0, 1, 0]"])) == {"circle.normal"}
    assert fixed_by_user(pose_args(["--tool-direction", "1", "0", "0", "--reach-fraction", "0.4"])) == {
        "tool_direction", "start_position"}


# ----------------------------------------------------------------------------- the default command


@pytest.mark.slow
@pytest.mark.parametrize("dof", [6, 7])
def test_the_default_command_then_the_saved_start_is_healthy_under_strict(dof, tmp_path, capsys):
    """The default task on the example package: on the 6-joint arm its vertical circle meets the
    wrist singularity (README), so `qfb pose` changes the placement and says what; the 7-joint
    one takes it as asked. Either way the saved start runs healthy under --strict."""
    acme = write_acme(tmp_path / "desc", dof)
    pose_out, run_out = tmp_path / "pose", tmp_path / "run"
    code = main(["pose", "--arm", str(acme), "--trust-xacro", "--ee-frame", "tool0", "--out", str(pose_out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    if dof == 6:
        assert "the task as asked does not fit (" in printed and "; changed: " in printed
    else:
        assert "the task as asked fits" in printed
    assert "(run checked: completed)" in printed
    rows = [line for line in printed.splitlines() if line.strip()[:2].strip().isdigit()
            and ("feasible" in line or "sample" in line)]
    assert len(rows) == len(set(r.split(None, 1)[1] for r in rows))  # identical outcomes counted once
    saved = pose_out / "start_pose.yaml"
    header = saved.read_text().splitlines()[:4]
    assert any(("changed: " if dof == 6 else "as asked fits") in line for line in header)
    code = main(["--config", str(saved), "--out", str(run_out), "--no-replay", "--strict", "--quiet"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    health = yaml_load(filename=str(run_out / "run.yaml"))["health"]
    assert health["status"] == "completed"
    assert load_yaml(run_out / "run.yaml").q0 == load_yaml(saved).q0


def test_when_nothing_fits_nothing_is_written_and_the_tries_are_listed(acme, tmp_path, capsys):
    """Everything fixed (start, tool direction, plane) on the infeasible vertical circle: one
    try, its reason, exit 1 and no start_pose.yaml."""
    out = tmp_path / "pose"
    code = main(["pose", "--arm", str(acme), "--trust-xacro", "--ee-frame", "tool0", "--out", str(out), "--seeds", "4",
                 "--set", "circle.normal=[0, 1, 0]", "--tool-direction", "0", "0", "-1",
                 "--start-position", "0.6697", "0.0", "0.29"])
    printed = capsys.readouterr().out
    assert code == 1, printed
    assert "no placement fits (1 tried):" in printed and "no start_pose.yaml written" in printed
    assert "    as asked: " in printed
    assert not (out / "start_pose.yaml").exists()


# ----------------------------------------------------------------------------- prismatic units


def tiago_like_urdf() -> str:
    """A torso lift (prismatic, 0–0.35 m, 0.07 m/s) under a 6R arm with a spherical wrist."""
    def link(name, mass=1.0):
        return (f'<link name="{name}"><inertial><mass value="{mass}"/><inertia ixx="0.01" iyy="0.01" '
                'izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>')
    joints = [("torso_lift_joint", "prismatic", "base_link", "torso", "0 0 0.6", "0 0 1", 0.0, 0.35, 0.07),
              ("arm_1", "revolute", "torso", "a1", "0 0 0.2", "0 0 1", -2.7, 2.7, 2.0),
              ("arm_2", "revolute", "a1", "a2", "0 0 0", "0 1 0", -1.5, 1.5, 2.0),
              ("arm_3", "revolute", "a2", "a3", "0 0 0.4", "0 1 0", -2.3, 2.3, 2.0),
              ("arm_4", "revolute", "a3", "a4", "0.35 0 0", "1 0 0", -2.0, 2.0, 2.0),
              ("arm_5", "revolute", "a4", "a5", "0 0 0", "0 1 0", -2.0, 2.0, 2.0),
              ("arm_6", "revolute", "a5", "a6", "0 0 0", "1 0 0", -2.0, 2.0, 2.0)]
    text = ['<?xml version="1.0"?>', '<robot name="tiago_like">', link("base_link", 20.0)]
    for name, kind, parent, child, xyz, axis, lo, hi, v in joints:
        text += [link(child), f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
                 f'<child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>'
                 f'<limit lower="{lo}" upper="{hi}" velocity="{v}" effort="100"/></joint>']
    text += ['<link name="tool"/><joint name="tool_joint" type="fixed"><parent link="a6"/><child link="tool"/>'
             '<origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/></joint>', "</robot>"]
    return "\n".join(text)


def test_a_prismatic_joint_is_reported_in_metres(tmp_path):
    path = tmp_path / "tiago_like.urdf"
    path.write_text(tiago_like_urdf())
    plant = MultibodyPlant(0.0)
    load_arm(plant, str(path), LoadOptions(ee_frame="tool"))
    plant.Finalize()
    limits = JointLimits.from_plant(plant)
    assert limits.kinds == ("prismatic",) + ("revolute",) * 6  # Drake's joint types
    h = RunHealth(completed=True, message="completed", ticks=10, final_angle=0.0, final_time=1.0,
                  final_position_error=0.0, peak_position_error=0.0, initial_position_error=0.0,
                  joint_names=limits.names, joint_kinds=limits.kinds,
                  peak_speeds=(0.14,) + (0.1,) * 6, speed_limits=tuple(limits.velocity_upper),
                  peak_speed_ratios=(2.0,) + (0.05,) * 6, limit_excess=(0.02, 0.03) + (0.0,) * 5,
                  limit_excess_times=(0.5,) * 7, first_breach_times=(0.4,) * 7,
                  peak_torques=(math.nan,) * 7, effort_limits=(100.0,) * 7)
    text = " | ".join(h.warnings())
    assert "joint torso_lift_joint at 0.14 m/s, 2 × its velocity limit" in text
    assert "joint torso_lift_joint 0.02 m past its limit" in text
    assert "joint arm_1 0.03 rad past its limit" in text
    assert "limits 0.03 rad past (arm_1)" in h.summary_line()
    back = RunHealth.from_dict(h.to_dict())
    assert back.joint_kinds == limits.kinds and back.warnings() == h.warnings()


# ----------------------------------------------------------------------------- a run without q0


def test_a_run_without_q0_prints_and_stores_the_start_it_found(tmp_path, capsys):
    """The TIAGo-like arm has no registered start: the run finds one (fit_task), prints it and
    writes it into run.yaml by joint name; rerunning run.yaml starts there without a search."""
    path = tmp_path / "tiago_like.urdf"
    path.write_text(tiago_like_urdf())
    flags = ["--arm", str(path), "--ee-frame", "tool", "--duration", "0.5", "--no-replay", "--quiet",
             "--set", "health.final_angle_tolerance_deg=180"]
    assert main([*flags, "--out", str(tmp_path / "a")]) == 0
    printed = capsys.readouterr().out
    assert "start pose found for" in printed and "torso_lift_joint=" in printed
    page = (tmp_path / "a" / "index.html").read_text()  # the torso's speed in its own units
    row = page.split("max |θ̇_i| (prismatic)")[1].split("</tr>")[0]
    assert row.rstrip().endswith("<td class=\"name\">m/s</td>"), row
    record = load_yaml(tmp_path / "a" / "run.yaml").q0
    assert set(record) == {"torso_lift_joint", "arm_1", "arm_2", "arm_3", "arm_4", "arm_5", "arm_6"}
    assert main(["--config", str(tmp_path / "a" / "run.yaml"), "--out", str(tmp_path / "b"),
                 "--no-replay", "--quiet"]) == 0
    again = capsys.readouterr().out
    assert "start pose found" not in again  # the stored q0 was used
    first = np.load(tmp_path / "a" / "run.npz")
    second = np.load(tmp_path / "b" / "run.npz")
    np.testing.assert_array_equal(first["q_torso_lift_joint"][:1], second["q_torso_lift_joint"][:1])
    np.testing.assert_allclose(first["q_arm_3"], second["q_arm_3"], rtol=0, atol=1e-12)
