"""The README's "Your own arm" walk-through on the package tools/example_description.py writes:
the package is a valid vendor-style description (deterministic, loads with the traits the
loader reports), ``qfb pose`` finds a start along a short task, and ``qfb`` runs from the saved
YAML to a healthy end (``--strict`` exits 0 only without health warnings).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.robot.arms import load_arm
from qfb_drake.apps.cli import main
from qfb_drake.run.config import load_yaml
from qfb_drake.robot.loading import LoadOptions

TOOL = Path(__file__).resolve().parents[1] / "tools" / "example_description.py"


def _tool():
    spec = importlib.util.spec_from_file_location("example_description", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(autouse=True)
def mesh_cache(tmp_path, monkeypatch):
    """Converted meshes go to a cache inside the test's folder, not the user's."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def _files(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("dof", [6, 7])
def test_the_package_is_deterministic_and_loads_with_its_traits(tmp_path, dof):
    tool = _tool()
    top = tool.write_description(tmp_path / "a", dof)
    tool.write_description(tmp_path / "b", dof)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    package = top.parents[1]
    assert (package / "package.xml").is_file() and top.name.endswith(".urdf.xacro")
    assert len(list((package / "meshes" / "visual").glob("*.stl"))) == len(list((package / "meshes" / "collision").glob("*.stl")))

    plant = MultibodyPlant(0.0)
    arm = load_arm(plant, str(top), LoadOptions(ee_frame="tool0", trust_xacro=True))
    plant.Finalize()
    notes = " | ".join(arm.summary.notes)
    for trait in ("<collision>", "STL visual mesh", "<mimic>", "finger_left = 0, finger_right = 0",
                  "no <transmission>", "joint damping"):
        assert trait in notes, (trait, notes)
    assert plant.num_actuators() == plant.num_positions() == dof  # fingers locked, one motor a joint
    # FK at q = 0 against the tool's own layout: the flange at (0.49, 0, 0.73), tool0's z along +x
    context = plant.CreateDefaultContext()
    X_WT = plant.GetFrameByName("tool0").CalcPoseInWorld(context)
    np.testing.assert_allclose(X_WT.translation(), [0.49, 0.0, 0.73], atol=1e-12)
    np.testing.assert_allclose(X_WT.rotation().matrix()[:, 2], [1.0, 0.0, 0.0], atol=1e-12)
    # the root welded is base_link (the ROS-I "base" link hangs from it)
    assert plant.GetBodyByName("base_link").is_floating_base_body() is False


def test_pose_then_run_from_the_saved_yaml_is_healthy(tmp_path, capsys):
    top = _tool().write_description(tmp_path / "desc")
    pose_out, run_out = tmp_path / "pose", tmp_path / "run"
    # 3 s converge with K0 = 3: tan(φ/4) = tan(22.5°) e^(−4.5), φ ≈ 1° (a run must converge)
    code = main(["pose", "--arm", str(top), "--trust-xacro", "--ee-frame", "tool0", "--set", "circle.normal=[0, 0, 1]",
                 "--duration", "3", "--K0", "3", "--seeds", "4", "--out", str(pose_out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "): FEASIBLE" in printed
    saved = pose_out / "start_pose.yaml"
    code = main(["--config", str(saved), "--out", str(run_out), "--no-replay", "--strict"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "health: completed |" in printed
    assert "  warning: " not in printed  # the lines listing rule breaches
    health = yaml_load(filename=str(run_out / "run.yaml"))["health"]
    assert health["status"] == "completed" and json.loads(health["warnings"]) == []
    assert health["closed_form"] and health["orientation_gap"] < 1e-3  # eq. 22 followed
    assert load_yaml(run_out / "run.yaml").q0 == load_yaml(saved).q0  # the run started at the found q0
