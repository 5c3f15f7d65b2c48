r"""N runs of one arm at the kinematic joint level, for the batch stepper (:mod:`qfb_drake.sweep.stepper`).

What the diagram builds for ``joint_level: kinematic`` (:mod:`qfb_drake.run.diagram`), on arrays
over runs:

* the arm is loaded as the diagram loads it (:func:`qfb_drake.run.hand_side.load_arm_into`, the plant
  only a kinematic model), its start poses resolved as the diagram resolves them, the task
  placed at each run's hand pose (:func:`qfb_drake.task.placement.place_task`);
* the hand pose, J and J̇v of all runs from one vectorised evaluation of the arm's
  zero-reference description (:class:`qfb_drake.robot.batch_kinematics.BatchKinematics`), the
  measured quaternion by Shepperd's method (:func:`qfb_drake.core.quaternion.shepperd`, compiled
  over the runs);
* J⁺ of the stack of J's (:class:`qfb_drake.core.batch_inverse.BatchInverse`: exact or damped; the
  eigenvalues of J Jᵀ and an LU of J for a well-conditioned undamped run, the SVD for the
  others), the law by :func:`qfb_drake.core.laws.rate_command` /
  :func:`~qfb_drake.core.laws.acceleration_command` themselves, null-space terms included;
  with the exact inverse on a 6-joint arm a sign change of det J since the last tick stops the
  run (:func:`qfb_drake.core.inverse.crossed_singularity`); with ``limits.enabled`` the
  limited laws (:func:`qfb_drake.core.laws.limited_rate_command` /
  :func:`~qfb_drake.core.laws.limited_acceleration_command`) on the diagram's
  :class:`~qfb_drake.core.limits.JointBounds` (:func:`qfb_drake.run.joint_bounds.law_bounds`),
  their ``limit_telemetry`` logged and folded into the health record; a run that starts outside
  the kept range is refused (:attr:`ArmRuns.refused`, the error ``build_diagram`` raises for it)
  and its batch mates run on;
* ideal servos, the held command stepped exactly over each control period: the rate law's
  ``q ← q + h θ̇_C`` (the diagram's Integrator of a piecewise-constant input), the acceleration
  law's ``q ← q + v h + θ̈_C h²/2``, ``v ← v + θ̈_C h``. The rate law's logged joint rates are
  the held command (the diagram's ``ideal_servo_state``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.core import laws
from qfb_drake.core import limits as joint_limits
from qfb_drake.core.choices import Law
from qfb_drake.core.batch_inverse import BatchInverse
from qfb_drake.core.inverse import crossed_singularity, crossing_message
from qfb_drake.robot.arms import resolve_arm
from qfb_drake.robot.batch_kinematics import BatchKinematics
from qfb_drake.robot.loading import LoadOptions
from qfb_drake.robot.zero_reference import from_plant
from qfb_drake.run.controller import inverse_settings, joint_ranges
from qfb_drake.run.hand_side import load_arm_into, resolve_q0
from qfb_drake.run.joint_bounds import arm_limits, check_start, law_bounds
from qfb_drake.sweep.batch_setup import BatchGains, health_inputs, task_components
from qfb_drake.task.paths import circle_components
from qfb_drake.task.placement import place_task

_ARMS: dict = {}  # per process: (url, load options) → LoadedModel


class LoadedModel(SimpleNamespace):
    """An arm loaded for the batch: ``plant``, ``loaded`` (LoadedArm), ``frame_E``,
    ``kinematics`` (BatchKinematics)."""


def arm_model(config) -> LoadedModel:
    """The arm of ``config`` loaded as the diagram loads it (cached per process); ValueError
    when it is not a serial revolute chain (the zero-reference description needs one)."""
    arm = resolve_arm(config.arm)
    options = LoadOptions.from_config(config, arm.ee_frame)
    key = (arm.url, repr(options))
    if key not in _ARMS:
        plant = MultibodyPlant(time_step=0.0)
        loaded, frame_E = load_arm_into(plant, config, arm)
        description = from_plant(plant, frame_E, arm.name)
        _ARMS[key] = LoadedModel(arm=arm, plant=plant, loaded=loaded, frame_E=frame_E,
                                 kinematics=BatchKinematics(description))
    return _ARMS[key]


def start_poses(model: LoadedModel, configs) -> np.ndarray:
    """q(0) of every run (N, n), as the diagram resolves it
    (:func:`qfb_drake.run.hand_side.resolve_q0`, once per distinct ``q0``)."""
    found: dict = {}
    rows = []
    for c in configs:
        key = repr(c.q0)
        if key not in found:
            found[key] = resolve_q0(model.plant, c, model.arm, model.loaded)
        rows.append(found[key])
    return np.array(rows, dtype=float)


class ArmRuns:
    """N runs of one arm: joint positions ``q`` and rates ``v`` (N, n)."""

    def __init__(self, configs: list):
        first = configs[0]
        self.model = model = arm_model(first)
        self.kinematics = model.kinematics
        self.num_joints = n = model.kinematics.num_joints
        self.joint_names = tuple(model.loaded.joint_names)
        self.loading_warnings = tuple(model.loaded.summary.warnings)
        self.acceleration = first.law == Law.ACCELERATION
        self.hc = first.control_period
        self.settings = inverse_settings(first)
        self.gains = BatchGains.of(configs, n)
        self.limits = arm_limits(first, model.plant)  # the shared `limits:` over the model's
        self.bounds = law_bounds(first, model.plant, self.limits)
        self.health_inputs = health_inputs(configs, self.limits)
        self.exact_ratios = (self.health_inputs.small_ratio,)  # the health rules' σ ratio: the SVD decides near it
        self.ranges = joint_ranges(first, model.plant)
        self.check_crossing = not self.settings.damped and n == 6
        self.q = start_poses(model, configs)
        self.v = np.zeros_like(self.q) if self.acceleration else None  # rate: the held command
        start = self.kinematics.evaluate(self.q)
        tasks = [place_task(_pose(start, j), c) for j, c in enumerate(configs)]
        self.q_WD, self.circle = task_components(tasks)
        c0 = tasks[0].circle
        self._circle_args = (c0.radius, c0.speed / c0.radius, c0.start_phase)
        self.initial_failures = {}
        if self.acceleration and not first.start_at_rest:  # J⁺ V_d(0), as simulate's initialize
            inverse = BatchInverse(start.J, self.settings, self.exact_ratios)
            _, v_d, _ = self.desired(0.0)
            zeros = np.zeros(len(configs))
            self.v = inverse.solve(np.array([zeros, zeros, zeros, *(zeros + x for x in v_d)]))
            if self.bounds is not None:  # start inside the limits: v(0) scaled into them
                self.v = joint_limits.start_velocity(self.v, self.q, self.bounds)
            self.initial_failures = inverse.failures
        self.refused = {}  # run → why its start is refused, as build_diagram raises it (bad input)
        for j, q0 in enumerate(self.q):
            try:
                check_start(q0, self.bounds, self.limits)
            except ValueError as e:
                self.refused[j] = f"{type(e).__name__}: {e}"
        self._sample = self.telemetry = self.det_sign = self.limit_telemetry = None

    def desired(self, t: float):
        """``(p_d, ṗ_d, p̈_d)`` of every run at ``t`` (3-tuples of components)."""
        return circle_components(self.circle, *self._circle_args, t)

    def measure(self):
        """``(q_WE, p_WE, failures)`` of every run: one kinematics evaluation (kept for
        :meth:`law`), Shepperd's quaternion (w ≥ 0), none failing here."""
        self._sample = s = self.kinematics.evaluate(self.q, self.v if self.acceleration else None)
        return s.q_WE, s.p_WE_W, {}

    def law(self, t, V_d, A_d, e0, e_p, deta, det_before, alive):
        """The joint command (N, n), the acceleration law's scalar K0 (None for eq. 20), the failures (run → message) and
        the tick's inverse, as the fused law computes them."""
        s = self._sample
        inverse = BatchInverse(s.J, self.settings, self.exact_ratios)
        failures = inverse.failures
        if self.check_crossing:
            for j in np.flatnonzero(crossed_singularity(det_before, inverse.det_sign) & alive):
                failures.setdefault(int(j), crossing_message(t, float(inverse.sigma_ratio[j])))
        V_d = _as_arrays(V_d, len(self.q))
        bounds = self.bounds
        if self.acceleration:
            k0_now = laws.k0_used(self.gains, deta)
            A_d = _as_arrays(A_d, len(self.q))
            if bounds is None:
                command = laws.acceleration_command(inverse, A_d, s.V_WE_W, V_d, e0, e_p, deta,
                                                    s.AsBias_WE_W, self.gains, self.v)
            else:
                limited, steering = laws.limited_acceleration_command(
                    inverse, A_d, s.V_WE_W, V_d, e0, e_p, deta, s.AsBias_WE_W, self.gains, self.q,
                    self.v, bounds)
                command, self.limit_telemetry = limited.command, joint_limits.telemetry(limited, steering)
            self.telemetry = inverse.telemetry(self.v)  # θ̇ measured, as the diagram
        else:
            k0_now = None  # eq. 20 applies the matrix K0 (the stepper logs its λ_max)
            if bounds is None:
                command = laws.rate_command(inverse, V_d, e0, e_p, self.gains, self.q, self.ranges)
            else:
                limited, steering = laws.limited_rate_command(inverse, V_d, e0, e_p, self.gains, self.q,
                                                              self.ranges, bounds)
                command, self.limit_telemetry = limited.command, joint_limits.telemetry(limited, steering)
            if self.v is None:
                self.v = command  # the held command at t = 0 (simulate's hold_current_command)
            self.telemetry = inverse.telemetry(command)  # θ̇_C, as the diagram
        self.det_sign = inverse.det_sign
        return command, k0_now, failures

    def update(self, command, alive) -> None:
        """The discrete update at a tick: the rate law's servos take the new held command."""
        if not self.acceleration:
            self.v = np.where(alive[:, None], command, self.v)

    def integrate(self, command, alive) -> None:
        """The exact motion of every live run over the held period."""
        h, keep = self.hc, alive[:, None]
        if self.acceleration:
            q = self.q + self.v * h + command * (0.5 * h * h)
            self.v = np.where(keep, self.v + command * h, self.v)
        else:
            q = self.q + command * h
        self.q = np.where(keep, q, self.q)

    def signals(self) -> dict:
        """The state's logged columns (``q_<joint>``, ``v_<joint>``), the measured twist."""
        out = {f"q_{name}": self.q[:, i] for i, name in enumerate(self.joint_names)}
        out.update({f"v_{name}": self.v[:, i] for i, name in enumerate(self.joint_names)})
        if self.acceleration:
            V = self._sample.V_WE_W
            out.update(w_WE_W=tuple(V[:3]), v_WE_W=tuple(V[3:]))
        if self.limit_telemetry is not None:
            n = len(self.q)
            out.update({name: np.zeros(n) + x for name, x in zip(joint_limits.LIMIT_TELEMETRY, self.limit_telemetry)})
        return out


def _as_arrays(V, n: int) -> tuple:
    """A twist's components as arrays over the n runs (the laws stack them into (6, n))."""
    zeros = np.zeros(n)
    return tuple(x if isinstance(x, np.ndarray) and x.shape == (n,) else zeros + x for x in V)


def _pose(sample, j: int) -> RigidTransform:
    R = np.array([x[j] for x in sample.R_WE]).reshape(3, 3)
    return RigidTransform(RotationMatrix(R), np.array([x[j] for x in sample.p_WE_W]))


__all__ = ["ArmRuns", "LoadedModel", "arm_model", "start_poses"]
