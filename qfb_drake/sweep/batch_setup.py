"""What the runs of one batch share and what each has its own: gains, task, health inputs.

The runs of a batch share every configuration field but :data:`PER_RUN` (the initial error,
the gains, the hysteresis, eq. 44's bound, the position offset and, for an arm, the start
pose). Here the per-run fields become arrays over runs (a value all runs share stays a float,
so the formulas do less work), in the shapes :mod:`qfb_drake.core.formulas` and
:mod:`qfb_drake.core.laws` take; and the health inputs of :func:`qfb_drake.run.health_signals.fold_health`
get one column per run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from qfb_drake.core.gains import gain_matrix
from qfb_drake.run import config as cfg
from qfb_drake.run.config_checks import validate_fields
from qfb_drake.run.health_signals import HealthInputs
from qfb_drake.run.reference import ClosedFormReference, fixed_axis_parameters

#: Fields that may differ between the runs of one batch (arrays over runs).
PER_RUN = ("offset_axis", "offset_angle_deg", "flip_desired_quaternion", "position_offset",
           "Kp", "K0", "Kv", "Kw", "hysteresis", "deta_min", "q0")


def gain_rows(configs, name: str):
    """A 3×3 gain of the runs as the 9-tuple of its row-major entries (floats if all equal)."""
    matrices: dict = {}
    rows = []
    for c in configs:  # each distinct value converted (and checked) once
        value = getattr(c, name) if name != "K0" else c.resolved_K0()
        key = value_key(value)
        if key not in matrices:
            matrices[key] = gain_matrix(value, name).ravel()
        rows.append(matrices[key])
    K = np.array(rows)
    if np.all(K == K[0]):
        return tuple(float(k) for k in K[0])
    return tuple(K[:, i].copy() for i in range(9))


def per_run(values) -> np.ndarray | float:
    """The values as a float when all runs share it, else an array over runs."""
    a = np.asarray(values, dtype=float)
    return float(a[0]) if np.all(a == a[0]) else a


@dataclass(frozen=True)
class BatchGains:
    """:class:`qfb_drake.core.gains.LawGains` of N runs: each entry a float (shared) or an
    array over runs; :mod:`qfb_drake.core.laws` reads it as it reads one run's gains."""

    Kp: tuple
    K0: tuple
    Kv: tuple
    Kw: tuple
    feedback: str
    deta_min: object
    nullspace_gain: float = 0.0
    nullspace_damping: float = 0.0

    @property
    def k0(self):
        return self.K0[0]

    @staticmethod
    def of(configs, num_velocities: int) -> "BatchGains":
        """The gains of ``configs`` as the diagram's law takes them
        (:func:`qfb_drake.run.diagram.law_gains`: the null-space terms only for n > 6)."""
        first = configs[0]
        redundant = num_velocities > 6
        return BatchGains(*(gain_rows(configs, name) for name in ("Kp", "K0", "Kv", "Kw")),
                          feedback=first.feedback, deta_min=per_run([c.deta_min for c in configs]),
                          nullspace_gain=first.nullspace_gain if redundant else 0.0,
                          nullspace_damping=first.nullspace_damping if redundant else 0.0)


def task_components(tasks) -> tuple:
    """The placed tasks (:class:`qfb_drake.task.placement.PlacedTask`, one per run) as arrays
    over runs: ``q_WD`` (4 components) and the circles' (centre, e1, e2) (9 components, for
    :func:`qfb_drake.task.paths.circle_components`)."""
    q_WD = np.array([task.q_WD0 for task in tasks])
    circle = np.array([task.circle.components for task in tasks])
    return tuple(q_WD[:, i].copy() for i in range(4)), tuple(circle[:, i].copy() for i in range(9))


def health_inputs(configs: list, limits=None) -> HealthInputs:
    """Rule 2's closed form for the runs of a batch (one column per run; the runs share the
    control period and the feedback form), as the diagram takes it for each
    (:func:`qfb_drake.run.reference.closed_form_reference`), and an arm's joint limits."""
    parameters = [fixed_axis_parameters(c) for c in configs]
    closed = np.array([p is not None for p in parameters])
    phi0 = np.array([p[0] if p is not None else 0.0 for p in parameters])
    k = np.array([p[1] if p is not None else 1.0 for p in parameters])
    first = configs[0]
    reference = ClosedFormReference(phi0, k, first.feedback, first.control_period, sampled=True)
    return HealthInputs(limits, first.health.min_sigma_ratio, reference if closed.any() else None, closed)


def value_key(value):
    """A hashable key of a field's value (arrays by their bytes: repr of an array is slow)."""
    if isinstance(value, np.ndarray):
        return (value.shape, value.tobytes())
    if isinstance(value, (list, tuple)):
        return tuple(value_key(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((k, value_key(v)) for k, v in value.items()))
    return value


def check_shared(configs) -> None:
    """Validate the configurations and check that they differ only in :data:`PER_RUN` (field
    by field, no YAML round trip); ValueError names the first field that differs. The first is
    validated in full, then each distinct value of a per-run field once
    (:func:`qfb_drake.run.config_checks.validate_fields`)."""
    first = configs[0]
    cfg.validate(first)
    names = [f.name for f in dataclasses.fields(first) if f.name not in PER_RUN]
    seen = {name: {value_key(getattr(first, name))} for name in PER_RUN}
    for c in configs[1:]:
        for name in names:
            if not cfg.same_value(getattr(c, name), getattr(first, name)):
                raise ValueError(f"batch stepper: the runs of one batch may differ only in "
                                 f"{', '.join(PER_RUN)}; field '{name}' differs")
        for name in PER_RUN:
            key = value_key(getattr(c, name))
            if key not in seen[name]:
                validate_fields(c, (name,))
                seen[name].add(key)

__all__ = ["PER_RUN", "BatchGains", "check_shared", "gain_rows", "health_inputs", "per_run",
           "task_components"]
