r"""Every inverse kinematics solution of a 6R arm from its zero-reference description.

The seed's second paper ("Kinematics of a robot with continuous roll wrist") derives, by the
zero-reference-position method (:mod:`qfb_drake.robot.zero_reference`), the kinematics of an arm
whose wrist rolls without limit because axis 6 is offset from axes 4 and 5 by s along axis 5.
That wrist is not spherical, so position no longer decouples from orientation — the reason Yuan
(section I) gives for controlling in task space. This module solves both wrists of the project
from the description alone (axes ``u_i``, points ``r_i``, hand point ``p`` and frame ``R_WE(0)``),
all branches, with angles in (−π, π].

**Notation.** ``T_i`` rotates by ``q_i`` about the line (u_i, r_i), ``R_i`` is its rotation;
a prime marks the current value of a zero-position point or axis. Given the hand pose
(R_WE, p_WE), the whole product is known:

    R_1⋯R_6 = R_WE R_WE(0)ᵀ =: R,    T_1⋯T_6 x = R (x − p) + p_WE =: T(x).

**Structure the method needs** (checked when a solver is built; ValueError otherwise):
axes 1 and 2 meet at the shoulder O (T_1, T_2 fix O); axes 4 and 5 meet at the wrist point
W (T_4, T_5 fix W); O and W off axis 3. The T3-776 has both; its spherical wrist has W on
axis 6 too, the offset wrist (``t3_776_offset``) has axis 6 through B = W + s u_5 instead.

**The wrist point.** Because T_4 T_5 fix W, ``W' = T_1 T_2 T_3 W = T(T_6⁻¹ W)``:

* spherical wrist (W on axis 6, T_6 W = W): ``W' = T(W)`` — known; position decouples;
* offset wrist: ``W'(q_6) = T(r_6 + Rot(u_6, −q_6)(W − r_6))`` — W' runs round a circle of
  radius s about axis 6 (centre B' = T(B)) as the unknown q_6 runs round. This is the
  zero-reference form of the paper's observation: the hand pose fixes B' and axis 6, and W'
  lies on the circle of points at distance s from B' perpendicular to axis 6.

**Joints 1–3 from W'** (both wrists; Paden–Kahan subproblems, :mod:`.subproblems`):
``‖W' − O‖ = ‖T_3 W − O‖`` gives q_3 (subproblem 3, two branches: elbow σ3 = ±1); then
``R_1 R_2 (T_3 W − O) = W' − O`` gives q_1, q_2 (subproblem 2, two branches: shoulder
σ2 = ±1). A branch exists where the subproblem's cosine is in [−1, 1] (W' within reach) and its
square root's argument ≥ 0.

**Joints 4–6.** With ``M = (R_1 R_2 R_3)ᵀ R`` the wrist must satisfy

* spherical: ``R_4 R_5 R_6 = M``: ``R_4 R_5 u_6 = M u_6`` gives q_4, q_5 (subproblem 2, two
  branches: wrist σ5 = ±1), then q_6 (subproblem 1) — at most 2 × 2 × 2 = 8 solutions, closed
  form;
* offset: ``R_4 R_5 = M R_6ᵀ``. A rotation is a product Rot(u_4, ·) Rot(u_5, ·) iff it keeps the
  angle between u_4 and u_5 (apply it to u_5: R_4 u_5 must have u_4 · R_4 u_5 = u_4 · u_5), so
  q_6 must solve the **one equation in one wrist angle**

      g(q_6) = u'_4 · u'_5 − u_4 · u_5 = 0,   u'_4 = R_1 R_2 R_3 u_4,   u'_5 = R Rot(u_6, −q_6) u_5,

  on each of the four arm branches (u'_4 depends on q_6 through W'(q_6)). Geometrically: axis 4
  must be perpendicular to axis 5, i.e. to the line from W' to B'. Each root gives q_4 from
  R_4 u_5 = M R_6ᵀ u_5 and q_5 from the rest (subproblem 1, unique).

**Finding every root** (:func:`qfb_drake.robot.branch_roots.every_root`). g is smooth on each
branch's domain (the arcs of the circle where W' is within reach), but not in q_6 at an arc's
end, where two elbow (or shoulder) branches meet like ``A ± B √(θ_e − q_6)``; and it swings by
O(1) where W' passes close to axis 1. The search samples g on a grid of :data:`GRID` angles per
branch, follows every arc's end in ``t = ±√(θ_e − q_6)`` and every swing densely, refines
each sign change by regula falsi and each local minimum of |g| that could dip to zero by
zooming in (pairs of close roots; double roots, where two solutions merge and J is singular).

**Checked.** A root gives a candidate; the acos and atan2 of the subproblems lose digits where
they degenerate (at an arc's end, W' near axis 1) although J itself may be regular there, so a
candidate between :data:`EXACT` and :data:`POLISH_FROM` from the pose gets up to :data:`POLISH_STEPS` Newton steps
``q ← q + J⁻¹ [ω; v]`` (zero-reference J, each step kept only if it lowers the error), and is
a solution when forward kinematics then reproduces the pose to :data:`ACCEPT` (a sign change
across a jump is no root; this drops it). Solutions closer than :data:`SAME` (every joint,
modulo 2π) are one.

**Singular sets, said per solution** (``Solution.singular`` names a degenerate subproblem;
``Solution.sigma_ratio`` = σ_min/σ_max of J says how near a singular configuration it is):

* ``wrist`` (spherical): axis 6 in line with axis 4 (q5 = 0 on the T3) — J is singular and only
  q_4 + q_6 is determined (u_4 = u_6 at zero); one member of the family is returned per branch.
* the offset wrist's own singular set is **not** where axes 4 and 6 are parallel (J is regular
  there: q_4 and q_6 move the hand differently, the offset s apart) but where det J = 0, which
  lies near q5 = 0 at a q5* that depends on the whole arm (experiments/offset_wrist_ik.py
  measures it). There two solutions merge: a double root of g (``double root`` when it is found
  touching zero rather than as two sign changes; closer than :data:`SAME` they are one).
* ``elbow``: W' at the edge of reach — the two elbow branches meet. For the spherical wrist J is
  singular there; for the offset wrist it need not be (the other joints move W' along the circle).
* ``shoulder``: W' on axis 1 — q_1 is arbitrary for the spherical wrist (a family; one member
  returned). For the offset wrist it is again no singularity of J, but g swings there; the
  search samples the swing densely, down to a swing 1e-14 rad wide: a pose whose circle passes
  through axis 1 itself (to ~1e-14 m) may lose the solutions inside the swing.

Runs are cheap enough to call per pose (bench/inverse_kinematics_cost.py measures them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qfb_drake.robot import subproblems as sp
from qfb_drake.robot.branch_roots import every_root
from qfb_drake.robot.zero_reference import ZeroReferenceDescription, evaluate

#: Samples of q_6 on [0, 2π) per branch for the offset wrist's root search.
GRID = 256
#: A candidate is a solution when FK reproduces the pose to this (m and rad).
ACCEPT = 1e-10
#: Candidates between EXACT and POLISH_FROM from the pose (m, rad) get up to POLISH_STEPS Newton steps.
EXACT, POLISH_FROM, POLISH_STEPS = 1e-13, 1e-6, 3
#: Two solutions are one when every joint differs by less than this (rad, modulo 2π).
SAME = 1e-7
#: Axes meet when they pass closer than this (m); a vector is on an axis closer than this.
GEOMETRY_TOLERANCE = 1e-9
#: A subproblem is degenerate (a singular set) when its free quantity is below this.
DEGENERATE = 1e-7
_BRANCHES = np.array([(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)])  # (σ3, σ2)


@dataclass(frozen=True)
class Solution:
    """One joint vector that puts the hand at the pose asked for."""

    q: np.ndarray  # (6,), rad, each in (−π, π]
    branch: tuple  # (σ3 elbow, σ2 shoulder, σ5 wrist) spherical; (σ3, σ2, root index) offset
    position_error: float  # m, ‖p_WE(q) − p_WE‖ by forward kinematics
    orientation_error: float  # rad, angle of R_WE(q)ᵀ R_WE
    sigma_ratio: float  # σ_min/σ_max of J(q)
    singular: tuple[str, ...] = ()  # the singular sets it lies on (module docstring)


@dataclass(frozen=True)
class Solutions:
    """All solutions of one pose (possibly none: out of reach)."""

    solutions: tuple[Solution, ...]
    wrist: str  # "spherical" or "offset"

    def __len__(self) -> int:
        return len(self.solutions)

    def joint_vectors(self) -> np.ndarray:
        return np.array([s.q for s in self.solutions]).reshape(-1, 6)


def wrap(angle):
    """Angles in (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, float), 2.0 * np.pi)


def joint_distance(a, b) -> np.ndarray:
    """Largest joint difference modulo 2π between joint vectors (rows broadcast)."""
    return np.max(np.abs(wrap(np.asarray(a) - np.asarray(b))), axis=-1)


def within_limits(q, lower, upper) -> bool:
    """Whether some q_i + 2πk lies in [lower_i, upper_i] for every joint (±inf allowed)."""
    q, lower, upper = (np.asarray(x, float) for x in (q, lower, upper))
    k = np.ceil((lower - q) / (2.0 * np.pi))  # smallest k with q + 2πk ≥ lower
    candidate = np.where(np.isfinite(lower), q + 2.0 * np.pi * k, q)
    return bool(np.all(candidate <= upper + 1e-12))


def _meeting_point(u_a, r_a, u_b, r_b, what: str) -> np.ndarray:
    """The point where two lines meet; ValueError if they do not."""
    n = np.cross(u_a, u_b)
    if np.linalg.norm(n) < GEOMETRY_TOLERANCE:
        raise ValueError(f"{what} are parallel; the method needs them to meet in one point")
    d = r_b - r_a
    gap = abs(d @ n) / np.linalg.norm(n)
    if gap > GEOMETRY_TOLERANCE:
        raise ValueError(f"{what} do not meet (they pass {gap:.3g} m apart)")
    t = np.cross(d, u_b) @ n / (n @ n)  # r_a + t u_a is the closest point on line a
    return r_a + t * u_a


def _distance_to_axis(point, u, r) -> float:
    d = point - r
    return float(np.linalg.norm(d - u * (u @ d)))


def _pose(R_WE, p_WE) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R_WE, dtype=float)
    p = np.asarray(p_WE, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"R_WE must be a finite 3 × 3 rotation matrix; got shape {R.shape}")
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-9 or np.linalg.det(R) < 0.0:
        raise ValueError("R_WE is not a rotation matrix (RᵀR ≠ I or det R < 0)")
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"p_WE must be a finite 3-vector; got {p.tolist()}")
    return R, p


# --------------------------------------------------------------------------------------------
# The solver
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Arm:
    """Joints 1–3 of a batch of candidates (arrays of one shape)."""

    q1: np.ndarray
    q2: np.ndarray
    q3: np.ndarray
    elbow: np.ndarray  # sin²β of subproblem 3 (< 0: out of reach; 0: the elbow branches meet)
    reach: np.ndarray  # γ²/ρ² of subproblem 2 (< 0: no solution; 0: the shoulder branches meet)
    shoulder: np.ndarray  # ‖z⊥‖/ρ of subproblem 2 (0: q1 arbitrary)

    @property
    def margin(self) -> np.ndarray:
        """≥ 0 where the branch exists."""
        return np.minimum(self.elbow, self.reach)

    def partner(self, branch):
        """The branch (index into _BRANCHES) this one meets where its margin reaches 0."""
        return np.where(self.elbow <= self.reach, branch ^ 2, branch ^ 1)


@dataclass(frozen=True)
class _Pose:
    """The known product R_1⋯R_6 = R and, for the offset wrist, W'(q6) and u'_5(q6) as
    ``c0 + c1 cos q6 + c2 sin q6`` (module docstring)."""

    R: np.ndarray
    wrist_point: tuple
    axis5: tuple

    @staticmethod
    def at(value: tuple, theta) -> np.ndarray:
        c0, c1, c2 = value
        return c0 + np.cos(theta)[..., None] * c1 + np.sin(theta)[..., None] * c2


class ArmInverse:
    """All inverse kinematics solutions of one arm (module docstring): ``solve(R_WE, p_WE)``."""

    def __init__(self, desc: ZeroReferenceDescription, grid: int = GRID):
        if desc.num_joints != 6:
            raise ValueError(f"inverse kinematics needs a 6-joint arm; '{desc.name}' has {desc.num_joints}")
        if not (isinstance(grid, int) and grid >= 16):
            raise ValueError(f"grid must be an integer ≥ 16; got {grid!r}")
        self.desc, self.grid = desc, grid
        u, r = desc.axes, desc.points
        self.axes, self.r = tuple(sp.Axis(x) for x in u), r
        self.O = _meeting_point(u[0], r[0], u[1], r[1], "axes 1 and 2")
        self.W = _meeting_point(u[3], r[3], u[4], r[4], "axes 4 and 5")
        for what, point in (("the shoulder point (axes 1, 2)", self.O), ("the wrist point (axes 4, 5)", self.W)):
            if _distance_to_axis(point, u[2], r[2]) < GEOMETRY_TOLERANCE:
                raise ValueError(f"{what} lies on axis 3: q3 would not change its distance")
        self.offset = _distance_to_axis(self.W, u[5], r[5])  # s: 0 for a spherical wrist
        self.wrist = "spherical" if self.offset < GEOMETRY_TOLERANCE else "offset"
        self.c45 = float(u[3] @ u[4])
        self._elbow = sp.DistanceAngles(self.axes[2], self.W - r[2], self.O - r[2])
        # Fixed unit vectors perpendicular to u5 (offset: q5) and to u6 (spherical: q6).
        self._v5, self._v6 = _perpendicular(u[4]), _perpendicular(u[5])

    def solve(self, R_WE, p_WE) -> Solutions:
        """Every solution for the hand pose (R_WE, p_WE) (W: the description's base frame)."""
        R_WE, p_WE = _pose(R_WE, p_WE)
        R = R_WE @ self.desc.R_WE0.T  # R_1⋯R_6
        T = lambda x: R @ (x - self.desc.hand_point) + p_WE  # T_1⋯T_6
        if self.wrist == "spherical":
            found = self._spherical(R, T(self.W))
        else:
            axis6, r6 = self.axes[5], self.r[5]
            c0, c1, c2 = axis6.circle_terms(self.W - r6)  # Rot(u6, −q6): sin term negated
            wrist_point = (T(r6 + c0), R @ c1, -(R @ c2))
            c0, c1, c2 = axis6.circle_terms(self.desc.axes[4])
            found = self._offset(_Pose(R, wrist_point, (R @ c0, R @ c1, -(R @ c2))))
        return Solutions(self._checked(found, R_WE, p_WE), self.wrist)

    # ----------------------------------------------------------------------- joints 1–3

    def _arm(self, W_now, s3, s2) -> _Arm:
        """Joints 1–3 putting the wrist point at ``W_now`` (..., 3), branches s3, s2 = ±1."""
        a1, a2, a3 = self.axes[:3]
        r3, O, W = self.r[2], self.O, self.W
        y = W_now - O
        rho = np.sqrt(sp.dot(y, y))
        q3, cos_beta = self._elbow(rho, s3)
        x = a3.rotate(q3, W - r3) + (r3 - O)  # T3 W − O
        q1, q2, gamma2, z_perp = sp.two_axis_angles(a1, a2, x, y, s2)
        elbow = 1.0 - cos_beta * cos_beta
        return _Arm(q1, q2, q3, elbow, gamma2 / (rho * rho), z_perp / rho)

    def _to_link3(self, arm: _Arm, v):
        """(R_1 R_2 R_3)ᵀ v."""
        a1, a2, a3 = self.axes[:3]
        return a3.rotate(-arm.q3, a2.rotate(-arm.q2, a1.rotate(-arm.q1, v)))

    # ----------------------------------------------------------------------- spherical wrist

    def _spherical(self, R, W_now) -> list:
        """Closed form: W' = T(W); 4 arm branches × 2 wrist branches."""
        a4, a5, a6 = self.axes[3:]
        s3, s2, s5 = (np.repeat(_BRANCHES[:, 0], 2), np.repeat(_BRANCHES[:, 1], 2),
                      np.tile([1.0, -1.0], 4))
        arm = self._arm(np.broadcast_to(W_now, (8, 3)), s3, s2)
        target = self._to_link3(arm, R @ a6.u)  # M u6
        q4, q5, gamma2, z_perp = sp.two_axis_angles(a4, a5, a6.u, target, s5)
        v_goal = a5.rotate(-q5, a4.rotate(-q4, self._to_link3(arm, R @ self._v6)))
        q6 = a6.angle_to(self._v6, v_goal)[0]
        ok = (arm.margin >= -DEGENERATE ** 2) & (gamma2 >= -DEGENERATE ** 2)
        return [(np.array((arm.q1[i], arm.q2[i], arm.q3[i], q4[i], q5[i], q6[i])),
                 (int(s3[i]), int(s2[i]), int(s5[i])),
                 _flags(arm, i) + (("wrist",) if z_perp[i] < DEGENERATE else ()))
                for i in np.flatnonzero(ok)]

    # ----------------------------------------------------------------------- offset wrist

    def _g(self, theta, branch, pose: _Pose):
        """(g(q6), joints 1–3) on branches ``branch`` (rows of _BRANCHES) at q6 = ``theta``."""
        signs = _BRANCHES[branch]
        arm = self._arm(pose.at(pose.wrist_point, theta), signs[..., 0], signs[..., 1])
        a2, a3 = self.axes[1:3]
        u5_link2 = a2.rotate(-arm.q2, self.axes[0].rotate(-arm.q1, pose.at(pose.axis5, theta)))
        return sp.dot(a3.rotate(arm.q3, self.axes[3].u), u5_link2) - self.c45, arm

    def _offset(self, pose: _Pose) -> list:
        """The roots of g on every branch (module docstring), then joints 4 and 5."""
        def g_and_margin(t, b):
            g, arm = self._g(t, b, pose)
            return g, arm.margin, arm.partner(b), arm.shoulder

        theta, branch, double = every_root(g_and_margin, 4, self.grid, ACCEPT)
        arm = self._g(theta, branch, pose)[1]
        q4, q5 = self._wrist_45(arm, theta, pose.R)
        return [(np.array((arm.q1[i], arm.q2[i], arm.q3[i], q4[i], q5[i], theta[i])),
                 (*(int(x) for x in _BRANCHES[branch[i]]), i),
                 _flags(arm, i) + (("double root",) if double[i] else ()))
                for i in range(theta.size)]

    def _wrist_45(self, arm: _Arm, q6, R):
        """q4 from R_4 u_5 = M R_6ᵀ u_5, then q5 from the rest (subproblem 1)."""
        a4, a5, a6 = self.axes[3:]
        M_u5 = self._to_link3(arm, a6.rotate(-q6, a5.u) @ R.T)
        q4 = a4.angle_to(a5.u, M_u5)[0]
        M_v = self._to_link3(arm, a6.rotate(-q6, self._v5) @ R.T)
        q5 = a5.angle_to(self._v5, a4.rotate(-q4, M_v))[0]
        return q4, q5

    def _checked(self, found, R_WE, p_WE) -> tuple[Solution, ...]:
        """Candidates that forward kinematics confirms, one per distinct joint vector."""
        kept: list[Solution] = []
        for q, branch, flags in found:
            q, now, position_error, orientation_error = _polish(self.desc, wrap(q), R_WE, p_WE)
            if max(position_error, orientation_error) > ACCEPT:
                continue
            if any(joint_distance(s.q, q) < SAME for s in kept):
                continue
            sigma = np.linalg.svd(now.Jv_V_WE_W, compute_uv=False)
            kept.append(Solution(q, branch, position_error, orientation_error,
                                 float(sigma[-1] / sigma[0]), flags))
        return tuple(kept)


def _pose_error(desc, q, R_WE, p_WE):
    now = evaluate(desc, q)
    D = R_WE @ now.R_WE.T
    w = 0.5 * np.array((D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]))
    angle = math.atan2(np.linalg.norm(w), 0.5 * (np.trace(D) - 1.0))
    return now, np.concatenate((w, p_WE - now.p_WE_W)), float(np.linalg.norm(p_WE - now.p_WE_W)), angle


def _polish(desc, q, R_WE, p_WE):
    """``(q, evaluation, position error, orientation error)`` after up to POLISH_STEPS Newton
    steps ``q ← q + J⁻¹ [ω; v]`` (module docstring), each kept only if it lowers the error."""
    now, twist, position_error, angle = _pose_error(desc, q, R_WE, p_WE)
    error = max(position_error, angle)
    for _ in range(POLISH_STEPS if EXACT < error < POLISH_FROM else 0):
        try:
            q_new = wrap(q + np.linalg.solve(now.Jv_V_WE_W, twist))
        except np.linalg.LinAlgError:
            break
        trial = _pose_error(desc, q_new, R_WE, p_WE)
        if max(trial[2], trial[3]) >= error:
            break
        q, (now, twist, position_error, angle) = q_new, trial
        error = max(position_error, angle)
    return q, now, position_error, angle


def _flags(arm: _Arm, i) -> tuple[str, ...]:
    return ((("elbow",) if np.sqrt(max(arm.elbow[i], 0.0)) < DEGENERATE else ())
            + (("shoulder",) if arm.shoulder[i] < DEGENERATE else ()))


def _perpendicular(u: np.ndarray) -> np.ndarray:
    e = np.eye(3)[int(np.argmin(np.abs(u)))]
    v = e - u * (u @ e)
    return v / np.linalg.norm(v)
