"""The batch stepper on arms against the Drake diagram (issue 16, point 2).

Each batch holds runs that differ in their per-run fields; every run's raw logged columns
(everything the diagram logs but the derived ones) must equal ``simulate()``'s of the same
configuration to 1e-10 (× the column's size above 1), and its RunHealth must be the
diagram's: the same status and warnings, the same numbers to 1e-9 (the integrator statistics
aside: the batch steps exactly and runs no integrator). The diagram is an independent
computation of the same closed loop: Drake's MultibodyPlant kinematics, one ResolvedInverse
per tick, Drake's Integrator (or LinearSystem) under a ZeroOrderHold-like held command.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest

from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.simulate import simulate
from qfb_drake.sweep.stepper import simulate_batch

#: Three runs of one batch: other initial errors (one in the opposite hemisphere), gains,
#: position offsets and (for the rate law) an anisotropic K0.
RUNS = [dict(),
        dict(offset_axis=[0.3, 0.5, 0.8], offset_angle_deg=150.0, flip_desired_quaternion=True, K0=0.5,
             Kp=2.0, hysteresis=0.05),
        dict(offset_axis=[0.0, 1.0, 1.0], offset_angle_deg=40.0, position_offset=[0.01, 0.0, -0.02],
             Kw=3.0, Kv=1.5, deta_min=0.01)]

INTEGRATOR_FIELDS = ("integrator_steps", "integrator_substep_failures", "integrator_error_shrinkages",
                     "integrator_smallest_step")


def assert_same_run(batch, j: int, result, what: str, tol: float = 1e-10) -> None:
    """Run j of ``batch`` against the diagram's ``result``: how it ended, every raw logged
    column to ``tol``, and its health record."""
    assert batch.completed[j] == result.completed, what
    assert batch.messages[j] == result.message, what
    m = batch.samples[j]
    assert m == len(result.t), what
    np.testing.assert_allclose(batch.t[:m], result.t, rtol=0, atol=1e-12)
    compared = [name for name in batch.columns if name in result.columns]
    assert len(compared) >= 50, compared
    for name in compared:
        expected = result[name]
        scale = max(1.0, float(np.max(np.abs(expected)))) if len(expected) else 1.0
        np.testing.assert_allclose(batch.columns[name][:m, j], expected, rtol=0, atol=tol * scale,
                                   err_msg=f"{what}: {name}")
    a, b = batch.health[j], result.health
    assert_same_sentences([a.status], [b.status], what)
    assert_same_sentences(a.warnings(), b.warnings(), what)
    for f in dataclasses.fields(b):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name in INTEGRATOR_FIELDS or f.name == "orientation_gap_time" and not b.orientation_gap > 1e-9:
            continue
        if isinstance(y, float) or isinstance(y, tuple) and y and isinstance(y[0], float):
            np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float), rtol=1e-9, atol=1e-9,
                                       err_msg=f"{what}: {f.name}")
        else:
            assert x == y, f"{what}: {f.name}"

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?")


def assert_same_sentences(a: list, b: list, what: str) -> None:
    """The same warnings, word for word, their numbers to 1e-9 (a start error printed as
    1.11e-16 m in one and 0 m in the other is the same rounding)."""
    assert [_NUMBER.sub("#", s) for s in a] == [_NUMBER.sub("#", s) for s in b], what
    for x, y in zip(a, b):
        np.testing.assert_allclose([float(v) for v in _NUMBER.findall(x)],
                                   [float(v) for v in _NUMBER.findall(y)], rtol=1e-3, atol=1e-9,
                                   err_msg=what)


def run_both(base: dict, runs=RUNS):
    configs = [SimulationConfig(**{**base, **run}) for run in runs]
    batch = simulate_batch(configs)
    for j, config in enumerate(configs):
        assert_same_run(batch, j, simulate(config), f"run {j} of {base}")
    return batch


@pytest.mark.parametrize("law", ["rate", "acceleration"])
@pytest.mark.parametrize("feedback", ["quaternion", "euler", "log"])
@pytest.mark.parametrize("policy", ["continuous", "shortest", "hybrid"])
def test_t3_batch_equals_the_diagram(law, feedback, policy):
    runs = RUNS + ([dict(K0=[0.2, 0.3, 0.25])] if law == "rate" else [])  # λ_max not the first entry
    run_both(dict(arm="t3_776", law=law, feedback=feedback, sign_policy=policy, duration=0.4,
                  log_period=0.01), runs)


THROUGH_THE_WRIST = dict(arm="t3_776", offset_axis=[1.0, 0.0, 0.0], offset_angle_deg=150.0, K0=1.0,
                         duration=4.2, log_period=0.05)


def test_through_the_wrist_singularity_exact_stops_alone_and_damped_passes():
    """The exact inverse stops where det J changes sign between two ticks (near t = 3.9 s), the
    run beside it goes on; the damped inverse goes on into the singularity without stopping (q5
    within 0.02 rad of π, σ_min/σ_max ~2e-3 at a tick), with the same health record as the
    diagram's."""
    small = dict(offset_angle_deg=30.0)
    exact = run_both(THROUGH_THE_WRIST, [dict(), small])
    assert not exact.completed[0] and exact.completed[1]
    assert "det J changed sign" in exact.messages[0]
    damped = run_both({**THROUGH_THE_WRIST, "inverse": "damped"}, [dict(), small])
    assert damped.completed.all()
    assert abs(damped.columns["q_joint5"][-1, 0] - math.pi) < 0.02
    assert damped.health[0].worst_sigma_ratio < 5e-3


def test_exact_inverse_stops_on_a_singular_jacobian_at_the_tolerance():
    """A start 1e-3 rad from the wrist singularity (q5 = π, σ_min/σ_max 1.8e-4) under a
    tolerance of 1e-3: that run stops at t = 0 with the diagram's message (nothing logged), the
    run from the registered start (ratio 0.18) goes on."""
    from qfb_drake.robot.arms import ARMS

    near = list(ARMS["t3_776"].q0)
    near[4] = math.pi - 1e-3
    base = dict(arm="t3_776", duration=0.2, singular_tolerance=1e-3)
    configs = [SimulationConfig(**base), SimulationConfig(**base, q0=near)]
    batch = simulate_batch(configs)
    for j, config in enumerate(configs):
        result = simulate(config)
        if result.completed:
            assert_same_run(batch, j, result, f"run {j}")
        else:
            assert batch.messages[j] == result.message and "hand Jacobian is singular" in result.message
            assert batch.samples[j] == len(result.t)
    assert batch.completed.tolist() == [True, False]


@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_srs7_with_the_null_space_terms(law):
    extra = dict(nullspace_gain=5.0) if law == "rate" else dict(nullspace_damping=2.0, start_at_rest=True)
    run_both(dict(arm="srs7", law=law, sign_policy="hybrid", duration=0.4, log_period=0.02, **extra))


@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_limits_held_scaled_and_steered_as_in_the_diagram(law):
    """``limits.enabled`` (issue 17) in the batch: t3_776 with joint2 started 0.05 rad below its
    upper limit and a task that drives it up (held there, the bound named), tight velocity
    (and acceleration) limits that scale the hand's command, and srs7 with joint1 inside its
    steering zone (the null-space push). The logged limit_telemetry, the joints and the health
    record's limit fields equal the diagram's."""
    from qfb_drake.robot.arms import ARMS
    from qfb_drake.run.config import JointLimitsConfig

    tight = dict(velocity=[0.4]) | (dict(acceleration=[3.0]) if law == "acceleration" else {})
    q0 = list(ARMS["t3_776"].q0)
    q0[1] = 1.70
    runs = [dict(q0=q0), dict(offset_angle_deg=150.0, offset_axis=[0.3, 0.5, 0.8], Kp=2.0)]
    batch = run_both(dict(arm="t3_776", law=law, K0=1.0, offset_angle_deg=60.0, duration=0.6,
                          log_period=0.01, inverse="damped", start_at_rest=True,
                          limits=JointLimitsConfig(enabled=True, **tight)), runs)
    assert all(h.limits_enforced for h in batch.health)
    assert np.nanmin(batch.columns["limit_scale"]) < 0.5  # the limits did act
    q0 = list(ARMS["srs7"].q0)
    q0[0] = 2.85  # upper limit 2.967: inside the 0.2 rad steering zone
    batch = run_both(dict(arm="srs7", law=law, q0=q0, duration=0.4, log_period=0.01, start_at_rest=True,
                          limits=JointLimitsConfig(enabled=True)), [dict(), dict(offset_angle_deg=90.0)])
    assert np.nanmax(batch.columns["limit_steering"]) > 0.0


def test_vendor_arm(tmp_path):
    """A vendor-style URDF (tests/test_vendor_models.py's arm: base_link, tool0 on a fixed joint)."""
    from test_vendor_models import JOINTS, Q0, arm_urdf, write

    urdf = write(tmp_path / "vendor_arm.urdf", arm_urdf())
    base = dict(arm=str(urdf), ee_frame="tool0", q0=Q0, law="acceleration", feedback="euler",
                duration=0.3, log_period=0.01)
    batch = run_both(base, RUNS[:2])
    assert batch.joint_names == JOINTS


def test_a_diverging_run_stops_alone_and_keeps_its_log():
    """Eq. 34 with Kw = 1e30 at a 1 ms hold is unstable: that run's state overflows within a
    few ticks and it stops on the first non-finite tick, keeping the ticks before; the run
    beside it equals its own diagram run. (The damped inverse: the exact one would stop at
    the first tick on the det J sign change of the first wild step. The diagram's run of it
    ends differently, its error-controlled integrator giving up at t = 1 ms.)"""
    base = dict(arm="t3_776", law="acceleration", inverse="damped", duration=0.3, log_period=0.001,
                allow_unstable_gains=True)  # the discrete-gain check would refuse Kw = 1e30
    configs = [SimulationConfig(**base, Kw=1e30), SimulationConfig(**base)]
    batch = simulate_batch(configs)
    assert not batch.completed[0] and batch.completed[1]
    assert batch.messages[0].startswith("stopped at t = ") and "non-finite" in batch.messages[0]
    m = batch.samples[0]
    assert 1 <= m < len(batch.t)
    assert np.all(np.isfinite(batch.columns["deta"][:m, 0]))
    stop = float(batch.messages[0].split("t = ")[1].split(" s")[0])
    assert math.isclose(stop, batch.health[0].simulated_time)
    assert batch.health[0].ticks == round(stop / 1e-3)
    assert_same_run(batch, 1, simulate(configs[1]), "the run beside it")


def test_allowed_unstable_gains_are_named_as_in_the_diagram():
    """allow_unstable_gains (issue 15): the health record's gain warning and a stop's message
    name the unstable gain in the batch as in the diagram. Kp = 2010 at h = 1 ms: spectral
    radius 1.01, the position error grows ×1.01 a tick; the run beside it is stable."""
    batch = run_both(dict(arm="t3_776", duration=0.05, log_period=0.001, inverse="damped",
                          allow_unstable_gains=True, position_offset=[0.01, 0.0, 0.0]),
                     [dict(Kp=2010.0), dict()])
    assert batch.health[0].gain_warnings and not batch.health[1].gain_warnings
    assert "unstable discrete gain Kp" in batch.health[0].status


@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_a_run_does_not_depend_on_the_batch_it_is_in(law):
    """Bit for bit: a run alone, in a batch of 3 and in a batch of 7 (how a resumed sweep may cut
    its tasks differently) logs the same numbers and gets the same health record."""
    rng = np.random.default_rng(5)
    configs = [SimulationConfig(arm="srs7", law=law, duration=0.1, offset_angle_deg=float(a),
                                offset_axis=rng.normal(size=3).tolist(), nullspace_gain=1.0, nullspace_damping=1.0)
               for a in rng.uniform(0.0, 180.0, 7)]
    seven, three = simulate_batch(configs), simulate_batch(configs[2:5])
    for j in range(2, 5):
        alone = simulate_batch([configs[j]])
        for name, column in alone.columns.items():
            np.testing.assert_array_equal(seven.columns[name][:, j], column[:, 0], err_msg=name)
            np.testing.assert_array_equal(three.columns[name][:, j - 2], column[:, 0], err_msg=name)
        same = [json.dumps(h.to_dict(), sort_keys=True) for h in (seven.health[j], alone.health[0], three.health[j - 2])]
        assert same[0] == same[1] == same[2]
