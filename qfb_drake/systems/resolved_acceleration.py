"""ResolvedAccelerationController: Yuan's resolved-acceleration law, eq. 34 with eq. 40 or 44.

.. pydrake_system::

    name: ResolvedAccelerationController
    input_ports:
    - X_WE, Jv_V_WE_W, X_WE_desired, V_WE_desired, e0_W, deta, dq_W  (see ResolvedMotionLaw)
    - V_WE_W           (6, measured hand twist [ω; ṗ] = J θ̇)
    - AsBias_WE_W      (6, J̇θ̇)
    - A_WE_desired     (6, [ω̇_d; p̈_d])
    - estimated_state  ([q; v]; only with a null-space damping or limits)
    output_ports:
    - desired_acceleration  (nv: θ̈_C; connects to Drake's InverseDynamics)
    - e_p_W                 (3)
    - K0_used               (9)
    - inverse_telemetry     (6: σ_min, σ_max, λ², sign det J, ‖J θ̇‖, row-space ‖θ̇‖)
    - limit_telemetry       (5, only with limits: α, β, joint, kind, ‖steering‖)

Eq. 34 in Drake's order (:func:`qfb_drake.core.laws.acceleration_command`)::

    θ̈_C = J⁺ ([ω̇_d − Kω (ω − ω_d) − K0 e0 ;  p̈_d − Kv (ṗ − ṗ_d) − Kp e_p] − J̇θ̇)
           (− (I − J⁺J) K_n θ̇ with a null-space damping, n > 6)

K0 is chosen by the feedback form so that V of eq. 37 satisfies eq. 41,
``V̇ = −(ω − ω_d)ᵀ Kω (ω − ω_d)`` (:func:`qfb_drake.core.formulas.k0_used`):

* QUATERNION, e0 = δq: ``K0 = k0 I`` (eq. 40 is k0 = 1, the default; a scalar k0 scales the
  quaternion part of V).
* EULER_ROTATION, e0 = 2 δη δq: ``K0 = k0 (2 δη)⁻¹ I`` (eq. 44). It is unbounded as δη → 0
  (180°): here |δη| is bounded below by ``deta_min`` (default 1e-3, i.e. within 0.11° of 180°
  the gain stops growing at k0/(2·deta_min) = 500 k0), and the gain actually used is the
  ``K0_used`` output.
* LOGARITHM, e0 = φ r: ``K0 = k0 I``. Eq. 37's V̇ then keeps the term Δωᵀ k0 (δq − φ r),
  of either sign, but ``k0 φ²/2 + ½‖ω − ω_d‖²`` has V̇ = −Δωᵀ Kω Δω, and about a fixed axis
  the error obeys the linear φ̈ + Kω φ̇ + k0 φ = 0 (docs/error_forms.md).

With ``limits`` (:class:`qfb_drake.core.limits.JointBounds`) θ̈_C is kept inside the joint
acceleration and velocity limits and the position range over the held step (the state after it
can still stop inside the range), by α ∈ [0, 1] on the hand's acceleration, the null-space
steering and, when even coasting would break a limit, the per-joint brake
(:func:`qfb_drake.core.laws.limited_acceleration_command`).
"""

from __future__ import annotations

import numpy as np

from qfb_drake.core import laws
from qfb_drake.core.gains import LawGains
from qfb_drake.core.inverse import InverseSettings
from qfb_drake.core.limits import JointBounds
from qfb_drake.systems.resolved_motion import ResolvedMotionLaw


class ResolvedAccelerationController(ResolvedMotionLaw):
    """Eq. 34 with eq. 40 or 44 (see the module docstring)."""

    def __init__(self, num_velocities: int, gains: LawGains = LawGains.make(K0=1.0),
                 inverse: InverseSettings = InverseSettings(), update_period: float = 0.0,
                 num_positions: int | None = None, limits: JointBounds | None = None):
        ResolvedMotionLaw.__init__(self, num_velocities, gains, inverse, update_period, scalar_K0=True)
        self._V_WE = self.DeclareVectorInputPort("V_WE_W", 6)
        self._AsBias = self.DeclareVectorInputPort("AsBias_WE_W", 6)
        self._A_desired = self.DeclareVectorInputPort("A_WE_desired", 6)
        self._state, self._limits = None, limits
        prerequisites = {
            p.ticket() for p in (
                self._X_WE, self._J, self._X_WE_desired, self._V_desired, self._e0,
                self._deta, self._V_WE, self._AsBias, self._A_desired,
            )
        } | {self.all_parameters_ticket(), self.all_state_ticket()}
        if gains.nullspace_damping > 0.0 or limits is not None:
            nq = num_positions if num_positions is not None else num_velocities
            self._nq = nq
            self._state = self.DeclareVectorInputPort("estimated_state", nq + num_velocities)
            prerequisites.add(self._state.ticket())
        if limits is not None:
            self._declare_limited(self.limited, prerequisites)
        self.DeclareVectorOutputPort(
            "desired_acceleration", num_velocities,
            lambda c, out: out.SetFromVector(self.desired_acceleration(c)),
            prerequisites_of_calc=prerequisites,
        )
        # Telemetry of the measured joint rates, from the V_WE_W input V = J θ̇ (row-space part).
        self._declare_inverse_telemetry(lambda c: self._inverse.Eval(c).row_rates(self._V_WE.Eval(c)),
                                        {self._V_WE.ticket()})
        self.DeclareVectorOutputPort(
            "K0_used", 9, lambda c, out: out.SetFromVector(self.k0_used(c) * np.eye(3).ravel()),
            prerequisites_of_calc={self._deta.ticket(), self.all_parameters_ticket()},
        )

    def nullspace_inputs(self) -> list:
        """``estimated_state`` ([q; v] for the self-motion damping and the limits), when the
        law damps it or has limits."""
        return [self._state] if self._state is not None else []

    def k0_used(self, context) -> float:
        """The scalar K0 applied: k0 (eq. 40) or k0 (2 δη)⁻¹ with the bound (eq. 44)."""
        return laws.k0_used(self.gains(context), self._deta.Eval(context)[0])

    def commanded_acceleration(self, context) -> np.ndarray:
        """The bracket of eq. 34: the hand spatial acceleration commanded (eqs. 35–36)."""
        return laws.acceleration_bracket(
            self._A_desired.Eval(context), self._V_WE.Eval(context), self._V_desired.Eval(context),
            self._e0.Eval(context), self.position_error(context), self._deta.Eval(context)[0],
            self.gains(context))

    def desired_acceleration(self, context) -> np.ndarray:
        """θ̈_C of eq. 34 (kept inside the limits, with limits)."""
        if self._limits is not None:
            return self._limited.Eval(context)[0].command
        v = self._state.Eval(context)[self._nq:] if self._state is not None else None
        return laws.acceleration_command(
            self.inverse(context), self._A_desired.Eval(context), self._V_WE.Eval(context),
            self._V_desired.Eval(context), self._e0.Eval(context), self.position_error(context),
            self._deta.Eval(context)[0], self._AsBias.Eval(context), self.gains(context), v)

    def limited(self, context):
        """``(LimitedCommand, ‖steering‖)`` of :func:`qfb_drake.core.laws.limited_acceleration_command`."""
        x = self._state.Eval(context)
        return laws.limited_acceleration_command(
            self.inverse(context), self._A_desired.Eval(context), self._V_WE.Eval(context),
            self._V_desired.Eval(context), self._e0.Eval(context), self.position_error(context),
            self._deta.Eval(context)[0], self._AsBias.Eval(context), self.gains(context),
            x[:self._nq], x[self._nq:], self._limits)
