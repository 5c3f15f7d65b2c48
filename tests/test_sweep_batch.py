"""The batch stepper against the Drake diagram: the same formula functions and the same exact
free-hand step, so the same logs to rounding (1e-12), and the same records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qfb_drake.run.config import SimulationConfig
from qfb_drake.run.simulate import simulate
from qfb_drake.sweep import from_dict, read_records, run_sweep
from qfb_drake.sweep.batch import LOG_COLUMNS, simulate_batch
from qfb_drake.sweep.execute import plan_executors
from qfb_drake.sweep.records import health_columns

# Three runs in one batch with different initial errors (one 0.1° from 180°, one with the
# desired quaternion in the other hemisphere), gains, hysteresis and position offsets.
RUNS = [dict(offset_axis=[0.3, 0.5, 0.8], offset_angle_deg=150.0, flip_desired_quaternion=True,
             Kp=1.0, K0=1.0, Kw=2.0, Kv=2.0, hysteresis=0.2, position_offset=[0.01, 0.02, -0.03]),
        dict(offset_axis=[1.0, 0.0, 0.0], offset_angle_deg=179.9, Kp=[0.5, 1.0, 2.0], K0=0.7, Kw=3.0,
             Kv=1.5, hysteresis=0.05, position_offset=[0.0, 0.0, 0.0]),
        dict(offset_axis=[0.0, 1.0, 1.0], offset_angle_deg=20.0, flip_desired_quaternion=True, Kp=2.0,
             K0=1.8, Kw=1.2, Kv=3.0, hysteresis=0.4, deta_min=0.01, position_offset=[-0.05, 0.0, 0.02])]


@pytest.mark.parametrize("law", ["rate", "acceleration"])
@pytest.mark.parametrize("feedback", ["quaternion", "euler"])
@pytest.mark.parametrize("policy", ["continuous", "shortest", "hybrid"])
def test_batch_logs_equal_the_diagrams_to_rounding(law, feedback, policy):
    """Every logged column the batch keeps, at every log sample, within 1e-12 of the diagram's
    (relative to the column's size for eq. 44's K0, which reaches k0/(2 δη_min) = 500 k0)."""
    configs = [SimulationConfig(arm="free_hand", law=law, feedback=feedback, sign_policy=policy,
                                duration=4.0, control_period=0.02, log_period=0.04, **run) for run in RUNS]
    batch = simulate_batch(configs)
    assert batch.completed.all()
    for j, config in enumerate(configs):
        result = simulate(config)
        assert result.completed, result.message
        np.testing.assert_allclose(batch.t, result.t, rtol=0, atol=1e-12)
        compared = [name for name in LOG_COLUMNS if name in result.columns]
        assert len(compared) >= (27 if law == "acceleration" else 21)
        for name in compared:
            scale = max(1.0, float(np.max(np.abs(result[name]))))
            np.testing.assert_allclose(batch.columns[name][:, j], result[name], rtol=0, atol=1e-12 * scale,
                                       err_msg=f"{name} of run {j}")


#: A run that does not close: 0.2 m off its path with Kp = 0.1 /s, still e^(-0.4) × 0.2 m off at 4 s.
OFF_PATH = dict(offset_axis=[0.0, 0.0, 1.0], offset_angle_deg=30.0, Kp=0.1, K0=1.0, Kw=2.0, Kv=2.0,
                position_offset=[0.2, 0.0, 0.0])
#: Rate law only: an anisotropic K0 has no closed form (rule 3 instead of 2) in a batch of runs with one.
ANISOTROPIC = dict(offset_axis=[0.0, 1.0, 0.0], offset_angle_deg=90.0, K0=[0.7, 1.0, 1.3], Kp=1.0)


def assert_same_health(batch: dict, diagram: dict, what: str) -> None:
    """The store's health columns (``health_status``, ``health`` JSON) of two executors: the same
    strings; the same numbers to 1e-12 (× their size above 1), NaN where the other has NaN. The
    time of a peak of rounding noise (the closed-form gap of a correct run under a hold, ~1e-15
    rad: the exact sampled solution) is any tick's, so it is compared only for a gap above 1e-9."""
    assert batch["health_status"] == diagram["health_status"], what
    a, b = json.loads(batch["health"]), json.loads(diagram["health"])
    assert a.keys() == b.keys(), what
    for key, expected in b.items():
        if key == "orientation_gap_time" and not b["orientation_gap"] > 1e-9:
            continue
        if isinstance(expected, float):
            assert a[key] == pytest.approx(expected, rel=1e-12, abs=1e-12, nan_ok=True), f"{what}: {key}"
        else:
            assert a[key] == expected, f"{what}: {key}"


@pytest.mark.parametrize("law", ["rate", "acceleration"])
@pytest.mark.parametrize("policy", ["continuous", "hybrid"])
def test_batch_health_equals_the_diagrams(law, policy):
    """Each batch run's RunHealth (initial/final/peak ‖e_p‖, the final physical angle, the gap to
    the closed form, ticks, rules, status and warnings) equals the diagram's free-hand run's, for
    correct runs and one that ends off its path."""
    runs = RUNS + [OFF_PATH] + ([ANISOTROPIC] if law == "rate" else [])
    configs = [SimulationConfig(arm="free_hand", law=law, sign_policy=policy, duration=4.0,
                                control_period=0.02, log_period=0.04, **run) for run in runs]
    batch = simulate_batch(configs)
    statuses = []
    for j, config in enumerate(configs):
        diagram = simulate(config).health
        assert_same_health(health_columns(batch.health[j]), health_columns(diagram), f"run {j}")
        assert batch.health[j].ticks == 201  # t = 0, 0.02, ..., 4 s
        statuses.append(diagram.status)
    assert "the hand ends" in statuses[3] and "off its path" in statuses[3]
    if law == "rate":  # the closed form: rule 2 for the isotropic runs, rule 3 for the other
        assert [h.closed_form for h in batch.health] == [True, True, True, True, False]
        # 4 s is short of converging: the one warning is rule 3's, with eq. 22's value
        assert statuses[0].startswith("completed with warnings: not converged, φ ")
        assert "closed form expects" in statuses[0] and ";" not in statuses[0]


def test_batch_records_equal_the_diagrams_and_unsupported_specs_go_to_the_diagram(tmp_path):
    spec = {"name": "b", "seed": 1, "draws": 3,
            "base": {"arm": "free_hand", "duration": 6.0, "control_period": 0.02, "log_period": 0.02},
            "grid": {"law": ["rate", "acceleration"], "sign_policy": ["continuous", "hybrid"]},
            "random": {"initial_error": "uniform_so3", "K0": {"log_uniform": [0.5, 2.0]}}}
    batch = tmp_path / "batch.sqlite"
    diagram = tmp_path / "diagram.sqlite"
    run_sweep(from_dict({**spec, "executor": "batch", "chunk": 5}), batch, progress=False)
    run_sweep(from_dict({**spec, "executor": "diagram"}), diagram, progress=False)
    for a, b in zip(read_records(batch), read_records(diagram), strict=True):
        assert (a["executor"], b["executor"]) == ("batch", "diagram")
        assert b["health_status"] == json.loads(b["health"])["status"]
        assert_same_health(a, b, f"run {a['idx']}")
        if a["law"] == "rate":  # the reused diagram's closed form is the run's, not the one it was built for
            status = b["health_status"]  # (random K0 over 6 s: some runs have not converged)
            assert status.startswith("completed") and "off the closed form" not in status, status
        for key in ("idx", "converged", "switches", "completed", "message", "sign_policy", "law"):
            assert a[key] == b[key], key
        for key in ("total_rotation_deg", "final_angle_deg", "deta0", "angle_deg"):
            assert a[key] == pytest.approx(b[key], abs=1e-9), key
        assert a["t_converge"] == b["t_converge"]  # the same log sample
    noisy = from_dict({**spec, "base": {**spec["base"], "orientation_noise_deg": 1.0}})
    executors, reasons = plan_executors(noisy)
    assert set(executors) == {"diagram"} and all("orientation_noise_deg" in why for why in reasons.values())
    with pytest.raises(ValueError, match="executor 'batch' cannot run this spec.*joint_level"):
        run_sweep(from_dict({**spec, "base": {"arm": "t3_776", "joint_level": "computed_torque"},
                             "random": {}, "executor": "batch"}), tmp_path / "arm.sqlite", progress=False)
