"""``qfb sweep`` picks the executor per case (issue 16, point 4): the batch stepper for the free
hand and for arms at the kinematic joint level, the diagram for the rest, saying which and why;
a spec can force either path, and both paths give the same records."""

from __future__ import annotations

import json

import pytest

from qfb_drake.sweep import from_dict, read_records, run_sweep

SPEC = {"name": "mixed", "seed": 3, "draws": 2,
        "base": {"arm": "t3_776", "duration": 0.3, "log_period": 0.01, "K0": 1.0},
        "cases": [{"arm": "free_hand", "joint_level": "kinematic"},
                  {"arm": "t3_776", "joint_level": "kinematic"},
                  {"arm": "t3_776", "joint_level": "computed_torque"}],
        "grid": {"law": ["rate", "acceleration"]},
        "random": {"initial_error": "uniform_so3"}}


def test_auto_batches_every_case_it_can_and_says_why_not_for_the_rest(tmp_path, capsys):
    state = run_sweep(from_dict(SPEC), tmp_path / "auto.sqlite", progress=True)
    assert state["done"] == 12 and state["failed"] == 0
    err = capsys.readouterr().err
    assert "4 of 6 case(s) through the batch stepper" in err
    torque = [label for label in state["diagram_cases"]]
    assert len(torque) == 2 and all("computed_torque" in label for label in torque)
    assert all("kinematic joint level" in why for why in state["diagram_cases"].values())
    auto = read_records(tmp_path / "auto.sqlite")
    for record in auto:
        expected = "diagram" if record["joint_level"] == "computed_torque" else "batch"
        assert record["executor"] == expected, record["case_index"]
        assert record["wall_s"] > 0.0

    forced = tmp_path / "diagram.sqlite"
    state = run_sweep(from_dict({**SPEC, "executor": "diagram"}), forced, progress=False)
    assert len(state["diagram_cases"]) == 6
    for a, b in zip(auto, read_records(forced), strict=True):
        assert b["executor"] == "diagram"
        assert a["health_status"] == b["health_status"], a["idx"]
        for key in ("converged", "completed", "message", "switches"):
            assert a[key] == b[key], (a["idx"], key)
        for key in ("total_rotation_deg", "final_angle_deg", "deta0"):
            assert a[key] == pytest.approx(b[key], abs=1e-9), (a["idx"], key)
        ha, hb = json.loads(a["health"]), json.loads(b["health"])
        assert json.loads(ha["peak_speeds"]) == pytest.approx(json.loads(hb["peak_speeds"]), rel=1e-9)


def test_a_spec_forcing_the_batch_stepper_names_the_case_it_cannot_take(tmp_path):
    with pytest.raises(ValueError, match=r"executor 'batch' cannot run this spec: case 4 .*computed_torque"):
        run_sweep(from_dict({**SPEC, "executor": "batch"}), tmp_path / "b.sqlite", progress=False)
