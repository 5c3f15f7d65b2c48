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
    - e0_W                (3: QUATERNION e0 = δq_W (eq. 28); EULER_ROTATION e0 = 2 δη δq_W (eq. 30))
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
of δη, so there K0 e0 = δq and the policies matter again (``continuous`` unwinds).

The memory (last measured quaternion, h and the switch count) is updated every
``update_period`` seconds, or at every simulator step when ``update_period`` is 0.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from qfb_drake import quaternion as quat
from qfb_drake.control_terms import FeedbackForm, feedback_vector


class SignPolicy(StrEnum):
    """How the double cover q ≡ −q is resolved in the error (module docstring)."""

    SHORTEST = "shortest"
    CONTINUOUS = "continuous"
    HYBRID = "hybrid"


# Layout of the discrete state: [q_WE at the last update (4), h, switch count].
_Q, _H, _SWITCHES = slice(0, 4), 4, 5
# Layout of the cache entry: [q_WE(4), δη, δq_D(3), δq_W(3), e0_W(3), φ, V, sign applied].
_OUTPUTS = (
    ("quaternion_measured", 0, 4), ("deta", 4, 1), ("dq_D", 5, 3), ("dq_W", 8, 3),
    ("e0_W", 11, 3), ("phi", 14, 1), ("V", 15, 1),
)


def declare_sign_memory(system: LeafSystem, hysteresis: float, update_period: float,
                        initialize, update):
    """Declare the memory ``[q_WE (4), h, switch count]`` on ``system`` and its events:
    ``initialize`` at initialization, ``update`` every ``update_period`` s (every step if 0).
    Checks 0 < hysteresis < 1 and update_period ≥ 0; returns the discrete-state index."""
    if not 0.0 < hysteresis < 1.0:
        raise ValueError(f"hybrid hysteresis width delta must be in (0, 1); got {hysteresis}")
    if not (np.isfinite(update_period) and update_period >= 0.0):
        raise ValueError(f"update_period must be >= 0; got {update_period}")
    memory = system.DeclareDiscreteState(np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
    system.DeclareInitializationDiscreteUpdateEvent(initialize)
    if update_period > 0.0:
        system.DeclarePeriodicDiscreteUpdateEvent(update_period, 0.0, update)
    else:
        system.DeclarePerStepDiscreteUpdateEvent(update)
    return memory


def applied_sign(policy: SignPolicy, deta: float, h: float) -> float:
    """The sign the policy applies to the raw pair ``(δη, δq)`` now, given the stored h."""
    if policy is SignPolicy.SHORTEST:
        return -1.0 if deta < 0.0 else 1.0
    if policy is SignPolicy.HYBRID:
        return h
    return 1.0


def updated_sign(policy: SignPolicy, hysteresis: float, deta: float, h: float) -> float:
    """h after an update that saw the raw δη (HYBRID: the jump set h δη < −δ flips h)."""
    if policy is SignPolicy.HYBRID:
        return -h if h * deta < -hysteresis else h
    return applied_sign(policy, deta, h)


def initial_sign(policy: SignPolicy, deta: float) -> float:
    """h(0): +1 if δη(0) ≥ 0 (always +1 for CONTINUOUS), else −1."""
    return 1.0 if policy is SignPolicy.CONTINUOUS or deta >= 0.0 else -1.0


class QuaternionError(LeafSystem):
    """Orientation error of the hand from the desired orientation (module docstring)."""

    def __init__(
        self,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        sign_policy: SignPolicy = SignPolicy.SHORTEST,
        hysteresis: float = 0.2,
        update_period: float = 0.0,
    ):
        LeafSystem.__init__(self)
        self._feedback = FeedbackForm(feedback)
        self._sign_policy = SignPolicy(sign_policy)
        self._delta = float(hysteresis)
        self._X_WE = self.DeclareAbstractInputPort("X_WE", AbstractValue.Make(RigidTransform()))
        self._q_WD = self.DeclareVectorInputPort("quaternion_desired", 4)
        self._memory = declare_sign_memory(self, hysteresis, update_period, self._initialize, self._update)
        self._error = self.DeclareCacheEntry(
            "quaternion error",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(17)), calc=self._calc),
            prerequisites_of_calc={
                self._X_WE.ticket(), self._q_WD.ticket(), self.discrete_state_ticket(self._memory)
            },
        )
        for name, start, size in _OUTPUTS:
            self.DeclareVectorOutputPort(
                name, size, self._slice_output(start, size),
                prerequisites_of_calc={self._error.ticket()},
            )
        memory = {self.discrete_state_ticket(self._memory)}
        self.DeclareVectorOutputPort(
            "h", 1, lambda c, out: out.SetAtIndex(0, self._state(c)[_H]), prerequisites_of_calc=memory
        )
        self.DeclareVectorOutputPort(
            "switch_count", 1, lambda c, out: out.SetAtIndex(0, self._state(c)[_SWITCHES]),
            prerequisites_of_calc=memory,
        )

    @property
    def feedback(self) -> FeedbackForm:
        return self._feedback

    @property
    def sign_policy(self) -> SignPolicy:
        return self._sign_policy

    def _state(self, context) -> np.ndarray:
        return context.get_discrete_state(self._memory).get_value()

    def _slice_output(self, start: int, size: int):
        def calc(context, out):
            out.SetFromVector(self._error.Eval(context)[start : start + size])

        return calc

    def _measured(self, context, q_previous: np.ndarray) -> np.ndarray:
        """q_WE from R_WE, with the sign nearest ``q_previous`` (kept continuous in time)."""
        q = quat.from_rotation_matrix(self._X_WE.Eval(context).rotation().matrix())
        return -q if q @ q_previous < 0.0 else q

    def _raw_error(self, context, q_WE: np.ndarray):
        q_WD = quat.require_unit(self._q_WD.Eval(context), "input quaternion_desired", 1e-6)
        deta, dq_D = quat.error(q_WD, q_WE)
        return q_WD, deta, dq_D

    def _sign(self, deta: float, h: float) -> float:
        """The sign the policy applies to the raw pair now, given the stored h."""
        return applied_sign(self._sign_policy, deta, h)

    def _calc(self, context, abstract_value) -> None:
        state = self._state(context)
        q_WE = self._measured(context, state[_Q])
        q_WD, deta, dq_D = self._raw_error(context, q_WE)
        sign = self._sign(deta, state[_H])
        deta, dq_D = sign * deta, sign * dq_D
        dq_W = quat.error_in_world(q_WD, dq_D)
        abstract_value.set_value(
            np.concatenate(
                (q_WE, [deta], dq_D, dq_W, feedback_vector(self._feedback, deta, dq_W),
                 [quat.error_angle(deta, dq_D), quat.lyapunov_function(deta), sign])
            )
        )

    def _initialize(self, context, discrete_state) -> EventStatus:
        q_WE = quat.from_rotation_matrix(self._X_WE.Eval(context).rotation().matrix())
        _, deta, _ = self._raw_error(context, q_WE)
        h = initial_sign(self._sign_policy, deta)
        discrete_state.set_value(self._memory, np.concatenate((q_WE, [h, 0.0])))
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state) -> EventStatus:
        state = self._state(context).copy()
        error = self._error.Eval(context)  # of the state before this update: reuse it
        q_WE, deta = error[0:4], error[4] * error[16]  # δη before the policy's sign
        h = state[_H]
        new_h = updated_sign(self._sign_policy, self._delta, deta, h)
        state[_Q] = q_WE
        state[_SWITCHES] += float(new_h != h)
        state[_H] = new_h
        discrete_state.set_value(self._memory, state)
        return EventStatus.Succeeded()
