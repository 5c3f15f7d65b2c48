"""The Monte Carlo study (experiments/monte_carlo.yaml) in a short mode: seeded, deterministic,
resumable, and showing the paper's claims and the double cover."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from qfb_drake.sweep import read_columns, read_records, run_sweep
from qfb_drake.sweep.report import summarize
from qfb_drake.sweep.spec import uniform_initial_error, with_changes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import monte_carlo  # noqa: E402

# Seed 5 draws 120.8° (desired in the opposite hemisphere) and 153.8° (same hemisphere).
SPEC = with_changes(monte_carlo.study(), seed=5, draws=2, base={"duration": 12.0, "control_period": 0.02})


def test_draws_are_uniform_on_the_sphere_and_reproducible():
    """On S³ uniform: E[angle] of SO(3)'s Haar measure is π/2 + 2/π (= 126.5°); the
    hemisphere is a fair coin. 4000 draws: standard error of the mean angle ~0.6°."""
    draws = [uniform_initial_error(3, i) for i in range(4000)]
    angles = np.array([d[1] for d in draws])
    assert abs(angles.mean() - np.degrees(np.pi / 2 + 2 / np.pi)) < 2.5
    assert abs(np.mean([d[2] for d in draws]) - 0.5) < 0.04
    a, b = uniform_initial_error(3, 17), uniform_initial_error(3, 17)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:] == b[1:]
    np.testing.assert_allclose(np.linalg.norm(draws[5][0]), 1.0)


def test_the_shipped_spec_is_the_study():
    spec = monte_carlo.study()
    assert spec.n_cases == 12 and spec.draws == 1000 and spec.initial_error
    assert {(c["law"], c["feedback"], c["sign_policy"]) for c in spec.cases} == {
        (law, form, policy) for law in ("rate", "acceleration") for form in ("quaternion", "euler")
        for policy in ("continuous", "shortest", "hybrid")}
    # Every case sees the same initial errors (common random numbers).
    assert len({tuple(spec.config(i).offset_axis) for i in range(12)}) == 1


@pytest.fixture(scope="module")
def first_pass(tmp_path_factory):
    store = tmp_path_factory.mktemp("mc") / "runs.sqlite"
    run_sweep(with_changes(SPEC, draws=1), store, progress=False)
    return store


def _without_wall_time(records):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in records]


def test_resume_runs_only_what_is_missing_and_matches_a_fresh_run(first_pass, tmp_path, monkeypatch):
    from qfb_drake.sweep import execute

    first = read_records(first_pass)
    assert len(first) == 12  # 2 laws × 2 forms × 3 policies, one draw each
    ran = []  # the runs the resume computes: each missing one once, no done one again
    real_run_task = execute.run_task
    monkeypatch.setattr(execute, "run_task", lambda source, task, executor: (
        ran.extend(task), real_run_task(source, task, executor))[1])
    state = run_sweep(SPEC, first_pass, progress=False)
    assert state["done"] == 24 and state["planned"] == 24
    assert sorted(ran) == sorted(set(range(24)) - {r["idx"] for r in first})
    monkeypatch.setattr(execute, "run_task", real_run_task)
    resumed = read_records(first_pass)
    assert _without_wall_time(resumed[:12]) == _without_wall_time(first)  # nothing redone
    run_sweep(SPEC, tmp_path / "fresh.sqlite", progress=False)
    assert _without_wall_time(read_records(tmp_path / "fresh.sqlite")) == _without_wall_time(resumed)
    with pytest.raises(ValueError, match="another sweep spec.*seed"):
        run_sweep(with_changes(SPEC, seed=8), first_pass, progress=False)


def test_summary_shows_the_paper_and_the_double_cover(first_pass):
    run_sweep(SPEC, first_pass, progress=False)
    summary = {(s["law"], s["feedback"], s["sign_policy"]): s for s in summarize(first_pass)}
    # Shortest/hybrid never travel more than the initial error (up to the 20 ms hold).
    for key, s in summary.items():
        if key[2] != "continuous":
            assert s["excess_rotation_max_deg"] < 1.0, key
    # From 154° at most, the closed forms of eq. 22 with K0 = 1 reach 1° within 9.1 s (δq) and
    # 5.5 s (Euler): both converge by T = 12 s.
    for form in ("quaternion", "euler"):
        assert summary[("rate", form, "shortest")]["fraction_converged"] == 1.0
    # Under `continuous`, the draw in the opposite hemisphere unwinds: 360° − 120.8° = 239°.
    c = read_columns(first_pass)
    row = np.flatnonzero((c["law"] == "rate") & (c["feedback"] == "quaternion")
                         & (c["sign_policy"] == "continuous") & (c["draw"] == 0))[0]
    assert c["opposite"][row] == 1
    assert abs(c["total_rotation_deg"][row] - (360.0 - c["angle_deg"][row])) < 1.0
