"""Monte Carlo in a short mode: seeded, deterministic, resumable."""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake.monte_carlo import FIELDS, Study, initial_error, read_rows, run_study, summarize

# Seed 5 draws 120.8° (desired in the opposite hemisphere) and 153.8° (same hemisphere).
STUDY = Study(n=2, seed=5, duration=12.0, control_period=0.02)


def test_draws_are_uniform_on_the_sphere_and_reproducible():
    """On S³ uniform: E[angle] of SO(3)'s Haar measure is π/2 + 2/π (= 126.5°); the
    hemisphere is a fair coin. 4000 draws: standard error of the mean angle ~0.6°."""
    draws = [initial_error(3, i) for i in range(4000)]
    angles = np.array([d[1] for d in draws])
    assert abs(angles.mean() - np.degrees(np.pi / 2 + 2 / np.pi)) < 2.5
    assert abs(np.mean([d[2] for d in draws]) - 0.5) < 0.04
    a, b = initial_error(3, 17), initial_error(3, 17)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:] == b[1:]
    np.testing.assert_allclose(np.linalg.norm(draws[5][0]), 1.0)


@pytest.fixture(scope="module")
def first_pass(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc")
    rows = run_study(Study(**{**STUDY.__dict__, "n": 1}), out, workers=1, progress=False)
    return out, rows


@pytest.mark.slow
def test_resume_runs_only_what_is_missing_and_matches_a_fresh_run(first_pass, tmp_path):
    out, first = first_pass
    assert len(first) == 12  # 2 laws × 2 forms × 3 policies, one draw each
    resumed = run_study(STUDY, out, workers=2, progress=False)
    assert len(resumed) == 24 and len(read_rows(out / "runs.csv")) == 24  # nothing redone
    fresh = run_study(STUDY, tmp_path, workers=1, progress=False)
    for a, b in zip(resumed, fresh):  # same seed: same numbers, whatever order or processes
        for field in FIELDS:
            if field not in ("wall_s",):
                assert a[field] == b[field], field
    with pytest.raises(ValueError, match="seed"):
        run_study(Study(**{**STUDY.__dict__, "seed": 8}), out, workers=1, progress=False)


def test_summary_shows_the_paper_and_the_double_cover(first_pass):
    out, _ = first_pass
    rows = run_study(STUDY, out, workers=1, progress=False)
    summary = {(s["law"], s["feedback"], s["sign_policy"]): s for s in summarize(rows)}
    # Shortest/hybrid never travel more than the initial error (up to the 20 ms hold).
    for key, s in summary.items():
        if key[2] != "continuous":
            assert s["excess_rotation_max_deg"] < 1.0, key
    # From 154° at most, the closed forms of eq. 22 with K0 = 1 reach 1° within 9.1 s (δq) and
    # 5.5 s (Euler): both converge by T = 12 s.
    for form in ("quaternion", "euler"):
        assert summary[("rate", form, "shortest")]["fraction_converged"] == 1.0
    # Under `continuous`, the draw in the opposite hemisphere unwinds: 360° − 120.8° = 239°.
    unwound = [r for r in rows if r["law"] == "rate" and r["feedback"] == "quaternion"
               and r["sign_policy"] == "continuous" and r["index"] == "0"][0]
    assert abs(float(unwound["total_rotation_deg"]) - (360.0 - float(unwound["angle_deg"]))) < 1.0
