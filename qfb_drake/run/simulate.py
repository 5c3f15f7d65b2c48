"""simulate: run one configuration and return the logged signals as arrays.

A run that goes wrong (a singular Jacobian, a NaN in the state) stops with a message in
``SimulationResult.message`` and keeps everything logged up to that point.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, InitializeParams, Simulator

from qfb_drake.core.choices import JointLevel, Law
from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.config_checks import discrete_gain_problems
from qfb_drake.core.errors import ControlFailure
from qfb_drake.core.errors import is_simulation_failure
from qfb_drake.run.controller import inverse_settings
from qfb_drake.run.diagram import BuiltDiagram, build_diagram
from qfb_drake.run.health import RunHealth, integrator_statistics, stop_message
from qfb_drake.run.health_signals import HealthPeaks, fold_health, health_record
from qfb_drake.core import limits
from qfb_drake.core.inverse import solve_resolved
from qfb_drake.run.telemetry import derived_columns

#: Columns every log file starts with, in this order (then the joint positions, then the rest).
LEADING_COLUMNS = (
    "t", "dq_norm", "deta", "dq_W_x", "dq_W_y", "dq_W_z", "phi", "V", "e_p_x", "e_p_y", "e_p_z",
    "roll_err", "pitch_err", "yaw_err", "K0_used",
)


@dataclass
class SimulationResult:
    """What a run logged. ``columns[name]`` is a 1-D array over the samples ``columns['t']``."""

    config: SimulationConfig
    columns: dict[str, np.ndarray]
    joint_names: tuple[str, ...]
    completed: bool
    message: str
    wall_time: float
    simulated_time: float
    q_WD0: np.ndarray
    extras: dict = field(default_factory=dict)
    health: RunHealth | None = None  # the per-tick health record (qfb_drake.run.health)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def ordered_names(self) -> list[str]:
        """Column names: the required leading ones, the joint positions, then the others."""
        joints = [f"q_{n}" for n in self.joint_names]
        first = list(LEADING_COLUMNS) + joints
        return first + sorted(set(self.columns) - set(first))

    def vectors(self, prefix: str, suffixes=("x", "y", "z")) -> np.ndarray:
        """Stack ``prefix_<suffix>`` columns into an (N, len(suffixes)) array."""
        return np.stack([self.columns[f"{prefix}_{s}"] for s in suffixes], axis=1)

    def joint_positions(self) -> np.ndarray:
        return np.stack([self.columns[f"q_{n}"] for n in self.joint_names], axis=1)


#: Control ticks per chunk of a run at most: the health signals logged every tick are folded
#: and cleared after each chunk (:mod:`qfb_drake.run.health_log`), so memory stays bounded.
MAX_CHUNK_TICKS = 20_000


class Progress:
    """Progress lines on stderr: a bar redrawn in place on a terminal, one line per report in
    log files and CI."""

    def __init__(self, duration: float, enabled: bool):
        self.duration, self.enabled = duration, enabled
        self._start = time.perf_counter()

    def report(self, t: float, last: bool = False) -> None:
        if not self.enabled:
            return
        tty = sys.stderr.isatty()
        fraction = min(t / self.duration, 1.0) if self.duration > 0 else 1.0
        bar = "#" * int(30 * fraction)
        elapsed = time.perf_counter() - self._start
        end = "\n" if last or not tty else "\r"
        sys.stderr.write(f"[{bar:<30}] {100 * fraction:5.1f}%  t = {t:7.2f} s  wall {elapsed:6.1f} s{end}")
        sys.stderr.flush()


def chunk_ends(config: SimulationConfig) -> list[float]:
    """Where a run of ``config`` stops to fold its health: about 20 equal chunks of the
    duration (5 when stderr is not a terminal's), each at most :data:`MAX_CHUNK_TICKS` control
    ticks, ending on the tick grid so that the integration is that of one AdvanceTo."""
    period = config.control_period or 1e-3
    ticks = max(1, round(config.duration / period))
    pieces = 20 if sys.stderr.isatty() else 5
    per_chunk = max(1, min(MAX_CHUNK_TICKS, -(-ticks // pieces)))
    ends = [k * period for k in range(per_chunk, ticks, per_chunk)]
    return [t for t in ends if t < config.duration] + [config.duration]


def initialize(built: BuiltDiagram, context) -> None:
    """Set q(0), v(0) and the held commands in ``context`` (a root context of ``built.diagram``)
    and run the initialization events once. Call :meth:`Simulator.Initialize` afterwards with
    ``InitializeParams(suppress_initialization_events=True)`` (as :func:`simulate` does)."""
    config, plant, diagram = built.config, built.plant, built.diagram
    servo, law = built.servo, built.law
    dynamic = config.joint_level == JointLevel.COMPUTED_TORQUE

    def set_state(q, v):
        if built.free_hand is not None:
            hand_context = servo.GetMyMutableContextFromRoot(context)
            servo.set_default_state(hand_context)
            if config.law == Law.ACCELERATION:
                servo.set_twist(hand_context, v)
        elif dynamic:
            plant_context = plant.GetMyMutableContextFromRoot(context)
            plant.SetPositions(plant_context, q)
            plant.SetVelocities(plant_context, v)
        elif config.law == Law.RATE:
            servo.set_integral_value(servo.GetMyMutableContextFromRoot(context), q)
        else:
            servo.GetMyMutableContextFromRoot(context).SetContinuousState(np.concatenate((q, v)))

    nv = law.num_velocities
    set_state(built.q0, np.zeros(nv))
    # The sign memory's h(0) and the trajectory's anchor come from initialization events: run
    # them now (once) so that v(0) and the held commands below are computed with them.
    diagram.ExecuteInitializationEvents(context)
    if not config.start_at_rest and (dynamic or config.law == Law.ACCELERATION):
        law_context = law.GetMyContextFromRoot(context)
        if config.law == Law.RATE:
            v0 = law.GetOutputPort("velocity_command").Eval(law_context)
        else:  # move with the desired twist: J⁺ V_d(0)
            kinematics = built.kinematics
            J = kinematics.GetOutputPort("Jv_V_WE_W").Eval(kinematics.GetMyContextFromRoot(context))
            trajectory = built.trajectory
            V_d = trajectory.GetOutputPort("V_WE_desired").Eval(trajectory.GetMyContextFromRoot(context))
            v0 = solve_resolved(J, V_d, inverse_settings(config))
            if built.joint_bounds is not None:  # start inside the limits: v(0) scaled into them
                v0 = limits.start_velocity(v0, built.q0, built.joint_bounds)
        set_state(built.q0, v0)
    law.hold_current_command(law.GetMyMutableContextFromRoot(context))
    if built.zoh is not None:
        zoh_context = built.zoh.GetMyMutableContextFromRoot(context)
        built.zoh.SetVectorState(zoh_context, built.zoh.get_input_port().Eval(zoh_context))


def _loading_warnings(built: BuiltDiagram) -> tuple[str, ...]:
    """The model loader's warnings for the health record (none for the free hand)."""
    return tuple(built.loaded_arm.summary.warnings) if built.loaded_arm is not None else ()


def found_start(config: SimulationConfig, built: BuiltDiagram) -> dict | None:
    """``{joint: angle}`` of the start a run found (a model with neither a configured nor a
    registered q0: :func:`qfb_drake.task.start_pose.start_pose_for`), else None."""
    if built.plant is None or len(config.q0) or built.arm.q0:
        return None
    plant = built.plant
    return {name: float(built.q0[plant.GetJointByName(name).position_start()])
            for name in built.joint_names}


def make_simulator(diagram, config: SimulationConfig) -> Simulator:
    """A Simulator of ``diagram`` with ``config.simulator`` applied (ApplySimulatorConfig).

    ApplySimulatorConfig replaces the integrator, whose first step size target is then unset
    (RK3 would start from max_step_size/10): the Simulator's own default start (1e-4 s) is kept,
    so that the default SimulatorConfig integrates exactly as Simulator's defaults do (capped at
    ``max_step_size``, which Drake requires)."""
    simulator = Simulator(diagram)
    initial_step = simulator.get_integrator().get_initial_step_size_target()
    ApplySimulatorConfig(config.simulator, simulator)
    integrator = simulator.get_mutable_integrator()
    if not integrator.get_fixed_step_mode():  # an error-controlled integrator
        integrator.request_initial_step_size_target(min(initial_step, config.simulator.max_step_size))
    return simulator


def _advance(simulator, built: BuiltDiagram, config: SimulationConfig, inputs, record: bool,
             progress: bool, unstable=()):
    """Initialise and run to the duration chunk by chunk (:func:`chunk_ends`), folding the
    health signals after each; a run that goes wrong (:func:`is_simulation_failure`) stops
    with its message, led by ``unstable`` (the discrete-gain problems the configuration allowed:
    the cause, before what the law or Drake met). Returns ``(completed, message, health peaks)``."""
    context = simulator.get_mutable_context()
    peaks = HealthPeaks.start(1, len(inputs.limits.names) if inputs.limits else 0, inputs.reference)
    report = Progress(config.duration, progress)
    completed, message = True, "completed"
    try:
        initialize(built, context)
        if record and built.visualizer is not None:
            built.visualizer.StartRecording()
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        report.report(0.0)
        for end in chunk_ends(config):
            simulator.AdvanceTo(end)
            peaks = fold_health(peaks, built.health_log.read(context), inputs)
            report.report(end, last=end == config.duration)
    except RuntimeError as e:  # ControlFailure is a RuntimeError too
        if not is_simulation_failure(e):
            raise
        detail = str(e) if isinstance(e, ControlFailure) else f"{type(e).__name__}: {e}"
        completed, message = False, stop_message(context.get_time(), detail, unstable)
    peaks = fold_health(peaks, built.health_log.read(context), inputs)  # ticks before a stop
    return completed, message, peaks


def simulate(
    config: SimulationConfig,
    meshcat=None,
    record: bool = False,
    progress: bool = False,
    realtime_rate: float | None = None,
    path=None,
    angular_velocity=None,
    built: BuiltDiagram | None = None,
) -> SimulationResult:
    """Build and run ``config``; return the logs (also when the run stops early).

    ``meshcat``: draw into this ``pydrake.geometry.Meshcat``; ``record``: keep a replay of the
    run in it (``meshcat.StaticHtml()`` then holds the animation). ``realtime_rate``: None runs
    at ``config.simulator.target_realtime_rate``. ``path``/``angular_velocity``
    override the configured trajectory (see :func:`qfb_drake.run.diagram.build_diagram`).
    ``built``: run on this already built diagram instead (a sweep reuses one per worker): what
    ``config`` changes must live in the Context (:meth:`BuiltDiagram.reconfigure`).
    """
    if built is None:
        built = build_diagram(config, meshcat=meshcat, path=path, angular_velocity=angular_velocity)
    simulator = make_simulator(built.diagram, config)
    if realtime_rate is not None:
        simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    if built.config is not config:
        built.reconfigure(context, config)
    inputs = built.health_inputs(config)
    unstable = discrete_gain_problems(config)  # allowed by allow_unstable_gains
    start = time.perf_counter()
    completed, message, peaks = _advance(simulator, built, config, inputs, record, progress, unstable)
    wall_time = time.perf_counter() - start
    if record and built.visualizer is not None:
        built.visualizer.StopRecording()
        built.visualizer.PublishRecording()
    health = health_record(peaks, 0, inputs, completed, message, config.health, context.get_time(),
                           integrator_statistics(simulator), _loading_warnings(built),
                           gain_warnings=unstable)
    log = built.logger.FindLog(context)
    raw = dict(zip(built.columns, log.data()))
    raw["t"] = log.sample_times().copy()
    columns = {**raw, **derived_columns(raw, config)} if len(raw["t"]) else raw
    extras = {"arm_url": built.arm.url}
    start = found_start(config, built)
    if start is not None:  # written to run.yaml and printed: a rerun needs no search
        config = dataclasses.replace(config, q0=start)
        extras["q0_found"] = ", ".join(f"{k}={v:.6g}" for k, v in start.items())
    return SimulationResult(
        config=config, columns=columns, joint_names=built.joint_names, completed=completed,
        message=message, wall_time=wall_time, simulated_time=context.get_time(),
        q_WD0=built.trajectory.task(built.trajectory.GetMyContextFromRoot(context))[0].copy(),
        extras=extras, health=health,
    )
