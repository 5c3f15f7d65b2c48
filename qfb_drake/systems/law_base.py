"""LawSystem: what every resolved-motion law system shares, modular or fused.

Its gains are one numeric parameter in the Context (:class:`qfb_drake.core.gains.LawGains`),
so one built diagram can be re-run or steered with other gains (:meth:`LawSystem.set_gains`).
And it answers what the diagram asks of a controller, so that ``build_diagram`` and
``simulate`` wire and drive the modular laws (``ResolvedRateController``,
``ResolvedAccelerationController``) and the fused ones (``FusedResolvedRate``,
``FusedResolvedAcceleration``) the same way, without asking which kind they are:

* :attr:`evaluates_path` — whether it evaluates the desired path itself (then its task anchor
  is set with :meth:`set_task`), or reads the desired motion from its input ports;
* :meth:`held_command` — the output port of its command sampled every control period and held,
  when it holds its own command (else None: the diagram adds a ZeroOrderHold);
* :meth:`hold_current_command` — set that held command to the command now (initialisation);
* :meth:`health_signals` — the output ports whose entries, stacked, are the run-health signals
  e_p (3), φ (1) and ``inverse_telemetry`` (6) of a tick (:mod:`qfb_drake.run.health_log`);
* :meth:`nullspace_inputs` — the joint-state inputs its null-space terms read besides its hand
  kinematics (a modular law's ``position`` or ``estimated_state``; a fused law reads the joint
  state through its own kinematics input).
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex, ValueProducer

from qfb_drake.core.gains import LawGains


class LawSystem(LeafSystem):
    """The gains parameter and the controller protocol (module docstring).

    ``scalar_K0``: the law takes a scalar k0 (eq. 34: K0 = k0 I or k0 (2 δη)⁻¹ I).
    """

    def __init__(self, gains: LawGains, scalar_K0: bool):
        LeafSystem.__init__(self)
        if not isinstance(gains, LawGains):
            raise TypeError(f"gains must be a qfb_drake.core.gains.LawGains; got {type(gains).__name__}")
        self._scalar_K0 = scalar_K0
        self._gains = self.DeclareNumericParameter(BasicVector(gains.to_vector()))
        self._gains_value = self.DeclareCacheEntry(  # read once per change, not per tick
            "gains", ValueProducer(allocate=lambda: AbstractValue.Make(gains),
                                   calc=lambda c, value: value.set_value(LawGains.from_vector(
                                       c.get_numeric_parameter(self._gains).value()))),
            prerequisites_of_calc={self.numeric_parameter_ticket(NumericParameterIndex(self._gains))})

    # -- gains ------------------------------------------------------------------------------

    def gains(self, context) -> LawGains:
        """The gains in ``context`` (the law's own context)."""
        return self._gains_value.Eval(context)

    def set_gains(self, context, **changes) -> LawGains:
        """Change some gains in ``context``, in the friendly forms of :meth:`LawGains.make`
        (``Kp``, ``K0``, ``Kv``, ``Kw``: scalar, 3 diagonal entries or 3×3; ``feedback``,
        ``deta_min``, ``nullspace_gain``, ``nullspace_damping``); ValueError names a bad one."""
        return self.replace_gains(context, self.gains(context).changed(self._scalar_K0, **changes))

    def replace_gains(self, context, gains: LawGains) -> LawGains:
        """Put a whole, already checked :class:`LawGains` into ``context``."""
        context.get_mutable_numeric_parameter(self._gains).SetFromVector(gains.to_vector())
        return gains

    def set_feedback(self, context, form) -> None:
        """Switch the feedback form in ``context`` (a modular diagram's QuaternionError, which
        computes e0, is switched by :meth:`qfb_drake.run.diagram.BuiltDiagram.set_feedback`)."""
        self.set_gains(context, feedback=form)

    # -- the controller protocol ------------------------------------------------------------

    @property
    def evaluates_path(self) -> bool:
        """True when the desired motion is evaluated inside (module docstring)."""
        return False

    def set_task(self, context, q_WD0=None, path_offset=None) -> None:
        """Set the initial desired quaternion and/or the path offset (only when the path is
        evaluated inside; otherwise the desired motion's source holds them)."""
        raise ValueError("this law reads the desired motion from its ports; set the task there")

    def held_command(self, name: str):
        """The output port ``<name>_held`` when the law holds its own command, else None."""
        return None

    def hold_current_command(self, context) -> None:
        """Set the held command to the command now (nothing to do without one)."""

    def nullspace_inputs(self) -> list:
        """The input ports of the null-space terms (module docstring); none by default."""
        return []

    def health_signals(self, error) -> list:
        """The ports of [e_p (3); φ (1); inverse_telemetry (6)] (module docstring): the law's
        ``e_p_W`` and ``inverse_telemetry`` and ``error``'s ``phi`` (a QuaternionError)."""
        return [self.GetOutputPort("e_p_W"), error.GetOutputPort("phi"),
                self.GetOutputPort("inverse_telemetry")]
