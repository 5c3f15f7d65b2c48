"""TaskOverlay: the control problem drawn in meshcat beside the arm, live and in the replay.

.. pydrake_system::

    name: TaskOverlay
    input_ports:
    - X_WE                (RigidTransform: the hand pose, from the kinematics, not the noisy measurement)
    - quaternion_desired  (4: q_WD, eq. 23 or the live view's sliders)
    - X_WE_desired        (RigidTransform: its translation is p_d)
    - dq_W                (3: δq_W = R_WD δq_D, eq. 27)

It draws, under ``/drake/task``:

* ``path``: the desired path p_d(t) over the run, as a line (sampled once, when built);
* ``desired_frame`` and ``hand_frame``: triads (x red, y green, z blue) at (p_d, R_WD) and at
  X_WE; the desired one is longer and half transparent;
* ``error_axis``: an arrow through the hand along δq_W = sin(φ/2) r_W (the error rotation axis
  r_W in W, eq. 27; its shaft starts behind the hand so that it shows when the axis points into
  the arm), its length scaled by ‖δq_W‖ = sin(φ/2) and its thickness by √‖δq_W‖ (so that a
  small error stays visible beside the triads): it shrinks to nothing as the error closes;
* ``trail``: the hand's path so far, as line segments.

Meshcat records ``SetTransform`` and ``SetProperty`` with a recording time into the replay's
animation, but not ``SetObject``. So every object is created once, at the initialization event,
and only transforms and properties change afterwards: the frames and the arrow get a transform
(and the arrow a ``scale``) at each publish; the trail is ``trail_segments`` unit segments
created up front, invisible, each one placed and stretched (``scale``) between two successive
hand positions and made ``visible`` at the time the hand reaches its end. In the replay the
trail is therefore revealed over time; live (without a recording) the segments are reused in a
ring once they run out. Each element can be switched off (:class:`qfb_drake.run.config.VisualConfig`).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Cylinder, MeshcatCone, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import EventStatus, LeafSystem

from qfb_drake.core import quaternion as quat

PREFIX = "/drake/task"
#: Colours of the overlays (the report's browser test looks for them in a screenshot).
PATH_RGBA = Rgba(0.85, 0.0, 0.85, 1.0)  # magenta
ERROR_AXIS_RGBA = Rgba(1.0, 0.9, 0.0, 1.0)  # yellow
TRAIL_RGBA = Rgba(0.0, 0.75, 0.75, 1.0)  # cyan
AXIS_RGB = ((0.9, 0.1, 0.1), (0.1, 0.75, 0.1), (0.1, 0.2, 0.95))
#: Below this scale the arrow is drawn at this scale (a zero scale makes a singular matrix).
MIN_ARROW_SCALE = 1e-4


class ShowAll:
    """What to draw when no ``visual`` settings are given (the fields of
    :class:`qfb_drake.run.config.VisualConfig`): everything."""

    show_path = show_frames = show_error_axis = show_trail = True


def arrow_scale(dq_norm: float) -> list[float]:
    """The error arrow's ``scale``: √‖δq‖ across, ‖δq‖ along (at least MIN_ARROW_SCALE)."""
    s = max(float(dq_norm), MIN_ARROW_SCALE)
    return [math.sqrt(s), math.sqrt(s), s]


def _aligning_rotation(axis, direction) -> RotationMatrix:
    """A rotation taking the unit vector ``axis`` (of the object) onto ``direction`` (in W)."""
    a = np.asarray(axis, float)
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    c = float(np.clip(a @ d, -1.0, 1.0))
    k = np.cross(a, d)
    s = np.linalg.norm(k)
    if s < 1e-12:
        if c > 0.0:
            return RotationMatrix()
        perpendicular = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return RotationMatrix(quat.to_rotation_matrix(quat.from_axis_angle(perpendicular, math.pi)))
    return RotationMatrix(quat.to_rotation_matrix(quat.from_axis_angle(k, math.atan2(s, c))))


def set_triad(meshcat, path: str, length: float, radius: float, opacity: float = 1.0) -> None:
    """Three cylinders along x (red), y (green), z (blue) of the frame at ``path``."""
    poses = (RigidTransform(RotationMatrix.MakeYRotation(math.pi / 2), [length / 2, 0, 0]),
             RigidTransform(RotationMatrix.MakeXRotation(-math.pi / 2), [0, length / 2, 0]),
             RigidTransform([0, 0, length / 2]))
    for name, X, rgb in zip("xyz", poses, AXIS_RGB):
        meshcat.SetObject(f"{path}/{name}", Cylinder(radius, length), Rgba(*rgb, opacity))
        meshcat.SetTransform(f"{path}/{name}", X)


def set_arrow(meshcat, path: str, length: float, radius: float, rgba: Rgba, tail: float = 0.0) -> None:
    """An arrow along +z of ``path``: its tip at z = ``length``, its shaft from z = −``tail``."""
    head = min(6.0 * radius, 0.4 * length)
    shaft = length - head + tail
    meshcat.SetObject(f"{path}/shaft", Cylinder(radius, shaft), rgba)
    meshcat.SetTransform(f"{path}/shaft", RigidTransform([0.0, 0.0, shaft / 2 - tail]))
    meshcat.SetObject(f"{path}/head", MeshcatCone(head, 2.5 * radius, 2.5 * radius), rgba)
    meshcat.SetTransform(f"{path}/head", RigidTransform(RotationMatrix.MakeXRotation(math.pi), [0, 0, length]))


def sample_positions(system, port_name: str, times) -> np.ndarray:
    """The translations of a RigidTransform output of ``system`` at ``times`` (3 × N).

    For a system whose output depends on time only (DesiredTrajectory's ``X_WE_desired``).
    """
    context = system.CreateDefaultContext()
    port = system.GetOutputPort(port_name)
    points = np.empty((3, len(times)))
    for k, t in enumerate(times):
        context.SetTime(float(t))
        points[:, k] = port.Eval(context).translation()
    return points


def view_direction(points: np.ndarray, base=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A unit direction to look at the task from: off the plane of a planar path (on the side
    away from the arm's ``base``), raised, and turned outward from the base."""
    centre = points.mean(axis=1)
    radial = centre - np.asarray(base, float)
    radial[2] = 0.0
    radial = radial / np.linalg.norm(radial) if np.linalg.norm(radial) > 1e-9 else np.array([1.0, 0, 0])
    side = np.cross([0.0, 0.0, 1.0], radial)
    spread = points - centre[:, None]
    normal = side
    if points.shape[1] > 2 and np.linalg.norm(spread) > 1e-9:
        normal = np.linalg.svd(spread)[0][:, 2]  # the least-spread direction
        if abs(normal[2]) > 0.9:  # a horizontal path: look from the side instead
            normal = side
    normal = normal if normal @ radial >= 0.0 or abs(normal @ radial) < 1e-9 else -normal
    direction = normal + 0.6 * np.array([0.0, 0.0, 1.0]) + 0.5 * radial
    return direction / np.linalg.norm(direction)


def frame_camera(meshcat, points: np.ndarray, base=(0.0, 0.0, 0.0), margin: float = 1.8,
                 min_extent: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Point the camera at the centre of ``points`` (3 × N, W) from :func:`view_direction`, at a
    distance that fits their extent; returns (camera position, target)."""
    points = np.atleast_2d(np.asarray(points, float))
    lo, hi = points.min(axis=1), points.max(axis=1)
    target = 0.5 * (lo + hi)
    extent = max(float(np.linalg.norm(hi - lo)), min_extent)
    camera = target + margin * extent * view_direction(points, base)
    meshcat.SetCameraPose(camera, target)
    return camera, target


class TaskOverlay(LeafSystem):
    """Desired path, desired and hand frames, error axis and trail in meshcat (module docstring)."""

    def __init__(self, meshcat, visual=None, publish_period: float = 1 / 32,
                 path_points=None, trail_period: float | None = None, trail_segments: int = 400,
                 frame_length: float = 0.12, arrow_length: float = 0.4, prefix: str = PREFIX):
        LeafSystem.__init__(self)
        if not (math.isfinite(publish_period) and publish_period > 0.0):
            raise ValueError(f"overlay publish_period must be > 0; got {publish_period}")
        if trail_segments < 1:
            raise ValueError(f"overlay trail_segments must be >= 1; got {trail_segments}")
        self._meshcat = meshcat
        self._visual = visual or ShowAll()
        self._prefix = prefix
        self._path_points = None if path_points is None else np.asarray(path_points, float)
        self._trail_segments = int(trail_segments)
        self._frame_length = float(frame_length)
        self._arrow_length = float(arrow_length)
        pose = AbstractValue.Make(RigidTransform())
        self._X_WE = self.DeclareAbstractInputPort("X_WE", pose)
        self._q_WD = self.DeclareVectorInputPort("quaternion_desired", 4)
        self._X_WD = self.DeclareAbstractInputPort("X_WE_desired", pose)
        self._dq_W = self.DeclareVectorInputPort("dq_W", 3)
        self.DeclareInitializationPublishEvent(self._initialize)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        if self._visual.show_trail:
            trail_period = publish_period if trail_period is None else float(trail_period)
            self.DeclarePeriodicPublishEvent(trail_period, 0.0, self._publish_trail)
        # The trail's last point and the next segment (Python-side: visualisation only, reset
        # at every initialization, as MeshcatVisualizer keeps its own publish bookkeeping).
        self._trail_last = None
        self._trail_next = 0

    def path(self, name: str) -> str:
        """The meshcat path of an element: ``path``, ``desired_frame``, ``hand_frame``,
        ``error_axis``, ``trail`` (segments ``trail/<k>``)."""
        return f"{self._prefix}/{name}"

    # ------------------------------------------------------------------ events

    def _initialize(self, context) -> EventStatus:
        m, v = self._meshcat, self._visual
        m.Delete(self._prefix)
        if v.show_path and self._path_points is not None and self._path_points.shape[1] > 1:
            m.SetLine(self.path("path"), self._path_points, 3.0, PATH_RGBA)
        if v.show_frames:
            set_triad(m, self.path("desired_frame"), 1.4 * self._frame_length, 0.003, 0.45)
            set_triad(m, self.path("hand_frame"), self._frame_length, 0.005)
        if v.show_error_axis:
            set_arrow(m, self.path("error_axis"), self._arrow_length, 0.02, ERROR_AXIS_RGBA,
                      tail=0.6 * self._arrow_length)
        if v.show_trail:
            unit = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
            for k in range(self._trail_segments):
                segment = self.path(f"trail/{k}")
                m.SetLine(segment, unit, 2.0, TRAIL_RGBA)
                m.SetProperty(segment, "visible", False)
            self._trail_last = None
            self._trail_next = 0
        self._publish(context)
        return EventStatus.Succeeded()

    def _publish(self, context) -> EventStatus:
        m, v, t = self._meshcat, self._visual, context.get_time()
        X_WE = self._X_WE.Eval(context)
        if v.show_frames:
            X_WD = RigidTransform(RotationMatrix(quat.to_rotation_matrix(self._q_WD.Eval(context))),
                                  self._X_WD.Eval(context).translation())
            m.SetTransform(self.path("desired_frame"), X_WD, t)
            m.SetTransform(self.path("hand_frame"), X_WE, t)
        if v.show_error_axis:
            dq_W = self._dq_W.Eval(context)
            norm = float(np.linalg.norm(dq_W))
            R = _aligning_rotation([0.0, 0.0, 1.0], dq_W) if norm > 0.0 else RotationMatrix()
            m.SetTransform(self.path("error_axis"), RigidTransform(R, X_WE.translation()), t)
            m.SetProperty(self.path("error_axis"), "scale", arrow_scale(norm), t)
        return EventStatus.Succeeded()

    def _publish_trail(self, context) -> EventStatus:
        p = self._X_WE.Eval(context).translation().copy()
        last, self._trail_last = self._trail_last, p
        t = context.get_time()
        if last is None:
            # The first tick (a recording, if any, has started by now; the initialization event
            # may come before it): every segment hidden from this time on.
            for k in range(self._trail_segments):
                self._meshcat.SetProperty(self.path(f"trail/{k}"), "visible", False, t)
            return EventStatus.Succeeded()
        segment = self.path(f"trail/{self._trail_next % self._trail_segments}")
        self._trail_next += 1
        d = p - last
        length = float(np.linalg.norm(d))
        R = _aligning_rotation([1.0, 0.0, 0.0], d) if length > 0.0 else RotationMatrix()
        self._meshcat.SetTransform(segment, RigidTransform(R, last), t)
        self._meshcat.SetProperty(segment, "scale", [max(length, 1e-9), 1.0, 1.0], t)
        self._meshcat.SetProperty(segment, "visible", True, t)
        return EventStatus.Succeeded()


def add_task_overlay(builder, meshcat, X_WE, quaternion_desired, X_WE_desired, dq_W,
                     visual=None, publish_period: float = 1 / 32,
                     duration: float | None = None, path_source=None,
                     max_trail_segments: int = 200) -> TaskOverlay:
    """Add a :class:`TaskOverlay` to ``builder``, wire it to the given output ports, frame the
    camera on the task and return it.

    ``path_source``: a system with a time-only ``X_WE_desired`` output (DesiredTrajectory),
    sampled over [0, ``duration``] for the path line and the camera. ``duration`` (None: live,
    open-ended) also sizes the trail: one segment per ``trail_period`` =
    max(publish period, duration / ``max_trail_segments``), so the whole run fits.
    """
    visual = visual or ShowAll()
    points = None
    if path_source is not None:
        horizon = duration if duration is not None else 0.0
        times = np.linspace(0.0, horizon, 400 if horizon > 0 else 1)
        points = sample_positions(path_source, "X_WE_desired", times)
    if duration is not None:
        trail_period = max(publish_period, duration / max_trail_segments)
        segments = int(math.ceil(duration / trail_period)) + 1
    else:
        trail_period, segments = max(publish_period, 0.1), max_trail_segments
    overlay = builder.AddSystem(TaskOverlay(meshcat, visual, publish_period, points, trail_period,
                                            segments))
    overlay.set_name("task_overlay")
    for name, port in (("X_WE", X_WE), ("quaternion_desired", quaternion_desired),
                       ("X_WE_desired", X_WE_desired), ("dq_W", dq_W)):
        builder.Connect(port, overlay.GetInputPort(name))
    if points is not None:
        frame_camera(meshcat, points)
    return overlay
