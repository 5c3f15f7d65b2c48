"""Run health (qfb_drake.run.health, the health log and fold): every rule flags a deliberately bad run and
stays quiet on the section-V run; peaks are taken per control tick; the singularity-between-
ticks detector; the record's flat rows; computed_torque_hold.

Independent references: analytic joint motion (a hand carried round the base axis turns joint 1
at exactly ω), the URDF's own numbers, Drake's plant Jacobian along the logged path, a synthetic
signal whose only spike falls between two log samples, and the ideal acceleration servos.
"""

from __future__ import annotations

import math
import re
import sqlite3
from dataclasses import replace

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from qfb_drake import SimulationConfig, simulate
from qfb_drake.core.gains import LawGains
from qfb_drake.robot.arms import ARMS, load_arm, models_dir
from qfb_drake.run.config import CircleConfig, HealthRules
from qfb_drake.robot.hand_models import PlantHand
from qfb_drake.run.health import EXIT_WARNINGS, Crossing, JacobianTick, JointLimits, RunHealth, singularity_between_ticks
from qfb_drake.core.inverse import TELEMETRY, InverseSettings
from qfb_drake.systems import FusedResolvedAcceleration
from qfb_drake.run.health_log import HealthLog
from qfb_drake.run.health_signals import HealthInputs, HealthPeaks, fold_health, health_record

T3_Q0 = np.array(ARMS["t3_776"].q0)


def t3_plant():
    plant = MultibodyPlant(0.0)
    load_arm(plant, ARMS["t3_776"].url)
    plant.Finalize()
    return plant, plant.GetFrameByName("hand"), plant.CreateDefaultContext()


def jacobian(plant, frame, context, q):
    plant.SetPositions(context, q)
    return plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame, np.zeros(3),
                                             plant.world_frame(), plant.world_frame())


def numpy_tick(J, twist_norm) -> JacobianTick:
    """det J, σ_min, σ_max straight from numpy (independent of the laws' ResolvedInverse)."""
    sigma = np.linalg.svd(J, compute_uv=False)
    return JacobianTick(float(np.linalg.det(J)), float(sigma[-1]), float(sigma[0]), float(twist_norm))


def logged_health(log: HealthLog, context, limits=None, duration=math.nan) -> RunHealth:
    """What simulate makes of a health log: one fold of everything logged, then the record."""
    inputs = HealthInputs(limits, HealthRules().min_sigma_ratio)
    peaks = fold_health(HealthPeaks.start(1, len(limits.names) if limits else 0), log.read(context), inputs)
    return health_record(peaks, 0, inputs, True, "completed", HealthRules(), duration)


def kinds(health: RunHealth) -> str:
    return " | ".join(health.warnings())


# ----------------------------------------------------------------------------- healthy run


@pytest.fixture(scope="module")
def section_v():
    return simulate(SimulationConfig(duration=3.0, implementation="fused"))


def test_section_v_run_is_healthy(section_v):
    # 3 s of the 40 s run: not converged yet, and said so with eq. 22's value beside it,
    # tan(φ/4) = tan(φ0/4) e^(−k t/2) (φ0 = 90°, k = 0.2; the 1 ms hold changes it by O(h)).
    expected = 4.0 * math.degrees(math.atan(math.tan(math.radians(90.0) / 4.0) * math.exp(-0.2 * 3.0 / 2.0)))
    full = section_v.health
    assert full.final_time == pytest.approx(3.0) and not full.converged
    assert math.degrees(full.final_angle) == pytest.approx(expected, abs=0.05)
    assert math.degrees(full.closed_form_final_angle) == pytest.approx(expected, abs=0.05)
    assert full.warnings() == [f"not converged, φ {expected:.3g}° at 3 s (allowed 5°), closed form "
                               f"expects {expected:.3g}°"]
    assert full.exit_code(strict=True) == EXIT_WARNINGS
    # Not asked to converge (a tolerance of 180°): healthy.
    h = replace(full, rules=HealthRules(final_angle_tolerance_deg=180.0))
    assert h.completed and h.warnings() == [] and h.status == "completed"
    assert h.exit_code(strict=True) == 0
    assert h.closed_form  # rate law, constant orientation, isotropic K0
    assert h.ticks == 3001  # one reading per 1 ms tick, t = 0 … 3 s
    # The per-tick peaks include every logged sample (the log is a subset of the ticks).
    ep_log = np.linalg.norm(section_v.vectors("e_p"), axis=1).max()
    v_log = np.abs(np.stack([section_v[f"v_{n}"] for n in section_v.joint_names], axis=1)).max(axis=0)
    assert h.peak_position_error >= ep_log
    assert np.all(np.array(h.peak_speeds) >= v_log)
    # The URDF's limits reached the record.
    assert h.speed_limits == (1.5, 1.5, 1.5, 3.0, 3.0, 3.0)
    assert h.effort_limits == (3000.0, 5000.0, 2500.0, 300.0, 200.0, 100.0)


# ----------------------------------------------------------------------------- each rule


def test_exploding_gain_with_a_10ms_hold_is_flagged():
    # Kp h = 2.5 > 2: the sampled position loop e_{k+1} = (1 − Kp h) e_k diverges (refused
    # before a run unless allowed). On the 7-DOF arm (no det J, so the exact law's between-ticks
    # check cannot stop it) the run completes, with the gain named first.
    config = SimulationConfig(arm="srs7", Kp=250.0, control_period=0.01, duration=1.0,
                              implementation="fused")
    with pytest.raises(ValueError, match="unstable discrete gain Kp"):
        simulate(config)
    h = simulate(replace(config, allow_unstable_gains=True)).health
    text = kinds(h)
    assert h.completed and h.status.startswith("completed with warnings: unstable discrete gain Kp")
    assert "peak ‖e_p‖" in text and "× its velocity limit" in text
    assert h.peak_speed_ratio > 1.0
    assert h.exit_code(strict=False) == 0 and h.exit_code(strict=True) == EXIT_WARNINGS


def test_joint_driven_past_its_limit():
    """The hand is carried round the base axis at ω = 1 rad/s with a constant orientation: on this
    arm (no shoulder offset, tool down) joint 1 then turns at exactly ω, q1(t) = q1(0) + ω t, and
    crosses its 150° limit at t* = (upper − q1(0))/ω."""
    plant, frame, context = t3_plant()
    plant.SetPositions(context, T3_Q0)
    p = plant.CalcRelativeTransform(context, plant.world_frame(), frame).translation()
    radius, omega, duration = math.hypot(p[0], p[1]), 1.0, 3.0
    config = SimulationConfig(
        offset_angle_deg=0.0, duration=duration, implementation="fused",
        circle=CircleConfig(centre=[0.0, 0.0, p[2]], radius=radius, normal=[0.0, 0.0, 1.0],
                            first_direction=[p[0], p[1], 0.0], speed=radius * omega))
    h = simulate(config).health
    upper = plant.GetJointByName("joint1").position_upper_limits()[0]
    t_star = (upper - T3_Q0[0]) / omega
    tick = config.control_period
    assert h.first_breach_times[0] == pytest.approx(t_star, abs=tick)
    assert h.limit_excess[0] == pytest.approx(T3_Q0[0] + omega * duration - upper, abs=omega * tick)
    assert h.limit_excess_times[0] == pytest.approx(duration)
    assert all(e == 0.0 for e in h.limit_excess[1:])
    assert "joint joint1" in kinds(h) and "past its limit" in kinds(h)
    # A margin larger than the breach silences the rule.
    assert "past its limit" not in kinds(replace(h, rules=HealthRules(joint_limit_margin=1.0)))


def test_torque_saturation_with_tiny_effort_limits(tmp_path):
    text = (models_dir() / "srs7.urdf").read_text()
    efforts = [float(x) for x in re.findall(r'effort="([0-9.]+)"', text)]
    weak = re.sub(r'effort="([0-9.]+)"', lambda m: f'effort="{0.01 * float(m.group(1)):g}"', text)
    path = tmp_path / "srs7_weak.urdf"
    path.write_text(weak)
    common = dict(q0=list(ARMS["srs7"].q0), law="acceleration", joint_level="computed_torque",
                  duration=0.3, implementation="fused")
    h = simulate(SimulationConfig(arm=str(path), **common)).health
    assert h.effort_limits == pytest.approx([0.01 * e for e in efforts])
    assert h.first_saturation_time == 0.0  # gravity alone needs more than 1 % of the effort
    assert "torque saturated" in kinds(h)
    # The plant clamps the applied torque, so the hand sags off its path: also flagged.
    assert "peak ‖e_p‖" in kinds(h)
    strong = simulate(SimulationConfig(arm="srs7", **common)).health
    assert strong.peak_torque_ratio < 1.0 and "torque" not in kinds(strong)
    assert math.isnan(strong.first_saturation_time)


def test_orientation_rules_and_their_thresholds(section_v):
    h = section_v.health
    # The 1 ms hold departs from eq. 22's continuous closed form by O(h): measured, not zero.
    assert 0.0 < h.orientation_gap < 1e-3
    assert "off the closed form" in kinds(replace(h, rules=HealthRules(max_orientation_gap=h.orientation_gap / 2)))
    # Without a closed form (acceleration law) the final angle is judged the same: 1 s is too
    # short, and no closed-form value is offered.
    acc = simulate(SimulationConfig(law="acceleration", duration=1.0, implementation="fused")).health
    assert not acc.closed_form and math.isnan(acc.orientation_gap)
    assert "not converged" in kinds(acc) and "closed form expects" not in kinds(acc)
    assert "not converged" not in kinds(replace(acc, rules=HealthRules(final_angle_tolerance_deg=180.0)))


def test_singular_start_stops_at_zero_with_its_message():
    result = simulate(SimulationConfig(q0=[0.0] * 6, duration=1.0))
    h = result.health
    assert not h.completed and h.status.startswith("stopped at t = 0 s: hand Jacobian is singular")
    assert h.exit_code() == 1 and h.exit_code(strict=True) == 1
    assert "stopped at t = 0 s" in h.summary_line()


# ----------------------------------------------------------------------------- per tick


def test_a_spike_between_log_samples_is_caught_by_the_monitor_not_the_log():
    """e_p is 1 m for one millisecond (t ∈ [12.5, 13.5) ms), zero otherwise; the log samples every
    10 ms, the monitor every 1 ms."""
    builder = DiagramBuilder()
    spike = PiecewisePolynomial.ZeroOrderHold(
        [0.0, 0.0125, 0.0135, 1.0], np.array([[0.0, 1.0, 0.0, 0.0]] * 1 + [[0.0] * 4] * 2))
    e_p = builder.AddSystem(TrajectorySource(spike))
    phi = builder.AddSystem(ConstantVectorSource([0.0]))
    log = builder.AddSystem(VectorLogSink(3, 0.01))
    builder.Connect(e_p.get_output_port(), log.get_input_port())
    telemetry = builder.AddSystem(ConstantVectorSource(np.zeros(len(TELEMETRY))))
    health_log = HealthLog(builder, 1e-3, [e_p.get_output_port(), phi.get_output_port(),
                                           telemetry.get_output_port()])
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.1)
    context = simulator.get_context()
    assert np.max(np.abs(log.FindLog(context).data())) == 0.0
    h = logged_health(health_log, context, duration=0.1)
    assert h.peak_position_error == 1.0 and h.peak_position_error_time == pytest.approx(0.013)
    assert "peak ‖e_p‖ 1 m" in kinds(h)


# ----------------------------------------------------------------------------- singularity


def test_crossing_detector_on_jacobians_either_side_of_the_wrist_singularity():
    """J at q5 = π ± 0.05 (axes 4, 5, 6 coplanar at π): det J has opposite signs, σ is not small."""
    plant, frame, context = t3_plant()
    q = T3_Q0.copy()
    ticks = {}
    for d in (-0.05, -0.04, 0.05):
        q[4] = math.pi + d
        ticks[d] = numpy_tick(jacobian(plant, frame, context, q), 1.0)
    assert ticks[-0.05].det * ticks[0.05].det < 0.0
    assert min(ticks[-0.05].sigma_ratio, ticks[0.05].sigma_ratio) > 1e-3
    assert singularity_between_ticks(ticks[-0.05], ticks[0.05], 1e-3) == Crossing(True, False)
    assert not singularity_between_ticks(ticks[-0.05], ticks[-0.04], 1e-3)  # same side
    # σ already small at one tick: that is the conditioning rule's case, not a step over.
    assert not singularity_between_ticks(ticks[-0.05], ticks[0.05], 1.0).det_sign_change
    assert not singularity_between_ticks(None, ticks[0.05], 1e-3)
    # Rate jump: ‖θ̇‖ ≤ ‖V‖/σ_min(J) for θ̇ = J⁻¹V; 10× that bound of the previous tick fires.
    bound = 1.0 / ticks[-0.05].sigma_min
    assert not singularity_between_ticks(ticks[-0.05], ticks[-0.04], 1e-3, 0.9 * bound)
    assert singularity_between_ticks(ticks[-0.05], ticks[-0.04], 1e-3, 11.0 * bound).rate_jump


def test_monitor_counts_a_wrist_flip_stepped_over_between_1ms_ticks():
    """The T3's joint 5 sweeps through π at 100 rad/s, 0.1 rad per 1 ms tick, the ticks falling at
    π ± 0.05, ± 0.15, ...: one sign change of det J, between the ticks at 2 and 3 ms, with σ
    ratio above the threshold at both (the plant's own det J and numpy's SVD say so). The monitor
    has no J input: σ and det come from the law's ``inverse_telemetry`` (a fused acceleration law,
    damped so that it passes through, on the swept state)."""
    plant, frame, context = t3_plant()
    times = np.array([0.0, 0.006])
    q_start, q_end = T3_Q0.copy(), T3_Q0.copy()
    q_start[4], q_end[4] = math.pi - 0.25, math.pi + 0.35
    v = np.zeros(6)
    v[4] = 100.0
    states = np.stack([np.concatenate((q_start, v)), np.concatenate((q_end, v))], axis=1)
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, states)))
    law = builder.AddSystem(FusedResolvedAcceleration(
        PlantHand(plant, frame), LawGains.make(scalar_K0=True), update_period=1e-3,
        inverse=InverseSettings(damped=True), path=lambda t: (np.zeros(3), np.zeros(3), np.zeros(3)),
        q_WD=[1.0, 0.0, 0.0, 0.0]))
    builder.Connect(source.get_output_port(), law.GetInputPort("estimated_state"))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    phi = builder.AddSystem(ConstantVectorSource([0.0]))
    health_log = HealthLog(
        builder, 1e-3, [zero.get_output_port(), phi.get_output_port(),
                        law.GetOutputPort("inverse_telemetry")],
        estimated_state=source.get_output_port(), num_positions=6)
    assert health_log.logger.get_input_port().size() == 3 + 1 + 12 + len(TELEMETRY)  # no J
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.0055)
    h = logged_health(health_log, simulator.get_context(), JointLimits.from_plant(plant), 0.0055)
    ticks, telemetry = [], []
    law_context = law.CreateDefaultContext()
    for k in range(6):  # what the monitor saw, recomputed from the plant
        q = T3_Q0.copy()
        q[4] = math.pi - 0.25 + 0.1 * k
        J = jacobian(plant, frame, context, q)
        ticks.append(numpy_tick(J, np.linalg.norm(J @ v)))
        law.GetInputPort("estimated_state").FixValue(law_context, np.concatenate((q, v)))
        telemetry.append(dict(zip(TELEMETRY, law.GetOutputPort("inverse_telemetry").Eval(law_context))))
    for tick, tel in zip(ticks, telemetry):  # the law's telemetry is the plant's J, numpy's SVD
        assert tel["det_sign"] == np.sign(tick.det)
        assert tel["sigma_min"] == pytest.approx(tick.sigma_min, rel=1e-9)
        assert tel["sigma_max"] == pytest.approx(tick.sigma_max, rel=1e-9)
        assert tel["twist_norm"] == pytest.approx(tick.twist_norm, rel=1e-12)
        assert tel["row_space_speed"] == pytest.approx(100.0, rel=1e-9)  # ‖θ̇‖ for n = 6
    flips = [k for k in range(1, 6) if ticks[k - 1].det * ticks[k].det < 0.0
             and min(ticks[k - 1].sigma_ratio, ticks[k].sigma_ratio) >= 1e-3]
    assert flips == [3] and h.ticks == 6
    assert h.det_sign_changes == 1 and h.first_det_sign_change_time == pytest.approx(0.003)
    assert h.rate_jumps == 0  # 100 rad/s is far below 10 ‖J v‖/σ_min here
    assert h.worst_sigma_ratio == pytest.approx(min(t.sigma_ratio for t in ticks), rel=1e-9)
    assert "singularity stepped over" in kinds(h) and h.exit_code(strict=True) == EXIT_WARNINGS


def test_exact_inverse_stops_where_1ms_ticks_step_over_the_t3_wrist_singularity():
    """The experiments/singularity.py case (joint 5 through π at ~6.3 s): the exact law's own
    between-ticks check stops the run; the record says where, and how the arm was going."""
    config = SimulationConfig(offset_axis=[0.0, -1.0, 0.0], offset_angle_deg=140.0, duration=7.0,
                              implementation="fused")
    h = simulate(config).health
    assert not h.completed and h.exit_code() == 1
    assert h.status.startswith("stopped at t = 6.3") and "det J changed sign" in h.status
    assert h.worst_sigma_ratio < 0.05  # the wrist was near π at the last ticks


# ----------------------------------------------------------------------------- record


def test_record_round_trips_through_an_sqlite_row(section_v):
    h = replace(section_v.health, loading_warnings=("skipped 3 STL collision meshes",))
    row = h.to_dict()
    assert all(isinstance(v, (int, float, str, bool)) for v in row.values())
    db = sqlite3.connect(":memory:")
    db.execute(f"CREATE TABLE runs ({', '.join(row)})")
    db.execute(f"INSERT INTO runs VALUES ({', '.join('?' * len(row))})", list(row.values()))
    cursor = db.execute("SELECT * FROM runs")
    back = RunHealth.from_dict(dict(zip([d[0] for d in cursor.description], cursor.fetchone())))
    a, b = h.to_dict(), back.to_dict()
    assert a.keys() == b.keys()
    for key in a:  # NaN (stored by SQLite as NULL) comes back as NaN
        same = a[key] == b[key] or (isinstance(a[key], float) and math.isnan(a[key]) and math.isnan(b[key]))
        assert same, key
    assert back.status == h.status and back.loading_warnings == h.loading_warnings
    with pytest.raises(ValueError, match="unknown column 'nonsense'"):
        RunHealth.from_dict({**row, "nonsense": 1})


def test_joint_limits_from_the_plant():
    plant, _, _ = t3_plant()
    limits = JointLimits.from_plant(plant)
    assert limits.names == tuple(f"joint{i}" for i in range(1, 7))
    assert list(limits.continuous) == [False] * 3 + [True] * 3  # the wrist rolls are continuous
    assert limits.velocity_upper.tolist() == [1.5, 1.5, 1.5, 3.0, 3.0, 3.0]


# ----------------------------------------------------------------------------- computed torque


def test_acceleration_hold_is_the_ideal_acceleration_servo():
    """Holding θ̈_C and running the inverse dynamics on the current state makes the plant
    accelerate exactly as commanded between ticks: the run equals the same law on ideal
    acceleration servos (a double integrator with θ̈_C held) to the integrator's accuracy; the
    torque hold does not (gravity changes the torque needed within a tick)."""
    common = dict(arm="srs7", law="acceleration", K0=0.4, duration=0.5, implementation="fused",
                  log_period=0.05)
    ideal = simulate(SimulationConfig(joint_level="kinematic", **common))
    runs = {hold: simulate(SimulationConfig(joint_level="computed_torque", computed_torque_hold=hold,
                                            **common)) for hold in ("acceleration", "torque")}
    q_ideal = ideal.joint_positions()
    gap = {hold: np.abs(r.joint_positions() - q_ideal).max() for hold, r in runs.items()}
    assert gap["acceleration"] < 1e-6  # integrator accuracy 1e-8 per step, over 500 ticks
    assert gap["torque"] > 100 * gap["acceleration"]


def test_integrator_rule_and_loading_warnings_on_a_record(section_v):
    """Rule 9 on the record's integrator statistics (no shipped case makes RK3 fail a substep);
    model-loading warnings are listed, not counted as rule breaches."""
    h = section_v.health
    assert h.integrator_steps >= h.ticks - 1 and h.integrator_substep_failures == 0
    assert "integrator trouble: 2 failed substeps" in kinds(replace(h, integrator_substep_failures=2))
    assert "integrator trouble" in kinds(replace(h, integrator_smallest_step=1e-12))
    noted = replace(h, loading_warnings=("locked joint finger_joint at 0",),
                    rules=HealthRules(final_angle_tolerance_deg=180.0))  # 3 s: not converged
    assert noted.warnings() == [] and "1 model-loading warning(s)" in noted.summary_line()


def test_the_cli_reports_warnings_and_strict_makes_them_an_exit_code(tmp_path, capsys):
    """The joint-limit run above from the command line: 'completed with warnings: …', the
    warning listed, exit 0; with --strict exit 3; run.yaml carries the record."""
    import yaml

    from qfb_drake.apps.cli import main

    plant, frame, context = t3_plant()
    plant.SetPositions(context, T3_Q0)
    p = plant.CalcRelativeTransform(context, plant.world_frame(), frame).translation()
    radius = math.hypot(p[0], p[1])
    flags = ["--offset-angle", "0", "--duration", "3", "--no-replay", "--quiet",
             "--set", f"circle.centre=[0.0, 0.0, {p[2]}]", "--set", f"circle.radius={radius}",
             "--set", "circle.normal=[0.0, 0.0, 1.0]", "--set", f"circle.first_direction=[{p[0]}, {p[1]}, 0.0]",
             "--set", f"circle.speed={radius}"]
    assert main(["--out", str(tmp_path / "a")] + flags) == 0
    out = capsys.readouterr().out
    assert out.startswith("completed with warnings: ") and "past its limit" in out
    assert main(["--out", str(tmp_path / "b"), "--strict"] + flags) == 3
    record = yaml.safe_load((tmp_path / "b" / "run.yaml").read_text())["health"]
    assert record["status"].startswith("completed with warnings") and record["limit_excess"] != "[]"


def test_a_hand_that_ends_off_its_path_is_flagged():
    """Eq. 21: e_p(T) = e^(−Kp T) e_p(0). From 0.2 m with Kp = 0.1 for 2 s the hand ends
    0.2 e^(−0.2) = 0.164 m off its path: no peak above the start, but not a success."""
    h = simulate(SimulationConfig(position_offset=[0.2, 0.0, 0.0], Kp=0.1, duration=2.0)).health
    assert h.final_position_error == pytest.approx(0.2 * math.exp(-0.2), rel=1e-3)
    assert any("ends 0.164 m off its path" in w for w in h.warnings())
    assert not any("peak ‖e_p‖" in w for w in h.warnings())
    healthy = simulate(SimulationConfig(position_offset=[0.2, 0.0, 0.0], Kp=1.0, duration=8.0,
                                        offset_angle_deg=0.0)).health
    assert healthy.final_position_error < 0.01 and healthy.status == "completed"


def test_the_closed_form_gap_is_taken_against_the_sampled_solution_under_a_hold():
    """The free hand at 10 ms with K0 = 5 (Euler form, 170°) follows the sampled recursion
    φ_(j+1) = φ_j − h K0 sin φ_j to rounding, while the continuous closed form is 4e-2 rad
    away: a correct run must not be flagged for the hold."""
    from qfb_drake.core import closed_form

    config = SimulationConfig(arm="free_hand", K0=5.0, control_period=0.01, duration=10.0,
                              feedback="euler", offset_angle_deg=170.0)
    result = simulate(config)
    assert result.health.status == "completed", result.health.warnings()
    assert result.health.orientation_gap < 1e-12
    continuous = closed_form.error_angle(result.t, math.radians(170.0), 5.0, "euler")
    assert np.max(np.abs(result["phi"] - continuous)) > 1e-2  # what the old reference flagged


def test_the_fold_catches_a_rate_jump_and_a_det_flip_across_chunk_boundaries():
    """Synthetic ticks of two 7-joint runs (so the rate-jump rule must read the row-space speed,
    not ‖J θ̇‖), folded at once and in chunks of 1, 2 and 3 ticks (the batch folds in chunks):
    run 0's row-space speed at tick 3 is 200 > 10 ‖V‖/σ_min(tick 2) = 100 — one rate jump at
    t[3]; run 1's det J flips between ticks 2 and 3 with both σ ratios above 1e-3 — one flip at
    t[3]; run 0's worst σ ratio is at tick 4; run 0's joint 2 is past its limit at ticks 1–3, most
    at tick 2. The counts, first times, worst ratio and largest excess and their times must be
    those of the ticks, whatever the chunking."""
    from qfb_drake.run.health_signals import TickSignals

    k, n = 6, 7
    t = np.arange(k) * 1e-3
    tel = np.zeros((k, 2, len(TELEMETRY)))
    col = {name: i for i, name in enumerate(TELEMETRY)}
    tel[..., col["sigma_max"]] = 1.0
    tel[..., col["sigma_min"]] = 0.1
    tel[4, 0, col["sigma_min"]] = 0.05  # run 0's worst ratio, 0.05 at t[4]
    tel[..., col["twist_norm"]] = 1.0
    tel[..., col["row_space_speed"]] = 5.0
    tel[3, 0, col["row_space_speed"]] = 200.0  # the jump: ‖J θ̇‖ stays 1
    tel[..., col["det_sign"]] = 1.0
    tel[3:, 1, col["det_sign"]] = -1.0  # run 1 steps over a singular pose between t[2] and t[3]
    q = np.zeros((k, 2, n))
    q[1:5, 0, 2] = [1.1, 1.3, 1.2, 0.5]  # run 0's joint 2 past its 1 rad limit, most at t[2]
    v = np.full((k, 2, n), 0.1)
    inf, one = np.full(n, np.inf), np.ones(n)
    limits = JointLimits(tuple(f"j{i}" for i in range(n)), tuple(range(n)), -one, one, -inf, inf, inf)
    inputs = HealthInputs(limits=limits, small_ratio=1e-3)
    rules = HealthRules()

    def folded(sizes):
        peaks, start = HealthPeaks.start(2, n), 0
        for size in sizes:
            rows = slice(start, start + size)
            peaks = fold_health(peaks, TickSignals(t[rows], np.zeros((size, 2, 3)), np.zeros((size, 2)),
                                                   q[rows], v[rows], tel[rows]), inputs)
            start += size
        return [health_record(peaks, j, inputs, True, "", rules, t[-1]) for j in (0, 1)]

    for sizes in ([6], [1, 2, 3], [3, 3], [1] * 6, [2, 1, 3]):
        jump, flip = folded(sizes)
        assert (jump.rate_jumps, jump.first_rate_jump_time, jump.det_sign_changes) == (1, t[3], 0), sizes
        assert (flip.rate_jumps, flip.det_sign_changes, flip.first_det_sign_change_time) == (0, 1, t[3]), sizes
        assert (jump.worst_sigma_ratio, jump.worst_sigma_time) == (0.05, t[4]), sizes
        assert (flip.worst_sigma_ratio, flip.worst_sigma_time) == (0.1, t[0]), sizes
        assert jump.limit_excess[2] == pytest.approx(0.3) and jump.limit_excess_times[2] == t[2], sizes
        assert jump.first_breach_times[2] == t[1] and max(flip.limit_excess) == 0.0, sizes
        assert "joint-rate jump beyond 10 ‖V‖/σ_min 1×, first at t = 0.003 s" in kinds(jump)
        assert "singularity stepped over between ticks 1×" in kinds(flip)


@pytest.mark.parametrize("final_deg, converged", [(7.0, False), (4.0, True)])
def test_the_convergence_rule_at_its_threshold(final_deg, converged):
    """Rule 3 on a free-hand rate run (continuous control) whose duration eq. 22 puts φ(T) at
    7° or at 4° against the 5° tolerance: 7° is a warning, 4° is not (runs that end far from
    the threshold cannot tell a rule off by a factor)."""
    from qfb_drake.core import closed_form
    from qfb_drake.core.choices import FeedbackForm

    duration = closed_form.travel_time(math.radians(60.0), math.radians(final_deg), 1.0, FeedbackForm.QUATERNION)
    config = SimulationConfig(arm="free_hand", offset_angle_deg=60.0, K0=1.0, control_period=0.0,
                              duration=duration, log_period=duration / 50)
    h = simulate(config).health
    assert math.degrees(h.final_angle) == pytest.approx(final_deg, abs=1e-3)
    assert h.converged is converged
    assert ("not converged" in kinds(h)) is not converged
