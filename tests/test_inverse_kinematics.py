"""Every inverse kinematics solution (qfb_drake.robot.inverse_kinematics) against independent checks.

Tolerances
----------
* A returned solution must reproduce the pose to 1e-10 (m and rad) by Drake's MultibodyPlant,
  not by the solver's own forward kinematics. A solution of a well-conditioned pose is exact to
  rounding: six rotation products, ~6·eps·reach ≈ 4e-15 (measured ≤ 5e-15); the solver's
  Newton polish keeps it there near its subproblems' degeneracies. 1e-10 leaves room for poses
  within ~1e-5 of a singular set, where one rounding error in a joint is amplified by 1/σ.
* The generating joint vector is found to 1e-9 (rad, every joint modulo 2π): near 1/σ·eps for
  the random poses here (σ_min/σ_max ≥ 1e-6).
* The count against Drake's InverseKinematics from 150 fixed seeds: the same solutions (each
  Drake solution within 1e-6 rad of one of ours; Drake's are exact to its 1e-9 residual).
* Singular sets: on them two solutions merge, so the pose near them is checked by its residual
  (1e-10) and by the solver finding both members of the close pair where they are at least
  SAME = 1e-7 rad apart.
"""

from __future__ import annotations

import csv
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.robot import subproblems as sp
from qfb_drake.robot import zero_reference as zr
from qfb_drake.robot.arms import ARMS, load_arm
from qfb_drake.robot.inverse_kinematics import (
    ArmInverse,
    joint_distance,
    within_limits,
    wrap,
)
from qfb_drake.task.ik_census import Census

ARMS_SOLVED = ("t3_776", "t3_776_offset")
RESIDUAL = 1e-10


class Arm:
    def __init__(self, name):
        self.name = name
        self.desc = zr.load(zr.data_file(name))
        self.ik = ArmInverse(self.desc)
        self.plant = MultibodyPlant(0.0)
        model = load_arm(self.plant, name).model
        self.plant.Finalize()
        self.hand = self.plant.GetFrameByName(ARMS[name].ee_frame, model)
        self.context = self.plant.CreateDefaultContext()

    def pose(self, q):
        R, p, _, _ = zr.forward_kinematics(self.desc, q)
        return R, p

    def residual(self, q, R, p) -> float:
        """max(‖p(q) − p‖, angle(R(q)ᵀ R)) by the plant."""
        self.plant.SetPositions(self.context, q)
        X = self.plant.CalcRelativeTransform(self.context, self.plant.world_frame(), self.hand)
        angle = RotationMatrix(R).inverse().multiply(X.rotation()).ToAngleAxis().angle()
        return max(float(np.linalg.norm(X.translation() - p)), float(angle))


@pytest.fixture(scope="module", params=ARMS_SOLVED)
def arm(request):
    return Arm(request.param)


# ----------------------------------------------------------------------------- the subproblems


def test_subproblems_solve_their_equations():
    """Each subproblem's angles, applied by Rodrigues, give what was asked (random instances)."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        u1, u2 = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
        a1, a2 = sp.Axis(u1), sp.Axis(u2)
        x = rng.normal(size=3)
        t1, t2 = rng.uniform(-np.pi, np.pi, 2)
        y = a1.rotate(np.array(t1), a2.rotate(np.array(t2), x))
        # subproblem 1: the angle taking x to Rot(u1, t1) x
        assert abs(wrap(a1.angle_to(x, a1.rotate(np.array(t1), x))[0] - t1)) < 1e-12
        # subproblem 2: both branches reproduce y; one of them is (t1, t2)
        found = []
        for sign in (1.0, -1.0):
            s1, s2, gamma2, _ = sp.two_axis_angles(a1, a2, x, y, np.array(sign))
            assert gamma2 > 0
            assert np.linalg.norm(a1.rotate(s1, a2.rotate(s2, x)) - y) < 1e-12
            found.append((s1, s2))
        assert min(max(abs(wrap(s1 - t1)), abs(wrap(s2 - t2))) for s1, s2 in found) < 1e-10
        # subproblem 3: both branches are at the distance asked
        z = rng.normal(size=3)
        d = np.linalg.norm(a1.rotate(np.array(t1), x) - z)
        three = sp.DistanceAngles(a1, x, z)
        for sign in (1.0, -1.0):
            theta, cos_beta = three(np.array(d), np.array(sign))
            assert abs(cos_beta) <= 1 and abs(np.linalg.norm(a1.rotate(theta, x) - z) - d) < 1e-12


# ----------------------------------------------------------------------------- random poses


@pytest.mark.slow  # 2000 poses per arm (~20 s for the offset wrist)
def test_every_solution_reproduces_the_pose_and_the_generating_q_is_among_them(arm):
    rng = np.random.default_rng(1988)
    worst, counts = 0.0, set()
    for _ in range(2000):
        q = rng.uniform(-np.pi, np.pi, 6)
        R, p = arm.pose(q)
        found = arm.ik.solve(R, p)
        assert min(joint_distance(found.joint_vectors(), q)) < 1e-9
        worst = max(worst, *(arm.residual(s.q, R, p) for s in found.solutions))
        counts.add(len(found))
        assert all(-np.pi < x <= np.pi for x in found.joint_vectors().ravel())
    assert worst < RESIDUAL
    assert max(counts) <= 16 and min(counts) >= 1
    if arm.ik.wrist == "spherical":  # 4 arm branches × 2 wrist branches at most
        assert max(counts) <= 8


def test_the_count_agrees_with_drake_inverse_kinematics_from_many_seeds(arm):
    """Drake's InverseKinematics from 150 fixed random seeds finds the same solutions."""
    rng = np.random.default_rng(7)
    census = Census(arm.name)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, 6)
        R, p = arm.pose(q)
        ours = arm.ik.solve(R, p).joint_vectors()
        drake = census.solutions(R, p, rng.uniform(-np.pi, np.pi, (150, 6))).q
        assert len(drake) == len(ours)
        for x in drake:
            assert min(joint_distance(x, ours)) < 1e-6


def test_unreachable_pose_has_no_solution(arm):
    R, p = arm.pose(np.zeros(6))
    assert len(arm.ik.solve(R, p + np.array([5.0, 0.0, 0.0]))) == 0


# ----------------------------------------------------------------------------- singular sets


def _offset_singular_q5(arm: Arm, q) -> float:
    """q5 in [−0.5, 0.5] where det J = 0 (the other joints of q), by bisection on det J."""
    det = lambda q5: np.linalg.det(zr.jacobian(arm.desc, np.r_[q[:4], q5, q[5:]]))
    a, b = -0.5, 0.5
    assert det(a) * det(b) < 0
    for _ in range(80):
        m = 0.5 * (a + b)
        a, b = (a, m) if det(a) * det(m) <= 0.0 else (m, b)
    return 0.5 * (a + b)


def test_spherical_wrist_singular_set_is_a_family_and_is_said():
    """q5 = 0 (axes 4 and 6 in line): flagged ``wrist``; q4 + q6 is fixed, q4 − q6 free."""
    arm = Arm("t3_776")
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 6)
        q[4] = 0.0
        R, p = arm.pose(q)
        found = arm.ik.solve(R, p)
        flagged = [s for s in found.solutions if "wrist" in s.singular]
        assert flagged and all(arm.residual(s.q, R, p) < RESIDUAL for s in found.solutions)
        for s in flagged:
            assert abs(wrap(s.q[4])) < 1e-7 and s.sigma_ratio < 1e-7
            moved = s.q + np.array([0, 0, 0, 0.7, 0, -0.7])  # along the family (u4 = u6 at q5 = 0)
            assert arm.residual(moved, R, p) < 1e-9
        same_arm = [s for s in flagged if max(abs(wrap(s.q[:3] - q[:3]))) < 1e-9]
        assert same_arm and abs(wrap(same_arm[0].q[3] + same_arm[0].q[5] - q[3] - q[5])) < 1e-9
        for offset in (1e-8, 1e-5):  # off the set: the generating q again, q4 and q6 to ~eps/q5
            q_near = np.r_[q[:4], offset, q[5:]]
            R, p = arm.pose(q_near)
            near = arm.ik.solve(R, p)
            assert min(joint_distance(near.joint_vectors(), q_near)) < 1e-9 + 1e-14 / offset
            assert all(arm.residual(s.q, R, p) < RESIDUAL for s in near.solutions)


def test_offset_wrist_is_regular_at_q5_zero_and_singular_where_det_j_vanishes():
    """Axes 4 ∥ 6 (q5 = 0) is no singularity of the offset wrist: det J = 0 lies at q5* ≠ 0 near
    it (σ_min/σ_max at q5 = 0 is ≥ 1000 × that at q5*); there two solutions merge, and at 1e-5
    from it both members of the pair are found."""
    arm = Arm("t3_776_offset")
    rng = np.random.default_rng(5)
    for _ in range(4):
        q = rng.uniform(-np.pi, np.pi, 6)
        q[4] = 0.0
        R, p = arm.pose(q)
        found = arm.ik.solve(R, p)
        nearest = found.solutions[int(np.argmin(joint_distance(found.joint_vectors(), q)))]
        assert joint_distance(nearest.q, q) < 1e-9
        q5 = _offset_singular_q5(arm, q)
        assert 0 < abs(q5) < 0.1
        sigma = np.linalg.svd(zr.jacobian(arm.desc, np.r_[q[:4], q5, q[5:]]), compute_uv=False)
        assert nearest.sigma_ratio > 1e3 * sigma[-1] / sigma[0]
        for offset, merged in ((0.0, True), (1e-5, False)):
            q_s = np.r_[q[:4], q5 + offset, q[5:]]
            R, p = arm.pose(q_s)
            found = arm.ik.solve(R, p)
            assert all(arm.residual(s.q, R, p) < RESIDUAL for s in found.solutions)
            d = np.sort(joint_distance(found.joint_vectors(), q_s))
            assert d[0] < 1e-6
            if not merged:  # the pair: the generating q and its partner, ~sqrt(offset) away
                assert d[0] < 1e-9 and 1e-7 < d[1] < 1e-2
            sigma = found.solutions[int(np.argmin(joint_distance(found.joint_vectors(), q_s)))].sigma_ratio
            assert sigma < (1e-7 if merged else 1e-4)


def test_elbow_and_shoulder_singular_sets(arm):
    """W' at the edge of reach (q3 = ±π/2) and W' 1e-9 m from axis 1: accurate, said (elbow,
    shoulder), and the generating q found."""
    rng = np.random.default_rng(11)
    q = rng.uniform(-np.pi, np.pi, 6)
    for q3 in (-np.pi / 2, np.pi / 2, -np.pi / 2 + 1e-7):
        q_e = np.r_[q[:2], q3, q[3:]]
        R, p = arm.pose(q_e)
        found = arm.ik.solve(R, p)
        assert all(arm.residual(s.q, R, p) < RESIDUAL for s in found.solutions)
        assert min(joint_distance(found.joint_vectors(), q_e)) < 1e-6
        if abs(q3) == np.pi / 2:
            assert any("elbow" in s.singular for s in found.solutions)
    # q3 that puts the wrist point on axis 1 (z), by bisection on its horizontal offset
    side = lambda q3: zr.forward_kinematics(arm.desc, np.r_[q[:2], q3, q[3:]])[3][4][:2] @ (
        np.array([math.cos(q[0]), math.sin(q[0])]))
    grid = np.linspace(-3.0, 3.0, 601)
    k = next(i for i in range(600) if side(grid[i]) * side(grid[i + 1]) <= 0)
    a, b = grid[k], grid[k + 1]
    for _ in range(80):
        m = 0.5 * (a + b)
        a, b = (a, m) if side(a) * side(m) <= 0 else (m, b)
    q_s = np.r_[q[:2], a + 1e-9, q[3:]]
    R, p = arm.pose(q_s)
    found = arm.ik.solve(R, p)
    assert all(arm.residual(s.q, R, p) < RESIDUAL for s in found.solutions)
    assert min(joint_distance(found.joint_vectors(), q_s)) < 1e-6
    assert any("shoulder" in s.singular for s in found.solutions)


# ----------------------------------------------------------------------------- input and helpers


def test_bad_input_is_a_value_error_naming_it():
    arm = Arm("t3_776_offset")
    R, p = arm.pose(np.zeros(6))
    with pytest.raises(ValueError, match="not a rotation matrix"):
        arm.ik.solve(2 * R, p)
    with pytest.raises(ValueError, match="p_WE must be a finite 3-vector"):
        arm.ik.solve(R, [np.nan, 0, 0])
    with pytest.raises(ValueError, match="R_WE must be a finite 3 × 3"):
        arm.ik.solve(np.eye(2), p)
    with pytest.raises(ValueError, match="6-joint arm"):
        ArmInverse(zr.load(zr.data_file("srs7")))
    with pytest.raises(ValueError, match="grid must be an integer"):
        ArmInverse(arm.desc, grid=3)
    d = arm.desc
    shifted = zr.ZeroReferenceDescription(d.axes, d.points + np.array([[0, 0, 0], [0.1, 0, 0], *[[0, 0, 0]] * 4]),
                                          d.hand_point, d.hand_normal, d.hand_approach)
    with pytest.raises(ValueError, match="axes 1 and 2 do not meet"):
        ArmInverse(shifted)


def test_within_limits_takes_any_turn():
    lower, upper = np.array([-1.0, -np.inf]), np.array([1.0, np.inf])
    assert within_limits([0.5, 10.0], lower, upper)
    assert within_limits([0.5 + 2 * np.pi, 0.0], lower, upper)
    assert not within_limits([1.5, 0.0], lower, upper)


# ----------------------------------------------------------------------------- the experiment


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow  # the experiment's --short mode (~1–2 min)
def test_offset_wrist_ik_experiment_short_mode(tmp_path):
    path = Path(__file__).resolve().parents[1] / "experiments" / "offset_wrist_ik.py"
    spec = importlib.util.spec_from_file_location("offset_wrist_ik", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    out = tmp_path / "owik"
    assert module.main(["--short", "--out", str(out), "--no-replay", "--quiet"]) == 0
    for row in _rows(out / "census.csv"):
        assert float(row["max_fk_residual"]) < RESIDUAL and row["generating_q_missing"] == "0"
        assert row["drake_agree"] == row["drake_poses"] == "1"
    rows = {(r["arm"], r["task"], r["method"]): r for r in _rows(out / "tracking.csv")}
    for arm in ARMS_SOLVED:  # the spin: both methods on the same branch, the same turns
        yuan, joint = rows[(arm, "spin", "Yuan eq. 20, exact inverse")], rows[(arm, "spin", "joint space, IK branch")]
        assert yuan["completed"] == "yes" and joint["switches"] == "none"
        assert float(yuan["e_p_max_mm"]) < 0.05 and float(joint["e_p_max_mm"]) < 0.05
        for name in ("joint4", "joint5", "joint6"):
            assert abs(float(yuan[f"net_turns_{name}"]) - float(joint[f"net_turns_{name}"])) < 1e-3
    # Through the offset wrist's singular set: the exact law stops where the IK branch ends.
    through = {m: r for (a, t, m), r in rows.items() if t == "tumble_through"}
    assert through["Yuan eq. 20, exact inverse"]["completed"].startswith("stopped at t = 1.0")
    assert through["Yuan eq. 20, damped inverse"]["completed"] == "yes"
    first_switch = float(through["joint space, IK branch"]["switches"].split("t = ")[1].split(" s")[0])
    assert 1.0 < first_switch < 1.03
    assert float(through["joint space, IK branch"]["sigma_ratio_min"]) < 1e-3
    for row in _rows(out / "singular.csv"):
        assert float(row["max_fk_residual"]) < RESIDUAL
    assert (out / "tracking_t3_776_offset_tumble_through.png").stat().st_size > 0
