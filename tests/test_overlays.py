"""The task overlays in the recorded replay: keyframes, the error arrow against eq. 22, the trail.

The run is section V's (rate law, ideal servos, 90° about the world vertical, K0 = 0.2, 1 ms hold):
the error axis stays the world z axis and ‖δq‖(t) is eq. 22's closed form
(:func:`qfb_drake.core.closed_form.dq_norm`). Over a 1 ms hold eq. 22 is a forward-Euler step, so the
relative error of φ(T) is at most ≈ k² h T / 2 (tests/test_experiments_issue3.py); with
‖δq‖ = sin(φ/2), φ ≤ π/2, the absolute error of ‖δq‖ is below (π/8) k² h T < k² h T.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from qfb_drake import SimulationConfig, simulate
from qfb_drake.core import closed_form
from qfb_drake.run.config import VisualConfig
from qfb_drake.systems.task_overlay import PREFIX
from qfb_drake.output.replay import start_meshcat

from browser import animation_tracks, meshcat_commands

K0, H, T = 0.2, 1e-3, 3.0


def rotation(value) -> np.ndarray:
    x, y, z, w = value  # three.js order
    return RotationMatrix(Quaternion(w, x, y, z)).matrix()


@pytest.fixture(scope="module")
def recorded():
    meshcat = start_meshcat()
    config = SimulationConfig(duration=T, log_period=0.01)
    result = simulate(config, meshcat=meshcat, record=True)
    assert result.completed
    return result, meshcat.StaticHtml()


def test_overlay_keyframes_at_every_publish(recorded):
    result, html = recorded
    fps, tracks = animation_tracks(html)
    last = int(round(result.t[-1] * fps))
    for name in ("desired_frame", "hand_frame", "error_axis"):
        track = tracks[f"{PREFIX}/{name}"]
        frames = [f for f, _ in track[".position"]]
        assert frames == list(range(last + 1)), name  # one key per publish, in time order
    # the hand frame is where the logged hand is (p_WE sampled at the frame times)
    positions = np.array([v for _, v in tracks[f"{PREFIX}/hand_frame"][".position"]])
    times = np.arange(len(positions)) / fps
    logged = np.stack([np.interp(times, result.t, result[f"p_WE_{c}"]) for c in "xyz"], axis=1)
    # (meshcat paths under /drake are in Drake's W; the viewer turns z-up into y-up above them)
    # linear interpolation of a 0.1 m/s circle of radius 0.2 between 10 ms samples: < 1e-6 m
    np.testing.assert_allclose(positions, logged, atol=1e-6)


def test_error_arrow_shrinks_with_dq_as_eq22_says(recorded):
    _, html = recorded
    fps, tracks = animation_tracks(html)
    arrow = tracks[f"{PREFIX}/error_axis"]
    frames = np.array([f for f, _ in arrow[".scale"]])
    scale = np.array([v for _, v in arrow[".scale"]])
    expected = closed_form.dq_norm(frames / fps, np.pi / 2, K0, "quaternion")
    np.testing.assert_allclose(scale[:, 2], expected, atol=K0**2 * H * T)  # length ∝ ‖δq‖
    np.testing.assert_allclose(scale[:, :2], np.sqrt(scale[:, 2:]) * [1, 1], rtol=1e-12)
    assert np.all(np.diff(scale[:, 2]) < 0.0)  # shrinks monotonically as the error closes
    # the arrow's +z is the error axis, the world vertical, all along
    for _, value in arrow[".quaternion"]:
        assert rotation(value)[:, 2] @ np.array([0.0, 0.0, 1.0]) > 1.0 - 1e-9


def test_trail_is_revealed_over_time(recorded):
    result, html = recorded
    fps, tracks = animation_tracks(html)
    segments = sorted((p for p in tracks if p.startswith(f"{PREFIX}/trail/")),
                      key=lambda p: int(p.rsplit("/", 1)[1]))
    assert len(segments) > 50
    reveal, starts, ends = [], [], []
    for path in segments:
        visible = tracks[path][".visible"]
        if len(visible) == 1:  # never reached: hidden from the start
            assert visible == [(0, False)]
            continue
        (f0, v0), (f1, v1) = visible
        assert (f0, v0) == (0, False) and v1 is True and f1 > 0
        reveal.append(f1)
        (_, p), = tracks[path][".position"]
        (_, q), = tracks[path][".quaternion"]
        (_, s), = tracks[path][".scale"]
        starts.append(np.array(p))
        ends.append(np.array(p) + s[0] * rotation(q)[:, 0])
    assert np.all(np.diff(reveal) > 0)  # one more segment appears at each trail tick
    assert reveal[-1] >= int(result.t[-1] * fps) - 4  # up to the end of the run
    np.testing.assert_allclose(ends[:-1], starts[1:], atol=1e-12)  # a connected polyline


def test_overlay_elements_can_be_switched_off():
    meshcat = start_meshcat()
    config = SimulationConfig(duration=0.2, visual=VisualConfig(show_path=False, show_trail=False,
                                                                 show_error_axis=False))
    assert simulate(config, meshcat=meshcat, record=True).completed
    html = meshcat.StaticHtml()
    paths = {c.get("path", "") for c in meshcat_commands(html)} | set(animation_tracks(html)[1])
    assert any(p.startswith(f"{PREFIX}/hand_frame") for p in paths)
    for name in ("path", "trail", "error_axis"):
        assert not any(p.startswith(f"{PREFIX}/{name}") for p in paths), name


def test_camera_is_framed_on_the_task(recorded):
    """The page's camera target is on the task: within the circle's radius of the hand's start
    (the path is anchored there), and the camera a task-sized distance from it."""
    result, html = recorded
    commands = meshcat_commands(html)
    (target,) = [c["value"] for c in commands if c["type"] == "set_target"]
    (camera,) = [c["value"] for c in commands if c.get("path") == "/Cameras/default/rotated/<object>"
                 and c.get("property") == "position"]
    to_drake = lambda v: np.array([v[0], -v[2], v[1]])  # noqa: E731  (three.js is y-up)
    p_WE0 = np.array([result[f"p_WE_{c}"][0] for c in "xyz"])
    radius = result.config.circle.radius
    assert np.linalg.norm(to_drake(target) - p_WE0) < radius
    assert 0.5 < np.linalg.norm(to_drake(camera) - to_drake(target)) < 3.0
