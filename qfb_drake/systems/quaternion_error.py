"""QuaternionError: Yuan's orientation error {δη, δq} and the feedback e0 (eqs. 13, 27, 28, 30).

.. pydrake_system::

    name: QuaternionError
    input_ports:
    - X_WE                (RigidTransform, measured hand pose)
    - quaternion_desired  (4: q_WD)
    output_ports:
    - quaternion_measured (4: q_WE from R_WE, singularity free, w ≥ 0)
    - deta                (1: δη, eq. 31)
    - dq_D                (3: δq in the desired frame D, eq. 27)
    - dq_W                (3: δq_W = R_WD δq_D)
    - e0_W                (3: QUATERNION e0 = δq_W (eq. 28); EULER_ROTATION e0 = 2 δη δq_W (eq. 30))
    - phi                 (1: error angle φ = 2 atan2(‖δq‖, δη))
    - V                   (1: eq. 25, V = 2 (1 − δη))

``{δη, δq_D} = q_WD* ⊗ q_WE`` (eq. 13 with F1 = D, F2 = E). Sign policy:

* ``SHORTEST`` (default, the paper's section II-C): the pair is negated when δη < 0, so
  δη ≥ 0, φ ∈ [0, π]. At exactly δη = 0 (180°) the sign is left as computed.
* ``CONTINUOUS``: the quaternions are used as they come (q_WE with w ≥ 0 from the rotation
  matrix, q_WD as integrated); δη may be negative and the law may rotate the long way round.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from pydrake.math import RigidTransform
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from qfb_drake import quaternion as quat
from qfb_drake.control_terms import FeedbackForm, feedback_vector


class SignPolicy(str, Enum):
    """How the double cover q ≡ −q is resolved in the error (section II-C)."""

    SHORTEST = "shortest"
    CONTINUOUS = "continuous"


class QuaternionError(LeafSystem):
    """Orientation error of the hand from the desired orientation (module docstring)."""

    def __init__(
        self,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        sign_policy: SignPolicy = SignPolicy.SHORTEST,
    ):
        LeafSystem.__init__(self)
        self._feedback = FeedbackForm(feedback)
        self._sign_policy = SignPolicy(sign_policy)
        self._X_WE = self.DeclareAbstractInputPort("X_WE", AbstractValue.Make(RigidTransform()))
        self._q_WD = self.DeclareVectorInputPort("quaternion_desired", 4)
        # One evaluation a tick: [q_WE(4), δη, δq_D(3), δq_W(3), e0_W(3), φ, V].
        self._error = self.DeclareCacheEntry(
            "quaternion error",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(16)), calc=self._calc),
            prerequisites_of_calc={self._X_WE.ticket(), self._q_WD.ticket()},
        )
        for name, start, size in (
            ("quaternion_measured", 0, 4), ("deta", 4, 1), ("dq_D", 5, 3), ("dq_W", 8, 3),
            ("e0_W", 11, 3), ("phi", 14, 1), ("V", 15, 1),
        ):
            self.DeclareVectorOutputPort(
                name, size, self._slice_output(start, size),
                prerequisites_of_calc={self._error.ticket()},
            )

    @property
    def feedback(self) -> FeedbackForm:
        return self._feedback

    def _slice_output(self, start: int, size: int):
        def calc(context, out):
            out.SetFromVector(self._error.Eval(context)[start : start + size])

        return calc

    def _calc(self, context, abstract_value) -> None:
        q_WE = quat.from_rotation_matrix(self._X_WE.Eval(context).rotation().matrix())
        q_WD = quat.require_unit(self._q_WD.Eval(context), "input quaternion_desired", 1e-6)
        deta, dq_D = quat.error(q_WD, q_WE)
        if self._sign_policy is SignPolicy.SHORTEST and deta < 0.0:
            deta, dq_D = -deta, -dq_D
        dq_W = quat.error_in_world(q_WD, dq_D)
        e0_W = feedback_vector(self._feedback, deta, dq_W)
        abstract_value.set_value(
            np.concatenate(
                (q_WE, [deta], dq_D, dq_W, e0_W,
                 [quat.error_angle(deta, dq_D), quat.lyapunov_rate_law(deta)])
            )
        )
