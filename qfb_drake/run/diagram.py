"""build_diagram: plant + scene graph + trajectory + error + law + joint level + logger (+ meshcat).

The parts are built by :mod:`qfb_drake.run.hand_side` (the arm, its hand model and q0, or the
free hand), :mod:`qfb_drake.run.controller` (trajectory, error and law, modular or fused),
:mod:`qfb_drake.run.joint_level` (ideal servos or computed torque, with the hold),
:mod:`qfb_drake.run.health_log` (the control-tick health signals) and
:mod:`qfb_drake.run.telemetry` (the logged columns); this module wires them into one Diagram and
keeps the handles a caller needs (:class:`BuiltDiagram`).

Subsystems are named (``desired_trajectory``, ``hand_kinematics``, ``quaternion_error``,
``resolved_rate`` or ``resolved_acceleration``, ``ideal_rate_servo`` / ``ideal_acceleration_servo``
or ``inverse_dynamics`` (+ ``joint_velocity_servo``), ``control_zoh``, ``telemetry_logger``)
so that ``diagram.GetSubsystemByName`` finds them. ``hand_kinematics`` is a HandKinematics
(``kinematics: plant``) or a ZeroReferenceKinematics built from the plant at q = 0
(``kinematics: zero_reference``); the two have the same ports.

Joint levels:

* kinematic, rate law: ideal rate servos θ̇ = θ̇_C, an Integrator (the paper's experiment). The
  MultibodyPlant is only the kinematic model; it is not a subsystem (no dynamics run).
* kinematic, acceleration law: ideal acceleration servos θ̈ = θ̈_C, a double integrator.
* computed torque: the MultibodyPlant's dynamics, torques from Drake's InverseDynamics
  (Newton–Euler) on the measured state; the acceleration law feeds it θ̈_C, the rate law feeds it
  through :class:`JointVelocityServo`.

With ``arm: free_hand`` there is no arm: a :class:`FreeHand` moves exactly as commanded (J = I),
which is eqs. 21–24 (rate) or 35–36 (acceleration) themselves.

With ``implementation: fused`` (the default) one system, ``fused_resolved_rate`` or
``fused_resolved_acceleration`` (:mod:`qfb_drake.systems.fused_resolved_motion`), replaces
``hand_kinematics``, ``orientation_noise``, ``quaternion_error`` and the law (and, under computed
torque, the joint velocity servo) with the same output ports, so the same columns are logged; at
the kinematic level it holds its command itself (no ``control_zoh``). With a constant desired
orientation it evaluates the same path itself; ``desired_trajectory`` stays for the logs. It
covers every kinematics backend, the free hand and orientation noise; ``implementation:
modular`` builds the readable one-system-per-equation diagram with the same numbers.

:class:`BuiltDiagram` carries typed handles to the systems a caller needs (no lookup by name);
the gains live in the law's Context (:meth:`BuiltDiagram.set_gains`), so one built diagram can
be re-run or steered with other gains.

With ``control_period > 0`` the joint-level command (θ̇_C, θ̈_C or the torque) is sampled and held
(ZeroOrderHold), as a digital controller does; with 0 the control is continuous in time. Under
computed torque ``computed_torque_hold`` chooses what is held: ``torque`` (the inverse dynamics'
output, a realistic digital torque loop) or ``acceleration`` (θ̈_C held, the inverse dynamics
evaluated continuously on the current state; docs/computed_torque_hold.md has the numbers).

With ``limits.enabled`` the law keeps the joints inside the limits of
:mod:`qfb_drake.run.joint_bounds` (a start outside them is refused here, naming the joint), its
``limit_telemetry`` is logged and reaches the health log, and under computed torque the torque
passes a Saturation (``torque_saturation``) at the effort limits before the plant.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from qfb_drake.robot.arms import FREE_HAND, ArmSpec, resolve_arm
from qfb_drake.robot.loading import LoadedArm
from qfb_drake.task.placement import place_task
from qfb_drake.core.choices import JointLevel, Law
from qfb_drake.core.errors import WiringError
from qfb_drake.run.config import SimulationConfig, same_value, validate
from qfb_drake.run.controller import add_controller, law_gains
from qfb_drake.run.hand_side import add_arm, add_free_hand
from qfb_drake.run.joint_level import add_joint_level
from qfb_drake.core.gains import LawGains
from qfb_drake.systems import (
    DesiredTrajectory, FreeHand,
)
from qfb_drake.run.telemetry import WXYZ, XYZ, add_logger, named, run_signals
from qfb_drake.run.health import JointLimits
from qfb_drake.core.limits import JointBounds
from qfb_drake.run.health_log import HealthLog
from qfb_drake.run.health_signals import HealthInputs
from qfb_drake.run.reference import closed_form_reference


@dataclass
class BuiltDiagram:
    """The diagram and typed handles to what a caller needs to initialise, run, steer and read it.

    ``kinematics`` has the hand ports (X_WE, Jv_V_WE_W, …): a HandKinematics, a FreeHand or the
    fused law; ``error`` has QuaternionError's ports (a QuaternionError or the fused law);
    ``servo`` is what holds the joint (or free-hand) state: an Integrator (ideal rate servos),
    a LinearSystem (ideal acceleration servos), the FreeHand, or InverseDynamics (computed
    torque, the state is the plant's); ``zoh`` the ZeroOrderHold of the joint-level command
    (None when continuous or when the fused law holds its own command).
    """

    config: SimulationConfig
    diagram: object
    plant: MultibodyPlant | None  # None for the free hand
    scene_graph: SceneGraph | None
    arm: ArmSpec
    q0: np.ndarray
    q_WD0: np.ndarray
    logger: object
    columns: tuple[str, ...]
    joint_names: tuple[str, ...]
    trajectory: DesiredTrajectory = None
    kinematics: object = None
    error: object = None
    law: object = None
    servo: object = None
    zoh: object = None
    visualizer: object = None
    free_hand: FreeHand | None = None
    X_WE0: RigidTransform = None  # the hand's pose at q0 (the task's anchor)
    loaded_arm: LoadedArm | None = None  # limits, locked joints, load summary (None: free hand)
    health_log: HealthLog | None = None  # the control-rate health signals (qfb_drake.run.health_log)
    joint_limits: JointLimits | None = None  # the plant's limits (None: free hand)
    joint_bounds: JointBounds | None = None  # what the law keeps inside (limits.enabled)
    closed_form_from_config: bool = True  # rule 2's closed form is the config's (no ω_d override)

    def set_gains(self, context, **gains) -> LawGains:
        """Change the law's gains in ``context`` (a root context of ``diagram``); see
        :meth:`qfb_drake.systems.resolved_motion.ResolvedMotionLaw.set_gains`."""
        return self.law.set_gains(self.law.GetMyMutableContextFromRoot(context), **gains)

    def set_task(self, context, q_WD0=None, path_offset=None) -> None:
        """Set the initial desired quaternion and/or an offset (W, m) added to the desired path,
        in ``context``, wherever the desired motion is computed."""
        inline = self.law.evaluates_path
        systems = [self.trajectory] + ([self.law] if inline else [])
        for system in systems:
            system.set_task(system.GetMyMutableContextFromRoot(context), q_WD0, path_offset)

    def reconfigure(self, context, config: SimulationConfig) -> None:
        """Apply to ``context`` what ``config`` changes that lives in the Context: the gains, the
        initial desired orientation (offset axis, angle, flip), the desired path's position
        (position offset) and the health monitor's closed form (it depends on K0, the initial
        error and the duration); ``built.q0`` is read by :func:`qfb_drake.run.simulate.initialize`.
        Everything else must equal what the diagram was built for (ValueError names it)."""
        validate(config)
        context_fields = CONTEXT_FIELDS | {"nullspace_gain", "nullspace_damping"}
        built_for = self.config
        for name in built_for.__dataclass_fields__:
            if name not in context_fields and not same_value(getattr(config, name), getattr(built_for, name)):
                raise ValueError(
                    f"config field '{name}' differs from the built diagram's ({getattr(config, name)!r} "
                    f"vs {getattr(built_for, name)!r}); build a new diagram for it")
        for name in ("nullspace_gain", "nullspace_damping"):
            if getattr(config, name) > 0.0 and getattr(built_for, name) == 0.0:
                raise ValueError(f"config field '{name}': the diagram was built without the "
                                 "null-space term; build a new diagram for it")
        law = self.law
        law.replace_gains(law.GetMyMutableContextFromRoot(context), law_gains(config, law.num_velocities))
        if self.error is not law:
            self.error.set_feedback(self.error.GetMyMutableContextFromRoot(context), config.feedback)
        task, built_task = place_task(self.X_WE0, config), place_task(self.X_WE0, built_for)
        self.set_task(context, task.q_WD0, task.circle.centre - built_task.circle.centre)

    def health_inputs(self, config: SimulationConfig) -> HealthInputs:
        """What :func:`qfb_drake.run.health_signals.fold_health` needs for a run of ``config``
        on this diagram: the plant's limits, rule 5's σ ratio, and rule 2's closed form."""
        reference = closed_form_reference(config) if self.closed_form_from_config else None
        return HealthInputs(self.joint_limits, config.health.min_sigma_ratio, reference,
                            reference is not None)

    def set_feedback(self, context, form) -> None:
        """Switch the feedback form (δq or 2 δη δq) everywhere it is used, in ``context``."""
        for system in {id(self.law): self.law, id(self.error): self.error}.values():
            system.set_feedback(system.GetMyMutableContextFromRoot(context), form)


#: The fields a built diagram takes from its Context (:meth:`BuiltDiagram.reconfigure`) or that
#: only :func:`qfb_drake.run.simulate.simulate` reads; every other field fixes the diagram's structure.
CONTEXT_FIELDS = frozenset({
    "Kp", "K0", "Kv", "Kw", "feedback", "deta_min", "offset_axis", "offset_angle_deg",
    "flip_desired_quaternion", "position_offset", "duration", "simulator", "health",
    "allow_unstable_gains"})


def structure_of(config: SimulationConfig) -> SimulationConfig:
    """``config`` with the :data:`CONTEXT_FIELDS` at their defaults: one diagram built for it
    serves, through :meth:`BuiltDiagram.reconfigure`, every configuration with the same
    structure. (Always reconfiguring from it, the first run included, makes a run's numbers
    independent of which run a reused diagram served before.)"""
    defaults = SimulationConfig()
    return dataclasses.replace(config, **{name: getattr(defaults, name) for name in CONTEXT_FIELDS})


def check_wiring(builder) -> None:
    """Every input port of the loop's systems in ``builder`` is connected (or exported); else a
    :class:`~qfb_drake.core.errors.WiringError` naming it, before any run (so that a RuntimeError
    during a run is Drake's simulation failure, :func:`~qfb_drake.core.errors.is_simulation_failure`).
    The plant's and the scene graph's inputs are optional by design (applied forces, deformable
    configurations) and are not checked."""
    for system in builder.GetSystems():
        if isinstance(system, (MultibodyPlant, SceneGraph)):
            continue
        for i in range(system.num_input_ports()):
            port = system.get_input_port(i)
            if not builder.IsConnectedOrExported(port):
                raise WiringError(f"input port '{port.get_name()}' of system '{system.get_name()}' "
                                  "is not connected")


def _add_view(builder, meshcat, config: SimulationConfig, hand, trajectory, error, q_WD_source,
              replay_duration):
    """Meshcat: the arm (MeshcatVisualizer) and the task overlays
    (:mod:`qfb_drake.systems.task_overlay`); returns the visualizer."""
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

    from qfb_drake.systems.task_overlay import add_task_overlay

    params = MeshcatVisualizerParams()
    params.publish_period = max(config.log_period, 1.0 / 32.0)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, hand.scene_graph, meshcat, params)
    add_task_overlay(
        builder, meshcat, hand.kinematics.GetOutputPort("X_WE"), q_WD_source,
        trajectory.GetOutputPort("X_WE_desired"), error.GetOutputPort("dq_W"), config.visual,
        params.publish_period, replay_duration, path_source=trajectory)
    return visualizer


def build_diagram(config: SimulationConfig, meshcat=None, path=None, angular_velocity=None,
                  desired_orientation=None) -> BuiltDiagram:
    """Assemble the closed loop described by ``config`` (validated first).

    ``path`` (a :mod:`qfb_drake.task.paths` callable) and ``angular_velocity`` (``t -> (w, ẇ)``)
    override the configuration's circle and constant ω_d, for users with their own trajectories.
    ``desired_orientation``: a System with one output, q_WD (4), used instead of eq. 23's
    orientation (the live view's sliders).
    ``meshcat``: a ``pydrake.geometry.Meshcat`` to draw into, or None (the free hand has no
    geometry and ignores it); the task overlays (:mod:`qfb_drake.systems.task_overlay`) are drawn with the arm.
    """
    validate(config)
    arm = resolve_arm(config.arm)
    builder = DiagramBuilder()
    needs_velocity = config.joint_level == JointLevel.COMPUTED_TORQUE or config.law == Law.ACCELERATION
    free = arm is FREE_HAND
    hand = add_free_hand(builder, config) if free else add_arm(builder, config, arm, needs_velocity)
    q_WD_source = None
    if desired_orientation is not None:
        q_WD_source = builder.AddSystem(desired_orientation).get_output_port()
    q_WD0, trajectory, error, law = add_controller(
        builder, config, hand, path, angular_velocity, needs_velocity, q_WD_source)
    if q_WD_source is None:
        q_WD_source = trajectory.GetOutputPort("quaternion_desired")
    if free:
        command = "desired_acceleration" if config.law == Law.ACCELERATION else "velocity_command"
        # The free hand samples the command at each period and steps exactly over it: no hold.
        builder.Connect(law.GetOutputPort(command), hand.free_hand.get_input_port())
        servo, state_port, zoh = hand.free_hand, hand.free_hand.GetOutputPort("state"), None
        state_columns = named("hand_p", XYZ) + named("hand_q", WXYZ) + (
            named("hand_w", XYZ) + named("hand_v", XYZ) if needs_velocity else ())
    else:
        servo, state_port, zoh = add_joint_level(builder, config, hand, law)
        state_columns = named("q", hand.joint_names) + named("v", hand.joint_names)
    limits = hand.limits
    limit_port = law.GetOutputPort("limit_telemetry") if law.HasOutputPort("limit_telemetry") else None
    health_log = HealthLog(  # the per-tick health signals (qfb_drake.run.health_log)
        builder, config.control_period, law.health_signals(error),
        estimated_state=None if free else state_port,
        generalized_force=servo.get_output_port_generalized_force()
        if config.joint_level == JointLevel.COMPUTED_TORQUE else None,
        num_positions=0 if free else hand.plant.num_positions(), limit_telemetry=limit_port)

    kinematics = hand.kinematics
    logger, columns = add_logger(builder, run_signals(
        error, law, kinematics, trajectory, q_WD_source, state_port, state_columns, needs_velocity,
        limit_port),
        config.log_period)
    visualizer = None
    if meshcat is not None and not free:
        visualizer = _add_view(builder, meshcat, config, hand, trajectory, error, q_WD_source,
                               replay_duration=None if desired_orientation is not None else config.duration)

    check_wiring(builder)
    diagram = builder.Build()
    diagram.set_name("qfb_closed_loop")
    return BuiltDiagram(
        config=config, diagram=diagram, plant=hand.plant, scene_graph=hand.scene_graph, arm=arm,
        q0=hand.q0, q_WD0=q_WD0, logger=logger, columns=columns, joint_names=hand.joint_names,
        trajectory=trajectory, kinematics=kinematics, error=error, law=law, servo=servo, zoh=zoh,
        visualizer=visualizer, free_hand=hand.free_hand, X_WE0=hand.X_WE0,
        loaded_arm=hand.loaded, health_log=health_log, joint_limits=limits, joint_bounds=hand.bounds,
        closed_form_from_config=angular_velocity is None and desired_orientation is None,
    )
