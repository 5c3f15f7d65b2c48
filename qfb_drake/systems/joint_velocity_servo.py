"""JointVelocityServo: the joint rate servo that carries eq. 20 under computed torque.

.. pydrake_system::

    name: JointVelocityServo
    input_ports:
    - estimated_state           ([q; v])
    - velocity_command          (nv: θ̇_C of eq. 20)
    - acceleration_feedforward  (nv: θ̈_ff)
    output_ports:
    - desired_acceleration      (nv; connects to Drake's InverseDynamics)

``θ̈ = θ̈_ff + Kv_joint (θ̇_C − θ̇)``: with exact computed torque the joint-rate error decays as
e^(−Kv_joint t), so the hand follows eqs. 21–22 once θ̇ = θ̇_C.
"""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from qfb_drake.core.gains import positive_scalar
from qfb_drake.core.formulas import velocity_servo


class JointVelocityServo(LeafSystem):
    """Velocity servo for dynamic resolved-rate control (module docstring)."""

    def __init__(self, num_positions: int, num_velocities: int, Kv_joint: float = 100.0):
        LeafSystem.__init__(self)
        self._nq = num_positions
        self._Kv = positive_scalar(Kv_joint, "Kv_joint")
        self._state = self.DeclareVectorInputPort("estimated_state", num_positions + num_velocities)
        self._command = self.DeclareVectorInputPort("velocity_command", num_velocities)
        self._feedforward = self.DeclareVectorInputPort("acceleration_feedforward", num_velocities)
        self.DeclareVectorOutputPort(
            "desired_acceleration", num_velocities, self._calc,
            prerequisites_of_calc={
                p.ticket() for p in (self._state, self._command, self._feedforward)
            },
        )

    def _calc(self, context, out) -> None:
        v = self._state.Eval(context)[self._nq :]
        out.SetFromVector(velocity_servo(
            v, self._command.Eval(context), self._feedforward.Eval(context), self._Kv))
