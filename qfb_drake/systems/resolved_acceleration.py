"""ResolvedAccelerationController: Yuan's resolved-acceleration law, eq. 34 with eq. 40 or 44.

.. pydrake_system::

    name: ResolvedAccelerationController
    input_ports:
    - X_WE, Jv_V_WE_W, X_WE_desired, V_WE_desired, e0_W, deta, dq_W  (see ResolvedMotionLaw)
    - V_WE_W        (6, measured hand twist [ω; ṗ] = J θ̇)
    - AsBias_WE_W   (6, J̇θ̇)
    - A_WE_desired  (6, [ω̇_d; p̈_d])
    output_ports:
    - desired_acceleration  (nv: θ̈_C; connects to Drake's InverseDynamics)
    - e_p_W                 (3)
    - K0_used               (9)

Eq. 34 in Drake's order::

    θ̈_C = J⁺ ([ω̇_d − Kω (ω − ω_d) − K0 e0 ;  p̈_d − Kv (ṗ − ṗ_d) − Kp e_p] − J̇θ̇)

K0 is chosen by the feedback form so that V of eq. 37 satisfies eq. 41,
``V̇ = −(ω − ω_d)ᵀ Kω (ω − ω_d)``:

* QUATERNION, e0 = δq: ``K0 = k0 I`` (eq. 40 is k0 = 1, the default; a scalar k0 scales the
  quaternion part of V).
* EULER_ROTATION, e0 = 2 δη δq: ``K0 = k0 (2 δη)⁻¹ I`` (eq. 44). It is unbounded as δη → 0
  (180°): here |δη| is bounded below by ``deta_min`` (default 1e-3, i.e. within 0.11° of 180°
  the gain stops growing at k0/(2·deta_min) = 500 k0), and the gain actually used is the
  ``K0_used`` output.
"""

from __future__ import annotations

import numpy as np

from qfb_drake.control_terms import (
    FeedbackForm, euler_gain_scale, gain_matrix, position_error, positive_scalar, solve_resolved,
)
from qfb_drake.systems.resolved_motion import ResolvedMotionLaw


class ResolvedAccelerationController(ResolvedMotionLaw):
    """Eq. 34 with eq. 40 or 44 (see the module docstring)."""

    def __init__(
        self,
        num_velocities: int,
        Kp=1.0,
        Kv=2.0,
        Kw=2.0,
        k0: float = 1.0,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        deta_min: float = 1e-3,
        singular_tolerance: float = 1e-6,
    ):
        ResolvedMotionLaw.__init__(self, num_velocities, feedback, singular_tolerance)
        self._Kp = gain_matrix(Kp, "Kp")
        self._Kv = gain_matrix(Kv, "Kv")
        self._Kw = gain_matrix(Kw, "Kw")
        self._k0 = positive_scalar(k0, "K0 (the scalar k0 of eq. 40/44)")
        self._deta_min = positive_scalar(deta_min, "deta_min")
        self._V_WE = self.DeclareVectorInputPort("V_WE_W", 6)
        self._AsBias = self.DeclareVectorInputPort("AsBias_WE_W", 6)
        self._A_desired = self.DeclareVectorInputPort("A_WE_desired", 6)
        self.DeclareVectorOutputPort(
            "desired_acceleration", num_velocities,
            lambda c, out: out.SetFromVector(self.desired_acceleration(c)),
            prerequisites_of_calc={
                p.ticket() for p in (
                    self._X_WE, self._J, self._X_WE_desired, self._V_desired, self._e0,
                    self._deta, self._V_WE, self._AsBias, self._A_desired,
                )
            },
        )
        self.DeclareVectorOutputPort(
            "K0_used", 9, lambda c, out: out.SetFromVector(self.k0_used(c) * np.eye(3).ravel()),
            prerequisites_of_calc={self._deta.ticket()},
        )

    def k0_used(self, context) -> float:
        """The scalar K0 applied: k0 (eq. 40) or k0 (2 δη)⁻¹ with the bound (eq. 44)."""
        if self._feedback is FeedbackForm.QUATERNION:
            return self._k0
        return self._k0 * euler_gain_scale(self._deta.Eval(context)[0], self._deta_min)

    def commanded_acceleration(self, context) -> np.ndarray:
        """The bracket of eq. 34: the hand spatial acceleration commanded (eqs. 35–36)."""
        V_WE = self._V_WE.Eval(context)
        V_d = self._V_desired.Eval(context)
        A_d = self._A_desired.Eval(context)
        return np.concatenate((
            A_d[:3] - self._Kw @ (V_WE[:3] - V_d[:3]) - self.k0_used(context) * self._e0.Eval(context),
            A_d[3:] - self._Kv @ position_error(V_WE[3:], V_d[3:])
            - self._Kp @ self.position_error(context),
        ))

    def desired_acceleration(self, context) -> np.ndarray:
        """θ̈_C of eq. 34."""
        return solve_resolved(
            self.jacobian(context),
            self.commanded_acceleration(context) - self._AsBias.Eval(context),
            self._singular_tolerance,
        )
