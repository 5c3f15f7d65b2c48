"""The checks of a configuration that need no arm model: :func:`validate`.

Gains that diverge at the control period (the held error dynamics' spectral radius ≥ 1,
:func:`discrete_gain_problems`) are refused unless ``allow_unstable_gains`` is set; a run
that is allowed them carries the same sentences as health warnings and in a stop's message.

Each check reads the schema's field metadata where the rule is a property of one field
(``choices``, the bounds ``above``/``at_least``/``below``, ``vector`` size and ``nonzero``,
``positive_entries``) and is written out where it ties fields together (the acceleration law's
scalar k0, the limits, the size budget). Every error is a ValueError naming the field. The model-dependent fields (the
end-effector frame, joint names in ``q0``) are checked when the diagram is built.

The size budget: a run is refused before anything is allocated when it would take more than
:data:`MAX_STEPS` control ticks (or, under continuous control, at least that many integration
steps, ``duration / simulator.max_step_size``) or log more than :data:`MAX_LOG_SAMPLES`
samples (8 bytes each per logged column, about 60 columns for a 6-joint arm).
"""

import dataclasses
import math
import types
import typing
from typing import Union

import numpy as np
from pydrake.systems.analysis import GetIntegrationSchemes

from qfb_drake.core.choices import FeedbackForm, JointLevel, Law
from qfb_drake.core.gains import gain_matrix, held_first_order_radius, held_second_order_radius
from qfb_drake.robot.arms import resolve_arm

#: Most control ticks (or least integration steps) of one run: 1e7 ticks (a 10^4 s run at the
#: default 1 ms) are 1-2 h of wall time at the 0.3-0.6 ms a t3_776 run takes per tick here.
MAX_STEPS = 10_000_000
#: Most log samples of one run: 1e6 samples of 61 columns (t3_776) are 0.49 GB of float64.
MAX_LOG_SAMPLES = 1_000_000
#: Most wall time a run's target_realtime_rate may ask for (duration / rate): one day.
MAX_PACED_WALL_S = 86_400.0
#: Least simulator.accuracy: below it an error-controlled integrator asks for more digits than
#: double precision holds and its steps shrink without bound.
MIN_ACCURACY = 1e-12
GAINS = ("Kp", "K0", "Kv", "Kw")


def schema_fields(obj, prefix: str = ""):
    """``(dotted name, dataclasses.Field, value)`` of every field of ``obj`` and of its nested
    dataclasses (Drake's SimulatorConfig is checked by :func:`_check_simulator`)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from schema_fields(value, f"{prefix}{f.name}.")
        else:
            yield prefix + f.name, f, value


def is_union(kind) -> bool:
    """``Union[...]``, ``Optional[...]`` or ``X | Y``."""
    return typing.get_origin(kind) in (Union, types.UnionType)


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def holds(value, kind) -> bool:
    """Whether ``value`` is of the schema type ``kind`` (the Python API takes anything)."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind in (bool, str):
        return isinstance(value, kind)
    if kind is int:
        return isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if kind is float:
        return _is_number(value)
    if kind is type(None):
        return value is None
    if is_union(kind):
        return any(holds(value, option) for option in args)
    if origin is list:
        return isinstance(value, (list, tuple, np.ndarray)) and all(holds(v, args[0]) for v in value)
    if origin is dict:
        return isinstance(value, dict) and all(
            isinstance(k, str) and holds(v, args[1]) for k, v in value.items())
    if isinstance(kind, type):
        return isinstance(value, kind)
    return True


def _kind_text(kind) -> str:
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string",
             type(None): "none", np.ndarray: "a numeric array"}
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if is_union(kind):
        return " or ".join(_kind_text(option) for option in args)
    if origin is list:
        return f"a list of {_kind_text(args[0]).removeprefix('a ').removeprefix('an ')}s"
    if origin is dict:
        return f"a mapping of names to {_kind_text(args[1]).removeprefix('a ')}s"
    return names.get(kind, getattr(kind, "__name__", str(kind)))


def _bounds(meta) -> list[tuple[str, float]]:
    return [(op, meta[key]) for key, op in (("above", ">"), ("at_least", ">="), ("below", "<"))
            if key in meta]


def bounds_text(meta) -> str:
    """A field's bounds from its metadata, e.g. ``> 0 and < 1`` ("" if it has none)."""
    return " and ".join(f"{op} {b:g}" for op, b in _bounds(meta))


def _check_field(name: str, f: dataclasses.Field, value) -> None:
    """The field's own rules: its type, finite numbers, ``choices``, bounds, vector size."""
    if not holds(value, f.type):
        raise ValueError(f"config field '{name}' must be {_kind_text(f.type)}; got {value!r}")
    meta = f.metadata
    if f.type is float and not math.isfinite(value):
        raise ValueError(f"config field '{name}' must be finite; got {value}")
    if "choices" in meta and value not in {m.value for m in meta["choices"]}:
        allowed = ", ".join(m.value for m in meta["choices"])
        raise ValueError(f"config field '{name}' must be one of {allowed}; got {value!r}")
    bounds = _bounds(meta)
    if bounds and not all(value > b if op == ">" else value >= b if op == ">=" else value < b
                          for op, b in bounds):
        raise ValueError(f"config field '{name}' must be a finite number {bounds_text(meta)}; "
                         f"got {value!r}")
    if "vector" in meta and value is not None:
        _check_vector(name, value, meta["vector"], meta.get("nonzero", False))
    if meta.get("positive_entries") and not all(math.isfinite(v) and v > 0.0 for v in value):
        raise ValueError(f"config field '{name}' must hold finite numbers > 0; got {list(value)!r}")


def _check_vector(name: str, value, size: int, nonzero: bool) -> None:
    v = np.asarray(value, dtype=float)
    if v.shape != (size,):
        raise ValueError(f"config field '{name}' must have {size} entries; got {len(value)}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"config field '{name}' has a non-finite entry: {v.tolist()}")
    if nonzero and not np.any(v):
        raise ValueError(f"config field '{name}' must not be the zero vector")


def _check_gains(config) -> None:
    for name in GAINS:
        if getattr(config, name) is not None:
            gain_matrix(getattr(config, name), f"'{name}'")
    if config.K0 is not None and config.law == Law.ACCELERATION and np.size(config.K0) != 1:
        raise ValueError(
            "config field 'K0': the acceleration law takes a scalar k0 (K0 = k0 I, eq. 40, "
            f"or k0 (2 δη)^-1 I, eq. 44); got {np.asarray(config.K0).tolist()!r}")


def _check_simulator(s) -> None:
    """Drake's SimulatorConfig: a known integrator, positive accuracy and step, start at 0."""
    if s.integration_scheme not in GetIntegrationSchemes():
        raise ValueError(f"config field 'simulator.integration_scheme' must be one of "
                         f"{', '.join(GetIntegrationSchemes())}; got {s.integration_scheme!r}")
    for name, allow_zero in (("accuracy", False), ("max_step_size", False),
                             ("target_realtime_rate", True)):
        value = getattr(s, name)
        if not (math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)):
            raise ValueError(f"config field 'simulator.{name}' must be a finite number "
                             f"{'>= 0' if allow_zero else '> 0'}; got {value!r}")
    if s.accuracy < MIN_ACCURACY:
        raise ValueError(f"config field 'simulator.accuracy' ({s.accuracy:g}) is below {MIN_ACCURACY:g}: "
                         "more digits than double precision holds, so the integrator's steps would "
                         "shrink without bound (qfb_drake.run.config_checks.MIN_ACCURACY)")
    if s.start_time != 0.0:
        raise ValueError(f"config field 'simulator.start_time' must be 0 (runs start at t = 0); "
                         f"got {s.start_time}")


def _check_names(config) -> None:
    """``q0`` holds finite angles; ``arm`` is a registered arm or a model path."""
    values = config.q0.values() if isinstance(config.q0, dict) else config.q0
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"config field 'q0' must hold finite numbers (rad); got {v!r}")
    try:
        resolve_arm(config.arm)
    except ValueError as e:
        raise ValueError(f"config field 'arm': {e}") from None


def _check_limits(config) -> None:
    """``limits``: enforced only on an arm under sampled control; acceleration limits for the
    acceleration law, torque limits under computed torque (where they act)."""
    limits = config.limits
    if limits.enabled and config.arm == "free_hand":
        raise ValueError("config field 'limits.enabled': the free hand has no joints to limit")
    if limits.enabled and config.control_period <= 0.0:
        raise ValueError("config field 'limits.enabled': the limits are kept over each held "
                         "control step; they need control_period > 0")
    if limits.acceleration and config.law != Law.ACCELERATION:
        raise ValueError("config field 'limits.acceleration': acceleration limits apply to the "
                         "acceleration law (law: acceleration); the rate law commands joint rates")
    if limits.torque and config.joint_level != JointLevel.COMPUTED_TORQUE:
        raise ValueError("config field 'limits.torque': torque limits apply under computed "
                         "torque (joint_level: computed_torque)")


def _size(n_bytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n_bytes < 1000.0 or unit == "PB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1000.0


def check_budget(config) -> None:
    """Refuse a run whose periods exceed its duration, or whose ticks, integration steps or
    log samples exceed the module's limits, with the size it would need."""
    T = config.duration
    for name in ("control_period", "log_period"):
        if getattr(config, name) > T:
            raise ValueError(f"config field '{name}' ({getattr(config, name):g} s) is longer than "
                             f"the duration ({T:g} s)")
    h, max_step = config.control_period, config.simulator.max_step_size
    steps, what = (T / h, f"at a control_period of {h:g} s is {T / h:.3g} control ticks") \
        if h > 0.0 else (T / max_step, f"is at least {T / max_step:.3g} integration steps "
                                       f"of simulator.max_step_size = {max_step:g} s")
    if steps > MAX_STEPS:
        raise ValueError(f"config field 'duration': {T:g} s {what}; the limit is {MAX_STEPS:.0e} "
                         "(qfb_drake.run.config_checks.MAX_STEPS)")
    samples = T / config.log_period + 1.0  # a float: T / log_period may overflow
    if not samples <= MAX_LOG_SAMPLES:
        raise ValueError(
            f"config field 'log_period': {config.log_period:g} s over a duration of {T:g} s is "
            f"{samples:.3g} log samples, {_size(8.0 * samples)} per logged column; the limit is "
            f"{MAX_LOG_SAMPLES:.0e} samples (qfb_drake.run.config_checks.MAX_LOG_SAMPLES)")
    rate = config.simulator.target_realtime_rate
    if rate > 0.0 and not T / rate <= MAX_PACED_WALL_S:
        raise ValueError(
            f"config field 'simulator.target_realtime_rate': {rate:g} paces a {T:g} s run to "
            f"{T / rate:.3g} s of wall time; the limit is {MAX_PACED_WALL_S:g} s "
            "(qfb_drake.run.config_checks.MAX_PACED_WALL_S)")


def _largest(K) -> float:
    return float(np.linalg.eigvalsh(gain_matrix(K, "K")).max())


def discrete_gain_problems(config) -> list[str]:
    """The gains of ``config`` whose held error dynamics diverge at its ``control_period`` h
    (spectral radius ≥ 1; :func:`qfb_drake.core.gains.held_first_order_radius` and
    :func:`~qfb_drake.core.gains.held_second_order_radius`), one sentence each with the bound;
    [] under continuous control. Rate law: Kp (I − h Kp), K0 (I − h K0/2 for δq, I − h K0
    for the Euler form) and, under computed torque, the joint velocity servo (1 − h Kv_joint);
    acceleration law: (Kp, Kv) and (k0/2, Kw) (δq and 2 δη δq: K0 e0 = k0 δq ≈ k0 φ/2 for small
    errors), (k0, Kw) for the log form (K0 e0 = k0 φ r).
    """
    h = config.control_period
    if h == 0.0:
        return []
    K0, out = config.resolved_K0(), []
    if config.law == Law.RATE:
        half = 0.5 if config.feedback == FeedbackForm.QUATERNION else 1.0
        form = "K0/2" if half == 0.5 else "K0"
        checks = [("Kp", held_first_order_radius(config.Kp, h), "(I − h Kp)",
                   f"h·λ_max(Kp) < 2, here {h * _largest(config.Kp):.4g}"),
                  ("K0", held_first_order_radius(half * np.asarray(K0), h), f"(I − h {form})",
                   f"h·λ_max({form}) < 2, here {half * h * _largest(K0):.4g}")]
        if config.joint_level == JointLevel.COMPUTED_TORQUE:
            checks.append(("Kv_joint", abs(1.0 - h * config.Kv_joint), "(1 − h Kv_joint)",
                           f"h·Kv_joint < 2, here {h * config.Kv_joint:.4g}"))
    else:
        k0 = float(np.ravel(K0)[0])
        log = config.feedback == FeedbackForm.LOGARITHM
        stiffness, named = (k0, "k0") if log else (0.5 * k0, "k0/2")
        checks = [(name, held_second_order_radius(kp, kv, h), f"of the held [e; ė] map ({what})",
                   f"h·{v} < 2 and h·{p} < 2·{v} for scalar gains; here h·{v} = "
                   f"{h * _largest(kv):.4g}, h·{p} = {h * _largest(kp):.4g}, 2·{v} = {2 * _largest(kv):.4g}")
                  for name, kp, kv, what, p, v in (
                      ("Kp, Kv", config.Kp, config.Kv, "eq. 34, position", "Kp", "Kv"),
                      ("K0, Kw", stiffness, config.Kw, "eq. 34, orientation", named, "Kw"))]
    for name, radius, what, need in checks:
        if radius >= 1.0:
            out.append(f"unstable discrete gain {name}: spectral radius {what} = {radius:.4g} "
                       f"≥ 1 at control_period h = {h:g} s (stable only if {need})")
    return out


def _check_discrete_gains(config) -> None:
    """Refuse gains that diverge at the control period, unless ``allow_unstable_gains``."""
    problems = discrete_gain_problems(config)
    if problems and not config.allow_unstable_gains:
        raise ValueError("; ".join(problems) + "; lower the gain or the control_period, or set "
                         "allow_unstable_gains (--allow-unstable-gains) to run it anyway")


def _check_circle_rate(config) -> None:
    """The desired path must be sampled: with a control period h, the circle may turn at most
    half a turn per tick (|speed|/radius · h < π, Nyquist); past it the held law sees another
    path than the one asked for (and at 1e300 m/s its acceleration overflows)."""
    c, h = config.circle, config.control_period
    if h > 0.0 and not abs(c.speed) / c.radius * h < math.pi:
        raise ValueError(f"config field 'circle.speed': {c.speed:g} m/s on a {c.radius:g} m circle turns "
                         f"{abs(c.speed) / c.radius * h:.3g} rad per control tick of {h:g} s; the "
                         "desired path must turn less than π per tick to be sampled")


def validate_fields(config, names) -> None:
    """:func:`validate` of the fields ``names`` alone (their own rules; the gains, ``q0``'s
    angles among them): for a configuration that equals a validated one in every other field
    (the runs of a batch, :mod:`qfb_drake.sweep.batch_setup`)."""
    names = set(names)
    for f in dataclasses.fields(config):
        if f.name in names:
            _check_field(f.name, f, getattr(config, f.name))
    if names & set(GAINS):
        _check_gains(config)
        _check_discrete_gains(config)
    if "q0" in names:
        _check_names(config)


def validate(config) -> None:
    """Check every field that can be checked without the arm model; raise ValueError naming
    the field. Reads only."""
    for name, f, value in schema_fields(config):
        _check_field(name, f, value)
    _check_gains(config)
    _check_simulator(config.simulator)
    _check_names(config)
    _check_limits(config)
    _check_circle_rate(config)
    check_budget(config)
    _check_discrete_gains(config)
