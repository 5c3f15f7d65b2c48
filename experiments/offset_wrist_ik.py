"""The offset wrist's inverse kinematics (second paper): every solution, and joint-space tracking of it against Yuan's law.

:mod:`qfb_drake.robot.inverse_kinematics` solves the arm from its zero-reference description:
the spherical T3-776 in closed form, the offset (nonspherical continuous-roll) wrist by one
equation in q6 (derivation in its docstring). This experiment checks it and uses it.

(a) ``census``: random joint vectors → poses (both arms); every returned solution's forward
    kinematics by Drake's MultibodyPlant (not the solver's own), whether the generating q is
    among them, the number of solutions per pose and the time per pose; on some of the poses the
    count against Drake's ``InverseKinematics`` from many random seeds (``task/ik_census.py``).
(b) ``singular``: poses on and near each wrist's own singular set — the spherical wrist's q5 = 0
    (axes 4 and 6 in line: a family, only q4 + q6 fixed) and the offset wrist's det J = 0, which
    lies near q5 = 0 but not on it (found here by bisection on det J in q5): the solution count,
    the distance to the nearest other solution, σ_min/σ_max, the residual.
(c) tracking, offset arm (the T3 as the contrast): the section V circle with the desired
    orientation turning at 1 rad/s — ``spin`` about the approach (tool down, the existing
    continuous_roll_wrist task), ``tumble_near`` about the horizontal axis perpendicular to the
    approach and to axis 4 at the start (the approach sweeps through the forearm's direction:
    near the wrist's singular set twice a turn), ``tumble_through`` about that axis turned by
    0.05 rad about the approach (the path crosses the singular set). Yuan's law (eq. 20, ideal
    rate servos at 1 ms, exact inverse; damped for ``tumble_through`` too) against joint-space
    tracking of the inverse solution: the IK branch nearest the last one (within the joint
    limits when one is) followed every ``--ik-period`` s, halving the step where the branch
    moves fast; where it ends (a step that does not shrink with the time step) a branch switch
    is needed and recorded. The joint-space law θ̇ = θ̇_d + K (θ_d − θ), K = 1/s, runs on the
    same ideal rate servos at 1 ms, θ_d a cubic Hermite between the IK samples with θ̇_d = J⁻¹ V_d.
    Hand error, net wrist turns, peak joint rate against the URDF limit, switches, σ_min/σ_max.

Writes into ``--out`` (default results/offset_wrist_ik): ``census.csv/.md``, ``singular.csv/.md``,
``tracking.csv/.md``, ``tracking_<arm>_<task>.png`` and ``.npz`` (both methods' signals), the
closed-loop logs ``<arm>_<task>_<inverse>.npz/.csv/.yaml/.png``, and ``summary.json``.

    python experiments/offset_wrist_ik.py --out results/offset_wrist_ik
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from qfb_drake.experiments.continuous_roll_wrist import spin_config, wrist_turns

from qfb_drake.output.analysis import write_table
from qfb_drake.output.plots import plt, save_figure
from qfb_drake.output.run_folder import run_to_folder
from qfb_drake.robot import zero_reference as zr
from qfb_drake.robot.arms import ARMS, load_arm
from qfb_drake.robot.inverse_kinematics import (
    ArmInverse,
    joint_distance,
    within_limits,
    wrap,
)
from qfb_drake.run.config import SimulationConfig
from qfb_drake.task.ik_census import Census
from qfb_drake.task.placement import PlacedTask, place_task

ARMS_SOLVED = ("t3_776", "t3_776_offset")
TUMBLE_TURN = -0.05  # rad about the approach (down): 0.05 about the vertical, tumble_near → tumble_through
RATE = 1.0  # rad/s, every task
JOINT_GAIN = 1.0  # 1/s, the joint-space law's K
MAX_STEP, MIN_DT = 0.05, 1e-6  # rad per followed step; s, the shortest step before a switch
SINGULAR_OFFSETS = (0.0, 1e-8, 1e-5, 1e-3)  # rad of q5 from the singular set


# ----------------------------------------------------------------------------- the arms


@dataclass(frozen=True)
class Arm:
    """One arm: its description, solver, plant (for independent FK) and limits."""

    name: str
    desc: zr.ZeroReferenceDescription
    ik: ArmInverse
    plant: MultibodyPlant
    hand: object
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    context: object  # the plant's, reused by plant_pose

    @staticmethod
    def load(name: str) -> Arm:
        desc = zr.load(zr.data_file(name))
        plant = MultibodyPlant(0.0)
        model = load_arm(plant, name).model
        plant.Finalize()
        return Arm(name, desc, ArmInverse(desc), plant, plant.GetFrameByName(ARMS[name].ee_frame, model),
                   plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits(),
                   plant.GetVelocityUpperLimits(), plant.CreateDefaultContext())

    def plant_pose(self, q) -> RigidTransform:
        context = self.context
        self.plant.SetPositions(context, q)
        return self.plant.CalcRelativeTransform(context, self.plant.world_frame(), self.hand)


def pose_errors(X: RigidTransform, R_WE, p_WE) -> tuple[float, float]:
    """(‖p − p_WE‖ m, angle of R_WEᵀ R rad) of the pose X against (R_WE, p_WE)."""
    angle = RotationMatrix(R_WE).inverse().multiply(X.rotation()).ToAngleAxis().angle()
    return float(np.linalg.norm(X.translation() - p_WE)), float(angle)


# ----------------------------------------------------------------------------- (a) census


def census(arm: Arm, poses: int, drake_poses: int, seeds: int, rng) -> dict:
    """FK residuals by the plant, generating q found, counts, ms per pose; Drake's count."""
    counts, residual, missing, times = [], 0.0, 0, []
    drake = {"poses": 0, "agree": 0, "drake_only": 0, "ours_only": 0, "seeds": seeds}
    census_ik = Census(arm.name) if drake_poses else None
    for k in range(poses):
        q = rng.uniform(-np.pi, np.pi, 6)
        R, p, _, _ = zr.forward_kinematics(arm.desc, q)
        start = time.perf_counter()
        found = arm.ik.solve(R, p)
        times.append(time.perf_counter() - start)
        counts.append(len(found))
        for s in found.solutions:
            residual = max(residual, *pose_errors(arm.plant_pose(s.q), R, p))
        missing += not len(found) or min(joint_distance(found.joint_vectors(), q)) > 1e-9
        if k < drake_poses:
            result = census_ik.solutions(R, p, rng.uniform(-np.pi, np.pi, (seeds, 6)))
            ours = found.joint_vectors()
            matched = [min(joint_distance(x, ours), default=9.0) < 1e-6 for x in result.q]
            drake["poses"] += 1
            drake["agree"] += len(result.q) == len(ours) and all(matched)
            drake["drake_only"] += len(matched) - sum(matched)
            drake["ours_only"] += len(ours) - sum(matched)
    histogram = {int(n): int(c) for n, c in zip(*np.unique(counts, return_counts=True))}
    return {"arm": arm.name, "wrist": arm.ik.wrist, "poses": poses, "solutions_per_pose": histogram,
            "max_fk_residual": residual, "generating_q_missing": int(missing),
            "ms_per_pose_median": 1e3 * float(np.median(times)), **{f"drake_{k}": v for k, v in drake.items()}}


# ----------------------------------------------------------------------------- (b) singular


def singular_q5(arm: Arm, q) -> float | None:
    """The q5 nearest 0 where det J = 0 with the other joints of q (a sign change of det J on a
    grid of q5, then bisection); 0 for the spherical wrist; None if det J keeps its sign."""
    if arm.ik.wrist == "spherical":
        return 0.0
    det = lambda q5: np.linalg.det(zr.jacobian(arm.desc, np.r_[q[:4], q5, q[5:]]))
    grid = np.linspace(-np.pi, np.pi, 721)
    values = np.array([det(x) for x in grid])
    change = np.flatnonzero(values[:-1] * values[1:] <= 0.0)
    if not change.size:
        return None
    k = change[np.argmin(np.abs(grid[change]))]
    a, b = grid[k], grid[k + 1]
    for _ in range(80):
        m = 0.5 * (a + b)
        a, b = (a, m) if det(a) * det(m) <= 0.0 else (m, b)
    return 0.5 * (a + b)


def singular_rows(arm: Arm, samples: int, rng) -> list[dict]:
    rows = []
    while len(rows) < samples * len(SINGULAR_OFFSETS):
        q = rng.uniform(-np.pi, np.pi, 6)
        q5 = singular_q5(arm, q)
        if q5 is None:
            continue
        for offset in SINGULAR_OFFSETS:
            qq = np.r_[q[:4], q5 + offset, q[5:]]
            R, p, _, _ = zr.forward_kinematics(arm.desc, qq)
            found = arm.ik.solve(R, p)
            d = np.sort(joint_distance(found.joint_vectors(), qq))
            flags = [f for s in found.solutions for f in s.singular]
            rows.append({"arm": arm.name, "q5_singular": q5, "offset": offset, "solutions": len(found),
                         "nearest": float(d[0]), "second_nearest": float(d[1]) if len(d) > 1 else math.inf,
                         "sigma_ratio_min": min(s.sigma_ratio for s in found.solutions),
                         "max_fk_residual": max(max(s.position_error, s.orientation_error) for s in found.solutions),
                         "flags": " ".join(f"{f}×{flags.count(f)}" for f in sorted(set(flags))) or "-"})
    return rows


# ----------------------------------------------------------------------------- (c) tasks


def tumble_axis(arm: Arm, turn: float) -> np.ndarray:
    """The unit axis ⟂ the approach and axis 4 at the arm's start, turned by ``turn`` about the approach."""
    R, _, U, _ = zr.forward_kinematics(arm.desc, np.array(ARMS[arm.name].q0))
    a = R[:, 2]
    w = np.cross(a, U[3])
    w /= np.linalg.norm(w)
    return math.cos(turn) * w + math.sin(turn) * np.cross(a, w)  # Rodrigues, w ⟂ a


def task_config(arm: Arm, task: str, duration: float, inverse: str = "exact") -> SimulationConfig:
    if task == "spin":
        return replace(spin_config(duration * RATE / (2 * np.pi), RATE), arm=arm.name, inverse=inverse)
    axis = tumble_axis(arm, TUMBLE_TURN if task == "tumble_through" else 0.0)
    return SimulationConfig(arm=arm.name, kinematics="zero_reference", offset_angle_deg=0.0,
                            desired_angular_velocity=list(RATE * axis), duration=duration,
                            inverse=inverse)


def placed(arm: Arm, config: SimulationConfig) -> PlacedTask:
    R, p, _, _ = zr.forward_kinematics(arm.desc, np.array(ARMS[arm.name].q0))
    return place_task(RigidTransform(RotationMatrix(R), p), config)


# ----------------------------------------------------------------------------- (c) following a branch


@dataclass
class Branch:
    """The followed IK solution: knots (t, q) in time order, with the counts and switches."""

    t: list
    q: list
    count: list  # solutions at the knot
    in_limits: list  # the followed one within the joint limits
    sigma_ratio: list
    switches: list  # (t, jump in rad, solutions at t, the new one within the limits)


def _choose(arm: Arm, task: PlacedTask, t: float, q_last):
    """The solution at t nearest q_last (unwrapped), preferring ones within the limits."""
    X = task.desired_pose(t)
    found = arm.ik.solve(X.rotation().matrix(), X.translation())
    if not len(found):
        return None
    Q = q_last + wrap(found.joint_vectors() - q_last)
    inside = np.array([within_limits(x, arm.lower, arm.upper) for x in Q])
    step = np.max(np.abs(Q - q_last), axis=1)
    i = int(np.argmin(np.where(inside, step, np.inf))) if inside.any() else int(np.argmin(step))
    return Q[i], float(step[i]), len(found), bool(inside[i]), found.solutions[i].sigma_ratio


def follow(arm: Arm, task: PlacedTask, times, q_start) -> Branch:
    """Follow one branch along ``times``, halving a step longer than MAX_STEP down to MIN_DT."""
    branch = Branch([], [], [], [], [], [])
    q, t_last, lost = np.asarray(q_start, float), times[0], False
    pending = list(times[::-1])
    while pending:
        t = pending.pop()
        chosen = _choose(arm, task, t, q)
        if chosen is None:  # no solution at all: recorded once per stretch
            if not lost:
                branch.switches.append((t, math.inf, 0, False))
            lost, t_last = True, t
            continue
        q_new, step, count, inside, sigma = chosen
        if step > MAX_STEP and t - t_last > MIN_DT:
            pending += [t, 0.5 * (t + t_last)]
            continue
        if step > MAX_STEP:
            branch.switches.append((t, step, count, inside))
        q, t_last, lost = q_new, t, False
        for field, value in (("t", t), ("q", q), ("count", count), ("in_limits", inside), ("sigma_ratio", sigma)):
            getattr(branch, field).append(value)
    return branch


# ----------------------------------------------------------------------------- (c) the joint-space law


def _hermite(t, t0, t1, q0, q1, v0, v1):
    """The cubic Hermite (position, velocity) between (t0, q0, v0) and (t1, q1, v1)."""
    h = t1 - t0
    s = (t - t0) / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = (6 * s**2 - 6 * s) / h, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / h, 3 * s**2 - 2 * s
    return h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1, d00 * q0 + d10 * v0 + d01 * q1 + d11 * v1


def knot_rates(arm: Arm, task: PlacedTask, branch: Branch) -> np.ndarray:
    """θ̇_d = J⁻¹ V_d at every knot (V_d = [ω_d; ṗ_d], eq. 23's ω_d and the circle's ṗ_d)."""
    rates = []
    for t, q in zip(branch.t, branch.q):
        V = np.concatenate((task.w_WD_W, task.circle(t)[1]))
        rates.append(np.linalg.lstsq(zr.jacobian(arm.desc, q), V, rcond=1e-12)[0])
    return np.array(rates)


def joint_space_run(arm: Arm, task: PlacedTask, branch: Branch, duration: float, h: float,
                    log_period: float) -> dict:
    """θ̇ = θ̇_d + K (θ_d − θ) on ideal rate servos at period h; logged every log_period."""
    knots_t, knots_q, rates = np.array(branch.t), np.array(branch.q), knot_rates(arm, task, branch)
    switched = {float(s[0]) for s in branch.switches}
    every = max(1, round(log_period / h))
    q, log = knots_q[0].copy(), {k: [] for k in ("t", "q", "v", "e_p", "phi")}
    for k in range(round(duration / h) + 1):
        t = k * h
        j = min(int(np.searchsorted(knots_t, t, side="right")) - 1, len(knots_t) - 2)
        if float(knots_t[j + 1]) in switched:  # across a switch θ_d is held, then jumps
            q_d, v_d = knots_q[j], np.zeros(6)
        else:
            q_d, v_d = _hermite(t, knots_t[j], knots_t[j + 1], knots_q[j], knots_q[j + 1], rates[j], rates[j + 1])
        v = v_d + JOINT_GAIN * (q_d - q)
        if k % every == 0:
            X = task.desired_pose(t)
            R, p, _, _ = zr.forward_kinematics(arm.desc, q)
            e_p, phi = pose_errors(RigidTransform(RotationMatrix(R), p), X.rotation().matrix(), X.translation())
            for name, value in (("t", t), ("q", q.copy()), ("v", v), ("e_p", e_p), ("phi", phi)):
                log[name].append(value)
        q = q + h * v
    return {k: np.array(v) for k, v in log.items()}


# ----------------------------------------------------------------------------- (c) side by side


def _row(arm: Arm, task: str, method: str, t, e_p, phi, q, v, completed: str, switches: str, sigma) -> dict:
    names = ("joint4", "joint5", "joint6")
    turns = [wrist_turns(q[:, i])[1] for i in (3, 4, 5)]
    return {"arm": arm.name, "task": task, "method": method, "duration_s": float(t[-1]) if len(t) else 0.0,
            "completed": completed, "e_p_max_mm": 1e3 * float(np.max(e_p)), "e_p_median_mm": 1e3 * float(np.median(e_p)),
            "phi_max_deg": float(np.degrees(np.max(phi))), "phi_median_deg": float(np.degrees(np.median(phi))),
            **{f"net_turns_{n}": x for n, x in zip(names, turns)},
            "peak_rate_over_limit": float(np.max(np.abs(v) / arm.velocity)),
            "sigma_ratio_min": float(np.min(sigma)), "switches": switches}


def closed_loop(arm: Arm, task: str, duration: float, inverse: str, out: Path, replay: bool, progress: bool):
    config = task_config(arm, task, duration, inverse)
    stem = f"{arm.name}_{task}_{inverse}"
    result = run_to_folder(config, out, stem, f"{arm.name}, {task}: Yuan's law (eq. 20), {inverse} inverse",
                           replay=replay, progress=progress, report_page=None)
    q, v = result.joint_positions(), np.stack([result[f"v_{n}"] for n in result.joint_names], axis=1)
    e_p = np.linalg.norm(result.vectors("e_p"), axis=1)
    row = _row(arm, task, f"Yuan eq. 20, {inverse} inverse", result.t, e_p, result["phi"], q, v,
               "yes" if result.completed else result.message, "-",
               result["sigma_min"] / result["sigma_max"])
    return row, result


def joint_space(arm: Arm, task: str, duration: float, ik_period: float, h: float, log_period: float):
    config = task_config(arm, task, duration)
    placed_task = placed(arm, config)
    start = time.perf_counter()
    branch = follow(arm, placed_task, np.arange(0.0, duration + 0.5 * ik_period, ik_period),
                    np.array(ARMS[arm.name].q0))
    ik_seconds = time.perf_counter() - start
    log = joint_space_run(arm, placed_task, branch, duration, h, log_period)
    switches = "; ".join(
        f"t = {t:.4f} s: " + (f"{jump:.2f} rad to one of {n} solutions{'' if inside else ', outside the limits'}"
                              if n else "no solution") for t, jump, n, inside in branch.switches) or "none"
    row = _row(arm, task, "joint space, IK branch", log["t"], log["e_p"], log["phi"], log["q"], log["v"],
               "yes", switches, np.array(branch.sigma_ratio))
    outside = ~np.array(branch.in_limits[:-1])
    row["outside_limits_s"] = float(np.sum(np.diff(branch.t)[outside]))
    row["ik_ms_per_knot"] = 1e3 * ik_seconds / len(branch.t)
    row["knots"] = len(branch.t)
    return row, log, branch


def plot_tracking(arm: Arm, task: str, results: dict, log, branch: Branch, path: Path) -> None:
    """Hand errors, wrist joints and σ_min/σ_max of the closed-loop runs ``results`` (label →
    result) and of the joint-space run, with the branch switches marked."""
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 9.0), sharex=True)
    floor = 1e-12
    series = [(label, r.t, np.linalg.norm(r.vectors("e_p"), axis=1), r["phi"], r.joint_positions(),
               r["sigma_min"] / r["sigma_max"]) for label, r in results.items()]
    series.append(("joint space", log["t"], log["e_p"], log["phi"], log["q"], None))
    for label, t, e_p, phi, q, sigma in series:
        line, = axes[0].semilogy(t, np.maximum(1e3 * e_p, floor), label=f"‖e_p‖ mm, {label}")
        axes[0].semilogy(t, np.maximum(np.degrees(phi), floor), "--", color=line.get_color(), label=f"φ deg, {label}")
        for i, style in zip((3, 4, 5), ("-", "--", ":")):
            axes[1].plot(t, q[:, i] / (2 * np.pi), style, color=line.get_color(), label=f"joint{i + 1}, {label}")
        if sigma is not None:
            axes[2].semilogy(t, np.maximum(sigma, floor), color=line.get_color(), label=label)
    axes[2].semilogy(branch.t, np.maximum(branch.sigma_ratio, floor), ":", color="black", label="the IK branch")
    axes[0].set_ylabel("hand error")
    axes[1].set_ylabel("wrist joints (turns)")
    axes[2].set_ylabel("σ_min/σ_max")
    axes[2].set_xlabel("time (s)")
    for t, *_ in branch.switches:
        for ax in axes:
            ax.axvline(t, color="red", alpha=0.5, lw=1)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_title(f"{arm.name}, {task}: task space vs joint space (red: a branch switch is needed)")
    save_figure(fig, path)


# ----------------------------------------------------------------------------- main


@dataclass(frozen=True)
class Sizes:
    poses: int = 2000
    drake_poses: int = 30
    seeds: int = 200
    singular: int = 20
    spin: float = 4 * 2 * math.pi  # s: four turns
    tumble: float = 2 * math.pi  # s: one turn


SHORT = Sizes(poses=30, drake_poses=1, seeds=30, singular=2, spin=1.5, tumble=1.5)
TASKS = {"t3_776_offset": ("spin", "tumble_near", "tumble_through"), "t3_776": ("spin", "tumble_near")}


def tracking(arms: dict, sizes: Sizes, ik_period: float, out: Path, replay: bool, progress: bool) -> list[dict]:
    rows = []
    for name, tasks in TASKS.items():
        arm = arms[name]
        for task in tasks:
            duration = sizes.spin if task == "spin" else sizes.tumble
            if progress:
                print(f"{name} {task}: closed loop and joint-space tracking ({duration:.3g} s)", file=sys.stderr)
            results = {}
            for inverse in ("exact", "damped") if task == "tumble_through" else ("exact",):
                row, results[f"Yuan, {inverse}"] = closed_loop(arm, task, duration, inverse, out, replay, progress)
                rows.append(row)
            result = results["Yuan, exact"]
            h, log_period = result.config.control_period, result.config.log_period
            js_row, log, branch = joint_space(arm, task, duration, ik_period, h, log_period)
            rows.append(js_row)
            np.savez_compressed(out / f"tracking_{name}_{task}.npz", knots_t=branch.t, knots_q=branch.q,
                                knots_count=branch.count, knots_sigma_ratio=branch.sigma_ratio,
                                **{f"joint_space_{k}": v for k, v in log.items()})
            plot_tracking(arm, task, results, log, branch, out / f"tracking_{name}_{task}.png")
    return rows


def run(out, sizes: Sizes = Sizes(), ik_period: float = 0.01, replay: bool = True,
        progress: bool = True, seed: int = 1988) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    arms = {name: Arm.load(name) for name in ARMS_SOLVED}
    if progress:
        print(f"census: {sizes.poses} poses per arm, Drake on {sizes.drake_poses} × {sizes.seeds} seeds", file=sys.stderr)
    census_rows = [census(arm, sizes.poses, sizes.drake_poses, sizes.seeds, rng) for arm in arms.values()]
    for row in census_rows:
        row["solutions_per_pose"] = " ".join(f"{n}:{c}" for n, c in row["solutions_per_pose"].items())
    singular = [r for arm in arms.values() for r in singular_rows(arm, sizes.singular, rng)]
    rows = tracking(arms, sizes, ik_period, out, replay, progress)
    tables = {stem: write_table(data, out, stem)
              for stem, data in (("census", census_rows), ("singular", singular), ("tracking", rows))}
    q5 = np.array([abs(r["q5_singular"]) for r in singular if r["arm"] == "t3_776_offset" and r["offset"] == 0.0])
    summary = {"census": census_rows, "tracking": rows, "ik_period_s": ik_period,
               "offset_singular_q5_abs_max": float(q5.max()), "offset_singular_q5_abs_median": float(np.median(q5))}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return {"tables": tables, "summary": summary, "singular": singular}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/offset_wrist_ik", help="output folder")
    parser.add_argument("--short", action="store_true",
                        help="30 poses, one Drake census pose, 1.5 s tasks, IK every 0.02 s (a quick check)")
    parser.add_argument("--ik-period", type=float, default=None, help="s between IK knots (default 0.01; 0.02 with --short)")
    parser.add_argument("--no-replay", action="store_true", help="skip the meshcat replays")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    ik_period = args.ik_period or (0.02 if args.short else 0.01)
    if not (math.isfinite(ik_period) and 1e-4 <= ik_period <= 1.0):
        parser.error(f"--ik-period must be in [1e-4, 1] s; got {ik_period}")
    outcome = run(args.out, SHORT if args.short else Sizes(), ik_period, not args.no_replay, not args.quiet)
    for stem, text in outcome["tables"].items():
        print(f"{stem}:\n{text}")
    print(f"results in {Path(args.out).resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
