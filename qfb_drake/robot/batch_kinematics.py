r"""The hand pose, J, V = J v and J̇v of N states of one arm from one batched evaluation.

The zero-reference-position description (:mod:`qfb_drake.robot.zero_reference`; Gupta 1986,
the seed's second paper) is a product of exponentials: with every joint's axis ``u_i`` and a
point ``r_i`` on it at q = 0, link k's pose is ``T_1(q_1) ⋯ T_k(q_k)``, T_i the rotation by
q_i about the line (u_i, r_i). That walk is the same for every state, so it is done for the
N states at once, in one loop over the runs compiled by numba (cached beside this file): every
entry of ``Rot(u, θ)`` is ``α + β cos θ + γ sin θ`` with constants α = u_i u_j,
β = δ_ij − u_i u_j, γ = −ε_ijk u_k fixed by the axis. Then, as in :func:`qfb_drake.robot.zero_reference.evaluate`:

* current axes ``u'_i = R_1⋯R_{i−1} u_i``, points ``r'_{i+1} = r'_i + R_1⋯R_i (r_{i+1} − r_i)``;
* ``R_WE = R_1⋯R_n [n, a × n, a]``, ``p_WE = r'_n + R_1⋯R_n (p − r_n)``;
* J column i ``[u'_i; u'_i × (p − r'_i)]`` (Yuan's eq. 18, Drake's [rotation; translation]);
* ``J̇ v`` (eq. 33, Drake's ``AsBias_WE_W``) by :func:`qfb_drake.robot.zero_reference.chain_bias`
  itself, on the runs axis.

:func:`from_arm` reads the description off the arm's MultibodyPlant;
tests/test_batch_kinematics.py checks every output against the plant on random states of
every shipped arm and of vendor-style arms to 1e-12.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from qfb_drake.core.quaternion import shepperd
from qfb_drake.core.stack_linalg import stack_matvec
from qfb_drake.robot.zero_reference import ZeroReferenceDescription, chain_bias, from_plant


def _rodrigues_constants(u) -> np.ndarray:
    """``(α, β, γ)`` of each entry of Rot(u, θ) = α + β cos θ + γ sin θ (row-major): (9, 3)."""
    x = [float(c) for c in u]
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    out = []
    for i in range(3):
        for j in range(3):
            alpha = x[i] * x[j]
            out.append((alpha, (1.0 if i == j else 0.0) - alpha, -float(eps[i, j] @ x)))
    return np.array(out)


@njit(cache=True, nogil=True, error_model="numpy")
def _walk(q, rodrigues, axes, first_point, steps, R_WE0, U, P, R_WE, p_WE, J):  # pragma: no cover (compiled)
    """The walk of the module docstring for every run r (q (n, N) the joint angles;
    ``rodrigues`` (n, 9, 3) each joint's :func:`_rodrigues_constants`; ``steps`` (n, 3) the
    steps r_{i+1} − r_i, the last to the hand point): fills the axes U and points P (3, n, N),
    R_WE (9, N) row-major, p_WE (3, N) and J (N, 6, n). Joint by joint with the runs innermost,
    R_1⋯R_i in R (9, N) and r'_{i+1} in p_WE as it goes."""
    n, N = q.shape
    R = np.zeros((9, N))
    for r in range(N):
        R[0, r] = R[4, r] = R[8, r] = 1.0
        for a in range(3):
            p_WE[a, r] = first_point[a]
    for i in range(n):
        ux, uy, uz = axes[i, 0], axes[i, 1], axes[i, 2]
        sx, sy, sz = steps[i, 0], steps[i, 1], steps[i, 2]
        k = rodrigues[i]
        for r in range(N):
            for a in range(3):
                U[a, i, r] = R[3 * a, r] * ux + R[3 * a + 1, r] * uy + R[3 * a + 2, r] * uz
                P[a, i, r] = p_WE[a, r]
            ci, si = math.cos(q[i, r]), math.sin(q[i, r])  # one sincos call
            # Rot(u_i, q_i), row-major, in scalars
            m0 = k[0, 0] + k[0, 1] * ci + k[0, 2] * si
            m1 = k[1, 0] + k[1, 1] * ci + k[1, 2] * si
            m2 = k[2, 0] + k[2, 1] * ci + k[2, 2] * si
            m3 = k[3, 0] + k[3, 1] * ci + k[3, 2] * si
            m4 = k[4, 0] + k[4, 1] * ci + k[4, 2] * si
            m5 = k[5, 0] + k[5, 1] * ci + k[5, 2] * si
            m6 = k[6, 0] + k[6, 1] * ci + k[6, 2] * si
            m7 = k[7, 0] + k[7, 1] * ci + k[7, 2] * si
            m8 = k[8, 0] + k[8, 1] * ci + k[8, 2] * si
            for a in range(3):
                x, y, z = R[3 * a, r], R[3 * a + 1, r], R[3 * a + 2, r]
                R[3 * a, r] = x * m0 + y * m3 + z * m6
                R[3 * a + 1, r] = x * m1 + y * m4 + z * m7
                R[3 * a + 2, r] = x * m2 + y * m5 + z * m8
                p_WE[a, r] += R[3 * a, r] * sx + R[3 * a + 1, r] * sy + R[3 * a + 2, r] * sz
    for r in range(N):
        for a in range(3):
            for b in range(3):
                R_WE[3 * a + b, r] = R[3 * a, r] * R_WE0[0, b] + R[3 * a + 1, r] * R_WE0[1, b] + R[3 * a + 2, r] * R_WE0[2, b]
    for i in range(n):  # J column i: [u'_i; u'_i × (p − r'_i)]
        for r in range(N):
            ux, uy, uz = U[0, i, r], U[1, i, r], U[2, i, r]
            dx, dy, dz = p_WE[0, r] - P[0, i, r], p_WE[1, r] - P[1, i, r], p_WE[2, r] - P[2, i, r]
            J[r, 0, i], J[r, 1, i], J[r, 2, i] = ux, uy, uz
            J[r, 3, i] = uy * dz - uz * dy
            J[r, 4, i] = uz * dx - ux * dz
            J[r, 5, i] = ux * dy - uy * dx


_shepperd = njit(cache=True, nogil=True, error_model="numpy")(shepperd)  # the float function, compiled


@njit(cache=True, nogil=True, error_model="numpy")
def quaternions_of(R):  # pragma: no cover (compiled)
    """q_WE (4, N) of the rotations R (9, N) row-major: :func:`qfb_drake.core.quaternion.shepperd`
    itself on each run (w ≥ 0), so each is one run's quaternion bit for bit."""
    N = R.shape[1]
    q = np.empty((4, N))
    for r in range(N):
        q[0, r], q[1, r], q[2, r], q[3, r] = _shepperd(R[0, r], R[1, r], R[2, r], R[3, r], R[4, r], R[5, r],
                                                       R[6, r], R[7, r], R[8, r])
    return q


@dataclass
class BatchSample:
    """N kinematics samples: ``R_WE`` (9 components), its quaternion ``q_WE`` (4, Shepperd's,
    w ≥ 0), ``p_WE_W`` (3), ``J`` (N, 6, n), ``V_WE_W`` and ``AsBias_WE_W`` ((6, N), with
    velocities); each component an (N,) array."""

    R_WE: tuple
    q_WE: tuple
    p_WE_W: tuple
    J: np.ndarray
    V_WE_W: np.ndarray | None = None
    AsBias_WE_W: np.ndarray | None = None


class BatchKinematics:
    """Vectorised kinematics of a :class:`ZeroReferenceDescription` (module docstring)."""

    def __init__(self, description: ZeroReferenceDescription):
        self.description = description
        self.num_joints = description.num_joints
        # the walk's constants, as writable C arrays (one compiled signature for every arm)
        self._rodrigues = np.array([_rodrigues_constants(u) for u in description.axes])
        self._axes = np.array(description.axes, dtype=float)
        self._first_point = np.array(description.points[0], dtype=float)
        self._steps = np.diff(np.vstack((description.points, description.hand_point)), axis=0)
        self._R_WE0 = np.array(description.R_WE0, dtype=float)

    def evaluate(self, q: np.ndarray, v: np.ndarray | None = None) -> BatchSample:
        """The samples at joint positions ``q`` (N, n) (and velocities ``v`` (N, n))."""
        N, n = q.shape
        q = np.ascontiguousarray(np.asarray(q, dtype=float).T)  # (n, N)
        U, P, R, p, J = np.empty((3, n, N)), np.empty((3, n, N)), np.empty((9, N)), np.empty((3, N)), np.empty((N, 6, n))
        _walk(q, self._rodrigues, self._axes, self._first_point, self._steps, self._R_WE0, U, P, R, p, J)
        sample = BatchSample(tuple(R), tuple(quaternions_of(R)), tuple(p), J)
        if v is not None:
            vt = np.ascontiguousarray(v.T)  # (n, N)
            sample.V_WE_W = stack_matvec(J, v).T
            sample.AsBias_WE_W = chain_bias(U, P, p, vt)
        return sample


def from_arm(plant, frame_E, name: str = "") -> BatchKinematics:
    """The batch kinematics of ``frame_E`` of a finalized plant (a serial revolute chain;
    :func:`qfb_drake.robot.zero_reference.from_plant`, whose ValueError names what is not)."""
    return BatchKinematics(from_plant(plant, frame_E, name))


__all__ = ["BatchKinematics", "BatchSample", "from_arm"]
