"""The free hand's exact step over a held control period (qfb_drake/systems/free_hand.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from qfb_drake.core import quaternion as quat
from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.simulate import simulate
from qfb_drake.systems.free_hand import FreeHand, acceleration_step, rate_step

RNG = np.random.default_rng(11)


def _unit(v):
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("angle", [0.7, 3e-5])  # the sin(θ/2)/θ formula and its Taylor branch
def test_rate_step_is_drakes_rotation_about_the_held_axis(angle):
    """exp(ω h/2) ⊗ q is the rotation by |ω| h about ω (in W) applied on the left of R_WE."""
    h = 0.01
    for _ in range(5):
        q0 = _unit(RNG.normal(size=4))
        axis = _unit(RNG.normal(size=3))
        w, v, p = axis * angle / h, RNG.normal(size=3), RNG.normal(size=3)
        q1, p1 = rate_step(q0.tolist(), p.tolist(), w.tolist(), v.tolist(), h)
        R_expected = RotationMatrix(AngleAxis(angle, axis)).matrix() @ quat.to_rotation_matrix(q0)
        np.testing.assert_allclose(quat.to_rotation_matrix(np.array(q1)), R_expected, atol=4e-16 * 8)
        np.testing.assert_allclose(p1, p + v * h, rtol=0, atol=1e-15)


def test_steps_on_arrays_are_the_steps_on_floats_run_by_run():
    """Component-wise over runs: the same numbers as one run at a time (to a few ulp: numpy's
    vectorised sin/cos may round differently from math's)."""
    n, h = 40, 0.02
    q = RNG.normal(size=(4, n))
    q /= np.linalg.norm(q, axis=0)
    w, v, p, alpha, a = (RNG.normal(size=(3, n)) for _ in range(5))
    w[:, :3] *= 1e-4  # some runs in the small-angle branch
    batch_rate = rate_step(tuple(q), tuple(p), tuple(w), tuple(v), h)
    batch_acc = acceleration_step(tuple(q), tuple(p), tuple(w), tuple(v), tuple(alpha), tuple(a), h)
    for i in range(n):
        one = rate_step(q[:, i].tolist(), p[:, i].tolist(), w[:, i].tolist(), v[:, i].tolist(), h)
        for got, want in zip(batch_rate, one):
            np.testing.assert_allclose(np.array(got)[:, i], want, rtol=0, atol=1e-15)
        one = acceleration_step(*(x[:, i].tolist() for x in (q, p, w, v, alpha, a)), h)
        for got, want in zip(batch_acc, one):
            np.testing.assert_allclose(np.array(got)[:, i], want, rtol=0, atol=1e-15)


def _integrated(q0, w0, alpha, h):
    """The continuous FreeHand (period 0) under ω̇ = α from ω(0) = w0, by Drake's
    error-controlled integrator at accuracy 1e-14 and steps ≤ h/50."""
    hand = FreeHand(RigidTransform(), second_order=True, period=0.0)
    context = hand.CreateDefaultContext()
    context.SetContinuousState(np.concatenate((np.zeros(3), q0, w0, np.zeros(3))))
    hand.get_input_port().FixValue(context, np.concatenate((alpha, np.zeros(3))))
    simulator = Simulator(hand, context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-14)
    simulator.get_mutable_integrator().set_maximum_step_size(h / 50)
    simulator.AdvanceTo(h)
    x = context.get_continuous_state_vector().CopyToVector()
    return x[3:7] / np.linalg.norm(x[3:7])


def test_magnus_step_error_is_the_derived_leading_term():
    """q_true = exp(e/2) ⊗ q_step with e = (h⁵/240)(ω×α)×α − (h⁵/720) ω×((ω×α)×ω) + O(h⁶)
    (free_hand.py docstring). Against Drake's integration, the error is that term up to the
    O(h⁶) rest: the rest falls by ~2⁶ when h halves while the term falls by 2⁵."""
    q0, w0, alpha = _unit(np.array([0.5, 0.5, 0.5, 0.5])), np.array([1.0, -2.0, 0.5]), np.array([3.0, 1.0, -2.0])
    rests = []
    for h in (0.1, 0.05):
        q, _, w1, _ = acceleration_step(q0.tolist(), [0.0] * 3, w0.tolist(), [0.0] * 3, alpha.tolist(), [0.0] * 3, h)
        np.testing.assert_allclose(w1, w0 + alpha * h, rtol=0, atol=1e-15)
        c = np.cross(w0, alpha)
        e = h**5 / 240 * np.cross(c, alpha) - h**5 / 720 * np.cross(w0, np.cross(c, w0))
        predicted = 0.5 * quat.multiply(np.concatenate(([0.0], e)), np.array(q))
        error = _integrated(q0, w0, alpha, h) - np.array(q)
        rest = np.linalg.norm(error - predicted)
        assert rest < 0.1 * np.linalg.norm(predicted), h
        rests.append(rest)
    assert rests[0] / rests[1] > 40.0  # O(h⁶): 64 in the limit


def test_held_rate_and_position_steps_agree_with_drakes_integration_of_the_held_command():
    """The discrete FreeHand's update equals the continuous FreeHand integrated over h with the
    same constant command, to the integrator's accuracy."""
    h = 0.05
    q0 = _unit(RNG.normal(size=4))
    command = RNG.normal(size=6)
    discrete = FreeHand(RigidTransform(), second_order=False, period=h)
    d_context = discrete.CreateDefaultContext()
    d_context.SetDiscreteState(np.concatenate((np.zeros(3), q0)))
    discrete.get_input_port().FixValue(d_context, command)
    simulator = Simulator(discrete, d_context)
    simulator.AdvanceTo(h)  # the update at t = 0 moves the state to its value at t = h
    continuous = FreeHand(RigidTransform(), second_order=False, period=0.0)
    c_context = continuous.CreateDefaultContext()
    c_context.SetContinuousState(np.concatenate((np.zeros(3), q0)))
    continuous.get_input_port().FixValue(c_context, command)
    simulator = Simulator(continuous, c_context)
    simulator.get_mutable_integrator().set_target_accuracy(1e-13)
    simulator.AdvanceTo(h)
    x_c = c_context.get_continuous_state_vector().CopyToVector()
    x_c[3:] /= np.linalg.norm(x_c[3:])
    np.testing.assert_allclose(d_context.get_discrete_state_vector().value(), x_c, rtol=0, atol=1e-11)


@pytest.mark.parametrize("feedback", ["quaternion", "euler"])
def test_closed_loop_rate_law_is_the_exact_discrete_recursion(feedback):
    """Free hand, rate law, constant desired orientation: ω = −K0 e0 is along the fixed error
    axis, so each held period turns the hand by exactly K0 h |e0| about it:
    φ_{k+1} = φ_k − K0 h sin(φ_k/2) (e0 = δq) or φ_k − K0 h sin φ_k (e0 = 2δη δq).
    The logged φ must follow that recursion to rounding."""
    h, K0 = 0.02, 1.3
    config = SimulationConfig(arm="free_hand", feedback=feedback, K0=K0, offset_axis=[0.2, -0.6, 0.7],
                              offset_angle_deg=140.0, duration=3.0, control_period=h, log_period=h)
    result = simulate(config)
    assert result.completed, result.message
    phi = [math.radians(140.0)]
    for _ in range(len(result.t) - 1):
        rate = math.sin(0.5 * phi[-1]) if feedback == "quaternion" else math.sin(phi[-1])
        phi.append(phi[-1] - K0 * h * rate)
    np.testing.assert_allclose(result.t, h * np.arange(len(result.t)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(result["phi"], phi, rtol=0, atol=1e-12)


def test_closed_loop_acceleration_law_is_the_exact_discrete_recursion():
    """Acceleration law on the fixed axis: ω ∥ α, so the Magnus step is exact (ω × α = 0), and
    with u = φ̇, a_k = −Kω u_k − k0 sin(φ_k/2): φ_{k+1} = φ_k + u_k h + a_k h²/2,
    u_{k+1} = u_k + a_k h (from rest)."""
    h, k0, Kw = 0.02, 1.5, 2.5
    config = SimulationConfig(arm="free_hand", law="acceleration", K0=k0, Kw=Kw,
                              offset_axis=[0.6, 0.0, -0.8], offset_angle_deg=100.0, duration=3.0,
                              control_period=h, log_period=h)
    result = simulate(config)
    assert result.completed, result.message
    phi, u = [math.radians(100.0)], 0.0
    for _ in range(len(result.t) - 1):
        a = -Kw * u - k0 * math.sin(0.5 * phi[-1])
        phi.append(phi[-1] + u * h + 0.5 * a * h * h)
        u += a * h
    np.testing.assert_allclose(result["phi"], phi, rtol=0, atol=1e-12)
