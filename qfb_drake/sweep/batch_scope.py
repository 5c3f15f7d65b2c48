"""What the batch stepper can run: per configuration, and per case of a sweep spec.

:func:`config_unsupported` says why a configuration needs the diagram (None: the batch stepper
runs it); :func:`case_unsupported` the same for a case of a spec, whose random fields must not
vary what decides it (:data:`STRUCTURAL`). ``qfb sweep`` asks this for every case
(:func:`qfb_drake.sweep.execute.plan_executors`).
"""

from __future__ import annotations

from qfb_drake.core.choices import JointLevel
from qfb_drake.robot.arms import FREE_HAND, resolve_arm
from qfb_drake.sweep.batch_arm import arm_model


#: Fields a random draw may not vary within one case for the batch stepper (they decide
#: whether and how it runs).
STRUCTURAL = ("arm", "joint_level", "control_period", "orientation_noise_deg",
              "desired_angular_velocity", "log_period", "duration")


def config_unsupported(config) -> str | None:
    """Why the batch stepper cannot run ``config`` (None if it can): it runs the free hand and
    serial revolute arms at the kinematic joint level with sampled control, a constant desired
    orientation and no orientation noise, logging on the control ticks."""
    if config.joint_level != JointLevel.KINEMATIC:
        return f"joint_level is {config.joint_level!r}; the batch stepper runs the kinematic joint level"
    if config.control_period <= 0.0:
        return "control_period must be > 0 (the exact step over each held period)"
    if config.orientation_noise_deg != 0.0:
        return "orientation_noise_deg must be 0"
    if any(w != 0.0 for w in config.desired_angular_velocity):
        return "desired_angular_velocity must be zero (a constant desired orientation)"
    ratio = config.log_period / config.control_period
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        return "log_period must be a multiple of control_period"
    steps = config.duration / config.control_period
    if abs(steps - round(steps)) > 1e-9 * steps:
        return "duration must be a multiple of control_period"
    if resolve_arm(config.arm) is not FREE_HAND:
        try:
            arm_model(config)
        except ValueError as e:
            return f"arm {config.arm!r}: {e}"
    return None



def case_unsupported(spec, case: int) -> str | None:
    """Why the batch stepper cannot run case ``case`` of ``spec`` (None if it can): its
    configuration at draw 0, and no random field among :data:`STRUCTURAL`."""
    reason = config_unsupported(spec.config(case))
    if reason:
        return reason
    for d in spec.random:
        if d.name.split(".")[0] in STRUCTURAL:
            return f"random field '{d.name}' varies what the batch stepper needs fixed within a case"
    return None


__all__ = ["STRUCTURAL", "case_unsupported", "config_unsupported"]
