r"""A run's health from its control-tick signals: one pure fold, chunk by chunk.

Every control tick (every integrator step in continuous time) a run's health signals are
sampled: ‖e_p‖ (eq. 2), the error angle φ, and for an arm the joint state [q; v], the law's
``inverse_telemetry`` (σ_min, σ_max, λ², sign det J, ‖V‖, row-space speed;
:data:`qfb_drake.core.inverse.TELEMETRY`) and, under computed torque, the commanded torque τ.
In a diagram they reach one C++ ``VectorLogSink`` (:class:`qfb_drake.run.health_log.HealthLog`),
so no Python runs per tick for them; the batch stepper (:mod:`qfb_drake.sweep.stepper`) has them
as arrays. Either way :func:`fold_health` turns a chunk of ticks (:class:`TickSignals`) and the
peaks so far (:class:`HealthPeaks`) into the new peaks, vectorised over the ticks and over the
runs of a batch (axis 1), and :func:`health_record` makes a run's
:class:`~qfb_drake.run.health.RunHealth` of them. The fold is pure (nothing is mutated) and
needs O(chunk) memory, so a 10-minute run is folded in bounded memory.

What the peaks keep is what the rules of :mod:`qfb_drake.run.health` read: ‖e_p‖ at the first
and last tick and its peak with time; the largest gap |φ − φ_closed form| (rule 2, against
:class:`qfb_drake.run.reference.ClosedFormReference`), the last physical angle with the last
tick's time and the closed form's angle there; the worst
σ_min/σ_max; sign changes of det J and joint-rate jumps between consecutive ticks
(:func:`qfb_drake.run.health.singularity_between_ticks`, the previous tick carried from chunk to
chunk); per joint the peak speed, the peak ratio to its velocity limit, the largest excess past
its position limits with its time and the first breach, the peak torque and the first tick
past an effort limit and how many ticks were; with the limits enabled (the law's
``limit_telemetry``, :data:`qfb_drake.core.limits.LIMIT_TELEMETRY`) the ticks the limits scaled
the command, the smallest scale α, the ticks the joints braked (β < 1) and those the hand was
held at a position limit (a position bound set α < :data:`HELD_SCALE`, or braked), with the
first of each and the joint and bound that held it first. A NaN ‖e_p‖ wins
its peak (it marks a diverged run); joint rows that are not finite are skipped.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from qfb_drake.core.inverse import TELEMETRY
from qfb_drake.core.limits import KIND_NAMES, LIMIT_TELEMETRY, POSITION
from qfb_drake.run.health import (
    HELD_SCALE, JacobianTick, JointLimits, RunHealth, limit_excess, singularity_between_ticks,
    speed_ratio,
)
from qfb_drake.core.quaternion import physical_angle
from qfb_drake.run.reference import ClosedFormReference

_TEL = {name: i for i, name in enumerate(TELEMETRY)}
_LIM = {name: i for i, name in enumerate(LIMIT_TELEMETRY)}
_NAN = math.nan


@dataclass(frozen=True)
class TickSignals:
    """One chunk of control ticks of N runs (rows = ticks, axis 1 = runs).

    ``e_p`` (k, N, 3), ``phi`` (k, N); for an arm ``q``, ``v`` (k, N, n) and ``telemetry``
    (k, N, 6); under computed torque ``tau`` (k, N, n); with the limits enabled ``limits``
    (k, N, 5: the law's ``limit_telemetry``). ``alive`` (k, N): the ticks each run actually
    reached (a batch's stopped runs); None: all.
    """

    t: np.ndarray
    e_p: np.ndarray
    phi: np.ndarray
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    telemetry: np.ndarray | None = None
    tau: np.ndarray | None = None
    alive: np.ndarray | None = None
    limits: np.ndarray | None = None


@dataclass(frozen=True)
class HealthInputs:
    """What the fold needs besides the signals, fixed for a run (or a batch of runs)."""

    limits: JointLimits | None = None
    small_ratio: float = 1e-3  # rule 5's σ ratio: a det J sign change counts above it
    reference: ClosedFormReference | None = None
    closed: np.ndarray | bool = False  # which runs rule 2 applies to (the reference's columns)


@dataclass(frozen=True)
class HealthPeaks:
    """The peaks of N runs so far (module docstring); :meth:`start` gives the empty ones."""

    ticks: np.ndarray
    ep0: np.ndarray
    ep_peak: np.ndarray
    ep_peak_t: np.ndarray
    ep_final: np.ndarray
    gap_peak: np.ndarray
    gap_peak_t: np.ndarray
    final_angle: np.ndarray
    final_t: np.ndarray  # the last tick's time
    reference_final: np.ndarray  # the closed form's angle at that tick (NaN: none)
    sigma_worst: np.ndarray
    sigma_worst_t: np.ndarray
    previous: tuple  # JacobianTick fields of each run's last tick (NaN before the first)
    det_flips: np.ndarray
    det_flip_t: np.ndarray
    rate_jumps: np.ndarray
    rate_jump_t: np.ndarray
    sat_t: np.ndarray
    speed_peak: np.ndarray  # (N, n)
    ratio_peak: np.ndarray
    excess_peak: np.ndarray
    excess_t: np.ndarray
    breach_t: np.ndarray
    torque_peak: np.ndarray
    carry: object = None  # the reference's read position
    sat_ticks: np.ndarray | None = None  # ticks past an effort limit
    limit_ticks: np.ndarray | None = None  # ticks the limits scaled (min(α, β) < 1)
    scale_min: np.ndarray | None = None
    scale_min_t: np.ndarray | None = None
    hold_ticks: np.ndarray | None = None  # at a position bound, α < HELD_SCALE or β < 1
    hold_t: np.ndarray | None = None
    hold_joint: np.ndarray | None = None  # limit_joint and limit_kind at the first hold
    hold_kind: np.ndarray | None = None
    brake_ticks: np.ndarray | None = None  # β < 1
    brake_t: np.ndarray | None = None

    @staticmethod
    def start(runs: int, joints: int, reference: ClosedFormReference | None = None) -> "HealthPeaks":
        nan, zeros = np.full(runs, _NAN), np.zeros(runs)
        per_joint = lambda value: np.full((runs, joints), value)  # noqa: E731
        return HealthPeaks(
            ticks=np.zeros(runs, dtype=int), ep0=nan, ep_peak=np.full(runs, -math.inf),
            ep_peak_t=nan, ep_final=nan, gap_peak=np.full(runs, -math.inf), gap_peak_t=nan,
            final_angle=nan, final_t=nan, reference_final=nan, sigma_worst=np.full(runs, math.inf), sigma_worst_t=nan,
            previous=(nan, nan, nan, nan), det_flips=zeros.astype(int), det_flip_t=nan,
            rate_jumps=zeros.astype(int), rate_jump_t=nan, sat_t=nan,
            speed_peak=per_joint(0.0), ratio_peak=per_joint(0.0), excess_peak=per_joint(0.0),
            excess_t=per_joint(_NAN), breach_t=per_joint(_NAN), torque_peak=per_joint(_NAN),
            carry=reference.start() if reference is not None else None,
            sat_ticks=zeros.astype(int), limit_ticks=zeros.astype(int),
            scale_min=np.full(runs, math.inf), scale_min_t=nan, hold_ticks=zeros.astype(int),
            hold_t=nan, hold_joint=np.full(runs, -1.0), hold_kind=zeros, brake_ticks=zeros.astype(int),
            brake_t=nan)


def _peak(peak, peak_t, values, t, mask):
    """The larger of ``peak`` and the largest masked ``values`` (rows) with its time, per run;
    a NaN value wins (a diverged signal) and a tie keeps the earlier time."""
    ranked = np.where(mask, np.where(np.isnan(values), np.inf, values), -np.inf)
    i = ranked.argmax(axis=0)
    runs = np.arange(values.shape[1])
    best, when = values[i, runs], t[i]
    grew = mask.any(axis=0) & ~(best <= peak)
    return np.where(grew, best, peak), np.where(grew, when, peak_t)


def _first_time(previous, flags, t):
    """The first time a flag fired: ``previous`` where set, else the first flagged row's t."""
    return np.where(np.isnan(previous) & flags.any(axis=0), t[flags.argmax(axis=0)], previous)


def _last(values, mask, previous):
    """Each run's value at its last masked row (``previous`` for runs with none)."""
    last = values.shape[0] - 1 - mask[::-1].argmax(axis=0)
    runs = np.arange(values.shape[1])
    return np.where(mask.any(axis=0), values[last, runs], previous)


def fold_health(peaks: HealthPeaks, signals: TickSignals, inputs: HealthInputs) -> HealthPeaks:
    """The peaks after the ticks of ``signals`` (module docstring). Pure."""
    s = signals
    if len(s.t) == 0:
        return peaks
    alive = s.alive if s.alive is not None else np.ones(s.phi.shape, dtype=bool)
    ep = np.linalg.norm(s.e_p, axis=-1)
    runs = np.arange(ep.shape[1])
    reached = alive.any(axis=0)
    new = dict(ticks=peaks.ticks + alive.sum(axis=0))
    new["ep0"] = np.where((peaks.ticks == 0) & reached, ep[alive.argmax(axis=0), runs], peaks.ep0)
    new["ep_peak"], new["ep_peak_t"] = _peak(peaks.ep_peak, peaks.ep_peak_t, ep, s.t, alive)
    new["ep_final"] = _last(ep, alive, peaks.ep_final)
    angle = physical_angle(s.phi)
    new["final_angle"] = _last(angle, alive, peaks.final_angle)
    new["final_t"] = _last(np.broadcast_to(s.t[:, None], alive.shape), alive, peaks.final_t)
    if inputs.reference is not None:
        reference, new["carry"] = inputs.reference.angles(s.t, peaks.carry)
        reference = np.reshape(reference, (len(s.t), -1))  # one run: a column
        judged = alive & np.asarray(inputs.closed, dtype=bool)
        new["gap_peak"], new["gap_peak_t"] = _peak(peaks.gap_peak, peaks.gap_peak_t,
                                                   np.abs(angle - reference), s.t, judged)
        new["reference_final"] = _last(np.broadcast_to(reference, angle.shape), judged,
                                       peaks.reference_final)
    if inputs.limits is not None and s.q is not None:
        new.update(_fold_joints(peaks, s, alive, inputs))
    if s.limits is not None:
        new.update(_fold_limits(peaks, s, alive))
    return dataclasses.replace(peaks, **new)


def _fold_limits(peaks: HealthPeaks, s: TickSignals, alive) -> dict:
    """The limits' part of the peaks (module docstring) from ``limit_telemetry``."""
    alpha, beta = s.limits[..., _LIM["limit_scale"]], s.limits[..., _LIM["limit_base_scale"]]
    scale = np.where(alive, np.minimum(alpha, beta), np.inf)
    braked = alive & (beta < 1.0)
    at_range = np.abs(s.limits[..., _LIM["limit_kind"]]) == POSITION
    held = alive & at_range & ((alpha < HELD_SCALE) | (beta < 1.0))
    i = scale.argmin(axis=0)
    runs = np.arange(scale.shape[1])
    lower = scale[i, runs] < peaks.scale_min
    first = (peaks.hold_joint < 0) & held.any(axis=0)
    at_first = held.argmax(axis=0)
    return dict(
        limit_ticks=peaks.limit_ticks + (scale < 1.0).sum(axis=0),
        scale_min=np.where(lower, scale[i, runs], peaks.scale_min),
        scale_min_t=np.where(lower, s.t[i], peaks.scale_min_t),
        hold_ticks=peaks.hold_ticks + held.sum(axis=0), hold_t=_first_time(peaks.hold_t, held, s.t),
        hold_joint=np.where(first, s.limits[at_first, runs, _LIM["limit_joint"]], peaks.hold_joint),
        hold_kind=np.where(first, s.limits[at_first, runs, _LIM["limit_kind"]], peaks.hold_kind),
        brake_ticks=peaks.brake_ticks + braked.sum(axis=0),
        brake_t=_first_time(peaks.brake_t, braked, s.t))


def _rows(s: TickSignals, alive: np.ndarray):
    """The ticks the joint rules read: reached and finite (one run: those rows alone, so that
    consecutive pairs skip a dropped row, as a per-tick monitor would)."""
    finite = (alive & np.isfinite(s.q).all(axis=-1) & np.isfinite(s.v).all(axis=-1)
              & np.isfinite(s.telemetry).all(axis=-1))
    if finite.shape[1] != 1 or finite.all():
        return s, finite
    keep = finite[:, 0]
    picked = {f.name: (getattr(s, f.name)[keep] if getattr(s, f.name) is not None else None)
              for f in dataclasses.fields(s) if f.name != "alive"}
    return TickSignals(**picked, alive=None), np.ones((int(keep.sum()), 1), dtype=bool)


def _fold_joints(peaks: HealthPeaks, s: TickSignals, alive, inputs: HealthInputs) -> dict:
    s, ok = _rows(s, alive)
    if len(s.t) == 0:
        return {}
    limits, new = inputs.limits, {}
    tel = s.telemetry
    ticks = JacobianTick(tel[..., _TEL["det_sign"]], tel[..., _TEL["sigma_min"]],
                         tel[..., _TEL["sigma_max"]], tel[..., _TEL["twist_norm"]])
    ratio = np.where(ok, ticks.sigma_ratio, np.inf)
    i = ratio.argmin(axis=0)
    runs = np.arange(ratio.shape[1])
    worse = ok.any(axis=0) & ~(ratio[i, runs] >= peaks.sigma_worst)
    new["sigma_worst"] = np.where(worse, ratio[i, runs], peaks.sigma_worst)
    new["sigma_worst_t"] = np.where(worse, s.t[i], peaks.sigma_worst_t)
    # Consecutive pairs: each run's last tick so far, then this chunk's ticks.
    previous = JacobianTick(*(np.concatenate((np.broadcast_to(p, f[:1].shape), f[:-1]))
                              for p, f in zip(peaks.previous, ticks)))
    pair = ok & np.concatenate((np.ones((1, ok.shape[1]), dtype=bool), ok[:-1]))
    crossing = singularity_between_ticks(previous, ticks, inputs.small_ratio,
                                         tel[..., _TEL["row_space_speed"]])
    for flags, count, when in ((crossing.det_sign_change, "det_flips", "det_flip_t"),
                               (crossing.rate_jump, "rate_jumps", "rate_jump_t")):
        flags = np.asarray(flags) & pair
        new[count] = getattr(peaks, count) + flags.sum(axis=0)
        new[when] = _first_time(getattr(peaks, when), flags, s.t)
    new["previous"] = tuple(_last(f, ok, p) for f, p in zip(ticks, peaks.previous))
    index = np.asarray(limits.index, dtype=int)
    if np.array_equal(index, np.arange(s.q.shape[-1])):  # every entry, in order: no copies
        index = slice(None)
    q, v, joint_ok = s.q[..., index], s.v[..., index], ok[..., None]
    speed = np.where(joint_ok, np.abs(v), 0.0).max(axis=0)
    new["speed_peak"] = np.maximum(peaks.speed_peak, speed)
    with np.errstate(divide="ignore"):
        ratio_v = speed_ratio(v, 1.0 / limits.velocity_lower, 1.0 / limits.velocity_upper)
    new["ratio_peak"] = np.maximum(peaks.ratio_peak, np.where(joint_ok, ratio_v, 0.0).max(axis=0))
    excess = np.where(joint_ok, limit_excess(q, limits.position_lower, limits.position_upper), 0.0)
    worst = excess.argmax(axis=0)
    chunk_peak = np.take_along_axis(excess, worst[None], axis=0)[0]
    grew = chunk_peak > peaks.excess_peak
    new["excess_peak"] = np.where(grew, chunk_peak, peaks.excess_peak)
    new["excess_t"] = np.where(grew, s.t[worst], peaks.excess_t)
    past = excess > 0.0
    new["breach_t"] = _first_time(peaks.breach_t, past, s.t)
    if s.tau is not None:
        tau = np.abs(s.tau[..., index])
        chunk_tau = np.where(joint_ok, tau, -np.inf).max(axis=0)
        new["torque_peak"] = np.where(ok.any(axis=0)[:, None],
                                      np.fmax(peaks.torque_peak, chunk_tau), peaks.torque_peak)
        over = (tau > limits.effort).any(axis=-1) & ok
        new["sat_t"] = _first_time(peaks.sat_t, over, s.t)
        new["sat_ticks"] = peaks.sat_ticks + over.sum(axis=0)
    return new


def health_record(peaks: HealthPeaks, run: int, inputs: HealthInputs, completed: bool,
                  message: str, rules, simulated_time: float, integrator: dict | None = None,
                  loading_warnings=(), gain_warnings=()) -> RunHealth:
    """Run ``run``'s :class:`RunHealth` from the peaks (NaN where nothing was measured);
    ``gain_warnings``: the run's allowed unstable gains
    (:func:`qfb_drake.run.config_checks.discrete_gain_problems`)."""
    ticks = int(peaks.ticks[run])
    get = lambda name: float(getattr(peaks, name)[run]) if ticks else _NAN  # noqa: E731
    closed = inputs.reference is not None and bool(np.broadcast_to(inputs.closed, peaks.ticks.shape)[run])
    joints = {}
    limits = inputs.limits
    if limits is not None:
        row = lambda name: tuple(float(x) if ticks else _NAN for x in getattr(peaks, name)[run])  # noqa: E731
        joints = dict(
            joint_names=limits.names, joint_kinds=limits.kinds, peak_speeds=row("speed_peak"),
            speed_limits=tuple(float(x) for x in limits.velocity_upper),
            peak_speed_ratios=row("ratio_peak"), limit_excess=row("excess_peak"),
            limit_excess_times=row("excess_t"), first_breach_times=row("breach_t"),
            peak_torques=row("torque_peak"), effort_limits=tuple(float(x) for x in limits.effort))
    worst_sigma = get("sigma_worst")
    return RunHealth(
        completed=completed, message=message, simulated_time=simulated_time, ticks=ticks,
        initial_position_error=get("ep0"), final_position_error=get("ep_final"),
        peak_position_error=get("ep_peak"), peak_position_error_time=get("ep_peak_t"),
        closed_form=closed, orientation_gap=get("gap_peak") if closed else _NAN,
        orientation_gap_time=get("gap_peak_t") if closed else _NAN,
        final_angle=get("final_angle"), final_time=get("final_t"),
        closed_form_final_angle=get("reference_final") if closed else _NAN,
        worst_sigma_ratio=worst_sigma if math.isfinite(worst_sigma) else _NAN,
        worst_sigma_time=get("sigma_worst_t"), det_sign_changes=int(peaks.det_flips[run]),
        first_det_sign_change_time=get("det_flip_t"), rate_jumps=int(peaks.rate_jumps[run]),
        first_rate_jump_time=get("rate_jump_t"), first_saturation_time=get("sat_t"),
        loading_warnings=tuple(str(w) for w in loading_warnings),
        gain_warnings=tuple(str(w) for w in gain_warnings), rules=rules,
        **joints, **_limit_fields(peaks, run, ticks, limits), **(integrator or {}))


def _limit_fields(peaks: HealthPeaks, run: int, ticks: int, limits) -> dict:
    """The record's limit and saturation fields (NaN / empty where nothing was measured)."""
    out = {}
    if limits is not None and ticks and not np.all(np.isnan(peaks.torque_peak[run])):
        out["saturated_fraction"] = float(peaks.sat_ticks[run]) / ticks
    if not (ticks and math.isfinite(peaks.scale_min[run])):
        return out
    joint = int(peaks.hold_joint[run])
    names = dict(zip(limits.index, limits.names)) if limits is not None else {}
    kind = float(peaks.hold_kind[run])
    out.update(
        limits_enforced=True, limited_fraction=float(peaks.limit_ticks[run]) / ticks,
        min_limit_scale=float(peaks.scale_min[run]), min_limit_scale_time=float(peaks.scale_min_t[run]),
        limit_hold_ticks=int(peaks.hold_ticks[run]), first_limit_hold_time=float(peaks.hold_t[run]),
        limit_hold_joint=names.get(joint, str(joint) if joint >= 0 else ""),
        limit_hold_bound=bound_name(kind) if joint >= 0 else "",
        limit_brake_ticks=int(peaks.brake_ticks[run]), first_limit_brake_time=float(peaks.brake_t[run]))
    return out


def bound_name(kind: float) -> str:
    """``limit_kind`` as words: "upper position", "lower velocity", ..."""
    name = KIND_NAMES.get(int(abs(kind)), "")
    return f"{'upper' if kind > 0 else 'lower'} {name}" if name else ""
