"""A nonspherical continuous-roll wrist under Yuan's closed loop, against point-by-point IK.

The seed's second paper ("Kinematics of a robot with continuous roll wrist") makes a wrist
roll without limit by an offset s along axis 5 (axes 4 ⟂ 5 ⟂ 6; 4 and 5 meet at W, 5 and 6
at W + s y): the ``t3_776_offset`` model. Such a wrist has no decoupled closed-form inverse
kinematics; Yuan's resolved-rate law (eq. 20) needs none — only X_WE and J, here from the
zero-reference-position description (``kinematics: zero_reference``, Gupta 1986).

(a) ``section_v_<form>``: the section V task (circle of 200 mm at 100 mm/s, 90° initial yaw
    error, K_p = I, K0 = 0.2 I, ideal rate servos at 1 ms) with e0 = δq and e0 = 2δη δq.
(b) ``spin``: the same circle, starting on the desired pose (no initial error), with the
    desired orientation — tool down — spinning about the approach axis (vertical) at
    ω_d = (0, 0, 1) rad/s in W (q_WD from eq. 23 on line) for 4 full turns (25.1 s). The wrist
    joints are continuous, so joint 6 simply keeps rolling; the script counts its turns.
(c) Drake's ``InverseKinematics`` (an optimisation: position and orientation costs, solved by
    SNOPT — or IPOPT if SNOPT is missing — warm-started from the previous solution) solves the
    same desired poses of (a, e0 = δq) and (b) one by one, every ``--ik-period`` s. Its pose
    error and time per solve are tabulated beside the closed loop's tracking error at the same
    instants and its wall time per 1 ms control step.

What to expect: IK solves each pose to the solver's tolerance (≲ 1e-5 mm, 1e-6°) at ~0.5–1 ms
per pose. The closed loop lags the circle by a steady ‖e_p‖ ≈ (v²/r) h / (2 K_p) = 0.025 mm
(the held 1 ms command misses the path's curvature by a h / 2 in velocity, which K_p e_p
balances), tracks the spinning orientation to φ ~ 1e-11° (measured), and in section V removes
the 90° initial error as eq. 22 says.

Writes into ``--out`` (default results/continuous_roll_wrist): for each run the logs
``<stem>.npz/.csv/.yaml``, ``<stem>.png`` (Figs. 4/5 layout) and ``<stem>_replay.html``;
``ik_<task>.npz/.csv`` (IK solutions and errors); ``wrist_turns.png``; ``ik_vs_closed_loop.png``;
``table.md``/``table.csv`` and ``summary.json``; prints the table and the wrist turns.

    python experiments/continuous_roll_wrist.py --out results/continuous_roll_wrist
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import IpoptSolver, SnoptSolver

from qfb_drake.core import quaternion as quat
from qfb_drake.robot.arms import ARMS, load_arm
from qfb_drake.core.choices import FeedbackForm
from qfb_drake.run.config import SimulationConfig
from qfb_drake.output.plots import plt, save_figure
from qfb_drake.output.run_folder import run_to_folder
from qfb_drake.run.simulate import SimulationResult

ARM = "t3_776_offset"
WRIST = ("joint4", "joint5", "joint6")
SPIN_RATE = 1.0  # rad/s about world z (the approach axis, tool down)
TURNS, SHORT_TURNS = 4, 1
SECTION_V_DURATION, SHORT_SECTION_V_DURATION = 40.0, 4.0
IK_WEIGHT = 1e4  # position cost weight (per m²) and orientation cost weight (per 1 − cos θ)


# ----------------------------------------------------------------------------- closed loop


def section_v_config(form: FeedbackForm, duration: float) -> SimulationConfig:
    return SimulationConfig(arm=ARM, kinematics="zero_reference", feedback=form, duration=duration)


def spin_config(turns: float, rate: float = SPIN_RATE) -> SimulationConfig:
    return SimulationConfig(arm=ARM, kinematics="zero_reference", offset_angle_deg=0.0,
                            desired_angular_velocity=[0.0, 0.0, rate],
                            duration=turns * 2 * np.pi / abs(rate))


def wrist_turns(q: np.ndarray) -> tuple[float, float]:
    """``(Σ|Δq|/2π, (q_end − q_start)/2π)``: total and net full turns of a joint's samples."""
    return float(np.sum(np.abs(np.diff(q))) / (2 * np.pi)), float((q[-1] - q[0]) / (2 * np.pi))


def desired_samples(result: SimulationResult, period: float):
    """Log samples every ``period`` s and the last one: ``(index, t, R_WD, p_WD)``; p_d = p_WE − e_p."""
    step = max(1, int(round(period / result.config.log_period)))
    index = np.arange(0, len(result.t), step)
    if index[-1] != len(result.t) - 1:
        index = np.append(index, len(result.t) - 1)
    p_d = result.vectors("p_WE")[index] - result.vectors("e_p")[index]
    q_WD = result.vectors("q_WD", ("w", "x", "y", "z"))[index]
    return index, result.t[index], [quat.to_rotation_matrix(q) for q in q_WD], p_d


# ----------------------------------------------------------------------------- IK, pose by pose


@dataclass
class IKSolution:
    q: np.ndarray  # (N, n)
    success: np.ndarray
    status: list  # the solver's SolutionResult name per pose
    position_error_mm: np.ndarray
    orientation_error_deg: np.ndarray
    build_ms: np.ndarray  # building the MathematicalProgram
    solve_ms: np.ndarray  # the solver alone


class PointwiseIK:
    """Drake InverseKinematics on the arm's plant, one desired hand pose at a time."""

    def __init__(self, arm: str = ARM):
        self.plant = MultibodyPlant(0.0)
        model = load_arm(self.plant, arm).model
        self.plant.Finalize()
        self.hand = self.plant.GetFrameByName(ARMS[arm].ee_frame, model)
        self.world = self.plant.world_frame()
        self.context = self.plant.CreateDefaultContext()
        snopt = SnoptSolver()
        self.solver = snopt if snopt.available() and snopt.enabled() else IpoptSolver()

    @property
    def solver_name(self) -> str:
        return self.solver.solver_id().name()

    def pose_error(self, q, R_WD, p_WD) -> tuple[float, float]:
        """(‖p − p_d‖ in mm, the angle of R_WD⁻¹ R_WE in degrees) at ``q``."""
        self.plant.SetPositions(self.context, q)
        X = self.plant.CalcRelativeTransform(self.context, self.world, self.hand)
        angle = RotationMatrix(R_WD).inverse().multiply(X.rotation()).ToAngleAxis().angle()
        return 1e3 * float(np.linalg.norm(X.translation() - p_WD)), float(np.degrees(angle))

    def solve(self, R_WD, p_WD, q_guess):
        start = time.perf_counter()
        ik = InverseKinematics(self.plant, with_joint_limits=True)
        ik.AddPositionCost(self.world, p_WD, self.hand, np.zeros(3), IK_WEIGHT * np.eye(3))
        ik.AddOrientationCost(self.world, RotationMatrix(R_WD), self.hand, RotationMatrix(), IK_WEIGHT)
        prog = ik.get_mutable_prog()
        prog.SetInitialGuess(ik.q(), q_guess)
        built = time.perf_counter()
        result = self.solver.Solve(prog, q_guess)
        done = time.perf_counter()
        return (result.GetSolution(ik.q()), result.get_solution_result().name, built - start,
                done - built)

    def track(self, Rs, ps, q_start) -> IKSolution:
        """Solve the poses in order, each warm-started from the previous solution."""
        q, rows = np.asarray(q_start, float), []
        for R, p in zip(Rs, ps):
            q, status, t_build, t_solve = self.solve(R, p, q)
            rows.append((q, status, *self.pose_error(q, R, p), 1e3 * t_build, 1e3 * t_solve))
        cols = list(zip(*rows))
        status = list(cols[1])
        return IKSolution(np.array(cols[0]), np.array([s == "kSolutionFound" for s in status]),
                          status, *(np.array(c) for c in cols[2:]))


# ----------------------------------------------------------------------------- outputs


def closed_loop_errors(result: SimulationResult, index) -> tuple[np.ndarray, np.ndarray]:
    """(‖e_p‖ mm, φ deg) of the closed loop at log samples ``index``."""
    e_p = 1e3 * np.linalg.norm(result.vectors("e_p")[index], axis=1)
    return e_p, np.degrees(result["phi"][index])


def save_ik(folder: Path, task: str, t, sol: IKSolution, cl_pos, cl_ori, joint_names) -> None:
    columns = {"t": t, **{f"q_{n}": sol.q[:, i] for i, n in enumerate(joint_names)},
               "success": sol.success.astype(float), "position_error_mm": sol.position_error_mm,
               "orientation_error_deg": sol.orientation_error_deg, "build_ms": sol.build_ms,
               "solve_ms": sol.solve_ms, "closed_loop_position_error_mm": cl_pos,
               "closed_loop_orientation_error_deg": cl_ori}
    np.savez_compressed(folder / f"ik_{task}.npz", **columns)
    with open(folder / f"ik_{task}.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(list(columns))
        writer.writerows([[f"{x:.10g}" for x in row] for row in zip(*columns.values())])


def stats(x) -> tuple[float, float, float]:
    return float(np.max(x)), float(np.median(x)), float(x[-1])


def table_rows(task, result, index, sol: IKSolution, solver_name) -> list[dict]:
    cl_pos, cl_ori = closed_loop_errors(result, index)
    steps = result.simulated_time / result.config.control_period
    q6 = result[f"q_{WRIST[-1]}"]
    ik_q6 = sol.q[:, result.joint_names.index(WRIST[-1])]
    rows = []
    for method, pos, ori, ms, turns in (
        ("closed loop, eq. 20 (zero-reference kinematics)", cl_pos, cl_ori,
         1e3 * result.wall_time / steps, wrist_turns(q6)[1]),
        (f"InverseKinematics ({solver_name}), point by point", sol.position_error_mm,
         sol.orientation_error_deg, float(np.median(sol.build_ms + sol.solve_ms)),
         wrist_turns(ik_q6)[1]),
    ):
        rows.append({
            "task": task, "method": method, "poses": len(index),
            "pos_err_max_mm": stats(pos)[0], "pos_err_median_mm": stats(pos)[1],
            "pos_err_final_mm": stats(pos)[2], "ori_err_max_deg": stats(ori)[0],
            "ori_err_median_deg": stats(ori)[1], "ori_err_final_deg": stats(ori)[2],
            "ms_per_pose": ms, "net_joint6_turns": turns,
        })
    return rows


def write_table(rows: list[dict], out: Path) -> str:
    with open(out / "table.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "| task | method | poses | ‖e_p‖ max / median / final (mm) | φ max / median / final (deg) "
        "| ms per pose (IK: build + solve, median; closed loop: wall time per 1 ms control step) "
        "| net joint-6 turns |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['task']} | {r['method']} | {r['poses']} | {r['pos_err_max_mm']:.3g} / "
        f"{r['pos_err_median_mm']:.3g} / {r['pos_err_final_mm']:.3g} | {r['ori_err_max_deg']:.3g} / "
        f"{r['ori_err_median_deg']:.3g} / {r['ori_err_final_deg']:.3g} | {r['ms_per_pose']:.3g} | "
        f"{r['net_joint6_turns']:+.3f} |" for r in rows
    ]
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    return text


def plot_wrist_turns(result: SimulationResult, t_ik, sol: IKSolution, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for k, name in enumerate(WRIST):
        i = result.joint_names.index(name)
        line, = ax.plot(result.t, result[f"q_{name}"] / (2 * np.pi), label=f"{name} (closed loop)")
        ax.plot(t_ik, sol.q[:, i] / (2 * np.pi), "o", ms=3, color=line.get_color(),
                label=f"{name} (IK)" if k == len(WRIST) - 1 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint angle (turns)")
    ax.set_title("Spin task: the continuous-roll wrist keeps rolling (ω_d = 1 rad/s about z)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    save_figure(fig, path)


def plot_ik_vs_closed_loop(tasks: dict, path: Path) -> None:
    fig, axes = plt.subplots(2, len(tasks), figsize=(5.5 * len(tasks), 7.0), sharex="col", squeeze=False)
    floor = 1e-14  # log axes: exact zeros drawn here
    for col, (task, (result, t_ik, sol)) in enumerate(tasks.items()):
        e_p = 1e3 * np.linalg.norm(result.vectors("e_p"), axis=1)
        for row, (cl, ik, label) in enumerate((
            (e_p, sol.position_error_mm, "position error (mm)"),
            (np.degrees(result["phi"]), sol.orientation_error_deg, "orientation error (deg)"),
        )):
            ax = axes[row, col]
            ax.semilogy(result.t, np.maximum(cl, floor), label="closed loop (eq. 20)")
            ax.semilogy(t_ik, np.maximum(ik, floor), "o", ms=3, label="InverseKinematics, per pose")
            ax.set_ylabel(label)
            ax.grid(True, which="both", alpha=0.3)
            if row == 0:
                ax.set_title(task)
                ax.legend(loc="upper right")
        axes[1, col].set_xlabel("time (s)")
    save_figure(fig, path)


# ----------------------------------------------------------------------------- main


def run(out, short: bool = False, ik_period: float = 0.2, replay: bool = True,
        progress: bool = True) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    duration = SHORT_SECTION_V_DURATION if short else SECTION_V_DURATION
    runs: dict[str, SimulationResult] = {}
    for form in (FeedbackForm.QUATERNION, FeedbackForm.EULER_ROTATION):
        stem = f"section_v_{form.value}"
        title = f"Offset continuous-roll wrist, section V — e0 = {'δq' if form is FeedbackForm.QUATERNION else '2δη δq'}"
        runs[stem] = run_to_folder(section_v_config(form, duration), out, stem, title,
                                   replay=replay, progress=progress)
    turns = SHORT_TURNS if short else TURNS
    runs["spin"] = run_to_folder(spin_config(turns), out, "spin",
                                 f"Offset wrist, desired orientation spinning at ω_d = {SPIN_RATE:g} rad/s about z",
                                 replay=replay, progress=progress)
    for stem, result in runs.items():
        if not result.completed:
            print(f"{stem}: {result.message}", file=sys.stderr)

    ik = PointwiseIK()
    q_start = np.array(ARMS[ARM].q0)
    rows, plotted, summary = [], {}, {"arm": ARM, "ik_solver": ik.solver_name, "ik_period_s": ik_period}
    for task in ("section_v_quaternion", "spin"):
        result = runs[task]
        index, t, Rs, ps = desired_samples(result, ik_period)
        if progress:
            print(f"{task}: InverseKinematics on {len(t)} poses ({ik.solver_name})", file=sys.stderr)
        sol = ik.track(Rs, ps, q_start)
        cl_pos, cl_ori = closed_loop_errors(result, index)
        save_ik(out, task, t, sol, cl_pos, cl_ori, result.joint_names)
        rows += table_rows(task, result, index, sol, ik.solver_name)
        plotted[task] = (result, t, sol)
        failed = [f"t = {t[i]:g} s: {sol.status[i]}" for i in np.flatnonzero(~sol.success)]
        summary[task] = {"ik_all_success": bool(sol.success.all()), "ik_not_success": failed,
                         "ik_solve_ms_median": float(np.median(sol.solve_ms)),
                         "ik_build_ms_median": float(np.median(sol.build_ms))}
    spin, (_, t_spin, sol_spin) = runs["spin"], plotted["spin"]
    turn_counts = {}
    for name in WRIST:
        total, net = wrist_turns(spin[f"q_{name}"])
        ik_total, ik_net = wrist_turns(sol_spin.q[:, spin.joint_names.index(name)])
        turn_counts[name] = {"closed_loop_total": total, "closed_loop_net": net,
                             "ik_total": ik_total, "ik_net": ik_net}
    summary["spin_desired_turns"] = turns
    summary["wrist_turns"] = turn_counts
    summary["completed"] = {stem: r.completed for stem, r in runs.items()}
    plot_wrist_turns(spin, t_spin, sol_spin, out / "wrist_turns.png")
    plot_ik_vs_closed_loop(plotted, out / "ik_vs_closed_loop.png")
    table = write_table(rows, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return {"results": runs, "rows": rows, "summary": summary, "table": table}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/continuous_roll_wrist", help="output folder")
    parser.add_argument("--short", action="store_true",
                        help="4 s section V runs, one spin turn, IK every 0.5 s (a quick check)")
    parser.add_argument("--ik-period", type=float, default=None,
                        help="s between IK poses (default 0.2, 0.5 with --short)")
    parser.add_argument("--no-replay", action="store_true", help="skip the meshcat replays")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    ik_period = args.ik_period or (0.5 if args.short else 0.2)
    outcome = run(args.out, args.short, ik_period, replay=not args.no_replay, progress=not args.quiet)
    print(outcome["table"], end="")
    for task in ("section_v_quaternion", "spin"):
        failed = outcome["summary"][task]["ik_not_success"]
        if failed:  # the pose errors above say how much that matters
            print(f"{task}: the IK solver did not report success on {len(failed)} poses ({'; '.join(failed)})")
    desired = outcome["summary"]["spin_desired_turns"]
    print(f"spin task: desired orientation turned {desired} times about the approach axis; wrist turns "
          "(total Σ|Δq|/2π, net Δq/2π):")
    for name, c in outcome["summary"]["wrist_turns"].items():
        print(f"  {name}: closed loop {c['closed_loop_total']:.3f} total, {c['closed_loop_net']:+.3f} net; "
              f"IK {c['ik_total']:.3f} total, {c['ik_net']:+.3f} net")
    print(f"results in {Path(args.out).resolve()}")
    return 0 if all(outcome["summary"]["completed"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
