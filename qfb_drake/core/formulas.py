"""The per-tick formulas of the laws, once, component-wise: floats for one run, arrays for many.

Every function here is written with ``+ − ×`` on components (a 3-vector is a tuple
``(x, y, z)``, a quaternion ``(w, x, y, z)``, a twist ``(ωx, ωy, ωz, vx, vy, vz)`` in Drake's
order [rotation; translation], a 3×3 gain the 9-tuple of its rows). Each component may be a
Python float (one run: ~30 ns an operation against ~1 µs for a numpy call on a 3-vector) or a
numpy array over runs (the batch stepper of :mod:`qfb_drake.sweep` advances many runs per tick
with these same functions). Choices that depend on a value (a sign policy, eq. 44's bound) go
through :func:`select`, which is ``a if c else b`` on floats and ``np.where`` on arrays.

The modular LeafSystems (``qfb_drake.systems.resolved_rate`` …) and the fused ones
(``qfb_drake.systems.fused_*``) call these functions and nothing else for these formulas.

Quaternion operations (eq. 13 and the rotation R_WD δq_D) come from
:mod:`qfb_drake.core.quaternion`, the one module that maps Yuan's notation to Drake's.
"""

from __future__ import annotations

import math

import numpy as np

from qfb_drake.core.quaternion import error_angle as quat_error_angle
from qfb_drake.core.quaternion import error_rate_floats, relative_floats, rotate_floats
from qfb_drake.core.quaternion import lyapunov_function as quat_lyapunov_function

#: ``rotate(q, v)``: ``R(q) v`` on components (δq_W = R_WD δq_D, eq. 27 in W).
rotate = rotate_floats

QUATERNION = "quaternion"  # eq. 28: e0 = δq
EULER_ROTATION = "euler"  # eq. 30: e0 = 2 δη δq = sin φ r
LOGARITHM = "log"  # e0 = φ r, the rotation vector (Drake's DiffIK, pink, mink)

#: Below this ‖δq‖ the log form's rate factor is its Taylor series (exact to rounding).
_SMALL_DQ = 1e-4

SHORTEST, CONTINUOUS, HYBRID = "shortest", "continuous", "hybrid"


def select(condition, a, b):
    """``a`` where ``condition`` else ``b``: a Python ``if`` on a bool, ``np.where`` on arrays."""
    if isinstance(condition, (bool, np.bool_)):
        return a if condition else b
    return np.where(condition, a, b)


def quaternion_error(q_WD, q_WE):
    """Eqs. 13 and 27: ``(δη, δq_D)`` of ``q_WD* ⊗ q_WE``, δq in D coordinates, no sign chosen."""
    deta, x, y, z = relative_floats(q_WD, q_WE)
    return deta, (x, y, z)


def applied_sign(policy: str, deta, h):
    """The sign a policy applies to the raw pair ``(δη, δq)`` now, given the stored ``h``.

    ``shortest`` (section II-C): −1 where δη < 0, so the law sees δη ≥ 0; ``hybrid``
    (Mayhew, Sanfelice & Teel 2011): the stored h; ``continuous``: +1 (no flip).
    """
    if policy == SHORTEST:
        return select(deta < 0.0, -1.0, 1.0)
    if policy == HYBRID:
        return h
    return 1.0 + 0.0 * deta


def updated_sign(policy: str, hysteresis, deta, h):
    """h after an update that saw the raw δη: for ``hybrid`` the jump set ``h δη < −δ`` flips h."""
    if policy == HYBRID:
        return select(h * deta < -hysteresis, -h, h)
    return applied_sign(policy, deta, h)


def initial_sign(policy: str, deta):
    """h(0): +1 where δη(0) ≥ 0 (always +1 for ``continuous``), else −1."""
    if policy == CONTINUOUS:
        return 1.0 + 0.0 * deta
    return select(deta >= 0.0, 1.0, -1.0)


def signed_error(policy: str, q_WD, q_WE, h):
    """``(δη, δq_D, δq_W, sign)``: eq. 13 with the policy's sign applied, δq_W = R_WD δq_D.

    The raw δη (before the sign) is ``sign · δη``."""
    deta_raw, (x, y, z) = quaternion_error(q_WD, q_WE)
    s = applied_sign(policy, deta_raw, h)
    dq_D = (s * x, s * y, s * z)
    return s * deta_raw, dq_D, rotate(q_WD, dq_D), s


def _sqrt(x):
    return math.sqrt(x) if isinstance(x, float) else np.sqrt(x)


def _atan2(y, x):
    return math.atan2(y, x) if isinstance(y, float) and isinstance(x, float) else np.arctan2(y, x)


def log_scale(deta, dq):
    """``φ/‖δq‖`` with φ = 2 atan2(‖δq‖, δη), so that the log form is ``e0 = φ r = (φ/‖δq‖) δq``.

    atan2 keeps the ratio exact to rounding for any ‖δq‖ > 0 (→ 2/δη as δq → 0). At δq = 0
    exactly it is that limit, 2/δη, for δη > 0, and 0 for δη = −1 (the other sign of the
    identity, reached only under the ``continuous`` policy): there φ = 2π has no axis, and
    e0 = 0 makes it an equilibrium, as it is for the δq form.
    """
    s = _sqrt(dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2])
    positive, ahead = s > 0.0, deta > 0.0
    limit = select(ahead, 2.0 / select(ahead, deta, 1.0), 0.0)
    return select(positive, 2.0 * _atan2(s, deta) / select(positive, s, 1.0), limit)


def _log_scale_rate(deta, dq):
    """``g = (φ − 2 δη ‖δq‖)/‖δq‖³`` of the log form's rate (:func:`feedback_rate`): with
    unit (δη, δq), d/dt (φ/‖δq‖) = −g δq·δq̇ − 2 δη̇. Below ‖δq‖ = 1e-4 with δη > 0 it is the
    series ``4/3 + 2/5 ‖δq‖²`` (φ = 2 asin ‖δq‖ there), error O(‖δq‖⁴)."""
    s2 = dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2]
    s = _sqrt(s2)
    series = (s < _SMALL_DQ) & (deta > 0.0)
    safe = select(s > 0.0, s, 1.0)
    direct = (2.0 * _atan2(s, deta) - 2.0 * deta * s) / (safe * safe * safe)
    return select(series, 4.0 / 3.0 + 0.4 * s2, direct)


def feedback(form: str, deta, dq_W):
    """``e0``: δq_W (eq. 28, ``quaternion``), ``2 δη δq_W = sin φ r`` (eq. 30, ``euler``) or
    ``φ r`` (``log``, :func:`log_scale`).

    φ r is the angle and axis of the pair the sign policy gave: φ ∈ [0, π] under ``shortest``
    (δη ≥ 0); under ``continuous`` a pair with δη < 0 has φ ∈ (π, 2π), the long way round
    about r (the same rotation as (2π − φ) about −r), so the log form unwinds as δq does.
    """
    if form == QUATERNION:
        return tuple(dq_W)
    s = 2.0 * deta if form == EULER_ROTATION else log_scale(deta, dq_W)
    return (s * dq_W[0], s * dq_W[1], s * dq_W[2])


def feedback_rate(form: str, deta, dq_W, w_WE_W, w_WD_W):
    """``d e0/dt`` along the measured motion, from the error rate of eqs. 23, 24 and 27.

    Log form, e0 = f δq with f = φ/‖δq‖: ``ė0 = f δq̇ − (g δq·δq̇ + 2 δη̇) δq``
    (:func:`_log_scale_rate`)."""
    deta_dot, (ax, ay, az) = error_rate_floats(deta, dq_W, w_WE_W, w_WD_W)
    if form == QUATERNION:
        return (ax, ay, az)
    qx, qy, qz = dq_W
    if form == EULER_ROTATION:
        return (2.0 * (deta_dot * qx + deta * ax), 2.0 * (deta_dot * qy + deta * ay),
                2.0 * (deta_dot * qz + deta * az))
    scale = log_scale(deta, dq_W)
    c = _log_scale_rate(deta, dq_W) * (qx * ax + qy * ay + qz * az) + 2.0 * deta_dot
    return (scale * ax - c * qx, scale * ay - c * qy, scale * az - c * qz)


def position_error(p_WE_W, p_WD_W):
    """Eq. 2: ``e_p = p − p_d`` in W (also ``ė_p = ṗ − ṗ_d`` given the velocities)."""
    return (p_WE_W[0] - p_WD_W[0], p_WE_W[1] - p_WD_W[1], p_WE_W[2] - p_WD_W[2])


def matvec(K, v):
    """``K v`` for a 3×3 gain given as the 9-tuple of its rows."""
    a, b, c = v
    return (K[0] * a + K[1] * b + K[2] * c, K[3] * a + K[4] * b + K[5] * c,
            K[6] * a + K[7] * b + K[8] * c)


def rate_twist(V_d, e0, e_p, K0, Kp):
    """Eq. 20's bracket, the hand twist commanded: ``[ω_d − K0 e0 ; ṗ_d − Kp e_p]``.

    Its time derivative along the motion, the computed-torque feed-forward
    ``[ω̇_d − K0 ė0 ; p̈_d − Kp ė_p]``, is the same function of ``(A_d, ė0, ė_p)``.
    """
    k = matvec(K0, e0)
    g = matvec(Kp, e_p)
    return (V_d[0] - k[0], V_d[1] - k[1], V_d[2] - k[2], V_d[3] - g[0], V_d[4] - g[1], V_d[5] - g[2])


def k0_used(form: str, k0, deta, deta_min):
    """The scalar K0 of the acceleration law: ``k0`` (eq. 40, and the log form) or
    ``k0 (2 δη)⁻¹`` (eq. 44).

    Eq. 44's gain is unbounded at δη = 0 (180°): |δη| is kept ≥ ``deta_min`` with its sign
    (δη = 0 counts as +), so closer to 180° the feedback is ``(δη/deta_min) δq``, which
    vanishes at δη = 0 instead of meeting 0·∞. The log form keeps K0 = k0: then
    ``k0 φ²/2 + ½‖ω − ω_d‖²`` (not eq. 37) has V̇ = −Δωᵀ Kω Δω (docs/error_forms.md).
    """
    if form != EULER_ROTATION:
        return k0 + 0.0 * deta
    magnitude = select(abs(deta) > deta_min, abs(deta), deta_min + 0.0 * deta)
    return k0 / (2.0 * select(deta >= 0.0, magnitude, -magnitude))


def acceleration_twist(A_d, V, V_d, e0, e_p, k0, Kw, Kv, Kp):
    """Eq. 34's bracket, the hand spatial acceleration commanded (eqs. 35–36)::

        [ω̇_d − Kw (ω − ω_d) − k0 e0 ;  p̈_d − Kv (ṗ − ṗ_d) − Kp e_p]

    ``k0`` is :func:`k0_used` (a scalar, or an array over runs).
    """
    dw = matvec(Kw, (V[0] - V_d[0], V[1] - V_d[1], V[2] - V_d[2]))
    dv = matvec(Kv, (V[3] - V_d[3], V[4] - V_d[4], V[5] - V_d[5]))
    g = matvec(Kp, e_p)
    return (A_d[0] - dw[0] - k0 * e0[0], A_d[1] - dw[1] - k0 * e0[1], A_d[2] - dw[2] - k0 * e0[2],
            A_d[3] - dv[0] - g[0], A_d[4] - dv[1] - g[1], A_d[5] - dv[2] - g[2])


def velocity_servo(v, velocity_command, acceleration_feedforward, Kv_joint):
    """The joint rate servo under computed torque: ``θ̈ = θ̈_ff + Kv_joint (θ̇_C − θ̇)``."""
    return acceleration_feedforward + Kv_joint * (velocity_command - v)


#: ``φ = 2 atan2(‖δq‖, δη)`` (eq. 5) and eq. 25's ``V = 2 (1 − δη)``, on components
#: (:mod:`qfb_drake.core.quaternion`).
error_angle = quat_error_angle
lyapunov_function = quat_lyapunov_function


def nearest_sign(q, q_previous):
    """``q`` or ``−q``, whichever is nearer ``q_previous`` (a measured quaternion kept
    continuous in time, as an integrated one would be)."""
    s = select(q[0] * q_previous[0] + q[1] * q_previous[1] + q[2] * q_previous[2]
               + q[3] * q_previous[3] < 0.0, -1.0, 1.0)
    return (s * q[0], s * q[1], s * q[2], s * q[3])


def sign_memory_update(policy: str, hysteresis, deta_raw, h, switches):
    """The sign memory after an update that saw the raw δη: ``(h⁺, switch count⁺)``."""
    new_h = updated_sign(policy, hysteresis, deta_raw, h)
    return new_h, switches + select(new_h != h, 1.0, 0.0)
