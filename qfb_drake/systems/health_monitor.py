r"""HealthMonitor: the run-health peaks, taken at every control tick (not from the decimated log).

.. pydrake_system::

    name: HealthMonitor
    input_ports:
    - estimated_state    ([q; v], nq + nv; with joint limits)
    - e_p_W              (3: e_p of eq. 2)
    - phi                (1: error angle φ, in [0, 2π])
    - Jv_V_WE_W          (numpy 6 × nv, abstract; with joint limits)
    - generalized_force  (nv: commanded torque; only with ``with_torque``)

No output ports: the peaks live in the discrete state and are read after the run with
:meth:`HealthMonitor.run_health` (a :class:`qfb_drake.health.RunHealth`).

Every ``period`` (the control period; every integrator step when it is 0) one discrete update
reads the inputs and keeps

* ‖e_p‖ at the first tick and its peak (with the time);
* the physical error angle min(φ, 2π − φ) at the last tick and, with a closed form
  (:func:`qfb_drake.health.closed_form_reference`), the largest gap to it;
* σ_min/σ_max of J (numpy SVD and det of the ``Jv_V_WE_W`` input, one path for every law and
  backend: the laws' ``inverse_telemetry`` carries σ but not det J, so J is read instead, at the
  cost of a second SVD per tick) at its worst, and the singularity-between-ticks
  tests of :func:`qfb_drake.health.singularity_between_ticks` against the previous tick (det J,
  σ and ‖J v‖ of the previous tick are kept): counts and first times;
* per joint: peak |θ̇_i| and peak θ̇_i / velocity limit, the largest distance past the position
  limits (when, and when first past), and under computed torque the peak |τ_i| commanded and the
  first time any |τ_i| exceeded its effort limit.

Joint limits (:class:`qfb_drake.health.JointLimits`) are given at construction, read from the
plant (``position_lower_limits()``, ``velocity_upper_limits()``, the actuators'
``effort_limit()``). Without them (the free hand) only e_p and φ are watched.

The update sees the state at the tick before any other system's update at that tick (Drake
evaluates all simultaneous discrete updates on the same context), so a held command θ̇_C shows in
v one tick after it is computed; :meth:`HealthMonitor.record_final` takes one last reading at the
end of the run.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from qfb_drake.health import (
    JacobianTick, JointLimits, ReferenceAngle, RunHealth, jacobian_tick, limit_excess,
    physical_angle, row_space_speed, singularity_between_ticks, speed_ratio,
)

# Scalar slots of the discrete state; the per-joint blocks follow (see _PER_JOINT).
_SCALARS = ("ticks", "ep0", "ep_peak", "ep_peak_t", "gap_peak", "gap_peak_t", "final_angle",
            "sigma_worst", "sigma_worst_t", "prev_det", "prev_sigma_min", "prev_sigma_max",
            "prev_twist", "det_flips", "det_flip_t", "rate_jumps", "rate_jump_t", "sat_t")
_PER_JOINT = ("speed_peak", "ratio_peak", "excess_peak", "excess_t", "breach_t", "torque_peak")
(_TICKS, _EP0, _EP_PEAK, _EP_PEAK_T, _GAP_PEAK, _GAP_PEAK_T, _FINAL_ANGLE, _SIGMA_WORST,
 _SIGMA_WORST_T, _PREV_DET, _PREV_SIGMA_MIN, _PREV_SIGMA_MAX, _PREV_TWIST, _DET_FLIPS, _DET_FLIP_T,
 _RATE_JUMPS, _RATE_JUMP_T, _SAT_T) = range(len(_SCALARS))
_NAN = math.nan


class HealthMonitor(LeafSystem):
    """Per-tick health peaks (module docstring)."""

    def __init__(self, limits: JointLimits | None, period: float, small_ratio: float,
                 reference: ReferenceAngle | None = None, with_torque: bool = False):
        LeafSystem.__init__(self)
        self._limits = limits
        self._reference = reference
        self._small_ratio = float(small_ratio)
        n = len(limits.names) if limits is not None else 0
        self._n = n
        self._slot = {name: i for i, name in enumerate(_SCALARS)}
        self._block = {name: slice(len(_SCALARS) + k * n, len(_SCALARS) + (k + 1) * n)
                       for k, name in enumerate(_PER_JOINT)}
        initial = np.zeros(len(_SCALARS) + len(_PER_JOINT) * n)
        for name in ("ep0", "ep_peak", "ep_peak_t", "gap_peak_t", "final_angle", "sigma_worst_t",
                     "det_flip_t", "rate_jump_t", "sat_t", "prev_det", "prev_sigma_min",
                     "prev_sigma_max", "prev_twist"):
            initial[self._slot[name]] = _NAN
        initial[self._slot["sigma_worst"]] = math.inf
        for name in ("excess_t", "breach_t"):
            initial[self._block[name]] = _NAN
        if not with_torque:
            initial[self._block["torque_peak"]] = _NAN
        self._state = self.DeclareDiscreteState(initial)
        self._ep = self.DeclareVectorInputPort("e_p_W", 3)
        self._phi = self.DeclareVectorInputPort("phi", 1)
        if limits is not None:
            self._index = np.asarray(limits.index, dtype=int)
            self._square = n == 6
            with np.errstate(divide="ignore"):
                self._inverse_lower = 1.0 / limits.velocity_lower
                self._inverse_upper = 1.0 / limits.velocity_upper
            self._x = self.DeclareVectorInputPort("estimated_state", 2 * n)
            self._J = self.DeclareAbstractInputPort("Jv_V_WE_W", AbstractValue.Make(np.zeros((6, n))))
        self._tau = self.DeclareVectorInputPort("generalized_force", n) if with_torque else None
        if period > 0.0:
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        else:
            self.DeclarePerStepDiscreteUpdateEvent(self._update)

    def _update(self, context, discrete_state) -> EventStatus:
        # The discrete_state handed to the update starts as a copy of the current one; fold the
        # tick into it in place.
        self._tick(context, discrete_state.get_mutable_vector(self._state).get_mutable_value())
        return EventStatus.Succeeded()

    def _tick(self, context, s: np.ndarray) -> None:
        """Fold one reading of the inputs at ``context``'s time into ``s`` (the state vector).

        Written for speed (it runs every tick): integer slots, Python floats, in-place numpy."""
        t = context.get_time()
        first = s[_TICKS] == 0.0
        s[_TICKS] += 1.0
        e_p = self._ep.Eval(context)
        ep = math.sqrt(e_p.dot(e_p))
        if first:
            s[_EP0] = ep
        if not ep <= s[_EP_PEAK]:  # also replaces the initial NaN (and keeps a NaN e_p)
            s[_EP_PEAK], s[_EP_PEAK_T] = ep, t
        angle = physical_angle(self._phi.Eval(context)[0])
        s[_FINAL_ANGLE] = angle
        if self._reference is not None:
            gap = abs(angle - self._reference(t))
            if not gap <= s[_GAP_PEAK]:
                s[_GAP_PEAK], s[_GAP_PEAK_T] = gap, t
        if self._limits is not None:
            self._tick_joints(context, t, first, s)

    def _tick_joints(self, context, t: float, first: bool, s: np.ndarray) -> None:
        x = self._x.Eval(context)
        J = self._J.Eval(context)
        if not (math.isfinite(J.sum()) and math.isfinite(x.sum())):
            return  # a diverged run: the simulation's own check stops it with its message
        index, blocks = self._index, self._blocks
        q, v = x[index], x[self._n + index]
        V = J.dot(v)
        tick = jacobian_tick(J, math.sqrt(V.dot(V)))
        ratio = tick.sigma_ratio
        if not ratio >= s[_SIGMA_WORST]:
            s[_SIGMA_WORST], s[_SIGMA_WORST_T] = ratio, t
        if not first:
            previous = JacobianTick(s[_PREV_DET], s[_PREV_SIGMA_MIN], s[_PREV_SIGMA_MAX], s[_PREV_TWIST])
            rate = math.sqrt(v.dot(v)) if self._square else row_space_speed(J, v)
            crossing = singularity_between_ticks(previous, tick, self._small_ratio, rate)
            if crossing.det_sign_change:
                s[_DET_FLIPS] += 1.0
                if math.isnan(s[_DET_FLIP_T]):
                    s[_DET_FLIP_T] = t
            if crossing.rate_jump:
                s[_RATE_JUMPS] += 1.0
                if math.isnan(s[_RATE_JUMP_T]):
                    s[_RATE_JUMP_T] = t
        s[_PREV_DET:_PREV_TWIST + 1] = tick
        speed_peak, ratio_peak, excess_peak, excess_t, breach_t, torque_peak = blocks(s)
        np.maximum(speed_peak, np.abs(v), out=speed_peak)  # views into s: updated in place
        np.maximum(ratio_peak, speed_ratio(v, self._inverse_lower, self._inverse_upper), out=ratio_peak)
        limits = self._limits
        excess = limit_excess(q, limits.position_lower, limits.position_upper)
        if excess.max() > 0.0:  # rare: only past a limit
            grew = excess > excess_peak
            excess_peak[grew], excess_t[grew] = excess[grew], t
            breach_t[(excess > 0.0) & np.isnan(breach_t)] = t
        if self._tau is not None:
            tau = np.abs(self._tau.Eval(context))
            np.fmax(torque_peak, tau, out=torque_peak)
            if math.isnan(s[_SAT_T]) and (tau > limits.effort).any():
                s[_SAT_T] = t

    def _blocks(self, s: np.ndarray) -> list:
        """Views of the per-joint blocks of ``s``, in the order of ``_PER_JOINT``."""
        return [s[b] for b in self._block.values()]

    def record_final(self, context) -> None:
        """Take one more reading at the (final) time of ``context``, a root context of the
        diagram, as a tick would. A failure to
        evaluate the inputs there (the law raising at a singular J) leaves the state as it was."""
        from qfb_drake.control_terms import ControlFailure

        own = self.GetMyMutableContextFromRoot(context)
        state = own.get_mutable_discrete_state(self._state)
        s = state.CopyToVector()
        try:
            self._tick(own, s)
        except (ControlFailure, RuntimeError, ValueError):
            return
        state.SetFromVector(s)

    def run_health(self, context, completed: bool, message: str, rules, simulated_time: float,
                   integrator: dict | None = None, loading_warnings=()) -> RunHealth:
        """The :class:`RunHealth` of the run whose root ``context`` this is."""
        own = self.GetMyContextFromRoot(context)
        s = own.get_discrete_state(self._state).CopyToVector()
        slot, block = self._slot, self._block
        ticks = int(s[slot["ticks"]])
        get = lambda name: float(s[slot[name]])  # noqa: E731
        joints = {}
        if self._limits is not None:
            limits = self._limits
            joints = dict(
                joint_names=limits.names,
                peak_speeds=_floats(s[block["speed_peak"]], ticks),
                speed_limits=tuple(float(x) for x in limits.velocity_upper),
                peak_speed_ratios=_floats(s[block["ratio_peak"]], ticks),
                limit_excess=_floats(s[block["excess_peak"]], ticks),
                limit_excess_times=_floats(s[block["excess_t"]], ticks),
                first_breach_times=_floats(s[block["breach_t"]], ticks),
                peak_torques=_floats(s[block["torque_peak"]], ticks),
                effort_limits=tuple(float(x) for x in limits.effort),
            )
        worst_sigma = get("sigma_worst")
        return RunHealth(
            completed=completed, message=message, simulated_time=simulated_time, ticks=ticks,
            initial_position_error=get("ep0"), peak_position_error=get("ep_peak"),
            peak_position_error_time=get("ep_peak_t"),
            closed_form=self._reference is not None,
            orientation_gap=get("gap_peak") if self._reference is not None and ticks else _NAN,
            orientation_gap_time=get("gap_peak_t"), final_angle=get("final_angle"),
            worst_sigma_ratio=worst_sigma if math.isfinite(worst_sigma) else _NAN,
            worst_sigma_time=get("sigma_worst_t"),
            det_sign_changes=int(s[slot["det_flips"]]), first_det_sign_change_time=get("det_flip_t"),
            rate_jumps=int(s[slot["rate_jumps"]]), first_rate_jump_time=get("rate_jump_t"),
            first_saturation_time=get("sat_t"),
            loading_warnings=tuple(str(w) for w in loading_warnings), rules=rules,
            **joints, **(integrator or {}),
        )


def _floats(values, ticks: int) -> tuple:
    return tuple(float(x) if ticks else _NAN for x in values)


def add_health_monitor(builder, limits: JointLimits | None, period: float, small_ratio: float,
                       e_p_W, phi, estimated_state=None, Jv_V_WE_W=None, generalized_force=None,
                       reference: ReferenceAngle | None = None) -> HealthMonitor:
    """Add a :class:`HealthMonitor` named ``health_monitor`` to ``builder`` and connect the given
    output ports to its inputs (``estimated_state`` and ``Jv_V_WE_W`` with ``limits``;
    ``generalized_force`` optional)."""
    monitor = builder.AddSystem(HealthMonitor(limits, period, small_ratio, reference,
                                              with_torque=generalized_force is not None))
    monitor.set_name("health_monitor")
    builder.Connect(e_p_W, monitor.GetInputPort("e_p_W"))
    builder.Connect(phi, monitor.GetInputPort("phi"))
    if limits is not None:
        builder.Connect(estimated_state, monitor.GetInputPort("estimated_state"))
        builder.Connect(Jv_V_WE_W, monitor.GetInputPort("Jv_V_WE_W"))
    if generalized_force is not None:
        builder.Connect(generalized_force, monitor.GetInputPort("generalized_force"))
    return monitor
