"""Tests of the Drake LeafSystems in qfb_drake.systems, each system on its own context.

Every expected value is computed independently of the system under test: from Drake
(MultibodyPlant, RotationMatrix, Quaternion, AngleAxis), from closed forms, or from central
finite differences. Nothing is copied from the code's own output.

Tolerances
----------
* Direct comparisons of O(1) quantities obtained by two different O(10..100)-flop routes: 1e-13
  (~450 eps), scaled by the size of the quantity and, where a linear solve is involved, by the
  condition number of J (kept below COND_MAX by rejection sampling).
* Central differences with step h: truncation ≤ h²/6 · |f'''|, rounding ≈ eps |f| / h. The arms
  are ≤ 2.5 m long and the joint/hand rates used are O(1), so |f'''| is O(1..10) in SI units;
  each test states the resulting bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder

from qfb_drake.task import paths
from qfb_drake.robot.arms import ARMS, load_arm, resolve_arm
from qfb_drake.core.choices import FeedbackForm
from qfb_drake.core.errors import NonFiniteSignalError, SingularJacobianError
from qfb_drake.core.gains import LawGains
from qfb_drake.systems import DesiredTrajectory, HandKinematics, JointVelocityServo, QuaternionError, ResolvedAccelerationController, ResolvedRateController, constant_angular_velocity
from qfb_drake.core.choices import SignPolicy

TIGHT = 1e-13  # ~450 eps, see the module docstring.
COND_MAX = 30.0  # random configurations for the laws are rejected above this cond(J).
ARM_NAMES = ("t3_776", "srs7")
FORMS = (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION)


# ----------------------------------------------------------------------------- helpers


class Arm:
    """A finalised continuous plant of one shipped arm, with its hand frame and a context."""

    def __init__(self, name):
        self.name = name
        self.plant = MultibodyPlant(0.0)
        model = load_arm(self.plant, resolve_arm(name).url).model
        self.plant.Finalize()
        self.frame = self.plant.GetFrameByName("hand", model)
        self.context = self.plant.CreateDefaultContext()
        self.nq = self.plant.num_positions()
        self.nv = self.plant.num_velocities()
        self.q0 = np.asarray(ARMS[name].q0)

    def _set(self, q, v=None):
        self.plant.SetPositions(self.context, q)
        self.plant.SetVelocities(self.context, np.zeros(self.nv) if v is None else v)

    def pose(self, q):
        self._set(q)
        return self.plant.CalcRelativeTransform(self.context, self.plant.world_frame(), self.frame)

    def J(self, q):
        self._set(q)
        W = self.plant.world_frame()
        return self.plant.CalcJacobianSpatialVelocity(
            self.context, JacobianWrtVariable.kV, self.frame, np.zeros(3), W, W
        )

    def bias(self, q, v):
        self._set(q, v)
        W = self.plant.world_frame()
        return self.plant.CalcBiasSpatialAcceleration(
            self.context, JacobianWrtVariable.kV, self.frame, np.zeros(3), W, W
        ).get_coeffs()

    def well_conditioned_q(self, rng, spread=0.6):
        """q near the arm's start pose with cond(J) ≤ COND_MAX (rejection sampling)."""
        for _ in range(200):
            q = self.q0 + rng.uniform(-spread, spread, self.nq)
            s = np.linalg.svd(self.J(q), compute_uv=False)
            if s[0] / s[-1] <= COND_MAX:
                return q
        raise AssertionError("no well-conditioned configuration found")


@pytest.fixture(scope="module")
def arms():
    return {name: Arm(name) for name in ARM_NAMES}


def rotvec(R):
    """Rotation vector θ r of a rotation matrix, from Drake's AngleAxis."""
    aa = RotationMatrix(np.asarray(R)).ToAngleAxis()
    return aa.angle() * aa.axis()


def fd_twist(pose_of_s, h):
    """Central difference of a pose curve s -> RigidTransform at s = 0, as [ω_W; v_W].

    The rotation vector of R(h) R(−h)ᵀ is 2hω + O(h³) (it is odd in h), so both halves are
    O(h²) accurate.
    """
    Xp, Xm = pose_of_s(h), pose_of_s(-h)
    w = rotvec(Xp.rotation().matrix() @ Xm.rotation().matrix().T) / (2 * h)
    v = (Xp.translation() - Xm.translation()) / (2 * h)
    return np.concatenate((w, v))


def random_unit_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def random_spd(rng, scale=1.0):
    """A non-isotropic symmetric positive-definite 3×3 (eigenvalues spread by ~10×)."""
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    return scale * Q @ np.diag(rng.uniform(0.3, 3.0, 3)) @ Q.T


def random_pose(rng):
    return RigidTransform(RotationMatrix(Quaternion(random_unit_quaternion(rng))), rng.normal(size=3))


def drake_quat(R):
    """Drake's quaternion (w, x, y, z) of a rotation matrix, with w ≥ 0."""
    q = RotationMatrix(np.asarray(R)).ToQuaternion().wxyz()
    return q if q[0] >= 0 else -q


def drake_mul(a, b):
    return Quaternion(np.asarray(a, float)).multiply(Quaternion(np.asarray(b, float))).wxyz()


def drake_exp(w, t):
    """Quaternion of the rotation by |w| t about w (Eigen AngleAxis: (cos θ/2, sin θ/2 r))."""
    n = np.linalg.norm(w)
    return AngleAxis(n * t, np.asarray(w) / n).quaternion().wxyz()


def fix(system, context, **inputs):
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(context, value)


def out(system, context, name):
    return system.GetOutputPort(name).Eval(context)


# ----------------------------------------------------------------------------- 1. HandKinematics


@pytest.mark.parametrize("arm_name", ARM_NAMES)
@pytest.mark.parametrize("with_velocity", [False, True])
def test_hand_kinematics_pose_and_jacobian(arms, arm_name, with_velocity):
    arm = arms[arm_name]
    system = HandKinematics(arm.plant, arm.frame, with_velocity=with_velocity)
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(11)
    h = 1e-4  # FD: h²/6·|f'''| ≤ 1e-8/6·(reach ≤ 2.5 m) ≈ 4e-9; rounding 2.5·eps/h ≈ 6e-12.
    assert system.HasOutputPort("V_WE_W") == with_velocity
    assert system.HasOutputPort("AsBias_WE_W") == with_velocity
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, arm.nq)
        if with_velocity:
            fix(system, context, estimated_state=np.concatenate((q, rng.normal(size=arm.nv))))
        else:
            fix(system, context, position=q)
        X = out(system, context, "X_WE")
        X_ref = arm.pose(q)
        # Same Drake routine on a separate plant context: agreement to rounding.
        np.testing.assert_allclose(X.GetAsMatrix4(), X_ref.GetAsMatrix4(), rtol=0, atol=TIGHT)
        np.testing.assert_allclose(out(system, context, "p_WE_W"), X_ref.translation(), rtol=0, atol=TIGHT)
        J = out(system, context, "Jv_V_WE_W")
        assert J.shape == (6, arm.nv)
        for i in range(arm.nv):
            e = np.eye(arm.nq)[i]
            col = fd_twist(lambda s: arm.pose(q + s * e), h)
            np.testing.assert_allclose(J[:, i], col, rtol=0, atol=1e-8, err_msg=f"column {i}")


@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_hand_kinematics_twist_and_bias(arms, arm_name):
    arm = arms[arm_name]
    system = HandKinematics(arm.plant, arm.frame, with_velocity=True)
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(12)
    h = 1e-4
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, arm.nq)
        v = rng.uniform(-1.0, 1.0, arm.nv)  # |v| ≤ √7
        fix(system, context, estimated_state=np.concatenate((q, v)))
        # V_WE: the pose's rate along q̇ = v (nq == nv, revolute). FD error ≲ h²/6·reach·|v|³
        # ≈ 1e-8/6·2.5·19 ≈ 8e-8.
        V_fd = fd_twist(lambda s: arm.pose(q + s * v), h)
        np.testing.assert_allclose(out(system, context, "V_WE_W"), V_fd, rtol=0, atol=2e-7)
        # J̇v = d/ds [J(q + s v) v] at s = 0, with J from the plant (not Drake's bias routine).
        # J(q+sv)v is one derivative of the pose more, so the bound is ≈ reach·|v|⁴·h²/6 ≈ 2e-7.
        Jv = lambda s: arm.J(q + s * v) @ v  # noqa: E731
        bias_fd = (Jv(h) - Jv(-h)) / (2 * h)
        np.testing.assert_allclose(out(system, context, "AsBias_WE_W"), bias_fd, rtol=0, atol=5e-7)


def test_hand_kinematics_contexts_are_independent(arms):
    """The plant context lives in the cache, so two system contexts must not interfere."""
    arm = arms["t3_776"]
    system = HandKinematics(arm.plant, arm.frame, with_velocity=False)
    c1, c2 = system.CreateDefaultContext(), None
    rng = np.random.default_rng(13)
    q1, q2 = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
    fix(system, c1, position=q1)
    out(system, c1, "X_WE")
    c2 = c1.Clone()
    fix(system, c2, position=q2)
    p2 = out(system, c2, "p_WE_W").copy()
    p1 = out(system, c1, "p_WE_W").copy()
    np.testing.assert_allclose(p1, arm.pose(q1).translation(), rtol=0, atol=TIGHT)
    np.testing.assert_allclose(p2, arm.pose(q2).translation(), rtol=0, atol=TIGHT)


# ----------------------------------------------------------------------------- 2. DesiredTrajectory


def _circle():
    normal = np.array([0.3, -1.0, 0.4])
    return paths.Circle(np.array([1.6, 0.3, 0.4]), 0.2, normal, 0.5, start_phase=0.7,
                        first_direction=(1.0, 0.2, 0.0))


def test_desired_circle_values():
    circle = _circle()
    q0 = random_unit_quaternion(np.random.default_rng(21))
    system = DesiredTrajectory(circle, q0)
    context = system.CreateDefaultContext()
    c, r, speed, theta0 = np.array([1.6, 0.3, 0.4]), 0.2, 0.5, 0.7
    n = np.array([0.3, -1.0, 0.4]) / np.linalg.norm([0.3, -1.0, 0.4])
    d = np.array([1.0, 0.2, 0.0])
    e1 = d - (d @ n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    for t in (0.0, 0.37, 1.0, 2.5, 10.0):
        context.SetTime(t)
        p = out(system, context, "X_WE_desired").translation()
        V = out(system, context, "V_WE_desired")
        A = out(system, context, "A_WE_desired")
        pd, vd, ad = p - c, V[3:], A[3:]
        th = theta0 + speed / r * t
        np.testing.assert_allclose(p, c + r * (np.cos(th) * e1 + np.sin(th) * e2), rtol=0, atol=TIGHT)
        assert abs(np.linalg.norm(pd) - r) < TIGHT  # radius
        assert abs(pd @ n) < TIGHT and abs(vd @ n) < TIGHT and abs(ad @ n) < TIGHT  # plane
        assert abs(np.linalg.norm(vd) - speed) < TIGHT  # |ṗ| = speed
        assert abs(np.cross(pd, vd) @ n - r * speed) < TIGHT  # counter-clockwise about n
        np.testing.assert_allclose(ad, -speed**2 / r * pd / r, rtol=0, atol=TIGHT)  # centripetal


def test_desired_circle_derivatives_match_finite_differences():
    system = DesiredTrajectory(_circle(), np.array([1.0, 0, 0, 0]))
    context = system.CreateDefaultContext()

    def at(t):
        context.SetTime(t)
        return (out(system, context, "X_WE_desired").translation().copy(),
                out(system, context, "V_WE_desired")[3:].copy(),
                out(system, context, "A_WE_desired")[3:].copy())

    # ω = speed/r = 2.5 rad/s: |p'''| = r ω³ ≈ 3.1, |p''''| ≈ 7.8; h = 1e-4 gives
    # truncation ≤ 1.3e-8 and rounding ≈ 2·eps/h ≈ 4e-12.
    h = 1e-4
    for t in (0.0, 0.9, 3.3):
        _, v, a = at(t)
        pp, vp, _ = at(t + h)
        pm, vm, _ = at(t - h)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), rtol=0, atol=3e-8)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), rtol=0, atol=3e-8)


def test_desired_constant_orientation():
    q0 = np.array([-0.5, 0.5, -0.5, 0.5])  # negative w: output as given
    system = DesiredTrajectory(paths.Stationary(np.array([0.1, 0.2, 0.3])), q0)
    context = system.CreateDefaultContext()
    assert context.num_discrete_state_groups() == 0
    R0 = RotationMatrix(Quaternion(q0)).matrix()
    for t in (0.0, 1.234, 50.0):
        context.SetTime(t)
        np.testing.assert_array_equal(out(system, context, "quaternion_desired"), q0)
        X = out(system, context, "X_WE_desired")
        np.testing.assert_allclose(X.rotation().matrix(), R0, rtol=0, atol=TIGHT)
        np.testing.assert_array_equal(X.translation(), [0.1, 0.2, 0.3])
        np.testing.assert_array_equal(out(system, context, "V_WE_desired"), np.zeros(6))
        np.testing.assert_array_equal(out(system, context, "A_WE_desired"), np.zeros(6))


def test_desired_constant_omega_matches_closed_form_in_simulator():
    rng = np.random.default_rng(22)
    q0 = random_unit_quaternion(rng)
    w = np.array([0.8, -1.5, 1.0])  # |ω| ≈ 1.97 rad/s: by t = 2 the half angle passes π/2
    period = 1e-3
    system = DesiredTrajectory(_circle(), q0, constant_angular_velocity(w), period=period)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    # ~2000 renormalised exact steps: accumulated rounding ≲ 2000·eps ≈ 4e-13.
    for t in (0.5, 1.0, 2.0, 2.0 + 0.37 * period, 2.0 + 0.999 * period):
        simulator.AdvanceTo(t)
        q = out(system, context, "quaternion_desired")
        expected = drake_mul(drake_exp(w, t), q0)  # signed: the integrated sign is continuous
        np.testing.assert_allclose(q, expected, rtol=0, atol=1e-12, err_msg=f"t = {t}")
        assert abs(np.linalg.norm(q) - 1.0) < 1e-14
        R = out(system, context, "X_WE_desired").rotation().matrix()
        np.testing.assert_allclose(R, RotationMatrix(Quaternion(expected)).matrix(), rtol=0, atol=1e-12)
    assert drake_exp(w, 2.0)[0] < 0  # the exp factor left its start hemisphere: sign continuity
    # The stored anchor t_k is a multiple of the period at or before t, not t itself.
    t_k = context.get_discrete_state_vector().GetAtIndex(0)
    assert t_k <= context.get_time() and context.get_time() - t_k > 0.3 * period


def test_desired_output_between_updates_is_continuous():
    """With the state anchored at t_k, output at t_k + τ for τ ∉ period·ℤ is the closed form."""
    q0 = random_unit_quaternion(np.random.default_rng(23))
    w = np.array([0.0, 2.0, -1.0])
    period = 0.01
    system = DesiredTrajectory(paths.Stationary(np.zeros(3)), q0, constant_angular_velocity(w), period)
    context = system.CreateDefaultContext()
    for k in range(50):
        context.SetTime(k * period)
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(update.get_vector(0).CopyToVector())
    t_k = 49 * period
    for tau in (0.0, 1e-9, 0.25 * period, 0.5 * period, 0.999 * period):
        context.SetTime(t_k + tau)
        np.testing.assert_allclose(
            out(system, context, "quaternion_desired"), drake_mul(drake_exp(w, t_k + tau), q0),
            rtol=0, atol=1e-13,
        )


def test_desired_nonzero_start_time_reanchors():
    q0 = random_unit_quaternion(np.random.default_rng(24))
    w = np.array([0.3, 0.2, -0.9])
    system = DesiredTrajectory(paths.Stationary(np.zeros(3)), q0, constant_angular_velocity(w), 1e-2)
    simulator = Simulator(system)
    simulator.get_mutable_context().SetTime(5.0)
    simulator.Initialize()
    simulator.AdvanceTo(5.55)
    q = out(system, simulator.get_context(), "quaternion_desired")
    np.testing.assert_allclose(q, drake_mul(drake_exp(w, 0.55), q0), rtol=0, atol=1e-13)


def _step_manually(system, context, period, steps):
    for k in range(steps):
        context.SetTime(k * period)
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(update.get_vector(0).CopyToVector())
    context.SetTime(steps * period)
    return out(system, context, "quaternion_desired")


def test_desired_time_varying_fixed_axis():
    """ω_d = (0, 0, a t): angle a t²/2 about z.

    Midpoint rule: the error of h·ω((t_k + t_k+1)/2) against ∫ω is h³/24·|ω̈| = 0 here (ω is
    linear in t) and, the axis being fixed, the steps commute; so the O(h²) bound of the
    midpoint rule is zero and only rounding remains (≲ steps·eps).
    """
    a = 1.7
    q0 = random_unit_quaternion(np.random.default_rng(25))
    system = DesiredTrajectory(
        paths.Stationary(np.zeros(3)), q0,
        lambda t: (np.array([0.0, 0.0, a * t]), np.array([0.0, 0.0, a])), period=0.01,
    )
    context = system.CreateDefaultContext()
    T = 2.0
    q = _step_manually(system, context, 0.01, 200)
    expected = drake_mul(AngleAxis(a * T**2 / 2, [0.0, 0.0, 1.0]).quaternion().wxyz(), q0)
    np.testing.assert_allclose(q, expected, rtol=0, atol=1e-13)
    context.SetTime(T)
    np.testing.assert_allclose(out(system, context, "V_WE_desired")[:3], [0, 0, a * T], rtol=0, atol=TIGHT)
    np.testing.assert_allclose(out(system, context, "A_WE_desired")[:3], [0, 0, a], rtol=0, atol=0)


def test_desired_time_varying_axis_is_second_order():
    """Coning: q(t) = exp(a t z) ⊗ exp(b t x) ⊗ q0 has ω_W = a z + Rz(a t) b x (closed form).

    Per step the midpoint rotation misses the Magnus terms h³/24·ω̈ and h³/12·ω×ω̇, so the
    global quaternion error (half the rotation error) is ≤ T h²/2 (|ω̈|/24 + |ω×ω̇|/12).
    """
    a, b, T = 1.0, 1.5, 2.0
    q0 = random_unit_quaternion(np.random.default_rng(26))

    def omega(t):
        c, s = np.cos(a * t), np.sin(a * t)
        return np.array([b * c, b * s, a]), np.array([-a * b * s, a * b * c, 0.0])

    wdd = a * a * b  # |ω̈|
    cross = np.sqrt((a * a * b) ** 2 + (a * b * b) ** 2)  # |ω × ω̇|, constant
    Az = AngleAxis(a * T, [0.0, 0.0, 1.0]).quaternion().wxyz()
    Bx = AngleAxis(b * T, [1.0, 0.0, 0.0]).quaternion().wxyz()
    exact = drake_mul(Az, drake_mul(Bx, q0))
    errors = []
    for period in (0.02, 0.01):
        system = DesiredTrajectory(paths.Stationary(np.zeros(3)), q0, omega, period)
        q = _step_manually(system, system.CreateDefaultContext(), period, round(T / period))
        errors.append(np.linalg.norm(q - exact))
        bound = T * period**2 / 2 * (wdd / 24 + cross / 12)
        assert errors[-1] <= 1.5 * bound, (errors[-1], bound)
        assert abs(np.linalg.norm(q) - 1) < 1e-14
    assert 3.5 < errors[0] / errors[1] < 4.5  # halving h quarters the error: second order


def test_desired_twist_ordering_and_angular_velocity_in_world():
    circle = _circle()
    w = np.array([0.4, -0.7, 0.2])
    q0 = random_unit_quaternion(np.random.default_rng(27))
    system = DesiredTrajectory(circle, q0, constant_angular_velocity(w), period=1e-3)
    context = system.CreateDefaultContext()  # state anchored at t_k = 0: output is exp(w t) q0
    t = 0.8
    context.SetTime(t)
    V, A = out(system, context, "V_WE_desired").copy(), out(system, context, "A_WE_desired").copy()
    p, v, a = circle(t)
    np.testing.assert_array_equal(V, np.concatenate((w, v)))  # [rotation; translation]
    np.testing.assert_array_equal(A, np.concatenate((np.zeros(3), a)))

    def pose(s):
        context.SetTime(t + s)
        # Eval of an abstract port returns a reference into the cache: copy it.
        return RigidTransform(out(system, context, "X_WE_desired"))

    # ω_W from R(t+h) R(t−h)ᵀ (independent of quaternion conventions); the rotation part is
    # exact for constant ω, the translation is O(h²) (|p'''| ≈ 3.1 ⇒ 5e-9 at h = 1e-4).
    np.testing.assert_allclose(fd_twist(pose, 1e-4), V, rtol=0, atol=1e-8)


def test_desired_rejects_bad_quaternions():
    path = paths.Stationary(np.zeros(3))
    with pytest.raises(ValueError, match="unit quaternion"):
        DesiredTrajectory(path, [1.0, 0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match="unit quaternion"):
        DesiredTrajectory(path, [0.5, 0.5, 0.5, 0.6], constant_angular_velocity([0, 0, 1.0]))
    system = DesiredTrajectory(path, [1.0, 0, 0, 0], constant_angular_velocity([0, 0, 1.0]))
    with pytest.raises(ValueError, match="unit quaternion"):
        system.set_initial_quaternion(system.CreateDefaultContext(), [2.0, 0, 0, 0])
    with pytest.raises(ValueError, match="period"):
        DesiredTrajectory(path, [1.0, 0, 0, 0], constant_angular_velocity([0, 0, 1.0]), period=0.0)


# ----------------------------------------------------------------------------- 3. QuaternionError


def _error_outputs(system, context, X_WE, q_WD):
    fix(system, context, X_WE=X_WE, quaternion_desired=q_WD)
    names = ("quaternion_measured", "deta", "dq_D", "dq_W", "e0_W", "phi", "V")
    return {n: out(system, context, n).copy() for n in names}


def _error_cases():
    rng = np.random.default_rng(31)
    cases = []
    while len(cases) < 12:
        q_WD, q_WE = random_unit_quaternion(rng), random_unit_quaternion(rng)
        if abs(q_WD @ q_WE) > 0.05:  # keep away from 180° (sign choice well defined)
            cases.append((q_WD if len(cases) % 2 else -np.abs(q_WD[0]) / q_WD[0] * q_WD, q_WE))
    return cases  # every other q_WD has negative w


@pytest.mark.parametrize("form", FORMS)
def test_quaternion_error_against_drake(form):
    system = QuaternionError(form, SignPolicy.SHORTEST)
    context = system.CreateDefaultContext()
    for q_WD, q_WE in _error_cases():
        R_WD = RotationMatrix(Quaternion(q_WD))
        R_WE = RotationMatrix(Quaternion(q_WE))
        o = _error_outputs(system, context, RigidTransform(R_WE, [0.3, -0.1, 2.0]), q_WD)
        # Drake: q_DE of R_DE = R_WDᵀ R_WE with w ≥ 0 (shortest rotation).
        q_DE = drake_quat(R_WD.inverse().multiply(R_WE).matrix())
        np.testing.assert_allclose(o["deta"], [q_DE[0]], rtol=0, atol=TIGHT)
        assert o["deta"][0] >= 0
        np.testing.assert_allclose(o["dq_D"], q_DE[1:], rtol=0, atol=TIGHT)
        np.testing.assert_allclose(o["dq_W"], R_WD.multiply(q_DE[1:]), rtol=0, atol=TIGHT)
        np.testing.assert_allclose(o["phi"], [R_WD.inverse().multiply(R_WE).ToAngleAxis().angle()],
                                   rtol=0, atol=1e-12)
        q_meas = drake_quat(R_WE.matrix())
        np.testing.assert_allclose(o["quaternion_measured"], q_meas, rtol=0, atol=TIGHT)
        # eq. 25 from the quaternions, q_WE taken in q_WD's hemisphere.
        q_h = q_meas if q_meas @ q_WD >= 0 else -q_meas
        np.testing.assert_allclose(o["V"], [np.sum((q_h - q_WD) ** 2)], rtol=0, atol=TIGHT)
        # e0: eq. 28 (δq_W), or eq. 30 (sin φ r_W with r_W the world axis of R_WE R_WDᵀ).
        if form is FeedbackForm.QUATERNION:
            expected = o["dq_W"]
        else:
            aa = R_WE.multiply(R_WD.inverse()).ToAngleAxis()
            expected = np.sin(aa.angle()) * aa.axis()
        np.testing.assert_allclose(o["e0_W"], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("negate_desired", [False, True])
def test_quaternion_error_at_exactly_180_degrees(form, negate_desired):
    rng = np.random.default_rng(32)
    q_WD = random_unit_quaternion(rng)
    q_WD = -q_WD if (q_WD[0] > 0) == negate_desired else q_WD
    assert (q_WD[0] < 0) == negate_desired
    a_W = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    R_WD = RotationMatrix(Quaternion(q_WD))
    R_WE = RotationMatrix(AngleAxis(np.pi, a_W)).multiply(R_WD)  # π about a_W from D
    system = QuaternionError(form)
    o = _error_outputs(system, system.CreateDefaultContext(), RigidTransform(R_WE, np.zeros(3)), q_WD)
    assert abs(o["deta"][0]) < 1e-15
    a_D = R_WD.inverse().multiply(a_W)
    sign = np.sign(o["dq_D"] @ a_D)  # either sign is right at exactly 180°
    np.testing.assert_allclose(o["dq_D"], sign * a_D, rtol=0, atol=TIGHT)
    np.testing.assert_allclose(o["dq_W"], sign * a_W, rtol=0, atol=TIGHT)
    np.testing.assert_allclose(o["phi"], [np.pi], rtol=0, atol=1e-12)
    np.testing.assert_allclose(o["V"], [2.0], rtol=0, atol=1e-14)
    if form is FeedbackForm.QUATERNION:
        np.testing.assert_allclose(o["e0_W"], sign * a_W, rtol=0, atol=TIGHT)
    else:  # sin(π) r = 0
        np.testing.assert_allclose(o["e0_W"], np.zeros(3), rtol=0, atol=1e-15)


def test_quaternion_error_continuous_policy_flips_with_desired_sign():
    system = QuaternionError(FeedbackForm.QUATERNION, SignPolicy.CONTINUOUS)
    context = system.CreateDefaultContext()
    for q_WD, q_WE in _error_cases():
        X_WE = RigidTransform(RotationMatrix(Quaternion(q_WE)), np.zeros(3))
        q_meas = drake_quat(X_WE.rotation().matrix())
        for sign in (1.0, -1.0):
            qd = sign * q_WD
            o = _error_outputs(system, context, X_WE, qd)
            # As they come: q_WD* ⊗ q_WE(w ≥ 0), by Drake's Quaternion product.
            dQ = drake_mul(Quaternion(qd).inverse().wxyz(), q_meas)
            np.testing.assert_allclose(o["deta"], [dQ[0]], rtol=0, atol=TIGHT)
            np.testing.assert_allclose(o["dq_D"], dQ[1:], rtol=0, atol=TIGHT)
            np.testing.assert_allclose(o["dq_W"], RotationMatrix(Quaternion(qd)).multiply(dQ[1:]),
                                       rtol=0, atol=TIGHT)
            np.testing.assert_allclose(o["V"], [2 * (1 - dQ[0])], rtol=0, atol=TIGHT)
        pos = _error_outputs(system, context, X_WE, q_WD)
        neg = _error_outputs(system, context, X_WE, -q_WD)
        np.testing.assert_allclose(neg["deta"], -pos["deta"], rtol=0, atol=TIGHT)
        np.testing.assert_allclose(neg["dq_D"], -pos["dq_D"], rtol=0, atol=TIGHT)
        np.testing.assert_allclose(neg["dq_W"], -pos["dq_W"], rtol=0, atol=TIGHT)
        np.testing.assert_allclose(neg["phi"], 2 * np.pi - pos["phi"], rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- 4. ResolvedRate


def _law_inputs(arm, rng, q):
    X_WE = arm.pose(q)
    X_WD = RigidTransform(RotationMatrix(Quaternion(random_unit_quaternion(rng))),
                          X_WE.translation() + 0.05 * rng.normal(size=3))
    deta = rng.uniform(0.2, 1.0)
    dq_W = rng.normal(size=3)
    dq_W *= np.sqrt(1 - deta**2) / np.linalg.norm(dq_W)
    return dict(X_WE=X_WE, Jv_V_WE_W=arm.J(q), X_WE_desired=X_WD,
                V_WE_desired=rng.normal(size=6), e0_W=rng.normal(size=3) * 0.3,
                deta=np.array([deta]), dq_W=dq_W)


@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_resolved_rate_command(arms, arm_name):
    arm = arms[arm_name]
    rng = np.random.default_rng(41)
    for _ in range(3):
        Kp, K0 = random_spd(rng, 2.0), random_spd(rng, 0.5)
        system = ResolvedRateController(arm.nv, LawGains.make(Kp=Kp, K0=K0))
        context = system.CreateDefaultContext()
        q = arm.well_conditioned_q(rng)
        inputs = _law_inputs(arm, rng, q)
        fix(system, context, **inputs)
        J, Vd = inputs["Jv_V_WE_W"], inputs["V_WE_desired"]
        e_p = inputs["X_WE"].translation() - inputs["X_WE_desired"].translation()
        bracket = np.concatenate((Vd[:3] - K0 @ inputs["e0_W"], Vd[3:] - Kp @ e_p))
        cmd = out(system, context, "velocity_command")
        # Residual of a backward-stable solve: ≲ n·eps·|J||θ̇| ≈ 1e-14·cond·|bracket|.
        scale = COND_MAX * np.linalg.norm(bracket)
        np.testing.assert_allclose(J @ cmd, bracket, rtol=0, atol=TIGHT * scale)
        if arm.nv > 6:  # minimum-norm solution, against numpy's SVD pseudo-inverse
            np.testing.assert_allclose(cmd, np.linalg.pinv(J) @ bracket, rtol=0,
                                       atol=TIGHT * COND_MAX * scale)
        np.testing.assert_allclose(out(system, context, "e_p_W"), e_p, rtol=0, atol=0)
        np.testing.assert_array_equal(out(system, context, "K0_used"), K0.ravel())


def test_resolved_rate_gain_forms():
    system = ResolvedRateController(6, LawGains.make(Kp=[1.0, 2.0, 3.0], K0=0.7))
    np.testing.assert_array_equal(out(system, system.CreateDefaultContext(), "K0_used"),
                                  (0.7 * np.eye(3)).ravel())


def _rate_loop(arm, form, Kp, K0, q_WD0, circle, w_d):
    """DesiredTrajectory + HandKinematics(with_velocity) + QuaternionError + rate law."""
    builder = DiagramBuilder()
    traj = builder.AddSystem(DesiredTrajectory(circle, q_WD0, constant_angular_velocity(w_d)))
    kin = builder.AddSystem(HandKinematics(arm.plant, arm.frame, with_velocity=True))
    err = builder.AddSystem(QuaternionError(form))
    law = builder.AddSystem(ResolvedRateController(arm.nv, LawGains.make(Kp=Kp, K0=K0, feedback=form)))
    builder.ExportInput(kin.GetInputPort("estimated_state"), "x")
    builder.Connect(kin.GetOutputPort("X_WE"), err.GetInputPort("X_WE"))
    builder.Connect(traj.GetOutputPort("quaternion_desired"), err.GetInputPort("quaternion_desired"))
    for name in ("X_WE", "Jv_V_WE_W", "V_WE_W", "AsBias_WE_W"):
        builder.Connect(kin.GetOutputPort(name), law.GetInputPort(name))
    for name in ("X_WE_desired", "V_WE_desired", "A_WE_desired"):
        builder.Connect(traj.GetOutputPort(name), law.GetInputPort(name))
    for name in ("e0_W", "deta", "dq_W"):
        builder.Connect(err.GetOutputPort(name), law.GetInputPort(name))
    builder.ExportOutput(law.GetOutputPort("velocity_command"), "velocity_command")
    builder.ExportOutput(law.GetOutputPort("acceleration_feedforward"), "acceleration_feedforward")
    builder.ExportOutput(err.GetOutputPort("deta"), "deta")
    return builder.Build()


@pytest.mark.parametrize("form", FORMS)
def test_resolved_rate_feedforward_is_command_rate(arms, form):
    arm = arms["t3_776"]
    rng = np.random.default_rng(42)
    q = arm.well_conditioned_q(rng, spread=0.3)
    X_WE = arm.pose(q)
    # Desired: 40° off the hand about a random axis, turning at ω_d; circle 5 cm off the hand.
    axis = rng.normal(size=3)
    offset = AngleAxis(np.radians(40), axis / np.linalg.norm(axis)).quaternion().wxyz()
    t = 0.6
    w_d = np.array([0.2, -0.3, 0.25])
    q_WD0 = drake_mul(drake_exp(w_d, -t), drake_mul(offset, drake_quat(X_WE.rotation().matrix())))
    circle = paths.Circle(X_WE.translation() + [0.05, 0.0, -0.2], 0.2, [0.0, 1.0, 0.0], 0.3)
    diagram = _rate_loop(arm, form, random_spd(rng, 1.5), random_spd(rng, 0.8), q_WD0, circle, w_d)
    context = diagram.CreateDefaultContext()  # DesiredTrajectory anchored at t_k = 0

    def command(s, v=np.zeros(arm.nv)):
        context.SetTime(t + s)
        diagram.GetInputPort("x").FixValue(context, np.concatenate((q + s * v, v)))
        return diagram.GetOutputPort("velocity_command").Eval(context).copy()

    v = command(0.0)  # the servo tracks its command: θ̇ = θ̇_C
    context.SetTime(t)
    diagram.GetInputPort("x").FixValue(context, np.concatenate((q, v)))
    assert diagram.GetOutputPort("deta").Eval(context)[0] > 0.5  # far from the sign switch
    ff = diagram.GetOutputPort("acceleration_feedforward").Eval(context).copy()
    # d θ̇_C(q + s v, t + s)/ds at s = 0 by central differences. Here |θ̇_C| ≈ 3 and
    # |θ̈_ff| ≈ 8, so the O(h²) truncation is ≈ h²·O(10) (1.6e-7 at h = 1e-4); rounding
    # ≈ eps·|θ̇_C|/h ≈ 1e-11. Halving h must quarter the residual: it is pure truncation, a
    # missing term in the feed-forward would leave an h-independent residual.
    h = 1e-4
    fd = (command(h, v) - command(-h, v)) / (2 * h)
    fd_half = (command(h / 2, v) - command(-h / 2, v)) / h
    err, err_half = np.abs(ff - fd).max(), np.abs(ff - fd_half).max()
    assert err <= 1e-7 * np.linalg.norm(fd), (err, np.linalg.norm(fd))
    assert 3.0 < err / err_half < 5.0, (err, err_half)
    assert np.linalg.norm(fd) > 1e-2  # a non-trivial check


def test_resolved_rate_feedforward_redundant_arm_hand_acceleration(arms):
    """For n = 7 the feed-forward is J⁺(A − J̇θ̇): J θ̈_ff + J̇θ̇ is the commanded hand acceleration."""
    arm = arms["srs7"]
    rng = np.random.default_rng(43)
    Kp, K0 = random_spd(rng), random_spd(rng)
    system = ResolvedRateController(arm.nv, LawGains.make(Kp=Kp, K0=K0))
    context = system.CreateDefaultContext()
    q = arm.well_conditioned_q(rng)
    v = rng.normal(size=arm.nv)
    inputs = _law_inputs(arm, rng, q)
    V_WE, bias, A_d = arm.J(q) @ v, arm.bias(q, v), rng.normal(size=6)
    fix(system, context, **inputs, V_WE_W=V_WE, AsBias_WE_W=bias, A_WE_desired=A_d)
    Vd, deta, dq = inputs["V_WE_desired"], inputs["deta"][0], inputs["dq_W"]
    dw = V_WE[:3] - Vd[:3]
    dq_dot = 0.5 * (deta * dw + np.cross(V_WE[:3] + Vd[:3], dq))  # δq_W rate, derived in W
    A = np.concatenate((A_d[:3] - K0 @ dq_dot, A_d[3:] - Kp @ (V_WE[3:] - Vd[3:])))
    ff = out(system, context, "acceleration_feedforward")
    np.testing.assert_allclose(arm.J(q) @ ff + bias, A, rtol=0, atol=TIGHT * COND_MAX * np.linalg.norm(A))
    np.testing.assert_allclose(ff, np.linalg.pinv(arm.J(q)) @ (A - bias), rtol=0,
                               atol=1e-11 * np.linalg.norm(A))


# ----------------------------------------------------------------------------- 5. ResolvedAcceleration


@pytest.mark.parametrize("arm_name", ARM_NAMES)
@pytest.mark.parametrize("form", FORMS)
def test_resolved_acceleration_command(arms, arm_name, form):
    arm = arms[arm_name]
    rng = np.random.default_rng(51)
    k0 = 1.3
    for _ in range(2):
        Kp, Kv, Kw = random_spd(rng, 4.0), random_spd(rng, 3.0), random_spd(rng, 2.0)
        system = ResolvedAccelerationController(arm.nv, LawGains.make(Kp=Kp, K0=k0, Kv=Kv, Kw=Kw, feedback=form, scalar_K0=True))
        context = system.CreateDefaultContext()
        q = arm.well_conditioned_q(rng)
        v = rng.uniform(-1, 1, arm.nv)
        inputs = _law_inputs(arm, rng, q)
        J, V_WE, bias, A_d = arm.J(q), arm.J(q) @ v, arm.bias(q, v), rng.normal(size=6)
        fix(system, context, **inputs, V_WE_W=V_WE, AsBias_WE_W=bias, A_WE_desired=A_d)
        Vd, e0, deta = inputs["V_WE_desired"], inputs["e0_W"], inputs["deta"][0]
        K0 = k0 if form is FeedbackForm.QUATERNION else k0 / (2 * deta)  # deta ≥ 0.2 > deta_min
        e_p = inputs["X_WE"].translation() - inputs["X_WE_desired"].translation()
        bracket = np.concatenate((
            A_d[:3] - Kw @ (V_WE[:3] - Vd[:3]) - K0 * e0,
            A_d[3:] - Kv @ (V_WE[3:] - Vd[3:]) - Kp @ e_p,
        ))
        qdd = out(system, context, "desired_acceleration").copy()
        scale = COND_MAX * (np.linalg.norm(bracket) + np.linalg.norm(bias))
        np.testing.assert_allclose(J @ qdd + bias, bracket, rtol=0, atol=TIGHT * scale)
        if arm.nv > 6:
            np.testing.assert_allclose(qdd, np.linalg.pinv(J) @ (bracket - bias), rtol=0,
                                       atol=TIGHT * COND_MAX * scale)
        np.testing.assert_allclose(out(system, context, "K0_used"), (K0 * np.eye(3)).ravel(),
                                   rtol=1e-15, atol=0)
        np.testing.assert_allclose(out(system, context, "e_p_W"), e_p, rtol=0, atol=0)
        # Hand acceleration from the plant alone: d/ds V_WE(q + s v, v + s θ̈) = bracket.
        # V = J(q) v is smooth, |v| ≤ √7, |θ̈| = O(10): h = 1e-5 gives truncation
        # ≲ h²/6·O(1e3) ≈ 2e-8 and rounding ≈ eps·|V|/h ≈ 1e-10.
        h = 1e-5
        V = lambda s: arm.J(q + s * v) @ (v + s * qdd)  # noqa: E731
        np.testing.assert_allclose((V(h) - V(-h)) / (2 * h), bracket, rtol=0,
                                   atol=1e-7 * max(1, np.linalg.norm(bracket)))


@pytest.mark.parametrize("deta,expected_scale", [(0.3, 1 / 0.6), (1e-4, 1 / 2e-3), (0.0, 1 / 2e-3)])
def test_resolved_acceleration_euler_gain(deta, expected_scale):
    k0, deta_min = 1.0, 1e-3
    system = ResolvedAccelerationController(6, LawGains.make(
        K0=k0, feedback=FeedbackForm.EULER_ROTATION, deta_min=deta_min, scalar_K0=True))
    context = system.CreateDefaultContext()
    dq_W = np.array([0.6, -0.48, 0.64]) * np.sqrt(1 - deta**2)
    e0 = 2 * deta * dq_W  # eq. 30
    fix(system, context, deta=np.array([deta]))
    K0 = out(system, context, "K0_used").reshape(3, 3)
    np.testing.assert_allclose(K0, k0 * expected_scale * np.eye(3), rtol=1e-15, atol=0)
    if deta >= deta_min:  # eq. 43: K0 e0 = δq_W
        np.testing.assert_allclose(K0 @ e0, dq_W, rtol=0, atol=1e-15)
    else:  # bounded: (δη/deta_min) δq_W, 0 at 180°
        np.testing.assert_allclose(K0 @ e0, deta / deta_min * dq_W, rtol=0, atol=1e-15)


def test_resolved_acceleration_quaternion_gain_is_k0():
    system = ResolvedAccelerationController(7, LawGains.make(K0=2.5, feedback=FeedbackForm.QUATERNION, scalar_K0=True))
    context = system.CreateDefaultContext()
    for deta in (0.9, 1e-5, 0.0):
        fix(system, context, deta=np.array([deta]))
        np.testing.assert_array_equal(out(system, context, "K0_used"), (2.5 * np.eye(3)).ravel())


# ----------------------------------------------------------------------------- 6. JointVelocityServo


@pytest.mark.parametrize("nq,nv", [(6, 6), (7, 7), (7, 6)])
def test_joint_velocity_servo(nq, nv):
    rng = np.random.default_rng(61)
    Kv = 37.5
    system = JointVelocityServo(nq, nv, Kv)
    context = system.CreateDefaultContext()
    x, cmd, ff = rng.normal(size=nq + nv), rng.normal(size=nv), rng.normal(size=nv)
    fix(system, context, estimated_state=x, velocity_command=cmd, acceleration_feedforward=ff)
    np.testing.assert_allclose(out(system, context, "desired_acceleration"),
                               ff + Kv * (cmd - x[nq:]), rtol=0, atol=1e-13)


# ----------------------------------------------------------------------------- 7. errors


BAD_GAINS = {
    "negative": -1.0,
    "zero": 0.0,
    "non-symmetric": np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
    "indefinite": np.diag([1.0, -0.1, 1.0]),
    "2x3": np.ones((2, 3)),
    "nan": [1.0, np.nan, 1.0],
}


@pytest.mark.parametrize("bad", list(BAD_GAINS))
@pytest.mark.parametrize("scalar_K0,gain", [
    (False, "Kp"), (False, "K0"), (True, "Kp"), (True, "Kv"), (True, "Kw"),
])
def test_bad_gain_matrices_raise(scalar_K0, gain, bad):
    """Both laws take their gains as LawGains: a bad one is refused when they are made."""
    with pytest.raises(ValueError, match=rf"\bgain {gain}\b"):
        LawGains.make(**{gain: BAD_GAINS[bad]}, scalar_K0=scalar_K0)


@pytest.mark.parametrize("value", [-1.0, 0.0, np.inf, np.nan])
def test_bad_scalar_gains_raise(value):
    with pytest.raises(ValueError, match="K0"):
        LawGains.make(K0=value, scalar_K0=True)
    with pytest.raises(ValueError, match="deta_min"):
        LawGains.make(deta_min=value, scalar_K0=True)
    with pytest.raises(ValueError, match="Kv_joint"):
        JointVelocityServo(6, 6, Kv_joint=value)


def test_acceleration_k0_wrong_shape_raises_value_error():
    # Direct users of the class (SimulationConfig validation catches this case earlier).
    for bad in (np.ones((2, 3)), np.eye(3)):
        with pytest.raises(ValueError, match="K0"):
            LawGains.make(K0=bad, scalar_K0=True)


@pytest.mark.parametrize("cls", [ResolvedRateController, ResolvedAccelerationController])
def test_too_few_joints_raise(cls):
    with pytest.raises(ValueError, match="at least 6"):
        cls(5)


def test_singular_jacobian_raises(arms):
    arm = arms["t3_776"]
    q = np.zeros(6)
    s = np.linalg.svd(arm.J(q), compute_uv=False)
    assert s[-1] / s[0] < 1e-12  # joint axes 4 and 6 coincide at q = 0
    rng = np.random.default_rng(71)
    inputs = _law_inputs(arm, rng, q)
    rate = ResolvedRateController(6)
    context = rate.CreateDefaultContext()
    fix(rate, context, **inputs)
    with pytest.raises(SingularJacobianError):
        out(rate, context, "velocity_command")
    accel = ResolvedAccelerationController(6)
    context = accel.CreateDefaultContext()
    fix(accel, context, **inputs, V_WE_W=np.zeros(6), AsBias_WE_W=np.zeros(6), A_WE_desired=np.zeros(6))
    with pytest.raises(SingularJacobianError):
        out(accel, context, "desired_acceleration")


@pytest.mark.parametrize("port", ["V_WE_desired", "A_WE_desired", "e0_W"])
def test_non_finite_inputs_raise(arms, port):
    arm = arms["t3_776"]
    rng = np.random.default_rng(72)
    inputs = _law_inputs(arm, rng, arm.well_conditioned_q(rng))
    extra = dict(V_WE_W=np.zeros(6), AsBias_WE_W=np.zeros(6), A_WE_desired=np.zeros(6))
    bad = np.full(6 if port != "e0_W" else 3, np.nan)
    for system, output in ((ResolvedRateController(6), "velocity_command"),
                           (ResolvedAccelerationController(6), "desired_acceleration")):
        if port == "A_WE_desired" and output == "velocity_command":
            continue  # the rate command does not read A_WE_desired
        context = system.CreateDefaultContext()
        fix(system, context, **{**inputs, **extra, port: bad})
        with pytest.raises(NonFiniteSignalError):
            out(system, context, output)


def test_wrong_jacobian_shape_raises(arms):
    arm = arms["t3_776"]
    inputs = _law_inputs(arm, np.random.default_rng(73), arm.q0)
    system = ResolvedRateController(7)
    context = system.CreateDefaultContext()
    fix(system, context, **inputs)  # a 6x6 J into a 7-joint law
    with pytest.raises(ValueError, match="6x7"):
        out(system, context, "velocity_command")


# ----------------------------------------------------------------------------- 8. InverseDynamics


@pytest.mark.parametrize("arm_name", ARM_NAMES)
def test_inverse_dynamics_takes_desired_acceleration(arms, arm_name):
    arm = arms[arm_name]
    rng = np.random.default_rng(81)
    q = arm.well_conditioned_q(rng)
    v = rng.uniform(-1, 1, arm.nv)
    inputs = _law_inputs(arm, rng, q)
    inputs.update(V_WE_W=arm.J(q) @ v, AsBias_WE_W=arm.bias(q, v), A_WE_desired=rng.normal(size=6))

    builder = DiagramBuilder()
    law = builder.AddSystem(ResolvedAccelerationController(arm.nv, LawGains.make(Kp=2.0, Kv=3.0, Kw=1.5, K0=1.0, scalar_K0=True)))
    inverse_dynamics = builder.AddSystem(
        InverseDynamics(arm.plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics)
    )
    builder.Connect(law.GetOutputPort("desired_acceleration"),
                    inverse_dynamics.GetInputPort("desired_acceleration"))
    for name in inputs:
        builder.ExportInput(law.GetInputPort(name), name)
    builder.ExportInput(inverse_dynamics.GetInputPort("estimated_state"), "estimated_state")
    builder.ExportOutput(law.GetOutputPort("desired_acceleration"), "qdd")
    builder.ExportOutput(inverse_dynamics.get_output_port_generalized_force(), "tau")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    fix(diagram, context, **inputs, estimated_state=np.concatenate((q, v)))
    qdd = diagram.GetOutputPort("qdd").Eval(context).copy()
    tau = diagram.GetOutputPort("tau").Eval(context)

    plant, pc = arm.plant, arm.plant.CreateDefaultContext()
    plant.SetPositions(pc, q)
    plant.SetVelocities(pc, v)
    expected = (plant.CalcMassMatrix(pc) @ qdd + plant.CalcBiasTerm(pc)
                - plant.CalcGravityGeneralizedForces(pc))
    # O(1e3) N·m torques (500 kg links) from two O(n²)-flop routes: relative 1e-12.
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12 * np.linalg.norm(expected))


# ----------------------------------------------------------------------------- fused laws alone


@pytest.mark.parametrize("arm_name", ARM_NAMES)
@pytest.mark.parametrize("form", FORMS)
def test_fused_laws_alone_against_drake_and_numpy(arms, arm_name, form):
    """FusedResolvedRate / FusedResolvedAcceleration with FixValue'd inputs, Eval'd outputs,
    against the plant's pose, J and J̇v, Drake's Quaternion product for the error and numpy's
    pseudo-inverse for eqs. 20 and 34 written out here."""
    from pydrake.common.eigen_geometry import Quaternion

    from qfb_drake.robot.hand_models import PlantHand
    from qfb_drake.systems import FusedResolvedAcceleration, FusedResolvedRate

    arm = arms[arm_name]
    rng = np.random.default_rng(34)
    Kp, K0, Kv, Kw = 1.3 * np.eye(3), np.diag([0.2, 0.3, 0.4]), 2.0 * np.eye(3), 2.5 * np.eye(3)
    q = arm.well_conditioned_q(rng)
    v = rng.normal(size=arm.nv)
    X_WE = arm.pose(q)
    q_WE = X_WE.rotation().ToQuaternion().wxyz()
    q_WD = (RotationMatrix.MakeZRotation(0.7) @ X_WE.rotation()).ToQuaternion().wxyz()  # 0.7 rad off
    p_d = X_WE.translation() + np.array([0.01, -0.02, 0.005])
    V_d, A_d = rng.normal(size=6), rng.normal(size=6)
    dQ = Quaternion(q_WD).inverse().multiply(Quaternion(q_WE)).wxyz()
    sign = 1.0 if dQ[0] >= 0 else -1.0  # shortest
    deta, dq_D = sign * dQ[0], sign * dQ[1:]
    dq_W = RotationMatrix(Quaternion(q_WD)).matrix() @ dq_D
    e0 = dq_W if form is FeedbackForm.QUATERNION else 2 * deta * dq_W
    e_p = X_WE.translation() - p_d
    J, J_pinv = arm.J(q), np.linalg.pinv(arm.J(q))
    inputs = dict(X_WE_desired=RigidTransform(RotationMatrix(Quaternion(q_WD)), p_d),
                  quaternion_desired=q_WD, V_WE_desired=V_d, A_WE_desired=A_d,
                  estimated_state=np.concatenate((q, v)))

    rate = FusedResolvedRate(PlantHand(arm.plant, arm.frame), True,
                             LawGains.make(Kp=Kp, K0=K0, feedback=form))
    context = rate.CreateDefaultContext()
    fix(rate, context, **inputs)
    np.testing.assert_allclose(out(rate, context, "e0_W"), e0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(out(rate, context, "deta"), [deta], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out(rate, context, "e_p_W"), e_p, rtol=0, atol=1e-15)
    command = J_pinv @ np.concatenate((V_d[:3] - K0 @ e0, V_d[3:] - Kp @ e_p))  # eq. 20
    np.testing.assert_allclose(out(rate, context, "velocity_command"), command, rtol=1e-10, atol=1e-11)

    k0 = 0.6
    accel = FusedResolvedAcceleration(PlantHand(arm.plant, arm.frame), LawGains.make(
        Kp=Kp, K0=k0, Kv=Kv, Kw=Kw, feedback=form, scalar_K0=True))
    context = accel.CreateDefaultContext()
    fix(accel, context, **inputs)
    V = J @ v
    K0_used = k0 if form is FeedbackForm.QUATERNION else k0 / (2 * deta)  # eq. 40 / 44 (δη ≫ 1e-3)
    A = np.concatenate((A_d[:3] - Kw @ (V[:3] - V_d[:3]) - K0_used * e0,
                        A_d[3:] - Kv @ (V[3:] - V_d[3:]) - Kp @ e_p))  # eq. 34
    expected = J_pinv @ (A - arm.bias(q, v))
    np.testing.assert_allclose(out(accel, context, "desired_acceleration"), expected, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(out(accel, context, "V_WE_W"), V, rtol=0, atol=1e-12)
