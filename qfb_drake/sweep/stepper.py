r"""The batch stepper: N runs of one free hand or one arm advanced together, tick by tick.

Per control tick t_k = k h, in the order of Drake's Simulator (the log at t_k sees the state
before the updates at t_k, and every update at t_k reads that same state), for all runs at once
(every component an array over runs):

1. the kinematics (:class:`~qfb_drake.sweep.batch_arm.ArmRuns`: one vectorised evaluation of
   the arm; :class:`~qfb_drake.sweep.batch_free_hand.FreeHandRuns`: the hand's state); the
   measured quaternion canonical (w ≥ 0), or with a sign memory nearest the last update's
   (:func:`qfb_drake.core.formulas.nearest_sign`);
2. the error with the policy's sign (:func:`~qfb_drake.core.formulas.signed_error`: eq. 13,
   R_WD δq_D), e0 (:func:`~qfb_drake.core.formulas.feedback`, eqs. 28/30), e_p (eq. 2) against
   the desired path (:func:`qfb_drake.task.paths.circle_components`);
3. the law (eq. 20 or 34) and, for an arm, J⁺ (exact or damped) with the null-space terms; the
   runs whose tick fails (a singular J under the exact inverse, det J changing sign between two
   ticks, a non-finite J or command or state) stop here, with the diagram's message, and keep
   everything logged before;
4. the health signals of the tick (‖e_p‖, φ, and for an arm q, v and the inverse's telemetry),
   folded in chunks by the diagram's own :func:`qfb_drake.run.health_signals.fold_health`;
5. the logged sample, if t_k is a log time;
6. the discrete updates: the sign memory (:func:`~qfb_drake.core.formulas.sign_memory_update`),
   the sign of det J kept for the next tick, the held command (the free hand's exact step);
   then the exact motion of every live arm run over the held period.

These are the functions the diagram's systems call, so the batch's logs equal the diagram's to
rounding (tests/test_sweep_batch.py, tests/test_batch_arm.py) and each run gets the diagram's
:class:`~qfb_drake.run.health.RunHealth` (``BatchResult.health``; no integrator runs, so its
integrator statistics are empty).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from qfb_drake.core import formulas as f
from qfb_drake.core.inverse import TELEMETRY
from qfb_drake.core.limits import LIMIT_TELEMETRY
from qfb_drake.robot.arms import FREE_HAND, resolve_arm
from qfb_drake.run.config_checks import discrete_gain_problems
from qfb_drake.run.health import stop_message
from qfb_drake.run.telemetry import largest_gain
from qfb_drake.run.health_signals import HealthPeaks, TickSignals, fold_health, health_record
from qfb_drake.sweep.batch_arm import ArmRuns
from qfb_drake.sweep.batch_free_hand import FreeHandRuns
from qfb_drake.sweep.batch_scope import config_unsupported
from qfb_drake.sweep.batch_setup import check_shared, per_run
from qfb_drake.systems.quaternion_error import needs_sign_memory

#: Bytes of health signals buffered before a fold (the chunk adapts to the batch's size).
HEALTH_BUFFER_BYTES = 1 << 24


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
    joint_names: tuple = ()
    stepping_time: float = 0.0  # of wall_time, the tick loop alone (the rest: setup, health records)
    #: run → ``Type: message`` of the error simulate() raises before such a run starts (bad
    #: input: a start outside the limits' kept range); stopped at t = 0, nothing logged
    refused: dict = field(default_factory=dict)


def make_runs(configs):
    """The hand side of a batch: FreeHandRuns or ArmRuns."""
    return FreeHandRuns(configs) if resolve_arm(configs[0].arm) is FREE_HAND else ArmRuns(configs)


class _Stops:
    """Which runs are still running, and how the others ended."""

    def __init__(self, n: int, duration: float, hc: float, stride: int, unstable: list):
        self.alive = np.ones(n, dtype=bool)
        self.samples = np.full(n, -1)
        self.stop_time = np.full(n, duration)
        self.messages = ["completed"] * n
        self.hc, self.stride = hc, stride
        self.unstable = unstable  # per run, its allowed unstable gains (simulate's stop text)

    def stop(self, failures: dict, k: int) -> None:
        """Stop the live runs of ``failures`` (run → message) at tick k: logs before t_k kept."""
        for j, message in failures.items():
            if self.alive[j]:
                self.alive[j] = False
                self.samples[j] = -(-k // self.stride)
                self.stop_time[j] = k * self.hc
                self.messages[j] = stop_message(k * self.hc, message, self.unstable[j])


class _Health:
    """Buffered tick signals, folded every ``chunk`` ticks into the peaks."""

    def __init__(self, runs, n: int):
        self.inputs = runs.health_inputs
        joints = runs.num_joints
        self.peaks = HealthPeaks.start(n, joints if self.inputs.limits is not None else 0,
                                       self.inputs.reference)
        limited = getattr(runs, "bounds", None) is not None
        width = 3 + 1 + 1 + (2 * joints + len(TELEMETRY) if joints else 0) + (len(LIMIT_TELEMETRY) if limited else 0)
        self.chunk = int(min(1024, max(8, HEALTH_BUFFER_BYTES // (8 * width * n))))
        self.t, self.rows = np.empty(self.chunk), 0
        self.e_p, self.phi = np.empty((self.chunk, n, 3)), np.empty((self.chunk, n))
        self.alive = np.empty((self.chunk, n), dtype=bool)
        self.joints = self.limits = None
        if joints:
            self.joints = [np.empty((self.chunk, n, joints)), np.empty((self.chunk, n, joints)),
                           np.empty((self.chunk, n, len(TELEMETRY)))]
        if limited:
            self.limits = np.empty((self.chunk, n, len(LIMIT_TELEMETRY)))

    def add(self, t, e_p, phi, alive, runs) -> None:
        r = self.rows
        self.t[r], self.phi[r], self.alive[r] = t, phi, alive
        for c in range(3):
            self.e_p[r, :, c] = e_p[c]
        if self.joints is not None:
            q, v, tel = self.joints
            q[r], v[r] = runs.q, runs.v
            for c, x in enumerate(runs.telemetry):
                tel[r, :, c] = x
        if self.limits is not None:
            for c, x in enumerate(runs.limit_telemetry):
                self.limits[r, :, c] = x
        self.rows += 1
        if self.rows == self.chunk:
            self.fold()

    def fold(self) -> None:
        r = self.rows
        if r == 0:
            return
        joints = self.joints if self.joints is not None else (None, None, None)
        signals = TickSignals(self.t[:r], self.e_p[:r], self.phi[:r],
                              *(x[:r] if x is not None else None for x in joints), alive=self.alive[:r],
                              limits=self.limits[:r] if self.limits is not None else None)
        self.peaks = fold_health(self.peaks, signals, self.inputs)
        self.rows = 0


def _write_log(logs: dict, keep, row: int, n_samples: int, n: int, signals: dict) -> None:
    """Write the kept columns of ``signals`` (name → value, or tuple of components named
    ``name_w/x/y/z`` or ``name_0…``) into row ``row`` of ``logs``."""
    for name, value in signals.items():
        if isinstance(value, tuple):
            suffixes = "wxyz" if len(value) == 4 else ("xyz" if len(value) == 3 else range(len(value)))
            pairs = [(f"{name}_{s}", x) for s, x in zip(suffixes, value)]
        else:
            pairs = [(name, value)]
        for column, x in pairs:
            if column in keep:
                if column not in logs:
                    logs[column] = np.full((n_samples, n), math.nan)
                logs[column][row] = x


class _Loop:
    """The tick loop of :func:`simulate_batch` (module docstring)."""

    def __init__(self, configs, keep):
        first = configs[0]
        self.configs, self.keep, self.n = configs, keep, len(configs)
        self.runs = runs = make_runs(configs)
        self.policy, self.form = first.sign_policy, first.feedback
        self.hc = first.control_period
        self.ticks = int(round(first.duration / self.hc))
        self.stride = int(round(first.log_period / self.hc))
        # Drake's log times i × log_period, up to the duration (the simulation's end)
        t_log = np.arange(self.ticks // self.stride + 1) * first.log_period
        self.t_log = t_log[t_log <= first.duration]
        self.n_samples = len(self.t_log)
        self.memory = needs_sign_memory(self.policy, False)
        self.hysteresis = per_run([c.hysteresis for c in configs])
        # the allowed unstable gains of each run (without allow_unstable_gains validation refused them)
        self.unstable = ([discrete_gain_problems(c) for c in configs] if first.allow_unstable_gains
                         else [[] for _ in configs])
        self._rate_K0_used = None
        self.stops = _Stops(self.n, first.duration, self.hc, self.stride, self.unstable)
        self.health = _Health(runs, self.n)
        self.logs = {}
        self.zeros = np.zeros(self.n)
        q0, _, _ = runs.measure()
        self.memory_q = _canonical(q0)
        self.h = f.initial_sign(self.policy, f.quaternion_error(runs.q_WD, self.memory_q)[0]) + self.zeros
        self.switches = self.zeros.copy()
        self.det_before = self.zeros.copy()  # no update yet: never a crossing at t = 0
        self.stops.stop(getattr(runs, "initial_failures", {}), 0)
        self.stops.stop(runs.refused, 0)

    def run(self) -> None:
        with np.errstate(all="ignore"):  # stopped runs keep computing on their last state
            for k in range(self.ticks + 1):
                self.tick(k)
        self.health.fold()

    def evaluate(self, t: float) -> SimpleNamespace:
        """Steps 1–3 of the module docstring at time ``t`` on the current state and memory."""
        runs = self.runs
        q_raw, p, failures = runs.measure()
        q = f.nearest_sign(q_raw, self.memory_q) if self.memory else _canonical(q_raw)
        deta, dq_D, dq_W, sign = f.signed_error(self.policy, runs.q_WD, q, self.h)
        e0 = f.feedback(self.form, deta, dq_W)
        p_d, v_d, a_d = runs.desired(t)
        e_p = f.position_error(p, p_d)
        V_d, A_d = (0.0, 0.0, 0.0, *v_d), (0.0, 0.0, 0.0, *a_d)
        command, k0_now, law_failures = runs.law(t, V_d, A_d, e0, e_p, deta, self.det_before, self.stops.alive)
        return SimpleNamespace(q=q, p=p, deta=deta, dq_D=dq_D, dq_W=dq_W, sign=sign, e0=e0, e_p=e_p, V_d=V_d,
                               command=command, k0_now=k0_now, failures={**law_failures, **failures},
                               phi=f.error_angle(deta, dq_D), h=self.h if self.memory else sign)

    def tick(self, k: int) -> None:
        """One control tick (module docstring). A log time that Drake's arithmetic puts just
        after the tick (i × log_period > k × control_period by an ulp) sees the state after
        the tick's discrete updates, as the diagram's log does."""
        runs, stops, t = self.runs, self.stops, k * self.hc
        now = self.evaluate(t)
        stops.stop(now.failures, k)
        self.health.add(t, now.e_p, now.phi, stops.alive.copy(), runs)
        row = k // self.stride if k % self.stride == 0 and k // self.stride < self.n_samples else None
        late = row is not None and self.t_log[row] > t
        if row is not None and not late:
            self.log(row, now)
        if k == self.ticks:
            return
        if self.memory:
            self.h, self.switches = f.sign_memory_update(self.policy, self.hysteresis, now.sign * now.deta,
                                                         self.h, self.switches)
            self.memory_q = now.q
        if runs.num_joints:
            self.det_before = np.where(stops.alive, runs.det_sign, self.det_before)
        runs.update(now.command, stops.alive)
        if late:
            self.log(row, self.evaluate(self.t_log[row]))
        runs.integrate(now.command, stops.alive)

    def K0_used(self, k0_now):
        """The logged ``K0_used``: the acceleration law's scalar K0 of the tick, the rate law's
        λ_max of each run's K0 (:func:`qfb_drake.run.telemetry.largest_gain`, as the diagram's
        derived column; fixed per run)."""
        if self.runs.acceleration:
            return k0_now
        if self._rate_K0_used is None:
            self._rate_K0_used = largest_gain(np.stack(np.broadcast_arrays(*self.runs.gains.K0), axis=-1))
        return self._rate_K0_used

    def K0(self, k0_now) -> tuple:
        """The 3×3 gain applied to e0, row-major (the diagram's ``K0_used`` port)."""
        if self.runs.acceleration:
            return tuple(k0_now if i in (0, 4, 8) else 0.0 for i in range(9))
        return self.runs.gains.K0

    def log(self, row: int, ev: SimpleNamespace) -> None:
        runs = self.runs
        signals = dict(
            deta=ev.deta, dq_D=ev.dq_D, dq_W=ev.dq_W, e0_W=ev.e0, phi=ev.phi, V=f.lyapunov_function(ev.deta),
            h=ev.h, switch_count=self.switches if self.memory else 0.0, q_WE=ev.q, q_WD=runs.q_WD,
            e_p=ev.e_p, p_WE=ev.p, K0_used=self.K0_used(ev.k0_now), K0=self.K0(ev.k0_now), w_WD_W=ev.V_d[:3],
            v_WD_W=ev.V_d[3:], **(dict(zip(TELEMETRY, runs.telemetry)) if runs.num_joints else {}),
            **runs.signals())
        _write_log(self.logs, self.keep, row, self.n_samples, self.n, signals)

def _canonical(q) -> tuple:
    """``q`` with w ≥ 0 (Shepperd's choice; the arm's measurement already is)."""
    s = np.where(q[0] < 0.0, -1.0, 1.0)
    return (s * q[0], s * q[1], s * q[2], s * q[3])


def simulate_batch(configs: list, keep=None) -> BatchResult:
    """Run ``configs`` (one arm or the free hand, sharing all but
    :data:`~qfb_drake.sweep.batch_setup.PER_RUN`) together; logs the columns ``keep`` (None:
    every column the diagram logs)."""
    start = time.perf_counter()
    check_shared(configs)
    reason = config_unsupported(configs[0])
    if reason:
        raise ValueError(f"batch stepper: {reason}")
    loop = _Loop(configs, frozenset(keep) if keep is not None else _ALL)
    stepping = time.perf_counter()
    loop.run()
    stepping = time.perf_counter() - stepping
    stops, runs = loop.stops, loop.runs
    completed = stops.alive.copy()
    samples = np.where(stops.samples < 0, loop.n_samples, stops.samples)
    health = [health_record(loop.health.peaks, j, loop.health.inputs, bool(completed[j]), stops.messages[j],
                            c.health, float(stops.stop_time[j]), loading_warnings=runs.loading_warnings,
                            gain_warnings=loop.unstable[j])
              for j, c in enumerate(configs)]
    return BatchResult(t=loop.t_log, columns=loop.logs, completed=completed, messages=stops.messages,
                       samples=samples, wall_time=time.perf_counter() - start, configs=list(configs),
                       health=health, joint_names=runs.joint_names, stepping_time=stepping,
                       refused=dict(runs.refused))


class _Everything(frozenset):
    def __contains__(self, item) -> bool:
        return True


_ALL = _Everything()

__all__ = ["BatchResult", "simulate_batch", "make_runs"]
