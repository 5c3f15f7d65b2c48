"""ResolvedMotionLaw: the input ports and checks shared by the laws of eqs. 20 and 34.

Not used on its own. It declares the ports both laws read (all in W, Drake order
[rotation; translation]):

- ``X_WE`` (RigidTransform, measured hand pose; its translation is p of eq. 2)
- ``Jv_V_WE_W`` (numpy 6 × nv, abstract: J of eq. 18 in Drake's order)
- ``X_WE_desired`` (RigidTransform: p_d)
- ``V_WE_desired`` (6: [ω_d; ṗ_d])
- ``e0_W`` (3: orientation feedback from :class:`QuaternionError`)
- ``deta`` (1: δη, for eq. 44 and for d e0/dt)
- ``dq_W`` (3: δq_W, for d e0/dt)

and the diagnostic outputs ``e_p_W`` (3, eq. 2) and ``K0_used`` (9, the 3×3 gain applied to
e0, row-major). Subclasses add their own inputs and command outputs.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from qfb_drake.control_terms import FeedbackForm, check_law_arguments, position_error


class ResolvedMotionLaw(LeafSystem):
    """Common ports of the resolved-rate and resolved-acceleration laws."""

    def __init__(self, num_velocities: int, feedback: FeedbackForm, singular_tolerance: float):
        LeafSystem.__init__(self)
        check_law_arguments(num_velocities, singular_tolerance)
        self._nv = num_velocities
        self._feedback = FeedbackForm(feedback)
        self._singular_tolerance = float(singular_tolerance)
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
        self.DeclareVectorOutputPort(
            "e_p_W", 3, lambda c, out: out.SetFromVector(self.position_error(c)),
            prerequisites_of_calc={self._X_WE.ticket(), self._X_WE_desired.ticket()},
        )

    @property
    def num_velocities(self) -> int:
        return self._nv

    @property
    def feedback(self) -> FeedbackForm:
        return self._feedback

    def position_error(self, context) -> np.ndarray:
        """Eq. 2, e_p = p − p_d."""
        return position_error(
            self._X_WE.Eval(context).translation(), self._X_WE_desired.Eval(context).translation()
        )

    def jacobian(self, context) -> np.ndarray:
        J = np.asarray(self._J.Eval(context))
        if J.shape != (6, self._nv):
            raise ValueError(f"input Jv_V_WE_W must be 6x{self._nv}; got {J.shape}")
        return J
