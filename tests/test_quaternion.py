"""Tests of qfb_drake.core.quaternion against Drake and against Yuan (1988) written out directly.

Reference values come from Drake (RotationMatrix, Quaternion, AngleAxis, RollPitchYaw), from
closed forms, or from finite differences, never from the module's own output.

Tolerances are in units of eps = 2.2e-16 (double rounding). A quaternion or rotation-matrix entry
is O(1) and comes out of O(10) flops, so two independent correct computations of it agree to a
few eps; 1e-14 (about 45 eps) is used for those comparisons. Finite-difference tolerances are
stated where used.
"""

from fractions import Fraction

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix

from qfb_drake.core import quaternion as qm

EPS = np.finfo(float).eps
TIGHT = 1e-14  # ~45 eps: O(1) values from O(10) flops, see the module docstring above.


# ----------------------------------------------------------------------------- helpers (Drake)


def random_unit_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def random_unit_vector(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def drake_R(q):
    return RotationMatrix(Quaternion(np.asarray(q, dtype=float))).matrix()


def drake_aa_quat(angle, axis):
    axis = np.asarray(axis, dtype=float)
    return AngleAxis(angle, axis / np.linalg.norm(axis)).quaternion().wxyz()


def drake_aa_R(angle, axis):
    axis = np.asarray(axis, dtype=float)
    return RotationMatrix(AngleAxis(angle, axis / np.linalg.norm(axis))).matrix()


def drake_mul(a, b):
    return Quaternion(np.asarray(a, dtype=float)).multiply(Quaternion(np.asarray(b, dtype=float))).wxyz()


def drake_inv(a):
    return Quaternion(np.asarray(a, dtype=float)).inverse().wxyz()


def drake_angle(R):
    """Rotation angle in [0, π] of rotation matrix R, from Drake."""
    return RotationMatrix(R).ToAngleAxis().angle()


def sign_distance(a, b):
    """max-norm distance between quaternions a and b, up to the sign ambiguity q ~ −q."""
    return min(np.max(np.abs(a - b)), np.max(np.abs(a + b)))


def own_skew(v):
    """Cross-product matrix built from np.cross (independent of qm.skew)."""
    return np.column_stack([np.cross(v, e) for e in np.eye(3)])


AXES = {
    "x": np.array([1.0, 0.0, 0.0]),
    "y": np.array([0.0, 1.0, 0.0]),
    "z": np.array([0.0, 0.0, 1.0]),
    "-y": np.array([0.0, -1.0, 0.0]),
    "(1,1,0)/√2": np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0),
    "(1,-1,1)/√3": np.array([1.0, -1.0, 1.0]) / np.sqrt(3.0),
    "(0.3,-0.2,0.93)": np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93]),
}

# Angles that exercise every branch of Shepperd's method: exactly and nearly 180° (trace ≈ −1,
# a diagonal pivot), 90°-ish (trace pivot ties with a diagonal one for coordinate axes), and
# near identity (trace pivot).
BRANCH_ANGLES = [
    np.pi,
    np.pi - 1e-12,
    np.pi - 1e-9,
    np.pi - 1e-6,
    np.pi - 1e-3,
    np.pi + 1e-9,
    -np.pi,
    2.0 * np.pi / 3.0,
    np.pi / 2.0,
    np.pi / 2.0 + 1e-12,
    np.pi / 2.0 - 1e-12,
    1.0,
    1e-4,
    1e-8,
    1e-12,
    0.0,
]


# ----------------------------------------------------------------------------- 1. vs Drake


def test_skew_and_conjugate():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(qm.skew(a) @ b, np.cross(a, b), rtol=0, atol=TIGHT * 10)
        q = random_unit_quaternion(rng)
        # For a unit quaternion the conjugate is the inverse; exact sign flips.
        np.testing.assert_allclose(qm.conjugate(q), drake_inv(q), rtol=0, atol=TIGHT)


def test_to_rotation_matrix_matches_drake():
    rng = np.random.default_rng(2)
    qs = [random_unit_quaternion(rng) for _ in range(200)]
    qs += [drake_aa_quat(a, ax) for a in BRANCH_ANGLES for ax in AXES.values()]
    for q in qs:
        np.testing.assert_allclose(qm.to_rotation_matrix(q), drake_R(q), rtol=0, atol=TIGHT)
        # q and −q are the same rotation.
        np.testing.assert_allclose(qm.to_rotation_matrix(-q), drake_R(q), rtol=0, atol=TIGHT)


@pytest.mark.parametrize("axis_name", list(AXES))
@pytest.mark.parametrize("angle", BRANCH_ANGLES)
def test_from_rotation_matrix_branch_cases(axis_name, angle):
    axis = AXES[axis_name]
    R = drake_aa_R(angle, axis)
    q = qm.from_rotation_matrix(R)
    # Against Drake's own R -> q and against the AngleAxis the matrix was built from. The map
    # R -> ±q is well conditioned everywhere with a largest-pivot method (pivot component ≥ 1/2),
    # so the eps-level rounding in R gives eps-level differences in q.
    assert sign_distance(q, RotationMatrix(R).ToQuaternion().wxyz()) <= TIGHT
    assert sign_distance(q, drake_aa_quat(angle, axis)) <= TIGHT
    # Documented properties: w ≥ 0, unit norm to rounding, and it reproduces R.
    assert q[0] >= 0.0
    assert abs(np.linalg.norm(q) - 1.0) <= 4 * EPS
    np.testing.assert_allclose(drake_R(q), R, rtol=0, atol=TIGHT)


@pytest.mark.parametrize(
    "q",
    [
        # Pivot ties: trace vs R00, R00 vs R11, all four, and exactly-180° about a diagonal.
        np.array([1.0, 1.0, 0.0, 0.0]) / np.sqrt(2.0),
        np.array([1.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0),
        np.array([1.0, 0.0, 0.0, -1.0]) / np.sqrt(2.0),
        np.array([1.0, 1.0, 1.0, 1.0]) / 2.0,
        np.array([1.0, -1.0, 1.0, -1.0]) / 2.0,
        np.array([0.0, 1.0, 1.0, 0.0]) / np.sqrt(2.0),
        np.array([0.0, 1.0, -1.0, 1.0]) / np.sqrt(3.0),
        np.array([0.0, 0.0, 1.0, 1.0]) / np.sqrt(2.0),
        # Just either side of the ties.
        np.array([1.0 + 1e-9, 1.0, 0.0, 0.0]) / np.linalg.norm([1.0 + 1e-9, 1.0, 0.0, 0.0]),
        np.array([1.0 - 1e-9, 1.0, 0.0, 0.0]) / np.linalg.norm([1.0 - 1e-9, 1.0, 0.0, 0.0]),
        np.array([1e-9, 1.0, 1.0 + 1e-9, 0.0]) / np.linalg.norm([1e-9, 1.0, 1.0 + 1e-9, 0.0]),
        np.array([1e-7, 1.0, -1.0, 1.0]) / np.linalg.norm([1e-7, 1.0, -1.0, 1.0]),
    ],
)
def test_from_rotation_matrix_pivot_ties(q):
    R = drake_R(q)
    q_out = qm.from_rotation_matrix(R)
    assert sign_distance(q_out, RotationMatrix(R).ToQuaternion().wxyz()) <= TIGHT
    assert sign_distance(q_out, q) <= TIGHT
    assert q_out[0] >= 0.0


def test_from_rotation_matrix_random_matches_drake():
    rng = np.random.default_rng(3)
    for _ in range(500):
        R = drake_R(random_unit_quaternion(rng))
        q = qm.from_rotation_matrix(R)
        assert sign_distance(q, RotationMatrix(R).ToQuaternion().wxyz()) <= TIGHT
        assert q[0] >= 0.0


def test_multiply_matches_drake():
    rng = np.random.default_rng(4)
    for _ in range(200):
        a, b = random_unit_quaternion(rng), random_unit_quaternion(rng)
        # Each component is a sum of 4 products of numbers ≤ 1: error ≤ ~4 eps each side.
        np.testing.assert_allclose(qm.multiply(a, b), drake_mul(a, b), rtol=0, atol=TIGHT)
        # q_AC = q_AB ⊗ q_BC  <=>  R_AC = R_AB R_BC (active convention).
        np.testing.assert_allclose(
            qm.to_rotation_matrix(qm.multiply(a, b)), drake_R(a) @ drake_R(b), rtol=0, atol=TIGHT
        )


def test_from_axis_angle_matches_drake():
    rng = np.random.default_rng(5)
    angles = list(BRANCH_ANGLES) + list(rng.uniform(-3 * np.pi, 3 * np.pi, size=30))
    axes = list(AXES.values()) + [random_unit_vector(rng) for _ in range(10)]
    for angle in angles:
        for axis in axes:
            # Same sign convention as Eigen (w = cos(φ/2)), so compare without sign freedom.
            np.testing.assert_allclose(
                qm.from_axis_angle(axis, angle), drake_aa_quat(angle, axis), rtol=0, atol=TIGHT
            )
            # The axis need not be unit length (documented).
            np.testing.assert_allclose(
                qm.from_axis_angle(3.7 * axis, angle), drake_aa_quat(angle, axis), rtol=0, atol=TIGHT
            )


def test_roll_pitch_yaw_matches_drake():
    rng = np.random.default_rng(6)
    for _ in range(300):
        rpy = np.array(
            [rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4), rng.uniform(-np.pi, np.pi)]
        )
        R = RotationMatrix(RollPitchYaw(rpy)).matrix()
        # Away from gimbal lock (|pitch| ≤ 1.4 rad, cos ≥ 0.17) atan2 amplifies eps-level
        # errors in R by at most ~1/cos(pitch) ≈ 6, so 1e-13 is generous.
        out = qm.roll_pitch_yaw(R)
        np.testing.assert_allclose(out, RollPitchYaw(RotationMatrix(R)).vector(), rtol=0, atol=1e-13)
        np.testing.assert_allclose(out, rpy, rtol=0, atol=1e-13)
        # Independent check of the stated convention R = Rz(yaw) Ry(pitch) Rx(roll).
        Rz = RotationMatrix.MakeZRotation(out[2]).matrix()
        Ry = RotationMatrix.MakeYRotation(out[1]).matrix()
        Rx = RotationMatrix.MakeXRotation(out[0]).matrix()
        np.testing.assert_allclose(Rz @ Ry @ Rx, R, rtol=0, atol=TIGHT)


def test_yuan_direction_cosine_matrix_is_passive_eq7():
    rng = np.random.default_rng(7)
    qs = [random_unit_quaternion(rng) for _ in range(100)]
    qs += [drake_aa_quat(a, ax) for a in (np.pi, np.pi - 1e-6, 1e-8, 2.0) for ax in AXES.values()]
    for q in qs:
        C = qm.yuan_direction_cosine_matrix(q)
        # Passive R_10 = (active R_01)ᵀ.
        np.testing.assert_allclose(C, drake_R(q).T, rtol=0, atol=TIGHT)
        # Eq. 7 written with φ, r from Drake's AngleAxis of q:
        #   R_10 = cos φ I + (1 − cos φ) r rᵀ − sin φ r×.
        aa = AngleAxis(Quaternion(q))
        phi, r = aa.angle(), aa.axis()
        eq7 = np.cos(phi) * np.eye(3) + (1 - np.cos(phi)) * np.outer(r, r) - np.sin(phi) * own_skew(r)
        np.testing.assert_allclose(C, eq7, rtol=0, atol=TIGHT)
        # Passive: maps F0 coordinates to F1 coordinates (v_1 = R_10 v_0 = R_01ᵀ v_0).
        v0 = rng.normal(size=3)
        np.testing.assert_allclose(C @ v0, RotationMatrix(Quaternion(q)).inverse().multiply(v0),
                                   rtol=0, atol=TIGHT * 10)


# ----------------------------------------------------------------------------- 2. relative / error


def test_relative_and_error_match_drake():
    rng = np.random.default_rng(8)
    for _ in range(300):
        q1, q2 = random_unit_quaternion(rng), random_unit_quaternion(rng)
        dQ = qm.relative(q1, q2)
        # Exactly q_W1* ⊗ q_W2 (no sign freedom) ...
        np.testing.assert_allclose(dQ, drake_mul(drake_inv(q1), q2), rtol=0, atol=TIGHT)
        # ... which is the orientation of R_12 = R_W1ᵀ R_W2 (up to sign).
        R12 = RotationMatrix(Quaternion(q1)).inverse().multiply(RotationMatrix(Quaternion(q2)))
        assert sign_distance(dQ, R12.ToQuaternion().wxyz()) <= TIGHT
        deta, dq = qm.error(q1, q2)
        assert isinstance(deta, float)
        np.testing.assert_allclose(np.concatenate(([deta], dq)), dQ, rtol=0, atol=0)


def test_error_in_world_matches_drake():
    rng = np.random.default_rng(9)
    for _ in range(300):
        q_WD, q_WE = random_unit_quaternion(rng), random_unit_quaternion(rng)
        deta, dq_D = qm.error(q_WD, q_WE)
        dq_W = qm.error_in_world(q_WD, dq_D)
        # Vector part of q_WE ⊗ q_WD* (Drake), with the same sign as δq_D (same inputs).
        eps_W = drake_mul(q_WE, drake_inv(q_WD))
        np.testing.assert_allclose(dq_W, eps_W[1:], rtol=0, atol=TIGHT)
        # Scalar parts agree too: Re(ab) = Re(ba).
        assert abs(eps_W[0] - deta) <= TIGHT
        # Eq. 10: δq is the rotation axis, so R_WD δq_D = R_WE δq_D.
        np.testing.assert_allclose(dq_W, drake_R(q_WE) @ dq_D, rtol=0, atol=TIGHT)
        np.testing.assert_allclose(dq_W, drake_R(q_WD) @ dq_D, rtol=0, atol=TIGHT)


# ----------------------------------------------------------------------------- 3. Proposition 1


def test_proposition1_same_orientation_gives_zero_dq():
    rng = np.random.default_rng(10)
    for _ in range(200):
        q = random_unit_quaternion(rng)
        # Identical inputs: η q − η q and q × q are exactly zero in floating point.
        deta, dq = qm.error(q, q)
        assert np.all(dq == 0.0) and abs(deta - 1.0) <= 4 * EPS
        deta, dq = qm.error(q, -q)
        assert np.all(dq == 0.0) and abs(deta + 1.0) <= 4 * EPS
        # The same orientation obtained through Drake (R -> q may flip the sign): δq at rounding.
        q2 = RotationMatrix(Quaternion(q)).ToQuaternion().wxyz()
        np.testing.assert_allclose(drake_R(q2), drake_R(q), rtol=0, atol=TIGHT)
        deta, dq = qm.error(q, q2)
        assert np.linalg.norm(dq) <= TIGHT
        assert abs(abs(deta) - 1.0) <= TIGHT


def test_proposition1_distinct_orientations_give_nonzero_dq():
    rng = np.random.default_rng(11)
    cases = []
    for _ in range(200):
        cases.append((random_unit_quaternion(rng), random_unit_quaternion(rng)))
    for angle in (np.pi, np.pi - 1e-9, 1e-6, 1e-3, 1.0):  # includes exactly 180° apart
        for axis in list(AXES.values()) + [random_unit_vector(rng) for _ in range(5)]:
            q1 = random_unit_quaternion(rng)
            cases.append((q1, drake_mul(q1, drake_aa_quat(angle, axis))))
    for q1, q2 in cases:
        R1, R2 = drake_R(q1), drake_R(q2)
        phi = drake_angle(R1.T @ R2)  # in [0, π]
        deta, dq = qm.error(q1, q2)
        # ‖δq‖ = |sin(φ/2)|. The angle near π is only accurate to ~sqrt(eps), but sin(φ/2) has
        # zero slope there, so the error in sin(φ/2) stays ~eps; 1e-13 is generous.
        assert abs(np.linalg.norm(dq) - abs(np.sin(phi / 2))) <= 1e-13
        assert abs(abs(deta) - np.cos(phi / 2)) <= 1e-13
        assert np.linalg.norm(dq) > 0.0
        assert np.max(np.abs(R1 - R2)) > 0.0


def test_proposition1_exactly_180_apart():
    rng = np.random.default_rng(12)
    for axis in list(AXES.values()) + [random_unit_vector(rng) for _ in range(10)]:
        q1 = random_unit_quaternion(rng)
        q2 = drake_mul(q1, drake_aa_quat(np.pi, axis))
        deta, dq = qm.error(q1, q2)
        # δη = cos(π/2) ≈ 6e-17, ‖δq‖ = 1: the largest possible error, not zero.
        assert abs(deta) <= TIGHT
        assert abs(np.linalg.norm(dq) - 1.0) <= TIGHT
        # ‖I − R_12‖_F = sqrt(2 (3 − tr R_12)) = 2√2 for a half turn.
        R12 = drake_R(q1).T @ drake_R(q2)
        assert abs(np.linalg.norm(np.eye(3) - R12) - 2 * np.sqrt(2)) <= 1e-13


# ----------------------------------------------------------------------------- 4. eq. 10


def test_eq10_dq_is_unit_eigenvector_of_R_DE():
    rng = np.random.default_rng(13)
    for _ in range(300):
        q_WD, q_WE = random_unit_quaternion(rng), random_unit_quaternion(rng)
        _, dq = qm.error(q_WD, q_WE)
        R_DE = drake_R(q_WD).T @ drake_R(q_WE)
        np.testing.assert_allclose(R_DE @ dq, dq, rtol=0, atol=TIGHT)
        np.testing.assert_allclose(R_DE.T @ dq, dq, rtol=0, atol=TIGHT)


# ----------------------------------------------------------------------------- 5. error angle


def test_error_angle_matches_drake_angle():
    rng = np.random.default_rng(14)
    cases = [(random_unit_quaternion(rng), random_unit_quaternion(rng)) for _ in range(300)]
    for angle in (np.pi, np.pi - 1e-9, 1e-9, 0.0):
        q1 = random_unit_quaternion(rng)
        cases.append((q1, drake_mul(q1, drake_aa_quat(angle, AXES["(1,-1,1)/√3"]))))
    for q_WD, q_WE in cases:
        phi_drake = drake_angle(drake_R(q_WD).T @ drake_R(q_WE))
        deta, dq = qm.error(q_WD, q_WE)
        if deta < 0.0:
            # Opposite hemispheres: the angle is measured the long way round.
            assert abs(qm.error_angle(deta, dq) - (2 * np.pi - phi_drake)) <= 1e-12
            deta, dq = qm.error(q_WD, -q_WE)
        # atan2 is well conditioned at every angle; Drake's angle likewise comes from the
        # quaternion via atan2, so both agree to ~eps·10 (1e-12 generous).
        phi = qm.error_angle(deta, dq)
        assert 0.0 <= phi <= np.pi
        assert abs(phi - phi_drake) <= 1e-12


# ----------------------------------------------------------------------------- 6. eq. 25


def test_lyapunov_equals_eq25_directly():
    rng = np.random.default_rng(15)
    for _ in range(300):
        q_WD, q_WE = random_unit_quaternion(rng), random_unit_quaternion(rng)
        if rng.random() < 0.5:
            q_WE = -q_WE
        deta, _ = qm.error(q_WD, q_WE)
        V_direct = (q_WE[0] - q_WD[0]) ** 2 + np.sum((q_WE[1:] - q_WD[1:]) ** 2)
        # Sum of 4 squares of differences ≤ 2: error ~ 10 eps; V ∈ [0, 4].
        assert abs(qm.lyapunov_function(deta) - V_direct) <= TIGHT


# ----------------------------------------------------------------------------- 7. derivative


def test_derivative_is_central_difference_of_propagate():
    rng = np.random.default_rng(16)
    h = 1e-5
    for _ in range(50):
        q = random_unit_quaternion(rng)
        w = rng.normal(size=3) * 1.5
        fd = (qm.propagate(q, w, h) - qm.propagate(q, w, -h)) / (2 * h)
        # propagate is exact: q(h) = exp(ω h) q, so the central-difference truncation error is
        # (h²/6)‖q'''‖ = (h²/6)(|ω|/2)³ ≲ 1e-10·(|ω|/2)³; rounding adds ~4 eps/(2h) ≈ 5e-11.
        tol = (h**2 / 6) * (np.linalg.norm(w) / 2) ** 3 + 1e-10
        np.testing.assert_allclose(qm.derivative(q, w), fd, rtol=0, atol=tol)


def test_derivative_matches_drake_trajectory_and_yuan_eq11():
    rng = np.random.default_rng(17)
    h = 1e-5
    for _ in range(20):
        axis = random_unit_vector(rng)
        rate = rng.uniform(0.3, 2.0)
        R0 = RotationMatrix(Quaternion(random_unit_quaternion(rng)))

        def q_of_t(t):
            return RotationMatrix(AngleAxis(rate * t, axis)).multiply(R0).ToQuaternion().wxyz()

        t = rng.uniform(-3, 3)
        q = q_of_t(t)
        qp, qm_ = q_of_t(t + h), q_of_t(t - h)
        qp, qm_ = (qp if qp @ q > 0 else -qp), (qm_ if qm_ @ q > 0 else -qm_)
        fd = (qp - qm_) / (2 * h)
        w_W = rate * axis  # R_WB(t) = Rot(axis, rate t) R0  =>  Ṙ Rᵀ = (rate·axis)×
        # Truncation (h²/6)(rate/2)³ < 2e-11; samples carry ~4 eps rounding -> /2h ≈ 5e-11.
        np.testing.assert_allclose(qm.derivative(q, w_W), fd, rtol=0, atol=1e-9)
        # Yuan eq. 11 (body ω): d/dt [η; q] = 1/2 [0 −ωᵀ; ω −ω×] [η; q], ω = ω_B = R_WBᵀ ω_W.
        w_B = RotationMatrix(Quaternion(q)).matrix().T @ w_W
        Omega = np.zeros((4, 4))
        Omega[0, 1:] = -w_B
        Omega[1:, 0] = w_B
        Omega[1:, 1:] = -own_skew(w_B)
        yuan = 0.5 * Omega @ q
        np.testing.assert_allclose(qm.derivative(q, w_W), yuan, rtol=0, atol=TIGHT * 10)
        np.testing.assert_allclose(yuan, fd, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- 8. propagate


def test_propagate_matches_closed_form_single_step():
    rng = np.random.default_rng(18)
    for h in (1e-9, 1e-5, 1e-3, 0.1, 1.0, 3.0):
        for _ in range(20):
            q = random_unit_quaternion(rng)
            w = rng.normal(size=3)
            theta = np.linalg.norm(w) * h
            expected = drake_mul(drake_aa_quat(theta, w), q)
            np.testing.assert_allclose(qm.propagate(q, w, h), expected, rtol=0, atol=TIGHT)
    # ω = 0 leaves q unchanged (to the rounding of the renormalisation).
    q = random_unit_quaternion(rng)
    np.testing.assert_allclose(qm.propagate(q, np.zeros(3), 0.01), q, rtol=0, atol=4 * EPS)


@pytest.mark.slow
def test_propagate_million_steps_norm_and_closed_form():
    N, h = 1_000_000, 1e-3
    axis = np.array([1.0, -2.0, 3.0]) / np.sqrt(14.0)
    w = 1.0 * axis  # ~1 rad/s about a non-coordinate axis
    q0 = drake_aa_quat(0.7, [0.2, 0.5, -1.0])
    q = q0
    propagate = qm.propagate
    for _ in range(N):
        q = propagate(q, w, h)

    # Without renormalisation the stored step quaternion p = exp(ω h) has an exact norm off by
    # δ ≤ eps/2 (its w = cos(5e-4) sits on a grid of spacing eps), a bias that compounds to
    # N δ ≈ 4e-11; propagate() renormalises, so only a few eps of rounding remain. The brief's
    # requirement is 1e-12 after 10^6 steps.
    p = qm.exp_map(w * h)
    norm2_exact = sum(Fraction(float(c)) ** 2 for c in p)  # ‖p‖², exact rational
    assert N * abs(float(norm2_exact - 1) / 2) > 1e-12  # the bias renormalising must remove
    assert abs(np.linalg.norm(q) - 1.0) <= 1e-12

    # Closed form: rotation by |ω|·N h = 1000 rad about the axis. Per-component rounding
    # accumulates between sqrt(N) eps (2.2e-13) and N eps (2.2e-10); the angle error is
    # ~ N h |ω| eps ≈ 2e-13. Use the N eps bound.
    expected = drake_mul(drake_aa_quat(np.linalg.norm(w) * N * h, axis), q0)
    np.testing.assert_allclose(q, expected, rtol=0, atol=N * EPS)


# ----------------------------------------------------------------------------- 9/10. error rates


def _constant_rate_trajectory(q0, w):
    """q_W(t) = exp(ω t) ⊗ q0 from Drake (independent of the module's propagate)."""
    rate = np.linalg.norm(w)

    def q_of_t(t):
        return drake_mul(drake_aa_quat(rate * t, w), q0)

    return q_of_t


def _two_rotating_frames(rng):
    """Hand and desired frames turning at constant random rates: (w_E, w_D, q_WE(t), q_WD(t))."""
    w_E = rng.normal(size=3)
    w_D = rng.normal(size=3)
    q_WE_t = _constant_rate_trajectory(random_unit_quaternion(rng), w_E)
    q_WD_t = _constant_rate_trajectory(random_unit_quaternion(rng), w_D)
    return w_E, w_D, q_WE_t, q_WD_t


def _world_error_drake(q_WD, q_WE):
    """(δη, δq_W) from Drake: q_WE ⊗ q_WD*."""
    e = drake_mul(q_WE, drake_inv(q_WD))
    return e[0], e[1:]


@pytest.mark.parametrize("seed", [19, 20, 21])
def test_error_rate_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    w_E, w_D, q_WE_t, q_WD_t = _two_rotating_frames(rng)
    h = 1e-5
    # ε(t) = a(t) ε0 b(t)* with a, b rotating at |ω|/2, |ω_d|/2, so ‖ε'''‖ ≤ ((|ω|+|ω_d|)/2)³;
    # truncation (h²/6)·that ≲ 1e-10·that; samples have ~5 eps rounding -> ~6e-11 after /2h.
    tol = (h**2 / 6) * ((np.linalg.norm(w_E) + np.linalg.norm(w_D)) / 2) ** 3 + 2e-10
    for t in rng.uniform(-5, 5, size=5):
        deta, dq_W = _world_error_drake(q_WD_t(t), q_WE_t(t))
        ep = _world_error_drake(q_WD_t(t + h), q_WE_t(t + h))
        em = _world_error_drake(q_WD_t(t - h), q_WE_t(t - h))
        fd_eta = (ep[0] - em[0]) / (2 * h)
        fd_q = (ep[1] - em[1]) / (2 * h)
        deta_dot, dq_dot = qm.error_rate(deta, dq_W, w_E, w_D)
        assert abs(deta_dot - fd_eta) <= tol
        np.testing.assert_allclose(dq_dot, fd_q, rtol=0, atol=tol)
        # Same with the module's own error + error_in_world as inputs.
        d2, dq_D = qm.error(q_WD_t(t), q_WE_t(t))
        deta_dot2, dq_dot2 = qm.error_rate(d2, qm.error_in_world(q_WD_t(t), dq_D), w_E, w_D)
        assert abs(deta_dot2 - fd_eta) <= tol
        np.testing.assert_allclose(dq_dot2, fd_q, rtol=0, atol=tol)


@pytest.mark.parametrize("seed", [22, 23, 24])
def test_eq26_lyapunov_rate(seed):
    rng = np.random.default_rng(seed)
    w_E, w_D, q_WE_t, q_WD_t = _two_rotating_frames(rng)
    h = 1e-5

    def V(t):  # eq. 25 directly from the two quaternions
        return float(np.sum((q_WE_t(t) - q_WD_t(t)) ** 2))

    # V = ‖a − b‖² with a, b rotating at rates ≤ |ω|/2: |V'''| ≤ 8·((|ω|+|ω_d|)/2)³ (product
    # rule on a quadratic); truncation (h²/6)·that, rounding ~10 eps/(2h) ≈ 1e-10.
    tol = (h**2 / 6) * 8 * ((np.linalg.norm(w_E) + np.linalg.norm(w_D)) / 2) ** 3 + 3e-10
    for t in rng.uniform(-5, 5, size=5):
        deta, dq_D = qm.error(q_WD_t(t), q_WE_t(t))
        dq_W = qm.error_in_world(q_WD_t(t), dq_D)
        fd = (V(t + h) - V(t - h)) / (2 * h)
        assert abs(qm.lyapunov_function(deta) - V(t)) <= TIGHT
        assert abs(float(dq_W @ (w_E - w_D)) - fd) <= tol


# ----------------------------------------------------------------------------- 11. exp_map, validation


@pytest.mark.parametrize(
    "theta",
    [0.0, 1e-300, 1e-16, 1e-12, 1e-8, 1e-6, 5e-5, 9.9999e-5, 1e-4, 1.0001e-4, 2e-4, 1e-3, 5e-3, 0.02, 0.1,
     1.0, np.pi, 7.0],
)
def test_exp_map_matches_drake_including_near_zero(theta):
    rng = np.random.default_rng(25)
    for axis in list(AXES.values()) + [random_unit_vector(rng) for _ in range(5)]:
        q = qm.exp_map(theta * axis)
        ref = drake_aa_quat(theta, axis)
        # w = cos(θ/2) to eps. The vector part is sin(θ/2) r ≈ θ/2 r: compare relatively
        # (the Taylor branch drops θ⁴/3840 ≤ 3e-20 relative for θ < 1e-4), 8 eps relative.
        assert abs(q[0] - ref[0]) <= 2 * EPS
        assert np.linalg.norm(q[1:] - ref[1:]) <= 8 * EPS * theta
        assert abs(np.linalg.norm(q) - 1.0) <= 2 * EPS


def test_exp_map_continuous_across_taylor_switch():
    axis = AXES["(1,-1,1)/√3"]
    below = qm.exp_map(np.nextafter(1e-4, 0.0) * axis)
    above = qm.exp_map(1e-4 * axis)
    # The two points are one ulp (1.4e-20) apart in θ; the vector parts must agree to ~eps·θ.
    assert np.linalg.norm(below[1:] - above[1:]) <= 8 * EPS * 1e-4


@pytest.mark.parametrize(
    "bad",
    [
        [1.1, 0.0, 0.0, 0.0],
        [1.0 + 1e-8, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [np.nan, 0.0, 0.0, 0.0],
        [1.0, np.nan, 0.0, 0.0],
        [np.inf, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0, 0.0],
        [[1.0, 0.0], [0.0, 0.0]],
    ],
)
def test_require_unit_raises_naming_argument(bad):
    with pytest.raises(ValueError, match="q_WD_desired"):
        qm.require_unit(bad, "q_WD_desired")


def test_require_unit_accepts_unit():
    q = qm.require_unit([1, 0, 0, 0], "q")
    assert q.dtype == float and np.all(q == [1.0, 0.0, 0.0, 0.0])
    qm.require_unit([1.0 + 1e-10, 0.0, 0.0, 0.0], "q")  # inside the default 1e-9 tolerance
    qm.require_unit(np.array([0.5, 0.5, -0.5, 0.5]), "q")
    with pytest.raises(ValueError, match="q"):
        qm.require_unit([1.0 + 1e-10, 0.0, 0.0, 0.0], "q", tolerance=1e-12)


@pytest.mark.parametrize(
    "axis", [[0.0, 0.0, 0.0], [np.nan, 1.0, 0.0], [np.inf, 0.0, 0.0], [0.0, -np.inf, 1.0]]
)
def test_from_axis_angle_rejects_bad_axis(axis):
    with pytest.raises(ValueError, match="axis"):
        qm.from_axis_angle(axis, 0.3)


# ----------------------------------------------------------------------------- 12. frame-slip guard


def test_frame_slip_unmapped_dq_D_increases_V():
    """ω = −k δq_W decreases V; ω = −k δq_D (δq_D wrongly taken as W) increases it here.

    R_WD is a 120° turn about n = (1,1,1)/√3 and the error axis u ⟂ n, so
    δq_W · δq_D = cos(120°)|δq|² < 0: eq. 26 gives dV/dt = −k δq_W·δq_D > 0 for the slip.
    """
    k, h = 2.0, 1e-4
    n = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
    u = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    q_WD = drake_aa_quat(2 * np.pi / 3, n)
    q_WE = drake_mul(q_WD, drake_aa_quat(0.2, u))  # E = D turned 0.2 rad about D's u
    w_D = np.zeros(3)

    deta, dq_D = qm.error(q_WD, q_WE)
    dq_W = qm.error_in_world(q_WD, dq_D)
    np.testing.assert_allclose(dq_D, np.sin(0.1) * u, rtol=0, atol=TIGHT)  # in D, as documented
    assert np.linalg.norm(dq_W - dq_D) > 0.1  # the frames really differ

    def V(q):  # eq. 25 directly
        return float(np.sum((q - q_WD) ** 2))

    V0 = V(q_WE)
    good = -k * dq_W
    slip = -k * dq_D
    # Eq. 26 (true world-frame law) with each command.
    assert float(dq_W @ (good - w_D)) < 0.0
    assert float(dq_W @ (slip - w_D)) > 0.0
    # The slipped law would *believe* V decreases (δq_D · ω_slip < 0) ...
    assert float(dq_D @ slip) < 0.0
    # ... but actually integrating (one exact step, Drake closed form) shows V increasing.
    def V_after(w, dt):
        return V(drake_mul(drake_aa_quat(np.linalg.norm(w) * dt, w), q_WE))

    V_good, V_slip = V_after(good, h), V_after(slip, h)
    assert V_good < V0 < V_slip
    # And the rates agree with eq. 26. Central difference: remainder (h²/6)|V'''| with
    # |V'''| ≤ 2(|ω|/2)³ ≈ 3e-3 for |ω| = 0.28, i.e. ~5e-12; rounding ~10 eps/(2h) ≈ 1e-11.
    for w in (good, slip):
        fd = (V_after(w, h) - V_after(w, -h)) / (2 * h)
        assert abs(fd - float(dq_W @ w)) <= 1e-10
    # error_rate's dδη/dt = −½ dV/dt has the same signs.
    assert qm.error_rate(deta, dq_W, good, w_D)[0] > 0.0
    assert qm.error_rate(deta, dq_W, slip, w_D)[0] < 0.0


def test_batch_shepperd_is_the_float_function_bit_for_bit_on_every_pivot():
    """The batch stepper's Shepperd (:func:`quaternions_of`: :func:`qm.shepperd` compiled over
    runs) must give each run exactly the float function's quaternion — every branch: near the
    identity (trace pivot), half-turns about each axis (the diagonal pivots), the ties — and so
    Drake's rotation to rounding."""
    from qfb_drake.robot.batch_kinematics import quaternions_of

    rng = np.random.default_rng(11)
    Rs = [drake_aa_R(a, ax) for a in BRANCH_ANGLES for ax in AXES.values()]
    Rs += [drake_R(random_unit_quaternion(rng)) for _ in range(200)]
    batch = quaternions_of(np.array([R.ravel() for R in Rs]).T).T
    pivots = set()
    for R, q in zip(Rs, batch, strict=True):
        floats = qm.from_rotation_matrix_floats(R.tolist())
        assert q.tolist() == list(floats)  # bit for bit
        assert sign_distance(q, RotationMatrix(R).ToQuaternion().wxyz()) <= TIGHT
        pivots.add(int(np.argmax([np.trace(R), R[0, 0], R[1, 1], R[2, 2]])))
    assert pivots == {0, 1, 2, 3}  # every branch was taken
