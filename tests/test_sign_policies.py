"""The sign policies of QuaternionError at and near 180°, alone and in the closed loop.

Exact-π inputs. With q_WD = ±identity and R_WE = 2 a aᵀ − I (a half-turn about the unit axis a,
an exactly symmetric matrix) Shepperd's extraction gives q_WE = (0, ±a) with w = 0 *exactly*,
so the raw pair is δη = 0 and δq = ±a with no rounding at all: every policy must see δη = 0
(no flip: the flip rule is δη < 0 and the hybrid start is h(0) = +1 for δη ≥ 0), |δq| = 1,
φ = π, V = 2, and e0 = δq_W (|e0| = 1) for eq. 28 but e0 = 2 δη δq = 0 exactly for eq. 30.
Negating q_WD (``flip_desired_quaternion``) negates δq: both are half-turns, equally short.

Near π (φ = π − ε) the hemisphere matters: with q_WD negated the raw δη is −sin(ε/2);
``shortest`` and ``hybrid`` use the pair with δη > 0 (the short way, φ = π − ε), ``continuous``
keeps δη < 0 (the long way, φ = π + ε). The Euler form e0 = 2 δη δq is the same for all.

Hysteresis. ``hybrid`` jumps from h = +1 when the measured δη < −δ and back from h = −1 when
it is > δ. A rotation noise of angle θ moves the unit quaternion by ‖n − 1‖ = 2 sin(θ/4), hence
δη = q_WD · q_WE (for q_WD = identity) by at most b = 2 sin(θ/4). With b < δ a jump to −1 needs
the true δη below −(δ − b) and the jump back needs it above δ − b: however the noise behaves,
two switches need the true error to cross the whole band of width 2(δ − b). The tests bring
the true δη from +0.5 down to a centre and let it wander there by ±(δ − b)/2 (never crossing
the band again), under alternating, random and greedy (worst-case) noise with b = 0.95 δ:
at most one switch, and exactly one where the greedy noise can force it.

Closed loop (continuous-time control, ideal rate servos, hand position held): from exactly π
the δq form follows the fixed-axis closed form tan(φ/4) = tan(π/4) e^(−k t/2) for every policy
(tolerance 1e-6 rad: the integrator runs at accuracy 1e-8, test_closed_loop.py measures ~1e-9),
and the Euler form stays at π: δη(0) is a rounding-level 1e-17 and grows like e^(k t), so after
2 s it is < 1e-15 (tolerance 1e-9 rad).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from qfb_drake import SimulationConfig, simulate
from qfb_drake.output import analysis as an
from qfb_drake.core import closed_form
from qfb_drake.core import quaternion as quat
from qfb_drake.core.choices import FeedbackForm
from qfb_drake.systems import QuaternionError
from qfb_drake.core.choices import SignPolicy

AXES = {"z": (0.0, 0.0, 1.0), "(1,1,0)/√2": (1.0, 1.0, 0.0), "(1,-1,1)/√3": (1.0, -1.0, 1.0)}
POLICIES = tuple(SignPolicy)
FORMS = (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION)
OUTPUTS = ("quaternion_measured", "deta", "dq_D", "dq_W", "e0_W", "phi", "V", "h", "switch_count")


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def half_turn(axis) -> RigidTransform:
    """X_WE rotated by exactly π about ``axis``: R = 2 a aᵀ − I, exactly symmetric."""
    a = unit(axis)
    return RigidTransform(RotationMatrix(2.0 * np.outer(a, a) - np.eye(3)), np.zeros(3))


def pose(q_WE) -> RigidTransform:
    return RigidTransform(RotationMatrix(quat.to_rotation_matrix(np.asarray(q_WE))), np.zeros(3))


def evaluate(policy, form, X_WE, q_WD, hysteresis=0.2):
    """Outputs of a fresh QuaternionError after its initialization event."""
    system = QuaternionError(form, policy, hysteresis)
    context = system.CreateDefaultContext()
    system.GetInputPort("X_WE").FixValue(context, X_WE)
    system.GetInputPort("quaternion_desired").FixValue(context, np.asarray(q_WD, float))
    system.ExecuteInitializationEvents(context)
    return {n: system.GetOutputPort(n).Eval(context).copy() for n in OUTPUTS}


# ----------------------------------------------------------------------------- exactly π


@pytest.mark.parametrize("axis_name", AXES)
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("policy", POLICIES)
def test_exactly_pi_every_policy_and_form(policy, form, axis_name):
    a = unit(AXES[axis_name])
    o = evaluate(policy, form, half_turn(a), quat.IDENTITY)
    q_WE = o["quaternion_measured"]
    assert q_WE[0] == 0.0  # w = 0 exactly: no rounding decides anything below
    assert o["deta"][0] == 0.0
    s = float(np.sign(q_WE[1:] @ a))
    np.testing.assert_allclose(q_WE[1:], s * a, rtol=0, atol=1e-15)
    # No policy flips at δη = 0: δq is the raw q_WD* ⊗ q_WE = vec(q_WE), here ±a, |δq| = 1.
    np.testing.assert_array_equal(o["dq_D"], q_WE[1:])
    np.testing.assert_array_equal(o["dq_W"], q_WE[1:])  # R_WD = I
    assert abs(np.linalg.norm(o["dq_W"]) - 1.0) < 1e-15
    assert o["phi"][0] == np.pi and o["V"][0] == 2.0
    assert o["h"][0] == 1.0 and o["switch_count"][0] == 0.0
    if form is FeedbackForm.QUATERNION:  # eq. 28: e0 = δq, a full-size command at 180°
        np.testing.assert_array_equal(o["e0_W"], o["dq_W"])
        assert abs(np.linalg.norm(o["e0_W"]) - 1.0) < 1e-15
    else:  # eq. 30: e0 = 2 δη δq = sin π r = 0, exactly: the equilibrium of eq. 32
        np.testing.assert_array_equal(o["e0_W"], np.zeros(3))


@pytest.mark.parametrize("axis_name", AXES)
@pytest.mark.parametrize("policy", POLICIES)
def test_exactly_pi_flipped_desired_reverses_the_direction(policy, axis_name):
    """q_WD → −q_WD at exactly π: δη stays 0 (no policy flips), δq and e0 = δq change sign."""
    X_WE = half_turn(AXES[axis_name])
    plain = evaluate(policy, FeedbackForm.QUATERNION, X_WE, quat.IDENTITY)
    flipped = evaluate(policy, FeedbackForm.QUATERNION, X_WE, -quat.IDENTITY)
    assert flipped["deta"][0] == 0.0 and flipped["h"][0] == 1.0
    np.testing.assert_array_equal(flipped["dq_W"], -plain["dq_W"])
    np.testing.assert_array_equal(flipped["e0_W"], -plain["e0_W"])
    assert flipped["phi"][0] == np.pi


@pytest.mark.parametrize("axis_name", AXES)
@pytest.mark.parametrize("policy", POLICIES)
def test_pi_with_a_general_desired_orientation(policy, axis_name):
    """R_WE = R_half(a) R_WD with a random q_WD: δη is rounding-level, δq_W = ±a; for the policy
    that applies a sign s (shortest: sign δη, hybrid: h(0), continuous: +1) the pair is s·raw."""
    rng = np.random.default_rng(7)
    a = unit(AXES[axis_name])
    q_WD = unit(rng.normal(size=4))
    R_WE = (2.0 * np.outer(a, a) - np.eye(3)) @ quat.to_rotation_matrix(q_WD)
    X_WE = RigidTransform(RotationMatrix(R_WE), np.zeros(3))
    for form in FORMS:
        o = evaluate(policy, form, X_WE, q_WD)
        raw_deta, raw_dq = quat.error(q_WD, o["quaternion_measured"])
        assert abs(raw_deta) < 1e-15
        sign = {SignPolicy.SHORTEST: -1.0 if raw_deta < 0 else 1.0,
                SignPolicy.HYBRID: -1.0 if raw_deta < 0 else 1.0,
                SignPolicy.CONTINUOUS: 1.0}[policy]
        np.testing.assert_allclose(o["deta"], [sign * raw_deta], rtol=0, atol=0)
        np.testing.assert_allclose(o["dq_D"], sign * raw_dq, rtol=0, atol=0)
        np.testing.assert_allclose(np.abs(o["dq_W"] @ a), 1.0, rtol=0, atol=1e-14)
        np.testing.assert_allclose(o["phi"], [np.pi], rtol=0, atol=1e-14)
        if form is FeedbackForm.EULER_ROTATION:
            assert np.linalg.norm(o["e0_W"]) < 1e-14


# ----------------------------------------------------------------------------- near π


@pytest.mark.parametrize("axis_name", AXES)
def test_near_pi_hemispheres_and_policies(axis_name):
    eps = 1e-3
    a = unit(AXES[axis_name])
    X_WE = pose(quat.from_axis_angle(a, np.pi - eps))
    expected_short = (np.sin(eps / 2), np.cos(eps / 2) * a)  # φ = π − ε about +a
    for q_WD, label in ((quat.IDENTITY, "same"), (-quat.IDENTITY, "flipped")):
        euler = []
        for policy in POLICIES:
            o = evaluate(policy, FeedbackForm.QUATERNION, X_WE, q_WD)
            long_way = policy is SignPolicy.CONTINUOUS and label == "flipped"
            sign = -1.0 if long_way else 1.0
            np.testing.assert_allclose(o["deta"], [sign * expected_short[0]], rtol=0, atol=1e-15)
            np.testing.assert_allclose(o["dq_W"], sign * expected_short[1], rtol=0, atol=1e-15)
            phi = np.pi + eps if long_way else np.pi - eps
            np.testing.assert_allclose(o["phi"], [phi], rtol=0, atol=1e-12)
            # h(0): −1 where the raw δη < 0 (flipped) for shortest and hybrid, else +1.
            raw_negative = label == "flipped"
            assert o["h"][0] == (-1.0 if raw_negative and policy is not SignPolicy.CONTINUOUS else 1.0)
            euler.append(evaluate(policy, FeedbackForm.EULER_ROTATION, X_WE, q_WD)["e0_W"])
        for e0 in euler:  # sin(π − ε) a for every policy and hemisphere
            np.testing.assert_allclose(e0, np.sin(eps) * a, rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------- hysteresis


class Driver:
    """A QuaternionError with a 1 ms update, stepped by hand with chosen measurements."""

    def __init__(self, policy, hysteresis, q_first):
        self.system = QuaternionError(FeedbackForm.QUATERNION, policy, hysteresis, update_period=1e-3,
                                      track_switches=True)
        self.context = self.system.CreateDefaultContext()
        self.system.GetInputPort("quaternion_desired").FixValue(self.context, quat.IDENTITY)
        self.set(q_first)
        self.system.ExecuteInitializationEvents(self.context)

    def set(self, q_WE):
        self.system.GetInputPort("X_WE").FixValue(self.context, pose(q_WE))

    def output(self, name) -> float:
        return float(self.system.GetOutputPort(name).Eval(self.context)[0])

    def raw_deta(self, q_WE) -> float:
        """δη the system measures for q_WE before any policy sign (q_WD = identity: the w of
        its ``quaternion_measured``, whose sign it keeps nearest its last sample)."""
        self.set(q_WE)
        return float(self.system.GetOutputPort("quaternion_measured").Eval(self.context)[0])

    def step(self, q_WE):
        self.set(q_WE)
        updated = self.system.EvalUniquePeriodicDiscreteUpdate(self.context)
        self.context.SetDiscreteState(updated.get_vector().CopyToVector())

    @property
    def h(self):
        return self.output("h")

    @property
    def switches(self):
        return int(self.output("switch_count"))


def true_orientation(deta_true: float, axis) -> np.ndarray:
    """q_WE with δη = deta_true about ``axis`` (φ = 2 acos δη ∈ [0, 2π])."""
    return quat.from_axis_angle(axis, 2.0 * np.arccos(deta_true))


def noise_candidates(rng, angle: float, axis, count: int = 6) -> list[np.ndarray]:
    """Rotations of exactly ``angle``: about ±axis and about random axes."""
    axes = [np.asarray(axis), -np.asarray(axis)] + [rng.normal(size=3) for _ in range(count)]
    return [quat.from_axis_angle(ax, angle) for ax in axes]


def drive(policy, delta, b, deta_path, strategy, axis, seed=0) -> tuple[int, float]:
    """Run ``deta_path`` (true δη per step) with noise of δη-effect ≤ b; return (switches,
    largest |measured δη − true δη| seen)."""
    rng = np.random.default_rng(seed)
    angle = 4.0 * np.arcsin(b / 2.0)  # 2 sin(θ/4) = b
    a = unit(axis)
    q0 = true_orientation(deta_path[0], a)
    driver = Driver(policy, delta, q0)
    worst = 0.0
    for k, deta_true in enumerate(deta_path[1:]):
        q_true = true_orientation(deta_true, a)
        if strategy == "alternating":  # about the axis: δη is moved by the full b each way
            n = quat.from_axis_angle(a, angle if k % 2 else -angle)
        elif strategy == "random":
            n = quat.from_axis_angle(rng.normal(size=3), rng.uniform(0.0, angle))
        else:  # greedy: the candidate that pushes h·δη lowest, towards the jump set
            candidates = [quat.multiply(c, q_true) for c in noise_candidates(rng, angle, a)]
            q = min(candidates, key=lambda c: driver.h * driver.raw_deta(c))
            n = quat.multiply(q, quat.conjugate(q_true))
        q_meas = quat.multiply(n, q_true)
        worst = max(worst, abs(abs(q_meas[0]) - abs(q_true[0])))
        driver.step(q_meas)
    return driver.switches, worst


@pytest.mark.parametrize("strategy", ["alternating", "random", "greedy"])
@pytest.mark.parametrize("delta", [0.2, 0.05])
def test_hybrid_switches_at_most_once_under_noise_below_delta(delta, strategy):
    b = 0.95 * delta
    wander = 0.5 * (delta - b) * np.sin(np.linspace(0.0, 4 * np.pi, 100))
    for centre in (-1.5 * delta, -delta, -0.5 * delta, 0.0, 0.5 * delta, delta):
        path = np.concatenate((np.linspace(0.5, centre, 40), centre + wander))
        for axis_name in ("z", "(1,-1,1)/√3"):
            switches, worst = drive(SignPolicy.HYBRID, delta, b, path, strategy, AXES[axis_name])
            assert worst <= b + 1e-12  # the noise really is bounded by b < δ
            assert switches <= 1, (centre, axis_name, switches)
            if strategy == "greedy" and centre <= -0.5 * delta:
                assert switches == 1  # the worst case does reach the jump set once
            if centre >= 0.0:  # measured δη ≥ centre − (δ − b)/2 − b > −δ: never a jump
                assert switches == 0


def test_hybrid_switch_happens_once_when_the_error_really_crosses():
    """True δη sweeping from +0.5 to −0.5 with worst-case noise: exactly one switch."""
    delta = 0.2
    path = np.linspace(0.5, -0.5, 400)
    for strategy in ("alternating", "greedy"):
        switches, _ = drive(SignPolicy.HYBRID, delta, 0.95 * delta, path, strategy, AXES["(1,-1,1)/√3"])
        assert switches == 1


def test_the_bound_is_tight_and_shortest_chatters():
    """Noise larger than δ switches hybrid repeatedly; shortest switches at every sign change
    of the measured δη, even for noise far below δ."""
    path = np.zeros(200)  # exactly 180°
    axis = AXES["(1,1,0)/√2"]
    switches, _ = drive(SignPolicy.HYBRID, 0.05, 0.12, path, "alternating", axis)
    assert switches > 50
    switches, _ = drive(SignPolicy.SHORTEST, 0.2, 0.01, path, "alternating", axis)
    # measured δη: 0⁺ at the start, then −b·(−1)^k: the sign changes at every update but the first
    assert switches == len(path) - 2
    switches, _ = drive(SignPolicy.CONTINUOUS, 0.2, 0.01, path, "alternating", axis)
    assert switches == 0


# ----------------------------------------------------------------------------- closed loop


def closed_loop(arm, axis, angle, form, policy="shortest", flip=False, k0=2.0, duration=2.0):
    config = SimulationConfig(
        arm=arm, feedback=form, sign_policy=policy, offset_axis=list(axis), offset_angle_deg=angle,
        flip_desired_quaternion=flip, K0=k0, duration=duration, control_period=0.0,
        log_period=0.01,
    )
    config.circle.speed = 0.0
    result = simulate(config)
    assert result.completed, result.message
    return result


CLOSED_LOOP_CASES = [("srs7", "(1,1,0)/√2"), ("srs7", "(1,-1,1)/√3"), ("t3_776", "z")]


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("arm,axis_name", CLOSED_LOOP_CASES)
def test_closed_loop_from_pi_quaternion_feedback_converges(arm, axis_name, policy):
    result = closed_loop(arm, AXES[axis_name], 180.0, FeedbackForm.QUATERNION, policy.value)
    expected = closed_form.error_angle(result.t, np.pi, 2.0, FeedbackForm.QUATERNION)
    np.testing.assert_allclose(result["phi"], expected, rtol=0, atol=1e-6)
    assert result["switch_count"][-1] == 0


@pytest.mark.parametrize("arm,axis_name", CLOSED_LOOP_CASES)
def test_closed_loop_from_pi_euler_rate_stays(arm, axis_name):
    result = closed_loop(arm, AXES[axis_name], 180.0, FeedbackForm.EULER_ROTATION)
    assert np.all(np.abs(result["phi"] - np.pi) < 1e-9)
    assert np.all(np.linalg.norm(result.vectors("e0_W"), axis=1) < 1e-12)
    # V of eq. 25 stays at its maximum 2 (eq. 32 is zero at δη = 0).
    assert np.all(np.abs(result["V"] - 2.0) < 1e-9)


@pytest.mark.parametrize("policy", POLICIES)
def test_closed_loop_flipped_desired_near_pi(policy):
    """170° about the vertical with q_WD negated: shortest/hybrid turn 170° − φ(T), continuous
    turns the other way, 190° − φ(T) (the closed form holds for φ0 < 360°)."""
    result = closed_loop("t3_776", AXES["z"], 170.0, FeedbackForm.QUATERNION, policy.value, flip=True)
    phi0 = np.radians(190.0 if policy is SignPolicy.CONTINUOUS else 170.0)
    np.testing.assert_allclose(result["phi"][0], phi0, rtol=0, atol=1e-12)
    phi_T = closed_form.error_angle(result.t[-1], phi0, 2.0, FeedbackForm.QUATERNION)
    travelled = an.total_rotation(an.quaternion_columns(result))
    np.testing.assert_allclose(travelled, phi0 - phi_T, rtol=0, atol=1e-6)
    assert result["switch_count"][-1] == 0
