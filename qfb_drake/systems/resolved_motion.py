"""ResolvedMotionLaw: the ports, parameters and J⁺ shared by the laws of eqs. 20 and 34.

Not used on its own. It declares the ports both laws read (all in W, Drake order
[rotation; translation]):

- ``X_WE`` (RigidTransform, measured hand pose; its translation is p of eq. 2)
- ``Jv_V_WE_W`` (numpy 6 × nv, abstract: J of eq. 18 in Drake's order)
- ``X_WE_desired`` (RigidTransform: p_d)
- ``V_WE_desired`` (6: [ω_d; ṗ_d])
- ``e0_W`` (3: orientation feedback from :class:`QuaternionError`)
- ``deta`` (1: δη, for eq. 44 and for d e0/dt)
- ``dq_W`` (3: δq_W, for d e0/dt)

and the outputs ``e_p_W`` (3, eq. 2), ``K0_used`` (9, the 3×3 gain applied to e0, row-major)
and ``inverse_telemetry`` (6, :data:`qfb_drake.core.inverse.TELEMETRY`: σ_min, σ_max of J, the
damping λ² used, sign det J, and ‖V‖ and the row-space speed of the tick's joint rates, V = J θ̇:
the rate law's command θ̇_C, the acceleration law's measured θ̇; the health monitor reads these
instead of J). Subclasses add their own inputs and command outputs, and with joint limits the
``limit_telemetry`` output (5, :data:`qfb_drake.core.limits.LIMIT_TELEMETRY`).

The gains are one numeric parameter (:class:`qfb_drake.core.gains.LawGains`, given whole to the
constructor; :meth:`~qfb_drake.systems.law_base.LawSystem.set_gains`), J⁺ one cache entry per J (:class:`qfb_drake.core.inverse.ResolvedInverse`, exact or damped). With
the exact inverse on a 6-joint arm, the sign of det J at the last control update is discrete
state, and a command whose J has the other sign stops the run: a singularity was passed between
two ticks (:func:`qfb_drake.core.inverse.crossed_singularity`).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from qfb_drake.core import formulas as f
from qfb_drake.core.gains import LawGains
from qfb_drake.core.errors import SingularJacobianError
from qfb_drake.core.gains import check_law_arguments
from qfb_drake.core.inverse import TELEMETRY, InverseSettings, ResolvedInverse, crossed_singularity, crossing_message
from qfb_drake.core.limits import LIMIT_TELEMETRY
from qfb_drake.core.limits import telemetry as limit_telemetry
from qfb_drake.systems.law_base import LawSystem


def declare_crossing_memory(system: LeafSystem, update_period: float, current_sign):
    """Discrete state ``[sign det J at the last update]`` (0 before the first), updated every
    ``update_period`` (every step if 0) with ``current_sign(context)``; returns its index."""
    index = system.DeclareDiscreteState(1)

    def update(context, discrete_state):
        discrete_state.set_value(index, [current_sign(context)])
        return EventStatus.Succeeded()

    if update_period > 0.0:
        system.DeclarePeriodicDiscreteUpdateEvent(update_period, 0.0, update)
    else:
        system.DeclarePerStepDiscreteUpdateEvent(update)
    return index


def check_crossing(det_sign_before: float, inverse: ResolvedInverse, time: float) -> None:
    """Raise :class:`SingularJacobianError` when det J changed sign since the last update."""
    if crossed_singularity(det_sign_before, inverse.det_sign):
        raise SingularJacobianError(crossing_message(time, inverse.sigma_ratio))


class ResolvedMotionLaw(LawSystem):
    """Common ports of the resolved-rate and resolved-acceleration laws."""

    def __init__(self, num_velocities: int, gains: LawGains, inverse: InverseSettings,
                 update_period: float, scalar_K0: bool):
        LawSystem.__init__(self, gains, scalar_K0)
        check_law_arguments(num_velocities, inverse.singular_tolerance)
        self._nv = num_velocities
        self._settings = inverse
        pose = AbstractValue.Make(RigidTransform())
        self._X_WE = self.DeclareAbstractInputPort("X_WE", pose)
        self._J = self.DeclareAbstractInputPort(
            "Jv_V_WE_W", AbstractValue.Make(np.zeros((6, num_velocities)))
        )
        self._X_WE_desired = self.DeclareAbstractInputPort("X_WE_desired", pose)
        self._V_desired = self.DeclareVectorInputPort("V_WE_desired", 6)
        self._e0 = self.DeclareVectorInputPort("e0_W", 3)
        self._deta = self.DeclareVectorInputPort("deta", 1)
        self._dq_W = self.DeclareVectorInputPort("dq_W", 3)
        self._inverse = self.DeclareCacheEntry(
            "inverse", ValueProducer(allocate=lambda: AbstractValue.Make(object()),
                                     calc=self._calc_inverse),
            prerequisites_of_calc={self._J.ticket()},
        )
        self._det_memory = None
        if not inverse.damped and num_velocities == 6:
            self._det_memory = declare_crossing_memory(
                self, update_period, lambda c: self._inverse.Eval(c).det_sign)
        self.DeclareVectorOutputPort(
            "e_p_W", 3, lambda c, out: out.SetFromVector(self.position_error(c)),
            prerequisites_of_calc={self._X_WE.ticket(), self._X_WE_desired.ticket()},
        )

    def _declare_inverse_telemetry(self, rates, prerequisites) -> None:
        """The ``inverse_telemetry`` output (:meth:`ResolvedInverse.telemetry`), with
        ``rates(context)`` the tick's joint rates θ̇ (subclasses)."""
        self.DeclareVectorOutputPort(
            "inverse_telemetry", len(TELEMETRY),
            lambda c, out: out.SetFromVector(self._inverse.Eval(c).telemetry(rates(c))),
            prerequisites_of_calc={self._inverse.ticket()} | set(prerequisites),
        )

    def _declare_limited(self, calc, prerequisites) -> None:
        """The ``limited`` cache entry, ``calc(context)`` = ``(LimitedCommand, ‖steering‖)`` of
        :mod:`qfb_drake.core.laws`, and the ``limit_telemetry`` output reading it."""
        self._limited = self.DeclareCacheEntry(
            "limited", ValueProducer(allocate=lambda: AbstractValue.Make(object()),
                                     calc=lambda c, value: value.set_value(calc(c))),
            prerequisites_of_calc=set(prerequisites))
        self.DeclareVectorOutputPort(
            "limit_telemetry", len(LIMIT_TELEMETRY),
            lambda c, out: out.SetFromVector(limit_telemetry(*self._limited.Eval(c))),
            prerequisites_of_calc={self._limited.ticket()})

    @property
    def num_velocities(self) -> int:
        return self._nv

    def position_error(self, context) -> np.ndarray:
        """Eq. 2, e_p = p − p_d."""
        return np.array(f.position_error(self._X_WE.Eval(context).translation(),
                                         self._X_WE_desired.Eval(context).translation()))

    def inverse(self, context) -> ResolvedInverse:
        """J⁺ of this tick, checked for a singularity passed since the last update."""
        inverse = self._inverse.Eval(context)
        if self._det_memory is not None:
            check_crossing(context.get_discrete_state(self._det_memory).value()[0], inverse,
                           context.get_time())
        return inverse

    def _calc_inverse(self, context, abstract_value) -> None:
        J = np.asarray(self._J.Eval(context))
        if J.shape != (6, self._nv):
            raise ValueError(f"input Jv_V_WE_W must be 6x{self._nv}; got {J.shape}")
        abstract_value.set_value(ResolvedInverse(J, self._settings))
