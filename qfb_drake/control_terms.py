"""Pieces shared by the resolved-rate (eq. 20) and resolved-acceleration (eq. 34) laws.

numpy (plus Drake's Eigen inverse in :class:`ResolvedInverse`). Spatial vectors are in Drake's order ``[rotation; translation]``, so Yuan's
``[ṗ; ω] = J θ̇`` (eq. 18) is written here ``V_WE_W = [w_WE_W; v_WE_W] = Jv_V_WE_W θ̇``.
"""

from __future__ import annotations

from enum import StrEnum

import math

import numpy as np
from pydrake.math import inv as _inverse

from qfb_drake.quaternion import error_rate_floats


class FeedbackForm(StrEnum):
    """Which orientation feedback ``e0`` the laws use (section III)."""

    QUATERNION = "quaternion"  # eq. 28: e0 = δq
    EULER_ROTATION = "euler"  # eq. 30: e0 = 2 δη δq = sin φ r


class ControlFailure(RuntimeError):
    """A law cannot produce a command; the simulation stops and keeps what was logged."""


class SingularJacobianError(ControlFailure):
    """The hand Jacobian is (numerically) singular, so J⁺ of eqs. 20/34 is not defined."""


class NonFiniteSignalError(ControlFailure):
    """A NaN or infinity reached a law's inputs (the simulation diverged)."""


def gain_matrix(value, name: str) -> np.ndarray:
    """A 3×3 symmetric positive-definite gain from a scalar, a 3-vector (diagonal) or a 3×3.

    Raises ValueError naming ``name`` for a wrong shape, a non-finite entry, an asymmetric
    matrix or one that is not positive definite.
    """
    K = np.asarray(value, dtype=float)
    if K.ndim == 0:
        K = float(K) * np.eye(3)
    elif K.shape == (3,):
        K = np.diag(K)
    elif K.shape == (9,):
        K = K.reshape(3, 3)
    if K.shape != (3, 3):
        raise ValueError(
            f"gain {name} must be a scalar, 3 diagonal entries or a 3x3 matrix; got shape "
            f"{np.shape(value)}"
        )
    if not np.all(np.isfinite(K)):
        raise ValueError(f"gain {name} has a non-finite entry: {K.tolist()}")
    if not np.allclose(K, K.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(K).max())):
        raise ValueError(f"gain {name} must be symmetric; got {K.tolist()}")
    eigenvalues = np.linalg.eigvalsh(K)
    if eigenvalues.min() <= 0.0:
        raise ValueError(
            f"gain {name} must be positive definite; its eigenvalues are {eigenvalues.tolist()}"
        )
    return K


def check_law_arguments(num_velocities: int, singular_tolerance: float) -> None:
    """The checks every resolved-motion law makes: n ≥ 6 joints, 0 ≤ tolerance < 1."""
    if num_velocities < 6:
        raise ValueError(
            f"resolved motion control needs at least 6 joints for a 6-D hand motion; "
            f"the arm has {num_velocities}"
        )
    if not 0.0 <= singular_tolerance < 1.0:
        raise ValueError(f"singular_tolerance must be in [0, 1); got {singular_tolerance}")


def positive_scalar(value, name: str) -> float:
    """A finite scalar > 0, or ValueError naming ``name``."""
    if np.ndim(value) != 0:
        raise ValueError(f"{name} must be a scalar; got shape {np.shape(value)}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number; got {value!r}") from None
    if not np.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0; got {value!r}")
    return x


def solve_resolved(J: np.ndarray, V: np.ndarray, singular_tolerance: float) -> np.ndarray:
    """``J⁺ V``: the inverse for a square J (n = 6), the Moore–Penrose inverse for n > 6.

    For n > 6 with J of full row rank, ``J⁺ = Jᵀ (J Jᵀ)⁻¹`` and ``J⁺ V`` is the minimum-norm
    joint vector that produces V. Raises :class:`SingularJacobianError` when the inverse
    condition number σ_min/σ_max of J falls below ``singular_tolerance``.
    """
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(V))):
        raise NonFiniteSignalError(
            f"non-finite value in the resolved-motion inputs: J finite = {bool(np.all(np.isfinite(J)))}, "
            f"commanded twist/acceleration = {np.array2string(np.asarray(V), precision=4)}"
        )
    singular_values = np.linalg.svd(J, compute_uv=False)
    ratio = singular_values[-1] / singular_values[0] if singular_values[0] > 0 else 0.0
    if not ratio >= singular_tolerance:  # also catches NaN
        raise SingularJacobianError(
            f"hand Jacobian is singular: sigma_min/sigma_max = {ratio:.3g} < "
            f"{singular_tolerance:.3g} (singular values {np.array2string(singular_values, precision=4)})"
        )
    if J.shape[0] == J.shape[1]:
        return np.linalg.solve(J, V)
    return J.T @ np.linalg.solve(J @ J.T, V)


class ResolvedInverse:
    """J⁺ of :func:`solve_resolved`, formed once per J and applied to several right-hand sides.

    The fast path of the fused laws (one J per control tick, one or two solves). ``J⁺`` is the
    inverse (n = 6) or ``Jᵀ (J Jᵀ)⁻¹`` (n > 6), from Drake's Eigen inverse (~2 µs for 6 × 6,
    against ~5 µs for ``np.linalg.solve`` and ~9 µs for the SVD that checks singularity).
    The singularity test uses the bound ``σ_min/σ_max ≥ 1 / (‖J‖_F ‖J⁻¹‖_F)`` (n = 6) or
    ``1 / (‖J‖_F ‖(J Jᵀ)⁻¹‖_F^½)`` (n > 6), at most a factor 6 below the true ratio; when the
    bound cannot certify the tolerance, or anything is not finite, :meth:`solve` hands over to
    :func:`solve_resolved`, which decides and raises exactly as before. So the result equals
    ``solve_resolved(J, V, singular_tolerance)`` to rounding, and the errors are the same.
    """

    __slots__ = ("_J", "_tolerance", "_J_plus")

    def __init__(self, J: np.ndarray, singular_tolerance: float):
        self._J, self._tolerance = J, singular_tolerance
        self._J_plus = None
        if J.shape[1] == 6:
            J_inv = _inverse(J)
            bound_sq = _frobenius_sq(J) * _frobenius_sq(J_inv)
            J_plus = J_inv
        else:
            JJt_inv = _inverse(J.dot(J.T))
            bound_sq = _frobenius_sq(J) * math.sqrt(_frobenius_sq(JJt_inv))
            J_plus = J.T.dot(JJt_inv)
        # σ_min/σ_max ≥ 1/sqrt(bound_sq) ≥ tolerance  ⇔  bound_sq · tolerance² ≤ 1
        if math.isfinite(bound_sq) and bound_sq * singular_tolerance * singular_tolerance <= 1.0:
            self._J_plus = J_plus

    def solve(self, V: np.ndarray) -> np.ndarray:
        """``J⁺ V`` (as :func:`solve_resolved`; raises the same errors)."""
        if self._J_plus is not None:
            x = self._J_plus.dot(V)
            if math.isfinite(x.dot(x)):
                return x
        return solve_resolved(self._J, np.asarray(V), self._tolerance)


def _frobenius_sq(A: np.ndarray) -> float:
    a = A.ravel(order="K")  # a view for C- or Fortran-ordered arrays
    return float(a.dot(a))


def position_error(p_WE_W: np.ndarray, p_WD_W: np.ndarray) -> np.ndarray:
    """Eq. 2: ``e_p = p − p_d`` (hand position minus desired), in W."""
    return np.asarray(p_WE_W) - np.asarray(p_WD_W)


def feedback_vector(form: FeedbackForm, deta: float, dq_W: np.ndarray) -> np.ndarray:
    """``e0``: δq_W for QUATERNION (eq. 28), ``2 δη δq_W = sin φ r`` for EULER_ROTATION (eq. 30)."""
    return np.array(feedback_vector_floats(form, float(deta), np.asarray(dq_W, dtype=float).tolist()))


def feedback_rate(
    form: FeedbackForm, deta: float, dq_W: np.ndarray, w_WE_W: np.ndarray, w_WD_W: np.ndarray
) -> np.ndarray:
    """``d e0 / dt`` along the measured motion, from :func:`qfb_drake.quaternion.error_rate`."""
    return np.array(feedback_rate_floats(
        form, float(deta), *(np.asarray(x, dtype=float).tolist() for x in (dq_W, w_WE_W, w_WD_W))))


def feedback_vector_floats(form: FeedbackForm, deta: float, dq_W) -> tuple[float, float, float]:
    """:func:`feedback_vector` on floats (it computes it; the fused laws call it directly)."""
    if form is FeedbackForm.QUATERNION:
        return tuple(dq_W)
    scale = 2.0 * deta
    return (scale * dq_W[0], scale * dq_W[1], scale * dq_W[2])


def feedback_rate_floats(form: FeedbackForm, deta: float, dq_W, w_WE_W, w_WD_W) -> tuple[float, float, float]:
    """:func:`feedback_rate` on floats, from :func:`qfb_drake.quaternion.error_rate_floats`
    (it computes it; the fused laws call it directly)."""
    deta_dot, (ax, ay, az) = error_rate_floats(deta, dq_W, w_WE_W, w_WD_W)
    if form is FeedbackForm.QUATERNION:
        return (ax, ay, az)
    qx, qy, qz = dq_W
    return (2.0 * (deta_dot * qx + deta * ax), 2.0 * (deta_dot * qy + deta * ay),
            2.0 * (deta_dot * qz + deta * az))


def velocity_servo(v: np.ndarray, velocity_command: np.ndarray, acceleration_feedforward: np.ndarray,
                   Kv_joint: float) -> np.ndarray:
    """The joint rate servo's ``θ̈ = θ̈_ff + Kv_joint (θ̇_C − θ̇)`` (JointVelocityServo)."""
    return acceleration_feedforward + Kv_joint * (velocity_command - v)


def euler_gain_scale(deta: float, deta_min: float) -> float:
    """Eq. 44's ``(2 δη)⁻¹`` with δη kept at least ``deta_min`` in magnitude.

    With e0 = 2 δη δq, ``(2 δη)⁻¹ e0 = δq`` (eq. 43) whenever |δη| ≥ deta_min; closer to 180°
    the bounded gain gives ``(δη / deta_min) δq``, which vanishes at δη = 0 instead of the
    unbounded gain of eq. 44 meeting a zero error (0·∞). The sign of δη is kept (δη = 0 → +).
    """
    bounded = max(abs(deta), deta_min)
    return 1.0 / (2.0 * (bounded if deta >= 0.0 else -bounded))
