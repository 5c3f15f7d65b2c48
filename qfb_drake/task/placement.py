"""Where the task is: the desired path and orientation placed relative to the hand's start.

This is the one place that turns the task fields of :class:`~qfb_drake.run.config.SimulationConfig`
into world-frame quantities. The task is anchored at the hand's start pose ``X_WE(0)``:

* orientation: the hand starts rotated by ``offset_angle_deg`` about ``offset_axis`` from the
  desired orientation, ``q_WE(0) = rot(offset_axis, offset_angle) ⊗ q_WD(0)``; the desired
  orientation then turns with the constant ``desired_angular_velocity`` ω_d (eq. 23), which for
  a constant ω_d integrates exactly to ``q_WD(t) = exp(ω_d t / 2) ⊗ q_WD(0)``;
* position: the circle of radius ``circle.radius`` in the plane with normal ``circle.normal``,
  at phase ``circle.start_phase_deg`` from ``circle.first_direction``, is placed so that
  ``p_d(0) = p_WE(0) − position_offset``, unless ``circle.centre`` is given.

``task_frame`` says in which frame those vectors are written:

* ``world`` (the default, the paper's experiments): ``offset_axis``, ``desired_angular_velocity``,
  ``circle.normal``, ``circle.first_direction`` and ``position_offset`` are in W, and
  ``circle.centre`` is a point in W;
* ``hand``: the same vectors are in the hand frame E at t = 0 and are rotated into W with
  ``R_WE(0)``; ``circle.centre`` is then the centre's position relative to the hand's start
  position, in E: ``p_WC = p_WE(0) + R_WE(0) p_EC_E``. (So "a circle in the tool's x-y plane,
  rotating about the tool axis" reads the same on every arm, whatever its base and tool frames.)

:func:`place_task` does this; the diagram (``qfb_drake.run.diagram``) and the start-pose search
(``qfb_drake.task.start_pose``) both call it. :func:`sample_task` samples the whole requested task
as hand poses: the closing of the start error at t = 0 and the path at a few fractions of the
start error remaining.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from qfb_drake.task import paths
from qfb_drake.core import quaternion as quat
from qfb_drake.core.choices import TaskFrame


@dataclass(frozen=True)
class PlacedTask:
    """The task of a configuration in W, anchored at the hand's start pose ``X_WE0``.

    ``q_WD0`` is the desired orientation at t = 0, ``circle`` the position path p_d(t),
    ``w_WD_W`` the constant desired angular velocity (eq. 23), ``offset_axis_W`` the axis of the
    start orientation offset and ``position_offset_W`` = p_WE(0) − p_d(0) (as asked: with a
    given ``circle.centre`` the hand starts wherever q0 puts it).
    """

    X_WE0: RigidTransform
    q_WD0: np.ndarray
    circle: paths.Circle
    w_WD_W: np.ndarray
    offset_axis_W: np.ndarray
    position_offset_W: np.ndarray

    def desired_quaternion(self, t: float) -> np.ndarray:
        """q_WD(t) = exp(ω_d t / 2) ⊗ q_WD(0): eq. 23 integrated exactly for a constant ω_d."""
        if not np.any(self.w_WD_W):
            return self.q_WD0
        return quat.propagate(self.q_WD0, self.w_WD_W, t)

    def desired_pose(self, t: float) -> RigidTransform:
        """X_WD(t): the desired hand pose (p_d(t), q_WD(t))."""
        return self.pose(t, 0.0)

    @functools.cached_property
    def start_error(self) -> tuple[np.ndarray, float]:
        """The start error as the hand's rotation from D: unit axis r_D and angle φ0 ∈ [0, π].

        From ``q_DE(0) = q_WD(0)* ⊗ q_WE(0)`` taken the shortest way (its w ≥ 0); the axis is
        in D (and in E: it is the rotation's axis). r_D is arbitrary (x) when φ0 = 0.
        """
        q_WE0 = quat.from_rotation_matrix(self.X_WE0.rotation().matrix())
        q_DE0 = quat.relative(self.q_WD0, q_WE0)
        if q_DE0[0] < 0.0:
            q_DE0 = -q_DE0
        s = np.linalg.norm(q_DE0[1:])
        if s == 0.0:
            return np.array([1.0, 0.0, 0.0]), 0.0
        return q_DE0[1:] / s, 2.0 * math.atan2(s, q_DE0[0])

    def pose(self, t: float, remaining: float) -> RigidTransform:
        """The hand pose at time t with a fraction ``remaining`` of the start error left.

        ``p = p_d(t) + remaining · position_offset_W`` and
        ``q = q_WD(t) ⊗ rot(r_D, remaining · φ0)``: with 1 at t = 0 this is the hand's start
        pose, with 0 the desired pose X_WD(t); between, at t = 0, the slerp from q_WE(0) to
        q_WD(0) the shortest way (the hand turning about the error axis, as the rate law with
        an isotropic K0 turns it, eq. 22).
        """
        r_D, phi0 = self.start_error
        q = quat.multiply(self.desired_quaternion(t), quat.from_axis_angle(r_D, remaining * phi0))
        p = self.circle(t)[0] + remaining * self.position_offset_W
        return RigidTransform(RotationMatrix(Quaternion(q / np.linalg.norm(q))), p)


def place_task(X_WE0: RigidTransform, config) -> PlacedTask:
    """The configuration's task in W, anchored at the hand's start pose (module docstring).

    With ``task_frame: world`` the fields are used as given (the paper's runs, bit for bit as
    before this module existed); with ``hand`` they are rotated by ``R_WE(0)`` first.
    """
    c = config.circle
    if TaskFrame(config.task_frame) is TaskFrame.HAND:
        R_WE0 = X_WE0.rotation().matrix()
        rotate = lambda v: R_WE0 @ np.asarray(v, float)  # noqa: E731
        offset_axis = rotate(config.offset_axis)
        position_offset = rotate(config.position_offset)
        w_WD_W = rotate(config.desired_angular_velocity)
        normal = rotate(c.normal)
        first_direction = tuple(rotate(c.first_direction))
        centre = None if c.centre is None else X_WE0.translation() + rotate(c.centre)
    else:
        offset_axis = config.offset_axis
        position_offset = np.asarray(config.position_offset, float)
        w_WD_W = np.asarray(config.desired_angular_velocity, float)
        normal = np.asarray(c.normal, float)
        first_direction = tuple(c.first_direction)
        centre = None if c.centre is None else np.asarray(c.centre, float)

    q_WE0 = quat.from_rotation_matrix(X_WE0.rotation().matrix())
    offset = quat.from_axis_angle(offset_axis, np.radians(config.offset_angle_deg))
    q_WD0 = quat.multiply(quat.conjugate(offset), q_WE0)
    if config.flip_desired_quaternion:
        q_WD0 = -q_WD0
    phase = np.radians(c.start_phase_deg)
    template = paths.Circle(np.zeros(3), c.radius, normal, c.speed, phase, first_direction)
    if centre is None:
        p_d0 = X_WE0.translation() - position_offset
        centre = p_d0 - template.point_at_phase(phase)
    circle = paths.Circle(centre, c.radius, template.normal, c.speed, phase, first_direction)
    return PlacedTask(X_WE0, q_WD0, circle, w_WD_W, np.asarray(offset_axis, float),
                      position_offset)


@dataclass(frozen=True)
class TaskSamples:
    """Hand poses that sample the whole requested task (:func:`sample_task`).

    ``closing[k]`` is the pose at t = 0 with ``closing_fractions[k]`` of the start error left
    (1 → 0: from the hand's start pose to X_WD(0)); ``along[i][k]`` the pose at ``times[k]``
    with ``fractions[i]`` of the start error left (``fractions`` contains 0: X_WD(t) itself).
    """

    task: PlacedTask
    closing_fractions: np.ndarray
    closing: tuple[RigidTransform, ...]
    fractions: tuple[float, ...]
    times: np.ndarray
    along: tuple[tuple[RigidTransform, ...], ...]

    def desired(self) -> tuple[RigidTransform, ...]:
        """X_WD(t) at ``times``."""
        return self.along[self.fractions.index(0.0)]

    def count(self) -> int:
        return len(self.closing) + sum(len(a) for a in self.along)


def _steps(distance: float, step: float) -> int:
    return max(1, math.ceil(distance / step - 1e-9))


def sample_task(task: PlacedTask, duration: float, fractions=(0.0, 0.5, 1.0),
                step_length: float = 0.02, step_angle_deg: float = 2.5) -> TaskSamples:
    """Sample the task over ``duration`` so that consecutive poses differ by at most
    ``step_length`` (m) in position and ``step_angle_deg`` in orientation.

    ``fractions``: the parts of the start error still left while the hand moves along the path
    (the controller converges while it moves; 0, the desired pose X_WD(t), is always included).
    """
    fractions = tuple(sorted({0.0, *(float(f) for f in fractions)}))
    if any(not 0.0 <= f <= 1.0 for f in fractions):
        raise ValueError(f"error fractions must be in [0, 1]; got {list(fractions)}")
    if not (step_length > 0.0 and step_angle_deg > 0.0):
        raise ValueError("sample steps must be > 0")
    step_angle = math.radians(step_angle_deg)
    _, phi0 = task.start_error
    start_distance = float(np.linalg.norm(task.position_offset_W))
    n_close = max(_steps(phi0, step_angle), _steps(start_distance, step_length))
    closing_fractions = np.linspace(1.0, 0.0, n_close + 1)
    path_length = abs(task.circle.speed) * duration
    turned = float(np.linalg.norm(task.w_WD_W)) * duration
    n = max(_steps(path_length, step_length), _steps(turned, step_angle))
    times = np.linspace(0.0, duration, n + 1)
    return TaskSamples(
        task=task, closing_fractions=closing_fractions,
        closing=tuple(task.pose(0.0, s) for s in closing_fractions),
        fractions=fractions, times=times,
        along=tuple(tuple(task.pose(t, f) for t in times) for f in fractions),
    )
