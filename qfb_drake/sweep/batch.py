r"""The batch stepper: many free-hand runs advanced together, one numpy array per component.

For ``arm: free_hand`` with sampled control the closed loop of the diagram is, per control
tick t_k = k h (the order of Drake's Simulator: the log at t_k sees the state before the
updates at t_k, and every update at t_k reads that same state):

1. the measured quaternion, kept on the sign nearest the last update's
   (:func:`qfb_drake.core.formulas.nearest_sign`), and the error with the policy's sign
   (:func:`~qfb_drake.core.formulas.signed_error`: eq. 13, R_WD δq_D), e0
   (:func:`~qfb_drake.core.formulas.feedback`, eqs. 28/30), e_p (eq. 2);
2. the logged sample, if t_k is a log time;
3. the law: eq. 20's bracket (:func:`~qfb_drake.core.formulas.rate_twist`) or eq. 34's
   (:func:`~qfb_drake.core.formulas.acceleration_twist` with :func:`~qfb_drake.core.formulas.k0_used`,
   eq. 40/44); with J = I it is the hand's twist or spatial acceleration;
4. the sign memory update (:func:`~qfb_drake.core.formulas.sign_memory_update`) and the exact
   free-hand step over the held period (:func:`qfb_drake.systems.free_hand.rate_step`,
   :func:`~qfb_drake.systems.free_hand.acceleration_step`).

These are the functions the diagram's QuaternionError, laws and FreeHand call, here on arrays
over runs (component-wise), so the batch's logs equal the diagram's to rounding
(tests/test_sweep_batch.py checks 1e-12). At every tick (step 1's state, as the diagram's
diagram's health log reads it) each run's health signals are kept too (‖e_p‖ and the error
angle, a free hand has no joints), folded every 1024 ticks by the diagram's own
:func:`qfb_drake.run.health_signals.fold_health` with the same closed form, so each run gets the diagram's
:class:`~qfb_drake.run.health.RunHealth` (``BatchResult.health``). The runs of a batch share
everything but the per-run fields :data:`PER_RUN` (the initial error, the gains, the
hysteresis, eq. 44's bound, the position offset); :func:`run_batch` groups a task's runs by the
rest.

Supported: the free hand at the kinematic level with ``control_period > 0``, a constant desired
orientation (``desired_angular_velocity`` zero), no orientation noise, ``log_period`` a
multiple of ``control_period``. :func:`unsupported` says why a spec is not.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform

from qfb_drake.run import config as cfg
from qfb_drake.core import formulas as f
from qfb_drake.task import paths
from qfb_drake.run.health_signals import HealthInputs, HealthPeaks, TickSignals, fold_health, health_record
from qfb_drake.run.reference import ClosedFormReference, fixed_axis_parameters
from qfb_drake.task.placement import place_task
from qfb_drake.core.gains import gain_matrix
from qfb_drake.sweep.metrics import measure
from qfb_drake.sweep.records import base_record, failed_record, health_columns
from qfb_drake.systems.free_hand import acceleration_step, rate_step

#: Fields that may differ between the runs of one batch (arrays over runs).
PER_RUN = ("offset_axis", "offset_angle_deg", "flip_desired_quaternion", "position_offset",
           "Kp", "K0", "Kv", "Kw", "hysteresis", "deta_min")

#: Columns the batch can log, as the diagram names them.
LOG_COLUMNS = ("deta", "h", "switch_count", "q_WE_w", "q_WE_x", "q_WE_y", "q_WE_z",
               "dq_W_x", "dq_W_y", "dq_W_z", "e0_W_x", "e0_W_y", "e0_W_z", "phi",
               "p_WE_x", "p_WE_y", "p_WE_z", "e_p_x", "e_p_y", "e_p_z",
               "w_WE_W_x", "w_WE_W_y", "w_WE_W_z", "v_WE_W_x", "v_WE_W_y", "v_WE_W_z", "K0_used")
#: What :func:`run_batch` keeps to measure the runs.
METRIC_COLUMNS = ("deta", "h", "switch_count", "q_WE_w", "q_WE_x", "q_WE_y", "q_WE_z")


def config_unsupported(config: cfg.SimulationConfig) -> str | None:
    """Why the batch stepper cannot run ``config`` (None if it can)."""
    if config.arm != "free_hand":
        return f"arm is {config.arm!r}, the batch stepper runs the free hand only"
    if config.joint_level != cfg.JointLevel.KINEMATIC:
        return "joint_level must be kinematic"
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
    return None


def unsupported(spec) -> str | None:
    """Why the batch stepper cannot run ``spec`` (None if it can): every case at draw 0."""
    for case in range(spec.n_cases):
        reason = config_unsupported(spec.config(case))
        if reason:
            return f"case {case} ({spec.case_label(case)}): {reason}"
    for d in spec.random:  # a random field the check above saw only once
        if d.name.split(".")[0] in ("arm", "joint_level", "control_period", "orientation_noise_deg",
                                    "desired_angular_velocity", "log_period", "duration"):
            return f"random field '{d.name}' is not supported by the batch stepper"
    return None


@dataclass
class BatchResult:
    """Logs of n runs: ``columns[name]`` is (samples, n); ``t`` (samples,)."""

    t: np.ndarray
    columns: dict
    completed: np.ndarray
    messages: list
    samples: np.ndarray  # per run, the number of valid log samples (all, unless stopped)
    wall_time: float = 0.0
    configs: list = field(default_factory=list)
    health: list = field(default_factory=list)  # per run, its RunHealth (qfb_drake.run.health)


def health_inputs(configs: list) -> HealthInputs:
    """Rule 2's closed form for the runs of a batch (one column per run; the runs share the
    control period and the feedback form), as the diagram takes it for each
    (:func:`qfb_drake.run.reference.closed_form_reference`); a free hand has no joints."""
    parameters = [fixed_axis_parameters(c) for c in configs]
    closed = np.array([p is not None for p in parameters])
    phi0 = np.array([p[0] if p is not None else 0.0 for p in parameters])
    k = np.array([p[1] if p is not None else 1.0 for p in parameters])
    first = configs[0]
    reference = ClosedFormReference(phi0, k, first.feedback, first.control_period, sampled=True)
    return HealthInputs(None, first.health.min_sigma_ratio, reference if closed.any() else None, closed)


def _gain_rows(configs, name: str):
    """The 3×3 gains of the runs as the 9-tuple of row-major entries (floats if all equal)."""
    K = np.array([gain_matrix(getattr(c, name) if name != "K0" else c.resolved_K0(), name).ravel()
                  for c in configs])
    if np.all(K == K[0]):
        return tuple(float(k) for k in K[0])
    return tuple(K[:, i].copy() for i in range(9))


def _per_run(values) -> np.ndarray | float:
    a = np.asarray(values, dtype=float)
    return float(a[0]) if np.all(a == a[0]) else a


def _tasks(configs):
    """Each run's task as the diagram places it (:func:`qfb_drake.task.placement.place_task`), the free
    hand starting at the world origin aligned with W; and the shared circle with its centre at
    the origin (the runs differ only in the centre)."""
    tasks = [place_task(RigidTransform(), c) for c in configs]
    circle = tasks[0].circle
    template = paths.Circle(np.zeros(3), circle.radius, circle.normal, circle.speed,
                            circle.start_phase, circle.first_direction)
    q_WD = np.array([task.q_WD0 for task in tasks])
    centre = np.array([task.circle.centre for task in tasks])
    return (tuple(q_WD[:, i].copy() for i in range(4)), template,
            tuple(centre[:, i].copy() for i in range(3)))


def simulate_batch(configs: list, keep=LOG_COLUMNS) -> BatchResult:
    """Run ``configs`` (free hand, sharing all but :data:`PER_RUN`) together; logs ``keep``."""
    first = configs[0]
    cfg.validate(first)  # checks the shared fields
    reason = config_unsupported(first)
    if reason:
        raise ValueError(f"batch stepper: {reason}")
    shared = _shared_key(first)
    for c in configs:
        if c is not first:
            cfg.validate(c)  # the per-run fields (the first was validated in full above)
        if c is not first and _shared_key(c) != shared:
            raise ValueError("batch stepper: the runs of one batch may differ only in " + ", ".join(PER_RUN))
    start = time.perf_counter()
    n = len(configs)
    law, form, policy = first.law, first.feedback, first.sign_policy
    hc = first.control_period
    ticks = int(round(first.duration / hc))
    stride = int(round(first.log_period / hc))
    acceleration = law == cfg.Law.ACCELERATION
    Kp, K0, Kv, Kw = (_gain_rows(configs, name) for name in ("Kp", "K0", "Kv", "Kw"))
    k0 = K0[0]  # the acceleration law's scalar k0 (K0 = k0 I, validated by the config)
    hysteresis = _per_run([c.hysteresis for c in configs])
    deta_min = _per_run([c.deta_min for c in configs])
    q_WD, template, centre = _tasks(configs)
    zeros = np.zeros(n)
    q = (zeros + 1.0, zeros.copy(), zeros.copy(), zeros.copy())  # the hand starts at identity
    p = (zeros.copy(), zeros.copy(), zeros.copy())
    memory_q = q
    deta_raw0, _ = f.quaternion_error(q_WD, q)
    h = f.initial_sign(policy, deta_raw0) + zeros
    switches = zeros.copy()
    w = (zeros.copy(), zeros.copy(), zeros.copy())
    v = (zeros.copy(), zeros.copy(), zeros.copy())
    if acceleration and not first.start_at_rest:  # J⁺ V_d(0) with J = I
        _, v_d0, _ = template(0.0)
        v = tuple(zeros + float(x) for x in v_d0)

    n_samples = ticks // stride + 1
    logs = {name: np.empty((n_samples, n)) for name in keep}
    t_log = np.empty(n_samples)
    completed = np.ones(n, dtype=bool)
    samples = np.full(n, n_samples)
    messages = ["completed"] * n
    stop_time = np.full(n, first.duration)
    inputs = health_inputs(configs)
    peaks = HealthPeaks.start(n, 0, inputs.reference)
    chunk = min(ticks + 1, 1024)  # ticks folded at once into the health peaks
    e_p_rows, phi_rows, alive_rows, t_rows = np.empty((chunk, n, 3)), np.empty((chunk, n)), \
        np.empty((chunk, n), dtype=bool), np.empty(chunk)
    zero3 = (0.0, 0.0, 0.0)
    for k in range(ticks + 1):
        t = k * hc
        q_meas = f.nearest_sign(q, memory_q)
        deta, dq_D, dq_W, sign = f.signed_error(policy, q_WD, q_meas, h)
        e0 = f.feedback(form, deta, dq_W)
        rel, v_d, a_d = template(t)
        p_d = (centre[0] + rel[0], centre[1] + rel[1], centre[2] + rel[2])
        e_p = f.position_error(p, p_d)
        row = k % chunk
        t_rows[row], alive_rows[row], phi_rows[row] = t, completed, f.error_angle(deta, dq_D)
        for c in range(3):
            e_p_rows[row, :, c] = e_p[c]
        if row == chunk - 1 or k == ticks:
            peaks = fold_health(peaks, TickSignals(t_rows[:row + 1], e_p_rows[:row + 1],
                                                   phi_rows[:row + 1], alive=alive_rows[:row + 1]), inputs)
        V_d = (*zero3, float(v_d[0]), float(v_d[1]), float(v_d[2]))
        if acceleration:
            A_d = (*zero3, float(a_d[0]), float(a_d[1]), float(a_d[2]))
            k0_now = f.k0_used(form, k0, deta, deta_min)
            command = f.acceleration_twist(A_d, (*w, *v), V_d, e0, e_p, k0_now, Kw, Kv, Kp)
        else:
            k0_now = K0[0]
            command = f.rate_twist(V_d, e0, e_p, K0, Kp)
        if k % stride == 0:
            row = k // stride
            t_log[row] = t
            _log(logs, row, deta=deta, h=h, switch_count=switches, q_WE=q_meas, dq_W=dq_W, e0_W=e0,
                 dq_D=dq_D, p_WE=p, e_p=e_p, w_WE_W=w, v_WE_W=v, K0_used=k0_now)
        if k == ticks:
            break
        h, switches = f.sign_memory_update(policy, hysteresis, sign * deta, h, switches)
        memory_q = q_meas
        if acceleration:
            q, p, w, v = acceleration_step(q, p, w, v, command[:3], command[3:], hc)
        else:
            q, p = rate_step(q, p, command[:3], command[3:], hc)
        bad = ~np.isfinite(q[0] + q[1] + q[2] + q[3] + p[0] + p[1] + p[2] + w[0] + w[1] + w[2])
        if np.any(bad & completed):
            for i in np.flatnonzero(bad & completed):
                completed[i] = False
                samples[i] = k // stride + 1  # the samples logged before the bad state
                stop_time[i] = (k + 1) * hc
                messages[i] = f"stopped at t = {(k + 1) * hc:.6g} s: the state has a NaN or infinity"
    health = [health_record(peaks, j, inputs, bool(completed[j]), messages[j], c.health,
                            float(stop_time[j])) for j, c in enumerate(configs)]
    return BatchResult(t=t_log, columns=logs, completed=completed, messages=messages, samples=samples,
                       wall_time=time.perf_counter() - start, configs=list(configs), health=health)


def _log(logs: dict, row: int, **signals) -> None:
    for name, value in signals.items():
        if isinstance(value, tuple):
            suffixes = "wxyz" if len(value) == 4 else "xyz"
            for s, component in zip(suffixes, value):
                column = f"{name}_{s}"
                if column in logs:
                    logs[column][row] = component
        elif name in logs:
            logs[name][row] = value
    if "phi" in logs:
        logs["phi"][row] = f.error_angle(signals["deta"], signals["dq_D"])


def _shared_key(config) -> str:
    data = cfg.to_dict(config)
    for name in PER_RUN:
        data.pop(name, None)
    return json.dumps(data, sort_keys=True)


def _configs(spec, members: list) -> list:
    """SimulationConfigs of ``members`` ((index, config mapping) sharing all but PER_RUN): the
    first validated in full, the others the first with their per-run fields."""
    first = cfg.from_dict(members[0][1])
    out = [first]
    for _, data in members[1:]:
        changes = {k: data[k] for k in PER_RUN if k in data}
        for k in ("offset_angle_deg", "hysteresis", "deta_min"):
            if k in changes:
                changes[k] = float(changes[k])
        out.append(dataclasses.replace(first, **changes))
    return out


def run_batch(spec, indices: list[int]) -> list[dict]:
    """The records of runs ``indices`` of ``spec`` (as :func:`qfb_drake.sweep.execute.run_diagram`
    gives them, ``executor = batch``; ``wall_s`` is the batch's time divided among its runs)."""
    records = {}
    groups: dict[str, list] = {}
    for i in indices:
        data = spec.config_data(i)
        shared = json.dumps({k: v for k, v in data.items() if k not in PER_RUN}, sort_keys=True)
        groups.setdefault(shared, []).append((i, data))
    for members in groups.values():
        try:
            result = simulate_batch(_configs(spec, members), keep=METRIC_COLUMNS)
        except Exception as e:  # the whole batch cannot run: each of its runs failed, with why
            for i, _ in members:
                records[i] = failed_record(spec, i, f"{type(e).__name__}: {e}")
            continue
        wall = result.wall_time / len(members)
        for j, (i, _) in enumerate(members):
            m = result.samples[j]
            logs = {name: result.columns[name][:m, j] for name in METRIC_COLUMNS}
            q_WE = np.stack([logs[f"q_WE_{c}"] for c in "wxyz"], axis=1)
            record = base_record(spec, i)
            record.update(status="done", completed=bool(result.completed[j]), message=result.messages[j],
                          wall_s=wall, executor="batch", **health_columns(result.health[j]),
                          **measure(result.t[:m], logs["deta"], logs["h"], logs["switch_count"], q_WE,
                                    bool(result.completed[j]), spec.tolerance_deg))
            records[i] = record
    return [records[i] for i in indices]


__all__ = ["simulate_batch", "run_batch", "unsupported", "config_unsupported", "BatchResult",
           "PER_RUN", "LOG_COLUMNS"]
