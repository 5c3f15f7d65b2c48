"""The failures a run can meet, told apart by type.

A :class:`ControlFailure` stops a run and keeps what was logged (a law cannot produce a
command); everything else that goes wrong before a run is a ``ValueError`` naming the input.
"""

import re


class ControlFailure(RuntimeError):
    """A law cannot produce a command; the simulation stops and keeps what was logged."""


class SingularJacobianError(ControlFailure):
    """The hand Jacobian is (numerically) singular, so J⁺ of eqs. 20/34 is not defined."""


class NonFiniteSignalError(ControlFailure):
    """A NaN or infinity reached a law's inputs (the simulation diverged)."""


#: Drake's own run-time failures of a simulation (pydrake raises RuntimeError for them and for
#: wiring or programming errors alike): the integrator giving up, a non-finite state or
#: derivative. These stop a run with "stopped at t = …"; any other RuntimeError is a bug and
#: propagates.
_SIMULATION_FAILURE = re.compile(
    r"integrat|step size|minimum step|error control|NaN|non-?finite|infinit|did not converge",
    re.IGNORECASE)


def is_simulation_failure(error: BaseException) -> bool:
    """The rule that tells a run that went wrong from a bug: our :class:`ControlFailure` (a law
    cannot produce a command), or a RuntimeError whose message is one of Drake's simulation
    failures (:data:`_SIMULATION_FAILURE`). Anything else (a wrong port, a Python error in a
    system) is not caught."""
    if isinstance(error, ControlFailure):
        return True
    return type(error) is RuntimeError and bool(_SIMULATION_FAILURE.search(str(error)))
