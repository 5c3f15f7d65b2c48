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
* LOGARITHM, ``e0 = φ r``: ``φ̇ = −k φ``, so ``φ = φ0 e^(−k t)``: the angle decays at the rate
  k at every angle (the δq form's rate near 0 is k/2, the Euler form's k), and
  ``‖δq‖ = sin(φ0 e^(−k t)/2)``.

For φ0 = 90°, k = 0.2 (section V): ‖δq‖(10 s) = 0.2978, 0.1341 and 0.1061, respectively. The
δq and log forms hold for 0 ≤ φ0 < 2π (φ0 > π: the continuous policy's long way); the Euler
form for 0 ≤ φ0 ≤ π, where φ0 = π stays at 180° (δη = 0 is an equilibrium, section III).

Resolved acceleration (eq. 36) about a fixed axis from rest, ``φ̈ = −kω φ̇ − K0 |e0|``: with the
log form and K0 = k0 the error is exactly linear, ``φ̈ + kω φ̇ + k0 φ = 0``, the same equation
as the position error's (eq. 35), solved by :func:`acceleration_log_angle`. (The δq and Euler
forms give ``k0 sin(φ/2)`` there: no elementary solution; qfb_drake.output.analysis integrates
them.)
"""

from __future__ import annotations

import math

import numpy as np

from qfb_drake.core.choices import FeedbackForm


def rate_function(phi, form: FeedbackForm, sin=np.sin):
    """g of ``φ̇ = −k g(φ)``: sin(φ/2) (δq), sin φ (Euler) or φ (log); floats or arrays
    (``sin``: ``math.sin`` for a float)."""
    form = FeedbackForm(form)
    if form == FeedbackForm.QUATERNION:
        return sin(0.5 * phi)
    return sin(phi) if form == FeedbackForm.EULER_ROTATION else phi


def error_angle(t, phi0, k, form: FeedbackForm) -> np.ndarray:
    """φ(t) for the fixed-axis solution of eq. 22 (module docstring).

    The δq and log forms hold for 0 ≤ φ0 < 2π (φ0 > π is a start with δη < 0 under the
    continuous sign policy: the unwinding run); the Euler form for 0 ≤ φ0 ≤ π, φ0 = π
    staying at π. ``phi0`` and ``k`` may be arrays over runs: they broadcast against ``t``.
    """
    t, phi0, form = np.asarray(t, dtype=float), np.asarray(phi0, dtype=float), FeedbackForm(form)
    if form != FeedbackForm.EULER_ROTATION:
        if not np.all((0.0 <= phi0) & (phi0 < 2.0 * np.pi)):
            raise ValueError(f"phi0 must be in [0, 2 pi) for the {form.value} form; got {phi0}")
        if form == FeedbackForm.LOGARITHM:
            return phi0 * np.exp(-k * t)
        return 4.0 * np.arctan(np.tan(phi0 / 4.0) * np.exp(-0.5 * k * t))
    if not np.all((0.0 <= phi0) & (phi0 <= np.pi)):
        raise ValueError(f"phi0 must be in [0, pi] for the Euler form; got {phi0}")
    return np.where(phi0 == np.pi, np.pi, 2.0 * np.arctan(np.tan(phi0 / 2.0) * np.exp(-k * t)))


def travel_time(phi1: float, phi2: float, k: float, form: FeedbackForm) -> float:
    """Time for the fixed-axis solution to take the error from φ1 down to φ2.

    δq form, from ``φ̇ = −k sin(φ/2)``: ``t = (2/k) ln(tan(φ1/4) / tan(φ2/4))``. Euler form, from
    ``φ̇ = −k sin φ``: ``t = (1/k) ln(tan(φ1/2) / tan(φ2/2))`` (infinite from φ1 = π). Log form,
    from ``φ̇ = −k φ``: ``t = (1/k) ln(φ1/φ2)``.
    """
    form = FeedbackForm(form)
    if form == FeedbackForm.QUATERNION:
        return float(2.0 / k * np.log(np.tan(phi1 / 4.0) / np.tan(phi2 / 4.0)))
    if form == FeedbackForm.LOGARITHM:
        return float(1.0 / k * np.log(phi1 / phi2))
    if phi1 >= np.pi:
        return float("inf")
    return float(1.0 / k * np.log(np.tan(phi1 / 2.0) / np.tan(phi2 / 2.0)))


def acceleration_log_angle(t, phi0: float, k0: float, kw: float) -> np.ndarray:
    """φ(t) of eq. 36 with the log form about a fixed axis from rest (φ̇(0) = 0, ω_d = 0):
    ``φ̈ + kω φ̇ + k0 φ = 0``, i.e. ``φ = φ0 e^(−a t) (C(t) + a S(t))`` with a = kω/2, β² = a² − k0
    and C, S = cosh βt, sinh(βt)/β (β² > 0), 1, t (β = 0) or cos, sin (β² < 0). The signed
    angle: below 0 the hand has overshot, turned past the desired orientation."""
    t = np.asarray(t, dtype=float)
    a = 0.5 * kw
    b2 = a * a - k0
    if b2 > 0.0:  # e^(−at) cosh βt, e^(−at) sinh(βt)/β from decaying exponentials (0 < β < a): no
        b = math.sqrt(b2)  # overflow of cosh at large βt; sinh itself where βt < 1 (no cancellation)
        slow, fast = np.exp((b - a) * t), np.exp(-(a + b) * t)
        with np.errstate(over="ignore", invalid="ignore"):
            sinh_part = np.where(b * t < 1.0, np.exp(-a * t) * np.sinh(np.minimum(b * t, 1.0)) / b,
                                 (slow - fast) / (2.0 * b))
        return phi0 * (0.5 * (slow + fast) + a * sinh_part)
    if b2 < 0.0:
        b = math.sqrt(-b2)
        C, S = np.cos(b * t), np.sin(b * t) / b
    else:
        C, S = np.ones_like(t), t
    return phi0 * np.exp(-a * t) * (C + a * S)


def dq_norm(t, phi0: float, k: float, form: FeedbackForm) -> np.ndarray:
    """‖δq(t)‖ = sin(φ(t)/2) for the fixed-axis solution of eq. 22."""
    return np.sin(0.5 * error_angle(t, phi0, k, form))


def sampled_steps(phi0, k, form: FeedbackForm, period: float, steps: int) -> np.ndarray:
    """φ_0 … φ_steps of eq. 22 about the fixed axis under a zero-order hold (rows): the command
    ω = −k e0(φ_j) of the tick t_j is held over [t_j, t_j + h), so
    ``φ_(j+1) = φ_j − h k g(φ_j)`` with g of :func:`rate_function`. ``phi0`` and ``k`` floats,
    or arrays over runs (one column each); floats step with ``math`` (the health record reads
    this every tick of a run)."""
    if np.ndim(phi0) == 0 and np.ndim(k) == 0:
        phi, hk, sin, rows = float(phi0), period * float(k), math.sin, [float(phi0)]
    else:
        phi, hk, sin = np.asarray(phi0, dtype=float), period * np.asarray(k, dtype=float), np.sin
        rows = [phi]
    form = FeedbackForm(form)
    for _ in range(steps):
        phi = phi - hk * rate_function(phi, form, sin)
        rows.append(phi)
    return np.array(rows)


def sampled_error_angle(t, phi0: float, k: float, form: FeedbackForm, period: float) -> np.ndarray:
    """φ(t) of eq. 22 under a zero-order hold of ``period`` (:func:`sampled_steps`,
    linear in between). Exact for a hand whose twist is the held command (J = I, the free hand);
    on an arm J changes within the period, an O(h²) difference per tick."""
    t = np.asarray(t, dtype=float)
    steps = int(np.ceil(np.max(t, initial=0.0) / period)) + 1
    return np.interp(t, np.arange(steps + 1) * period, sampled_steps(phi0, k, form, period, steps))
