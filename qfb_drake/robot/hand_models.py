"""The kinematics sample of a tick — X_WE, J, V_WE = J v, J̇v — from each hand model, once.

Three models give the same sample (eqs. 18 and 33 in Drake's order, everything of the origin
of frame E, measured and expressed in W):

* :class:`PlantHand`: a MultibodyPlant's kinematics of frame E (``kinematics: plant``);
* :class:`ZeroReferenceHand`: the zero-reference-position description (Gupta 1986,
  ``kinematics: zero_reference``; :mod:`qfb_drake.robot.zero_reference`);
* :class:`IdealHand`: the free hand (``arm: free_hand``), whose state is ``[p_WE; q_WE (; V)]``
  and whose J is the identity, so the laws' joint command is the hand's twist or acceleration.

:class:`~qfb_drake.systems.HandKinematics` outputs a model's sample on ports; the fused laws
call :meth:`sample` inside their tick. ``workspace()`` makes what a model mutates per sample
(the plant's Context), which the systems keep in a cache entry, never in ``self``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from qfb_drake.core import quaternion as quat
from qfb_drake.robot import zero_reference as zr

_ORIGIN = np.zeros(3)
_ZERO6 = np.zeros(6)


@dataclass
class KinematicsSample:
    """One evaluation: the pose, J and (with velocities) V_WE and J̇v."""

    X_WE: RigidTransform
    Jv_V_WE_W: np.ndarray
    V_WE_W: np.ndarray
    AsBias_WE_W: np.ndarray


class PlantHand:
    """Frame E of a finalized MultibodyPlant: the one pose/Jacobian wrapper of a plant frame
    (the systems, the fused laws and the start-pose search use it)."""

    def __init__(self, plant, frame_E):
        self.plant, self.frame_E, self._world = plant, frame_E, plant.world_frame()
        self.num_positions, self.num_velocities = plant.num_positions(), plant.num_velocities()

    def workspace(self):
        return self.plant.CreateDefaultContext()

    def pose(self, workspace, q) -> RigidTransform:
        self.plant.SetPositions(workspace, q)
        return self.plant.CalcRelativeTransform(workspace, self._world, self.frame_E)

    def jacobian(self, workspace, q=None) -> np.ndarray:
        """6 × nv ``Jv_V_WE_W`` (kV, about E's origin, in W) at ``q`` (None: the workspace's)."""
        if q is not None:
            self.plant.SetPositions(workspace, q)
        W = self._world
        return self.plant.CalcJacobianSpatialVelocity(workspace, JacobianWrtVariable.kV, self.frame_E,
                                                      _ORIGIN, W, W)

    def sample(self, workspace, x, with_velocity: bool) -> KinematicsSample:
        plant, W, E = self.plant, self._world, self.frame_E
        if with_velocity:
            plant.SetPositionsAndVelocities(workspace, x)
        else:
            plant.SetPositions(workspace, x)
        X_WE = plant.CalcRelativeTransform(workspace, W, E)
        J = self.jacobian(workspace)
        if not with_velocity:
            return KinematicsSample(X_WE, J, _ZERO6, _ZERO6)
        V = J.dot(x[self.num_positions:])
        bias = plant.CalcBiasSpatialAcceleration(
            workspace, JacobianWrtVariable.kV, E, _ORIGIN, W, W).get_coeffs()
        return KinematicsSample(X_WE, J, V, bias)


class ZeroReferenceHand:
    """A :class:`~qfb_drake.robot.zero_reference.ZeroReferenceDescription` (axes at q = 0)."""

    def __init__(self, description: zr.ZeroReferenceDescription):
        if not isinstance(description, zr.ZeroReferenceDescription):
            raise TypeError(
                f"description must be a ZeroReferenceDescription; got {type(description).__name__}")
        self.description = description
        self.num_positions = self.num_velocities = description.num_joints

    def workspace(self):
        return None

    def pose(self, workspace, q) -> RigidTransform:
        e = zr.evaluate(self.description, q)
        return RigidTransform(RotationMatrix.MakeUnchecked(e.R_WE), e.p_WE_W)

    def sample(self, workspace, x, with_velocity: bool) -> KinematicsSample:
        n = self.num_positions
        e = zr.evaluate(self.description, x[:n], x[n:] if with_velocity else None)
        # The product of exact rotations is orthonormal to rounding (≈ 1e-15), well inside
        # RotationMatrix's validity check; skip it as the plant's routine does.
        X_WE = RigidTransform(RotationMatrix.MakeUnchecked(e.R_WE), e.p_WE_W)
        if not with_velocity:
            return KinematicsSample(X_WE, e.Jv_V_WE_W, _ZERO6, _ZERO6)
        return KinematicsSample(X_WE, e.Jv_V_WE_W, e.V_WE_W, e.AsBias_WE_W)


class IdealHand:
    """The free hand: state ``[p_WE_W (3); q_WE (4)]`` (+ ``V_WE_W (6)`` when second order)."""

    num_positions, num_velocities = 7, 6
    _J = np.eye(6)

    def workspace(self):
        return None

    def pose(self, workspace, x) -> RigidTransform:
        q = np.asarray(x[3:7], dtype=float)
        q = q / np.sqrt(q.dot(q))
        return RigidTransform(RotationMatrix.MakeUnchecked(quat.to_rotation_matrix(q)), x[:3])

    def sample(self, workspace, x, with_velocity: bool) -> KinematicsSample:
        V = np.asarray(x[7:13]) if with_velocity else _ZERO6
        return KinematicsSample(self.pose(workspace, x), self._J, V, _ZERO6)
