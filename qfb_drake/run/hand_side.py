"""The moving side of a closed loop: an arm (a MultibodyPlant loaded as published, its hand
model and start q0) or the free hand (J = I)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant

from qfb_drake.core.choices import JointLevel, KinematicsBackend, Law
from qfb_drake.robot import zero_reference
from qfb_drake.robot.arms import ArmSpec, load_arm
from qfb_drake.robot.hand_models import IdealHand, PlantHand, ZeroReferenceHand
from qfb_drake.robot.joint_positions import configured_q0
from qfb_drake.robot.loading import LoadedArm, LoadOptions
from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.health import JointLimits
from qfb_drake.run.joint_bounds import arm_limits, check_start, law_bounds
from qfb_drake.core.limits import JointBounds
from qfb_drake.systems import FreeHand


def resolve_q0(plant: MultibodyPlant, config: SimulationConfig, arm: ArmSpec,
                loaded: LoadedArm) -> np.ndarray:
    """q(0) of the controlled joints: :func:`qfb_drake.robot.joint_positions.configured_q0`, or,
    for a model with neither a configured nor a registered start, one found along the whole
    task by :func:`qfb_drake.task.fit.start_pose_for` (Drake's InverseKinematics)."""
    q0 = configured_q0(plant, config.q0, arm, loaded)
    if q0 is not None:
        return q0
    from qfb_drake.task.fit import start_pose_for

    frame_E = plant.GetFrameByName(loaded.ee_frame, loaded.model)
    return np.asarray(start_pose_for(config, plant, frame_E), dtype=float)


def hand_pose(plant, frame_E, q0: np.ndarray):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    return plant.CalcRelativeTransform(context, plant.world_frame(), frame_E)


@dataclass
class Hand:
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
    kinematics: object = None  # the system with the hand ports (set by add_controller)
    loaded: LoadedArm | None = None  # what loading the arm kept, locked and skipped
    limits: JointLimits | None = None  # the arm's limits with the configured ones over them
    bounds: JointBounds | None = None  # what the law keeps inside (limits.enabled)


def add_arm(builder, config: SimulationConfig, arm: ArmSpec, needs_velocity: bool) -> Hand:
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
    plant.set_name("plant")
    loaded, frame_E = load_arm_into(plant, config, arm)
    nv = plant.num_velocities()
    q0 = resolve_q0(plant, config, arm, loaded)
    limits = arm_limits(config, plant)
    bounds = law_bounds(config, plant, limits)
    check_start(q0, bounds, limits)
    return Hand(hand_model(config, plant, frame_E, arm), nv, hand_pose(plant, frame_E, q0), plant,
                scene_graph, q0, loaded.joint_names, frame_E, loaded=loaded, limits=limits,
                bounds=bounds)


def load_arm_into(plant, config: SimulationConfig, arm: ArmSpec):
    """``(LoadedArm, frame_E)``: ``arm`` loaded into the empty ``plant`` as ``config`` asks
    (:class:`~qfb_drake.robot.loading.LoadOptions`), the plant finalized and checked (a chain of
    1-DOF joints, nq == nv); the diagram's arm and the batch stepper's are loaded by this."""
    loaded = load_arm(plant, arm.url, LoadOptions.from_config(config, arm.ee_frame))
    plant.Finalize()
    loaded.check_finalized(plant)
    nq, nv = plant.num_positions(), plant.num_velocities()
    if nq != nv:
        raise ValueError(f"arm {arm.url}: only revolute/prismatic chains are supported (nq == nv); got nq={nq}, nv={nv}")
    return loaded, plant.GetFrameByName(loaded.ee_frame, loaded.model)


def hand_model(config: SimulationConfig, plant, frame_E, arm: ArmSpec):
    """The kinematics backend: the plant's, or the zero-reference description read off it."""
    if config.kinematics == KinematicsBackend.ZERO_REFERENCE:  # same sample, from the axes at q = 0
        try:
            return ZeroReferenceHand(zero_reference.from_plant(plant, frame_E, arm.name))
        except ValueError as e:
            raise ValueError(f"config field 'kinematics': {e}") from None
    return PlantHand(plant, frame_E)


def add_free_hand(builder, config: SimulationConfig) -> Hand:
    """A FreeHand starting at the world origin, aligned with W."""
    if config.joint_level == JointLevel.COMPUTED_TORQUE:
        raise ValueError("config field 'joint_level': the free hand has no dynamics; use kinematic")
    hand = builder.AddSystem(FreeHand(RigidTransform(), second_order=config.law == Law.ACCELERATION,
                                      period=config.control_period))
    hand.set_name("free_hand")
    return Hand(IdealHand(), 6, RigidTransform(), free_hand=hand)
