"""build_diagram: plant + scene graph + trajectory + error + law + joint level + logger (+ meshcat).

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
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.math import RigidTransform
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    Demultiplexer, Integrator, LinearSystem, Multiplexer, Saturation, ZeroOrderHold,
)
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from qfb_drake.robot.arms import FREE_HAND, ArmSpec, load_arm, resolve_arm
from qfb_drake.robot.loading import LoadedArm, LoadOptions
from qfb_drake.robot.joint_positions import configured_q0
from qfb_drake.robot import zero_reference
from qfb_drake.task.placement import place_task
from qfb_drake.core.choices import HeldSignal, Implementation, JointLevel, KinematicsBackend, Law
from qfb_drake.run.config import SimulationConfig, validate
from qfb_drake.core.gains import LawGains
from qfb_drake.robot.hand_models import IdealHand, PlantHand, ZeroReferenceHand
from qfb_drake.core.inverse import TELEMETRY, InverseSettings, JointRanges
from qfb_drake.core.choices import InverseKind
from qfb_drake.systems import (
    DesiredTrajectory, FreeHand, FusedResolvedAcceleration, FusedResolvedRate, HandKinematics,
    JointVelocityServo, OrientationNoise, QuaternionError, ResolvedAccelerationController,
    ResolvedRateController, constant_angular_velocity,
)
from qfb_drake.systems.orientation_noise import NoiseSequence
from qfb_drake.run.telemetry import WXYZ, XYZ, add_logger, named, signal
from qfb_drake.run.health import JointLimits
from qfb_drake.run.joint_bounds import arm_limits, check_start, law_bounds
from qfb_drake.core.limits import LIMIT_TELEMETRY, JointBounds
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
            if name not in context_fields and not _same(getattr(config, name), getattr(built_for, name)):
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
    "flip_desired_quaternion", "position_offset", "duration", "simulator", "health"})


def structure_of(config: SimulationConfig) -> SimulationConfig:
    """``config`` with the :data:`CONTEXT_FIELDS` at their defaults: one diagram built for it
    serves, through :meth:`BuiltDiagram.reconfigure`, every configuration with the same
    structure. (Always reconfiguring from it, the first run included, makes a run's numbers
    independent of which run a reused diagram served before.)"""
    defaults = SimulationConfig()
    return dataclasses.replace(config, **{name: getattr(defaults, name) for name in CONTEXT_FIELDS})


def _same(a, b) -> bool:
    """Field equality that also holds for numpy arrays (gains, vectors)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    return a == b


def _resolve_q0(plant: MultibodyPlant, config: SimulationConfig, arm: ArmSpec,
                loaded: LoadedArm) -> np.ndarray:
    """q(0) of the controlled joints: :func:`qfb_drake.robot.joint_positions.configured_q0`, or,
    for a model with neither a configured nor a registered start, one found along the whole
    task by :func:`qfb_drake.task.start_pose.start_pose_for` (Drake's InverseKinematics)."""
    q0 = configured_q0(plant, config.q0, arm, loaded)
    if q0 is not None:
        return q0
    from qfb_drake.task.start_pose import start_pose_for

    frame_E = plant.GetFrameByName(loaded.ee_frame, loaded.model)
    return np.asarray(start_pose_for(config, plant, frame_E), dtype=float)


def _hand_pose(plant, frame_E, q0: np.ndarray):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    return plant.CalcRelativeTransform(context, plant.world_frame(), frame_E)


@dataclass
class _Hand:
    """The moving side of the loop: an arm model with its hand model, or a FreeHand."""

    model: object  # a qfb_drake.robot.hand_models model (PlantHand, ZeroReferenceHand, IdealHand)
    nv: int
    X_WE0: RigidTransform
    plant: object = None
    scene_graph: object = None
    q0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_names: tuple[str, ...] = ()
    frame_E: object = None
    free_hand: FreeHand | None = None
    kinematics: object = None  # the system with the hand ports (set by _add_controller)
    loaded: LoadedArm | None = None  # what loading the arm kept, locked and skipped
    limits: JointLimits | None = None  # the arm's limits with the configured ones over them
    bounds: JointBounds | None = None  # what the law keeps inside (limits.enabled)


def _add_arm(builder, config: SimulationConfig, arm: ArmSpec, needs_velocity: bool) -> _Hand:
    """Plant (a subsystem only under computed torque), scene graph and the hand model.

    The arm is loaded as published (:mod:`qfb_drake.robot.loading`): the plant holds only the
    joints on the chain from the root to the EE frame, each with an actuator, in chain order.
    """
    if config.joint_level == JointLevel.COMPUTED_TORQUE:
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    else:
        scene_graph = builder.AddSystem(SceneGraph())
        plant = MultibodyPlant(time_step=0.0)
        plant.RegisterAsSourceForSceneGraph(scene_graph)
    loaded = load_arm(plant, arm.url, LoadOptions.from_config(config, arm.ee_frame))
    plant.Finalize()
    plant.set_name("plant")
    loaded.check_finalized(plant)
    nq, nv = plant.num_positions(), plant.num_velocities()
    if nq != nv:
        raise ValueError(f"arm {arm.url}: only revolute/prismatic chains are supported (nq == nv); got nq={nq}, nv={nv}")
    frame_E = plant.GetFrameByName(loaded.ee_frame, loaded.model)
    q0 = _resolve_q0(plant, config, arm, loaded)
    limits = arm_limits(config, plant)
    bounds = law_bounds(config, plant, limits)
    check_start(q0, bounds, limits)
    return _Hand(_hand_model(config, plant, frame_E, arm), nv, _hand_pose(plant, frame_E, q0), plant,
                 scene_graph, q0, loaded.joint_names, frame_E, loaded=loaded, limits=limits,
                 bounds=bounds)


def _hand_model(config: SimulationConfig, plant, frame_E, arm: ArmSpec):
    """The kinematics backend: the plant's, or the zero-reference description read off it."""
    if config.kinematics == KinematicsBackend.ZERO_REFERENCE:  # same sample, from the axes at q = 0
        try:
            return ZeroReferenceHand(zero_reference.from_plant(plant, frame_E, arm.name))
        except ValueError as e:
            raise ValueError(f"config field 'kinematics': {e}") from None
    return PlantHand(plant, frame_E)


def _add_free_hand(builder, config: SimulationConfig) -> _Hand:
    """A FreeHand starting at the world origin, aligned with W."""
    if config.joint_level == JointLevel.COMPUTED_TORQUE:
        raise ValueError("config field 'joint_level': the free hand has no dynamics; use kinematic")
    hand = builder.AddSystem(FreeHand(RigidTransform(), second_order=config.law == Law.ACCELERATION,
                                      period=config.control_period))
    hand.set_name("free_hand")
    return _Hand(IdealHand(), 6, RigidTransform(), free_hand=hand)


def law_gains(config: SimulationConfig, num_velocities: int) -> LawGains:
    """The law's gains from the configuration (checked; ValueError names the field). The
    null-space terms apply to redundant arms only (n > 6: a 6 × 6 J of full rank has no null
    space), so they are 0 otherwise, in every implementation."""
    acceleration = config.law == Law.ACCELERATION
    redundant = num_velocities > 6
    try:
        return LawGains.make(
            Kp=config.Kp, K0=config.resolved_K0(), Kv=config.Kv, Kw=config.Kw,
            feedback=config.feedback, deta_min=config.deta_min,
            nullspace_gain=config.nullspace_gain if redundant else 0.0,
            nullspace_damping=config.nullspace_damping if redundant else 0.0,
            scalar_K0=acceleration)
    except ValueError as e:
        raise ValueError(f"config field: {e}") from None


def inverse_settings(config: SimulationConfig) -> InverseSettings:
    return InverseSettings(damped=config.inverse == InverseKind.DAMPED,
                           singular_tolerance=config.singular_tolerance,
                           damping_threshold=config.damping_threshold,
                           damping_max=config.damping_max)


def _joint_ranges(config: SimulationConfig, hand: _Hand):
    """Joint ranges for Liégeois's null-space term (rate law, n > 6, a null-space gain)."""
    if config.law != Law.RATE or config.nullspace_gain <= 0.0 or hand.nv <= 6 or hand.plant is None:
        return None
    return JointRanges(np.asarray(hand.plant.GetPositionLowerLimits()),
                       np.asarray(hand.plant.GetPositionUpperLimits()))


def _track_switches(config: SimulationConfig) -> bool:
    """Count sign switches under ``shortest`` only where they can happen: under noise."""
    return config.orientation_noise_deg > 0.0


def _add_controller(builder, config, hand: _Hand, path, angular_velocity, needs_velocity: bool,
                    q_WD_source=None):
    """Trajectory (eq. 23), quaternion error (eqs. 13/27/30) and the law (eq. 20 or 34), wired.

    ``q_WD_source``: an output port giving q_WD in place of the trajectory's.
    """
    task = place_task(hand.X_WE0, config)  # the task in W, anchored at the hand (task_frame)
    q_WD0, circle, w_d = task.q_WD0, task.circle, task.w_WD_W
    period = config.control_period
    if angular_velocity is None and np.any(w_d != 0.0):
        angular_velocity = constant_angular_velocity(w_d)
    trajectory = builder.AddSystem(
        DesiredTrajectory(path or circle, q_WD0, angular_velocity, period=period or 1e-3)
    )
    trajectory.set_name("desired_trajectory")
    if config.implementation == Implementation.FUSED:
        # A constant desired orientation: the law calls the same path itself (the trajectory
        # system stays for the logs); a rotating one, or one from q_WD_source, comes through
        # the ports.
        ports = angular_velocity is not None or q_WD_source is not None
        inline = (None, None) if ports else (path or circle, q_WD0)
        law = _add_fused_law(builder, config, hand, needs_velocity, *inline)
        if ports:
            for name in ("X_WE_desired", "quaternion_desired", "V_WE_desired") + (
                    ("A_WE_desired",) if needs_velocity else ()):
                source = trajectory.GetOutputPort(name)
                if name == "quaternion_desired" and q_WD_source is not None:
                    source = q_WD_source
                builder.Connect(source, law.GetInputPort(name))
        return q_WD0, trajectory, law, law
    if hand.free_hand is not None:
        hand.kinematics = hand.free_hand
    else:
        hand.kinematics = builder.AddSystem(
            HandKinematics(None, None, with_velocity=needs_velocity, model=hand.model))
        hand.kinematics.set_name("hand_kinematics")
    error = builder.AddSystem(QuaternionError(
        config.feedback, config.sign_policy, config.hysteresis, update_period=period,
        track_switches=_track_switches(config)))
    error.set_name("quaternion_error")
    gains = law_gains(config, hand.nv)
    common = dict(inverse=inverse_settings(config), update_period=period)
    if config.law == Law.RATE:
        ranges = _joint_ranges(config, hand)
        law = ResolvedRateController(hand.nv, gains, joint_ranges=ranges, limits=hand.bounds, **common)
        law.set_name("resolved_rate")
    else:
        law = ResolvedAccelerationController(hand.nv, gains, num_positions=hand.model.num_positions,
                                             limits=hand.bounds, **common)
        law.set_name("resolved_acceleration")
    builder.AddSystem(law)

    connect = builder.Connect
    kinematics = hand.kinematics
    if config.orientation_noise_deg > 0.0:
        noise = builder.AddSystem(OrientationNoise(
            np.radians(config.orientation_noise_deg), period or 1e-3, config.noise_seed))
        noise.set_name("orientation_noise")
        connect(kinematics.GetOutputPort("X_WE"), noise.get_input_port())
        connect(noise.get_output_port(), error.GetInputPort("X_WE"))
    else:
        connect(kinematics.GetOutputPort("X_WE"), error.GetInputPort("X_WE"))
    if q_WD_source is None:
        q_WD_source = trajectory.GetOutputPort("quaternion_desired")
    connect(q_WD_source, error.GetInputPort("quaternion_desired"))
    for name in ("X_WE", "Jv_V_WE_W") + (("V_WE_W", "AsBias_WE_W") if needs_velocity else ()):
        connect(kinematics.GetOutputPort(name), law.GetInputPort(name))
    for name in ("X_WE_desired", "V_WE_desired", "A_WE_desired"):
        if name != "A_WE_desired" or needs_velocity:
            connect(trajectory.GetOutputPort(name), law.GetInputPort(name))
    for name in ("e0_W", "deta", "dq_W"):
        connect(error.GetOutputPort(name), law.GetInputPort(name))
    return q_WD0, trajectory, error, law


def _add_fused_law(builder, config, hand: _Hand, needs_velocity: bool, path, q_WD):
    """One system for kinematics (+ noise) + error + law; it also stands in as ``hand.kinematics``
    (for the free hand the FreeHand keeps that role and the law reads its state).

    Its ports carry the modular systems' names, so the joint level and the logger connect to it
    as to HandKinematics, QuaternionError and the law. Under computed torque the rate law also
    computes the joint velocity servo (its ``desired_acceleration``); at the kinematic level it
    holds its own command (``<command>_held``, no ZeroOrderHold) when the control is sampled.
    """
    dynamic = config.joint_level == JointLevel.COMPUTED_TORQUE
    noise = None
    if config.orientation_noise_deg > 0.0:
        noise = NoiseSequence(np.radians(config.orientation_noise_deg), config.control_period or 1e-3,
                              config.noise_seed)
    common = dict(sign_policy=config.sign_policy, hysteresis=config.hysteresis,
                  update_period=config.control_period, inverse=inverse_settings(config),
                  path=path, q_WD=q_WD, noise=noise, track_switches=_track_switches(config),
                  hold_command=not dynamic and config.control_period > 0.0, limits=hand.bounds)
    gains = law_gains(config, hand.nv)
    if config.law == Law.RATE:
        law = FusedResolvedRate(hand.model, needs_velocity, gains,
                                Kv_joint=config.Kv_joint if dynamic else None,
                                joint_ranges=_joint_ranges(config, hand), **common)
        law.set_name("fused_resolved_rate")
    else:
        law = FusedResolvedAcceleration(hand.model, gains, **common)
        law.set_name("fused_resolved_acceleration")
    builder.AddSystem(law)
    if hand.free_hand is not None:
        state = hand.free_hand.GetOutputPort("state")
        builder.Connect(state, law.get_input_port(0))
        hand.kinematics = hand.free_hand
    else:
        hand.kinematics = law
    return law


def _held(builder, port, period: float, law):
    """``(held port, zoh)``: the port sampled every control period and held (the law's own held
    command if it holds one, :meth:`~qfb_drake.systems.law_base.LawSystem.held_command`, else a
    new ZeroOrderHold), or the port itself if continuous."""
    if period == 0.0:
        return port, None
    held = law.held_command(port.get_name()) if port.get_system() is law else None
    if held is not None:
        return held, None
    zoh = builder.AddSystem(ZeroOrderHold(period, port.size()))
    zoh.set_name("control_zoh")
    builder.Connect(port, zoh.get_input_port())
    return zoh.get_output_port(), zoh


def _connect_nullspace_inputs(builder, law, position_port, state_port) -> None:
    """The joint inputs of the law's null-space terms, if it has any
    (:meth:`~qfb_drake.systems.law_base.LawSystem.nullspace_inputs`)."""
    for port in law.nullspace_inputs():
        builder.Connect(position_port if port.get_name() == "position" else state_port, port)


def _add_joint_level(builder, config, hand: _Hand, law):
    """Ideal servos or computed torque for an arm; returns (servo, state port, zoh)."""
    connect = builder.Connect
    plant, kinematics, nv = hand.plant, hand.kinematics, hand.nv
    period = config.control_period
    if config.joint_level == JointLevel.COMPUTED_TORQUE:
        inverse_dynamics = builder.AddSystem(
            InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics)
        )
        inverse_dynamics.set_name("inverse_dynamics")
        state_port = plant.get_state_output_port()
        connect(state_port, kinematics.GetInputPort("estimated_state"))
        connect(state_port, inverse_dynamics.get_input_port_estimated_state())
        if any(port.get_name() == "position" for port in law.nullspace_inputs()):
            split = builder.AddSystem(Demultiplexer([plant.num_positions(), nv]))
            split.set_name("state_split")
            connect(state_port, split.get_input_port())
            _connect_nullspace_inputs(builder, law, split.get_output_port(0), state_port)
        else:
            _connect_nullspace_inputs(builder, law, None, state_port)
        if config.law == Law.RATE and not law.HasOutputPort("desired_acceleration"):
            velocity_servo = builder.AddSystem(JointVelocityServo(nv, nv, config.Kv_joint))
            velocity_servo.set_name("joint_velocity_servo")
            connect(state_port, velocity_servo.GetInputPort("estimated_state"))
            for name in ("velocity_command", "acceleration_feedforward"):
                connect(law.GetOutputPort(name), velocity_servo.GetInputPort(name))
            acceleration = velocity_servo.GetOutputPort("desired_acceleration")
        else:
            acceleration = law.GetOutputPort("desired_acceleration")
        # computed_torque_hold: hold the torque (a digital torque loop), or hold θ̈_C and let the
        # inverse dynamics act on the current state (the paper's idealised loop at a fixed rate).
        hold_acceleration = config.computed_torque_hold == HeldSignal.ACCELERATION
        acceleration, zoh = _held(builder, acceleration, period, law) if hold_acceleration else (acceleration, None)
        connect(acceleration, inverse_dynamics.get_input_port_desired_acceleration())
        B = plant.MakeActuationMatrix()
        if B.shape != (nv, nv) or not np.array_equal(B, np.eye(nv)):
            raise ValueError(
                f"arm model: computed torque needs one actuator per joint, declared in joint "
                f"order (actuation matrix = identity); got a {B.shape} actuation matrix"
            )
        torque = inverse_dynamics.get_output_port_generalized_force()
        if not hold_acceleration:
            torque, zoh = _held(builder, torque, period, law)
        if hand.bounds is not None:  # the limits' torque saturation (the health log sees τ before it)
            saturation = builder.AddSystem(Saturation(-hand.limits.effort, hand.limits.effort))
            saturation.set_name("torque_saturation")
            connect(torque, saturation.get_input_port())
            torque = saturation.get_output_port()
        connect(torque, plant.get_actuation_input_port())
        return inverse_dynamics, state_port, zoh
    if config.law == Law.RATE:
        servo = builder.AddSystem(Integrator(nv))
        servo.set_name("ideal_rate_servo")
        rate, zoh = _held(builder, law.GetOutputPort("velocity_command"), period, law)
        connect(rate, servo.get_input_port())
        position_port = servo.get_output_port()
        connect(position_port, kinematics.GetInputPort("position"))
        mux = builder.AddSystem(Multiplexer([nv, nv]))
        mux.set_name("ideal_servo_state")
        connect(position_port, mux.get_input_port(0))
        connect(rate, mux.get_input_port(1))
        state_port = mux.get_output_port()
        _connect_nullspace_inputs(builder, law, position_port, None)
    else:
        zero, eye = np.zeros((nv, nv)), np.eye(nv)
        servo = builder.AddSystem(
            LinearSystem(np.block([[zero, eye], [zero, zero]]), np.vstack([zero, eye]),
                         np.eye(2 * nv), np.zeros((2 * nv, nv)))
        )
        servo.set_name("ideal_acceleration_servo")
        acceleration, zoh = _held(builder, law.GetOutputPort("desired_acceleration"), period, law)
        connect(acceleration, servo.get_input_port())
        state_port = servo.get_output_port()
        connect(state_port, kinematics.GetInputPort("estimated_state"))
        _connect_nullspace_inputs(builder, law, None, state_port)
        position_port = None
    # Draw the kinematic model's configuration (the plant is not a subsystem here).
    to_pose = builder.AddSystem(
        MultibodyPositionToGeometryPose(plant, input_multibody_state=position_port is None)
    )
    to_pose.set_name("position_to_geometry_pose")
    connect(position_port if position_port is not None else state_port, to_pose.get_input_port())
    connect(to_pose.get_output_port(), hand.scene_graph.get_source_pose_port(plant.get_source_id()))
    return servo, state_port, zoh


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
    hand = _add_free_hand(builder, config) if free else _add_arm(builder, config, arm, needs_velocity)
    q_WD_source = None
    if desired_orientation is not None:
        q_WD_source = builder.AddSystem(desired_orientation).get_output_port()
    q_WD0, trajectory, error, law = _add_controller(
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
        servo, state_port, zoh = _add_joint_level(builder, config, hand, law)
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
    twist = lambda frame: named(f"w_W{frame}_W", XYZ) + named(f"v_W{frame}_W", XYZ)  # noqa: E731
    error_signals = [
        signal(error.GetOutputPort("deta"), "deta"),
        signal(error.GetOutputPort("dq_D"), named("dq_D", XYZ)),
        signal(error.GetOutputPort("dq_W"), named("dq_W", XYZ)),
        signal(error.GetOutputPort("e0_W"), named("e0_W", XYZ)),
        signal(error.GetOutputPort("phi"), "phi"),
        signal(error.GetOutputPort("V"), "V"),
        signal(error.GetOutputPort("h"), "h"),
        signal(error.GetOutputPort("switch_count"), "switch_count"),
        signal(error.GetOutputPort("quaternion_measured"), named("q_WE", WXYZ)),
    ]
    # the same columns from one port of the error (QuaternionError or the fused law)
    error_signals = [signal(error.GetOutputPort("error_telemetry"), [c for s in error_signals for c in s.columns])]
    signals = error_signals + [
        signal(q_WD_source, named("q_WD", WXYZ)),
        signal(law.GetOutputPort("e_p_W"), named("e_p", XYZ)),
        signal(law.GetOutputPort("K0_used"), named("K0", range(9))),
        signal(law.GetOutputPort("inverse_telemetry"), TELEMETRY),
        signal(kinematics.GetOutputPort("p_WE_W"), named("p_WE", XYZ)),
        signal(trajectory.GetOutputPort("V_WE_desired"), twist("D")),
        signal(state_port, state_columns),
    ]
    if needs_velocity:
        signals.append(signal(kinematics.GetOutputPort("V_WE_W"), twist("E")))
    if limit_port is not None:
        signals.append(signal(limit_port, LIMIT_TELEMETRY))
    logger, columns = add_logger(builder, signals, config.log_period)

    visualizer = None
    if meshcat is not None and not free:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        params = MeshcatVisualizerParams()
        params.publish_period = max(config.log_period, 1.0 / 32.0)
        visualizer = MeshcatVisualizer.AddToBuilder(builder, hand.scene_graph, meshcat, params)
        from qfb_drake.systems.task_overlay import add_task_overlay

        add_task_overlay(
            builder, meshcat, kinematics.GetOutputPort("X_WE"), q_WD_source,
            trajectory.GetOutputPort("X_WE_desired"), error.GetOutputPort("dq_W"), config.visual,
            params.publish_period, None if desired_orientation is not None else config.duration,
            path_source=trajectory)

    diagram = builder.Build()
    diagram.set_name("qfb_closed_loop")
    return BuiltDiagram(
        config=config, diagram=diagram, plant=hand.plant, scene_graph=hand.scene_graph, arm=arm,
        q0=hand.q0, q_WD0=q_WD0, logger=logger, columns=columns, joint_names=hand.joint_names,
        trajectory=trajectory, kinematics=kinematics, error=error, law=law, servo=servo, zoh=zoh,
        visualizer=visualizer, free_hand=hand.free_hand, X_WE0=hand.X_WE0,
        loaded_arm=hand.loaded, health_log=health_log, joint_limits=limits, joint_bounds=hand.bounds,
        closed_form_from_config=angular_velocity is None,
    )
