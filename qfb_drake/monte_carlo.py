"""Monte Carlo over SO(3): every law × feedback form × sign policy from random initial errors.

Initial errors are drawn uniformly on the unit quaternions S³ (a normalised 4-D Gaussian),
which is uniform on SO(3) *and* on the two hemispheres: for half of the draws the desired
quaternion starts in the hemisphere opposite to the measured one (δη(0) < 0), which is what
the CONTINUOUS policy must cope with. Draw i is a pure function of ``(seed, i)``, so a run is
reproducible whatever the order, the number of processes, or interruptions.

Each run uses the free hand (``arm: free_hand``, J = I: eqs. 21–24 / 35–36 exactly, no arm
singularity) and records: converged (physical error angle φ = 2 acos|δη| below ``tolerance``
at T), the convergence time (the last time φ was at or above the tolerance), the total rotation
travelled by the hand, the final φ and the number of sign switches. Results go to a CSV with
one row per run, appended as runs finish; a restarted study skips the runs already in it.
"""

from __future__ import annotations

import csv
import multiprocessing
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qfb_drake.analysis import quaternion_columns, total_rotation
from qfb_drake.config import FeedbackForm, Law, SimulationConfig
from qfb_drake.systems.quaternion_error import SignPolicy

FIELDS = (
    "law", "feedback", "sign_policy", "index", "seed", "axis_x", "axis_y", "axis_z", "angle_deg",
    "deta0", "completed", "converged", "t_converge", "total_rotation_deg", "final_angle_deg",
    "switches", "wall_s", "message",
)


@dataclass(frozen=True)
class Study:
    """What to run: N draws per case, their seed, and the run settings."""

    n: int = 1000
    seed: int = 0
    duration: float = 30.0  # s
    control_period: float = 0.01  # s; the error is O(K0 h) relative (1% at 10 ms)
    tolerance_deg: float = 1.0
    K0: float = 1.0  # rate law gain (the acceleration law uses eq. 40/44 with k0 = 1)
    Kw: float = 2.0  # acceleration law

    def cases(self) -> list[tuple[Law, FeedbackForm, SignPolicy]]:
        return [(law, form, policy) for law in Law for form in FeedbackForm for policy in SignPolicy]


def initial_error(seed: int, index: int) -> tuple[np.ndarray, float, bool]:
    """Draw ``index``: (axis, angle in [0, 180] deg, desired in the opposite hemisphere?)."""
    q = np.random.default_rng([seed, index]).normal(size=4)
    q /= np.linalg.norm(q)
    opposite = bool(q[0] < 0.0)
    if opposite:
        q = -q
    angle = 2.0 * np.arccos(min(q[0], 1.0))
    axis = q[1:] if np.linalg.norm(q[1:]) > 0 else np.array([0.0, 0.0, 1.0])
    return axis / np.linalg.norm(axis), float(np.degrees(angle)), opposite


def run_one(task: tuple[Study, str, str, str, int]) -> dict:
    """Simulate one (case, draw) and measure it; never raises for a failed run."""
    from qfb_drake.simulate import simulate  # imported in the worker process

    study, law, feedback, policy, index = task
    axis, angle, opposite = initial_error(study.seed, index)
    config = SimulationConfig(
        arm="free_hand", law=law, feedback=feedback, sign_policy=policy, offset_axis=list(axis),
        offset_angle_deg=angle, flip_desired_quaternion=opposite,
        K0=study.K0 if law == "rate" else None, Kw=study.Kw, duration=study.duration,
        control_period=study.control_period, log_period=0.02,
    )
    start = time.perf_counter()
    result = simulate(config)
    wall = time.perf_counter() - start
    t = result.t
    phi = 2.0 * np.arccos(np.clip(np.abs(result["deta"]), 0.0, 1.0))
    tolerance = np.radians(study.tolerance_deg)
    above = np.nonzero(phi >= tolerance)[0]
    converged = bool(result.completed and phi[-1] < tolerance)
    t_converge = (float(t[above[-1] + 1]) if len(above) else 0.0) if converged else float("nan")
    q_WE = quaternion_columns(result)
    return {
        "law": law, "feedback": feedback, "sign_policy": policy, "index": index, "seed": study.seed,
        "axis_x": axis[0], "axis_y": axis[1], "axis_z": axis[2], "angle_deg": angle,
        "deta0": float(result["deta"][0] * result["h"][0]),  # before the policy's sign
        "completed": result.completed, "converged": converged, "t_converge": t_converge,
        "total_rotation_deg": float(np.degrees(total_rotation(q_WE))),
        "final_angle_deg": float(np.degrees(phi[-1])), "switches": int(result["switch_count"][-1]),
        "wall_s": wall, "message": result.message,
    }


def _key(row) -> tuple:
    return (str(row["law"]), str(row["feedback"]), str(row["sign_policy"]), int(row["index"]))


def read_rows(path: Path) -> list[dict]:
    """The rows already in a results CSV (an absent file has none)."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run_study(study: Study, out, workers: int = 2, progress: bool = True) -> list[dict]:
    """Run every (case, draw) not yet in ``out/runs.csv``; return all rows, sorted by key."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "runs.csv"
    existing = read_rows(path)
    for row in existing:
        if int(row["seed"]) != study.seed:
            raise ValueError(f"{path} holds runs of seed {row['seed']}, not {study.seed}; use another --out")
    done = {_key(r) for r in existing}
    tasks = [(study, law.value, form.value, policy.value, i)
             for law, form, policy in study.cases() for i in range(study.n)
             if (law.value, form.value, policy.value, i) not in done]
    new_file = not path.exists()
    start = time.perf_counter()
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        if new_file:
            writer.writeheader()
        if tasks:
            results = (map(run_one, tasks) if workers <= 1 else
                       multiprocessing.get_context("spawn").Pool(workers).imap_unordered(run_one, tasks, chunksize=2))
            for k, row in enumerate(results, 1):
                writer.writerow(row)
                f.flush()
                if progress:
                    elapsed = time.perf_counter() - start
                    eta = elapsed / k * (len(tasks) - k)
                    end = "\r" if sys.stderr.isatty() else "\n"
                    if end == "\r" or k % max(1, len(tasks) // 20) == 0 or k == len(tasks):
                        sys.stderr.write(f"monte carlo: {k}/{len(tasks)} runs ({len(done)} resumed), "
                                         f"{elapsed:6.0f} s, eta {eta:6.0f} s{end}")
            if progress and sys.stderr.isatty():
                sys.stderr.write("\n")
    rows = [r for r in read_rows(path) if int(r["index"]) < study.n]
    return sorted(rows, key=_key)


def summarize(rows: list[dict]) -> list[dict]:
    """Per case: runs, fraction converged, convergence-time and rotation statistics."""
    summary = []
    for key in sorted({_key(r)[:3] for r in rows}):
        case = [r for r in rows if _key(r)[:3] == key]
        converged = np.array([r["converged"] in (True, "True") for r in case])
        times = np.array([float(r["t_converge"]) for r in case])[converged]
        rotation = np.array([float(r["total_rotation_deg"]) for r in case])
        angle = np.array([float(r["angle_deg"]) for r in case])
        summary.append({
            "law": key[0], "feedback": key[1], "sign_policy": key[2], "runs": len(case),
            "fraction_converged": float(converged.mean()),
            "t_converge_median": float(np.median(times)) if len(times) else float("nan"),
            "t_converge_p90": float(np.percentile(times, 90)) if len(times) else float("nan"),
            "rotation_mean_deg": float(rotation.mean()),
            "excess_rotation_max_deg": float(np.max(rotation - angle)),
            "runs_rotating_over_200_deg": int(np.sum(rotation > 200.0)),
            "switches_total": int(sum(int(r["switches"]) for r in case)),
        })
    return summary


