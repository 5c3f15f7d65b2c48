r"""Euler parameters (unit quaternions) in Drake's conventions, and Yuan's formulas in them.

This is the one place where Yuan's notation is mapped to Drake's. Every other module uses the
functions below and Drake's conventions only.

Conventions (Drake)
-------------------
* A quaternion is a numpy array ``(w, x, y, z)``, Hamilton product, unit norm.
* ``q_AB`` is the orientation of frame B in frame A; its rotation matrix ``R_AB`` is *active*:
  it maps B coordinates to A coordinates, ``v_A = R_AB v_B``.
* Angular velocity ``w_AB_A`` is B's angular velocity in A, expressed in A.

Yuan's notation, and how it maps
--------------------------------
* Eq. 5, ``eta = cos(phi/2), q = sin(phi/2) r``: for frame F1 rotated by phi about r from F0 this
  is exactly Drake's ``q_01 = (w, x, y, z) = (eta, q)``. The numbers are the same.
* Eqs. 7 and 9 write the *passive* direction-cosine matrix ``R_10`` (it maps F0 coordinates to F1
  coordinates), so ``R_10(Yuan) = R_01(Drake).T``  (:func:`yuan_direction_cosine_matrix`).
* Eq. 11 propagates with omega in F1 (body) coordinates:
  ``d/dt (eta, q) = 1/2 (eta, q) ⊗ (0, w_B)``. With ``w_W = R_WB w_B`` this is the same as
  ``1/2 (0, w_W) ⊗ (eta, q)`` (:func:`derivative`), the form used here since Drake expresses the
  hand's angular velocity in W.
* Eq. 12/13: ``R_21 = R_20 R_10^T`` and ``{δη, δq}`` with
  ``δη = η1 η2 + q1·q2,  δq = η1 q2 − η2 q1 − q1 × q2``.
  This is exactly the Hamilton product ``q_W1* ⊗ q_W2 = q_12``. With F1 = D (desired) and
  F2 = E (hand) (eq. 27): ``δQ = q_WD* ⊗ q_WE = q_DE``, so **δq is expressed in D** (and in E:
  it is the rotation axis, eq. 10, so its D and E coordinates coincide) but *not* in W.
* A world-frame law needs ``δq_W = R_WD δq_D`` (= ``R_WE δq_D``). It equals the vector part of
  ``q_WE ⊗ q_WD*`` (the error rotation expressed in W), see :func:`error_in_world`.
* With everything in W, eq. 26 reads ``dV/dt = δq_W · (w_WE_W − w_WD_W)`` for
  ``V = 2 (1 − δη)`` (eq. 25 for unit quaternions), and
  ``d/dt δq_W = 1/2 [δη (w − w_d) + (w + w_d) × δq_W]`` (:func:`error_rate`).

The error angle is ``φ = 2 atan2(‖δq‖, δη)`` in [0, 2π]; with ``δη ≥ 0`` it lies in [0, π].
"""

from __future__ import annotations

import math

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``v^×`` of eq. 8: ``skew(a) @ b == a × b``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b``; ``q_AC = multiply(q_AB, q_BC)``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """``q*``; for a unit quaternion ``q_AB* = q_BA``."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Eq. 5: ``(cos(φ/2), sin(φ/2) r)`` for a rotation of ``angle`` about ``axis``.

    ``axis`` need not be unit length but must not be zero; returns ``q_AB`` when B is A rotated
    by ``angle`` about ``axis`` (expressed in A).
    """
    axis = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(axis)
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"rotation axis must be a finite non-zero vector, got {axis.tolist()}")
    half = 0.5 * angle
    return np.concatenate(([np.cos(half)], np.sin(half) * axis / norm))


#: Below this rotation angle (rad), sin(θ/2)/θ is its Taylor series (exact to rounding).
_SMALL_ANGLE = 1e-4


def _half_angle_terms(theta):
    """``(cos(θ/2), sin(θ/2)/θ)`` for θ ≥ 0, a float or an array (elementwise), with the Taylor
    series ``1/2 − θ²/48`` below :data:`_SMALL_ANGLE` so the result is exact to rounding."""
    if np.ndim(theta) == 0:
        s = 0.5 - theta * theta / 48.0 if theta < _SMALL_ANGLE else math.sin(0.5 * theta) / theta
        return math.cos(0.5 * theta), s
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    return np.cos(0.5 * theta), np.where(small, 0.5 - theta * theta / 48.0, np.sin(0.5 * safe) / safe)


def exp_components(r):
    """``exp(r/2)`` on components: the unit quaternion of the rotation vector ``r = θ u``
    (rotation θ about unit u), ``(cos(θ/2), sin(θ/2) u)``; floats or arrays over runs."""
    rx, ry, rz = r
    c, s = _half_angle_terms(np.sqrt(rx * rx + ry * ry + rz * rz))
    return (c, s * rx, s * ry, s * rz)


def rotate_by(q_WB, r_W):
    """``exp(r/2) ⊗ q_WB`` renormalised, on components (floats or arrays over runs): q_WB
    turned by the rotation vector ``r_W`` expressed in W (world-frame ω multiplies on the left).
    The step is a rotation, so the renormalisation removes only rounding."""
    w, x, y, z = multiply(exp_components(r_W), q_WB)
    n = np.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def exp_map(rotation_vector: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation vector ``θ r`` (rotation θ about unit r); exact, any θ
    (:func:`exp_components`)."""
    return np.array(exp_components(tuple(np.asarray(rotation_vector, dtype=float).tolist())))


def to_rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Active ``R_AB`` of ``q_AB`` (Drake's ``RotationMatrix(Quaternion(q))``); ``q`` unit."""
    w, v = q[0], np.asarray(q[1:])
    return (w * w - v @ v) * np.eye(3) + 2.0 * np.outer(v, v) + 2.0 * w * skew(v)


def yuan_direction_cosine_matrix(q: np.ndarray) -> np.ndarray:
    """Eq. 9, Yuan's passive ``R_10 = (η² − qᵀq) I + 2 q qᵀ − 2 η q^×`` (= Drake's ``R_01ᵀ``)."""
    eta, v = q[0], np.asarray(q[1:])
    return (eta * eta - v @ v) * np.eye(3) + 2.0 * np.outer(v, v) - 2.0 * eta * skew(v)


def from_rotation_matrix(R: np.ndarray) -> np.ndarray:
    """``q_AB`` from active ``R_AB``, singularity free (Shepperd's method, Yuan's ref. [17]).

    Picks the largest of 4w², 4x², 4y², 4z² as the pivot, so no division by a small number at any
    angle, 180° included. The result has ``w ≥ 0`` (unique but at w = 0, where either sign is
    returned) and unit norm to rounding. (Computed by :func:`from_rotation_matrix_floats`.)
    """
    return np.array(from_rotation_matrix_floats(np.asarray(R, dtype=float).tolist()))


def relative(q_W1: np.ndarray, q_W2: np.ndarray) -> np.ndarray:
    """Eq. 13, ``{δη, δq} = q_W1* ⊗ q_W2 = q_12``: F2 relative to F1, δq in F1 (= F2) coordinates.

    Written out as in the paper: ``δη = η1 η2 + q1·q2``, ``δq = η1 q2 − η2 q1 − q1 × q2``
    (computed by :func:`relative_floats`).
    """
    return np.array(relative_floats(np.asarray(q_W1, dtype=float).tolist(),
                                    np.asarray(q_W2, dtype=float).tolist()))


def error(q_WD: np.ndarray, q_WE: np.ndarray) -> tuple[float, np.ndarray]:
    """Eqs. 27 and 31: the hand's orientation error ``(δη, δq_D)`` from desired D to hand E.

    ``δq_D`` is in D (equivalently E) coordinates; use :func:`error_in_world` for W. No sign is
    chosen here: δη may be negative when q_WD and q_WE lie in opposite hemispheres.
    """
    dQ = relative(q_WD, q_WE)
    return float(dQ[0]), dQ[1:]


def error_in_world(q_WD: np.ndarray, dq_D: np.ndarray) -> np.ndarray:
    """``δq_W = R_WD δq_D``: the quaternion error vector expressed in W (for a world-frame law)."""
    return np.array(rotate_floats(np.asarray(q_WD, dtype=float).tolist(),
                                  np.asarray(dq_D, dtype=float).tolist()))


def error_angle(deta, dq):
    """Error angle ``φ = 2 atan2(‖δq‖, δη)`` of eq. 5 (in [0, π] when δη ≥ 0, up to 2π
    otherwise); on components (``dq`` a 3-sequence of floats or arrays over runs)."""
    return 2.0 * np.arctan2(np.sqrt(dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2]), deta)


def physical_angle(phi):
    """min(φ, 2π − φ): the rotation angle, whatever the sign of the quaternion pair (float or
    array)."""
    phi = np.abs(phi) % (2.0 * math.pi)
    return np.minimum(phi, 2.0 * math.pi - phi)[()]


def lyapunov_function(deta: float) -> float:
    """Eq. 25, ``V = (η − η_d)² + (q − q_d)ᵀ(q − q_d) = 2 (1 − δη)`` for unit quaternions."""
    return 2.0 * (1.0 - deta)


def derivative(q_WB: np.ndarray, w_WB_W: np.ndarray) -> np.ndarray:
    """Eqs. 11/23/24 with ω in W: ``d/dt q_WB = 1/2 (0, w_WB_W) ⊗ q_WB``.

    (Yuan's body-frame form ``1/2 q ⊗ (0, w_B)`` gives the same numbers since w_W = R_WB w_B.)
    """
    return 0.5 * multiply(np.concatenate(([0.0], w_WB_W)), q_WB)


def propagate(q_WB: np.ndarray, w_WB_W: np.ndarray, h: float) -> np.ndarray:
    """One step of eq. 23, exact for ω constant over the step: ``exp(w h) ⊗ q``.

    The step is a rotation, so in exact arithmetic ‖q‖ = 1 is kept. In floating point the stored
    step quaternion's norm is off by up to eps/2, a bias that adds up linearly (4e-11 after 10⁶
    steps of 1 ms at 1 rad/s), so the result is renormalised; that removes only rounding.
    """
    r = tuple((np.asarray(w_WB_W, dtype=float) * h).tolist())
    return np.array(rotate_by(tuple(np.asarray(q_WB, dtype=float).tolist()), r))


def error_rate(
    deta: float, dq_W: np.ndarray, w_WE_W: np.ndarray, w_WD_W: np.ndarray
) -> tuple[float, np.ndarray]:
    """Time derivative of the world-frame error ``(δη, δq_W)`` (eqs. 23, 24 and 27 combined).

    From ``ε = q_WE ⊗ q_WD*`` and eqs. 23/24 in W form:
    ``dδη/dt = −1/2 δq_W · (w − w_d)``,
    ``dδq_W/dt = 1/2 [δη (w − w_d) + (w + w_d) × δq_W]`` (computed by :func:`error_rate_floats`).
    """
    deta_dot, dq_W_dot = error_rate_floats(
        float(deta), *(np.asarray(x, dtype=float).tolist() for x in (dq_W, w_WE_W, w_WD_W)))
    return deta_dot, np.array(dq_W_dot)


def roll_pitch_yaw(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``, as Drake's RollPitchYaw.

    For plots only (eq. 3's "conventional Euler angles"); singular at pitch = ±90°.
    """
    R = np.asarray(R)
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def is_unit(q: np.ndarray, tolerance: float = 1e-9) -> bool:
    """True when ``q`` is a finite 4-vector with ``|‖q‖ − 1| ≤ tolerance``."""
    q = np.asarray(q, dtype=float)
    return q.shape == (4,) and bool(np.all(np.isfinite(q))) and abs(np.linalg.norm(q) - 1.0) <= tolerance


def require_unit(q: np.ndarray, name: str, tolerance: float = 1e-9) -> np.ndarray:
    """Return ``q`` as a float array, or raise ValueError naming ``name`` if it is not unit."""
    q = np.asarray(q, dtype=float)
    if not is_unit(q, tolerance):
        norm = np.linalg.norm(q) if q.size == 4 and np.all(np.isfinite(q)) else float("nan")
        raise ValueError(
            f"{name} must be a unit quaternion (w, x, y, z); got {q.tolist()} with norm {norm}"
        )
    return q


# --------------------------------------------------------------------------------------------
# The same formulas on plain Python floats: the numpy functions above call these, and the fused
# laws (qfb_drake.systems.fused_resolved_motion) call them directly on their per-tick path. A
# numpy call on a 3- or 4-vector costs ~1 µs of overhead, a float operation ~30 ns.
# --------------------------------------------------------------------------------------------


def relative_floats(q_W1, q_W2) -> tuple[float, float, float, float]:
    """Eq. 13 (:func:`relative`) on sequences of 4 floats: ``(δη, δq_x, δq_y, δq_z)``."""
    w1, x1, y1, z1 = q_W1
    w2, x2, y2, z2 = q_W2
    return (
        w1 * w2 + (x1 * x2 + y1 * y2 + z1 * z2),
        w1 * x2 - w2 * x1 - (y1 * z2 - z1 * y2),
        w1 * y2 - w2 * y1 - (z1 * x2 - x1 * z2),
        w1 * z2 - w2 * z1 - (x1 * y2 - y1 * x2),
    )


def rotate_floats(q, v) -> tuple[float, float, float]:
    """``to_rotation_matrix(q) @ v`` on floats: ``(w² − u·u) v + 2 u (u·v) + 2 w (u × v)``."""
    w, x, y, z = q
    a, b, c = v
    scale = w * w - (x * x + y * y + z * z)
    dot2 = 2.0 * (x * a + y * b + z * c)
    w2 = 2.0 * w
    return (
        scale * a + dot2 * x + w2 * (y * c - z * b),
        scale * b + dot2 * y + w2 * (z * a - x * c),
        scale * c + dot2 * z + w2 * (x * b - y * a),
    )


def error_rate_floats(deta: float, dq_W, w_WE_W, w_WD_W) -> tuple[float, tuple[float, float, float]]:
    """:func:`error_rate` on floats: ``(dδη/dt, dδq_W/dt)``."""
    qx, qy, qz = dq_W
    wx, wy, wz = w_WE_W
    dx, dy, dz = w_WD_W
    ex, ey, ez = wx - dx, wy - dy, wz - dz
    sx, sy, sz = wx + dx, wy + dy, wz + dz
    deta_dot = -0.5 * (qx * ex + qy * ey + qz * ez)
    return deta_dot, (
        0.5 * (deta * ex + (sy * qz - sz * qy)),
        0.5 * (deta * ey + (sz * qx - sx * qz)),
        0.5 * (deta * ez + (sx * qy - sy * qx)),
    )


def from_rotation_matrix_floats(rows) -> tuple[float, float, float, float]:
    """:func:`from_rotation_matrix` on floats: ``rows`` are R's three rows (extra columns, such
    as the translation of ``RigidTransform.GetAsMatrix34().tolist()``, are ignored)."""
    (r00, r01, r02, *_), (r10, r11, r12, *_), (r20, r21, r22, *_) = rows
    return shepperd(r00, r01, r02, r10, r11, r12, r20, r21, r22)


def shepperd(r00, r01, r02, r10, r11, r12, r20, r21, r22) -> tuple[float, float, float, float]:
    """Shepperd's method on the nine entries of R (row-major): the first largest pivot of
    (trace, r00, r11, r22), as ``np.argmax``, then its case; w ≥ 0, unit norm. The same pivots
    and operations at every call, so exact values (w = 0 at an exact half-turn) stay exact. Plain
    float arithmetic: the batch stepper runs this function itself compiled over its runs
    (:func:`qfb_drake.robot.batch_kinematics.quaternions_of`), so each run's quaternion is the
    one a single run computes, bit for bit."""
    trace = r00 + r11 + r22
    k, best = 0, trace
    if r00 > best:
        k, best = 1, r00
    if r11 > best:
        k, best = 2, r11
    if r22 > best:
        k = 3
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 - r00 + r11 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 - r00 - r11 + r22)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n
