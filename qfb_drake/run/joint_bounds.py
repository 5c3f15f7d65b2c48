"""The joint limits of a run: the model's, with the configuration's ``limits:`` over them.

:func:`arm_limits` gives the limits the health rules judge by (the plant's position limits, its
velocity and effort limits or the configured ones); :func:`law_bounds` the
:class:`~qfb_drake.core.limits.JointBounds` a law keeps inside when ``limits.enabled``
(the position range shrunk by ``position_margin``, the acceleration limits, the steering zones);
:func:`check_start` refuses a start outside the kept range, naming the joint. Every error is a
ValueError naming the field or the joint, raised before anything runs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from qfb_drake.core.limits import JointBounds
from qfb_drake.run.health import JointLimits


def per_joint(values, names, field: str, default: np.ndarray) -> np.ndarray:
    """A configured list as one value per joint: empty → ``default``; one value → every joint;
    one per joint as given. ValueError naming ``field`` for another length."""
    n = len(names)
    if len(values) == 0:
        return np.asarray(default, dtype=float)
    if len(values) == 1:
        return np.full(n, float(values[0]))
    if len(values) == n:
        return np.asarray(values, dtype=float)
    raise ValueError(f"config field 'limits.{field}' has {len(values)} entries; give one for every "
                     f"joint or one per joint ({n}: {', '.join(names)})")


def arm_limits(config, plant) -> JointLimits:
    """The plant's :class:`JointLimits` with ``limits.velocity`` and ``limits.torque`` over
    them (what the run-health rules judge speeds and torques by)."""
    limits = JointLimits.from_plant(plant)
    velocity = per_joint(config.limits.velocity, limits.names, "velocity", limits.velocity_upper)
    lower = -velocity if config.limits.velocity else limits.velocity_lower
    effort = per_joint(config.limits.torque, limits.names, "torque", limits.effort)
    return dataclasses.replace(limits, velocity_lower=lower, velocity_upper=velocity, effort=effort)


def _in_q_order(limits: JointLimits, values: np.ndarray, n: int, fill: float) -> np.ndarray:
    out = np.full(n, fill)
    out[np.asarray(limits.index, dtype=int)] = values
    return out


def law_bounds(config, plant, limits: JointLimits) -> JointBounds | None:
    """What a law keeps inside (None unless ``limits.enabled``), in q order: the kept range
    ``[lower + margin, upper − margin]``, ``limits``' velocity limits, the acceleration limits
    (``limits.acceleration`` or the plant's), steering zones ``min(steering_distance, range/4)``."""
    spec = config.limits
    if not spec.enabled:
        return None
    n = plant.num_positions()
    margin = spec.position_margin
    lower = _in_q_order(limits, limits.position_lower + margin, n, -np.inf)
    upper = _in_q_order(limits, limits.position_upper - margin, n, np.inf)
    for j, (i, name) in enumerate(zip(limits.index, limits.names)):
        if not lower[i] < upper[i]:
            raise ValueError(f"config field 'limits.position_margin': {margin:g} rad leaves no range "
                             f"for joint {name} ({limits.position_lower[j]:g} .. "
                             f"{limits.position_upper[j]:g} rad)")
    acceleration = per_joint(spec.acceleration, limits.names, "acceleration",
                             np.asarray(plant.GetAccelerationUpperLimits(), dtype=float))
    acc_lower = -acceleration if spec.acceleration else np.asarray(plant.GetAccelerationLowerLimits(), float)
    span = upper - lower
    steering = np.where(np.isfinite(span), np.minimum(spec.steering_distance, span / 4.0), 0.0)
    try:
        return JointBounds(
            position_lower=lower, position_upper=upper,
            velocity_lower=_in_q_order(limits, limits.velocity_lower, n, -np.inf),
            velocity_upper=_in_q_order(limits, limits.velocity_upper, n, np.inf),
            acceleration_lower=acc_lower, acceleration_upper=acceleration,
            steering_distance=steering, steering_gain=spec.steering_gain,
            period=config.control_period)
    except ValueError as e:
        raise ValueError(f"config field 'limits': {e}") from None


def check_start(q0, bounds: JointBounds | None, limits: JointLimits) -> None:
    """Refuse a start outside the kept range (with the limits enabled), naming the joint."""
    if bounds is None:
        return
    for i, name in zip(limits.index, limits.names):
        lo, hi = bounds.position_lower[i], bounds.position_upper[i]
        if not lo <= q0[i] <= hi:
            raise ValueError(f"config field 'q0': joint {name} starts at {q0[i]:.6g} rad, outside the "
                             f"range the limits keep, {lo:.6g} .. {hi:.6g} rad (the model's limits "
                             "less limits.position_margin)")
