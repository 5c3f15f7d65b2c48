"""HealthLog: a run's health signals at every control tick, in one C++ VectorLogSink.

The law's signals e_p (3), φ (1) and ``inverse_telemetry`` (6,
:data:`qfb_drake.core.inverse.TELEMETRY`; :meth:`qfb_drake.systems.law_base.LawSystem.health_signals`:
one port of a fused law, three of a modular one), for an arm the joint state [q; v]
(nq + nv), under computed torque the commanded generalized force τ (nv), and with the limits
enabled the law's ``limit_telemetry`` (:data:`qfb_drake.core.limits.LIMIT_TELEMETRY`) go through
one Multiplexer into a VectorLogSink that
publishes every control period (every integrator step in continuous time): no Python system
is evaluated for health between ticks. :meth:`HealthLog.read` hands what was logged since the
last read to :func:`qfb_drake.run.health_signals.fold_health` as :class:`TickSignals` and
clears the log, so a long run folds its health chunk by chunk in bounded memory.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.primitives import Multiplexer, VectorLogSink

from qfb_drake.core.inverse import TELEMETRY
from qfb_drake.run.health_signals import TickSignals


class HealthLog:
    """The logger of a run's health signals and the layout of its rows (module docstring)."""

    def __init__(self, builder, period: float, law_signals: list, estimated_state=None,
                 generalized_force=None, num_positions: int = 0, limit_telemetry=None):
        if sum(port.size() for port in law_signals) != 4 + len(TELEMETRY):
            raise ValueError(f"the law's health signals must be e_p (3), phi (1) and "
                             f"inverse_telemetry ({len(TELEMETRY)})")
        ports = [(f"law{i}", port) for i, port in enumerate(law_signals)]
        if estimated_state is not None:
            ports.append(("x", estimated_state))
        if generalized_force is not None:
            ports.append(("tau", generalized_force))
        if limit_telemetry is not None:
            ports.append(("limits", limit_telemetry))
        sizes = [port.size() for _, port in ports]
        mux = builder.AddSystem(Multiplexer(sizes))
        mux.set_name("health_mux")
        for i, (_, port) in enumerate(ports):
            builder.Connect(port, mux.get_input_port(i))
        self.logger = builder.AddSystem(VectorLogSink(sum(sizes), period))
        self.logger.set_name("health_logger")
        builder.Connect(mux.get_output_port(), self.logger.get_input_port())
        starts = np.cumsum([0] + sizes)
        self._columns = {name: slice(a, b) for (name, _), a, b in zip(ports, starts, starts[1:])}
        self._nq = num_positions

    def read(self, context) -> TickSignals:
        """The ticks logged since the last read, as one run's :class:`TickSignals` (axis 1 of
        size 1); the log is cleared. ``context``: a root context of the diagram."""
        log = self.logger.FindMutableLog(context)
        rows, t = log.data().T[:, None, :], log.sample_times().copy()
        log.Clear()
        c = self._columns
        fields = dict(t=t, e_p=rows[..., 0:3], phi=rows[..., 3])
        if "x" in c:
            x = rows[..., c["x"]]
            fields.update(q=x[..., :self._nq], v=x[..., self._nq:], telemetry=rows[..., 4:4 + len(TELEMETRY)])
        if "tau" in c:
            fields["tau"] = rows[..., c["tau"]]
        if "limits" in c:
            fields["limits"] = rows[..., c["limits"]]
        return TickSignals(**fields)
