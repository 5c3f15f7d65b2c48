"""The third orientation-error form, the logarithm e0 = φ r, against independent computations.

References: Drake's ``RotationMatrix.ToAngleAxis`` (what DiffIK's ``ComputePoseDiffInCommonFrame``
uses) for e0 itself, central differences along exact rotations for its rate, the rotation-matrix
residual of geometric control on SO(3) written out with numpy, the ODEs φ̇ = −k φ and
φ̈ + kω φ̇ + k0 φ = 0 integrated by RK4 (qfb_drake.output.analysis) for the closed forms, and the
Drake diagram in continuous time for the closed loop. Tolerances: formulas to rounding (1e-14 on
O(1) values); the continuous-time runs use integrator accuracy 1e-9, whose measured error here is
≤ 6e-11 in ‖δq‖ and φ, so 1e-9 leaves a 15× margin and is far below any formula slip (1e-2).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from qfb_drake import SimulationConfig, simulate
from qfb_drake.core import closed_form
from qfb_drake.core import formulas as f
from qfb_drake.core import quaternion as quat
from qfb_drake.core.choices import FEEDBACK_FORMS, FeedbackForm
from qfb_drake.core.gains import LawGains
from qfb_drake.output import analysis as an
from qfb_drake.run.reference import initial_error_angle

LOG = FeedbackForm.LOGARITHM
FORMS_ALL = (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION, LOG)


def unit_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def error_pair(q_WD, q_WE, policy=f.SHORTEST):
    deta, _, dq_W, _ = f.signed_error(policy, tuple(q_WD), tuple(q_WE), 1.0)
    return deta, dq_W


# -- the formulas --------------------------------------------------------------------------------


def test_log_form_is_drakes_angle_axis_of_the_error_rotation():
    """Under ``shortest``, e0 = φ r is the angle-axis vector of R_WE R_WDᵀ (the error rotation
    in W), i.e. minus DiffIK's rotation part of ComputePoseDiffInCommonFrame(X_WE, X_WD)."""
    rng = np.random.default_rng(18)
    for q_WD, q_WE in zip(unit_quaternions(rng, 200), unit_quaternions(rng, 200)):
        R_err = RotationMatrix(Quaternion(q_WE)) @ RotationMatrix(Quaternion(q_WD)).inverse()
        angle_axis = R_err.ToAngleAxis()
        expected = angle_axis.angle() * angle_axis.axis()
        if angle_axis.angle() > math.radians(179.0):  # the axis of a near half-turn: ±, see below
            continue
        np.testing.assert_allclose(f.feedback(LOG, *error_pair(q_WD, q_WE)), expected, rtol=0,
                                   atol=1e-13)


def test_log_form_at_small_zero_and_long_way_errors():
    """The limits: e0 → 2 δq/δη as δq → 0 (exact to rounding even where ‖δq‖² underflows);
    e0 = 0 at δq = 0 for δη = ±1; under ``continuous`` a pair with δη < 0 is φ ∈ (π, 2π)
    about r, the long way."""
    r = np.array([2.0, -3.0, 6.0]) / 7.0
    for phi in (1e-3, 1e-9, 1e-200):
        deta, dq = math.cos(phi / 2), tuple(math.sin(phi / 2) * r)
        np.testing.assert_allclose(f.feedback(LOG, deta, dq), phi * r, rtol=1e-15, atol=0)
    assert f.feedback(LOG, 1.0, (0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    assert f.feedback(LOG, -1.0, (0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    for phi in (3.5, 5.0, 2 * math.pi - 1e-6):
        deta, dq = math.cos(phi / 2), tuple(math.sin(phi / 2) * r)
        np.testing.assert_allclose(f.feedback(LOG, deta, dq), phi * r, rtol=1e-13, atol=0)
    # The same function on arrays (degenerate entries included): the floats, to the bit, and
    # no division warning from the branch np.where does not take.
    deta = np.array([1.0, -1.0, math.cos(0.25), math.cos(2.0), 0.0])
    dq = np.outer(np.sqrt(1 - deta**2), r).T
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        arrays = f.feedback(LOG, deta, tuple(dq))
        rates = f.feedback_rate(LOG, deta, tuple(dq), (0.3, -0.1, 0.2), (0.0, 0.1, 0.0))
    for i in range(len(deta)):
        one = tuple(float(x[i]) for x in dq)
        assert f.feedback(LOG, float(deta[i]), one) == tuple(x[i] for x in arrays)
        assert f.feedback_rate(LOG, float(deta[i]), one, (0.3, -0.1, 0.2), (0.0, 0.1, 0.0)) == \
            tuple(x[i] for x in rates)


@pytest.mark.parametrize("angles", ["random", "small", "long way"])
def test_log_feedback_rate_is_the_derivative(angles):
    """d e0/dt against central differences along q_WE(t) = exp(ω t/2) ⊗ q_WE(0),
    q_WD(t) = exp(ω_d t/2) ⊗ q_WD(0); "small" runs through the series branch (‖δq‖ < 1e-4),
    "long way" keeps δη < 0 (``continuous``)."""
    rng = np.random.default_rng(31)
    policy = f.CONTINUOUS if angles == "long way" else f.SHORTEST
    for _ in range(20):
        w, w_d = rng.normal(size=3), rng.normal(size=3)
        q_WD0 = unit_quaternions(rng, 1)[0]
        phi0 = {"random": rng.uniform(0.1, 3.0), "small": rng.uniform(2e-5, 1.5e-4),
                "long way": rng.uniform(3.6, 5.8)}[angles]
        q_WE0 = quat.multiply(quat.from_axis_angle(rng.normal(size=3), phi0), q_WD0)
        h = 1e-6 if angles == "small" else 1e-5

        def e0_at(t):
            q_WD = quat.multiply(quat.exp_map(w_d * t), q_WD0)
            q_WE = quat.multiply(quat.exp_map(w * t), q_WE0)
            return np.array(f.feedback(LOG, *error_pair(q_WD, q_WE, policy)))

        deta, dq_W = error_pair(q_WD0, q_WE0, policy)
        assert (deta < 0) == (angles == "long way")
        numeric = (e0_at(h) - e0_at(-h)) / (2 * h)
        analytic = f.feedback_rate(LOG, deta, dq_W, tuple(w), tuple(w_d))
        # central difference: O(h² ‖e0'''‖) ≈ 1e-10 ‖ė0‖ (e0 grows steeply towards φ = 2π on
        # the long way), rounding eps/h ≈ 1e-10 (small: 1e-9)
        scale = max(1.0, float(np.linalg.norm(numeric)))
        np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-8 * scale)


def test_rotation_matrix_residual_is_yuans_euler_form():
    """Geometric control on SO(3) (Lee, Leok & McClamroch 2010) feeds back
    e_R = ½ vee(R_dᵀR − RᵀR_d) = sin φ n (in D coordinates): in W that is Yuan's eq. 30,
    2 δη δq_W, under every sign policy (the Euler form is even in the pair)."""
    rng = np.random.default_rng(30)
    vee = lambda S: np.array([S[2, 1], S[0, 2], S[1, 0]])
    for q_WD, q_WE in zip(unit_quaternions(rng, 200), unit_quaternions(rng, 200)):
        R_d, R = quat.to_rotation_matrix(q_WD), quat.to_rotation_matrix(q_WE)
        e_R_W = R_d @ (0.5 * vee(R_d.T @ R - R.T @ R_d))
        for policy, h in ((f.SHORTEST, 1.0), (f.CONTINUOUS, 1.0), (f.HYBRID, -1.0)):
            deta, _, dq_W, _ = f.signed_error(policy, tuple(q_WD), tuple(q_WE), h)
            np.testing.assert_allclose(f.feedback(f.EULER_ROTATION, deta, dq_W), e_R_W,
                                       rtol=0, atol=1e-15)
        phi = f.error_angle(abs(deta), dq_W)
        np.testing.assert_allclose(np.linalg.norm(e_R_W), math.sin(phi), rtol=0, atol=1e-15)


def test_log_form_keeps_a_constant_acceleration_gain_and_its_stored_index():
    for deta in (0.9, 1e-4, 0.0, -0.5):
        assert f.k0_used(LOG, 2.5, deta, 1e-3) == 2.5
    assert FEEDBACK_FORMS[:2] == (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION)  # stored 0, 1
    gains = LawGains.make(feedback="log")
    assert LawGains.from_vector(gains.to_vector()) == gains and gains.to_vector()[36] == 2.0


# -- the closed forms ----------------------------------------------------------------------------


def rk4(rhs, x0, t_end, step=1e-3):
    x = np.array(x0, dtype=float)
    for _ in range(int(round(t_end / step))):
        a = rhs(x)
        b = rhs(x + 0.5 * step * a)
        c = rhs(x + 0.5 * step * b)
        x = x + step / 6 * (a + 2 * b + 2 * c + rhs(x + step * c))
    return x


def test_log_closed_forms_solve_their_odes():
    """φ = φ0 e^(−kt) solves φ̇ = −k φ, on [0, 2π); travel_time inverts it; the held step is
    φ (1 − hk); acceleration_log_angle solves φ̈ + kω φ̇ + k0 φ = 0 from rest (over-, critically
    and under-damped), against RK4 (global error ~1e-13 at a 1 ms step)."""
    for phi0 in (0.3, math.pi, 6.0):
        expected = rk4(lambda x: -0.7 * x, [phi0], 3.0)[0]
        assert closed_form.error_angle(3.0, phi0, 0.7, LOG) == pytest.approx(expected, abs=1e-12)
    t = closed_form.travel_time(3.0, 0.01, 0.7, LOG)
    assert closed_form.error_angle(t, 3.0, 0.7, LOG) == pytest.approx(0.01, rel=1e-13)
    steps = closed_form.sampled_error_angle(np.arange(6) * 0.1, 2.0, 0.7, LOG, 0.1)
    np.testing.assert_allclose(steps, 2.0 * 0.93 ** np.arange(6), rtol=1e-14)
    for k0, kw in ((0.5, 2.0), (1.0, 2.0), (4.0, 1.0)):
        expected = rk4(lambda x: np.array([x[1], -kw * x[1] - k0 * x[0]]), [2.5, 0.0], 4.0)[0]
        assert closed_form.acceleration_log_angle(4.0, 2.5, k0, kw) == pytest.approx(expected, abs=1e-11)
        reference = an.acceleration_law_angle([4.0], 2.5, k0, kw, LOG)[0]  # the experiments' reference
        assert reference == pytest.approx(expected, abs=1e-11)
    with pytest.raises(ValueError, match="log form"):
        closed_form.error_angle(1.0, 7.0, 1.0, LOG)
    # over-damped and long: no overflow of cosh/sinh (β t ≫ 710); the slow mode e^((β − a) t)
    # alone remains, so φ(t + 1)/φ(t) = e^(β − a); and the cosh/sinh form where it is finite
    k0, kw = 0.01, 6.0
    a, b = kw / 2, math.sqrt(kw * kw / 4 - k0)
    late = closed_form.acceleration_log_angle(np.array([999.0, 1000.0]), 2.5, k0, kw)
    assert np.isfinite(late).all() and late[1] / late[0] == pytest.approx(math.exp(b - a), rel=1e-12)
    t = np.linspace(0.0, 100.0, 101)
    direct = 2.5 * np.exp(-a * t) * (np.cosh(b * t) + a * np.sinh(b * t) / b)
    np.testing.assert_allclose(closed_form.acceleration_log_angle(t, 2.5, k0, kw), direct, rtol=1e-12)


def test_the_reference_starts_the_log_form_the_long_way_only_under_continuous():
    base = dict(feedback="log", offset_angle_deg=30.0, flip_desired_quaternion=True)
    assert initial_error_angle(SimulationConfig(sign_policy="continuous", **base)) == \
        pytest.approx(math.radians(330.0), abs=1e-14)
    for policy in ("shortest", "hybrid"):
        assert initial_error_angle(SimulationConfig(sign_policy=policy, **base)) == \
            pytest.approx(math.radians(30.0), abs=1e-14)


# -- the closed loop -----------------------------------------------------------------------------


def continuous(**fields) -> SimulationConfig:
    config = SimulationConfig(feedback="log", control_period=0.0, log_period=0.02, **fields)
    config.simulator.accuracy = 1e-9
    config.health.final_angle_tolerance_deg = 180.0  # short runs: judged by the closed form (rule 2)
    return config


@pytest.mark.parametrize("arm,seed", [("t3_776", 1), ("srs7", 2), ("free_hand", 3)])
def test_rate_law_with_the_log_form_follows_phi0_exp_minus_kt(arm, seed):
    """Eq. 22 with e0 = φ r: ‖δq‖(t) = sin(φ0 e^(−kt)/2) to 1e-9; eq. 25's V never increases
    (eq. 26: V̇ = −(φ/‖δq‖) δqᵀ K0 δq ≤ 0); e_p = e^(−t) e_p(0) (eq. 21)."""
    rng = np.random.default_rng(seed)
    axis, angle = rng.normal(size=3), rng.uniform(10.0, 170.0)
    result = simulate(continuous(arm=arm, offset_axis=list(axis), offset_angle_deg=angle,
                                 position_offset=list(0.01 * rng.normal(size=3)), K0=0.5,
                                 duration=4.0))
    assert result.completed, result.message
    expected = closed_form.dq_norm(result.t, math.radians(angle), 0.5, LOG)
    np.testing.assert_allclose(result["dq_norm"], expected, rtol=0, atol=1e-9)
    assert np.all(np.diff(result["V"]) <= 1e-12)
    e_p = result.vectors("e_p")
    np.testing.assert_allclose(e_p, np.outer(np.exp(-result.t), e_p[0]), rtol=0, atol=1e-9)
    assert result.health.closed_form and result.health.status == "completed"


def test_acceleration_law_with_the_log_form_is_linear_and_its_lyapunov_function():
    """Eq. 34 with e0 = φ r and K0 = k0: φ̈ + kω φ̇ + k0 φ = 0 exactly (to 1e-9 against
    acceleration_log_angle). V_log = k0 φ²/2 + ½‖Δω‖² never increases (V̇ = −Δωᵀ Kω Δω);
    eq. 37's V does increase here: it is not this law's Lyapunov function."""
    k0, kw = 0.5, 2.0
    result = simulate(continuous(arm="t3_776", law="acceleration", K0=k0, Kw=kw,
                                 offset_axis=[1.0, 2.0, 3.0], offset_angle_deg=150.0, duration=4.0))
    assert result.completed, result.message
    phi = closed_form.acceleration_log_angle(result.t, math.radians(150.0), k0, kw)
    assert phi.min() > 0.0  # overdamped from rest: no overshoot, φ is the logged angle
    np.testing.assert_allclose(result["phi"], phi, rtol=0, atol=1e-9)
    dw = result.vectors("w_WE_W") - result.vectors("w_WD_W")
    V_log = 0.5 * k0 * result["phi"] ** 2 + 0.5 * np.sum(dw * dw, axis=1)
    assert np.all(np.diff(V_log) <= 1e-12)
    assert np.diff(result["V_eq37"]).max() > 1e-4  # measured 1.7e-3 per 20 ms sample


def test_log_form_unwinds_under_continuous_and_not_under_shortest():
    """A 30° error with δη(0) < 0: under ``continuous`` φ r starts at 330° about r and the hand
    turns 330° e^(−kt) of it, the long way (as δq does); ``shortest`` turns 30°."""
    for policy, phi0 in (("continuous", 330.0), ("shortest", 30.0)):
        result = simulate(continuous(arm="free_hand", sign_policy=policy, K0=1.0, duration=3.0,
                                     flip_desired_quaternion=True, offset_angle_deg=30.0,
                                     offset_axis=[0.0, 0.0, 1.0]))
        assert result.completed, result.message
        phi = closed_form.error_angle(result.t, math.radians(phi0), 1.0, LOG)
        np.testing.assert_allclose(result["phi"], phi, rtol=0, atol=1e-9)
        travelled = an.total_rotation(an.quaternion_columns(result))
        assert travelled == pytest.approx(math.radians(phi0) - phi[-1], abs=1e-8)
        assert result.health.status == "completed"


def test_a_wrong_log_formula_is_not_called_a_success(monkeypatch):
    """Rule 2 of the health record holds the log form to φ0 e^(−kt): a slip that feeds back
    2 δq (the small-angle value of φ r) at every angle ends with a warning, not 'completed'."""
    monkeypatch.setattr(f, "log_scale", lambda deta, dq: 2.0 + 0.0 * deta)
    config = SimulationConfig(arm="free_hand", feedback="log", K0=1.0, duration=3.0,
                              offset_angle_deg=150.0, control_period=0.01)
    config.health.final_angle_tolerance_deg = 180.0  # rule 3 off: rule 2 alone must catch it
    result = simulate(config)
    assert result.completed
    assert result.health.closed_form and result.health.orientation_gap > 0.1
    assert result.health.status.startswith("completed with warnings: orientation")


# -- the three implementations -------------------------------------------------------------------


@pytest.mark.parametrize("law,joint_level", [("rate", "computed_torque"), ("acceleration", "kinematic")])
def test_log_form_fused_equals_modular(law, joint_level):
    """Both call formulas.feedback (and feedback_rate for the computed-torque rate law's
    feed-forward, k0_used for eq. 34): the same logs to 1e-9."""
    config = dict(arm="t3_776", law=law, joint_level=joint_level, feedback="log",
                  sign_policy="hybrid", flip_desired_quaternion=True, offset_angle_deg=160.0,
                  offset_axis=[0.3, 0.2, 1.0], K0=1.0, duration=1.0)
    modular = simulate(SimulationConfig(implementation="modular", **config))
    fused = simulate(SimulationConfig(implementation="fused", **config))
    assert modular.completed and fused.completed, (modular.message, fused.message)
    assert set(modular.columns) == set(fused.columns)
    for name, values in modular.columns.items():
        np.testing.assert_allclose(fused[name], values, rtol=0, atol=1e-9, err_msg=name)


@pytest.mark.parametrize("law", ["rate", "acceleration"])
def test_log_form_batch_equals_the_diagram(law):
    """The batch stepper calls the same formulas on arrays over runs: the same logs to 1e-12."""
    from qfb_drake.sweep.batch import LOG_COLUMNS, simulate_batch

    runs = [dict(offset_axis=[0.3, 0.5, 0.8], offset_angle_deg=150.0, flip_desired_quaternion=True, K0=1.0),
            dict(offset_axis=[1.0, 0.0, 0.0], offset_angle_deg=179.9, K0=0.7)]
    configs = [SimulationConfig(arm="free_hand", law=law, feedback="log", sign_policy="continuous",
                                duration=3.0, control_period=0.02, log_period=0.04, **run) for run in runs]
    batch = simulate_batch(configs)
    assert batch.completed.all()
    for j, config in enumerate(configs):
        result = simulate(config)
        assert batch.health[j].status == result.health.status
        for name in (n for n in LOG_COLUMNS if n in result.columns):
            np.testing.assert_allclose(batch.columns[name][:, j], result[name], rtol=0,
                                       atol=1e-12 * max(1.0, float(np.max(np.abs(result[name])))),
                                       err_msg=f"{name} of run {j}")


# -- Drake's DiffIK as the reference, and the experiment -----------------------------------------


def test_diffik_reference_runs_the_same_task_as_a_log_law():
    """DiffIK on the qfb task: it starts where the law starts (φ(0) = the configured angle,
    e_p(0) = the position offset) and turns about the fixed error axis (its rotation part is
    log(R_WD R_WEᵀ), the log form with the gain 1/h, scaled at the joint velocity limits), so the
    rotation travelled is exactly the error closed. Noise goes on its target only: the logged
    q_WD stays the noiseless desired orientation."""
    from qfb_drake.run.diffik import diffik_run

    config = SimulationConfig(arm="srs7", duration=1.0, offset_axis=[1.0, -1.0, 1.0],
                              offset_angle_deg=120.0, position_offset=[0.01, 0.0, 0.0], log_period=0.01)
    config.circle.speed = 0.0
    run = diffik_run(config)
    phi = an.shortest_angle(run.q_WD, run.q_WE)
    assert phi[0] == pytest.approx(math.radians(120.0), abs=1e-12)
    assert np.linalg.norm(run.p_WE[0] - run.p_WD[0]) == pytest.approx(0.01, abs=1e-12)
    assert phi[-1] < 1e-9 and np.linalg.norm(run.p_WE[-1] - run.p_WD[-1]) < 1e-9
    moving = phi > 1e-6
    axes = []
    for q_WD, q_WE in zip(run.q_WD[moving], run.q_WE[moving]):
        _, dq_W = error_pair(q_WD, q_WE)
        axes.append(np.array(dq_W) / np.linalg.norm(dq_W))
    # DiffIK integrates q by forward Euler, q + h v: the hand turns about the commanded axis to
    # O(h) per tick, so the axis drifts (measured 1.5e-3 rad over the 120°) and the travel
    # exceeds the error closed by O(h) (measured 5.6e-7 rad)
    np.testing.assert_allclose(axes, np.broadcast_to(axes[0], np.shape(axes)), rtol=0, atol=5e-3)
    assert an.total_rotation(run.q_WE) == pytest.approx(phi[0] - phi[-1], abs=1e-5)
    config.orientation_noise_deg = 1.0
    noisy = diffik_run(config)
    np.testing.assert_allclose(noisy.q_WD, run.q_WD, rtol=0, atol=1e-15)
    assert np.max(np.abs(noisy.q - run.q)) > 1e-4  # the noise did reach the integrator


def test_error_forms_experiment_short(tmp_path):
    """The experiment's short mode: its rate-law rows land where the fixed-axis closed forms
    put them, the hybrid sign never switches under 1° noise while shortest δq does, and under
    ``continuous`` δq and φ r unwind while 2δη δq and DiffIK turn the 30° short way."""
    from qfb_drake.apps.cli import _load_experiment, experiments, main

    assert main(["experiment", "error_forms", "--short", "--out", str(tmp_path), "--quiet"]) == 0
    module = _load_experiment(experiments()["error_forms"])
    for name in ("start.csv", "noise.md", "section_v.csv", "sign.csv", "error_forms.png",
                 "convergence.png", "travel.png", "index.html"):
        assert (tmp_path / name).exists(), name
    rows = {(r["table"], r["law"], r["feedback"], r.get("policy")): r for r in
            ({**r, "table": t} for t in module.TABLES for r in an.read_table(tmp_path / f"{t}.csv"))}
    for form, label, k in [(form, form.value, 0.5) for form in FORMS_ALL] + [(LOG, module.LOG_SLOW, 0.5 / math.pi)]:
        start = rows[("start", "rate", label, None)]
        # the held closed form (1 ms): exact for J = I, off by O(h²) per tick on an arm as J
        # changes within a period (measured ≤ 0.0021° here after 3 s); a slip in a form is ≥ 1°
        expected = closed_form.sampled_error_angle(3.0, math.radians(179.9), k, form, 1e-3)
        assert start["phiT_deg"] == pytest.approx(math.degrees(expected), abs=0.01), label
        # rule 2 (the closed form) finds no gap; rule 3 may say that 3 s from 179.9° is too short
        # to converge, and then that the closed form expects the same angle
        health = start["health"]
        assert health == "completed" or (health.startswith("completed with warnings: not converged")
                                         and ";" not in health and "closed form expects" in health), health
        v = rows[("section_v", "rate", form.value, None)]
        assert v["dq_10s"] == pytest.approx(v["dq_10s_ref"], rel=1e-3)
    noise = an.read_table(tmp_path / "noise.csv")
    assert all(r["switches"] == 0 for r in noise if r["policy"] == "hybrid")
    assert next(r["switches"] for r in noise if r["policy"] == "shortest" and r["feedback"] == "quaternion") > 0
    sign = {(r["law"], r["feedback"]): r["rotation_deg"] for r in an.read_table(tmp_path / "sign.csv")}
    assert sign[("rate", "quaternion")] > 30.5 and sign[("rate", "log")] > 200.0  # long way
    assert sign[("rate", "euler")] < 30.0 and sign[("diffik", "log, gain 1/h")] == pytest.approx(30.0, abs=1e-6)
