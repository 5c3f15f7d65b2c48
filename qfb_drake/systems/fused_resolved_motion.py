"""FusedResolvedMotion: hand kinematics, quaternion error and a law in one evaluation per tick.

Not used on its own: :class:`~qfb_drake.systems.FusedResolvedRate` (eq. 20) and
:class:`~qfb_drake.systems.FusedResolvedAcceleration` (eq. 34) add the law. Together they compute
what the modular chain ``HandKinematics → QuaternionError → ResolvedRateController`` (or
``ResolvedAccelerationController``) computes, under the same output port names, so the diagram's
logger and joint level connect unchanged (``implementation: fused`` in the config). The modular
systems stay the readable reference; tests/test_fused_equivalence.py checks that both give the
same logs to 1e-9.

.. pydrake_system::

    name: FusedResolvedMotion
    input_ports:
    - position            (with_velocity=False: q) or
    - estimated_state     (with_velocity=True: [q; v])
    - X_WE_desired        (RigidTransform, p_d)            \\
    - quaternion_desired  (4: q_WD)                         | only without ``path``
    - V_WE_desired        (6: [ω_d; ṗ_d])                   |
    - A_WE_desired        (6: [ω̇_d; p̈_d], if the law needs it) /
    output_ports:
    - X_WE, p_WE_W, Jv_V_WE_W (, V_WE_W, AsBias_WE_W)          as HandKinematics
    - quaternion_measured, deta, dq_D, dq_W, e0_W, phi, V, h,
      switch_count                                               as QuaternionError
    - e_p_W, K0_used, and the law's commands                     as the modular law
    - error_telemetry     (18: deta, dq_D, dq_W, e0_W, phi, V, h, switch_count,
                           quaternion_measured stacked, for the logger)
    - <command>_held      (nv; only with ``hold_command``: the command sampled every
                           ``update_period`` and held, what a ZeroOrderHold would output)

The desired motion comes either from the input ports (any source, e.g. DesiredTrajectory) or,
with ``path`` and a constant ``q_WD`` given, from ``path(t)`` called inside the tick (no port
round trip; the diagram keeps a DesiredTrajectory on the same path for the logs).

Per control tick everything is one cache entry, ``tick``, on the state input, the time, the
desired inputs and the sign memory: the plant's X_WE and J (and V_WE = J v, J̇v) in the plant
Context that lives in the entry (never in ``self``), q_WE with the sign nearest the last update,
``{δη, δq_D} = q_WD* ⊗ q_WE`` (eq. 13), the policy's sign, δq_W, e0 (eq. 28 or 30), e_p (eq. 2),
J⁺ (:class:`~qfb_drake.control_terms.ResolvedInverse`, formed once and applied to both
right-hand sides) and the commands. The error runs on Python floats
(:func:`qfb_drake.quaternion.from_rotation_matrix_floats`, ``relative_floats``,
``rotate_floats``: the same operations as their numpy originals, so an exact half-turn stays
exact) instead of ~30 numpy calls on 3- and 4-vectors. Log-only outputs (φ, V) are computed when the logger asks.

Discrete state: the sign memory ``[q_WE, h, switch count]`` (QuaternionError's layout, updated
with its policy functions every ``update_period``, or every step when 0) and, with
``hold_command``, the held command, updated by the same event. With the command held here the
kinematic loop needs one Python event per tick and no ZeroOrderHold; call
:meth:`hold_current_command` where a ZeroOrderHold's state would be set.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from qfb_drake import quaternion as quat
from qfb_drake.control_terms import (
    FeedbackForm, ResolvedInverse, check_law_arguments, feedback_vector_floats,
)
from qfb_drake.systems.quaternion_error import (
    declare_sign_memory,
    SignPolicy, applied_sign, initial_sign, updated_sign,
)

_H, _SWITCHES = 4, 5  # the memory layout of QuaternionError: [q_WE (4), h, switch count]
#: The ports that ``error_telemetry`` stacks (one evaluation for the logger instead of nine).
ERROR_TELEMETRY = (("deta", 1), ("dq_D", 3), ("dq_W", 3), ("e0_W", 3), ("phi", 1), ("V", 1),
                   ("h", 1), ("switch_count", 1), ("quaternion_measured", 4))
_ORIGIN = np.zeros(3)
_ZERO3 = np.zeros(3)


def block_gain(K_rotation: np.ndarray, K_translation: np.ndarray) -> np.ndarray:
    """The 6 × 6 ``diag(K_rotation, K_translation)``: one dot for both halves of a twist."""
    G = np.zeros((6, 6))
    G[:3, :3], G[3:, 3:] = K_rotation, K_translation
    return G


class _Tick:
    """The ``tick`` cache entry (module docstring); the plant Context lives here."""

    __slots__ = ("plant_context", "v", "X_WE", "J", "V_WE", "AsBias", "V_d", "A_d", "q_WE", "q_WD",
                 "deta_raw", "sign", "deta", "dq_D", "dq_W", "e0", "e_p", "J_plus", "commands")

    def __init__(self, plant_context, nv: int):
        self.plant_context = plant_context
        self.v = np.zeros(nv)
        self.X_WE = RigidTransform()
        self.J = np.zeros((6, nv))
        self.V_WE = self.AsBias = self.V_d = self.A_d = np.zeros(6)
        self.q_WE = self.q_WD = (1.0, 0.0, 0.0, 0.0)
        self.deta_raw = self.sign = self.deta = 1.0
        self.dq_D = self.dq_W = self.e0 = self.e_p = (0.0, 0.0, 0.0)
        self.J_plus = None
        self.commands = {}


class FusedResolvedMotion(LeafSystem):
    """Kinematics + quaternion error (+ a subclass's law) in one evaluation (module docstring)."""

    def __init__(
        self,
        plant,
        frame_E,
        with_velocity: bool,
        feedback: FeedbackForm = FeedbackForm.QUATERNION,
        sign_policy: SignPolicy = SignPolicy.SHORTEST,
        hysteresis: float = 0.2,
        update_period: float = 0.0,
        singular_tolerance: float = 1e-6,
        needs_acceleration_desired: bool = False,
        path=None,
        q_WD=None,
    ):
        LeafSystem.__init__(self)
        nq, nv = plant.num_positions(), plant.num_velocities()
        check_law_arguments(nv, singular_tolerance)
        if (path is None) != (q_WD is None):
            raise ValueError("give both path and q_WD (desired motion inside), or neither (ports)")
        self._plant, self._frame_E, self._world = plant, frame_E, plant.world_frame()
        self._nq, self._nv = nq, nv
        self._with_velocity = with_velocity
        self._feedback = FeedbackForm(feedback)
        self._sign_policy = SignPolicy(sign_policy)
        self._delta = float(hysteresis)
        self._update_period = float(update_period)
        self._singular_tolerance = float(singular_tolerance)
        self._needs_A = needs_acceleration_desired
        self._path = path
        self._q_WD = None if q_WD is None else tuple(
            quat.require_unit(q_WD, "desired quaternion q_WD").tolist())

        if with_velocity:
            self._input = self.DeclareVectorInputPort("estimated_state", nq + nv)
        else:
            self._input = self.DeclareVectorInputPort("position", nq)
        prerequisites = {self._input.ticket()}
        if path is None:
            self._X_WE_desired = self.DeclareAbstractInputPort(
                "X_WE_desired", AbstractValue.Make(RigidTransform()))
            self._q_WD_port = self.DeclareVectorInputPort("quaternion_desired", 4)
            self._V_desired = self.DeclareVectorInputPort("V_WE_desired", 6)
            desired = [self._X_WE_desired, self._q_WD_port, self._V_desired]
            if needs_acceleration_desired:
                self._A_desired = self.DeclareVectorInputPort("A_WE_desired", 6)
                desired.append(self._A_desired)
            prerequisites |= {p.ticket() for p in desired}
        else:
            prerequisites.add(self.time_ticket())

        self._memory = declare_sign_memory(self, hysteresis, update_period, self._initialize, self._update)
        self._held = None  # set by _declare_held_command

        self._tick = self.DeclareCacheEntry(
            "tick",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(_Tick(plant.CreateDefaultContext(), nv)),
                calc=self._calc_tick,
            ),
            prerequisites_of_calc=prerequisites | {self.discrete_state_ticket(self._memory)},
        )
        tick = {self._tick.ticket()}
        self.DeclareAbstractOutputPort(
            "X_WE", lambda: AbstractValue.Make(RigidTransform()),
            lambda c, out: out.set_value(self._tick.Eval(c).X_WE), prerequisites_of_calc=tick,
        )
        self.DeclareAbstractOutputPort(
            "Jv_V_WE_W", lambda: AbstractValue.Make(np.zeros((6, nv))),
            lambda c, out: out.set_value(self._tick.Eval(c).J), prerequisites_of_calc=tick,
        )
        outputs = [
            ("p_WE_W", 3, lambda t: t.X_WE.translation()),
            ("quaternion_measured", 4, lambda t: t.q_WE),
            ("deta", 1, lambda t: (t.deta,)),
            ("dq_D", 3, lambda t: t.dq_D),
            ("dq_W", 3, lambda t: t.dq_W),
            ("e0_W", 3, lambda t: t.e0),
            ("phi", 1, lambda t: (quat.error_angle(t.deta, np.array(t.dq_D)),)),
            ("V", 1, lambda t: (quat.lyapunov_function(t.deta),)),
            ("e_p_W", 3, lambda t: t.e_p),
        ]
        if with_velocity:
            outputs += [("V_WE_W", 6, lambda t: t.V_WE), ("AsBias_WE_W", 6, lambda t: t.AsBias)]
        for name, size, get in outputs:
            self.DeclareVectorOutputPort(name, size, self._tick_output(get), prerequisites_of_calc=tick)
        memory = {self.discrete_state_ticket(self._memory)}
        self.DeclareVectorOutputPort(
            "error_telemetry", sum(size for _, size in ERROR_TELEMETRY),
            self._calc_error_telemetry, prerequisites_of_calc=tick | memory,
        )
        self.DeclareVectorOutputPort(
            "h", 1, lambda c, out: out.SetAtIndex(0, self._state(c)[_H]), prerequisites_of_calc=memory
        )
        self.DeclareVectorOutputPort(
            "switch_count", 1, lambda c, out: out.SetAtIndex(0, self._state(c)[_SWITCHES]),
            prerequisites_of_calc=memory,
        )

    # -- for subclasses -------------------------------------------------------------------------

    def _calc_law(self, tick: _Tick) -> None:
        """Fill ``tick.commands`` (subclasses)."""
        raise NotImplementedError

    def _declare_command(self, name: str, size: int) -> None:
        """An output port reading ``tick.commands[name]``."""
        self.DeclareVectorOutputPort(
            name, size, lambda c, out: out.SetFromVector(self._tick.Eval(c).commands[name]),
            prerequisites_of_calc={self._tick.ticket()},
        )

    def _declare_held_command(self, name: str) -> None:
        """Hold ``commands[name]`` in discrete state (updated with the memory); ``<name>_held``."""
        if self._update_period <= 0.0:
            raise ValueError("a held command needs update_period > 0")
        self._held = (name, self.DeclareDiscreteState(self._nv))
        self.DeclareStateOutputPort(f"{name}_held", self._held[1])

    def _calc_error_telemetry(self, context, out) -> None:
        t = self._tick.Eval(context)
        h, switches = self._state(context)[_H:].tolist()
        out.SetFromVector((
            t.deta, *t.dq_D, *t.dq_W, *t.e0, quat.error_angle(t.deta, np.array(t.dq_D)),
            quat.lyapunov_function(t.deta), h, switches, *t.q_WE))

    def _tick_output(self, get):
        def calc(context, out):
            out.SetFromVector(get(self._tick.Eval(context)))

        return calc

    # -- public ---------------------------------------------------------------------------------

    @property
    def num_velocities(self) -> int:
        return self._nv

    @property
    def feedback(self) -> FeedbackForm:
        return self._feedback

    @property
    def sign_policy(self) -> SignPolicy:
        return self._sign_policy

    def hold_current_command(self, context) -> None:
        """Set the held command to the command now (as a ZeroOrderHold's state is set)."""
        if self._held is not None:
            name, index = self._held
            context.SetDiscreteState(index, self._tick.Eval(context).commands[name])

    # -- evaluation -----------------------------------------------------------------------------

    def _state(self, context) -> np.ndarray:
        return context.get_discrete_state(self._memory).get_value()

    def _desired_quaternion(self, context) -> tuple[float, float, float, float]:
        q = self._q_WD_port.Eval(context)
        w, x, y, z = q.tolist()
        if not abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) <= 1e-6:
            quat.require_unit(q, "input quaternion_desired", 1e-6)  # raises, as QuaternionError
        return w, x, y, z

    def _calc_tick(self, context, abstract_value) -> None:
        t: _Tick = abstract_value.get_mutable_value()
        # kinematics (HandKinematics)
        plant, pc, E, W = self._plant, t.plant_context, self._frame_E, self._world
        x = self._input.Eval(context)
        if self._with_velocity:
            plant.SetPositionsAndVelocities(pc, x)
        else:
            plant.SetPositions(pc, x)
        t.X_WE = X_WE = plant.CalcRelativeTransform(pc, W, E)
        t.J = J = plant.CalcJacobianSpatialVelocity(pc, JacobianWrtVariable.kV, E, _ORIGIN, W, W)
        if self._with_velocity:
            t.v = x[self._nq:]
            t.V_WE = J.dot(t.v)
            t.AsBias = plant.CalcBiasSpatialAcceleration(
                pc, JacobianWrtVariable.kV, E, _ORIGIN, W, W).get_coeffs()
        # desired motion (DesiredTrajectory: V_d = [ω_d; ṗ_d], A_d = [ω̇_d; p̈_d])
        if self._path is None:
            p_d = self._X_WE_desired.Eval(context).translation()
            t.q_WD = q_WD = self._desired_quaternion(context)
            t.V_d = self._V_desired.Eval(context)
            if self._needs_A:
                t.A_d = self._A_desired.Eval(context)
        else:
            p_d, v_d, a_d = self._path(context.get_time())
            t.q_WD = q_WD = self._q_WD
            t.V_d = np.concatenate((_ZERO3, v_d))
            if self._needs_A:
                t.A_d = np.concatenate((_ZERO3, a_d))
        # orientation error (QuaternionError): q_WE with the sign nearest the last update
        rows = X_WE.GetAsMatrix34().tolist()  # [R_WE | p_WE]
        w, x_, y, z = quat.from_rotation_matrix_floats(rows)
        pw, px, py, pz, h, _ = context.get_discrete_state(self._memory).value().tolist()
        if w * pw + x_ * px + y * py + z * pz < 0.0:
            w, x_, y, z = -w, -x_, -y, -z
        t.q_WE = (w, x_, y, z)
        deta, dx, dy, dz = quat.relative_floats(q_WD, t.q_WE)  # eq. 13
        sign = applied_sign(self._sign_policy, deta, h)
        t.deta_raw, t.sign = deta, sign
        t.deta = sign * deta
        t.dq_D = (sign * dx, sign * dy, sign * dz)
        t.dq_W = quat.rotate_floats(q_WD, t.dq_D)
        t.e0 = feedback_vector_floats(self._feedback, t.deta, t.dq_W)
        px, py, pz = rows[0][3], rows[1][3], rows[2][3]
        dx, dy, dz = p_d.tolist()
        t.e_p = (px - dx, py - dy, pz - dz)  # eq. 2
        t.J_plus = ResolvedInverse(J, self._singular_tolerance)
        self._calc_law(t)

    def _hand_pose(self, context) -> RigidTransform:
        """X_WE from the state input alone (for the initialization event)."""
        pc = self._plant.CreateDefaultContext()
        self._plant.SetPositions(pc, self._input.Eval(context)[: self._nq])
        return self._plant.CalcRelativeTransform(pc, self._world, self._frame_E)

    def _initialize(self, context, discrete_state) -> EventStatus:
        # As QuaternionError._initialize: the canonical q_WE (w ≥ 0) and h(0) from the raw δη.
        q_WE = quat.from_rotation_matrix(self._hand_pose(context).rotation().matrix())
        if self._path is None:
            q_WD = quat.require_unit(self._q_WD_port.Eval(context), "input quaternion_desired", 1e-6)
        else:
            q_WD = np.array(self._q_WD)
        deta, _ = quat.error(q_WD, q_WE)
        h = initial_sign(self._sign_policy, deta)
        discrete_state.set_value(self._memory, np.concatenate((q_WE, [h, 0.0])))
        if self._held is not None:  # keep what hold_current_command (or the default) set
            index = self._held[1]
            discrete_state.set_value(index, context.get_discrete_state(index).get_value())
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state) -> EventStatus:
        # As QuaternionError._update (and a ZeroOrderHold), from the tick evaluated for this time.
        t = self._tick.Eval(context)
        _, _, _, _, h, switches = context.get_discrete_state(self._memory).value().tolist()
        new_h = updated_sign(self._sign_policy, self._delta, t.deta_raw, h)
        discrete_state.set_value(
            self._memory, np.array((*t.q_WE, new_h, switches + float(new_h != h))))
        if self._held is not None:
            name, index = self._held
            discrete_state.set_value(index, t.commands[name])
        return EventStatus.Succeeded()
