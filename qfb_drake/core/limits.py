r"""Joint limits the laws respect: bounds on one held control step, and the scaling into them.

A law's command holds over one control period h (the diagram samples and holds it). The limits
are per joint, so every bound is an interval per joint; the functions take joint vectors
``(..., n)`` — one run ``(n,)``, or many runs ``(N, n)`` (the batch stepper) — and return
per-run scalars with the joint axis reduced.

**Bounds of one step** (the kept position range is the model's shrunk by ``position_margin``):

* rate law, θ̇ held, ``q⁺ = q + h θ̇`` (:func:`rate_bounds`)::

      max(θ̇_min, (q_min − q)/h) ≤ θ̇ ≤ min(θ̇_max, (q_max − q)/h)

* acceleration law, θ̈ held, ``v⁺ = v + h θ̈``, ``q⁺ = q + h v + h² θ̈/2``
  (:func:`acceleration_bounds`): θ̈_min ≤ θ̈ ≤ θ̈_max, v⁺ within the velocity limits, and the
  next state *viable*: ``q⁺ + s(v⁺) ≤ q_max`` with the stopping distance
  ``s(w) = w²/(2D) + w h/2`` (w > 0; D = −θ̈_min the braking acceleration; D = ∞ without an
  acceleration limit), the same toward q_min. Braking at D, or with ``−v/h`` in the last tick,
  keeps a viable state viable (:func:`acceleration_stop`), so the arm can always stop inside
  its range and the parabola between ticks stays inside it too.

**Scaling** (:func:`limit_command`), Drake's ``DoDifferentialInverseKinematics`` in spirit (it
scales the commanded spatial velocity by α ∈ [0, 1]). A command inside the bounds is kept as
it is: no limit is active. Otherwise: a law's command is ``full = task + base``
with ``task`` = J⁺ of the hand command and ``base`` what remains (the null-space terms; for
eq. 34 also −J⁺J̇θ̇). The limited command is::

      command = stop + β (base − stop) + α task

β ∈ [0, 1] the largest for which the part without the hand command is inside the bounds (1 in
every ordinary case), then α ∈ [0, 1] the largest for which the whole is. ``stop`` is always
inside: θ̇ = 0 for the rate law, the per-joint brake for the acceleration law. With β = 1 the
hand's command keeps its direction, scaled by α (J N = 0): the rate law's twist is α V, the
acceleration law's hand acceleration α A. β < 1 (only when coasting would break a limit) is the
documented alternative: the joints brake.

**Steering** (n > 6, :func:`steering_push`): inside a zone of width d next to a limit, at depth
ζ, weight w = |ζ|/d, a null-space motion makes the joint's rate ``(1 − w) θ̇ + w k ζ`` (rate
law) or its acceleration ``(1 − w) θ̈ + w (k² ζ − 2k v)`` (acceleration law): at the zone's edge
the law's own, at the bound a return toward the edge, with the hand undisturbed (J N = 0;
"saturation in the null space", Flacco, De Luca & Khatib, IEEE ICRA 2012, in a smooth form).
What the null space cannot do is left to the scaling, which then slows the hand. Outside every
zone it is exactly 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

#: What bound limits a joint (``limit_kind`` in the telemetry; negative: the lower bound).
NONE, VELOCITY, ACCELERATION, POSITION = 0, 1, 2, 3
KIND_NAMES = {VELOCITY: "velocity", ACCELERATION: "acceleration", POSITION: "position"}

#: The smallest eigenvalue of the null-space projector's block N_II that is steered through
#: (:func:`steering_push`); N's eigenvalues are 0 or 1, its diagonal entries in [0, 1].
NULL_SPACE_FLOOR = 0.05
#: The entries of a law's ``limit_telemetry`` port (and its logged columns), in order: α, β,
#: the joint index that set the smaller of them (−1: none), the bound it met (±kind), and ‖the
#: null-space steering‖.
LIMIT_TELEMETRY = ("limit_scale", "limit_base_scale", "limit_joint", "limit_kind", "limit_steering")
INACTIVE = (1.0, 1.0, -1.0, 0.0, 0.0)


@dataclass(frozen=True)
class JointBounds:
    """The limits a law keeps, per controlled joint (arrays of n), and its control period h.

    ``position_*`` is the kept range (±inf for a continuous joint); velocity and acceleration
    limits have ``lower < 0 < upper`` (±inf: none); ``steering_distance`` the zone width
    (0: no steering on that joint) and ``steering_gain`` k (1/s)."""

    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_lower: np.ndarray
    velocity_upper: np.ndarray
    acceleration_lower: np.ndarray
    acceleration_upper: np.ndarray
    steering_distance: np.ndarray
    steering_gain: float
    period: float

    def __post_init__(self):
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ValueError(f"the limits need a control period > 0; got {self.period}")
        for name in ("velocity", "acceleration"):
            lo, hi = getattr(self, f"{name}_lower"), getattr(self, f"{name}_upper")
            if not (np.all(lo < 0.0) and np.all(hi > 0.0)):
                raise ValueError(f"{name} limits must have lower < 0 < upper; got {lo} .. {hi}")
        if not np.all(self.position_lower < self.position_upper):
            raise ValueError("the kept position range is empty for some joint (position_margin "
                             "too large?)")


class LimitedCommand(NamedTuple):
    """A command after :func:`limit_command` and how it was limited (floats for one run,
    arrays over runs)."""

    command: np.ndarray
    alpha: float
    beta: float
    joint: float  # the index of the joint that set min(α, β) < 1; −1 when neither is
    kind: float  # its bound: ±VELOCITY, ±ACCELERATION, ±POSITION (− the lower one); 0


def telemetry(limited: LimitedCommand, steering=0.0) -> tuple:
    """The ``limit_telemetry`` entries (:data:`LIMIT_TELEMETRY`) of a limited command and the
    norm of its null-space steering."""
    return (limited.alpha, limited.beta, limited.joint, limited.kind, steering)


class Bounds(NamedTuple):
    """Per-joint bounds of a held step and what they are made of: ``lower`` is the largest of
    ``lower_parts``, ``upper`` the smallest of ``upper_parts``, each part ``(kind, array)``."""

    lower: np.ndarray
    upper: np.ndarray
    lower_parts: tuple
    upper_parts: tuple


#: Stands for an infinite room (a continuous joint) where a formula would meet ∞/∞.
_FAR = 1e300


def rate_bounds(q, b: JointBounds) -> Bounds:
    """The bounds of θ̇ for one held step (module docstring)."""
    h = b.period
    up, lo = (b.position_upper - q) / h, (b.position_lower - q) / h
    return Bounds(np.maximum(b.velocity_lower, lo), np.minimum(b.velocity_upper, up),
                  ((VELOCITY, b.velocity_lower), (POSITION, lo)),
                  ((VELOCITY, b.velocity_upper), (POSITION, up)))


def viable_next_velocity(room, v, braking, h):
    """The largest v⁺ for which, from ``q`` with ``room = q_max − q``, the step to v⁺ (θ̈ =
    (v⁺ − v)/h held) ends in a viable state: ``q⁺ + s(v⁺) ≤ q_max`` (module docstring).

    With ``q⁺ = q + h (v + v⁺)/2`` this is ``v⁺²/(2D) + h v⁺ ≤ R``, ``R = room − h v/2``:
    ``v⁺ = 2R / (h + √(h² + 2R/D))`` for R ≥ 0 (the stable root; D = ∞ gives R/h), and
    ``2R/h`` (moving back) for R < 0. Infinite room (a continuous joint): about 1e300/h."""
    R = np.minimum(room, _FAR) - 0.5 * h * v
    ahead = 2.0 * R / (h + np.sqrt(h * h + 2.0 * np.maximum(R, 0.0) / braking))
    return np.where(R < 0.0, 2.0 * R / h, ahead)


def acceleration_bounds(q, v, b: JointBounds) -> Bounds:
    """The bounds of θ̈ for one held step (module docstring): the acceleration limits, v⁺
    inside the velocity limits, and a viable next state."""
    h = b.period
    up_position = (viable_next_velocity(b.position_upper - q, v, -b.acceleration_lower, h) - v) / h
    lo_position = -(viable_next_velocity(q - b.position_lower, -v, b.acceleration_upper, h) + v) / h
    up_velocity, lo_velocity = (b.velocity_upper - v) / h, (b.velocity_lower - v) / h
    return Bounds(
        np.maximum(np.maximum(b.acceleration_lower, lo_velocity), lo_position),
        np.minimum(np.minimum(b.acceleration_upper, up_velocity), up_position),
        ((ACCELERATION, b.acceleration_lower), (VELOCITY, lo_velocity), (POSITION, lo_position)),
        ((ACCELERATION, b.acceleration_upper), (VELOCITY, up_velocity), (POSITION, up_position)))


def acceleration_stop(v, b: JointBounds):
    """The per-joint brake ``clip(−v/h, θ̈_min, θ̈_max)``: each joint toward rest as hard as
    allowed; from a viable state it stays viable (module docstring)."""
    return np.clip(-v / b.period, b.acceleration_lower, b.acceleration_upper)


def viable_speed(room, braking, h):
    """The largest speed toward a limit ``room`` away from which the arm can still stop
    inside it, ``s(v) ≤ room``: ``v = 2 room / (h/2 + √(h²/4 + 2 room/D))``."""
    room = np.clip(room, 0.0, _FAR)
    speed = 2.0 * room / (0.5 * h + np.sqrt(0.25 * h * h + 2.0 * room / braking))
    return np.where(room >= _FAR, np.inf, speed)


def velocity_bounds(q, b: JointBounds):
    """``(lower, upper)`` of a joint velocity at (q, ·) that is inside the velocity limits and
    viable (:func:`viable_speed`): what an initial velocity must satisfy."""
    h = b.period
    upper = np.minimum(b.velocity_upper, viable_speed(b.position_upper - q, -b.acceleration_lower, h))
    lower = np.maximum(b.velocity_lower, -viable_speed(q - b.position_lower, b.acceleration_upper, h))
    return lower, upper


def start_velocity(v, q, b: JointBounds):
    """A run's initial joint velocity ``v`` at ``q`` scaled into what the limits allow there
    (:func:`velocity_bounds`, direction kept: :func:`scaled_into`)."""
    return scaled_into(v, *velocity_bounds(q, b))


def scaled_into(v, lower, upper):
    """``s v`` with the largest s ∈ [0, 1] that puts it inside ``[lower, upper]`` (which holds 0)."""
    return largest_step(np.zeros_like(v), v, lower, upper)[0][..., None] * v


def largest_step(start, direction, lower, upper):
    """``(s, joint, side)``: the largest s ∈ [0, 1] with ``lower ≤ start + s direction ≤
    upper`` for every joint (``start`` inside), the joint that binds (−1 when s = 1) and its
    side (+1 upper, −1 lower, 0). A direction below 1e-300 counts as none."""
    room = np.where(direction > 0.0, upper - start, lower - start)
    ratio = np.divide(room, direction, out=np.full(np.shape(room), np.inf),
                      where=np.abs(direction) > 1e-300)
    ratio = np.where(np.isnan(ratio), np.inf, np.maximum(ratio, 0.0))
    j = np.asarray(ratio.argmin(axis=-1))
    s = np.minimum(np.take_along_axis(ratio, j[..., None], axis=-1)[..., 0], 1.0)
    side = np.sign(np.take_along_axis(direction, j[..., None], axis=-1)[..., 0])
    bound = s < 1.0
    return s, np.where(bound, j, -1), np.where(bound, side, 0.0)


def _scalar(x):
    return float(x) if np.ndim(x) == 0 else x


def _kind(parts, bound, joint, sign: float):
    """The kind of the part that makes ``bound`` at ``joint`` (per run), times ``sign``."""
    index = np.maximum(joint, 0).astype(int)[..., None]
    value = np.take_along_axis(np.broadcast_to(bound, np.shape(bound)), index, -1)[..., 0]
    kind = np.zeros(np.shape(value))
    for k, part in reversed(parts):
        at = np.take_along_axis(np.broadcast_to(part, np.shape(bound)), index, -1)[..., 0]
        kind = np.where(at == value, sign * k, kind)
    return kind


def limit_command(full, task, stop, bounds: Bounds) -> LimitedCommand:
    """``full`` itself where it is inside ``bounds`` (:func:`rate_bounds`,
    :func:`acceleration_bounds`); elsewhere ``stop + β (base − stop) + α task`` with ``base =
    full − task`` (module docstring). Bounds that exclude ``stop`` (a state already past them)
    are widened to include it. Floats for one run, arrays over runs."""
    lower, upper = bounds.lower, bounds.upper
    inside = np.maximum(lower - full, full - upper).max(axis=-1) <= 0.0
    if (bool(inside) if np.ndim(inside) == 0 else inside.all()):
        one = 1.0 if np.ndim(inside) == 0 else np.ones(np.shape(inside))
        return LimitedCommand(full, one, one, -one, 0.0 * one)
    lower, upper = np.minimum(lower, stop), np.maximum(upper, stop)
    base = full - task
    beta, beta_joint, beta_side = largest_step(stop, base - stop, lower, upper)
    unbraked = (beta == 1.0)[..., None]
    start = np.where(unbraked, base, stop + beta[..., None] * (base - stop))
    alpha, alpha_joint, alpha_side = largest_step(start, task, lower, upper)
    free = inside[..., None]
    command = np.where(free, full, start + alpha[..., None] * task)
    braked = beta < 1.0
    joint = np.where(inside, -1, np.where(braked, beta_joint, alpha_joint))
    side = np.where(braked, beta_side, alpha_side)
    kind = np.where(side > 0, _kind(bounds.upper_parts, bounds.upper, joint, 1.0),
                    _kind(bounds.lower_parts, bounds.lower, joint, -1.0))
    return LimitedCommand(command, _scalar(np.where(inside, 1.0, alpha)),
                          _scalar(np.where(inside, 1.0, beta)), _scalar(joint.astype(float)),
                          _scalar(np.where(joint >= 0, kind, 0.0)))


def steering_depth(q, b: JointBounds):
    """ζ: how far each joint is inside its steering zone, positive near the lower limit
    (push up), negative near the upper; 0 outside the zones and on unbounded joints."""
    low = b.position_lower + b.steering_distance
    high = b.position_upper - b.steering_distance
    return np.maximum(low - q, 0.0) - np.maximum(q - high, 0.0)


def steering_weight(depth, b: JointBounds):
    """w = |ζ|/d ∈ [0, 1]: 0 at a zone's inner edge (the law unchanged), 1 at the bound."""
    ratio = np.divide(np.abs(depth), b.steering_distance, out=np.zeros(np.shape(depth)),
                      where=depth != 0.0)
    return np.minimum(ratio, 1.0)


def rate_goal(depth, b: JointBounds):
    """The rate a joint in a zone is steered toward: ``k ζ`` (back toward the zone's edge)."""
    return b.steering_gain * depth


def acceleration_goal(depth, v, b: JointBounds):
    """The acceleration a joint in a zone is steered toward: ``k² ζ − 2k v`` (critically
    damped back toward the zone's edge)."""
    k = b.steering_gain
    return k * k * depth - 2.0 * k * v


def steering_push(N, command, goal, weight):
    """The null-space push ``N_{:,I} N_II⁺ (w ⊙ (goal − command))_I`` over the joints I in a zone
    (w > 0): with it the joints of I move at ``(1 − w) command + w goal`` while the hand does
    not notice (J N = 0). N_II⁺ keeps only eigenvalues ≥ :data:`NULL_SPACE_FLOOR`: a joint
    the null space hardly moves (the elbow of a spherical-roll-spherical arm, which the
    swivel leaves fixed) is not steered. ``N`` (..., n, n); arrays over runs."""
    inside = weight > 0.0
    M = N * (inside[..., :, None] & inside[..., None, :])
    values, vectors = np.linalg.eigh(M)
    inverse = np.where(values >= NULL_SPACE_FLOOR, 1.0 / np.maximum(values, NULL_SPACE_FLOOR), 0.0)
    r = np.where(inside, weight * (goal - command), 0.0)
    c = np.einsum("...ij,...j,...kj,...k->...i", vectors, inverse, vectors, r)
    return np.einsum("...ij,...j->...i", N, c)
