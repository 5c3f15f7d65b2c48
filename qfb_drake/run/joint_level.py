"""The joint level of a closed loop: ideal rate or acceleration servos (kinematic control, the
paper's experiment) or the plant's dynamics under Drake's InverseDynamics (computed torque),
with the command sampled and held every control period."""

from __future__ import annotations

import numpy as np
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.primitives import Demultiplexer, Integrator, LinearSystem, Multiplexer, Saturation, ZeroOrderHold
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from qfb_drake.core.choices import HeldSignal, JointLevel, Law
from qfb_drake.run.hand_side import Hand
from qfb_drake.systems import JointVelocityServo


def held(builder, port, period: float, law):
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


def connect_nullspace_inputs(builder, law, position_port, state_port) -> None:
    """The joint inputs of the law's null-space terms, if it has any
    (:meth:`~qfb_drake.systems.law_base.LawSystem.nullspace_inputs`)."""
    for port in law.nullspace_inputs():
        builder.Connect(position_port if port.get_name() == "position" else state_port, port)


def add_joint_level(builder, config, hand: Hand, law):
    """Ideal servos or computed torque for an arm; returns (servo, state port, zoh)."""
    if config.joint_level == JointLevel.COMPUTED_TORQUE:
        return _computed_torque(builder, config, hand, law)
    if config.law == Law.RATE:
        servo, state_port, position_port, zoh = _rate_servos(builder, config, hand, law)
    else:
        servo, state_port, zoh = _acceleration_servos(builder, config, hand, law)
        position_port = None
    # Draw the kinematic model's configuration (the plant is not a subsystem here).
    plant = hand.plant
    to_pose = builder.AddSystem(
        MultibodyPositionToGeometryPose(plant, input_multibody_state=position_port is None)
    )
    to_pose.set_name("position_to_geometry_pose")
    builder.Connect(position_port if position_port is not None else state_port, to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), hand.scene_graph.get_source_pose_port(plant.get_source_id()))
    return servo, state_port, zoh


def _rate_servos(builder, config, hand: Hand, law):
    """θ̇ = θ̇_C: an Integrator of the held command; the state [q; θ̇_C] for the logs."""
    connect, nv = builder.Connect, hand.nv
    servo = builder.AddSystem(Integrator(nv))
    servo.set_name("ideal_rate_servo")
    rate, zoh = held(builder, law.GetOutputPort("velocity_command"), config.control_period, law)
    connect(rate, servo.get_input_port())
    position_port = servo.get_output_port()
    connect(position_port, hand.kinematics.GetInputPort("position"))
    mux = builder.AddSystem(Multiplexer([nv, nv]))
    mux.set_name("ideal_servo_state")
    connect(position_port, mux.get_input_port(0))
    connect(rate, mux.get_input_port(1))
    connect_nullspace_inputs(builder, law, position_port, None)
    return servo, mux.get_output_port(), position_port, zoh


def _acceleration_servos(builder, config, hand: Hand, law):
    """θ̈ = θ̈_C: a double integrator of the held command, state [q; v]."""
    nv = hand.nv
    zero, eye = np.zeros((nv, nv)), np.eye(nv)
    servo = builder.AddSystem(
        LinearSystem(np.block([[zero, eye], [zero, zero]]), np.vstack([zero, eye]),
                     np.eye(2 * nv), np.zeros((2 * nv, nv)))
    )
    servo.set_name("ideal_acceleration_servo")
    acceleration, zoh = held(builder, law.GetOutputPort("desired_acceleration"), config.control_period, law)
    builder.Connect(acceleration, servo.get_input_port())
    state_port = servo.get_output_port()
    builder.Connect(state_port, hand.kinematics.GetInputPort("estimated_state"))
    connect_nullspace_inputs(builder, law, None, state_port)
    return servo, state_port, zoh


def _computed_torque(builder, config, hand: Hand, law):
    """The plant's dynamics under Drake's InverseDynamics (Newton–Euler) on the measured state;
    the rate law through a joint velocity servo; the torque or θ̈_C held
    (``computed_torque_hold``)."""
    connect = builder.Connect
    plant, nv, period = hand.plant, hand.nv, config.control_period
    B = plant.MakeActuationMatrix()
    if B.shape != (nv, nv) or not np.array_equal(B, np.eye(nv)):
        raise ValueError(
            f"arm model: computed torque needs one actuator per joint, declared in joint "
            f"order (actuation matrix = identity); got a {B.shape} actuation matrix"
        )
    inverse_dynamics = builder.AddSystem(
        InverseDynamics(plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics)
    )
    inverse_dynamics.set_name("inverse_dynamics")
    state_port = plant.get_state_output_port()
    connect(state_port, hand.kinematics.GetInputPort("estimated_state"))
    connect(state_port, inverse_dynamics.get_input_port_estimated_state())
    position_port = None
    if any(port.get_name() == "position" for port in law.nullspace_inputs()):
        split = builder.AddSystem(Demultiplexer([plant.num_positions(), nv]))
        split.set_name("state_split")
        connect(state_port, split.get_input_port())
        position_port = split.get_output_port(0)
    connect_nullspace_inputs(builder, law, position_port, state_port)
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
    zoh = None
    if config.computed_torque_hold == HeldSignal.ACCELERATION:
        acceleration, zoh = held(builder, acceleration, period, law)
    connect(acceleration, inverse_dynamics.get_input_port_desired_acceleration())
    torque = inverse_dynamics.get_output_port_generalized_force()
    if config.computed_torque_hold != HeldSignal.ACCELERATION:
        torque, zoh = held(builder, torque, period, law)
    if hand.bounds is not None:  # the limits' torque saturation (the health log sees τ before it)
        saturation = builder.AddSystem(Saturation(-hand.limits.effort, hand.limits.effort))
        saturation.set_name("torque_saturation")
        connect(torque, saturation.get_input_port())
        torque = saturation.get_output_port()
    connect(torque, plant.get_actuation_input_port())
    return inverse_dynamics, state_port, zoh
