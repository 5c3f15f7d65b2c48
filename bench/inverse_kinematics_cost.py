"""Cost of every inverse kinematics solution of a pose: the closed form, the offset wrist's search, Drake.

For both T3-776 arms, on the same fixed random poses (forward kinematics of uniform joint
vectors):

* ``all solutions``: ``ArmInverse.solve`` (qfb_drake.robot.inverse_kinematics) — the spherical
  wrist's closed form, the offset wrist's one-equation search — ms per pose;
* ``one Drake solve``: ``ArmKinematics.solve`` (Drake's ``InverseKinematics``, SNOPT, the pose
  imposed exactly; what qfb_drake.task.ik_census calls per seed) from one random seed — ms per
  solve, and the fraction of seeds that converge;
* ``Drake, k seeds``: the census over ``--seeds`` seeds per pose that finds as many solutions
  as the search (checked on ``--census-poses`` poses): ms per pose.

``ArmInverse.solve`` is timed pose by pose, the two arms interleaved (A B A B ...) for
``--rounds`` rounds: median, mean and 90th percentile over all; the Drake timings are one pass.
Benchmarks never assert speed.

    python bench/inverse_kinematics_cost.py     # prints a table, writes bench/results/inverse_kinematics_cost.json
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench_output import machine, write_result
from pydrake.math import RigidTransform, RotationMatrix

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from qfb_drake.robot import zero_reference as zr  # noqa: E402
from qfb_drake.robot.inverse_kinematics import ArmInverse  # noqa: E402
from qfb_drake.task.ik_census import Census  # noqa: E402

HERE = Path(__file__).resolve().parent
ARMS = ("t3_776", "t3_776_offset")


def poses(desc, count: int, seed: int = 1988):
    rng = np.random.default_rng(seed)
    return [zr.forward_kinematics(desc, rng.uniform(-np.pi, np.pi, 6))[:2] for _ in range(count)]


def solve_all(ik: ArmInverse, sample) -> list[float]:
    """ms of ArmInverse.solve for each pose of the sample."""
    times = []
    for R, p in sample:
        start = time.perf_counter()
        ik.solve(R, p)
        times.append(1e3 * (time.perf_counter() - start))
    return times


def drake_solves(census: Census, sample, seed: int = 7) -> tuple[float, float]:
    """(ms per solve, converged fraction) of one Drake solve per pose from a random seed."""
    rng = np.random.default_rng(seed)
    converged, start = 0, time.perf_counter()
    for R, p in sample:
        q = census.kinematics.solve(rng.uniform(-np.pi, np.pi, 6), X_WT=RigidTransform(RotationMatrix(R), p))
        converged += q is not None
    return 1e3 * (time.perf_counter() - start) / len(sample), converged / len(sample)


def census_cost(arm: str, ik: ArmInverse, sample, seeds: int) -> dict:
    """ms per pose of the census and how often it found as many solutions as the search."""
    census, rng = Census(arm), np.random.default_rng(11)
    complete, start = 0, time.perf_counter()
    for R, p in sample:
        found = census.solutions(R, p, rng.uniform(-np.pi, np.pi, (seeds, 6)))
        complete += len(found.q) == len(ik.solve(R, p))
    return {"census_ms_per_pose": 1e3 * (time.perf_counter() - start) / len(sample),
            "census_complete": complete, "census_poses": len(sample), "seeds": seeds}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=200, help="random poses per timing loop")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved repeats (median)")
    parser.add_argument("--drake-poses", type=int, default=50, help="poses for the one-solve timing")
    parser.add_argument("--census-poses", type=int, default=5, help="poses for the census timing")
    parser.add_argument("--seeds", type=int, default=200, help="seeds per census pose")
    parser.add_argument("--out", default=str(HERE / "results" / "inverse_kinematics_cost.json"))
    args = parser.parse_args(argv)
    arms = {arm: (ArmInverse(zr.load(zr.data_file(arm))), poses(zr.load(zr.data_file(arm)), args.poses))
            for arm in ARMS}
    times = {arm: [] for arm in ARMS}
    for arm, (ik, sample) in arms.items():  # warm up
        solve_all(ik, sample[:10])
    for _ in range(args.rounds):
        for arm, (ik, sample) in arms.items():
            times[arm] += solve_all(ik, sample)
    rows = []
    for arm, (ik, sample) in arms.items():
        ms, converged = drake_solves(Census(arm), sample[:args.drake_poses])
        row = {"arm": arm, "wrist": ik.wrist, "all_solutions_ms_per_pose": statistics.median(times[arm]),
               "all_solutions_ms_mean": statistics.fmean(times[arm]),
               "all_solutions_ms_p90": float(np.percentile(times[arm], 90)),
               "drake_ms_per_solve": ms, "drake_converged_fraction": converged,
               **census_cost(arm, ik, sample[:args.census_poses], args.seeds)}
        rows.append(row)
        print(f"{arm:<14} {ik.wrist:<9} all solutions {row['all_solutions_ms_per_pose']:6.2f} ms/pose median "
              f"({row['all_solutions_ms_mean']:.2f} mean, {row['all_solutions_ms_p90']:.2f} p90) | "
              f"one Drake solve {ms:6.2f} ms ({100 * converged:.0f} % converge) | Drake census "
              f"{row['census_ms_per_pose']:8.0f} ms/pose ({args.seeds} seeds; complete on "
              f"{row['census_complete']}/{row['census_poses']})")
    result = {
        "what": "ms per pose (ArmInverse.solve: pose by pose, interleaved rounds; Drake: one pass)",
        "poses": args.poses, "rounds": args.rounds,
        **machine(), "rows": rows,
    }
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
