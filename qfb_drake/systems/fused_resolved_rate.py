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
    - K0_used                   (9)
    - X_WE, p_WE_W, Jv_V_WE_W, (V_WE_W, AsBias_WE_W), quaternion_measured, deta, dq_D, dq_W,
      e0_W, phi, V, h, switch_count, e_p_W   (FusedResolvedMotion)

The same numbers as :class:`~qfb_drake.systems.ResolvedRateController` fed by HandKinematics
and QuaternionError (its docstring has the formulas)::

    θ̇_C  = J⁺ [ω_d − K0 e0 ;  ṗ_d − Kp e_p]                       (eq. 20)
    θ̈_ff = J⁺ ([ω̇_d − K0 ė0 ; p̈_d − Kp ė_p] − J̇θ̇)

With ``Kv_joint`` it also computes :class:`~qfb_drake.systems.JointVelocityServo`'s
``θ̈ = θ̈_ff + Kv_joint (θ̇_C − θ̇)`` (:func:`~qfb_drake.control_terms.velocity_servo`), so that
under computed torque no separate servo system is evaluated each tick.
"""

from __future__ import annotations

from qfb_drake.control_terms import (
    FeedbackForm, feedback_rate_floats, gain_matrix, positive_scalar, velocity_servo,
)
from qfb_drake.systems.fused_resolved_motion import FusedResolvedMotion, block_gain
from qfb_drake.systems.quaternion_error import SignPolicy


class FusedResolvedRate(FusedResolvedMotion):
    """Eq. 20, fused (module docstring)."""

    def __init__(
        self,
        plant,
        frame_E,
        with_velocity: bool,
        Kp=1.0,
        K0=0.2,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        sign_policy: SignPolicy = SignPolicy.SHORTEST,
        hysteresis: float = 0.2,
        update_period: float = 0.0,
        singular_tolerance: float = 1e-6,
        Kv_joint: float | None = None,
        path=None,
        q_WD=None,
        hold_command: bool = False,
    ):
        FusedResolvedMotion.__init__(
            self, plant, frame_E, with_velocity, feedback, sign_policy, hysteresis, update_period,
            singular_tolerance, needs_acceleration_desired=with_velocity, path=path, q_WD=q_WD,
        )
        self._Kp = gain_matrix(Kp, "Kp")
        self._K0 = gain_matrix(K0, "K0")
        self._G = block_gain(self._K0, self._Kp)  # [K0 e0; Kp e_p] = G [e0; e_p]
        if Kv_joint is not None and not with_velocity:
            raise ValueError("Kv_joint (the joint velocity servo) needs with_velocity=True")
        self._Kv_joint = None if Kv_joint is None else positive_scalar(Kv_joint, "Kv_joint")
        nv = self.num_velocities
        self._declare_command("velocity_command", nv)
        if with_velocity:
            self._declare_command("acceleration_feedforward", nv)
        if self._Kv_joint is not None:
            self._declare_command("desired_acceleration", nv)
        if hold_command:
            self._declare_held_command("velocity_command")
        K0_flat = self._K0.ravel()
        self.DeclareVectorOutputPort(
            "K0_used", 9, lambda c, out: out.SetFromVector(K0_flat),
            prerequisites_of_calc={self.nothing_ticket()},
        )

    def _calc_law(self, t) -> None:
        V_d, commands = t.V_d, t.commands
        commands["velocity_command"] = command = t.J_plus.solve(V_d - self._G.dot(t.e0 + t.e_p))
        if not self._with_velocity:
            return
        V_WE = t.V_WE
        e0_dot = feedback_rate_floats(self._feedback, t.deta, t.dq_W, V_WE[:3].tolist(),
                                      V_d[:3].tolist())
        ep_dot = (V_WE[3:] - V_d[3:]).tolist()
        A = t.A_d - self._G.dot(e0_dot + tuple(ep_dot)) - t.AsBias
        commands["acceleration_feedforward"] = feedforward = t.J_plus.solve(A)
        if self._Kv_joint is not None:
            commands["desired_acceleration"] = velocity_servo(t.v, command, feedforward, self._Kv_joint)
