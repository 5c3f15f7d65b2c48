"""FusedResolvedAcceleration: eq. 34 with its kinematics and quaternion error in one evaluation.

.. pydrake_system::

    name: FusedResolvedAcceleration
    input_ports:
    - estimated_state
    - X_WE_desired, quaternion_desired, V_WE_desired, A_WE_desired  (without ``path``)
    output_ports:
    - desired_acceleration  (nv: θ̈_C of eq. 34; connects to Drake's InverseDynamics)
    - desired_acceleration_held  (nv: sampled and held; only with ``hold_command``)
    - K0_used               (9: the 3×3 gain applied to e0, eq. 40 or 44)
    - X_WE, p_WE_W, Jv_V_WE_W, V_WE_W, AsBias_WE_W, quaternion_measured, deta, dq_D, dq_W,
      e0_W, phi, V, h, switch_count, e_p_W   (FusedResolvedMotion)

The same numbers as :class:`~qfb_drake.systems.ResolvedAccelerationController` fed by
HandKinematics and QuaternionError (its docstring has the formulas)::

    θ̈_C = J⁺ ([ω̇_d − Kw (ω − ω_d) − K0 e0 ; p̈_d − Kv (ṗ − ṗ_d) − Kp e_p] − J̇θ̇)   (eq. 34)

with K0 = k0 (eq. 40) or k0 (2 δη)⁻¹ bounded by ``deta_min`` (eq. 44,
:func:`~qfb_drake.control_terms.euler_gain_scale`).
"""

from __future__ import annotations

import numpy as np

from qfb_drake.control_terms import FeedbackForm, euler_gain_scale, gain_matrix, positive_scalar
from qfb_drake.systems.fused_resolved_motion import FusedResolvedMotion, block_gain
from qfb_drake.systems.quaternion_error import SignPolicy


class FusedResolvedAcceleration(FusedResolvedMotion):
    """Eq. 34 with eq. 40 or 44, fused (module docstring)."""

    def __init__(
        self,
        plant,
        frame_E,
        Kp=1.0,
        Kv=2.0,
        Kw=2.0,
        k0: float = 1.0,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        sign_policy: SignPolicy = SignPolicy.SHORTEST,
        hysteresis: float = 0.2,
        update_period: float = 0.0,
        deta_min: float = 1e-3,
        singular_tolerance: float = 1e-6,
        path=None,
        q_WD=None,
        hold_command: bool = False,
    ):
        FusedResolvedMotion.__init__(
            self, plant, frame_E, True, feedback, sign_policy, hysteresis, update_period,
            singular_tolerance, needs_acceleration_desired=True, path=path, q_WD=q_WD,
        )
        self._Kp = gain_matrix(Kp, "Kp")
        self._Gv = block_gain(gain_matrix(Kw, "Kw"), gain_matrix(Kv, "Kv"))
        self._Gp = block_gain(np.eye(3), self._Kp)  # [k0 e0; Kp e_p] = Gp [k0 e0; e_p]
        self._k0 = positive_scalar(k0, "K0 (the scalar k0 of eq. 40/44)")
        self._deta_min = positive_scalar(deta_min, "deta_min")
        self._declare_command("desired_acceleration", self.num_velocities)
        if hold_command:
            self._declare_held_command("desired_acceleration")
        eye = np.eye(3).ravel()
        self.DeclareVectorOutputPort(
            "K0_used", 9, lambda c, out: out.SetFromVector(self._k0_used(self._tick.Eval(c).deta) * eye),
            prerequisites_of_calc={self._tick.ticket()},
        )

    def _k0_used(self, deta: float) -> float:
        if self._feedback is FeedbackForm.QUATERNION:
            return self._k0
        return self._k0 * euler_gain_scale(deta, self._deta_min)

    def _calc_law(self, t) -> None:
        k0 = self._k0_used(t.deta)
        e0x, e0y, e0z = t.e0
        A = (t.A_d - self._Gv.dot(t.V_WE - t.V_d)
             - self._Gp.dot((k0 * e0x, k0 * e0y, k0 * e0z) + t.e_p) - t.AsBias)
        t.commands["desired_acceleration"] = t.J_plus.solve(A)
