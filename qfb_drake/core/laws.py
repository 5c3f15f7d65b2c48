"""The two laws as functions of one tick.

:func:`rate_command`, :func:`rate_feedforward` and :func:`acceleration_command` are eqs. 20
and 34 with their J⁺ (:class:`~qfb_drake.core.inverse.ResolvedInverse`) and optional null-space
terms; the modular laws (``qfb_drake.systems.resolved_rate`` / ``resolved_acceleration``) and
the fused ones (``qfb_drake.systems.fused_*``) call these and only these. The brackets
themselves are in :mod:`qfb_drake.core.formulas`.

:func:`limited_rate_command` and :func:`limited_acceleration_command` are the same laws kept
inside joint limits (:mod:`qfb_drake.core.limits`): the unlimited command, the part J⁺ of the
hand command, the null-space steering (n > 6) and the scaling α, β; with no limit active they
return the unlimited command itself.
"""

from __future__ import annotations

import numpy as np

from qfb_drake.core import formulas as f
from qfb_drake.core.gains import LawGains
from qfb_drake.core import limits
from qfb_drake.core.inverse import JointRanges, ResolvedInverse, joint_centring_gradient
from qfb_drake.core.limits import JointBounds, LimitedCommand


def _rate_parts(inverse: ResolvedInverse, V_d, e0, e_p, gains: LawGains, q, ranges):
    """``(J⁺ V, θ̇_C)`` of eq. 20: the hand command's part and the whole command."""
    task = inverse.solve(np.array(f.rate_twist(V_d, e0, e_p, gains.K0, gains.Kp)))
    command = task
    if gains.nullspace_gain > 0.0 and ranges is not None:
        command = command + inverse.project(gains.nullspace_gain * joint_centring_gradient(q, ranges))
    return task, command


def rate_command(inverse: ResolvedInverse, V_d, e0, e_p, gains: LawGains, q=None,
                 ranges: JointRanges | None = None) -> np.ndarray:
    """Eq. 20: ``θ̇_C = J⁺ [ω_d − K0 e0 ; ṗ_d − Kp e_p]`` (+ ``N k ∇H`` with a null-space gain)."""
    return _rate_parts(inverse, V_d, e0, e_p, gains, q, ranges)[1]


def _steered(inverse: ResolvedInverse, command, q, bounds: JointBounds, goal):
    """``command`` + the null-space steering of :func:`limits.steering_push` toward
    ``goal(depth)``, and its norm; the command itself and 0 for n = 6 (no null space) or with
    no joint in a steering zone. One run (n,) or runs (N, n) (``inverse`` a
    :class:`~qfb_drake.core.batch_inverse.BatchInverse`)."""
    n = np.shape(command)[-1]
    none = 0.0 if np.ndim(command) == 1 else np.zeros(np.shape(command)[0])
    if n <= 6:
        return command, none
    depth = limits.steering_depth(q, bounds)
    if not depth.any():
        return command, none
    R = inverse.row_space  # (6, n), or (N, 6, n)
    N = np.eye(n) - np.swapaxes(R, -1, -2) @ R
    push = limits.steering_push(N, command, goal(depth), limits.steering_weight(depth, bounds))
    norm = np.sqrt((push * push).sum(axis=-1))
    return command + push, float(norm) if np.ndim(norm) == 0 else norm


def limited_rate_command(inverse: ResolvedInverse, V_d, e0, e_p, gains: LawGains, q,
                         ranges: JointRanges | None, bounds: JointBounds):
    """Eq. 20 kept inside the velocity and position limits over the held step
    (:mod:`qfb_drake.core.limits`): ``(LimitedCommand, ‖steering‖)``; the hand's twist is
    α [ω_d − K0 e0 ; ṗ_d − Kp e_p], and θ̇ = 0 is the stop."""
    task, command = _rate_parts(inverse, V_d, e0, e_p, gains, q, ranges)
    command, steering = _steered(inverse, command, q, bounds, lambda depth: limits.rate_goal(depth, bounds))
    limited = limits.limit_command(command, task, 0.0, limits.rate_bounds(q, bounds))
    return limited, steering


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


def acceleration_bracket(A_d, V_WE, V_d, e0, e_p, deta, gains: LawGains) -> np.ndarray:
    """The bracket of eq. 34, the hand's commanded spatial acceleration (eqs. 35–36), with the
    scalar K0 of :func:`k0_used`."""
    return np.array(f.acceleration_twist(A_d, V_WE, V_d, e0, e_p, k0_used(gains, deta),
                                         gains.Kw, gains.Kv, gains.Kp))


def _acceleration_from(inverse: ResolvedInverse, A, AsBias, gains: LawGains, v) -> np.ndarray:
    command = inverse.solve(A - AsBias)
    if gains.nullspace_damping > 0.0 and v is not None:
        command = command - inverse.project(gains.nullspace_damping * np.asarray(v))
    return command


def acceleration_command(inverse: ResolvedInverse, A_d, V_WE, V_d, e0, e_p, deta, AsBias,
                         gains: LawGains, v=None) -> np.ndarray:
    """Eq. 34: ``θ̈_C = J⁺ ([ω̇_d − Kw Δω − K0 e0 ; p̈_d − Kv Δṗ − Kp e_p] − J̇θ̇)``
    (− ``N K_n θ̇`` with a null-space damping)."""
    A = acceleration_bracket(A_d, V_WE, V_d, e0, e_p, deta, gains)
    return _acceleration_from(inverse, A, AsBias, gains, v)


def limited_acceleration_command(inverse: ResolvedInverse, A_d, V_WE, V_d, e0, e_p, deta, AsBias,
                                 gains: LawGains, q, v, bounds: JointBounds):
    """Eq. 34 kept inside the acceleration, velocity and position limits over the held step
    (:mod:`qfb_drake.core.limits`): ``(LimitedCommand, ‖steering‖)``. With β = 1 the hand's
    acceleration J θ̈ + J̇θ̇ is α times eq. 34's bracket; the stop is the per-joint brake."""
    v = np.asarray(v)
    A = acceleration_bracket(A_d, V_WE, V_d, e0, e_p, deta, gains)
    command = _acceleration_from(inverse, A, AsBias, gains, v)
    command, steering = _steered(inverse, command, q, bounds,
                                 lambda depth: limits.acceleration_goal(depth, v, bounds))
    limited = limits.limit_command(command, inverse.solve(A), limits.acceleration_stop(v, bounds),
                                   limits.acceleration_bounds(q, v, bounds))
    return limited, steering


def limited_feedforward(feedforward: np.ndarray, limited: LimitedCommand) -> np.ndarray:
    """The rate law's θ̈_ff under a scaled command: α θ̈_ff (the rate of α itself omitted)."""
    return feedforward if limited.alpha == 1.0 else limited.alpha * feedforward
