r"""Run health: one record per run (:class:`RunHealth`) and the documented rules it is judged by.

A run can finish its simulated time and still be wrong: the hand metres off its path, joint
rates of 10⁴ rad/s, joints past their limits, a singularity stepped over between two control
ticks. What is needed to tell is logged at every control tick (not from the decimated log) by
:mod:`qfb_drake.run.health_log` and folded by :func:`qfb_drake.run.health_signals.fold_health`
(the batch stepper and the live view fold the same way); :class:`RunHealth` holds the result, the
rules below turn it into warnings, and :meth:`RunHealth.status` into one of

* ``completed`` — the run reached its duration and no rule fired;
* ``completed with warnings: …`` — it reached its duration and one or more rules fired;
* ``stopped at t = …: …`` — it did not reach its duration (the law's or Drake's message).

Rules (thresholds from :class:`qfb_drake.run.config.HealthRules`, the ``health`` config field):

0. **Unstable discrete gain**: a gain whose held error dynamics diverge at the control period
   (:func:`qfb_drake.run.config_checks.discrete_gain_problems`; refused before a run unless
   ``allow_unstable_gains``). A run that was allowed one carries it as a warning, and a stop
   names it as the cause before what the law or Drake met (a det J sign change, a NaN).
1. **Position** (``max_position_error``, m): the peak over the ticks after the start of
   ‖e_p‖ may exceed its start value ‖e_p(0)‖ (a deliberate ``position_offset``) by at most
   this. Eq. 21 makes ‖e_p‖ decay from ‖e_p(0)‖, so anything above it is a tracking failure.
   And at the last tick ‖e_p‖ must be at most this: a hand that ends off its path (stalled at
   a limit or a singularity, or started too far away for the duration) is not a success.
2. **Orientation against the closed form** (``max_orientation_gap``, rad): where eq. 22 has
   its fixed-axis closed form (rate law, constant desired orientation, isotropic K0:
   :func:`qfb_drake.run.reference.fixed_axis_closed_form`), the largest gap over the ticks between
   the physical error angle min(φ, 2π − φ) and the closed form's ``2 asin ‖δq‖``.
3. **Convergence** (``final_angle_tolerance_deg``): every completed run, with or without a
   closed form, must end with the physical error angle φ at its last control tick below this
   (the laws are asymptotically stable, so a run long enough to be judged ends near zero). A
   run that does not says ``not converged, φ 68.2° at 3 s`` and, where eq. 22's closed form
   applies, what the closed form expects then (a slow gain, not a broken run, when the two
   agree). A deliberately short study switches the rule off with a tolerance of 180°.
4. **Joint speed** (``velocity_limit_fraction``): for every joint, the peak over the ticks of
   θ̇_i / (URDF velocity limit, or ``limits.velocity``, in that direction) must not exceed this
   fraction (to rounding, :data:`ROUNDING`). Joints without a limit (infinite) are never
   flagged. Speeds and distances are in the joint's units: rad/s and rad for a revolute joint,
   m/s and m for a prismatic one (:data:`UNITS`).
5. **Conditioning** (``min_sigma_ratio``): the worst σ_min/σ_max of the hand Jacobian J over
   the ticks must not fall below this.
6. **Joint limits** (``joint_limit_margin``, rad): no joint may go further than this past its
   position limits (to :data:`ROUNDING` rad). Continuous joints (infinite limits) have none.
7. **Torque saturation** (computed torque only): the commanded generalized force of no joint
   may exceed the effort limit of its actuator (or ``limits.torque``; Drake's continuous plant
   clamps the applied torque to that limit without a word, so the commanded torque is compared
   here).
8. **Singularity passed between ticks** (:func:`singularity_between_ticks`): a sign change of
   det J between two ticks (n = 6) with σ_min/σ_max ≥ ``min_sigma_ratio`` at both, or a joint
   rate more than :data:`RATE_JUMP_FACTOR` × ‖V‖/σ_min of the previous tick. The numbers are
   the law's ``inverse_telemetry`` (the SVD the law does anyway): the joint rate is the rate
   law's command θ̇_C, the acceleration law's measured θ̇, with V = J θ̇ its hand twist.
9. **Integrator trouble**: the error-controlled integrator reported failed substeps, or
   shrank a step below :data:`MIN_ADAPTED_STEP` (s) to meet its accuracy.
10. **Held at a position limit** (``limits.enabled``, :mod:`qfb_drake.core.limits`): the law
    kept a joint inside its range by stopping the hand's motion: at some ticks a position bound
    scaled the hand's command below :data:`HELD_SCALE` (α) or made the joints brake (β < 1).
    The record names the joint and the bound that held it first (:attr:`RunHealth.limit_stop`:
    the stop reason) and when. Scaling by the velocity and acceleration limits (the hand moving
    as fast as the joints allow) is the limits working and is only reported
    (``limited_fraction``, ``min_limit_scale``, ``limit_brake_ticks``).

Rule 7 also gives the fraction of ticks whose commanded torque was past an effort limit
(``saturated_fraction``; with the limits enabled the torque is saturated there, at the
``limits.torque`` values or the model's effort limits).

Model-loading warnings (strings from the model loader: skipped collision meshes, locked
joints, ...) are kept in the record and shown in :meth:`RunHealth.summary_line`; they describe
the model, not the run, and are not rule breaches.

Exit codes (:meth:`RunHealth.exit_code`): 0 for a completed run (with warnings too, unless
strict), 1 for a stopped run, and :data:`EXIT_WARNINGS` = 3 for a completed run with warnings
under ``--strict`` (2 stays the CLI's invalid-configuration code).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from qfb_drake.run.config import HealthRules
from qfb_drake.core.inverse import crossed_singularity

#: A joint rate this many times ‖V‖/σ_min of the previous tick means a singularity was passed
#: between the ticks (rule 8). J⁺V can exceed ‖V‖/σ_min(J) only through J changing; over one
#: tick of a healthy run σ_min changes by a few per cent, so a factor 10 leaves a wide margin.
RATE_JUMP_FACTOR = 10.0
#: Rule 9: an adapted step below this (s) means the integrator fought the dynamics.
MIN_ADAPTED_STEP = 1e-9
#: Units of a joint's (position, speed) by its Drake ``type_name()``.
UNITS = {"revolute": ("rad", "rad/s"), "prismatic": ("m", "m/s")}
#: Rules 4 and 6: a joint that meets its limit to rounding (the limits keep joints at it, to
#: ~1e-16) is not past it: a speed ratio may exceed the allowed fraction by this relative part,
#: a position its limit by this many rad.
ROUNDING = 1e-9
#: Rule 10: a tick whose hand command the limits scaled below this held the hand.
HELD_SCALE = 0.01
#: Exit code of a completed run with warnings under ``--strict``.
EXIT_WARNINGS = 3
EXIT_STOPPED = 1


# ----------------------------------------------------------------------------- singularity


class JacobianTick(NamedTuple):
    """What the singularity checks keep of one tick's J, from the law's ``inverse_telemetry``
    (:meth:`qfb_drake.core.inverse.ResolvedInverse.telemetry`): det J or its sign (n = 6; 0 or NaN
    otherwise), σ_min, σ_max, and the norm of the twist V = J θ̇ of the tick's joint rates.
    Floats for one tick, or arrays over a batch of ticks (the health monitor)."""

    det: float
    sigma_min: float
    sigma_max: float
    twist_norm: float

    @property
    def sigma_ratio(self):
        """σ_min/σ_max (0 for J = 0)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(np.asarray(self.sigma_max) > 0.0,
                            np.asarray(self.sigma_min) / self.sigma_max, 0.0)[()]


class Crossing(NamedTuple):
    """The result of :func:`singularity_between_ticks` (bools, or bool arrays over a batch);
    true if either test fired anywhere."""

    det_sign_change: bool
    rate_jump: bool

    def __bool__(self) -> bool:
        return bool(np.any(self.det_sign_change) or np.any(self.rate_jump))

    def describe(self) -> str:
        parts = (["det J changed sign"] if np.any(self.det_sign_change) else []) + (
            [f"the joint rate jumped beyond {RATE_JUMP_FACTOR:g} ‖V‖/σ_min of the previous tick"]
            if np.any(self.rate_jump) else [])
        return " and ".join(parts)


def singularity_between_ticks(previous: Optional[JacobianTick], current: JacobianTick,
                              small_ratio: float, rate_norm=math.nan,
                              jump_factor: float = RATE_JUMP_FACTOR) -> Crossing:
    """Did the arm pass a singular configuration between the ticks ``previous`` and ``current``?

    (``/work/shared/reference/robustness.md``, "Passing a singularity between two ticks".)

    * ``det_sign_change`` (n = 6 only): det J has opposite signs at the two ticks
      (:func:`qfb_drake.core.inverse.crossed_singularity`, the exact laws' stop rule) while
      σ_min/σ_max ≥ ``small_ratio`` at both. det J is continuous in q and vanishes exactly on
      the singular set, so a sign change means q crossed it (e.g. a wrist flip: q5 through 0
      or π on the three-roll wrist); at a tick where σ is already small the ordinary
      conditioning check is the one that speaks.
    * ``rate_jump`` (any n): ``rate_norm`` (‖θ̇‖ of the current tick, its row-space part for
      n > 6: the telemetry's ``row_space_speed``) exceeds ``jump_factor`` × ‖V‖ /
      ``previous.sigma_min``, the largest ‖J⁺V‖ the previous tick's J allows for a twist of
      that size; ‖V‖ is the larger of the two ticks' ``twist_norm`` (a twist that itself jumps,
      e.g. a start from rest, is not a singularity).

    ``previous`` None (the first tick) gives no crossing. Pure, and element-wise: the fields may
    be floats (one pair of ticks) or arrays (consecutive pairs of a batch; the health monitor),
    with the same formula.
    """
    if previous is None:
        return Crossing(False, False)
    flipped = (crossed_singularity(np.asarray(previous.det), current.det)
               & (previous.sigma_ratio >= small_ratio) & (current.sigma_ratio >= small_ratio))
    twist = np.maximum(previous.twist_norm, current.twist_norm)
    with np.errstate(divide="ignore", invalid="ignore"):
        jumped = (np.asarray(previous.sigma_min) > 0.0) & (
            np.asarray(rate_norm) > jump_factor * twist / previous.sigma_min)
    return Crossing(flipped[()] if np.ndim(flipped) else bool(flipped),
                    jumped[()] if np.ndim(jumped) else bool(jumped))


# ----------------------------------------------------------------------------- joint limits


@dataclass(frozen=True)
class JointLimits:
    """Limits of the 1-DOF joints of a plant, in position order (= velocity order here).

    ``index``: the entries of q (and v) they occupy; position limits are ±inf for continuous
    joints; ``effort`` is the effort limit of the actuator on that joint (inf without one).
    """

    names: tuple[str, ...]
    index: tuple[int, ...]
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_lower: np.ndarray
    velocity_upper: np.ndarray
    effort: np.ndarray
    kinds: tuple[str, ...] = ()  # Drake's type_name() per joint: "revolute", "prismatic"

    @property
    def continuous(self) -> np.ndarray:
        """True for joints without a position range (URDF ``continuous``)."""
        return np.isinf(self.position_lower) & np.isinf(self.position_upper)

    @staticmethod
    def from_plant(plant) -> "JointLimits":
        """From a finalized MultibodyPlant: ``position_lower_limits()`` etc. of every 1-DOF joint,
        the ``effort_limit()`` of the actuator on it."""
        joints = sorted((plant.get_joint(j) for j in plant.GetJointIndices()
                         if plant.get_joint(j).num_positions() == 1), key=lambda j: j.position_start())
        effort = {}
        for a in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(a)
            effort[actuator.joint().index()] = actuator.effort_limit()

        def column(get):
            return np.array([float(get(j)[0]) for j in joints])

        return JointLimits(
            names=tuple(j.name() for j in joints),
            index=tuple(j.position_start() for j in joints),
            position_lower=column(lambda j: j.position_lower_limits()),
            position_upper=column(lambda j: j.position_upper_limits()),
            velocity_lower=column(lambda j: j.velocity_lower_limits()),
            velocity_upper=column(lambda j: j.velocity_upper_limits()),
            effort=np.array([float(effort.get(j.index(), math.inf)) for j in joints]),
            kinds=tuple(j.type_name() for j in joints),
        )


def stop_message(t: float, detail: str, unstable=()) -> str:
    """A stopped run's message, ``stopped at t = …: detail``, naming first the unstable gains
    the run was allowed (``allow_unstable_gains``) as the likely cause."""
    if unstable:
        detail = f"{'; '.join(unstable)}; what stopped it: {detail}"
    return f"stopped at t = {t:.6g} s: {detail}"


def speed_ratio(v: np.ndarray, inverse_lower: np.ndarray, inverse_upper: np.ndarray) -> np.ndarray:
    """θ̇_i over its velocity limit in the direction it moves, from the reciprocals of the limits
    (``1/lower ≤ 0 ≤ 1/upper``; an infinite limit has reciprocal 0 and is never approached)."""
    return np.maximum(v * inverse_upper, v * inverse_lower)


def limit_excess(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """How far each q_i is past [lower_i, upper_i] (0 inside; never for infinite limits)."""
    return np.maximum(np.maximum(q - upper, lower - q), 0.0)


# ----------------------------------------------------------------------------- integrator


def integrator_statistics(simulator) -> dict:
    """The statistics of ``simulator``'s integrator that rule 9 reads."""
    integrator = simulator.get_integrator()
    smallest = integrator.get_smallest_adapted_step_size_taken()
    return {
        "integrator_steps": int(integrator.get_num_steps_taken()),
        "integrator_substep_failures": int(integrator.get_num_substep_failures()),
        "integrator_error_shrinkages": int(integrator.get_num_step_shrinkages_from_error_control()),
        "integrator_smallest_step": float(smallest) if math.isfinite(smallest) and smallest > 0 else math.nan,
    }


# ----------------------------------------------------------------------------- the record


_JOINT_TUPLES = ("joint_names", "joint_kinds", "peak_speeds", "speed_limits", "peak_speed_ratios", "limit_excess",
                 "limit_excess_times", "first_breach_times", "peak_torques", "effort_limits")


@dataclass
class RunHealth:
    """The health of one run (module docstring). Angles in rad, lengths in m, times in s.

    Per-joint fields are tuples in the arm's joint order; NaN means "not measured" (no ticks, no
    closed form, no torque at the kinematic level, ...). :meth:`to_dict` gives flat columns
    (numbers and text only: per-joint tuples and lists as JSON text) for one SQLite row.
    """

    completed: bool
    message: str  # "completed" or "stopped at t = …: …"
    simulated_time: float = math.nan
    ticks: int = 0
    initial_position_error: float = math.nan
    final_position_error: float = math.nan
    peak_position_error: float = math.nan
    peak_position_error_time: float = math.nan
    closed_form: bool = False  # rule 2 applies (else rule 3)
    orientation_gap: float = math.nan  # max |φ − φ_closed form|
    orientation_gap_time: float = math.nan
    final_angle: float = math.nan  # physical φ at the last tick
    final_time: float = math.nan  # t of the last control tick (the final values' time)
    closed_form_final_angle: float = math.nan  # eq. 22's φ at that tick (where it applies)
    worst_sigma_ratio: float = math.nan
    worst_sigma_time: float = math.nan
    det_sign_changes: int = 0
    first_det_sign_change_time: float = math.nan
    rate_jumps: int = 0
    first_rate_jump_time: float = math.nan
    joint_names: tuple = ()
    joint_kinds: tuple = ()  # "revolute" or "prismatic" (the units below: UNITS)
    peak_speeds: tuple = ()  # max |θ̇_i|, rad/s or m/s
    speed_limits: tuple = ()  # URDF velocity limit (upper), rad/s or m/s
    peak_speed_ratios: tuple = ()  # max θ̇_i / limit in that direction
    limit_excess: tuple = ()  # max distance past the position limits, rad or m
    limit_excess_times: tuple = ()  # when that maximum was reached
    first_breach_times: tuple = ()  # first tick past a limit (NaN: never)
    peak_torques: tuple = ()  # max |τ_i| commanded (NaN: not computed torque)
    effort_limits: tuple = ()
    first_saturation_time: float = math.nan
    saturated_fraction: float = math.nan  # of the ticks, commanded torque past an effort limit
    limits_enforced: bool = False  # the law kept the limits (rule 10)
    limited_fraction: float = math.nan  # of the ticks, command scaled (min(α, β) < 1)
    min_limit_scale: float = math.nan
    min_limit_scale_time: float = math.nan
    limit_hold_ticks: int = 0  # held at a position bound (rule 10)
    first_limit_hold_time: float = math.nan
    limit_hold_joint: str = ""  # the joint and bound that first held the hand
    limit_hold_bound: str = ""
    limit_brake_ticks: int = 0  # β < 1 (any bound)
    first_limit_brake_time: float = math.nan
    integrator_steps: int = 0
    integrator_substep_failures: int = 0
    integrator_error_shrinkages: int = 0
    integrator_smallest_step: float = math.nan
    loading_warnings: tuple = ()
    gain_warnings: tuple = ()  # gains allowed to diverge at the control period (rule 0)
    rules: HealthRules = field(default_factory=HealthRules)

    # ----------------------------------------------------------------- derived

    def _worst(self, values) -> tuple[float, str]:
        v = np.asarray(values, dtype=float)
        if v.size == 0 or np.all(np.isnan(v)):
            return math.nan, ""
        i = int(np.nanargmax(v))
        return float(v[i]), self.joint_names[i]

    def units(self, joint: int) -> tuple[str, str]:
        """(position, speed) units of joint ``joint`` (rad, rad/s unless it is prismatic)."""
        kind = self.joint_kinds[joint] if joint < len(self.joint_kinds) else "revolute"
        return UNITS.get(kind, UNITS["revolute"])

    @property
    def converged(self) -> bool:
        """Rule 3: φ at the last control tick within ``final_angle_tolerance_deg`` (False when
        nothing was measured)."""
        return math.degrees(self.final_angle) <= self.rules.final_angle_tolerance_deg

    def final_values(self) -> str:
        """The final values of the record, at the last control tick, in one phrase."""
        if not self.ticks:
            return "no control tick was reached"
        return (f"final φ {math.degrees(self.final_angle):.3g}°, ‖e_p‖ "
                f"{self.final_position_error:.3g} m (last control tick, t = {self.final_time:.4g} s)")

    @property
    def peak_speed_ratio(self) -> float:
        return self._worst(self.peak_speed_ratios)[0]

    @property
    def worst_limit_excess(self) -> float:
        return self._worst(self.limit_excess)[0]

    @property
    def peak_torque_ratio(self) -> float:
        """max_i |τ_i| / effort_i (NaN without torques; 0 for joints without an effort limit)."""
        if not self.peak_torques or np.all(np.isnan(self.peak_torques)):
            return math.nan
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.asarray(self.peak_torques, float) / np.asarray(self.effort_limits, float)
        return float(np.nanmax(np.where(np.isinf(self.effort_limits), 0.0, r)))

    @property
    def limit_stop(self) -> str:
        """The stop reason of rule 10 ("" when the limits never held the hand)."""
        if not self.limit_hold_ticks:
            return ""
        return (f"held at joint {self.limit_hold_joint}'s {self.limit_hold_bound} limit from "
                f"t = {self.first_limit_hold_time:.4g} s")

    @property
    def status(self) -> str:
        if not self.completed:
            return self.message
        w = self.warnings()
        return "completed with warnings: " + "; ".join(w) if w else "completed"

    # ----------------------------------------------------------------- rules

    def warnings(self) -> list[str]:
        """The rules of the module docstring that this run breaks, one sentence each."""
        r, out = self.rules, list(self.gain_warnings)
        if self.peak_position_error - self.initial_position_error > r.max_position_error:
            out.append(f"peak ‖e_p‖ {self.peak_position_error:.3g} m at t = {self.peak_position_error_time:.4g} s "
                       f"(start {self.initial_position_error:.3g} m; allowed + {r.max_position_error:g} m)")
        if self.completed and self.final_position_error > r.max_position_error:
            out.append(f"the hand ends {self.final_position_error:.3g} m off its path "
                       f"(allowed {r.max_position_error:g} m)")
        if self.completed and not self.converged:
            out.append(self._not_converged())
        if self.closed_form and self.orientation_gap > r.max_orientation_gap:
            out.append(f"orientation {self.orientation_gap:.3g} rad off the closed form at "
                       f"t = {self.orientation_gap_time:.4g} s (allowed {r.max_orientation_gap:g} rad)")
        for i, name in enumerate(self.joint_names):
            if self.peak_speed_ratios[i] > r.velocity_limit_fraction * (1.0 + ROUNDING):
                out.append(f"joint {name} at {self.peak_speeds[i]:.3g} {self.units(i)[1]}, "
                           f"{self.peak_speed_ratios[i]:.3g} × its velocity limit")
        if self.worst_sigma_ratio < r.min_sigma_ratio:
            out.append(f"σ_min/σ_max of J fell to {self.worst_sigma_ratio:.3g} at t = "
                       f"{self.worst_sigma_time:.4g} s (allowed {r.min_sigma_ratio:g})")
        for i, name in enumerate(self.joint_names):
            if self.limit_excess[i] > r.joint_limit_margin + ROUNDING:
                out.append(f"joint {name} {self.limit_excess[i]:.3g} {self.units(i)[0]} past its limit at t = "
                           f"{self.limit_excess_times[i]:.4g} s (first past at "
                           f"{self.first_breach_times[i]:.4g} s)")
        saturated = [f"{n} {tau:.3g}/{lim:.3g} N·m" for n, tau, lim in
                     zip(self.joint_names, self.peak_torques, self.effort_limits) if tau > lim]
        if saturated:
            fraction = "" if math.isnan(self.saturated_fraction) else \
                f" at {100 * self.saturated_fraction:.3g}% of the ticks"
            out.append(f"torque saturated{fraction} from t = {self.first_saturation_time:.4g} s: "
                       f"{', '.join(saturated)} (commanded/effort limit)")
        if self.det_sign_changes:
            out.append(f"singularity stepped over between ticks {self.det_sign_changes}× (det J changed "
                       f"sign), first at t = {self.first_det_sign_change_time:.4g} s")
        if self.rate_jumps:
            out.append(f"joint-rate jump beyond {RATE_JUMP_FACTOR:g} ‖V‖/σ_min {self.rate_jumps}×, first "
                       f"at t = {self.first_rate_jump_time:.4g} s")
        if self.limit_stop:
            out.append(f"{self.limit_stop}: the hand's command was scaled below {HELD_SCALE:g} or the "
                       f"joints braked, to keep the range, at {self.limit_hold_ticks} of {self.ticks} ticks")
        if self.integrator_substep_failures or self.integrator_smallest_step < MIN_ADAPTED_STEP:
            out.append(f"integrator trouble: {self.integrator_substep_failures} failed substeps, "
                       f"smallest adapted step {self.integrator_smallest_step:.3g} s")
        return out

    def _not_converged(self) -> str:
        """Rule 3's sentence: φ at the last tick, and eq. 22's value there where it applies."""
        text = (f"not converged, φ {math.degrees(self.final_angle):.3g}° at {self.final_time:.4g} s "
                f"(allowed {self.rules.final_angle_tolerance_deg:g}°)")
        if self.closed_form and math.isfinite(self.closed_form_final_angle):
            text += f", closed form expects {math.degrees(self.closed_form_final_angle):.3g}°"
        return text

    def summary_line(self) -> str:
        """One line: the status, then the measured numbers."""
        parts = [f"peak ‖e_p‖ {self.peak_position_error:.3g} m"]
        if self.closed_form:
            parts.append(f"φ − closed form ≤ {self.orientation_gap:.3g} rad")
        parts.append(f"final φ {math.degrees(self.final_angle):.3g}°")
        ratio, joint = self._worst(self.peak_speed_ratios)
        if joint:
            parts.append(f"speed {ratio:.3g} × limit ({joint})")
        if not math.isnan(self.worst_sigma_ratio):
            parts.append(f"σ ratio ≥ {self.worst_sigma_ratio:.3g}")
        excess, joint = self._worst(self.limit_excess)
        if joint:
            unit = self.units(self.joint_names.index(joint))[0]
            parts.append(f"limits {'ok' if excess == 0.0 else f'{excess:.3g} {unit} past ({joint})'}")
        if not math.isnan(self.peak_torque_ratio):
            parts.append(f"torque {self.peak_torque_ratio:.3g} × effort limit")
        if self.limits_enforced:
            parts.append(f"limits kept: command scaled at {100 * self.limited_fraction:.3g}% of ticks "
                         f"(scale ≥ {self.min_limit_scale:.3g})")
        if self.loading_warnings:
            parts.append(f"{len(self.loading_warnings)} model-loading warning(s)")
        return f"{self.status} | {', '.join(parts)}"

    def exit_code(self, strict: bool = False) -> int:
        """0: completed (with warnings too unless ``strict``); 1: stopped; 3: warnings and strict."""
        if not self.completed:
            return EXIT_STOPPED
        return EXIT_WARNINGS if strict and self.warnings() else 0

    # ----------------------------------------------------------------- flat rows

    def to_dict(self) -> dict:
        """Flat columns: numbers, booleans and text (tuples as JSON), the rules as
        ``rule_<name>``, plus the derived ``status``, ``warnings`` (JSON list),
        ``peak_speed_ratio``, ``worst_limit_excess`` and ``peak_torque_ratio``."""
        row = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "rules":
                row.update({f"rule_{k}": v for k, v in dataclasses.asdict(value).items()})
            elif isinstance(value, tuple):
                row[f.name] = json.dumps([_plain(x) for x in value])
            else:
                row[f.name] = _plain(value)
        row.update(status=self.status, warnings=json.dumps(self.warnings()),
                   peak_speed_ratio=self.peak_speed_ratio, worst_limit_excess=self.worst_limit_excess,
                   peak_torque_ratio=self.peak_torque_ratio)
        return row

    @classmethod
    def from_dict(cls, row: dict) -> "RunHealth":
        """The record back from :meth:`to_dict` (derived columns are ignored); ValueError
        naming an unknown column."""
        names = {f.name for f in dataclasses.fields(cls)}
        derived = {"status", "warnings", "peak_speed_ratio", "worst_limit_excess", "peak_torque_ratio"}
        rule_names = {f.name for f in dataclasses.fields(HealthRules)}
        kwargs, rules = {}, {}
        for key, value in row.items():
            if key.startswith("rule_") and key[5:] in rule_names:
                rules[key[5:]] = float(value)
            elif key in names and key != "rules":
                kwargs[key] = value
            elif key not in derived:
                raise ValueError(f"RunHealth.from_dict: unknown column '{key}'")
        for key in _JOINT_TUPLES + ("loading_warnings", "gain_warnings"):
            if isinstance(kwargs.get(key), str):
                kwargs[key] = tuple(json.loads(kwargs[key]))
        for key in ("completed", "closed_form", "limits_enforced"):
            if key in kwargs:
                kwargs[key] = bool(kwargs[key])
        for f in dataclasses.fields(cls):
            if f.name in kwargs and f.type in ("float", float):
                kwargs[f.name] = float(kwargs[f.name]) if kwargs[f.name] is not None else math.nan
        return cls(rules=HealthRules(**rules), **kwargs)


def _plain(x):
    """JSON/SQLite-friendly scalar: numpy scalars to Python, NaN/inf kept as floats (SQLite
    stores them as REAL; JSON text writes NaN/Infinity, which json.loads reads back)."""
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x
