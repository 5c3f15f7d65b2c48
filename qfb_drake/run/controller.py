"""The controller of a closed loop: the desired trajectory (eq. 23), the quaternion error
(eqs. 13/27/30) and the law (eq. 20 or 34), modular (one system per equation) or fused (one
system per tick, :mod:`qfb_drake.systems.fused_resolved_motion`), with the gains and J⁺
settings a configuration gives them."""

from __future__ import annotations

import numpy as np

from qfb_drake.core.choices import Implementation, InverseKind, JointLevel, Law
from qfb_drake.core.gains import LawGains
from qfb_drake.core.inverse import InverseSettings, JointRanges
from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.hand_side import Hand
from qfb_drake.systems import (
    DesiredTrajectory, FusedResolvedAcceleration, FusedResolvedRate, HandKinematics,
    OrientationNoise, QuaternionError, ResolvedAccelerationController, ResolvedRateController,
    constant_angular_velocity,
)
from qfb_drake.systems.orientation_noise import NoiseSequence
from qfb_drake.task.placement import place_task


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


def joint_ranges(config: SimulationConfig, plant):
    """Joint ranges for Liégeois's null-space term (rate law, n > 6, a null-space gain) of the
    arm's ``plant`` (None for the free hand)."""
    if (config.law != Law.RATE or config.nullspace_gain <= 0.0 or plant is None
            or plant.num_velocities() <= 6):
        return None
    return JointRanges(np.asarray(plant.GetPositionLowerLimits()),
                       np.asarray(plant.GetPositionUpperLimits()))


def track_switches(config: SimulationConfig) -> bool:
    """Count sign switches under ``shortest`` only where they can happen: under noise."""
    return config.orientation_noise_deg > 0.0


def add_controller(builder, config, hand: Hand, path, angular_velocity, needs_velocity: bool,
                   q_WD_source=None):
    """Trajectory (eq. 23), quaternion error (eqs. 13/27/30) and the law (eq. 20 or 34), wired;
    returns ``(q_WD0, trajectory, error, law)`` (error and law are one system when fused).

    ``q_WD_source``: an output port giving q_WD in place of the trajectory's.
    """
    task = place_task(hand.X_WE0, config)  # the task in W, anchored at the hand (task_frame)
    q_WD0, circle, w_d = task.q_WD0, task.circle, task.w_WD_W
    if angular_velocity is None and np.any(w_d != 0.0):
        angular_velocity = constant_angular_velocity(w_d)
    trajectory = builder.AddSystem(
        DesiredTrajectory(path or circle, q_WD0, angular_velocity, period=config.control_period or 1e-3)
    )
    trajectory.set_name("desired_trajectory")
    if config.implementation == Implementation.FUSED:
        # A constant desired orientation: the law calls the same path itself (the trajectory
        # system stays for the logs); a rotating one, or one from q_WD_source, comes through
        # the ports.
        ports = angular_velocity is not None or q_WD_source is not None
        law = add_fused_law(builder, config, hand, needs_velocity,
                            *((None, None) if ports else (path or circle, q_WD0)))
        if ports:
            for name in ("X_WE_desired", "quaternion_desired", "V_WE_desired") + (
                    ("A_WE_desired",) if needs_velocity else ()):
                source = trajectory.GetOutputPort(name)
                if name == "quaternion_desired" and q_WD_source is not None:
                    source = q_WD_source
                builder.Connect(source, law.GetInputPort(name))
        return q_WD0, trajectory, law, law
    error, law = _add_modular(builder, config, hand, needs_velocity)
    _connect_modular(builder, config, hand, trajectory, error, law, needs_velocity,
                     q_WD_source or trajectory.GetOutputPort("quaternion_desired"))
    return q_WD0, trajectory, error, law


def _add_modular(builder, config, hand: Hand, needs_velocity: bool):
    """HandKinematics (unless the free hand), QuaternionError and the modular law."""
    period = config.control_period
    if hand.free_hand is not None:
        hand.kinematics = hand.free_hand
    else:
        hand.kinematics = builder.AddSystem(
            HandKinematics(None, None, with_velocity=needs_velocity, model=hand.model))
        hand.kinematics.set_name("hand_kinematics")
    error = builder.AddSystem(QuaternionError(
        config.feedback, config.sign_policy, config.hysteresis, update_period=period,
        track_switches=track_switches(config)))
    error.set_name("quaternion_error")
    gains = law_gains(config, hand.nv)
    common = dict(inverse=inverse_settings(config), update_period=period)
    if config.law == Law.RATE:
        law = ResolvedRateController(hand.nv, gains, joint_ranges=joint_ranges(config, hand.plant),
                                     limits=hand.bounds, feedforward=needs_velocity, **common)
        law.set_name("resolved_rate")
    else:
        law = ResolvedAccelerationController(hand.nv, gains, num_positions=hand.model.num_positions,
                                             limits=hand.bounds, **common)
        law.set_name("resolved_acceleration")
    builder.AddSystem(law)
    return error, law


def _connect_modular(builder, config, hand: Hand, trajectory, error, law, needs_velocity: bool,
                     q_WD_source) -> None:
    """kinematics (→ noise) → error → law, and the desired motion into error and law."""
    connect = builder.Connect
    kinematics = hand.kinematics
    if config.orientation_noise_deg > 0.0:
        noise = builder.AddSystem(OrientationNoise(
            np.radians(config.orientation_noise_deg), config.control_period or 1e-3, config.noise_seed))
        noise.set_name("orientation_noise")
        connect(kinematics.GetOutputPort("X_WE"), noise.get_input_port())
        connect(noise.get_output_port(), error.GetInputPort("X_WE"))
    else:
        connect(kinematics.GetOutputPort("X_WE"), error.GetInputPort("X_WE"))
    connect(q_WD_source, error.GetInputPort("quaternion_desired"))
    for name in ("X_WE", "Jv_V_WE_W") + (("V_WE_W", "AsBias_WE_W") if needs_velocity else ()):
        connect(kinematics.GetOutputPort(name), law.GetInputPort(name))
    for name in ("X_WE_desired", "V_WE_desired") + (("A_WE_desired",) if needs_velocity else ()):
        connect(trajectory.GetOutputPort(name), law.GetInputPort(name))
    for name in ("e0_W", "deta", "dq_W"):
        connect(error.GetOutputPort(name), law.GetInputPort(name))


def add_fused_law(builder, config, hand: Hand, needs_velocity: bool, path, q_WD):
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
                  path=path, q_WD=q_WD, noise=noise, track_switches=track_switches(config),
                  hold_command=not dynamic and config.control_period > 0.0, limits=hand.bounds)
    gains = law_gains(config, hand.nv)
    if config.law == Law.RATE:
        law = FusedResolvedRate(hand.model, needs_velocity, gains,
                                Kv_joint=config.Kv_joint if dynamic else None,
                                joint_ranges=joint_ranges(config, hand.plant), **common)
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
