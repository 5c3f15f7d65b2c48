r"""HealthMonitor: the run-health peaks, taken at every control tick (not from the decimated log).

.. pydrake_system::

    name: HealthMonitor
    input_ports:
    - estimated_state    ([q; v], nq + nv; with joint limits)
    - e_p_W              (3: e_p of eq. 2)
    - phi                (1: error angle φ, in [0, 2π])
    - inverse_telemetry  (6: the law's σ_min, σ_max, λ², sign det J, ‖V‖, row-space ‖θ̇‖,
                          :data:`qfb_drake.core.inverse.TELEMETRY`; with joint limits)
    - generalized_force  (nv: commanded torque; only with ``with_torque``)

No output ports: the peaks live in the discrete state and are read after the run with
:meth:`HealthMonitor.run_health` (a :class:`qfb_drake.run.health.RunHealth`).

Every ``period`` (the control period; every integrator step when it is 0) one discrete update
reads the inputs into a row of a sample buffer in the discrete state; every :data:`BATCH` ticks
(and when the record is read) the buffer is folded into the peaks with vectorised numpy, which
costs a fraction of doing the same per tick in Python. J itself is never read: σ, det J and the
twist come from the law's ``inverse_telemetry``, the SVD the law does anyway this tick (the
port's evaluation reuses the law's cache). Every tick's sample enters the peaks; what is kept is

* ‖e_p‖ at the first tick and its peak (with the time);
* the physical error angle min(φ, 2π − φ) at the last tick and, with a closed form
  (:func:`qfb_drake.run.health.closed_form_reference`), the largest gap to it;
* σ_min/σ_max of J at its worst, and the singularity-between-ticks tests of
  :func:`qfb_drake.run.health.singularity_between_ticks` against the previous tick (sign det J, σ
  and ‖V‖ of the previous tick are kept; the joint rate is the telemetry's row-space speed, of
  the rate law's command θ̇_C or the acceleration law's measured θ̇): counts and first times;
* per joint: peak |θ̇_i| and peak θ̇_i / velocity limit, the largest distance past the position
  limits (when, and when first past), and under computed torque the peak |τ_i| commanded and the
  first time any |τ_i| exceeded its effort limit.

Joint limits (:class:`qfb_drake.run.health.JointLimits`) are given at construction, read from the
plant (``position_lower_limits()``, ``velocity_upper_limits()``, the actuators'
``effort_limit()``). Without them (the free hand) only e_p and φ are watched.

The update sees the state at the tick before any other system's update at that tick (Drake
evaluates all simultaneous discrete updates on the same context), so a held command θ̇_C shows in
v one tick after it is computed; :meth:`HealthMonitor.record_final` takes one last reading at the
end of the run.

Discrete state: the scalar slots ``_SCALARS``, the per-joint blocks ``_PER_JOINT`` (n each),
then the buffer: ``BATCH`` rows of ``[t, e_p (3), φ, x (2n), telemetry (6), τ (n)]``; the slot
``fill`` counts the rows in use. Abstract parameter: the closed-form reference
(:meth:`HealthMonitor.set_reference`; a diagram reused for another run takes that run's).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from qfb_drake.run.health import Crossing, JacobianTick, JointLimits, ReferenceAngle, RunHealth, limit_excess, physical_angle, running_peak, singularity_between_ticks, speed_ratio
from qfb_drake.core.errors import is_simulation_failure
from qfb_drake.core.inverse import TELEMETRY

#: Ticks per fold of the sample buffer into the peaks.
BATCH = 64
# Scalar slots of the discrete state; the per-joint blocks and the buffer follow.
_SCALARS = ("ticks", "fill", "ep0", "ep_peak", "ep_peak_t", "gap_peak", "gap_peak_t", "final_angle",
            "sigma_worst", "sigma_worst_t", "prev_det", "prev_sigma_min", "prev_sigma_max",
            "prev_twist", "det_flips", "det_flip_t", "rate_jumps", "rate_jump_t", "sat_t", "ep_final")
_PER_JOINT = ("speed_peak", "ratio_peak", "excess_peak", "excess_t", "breach_t", "torque_peak")
(_TICKS, _FILL, _EP0, _EP_PEAK, _EP_PEAK_T, _GAP_PEAK, _GAP_PEAK_T, _FINAL_ANGLE, _SIGMA_WORST,
 _SIGMA_WORST_T, _PREV_DET, _PREV_SIGMA_MIN, _PREV_SIGMA_MAX, _PREV_TWIST, _DET_FLIPS, _DET_FLIP_T,
 _RATE_JUMPS, _RATE_JUMP_T, _SAT_T, _EP_FINAL) = range(len(_SCALARS))
_NAN = math.nan


class HealthMonitor(LeafSystem):
    """Per-tick health peaks (module docstring)."""

    def __init__(self, limits: JointLimits | None, period: float, small_ratio: float,
                 reference: ReferenceAngle | None = None, with_torque: bool = False):
        LeafSystem.__init__(self)
        self._limits = limits
        # The closed form lives in the Context (an abstract parameter, a 1-tuple holding the
        # ReferenceAngle or None): a reused diagram takes each run's (:meth:`set_reference`).
        self._reference = self.DeclareAbstractParameter(AbstractValue.Make((reference,)))
        self._small_ratio = float(small_ratio)
        n = len(limits.names) if limits is not None else 0
        self._n = n
        self._slot = {name: i for i, name in enumerate(_SCALARS)}
        start = len(_SCALARS)
        self._block = {name: slice(start + k * n, start + (k + 1) * n) for k, name in enumerate(_PER_JOINT)}
        # Buffer row: t | e_p (3) | φ | x (2n) | telemetry (6) | τ (n, with torque)
        self._columns = {"t": slice(0, 1), "e_p": slice(1, 4), "phi": slice(4, 5)}
        width = 5
        if limits is not None:
            m = len(TELEMETRY)
            self._columns.update(x=slice(width, width + 2 * n), tel=slice(width + 2 * n, width + 2 * n + m))
            width += 2 * n + m
        if with_torque:
            self._columns["tau"] = slice(width, width + n)
            width += n
        self._width = width
        self._buffer_start = start + len(_PER_JOINT) * n
        initial = np.zeros(self._buffer_start + BATCH * width)
        for name in ("ep0", "ep_final", "ep_peak", "ep_peak_t", "gap_peak_t", "final_angle", "sigma_worst_t",
                     "det_flip_t", "rate_jump_t", "sat_t", "prev_det", "prev_sigma_min",
                     "prev_sigma_max", "prev_twist"):
            initial[self._slot[name]] = _NAN
        initial[_SIGMA_WORST] = math.inf
        initial[_EP_PEAK] = -math.inf
        initial[_GAP_PEAK] = -math.inf
        for name in ("excess_t", "breach_t"):
            initial[self._block[name]] = _NAN
        if not with_torque:
            initial[self._block["torque_peak"]] = _NAN
        self._state = self.DeclareDiscreteState(initial)
        self._ep = self.DeclareVectorInputPort("e_p_W", 3)
        self._phi = self.DeclareVectorInputPort("phi", 1)
        if limits is not None:
            self._index = np.asarray(limits.index, dtype=int)
            with np.errstate(divide="ignore"):
                self._inverse_lower = 1.0 / limits.velocity_lower
                self._inverse_upper = 1.0 / limits.velocity_upper
            self._x = self.DeclareVectorInputPort("estimated_state", 2 * n)
            self._telemetry = self.DeclareVectorInputPort("inverse_telemetry", len(TELEMETRY))
        self._tau = self.DeclareVectorInputPort("generalized_force", n) if with_torque else None
        # Each tick: row[column] = port value, for these (port, column start, column stop).
        ports = {"e_p": self._ep, "phi": self._phi}
        if limits is not None:
            ports.update(x=self._x, tel=self._telemetry)
        if with_torque:
            ports["tau"] = self._tau
        self._row_inputs = tuple((port, self._columns[name].start, self._columns[name].stop)
                                 for name, port in ports.items())
        if period > 0.0:
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        else:
            self.DeclarePerStepDiscreteUpdateEvent(self._update)

    def _update(self, context, discrete_state) -> EventStatus:
        # The discrete_state handed to the update starts as a copy of the current one; add the
        # tick to it in place.
        self._tick(context, discrete_state.get_mutable_vector(self._state).get_mutable_value())
        return EventStatus.Succeeded()

    def _tick(self, context, s: np.ndarray) -> None:
        """Copy this tick's inputs into the next buffer row of ``s``; fold a full buffer."""
        fill = int(s[_FILL])
        start = self._buffer_start + fill * self._width
        s[start] = context.get_time()
        for port, first, stop in self._row_inputs:
            s[start + first:start + stop] = port.Eval(context)
        s[_FILL] = fill + 1
        if fill + 1 == BATCH:
            self._fold(s, self.reference(context))

    def reference(self, context) -> ReferenceAngle | None:
        """The closed-form error angle the gap is taken against in ``context`` (None: none)."""
        return context.get_abstract_parameter(self._reference).get_value()[0]

    def set_reference(self, context, reference: ReferenceAngle | None) -> None:
        """Take the gap against ``reference`` in ``context`` (a root context of the diagram)."""
        own = self.GetMyMutableContextFromRoot(context)
        own.get_mutable_abstract_parameter(self._reference).set_value((reference,))

    def _fold(self, s: np.ndarray, reference: ReferenceAngle | None) -> None:
        """Fold the buffered rows of ``s`` into its peaks (vectorised over the rows); empty it."""
        k = int(s[_FILL])
        if k == 0:
            return
        rows = s[self._buffer_start:self._buffer_start + k * self._width].reshape(k, self._width)
        c = self._columns
        t = rows[:, 0]
        first = s[_TICKS] == 0
        s[_TICKS] += k
        s[_FILL] = 0
        ep = np.linalg.norm(rows[:, c["e_p"]], axis=1)
        if first:
            s[_EP0] = ep[0]
        _peak(s, _EP_PEAK, _EP_PEAK_T, ep, t)
        s[_EP_FINAL] = ep[-1]
        angle = physical_angle(rows[:, 4])
        s[_FINAL_ANGLE] = angle[-1]
        if reference is not None:
            _peak(s, _GAP_PEAK, _GAP_PEAK_T, reference.gap(angle, t), t)
        if self._limits is not None:
            self._fold_joints(s, rows, t, first)

    def _fold_joints(self, s: np.ndarray, rows: np.ndarray, t: np.ndarray, first: bool) -> None:
        c, n, limits = self._columns, self._n, self._limits
        x = rows[:, c["x"]]
        tel = rows[:, c["tel"]]
        finite = np.isfinite(x).all(axis=1) & np.isfinite(tel).all(axis=1)
        if not finite.all():  # a diverged run: the simulation's own check stops it
            t, x, tel = t[finite], x[finite], tel[finite]
            rows = rows[finite]
            if len(t) == 0:
                return
        q, v = x[:, self._index], x[:, n + self._index]
        get = dict(zip(TELEMETRY, tel.T))
        ticks = JacobianTick(get["det_sign"], get["sigma_min"], get["sigma_max"], get["twist_norm"])
        ratio = ticks.sigma_ratio
        i = int(np.argmin(ratio))
        if not ratio[i] >= s[_SIGMA_WORST]:
            s[_SIGMA_WORST], s[_SIGMA_WORST_T] = ratio[i], t[i]
        # Consecutive pairs: the last tick of the previous batch, then this batch's ticks.
        previous = JacobianTick(*(np.concatenate(([s[slot]], field[:-1])) for slot, field in
                                  zip(range(_PREV_DET, _PREV_TWIST + 1), ticks)))
        crossing = singularity_between_ticks(previous, ticks, self._small_ratio, get["row_space_speed"])
        if first:  # no previous tick for the first one
            crossing = Crossing(*(np.concatenate(([False], flags[1:])) for flags in crossing))
        for flags, count, when in ((crossing.det_sign_change, _DET_FLIPS, _DET_FLIP_T),
                                   (crossing.rate_jump, _RATE_JUMPS, _RATE_JUMP_T)):
            if flags.any():
                s[count] += int(flags.sum())
                if math.isnan(s[when]):
                    s[when] = t[int(np.argmax(flags))]
        s[_PREV_DET:_PREV_TWIST + 1] = [field[-1] for field in ticks]
        speed_peak, ratio_peak, excess_peak, excess_t, breach_t, torque_peak = (s[b] for b in self._block.values())
        np.maximum(speed_peak, np.abs(v).max(axis=0), out=speed_peak)  # views into s: in place
        np.maximum(ratio_peak, speed_ratio(v, self._inverse_lower, self._inverse_upper).max(axis=0),
                   out=ratio_peak)
        excess = limit_excess(q, limits.position_lower, limits.position_upper)
        if excess.max() > 0.0:  # rare: only past a limit
            worst = excess.argmax(axis=0)
            batch_peak = excess[worst, np.arange(n)]
            grew = batch_peak > excess_peak
            excess_peak[grew], excess_t[grew] = batch_peak[grew], t[worst][grew]
            past = excess > 0.0
            new = past.any(axis=0) & np.isnan(breach_t)
            breach_t[new] = t[past.argmax(axis=0)][new]
        if self._tau is not None:
            tau = np.abs(rows[:, c["tau"]])
            np.fmax(torque_peak, tau.max(axis=0), out=torque_peak)
            over = (tau > limits.effort).any(axis=1)
            if math.isnan(s[_SAT_T]) and over.any():
                s[_SAT_T] = t[int(np.argmax(over))]

    def record_final(self, context) -> None:
        """Take one more reading at the (final) time of ``context``, a root context of the
        diagram, as a tick would, and fold the buffer. A failure to evaluate the inputs there
        (the law raising at a singular J) skips that reading."""
        own = self.GetMyMutableContextFromRoot(context)
        state = own.get_mutable_discrete_state(self._state)
        s = state.CopyToVector()
        try:
            self._tick(own, s)
        except RuntimeError as error:  # the run's own stop again; a bug propagates
            if not is_simulation_failure(error):
                raise
        self._fold(s, self.reference(own))
        state.SetFromVector(s)

    def run_health(self, context, completed: bool, message: str, rules, simulated_time: float,
                   integrator: dict | None = None, loading_warnings=()) -> RunHealth:
        """The :class:`RunHealth` of the run whose root ``context`` this is (buffered ticks
        included; the context is not changed)."""
        own = self.GetMyContextFromRoot(context)
        s = own.get_discrete_state(self._state).CopyToVector()
        reference = self.reference(own)
        self._fold(s, reference)
        slot, block = self._slot, self._block
        ticks = int(s[_TICKS])
        get = lambda name: float(s[slot[name]]) if ticks else _NAN  # noqa: E731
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
            initial_position_error=get("ep0"), final_position_error=get("ep_final"),
            peak_position_error=get("ep_peak"),
            peak_position_error_time=get("ep_peak_t"),
            closed_form=reference is not None,
            orientation_gap=get("gap_peak") if reference is not None else _NAN,
            orientation_gap_time=get("gap_peak_t"), final_angle=get("final_angle"),
            worst_sigma_ratio=worst_sigma if math.isfinite(worst_sigma) else _NAN,
            worst_sigma_time=get("sigma_worst_t"),
            det_sign_changes=int(s[_DET_FLIPS]), first_det_sign_change_time=get("det_flip_t"),
            rate_jumps=int(s[_RATE_JUMPS]), first_rate_jump_time=get("rate_jump_t"),
            first_saturation_time=get("sat_t"),
            loading_warnings=tuple(str(w) for w in loading_warnings), rules=rules,
            **joints, **(integrator or {}),
        )


def _peak(s: np.ndarray, slot: int, time_slot: int, values: np.ndarray, t: np.ndarray) -> None:
    """Keep the largest of ``values`` (and its time) in ``s[slot]`` if it beats the stored one;
    a NaN value wins (it marks a diverged signal)."""
    i = int(np.argmax(np.where(np.isnan(values), np.inf, values)))
    s[slot], s[time_slot] = running_peak(s[slot], s[time_slot], values[i], t[i])


def _floats(values, ticks: int) -> tuple:
    return tuple(float(x) if ticks else _NAN for x in values)


def add_health_monitor(builder, limits: JointLimits | None, period: float, small_ratio: float,
                       e_p_W, phi, estimated_state=None, inverse_telemetry=None, generalized_force=None,
                       reference: ReferenceAngle | None = None) -> HealthMonitor:
    """Add a :class:`HealthMonitor` named ``health_monitor`` to ``builder`` and connect the given
    output ports to its inputs (``estimated_state`` and the law's ``inverse_telemetry`` with ``limits``;
    ``generalized_force`` optional)."""
    monitor = builder.AddSystem(HealthMonitor(limits, period, small_ratio, reference,
                                              with_torque=generalized_force is not None))
    monitor.set_name("health_monitor")
    builder.Connect(e_p_W, monitor.GetInputPort("e_p_W"))
    builder.Connect(phi, monitor.GetInputPort("phi"))
    if limits is not None:
        builder.Connect(estimated_state, monitor.GetInputPort("estimated_state"))
        builder.Connect(inverse_telemetry, monitor.GetInputPort("inverse_telemetry"))
    if generalized_force is not None:
        builder.Connect(generalized_force, monitor.GetInputPort("generalized_force"))
    return monitor
