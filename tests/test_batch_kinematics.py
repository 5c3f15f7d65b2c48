"""The vectorised kinematics (qfb_drake.robot.batch_kinematics) against Drake's MultibodyPlant:
hand pose, J, V = J v and J̇v of random states of every shipped arm and of vendor-style arms,
to 1e-12 (issue 16, point 1)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from qfb_drake.robot.arms import ARMS, load_arm
from qfb_drake.robot.batch_kinematics import from_arm
from qfb_drake.robot.loading import LoadOptions


def plant_of(url: str, options=None):
    plant = MultibodyPlant(0.0)
    loaded = load_arm(plant, url, options)
    plant.Finalize()
    return plant, plant.GetFrameByName(loaded.ee_frame, loaded.model)


def assert_matches_the_plant(plant, frame_E, runs: int = 40, seed: int = 0) -> None:
    kinematics = from_arm(plant, frame_E)
    n = kinematics.num_joints
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-np.pi, np.pi, (runs, n)), rng.uniform(-3.0, 3.0, (runs, n))
    sample = kinematics.evaluate(q, v)
    pose_only = kinematics.evaluate(q)
    context, W = plant.CreateDefaultContext(), plant.world_frame()
    for j in range(runs):
        plant.SetPositions(context, q[j])
        plant.SetVelocities(context, v[j])
        X = plant.CalcRelativeTransform(context, W, frame_E)
        J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame_E, np.zeros(3), W, W)
        bias = plant.CalcBiasSpatialAcceleration(context, JacobianWrtVariable.kV, frame_E, np.zeros(3), W, W)
        R = np.array([x[j] for x in sample.R_WE]).reshape(3, 3)
        np.testing.assert_allclose(R, X.rotation().matrix(), rtol=0, atol=1e-12)
        np.testing.assert_allclose([x[j] for x in sample.p_WE_W], X.translation(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(sample.J[j], J, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(pose_only.J[j], sample.J[j])
        np.testing.assert_allclose(sample.V_WE_W[:, j], J @ v[j], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sample.AsBias_WE_W[:, j], bias.get_coeffs(), rtol=0, atol=1e-11)


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_shipped_arms(arm):
    assert_matches_the_plant(*plant_of(ARMS[arm].url))


def test_vendor_arms(tmp_path):
    """Vendor-style URDFs: base_link root, tool0 on a fixed joint; a gripper whose fingers the
    loader locks (off the chain to tool0); the base placed with an offset and a rotation."""
    from test_vendor_models import arm_urdf, write

    plain = write(tmp_path / "plain.urdf", arm_urdf())
    assert_matches_the_plant(*plant_of(str(plain), LoadOptions(ee_frame="tool0")), seed=1)
    gripper = write(tmp_path / "gripper.urdf", arm_urdf(gripper=True, name="with_gripper"))
    assert_matches_the_plant(*plant_of(str(gripper), LoadOptions(ee_frame="tool0")), seed=2)
    placed = LoadOptions(ee_frame="tool0", base_position=(0.3, -0.2, 0.5), base_rpy_deg=(10.0, -20.0, 35.0))
    assert_matches_the_plant(*plant_of(str(plain), placed), seed=3)

