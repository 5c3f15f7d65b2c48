"""QuaternionError: Yuan's orientation error {δη, δq} and the feedback e0 (eqs. 13, 27, 28, 30).

.. pydrake_system::

    name: QuaternionError
    input_ports:
    - X_WE                (RigidTransform, measured hand pose)
    - quaternion_desired  (4: q_WD)
    output_ports:
    - quaternion_measured (4: q_WE used, see the sign policies)
    - deta                (1: δη of the pair the law uses, eq. 31)
    - dq_D                (3: δq in the desired frame D, eq. 27)
    - dq_W                (3: δq_W = R_WD δq_D)
    - e0_W                (3: QUATERNION e0 = δq_W (eq. 28); EULER_ROTATION e0 = 2 δη δq_W (eq. 30);
                           LOGARITHM e0 = φ r_W, the error's rotation vector)
    - phi                 (1: error angle φ = 2 atan2(‖δq‖, δη), in [0, 2π])
    - V                   (1: eq. 25 for the pair used, V = 2 (1 − δη))
    - h                   (1: the sign applied at the last update, ±1)
    - switch_count        (1: how many times that sign has changed)

``{δη, δq_D} = q_WD* ⊗ q_WE`` (eq. 13 with F1 = D, F2 = E). The unit quaternion double-covers
the rotations (q ≡ −q), so what the law sees depends on a sign policy:

* ``SHORTEST`` (the paper's section II-C): the pair is negated whenever δη < 0, so δη ≥ 0 and
  φ ∈ [0, π]: the hand always turns the short way. Discontinuous at δη = 0 (180°), where
  measurement noise can make it chatter. ``h`` is the sign chosen at the last update.
* ``CONTINUOUS``: no flip. The measured quaternion is kept continuous in time (each extraction
  from R_WE takes the sign nearest the previous sample, as an integrated quaternion would be),
  the desired one comes from eq. 23. δη may be negative and δq feedback then rotates the long
  way round (unwinding, φ → 2π).
* ``HYBRID``: Mayhew, Sanfelice & Teel, "Quaternion-based hybrid control for robust global
  attitude tracking", IEEE TAC 56(11), 2011. A memory state h ∈ {−1, +1} (discrete state in the
  Context) with the flow set ``h δη ≥ −δ`` and the jump set ``h δη ≤ −δ``: at an update where
  ``h δη < −δ``, ``h⁺ = −h``. The law uses the pair ``(h δη, h δq)``, so e0 = h δq for the
  quaternion form. The hysteresis width 0 < δ < 1 makes the switch robust: noise smaller than δ
  in δη cannot switch h back and forth. h(0) = +1 if δη(0) ≥ 0 else −1.

For the EULER_ROTATION form e0 = 2 δη δq = sin φ r is invariant under (δη, δq) → −(δη, δq),
so in the resolved-rate law the three policies give the same feedback (their δη, V and h
outputs still differ). The resolved-acceleration law's eq. 44 gain (2 δη)⁻¹ carries the sign
of δη, so there K0 e0 = δq and the policies matter again (``continuous`` unwinds). The LOGARITHM
form φ r is odd like δq: under ``continuous`` a pair with δη < 0 gives φ ∈ (π, 2π) about r,
the long way round (docs/error_forms.md).

The memory (last measured quaternion, h and the switch count) is updated every
``update_period`` seconds, or at every simulator step when ``update_period`` is 0. Under
``SHORTEST`` the law needs no memory, so none is declared (no event per tick) unless
``track_switches`` asks for the count of sign changes (the diagram asks for it under
measurement noise); without it ``h`` is the sign applied now, ``switch_count`` stays 0 and
``quaternion_measured`` is the canonical quaternion (w ≥ 0). (Without noise, φ is
non-increasing under either law from δη(0) ≥ 0, so δη does not cross 0.)

The formulas are :mod:`qfb_drake.core.formulas` (``signed_error``, ``feedback``,
``sign_memory_update``, …), the same functions the fused laws call. The feedback form is a
numeric parameter (:meth:`set_feedback`), so a built diagram can switch it.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, ValueProducer

from qfb_drake.core import formulas as f
from qfb_drake.core import quaternion as quat
from qfb_drake.core.choices import FEEDBACK_FORMS, FeedbackForm, SignPolicy



# Layout of the discrete state: [q_WE at the last update (4), h, switch count].
_Q, _H, _SWITCHES = slice(0, 4), 4, 5
# Layout of the cache entry: [q_WE(4), δη, δq_D(3), δq_W(3), e0_W(3), φ, V, sign applied].
_OUTPUTS = (
    ("quaternion_measured", 0, 4), ("deta", 4, 1), ("dq_D", 5, 3), ("dq_W", 8, 3),
    ("e0_W", 11, 3), ("phi", 14, 1), ("V", 15, 1),
)
_IDENTITY_MEMORY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
#: The ports that ``error_telemetry`` stacks, in order (one evaluation for the logger instead of
#: nine; the fused laws have the same port).
ERROR_TELEMETRY = (("deta", 1), ("dq_D", 3), ("dq_W", 3), ("e0_W", 3), ("phi", 1), ("V", 1),
                   ("h", 1), ("switch_count", 1), ("quaternion_measured", 4))


def needs_sign_memory(policy: SignPolicy, track_switches: bool) -> bool:
    """Whether the error needs the memory ``[q_WE, h, switches]`` (and its event per tick)."""
    return SignPolicy(policy) is not SignPolicy.SHORTEST or track_switches


def declare_sign_memory(system: LeafSystem, hysteresis: float, update_period: float,
                        initialize, update):
    """Declare the memory ``[q_WE (4), h, switch count]`` on ``system`` and its events:
    ``initialize`` at initialization, ``update`` every ``update_period`` s (every step if 0).
    Checks 0 < hysteresis < 1 and update_period ≥ 0; returns the discrete-state index."""
    check_memory_arguments(hysteresis, update_period)
    memory = system.DeclareDiscreteState(np.array(_IDENTITY_MEMORY))
    system.DeclareInitializationDiscreteUpdateEvent(initialize)
    if update_period > 0.0:
        system.DeclarePeriodicDiscreteUpdateEvent(update_period, 0.0, update)
    else:
        system.DeclarePerStepDiscreteUpdateEvent(update)
    return memory


def check_memory_arguments(hysteresis: float, update_period: float) -> None:
    if not 0.0 < hysteresis < 1.0:
        raise ValueError(f"hybrid hysteresis width delta must be in (0, 1); got {hysteresis}")
    if not (np.isfinite(update_period) and update_period >= 0.0):
        raise ValueError(f"update_period must be >= 0; got {update_period}")


def initial_memory(policy: SignPolicy, q_WD, q_WE) -> np.ndarray:
    """The memory at initialization: the canonical q_WE (w ≥ 0) and h(0) from the raw δη."""
    deta, _ = f.quaternion_error(q_WD, q_WE)
    return np.array((*q_WE, f.initial_sign(policy, deta), 0.0))


def updated_memory(policy: SignPolicy, hysteresis: float, q_WE, deta_raw, memory) -> np.ndarray:
    """The memory after an update that measured ``q_WE`` with the raw ``δη``."""
    h, switches = f.sign_memory_update(policy, hysteresis, deta_raw, memory[4], memory[5])
    return np.array((*q_WE, h, switches))


class QuaternionError(LeafSystem):
    """Orientation error of the hand from the desired orientation (module docstring)."""

    def __init__(
        self,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        sign_policy: SignPolicy = SignPolicy.SHORTEST,
        hysteresis: float = 0.2,
        update_period: float = 0.0,
        track_switches: bool = False,
    ):
        LeafSystem.__init__(self)
        self._sign_policy = SignPolicy(sign_policy)
        self._delta = float(hysteresis)
        check_memory_arguments(hysteresis, update_period)
        self._form = self.DeclareNumericParameter(BasicVector([float(FEEDBACK_FORMS.index(FeedbackForm(feedback)))]))
        self._X_WE = self.DeclareAbstractInputPort("X_WE", AbstractValue.Make(RigidTransform()))
        self._q_WD = self.DeclareVectorInputPort("quaternion_desired", 4)
        self._memory = None
        prerequisites = {self._X_WE.ticket(), self._q_WD.ticket(), self.all_parameters_ticket()}
        if needs_sign_memory(self._sign_policy, track_switches):
            self._memory = declare_sign_memory(self, hysteresis, update_period, self._initialize,
                                               self._update)
            prerequisites.add(self.discrete_state_ticket(self._memory))
        self._error = self.DeclareCacheEntry(
            "quaternion error",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(17)), calc=self._calc),
            prerequisites_of_calc=prerequisites,
        )
        for name, start, size in _OUTPUTS:
            self.DeclareVectorOutputPort(
                name, size, self._slice_output(start, size),
                prerequisites_of_calc={self._error.ticket()},
            )
        memory = ({self.discrete_state_ticket(self._memory)} if self._memory is not None
                  else {self._error.ticket()})
        self.DeclareVectorOutputPort(
            "h", 1, lambda c, out: out.SetAtIndex(0, self._memory_now(c)[_H]), prerequisites_of_calc=memory
        )
        self.DeclareVectorOutputPort(
            "switch_count", 1, lambda c, out: out.SetAtIndex(0, self._memory_now(c)[_SWITCHES]),
            prerequisites_of_calc=memory,
        )
        self.DeclareVectorOutputPort(
            "error_telemetry", sum(size for _, size in ERROR_TELEMETRY), self._calc_error_telemetry,
            prerequisites_of_calc=memory | {self._error.ticket()},
        )

    def feedback(self, context=None) -> FeedbackForm:
        """The feedback form in ``context`` (the default one if None)."""
        context = context if context is not None else self.CreateDefaultContext()
        return FEEDBACK_FORMS[int(context.get_numeric_parameter(self._form).GetAtIndex(0))]

    def set_feedback(self, context, form) -> None:
        """Switch the feedback form (e0 = δq, 2 δη δq or φ r) in ``context``."""
        context.get_mutable_numeric_parameter(self._form).SetAtIndex(0, float(FEEDBACK_FORMS.index(FeedbackForm(form))))

    @property
    def sign_policy(self) -> SignPolicy:
        return self._sign_policy

    def _memory_now(self, context) -> np.ndarray:
        if self._memory is not None:
            return context.get_discrete_state(self._memory).get_value()
        error = self._error.Eval(context)
        return np.array((*error[0:4], error[16], 0.0))

    def _calc_error_telemetry(self, context, out) -> None:
        e, memory = self._error.Eval(context), self._memory_now(context)
        out.SetFromVector(np.concatenate((e[4:16], memory[_H:_SWITCHES + 1], e[0:4])))

    def _slice_output(self, start: int, size: int):
        def calc(context, out):
            out.SetFromVector(self._error.Eval(context)[start : start + size])

        return calc

    def _measured(self, context) -> tuple:
        """q_WE from R_WE (canonical, w ≥ 0)."""
        return tuple(quat.from_rotation_matrix(self._X_WE.Eval(context).rotation().matrix()).tolist())

    def _desired(self, context) -> tuple:
        return tuple(quat.require_unit(self._q_WD.Eval(context), "input quaternion_desired", 1e-6).tolist())

    def _calc(self, context, abstract_value) -> None:
        q_WE = self._measured(context)
        h = 1.0
        if self._memory is not None:
            memory = context.get_discrete_state(self._memory).get_value()
            q_WE = f.nearest_sign(q_WE, tuple(memory[_Q]))  # kept continuous in time
            h = memory[_H]
        q_WD = self._desired(context)
        deta, dq_D, dq_W, sign = f.signed_error(self._sign_policy, q_WD, q_WE, h)
        abstract_value.set_value(np.array((
            *q_WE, deta, *dq_D, *dq_W, *f.feedback(self.feedback(context), deta, dq_W),
            f.error_angle(deta, dq_D), f.lyapunov_function(deta), sign)))

    def _initialize(self, context, discrete_state) -> EventStatus:
        memory = initial_memory(self._sign_policy, self._desired(context), self._measured(context))
        discrete_state.set_value(self._memory, memory)
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state) -> EventStatus:
        error = self._error.Eval(context)  # of the state before this update: reuse it
        q_WE, deta_raw = tuple(error[0:4]), error[4] * error[16]  # δη before the policy's sign
        discrete_state.set_value(self._memory, updated_memory(
            self._sign_policy, self._delta, q_WE, deta_raw, context.get_discrete_state(self._memory).get_value()))
        return EventStatus.Succeeded()
