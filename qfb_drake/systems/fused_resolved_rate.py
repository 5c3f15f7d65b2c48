"""FusedResolvedRate: eq. 20 with its kinematics and quaternion error in one evaluation per tick.

.. pydrake_system::

    name: FusedResolvedRate
    input_ports:
    - position | estimated_state
    - X_WE_desired, quaternion_desired, V_WE_desired  (without ``path``)
    - A_WE_desired  (6; without ``path`` and with_velocity, for acceleration_feedforward)
    output_ports:
    - velocity_command          (nv: θ̇_C, eq. 20)
    - velocity_command_held     (nv: θ̇_C sampled and held; only with ``hold_command``)
    - acceleration_feedforward  (nv: d θ̇_C / dt along the measured motion; only with_velocity)
    - desired_acceleration      (nv: θ̈_ff + Kv_joint (θ̇_C − θ̇); only with Kv_joint)
    - limit_telemetry           (5; only with ``limits``, as ResolvedRateController's)
    - K0_used                   (9)
    - X_WE, p_WE_W, Jv_V_WE_W, (V_WE_W, AsBias_WE_W), quaternion_measured, deta, dq_D, dq_W,
      e0_W, phi, V, h, switch_count, e_p_W, inverse_telemetry   (FusedResolvedMotion; its
      twist V = J θ̇_C, as in ResolvedRateController)

The same numbers as :class:`~qfb_drake.systems.ResolvedRateController` fed by HandKinematics
and QuaternionError, from the same functions (:func:`qfb_drake.core.laws.rate_command`,
:func:`~qfb_drake.core.laws.rate_feedforward`, :func:`qfb_drake.core.formulas.velocity_servo`)::

    θ̇_C  = J⁺ [ω_d − K0 e0 ;  ṗ_d − Kp e_p]   (+ (I − J⁺J) k ∇H)     (eq. 20)
    θ̈_ff = J⁺ ([ω̇_d − K0 ė0 ; p̈_d − Kp ė_p] − J̇θ̇)

With ``Kv_joint`` it also computes :class:`~qfb_drake.systems.JointVelocityServo`'s
``θ̈ = θ̈_ff + Kv_joint (θ̇_C − θ̇)``, so that under computed torque no separate servo system is
evaluated each tick. With ``limits`` the command is
:func:`~qfb_drake.core.laws.limited_rate_command`'s and θ̈_ff is scaled by its α.
"""

from __future__ import annotations

from qfb_drake.core import formulas as f
from qfb_drake.core import laws
from qfb_drake.core.gains import LawGains
from qfb_drake.core.gains import positive_scalar
from qfb_drake.core.limits import telemetry as limit_telemetry
from qfb_drake.systems.fused_resolved_motion import FusedResolvedMotion


class FusedResolvedRate(FusedResolvedMotion):
    """Eq. 20, fused (module docstring). ``gains``: :class:`qfb_drake.core.gains.LawGains`; the other
    keywords are :class:`FusedResolvedMotion`'s."""

    def __init__(self, model, with_velocity: bool, gains: LawGains, Kv_joint: float | None = None,
                 hold_command: bool = False, joint_ranges=None, **kwargs):
        FusedResolvedMotion.__init__(self, model, with_velocity, gains, False,
                                     needs_acceleration_desired=with_velocity, **kwargs)
        if Kv_joint is not None and not with_velocity:
            raise ValueError("Kv_joint (the joint velocity servo) needs with_velocity=True")
        self._Kv_joint = None if Kv_joint is None else positive_scalar(Kv_joint, "Kv_joint")
        self._ranges = joint_ranges
        nv = self.num_velocities
        self._declare_command("velocity_command", nv)
        if with_velocity:
            self._declare_command("acceleration_feedforward", nv)
        if self._Kv_joint is not None:
            self._declare_command("desired_acceleration", nv)
        if hold_command:
            self._declare_held_command("velocity_command")
        self._declare_update_event()
        self.DeclareVectorOutputPort(
            "K0_used", 9, lambda c, out: out.SetFromVector(self.gains(c).K0),
            prerequisites_of_calc={self.all_parameters_ticket()},
        )

    def _telemetry_rates(self, t):
        return t.commands["velocity_command"]  # θ̇_C, as the modular law

    def _calc_law(self, t) -> None:
        q = t.x[: self._nq]
        commands = t.commands
        limited = None
        if self._limits is None:
            command = laws.rate_command(t.inverse, t.V_d, t.e0, t.e_p, t.gains, q, self._ranges)
        else:
            limited, steering = laws.limited_rate_command(
                t.inverse, t.V_d, t.e0, t.e_p, t.gains, q, self._ranges, self._limits)
            command = limited.command
            commands["limit_telemetry"] = limit_telemetry(limited, steering)
        commands["velocity_command"] = command
        if not self._with_velocity:
            return
        commands["acceleration_feedforward"] = feedforward = laws.rate_feedforward(
            t.inverse, t.A_d, t.sample.V_WE_W, t.V_d, t.deta, t.dq_W, t.sample.AsBias_WE_W, t.gains)
        if limited is not None:
            commands["acceleration_feedforward"] = feedforward = laws.limited_feedforward(feedforward, limited)
        if self._Kv_joint is not None:
            commands["desired_acceleration"] = f.velocity_servo(
                t.x[self._nq:], command, feedforward, self._Kv_joint)
