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

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``v^×`` of eq. 8: ``skew(a) @ b == a × b``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` for 3-vectors (written out: np.cross costs ~40 µs a call on 3-vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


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


def exp_map(rotation_vector: np.ndarray) -> np.ndarray:
    """Unit quaternion of a rotation vector ``θ r`` (rotation θ about unit r); exact, any θ."""
    theta = np.linalg.norm(rotation_vector)
    half = 0.5 * theta
    # sin(θ/2)/θ, with its Taylor series near zero so the result is exact to rounding.
    if theta < 1e-4:
        s = 0.5 - theta * theta / 48.0
    else:
        s = np.sin(half) / theta
    return np.concatenate(([np.cos(half)], s * np.asarray(rotation_vector, dtype=float)))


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
    returned) and unit norm to rounding.
    """
    R = np.asarray(R, dtype=float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    pivots = (trace, R[0, 0], R[1, 1], R[2, 2])
    k = int(np.argmax(pivots))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)  # s = 4w
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])  # s = 4x
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])  # s = 4y
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])  # s = 4z
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    if q[0] < 0.0:
        q = -q
    return q / np.linalg.norm(q)


def relative(q_W1: np.ndarray, q_W2: np.ndarray) -> np.ndarray:
    """Eq. 13, ``{δη, δq} = q_W1* ⊗ q_W2 = q_12``: F2 relative to F1, δq in F1 (= F2) coordinates.

    Written out as in the paper: ``δη = η1 η2 + q1·q2``, ``δq = η1 q2 − η2 q1 − q1 × q2``.
    """
    eta1, v1 = q_W1[0], np.asarray(q_W1[1:])
    eta2, v2 = q_W2[0], np.asarray(q_W2[1:])
    deta = eta1 * eta2 + v1 @ v2
    dq = eta1 * v2 - eta2 * v1 - cross(v1, v2)
    return np.concatenate(([deta], dq))


def error(q_WD: np.ndarray, q_WE: np.ndarray) -> tuple[float, np.ndarray]:
    """Eqs. 27 and 31: the hand's orientation error ``(δη, δq_D)`` from desired D to hand E.

    ``δq_D`` is in D (equivalently E) coordinates; use :func:`error_in_world` for W. No sign is
    chosen here: δη may be negative when q_WD and q_WE lie in opposite hemispheres.
    """
    dQ = relative(q_WD, q_WE)
    return float(dQ[0]), dQ[1:]


def error_in_world(q_WD: np.ndarray, dq_D: np.ndarray) -> np.ndarray:
    """``δq_W = R_WD δq_D``: the quaternion error vector expressed in W (for a world-frame law)."""
    return to_rotation_matrix(q_WD) @ dq_D


def error_angle(deta: float, dq: np.ndarray) -> float:
    """Error angle ``φ = 2 atan2(‖δq‖, δη)`` of eq. 5 (in [0, π] when δη ≥ 0, up to 2π otherwise)."""
    return 2.0 * float(np.arctan2(np.linalg.norm(dq), deta))


def lyapunov_rate_law(deta: float) -> float:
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
    q = multiply(exp_map(np.asarray(w_WB_W, dtype=float) * h), q_WB)
    return q / np.sqrt(q @ q)


def error_rate(
    deta: float, dq_W: np.ndarray, w_WE_W: np.ndarray, w_WD_W: np.ndarray
) -> tuple[float, np.ndarray]:
    """Time derivative of the world-frame error ``(δη, δq_W)`` (eqs. 23, 24 and 27 combined).

    From ``ε = q_WE ⊗ q_WD*`` and eqs. 23/24 in W form:
    ``dδη/dt = −1/2 δq_W · (w − w_d)``,
    ``dδq_W/dt = 1/2 [δη (w − w_d) + (w + w_d) × δq_W]``.
    """
    dw = np.asarray(w_WE_W) - np.asarray(w_WD_W)
    deta_dot = -0.5 * float(dq_W @ dw)
    dq_W_dot = 0.5 * (deta * dw + cross(np.asarray(w_WE_W) + np.asarray(w_WD_W), dq_W))
    return deta_dot, dq_W_dot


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
