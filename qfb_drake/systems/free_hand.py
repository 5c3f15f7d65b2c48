r"""FreeHand: an ideal hand that moves exactly as commanded (the reduced model of eqs. 21–24).

.. pydrake_system::

    name: FreeHand
    input_ports:
    - velocity_command      (6: [ω; ṗ], first order) or
    - desired_acceleration  (6: [ω̇; p̈], second order)
    output_ports:
    - X_WE          (RigidTransform)
    - p_WE_W        (3)
    - Jv_V_WE_W     (numpy 6 × 6 identity, abstract)
    - V_WE_W        (6, second order only)
    - AsBias_WE_W   (6 zeros, second order only)
    - state         ([p; q_WE] or [p; q_WE; V], for logging)

With J = I the laws' joint command *is* the hand's twist (eq. 20) or spatial acceleration
(eq. 34), so the closed loop is exactly eqs. 21–22 (first order) or 35–36 (second order), with
no arm and no singularity. It stands in for the arm in studies of the orientation error
dynamics over all of SO(3) (the Monte Carlo of the 180° study), where any real 6-joint arm
meets singular configurations. State ``[p_WE_W; q_WE (; V_WE_W)]``.

Sampled control (``period > 0``): the state is *discrete*, updated every ``period`` by the exact
motion under the command sampled at the start of the period and held over it (what a
zero-order hold feeding the continuous hand would give, without an integrator's error). The
command input is read at the update, so the hand needs no ZeroOrderHold in front of it.

* Rate law (ω, ṗ held, ω in W): ``q ← exp(ω h / 2) ⊗ q`` with
  ``exp(v) = (cos‖v‖, sin‖v‖ v/‖v‖)`` (world-frame ω multiplies on the left), ``p ← p + ṗ h``.
  Exact (:func:`rate_step`).
* Acceleration law (α = ω̇ and a = p̈ held): ``ω(t) = ω_k + α t`` has no closed-form
  orientation. :func:`acceleration_step` takes the fourth-order Magnus step (Iserles and
  Nørsett 1999; Blanes, Casas, Oteo and Ros, Physics Reports 470 (2009), eq. 43 with the
  two-point Gauss rule), which for a linear ω(t) is ``q ← exp(r / 2) ⊗ q`` with the rotation
  vector ``r = h ω(h/2) − (h³/12) ω_k × α``; p and V are exact (``p + v h + a h²/2``,
  ``v + a h``, ``ω_k + α h``). The neglected part of the rotation vector is
  ``e = (h⁵/240) (ω_k × α) × α − (h⁵/720) ω_k × ((ω_k × α) × ω_k) + O(h⁶)``: by Picard
  iteration of the rotation-vector equation for ``q = exp(r/2) ⊗ q_k`` with ω in W,
  ``ṙ = ω − ½ r × ω + (1/12) r × (r × ω) + O(‖r‖⁴ ‖ω‖)``, whose first two iterates are the
  Magnus terms (the h⁴ terms cancel); the true orientation is ``exp(e/2) ⊗ q`` with q the
  step's result, an error of ‖e‖/2 in q per step (tests/test_sweep_free_hand.py checks this
  against Drake's error-controlled integration of the continuous hand).

Continuous control (``period = 0``): continuous state with ``ṗ = v``,
``q̇ = ½ (0, ω) ⊗ q`` (eq. 24 in W form), integrated by the simulator; q is normalised on output.

The two steps are pure functions of components (each vector a tuple of floats, or of numpy
arrays over runs, computed component-wise), so :mod:`qfb_drake.sweep.stepper` advances many runs
with the very same code.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import EventStatus, LeafSystem

from qfb_drake.core import quaternion as quat
from qfb_drake.core.errors import NonFiniteSignalError

rotate_by = quat.rotate_by  # exp(r/2) ⊗ q on components (qfb_drake.core.quaternion)


def rate_step(q_WE, p_WE_W, w_WE_W, v_WE_W, h):
    """One held period of the rate law, exact: ``(exp(ω h/2) ⊗ q, p + ṗ h)``.

    Every vector is a tuple of components (floats, or arrays over runs); returns ``(q, p)``.
    """
    wx, wy, wz = w_WE_W
    px, py, pz = p_WE_W
    vx, vy, vz = v_WE_W
    return rotate_by(q_WE, (wx * h, wy * h, wz * h)), (px + vx * h, py + vy * h, pz + vz * h)


def magnus_rotation_vector(w_WE_W, alpha_W, h):
    """The fourth-order Magnus rotation vector over h for ``ω(t) = ω_k + α t`` (module docstring):
    ``r = h (ω_k + α h/2) − (h³/12) ω_k × α``."""
    wx, wy, wz = w_WE_W
    ax, ay, az = alpha_W
    half, c = 0.5 * h, h * h * h / 12.0
    cx, cy, cz = wy * az - wz * ay, wz * ax - wx * az, wx * ay - wy * ax
    return (h * (wx + half * ax) - c * cx, h * (wy + half * ay) - c * cy, h * (wz + half * az) - c * cz)


def acceleration_step(q_WE, p_WE_W, w_WE_W, v_WE_W, alpha_W, a_W, h):
    """One held period of the acceleration law: ``(q, p, ω, v)`` after h under ω̇ = α, p̈ = a.

    q by the fourth-order Magnus step (:func:`magnus_rotation_vector`), the rest exact.
    """
    px, py, pz = p_WE_W
    vx, vy, vz = v_WE_W
    ax, ay, az = a_W
    wx, wy, wz = w_WE_W
    bx, by, bz = alpha_W
    hh = 0.5 * h * h
    q = rotate_by(q_WE, magnus_rotation_vector(w_WE_W, alpha_W, h))
    p = (px + vx * h + ax * hh, py + vy * h + ay * hh, pz + vz * h + az * hh)
    return q, p, (wx + bx * h, wy + by * h, wz + bz * h), (vx + ax * h, vy + ay * h, vz + az * h)


class FreeHand(LeafSystem):
    """Ideal first- or second-order hand (module docstring)."""

    def __init__(self, X_WE0: RigidTransform, second_order: bool, period: float = 0.0):
        LeafSystem.__init__(self)
        if not (math.isfinite(period) and period >= 0.0):
            raise ValueError(f"FreeHand period must be a finite number >= 0; got {period}")
        self._second_order = second_order
        self._period = float(period)
        q0 = quat.from_rotation_matrix(X_WE0.rotation().matrix())
        x0 = np.concatenate((X_WE0.translation(), q0, np.zeros(6) if second_order else []))
        if self._period > 0.0:
            self.DeclareDiscreteState(len(x0))
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._step)
        else:
            self.DeclareContinuousState(len(x0))
        self._x0 = x0
        name = "desired_acceleration" if second_order else "velocity_command"
        self._command = self.DeclareVectorInputPort(name, 6)
        state = {self.all_state_ticket()}
        self.DeclareAbstractOutputPort(
            "X_WE", lambda: AbstractValue.Make(RigidTransform()), self._calc_pose,
            prerequisites_of_calc=state,
        )
        self.DeclareVectorOutputPort(
            "p_WE_W", 3, lambda c, out: out.SetFromVector(self._x(c)[:3]), prerequisites_of_calc=state
        )
        self.DeclareAbstractOutputPort(
            "Jv_V_WE_W", lambda: AbstractValue.Make(np.eye(6)),
            lambda c, out: out.set_value(np.eye(6)), prerequisites_of_calc={self.nothing_ticket()},
        )
        if second_order:
            self.DeclareVectorOutputPort(
                "V_WE_W", 6, lambda c, out: out.SetFromVector(self._x(c)[7:]),
                prerequisites_of_calc=state,
            )
            self.DeclareVectorOutputPort(
                "AsBias_WE_W", 6, lambda c, out: out.SetFromVector(np.zeros(6)),
                prerequisites_of_calc={self.nothing_ticket()},
            )
        self.DeclareVectorOutputPort(
            "state", len(x0), lambda c, out: out.SetFromVector(self._x(c)), prerequisites_of_calc=state
        )

    @property
    def period(self) -> float:
        """The control period h of the exact step (0: continuous state)."""
        return self._period

    def set_default_state(self, context) -> None:
        """Put the initial pose (and zero twist) into ``context``."""
        self._set_x(context, self._x0)

    def set_twist(self, context, V_WE_W) -> None:
        """Set the hand's twist (second order only)."""
        x = self._x(context).copy()
        x[7:] = V_WE_W
        self._set_x(context, x)

    def _set_x(self, context, x) -> None:
        if self._period > 0.0:
            context.SetDiscreteState(x)
        else:
            context.SetContinuousState(x)

    def _x(self, context) -> np.ndarray:
        if self._period > 0.0:
            return context.get_discrete_state_vector().value()
        return context.get_continuous_state_vector().CopyToVector()

    def _calc_pose(self, context, out) -> None:
        x = self._x(context)
        q = x[3:7] / np.linalg.norm(x[3:7])
        out.set_value(RigidTransform(RotationMatrix(quat.to_rotation_matrix(q)), x[:3]))

    def _step(self, context, discrete_state) -> EventStatus:
        x = self._x(context).tolist()
        u = self._command.Eval(context).tolist()
        h = self._period
        if self._second_order:
            q, p, w, v = acceleration_step(x[3:7], x[:3], x[7:10], x[10:], u[:3], u[3:], h)
            new = (*p, *q, *w, *v)
        else:
            q, p = rate_step(x[3:7], x[:3], u[:3], u[3:], h)
            new = (*p, *q)
        if not all(map(math.isfinite, new)):
            raise NonFiniteSignalError(
                f"free hand: non-finite state after the step from t = {context.get_time():.6g} s "
                f"(command {u})")
        discrete_state.get_mutable_vector().SetFromVector(new)
        return EventStatus.Succeeded()

    def DoCalcTimeDerivatives(self, context, derivatives) -> None:
        x = self._x(context)
        command = self._command.Eval(context)
        V = x[7:] if self._second_order else command
        q = x[3:7]
        xdot = np.concatenate((V[3:], quat.derivative(q, V[:3])))
        if self._second_order:
            xdot = np.concatenate((xdot, command))
        derivatives.get_mutable_vector().SetFromVector(xdot)
