"""DesiredTrajectory: the desired hand pose, twist and acceleration, with eq. 23 for orientation.

.. pydrake_system::

    name: DesiredTrajectory
    output_ports:
    - X_WE_desired        (RigidTransform: p_d and R_WD)
    - quaternion_desired  (4: q_WD = {η_d, q_d}, sign kept continuous by integration)
    - V_WE_desired        (6: [w_WD_W; ṗ_d])
    - A_WE_desired        (6: [ẇ_WD_W; p̈_d])

Position comes from a path ``p_d(t) -> (p_d, ṗ_d, p̈_d)`` (:mod:`qfb_drake.task.paths`).
Orientation is either constant (``angular_velocity=None``) or integrated on line from a given
``w_WD_W(t) -> (w, ẇ)`` by eq. 23, ``d/dt q_WD = 1/2 (0, w_WD_W) ⊗ q_WD`` (W form of eq. 23, see
:mod:`qfb_drake.core.quaternion`). The integrated quaternion is discrete state in the Context,
``[t_k, q_WD(t_k)]``, advanced every ``period`` by the exact rotation step with ω at the step's
midpoint (exact for constant ω; second order otherwise; ‖q‖ stays 1 to rounding). Between
updates the output is the same step taken from t_k to t, so it is continuous in t.

The path and ω are evaluated once per time, in a cache entry that all outputs read (a path call
costs a few µs of numpy; the control tick reads three outputs).

The task's anchor is a numeric parameter ``[q_WD(0) (4); path offset (3)]``
(:meth:`set_task`): the initial desired quaternion and a translation added to the path, so one
built diagram can be re-run with another initial error or start point.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    BasicVector, EventStatus, LeafSystem, NumericParameterIndex, ValueProducer,
)

from qfb_drake.core import quaternion as quat
from qfb_drake.task.paths import PositionPath

AngularVelocity = Callable[[float], tuple[np.ndarray, np.ndarray]]


def constant_angular_velocity(w_WD_W) -> AngularVelocity:
    """``w_WD_W(t) = w`` (and ẇ = 0) for a fixed vector ``w`` in W."""
    w = np.asarray(w_WD_W, dtype=float)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        raise ValueError(f"desired angular velocity must be a finite 3-vector; got {w.tolist()}")
    return lambda t: (w, np.zeros(3))


class DesiredTrajectory(LeafSystem):
    """Desired hand trajectory (see the module docstring for ports and equations)."""

    def __init__(
        self,
        path: PositionPath,
        q_WD_initial,
        angular_velocity: Optional[AngularVelocity] = None,
        period: float = 1e-3,
    ):
        LeafSystem.__init__(self)
        self._path = path
        q0 = quat.require_unit(q_WD_initial, "initial desired quaternion q_WD")
        self._task = self.DeclareNumericParameter(BasicVector(np.concatenate((q0, np.zeros(3)))))
        self._angular_velocity = angular_velocity
        task = {self.numeric_parameter_ticket(NumericParameterIndex(self._task))}
        if angular_velocity is not None:
            if not (np.isfinite(period) and period > 0.0):
                raise ValueError(f"eq. 23 integration period must be > 0; got {period}")
            self._state = self.DeclareDiscreteState(np.concatenate(([0.0], q0)))
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._propagate)
            self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
            orientation_ticket = {self.time_ticket(), self.discrete_state_ticket(self._state)}
            pose_ticket = orientation_ticket | task
        else:
            orientation_ticket = task
            pose_ticket = {self.time_ticket()} | task
        time_only = {self.time_ticket()} | task
        # [p_d, V_d = (ω_d, ṗ_d), A_d = (ω̇_d, p̈_d)] at the context's time
        self._sample = self.DeclareCacheEntry(
            "path sample",
            ValueProducer(allocate=lambda: AbstractValue.Make((np.zeros(3), np.zeros(6), np.zeros(6))),
                          calc=self._calc_sample),
            prerequisites_of_calc=time_only,
        )
        sample_only = {self._sample.ticket()}
        self.DeclareAbstractOutputPort(
            "X_WE_desired", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose,
            prerequisites_of_calc=pose_ticket,
        )
        self.DeclareVectorOutputPort(
            "quaternion_desired", 4,
            lambda c, out: out.SetFromVector(self.desired_quaternion(c)),
            prerequisites_of_calc=orientation_ticket,
        )
        self.DeclareVectorOutputPort(
            "V_WE_desired", 6, self._calc_twist, prerequisites_of_calc=sample_only
        )
        self.DeclareVectorOutputPort(
            "A_WE_desired", 6, self._calc_acceleration, prerequisites_of_calc=sample_only
        )

    def set_task(self, context, q_WD0=None, path_offset=None) -> None:
        """Set the initial desired quaternion and/or the offset added to the path (W, m)."""
        task = context.get_mutable_numeric_parameter(self._task)
        if q_WD0 is not None:
            task.SetFromVector(np.concatenate((quat.require_unit(q_WD0, "desired quaternion q_WD"),
                                               task.value()[4:])))
        if path_offset is not None:
            offset = np.asarray(path_offset, dtype=float)
            if offset.shape != (3,) or not np.all(np.isfinite(offset)):
                raise ValueError(f"path offset must be a finite 3-vector; got {offset.tolist()}")
            task.SetFromVector(np.concatenate((task.value()[:4], offset)))

    def task(self, context) -> tuple[np.ndarray, np.ndarray]:
        """``(q_WD(0), path offset)`` in ``context``."""
        value = context.get_numeric_parameter(self._task).value()
        return value[:4], value[4:]

    def set_initial_quaternion(self, context, q_WD) -> None:
        """Set the integrated desired orientation at the context's time (only with ω_d given)."""
        q = quat.require_unit(q_WD, "desired quaternion q_WD")
        self.set_task(context, q_WD0=q)
        context.SetDiscreteState(np.concatenate(([context.get_time()], q)))

    def desired_quaternion(self, context) -> np.ndarray:
        """q_WD at the context's time (eq. 23 propagated from the last update)."""
        if self._angular_velocity is None:
            return self.task(context)[0]
        state = context.get_discrete_state(self._state).get_value()
        t_k, q_k = state[0], state[1:]
        t = context.get_time()
        w, _ = self._angular_velocity(0.5 * (t_k + t))
        return quat.propagate(q_k, w, t - t_k)

    def _initialize(self, context, discrete_state) -> EventStatus:
        # Start eq. 23 from the task's q_WD(0) at the simulation's start time (maybe non-zero).
        discrete_state.set_value(self._state, np.concatenate(([context.get_time()], self.task(context)[0])))
        return EventStatus.Succeeded()

    def _propagate(self, context, discrete_state) -> EventStatus:
        q = self.desired_quaternion(context)
        discrete_state.set_value(self._state, np.concatenate(([context.get_time()], q)))
        return EventStatus.Succeeded()

    def _calc_sample(self, context, abstract_value) -> None:
        t = context.get_time()
        p, v, a = self._path(t)
        w, wdot = self._angular_terms(t)
        abstract_value.set_value((np.asarray(p, dtype=float) + self.task(context)[1], np.concatenate((w, v)),
                                  np.concatenate((wdot, a))))

    def _calc_pose(self, context, out) -> None:
        p = self._sample.Eval(context)[0]
        out.set_value(RigidTransform(RotationMatrix(Quaternion(self.desired_quaternion(context))), p))

    def _angular_terms(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self._angular_velocity is None:
            return np.zeros(3), np.zeros(3)
        return self._angular_velocity(t)

    def _calc_twist(self, context, out) -> None:
        out.SetFromVector(self._sample.Eval(context)[1])

    def _calc_acceleration(self, context, out) -> None:
        out.SetFromVector(self._sample.Eval(context)[2])
