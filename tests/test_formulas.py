"""qfb_drake.core.formulas alone: each formula against an independent computation, on floats and on
arrays over runs (the same function, the same numbers to the bit).

Independent references: Drake's Quaternion product and RotationMatrix (eq. 13, δq_W = R_WD δq_D),
central differences of e0 along an exact rotation (the feedback rate), numpy block matrices
(eqs. 20 and 34), the definitions of eqs. 28/30, 40/44 and the sign policies written out case by
case.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from qfb_drake.core import formulas as f
from qfb_drake.core import quaternion as quat


def unit_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def spd(rng):
    A = rng.normal(size=(3, 3))
    return A @ A.T + 0.5 * np.eye(3)


def test_quaternion_error_is_drakes_product_and_rotation():
    rng = np.random.default_rng(13)
    for q_WD, q_WE in zip(unit_quaternions(rng, 100), unit_quaternions(rng, 100)):
        deta, dq_D = f.quaternion_error(tuple(q_WD), tuple(q_WE))
        expected = (Quaternion(q_WD).inverse().multiply(Quaternion(q_WE))).wxyz()
        np.testing.assert_allclose((deta, *dq_D), expected, rtol=0, atol=1e-15)
        dq_W = f.rotate(tuple(q_WD), dq_D)
        np.testing.assert_allclose(dq_W, RotationMatrix(Quaternion(q_WD)).matrix() @ dq_D,
                                   rtol=0, atol=1e-15)
        # The W-frame error is the vector part of q_WE ⊗ q_WD* (module docstring of quaternion).
        np.testing.assert_allclose(dq_W, Quaternion(q_WE).multiply(Quaternion(q_WD).inverse()).xyz(),
                                   rtol=0, atol=1e-15)


def test_the_same_functions_on_arrays_give_the_floats_to_the_bit():
    rng = np.random.default_rng(7)
    n = 64
    q_WD, q_WE = unit_quaternions(rng, n), unit_quaternions(rng, n)
    h = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    V_d, A_d, V = rng.normal(size=(n, 6)), rng.normal(size=(n, 6)), rng.normal(size=(n, 6))
    e_p = rng.normal(size=(n, 3))
    K0, Kp, Kv, Kw = (tuple(spd(rng).ravel()) for _ in range(4))
    for policy in (f.SHORTEST, f.CONTINUOUS, f.HYBRID):
        for form in (f.QUATERNION, f.EULER_ROTATION, f.LOGARITHM):
            arrays = f.signed_error(policy, tuple(q_WD.T), tuple(q_WE.T), h)
            deta, dq_D, dq_W, sign = arrays
            e0 = f.feedback(form, deta, dq_W)
            k0 = f.k0_used(form, 0.7, deta, 1e-3)
            twist = f.rate_twist(tuple(V_d.T), e0, tuple(e_p.T), K0, Kp)
            accel = f.acceleration_twist(tuple(A_d.T), tuple(V.T), tuple(V_d.T), e0, tuple(e_p.T),
                                         k0, Kw, Kv, Kp)
            rate = f.feedback_rate(form, deta, dq_W, tuple(V[:, :3].T), tuple(V_d[:, :3].T))
            for i in range(n):
                one = f.signed_error(policy, tuple(q_WD[i].tolist()), tuple(q_WE[i].tolist()), float(h[i]))
                assert one[0] == deta[i] and one[3] == np.broadcast_to(sign, (n,))[i]
                assert one[1] == tuple(x[i] for x in dq_D) and one[2] == tuple(x[i] for x in dq_W)
                e0_i = f.feedback(form, one[0], one[2])
                assert e0_i == tuple(x[i] for x in e0)
                k0_i = f.k0_used(form, 0.7, one[0], 1e-3)
                assert k0_i == np.broadcast_to(k0, (n,))[i]
                assert f.rate_twist(tuple(V_d[i].tolist()), e0_i, tuple(e_p[i].tolist()), K0, Kp) == \
                    tuple(x[i] for x in twist)
                assert f.acceleration_twist(
                    tuple(A_d[i].tolist()), tuple(V[i].tolist()), tuple(V_d[i].tolist()), e0_i,
                    tuple(e_p[i].tolist()), k0_i, Kw, Kv, Kp) == tuple(x[i] for x in accel)
                assert f.feedback_rate(form, one[0], one[2], tuple(V[i, :3].tolist()),
                                       tuple(V_d[i, :3].tolist())) == tuple(x[i] for x in rate)


def test_sign_policies_written_out():
    for deta in (-0.7, -1e-12, 0.0, 1e-12, 0.4):
        for h in (-1.0, 1.0):
            assert f.applied_sign(f.SHORTEST, deta, h) == (-1.0 if deta < 0 else 1.0)
            assert f.applied_sign(f.CONTINUOUS, deta, h) == 1.0
            assert f.applied_sign(f.HYBRID, deta, h) == h
            # Hybrid jump set h δη < −δ (δ = 0.2): only then h flips, and the count rises.
            flips = h * deta < -0.2
            assert f.sign_memory_update(f.HYBRID, 0.2, deta, h, 3.0) == ((-h if flips else h),
                                                                          4.0 if flips else 3.0)
            shortest = f.sign_memory_update(f.SHORTEST, 0.2, deta, h, 0.0)
            assert shortest == (f.applied_sign(f.SHORTEST, deta, h), float(shortest[0] != h))
        assert f.initial_sign(f.HYBRID, deta) == (1.0 if deta >= 0 else -1.0)
        assert f.initial_sign(f.CONTINUOUS, deta) == 1.0
    q = (0.1, -0.5, 0.5, 0.7)
    assert f.nearest_sign(q, (-0.1, 0.5, -0.5, -0.7)) == (-0.1, 0.5, -0.5, -0.7)
    assert f.nearest_sign(q, (1.0, 0.0, 0.0, 0.0)) == q


@pytest.mark.parametrize("form", [f.QUATERNION, f.EULER_ROTATION])
def test_feedback_is_eq28_or_eq30_and_its_rate_is_the_derivative(form):
    """e0 = δq (eq. 28) or sin φ r (eq. 30); d e0/dt against central differences along an
    exact motion q_WE(t) = exp(ω t/2) ⊗ q_WE(0), q_WD(t) = exp(ω_d t/2) ⊗ q_WD(0)."""
    rng = np.random.default_rng(30)
    for _ in range(20):
        q_WD0, q_WE0 = unit_quaternions(rng, 2)
        w, w_d = rng.normal(size=3), rng.normal(size=3)

        def e0_at(t):
            q_WD = quat.multiply(quat.exp_map(w_d * t), q_WD0)
            q_WE = quat.multiply(quat.exp_map(w * t), q_WE0)
            deta, dq_D = f.quaternion_error(tuple(q_WD), tuple(q_WE))
            return deta, f.rotate(tuple(q_WD), dq_D)

        deta, dq_W = e0_at(0.0)
        phi = 2 * np.arctan2(np.linalg.norm(dq_W), deta)
        e0 = np.array(f.feedback(form, deta, dq_W))
        r = np.array(dq_W) / np.linalg.norm(dq_W)
        expected = np.sin(phi / 2) * r if form == f.QUATERNION else np.sin(phi) * r
        np.testing.assert_allclose(e0, expected, rtol=0, atol=1e-14)
        h = 1e-5
        numeric = (np.array(f.feedback(form, *e0_at(h))) - np.array(f.feedback(form, *e0_at(-h)))) / (2 * h)
        analytic = f.feedback_rate(form, deta, dq_W, tuple(w), tuple(w_d))
        # central difference error O(h²‖e0'''‖) ≈ 1e-10 for ‖ω‖ ~ 2
        np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-8)


def test_rate_and_acceleration_brackets_are_eqs_20_and_34_as_matrices():
    rng = np.random.default_rng(20)
    K0, Kp, Kv, Kw = (spd(rng) for _ in range(4))
    V_d, A_d, V = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    e0, e_p = rng.normal(size=3), rng.normal(size=3)
    block = np.block([[K0, np.zeros((3, 3))], [np.zeros((3, 3)), Kp]])
    np.testing.assert_allclose(
        f.rate_twist(V_d, e0, e_p, tuple(K0.ravel()), tuple(Kp.ravel())),
        V_d - block @ np.concatenate((e0, e_p)), rtol=0, atol=1e-14)
    k0 = 0.37
    damping = np.block([[Kw, np.zeros((3, 3))], [np.zeros((3, 3)), Kv]])
    expected = A_d - damping @ (V - V_d) - np.concatenate((k0 * e0, Kp @ e_p))
    np.testing.assert_allclose(
        f.acceleration_twist(A_d, V, V_d, e0, e_p, k0, *(tuple(K.ravel()) for K in (Kw, Kv, Kp))),
        expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(f.position_error((1.0, 2.0, 3.0), (0.5, 2.5, -1.0)), (0.5, -0.5, 4.0))


def test_eq44_gain_and_its_bound():
    k0, deta_min = 2.0, 1e-3
    assert f.k0_used(f.QUATERNION, k0, -0.3, deta_min) == k0  # eq. 40
    for deta in (0.9, 0.2, -0.2, 2e-3):
        assert f.k0_used(f.EULER_ROTATION, k0, deta, deta_min) == pytest.approx(k0 / (2 * deta), rel=1e-15)
    # Inside the bound: k0 / (2 δη_min) with δη's sign; δη = 0 counts as +.
    assert f.k0_used(f.EULER_ROTATION, k0, 1e-4, deta_min) == k0 / (2 * deta_min)
    assert f.k0_used(f.EULER_ROTATION, k0, -1e-4, deta_min) == -k0 / (2 * deta_min)
    assert f.k0_used(f.EULER_ROTATION, k0, 0.0, deta_min) == k0 / (2 * deta_min)
    # Hence K0 e0 = k0 δq outside the bound (eq. 43) and (δη/δη_min) k0 δq inside.
    dq = np.array([0.1, -0.2, 0.3])
    for deta in (0.5, -0.5, 5e-4):
        K0e0 = f.k0_used(f.EULER_ROTATION, k0, deta, deta_min) * np.array(f.feedback(f.EULER_ROTATION, deta, dq))
        expected = k0 * dq * (1.0 if abs(deta) >= deta_min else abs(deta) / deta_min)
        np.testing.assert_allclose(K0e0, expected, rtol=1e-14)


def test_error_angle_and_lyapunov_function():
    for phi in (0.0, 0.3, np.pi / 2, np.pi, 4.0):
        deta, dq = np.cos(phi / 2), np.sin(phi / 2) * np.array([0.0, 0.6, 0.8])
        assert f.error_angle(deta, dq) == pytest.approx(phi, abs=1e-15)
        assert f.lyapunov_function(deta) == pytest.approx(2 * (1 - np.cos(phi / 2)), abs=1e-15)


def test_the_log_forms_rate_series_is_the_direct_formula_where_it_takes_over():
    """Below ‖δq‖ = 1e-4 the log form's rate factor g = (φ − 2 δη ‖δq‖)/‖δq‖³ is the series
    4/3 + 2/5 ‖δq‖²: against the direct formula (written here from math's atan2) on both sides
    of the switch, to its cancellation error ~4 ε/‖δq‖² plus the series' next term 3/14 ‖δq‖⁴."""
    import math

    from qfb_drake.core.formulas import _log_scale_rate

    for s in (1.5e-4, 1.0001e-4, 0.9999e-4, 0.5e-4, 2e-5):
        deta = math.sqrt(1.0 - s * s)
        dq = (s * 0.6, -s * 0.8, 0.0)
        direct = (2.0 * math.atan2(s, deta) - 2.0 * deta * s) / s ** 3
        tol = 4 * np.finfo(float).eps / s ** 2 + 3 / 14 * s ** 4
        assert _log_scale_rate(deta, dq) == pytest.approx(direct, rel=tol, abs=0), s
