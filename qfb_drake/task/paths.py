"""Desired hand position paths ``p_d(t)`` with their first two derivatives, in W.

A path is any callable ``path(t) -> (p_d, ṗ_d, p̈_d)`` (three 3-vectors). :class:`Circle` is the
path of the paper's section V; :func:`from_trajectory` adapts a Drake ``Trajectory`` (for
instance a ``PiecewisePolynomial``) and :class:`Stationary` holds a point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

PositionPath = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if v.shape != (3,) or not np.isfinite(n) or n == 0.0:
        raise ValueError(f"{name} must be a finite non-zero 3-vector; got {np.asarray(v).tolist()}")
    return v / n


@dataclass(frozen=True)
class Circle:
    """``p_d(t) = c + r (cos θ(t) e1 + sin θ(t) e2)``, ``θ(t) = θ0 + (speed / r) t``.

    ``normal`` is the plane's normal; ``e1`` is the first in-plane direction (``first_direction``
    made orthogonal to the normal) and ``e2 = normal × e1``. The hand moves at constant
    ``speed`` (m/s) along the circle of ``radius`` (m).
    """

    centre: np.ndarray
    radius: float
    normal: np.ndarray
    speed: float
    start_phase: float = 0.0
    first_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self):
        n = _unit(self.normal, "circle normal")
        d = np.asarray(self.first_direction, dtype=float)
        e1 = d - (d @ n) * n
        if np.linalg.norm(e1) < 1e-9:  # first_direction along the normal: pick another.
            d = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
            e1 = d - (d @ n) * n
        e1 = e1 / np.linalg.norm(e1)
        centre = np.asarray(self.centre, dtype=float)
        if centre.shape != (3,) or not np.all(np.isfinite(centre)):
            raise ValueError(f"circle centre must be a finite 3-vector; got {centre.tolist()}")
        if not (np.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f"circle radius must be > 0; got {self.radius}")
        if not np.isfinite(self.speed):
            raise ValueError(f"circle speed must be finite; got {self.speed}")
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "_e1", e1)
        object.__setattr__(self, "_e2", np.cross(n, e1))
        # the same, as floats for __call__ (per-tick cost: 3 arrays built instead of ~12 numpy ops)
        object.__setattr__(self, "_floats", (*centre.tolist(), *e1.tolist(), *self._e2.tolist()))

    @property
    def components(self) -> tuple:
        """(centre, e1, e2) as 9 floats (:func:`circle_components`)."""
        return self._floats

    def point_at_phase(self, phase: float) -> np.ndarray:
        """The circle's point at angle ``phase`` from e1."""
        return self.centre + self.radius * (np.cos(phase) * self._e1 + np.sin(phase) * self._e2)

    def __call__(self, t: float):
        return tuple(np.array(x) for x in circle_components(
            self._floats, self.radius, self.speed / self.radius, self.start_phase, t))


def circle_components(floats, radius: float, rate: float, start_phase: float, t: float):
    """:class:`Circle`'s ``(p_d, ṗ_d, p̈_d)`` at ``t`` as three 3-tuples, from ``floats`` =
    (centre, e1, e2) as 9 components: floats for one circle, or arrays over the runs of a batch
    (:mod:`qfb_drake.sweep.stepper`) with the same operations."""
    theta = start_phase + rate * t
    c, s = math.cos(theta), math.sin(theta)
    cx, cy, cz, ax, ay, az, bx, by, bz = floats  # centre, e1, e2
    rx, ry, rz = c * ax + s * bx, c * ay + s * by, c * az + s * bz  # radial
    tx, ty, tz = -s * ax + c * bx, -s * ay + c * by, -s * az + c * bz  # tangential
    r, v, a = radius, radius * rate, -radius * rate * rate
    return (cx + r * rx, cy + r * ry, cz + r * rz), (v * tx, v * ty, v * tz), (a * rx, a * ry, a * rz)


@dataclass(frozen=True)
class Stationary:
    """A fixed desired position."""

    point: np.ndarray

    def __call__(self, t: float):
        return np.asarray(self.point, dtype=float), np.zeros(3), np.zeros(3)


def from_trajectory(trajectory) -> PositionPath:
    """Adapt a Drake ``Trajectory`` with 3 rows (e.g. ``PiecewisePolynomial``) to a path."""
    if trajectory.rows() != 3 or trajectory.cols() != 1:
        raise ValueError(
            f"a position trajectory must be 3x1; got {trajectory.rows()}x{trajectory.cols()}"
        )
    velocity = trajectory.MakeDerivative(1)
    acceleration = velocity.MakeDerivative(1)

    def path(t: float):
        return (
            trajectory.value(t).ravel(),
            velocity.value(t).ravel(),
            acceleration.value(t).ravel(),
        )

    return path
