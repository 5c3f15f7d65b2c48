"""Drake's DiffIK on a configuration's task: the reference a user would pick instead of eq. 20.

``DifferentialInverseKinematicsIntegrator`` (pydrake.multibody.inverse_kinematics) solves, every
tick h, a QP for the joint velocity v: maximise α subject to J v = α V, 0 ≤ α ≤ 1 and the joint
position and velocity limits, with ``V = ComputePoseDiffInCommonFrame(X_WE, X_WE_desired) / h``
(RobotLocomotion/drake ``multibody/inverse_kinematics/differential_inverse_kinematics.cc``). Its
rotation part is the logarithm ``log(R_WD R_WEᵀ) = −φ r``: the log form of
:mod:`qfb_drake.core.formulas` with the gain 1/h (the error closed in one tick), slowed by α
where a limit binds (the direction kept, the speed scaled), φ ∈ [0, π] (it always turns the
short way; at exactly 180° Eigen's AngleAxis picks an axis). It integrates its own joint
positions (ideal position servos), a kinematic loop like ``joint_level: kinematic``.

:func:`diffik_run` drives the configuration's arm (the plant :func:`qfb_drake.run.diagram.build_diagram` loaded)
from the same q0 along the same task (:func:`qfb_drake.task.placement.place_task`: q_WD(0), the
circle, ω_d through eq. 23 in :class:`~qfb_drake.systems.DesiredTrajectory`), with the arm's
joint position and velocity limits and q0 as nominal posture. Measurement noise: the
integrator measures nothing, so ``orientation_noise_deg`` goes on its target, ``R_WD' = Exp(n_k)
R_WD`` with the run's noise sequence (:class:`~qfb_drake.systems.orientation_noise.OrientationNoise`),
so it sees the error rotation ``Exp(n_k) R_WD R_WEᵀ``, the noise entering as a noisy measured
hand ``Exp(n_k) R_WE`` enters eq. 13's error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Multiplexer, VectorLogSink

from qfb_drake.core import quaternion as quat
from qfb_drake.run.diagram import build_diagram
from qfb_drake.systems.desired_trajectory import (
    DesiredTrajectory,
    constant_angular_velocity,
)
from qfb_drake.systems.orientation_noise import OrientationNoise
from qfb_drake.task.placement import place_task


@dataclass
class DiffIKRun:
    """The logged run: ``t`` (N,), joint positions ``q`` (N, n), the hand's ``q_WE`` and the
    desired ``q_WD`` (N, 4, w ≥ 0 for q_WE), ``p_WE`` and ``p_WD`` (N, 3); the joints' names
    and position limits (n,)."""

    t: np.ndarray
    q: np.ndarray
    q_WE: np.ndarray
    q_WD: np.ndarray
    p_WE: np.ndarray
    p_WD: np.ndarray
    joint_names: tuple
    lower: np.ndarray
    upper: np.ndarray

    def joints_at_limit(self, k: int = -1, tolerance: float = 1e-6) -> list[str]:
        """The joints within ``tolerance`` (rad) of a position limit at sample ``k``: where
        DiffIK's QP holds the arm (it keeps the limits; the laws of eqs. 20/34 do not)."""
        q = self.q[k]
        near = (q - self.lower <= tolerance) | (self.upper - q <= tolerance)
        return [name for name, hit in zip(self.joint_names, near) if hit]


def diffik_parameters(plant: MultibodyPlant, q0: np.ndarray) -> DifferentialInverseKinematicsParameters:
    """DiffIK's parameters as a user sets them: the arm's joint position and velocity limits,
    q0 as nominal posture (no end-effector speed limit, no joint centring)."""
    n = plant.num_positions()
    params = DifferentialInverseKinematicsParameters(n, plant.num_velocities())
    params.set_nominal_joint_position(q0)
    params.set_joint_position_limits((plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()))
    v_max = plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-v_max, v_max))
    return params


def _arm_and_task(config):
    """The run's diagram (kept: it owns the plant), plant, hand frame, q0, placed task and
    joint names, as build_diagram has them; DiffIK reads the plant's kinematics only."""
    built = build_diagram(config)
    if built.plant is None:
        raise ValueError("DiffIK needs an arm; the free hand has no joints")
    plant = built.plant
    if plant.num_positions() != len(built.q0):
        raise ValueError(f"DiffIK reference: the arm has {plant.num_positions()} positions, the "
                         f"run {len(built.q0)} controlled joints (locked joints are not supported)")
    frame_E = plant.GetFrameByName(built.loaded_arm.ee_frame, built.loaded_arm.model)
    return built, plant, frame_E, np.asarray(built.q0, float), place_task(built.X_WE0, config), \
        tuple(built.joint_names)


def diffik_run(config, parameters=diffik_parameters) -> DiffIKRun:
    """DiffIK on ``config``'s task, every ``control_period`` for ``duration`` (module docstring);
    ``parameters(plant, q0)`` makes its DifferentialInverseKinematicsParameters (default
    :func:`diffik_parameters`: the arm's own limits)."""
    h = config.control_period
    if not h > 0.0:
        raise ValueError("DiffIK reference: control_period must be > 0 (DiffIK is a discrete system)")
    _, plant, frame_E, q0, task, names = _arm_and_task(config)
    n = plant.num_positions()
    builder = DiagramBuilder()
    ik = builder.AddSystem(DifferentialInverseKinematicsIntegrator(
        plant, frame_E, h, parameters(plant, q0)))
    w_d = np.asarray(task.w_WD_W, float)
    trajectory = builder.AddSystem(DesiredTrajectory(
        task.circle, task.q_WD0, constant_angular_velocity(w_d) if np.any(w_d) else None, period=h))
    target = trajectory.GetOutputPort("X_WE_desired")
    if config.orientation_noise_deg > 0.0:
        noise = builder.AddSystem(OrientationNoise(np.radians(config.orientation_noise_deg), h,
                                                   config.noise_seed))
        builder.Connect(target, noise.get_input_port())
        target = noise.GetOutputPort("X_WE_measured")
    builder.Connect(target, ik.GetInputPort("X_AE_desired"))
    mux = builder.AddSystem(Multiplexer([n, 4]))
    builder.Connect(ik.GetOutputPort("joint_positions"), mux.get_input_port(0))
    builder.Connect(trajectory.GetOutputPort("quaternion_desired"), mux.get_input_port(1))
    logger = builder.AddSystem(VectorLogSink(n + 4, config.log_period))
    builder.Connect(mux.get_output_port(), logger.get_input_port())
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    ik.SetPositions(ik.GetMyMutableContextFromRoot(context), q0)
    simulator.Initialize()
    simulator.AdvanceTo(config.duration)
    log = logger.FindLog(context)
    return _trace(plant, frame_E, task, log.sample_times(), log.data().T, names)


def _trace(plant, frame_E, task, t, data, names: tuple) -> DiffIKRun:
    """The hand's pose at each logged joint position (the arm's forward kinematics)."""
    context, n = plant.CreateDefaultContext(), len(names)
    q_WE, p_WE = np.empty((len(t), 4)), np.empty((len(t), 3))
    for k, q in enumerate(data[:, :n]):
        plant.SetPositions(context, q)
        X = plant.CalcRelativeTransform(context, plant.world_frame(), frame_E)
        q_WE[k], p_WE[k] = quat.from_rotation_matrix(X.rotation().matrix()), X.translation()
    p_WD = np.array([task.circle(float(s))[0] for s in t])
    return DiffIKRun(np.asarray(t), data[:, :n].copy(), q_WE, data[:, n:].copy(), p_WE, p_WD, names,
                     plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())
