"""The two laws as functions of one tick.

:func:`rate_command`, :func:`rate_feedforward` and :func:`acceleration_command` are eqs. 20
and 34 with their J⁺ (:class:`~qfb_drake.core.inverse.ResolvedInverse`) and optional null-space
terms; the modular laws (``qfb_drake.systems.resolved_rate`` / ``resolved_acceleration``) and
the fused ones (``qfb_drake.systems.fused_*``) call these and only these. The brackets
themselves are in :mod:`qfb_drake.core.formulas`.
"""

from __future__ import annotations

import numpy as np

from qfb_drake.core import formulas as f
from qfb_drake.core.gains import LawGains
from qfb_drake.core.inverse import JointRanges, ResolvedInverse, joint_centring_gradient


def rate_command(inverse: ResolvedInverse, V_d, e0, e_p, gains: LawGains, q=None,
                 ranges: JointRanges | None = None) -> np.ndarray:
    """Eq. 20: ``θ̇_C = J⁺ [ω_d − K0 e0 ; ṗ_d − Kp e_p]`` (+ ``N k ∇H`` with a null-space gain)."""
    command = inverse.solve(np.array(f.rate_twist(V_d, e0, e_p, gains.K0, gains.Kp)))
    if gains.nullspace_gain > 0.0 and ranges is not None:
        command = command + inverse.project(gains.nullspace_gain * joint_centring_gradient(q, ranges))
    return command


def rate_feedforward(inverse: ResolvedInverse, A_d, V_WE, V_d, deta, dq_W, AsBias,
                     gains: LawGains) -> np.ndarray:
    """``θ̈_ff = J⁺ ([ω̇_d − K0 ė0 ; p̈_d − Kp ė_p] − J̇θ̇)``: d θ̇_C/dt along the measured motion
    (exact for n = 6 and θ̇ = θ̇_C; for n > 6 it omits the rate of J⁺ itself)."""
    e0_dot = f.feedback_rate(gains.feedback, deta, dq_W, V_WE[0:3], V_d[0:3])
    ep_dot = f.position_error(V_WE[3:6], V_d[3:6])
    A = np.array(f.rate_twist(A_d, e0_dot, ep_dot, gains.K0, gains.Kp))
    return inverse.solve(A - AsBias)


def k0_used(gains: LawGains, deta) -> float:
    """The scalar K0 the acceleration law applies (eq. 40 or 44, :func:`formulas.k0_used`)."""
    return f.k0_used(gains.feedback, gains.k0, deta, gains.deta_min)


def acceleration_command(inverse: ResolvedInverse, A_d, V_WE, V_d, e0, e_p, deta, AsBias,
                         gains: LawGains, v=None) -> np.ndarray:
    """Eq. 34: ``θ̈_C = J⁺ ([ω̇_d − Kw Δω − K0 e0 ; p̈_d − Kv Δṗ − Kp e_p] − J̇θ̇)``
    (− ``N K_n θ̇`` with a null-space damping)."""
    A = np.array(f.acceleration_twist(A_d, V_WE, V_d, e0, e_p, k0_used(gains, deta),
                                      gains.Kw, gains.Kv, gains.Kp))
    command = inverse.solve(A - AsBias)
    if gains.nullspace_damping > 0.0 and v is not None:
        command = command - inverse.project(gains.nullspace_damping * np.asarray(v))
    return command
