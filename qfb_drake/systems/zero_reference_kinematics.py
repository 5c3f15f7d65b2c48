"""ZeroReferenceKinematics: HandKinematics's outputs from a zero-reference-position description.

.. pydrake_system::

    name: ZeroReferenceKinematics
    input_ports:
    - position          (with_velocity=False: q, size n)
    - estimated_state   (with_velocity=True: [q; v], size 2n)
    output_ports:
    - X_WE              (RigidTransform)
    - p_WE_W            (3)
    - Jv_V_WE_W         (numpy 6 × n, abstract)
    - V_WE_W            (6, only with_velocity)
    - AsBias_WE_W       (6, only with_velocity)

The same ports, meanings and order as :class:`~qfb_drake.systems.HandKinematics` (a drop-in
replacement), computed by :mod:`qfb_drake.zero_reference` from the joint axes at q = 0 alone:
``R_WE = R_1⋯R_n [n, a × n, a]`` and ``p_WE`` by successive rotations about the zero-position
axes; eq. 18's Jacobian with columns ``[u'_i; u'_i × (p − r'_i)]`` (Drake's [rotation;
translation]); ``V_WE_W = J v``; eq. 33's ``J̇ θ̇ = AsBias_WE_W``. Everything comes from one
cache entry, evaluated once per input change.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer

from qfb_drake import zero_reference as zr
from qfb_drake.systems.hand_kinematics import declare_hand_outputs


class ZeroReferenceKinematics(LeafSystem):
    """Hand kinematics of a :class:`~qfb_drake.zero_reference.ZeroReferenceDescription`."""

    def __init__(self, description: zr.ZeroReferenceDescription, with_velocity: bool):
        LeafSystem.__init__(self)
        if not isinstance(description, zr.ZeroReferenceDescription):
            raise TypeError(f"description must be a ZeroReferenceDescription; got {type(description).__name__}")
        self._description = description
        self._with_velocity = with_velocity
        n = description.num_joints
        self._n = n
        if with_velocity:
            self._input = self.DeclareVectorInputPort("estimated_state", 2 * n)
        else:
            self._input = self.DeclareVectorInputPort("position", n)

        def allocate():
            zeros = zr.Evaluation(np.eye(3), np.zeros(3), np.zeros((6, n)), np.zeros(6), np.zeros(6))
            return AbstractValue.Make(zeros)

        self._sample = self.DeclareCacheEntry(
            "zero-reference kinematics",
            ValueProducer(allocate=allocate, calc=self._calc_sample),
            prerequisites_of_calc={self._input.ticket()},
        )
        declare_hand_outputs(
            self, self._sample, n, with_velocity,
            # The product of exact rotations is orthonormal to rounding (≈ 1e-15), well inside
            # RotationMatrix's validity check; skip it as HandKinematics's plant routine does.
            pose=lambda sample: RigidTransform(RotationMatrix.MakeUnchecked(sample.R_WE), sample.p_WE_W),
            position=lambda sample: sample.p_WE_W,
        )

    @property
    def description(self) -> zr.ZeroReferenceDescription:
        return self._description

    def _calc_sample(self, context, abstract_value) -> None:
        x = self._input.Eval(context)
        v = x[self._n :] if self._with_velocity else None
        abstract_value.set_value(zr.evaluate(self._description, x[: self._n], v))
