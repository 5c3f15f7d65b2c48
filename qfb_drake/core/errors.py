"""The failures a run can meet, told apart by type.

A :class:`ControlFailure` stops a run and keeps what was logged (a law cannot produce a
command), and so does a RuntimeError Drake raises while the run advances; everything that goes
wrong before a run is a ``ValueError`` naming the input (or, for a bug of the builder, a
:class:`WiringError`).
"""


class ControlFailure(RuntimeError):
    """A law cannot produce a command; the simulation stops and keeps what was logged."""


class SingularJacobianError(ControlFailure):
    """The hand Jacobian is (numerically) singular, so J⁺ of eqs. 20/34 is not defined."""


class NonFiniteSignalError(ControlFailure):
    """A NaN or infinity reached a law's inputs (the simulation diverged)."""


class WiringError(RuntimeError):
    """A closed loop was built with an input port left unconnected: a bug of the builder, found
    before any simulation step (:func:`qfb_drake.run.diagram.build_diagram` checks every port)."""


def is_simulation_failure(error: BaseException) -> bool:
    """The rule that tells a run that went wrong from a bug, by type: our
    :class:`ControlFailure` (a law cannot produce a command) or a RuntimeError raised by Drake
    while the run advances (the integrator giving up, a non-finite derivative, ...). A Python
    error in a system (TypeError, ValueError, ...) is a bug and is not caught; an unconnected
    port, the one wiring mistake Drake reports only at run time, cannot reach a run (the
    diagram is checked when built, :class:`WiringError`)."""
    if isinstance(error, ControlFailure):
        return True
    return type(error) is RuntimeError
