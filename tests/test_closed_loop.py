"""The closed loop: the paper's convergence claims, measured, for both joint levels.

With ω_d = 0 and ideal rate servos, eq. 22 has the fixed-axis closed form of
:mod:`qfb_drake.core.closed_form`; the position error obeys eq. 21, e_p(t) = e^(−Kp t) e_p(0). Under
computed torque on the exact plant (starting on the command) the same must hold. Continuous-time
control (control_period = 0) with integrator accuracy 1e-8 gives errors ~1e-9; the tolerances
below (1e-7 in ‖δq‖, 1e-7 m in e_p) leave a 100× margin yet are far below any modelling slip,
which shows up at the 1e-2 level.
"""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake.core import formulas
from qfb_drake import SimulationConfig, simulate
from qfb_drake.core.closed_form import dq_norm as closed_form_dq_norm
from qfb_drake.core.choices import FeedbackForm

K0 = 0.5
DURATION = 6.0


def random_case(seed: int):
    """A random initial orientation error (axis uniform on the sphere, angle 10..150 deg)."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    angle = rng.uniform(10.0, 150.0)
    position_offset = 0.01 * rng.normal(size=3)
    return axis, angle, position_offset


def rate_config(arm, joint_level, seed, feedback=FeedbackForm.QUATERNION):
    axis, angle, offset = random_case(seed)
    return SimulationConfig(
        arm=arm, joint_level=joint_level, feedback=feedback, offset_axis=list(axis),
        offset_angle_deg=angle, position_offset=list(offset), K0=K0, duration=DURATION,
        control_period=0.0, log_period=0.02,
    )


def assert_follows_eq22(result, tolerance=1e-7):
    """‖δq‖(t) equals the fixed-axis closed form, V never increases, e_p = e^(−t) e_p(0)."""
    assert result.completed, result.message
    config = result.config
    phi0 = np.radians(config.offset_angle_deg)
    expected = closed_form_dq_norm(result.t, phi0, K0, config.feedback)
    np.testing.assert_allclose(result["dq_norm"], expected, rtol=0, atol=tolerance)
    # eq. 29/32: V̇ = −δqᵀ K0 e0 ≤ 0; sampled V may only fall (rounding ~1e-15).
    assert np.all(np.diff(result["V"]) <= 1e-12), "V increased"
    e_p = result.vectors("e_p")
    np.testing.assert_allclose(e_p, np.outer(np.exp(-result.t), e_p[0]), rtol=0, atol=tolerance)


@pytest.mark.parametrize("joint_level", ["kinematic", pytest.param("computed_torque", marks=pytest.mark.slow)])
@pytest.mark.parametrize("arm,seed", [("t3_776", 1), ("t3_776", 2), ("srs7", 3)])
def test_rate_law_quaternion_feedback_follows_closed_form(arm, seed, joint_level):
    result = simulate(rate_config(arm, joint_level, seed))
    assert_follows_eq22(result)
    # Converging: by the closed form, ‖δq‖(6 s)/‖δq‖(0) ≤ 0.35 for start angles 10..150 deg.
    assert result["dq_norm"][-1] < 0.4 * result["dq_norm"][0]


@pytest.mark.parametrize("joint_level", ["kinematic", pytest.param("computed_torque", marks=pytest.mark.slow)])
def test_rate_law_euler_feedback_follows_closed_form(joint_level):
    result = simulate(rate_config("t3_776", joint_level, 4, FeedbackForm.EULER_ROTATION))
    assert_follows_eq22(result)


def test_discrete_control_converges_to_continuous_as_period_shrinks():
    """A 1 ms zero-order hold differs from continuous control by O(K0 h) relative."""
    base = rate_config("t3_776", "kinematic", 5)
    base.duration = 3.0
    continuous = simulate(base)
    errors = []
    for period in (2e-3, 1e-3):
        base.control_period = period
        discrete = simulate(base)
        errors.append(np.abs(discrete["dq_norm"] - continuous["dq_norm"]).max())
    assert errors[1] < 0.6 * errors[0]  # first order: halving h halves the error
    assert errors[1] < 1e-3


@pytest.mark.parametrize("joint_level", ["kinematic", "computed_torque"])
@pytest.mark.parametrize("feedback", [FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION])
def test_acceleration_law_lyapunov_and_position_error(joint_level, feedback):
    """Eq. 34 with eq. 40 or 44: V of eq. 37 never increases (eq. 41); with Kp = 1, Kv = 2
    (critical damping) and no initial velocity error, e_p(t) = (1 + t) e^(−t) e_p(0) (eq. 35)."""
    axis, angle, offset = random_case(6)
    config = SimulationConfig(
        law="acceleration", joint_level=joint_level, feedback=feedback, offset_axis=list(axis),
        offset_angle_deg=angle, position_offset=list(offset), Kp=1.0, Kv=2.0, Kw=2.0,
        duration=DURATION, control_period=0.0, log_period=0.02,
    )
    result = simulate(config)
    assert result.completed, result.message
    assert np.all(np.diff(result["V_eq37"]) <= 1e-9), "V of eq. 37 increased"
    e_p = result.vectors("e_p")
    t = result.t
    np.testing.assert_allclose(e_p, np.outer((1 + t) * np.exp(-t), e_p[0]), rtol=0, atol=1e-7)
    # Linearised (δq ≈ φ/2): φ̈ + 2φ̇ + φ/2 = 0, slowest mode e^(−(1 − 1/√2) t) = 0.17 at 6 s.
    assert result["dq_norm"][-1] < 0.5 * result["dq_norm"][0]


@pytest.mark.parametrize("implementation", ["fused", "modular"])
@pytest.mark.parametrize(
    "slip",
    ["dq_D used as if in W", "sign of dq flipped"],
)
def test_a_sign_or_frame_slip_is_caught(monkeypatch, slip, implementation):
    """The section V start (desired = tool down, R_WD = RotY(π); error about world z) maps
    δq_W = R_WD δq_D to −δq_D, so either slip reverses the feedback: the checks above fail.
    Both implementations take the error from :mod:`qfb_drake.core.formulas`, so one slip there
    reaches both."""
    if slip == "dq_D used as if in W":
        monkeypatch.setattr(formulas, "rotate", lambda q_WD, dq_D: tuple(dq_D))
    else:
        original = formulas.quaternion_error
        monkeypatch.setattr(formulas, "quaternion_error",
                            lambda q_WD, q_WE: (lambda d: (d[0], tuple(-x for x in d[1])))(original(q_WD, q_WE)))
    config = SimulationConfig(duration=3.0, control_period=0.0, K0=K0, offset_angle_deg=60.0,
                              log_period=0.02, implementation=implementation)
    result = simulate(config)
    with pytest.raises(AssertionError):
        assert_follows_eq22(result)
    assert result["dq_norm"][-1] > result["dq_norm"][0]  # the error grows


def test_the_unslipped_section_v_start_passes_the_same_check():
    config = SimulationConfig(duration=3.0, control_period=0.0, K0=K0, offset_angle_deg=60.0,
                              log_period=0.02)
    assert_follows_eq22(simulate(config))


@pytest.mark.slow
def test_orientation_spin_with_desired_angular_velocity():
    """ω_d ≠ 0 (desired frame spinning about the world vertical, eq. 23 on line): the error
    still decays as the closed form, since the error obeys the same ODE in the moving frame
    (eq. 22 in the error variables: d/dt δq_W depends on ω − ω_d only through eq. 26)."""
    config = SimulationConfig(duration=6.0, control_period=0.0, K0=K0, offset_angle_deg=60.0,
                              desired_angular_velocity=[0.0, 0.0, 0.5], log_period=0.02)
    result = simulate(config)
    assert result.completed, result.message
    assert np.all(np.diff(result["V"]) <= 1e-12)
    assert result["dq_norm"][-1] < 0.3 * result["dq_norm"][0]


@pytest.mark.parametrize("implementation", ["modular", "fused"])
def test_computed_torque_starts_on_the_command_with_hybrid_memory(implementation):
    """δη(0) < 0 (desired quaternion flipped) under the hybrid policy: h(0) = −1 comes from an
    initialization event, and v(0) = θ̇_C(0) must be computed with it, or the joint servo starts
    off its command and eq. 22's closed form is missed by ~1e-2 (V even rises at first)."""
    axis, angle, offset = random_case(7)
    config = SimulationConfig(
        joint_level="computed_torque", sign_policy="hybrid", flip_desired_quaternion=True,
        offset_axis=list(axis), offset_angle_deg=angle, position_offset=list(offset), K0=K0,
        duration=2.0, control_period=0.0, log_period=0.02, implementation=implementation,
    )
    result = simulate(config)
    assert result["h"][0] == -1.0
    assert_follows_eq22(result)
