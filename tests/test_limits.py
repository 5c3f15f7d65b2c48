"""Joint limits kept by the laws (issue 17), checked on the runs' logs at the control rate.

Every run logs at its control period, so each row is one control tick: the state before the
tick's update (what the law read) and, one row later, the command held over the tick. Over
random tasks, gains and start poses (one joint started next to a bound) on every shipped arm
and a vendor-style arm with tight ranges, with tight velocity (and acceleration) limits: no
joint is ever past its kept range, its velocity or its acceleration limit, and the rate law's
hand twist is α times eq. 20's bracket, computed independently from the log and Drake's
Jacobian at the logged q. The laws' systems are checked alone at random states near the
limits (modular = fused, the hand's direction kept by α), and with no limit active the logs
equal those of the unlimited laws to 1e-12.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from qfb_drake import SimulationConfig, simulate
from qfb_drake.core import limits as L
from qfb_drake.robot.arms import ARMS, load_arm
from qfb_drake.run.config import CircleConfig, JointLimitsConfig
from qfb_drake.run.diagram import build_diagram
from qfb_drake.run.health import JointLimits

H = 1e-3
TOL = 1e-9  # rounding of one held step (the limits hold to ~1e-15)

# A vendor-style 6-DOF arm (PUMA-like, spherical wrist, real inertias) with tight ranges:
# ±0.45 rad about its start pose, velocity limits of 0.6 rad/s.
VENDOR_Q0 = (0.3, 0.6, 1.2, 0.4, 0.9, -0.3)
VENDOR_CHAIN = (("0 0 0.4", "0 0 1"), ("0 0 0.1", "0 1 0"), ("0 0 0.45", "0 1 0"),
                ("0 0 0.4", "0 0 1"), ("0 0 0.05", "0 1 0"), ("0 0 0.05", "0 0 1"))


def vendor_urdf() -> str:
    def link(name, mass=4.0, length=0.3):
        i = mass * (3 * 0.05 ** 2 + length ** 2) / 12
        return (f'<link name="{name}"><inertial><origin xyz="0 0 {length / 2}"/><mass value="{mass}"/>'
                f'<inertia ixx="{i:.6g}" iyy="{i:.6g}" izz="{mass * 0.05 ** 2 / 2:.6g}" ixy="0" ixz="0" '
                'iyz="0"/></inertial></link>')

    parts = ['<robot name="tight_arm">', link("base_link", 20.0, 0.4)]
    for k, ((xyz, axis), q) in enumerate(zip(VENDOR_CHAIN, VENDOR_Q0), start=1):
        parent = "base_link" if k == 1 else f"link{k - 1}"
        parts += [link(f"link{k}"), (
            f'<joint name="joint{k}" type="revolute"><parent link="{parent}"/><child link="link{k}"/>'
            f'<origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="{q - 0.45}" upper="{q + 0.45}" '
            'effort="150" velocity="0.6"/></joint>')]
    parts += ['<link name="tool0"/><joint name="tool0_joint" type="fixed"><parent link="link6"/>'
              '<child link="tool0"/><origin xyz="0 0 0.1"/></joint>', "</robot>"]
    return "\n".join(parts)


@pytest.fixture(scope="module")
def vendor_arm(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("tight_arm") / "tight_arm.urdf"
    path.write_text(vendor_urdf())
    return str(path)


@functools.lru_cache(maxsize=None)
def arm_model(arm: str, ee_frame: str):
    """(plant, hand frame, JointLimits) of an arm, loaded as the diagram loads it."""
    plant = MultibodyPlant(0.0)
    loaded = load_arm(plant, arm, SimulationConfig(arm=arm, ee_frame=ee_frame))
    plant.Finalize()
    return plant, plant.GetFrameByName(loaded.ee_frame, loaded.model), JointLimits.from_plant(plant)


def arm_setup(name: str, vendor: str):
    if name == "vendor":
        return vendor, "tool0", VENDOR_Q0
    return name, "hand", ARMS[name].q0


def random_config(name: str, vendor: str, law: str, seed: int) -> SimulationConfig:
    """A random task (error axis and angle, circle speed), gains and start pose with one
    bounded joint 0–0.03 rad inside a bound of its kept range, and tight limits."""
    rng = np.random.default_rng(seed)
    arm, ee, q_start = arm_setup(name, vendor)
    *_, limits = arm_model(arm, ee)
    margin = 0.02
    lo, hi = limits.position_lower + margin, limits.position_upper - margin
    q0 = np.clip(np.asarray(q_start) + rng.normal(0.0, 0.1, len(q_start)), lo + 1e-3, hi - 1e-3)
    j = rng.choice(np.flatnonzero(np.isfinite(lo)))
    q0[j] = hi[j] - rng.uniform(0, 0.03) if rng.random() < 0.5 else lo[j] + rng.uniform(0, 0.03)
    rate = law == "rate"
    gains = dict(K0=rng.uniform(0.5, 3.0), Kp=rng.uniform(0.5, 3.0)) if rate else dict(
        K0=rng.uniform(1.0, 6.0), Kp=rng.uniform(1.0, 6.0), Kv=rng.uniform(2.0, 5.0), Kw=rng.uniform(2.0, 5.0))
    spec = JointLimitsConfig(enabled=True, velocity=[rng.uniform(0.2, 0.5)], position_margin=margin,
                             acceleration=[] if rate else [rng.uniform(1.0, 4.0)])
    return SimulationConfig(
        arm=arm, ee_frame=ee if name == "vendor" else None, q0=list(q0), law=law,
        offset_axis=list(rng.normal(size=3)), offset_angle_deg=rng.uniform(30.0, 170.0),
        position_offset=list(0.02 * rng.normal(size=3)), inverse="damped", duration=1.5,
        control_period=H, log_period=H, limits=spec, **gains,
        circle=CircleConfig(radius=0.1, speed=rng.uniform(0.05, 0.3)))


def joint_states(result):
    q = result.joint_positions()
    v = np.stack([result[f"v_{n}"] for n in result.joint_names], axis=1)
    return q, v


def assert_limits_kept(result, limits: JointLimits):
    config = result.config
    q, v = joint_states(result)
    assert np.allclose(np.diff(result.t), H, rtol=0, atol=1e-12)  # one row per control tick
    m = config.limits.position_margin
    assert np.all(q >= limits.position_lower + m - TOL), "a joint went below its range"
    assert np.all(q <= limits.position_upper - m + TOL), "a joint went above its range"
    assert np.all(np.abs(v) <= config.limits.velocity[0] * (1 + TOL)), "a joint went too fast"
    if config.law == "acceleration":
        a = np.diff(v, axis=0) / H  # the held θ̈ of each tick
        assert np.all(np.abs(a) <= config.limits.acceleration[0] * (1 + TOL) + TOL), "too large θ̈"


def assert_rate_direction(result, plant, frame_E) -> int:
    """J(q_k) θ̇_C,k = α_k [ω_d − K0 e0 ; ṗ_d − Kp e_p]_k on the rows the inverse was undamped,
    from the log alone (θ̇_C of tick k is logged at row k + 1); returns how many rows had α < 1."""
    config = result.config
    q, v = joint_states(result)
    e0, e_p = result.vectors("e0_W"), result.vectors("e_p")
    V_d = np.hstack((result.vectors("w_WD_W"), result.vectors("v_WD_W")))
    V = V_d - np.hstack((float(config.K0) * e0, float(config.Kp) * e_p))
    context = plant.CreateDefaultContext()
    scaled = 0
    for k in np.flatnonzero(result["damping"][:-1] == 0.0):
        plant.SetPositions(context, q[k])
        J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, frame_E, np.zeros(3),
                                              plant.world_frame(), plant.world_frame())
        alpha = result["limit_scale"][k]
        np.testing.assert_allclose(J @ v[k + 1], alpha * V[k], rtol=0, atol=1e-9 * (1 + np.abs(V[k]).max()))
        scaled += alpha < 1.0
    return scaled


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("law", ["rate", "acceleration"])
@pytest.mark.parametrize("name", ["t3_776", "t3_776_offset", "srs7", "vendor"])
def test_random_runs_never_pass_a_limit(name, law, seed, vendor_arm):
    config = random_config(name, vendor_arm, law, seed + 10 * len(name))
    result = simulate(config)
    plant, frame_E, limits = arm_model(config.arm, config.ee_frame or "hand")
    assert len(result.t) > 10, result.message
    assert result["limit_scale"].min() < 1.0, "the limits never acted: the check would be vacuous"
    assert_limits_kept(result, limits)
    health = result.health
    assert health.limits_enforced and health.worst_limit_excess <= config.limits.position_margin
    if law == "rate":
        assert assert_rate_direction(result, plant, frame_E) > 0


def test_a_six_joint_arm_is_held_at_its_limit_and_the_run_says_so():
    """t3_776 (n = 6, no null space), joint2 started 0.05 rad below its upper limit with a task
    that drives it up: without limits it passes the limit by 0.15 rad; with them it stops there,
    and the record names the joint, the bound and the time."""
    q0 = list(ARMS["t3_776"].q0)
    q0[1] = 1.70
    common = dict(arm="t3_776", q0=q0, K0=1.0, offset_angle_deg=60.0, duration=1.5,
                  log_period=H, inverse="damped")
    free = simulate(SimulationConfig(**common))
    assert free.health.worst_limit_excess > 0.05  # the task does drive it past
    held = simulate(SimulationConfig(**common, limits=JointLimitsConfig(enabled=True)))
    *_, limits = arm_model("t3_776", "hand")
    assert held.completed
    assert held.joint_positions()[:, 1].max() <= limits.position_upper[1] + TOL
    h = held.health
    assert h.limit_hold_joint == "joint2" and h.limit_hold_bound == "upper position"
    assert h.limit_hold_ticks > 100 and 0.2 < h.first_limit_hold_time < 1.0
    assert h.limit_stop.startswith("held at joint joint2's upper position limit")
    assert any(w.startswith(h.limit_stop) for w in h.warnings())
    assert h.worst_limit_excess == 0.0 or h.worst_limit_excess < TOL


def test_a_redundant_arm_steers_away_through_the_null_space():
    """srs7, joint1 started inside its steering zone and driven toward its limit by the task:
    the null space (the elbow's swivel) turns it back, while the hand follows as without limits
    (α = 1 throughout)."""
    q0 = list(ARMS["srs7"].q0)
    q0[0] = 2.85  # upper limit 2.967: inside the 0.2 rad zone
    common = dict(arm="srs7", q0=q0, duration=1.0, log_period=H)
    free = simulate(SimulationConfig(**common))
    steered = simulate(SimulationConfig(**common, limits=JointLimitsConfig(enabled=True)))
    assert steered["limit_steering"][0] > 0.0 and np.all(steered["limit_scale"] == 1.0)
    q1, q1_free = steered.joint_positions()[:, 0], free.joint_positions()[:, 0]
    assert q1_free[-1] > q1_free[0] + 0.04  # the task drives it up ...
    assert q1[-1] < q1[0] - 0.02  # ... the steering turns it down
    # the hand is not disturbed: null-space motion only (the held steps differ at O(h²))
    np.testing.assert_allclose(steered.vectors("e_p"), free.vectors("e_p"), rtol=0, atol=1e-5)
    np.testing.assert_allclose(steered["phi"], free["phi"], rtol=0, atol=1e-5)


@pytest.mark.parametrize("arm,law,joint_level,implementation", [
    ("t3_776", "rate", "kinematic", "fused"), ("t3_776", "rate", "kinematic", "modular"),
    ("srs7", "acceleration", "kinematic", "fused"), ("srs7", "acceleration", "kinematic", "modular"),
    ("srs7", "rate", "computed_torque", "fused"),
])
def test_with_no_limit_active_the_logs_are_unchanged(arm, law, joint_level, implementation):
    common = dict(arm=arm, law=law, joint_level=joint_level, implementation=implementation,
                  duration=2.0)
    plain = simulate(SimulationConfig(**common))
    limited = simulate(SimulationConfig(**common, limits=JointLimitsConfig(enabled=True)))
    assert np.all(limited["limit_scale"] == 1.0) and np.all(limited["limit_steering"] == 0.0)
    assert set(plain.columns) <= set(limited.columns)
    for name, values in plain.columns.items():
        np.testing.assert_allclose(limited[name], values, rtol=0, atol=1e-12, err_msg=name)
    assert limited.health.limits_enforced and limited.health.limited_fraction == 0.0
    assert not limited.health.limit_stop


def set_joint_state(built, context, q, v):
    servo = built.servo
    if built.config.law == "rate":
        servo.set_integral_value(servo.GetMyMutableContextFromRoot(context), q)
    else:
        servo.GetMyMutableContextFromRoot(context).SetContinuousState(np.concatenate((q, v)))


@pytest.mark.parametrize("law", ["rate", "acceleration"])
@pytest.mark.parametrize("arm", ["t3_776", "srs7"])
def test_the_law_systems_keep_the_direction_and_agree(arm, law):
    """At random states next to the limits: the modular and fused laws give the same command
    and telemetry, and the hand's command keeps its direction: J θ̇_C = α V (rate), J θ̈_C +
    J̇θ̇ = α A when the joints need not brake (acceleration)."""
    spec = JointLimitsConfig(enabled=True, velocity=[0.3], acceleration=[2.0] if law == "acceleration" else [])
    built = {impl: build_diagram(SimulationConfig(arm=arm, law=law, implementation=impl, K0=2.0,
                                                  offset_angle_deg=120.0, limits=spec, inverse="damped"))
             for impl in ("modular", "fused")}
    contexts = {impl: b.diagram.CreateDefaultContext() for impl, b in built.items()}
    bounds = built["fused"].joint_bounds
    rng = np.random.default_rng(len(arm) + len(law))
    checked = 0
    for _ in range(40):
        q = np.clip(np.asarray(ARMS[arm].q0) + rng.normal(0, 0.3, len(ARMS[arm].q0)),
                    bounds.position_lower + 1e-3, bounds.position_upper - 1e-3)
        j = rng.integers(len(q))
        if np.isfinite(bounds.position_upper[j]):
            q[j] = bounds.position_upper[j] - rng.uniform(0, 0.01)
        v_lo, v_hi = L.velocity_bounds(q, bounds)
        v = v_lo + (v_hi - v_lo) * rng.uniform(size=len(q))
        out = {}
        for impl, b in built.items():
            set_joint_state(b, contexts[impl], q, v)
            law_context = b.law.GetMyContextFromRoot(contexts[impl])
            command = "velocity_command" if law == "rate" else "desired_acceleration"
            out[impl] = (b.law.GetOutputPort(command).Eval(law_context),
                         b.law.GetOutputPort("limit_telemetry").Eval(law_context))
        np.testing.assert_allclose(out["fused"][0], out["modular"][0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(out["fused"][1], out["modular"][1], rtol=0, atol=1e-10)
        b = built["modular"]
        law_context = b.law.GetMyContextFromRoot(contexts["modular"])
        kinematics = b.kinematics.GetMyContextFromRoot(contexts["modular"])
        J = b.kinematics.GetOutputPort("Jv_V_WE_W").Eval(kinematics)
        if b.law.GetOutputPort("inverse_telemetry").Eval(law_context)[2] > 0.0:
            continue  # damped: J J⁺ ≠ I, the direction holds only for the exact inverse
        command, (alpha, beta, *_) = out["modular"]
        if law == "rate":
            np.testing.assert_allclose(J @ command, alpha * b.law.commanded_twist(law_context), atol=1e-9)
        elif beta == 1.0:
            AsBias = b.kinematics.GetOutputPort("AsBias_WE_W").Eval(kinematics)
            np.testing.assert_allclose(J @ command + AsBias, alpha * b.law.commanded_acceleration(law_context),
                                       atol=1e-9 * (1 + np.abs(J @ command).max()))
        checked += alpha < 1.0
    assert checked > 3  # scaling was active at several of the states checked


@pytest.mark.parametrize("fields,message", [
    (dict(arm="free_hand"), "free hand has no joints"),
    (dict(control_period=0.0), "control_period > 0"),
    (dict(limits_acceleration=[2.0]), "acceleration limits apply to the acceleration law"),
    (dict(limits_torque=[10.0]), "torque limits apply under computed torque"),
    (dict(limits_velocity=[0.1, 0.2]), "has 2 entries; give one for every joint or one per joint"),
    (dict(limits_position_margin=2.0), "leaves no range for joint joint2"),
    (dict(q0=[0.0, 1.8, 0.0, 0.0, 0.0, 0.0]), "joint joint2 starts at 1.8 rad, outside"),
])
def test_bad_limits_are_refused_before_the_run(fields, message):
    limits = {k[len("limits_"):]: fields.pop(k) for k in list(fields) if k.startswith("limits_")}
    config = SimulationConfig(**fields, limits=JointLimitsConfig(enabled=True, **limits))
    with pytest.raises(ValueError, match=message):
        build_diagram(config)


def test_torque_saturation_is_applied_and_recorded():
    """Computed torque under gravity with a 60 N·m limit on every joint: the torque reaching
    the plant is saturated (the saturation system's output) and the record gives the fraction
    of ticks past it and the peak commanded torque."""
    config = SimulationConfig(arm="t3_776", law="acceleration", joint_level="computed_torque",
                              duration=0.5, limits=JointLimitsConfig(enabled=True, torque=[60.0]))
    built = build_diagram(config)
    saturation = built.diagram.GetSubsystemByName("torque_saturation")
    result = simulate(config, built=built)
    h = result.health
    assert 0.0 < h.saturated_fraction <= 1.0 and max(h.peak_torques) > 60.0
    assert any("torque saturated at" in w for w in h.warnings())
    context = built.diagram.CreateDefaultContext()
    tau = saturation.get_input_port().Eval(saturation.GetMyContextFromRoot(context))  # τ at rest
    applied = saturation.get_output_port().Eval(saturation.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(applied, np.clip(tau, -60.0, 60.0))
    plain = simulate(SimulationConfig(arm="t3_776", law="acceleration", joint_level="computed_torque",
                                      duration=0.5))
    assert plain.health.saturated_fraction == 0.0


def test_the_health_fold_counts_the_limits_ticks_chunk_by_chunk():
    """Synthetic limit telemetry: the record's fractions, smallest scale, the first hold at a
    position bound with its joint and bound, counted directly; two chunks fold as one."""
    from qfb_drake.run.health_signals import HealthInputs, HealthPeaks, TickSignals, fold_health, health_record
    from qfb_drake.run.config import HealthRules

    rng = np.random.default_rng(3)
    k, n = 400, 6
    t = H * np.arange(k)
    alpha = np.where(rng.uniform(size=k) < 0.3, rng.uniform(0, 1, k), 1.0)
    beta = np.where(rng.uniform(size=k) < 0.05, 0.5, 1.0)
    kind = np.where(alpha < 1.0, rng.choice([L.VELOCITY, -L.POSITION, L.POSITION], k), 0.0)
    joint = np.where(alpha < 1.0, rng.integers(0, n, k), -1)
    tel = np.stack([alpha, beta, joint, kind, np.zeros(k)], axis=-1)[:, None, :]
    limits = JointLimits(tuple(f"j{i}" for i in range(n)), tuple(range(n)), -np.ones(n), np.ones(n),
                         -np.ones(n), np.ones(n), np.full(n, np.inf))
    signals = lambda rows: TickSignals(t[rows], np.zeros((len(t[rows]), 1, 3)), np.zeros((len(t[rows]), 1)),  # noqa: E731
                                       limits=tel[rows])
    inputs = HealthInputs(limits)
    whole = fold_health(HealthPeaks.start(1, n), signals(slice(None)), inputs)
    parts = fold_health(fold_health(HealthPeaks.start(1, n), signals(slice(0, 150)), inputs),
                        signals(slice(150, None)), inputs)
    for peaks in (whole, parts):
        h = health_record(peaks, 0, inputs, True, "completed", HealthRules(), t[-1])
        held = (np.abs(kind) == L.POSITION) & ((alpha < 0.01) | (beta < 1.0))
        assert h.limits_enforced and h.limited_fraction == np.mean(np.minimum(alpha, beta) < 1.0)
        assert h.min_limit_scale == np.minimum(alpha, beta).min()
        assert h.limit_brake_ticks == int((beta < 1.0).sum()) and h.limit_hold_ticks == int(held.sum())
        first = np.flatnonzero(held)[0]
        assert h.first_limit_hold_time == t[first] and h.limit_hold_joint == f"j{joint[first]}"
        assert h.limit_hold_bound == ("upper" if kind[first] > 0 else "lower") + " position"
        assert h.limit_stop in h.status


@pytest.mark.parametrize("arm,law,joint_level", [
    ("t3_776", "rate", "computed_torque"), ("srs7", "acceleration", "kinematic"), ("srs7", "rate", "kinematic")])
def test_fused_equals_modular_with_the_limits_acting(arm, law, joint_level):
    spec = JointLimitsConfig(enabled=True, velocity=[0.3], position_margin=0.05,
                             acceleration=[2.0] if law == "acceleration" else [])
    runs = [simulate(SimulationConfig(arm=arm, law=law, joint_level=joint_level, implementation=impl,
                                      K0=2.0, duration=0.5, limits=spec)) for impl in ("modular", "fused")]
    assert runs[0]["limit_scale"].min() < 1.0
    for name, values in runs[0].columns.items():
        np.testing.assert_allclose(runs[1][name], values, rtol=0, atol=1e-9, err_msg=name)


@pytest.mark.slow
def test_the_limits_experiment_short_mode(tmp_path):
    """experiments/limits.py --short on the srs7: the laws with limits keep every limit, the
    paper's law without them does not on the fast reorientation, and the files are written."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "experiments" / "limits.py"
    spec = importlib.util.spec_from_file_location("limits_experiment", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--short", "--arm", "srs7", "--out", str(tmp_path), "--quiet"]) == 0
    from qfb_drake.output.analysis import read_table

    rows = read_table(tmp_path / "table.csv")
    kept = {(r["task"], r["controller"]): r["kept"] in (True, "True") for r in rows}
    assert all(kept[(task, c)] for task in ("section_v", "fast_reorientation")
               for c in ("eq. 20 + limits", "eq. 34 + limits"))
    assert not kept[("fast_reorientation", "eq. 20, no limits")]
    for name in ("table.md", "torque.md", "errors.png", "torque.png"):
        assert (tmp_path / name).stat().st_size > 0
