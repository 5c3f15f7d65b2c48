"""ResolvedRateController: Yuan's closed-loop resolved-rate law, eq. 20.

.. pydrake_system::

    name: ResolvedRateController
    input_ports:
    - X_WE, Jv_V_WE_W, X_WE_desired, V_WE_desired, e0_W, deta, dq_W  (see ResolvedMotionLaw)
    - V_WE_W        (6, measured hand twist; only with ``feedforward``)
    - AsBias_WE_W   (6, J̇θ̇; only with ``feedforward``)
    - A_WE_desired  (6, [ω̇_d; p̈_d]; only with ``feedforward``)
    - position      (nq; only with a null-space gain and joint ranges, for ∇H, or with limits)
    output_ports:
    - velocity_command          (nv: θ̇_C)
    - acceleration_feedforward  (nv: d θ̇_C / dt along the measured motion; only with
                                 ``feedforward``, for the servo under computed torque)
    - e_p_W                     (3)
    - K0_used                   (9)
    - inverse_telemetry         (6: σ_min, σ_max, λ², sign det J, ‖J θ̇_C‖, row-space ‖θ̇_C‖)
    - limit_telemetry           (5, only with limits: α, β, joint, kind, ‖steering‖)

Eq. 20 in Drake's order (:func:`qfb_drake.core.laws.rate_command`)::

    θ̇_C = J⁺ [ω_d − K0 e0 ;  ṗ_d − Kp e_p]   (+ (I − J⁺J) k ∇H, Liégeois 1977, n > 6)

J⁺ is the inverse for n = 6 and the Moore–Penrose inverse for n > 6 (eq. 19's remark), or the
damped least-squares inverse (:mod:`qfb_drake.core.inverse`). Kp and K0 are scalars or symmetric
positive-definite 3×3 (K0 acts on e0 in W), kept in the Context (:meth:`set_gains`). Applied
to ideal rate servos this gives eqs. 21–22, ``ṗ = ṗ_d − Kp e_p``, ``ω = ω_d − K0 e0``.

For computed torque (section III, "dynamic control") the servo also needs the command's rate:
``θ̈_ff = J⁺([ω̇_d − K0 ė0 ; p̈_d − Kp ė_p] − J̇θ̇)`` with ``ė_p = ṗ − ṗ_d`` and ė0 from the
measured ω (:func:`qfb_drake.core.laws.rate_feedforward`). For n = 6 and θ̇ = θ̇_C this is exactly
d θ̇_C/dt; for n > 6 it omits the rate of change of J⁺ itself.

With ``limits`` (:class:`qfb_drake.core.limits.JointBounds`) the command is kept inside the
joint velocity limits and the position range over the held step, by α ∈ [0, 1] on the hand's
twist and the null-space steering (:func:`qfb_drake.core.laws.limited_rate_command`); the
feed-forward is scaled by α too. ``limit_telemetry`` says how (:data:`~qfb_drake.core.limits.LIMIT_TELEMETRY`).
"""

from __future__ import annotations

import numpy as np
from qfb_drake.core import formulas as f
from qfb_drake.core import laws
from qfb_drake.core.gains import LawGains
from qfb_drake.core.inverse import InverseSettings, JointRanges
from qfb_drake.core.limits import JointBounds
from qfb_drake.systems.resolved_motion import ResolvedMotionLaw


class ResolvedRateController(ResolvedMotionLaw):
    """Eq. 20 (see the module docstring)."""

    def __init__(self, num_velocities: int, gains: LawGains = LawGains(),
                 inverse: InverseSettings = InverseSettings(), update_period: float = 0.0,
                 joint_ranges: JointRanges | None = None, limits: JointBounds | None = None,
                 feedforward: bool = True):
        ResolvedMotionLaw.__init__(self, num_velocities, gains, inverse, update_period, scalar_K0=False)
        self._ranges, self._limits = joint_ranges, limits
        base = {
            p.ticket() for p in (self._X_WE, self._J, self._X_WE_desired, self._V_desired, self._e0)
        } | {self.all_parameters_ticket(), self.all_state_ticket()}
        self._position = None
        if joint_ranges is not None or limits is not None:
            nq = len(joint_ranges.lower if joint_ranges is not None else limits.position_lower)
            self._position = self.DeclareVectorInputPort("position", nq)
            base.add(self._position.ticket())
        if limits is not None:
            self._declare_limited(self.limited, base)
        command = self.DeclareVectorOutputPort(
            "velocity_command", num_velocities,
            lambda c, out: out.SetFromVector(self.velocity_command(c)),
            prerequisites_of_calc=base,
        )
        # Telemetry of the command's joint rates: V = J θ̇_C (the cached command port).
        self._declare_inverse_telemetry(command.Eval, base)  # θ̇ = the command (cached port)
        if feedforward:  # computed torque: the servo's θ̈_ff needs the measured motion
            self._V_WE = self.DeclareVectorInputPort("V_WE_W", 6)
            self._AsBias = self.DeclareVectorInputPort("AsBias_WE_W", 6)
            self._A_desired = self.DeclareVectorInputPort("A_WE_desired", 6)
            self.DeclareVectorOutputPort(
                "acceleration_feedforward", num_velocities,
                lambda c, out: out.SetFromVector(self.acceleration_feedforward(c)),
                prerequisites_of_calc=base | {
                    p.ticket() for p in (self._V_WE, self._AsBias, self._A_desired, self._deta, self._dq_W)
                },
            )
        self.DeclareVectorOutputPort(
            "K0_used", 9, lambda c, out: out.SetFromVector(self.gains(c).K0),
            prerequisites_of_calc={self.all_parameters_ticket()},
        )

    def nullspace_inputs(self) -> list:
        """``position`` (q for ∇H of Liégeois's term and for the limits), when the law has
        joint ranges or limits."""
        return [self._position] if self._position is not None else []

    def commanded_twist(self, context) -> np.ndarray:
        """The bracket of eq. 20, ``[ω_d − K0 e0; ṗ_d − Kp e_p]`` (the hand twist commanded)."""
        g = self.gains(context)
        return np.array(f.rate_twist(self._V_desired.Eval(context), self._e0.Eval(context),
                                     self.position_error(context), g.K0, g.Kp))

    def velocity_command(self, context) -> np.ndarray:
        """θ̇_C of eq. 20 (kept inside the limits, with limits)."""
        if self._limits is not None:
            return self._limited.Eval(context)[0].command
        q = self._position.Eval(context) if self._position is not None else None
        return laws.rate_command(self.inverse(context), self._V_desired.Eval(context),
                                 self._e0.Eval(context), self.position_error(context),
                                 self.gains(context), q, self._ranges)

    def limited(self, context):
        """``(LimitedCommand, ‖steering‖)`` of :func:`qfb_drake.core.laws.limited_rate_command`."""
        return laws.limited_rate_command(
            self.inverse(context), self._V_desired.Eval(context), self._e0.Eval(context),
            self.position_error(context), self.gains(context), self._position.Eval(context),
            self._ranges, self._limits)

    def acceleration_feedforward(self, context) -> np.ndarray:
        """d θ̇_C/dt along the measured motion (module docstring; × α with limits)."""
        feedforward = laws.rate_feedforward(
            self.inverse(context), self._A_desired.Eval(context), self._V_WE.Eval(context),
            self._V_desired.Eval(context), self._deta.Eval(context)[0], self._dq_W.Eval(context),
            self._AsBias.Eval(context), self.gains(context))
        if self._limits is None:
            return feedforward
        return laws.limited_feedforward(feedforward, self._limited.Eval(context)[0])
