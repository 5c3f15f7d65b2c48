"""The rule that tells a run that went wrong from a bug (qfb_drake.core.errors.is_simulation_failure),
by type: the project's own control failures and Drake's RuntimeErrors during a run stop it with
"stopped at t = …" and keep the log; a Python error in a system propagates as itself, and the
wiring mistake Drake reports only at run time (an unconnected port) is refused when the diagram
is built."""

from __future__ import annotations

import pytest

from qfb_drake import SimulationConfig, simulate
from qfb_drake.core import laws
from qfb_drake.core.errors import NonFiniteSignalError, SingularJacobianError
from qfb_drake.core.errors import is_simulation_failure


def test_the_rule_on_messages():
    assert is_simulation_failure(SingularJacobianError("x"))
    assert is_simulation_failure(NonFiniteSignalError("x"))
    assert is_simulation_failure(RuntimeError(
        "IntegratorBase::StepOnceErrorControlledAtMost() failed: Error control wants to select "
        "step smaller than minimum allowed (1e-14)"))
    assert not is_simulation_failure(TypeError("unsupported operand"))
    assert not is_simulation_failure(ValueError("a bad argument inside a system"))


def test_an_unconnected_port_is_refused_when_built_not_called_a_stopped_run():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder

    from qfb_drake.core.errors import WiringError
    from qfb_drake.run.diagram import check_wiring

    builder = DiagramBuilder()
    adder = builder.AddSystem(Adder(2, 3))
    adder.set_name("adder")
    with pytest.raises(WiringError, match="input port 'u0' of system 'adder' is not connected"):
        check_wiring(builder)


def test_a_control_failure_mid_run_stops_the_run_and_keeps_the_log(monkeypatch):
    real = laws.rate_command
    calls = {"n": 0}

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 300:
            raise NonFiniteSignalError("injected")
        return real(*args, **kwargs)

    monkeypatch.setattr(laws, "rate_command", failing)
    result = simulate(SimulationConfig(duration=2.0))
    assert not result.completed
    assert result.message.startswith("stopped at t = ") and "injected" in result.message
    assert 0.0 < result.t[-1] < 2.0


def test_a_programming_error_in_a_system_is_not_called_a_stopped_run(monkeypatch):
    def broken(*args, **kwargs):
        raise TypeError("a bug, not a failed run")

    monkeypatch.setattr(laws, "rate_command", broken)
    for implementation in ("fused", "modular"):
        with pytest.raises(TypeError, match="a bug"):
            simulate(SimulationConfig(duration=0.5, implementation=implementation))
