"""What the laws of eqs. 20 and 34 share besides their formulas: the feedback form, the errors a
law raises, and the checks of gains and arguments.

The formulas are in :mod:`qfb_drake.formulas` (component-wise), J⁺ in :mod:`qfb_drake.inverse`
and the laws in :mod:`qfb_drake.laws`. Spatial vectors are in Drake's order
``[rotation; translation]``, so Yuan's ``[ṗ; ω] = J θ̇`` (eq. 18) is written
``V_WE_W = [w_WE_W; v_WE_W] = Jv_V_WE_W θ̇``.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np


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
