"""HandKinematics: the hand frame E's pose, Jacobian, twist and bias acceleration from a plant.

.. pydrake_system::

    name: HandKinematics
    input_ports:
    - position          (with_velocity=False: q, size nq)
    - estimated_state   (with_velocity=True: [q; v], size nq + nv)
    output_ports:
    - X_WE              (RigidTransform)
    - p_WE_W            (3)
    - Jv_V_WE_W         (numpy 6 × nv, abstract)
    - V_WE_W            (6, only with_velocity)
    - AsBias_WE_W       (6, only with_velocity)

Eq. 18 in Drake's order: ``V_WE_W = [w_WE_W; v_WE_W] = Jv_V_WE_W v``; eq. 33's ``J̇ θ̇`` is
Drake's bias spatial acceleration ``AsBias_WE_W``, so ``A_WE_W = Jv_V_WE_W v̇ + AsBias_WE_W``.
Both are of the origin of frame E, measured and expressed in W.

The sample comes from a hand model of :mod:`qfb_drake.robot.hand_models` (the plant's kinematics, or
the zero-reference description in :class:`~qfb_drake.systems.ZeroReferenceKinematics`), the
same code the fused laws call inside their tick.

The resolved-rate law needs only q (eq. 20), so ``with_velocity=False`` gives a position-only
input and lets ideal rate servos (θ̇ = θ̇_C) close the loop without an algebraic loop.
The model's workspace (the plant Context) lives in a cache entry (never in ``self``),
evaluated once per input change.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer

from qfb_drake.robot.hand_models import PlantHand


class HandKinematics(LeafSystem):
    """Forward kinematics of frame ``frame_E`` of ``plant`` (see the module docstring).

    ``HandKinematics(plant, frame_E, with_velocity)``, or ``HandKinematics(None, None,
    with_velocity, model=model)`` for any hand model of :mod:`qfb_drake.robot.hand_models`.
    """

    def __init__(self, plant, frame_E, with_velocity: bool, model=None):
        LeafSystem.__init__(self)
        self._model = model if model is not None else PlantHand(plant, frame_E)
        self._with_velocity = with_velocity
        nq, nv = self._model.num_positions, self._model.num_velocities
        if with_velocity:
            self._input = self.DeclareVectorInputPort("estimated_state", nq + nv)
        else:
            self._input = self.DeclareVectorInputPort("position", nq)
        model = self._model
        self._sample = self.DeclareCacheEntry(
            "hand kinematics",
            ValueProducer(allocate=lambda: AbstractValue.Make([model.workspace(), None]),
                          calc=self._calc_sample),
            prerequisites_of_calc={self._input.ticket()},
        )
        needs = {self._sample.ticket()}
        sample = lambda c: self._sample.Eval(c)[1]  # noqa: E731
        self.DeclareAbstractOutputPort(
            "X_WE", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, out: out.set_value(sample(c).X_WE), prerequisites_of_calc=needs,
        )
        self.DeclareVectorOutputPort(
            "p_WE_W", 3, lambda c, out: out.SetFromVector(sample(c).X_WE.translation()),
            prerequisites_of_calc=needs,
        )
        self.DeclareAbstractOutputPort(
            "Jv_V_WE_W", lambda: AbstractValue.Make(np.zeros((6, nv))),
            lambda c, out: out.set_value(sample(c).Jv_V_WE_W), prerequisites_of_calc=needs,
        )
        if with_velocity:
            self.DeclareVectorOutputPort(
                "V_WE_W", 6, lambda c, out: out.SetFromVector(sample(c).V_WE_W),
                prerequisites_of_calc=needs,
            )
            self.DeclareVectorOutputPort(
                "AsBias_WE_W", 6, lambda c, out: out.SetFromVector(sample(c).AsBias_WE_W),
                prerequisites_of_calc=needs,
            )

    @property
    def model(self):
        return self._model

    def _calc_sample(self, context, abstract_value) -> None:
        entry = abstract_value.get_mutable_value()
        entry[1] = self._model.sample(entry[0], self._input.Eval(context), self._with_velocity)
