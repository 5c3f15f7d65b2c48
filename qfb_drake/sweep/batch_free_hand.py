"""The free hand of N runs for the batch stepper (:mod:`qfb_drake.sweep.stepper`).

J = I (:class:`qfb_drake.robot.hand_models.IdealHand`): the laws' command is the hand's twist
(eq. 20's bracket, :func:`qfb_drake.core.formulas.rate_twist`) or spatial acceleration (eq. 34's,
:func:`~qfb_drake.core.formulas.acceleration_twist` with :func:`~qfb_drake.core.formulas.k0_used`),
and each held period is the exact free-hand step of the diagram's FreeHand
(:func:`qfb_drake.systems.free_hand.rate_step`, :func:`~qfb_drake.systems.free_hand.acceleration_step`).
The hand starts at the world origin aligned with W, as in the diagram.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from qfb_drake.core import formulas as f
from qfb_drake.core.choices import Law
from qfb_drake.sweep.batch_setup import BatchGains, health_inputs, task_components
from qfb_drake.systems.free_hand import acceleration_step, rate_step
from qfb_drake.task.placement import place_task
from qfb_drake.task.paths import circle_components

#: The message of a run whose state became non-finite.
NONFINITE_STATE = "the state has a NaN or infinity"


class FreeHandRuns:
    """N free hands: state ``q`` (4 components), ``p``, ``w``, ``v`` (3 each), arrays over runs."""

    num_joints = 0
    joint_names: tuple = ()
    loading_warnings: tuple = ()
    refused: dict = {}  # no start is refused (ArmRuns.refused)

    def __init__(self, configs: list):
        first = configs[0]
        n = len(configs)
        self.acceleration = first.law == Law.ACCELERATION
        self.hc = first.control_period
        self.gains = BatchGains.of(configs, 6)
        self.health_inputs = health_inputs(configs)
        tasks = [place_task(RigidTransform(), c) for c in configs]
        self.q_WD, self.circle = task_components(tasks)
        c0 = tasks[0].circle
        self._circle_args = (c0.radius, c0.speed / c0.radius, c0.start_phase)
        zeros = np.zeros(n)
        self.q = (zeros + 1.0, zeros.copy(), zeros.copy(), zeros.copy())
        self.p, self.w, self.v = (zeros.copy(),) * 3, (zeros.copy(),) * 3, (zeros.copy(),) * 3
        if self.acceleration and not first.start_at_rest:  # J⁺ V_d(0) with J = I
            self.v = tuple(zeros + x for x in self.desired(0.0)[1])

    def desired(self, t: float):
        """``(p_d, ṗ_d, p̈_d)`` of every run at ``t`` (3-tuples of components)."""
        return circle_components(self.circle, *self._circle_args, t)

    def measure(self):
        """``(q_WE, p_WE, failures)``: the integrated orientation (kept continuous: the
        stepper takes the sign nearest the last measurement), the position and the runs whose
        state is not finite (run → message)."""
        q, p, w = self.q, self.p, self.w
        bad = ~np.isfinite(q[0] + q[1] + q[2] + q[3] + p[0] + p[1] + p[2] + w[0] + w[1] + w[2])
        return q, p, {int(j): NONFINITE_STATE for j in np.flatnonzero(bad)}

    def law(self, t, V_d, A_d, e0, e_p, deta, det_before, alive):
        """The command, the acceleration law's scalar K0 (None for eq. 20) and the failures (none: J = I)."""
        g = self.gains
        if self.acceleration:
            k0_now = f.k0_used(g.feedback, g.k0, deta, g.deta_min)
            command = f.acceleration_twist(A_d, (*self.w, *self.v), V_d, e0, e_p, k0_now, g.Kw, g.Kv, g.Kp)
        else:
            k0_now = None  # eq. 20 applies the matrix K0 (the stepper logs its λ_max)
            command = f.rate_twist(V_d, e0, e_p, g.K0, g.Kp)
        return command, k0_now, {}

    def update(self, command, alive) -> None:
        """The discrete update at a tick: the exact step of every live run over the held period
        (the diagram's FreeHand state is discrete)."""
        hold = lambda new, old: tuple(np.where(alive, a, b) for a, b in zip(new, old))  # noqa: E731
        if self.acceleration:
            q, p, w, v = acceleration_step(self.q, self.p, self.w, self.v, command[:3], command[3:], self.hc)
            self.w, self.v = hold(w, self.w), hold(v, self.v)
        else:
            q, p = rate_step(self.q, self.p, command[:3], command[3:], self.hc)
        self.q, self.p = hold(q, self.q), hold(p, self.p)

    def integrate(self, command, alive) -> None:
        """Nothing moves between the ticks (the step was the update)."""

    def signals(self) -> dict:
        """The state's logged columns (as the diagram names them)."""
        out = {"hand_p": self.p, "hand_q": self.q}
        if self.acceleration:
            out.update(hand_w=self.w, hand_v=self.v, w_WE_W=self.w, v_WE_W=self.v)
        return out


__all__ = ["FreeHandRuns", "NONFINITE_STATE"]
