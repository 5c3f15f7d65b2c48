r"""Closed-form solutions of eq. 22 for a fixed error axis (the section V check).

Setting: constant desired orientation (ω_d = 0), K0 = k I, and eq. 22 holding exactly (ideal
rate servos, continuous time), ``ω = −k e0``.

Derivation. Write the error in W as ``δη = cos(φ/2)``, ``δq_W = sin(φ/2) r_W``. Both forms
of e0 are parallel to r_W, so ω is too: the hand turns about the fixed world axis r_W, which
therefore stays fixed, and only φ changes. From :func:`qfb_drake.core.quaternion.error_rate`,
``dδη/dt = −½ δq_W·ω``, i.e. ``−½ sin(φ/2) φ̇ = −½ sin(φ/2) (r_W·ω)``, so ``φ̇ = r_W·ω``.

* QUATERNION (eq. 28), ``e0 = sin(φ/2) r``: ``φ̇ = −k sin(φ/2)``. Separating,
  ``∫ dφ / sin(φ/2) = 2 ln tan(φ/4)``, so ``tan(φ/4) = tan(φ0/4) e^(−k t/2)`` and
  ``‖δq‖ = sin(φ/2) = 2u/(1 + u²)`` with ``u = tan(φ/4)`` (a sech in time:
  ``‖δq‖ = sech(k t/2 − ln tan(φ0/4))``).
* EULER_ROTATION (eq. 30), ``e0 = sin φ r``: ``φ̇ = −k sin φ``, ``∫ dφ / sin φ = ln tan(φ/2)``,
  so ``tan(φ/2) = tan(φ0/2) e^(−k t)`` and ``‖δq‖ = sin(φ/2) = u / sqrt(1 + u²)`` with
  ``u = tan(φ/2)``.

For φ0 = 90°, k = 0.2 (section V): ‖δq‖(10 s) = 0.2978 and 0.1341, respectively. Both need
0 ≤ φ0 < π; at φ0 = π the Euler form stays at 180° (δη = 0 is an equilibrium, section III).
"""

from __future__ import annotations

import math

import numpy as np

from qfb_drake.core.choices import FeedbackForm


def error_angle(t, phi0, k, form: FeedbackForm) -> np.ndarray:
    """φ(t) for the fixed-axis solution of eq. 22 (module docstring).

    The δq form holds for 0 ≤ φ0 < 2π (φ0 > π is a start with δη < 0 under the continuous
    sign policy: the unwinding run); the Euler form for 0 ≤ φ0 ≤ π, φ0 = π staying at π.
    ``phi0`` and ``k`` may be arrays over runs: they broadcast against ``t``.
    """
    t, phi0 = np.asarray(t, dtype=float), np.asarray(phi0, dtype=float)
    if FeedbackForm(form) == FeedbackForm.QUATERNION:
        if not np.all((0.0 <= phi0) & (phi0 < 2.0 * np.pi)):
            raise ValueError(f"phi0 must be in [0, 2 pi) for the quaternion form; got {phi0}")
        return 4.0 * np.arctan(np.tan(phi0 / 4.0) * np.exp(-0.5 * k * t))
    if not np.all((0.0 <= phi0) & (phi0 <= np.pi)):
        raise ValueError(f"phi0 must be in [0, pi] for the Euler form; got {phi0}")
    return np.where(phi0 == np.pi, np.pi, 2.0 * np.arctan(np.tan(phi0 / 2.0) * np.exp(-k * t)))


def travel_time(phi1: float, phi2: float, k: float, form: FeedbackForm) -> float:
    """Time for the fixed-axis solution to take the error from φ1 down to φ2.

    δq form, from ``φ̇ = −k sin(φ/2)``: ``t = (2/k) ln(tan(φ1/4) / tan(φ2/4))``. Euler form, from
    ``φ̇ = −k sin φ``: ``t = (1/k) ln(tan(φ1/2) / tan(φ2/2))`` (infinite from φ1 = π).
    """
    if FeedbackForm(form) is FeedbackForm.QUATERNION:
        return float(2.0 / k * np.log(np.tan(phi1 / 4.0) / np.tan(phi2 / 4.0)))
    if phi1 >= np.pi:
        return float("inf")
    return float(1.0 / k * np.log(np.tan(phi1 / 2.0) / np.tan(phi2 / 2.0)))


def dq_norm(t, phi0: float, k: float, form: FeedbackForm) -> np.ndarray:
    """‖δq(t)‖ = sin(φ(t)/2) for the fixed-axis solution of eq. 22."""
    return np.sin(0.5 * error_angle(t, phi0, k, form))


def sampled_steps(phi0, k, form: FeedbackForm, period: float, steps: int) -> np.ndarray:
    """φ_0 … φ_steps of eq. 22 about the fixed axis under a zero-order hold (rows): the command
    ω = −k e0(φ_j) of the tick t_j is held over [t_j, t_j + h), so
    ``φ_(j+1) = φ_j − h k sin(φ_j/2)`` (δq) or ``φ_j − h k sin φ_j`` (Euler). ``phi0`` and ``k``
    floats, or arrays over runs (one column each); floats step with ``math`` (the health
    record reads this every tick of a run)."""
    half = FeedbackForm(form) == FeedbackForm.QUATERNION
    if np.ndim(phi0) == 0 and np.ndim(k) == 0:
        phi, hk, sin, rows = float(phi0), period * float(k), math.sin, [float(phi0)]
    else:
        phi, hk, sin = np.asarray(phi0, dtype=float), period * np.asarray(k, dtype=float), np.sin
        rows = [phi]
    for _ in range(steps):
        phi = phi - hk * sin(0.5 * phi if half else phi)
        rows.append(phi)
    return np.array(rows)


def sampled_error_angle(t, phi0: float, k: float, form: FeedbackForm, period: float) -> np.ndarray:
    """φ(t) of eq. 22 under a zero-order hold of ``period`` (:func:`sampled_steps`,
    linear in between). Exact for a hand whose twist is the held command (J = I, the free hand);
    on an arm J changes within the period, an O(h²) difference per tick."""
    t = np.asarray(t, dtype=float)
    steps = int(np.ceil(np.max(t, initial=0.0) / period)) + 1
    return np.interp(t, np.arange(steps + 1) * period, sampled_steps(phi0, k, form, period, steps))
