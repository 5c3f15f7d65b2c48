"""``qfb live``: steer the desired orientation with meshcat sliders and watch the feedback respond.

Meshcat serves the arm on localhost with the task overlays (:mod:`qfb_drake.systems.task_overlay`)
and these controls (Open Controls in the browser; with another ``--host`` whoever reaches the
page can use them too, and a warning says so):

* ``roll (deg)``, ``pitch (deg)``, ``yaw (deg)``: the desired orientation R_WD =
  RollPitchYaw(roll, pitch, yaw) (Drake's convention: R = Rz(yaw) Ry(pitch) Rx(roll));
* ``Kp``, ``K0``: the position and orientation gains of eq. 20 (scalar, × I);
* ``feedback``: 0 = e0 = δq (eq. 28), 1 = e0 = 2 δη δq (Euler rotation, eq. 30),
  2 = e0 = φ r (the logarithm, docs/error_forms.md);
* ``Stop``: ends the view (Ctrl-C does too).

The desired position is held where the hand starts (the configuration's circle speed is set to
0); the desired orientation comes from a ``ConstantVectorSource`` whose value (a numeric
parameter in the Context) the loop sets from the sliders, through ``build_diagram``'s
``desired_orientation`` argument, so the diagram is the same closed loop as ``qfb`` runs. The
loop reads the controls, then advances the simulator by ``--step`` seconds at real time,
until Stop. Gains and the feedback form are numeric parameters in the law's (and the error's)
Context (:meth:`qfb_drake.run.diagram.BuiltDiagram.set_gains` / ``set_feedback``). A change takes
effect at the next control tick (the held command applies until then, as on a digital
controller).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import InitializeParams
from pydrake.systems.primitives import ConstantVectorSource

from qfb_drake.apps.cli import OneLineErrors, add_config_arguments, config_from_args, start_view
from qfb_drake.core import quaternion as quat
from qfb_drake.core.choices import FEEDBACK_FORMS as FORMS
from qfb_drake.core.choices import FeedbackForm
from qfb_drake.core.errors import ControlFailure
from qfb_drake.run.config import SimulationConfig, validate
from qfb_drake.run.health import RunHealth, stop_message
from qfb_drake.run.health_signals import HealthPeaks, fold_health, health_record

ROLL, PITCH, YAW = "roll (deg)", "pitch (deg)", "yaw (deg)"
KP_SLIDER, K0_SLIDER, FEEDBACK, STOP = "Kp", "K0", "feedback (0 = δq, 1 = 2δη δq, 2 = φ r)", "Stop"


def live_config(config: SimulationConfig) -> SimulationConfig:
    """``config`` for the live view: position held (circle speed 0), no desired rotation rate."""
    import copy

    config = copy.deepcopy(config)
    config.circle.speed = 0.0
    config.desired_angular_velocity = [0.0, 0.0, 0.0]
    validate(config)
    return config


def quaternion_from_rpy_deg(roll: float, pitch: float, yaw: float) -> np.ndarray:
    q = RollPitchYaw(np.radians([roll, pitch, yaw])).ToQuaternion()
    return np.array([q.w(), q.x(), q.y(), q.z()])


class LiveView:
    """The closed loop with the slider-set desired orientation, stepped by :meth:`advance`."""

    def __init__(self, config: SimulationConfig, meshcat):
        from qfb_drake.run.diagram import build_diagram
        from qfb_drake.run.simulate import initialize, make_simulator

        self.config = live_config(config)
        self.meshcat = meshcat
        self.source = ConstantVectorSource(np.array([1.0, 0.0, 0.0, 0.0]))
        self.source.set_name("slider_orientation")
        self.built = build_diagram(self.config, meshcat=meshcat, desired_orientation=self.source)
        self.simulator = make_simulator(self.built.diagram, self.config)
        self.context = self.simulator.get_mutable_context()
        self._source_context = self.source.GetMyMutableContextFromRoot(self.context)
        self.set_desired(self.built.q_WD0)
        initialize(self.built, self.context)
        self.simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        rpy = np.degrees(RollPitchYaw(RotationMatrix(Quaternion(self.built.q_WD0))).vector())
        K0 = float(np.ravel(self.config.resolved_K0())[0])
        Kp = float(np.ravel(self.config.Kp)[0])
        meshcat.DeleteAddedControls()
        for name, value in zip((ROLL, PITCH, YAW), rpy):
            meshcat.AddSlider(name, -180.0, 180.0, 0.5, float(value))
        meshcat.AddSlider(KP_SLIDER, 0.0, 10.0, 0.05, Kp)
        meshcat.AddSlider(K0_SLIDER, 0.0, 10.0, 0.05, K0)
        meshcat.AddSlider(FEEDBACK, 0.0, len(FORMS) - 1.0, 1.0, float(FORMS.index(self.config.feedback)))
        meshcat.AddButton(STOP, "Escape")
        self._read = self._controls()
        self.message = ""
        self._inputs = self.built.health_inputs(self.config)
        joints = len(self._inputs.limits.names) if self._inputs.limits is not None else 0
        self._peaks = HealthPeaks.start(1, joints, self._inputs.reference)

    # ------------------------------------------------------------------ controls

    def _controls(self) -> tuple[float, ...]:
        return tuple(self.meshcat.GetSliderValue(n) for n in (ROLL, PITCH, YAW, KP_SLIDER, K0_SLIDER, FEEDBACK))

    def desired(self) -> np.ndarray:
        """The q_WD the loop tracks now."""
        return self.source.get_source_value(self._source_context).CopyToVector()

    def set_desired(self, q_WD) -> None:
        q = quat.require_unit(np.asarray(q_WD, float), "desired quaternion q_WD")
        previous = self.desired()
        # Keep the sign continuous, so that a new slider value is a small step of q_WD.
        self.source.get_mutable_source_value(self._source_context).SetFromVector(
            -q if q @ previous < 0.0 else q)

    def set_gains(self, Kp: float, K0: float) -> None:
        self.built.set_gains(self.context, Kp=Kp, K0=K0)

    def set_feedback(self, form: FeedbackForm) -> None:
        self.built.set_feedback(self.context, FeedbackForm(form))

    def apply_controls(self) -> bool:
        """Read the sliders; apply what changed since the last read. Returns True if any did."""
        values = self._controls()
        if values == self._read:
            return False
        roll, pitch, yaw, Kp, K0, form = values
        if values[:3] != self._read[:3]:
            self.set_desired(quaternion_from_rpy_deg(roll, pitch, yaw))
        if values[3:5] != self._read[3:5]:
            self.set_gains(Kp, max(K0, 1e-9))
        if values[5] != self._read[5]:
            self.set_feedback(FORMS[int(round(form))])
        self._read = values
        return True

    def stop_requested(self) -> bool:
        return self.meshcat.GetButtonClicks(STOP) > 0

    # ------------------------------------------------------------------ stepping

    def advance(self, dt: float) -> bool:
        """Apply the controls, then simulate ``dt`` more seconds. False once the law failed
        (``message`` says why); the view then stays as it is."""
        if self.message:
            return False
        self.apply_controls()
        try:
            self.simulator.AdvanceTo(self.context.get_time() + dt)
        except (ControlFailure, RuntimeError) as e:
            self.message = stop_message(self.context.get_time(), str(e))
            return False
        finally:  # the ticks so far, folded as simulate folds them (bounded memory)
            self._peaks = fold_health(self._peaks, self.built.health_log.read(self.context), self._inputs)
        return True

    def health(self) -> RunHealth:
        """The run-health record of the view so far (qfb_drake.run.health), as a run's."""
        completed = not self.message
        return health_record(self._peaks, 0, self._inputs, completed, self.message or "completed",
                             self.config.health, self.context.get_time())

    def close(self) -> None:
        self.meshcat.DeleteAddedControls()


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """The configuration flags of ``qfb`` and the live view's own."""
    add_config_arguments(parser)
    if not any(a.dest == "host" for a in parser._actions):
        parser.add_argument("--host", default="localhost",
                            help="meshcat host (default localhost; any other lets whoever reaches "
                                 "it move the sliders and press Stop, with a warning)")
    if not any(a.dest == "port" for a in parser._actions):
        parser.add_argument("--port", type=int, help="meshcat port (default: first free from 7000)")
    parser.add_argument("--step", type=float, default=0.05,
                        help="simulated seconds between reads of the controls (default 0.05)")


def run(args) -> int:
    """Serve the live view until Stop or Ctrl-C; 0 on a normal stop, 2 on a bad configuration."""
    if not (np.isfinite(args.step) and args.step > 0.0):
        print(f"qfb live: --step must be > 0; got {args.step}", file=sys.stderr)
        return 2
    try:
        config = config_from_args(args)
        meshcat = start_view(args.host, args.port, controls=True)  # warns when not loopback
        view = LiveView(config, meshcat)
    except ValueError as e:
        print(f"qfb live: invalid configuration: {e}", file=sys.stderr)
        return 2
    print(f"meshcat: open {meshcat.web_url()} ; sliders under Open Controls; press Stop "
          "(or Escape in the page, or Ctrl-C here) to end", file=sys.stderr)
    # real time unless the configuration asks for another rate (--realtime-rate)
    view.simulator.set_target_realtime_rate(view.config.simulator.target_realtime_rate or 1.0)
    import time

    try:
        while not view.stop_requested():
            if not view.advance(args.step):
                print(f"qfb live: {view.message}; the view stays until Stop", file=sys.stderr)
                while not view.stop_requested():
                    time.sleep(0.1)
                break
    except KeyboardInterrupt:
        pass
    view.close()
    print(f"qfb live: stopped; health: {view.health().summary_line()}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    parser = OneLineErrors(prog="qfb live", description=__doc__.split("\n\n")[0])
    configure_parser(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
