"""User-supplied paths (Drake trajectories, callables) and the meshcat helpers."""

from __future__ import annotations

import base64
import re

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from qfb_drake import SimulationConfig, simulate
from qfb_drake.task.paths import Stationary, from_trajectory
from qfb_drake.output.replay import save_replay, start_meshcat


def test_drake_trajectory_path_values_and_derivatives():
    """A cubic p(t) = a + b t + c t³ per axis, given to Drake as a polynomial: the adapter's
    velocity and acceleration are the analytic derivatives (exact up to rounding)."""
    times = np.linspace(0.0, 2.0, 9)
    a, b, c = np.array([1.0, 0.2, 0.5]), np.array([0.1, -0.2, 0.05]), np.array([0.01, 0.02, -0.03])
    samples = np.stack([a + b * t + c * t**3 for t in times], axis=1)
    derivs = np.stack([b + 3 * c * t**2 for t in times], axis=1)
    path = from_trajectory(PiecewisePolynomial.CubicHermite(times, samples, derivs))
    for t in (0.0, 0.37, 1.5, 2.0):
        p, v, acc = path(t)
        np.testing.assert_allclose(p, a + b * t + c * t**3, atol=1e-12)
        np.testing.assert_allclose(v, b + 3 * c * t**2, atol=1e-12)
        np.testing.assert_allclose(acc, 6 * c * t, atol=1e-10)


def test_closed_loop_holds_a_user_path():
    """A stationary desired point 1 cm from the start: e_p decays as e^(−Kp t) (eq. 21)."""
    config = SimulationConfig(duration=2.0, control_period=0.0, Kp=2.0, log_period=0.01)
    from qfb_drake.run.diagram import build_diagram

    start = build_diagram(config)
    context = start.plant.CreateDefaultContext()
    start.plant.SetPositions(context, start.q0)
    p0 = start.plant.CalcRelativeTransform(
        context, start.plant.world_frame(), start.plant.GetFrameByName("hand")).translation()
    target = p0 + np.array([0.0, 0.01, 0.0])
    result = simulate(config, path=Stationary(target))
    e_p = result.vectors("e_p")
    np.testing.assert_allclose(e_p, np.outer(np.exp(-2.0 * result.t), e_p[0]), atol=1e-8)


def test_meshcat_listens_on_localhost_and_saves_a_replay(tmp_path):
    meshcat = start_meshcat()
    assert meshcat.web_url().startswith("http://localhost:")
    config = SimulationConfig(duration=0.5, log_period=0.05)
    result = simulate(config, meshcat=meshcat, record=True)
    assert result.completed
    path = save_replay(meshcat, tmp_path / "replay.html")
    html = path.read_text()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:2000].lower()
    # The scene and the recording travel as base64 msgpack commands inside the page; their raw
    # bytes hold the arm's link paths and, for a recorded run, one animation command.
    commands = [base64.b64decode(c) for c in
                re.findall(r'fetch\("data:application/octet-binary;base64,([^"]*)"\)', html)]
    blob = b"".join(commands)
    assert b"link6" in blob and b"link1" in blob
    assert b"set_animation" in blob
