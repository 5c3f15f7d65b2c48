"""ResolvedRateController: Yuan's closed-loop resolved-rate law, eq. 20.

.. pydrake_system::

    name: ResolvedRateController
    input_ports:
    - X_WE, Jv_V_WE_W, X_WE_desired, V_WE_desired, e0_W, deta, dq_W  (see ResolvedMotionLaw)
    - V_WE_W        (6, measured hand twist; only for acceleration_feedforward)
    - AsBias_WE_W   (6, J̇θ̇; only for acceleration_feedforward)
    - A_WE_desired  (6, [ω̇_d; p̈_d]; only for acceleration_feedforward)
    output_ports:
    - velocity_command          (nv: θ̇_C)
    - acceleration_feedforward  (nv: d θ̇_C / dt along the measured motion)
    - e_p_W                     (3)
    - K0_used                   (9)

Eq. 20 in Drake's order::

    θ̇_C = J⁺ [ω_d − K0 e0 ;  ṗ_d − Kp e_p]

J⁺ is the inverse for n = 6 and the Moore–Penrose inverse for n > 6 (eq. 19's remark). Kp and
K0 are scalars or symmetric positive-definite 3×3 (K0 acts on e0 in W). Applied to ideal rate
servos this gives eqs. 21–22, ``ṗ = ṗ_d − Kp e_p``, ``ω = ω_d − K0 e0``.

For computed torque (section III, "dynamic control") the servo also needs the command's rate:
``θ̈_ff = J⁺([ω̇_d − K0 ė0 ; p̈_d − Kp ė_p] − J̇θ̇)`` with ``ė_p = ṗ − ṗ_d`` and ė0 from the
measured ω (:func:`qfb_drake.control_terms.feedback_rate`). For n = 6 and θ̇ = θ̇_C this is
exactly d θ̇_C/dt; for n > 6 it omits the rate of change of J⁺ itself.
"""

from __future__ import annotations

import numpy as np

from qfb_drake.control_terms import (
    FeedbackForm, feedback_rate, gain_matrix, position_error, solve_resolved,
)
from qfb_drake.systems.resolved_motion import ResolvedMotionLaw


class ResolvedRateController(ResolvedMotionLaw):
    """Eq. 20 (see the module docstring)."""

    def __init__(
        self,
        num_velocities: int,
        Kp=1.0,
        K0=0.2,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        singular_tolerance: float = 1e-6,
    ):
        ResolvedMotionLaw.__init__(self, num_velocities, feedback, singular_tolerance)
        self._Kp = gain_matrix(Kp, "Kp")
        self._K0 = gain_matrix(K0, "K0")
        self._V_WE = self.DeclareVectorInputPort("V_WE_W", 6)
        self._AsBias = self.DeclareVectorInputPort("AsBias_WE_W", 6)
        self._A_desired = self.DeclareVectorInputPort("A_WE_desired", 6)
        base = {
            p.ticket() for p in (self._X_WE, self._J, self._X_WE_desired, self._V_desired, self._e0)
        }
        self.DeclareVectorOutputPort(
            "velocity_command", num_velocities,
            lambda c, out: out.SetFromVector(self.velocity_command(c)),
            prerequisites_of_calc=base,
        )
        self.DeclareVectorOutputPort(
            "acceleration_feedforward", num_velocities,
            lambda c, out: out.SetFromVector(self.acceleration_feedforward(c)),
            prerequisites_of_calc=base | {
                p.ticket() for p in (self._V_WE, self._AsBias, self._A_desired, self._deta, self._dq_W)
            },
        )
        self.DeclareVectorOutputPort(
            "K0_used", 9, lambda c, out: out.SetFromVector(self._K0.ravel()),
            prerequisites_of_calc={self.nothing_ticket()},
        )

    def commanded_twist(self, context) -> np.ndarray:
        """The bracket of eq. 20, ``[ω_d − K0 e0; ṗ_d − Kp e_p]`` (the hand twist commanded)."""
        V_d = self._V_desired.Eval(context)
        return np.concatenate((
            V_d[:3] - self._K0 @ self._e0.Eval(context),
            V_d[3:] - self._Kp @ self.position_error(context),
        ))

    def velocity_command(self, context) -> np.ndarray:
        """θ̇_C of eq. 20."""
        return solve_resolved(self.jacobian(context), self.commanded_twist(context),
                              self._singular_tolerance)

    def acceleration_feedforward(self, context) -> np.ndarray:
        """d θ̇_C/dt along the measured motion (module docstring)."""
        V_WE = self._V_WE.Eval(context)
        V_d = self._V_desired.Eval(context)
        A_d = self._A_desired.Eval(context)
        e0_dot = feedback_rate(
            self._feedback, self._deta.Eval(context)[0], self._dq_W.Eval(context), V_WE[:3], V_d[:3]
        )
        ep_dot = position_error(V_WE[3:], V_d[3:])
        A = np.concatenate((A_d[:3] - self._K0 @ e0_dot, A_d[3:] - self._Kp @ ep_dot))
        return solve_resolved(
            self.jacobian(context), A - self._AsBias.Eval(context), self._singular_tolerance
        )
