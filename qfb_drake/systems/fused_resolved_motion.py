"""FusedResolvedMotion: hand kinematics, quaternion error and a law in one evaluation per tick.

Not used on its own: :class:`~qfb_drake.systems.FusedResolvedRate` (eq. 20) and
:class:`~qfb_drake.systems.FusedResolvedAcceleration` (eq. 34) add the law. Together they compute
what the modular chain ``HandKinematics → (OrientationNoise →) QuaternionError →
ResolvedRateController`` (or ``ResolvedAccelerationController``) computes, under the same output
port names, so the diagram's logger and joint level connect unchanged. They are thin
compositions of the same functions the modular systems call: a hand model's sample
(:mod:`qfb_drake.robot.hand_models`: a plant, a zero-reference description or the free hand), the
noise sequence (:class:`~qfb_drake.systems.orientation_noise.NoiseSequence`), the error and
sign memory (:mod:`qfb_drake.core.formulas`, :func:`~qfb_drake.systems.quaternion_error.initial_memory`,
:func:`~qfb_drake.systems.quaternion_error.updated_memory`), J⁺ (:mod:`qfb_drake.core.inverse`) and the
law (:mod:`qfb_drake.core.laws`).

.. pydrake_system::

    name: FusedResolvedMotion
    input_ports:
    - position            (with_velocity=False: q, or the free hand's [p; q_WE]) or
    - estimated_state     (with_velocity=True: [q; v], or [p; q_WE; V])
    - X_WE_desired        (RigidTransform, p_d)            \\
    - quaternion_desired  (4: q_WD)                         | only without ``path``
    - V_WE_desired        (6: [ω_d; ṗ_d])                   |
    - A_WE_desired        (6: [ω̇_d; p̈_d], if the law needs it) /
    output_ports:
    - X_WE, p_WE_W, Jv_V_WE_W (, V_WE_W, AsBias_WE_W)          as HandKinematics
    - quaternion_measured, deta, dq_D, dq_W, e0_W, phi, V, h,
      switch_count                                               as QuaternionError
    - e_p_W, K0_used, inverse_telemetry, and the law's commands  as the modular law
    - error_telemetry     (18: deta, dq_D, dq_W, e0_W, phi, V, h, switch_count,
                           quaternion_measured stacked, for the logger)
    - <command>_held      (nv; only with ``hold_command``: the command sampled every
                           ``update_period`` and held, what a ZeroOrderHold would output)
    - limit_telemetry     (5; only with ``limits``: as the modular law's)

The desired motion comes either from the input ports (any source, e.g. DesiredTrajectory) or,
with ``path`` and a constant ``q_WD`` given, from ``path(t)`` called inside the tick (no port
round trip; the diagram keeps a DesiredTrajectory on the same path for the logs). Then, as in
DesiredTrajectory, ``[q_WD (4); path offset (3)]`` is a numeric parameter (:meth:`set_task`).

Per control tick everything is one cache entry, ``tick``, on the state input, the time, the
desired inputs, the parameters (gains) and the discrete state. Discrete state, each part only
when the configuration needs it, all updated by one event every ``update_period`` (every step
when 0): the sign memory ``[q_WE, h, switch count]`` (not under ``shortest`` unless switches are
tracked), the sign of det J at the last update (exact inverse, n = 6: a singularity passed
between two ticks stops the run) and the held command. With none of them there is no event:
the tick enters Python only when a port is evaluated.

With ``limits`` (:class:`qfb_drake.core.limits.JointBounds`) the subclass's law is the limited
one of :mod:`qfb_drake.core.laws`, as in the modular laws.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, EventStatus, ValueProducer

from qfb_drake.core import formulas as f
from qfb_drake.core.gains import LawGains
from qfb_drake.core import quaternion as quat
from qfb_drake.core.gains import check_law_arguments
from qfb_drake.core.inverse import TELEMETRY, InverseSettings, ResolvedInverse
from qfb_drake.core.limits import LIMIT_TELEMETRY
from qfb_drake.core.choices import SignPolicy
from qfb_drake.systems.quaternion_error import (
    ERROR_TELEMETRY, check_memory_arguments, initial_memory, needs_sign_memory, updated_memory,
)
from qfb_drake.systems.law_base import LawSystem
from qfb_drake.systems.resolved_motion import check_crossing

_H, _SWITCHES = 4, 5  # the memory layout of QuaternionError: [q_WE (4), h, switch count]


class _Tick:
    """The ``tick`` cache entry (module docstring); the model's workspace lives here."""

    __slots__ = ("workspace", "x", "sample", "V_d", "A_d", "q_WE", "q_WD", "h", "switches", "sign", "deta",
                 "dq_D", "dq_W", "e0", "e_p", "gains", "inverse", "commands", "phi", "telemetry")

    def __init__(self, workspace):
        self.workspace = workspace
        self.commands = {}


class FusedResolvedMotion(LawSystem):
    """Kinematics + quaternion error (+ a subclass's law) in one evaluation (module docstring)."""

    def __init__(
        self,
        model,
        with_velocity: bool,
        gains: LawGains,
        scalar_K0: bool,
        sign_policy: SignPolicy = SignPolicy.SHORTEST,
        hysteresis: float = 0.2,
        update_period: float = 0.0,
        inverse: InverseSettings = InverseSettings(),
        needs_acceleration_desired: bool = False,
        path=None,
        q_WD=None,
        noise=None,
        track_switches: bool = False,
        limits=None,
    ):
        LawSystem.__init__(self, gains, scalar_K0)
        nq, nv = model.num_positions, model.num_velocities
        check_law_arguments(nv, inverse.singular_tolerance)
        check_memory_arguments(hysteresis, update_period)
        if (path is None) != (q_WD is None):
            raise ValueError("give both path and q_WD (desired motion inside), or neither (ports)")
        self._model = model
        self._nq, self._nv = nq, nv
        self._with_velocity = with_velocity
        self._sign_policy = SignPolicy(sign_policy)
        self._delta = float(hysteresis)
        self._update_period = float(update_period)
        self._settings = inverse
        self._needs_A = needs_acceleration_desired
        self._path = path
        self._noise = noise
        self._limits = limits
        self._task = None
        if path is not None:
            self._task = self.DeclareNumericParameter(BasicVector(np.concatenate((
                quat.require_unit(q_WD, "desired quaternion q_WD"), np.zeros(3)))))
        prerequisites = self._declare_inputs(path is None, needs_acceleration_desired)
        self._declare_state(track_switches)
        prerequisites |= {self.all_parameters_ticket(), self.all_state_ticket()}
        if path is not None or noise is not None:
            prerequisites.add(self.time_ticket())
        self._tick = self.DeclareCacheEntry(
            "tick",
            ValueProducer(allocate=lambda: AbstractValue.Make(_Tick(model.workspace())),
                          calc=self._calc_tick),
            prerequisites_of_calc=prerequisites,
        )
        self._declare_outputs()

    def _declare_inputs(self, desired_ports: bool, needs_acceleration_desired: bool) -> set:
        """The joint-state input and, without a path inside, the desired motion's; returns
        their tickets."""
        nq, nv = self._nq, self._nv
        if self._with_velocity:
            self._input = self.DeclareVectorInputPort("estimated_state", nq + nv)
        else:
            self._input = self.DeclareVectorInputPort("position", nq)
        ports = [self._input]
        if desired_ports:
            self._X_WE_desired = self.DeclareAbstractInputPort(
                "X_WE_desired", AbstractValue.Make(RigidTransform()))
            self._q_WD_port = self.DeclareVectorInputPort("quaternion_desired", 4)
            self._V_desired = self.DeclareVectorInputPort("V_WE_desired", 6)
            ports += [self._X_WE_desired, self._q_WD_port, self._V_desired]
            if needs_acceleration_desired:
                self._A_desired = self.DeclareVectorInputPort("A_WE_desired", 6)
                ports.append(self._A_desired)
        return {port.ticket() for port in ports}

    def _declare_state(self, track_switches: bool) -> None:
        """Discrete state, each part only when needed (module docstring): the sign memory and
        the sign of det J (the held command is a subclass's, :meth:`_declare_held_command`)."""
        self._memory = self._det = self._held = None
        if needs_sign_memory(self._sign_policy, track_switches):
            self._memory = self.DeclareDiscreteState(np.array((1.0, 0.0, 0.0, 0.0, 1.0, 0.0)))
            self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        if not self._settings.damped and self._nv == 6:
            self._det = self.DeclareDiscreteState(1)

    def _declare_outputs(self) -> None:
        """Every output port reads the ``tick`` cache entry (the subclasses add the commands)."""
        tick = {self._tick.ticket()}
        self.DeclareAbstractOutputPort(
            "X_WE", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, out: out.set_value(self._tick.Eval(c).sample.X_WE), prerequisites_of_calc=tick,
        )
        self.DeclareAbstractOutputPort(
            "Jv_V_WE_W", lambda: AbstractValue.Make(np.zeros((6, self._nv))),
            lambda c, out: out.set_value(self._tick.Eval(c).sample.Jv_V_WE_W), prerequisites_of_calc=tick,
        )
        outputs = [
            ("p_WE_W", 3, lambda t: t.sample.X_WE.translation()),
            ("quaternion_measured", 4, lambda t: t.q_WE),
            ("deta", 1, lambda t: (t.deta,)),
            ("dq_D", 3, lambda t: t.dq_D),
            ("dq_W", 3, lambda t: t.dq_W),
            ("e0_W", 3, lambda t: t.e0),
            ("phi", 1, lambda t: (t.phi,)),
            ("V", 1, lambda t: (f.lyapunov_function(t.deta),)),
            ("e_p_W", 3, lambda t: t.e_p),
            ("h", 1, lambda t: (t.h,)),
            ("switch_count", 1, lambda t: (self._switches(t),)),
            ("inverse_telemetry", len(TELEMETRY), self._telemetry),
            ("health_signals", 4 + len(TELEMETRY),
             lambda t: (*t.e_p, t.phi, *self._telemetry(t))),
        ]
        if self._with_velocity:
            outputs += [("V_WE_W", 6, lambda t: t.sample.V_WE_W),
                        ("AsBias_WE_W", 6, lambda t: t.sample.AsBias_WE_W)]
        for name, size, get in outputs:
            self.DeclareVectorOutputPort(name, size, self._tick_output(get), prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort(
            "error_telemetry", sum(size for _, size in ERROR_TELEMETRY),
            self._calc_error_telemetry, prerequisites_of_calc=tick,
        )
        if self._limits is not None:
            self._declare_command("limit_telemetry", len(LIMIT_TELEMETRY))

    def _telemetry(self, t: _Tick) -> tuple:
        """The tick's inverse telemetry, computed once per tick for the ports that read it
        (``inverse_telemetry``, logged, and ``health_signals``, every tick)."""
        if t.telemetry is None:
            t.telemetry = t.inverse.telemetry(self._telemetry_rates(t))
        return t.telemetry

    # -- for subclasses -------------------------------------------------------------------------

    def _calc_law(self, tick: _Tick) -> None:
        """Fill ``tick.commands`` (subclasses)."""
        raise NotImplementedError

    def _telemetry_rates(self, tick: _Tick) -> np.ndarray:
        """The tick's joint rates θ̇ for ``inverse_telemetry`` (subclasses: as the modular law)."""
        raise NotImplementedError

    def _declare_command(self, name: str, size: int) -> None:
        """An output port reading ``tick.commands[name]``."""
        self.DeclareVectorOutputPort(
            name, size, lambda c, out: out.SetFromVector(self._tick.Eval(c).commands[name]),
            prerequisites_of_calc={self._tick.ticket()},
        )

    def _declare_held_command(self, name: str) -> None:
        """Hold ``commands[name]`` in discrete state (updated with the memory); ``<name>_held``."""
        if self._update_period <= 0.0:
            raise ValueError("a held command needs update_period > 0")
        self._held = (name, self.DeclareDiscreteState(self._nv))
        self.DeclareStateOutputPort(f"{name}_held", self._held[1])

    def _declare_update_event(self) -> None:
        """The one event per tick, if any part of the discrete state needs it (subclasses call
        this last, after :meth:`_declare_held_command`)."""
        if self._memory is None and self._det is None and self._held is None:
            return
        if self._update_period > 0.0:
            self.DeclarePeriodicDiscreteUpdateEvent(self._update_period, 0.0, self._update)
        else:
            self.DeclarePerStepDiscreteUpdateEvent(self._update)

    def _calc_error_telemetry(self, context, out) -> None:
        t = self._tick.Eval(context)
        out.SetFromVector((
            t.deta, *t.dq_D, *t.dq_W, *t.e0, t.phi,
            f.lyapunov_function(t.deta), t.h, self._switches(t), *t.q_WE))

    def _tick_output(self, get):
        def calc(context, out):
            out.SetFromVector(get(self._tick.Eval(context)))

        return calc

    # -- public ---------------------------------------------------------------------------------

    @property
    def num_velocities(self) -> int:
        return self._nv

    @property
    def sign_policy(self) -> SignPolicy:
        return self._sign_policy

    @property
    def hand_model(self):
        return self._model

    @property
    def evaluates_path(self) -> bool:
        """True when the desired motion is evaluated inside (``path`` given), so the task
        anchor is this system's parameter too (:meth:`set_task`)."""
        return self._task is not None

    def set_task(self, context, q_WD0=None, path_offset=None) -> None:
        """As :meth:`DesiredTrajectory.set_task` (only when the path is evaluated inside)."""
        if self._task is None:
            raise ValueError("this law reads the desired motion from its ports; set the task there")
        task = context.get_mutable_numeric_parameter(self._task)
        value = task.value().copy()
        if q_WD0 is not None:
            value[:4] = quat.require_unit(q_WD0, "desired quaternion q_WD")
        if path_offset is not None:
            value[4:] = path_offset
        task.SetFromVector(value)

    def held_command(self, name: str):
        """``<name>_held`` when this law holds its own command (``hold_command``), else None."""
        if self._held is None or self._held[0] != name:
            return None
        return self.GetOutputPort(f"{name}_held")

    def health_signals(self, error=None) -> list:
        """One port, ``health_signals``: [e_p; φ; inverse_telemetry] from the tick."""
        return [self.GetOutputPort("health_signals")]

    def hold_current_command(self, context) -> None:
        """Set the held command to the command now (as a ZeroOrderHold's state is set)."""
        if self._held is not None:
            name, index = self._held
            context.SetDiscreteState(index, self._tick.Eval(context).commands[name])

    # -- evaluation -----------------------------------------------------------------------------

    def _switches(self, t: _Tick) -> float:
        return t.switches if self._memory is not None else 0.0

    def _desired(self, context, t: _Tick) -> tuple:
        """p_d (returned) and q_WD, V_d, A_d (set in ``t``), as tuples of floats."""
        if self._path is None:
            p_d = tuple(self._X_WE_desired.Eval(context).translation().tolist())
            q = self._q_WD_port.Eval(context)
            w, x, y, z = q.tolist()
            if not abs((w * w + x * x + y * y + z * z) ** 0.5 - 1.0) <= 1e-6:
                quat.require_unit(q, "input quaternion_desired", 1e-6)  # raises, as QuaternionError
            t.q_WD = (w, x, y, z)
            t.V_d = tuple(self._V_desired.Eval(context).tolist())
            t.A_d = tuple(self._A_desired.Eval(context).tolist()) if self._needs_A else None
            return p_d
        p, v, a = self._path(context.get_time())
        w, x, y, z, ox, oy, oz = context.get_numeric_parameter(self._task).value().tolist()
        t.q_WD = (w, x, y, z)
        vx, vy, vz = v.tolist()
        t.V_d = (0.0, 0.0, 0.0, vx, vy, vz)
        t.A_d = (0.0, 0.0, 0.0, *a.tolist()) if self._needs_A else None
        px, py, pz = p.tolist()
        return px + ox, py + oy, pz + oz

    def _measured_quaternion(self, context, X_WE: RigidTransform) -> tuple:
        if self._noise is not None:
            X_WE = self._noise.apply(context.get_time(), X_WE)
        return quat.from_rotation_matrix_floats(X_WE.GetAsMatrix34().tolist())

    def _calc_tick(self, context, abstract_value) -> None:
        t: _Tick = abstract_value.get_mutable_value()
        t.x = x = self._input.Eval(context)
        t.sample = sample = self._model.sample(t.workspace, x, self._with_velocity)
        q_WE = self._measured_quaternion(context, sample.X_WE)
        t.h, t.switches = 1.0, 0.0
        if self._memory is not None:
            memory = context.get_discrete_state(self._memory).value()
            q_WE = f.nearest_sign(q_WE, memory[0:4].tolist())  # kept continuous in time
            t.h, t.switches = memory[_H], memory[_SWITCHES]
        t.q_WE = q_WE
        p_d = self._desired(context, t)
        t.gains = gains = self.gains(context)
        t.deta, t.dq_D, t.dq_W, t.sign = f.signed_error(self._sign_policy, t.q_WD, q_WE, t.h)
        if self._memory is None:
            t.h = t.sign  # without memory, h is the sign applied now (as QuaternionError)
        t.e0 = f.feedback(gains.feedback, t.deta, t.dq_W)
        t.phi = f.error_angle(t.deta, t.dq_D)
        t.telemetry = None  # formed on request (_telemetry)
        t.e_p = f.position_error(sample.X_WE.translation().tolist(), p_d)  # eq. 2
        t.inverse = ResolvedInverse(sample.Jv_V_WE_W, self._settings)
        if self._det is not None:
            check_crossing(context.get_discrete_state(self._det).value()[0], t.inverse,
                           context.get_time())
        self._calc_law(t)

    def _initialize(self, context, discrete_state) -> EventStatus:
        # As QuaternionError._initialize: the canonical q_WE (w ≥ 0) and h(0) from the raw δη.
        x = self._input.Eval(context)
        q_WE = self._measured_quaternion(context, self._model.pose(self._model.workspace(), x[: self._nq]))
        if self._path is None:
            q_WD = quat.require_unit(self._q_WD_port.Eval(context), "input quaternion_desired", 1e-6)
        else:
            q_WD = context.get_numeric_parameter(self._task).value()[:4]
        discrete_state.set_value(self._memory, initial_memory(self._sign_policy, tuple(q_WD), q_WE))
        for index in (self._det, self._held and self._held[1]):  # keep what was set before
            if index is not None:
                discrete_state.set_value(index, context.get_discrete_state(index).get_value())
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state) -> EventStatus:
        # As QuaternionError._update (and a ZeroOrderHold), from the tick evaluated for this time.
        t = self._tick.Eval(context)
        if self._memory is not None:
            discrete_state.set_value(self._memory, updated_memory(
                self._sign_policy, self._delta, t.q_WE, t.sign * t.deta,
                context.get_discrete_state(self._memory).value()))
        if self._det is not None:
            discrete_state.set_value(self._det, [t.inverse.det_sign])
        if self._held is not None:
            name, index = self._held
            discrete_state.set_value(index, t.commands[name])
        return EventStatus.Succeeded()
