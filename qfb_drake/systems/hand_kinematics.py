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

The resolved-rate law needs only q (eq. 20), so ``with_velocity=False`` gives a position-only
input and lets ideal rate servos (θ̇ = θ̇_C) close the loop without an algebraic loop.
The plant Context lives in a cache entry (never in ``self``), evaluated once per input change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer


def declare_hand_outputs(system: LeafSystem, sample, num_velocities: int, with_velocity: bool,
                         pose, position) -> None:
    """Declare the output ports listed in the module docstring on ``system``, all computed from
    the cache entry ``sample`` (whose value has ``Jv_V_WE_W``, ``V_WE_W``, ``AsBias_WE_W``);
    ``pose(value)`` gives X_WE and ``position(value)`` p_WE_W. Shared by every kinematics
    backend, so they keep the same ports."""
    needs = {sample.ticket()}
    system.DeclareAbstractOutputPort(
        "X_WE", lambda: AbstractValue.Make(RigidTransform()),
        lambda c, out: out.set_value(pose(sample.Eval(c))), prerequisites_of_calc=needs,
    )
    system.DeclareVectorOutputPort(
        "p_WE_W", 3, lambda c, out: out.SetFromVector(position(sample.Eval(c))),
        prerequisites_of_calc=needs,
    )
    system.DeclareAbstractOutputPort(
        "Jv_V_WE_W", lambda: AbstractValue.Make(np.zeros((6, num_velocities))),
        lambda c, out: out.set_value(sample.Eval(c).Jv_V_WE_W), prerequisites_of_calc=needs,
    )
    if with_velocity:
        system.DeclareVectorOutputPort(
            "V_WE_W", 6, lambda c, out: out.SetFromVector(sample.Eval(c).V_WE_W),
            prerequisites_of_calc=needs,
        )
        system.DeclareVectorOutputPort(
            "AsBias_WE_W", 6, lambda c, out: out.SetFromVector(sample.Eval(c).AsBias_WE_W),
            prerequisites_of_calc=needs,
        )


@dataclass
class _KinematicsSample:
    """What one evaluation of the plant's kinematics yields (the cache entry's value)."""

    plant_context: object
    X_WE: RigidTransform
    Jv_V_WE_W: np.ndarray
    V_WE_W: np.ndarray
    AsBias_WE_W: np.ndarray


class HandKinematics(LeafSystem):
    """Forward kinematics of frame ``frame_E`` of ``plant`` (see the module docstring)."""

    def __init__(self, plant, frame_E, with_velocity: bool):
        LeafSystem.__init__(self)
        self._plant = plant
        self._frame_E = frame_E
        self._world = plant.world_frame()
        self._with_velocity = with_velocity
        nq, nv = plant.num_positions(), plant.num_velocities()
        self._nq, self._nv = nq, nv
        if with_velocity:
            self._input = self.DeclareVectorInputPort("estimated_state", nq + nv)
        else:
            self._input = self.DeclareVectorInputPort("position", nq)

        def allocate():
            return AbstractValue.Make(
                _KinematicsSample(
                    plant.CreateDefaultContext(), RigidTransform(), np.zeros((6, nv)),
                    np.zeros(6), np.zeros(6),
                )
            )

        self._sample = self.DeclareCacheEntry(
            "hand kinematics",
            ValueProducer(allocate=allocate, calc=self._calc_sample),
            prerequisites_of_calc={self._input.ticket()},
        )
        declare_hand_outputs(self, self._sample, nv, with_velocity,
                             pose=lambda sample: sample.X_WE,
                             position=lambda sample: sample.X_WE.translation())

    def _calc_sample(self, context, abstract_value) -> None:
        sample: _KinematicsSample = abstract_value.get_mutable_value()
        plant, pc = self._plant, sample.plant_context
        x = self._input.Eval(context)
        plant.SetPositions(pc, x[: self._nq])
        if self._with_velocity:
            plant.SetVelocities(pc, x[self._nq :])
        sample.X_WE = plant.CalcRelativeTransform(pc, self._world, self._frame_E)
        sample.Jv_V_WE_W = plant.CalcJacobianSpatialVelocity(
            pc, JacobianWrtVariable.kV, self._frame_E, np.zeros(3), self._world, self._world
        )
        if self._with_velocity:
            sample.V_WE_W = sample.Jv_V_WE_W @ x[self._nq :]
            sample.AsBias_WE_W = plant.CalcBiasSpatialAcceleration(
                pc, JacobianWrtVariable.kV, self._frame_E, np.zeros(3), self._world, self._world
            ).get_coeffs()
