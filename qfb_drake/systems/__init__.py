"""The Drake LeafSystems of qfb_drake, one per module."""

from qfb_drake.systems.desired_trajectory import DesiredTrajectory, constant_angular_velocity
from qfb_drake.systems.free_hand import FreeHand
from qfb_drake.systems.fused_resolved_acceleration import FusedResolvedAcceleration
from qfb_drake.systems.fused_resolved_rate import FusedResolvedRate
from qfb_drake.systems.hand_kinematics import HandKinematics
from qfb_drake.systems.joint_velocity_servo import JointVelocityServo
from qfb_drake.systems.orientation_noise import OrientationNoise
from qfb_drake.systems.quaternion_error import QuaternionError
from qfb_drake.systems.resolved_acceleration import ResolvedAccelerationController
from qfb_drake.systems.resolved_rate import ResolvedRateController
from qfb_drake.systems.zero_reference_kinematics import ZeroReferenceKinematics

__all__ = [
    "DesiredTrajectory", "constant_angular_velocity", "FreeHand", "FusedResolvedAcceleration", "FusedResolvedRate", "HandKinematics", "JointVelocityServo", "OrientationNoise",
    "QuaternionError", "ResolvedAccelerationController", "ResolvedRateController",
    "ZeroReferenceKinematics",
]
