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


def test_a_start_outside_the_kept_range_fails_its_run_alike_on_both_paths(tmp_path):
    """With the limits enabled, a run whose q0 lies outside the range they keep is refused
    before it starts (bad input, as ``build_diagram`` refuses it): on the batch path too it is a
    ``failed`` record with the diagram's error, and its batch mates run on, equal on both paths."""
    spec = {"name": "starts", "seed": 1, "draws": 1,
            "base": {"arm": "t3_776", "joint_level": "kinematic", "duration": 0.05, "log_period": 0.01,
                     "limits": {"enabled": True}},
            "grid": {"q0": [[0.0, 1.8, 0.0, 0.0, 0.0, 0.0], [0.1, 0.4, 0.6, 0.2, 0.9, 0.0]]}}
    records = {}
    for executor in ("batch", "diagram"):
        state = run_sweep(from_dict({**spec, "executor": executor}), tmp_path / f"{executor}.sqlite",
                          progress=False)
        assert state["done"] == 1 and state["failed"] == 1, executor
        records[executor] = read_records(tmp_path / f"{executor}.sqlite")
    for a, b in zip(records["batch"], records["diagram"], strict=True):
        assert a["status"] == b["status"] and a["error"] == b["error"], a["idx"]
        if a["status"] == "failed":
            assert "ValueError: config field 'q0': joint joint2 starts at 1.8 rad, outside" in a["error"]
        else:
            assert a["executor"] == "batch" and b["executor"] == "diagram"
            assert a["completed"] == b["completed"] and a["health_status"] == b["health_status"]
            assert a["final_angle_deg"] == pytest.approx(b["final_angle_deg"], abs=1e-9)
