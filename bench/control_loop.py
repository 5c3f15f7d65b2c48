"""The section-V control loop against Drake's own C++ systems, timed side by side in one process.

For each arm (the T3-776-like 6R ``t3_776`` and the 7-DOF ``srs7``), on the section-V task
(circle of 0.2 m at 0.1 m/s, tool-down orientation, the hand starting 90° off in yaw; 1 kHz
control) it times ``Simulator.AdvanceTo(duration)`` (building, ``initialize`` and
``Simulator.Initialize`` are outside the timing) of:

1. ``qfb_rate_kinematic``: qfb_drake's resolved-rate law (eq. 20) with ideal rate servos, as
   ``build_diagram`` builds it, once ``modular`` and once ``fused``;
2. ``drake_diffik``: Drake's ``DifferentialInverseKinematicsIntegrator`` (a QP every 1 ms tick)
   driving the same arm from the same start along the same pose trajectory (qfb_drake's
   ``DesiredTrajectory`` feeds its ``X_AE_desired``), joint position and velocity limits from
   the model, nominal posture q0. Also ``drake_diffik_fixed_target``: the same with a constant
   target from a C++ ConstantValueSource, i.e. DiffIK's own cost with no Python in the loop;
3. ``qfb_rate_ct`` and ``qfb_accel_ct``: eq. 20 (+ joint velocity servo) and eq. 34 under
   computed torque (continuous MultibodyPlant, Drake's InverseDynamics, torque held 1 ms);
4. ``drake_idc``: pure C++: the joint motion of the qfb rate-law run (q, v logged every 1 ms, a
   cubic Hermite ``PiecewisePolynomial``) from a ``TrajectorySource`` into
   ``InverseDynamicsController`` (kp = 100, kd = 20, ki = 0, reference acceleration) and the
   same plant, torque held 1 ms, the same integrator (RK3, accuracy 1e-8).

All cases of one arm run interleaved, A B C ... A B C ..., for ``--repeats`` rounds, so drifts
of a shared machine hit all alike; the report gives medians with min–max over the rounds of
wall time, real-time factor, µs per control tick (duration / 1 ms ticks) and the ratios
1/2 (rate law kinematic / DiffIK) and 3/4 (computed torque / IDC), each ratio formed within a
round. Memory: ``rss_growth_MB`` is the resident set size after minus before one run
(``/proc/self/statm``: the logs and anything not freed), ``peak_rss_MB`` the process's
``ru_maxrss`` at the end; ``python_peak_MB`` the tracemalloc peak of one extra untimed run
(Python allocations only).

Then: µs per tick against the number of joints (6, 7 and a 12-joint chain written by
``tools/generate.py``'s URDF writer into a temporary folder), wall time against simulated
duration, resident memory through a 10-minute simulated run (logging every 10 ms and every 1 s),
the cost of logging (every 1 ms, 10 ms, 100 ms, never), and the continuous-time option
(``control_period: 0``: error-controlled steps, no fixed rate).

    python bench/control_loop.py            # full (~15 min on 2 shared cores); writes bench/results/control_loop.json
    python bench/control_loop.py --quick    # 2 s simulated, 3 rounds, no 10-minute run (~2 min)

Benchmarks never assert speed; tests/test_fused_equivalence.py checks that fused = modular.
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import logging
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from bench_output import write_result
from pydrake.common.value import AbstractValue
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator, DifferentialInverseKinematicsParameters,
)
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantValueSource, Demultiplexer, TrajectorySource, VectorLogSink, ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from tools import generate  # noqa: E402
from qfb_drake.robot.arms import load_arm, resolve_arm  # noqa: E402
from qfb_drake.run.config import SimulationConfig  # noqa: E402
from qfb_drake.run.diagram import build_diagram  # noqa: E402
from qfb_drake.run.hand_side import hand_pose as _hand_pose  # noqa: E402
from qfb_drake.task.placement import place_task  # noqa: E402
from qfb_drake.run.simulate import initialize  # noqa: E402
from qfb_drake.systems import DesiredTrajectory  # noqa: E402

TICK = 1e-3  # s, the control period of every case
IDC_KP, IDC_KD = 100.0, 20.0

# --------------------------------------------------------------------------------------------
# A 12-joint test arm (scaling only): a vertical chain of 0.15 m links, axes z, y, x, y, ...
# --------------------------------------------------------------------------------------------

CHAIN12_Q0 = (0.2, 0.5, 0.3, 0.4, -0.3, 0.5, 0.2, 0.4, -0.2, 0.5, 0.3, 0.4)


def chain12_urdf(folder: Path) -> str:
    """Write the 12-joint chain with ``tools/generate.py``'s writer; return its path."""
    axes = [(0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 1, 0)]
    joints, links = [], [(generate.Cylinder((0, 0, -0.1), (0, 0, 0), 0.08, "qfb_grey", 5.0),)]
    for i in range(12):
        z = 0.15 * i
        joints.append(generate.Joint(axes[i % 4], (0, 0, z), None, effort=200.0, velocity=3.0))
        links.append((generate.Cylinder((0, 0, z), (0, 0, z + 0.15), 0.04, "qfb_orange",
                                        2.0 - 0.1 * i),))
    arm = generate.Arm(
        name="chain12", comment="12-joint test chain for bench/control_loop.py (not a robot)",
        materials=generate.MATERIALS, joints=tuple(joints), links=tuple(links),
        hand_point=(0, 0, 1.8), hand_nsa=((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    )
    path = folder / "chain12.urdf"
    path.write_text(generate.urdf(arm))
    return str(path)


# --------------------------------------------------------------------------------------------
# Cases: each prepares a ready Simulator; the timed part is AdvanceTo(duration)
# --------------------------------------------------------------------------------------------


@dataclass
class Case:
    name: str
    prepare: Callable[[], Simulator]  # a Simulator at t = 0, initialised
    times: list = field(default_factory=list)
    rss_growth: list = field(default_factory=list)
    python_peak_MB: float = float("nan")
    steps: int = 0
    check: str = ""


def qfb_case(name: str, config: SimulationConfig) -> Case:
    built = build_diagram(config)

    def prepare():
        simulator = Simulator(built.diagram)
        simulator.get_mutable_integrator().set_target_accuracy(config.simulator.accuracy)
        context = simulator.get_mutable_context()
        initialize(built, context)
        simulator.Initialize()
        return simulator

    case = Case(name, prepare)
    case.built = built
    return case


def arm_setup(arm: str, q0=None):
    """Plant (kinematic model), hand frame, q0 and the qfb desired trajectory of section V."""
    spec = resolve_arm(arm)
    plant = MultibodyPlant(0.0)
    load_arm(plant, spec.url)
    plant.Finalize()
    frame_E = plant.GetFrameByName(spec.ee_frame)
    q0 = np.asarray(q0 if q0 is not None else spec.q0, float)
    config = SimulationConfig(arm=arm, q0=list(q0))
    task = place_task(_hand_pose(plant, frame_E, q0), config)
    q_WD0, circle = task.q_WD0, task.circle
    return plant, frame_E, q0, q_WD0, circle


def diffik_case(name: str, arm: str, q0, log_period: float, fixed_target: bool = False) -> Case:
    plant, frame_E, q0, q_WD0, circle = arm_setup(arm, q0)
    n = plant.num_positions()
    builder = DiagramBuilder()
    params = DifferentialInverseKinematicsParameters(n, n)
    params.set_nominal_joint_position(q0)
    params.set_joint_position_limits((plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()))
    v_max = plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-v_max, v_max))
    ik = builder.AddSystem(DifferentialInverseKinematicsIntegrator(
        plant, plant.world_frame(), frame_E, TICK, params))
    if fixed_target:
        trajectory = DesiredTrajectory(circle, q_WD0)
        X = trajectory.GetOutputPort("X_WE_desired").Eval(trajectory.CreateDefaultContext())
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X)))
        builder.Connect(source.get_output_port(), ik.GetInputPort("X_AE_desired"))
    else:
        trajectory = builder.AddSystem(DesiredTrajectory(circle, q_WD0))
        builder.Connect(trajectory.GetOutputPort("X_WE_desired"), ik.GetInputPort("X_AE_desired"))
    logger = builder.AddSystem(VectorLogSink(n, log_period))
    builder.Connect(ik.GetOutputPort("joint_positions"), logger.get_input_port())
    diagram = builder.Build()

    def prepare():
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        ik.SetPositions(ik.GetMyMutableContextFromRoot(context), q0)
        simulator.Initialize()
        return simulator

    case = Case(name, prepare)
    case.diffik = (plant, frame_E, circle, ik, logger, diagram)
    return case


def joint_trajectory(config: SimulationConfig) -> PiecewisePolynomial:
    """q(t), v(t) of the qfb run ``config`` logged every 1 ms, as a cubic Hermite spline."""
    from qfb_drake.run.simulate import simulate

    result = simulate(config)
    if not result.completed:
        raise RuntimeError(f"reference run failed: {result.message}")
    Q = result.joint_positions().T
    V = np.stack([result.columns[f"v_{j}"] for j in result.joint_names])
    return PiecewisePolynomial.CubicHermite(result.t, Q, V)


def idc_case(name: str, arm: str, reference: PiecewisePolynomial, config: SimulationConfig) -> Case:
    spec = resolve_arm(arm)
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    load_arm(plant, spec.url)
    plant.Finalize()
    n = plant.num_positions()
    source = builder.AddSystem(TrajectorySource(reference, output_derivative_order=2))
    split = builder.AddSystem(Demultiplexer([2 * n, n]))
    idc = builder.AddSystem(InverseDynamicsController(
        plant, IDC_KP * np.ones(n), np.zeros(n), IDC_KD * np.ones(n), True))
    hold = builder.AddSystem(ZeroOrderHold(TICK, n))
    connect = builder.Connect
    connect(source.get_output_port(), split.get_input_port())
    connect(split.get_output_port(0), idc.get_input_port_desired_state())
    connect(split.get_output_port(1), idc.get_input_port_desired_acceleration())
    connect(plant.get_state_output_port(), idc.get_input_port_estimated_state())
    connect(idc.get_output_port_control(), hold.get_input_port())
    connect(hold.get_output_port(), plant.get_actuation_input_port())
    logger = builder.AddSystem(VectorLogSink(2 * n, config.log_period))
    connect(plant.get_state_output_port(), logger.get_input_port())
    diagram = builder.Build()
    x0 = reference.value(0.0).ravel()
    v0 = reference.EvalDerivative(0.0, 1).ravel()

    def prepare():
        simulator = Simulator(diagram)
        simulator.get_mutable_integrator().set_target_accuracy(config.simulator.accuracy)
        context = simulator.get_mutable_context()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, x0)
        plant.SetVelocities(plant_context, v0)
        hold_context = hold.GetMyMutableContextFromRoot(context)
        hold.SetVectorState(hold_context, hold.get_input_port().Eval(hold_context))
        simulator.Initialize()
        return simulator

    case = Case(name, prepare)
    case.idc = (plant, logger, reference, n)
    return case


# --------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------


def rss_MB() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def run_once(case: Case, duration: float) -> Simulator:
    simulator = case.prepare()
    gc.collect()
    before = rss_MB()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    case.times.append(time.perf_counter() - start)
    case.rss_growth.append(rss_MB() - before)
    case.steps = simulator.get_num_steps_taken()
    return simulator


def interleaved(cases: list[Case], duration: float, repeats: int, label: str = "") -> None:
    """Warm up each case once (short), then ``repeats`` rounds of A B C ... (the timed runs)."""
    for case in cases:
        case.prepare().AdvanceTo(min(duration, 0.2))
    for r in range(repeats):
        for case in cases:
            simulator = run_once(case, duration)
            if r == 0:
                case.check = sanity(case, simulator)
        print(f"  {label} round {r + 1}/{repeats}: "
              + ", ".join(f"{c.name} {c.times[-1] / duration * 1e3:.1f}" for c in cases) + " µs/tick",
              flush=True)


def python_peak(case: Case, duration: float) -> None:
    simulator = case.prepare()
    tracemalloc.start()
    simulator.AdvanceTo(duration)
    case.python_peak_MB = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()


def sanity(case: Case, simulator: Simulator) -> str:
    """A one-line check that the run did the task (not timed)."""
    context = simulator.get_context()
    t = context.get_time()
    if hasattr(case, "built"):
        built = case.built
        log = built.logger.FindLog(context)
        columns = dict(zip(built.columns, log.data()))
        dq = np.linalg.norm([columns[f"dq_W_{c}"][-1] for c in "xyz"])
        e_p = np.linalg.norm([columns[f"e_p_{c}"][-1] for c in "xyz"])
        return f"|dq|({t:g}) = {dq:.2e}, |e_p| = {e_p:.2e} m"
    if hasattr(case, "diffik"):
        plant, frame_E, circle, ik, logger, _ = case.diffik
        q = logger.FindLog(context).data()[:, -1]
        pc = plant.CreateDefaultContext()
        plant.SetPositions(pc, q)
        p = plant.CalcRelativeTransform(pc, plant.world_frame(), frame_E).translation()
        return f"|p - p_d|({t:g}) = {np.linalg.norm(p - circle(t)[0]):.2e} m"
    plant, logger, reference, n = case.idc
    x = logger.FindLog(context).data()[:, -1]
    return f"|q - q_ref|({t:g}) = {np.abs(x[:n] - reference.value(t).ravel()).max():.2e} rad"


def stats(values) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def fmt(s: dict, scale: float = 1.0, digits: int = 1) -> str:
    return (f"{s['median'] * scale:.{digits}f} ({s['min'] * scale:.{digits}f}–"
            f"{s['max'] * scale:.{digits}f})")


def summary(case: Case, duration: float) -> dict:
    wall = stats(case.times)
    return {
        "wall_s": wall,
        "rtf": stats([duration / t for t in case.times]),
        "us_per_tick": stats([t / (duration / TICK) * 1e6 for t in case.times]),
        "rss_growth_MB": stats(case.rss_growth),
        "python_peak_MB": case.python_peak_MB,
        "steps": case.steps,
        "check": case.check,
    }


def ratio(a: Case, b: Case) -> dict:
    return stats([x / y for x, y in zip(a.times, b.times)])


# --------------------------------------------------------------------------------------------
# The sections of the report
# --------------------------------------------------------------------------------------------


def section_v_config(arm: str, implementation: str, **kw) -> SimulationConfig:
    return SimulationConfig(arm=arm, implementation=implementation, control_period=TICK, **kw)


def compare(arm: str, duration: float, repeats: int, q0=None, memory: bool = True) -> dict:
    """Cases 1–4 for one arm, interleaved; returns the summaries and the ratios."""
    extra = {} if q0 is None else {"q0": list(q0)}
    log_period = SimulationConfig().log_period
    cases = {}
    for impl in ("modular", "fused"):
        cases[f"qfb_rate_kinematic_{impl}"] = qfb_case(
            f"rate_kin_{impl}", section_v_config(arm, impl, duration=duration, **extra))
    cases["drake_diffik"] = diffik_case("diffik", arm, q0, log_period)
    cases["drake_diffik_fixed_target"] = diffik_case("diffik_fixed", arm, q0, log_period, True)
    for impl in ("modular", "fused"):
        for law, short in (("rate", "rate"), ("acceleration", "accel")):
            cases[f"qfb_{short}_ct_{impl}"] = qfb_case(
                f"{short}_ct_{impl}", section_v_config(
                    arm, impl, law=law, joint_level="computed_torque", duration=duration, **extra))
    reference = joint_trajectory(section_v_config(
        arm, "fused", joint_level="computed_torque", duration=duration, log_period=TICK, **extra))
    cases["drake_idc"] = idc_case("idc", arm, reference, SimulationConfig())
    interleaved(list(cases.values()), duration, repeats, arm)
    if memory:
        for case in cases.values():
            python_peak(case, min(duration, 2.0))
    c = cases
    out = {"duration_s": duration, "ticks": round(duration / TICK), "repeats": repeats,
           "cases": {k: summary(v, duration) for k, v in c.items()}, "ratios": {}}
    for impl in ("fused", "modular"):
        out["ratios"][f"1/2 rate_kinematic_{impl} / diffik"] = ratio(
            c[f"qfb_rate_kinematic_{impl}"], c["drake_diffik"])
        out["ratios"][f"3/4 rate_ct_{impl} / idc"] = ratio(c[f"qfb_rate_ct_{impl}"], c["drake_idc"])
        out["ratios"][f"3/4 accel_ct_{impl} / idc"] = ratio(c[f"qfb_accel_ct_{impl}"], c["drake_idc"])
    return out


def scaling_joints(duration: float, repeats: int, chain12: str) -> dict:
    """µs per tick against the number of joints (6, 7, 12), main cases interleaved."""
    arms = [("t3_776", None), ("srs7", None), (chain12, CHAIN12_Q0)]
    cases = []
    for arm, q0 in arms:
        extra = {} if q0 is None else {"q0": list(q0)}
        n = 12 if q0 is not None else len(resolve_arm(arm).q0)
        group = [
            qfb_case(f"{n}:rate_kin_fused", section_v_config(arm, "fused", duration=duration, **extra)),
            qfb_case(f"{n}:rate_kin_modular", section_v_config(arm, "modular", duration=duration, **extra)),
            diffik_case(f"{n}:diffik", arm, q0, SimulationConfig().log_period),
            qfb_case(f"{n}:rate_ct_fused", section_v_config(
                arm, "fused", joint_level="computed_torque", duration=duration, **extra)),
        ]
        reference = joint_trajectory(section_v_config(
            arm, "fused", joint_level="computed_torque", duration=duration, log_period=TICK, **extra))
        group.append(idc_case(f"{n}:idc", arm, reference, SimulationConfig()))
        cases += group
    interleaved(cases, duration, repeats, "joints")
    return {c.name: {**summary(c, duration)["us_per_tick"], "check": c.check} for c in cases}


def scaling_duration(durations, repeats: int) -> dict:
    """Wall time against simulated duration (fused rate law, kinematic, t3_776)."""
    rows = {}
    for d in durations:
        case = qfb_case(f"{d:g}s", section_v_config("t3_776", "fused", duration=d))
        for _ in range(repeats):
            run_once(case, d)
        rows[f"{d:g}"] = {"wall_s": stats(case.times),
                          "us_per_tick": stats([t / (d / TICK) * 1e6 for t in case.times])}
        print(f"  duration {d:g} s: wall {fmt(rows[f'{d:g}']['wall_s'], digits=3)} s", flush=True)
    return rows


def long_run_memory(minutes: float, log_periods=(0.01, 1.0), chunk: float = 60.0) -> dict:
    """Resident memory through a long run, sampled every ``chunk`` simulated seconds."""
    out = {}
    for log_period in log_periods:
        duration = 60.0 * minutes
        case = qfb_case("long", section_v_config("t3_776", "fused", duration=duration,
                                                 log_period=log_period))
        simulator = case.prepare()
        gc.collect()
        samples = [(0.0, rss_MB())]
        start = time.perf_counter()
        t = 0.0
        while t < duration - 1e-9:
            t = min(t + chunk, duration)
            simulator.AdvanceTo(t)
            samples.append((t, rss_MB()))
        wall = time.perf_counter() - start
        columns = len(case.built.columns)
        log_MB = (duration / log_period + 1) * (columns + 1) * 8 / 2**20  # data + sample times
        growth = samples[-1][1] - samples[0][1]
        out[f"log_every_{log_period:g}s"] = {
            "duration_s": duration, "wall_s": wall, "us_per_tick": wall / (duration / TICK) * 1e6,
            "rss_MB": [(round(a, 1), round(b, 2)) for a, b in samples],
            "rss_growth_MB": growth, "log_storage_MB": log_MB,
            "growth_beyond_log_MB": growth - log_MB,
        }
        print(f"  {minutes:g} min, log every {log_period:g} s: wall {wall:.1f} s, RSS growth "
              f"{growth:.1f} MB (log data {log_MB:.1f} MB)", flush=True)
        del simulator, case
    return out


def logging_cost(duration: float, repeats: int) -> dict:
    """µs per tick with the telemetry logged every 1 ms, 10 ms, 100 ms and only at t = 0 and
    the end ("never": a log period of the whole duration, the longest a configuration takes)."""
    cases = []
    for law, level in (("rate", "kinematic"), ("rate", "computed_torque")):
        for log_period in (TICK, 0.01, 0.1, duration):
            label = "never" if log_period == duration else f"{log_period * 1e3:g}ms"
            cases.append(qfb_case(f"{law}_{level[:3]}_log_{label}", section_v_config(
                "t3_776", "fused", law=law, joint_level=level, duration=duration,
                log_period=log_period)))
    interleaved(cases, duration, repeats, "logging")
    return {c.name: summary(c, duration)["us_per_tick"] for c in cases}


def continuous_option(duration: float, repeats: int) -> dict:
    """control_period 0 (error-controlled steps) against 1 kHz, fused, t3_776."""
    cases = []
    for level in ("kinematic", "computed_torque"):
        for period in (TICK, 0.0):
            cases.append(qfb_case(f"{level[:3]}_{'1kHz' if period else 'continuous'}", SimulationConfig(
                arm="t3_776", implementation="fused", joint_level=level, duration=duration,
                control_period=period)))
    interleaved(cases, duration, repeats, "continuous")
    out = {}
    for c in cases:
        s = summary(c, duration)
        out[c.name] = {"wall_s": s["wall_s"], "rtf": s["rtf"], "steps": c.steps,
                       "us_per_step": stats([t / c.steps * 1e6 for t in c.times]),
                       "check": c.check}
    return out


# --------------------------------------------------------------------------------------------


def print_compare(arm: str, result: dict) -> None:
    print(f"\n{arm}: {result['duration_s']:g} s simulated, {result['ticks']} ticks, "
          f"median (min–max) of {result['repeats']} interleaved rounds")
    print(f"  {'case':<28} {'wall s':>22} {'RTF':>20} {'µs/tick':>22} {'RSS+ MB':>8} {'py MB':>6}  check")
    for name, s in result["cases"].items():
        print(f"  {name:<28} {fmt(s['wall_s'], digits=3):>22} {fmt(s['rtf'], digits=2):>20} "
              f"{fmt(s['us_per_tick']):>22} {s['rss_growth_MB']['median']:8.2f} "
              f"{s['python_peak_MB']:6.2f}  {s['check']}")
    for name, r in result["ratios"].items():
        print(f"  ratio {name:<34} {fmt(r, digits=3)}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 s simulated, 3 rounds, no long run")
    parser.add_argument("--duration", type=float, default=None, help="simulated s (default 20)")
    parser.add_argument("--repeats", type=int, default=None, help="interleaved rounds (default 5)")
    parser.add_argument("--only", choices=["compare", "scaling"], default=None)
    parser.add_argument("--out", default=str(HERE / "results" / "control_loop.json"))
    args = parser.parse_args(argv)
    logging.getLogger("drake").setLevel(logging.ERROR)  # DiffIK's "stuck" notices
    duration = args.duration or (2.0 if args.quick else 20.0)
    repeats = args.repeats or (3 if args.quick else 5)
    load_start = os.getloadavg()
    result = {
        "what": "bench/control_loop.py: AdvanceTo wall time, interleaved rounds; "
                "median/min/max over rounds",
        "drake": importlib.metadata.version("drake"), "numpy": np.__version__,
        "python": platform.python_version(), "machine": platform.machine(),
        "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M"),
        "load_average_start": load_start,
    }
    if args.only in (None, "compare"):
        for arm in ("t3_776", "srs7"):
            result[arm] = compare(arm, duration, repeats)
            print_compare(arm, result[arm])
    if args.only in (None, "scaling"):
        with tempfile.TemporaryDirectory() as folder:
            chain12 = chain12_urdf(Path(folder))
            result["scaling_joints_us_per_tick"] = scaling_joints(
                min(duration, 5.0), repeats, chain12)
        print("\nµs per tick against joints (median, min–max):")
        for name, s in result["scaling_joints_us_per_tick"].items():
            print(f"  {name:<22} {fmt(s):>22}  {s['check']}")
        durations = (2.0, 5.0) if args.quick else (5.0, 10.0, 20.0, 40.0)
        print("\nwall time against simulated duration (fused rate law, kinematic, t3_776):")
        result["scaling_duration"] = scaling_duration(durations, 3)
        if not args.quick:
            print("\nresident memory through a 10-minute simulated run:")
            result["long_run_memory"] = long_run_memory(10.0)
        print("\nlogging cost, µs per tick (fused, t3_776):")
        result["logging_us_per_tick"] = logging_cost(min(duration, 5.0), repeats)
        for name, s in result["logging_us_per_tick"].items():
            print(f"  {name:<28} {fmt(s):>22}")
        print("\ncontinuous-time control (control_period 0) against 1 kHz (fused, t3_776):")
        result["continuous_option"] = continuous_option(duration, repeats)
        for name, s in result["continuous_option"].items():
            print(f"  {name:<22} wall {fmt(s['wall_s'], digits=3):>22} s, RTF {fmt(s['rtf'], digits=1):>18}, "
                  f"{s['steps']} steps, {fmt(s['us_per_step'])} µs/step  {s['check']}")
    result["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    result["load_average_end"] = os.getloadavg()
    print(f"\npeak RSS {result['peak_rss_MB']:.0f} MB; load average start {load_start}, "
          f"end {result['load_average_end']}")
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
