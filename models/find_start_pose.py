"""Find the section-V start pose q0 of each arm and report cond(J) along the task (dev tool).

The task (Yuan 1988, section V): the hand follows a circle of radius 0.2 m in the vertical
plane y = centre_y at 0.1 m/s (one revolution = 4 pi s = 12.57 s), starting at phase 0,
p0 = centre + (0.2, 0, 0), then through centre + (0, 0, 0.2).  The desired orientation is
constant, tool down: R_WH_desired = RotY(pi) (n = -x, s = +y, a = -z).  The arm starts at p0
with R_WH = RotZ(+90 deg) R_WH_desired, i.e. 90 deg off about the world vertical.

Method
  1. Damped-least-squares (DLS) Newton solves from fixed seeds (random for the T3-776,
     elbow-bent postures for the srs7) give the distinct solutions at (p0, R_start) inside the
     joint limits.
  2. For each candidate, continuation along the task keeps the branch: the yaw error is removed
     at p0 (R = RotZ(psi) R_desired, psi = 90 -> 0 deg), then the circle is traced once at
     R_desired; also once at each intermediate yaw psi = 15, 30, ..., 90 deg, since the
     controller converges while moving.  Each step starts from the previous q and applies
     minimum-norm (pseudo-inverse) corrections, which is what resolved-rate control does on
     the redundant arm.  Candidates are screened with 2.5 deg steps; the best is re-run with
     0.5 deg steps and also circled 3 times (about the 40 s run of T3-776.md).
  3. cond(J) = sigma_max / sigma_min of the 6 x n spatial-velocity Jacobian
     (CalcJacobianSpatialVelocity, kV, hand origin, world).  q0 is the candidate with the
     smallest worst-case cond(J) that keeps every joint inside its limits (near-ties go to the
     smaller |q0|).  The script says whether qfb_drake.arms.ARMS still matches.

    python models/find_start_pose.py            # every arm
    python models/find_start_pose.py srs7       # one arm
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from qfb_drake.arms import ARMS, load_arm  # noqa: E402

RADIUS = 0.20  # m
SPEED = 0.10  # m/s
PERIOD = 2 * math.pi * RADIUS / SPEED  # 12.566 s
R_DESIRED = np.diag([-1.0, 1.0, -1.0])  # tool down: n = -x, s = +y, a = -z
START_YAW_DEG = 90.0


def rot_z(deg: float) -> np.ndarray:
    return RotationMatrix.MakeZRotation(math.radians(deg)).matrix()


@dataclass(frozen=True)
class Task:
    arm: str
    centre: tuple[float, float, float]
    random_seeds: int = 0  # DLS seeds drawn uniformly inside the joint box (fixed RNG)
    posture_seeds: tuple[tuple[float, ...], ...] = ()  # DLS seeds, degrees

    def point(self, phase: float) -> np.ndarray:
        return np.array(self.centre) + RADIUS * np.array([math.cos(phase), 0.0, math.sin(phase)])


def srs7_postures() -> tuple[tuple[float, ...], ...]:
    """Elbow-bent seeds facing the start point: both elbow signs, three swivels, six q7."""
    azimuth = math.degrees(math.atan2(SRS7_CENTRE[1], SRS7_CENTRE[0] + RADIUS))
    return tuple((azimuth, sign * 40.0, swivel, sign * 90.0, -swivel, sign * 50.0, q7)
                 for sign in (1.0, -1.0) for swivel in (-30.0, 0.0, 30.0)
                 for q7 in (-150.0, -90.0, -30.0, 30.0, 90.0, 150.0))


# Chosen set-ups (see models/README.md).  t3_776: the centre suggested in T3-776.md.  srs7:
# plane y = 0.5, beside the base, so that the shoulder-wrist distance (elbow angle) varies
# little round the circle; with the plane through the base (y = 0) the 0.4 m circle needs
# the elbow to go from nearly straight to beyond its 120 deg limit.
SRS7_CENTRE = (0.0, 0.5, 0.3)
TASKS = {
    "t3_776": Task("t3_776", (1.6, 0.3, 0.4), random_seeds=64),
    # Same arm, offset continuous-roll wrist: the same centre and seeds as the t3_776.
    "t3_776_offset": Task("t3_776_offset", (1.6, 0.3, 0.4), random_seeds=64),
    "srs7": Task("srs7", SRS7_CENTRE, posture_seeds=srs7_postures()),
}


class Kinematics:
    """Hand pose and Jacobian of one arm, on a plant loaded through qfb_drake.arms."""

    def __init__(self, arm: str):
        self.plant = MultibodyPlant(0.0)
        load_arm(self.plant, arm)
        self.plant.Finalize()
        self.context = self.plant.CreateDefaultContext()
        self.hand = self.plant.GetFrameByName("hand")
        self.n = self.plant.num_positions()
        self.lower = self.plant.GetPositionLowerLimits()
        self.upper = self.plant.GetPositionUpperLimits()

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.plant.SetPositions(self.context, q)
        X = self.hand.CalcPoseInWorld(self.context)
        return X.rotation().matrix(), X.translation()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        self.plant.SetPositions(self.context, q)
        world = self.plant.world_frame()
        return self.plant.CalcJacobianSpatialVelocity(
            self.context, JacobianWrtVariable.kV, self.hand, np.zeros(3), world, world)

    def cond(self, q: np.ndarray) -> float:
        s = np.linalg.svd(self.jacobian(q), compute_uv=False)
        return float(s[0] / s[-1])

    def error(self, q, R_target, p_target) -> np.ndarray:
        """[rotation vector of R_target R^T; p_target - p], world frame."""
        R, p = self.pose(q)
        aa = RotationMatrix(R_target @ R.T).ToAngleAxis()
        return np.concatenate([aa.angle() * aa.axis(), p_target - p])

    def solve(self, q, R_target, p_target, damping=1e-6, iterations=60, tol=1e-11):
        """Newton steps dq = J^T (J J^T + damping I)^-1 e (minimum norm). None if no converge."""
        q = np.array(q, float)
        for _ in range(iterations):
            e = self.error(q, R_target, p_target)
            if np.linalg.norm(e) < tol:
                return q
            J = self.jacobian(q)
            step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
            scale = min(1.0, 0.5 / max(np.linalg.norm(step), 1e-12))  # limit big jumps
            q = q + scale * step
        return q if np.linalg.norm(self.error(q, R_target, p_target)) < 1e-9 else None

    def within_limits(self, q, margin=0.0) -> bool:
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))


def wrap(q: np.ndarray, kin: Kinematics) -> np.ndarray:
    """Wrap angles of unlimited (continuous) joints into (-pi, pi]."""
    q = np.array(q, float)
    free = np.isinf(kin.lower)
    q[free] = -((-q[free] + math.pi) % (2 * math.pi) - math.pi)
    return q


@dataclass
class PathReport:
    q0: np.ndarray
    ok: bool  # every step converged inside the joint limits
    max_cond_yaw: float = math.inf  # yaw 90 -> 0 deg at p0
    max_cond_circle: float = math.inf  # one revolution at R_desired
    max_cond_all: float = math.inf  # also the circles at intermediate yaws 15, 30, ..., 90 deg
    min_cond: float = 0.0
    q_desired: np.ndarray | None = None  # q at (p0, R_desired), end of the yaw path
    q_after_circle: np.ndarray | None = None
    q_min: np.ndarray | None = None  # joint ranges visited (all paths)
    q_max: np.ndarray | None = None


def follow(kin: Kinematics, task: Task, q0: np.ndarray, step_deg: float = 0.5) -> PathReport:
    """Continuation from q0: yaw 90 -> 0 deg at p0, then circles (at yaw 0, 15, ..., 90 deg)."""
    visited = [q0]

    def track(q, targets):
        conds = []
        for R, p in targets:
            q = kin.solve(q, R, p)
            if q is None or not kin.within_limits(q):
                return None, conds
            conds.append(kin.cond(q))
            visited.append(q)
        return q, conds

    p0 = task.point(0.0)
    yaws = np.arange(START_YAW_DEG, -1e-9, -step_deg)  # 90, 89.5, ..., 0
    q_at_yaw, q, conds_yaw = {START_YAW_DEG: q0}, q0, [kin.cond(q0)]
    for yaw in yaws[1:]:
        q, c = track(q, [(rot_z(yaw) @ R_DESIRED, p0)])
        if q is None:
            return PathReport(q0, ok=False)
        conds_yaw += c
        q_at_yaw[round(float(yaw), 6)] = q
    phases = np.radians(np.arange(step_deg, 360.0 + 1e-9, step_deg))
    circles = {}
    for yaw in (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0):
        R = rot_z(yaw) @ R_DESIRED
        q_end, c = track(q_at_yaw[yaw], [(R, task.point(phase)) for phase in phases])
        if q_end is None:
            return PathReport(q0, ok=False)
        circles[yaw] = (q_end, c)
    every = conds_yaw + [x for _, c in circles.values() for x in c]
    return PathReport(
        q0, True, max(conds_yaw), max(circles[0.0][1]), max(every), min(every),
        q_at_yaw[0.0], circles[0.0][0], np.min(visited, axis=0), np.max(visited, axis=0))


def candidates(kin: Kinematics, task: Task) -> list[np.ndarray]:
    """Distinct in-limit solutions at (p0, R_start) from the task's seeds."""
    rng = np.random.default_rng(1988)
    lo = np.where(np.isinf(kin.lower), -math.pi, kin.lower)
    hi = np.where(np.isinf(kin.upper), math.pi, kin.upper)
    seeds = [np.radians(s) for s in task.posture_seeds]
    seeds += [rng.uniform(lo, hi) for _ in range(task.random_seeds)]
    R_start = rot_z(START_YAW_DEG) @ R_DESIRED
    found: list[np.ndarray] = []
    for seed in seeds:
        q = kin.solve(seed, R_start, task.point(0.0), damping=1e-4, iterations=300)
        if q is None:
            continue
        q = wrap(q, kin)
        # Continuous joints: +pi and -pi (any 2 pi apart) are the same solution.
        if kin.within_limits(q) and all(np.linalg.norm(wrap(q - f, kin)) > 1e-3 for f in found):
            found.append(q)
    return found


def search(arm: str, verbose: bool = True) -> PathReport:
    """Screen all candidates with 2.5 deg steps; re-run the best one with 0.5 deg steps."""
    task, kin = TASKS[arm], Kinematics(arm)
    found = candidates(kin, task)
    screened = [r for r in (follow(kin, task, q, step_deg=2.5) for q in found) if r.ok]
    # Lowest worst-case cond(J); near-ties (1e-3) go to the smaller |q0|.
    screened.sort(key=lambda r: (round(r.max_cond_all, 3), float(np.linalg.norm(r.q0))))
    if verbose:
        print(f"== {arm}: centre {task.centre}, p0 = {tuple(task.point(0.0).round(6).tolist())}")
        print(f"   {len(found)} distinct start solutions, {len(screened)} stay feasible; best:")
        for r in screened[:4]:
            print(f"   max cond yaw {r.max_cond_yaw:6.3f} circle {r.max_cond_circle:6.3f} "
                  f"all {r.max_cond_all:6.3f}  q0 (deg) {np.degrees(r.q0).round(1)}")
    if not screened:
        raise RuntimeError(f"{arm}: no feasible start pose")
    best = follow(kin, task, screened[0].q0, step_deg=0.5)
    assert best.ok
    if verbose:
        R, p = kin.pose(best.q0)
        R_start = rot_z(START_YAW_DEG) @ R_DESIRED
        print(f"   q0 (rad) = ({', '.join(repr(float(x)) for x in best.q0)})")
        print(f"   q0 (deg) = {np.degrees(best.q0).round(3)}")
        print(f"   hand at q0: |p - p0| = {np.linalg.norm(p - task.point(0.0)):.1e} m, "
              f"|R - R_start| = {np.abs(R - R_start).max():.1e}")
        print(f"   cond(J) at q0 {kin.cond(best.q0):.3f}; max over yaw path "
              f"{best.max_cond_yaw:.3f}, circle at R_desired {best.max_cond_circle:.3f}, incl. circles at intermediate "
              f"yaws {best.max_cond_all:.3f}; min {best.min_cond:.3f}")
        print(f"   q at (p0, R_desired) (deg) = {np.degrees(best.q_desired).round(3)}")
        print(f"   circle closes in joint space: "
              f"|q_after - q_before| = {np.linalg.norm(best.q_after_circle - best.q_desired):.1e}")
        print(f"   joint ranges visited (deg): min {np.degrees(best.q_min).round(1)}")
        print(f"                               max {np.degrees(best.q_max).round(1)}")
        q_end, worst = keep_circling(kin, task, best.q_desired, LONG_RUN_REVOLUTIONS)
        print(f"   {LONG_RUN_REVOLUTIONS} revolutions ({LONG_RUN_REVOLUTIONS * PERIOD:.1f} s) at "
              f"R_desired: max cond {worst:.3f}, final q (deg) {np.degrees(q_end).round(1)}")
        spec = ARMS[arm]
        same = (len(spec.q0) == kin.n and np.allclose(spec.q0, best.q0, atol=1e-9)
                and np.allclose(spec.circle_centre, task.centre))
        print(f"   qfb_drake.arms.ARMS[{arm!r}] {'matches' if same else 'DIFFERS - update it'}")
    return best


LONG_RUN_REVOLUTIONS = 3  # ~ the 40 s run of T3-776.md


def keep_circling(kin: Kinematics, task: Task, q: np.ndarray, revolutions: int,
                  step_deg: float = 0.5) -> tuple[np.ndarray, float]:
    """Several revolutions at R_desired (shows the redundant arm's self-motion drift)."""
    worst = kin.cond(q)
    for phase in np.radians(np.arange(step_deg, 360.0 * revolutions + 1e-9, step_deg)):
        q = kin.solve(q, R_DESIRED, task.point(phase))
        if q is None or not kin.within_limits(q):
            return q, math.inf
        worst = max(worst, kin.cond(q))
    return q, worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("arms", nargs="*", help=f"arms to search (default: {' '.join(TASKS)})")
    args = parser.parse_args(argv)
    unknown = set(args.arms) - set(TASKS)
    if unknown:
        parser.error(f"unknown arm(s) {sorted(unknown)}; choose from {list(TASKS)}")
    for arm in args.arms or TASKS:
        search(arm)
    return 0


if __name__ == "__main__":
    sys.exit(main())
