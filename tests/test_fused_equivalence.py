"""``implementation: fused`` against ``modular``: the same logs to 1e-9, and the fast pieces alone.

The fused laws (qfb_drake.systems.FusedResolvedRate / FusedResolvedAcceleration) exist for speed
(bench/control_loop.py); the modular chain HandKinematics → QuaternionError → law is the
reference. Closed loop: every logged column of the section-V task, both laws, both feedback
forms, both joint levels, the three sign policies (the hybrid one starting with h = −1 through a
flipped desired quaternion), continuous-time control, a rotating desired orientation (the fused
law then reads the trajectory's ports) and a run that stops on a singular Jacobian must agree
to 1e-9 (they agree to ~1e-15: only the rounding of a few sums differs). The float variants of
quaternion.py / control_terms.py and ResolvedInverse are checked against their numpy originals
on random inputs, including exact half-turns. Tests never assert speed.
"""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake import SimulationConfig, simulate
from qfb_drake import quaternion as quat
from qfb_drake.control_terms import (
    NonFiniteSignalError, ResolvedInverse, SingularJacobianError, solve_resolved,
)

TOLERANCE = 1e-9


def random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# -- the fast pieces alone ----------------------------------------------------------------------


def test_float_rotation_matches_the_rotation_matrix():
    """rotate_floats (used by error_in_world and the fused laws) against eq. 9's matrix form."""
    rng = np.random.default_rng(1988)
    for a in random_quaternions(rng, 200):
        v = rng.normal(size=3)
        np.testing.assert_allclose(quat.rotate_floats(a, v), quat.to_rotation_matrix(a) @ v,
                                   rtol=0, atol=1e-14)


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)])
def test_extraction_is_exact_at_a_half_turn(axis):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    R = 2.0 * np.outer(a, a) - np.eye(3)  # exactly symmetric: w = 0 exactly (test_sign_policies)
    q = quat.from_rotation_matrix(R)
    assert q[0] == 0.0
    np.testing.assert_allclose(np.abs(q[1:]), np.abs(a), rtol=0, atol=1e-15)


@pytest.mark.parametrize("n", [6, 7, 12])
def test_resolved_inverse_equals_solve_resolved(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        J = rng.normal(size=(6, n))
        inverse = ResolvedInverse(J, 1e-6)
        for _ in range(2):  # one factorisation, several right-hand sides
            V = rng.normal(size=6)
            np.testing.assert_allclose(inverse.solve(V), solve_resolved(J, V, 1e-6), rtol=1e-10, atol=1e-12)


def test_resolved_inverse_near_and_below_the_tolerance_decides_as_solve_resolved():
    rng = np.random.default_rng(3)
    U, _, Vt = np.linalg.svd(rng.normal(size=(6, 6)))
    V = rng.normal(size=6)
    for ratio in (3e-6, 1.5e-6):  # above the tolerance, but below what the cheap bound certifies
        J = U @ np.diag([1.0, 0.8, 0.5, 0.3, 0.1, ratio]) @ Vt
        np.testing.assert_allclose(ResolvedInverse(J, 1e-6).solve(V), solve_resolved(J, V, 1e-6),
                                   rtol=1e-9)
    J = U @ np.diag([1.0, 0.8, 0.5, 0.3, 0.1, 5e-7]) @ Vt
    with pytest.raises(SingularJacobianError, match="sigma_min/sigma_max"):
        ResolvedInverse(J, 1e-6).solve(V)
    with pytest.raises(SingularJacobianError):
        ResolvedInverse(np.zeros((6, 6)), 1e-6).solve(V)
    with pytest.raises(NonFiniteSignalError):
        ResolvedInverse(U, 1e-6).solve(np.array([np.nan, 0, 0, 0, 0, 0]))
    J_nan = U.copy()
    J_nan[2, 3] = np.nan
    with pytest.raises(NonFiniteSignalError):
        ResolvedInverse(J_nan, 1e-6).solve(V)


# -- the closed loop ----------------------------------------------------------------------------


def assert_same_logs(config: SimulationConfig) -> None:
    results = {impl: simulate(SimulationConfig(**{**config.__dict__, "implementation": impl}))
               for impl in ("modular", "fused")}
    modular, fused = results["modular"], results["fused"]
    assert fused.completed == modular.completed, (modular.message, fused.message)
    assert fused.message == modular.message
    assert set(fused.columns) == set(modular.columns)
    assert len(fused.t) == len(modular.t) > 10
    for name, values in modular.columns.items():
        np.testing.assert_allclose(fused[name], values, rtol=0, atol=TOLERANCE, err_msg=name)


@pytest.mark.parametrize("joint_level", ["kinematic", "computed_torque"])
@pytest.mark.parametrize("feedback", ["quaternion", "euler"])
@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_section_v_fused_equals_modular(law, feedback, joint_level):
    assert_same_logs(SimulationConfig(arm="t3_776", law=law, feedback=feedback,
                                      joint_level=joint_level, duration=1.5))


@pytest.mark.parametrize("law,joint_level", [("rate", "kinematic"), ("rate", "computed_torque"),
                                             ("acceleration", "computed_torque")])
def test_redundant_arm_fused_equals_modular(law, joint_level):
    assert_same_logs(SimulationConfig(arm="srs7", law=law, joint_level=joint_level, duration=1.5))


@pytest.mark.parametrize("policy", ["shortest", "continuous", "hybrid"])
@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_sign_policies_with_memory_fused_equals_modular(policy, law):
    # q_WD in the other hemisphere, 160° off: δη(0) < 0, so hybrid starts at h = −1 and
    # continuous unwinds; the memory (q_WE sign, h, switch count) is exercised every tick.
    assert_same_logs(SimulationConfig(
        arm="t3_776", law=law, feedback="euler" if law == "acceleration" else "quaternion",
        sign_policy=policy, flip_desired_quaternion=True, offset_angle_deg=160.0,
        offset_axis=[0.3, 0.2, 1.0], K0=1.0, duration=1.5, joint_level="kinematic"))


@pytest.mark.parametrize("joint_level", ["kinematic", "computed_torque"])
def test_continuous_time_control_fused_equals_modular(joint_level):
    assert_same_logs(SimulationConfig(arm="t3_776", joint_level=joint_level, control_period=0.0,
                                      sign_policy="hybrid", duration=1.0))


def test_rotating_desired_orientation_through_the_ports():
    assert_same_logs(SimulationConfig(arm="t3_776", desired_angular_velocity=[0.0, 0.0, 0.3],
                                      law="acceleration", joint_level="computed_torque",
                                      duration=1.5))


def test_a_stop_on_a_singular_jacobian_is_the_same():
    # σ_min/σ_max of the section-V start is ~0.2: a tolerance of 0.25 stops the run at once.
    config = SimulationConfig(arm="t3_776", singular_tolerance=0.25, duration=1.0)
    results = {impl: simulate(SimulationConfig(**{**config.__dict__, "implementation": impl}))
               for impl in ("modular", "fused")}
    assert not results["modular"].completed and not results["fused"].completed
    assert results["fused"].message == results["modular"].message


@pytest.mark.parametrize("bad", [dict(kinematics="zero_reference"), dict(orientation_noise_deg=1.0),
                                 dict(arm="free_hand")])
def test_fused_rejects_what_it_does_not_compute(bad):
    from qfb_drake.config import validate

    with pytest.raises(ValueError, match="'implementation'"):
        validate(SimulationConfig(implementation="fused", **bad))
