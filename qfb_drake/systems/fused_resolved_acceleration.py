"""FusedResolvedAcceleration: eq. 34 with its kinematics and quaternion error in one evaluation.

.. pydrake_system::

    name: FusedResolvedAcceleration
    input_ports:
    - estimated_state
    - X_WE_desired, quaternion_desired, V_WE_desired, A_WE_desired  (without ``path``)
    output_ports:
    - desired_acceleration  (nv: θ̈_C of eq. 34; connects to Drake's InverseDynamics)
    - desired_acceleration_held  (nv: sampled and held; only with ``hold_command``)
    - limit_telemetry       (5; only with ``limits``, as ResolvedAccelerationController's)
    - K0_used               (9: the 3×3 gain applied to e0, eq. 40 or 44)
    - X_WE, p_WE_W, Jv_V_WE_W, V_WE_W, AsBias_WE_W, quaternion_measured, deta, dq_D, dq_W,
      e0_W, phi, V, h, switch_count, e_p_W, inverse_telemetry   (FusedResolvedMotion; its
      twist V = J θ̇ measured, as in ResolvedAccelerationController)

The same numbers as :class:`~qfb_drake.systems.ResolvedAccelerationController` fed by
HandKinematics and QuaternionError, from the same function
(:func:`qfb_drake.core.laws.acceleration_command`)::

    θ̈_C = J⁺ ([ω̇_d − Kw (ω − ω_d) − K0 e0 ; p̈_d − Kv (ṗ − ṗ_d) − Kp e_p] − J̇θ̇)   (eq. 34)
          (− (I − J⁺J) K_n θ̇)

with K0 = k0 (eq. 40) or k0 (2 δη)⁻¹ bounded by ``deta_min`` (eq. 44,
:func:`qfb_drake.core.formulas.k0_used`). With ``limits`` the command is
:func:`~qfb_drake.core.laws.limited_acceleration_command`'s.
"""

from __future__ import annotations

import numpy as np

from qfb_drake.core import laws
from qfb_drake.core.gains import LawGains
from qfb_drake.core.limits import telemetry as limit_telemetry
from qfb_drake.systems.fused_resolved_motion import FusedResolvedMotion

_EYE = np.eye(3).ravel()


class FusedResolvedAcceleration(FusedResolvedMotion):
    """Eq. 34 with eq. 40 or 44, fused (module docstring)."""

    def __init__(self, model, gains: LawGains, hold_command: bool = False, **kwargs):
        FusedResolvedMotion.__init__(self, model, True, gains, True,
                                     needs_acceleration_desired=True, **kwargs)
        self._declare_command("desired_acceleration", self.num_velocities)
        if hold_command:
            self._declare_held_command("desired_acceleration")
        self._declare_update_event()
        self.DeclareVectorOutputPort(
            "K0_used", 9,
            lambda c, out: out.SetFromVector(laws.k0_used(self.gains(c), self._tick.Eval(c).deta) * _EYE),
            prerequisites_of_calc={self._tick.ticket()},
        )

    def _telemetry_rates(self, t) -> np.ndarray:
        return t.x[self._nq:]  # θ̇ measured, as the modular law

    def _calc_law(self, t) -> None:
        if self._limits is None:
            t.commands["desired_acceleration"] = laws.acceleration_command(
                t.inverse, t.A_d, t.sample.V_WE_W, t.V_d, t.e0, t.e_p, t.deta, t.sample.AsBias_WE_W,
                t.gains, t.x[self._nq:])
            return
        limited, steering = laws.limited_acceleration_command(
            t.inverse, t.A_d, t.sample.V_WE_W, t.V_d, t.e0, t.e_p, t.deta, t.sample.AsBias_WE_W,
            t.gains, t.x[:self._nq], t.x[self._nq:], self._limits)
        t.commands["desired_acceleration"] = limited.command
        t.commands["limit_telemetry"] = limit_telemetry(limited, steering)
