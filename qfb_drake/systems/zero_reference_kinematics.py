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
replacement), computed by :mod:`qfb_drake.robot.zero_reference` from the joint axes at q = 0 alone
(:class:`qfb_drake.robot.hand_models.ZeroReferenceHand`): ``R_WE = R_1⋯R_n [n, a × n, a]`` and
``p_WE`` by successive rotations about the zero-position axes; eq. 18's Jacobian with columns
``[u'_i; u'_i × (p − r'_i)]`` (Drake's [rotation; translation]); ``V_WE_W = J v``; eq. 33's
``J̇ θ̇ = AsBias_WE_W``. Everything comes from one cache entry, evaluated once per input change.
"""

from __future__ import annotations

from qfb_drake.robot import zero_reference as zr
from qfb_drake.robot.hand_models import ZeroReferenceHand
from qfb_drake.systems.hand_kinematics import HandKinematics


class ZeroReferenceKinematics(HandKinematics):
    """Hand kinematics of a :class:`~qfb_drake.robot.zero_reference.ZeroReferenceDescription`."""

    def __init__(self, description: zr.ZeroReferenceDescription, with_velocity: bool):
        HandKinematics.__init__(self, None, None, with_velocity, model=ZeroReferenceHand(description))

    @property
    def description(self) -> zr.ZeroReferenceDescription:
        return self.model.description
