r"""Paden–Kahan subproblems: the rotation angles that take given vectors to given places.

The pieces the inverse kinematics (:mod:`qfb_drake.robot.inverse_kinematics`) is built from,
as in R. M. Murray, Z. Li and S. S. Sastry, *A Mathematical Introduction to Robotic
Manipulation* (1994), section 3.3.2. Axes are fixed unit vectors (:class:`Axis`, which keeps
its cross-product matrix so that every product with it is one matrix product); every vector is
relative to a point on the axes (the caller subtracts it); vectors are on the last axis of an
array (``(..., 3)``) and angles and signs have the leading shape, so one call serves a whole
grid of candidates.

* :meth:`Axis.angle_to` (subproblem 1): θ with ``Rot(u, θ) x = y``;
* :class:`DistanceAngles` (subproblem 3): θ with ``‖Rot(u, θ) x − y‖ = d``, two branches;
* :func:`two_axis_angles` (subproblem 2): θ1, θ2 with ``Rot(u1, θ1) Rot(u2, θ2) x = y`` for
  axes through one point, two branches.

A subproblem has no unique answer where a vector lies on its axis (returned: the length of the
perpendicular part, so the caller can say so), and no real answer where a cosine leaves
[−1, 1] or a square root's argument is negative (returned too: the branches' domain).
"""

from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a · b`` over the last axis."""
    return (a * b).sum(axis=-1)


class Axis:
    """A fixed unit axis ``u`` with ``u×`` as a matrix, for Rodrigues' formula on arrays."""

    def __init__(self, u):
        u = np.asarray(u, dtype=float)
        self.u = u
        self._cross_T = np.array(((0.0, u[2], -u[1]), (-u[2], 0.0, u[0]), (u[1], -u[0], 0.0)))

    def cross(self, v: np.ndarray) -> np.ndarray:
        """``u × v`` row-wise."""
        return v @ self._cross_T

    def along(self, v: np.ndarray) -> np.ndarray:
        """``u · v`` row-wise."""
        return v @ self.u

    def circle_terms(self, v: np.ndarray):
        """``(a0, a1, a2)`` with ``Rot(u, θ) v = a0 + a1 cos θ + a2 sin θ`` (v of shape (3,))."""
        a0 = self.u * (self.u @ v)
        return a0, v - a0, self.cross(v)

    def rotate(self, angle, v: np.ndarray) -> np.ndarray:
        """Rodrigues: ``Rot(u, angle) v``; angles of the leading shape, v broadcast to it."""
        c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
        return v * c + self.cross(v) * s + self.along(v)[..., None] * (1.0 - c) * self.u

    def angle_to(self, x: np.ndarray, y: np.ndarray):
        """Subproblem 1: ``(θ, ‖x⊥‖)`` with ``Rot(u, θ) x⊥ ∥ y⊥`` (⊥: perpendicular to u).

        θ = atan2(u · (x⊥ × y⊥), x⊥ · y⊥) ∈ (−π, π]; exact when u · x = u · y and
        ‖x⊥‖ = ‖y⊥‖, the best angle otherwise; arbitrary (‖x⊥‖ says so) when x⊥ = 0. The
        projections are formed explicitly (not as ‖x‖² − (u · x)²), so θ keeps its relative
        accuracy for vectors close to the axis.
        """
        xp = x - self.along(x)[..., None] * self.u
        yp = y - self.along(y)[..., None] * self.u
        theta = np.arctan2(dot(self.cross(xp), yp), dot(xp, yp))
        return theta, np.sqrt(dot(xp, xp))


class DistanceAngles:
    """Subproblem 3 for fixed x, y: θ with ``‖Rot(u, θ) x − y‖ = d``; θ = θ0 + sign · β.

    With x⊥, y⊥ perpendicular to u and ``d⊥² = d² − (u · (x − y))²``:
    ``cos β = (‖x⊥‖² + ‖y⊥‖² − d⊥²) / (2 ‖x⊥‖ ‖y⊥‖)``, θ0 the angle taking x⊥ along y⊥. Real
    only where |cos β| ≤ 1. Everything but d is fixed, so it is computed once here.
    """

    def __init__(self, axis: Axis, x: np.ndarray, y: np.ndarray):
        theta0, nx = axis.angle_to(x, y)
        ny = axis.angle_to(y, x)[1]
        if min(nx, ny) == 0.0:
            raise ValueError("subproblem 3 needs x and y off the axis")
        self.theta0, self._axial2 = float(theta0), float(axis.along(x - y)) ** 2
        self._sum2, self._twice = float(nx * nx + ny * ny), float(2.0 * nx * ny)

    def __call__(self, d, sign):
        """``(θ, cos β)`` for distances d and branches sign = ±1 (cos β unclipped; θ from the
        clipped value)."""
        cos_beta = (self._sum2 - (d * d - self._axial2)) / self._twice
        return self.theta0 + sign * np.arccos(np.clip(cos_beta, -1.0, 1.0)), cos_beta


def two_axis_angles(axis1: Axis, axis2: Axis, x: np.ndarray, y: np.ndarray, sign):
    """Subproblem 2: ``(θ1, θ2, γ², ‖z⊥1‖)`` with ``Rot(u1, θ1) Rot(u2, θ2) x = y``.

    Axes u1, u2 (not parallel) through one point; ``‖x‖ = ‖y‖``. The intermediate vector
    ``z = Rot(u2, θ2) x = Rot(u1, −θ1) y`` satisfies u2 · z = u2 · x and u1 · z = u1 · y, so
    ``z = α u1 + β u2 + γ w`` (w = u1 × u2) with

        α = ((u1·u2)(u2·x) − u1·y) / ((u1·u2)² − 1),  β = ((u1·u2)(u1·y) − u2·x) / ((u1·u2)² − 1),

    and, since z's part perpendicular to u1 is β (u2 − (u1·u2) u1) + γ w and has the length of
    y's (Rot(u1, θ1) keeps it), ``γ² = ‖u1 × y‖² / ‖w‖² − β²``, ``γ = sign · √γ²``. (Written so,
    γ² keeps its accuracy where z is near u1 — a wrist whose axes 4 and 6 nearly line up —
    where ‖x‖² − α² − β² − 2αβ (u1·u2) would lose it all.) Then θ2 takes x to z and θ1 takes
    z to y (subproblem 1). Real only where γ² ≥ 0 (returned; clipped at 0 for θ). θ1 is
    arbitrary where z lies on u1 (‖z⊥1‖ = 0, returned), that is where y lies on u1.
    """
    u1, u2 = axis1.u, axis2.u
    c12 = float(u1 @ u2)
    w = axis1.cross(u2)
    w2 = float(w @ w)
    x2, y1 = axis2.along(x), axis1.along(y)
    alpha = (c12 * x2 - y1) / (c12 * c12 - 1.0)
    beta = (c12 * y1 - x2) / (c12 * c12 - 1.0)
    y_cross = axis1.cross(y)
    gamma2 = dot(y_cross, y_cross) / w2 - beta ** 2
    gamma = sign * np.sqrt(np.maximum(gamma2, 0.0))
    z = alpha[..., None] * u1 + beta[..., None] * u2 + gamma[..., None] * w
    theta2 = axis2.angle_to(x, z)[0]
    theta1, z_perp = axis1.angle_to(z, y)
    return theta1, theta2, gamma2, z_perp
