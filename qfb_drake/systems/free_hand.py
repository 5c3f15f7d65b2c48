"""FreeHand: an ideal hand that moves exactly as commanded (the reduced model of eqs. 21–24).

.. pydrake_system::

    name: FreeHand
    input_ports:
    - velocity_command      (6: [ω; ṗ], first order) or
    - desired_acceleration  (6: [ω̇; p̈], second order)
    output_ports:
    - X_WE          (RigidTransform)
    - p_WE_W        (3)
    - Jv_V_WE_W     (numpy 6 × 6 identity, abstract)
    - V_WE_W        (6, second order only)
    - AsBias_WE_W   (6 zeros, second order only)
    - state         ([p; q_WE] or [p; q_WE; V], for logging)

With J = I the laws' joint command *is* the hand's twist (eq. 20) or spatial acceleration
(eq. 34), so the closed loop is exactly eqs. 21–22 (first order) or 35–36 (second order), with
no arm and no singularity. It stands in for the arm in studies of the orientation error
dynamics over all of SO(3) (the Monte Carlo of the 180° study), where any real 6-joint arm
meets singular configurations. Continuous state ``[p_WE_W; q_WE (; V_WE_W)]`` with
``ṗ = v``, ``q̇ = ½ (0, ω) ⊗ q`` (eq. 24 in W form); q is normalised on output.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from qfb_drake import quaternion as quat


class FreeHand(LeafSystem):
    """Ideal first- or second-order hand (module docstring)."""

    def __init__(self, X_WE0: RigidTransform, second_order: bool):
        LeafSystem.__init__(self)
        self._second_order = second_order
        q0 = quat.from_rotation_matrix(X_WE0.rotation().matrix())
        x0 = np.concatenate((X_WE0.translation(), q0, np.zeros(6) if second_order else []))
        self.DeclareContinuousState(len(x0))
        self._x0 = x0
        name = "desired_acceleration" if second_order else "velocity_command"
        self._command = self.DeclareVectorInputPort(name, 6)
        state = {self.all_state_ticket()}
        self.DeclareAbstractOutputPort(
            "X_WE", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose,
            prerequisites_of_calc=state,
        )
        self.DeclareVectorOutputPort(
            "p_WE_W", 3, lambda c, out: out.SetFromVector(self._x(c)[:3]), prerequisites_of_calc=state
        )
        self.DeclareAbstractOutputPort(
            "Jv_V_WE_W", lambda: AbstractValue.Make(np.eye(6)),
            lambda c, out: out.set_value(np.eye(6)), prerequisites_of_calc={self.nothing_ticket()},
        )
        if second_order:
            self.DeclareVectorOutputPort(
                "V_WE_W", 6, lambda c, out: out.SetFromVector(self._x(c)[7:]),
                prerequisites_of_calc=state,
            )
            self.DeclareVectorOutputPort(
                "AsBias_WE_W", 6, lambda c, out: out.SetFromVector(np.zeros(6)),
                prerequisites_of_calc={self.nothing_ticket()},
            )
        self.DeclareVectorOutputPort(
            "state", len(x0), lambda c, out: out.SetFromVector(self._x(c)), prerequisites_of_calc=state
        )

    def set_default_state(self, context) -> None:
        """Put the initial pose (and zero twist) into ``context``."""
        context.SetContinuousState(self._x0)

    def set_twist(self, context, V_WE_W) -> None:
        """Set the hand's twist (second order only)."""
        x = self._x(context).copy()
        x[7:] = V_WE_W
        context.SetContinuousState(x)

    def _x(self, context) -> np.ndarray:
        return context.get_continuous_state_vector().CopyToVector()

    def _calc_pose(self, context, out) -> None:
        x = self._x(context)
        q = x[3:7] / np.linalg.norm(x[3:7])
        out.set_value(RigidTransform(RotationMatrix(quat.to_rotation_matrix(q)), x[:3]))

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        x = self._x(context)
        command = self._command.Eval(context)
        V = x[7:] if self._second_order else command
        q = x[3:7]
        xdot = np.concatenate((V[3:], quat.derivative(q, V[:3])))
        if self._second_order:
            xdot = np.concatenate((xdot, command))
        derivatives.get_mutable_vector().SetFromVector(xdot)
