"""The 180°, unwinding, noise and Lyapunov experiments in their ``--short`` modes, against the math.

Tolerances
----------
* 1 ms zero-order hold on the rate command: over a hold, eq. 22 becomes a forward-Euler step,
  so for φ̇ = −k f(φ) the relative error of φ(T) is at most ≈ k² h T / 2 (the linearised
  worst case, f = sin φ near 0) and that of a crossing time ≈ k h (one step per 1/(k h) steps
  of travel), plus the log period's interpolation (≤ 1 ms here, φ is smooth).
* the acceleration law's reference is the fixed-axis ODE by RK4 (error ~1e-12); under the hold
  the same O(k h) relative error applies.
* Lyapunov: the bound is computed by the experiment (:func:`qfb_drake.output.analysis.
  derivative_tolerance`); the test checks the discrepancy is within it and that it scales as
  h² (ratio 4 ± 0.5 between spacings 2h and h), which a wrong formula (an O(1) error) cannot do.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from qfb_drake.core import closed_form
from qfb_drake.output.analysis import read_table

REPO = Path(__file__).resolve().parents[1]
H_CONTROL = 1e-3


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def near_180(tmp_path_factory):
    out = tmp_path_factory.mktemp("near_180")
    assert load("near_180").main(["--short", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.slow  # its module fixture runs the experiment (~20 s)
def test_near_180_rate_law(near_180):
    rows = {(r["feedback"], r["phi0_deg"]): r for r in read_table(near_180 / "rate.csv")}
    k, T = 2.0, 3.0
    # Euler rotation, escape from 179°: the closed form of φ̇ = −k sin φ.
    euler = rows[("euler", 179.0)]
    for level in (170.0, 90.0):
        expected = math.log(math.tan(math.radians(179.0) / 2) / math.tan(math.radians(level) / 2)) / k
        assert euler[f"t_{level:.0f}_ref_s"] == pytest.approx(expected, rel=1e-12)
        assert abs(euler[f"t_{level:.0f}_s"] - expected) <= 2 * k * H_CONTROL * expected + 1e-3
    # Euler rotation from exactly 180°: the equilibrium of eq. 32, nothing moves.
    stuck = rows[("euler", 180.0)]
    assert abs(stuck["phiT_deg"] - 180.0) < 1e-6
    assert math.isinf(stuck["t_170_s"]) and stuck["K0e0_0"] < 1e-15
    # δq feedback from 180° and 179°: converges, on the closed form tan(φ/4) = tan(φ0/4) e^(−kt/2).
    for phi0 in (180.0, 179.0):
        row = rows[("quaternion", phi0)]
        expected = 4 * math.degrees(math.atan(math.tan(math.radians(phi0) / 4) * math.exp(-k * T / 2)))
        assert row["phiT_ref_deg"] == pytest.approx(expected, rel=1e-12)
        assert abs(row["phiT_deg"] / expected - 1) <= k * k * H_CONTROL * T / 2
        assert abs(row["t_90_s"] - row["t_90_ref_s"]) <= 2 * k * H_CONTROL * row["t_90_ref_s"] + 1e-3
        assert row["K0e0_0"] == pytest.approx(k * math.sin(math.radians(phi0) / 2), rel=1e-9)
    assert all(str(r["completed"]) == "True" for r in rows.values())


@pytest.mark.slow  # shares the near_180 fixture
def test_near_180_acceleration_law_and_eq44_bound(near_180):
    rows = {(r["feedback"], r["phi0_deg"]): r for r in read_table(near_180 / "acceleration.csv")}
    deta_min, k0 = 1e-3, 1.0
    for key in (("quaternion", 180.0), ("euler", 179.9)):
        row = rows[key]
        assert abs(row["t_170_s"] - row["t_170_ref_s"]) <= 2 * H_CONTROL * row["t_170_ref_s"] + 1e-3
        assert abs(row["phiT_deg"] / row["phiT_ref_deg"] - 1) < 1e-3
    stuck = rows[("euler", 180.0)]
    assert stuck["K0_used_max"] == pytest.approx(k0 / (2 * deta_min))  # the bound, 500
    assert stuck["K0e0_0"] < 1e-12  # (δη/δη_min)·δq with δη ~ 1e-17
    gain = {r["phi0_deg"]: r for r in read_table(near_180 / "gain.csv")}
    inside = gain[179.9]  # δη(0) = cos(89.95°) = 8.7e-4 < δη_min: capped
    deta0 = math.cos(math.radians(179.9) / 2)
    assert inside["deta0"] == pytest.approx(deta0, rel=1e-9)
    assert inside["eq44_gain_0"] == pytest.approx(1 / (2 * deta0), rel=1e-9)  # 573, unbounded
    assert inside["K0_used_0"] == pytest.approx(500.0)
    assert inside["K0e0_over_dq_0"] == pytest.approx(deta0 / deta_min, rel=1e-9)  # 0.873
    assert gain[180.0]["K0e0_over_dq_0"] < 1e-12


@pytest.mark.slow
def test_unwinding(tmp_path):
    out = tmp_path / "unwinding"
    assert load("unwinding").main(["--short", "--out", str(out), "--quiet"]) == 0
    rows = {r["policy"]: r for r in read_table(out / "table.csv")}
    for policy, row in rows.items():
        assert row["deta_raw_0"] == pytest.approx(-math.cos(math.radians(15.0)), abs=1e-9)
        assert row["switches"] == 0
        # fixed axis, monotone: the travel is φ(0) − φ(T) of the closed form
        assert abs(row["rotation_deg"] - row["rotation_ref_deg"]) < 0.05
        assert row["physical_error_T_deg"] < 1.5
    assert rows["continuous"]["phi0_used_deg"] == pytest.approx(330.0, abs=1e-9)
    assert rows["continuous"]["rotation_deg"] == pytest.approx(330.0, abs=1.5)
    for policy in ("shortest", "hybrid"):
        assert rows[policy]["phi0_used_deg"] == pytest.approx(30.0, abs=1e-9)
        assert rows[policy]["rotation_deg"] == pytest.approx(30.0, abs=0.05)
        assert rows[policy]["h_0"] == -1.0
    assert (out / "unwinding.png").stat().st_size > 10_000
    assert (out / "rotation_travelled.png").stat().st_size > 10_000
    assert "rotation_travelled.png" in (out / "index.html").read_text()
    assert np.load(out / "runs.npz")["rate|continuous/q_WE"].shape[1] == 4


def test_noise_near_180(tmp_path):
    out = tmp_path / "noise"
    assert load("noise_near_180").main(["--short", "--out", str(out), "--quiet"]) == 0
    runs = read_table(out / "runs.csv")
    noiseless = 2 / 0.5 * math.log(1 / math.tan(math.radians(170.0) / 4))  # 0.3495 s
    shortest = [r for r in runs if r["policy"] == "shortest"]
    hybrid = [r for r in runs if r["policy"] == "hybrid δ=0.2"]
    assert len(shortest) == len(hybrid) == 3
    for r in runs:
        assert abs(r["noise_rms_deg"] - 1.0) < 0.1  # 1° rms, 500 draws: ±5 % at 2σ
        assert r["max_deta_noise"] < 0.2  # the noise's effect on δη stays below δ
    for r in hybrid:
        assert r["switches"] == 0
        assert abs(r["t_leave_s"] - noiseless) < 2e-3
    for r in shortest:
        assert r["switches"] >= 1
        assert r["t_leave_s"] >= noiseless - 2e-3  # no policy leaves faster than full speed
    assert np.mean([r["t_leave_s"] for r in shortest]) > noiseless + 0.01
    # The true hand travels at least the error it closed, 180° − φ(T); the hybrid sign adds only
    # the noise's jitter: per 2 ms log step at most K0 · 2 ms · 3σ/2 (a 3σ draw moves δq by
    # ≤ sin(3σ/2)), 500 steps: ≤ 0.5 · 0.002 · 1.5° · 500 = 0.75°.
    for r in runs:
        assert r["rotation_deg"] >= 180.0 - r["phiT_true_deg"] - 1e-6
    for r in hybrid:
        assert r["rotation_deg"] - (180.0 - r["phiT_true_deg"]) <= 0.75
    assert {r["policy"] for r in runs} == {"shortest", "hybrid δ=0.2", "continuous"}
    page = (out / "index.html").read_text()
    assert "noise_near_180.png" in page and "rotation_travelled.png" in page


@pytest.mark.slow
def test_lyapunov(tmp_path):
    out = tmp_path / "lyapunov"
    assert load("lyapunov").main(["--short", "--out", str(out), "--quiet"]) == 0
    rows = read_table(out / "table.csv")
    assert {r["formula"] for r in rows} == {"eq29", "eq32", "eq38", "eq41"}
    for r in rows:
        if r["case"].startswith("accel eq. 44 from") and r["formula"] == "eq41":
            # inside the bound K0 e0 ≠ δq: eq. 41 does not hold, by far more than the bound
            assert r["max_discrepancy"] > 10 * r["bound"]
            continue
        assert r["max_discrepancy"] <= r["bound"], r
        assert 3.5 <= r["ratio_2h"] <= 4.5, r
        if not math.isnan(r["zoh_1ms"]):
            assert r["zoh_1ms"] > 10 * r["max_discrepancy"]  # the hold's O(h_c) error dominates
        if r["case"].startswith("rate"):
            assert r["V_eq25_check"] < 1e-14  # logged V is eq. 25 from the quaternions


# ----------------------------------------------------------------------------- analysis helpers


def test_total_rotation_counts_the_physical_path():
    from qfb_drake.output import analysis as an
    from qfb_drake.core import quaternion as quat

    axis = np.array([1.0, -1.0, 1.0])
    angles = np.radians(np.linspace(0.0, 330.0, 400))
    q = np.array([quat.from_axis_angle(axis, a) for a in angles])
    signs = np.where(np.arange(len(q)) % 3 == 0, -1.0, 1.0)[:, None]  # q ≡ −q
    assert an.total_rotation(signs * q) == pytest.approx(np.radians(330.0), abs=1e-12)
    # there and back (≈ 100° each way): the net rotation is 0, the travel twice 100°
    back = np.concatenate((q[:122], q[120::-1]))
    assert an.total_rotation(back) == pytest.approx(2 * np.radians(330.0 * 121 / 399), abs=1e-12)


def test_reference_solutions_agree_with_each_other():
    from qfb_drake.output import analysis as an
    from qfb_drake.core.choices import FeedbackForm

    for form, phi0 in ((FeedbackForm.QUATERNION, np.radians(330.0)), (FeedbackForm.EULER_ROTATION, np.radians(179.0))):
        t = closed_form.travel_time(phi0, np.radians(20.0), 0.5, form)
        assert closed_form.error_angle(t, phi0, 0.5, form) == pytest.approx(np.radians(20.0), rel=1e-12)
    # eq. 44 outside its bound is eq. 40: the acceleration references coincide
    t = np.linspace(0.0, 5.0, 11)
    a = an.acceleration_law_angle(t, np.radians(150.0), 1.0, 2.0, FeedbackForm.QUATERNION)
    b = an.acceleration_law_angle(t, np.radians(150.0), 1.0, 2.0, FeedbackForm.EULER_ROTATION)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert an.time_to_leave([0, 1, 2, 3], [5, 1, 5, 1], 2.0) == pytest.approx(2.75)
    assert an.first_time_below([0, 1, 2, 3], [5, 1, 5, 1], 2.0) == pytest.approx(0.75)
    # settled on samples: after the last failing one; from t[0] if none fails; NaN if the last does
    t = [0.5, 1.0, 1.5, 2.0]
    assert an.settled_time(t, [False, True, False, True]) == 2.0
    assert an.settled_time(t, [True] * 4) == 0.5
    assert np.isnan(an.settled_time(t, [True, True, True, False]))
