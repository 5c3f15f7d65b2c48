"""Closed loop through a wrist singularity (exact: detected; damped: survived) and the null-space
terms on the 7-DOF arm (the hand unmoved by them, the joints centred or their self-motion damped).

The T3-776-like arm's 61°/61° wrist is singular where axes 4 and 6 line up (q5 = π here). A
150° orientation error about world x drives q5 through π. At the default 1 ms hold the exact
law's ticks step over the singular point with σ_min/σ_max ≈ 1e-2 at both: only the sign change
of det J between the ticks shows it, and the run must stop on it. The damped inverse passes.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from qfb_drake import SimulationConfig, simulate
from qfb_drake.run.diagram import build_diagram
from qfb_drake.core.inverse import InverseSettings, JointRanges, ResolvedInverse

THROUGH_THE_WRIST = dict(arm="t3_776", offset_axis=[1.0, 0.0, 0.0], offset_angle_deg=150.0,
                         K0=1.0, duration=20.0)


@pytest.mark.parametrize("implementation", ["fused", "modular"])
def test_exact_inverse_stops_where_the_ticks_step_over_the_wrist_singularity(implementation):
    result = simulate(SimulationConfig(implementation=implementation, **THROUGH_THE_WRIST))
    assert not result.completed
    assert "det J changed sign between the last control update" in result.message
    ratio = result["sigma_min"] / result["sigma_max"]
    assert ratio.min() > 1e-3  # never below the tolerance at a logged tick: only the sign shows it
    q5 = result["q_joint5"]
    assert abs(q5[-1] - np.pi) < 0.1  # it stopped at the wrist flip (q5 → π)
    assert np.all(np.isfinite(result["dq_norm"]))


def test_damped_inverse_passes_the_wrist_singularity_and_logs_its_damping():
    config = SimulationConfig(inverse="damped", damping_threshold=0.05, damping_max=0.05,
                              **THROUGH_THE_WRIST)
    result = simulate(config)
    assert result.completed, result.message
    assert result["dq_norm"][-1] < 0.05  # ‖δq‖ started at sin(75°) = 0.97
    sigma_min, damping = result["sigma_min"], result["damping"]
    assert sigma_min.min() < 1e-3  # it went through (σ_min ≈ 0 at the flip)
    # λ² = (1 − (σ_min/ε)²) λ_max² below ε, 0 above: the logged damping is that law.
    expected = np.where(sigma_min < 0.05, (1 - (sigma_min / 0.05) ** 2) * 0.05 ** 2, 0.0)
    np.testing.assert_allclose(damping, expected, rtol=1e-9, atol=1e-15)
    assert damping.max() > 0.5 * 0.05 ** 2
    # It passed, but not as a healthy run: the record says where J degenerated.
    assert result.health.status.startswith("completed with warnings")
    assert any("σ_min/σ_max of J fell" in w for w in result.health.warnings())


def test_continuous_time_exact_control_stops_at_the_tolerance():
    result = simulate(SimulationConfig(control_period=0.0, **THROUGH_THE_WRIST))
    assert not result.completed
    assert "singular" in result.message


def _joint_range_cost(result, ranges: JointRanges):
    q = result.joint_positions()
    b = ranges.bounded
    lo, hi = ranges.lower[b], ranges.upper[b]
    return -np.sum(((q[:, b] - 0.5 * (lo + hi)) / (hi - lo)) ** 2, axis=1) / (2 * q.shape[1])


@pytest.mark.slow
@pytest.mark.parametrize("implementation", ["fused", "modular"])
def test_joint_centring_does_not_move_the_hand_and_centres_the_joints(implementation):
    """Liégeois's term is in the null space: in continuous time the hand's logs are those of the
    plain law (to the integration accuracy, 1e-8), while the joint-range criterion H rises."""
    base = dict(arm="srs7", duration=20.0, control_period=0.0, implementation=implementation)
    plain = simulate(SimulationConfig(**base))
    centred = simulate(SimulationConfig(nullspace_gain=20.0, **base))
    assert plain.completed and centred.completed
    for column in ("dq_norm", "e_p_x", "e_p_y", "e_p_z", "p_WE_x", "p_WE_z"):
        np.testing.assert_allclose(centred[column], plain[column], rtol=0, atol=1e-8, err_msg=column)
    plant = build_diagram(SimulationConfig(arm="srs7")).plant
    ranges = JointRanges(plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())
    H_plain, H_centred = _joint_range_cost(plain, ranges), _joint_range_cost(centred, ranges)
    assert H_centred[-1] > H_plain[-1] + 0.1 * abs(H_plain[-1] - H_plain[0])
    assert np.max(np.abs(centred.joint_positions()[-1] - plain.joint_positions()[-1])) > 0.05


@pytest.mark.slow
@pytest.mark.parametrize("joint_level", ["kinematic", "computed_torque"])
def test_null_space_damping_stops_the_self_motion_of_the_acceleration_law(joint_level):
    base = dict(arm="srs7", law="acceleration", joint_level=joint_level, duration=20.0,
                start_at_rest=True)
    built = build_diagram(SimulationConfig(arm="srs7"))
    plant, context = built.plant, built.plant.CreateDefaultContext()
    hand = plant.GetFrameByName("hand")

    def self_motion_speed(result):
        q, v = result.joint_positions(), np.stack([result[f"v_{n}"] for n in result.joint_names], 1)
        speeds = []
        for k in range(len(result.t) // 2, len(result.t), 50):  # second half of the run
            plant.SetPositions(context, q[k])
            J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, hand, np.zeros(3),
                                                  plant.world_frame(), plant.world_frame())
            speeds.append(np.linalg.norm(ResolvedInverse(J, InverseSettings()).project(v[k])))
        return max(speeds)

    free = simulate(SimulationConfig(**base))
    damped = simulate(SimulationConfig(nullspace_damping=5.0, **base))
    assert free.completed and damped.completed
    assert self_motion_speed(damped) < 0.2 * self_motion_speed(free)
    assert abs(damped["dq_norm"][-1] - free["dq_norm"][-1]) < 1e-3  # the task is unchanged
