"""Every model parses, builds a context, simulates briefly, and matches its published geometry."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

from qfb_drake.robot.arms import ARMS, load_arm, models_dir, resolve_arm

REPO = Path(__file__).resolve().parents[1]
IN = 0.0254


def make_plant(name: str) -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    load_arm(plant, resolve_arm(name).url)
    plant.Finalize()
    return plant


@pytest.mark.parametrize("name", sorted(ARMS))
def test_model_parses_builds_and_simulates(name):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    load_arm(plant, resolve_arm(name).url)
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(context, resolve_arm(name).q0)
    plant.get_actuation_input_port().FixValue(context, np.zeros(plant.num_actuators()))
    simulator.AdvanceTo(0.2)  # falls under gravity
    assert np.all(np.isfinite(plant.GetPositions(context)))
    assert np.linalg.norm(plant.GetVelocities(context)) > 0.0


@pytest.mark.parametrize("name", sorted(ARMS))
def test_model_mass_properties_and_actuation(name):
    plant = make_plant(name)
    nv = plant.num_velocities()
    assert nv == len(ARMS[name].q0)
    np.testing.assert_array_equal(plant.MakeActuationMatrix(), np.eye(nv))
    context = plant.CreateDefaultContext()
    M = plant.CalcMassMatrix(context)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)
    for i in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(i))
        if body.name() in ("world", "hand"):
            continue
        inertia = body.default_spatial_inertia()
        assert body.default_mass() > 0.0, body.name()
        eigenvalues = np.linalg.eigvalsh(inertia.CalcRotationalInertia().CopyToFullMatrix3())
        assert eigenvalues.min() > 0.0, body.name()
        assert eigenvalues[0] + eigenvalues[1] >= eigenvalues[2] * (1 - 1e-12), body.name()


def test_t3_776_zero_position_matches_the_published_geometry():
    """Crane & Duffy's T3-776: a23 = 44 in, S4 = 55 in, S6 = 6 in, α45 = α56 = 61°."""
    plant = make_plant("t3_776")
    context = plant.CreateDefaultContext()
    world = plant.world_frame()
    hand = plant.GetFrameByName("hand")
    X_WH = plant.CalcRelativeTransform(context, world, hand)
    np.testing.assert_allclose(X_WH.translation(), [(55 + 6) * IN, 0.0, 44 * IN], atol=1e-12)
    # Hand approach (z) along +x at the zero pose.
    np.testing.assert_allclose(X_WH.rotation().matrix()[:, 2], [1.0, 0.0, 0.0], atol=1e-12)
    # Joint axes in world at q = 0 (the zero-reference table), from the angular Jacobian.
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, hand, np.zeros(3), world, world)
    c, s = np.cos(np.radians(61)), np.sin(np.radians(61))
    expected_axes = np.array([[0, 0, 1], [0, 1, 0], [0, 1, 0], [1, 0, 0], [c, 0, s], [1, 0, 0]]).T
    np.testing.assert_allclose(J[:3], expected_axes, atol=1e-12)
    # The twist between successive wrist axes is 61°; axes 4 and 6 coincide: singular here.
    assert np.linalg.matrix_rank(J, tol=1e-9) == 5


@pytest.mark.parametrize("name", sorted(ARMS))
def test_start_pose_is_tool_down_and_well_conditioned(name):
    """At q0 the hand is at the circle's start with the tool down, rotated 90° about z."""
    arm = ARMS[name]
    plant = make_plant(name)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, arm.q0)
    world, hand = plant.world_frame(), plant.GetFrameByName(arm.ee_frame)
    X_WH = plant.CalcRelativeTransform(context, world, hand)
    np.testing.assert_allclose(X_WH.translation(), np.add(arm.circle_centre, [0.2, 0, 0]), atol=1e-6)
    np.testing.assert_allclose(X_WH.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-6)
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, hand, np.zeros(3), world, world)
    assert np.linalg.cond(J) < 10.0


def test_generated_urdfs_are_up_to_date():
    result = subprocess.run([sys.executable, str(REPO / "tools" / "generate.py"), "--check"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_models_dir_has_the_package_manifest():
    assert (models_dir() / "package.xml").is_file()
    assert (models_dir() / "t3_776.urdf").is_file()
