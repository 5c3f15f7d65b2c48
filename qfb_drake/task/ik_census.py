"""Every inverse kinematics solution Drake's ``InverseKinematics`` finds from many seeds.

The independent count against which :mod:`qfb_drake.robot.inverse_kinematics` is checked: the
arm's MultibodyPlant with its joint limits removed (every branch counts),
:meth:`~qfb_drake.task.start_pose.ArmKinematics.solve` from each seed (SNOPT; the pose imposed
exactly by three points of E, a solution kept only if its residual is ≤ 1e-9 m and rad), joints
wrapped into (−π, π], and solutions closer than ``same`` (every joint, modulo 2π) merged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.robot.arms import load_arm, resolve_arm
from qfb_drake.robot.inverse_kinematics import joint_distance
from qfb_drake.task.start_pose import ArmKinematics


@dataclass(frozen=True)
class CensusResult:
    """The distinct solutions found and what finding them took."""

    q: np.ndarray  # (k, n), each row a distinct solution
    seeds: int
    converged: int  # seeds whose solve returned a solution
    seconds: float


class Census:
    """Drake's InverseKinematics on one arm, solved from many seeds per pose."""

    def __init__(self, arm: str):
        spec = resolve_arm(arm)
        plant = MultibodyPlant(0.0)
        model = load_arm(plant, spec.url).model
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            if joint.num_positions() > 0:
                joint.set_position_limits(np.full(joint.num_positions(), -math.inf),
                                          np.full(joint.num_positions(), math.inf))
        plant.Finalize()
        self.kinematics = ArmKinematics(plant, plant.GetFrameByName(spec.ee_frame, model))

    def solutions(self, R_WE, p_WE, seeds: np.ndarray, same: float = 1e-6) -> CensusResult:
        """The distinct solutions for the pose from each row of ``seeds``."""
        target = RigidTransform(RotationMatrix(np.asarray(R_WE, float)), np.asarray(p_WE, float))
        start, found, converged = time.perf_counter(), [], 0
        for seed in np.asarray(seeds, float):
            q = self.kinematics.solve(seed, X_WT=target)
            if q is None:
                continue
            converged += 1
            q = self.kinematics.wrap(q)
            if not any(joint_distance(q, other) < same for other in found):
                found.append(q)
        return CensusResult(np.array(found).reshape(-1, self.kinematics.n), len(seeds), converged,
                            time.perf_counter() - start)
