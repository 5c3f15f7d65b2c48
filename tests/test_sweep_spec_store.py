"""Sweep specs (cases, grids, random draws) and the SQLite store: plans, hashes, refusal,
records, CSV, arrays and the ``qfb sweep`` actions."""

from __future__ import annotations

import csv
import math
import sqlite3

import numpy as np
import pytest

from qfb_drake.apps import sweep as cli
from qfb_drake.sweep import read_columns, read_records, run_sweep, status
from qfb_drake.sweep.spec import from_dict, uniform_initial_error, with_changes
from qfb_drake.sweep.store import export_csv, open_store

BASE = {"arm": "free_hand", "duration": 2.0, "control_period": 0.02, "log_period": 0.02, "K0": 1.0}


def _spec(**changes):
    data = {"name": "t", "seed": 4, "draws": 3, "base": dict(BASE),
            "grid": {"feedback": ["quaternion", "euler"], "sign_policy": ["shortest", "hybrid"]},
            "random": {"initial_error": "uniform_so3", "Kp": {"log_uniform": [0.5, 2.0]},
                       "hysteresis": {"uniform": [0.1, 0.3]}}}
    data.update(changes)
    return from_dict(data)


def test_runs_are_cases_times_draws_and_a_pure_function_of_seed_and_index():
    spec = _spec(cases=[{"law": "rate"}, {"law": "acceleration", "Kw": 3.0}])
    assert spec.n_cases == 2 * 2 * 2 and spec.n_runs == 24
    assert spec.varied == ("law", "Kw", "feedback", "sign_policy")
    for index in range(spec.n_runs):
        case, draw = spec.locate(index)
        assert index == draw * spec.n_cases + case
        config = spec.config(index)
        axis, angle, opposite = uniform_initial_error(4, draw)
        assert config.offset_axis == pytest.approx(axis.tolist(), abs=0) and config.offset_angle_deg == angle
        assert config.flip_desired_quaternion == opposite
        assert 0.5 <= config.Kp <= 2.0 and 0.1 <= config.hysteresis <= 0.3
        assert config.law == spec.cases[case]["law"]
    # The same draw for every case, another draw for the next index block; a spec built anew
    # gives the same values (no hidden state).
    assert spec.config(0).Kp == spec.config(7).Kp != spec.config(8).Kp
    assert _spec(cases=[{"law": "rate"}, {"law": "acceleration", "Kw": 3.0}]).config(13).Kp == spec.config(13).Kp
    # log-uniform: log Kp uniform on [log 0.5, log 2]; 400 draws, mean of log ≈ 0 ± 0.04.
    many = with_changes(spec, draws=400)
    logs = [math.log(many.varied_values(i * many.n_cases)["Kp"]) for i in range(400)]
    assert abs(np.mean(logs)) < 0.06 and min(logs) >= math.log(0.5) and max(logs) <= math.log(2.0)


@pytest.mark.parametrize("change, message", [
    ({"grid": {"feedback": []}}, "grid field 'feedback'"),
    ({"random": {"Kp": {"gauss": [0, 1]}}}, "unknown distribution 'gauss'"),
    ({"random": {"Kp": {"log_uniform": [0.0, 1.0]}}}, "log_uniform needs low > 0"),
    ({"random": {"Kp": {"uniform": [-2.0, -1.0]}}}, "case 0 .*Kp"),  # not positive definite
    ({"grid": {"law": ["rate", "sideways"]}}, "law"),
    ({"draws": 0}, "'draws'"),
    # sizes refused before anything is planned (a hostile-input audit: 1e15 draws ran, 1e19 overflowed SQLite)
    ({"draws": 10 ** 15}, r"4 case\(s\) × 1000000000000000 draws = 4,000,000,000,000,000 runs; the limit is 10,000,000"),
    ({"draws": 10 ** 19}, r"runs; the limit is 10,000,000"),
    ({"executor": "gpu"}, "'executor'"),
    ({"grid": {"offset_angle_deg": [10.0]}}, "both in the cases/grid and drawn"),
    ({"colour": 1}, "unknown key"),
])
def test_bad_specs_are_refused_naming_the_field(change, message):
    with pytest.raises(ValueError, match=message):
        _spec(**change)


def test_store_refuses_another_spec_and_shrinking_draws_but_grows(tmp_path):
    spec = _spec()
    path = tmp_path / "s.sqlite"
    open_store(path, spec).close()
    with pytest.raises(ValueError, match="another sweep spec.*base"):
        open_store(path, with_changes(spec, base={"duration": 3.0}))
    with pytest.raises(ValueError, match="draws may only grow"):
        open_store(path, with_changes(spec, draws=2))
    with open_store(path, with_changes(spec, draws=5)) as store:
        assert list(store.pending()) == list(range(20)) and store.pending_count() == 20
    # Key order in YAML mappings does not matter; grid order (which numbers the cases) does.
    reordered = dict(_spec().source)
    reordered["base"] = dict(reversed(list(BASE.items())))
    assert from_dict(reordered).digest() == spec.digest()
    swapped = dict(_spec().source, grid={"sign_policy": ["shortest", "hybrid"], "feedback": ["quaternion", "euler"]})
    assert from_dict(swapped).digest() != spec.digest()


def test_a_done_run_is_never_overwritten_a_failed_one_is(tmp_path):
    spec = _spec()
    path = tmp_path / "s.sqlite"
    with open_store(path, spec) as store:
        base = {"idx": 1, "case_index": 1, "draw": 0, **spec.varied_values(1)}
        store.write({**base, "status": "failed", "error": "KilledWorker: x"})
        store.write({**base, "status": "done", "completed": True, "message": "completed", "converged": False,
                     "t_converge": float("nan"), "total_rotation_deg": 1.5, "final_angle_deg": 2.0,
                     "switches": 0, "deta0": 0.5, "wall_s": 0.1, "executor": "diagram"})
        store.write({**base, "status": "done", "total_rotation_deg": 99.0})  # a duplicate: ignored
        assert list(store.pending(block=5)) == [0] + list(range(2, 12)) and store.pending_count() == 11
    (record,) = read_records(path)
    assert record["total_rotation_deg"] == 1.5 and record["error"] is None
    columns = read_columns(path)
    assert np.isnan(columns["t_converge"][0]) and columns["converged"].dtype == np.int64
    assert status(path)["done"] == 1 and status(path)["failed"] == 0


def test_sweep_store_csv_arrays_and_cli(tmp_path, capsys):
    spec = _spec(draws=2)
    path = tmp_path / "s.sqlite"
    state = run_sweep(spec, path, progress=False)
    assert (state["planned"], state["done"], state["failed"], state["running"]) == (8, 8, 0, 0)
    assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    columns = read_columns(path)
    np.testing.assert_array_equal(columns["idx"], np.arange(8))
    assert set(columns["executor"]) == {"batch"} and np.all(columns["completed"] == 1)
    n = export_csv(path, tmp_path / "s.csv")
    with open(tmp_path / "s.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert n == 8 and len(rows) == 8
    assert [float(r["total_rotation_deg"]) for r in rows] == columns["total_rotation_deg"].tolist()  # exact
    parser = __import__("argparse").ArgumentParser()
    cli.configure_parser(parser)
    assert cli.run(parser.parse_args(["status", str(path)])) == 0
    assert "planned 8, done 8, failed 0, running 0" in capsys.readouterr().out
    assert cli.run(parser.parse_args(["report", str(path), "--out", str(tmp_path / "report")])) == 0
    for name in ("summary.md", "summary.csv", "convergence_times.png", "rotation.png", "basin.png"):
        assert (tmp_path / "report" / name).stat().st_size > 0
    spec_file = tmp_path / "other.yaml"
    spec_file.write_text("name: t\nbase: {arm: free_hand, duration: 5.0}\n")
    assert cli.run(parser.parse_args(["run", str(spec_file), "--store", str(path), "--workers", "0"])) == 2
    assert "another sweep spec" in capsys.readouterr().err
    assert cli.run(parser.parse_args(["status", str(tmp_path / "missing.sqlite")])) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_model_found_through_the_environment_is_hashed_not_missing(tmp_path, monkeypatch):
    """The spec identity hashes the model file a run loads, found as loading finds it: a
    ``package://`` URL whose package only ROS_PACKAGE_PATH names gets its file's SHA-256 (it was
    hashed as "missing", so an edit to it went unnoticed on resume)."""
    from test_vendor_models import arm_urdf, package_xml, write

    from qfb_drake.output.files import file_sha256
    from qfb_drake.sweep.identity import MISSING, model_hashes

    package = tmp_path / "env" / "envarm_description"
    package_xml(package, "envarm_description")
    urdf = write(package / "urdf" / "arm.urdf", arm_urdf())
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "env"))
    url = "package://envarm_description/urdf/arm.urdf"
    assert model_hashes(url, {}) == {url: file_sha256(urdf)}
    assert model_hashes("package://no_such_package/arm.urdf", {}) == {"package://no_such_package/arm.urdf": MISSING}


def test_checking_a_large_spec_reports_progress(monkeypatch):
    """A grid near the case limit takes minutes to check (~4 ms a configuration): ``from_dict``
    reports how far it got (every PROGRESS_SECONDS; here 0), ending at the total — the cases
    times one plus each random field's extremes — and a short check reports nothing."""
    from qfb_drake.sweep import spec as spec_module

    calls = []
    grid = {"K0": [0.5, 1.0, 2.0], "sign_policy": ["shortest", "hybrid"]}
    data = {"name": "p", "base": {"arm": "free_hand", "duration": 1.0}, "grid": grid,
            "random": {"Kp": {"uniform": [0.5, 2.0]}}}
    spec_module.from_dict(data, progress=lambda done, total: calls.append((done, total)))
    assert calls == []  # well under PROGRESS_SECONDS
    monkeypatch.setattr(spec_module, "PROGRESS_SECONDS", 0.0)
    spec_module.from_dict(data, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k, 18) for k in range(1, 19)]  # 6 cases × (1 + 2 extremes of Kp)
