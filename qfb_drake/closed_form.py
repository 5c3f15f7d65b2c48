r"""Closed-form solutions of eq. 22 for a fixed error axis (the section V check).

Setting: constant desired orientation (ω_d = 0), K0 = k I, and eq. 22 holding exactly (ideal
rate servos, continuous time), ``ω = −k e0``.

Derivation. Write the error in W as ``δη = cos(φ/2)``, ``δq_W = sin(φ/2) r_W``. Both forms
of e0 are parallel to r_W, so ω is too: the hand turns about the fixed world axis r_W, which
therefore stays fixed, and only φ changes. From :func:`qfb_drake.quaternion.error_rate`,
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

import numpy as np

from qfb_drake.control_terms import FeedbackForm


def error_angle(t, phi0: float, k: float, form: FeedbackForm) -> np.ndarray:
    """φ(t) for the fixed-axis solution of eq. 22 (module docstring)."""
    t = np.asarray(t, dtype=float)
    if not 0.0 <= phi0 <= np.pi:
        raise ValueError(f"phi0 must be in [0, pi]; got {phi0}")
    if FeedbackForm(form) is FeedbackForm.QUATERNION:
        return 4.0 * np.arctan(np.tan(phi0 / 4.0) * np.exp(-0.5 * k * t))
    if phi0 == np.pi:
        return np.full_like(t, np.pi)
    return 2.0 * np.arctan(np.tan(phi0 / 2.0) * np.exp(-k * t))


def dq_norm(t, phi0: float, k: float, form: FeedbackForm) -> np.ndarray:
    """‖δq(t)‖ = sin(φ(t)/2) for the fixed-axis solution of eq. 22."""
    return np.sin(0.5 * error_angle(t, phi0, k, form))
