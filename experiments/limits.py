"""Joint limits kept by the laws, against Drake's DiffIK with the same limits (issue 17).

Two tasks on ``t3_776`` (n = 6) and ``srs7`` (n = 7), with tight limits (velocity 0.5 rad/s on
every joint, acceleration 2 rad/s² where a controller takes one, the position range kept
0.05 rad inside the model's), 1 ms control, ideal servos:

* ``section_v``: the paper's task (90° about the vertical, the 0.2 m circle at 0.1 m/s), the
  section V gains;
* ``fast_reorientation``: 150° about (0, 1, 1) with the hand's position held, high gains
  (rate K0 = 3; acceleration k0 = 9, Kω = Kv = 6, Kp = 9).

Side by side: eq. 20 without limits (the paper's law as is), eq. 20 and eq. 34 with
``limits.enabled`` (:mod:`qfb_drake.core.limits`), and Drake's
``DifferentialInverseKinematicsIntegrator`` (a QP per tick that scales the commanded twist by
α ∈ [0, 1]) with the same position and velocity limits, and once more with the acceleration
limit too. For each: the final path and orientation errors, the time after which ‖e_p‖ < 1 mm
and φ < 1° for good, and, from the joint motion logged at every tick, the worst position
excess past the kept range and the peak speed and acceleration over their limits (≤ 1: kept).

Then the torque limits: eq. 34 under computed torque (t3_776 under gravity, the fast
reorientation, torque held 1 ms) with the model's effort limits and with each joint's torque
saturated at its gravity torque plus 90 % and 75 % of the rest of the peak the unsaturated run
commands: the errors, the fraction of ticks saturated and the record's status.

Writes ``table.csv``/``.md``, ``torque.csv``/``.md``, ``errors.png`` and ``torque.png`` into
``--out``; ``--short`` runs 4 s (section V) and 2 s (reorientation), 4 s under torque limits.

    python experiments/limits.py --out results/limits
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from qfb_drake.output.analysis import settled_time, shortest_angle, write_table
from qfb_drake.output.plots import save_figure
from qfb_drake.robot.arms import resolve_arm
from qfb_drake.run.config import CircleConfig, JointLimitsConfig, SimulationConfig
from qfb_drake.run.health import JointLimits
from qfb_drake.core.quaternion import physical_angle
from qfb_drake.run.diffik import diffik_parameters, diffik_run
from qfb_drake.run.simulate import simulate
from qfb_drake.sweep.batch_arm import arm_model as loaded_arm_model

H = 1e-3
ARMS = ("t3_776", "srs7")
VELOCITY, ACCELERATION, MARGIN = 0.5, 2.0, 0.05
TASKS = {
    "section_v": dict(rate={}, acceleration={}),
    "fast_reorientation": dict(
        common=dict(offset_angle_deg=150.0, offset_axis=[0.0, 1.0, 1.0], circle=CircleConfig(speed=0.0)),
        rate=dict(K0=3.0, Kp=3.0), acceleration=dict(K0=9.0, Kw=6.0, Kv=6.0, Kp=9.0)),
}
CONVERGED_M, CONVERGED_DEG = 1e-3, 1.0


def limits_for(law: str, enabled: bool = True) -> JointLimitsConfig:
    return JointLimitsConfig(enabled=enabled, velocity=[VELOCITY], position_margin=MARGIN,
                             acceleration=[ACCELERATION] if law == "acceleration" else [])


def qfb_config(arm: str, task: str, law: str, duration: float, enabled: bool = True) -> SimulationConfig:
    fields = {**TASKS[task].get("common", {}), **TASKS[task][law]}
    return SimulationConfig(arm=arm, law=law, duration=duration, log_period=H, inverse="damped",
                            limits=limits_for(law, enabled), **fields)


def converged_time(t, e_p, phi) -> float:
    """The first time after which ‖e_p‖ < 1 mm and φ < 1° for the rest of the run (NaN: never)."""
    return settled_time(t, (e_p < CONVERGED_M) & (np.degrees(phi) < CONVERGED_DEG))


def limit_ratios(q, v, lower, upper, acceleration) -> dict:
    """Worst position excess past the kept range (rad) and peak speed and acceleration over
    their limits, from the joint motion at every tick (v[k] the rate held from tick k);
    ``lower``, ``upper``: the model's position limits."""
    lower, upper = lower + MARGIN, upper - MARGIN
    excess = np.maximum(np.maximum(q - upper, lower - q), 0.0).max()
    a = np.diff(v, axis=0) / H
    return dict(range_excess_rad=float(excess), speed_ratio=float(np.abs(v).max() / VELOCITY),
                acceleration_ratio=float(np.abs(a).max() / ACCELERATION) if acceleration else math.nan)


def row(arm, task, controller, t, e_p, phi, ratios, status) -> dict:
    return dict(arm=arm, task=task, controller=controller, final_e_p_m=float(e_p[-1]),
                final_phi_deg=float(np.degrees(phi[-1])), converged_s=converged_time(t, e_p, phi),
                **ratios, kept=bool(ratios["range_excess_rad"] <= 1e-9 and ratios["speed_ratio"] <= 1 + 1e-9
                                    and not ratios["acceleration_ratio"] > 1 + 1e-9), status=status)


def run_qfb(arm: str, task: str, law: str, duration: float, enabled: bool, limits: JointLimits):
    result = simulate(qfb_config(arm, task, law, duration, enabled))
    q = result.joint_positions()
    v = np.stack([result[f"v_{n}"] for n in result.joint_names], axis=1)
    if law == "rate":
        v = v[1:]  # the rate held over tick k is logged at row k + 1
    e_p = np.linalg.norm(result.vectors("e_p"), axis=1)
    phi = physical_angle(result["phi"])
    name = f"eq. {20 if law == 'rate' else 34}" + (" + limits" if enabled else ", no limits")
    ratios = limit_ratios(q, v, limits.position_lower, limits.position_upper, law == "acceleration")
    status = result.health.limit_stop or ("completed" if result.completed else result.message)
    return row(arm, task, name, result.t, e_p, phi, ratios, status), (result.t, e_p, phi)


def arm_model(arm: str):
    """The arm's plant as the diagram loads it (:func:`qfb_drake.sweep.batch_arm.arm_model`,
    cached) and its registered start pose."""
    return loaded_arm_model(SimulationConfig(arm=arm)).plant, np.asarray(resolve_arm(arm).q0, float)


def diffik_limits(acceleration: bool):
    """DiffIK's parameters with this experiment's limits (``parameters`` of
    :func:`qfb_drake.run.diffik.diffik_run`): the kept range, the velocity limit and, with
    ``acceleration``, the acceleration limit; q0 the nominal posture."""
    def parameters(plant, q0):
        params = diffik_parameters(plant, q0)
        n = plant.num_velocities()
        params.set_joint_position_limits((plant.GetPositionLowerLimits() + MARGIN,
                                          plant.GetPositionUpperLimits() - MARGIN))
        params.set_joint_velocity_limits((-np.full(n, VELOCITY), np.full(n, VELOCITY)))
        if acceleration:
            params.set_joint_acceleration_limits((-np.full(n, ACCELERATION), np.full(n, ACCELERATION)))
        return params
    return parameters


def run_diffik(arm: str, task: str, duration: float, acceleration: bool):
    """Drake's DiffIK integrator (:func:`qfb_drake.run.diffik.diffik_run`) on the task's desired
    pose with the same limits, its joint motion logged at every tick."""
    run = diffik_run(qfb_config(arm, task, "rate", duration), diffik_limits(acceleration))
    e_p = np.linalg.norm(run.p_WE - run.p_WD, axis=1)
    phi = shortest_angle(run.q_WD, run.q_WE)
    v = np.diff(run.q, axis=0) / H  # DiffIK's command: q advances by h v each tick
    ratios = limit_ratios(run.q, v, run.lower, run.upper, acceleration)
    name = "DiffIK, position + velocity" + (" + acceleration" if acceleration else "")
    return row(arm, task, name, run.t, e_p, phi, ratios, "completed"), (run.t, e_p, phi)


def compare(durations: dict, progress: bool, arms=ARMS):
    rows, curves = [], {}
    for arm in arms:
        limits = JointLimits.from_plant(arm_model(arm)[0])
        for task, duration in durations.items():
            runs = [(run_qfb, "rate", duration, False, limits), (run_qfb, "rate", duration, True, limits),
                    (run_qfb, "acceleration", duration, True, limits),
                    (run_diffik, duration, False), (run_diffik, duration, True)]
            for make, *args in runs:
                r, curve = make(arm, task, *args)
                rows.append(r)
                curves[(arm, task, r["controller"])] = curve
                if progress:
                    print(f"{arm:7s} {task:18s} {r['controller']:38s} e_p {r['final_e_p_m']:.3g} m, "
                          f"φ {r['final_phi_deg']:.3g}°, kept {r['kept']}", file=sys.stderr)
    return rows, curves


def torque_config(duration: float, torque=()) -> SimulationConfig:
    task = TASKS["fast_reorientation"]
    return SimulationConfig(arm="t3_776", law="acceleration", joint_level="computed_torque",
                            duration=duration, **task["common"], **task["acceleration"],
                            limits=JointLimitsConfig(enabled=True, torque=list(torque)))


def torque_runs(duration: float, progress: bool):
    """Eq. 34 under computed torque, unsaturated and with each joint's torque limited to its
    gravity torque at the start plus 90 % and 75 % of the rest of the peak the unsaturated run
    commands (gravity alone is held; the transient's torque is cut)."""
    plant, q0 = arm_model("t3_776")
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    gravity = np.abs(plant.CalcGravityGeneralizedForces(context))
    rows, curves = [], {}
    free = simulate(torque_config(duration))
    peak = np.asarray(free.health.peak_torques)
    for fraction in (None, 0.9, 0.75):
        label = "model effort limits" if fraction is None else f"gravity + {fraction:.0%} of the rest"
        limit = None if fraction is None else gravity + fraction * np.maximum(peak - gravity, 0.0) + 1e-3
        result = free if fraction is None else simulate(torque_config(duration, limit))
        h = result.health
        e_p = np.linalg.norm(result.vectors("e_p"), axis=1)
        phi = physical_angle(result["phi"])
        rows.append(dict(torque_limit=label, final_e_p_m=float(e_p[-1]), peak_e_p_m=float(e_p.max()),
                         final_phi_deg=float(np.degrees(phi[-1])), saturated_fraction=h.saturated_fraction,
                         peak_torque_ratio=h.peak_torque_ratio, status=h.status))
        curves[label] = (result.t, e_p, phi)
        if progress:
            print(f"torque {label:28s}: {h.summary_line()}", file=sys.stderr)
    return rows, curves


def _plot_errors(curves: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(arm, task) for arm, task, _ in curves})
    fig, axes = plt.subplots(2, len(keys), figsize=(4.2 * len(keys), 6.5), squeeze=False)
    for col, (arm, task) in enumerate(keys):
        for (a, k, controller), (t, e_p, phi) in curves.items():
            if (a, k) == (arm, task):
                axes[0, col].plot(t, np.degrees(phi), label=controller)
                axes[1, col].semilogy(t, np.maximum(e_p, 1e-9), label=controller)
        axes[0, col].set_title(f"{arm}, {task}")
        axes[0, col].set_ylabel("φ (deg)")
        axes[1, col].set_ylabel("‖e_p‖ (m)")
        axes[1, col].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=7)
    save_figure(fig, path)


def _plot_torque(curves: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_phi, ax_p) = plt.subplots(1, 2, figsize=(9, 3.8))
    for label, (t, e_p, phi) in curves.items():
        ax_phi.plot(t, np.degrees(phi), label=label)
        ax_p.semilogy(t, np.maximum(e_p, 1e-9), label=label)
    ax_phi.set_ylabel("φ (deg)")
    ax_p.set_ylabel("‖e_p‖ (m)")
    for ax in (ax_phi, ax_p):
        ax.set_xlabel("t (s)")
    ax_phi.set_title("t3_776, eq. 34, computed torque, torque saturated")
    ax_phi.legend(fontsize=8)
    save_figure(fig, path)


def run(out, durations: dict, torque_duration: float, progress: bool = True, arms=ARMS):
    out = Path(out)
    rows, curves = compare(durations, progress, arms)
    text = write_table(rows, out, "table", formats={"kept": "", "status": ""})
    _plot_errors(curves, out / "errors.png")
    torque_rows, torque_curves = torque_runs(torque_duration, progress)
    text += "\n" + write_table(torque_rows, out, "torque", formats={"status": ""})
    _plot_torque(torque_curves, out / "torque.png")
    print(text)
    return rows, torque_rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/limits")
    p.add_argument("--short", action="store_true", help="4 s section V, 2 s reorientation, 4 s torque")
    p.add_argument("--arm", choices=ARMS, action="append", help="only these arms (default: both)")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    durations = dict(section_v=4.0, fast_reorientation=2.0) if args.short else \
        dict(section_v=40.0, fast_reorientation=10.0)
    run(args.out, durations, 4.0 if args.short else 10.0, progress=not args.quiet, arms=args.arm or ARMS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
