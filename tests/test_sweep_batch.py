"""The batch stepper against the Drake diagram: the same formula functions and the same exact
free-hand step, so the same logs to rounding (1e-12), and the same records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qfb_drake.config import SimulationConfig
from qfb_drake.simulate import simulate
from qfb_drake.sweep import from_dict, read_records, run_sweep
from qfb_drake.sweep.batch import LOG_COLUMNS, simulate_batch, unsupported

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
        assert a["health"] is None and b["health_status"] == json.loads(b["health"])["status"]
        for key in ("idx", "converged", "switches", "completed", "message", "sign_policy", "law"):
            assert a[key] == b[key], key
        for key in ("total_rotation_deg", "final_angle_deg", "deta0", "angle_deg"):
            assert a[key] == pytest.approx(b[key], abs=1e-9), key
        assert a["t_converge"] == b["t_converge"]  # the same log sample
    noisy = from_dict({**spec, "base": {**spec["base"], "orientation_noise_deg": 1.0}})
    assert "orientation_noise_deg" in unsupported(noisy)
    with pytest.raises(ValueError, match="executor 'batch' cannot run this spec.*arm"):
        run_sweep(from_dict({**spec, "base": {"arm": "t3_776"}, "random": {}, "executor": "batch"}),
                  tmp_path / "arm.sqlite", progress=False)
