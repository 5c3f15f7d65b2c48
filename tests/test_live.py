"""The live view: sliders set through the Meshcat API steer the hand as eq. 22's closed form says.

The hand starts at the desired orientation (offset 0) with its position held. A slider change
makes a constant desired orientation at an angle φ0 from the hand; with ideal rate servos and
ω_d = 0 the error then closes about a fixed axis, φ(t) = :func:`qfb_drake.core.closed_form.
error_angle` from the time of the change, for each feedback form. The 1 ms hold makes eq. 22 a
forward-Euler step: the relative error of φ is at most ≈ k² h t / 2 (tests/test_experiments_
issue3.py), i.e. k² h t φ0 / 2 at most. A change made between two simulator calls reaches the
servos at the next control tick, up to h later (the held command applies until then, as on a
digital controller), so φ(t) lies between the closed form at t and at t − h, widened by that
bound (with a factor 2 for margin). The simulator is stepped by hand (no real-time wait).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from pydrake.math import RollPitchYaw

from qfb_drake import SimulationConfig
from qfb_drake.core import closed_form
from qfb_drake.output import analysis as an
from qfb_drake.core.choices import FeedbackForm
from qfb_drake.apps.live import FEEDBACK, K0_SLIDER, KP_SLIDER, PITCH, ROLL, STOP, YAW, LiveView
from qfb_drake.output.replay import start_meshcat

from browser import Browser, chromium_available

H, STEP = 1e-3, 0.1


def hand_quaternion(view: LiveView) -> np.ndarray:
    """q_WE from the servo's joint angles through the plant (not through the loop's systems)."""
    built = view.built
    servo = built.servo
    q = servo.get_output_port().Eval(servo.GetMyContextFromRoot(view.context))
    plant_context = built.plant.CreateDefaultContext()
    built.plant.SetPositions(plant_context, q)
    frame = built.plant.GetFrameByName(built.arm.ee_frame)
    R = built.plant.CalcRelativeTransform(plant_context, built.plant.world_frame(), frame).rotation()
    q_WE = R.ToQuaternion()
    return np.array([q_WE.w(), q_WE.x(), q_WE.y(), q_WE.z()])


def track(view: LiveView, q_WD: np.ndarray, k: float, form: FeedbackForm, duration: float):
    """Step ``duration`` s; compare the hand's error angle with the closed form at each step."""
    phi0 = float(an.shortest_angle(q_WD, hand_quaternion(view))[0])
    t0 = view.context.get_time()
    for _ in range(int(round(duration / STEP))):
        assert view.advance(STEP), view.message
        t = view.context.get_time() - t0
        phi = float(an.shortest_angle(q_WD, hand_quaternion(view))[0])
        early, late = (float(closed_form.error_angle(s, phi0, k, form)) for s in (t, t - H))
        margin = k * k * H * t * phi0 + 1e-9
        assert early - margin <= phi <= late + margin, (t, phi, early, late)
    return phi0, phi


def make_view(implementation: str = "fused") -> LiveView:
    config = SimulationConfig(offset_angle_deg=0.0, K0=0.5, control_period=H, log_period=0.05,
                              implementation=implementation)
    return LiveView(config, start_meshcat())


@pytest.fixture
def view():
    view = make_view()
    yield view
    view.close()


@pytest.mark.parametrize("implementation", ["fused", "modular"])
def test_sliders_steer_the_hand_as_the_closed_form_says(implementation):
    view = make_view(implementation)
    meshcat = view.meshcat
    start = [meshcat.GetSliderValue(n) for n in (ROLL, PITCH, YAW)]
    # the sliders start at the configuration's desired orientation, i.e. the hand's
    q_start = RollPitchYaw(np.radians(start)).ToQuaternion()
    assert an.shortest_angle(np.array([q_start.w(), q_start.x(), q_start.y(), q_start.z()]),
                             hand_quaternion(view))[0] < np.radians(0.5)
    assert view.advance(STEP)  # nothing changed: the hand stays
    # 1) yaw + 60°, K0 = 2, δq feedback
    assert meshcat.SetSliderValue(YAW, start[2] + 60.0) == start[2] + 60.0
    meshcat.SetSliderValue(K0_SLIDER, 2.0)
    meshcat.SetSliderValue(KP_SLIDER, 1.0)
    view.apply_controls()
    q_WD = view.desired()
    expected = RollPitchYaw(np.radians([start[0], start[1], start[2] + 60.0])).ToQuaternion()
    assert abs(abs(np.dot(q_WD, [expected.w(), expected.x(), expected.y(), expected.z()])) - 1) < 1e-12
    phi0, phi = track(view, q_WD, 2.0, FeedbackForm.QUATERNION, 2.0)
    assert phi0 == pytest.approx(np.radians(60.0), abs=1e-3)  # the hand was at the start value
    assert phi < 0.2 * phi0
    # 2) roll ± 40° (within the slider's ±180°), Euler-rotation feedback, K0 = 1.5
    meshcat.SetSliderValue(ROLL, start[0] + (40.0 if start[0] <= 0.0 else -40.0))
    meshcat.SetSliderValue(FEEDBACK, 1.0)
    meshcat.SetSliderValue(K0_SLIDER, 1.5)
    view.apply_controls()
    phi0, phi = track(view, view.desired(), 1.5, FeedbackForm.EULER_ROTATION, 1.5)
    assert phi0 > np.radians(30.0) and phi < 0.2 * phi0
    # The position was held: only the hold's O(h) drift, the held θ̇ missing the change of J
    # over a tick (≈ h |J̇ θ̇|, |J̇ θ̇| ≲ |ω|² × the hand's lever ~ 0.1 m/s² here), corrected at Kp.
    law = view.built.law
    e_p = law.GetOutputPort("e_p_W").Eval(law.GetMyContextFromRoot(view.context))
    assert np.linalg.norm(e_p) < H * 0.1
    # The view's health record is folded from every control tick, as a run's: the last tick's
    # error angle is the one the law sees now, and nothing was judged against a closed form
    # (the sliders move the target).
    health = view.health()
    assert health.completed and not health.closed_form
    assert health.ticks == round(view.context.get_time() / H) + 1
    phi = view.built.error.GetOutputPort("phi").Eval(view.built.error.GetMyContextFromRoot(view.context))[0]
    assert health.final_angle == pytest.approx(min(phi, 2 * np.pi - phi), abs=1e-9)


def test_stop_button(view):
    assert not view.stop_requested()
    view.meshcat.SetSliderValue(YAW, view.meshcat.GetSliderValue(YAW))  # no change: nothing applied
    assert not view.apply_controls()
    assert STOP in view.meshcat.GetButtonNames()


@pytest.mark.skipif(not chromium_available(), reason="needs Debian's chromium (/usr/bin/chromium)")
def test_live_page_shows_the_controls_and_its_stop_button_stops(view):
    assert view.advance(STEP)
    with Browser() as browser:
        browser.open(view.meshcat.web_url())
        names = "[...document.querySelectorAll('.dg li.cr')].map(e => e.textContent.trim())"
        browser.wait_until(f"{names}.includes('Stop')")
        shown = browser.evaluate(names)
        for name in (ROLL, PITCH, YAW, KP_SLIDER, K0_SLIDER, FEEDBACK, STOP):
            assert name in shown, name
        assert not view.stop_requested()
        browser.evaluate("[...document.querySelectorAll('.dg li.cr.function')].find("
                         "e => e.textContent.trim() == 'Stop').querySelector('.property-name').click(); 0")
        deadline = time.monotonic() + 10.0
        while not view.stop_requested() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert view.stop_requested()
        assert not browser.errors(), browser.errors()
