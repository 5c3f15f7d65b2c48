"""A start configuration q0 from which the whole requested task is feasible (``qfb pose``).

:func:`find_start_pose` searches with Drake's ``InverseKinematics``
(:mod:`pydrake.multibody.inverse_kinematics`, solved by SNOPT); :func:`check_start_pose` checks
a given q0 (a registered arm's, or ``q0:`` of the configuration) the same way, and
:func:`qfb_drake.task.fit.start_pose_for` is what a run calls for a model without a registered q0
(it also searches the placement: :mod:`qfb_drake.task.fit`).

The start
    The hand's tool axis (``tool_axis``, in the hand frame E; default ``+z``, the approach
    vector a of Yuan's R = [n s a], which is also the ROS ``tool0`` convention) points along
    ``tool_direction`` (in W; default ``(0, 0, −1)``: pointing down), with the hand's origin at
    the start position p_WE(0). The rotation about the tool axis is left to the search. The
    start position is, in this order:

    1. ``start_position`` if given;
    2. with ``task_frame: world``, the circle's start point (plus ``position_offset``: the hand
       starts that far from p_d(0)) of the circle centred at ``circle.centre`` if given, else
       at a registered arm's ``circle_centre`` (``qfb_drake.robot.arms``), else at the workspace
       point W below (so the path, not only its first point, lies in front of the base);
    3. with ``task_frame: hand`` (the path is then placed from the hand): W itself.

    The workspace point is ``W = p_S + f · reach · x_B``, where p_S is the shoulder (the origin
    of the second joint on the chain from the world to E), ``reach`` the sum of the distances
    between consecutive joint origins from the shoulder to E (the reach from the shoulder,
    stretched out), ``f = reach_fraction`` (default 0.5) and x_B the base body's x axis made
    horizontal (W's x if it is vertical).

The task
    The configuration's task is placed at that start (:func:`qfb_drake.task.placement.place_task`) and
    sampled (:func:`qfb_drake.task.placement.sample_task`): the closing of the start error at t = 0 (the
    hand turning from q_WE(0) to q_WD(0) the shortest way, and moving by ``position_offset``),
    then the whole path over ``duration`` with 1, 0.5 and 0 of the start error left (the
    controller converges while it moves). Consecutive samples differ by at most 2 cm and 2.5°
    (5 cm and 6° while screening seeds).

Feasible
    IK is solved at every sample, warm-started from the previous sample's solution, with a cost
    ‖q − q_previous‖² (for n > 6 this follows the self-motion as the pseudo-inverse does,
    locally); the pose is imposed exactly (three points of E on their targets, regular
    equality constraints; residual below 1e-9 m and rad is required) and the joints within
    their limits. At every sample cond(J) = σ_max/σ_min of the 6 × n spatial-velocity Jacobian
    of E (``CalcJacobianSpatialVelocity``, kV, about E's origin, expressed in W; m and rad)
    must stay below ``cond_bound`` (default 30), and no joint may move more than
    ``max_joint_step`` (default 0.5 rad) between samples (a larger step is a jump to another
    IK branch, which a continuous run cannot make).

The search
    Seeds: the model's default positions, then ``seeds − 1`` (default 32 in all) drawn uniformly
    inside the joint limits (±π for continuous joints) by ``numpy.random.default_rng(rng_seed)``
    (default 1988): deterministic. Each seed gives a start solution (continuous joints wrapped
    into (−π, π], duplicates dropped); each is screened along the coarsely sampled task; the one
    with the smallest maximum cond(J) among the feasible ones (near-ties, 1e-3, to the smaller
    ‖q0‖) is checked again on the fine samples (if it fails there, the next feasible one) and
    returned. Cost: about 1 ms per sample (SNOPT), e.g. 1–3 s for the 40 s section-V task.
    The check is kinematic: the run's own self-motion (n > 6) and dynamics may differ.

Only the joints on the chain from the world to E (less ``locked_joints``) move; any other joint
(gripper fingers) stays at its default position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import SnoptSolver, SolverOptions

from qfb_drake.robot.arms import ARMS, FREE_HAND, load_arm, resolve_arm
from qfb_drake.robot.chain import chain_to_world
from qfb_drake.robot.hand_models import PlantHand
from qfb_drake.robot.inverse_kinematics import wrap
from qfb_drake.robot.joint_positions import configured_q0
from qfb_drake.core.choices import TaskFrame
from qfb_drake.task.placement import PlacedTask, TaskSamples, place_task, sample_task

DEFAULT_TOOL_AXIS = (0.0, 0.0, 1.0)  # in E: the approach vector a (z)
DEFAULT_TOOL_DIRECTION = (0.0, 0.0, -1.0)  # in W: pointing down
DEFAULT_COND_BOUND = 30.0
DEFAULT_SEEDS = 32
MAX_SEEDS = 10_000  # each seed is an inverse-kinematics solve and a stored start
DEFAULT_RNG_SEED = 1988
DEFAULT_REACH_FRACTION = 0.5
DEFAULT_FRACTIONS = (0.0, 0.5, 1.0)
DEFAULT_MAX_JOINT_STEP = 0.5  # rad between consecutive samples
FINE_STEPS = (0.02, 2.5)  # m, deg between samples: the reported check
SCREEN_STEPS = (0.05, 6.0)  # m, deg: screening the seeds
POSE_TOLERANCE = 1e-9  # m and rad: IK residual accepted at a sample
_TIE = 1e-3


class NoStartPose(ValueError):
    """No IK seed reaches the task's start within the joint limits: this task placement does
    not fit the arm (as opposed to bad input, a plain ValueError)."""


# --------------------------------------------------------------------------------------------
# The arm: the controlled chain, its Jacobian and IK
# --------------------------------------------------------------------------------------------


class ArmKinematics:
    """Hand pose, Jacobian of the controlled joints, and pose IK for one plant and frame E."""

    def __init__(self, plant: MultibodyPlant, frame_E, locked_joints=()):
        self.plant, self.frame_E, self.hand = plant, frame_E, PlantHand(plant, frame_E)
        self.context = self.hand.workspace()
        self._ik_context = plant.CreateDefaultContext()
        self.q_default = plant.GetPositions(self.context).copy()
        chain = [j for j in chain_to_world(plant, frame_E.body()) if j.num_positions() > 0]
        bad = [j.name() for j in chain if j.num_positions() != 1 or j.num_velocities() != 1]
        if bad:
            raise ValueError(f"the chain to '{frame_E.name()}' has joints with more than one degree "
                             f"of freedom ({', '.join(bad)}); only revolute/prismatic chains are supported")
        controlled = [j for j in chain if j.name() not in set(locked_joints)]
        self.names = tuple(j.name() for j in controlled)
        self.q_index = np.array([j.position_start() for j in controlled], dtype=int)
        self.v_index = np.array([j.velocity_start() for j in controlled], dtype=int)
        self.fixed_index = np.setdiff1d(np.arange(plant.num_positions()), self.q_index)
        if len(controlled) < 6:
            raise ValueError(f"the chain from the world to '{frame_E.name()}' has {len(controlled)} "
                             "controlled joints; a 6-D hand task needs at least 6")
        self.lower = plant.GetPositionLowerLimits()[self.q_index]
        self.upper = plant.GetPositionUpperLimits()[self.q_index]
        self.chain = controlled
        self._solver = SnoptSolver()
        self._options = SolverOptions()
        if self._solver.available() and self._solver.enabled():
            self._options.SetOption(self._solver.solver_id(), "Major feasibility tolerance", 1e-10)
            self._options.SetOption(self._solver.solver_id(), "Major optimality tolerance", 1e-8)
        else:  # pragma: no cover - Drake's wheels ship SNOPT
            from pydrake.solvers import IpoptSolver
            self._solver = IpoptSolver()
            self._options.SetOption(self._solver.solver_id(), "tol", 1e-12)

    @property
    def n(self) -> int:
        return len(self.q_index)

    def full(self, q: np.ndarray) -> np.ndarray:
        """The plant's position vector with the controlled joints at ``q``."""
        x = self.q_default.copy()
        x[self.q_index] = q
        return x

    def pose(self, q: np.ndarray) -> RigidTransform:
        return self.hand.pose(self.context, self.full(q))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6 × n: [ω; v] of E (about its origin, in W) per controlled joint velocity."""
        return self.hand.jacobian(self.context, self.full(q))[:, self.v_index]

    def cond(self, q: np.ndarray) -> float:
        s = np.linalg.svd(self.jacobian(q), compute_uv=False)
        return float(s[0] / s[-1]) if s[-1] > 0.0 else math.inf

    def margins(self, q: np.ndarray) -> np.ndarray:
        """Distance to the nearer limit per joint (rad or m; inf if unlimited; < 0 outside)."""
        return np.minimum(q - self.lower, self.upper - q)

    def wrap(self, q: np.ndarray) -> np.ndarray:
        """Continuous (unlimited) joints into (−π, π]."""
        q = np.array(q, float)
        free = np.isinf(self.lower) & np.isinf(self.upper)
        q[free] = wrap(q[free])
        return q

    def solve(self, q_guess: np.ndarray, X_WT: RigidTransform | None = None,
              p_WT: np.ndarray | None = None, tool=None) -> np.ndarray | None:
        """q within the joint limits with E at the target, nearest ``q_guess``; None if none.

        Either the full pose ``X_WT`` (E's origin on T's, E's x and y axes along T's: three
        points of E constrained, 6 regular equations), or the position ``p_WT`` with
        ``tool = (axis_E, direction_W)``: the point E + axis_E on the line from p_WT along
        direction_W (2 equations, and the right side of it).
        """
        plant, inf = self.plant, math.inf
        ik = InverseKinematics(plant, self._ik_context, with_joint_limits=True)
        world, zero = plant.world_frame(), np.zeros(3)
        if X_WT is not None:
            ik.AddPositionConstraint(self.frame_E, zero, world, X_WT, zero, zero)
            ik.AddPositionConstraint(self.frame_E, np.array([1.0, 0.0, 0.0]), world, X_WT,
                                     np.zeros(3), np.array([inf, 0.0, 0.0]))
            ik.AddPositionConstraint(self.frame_E, np.array([0.0, 1.0, 0.0]), world, X_WT,
                                     np.array([-inf, 0.0, 0.0]), np.array([inf, inf, 0.0]))
        else:
            axis_E, direction_W = tool
            X_WA = RigidTransform(RotationMatrix.MakeFromOneVector(direction_W, 2), p_WT)
            ik.AddPositionConstraint(self.frame_E, zero, world, X_WA, zero, zero)
            ik.AddPositionConstraint(self.frame_E, axis_E, world, X_WA,
                                     np.zeros(3), np.array([0.0, 0.0, inf]))
        prog = ik.get_mutable_prog()
        q = ik.q()
        if len(self.fixed_index):
            prog.AddBoundingBoxConstraint(self.q_default[self.fixed_index],
                                          self.q_default[self.fixed_index], q[self.fixed_index])
        guess = self.full(q_guess)
        prog.AddQuadraticErrorCost(np.eye(len(self.q_index)), guess[self.q_index], q[self.q_index])
        result = self._solver.Solve(prog, guess, self._options)
        if not result.is_success():
            return None
        q_sol = result.GetSolution(q)[self.q_index]
        if np.any(q_sol < self.lower) or np.any(q_sol > self.upper):
            return None
        X = self.pose(q_sol)
        if X_WT is not None:
            angle = (X_WT.rotation().inverse() @ X.rotation()).ToAngleAxis().angle()
            miss = max(np.linalg.norm(X.translation() - X_WT.translation()), angle)
        else:
            a_W = X.rotation().matrix() @ axis_E
            angle = math.atan2(np.linalg.norm(np.cross(a_W, direction_W)), float(a_W @ direction_W))
            miss = max(np.linalg.norm(X.translation() - p_WT), angle)
        return q_sol if miss <= POSE_TOLERANCE else None


# --------------------------------------------------------------------------------------------
# Following the task
# --------------------------------------------------------------------------------------------


@dataclass
class TaskCheck:
    """A start q0 followed along the sampled task (every sample's IK, cond(J), limits)."""

    q0: np.ndarray
    feasible: bool
    reason: str  # "" if feasible
    samples: int  # poses solved
    max_cond: float = math.inf
    min_cond: float = math.inf
    cond_at_q0: float = math.inf
    min_margin: np.ndarray | None = None  # per joint over all samples (inf: unlimited)
    q_min: np.ndarray | None = None  # joint ranges visited
    q_max: np.ndarray | None = None
    max_joint_step: float = 0.0
    q_samples: np.ndarray | None = None  # (samples, n) the solutions, in sample order
    X_samples: tuple = ()  # the target poses, same order


def follow_task(kin: ArmKinematics, q0: np.ndarray, samples: TaskSamples, cond_bound: float,
                max_joint_step: float = DEFAULT_MAX_JOINT_STEP, joint_margin: float = 0.0) -> TaskCheck:
    """IK at every sample from q0 (closing path, then each fraction's path from the closing
    path's pose with that fraction left), warm-started from the previous sample; every sample
    at least ``joint_margin`` (rad or m) inside the joint limits."""
    q0 = np.asarray(q0, float)
    qs, targets = [q0], [samples.task.X_WE0]
    conds = [kin.cond(q0)]
    check = TaskCheck(q0, False, "", 0)
    check.cond_at_q0 = conds[0]
    worst_step = 0.0

    def fail(reason: str) -> TaskCheck:
        check.reason, check.samples = reason, len(qs)
        check.max_cond, check.min_cond = max(conds), min(conds)
        return check

    # the margin asked, at most a tenth of a joint's range (a short prismatic joint)
    asked = np.minimum(joint_margin, 0.1 * (kin.upper - kin.lower))

    def too_close(q, where):
        short = kin.margins(q) - asked
        j = int(np.argmin(short))
        if short[j] >= 0.0:
            return ""
        return (f"{where}: joint {kin.names[j]} {max(kin.margins(q)[j], 0.0):.3g} from its limit "
                f"(margin asked {asked[j]:.3g})")

    if kin.margins(q0).min() < 0.0:
        return fail("q0 is outside the joint limits")
    if too_close(q0, "q0"):
        return fail(too_close(q0, "q0"))
    if conds[0] > cond_bound:
        return fail(f"cond(J) = {conds[0]:.3g} at q0 > {cond_bound:g}")

    def track(q, poses, label):
        nonlocal worst_step
        out = []
        for k, X in enumerate(poses):
            q_next = kin.solve(q, X_WT=X)
            if q_next is None:
                return None, f"{label}, sample {k}: no IK solution within the joint limits"
            step = float(np.abs(q_next - q).max())
            worst_step = max(worst_step, step)
            if step > max_joint_step:
                return None, (f"{label}, sample {k}: a joint jumps {step:.3g} rad "
                              f"(> {max_joint_step:g}: another IK branch)")
            c = kin.cond(q_next)
            qs.append(q_next)
            targets.append(X)
            conds.append(c)
            if c > cond_bound:
                return None, f"{label}, sample {k}: cond(J) = {c:.3g} > {cond_bound:g}"
            if too_close(q_next, f"{label}, sample {k}"):
                return None, too_close(q_next, f"{label}, sample {k}")
            out.append(q_next)
            q = q_next
        return out, ""

    closing, why = track(q0, samples.closing[1:], "closing the start error")
    if closing is None:
        return fail(why)
    closing = [q0] + closing
    for f, poses in zip(samples.fractions, samples.along):
        k = int(np.argmin(np.abs(samples.closing_fractions - f)))
        _, why = track(closing[k], poses, f"path with {f:g} of the start error left")
        if why:
            return fail(why)
    q_all = np.array(qs)
    check.feasible, check.samples = True, len(qs)
    check.max_cond, check.min_cond = max(conds), min(conds)
    check.min_margin = np.array([kin.margins(q) for q in q_all]).min(axis=0)
    check.q_min, check.q_max = q_all.min(axis=0), q_all.max(axis=0)
    check.max_joint_step = worst_step
    check.q_samples, check.X_samples = q_all, tuple(targets)
    return check


# --------------------------------------------------------------------------------------------
# The start, the search, the result
# --------------------------------------------------------------------------------------------


def _unit3(v, name: str) -> np.ndarray:
    v = np.asarray(v, float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0.0:
        raise ValueError(f"{name} must be a finite non-zero 3-vector; got {np.asarray(v).tolist()}")
    return v / np.linalg.norm(v)


def default_start_position(kin: ArmKinematics, reach_fraction: float = DEFAULT_REACH_FRACTION
                           ) -> np.ndarray:
    """The workspace point W of the module docstring: ``p_S + f · reach · x_B``."""
    if not 0.0 < reach_fraction <= 1.0:
        raise ValueError(f"reach fraction must be in (0, 1]; got {reach_fraction}")
    shoulder, reach, forward = shoulder_reach(kin)
    return shoulder + reach_fraction * reach * forward


def shoulder_reach(kin: ArmKinematics) -> tuple[np.ndarray, float, np.ndarray]:
    """``(p_S, reach, x_B)`` of the module docstring, from the joint origins at the default
    positions (their distances do not depend on q)."""
    context = kin.plant.CreateDefaultContext()
    origins = [j.frame_on_child().CalcPoseInWorld(context).translation() for j in kin.chain]
    origins.append(kin.frame_E.CalcPoseInWorld(context).translation())
    shoulder = 1 if len(kin.chain) > 1 else 0
    reach = sum(np.linalg.norm(b - a) for a, b in zip(origins[shoulder:], origins[shoulder + 1:]))
    x_B = kin.chain[0].parent_body().body_frame().CalcPoseInWorld(context).rotation().matrix()[:, 0]
    forward = np.array([x_B[0], x_B[1], 0.0])
    forward = forward / np.linalg.norm(forward) if np.linalg.norm(forward) > 1e-6 else np.array([1.0, 0.0, 0.0])
    return origins[shoulder], float(reach), forward


def start_position(config, kin: ArmKinematics, given=None,
                   reach_fraction: float = DEFAULT_REACH_FRACTION, point=None,
                   here: str = "") -> tuple[np.ndarray, str]:
    """The hand's start position p_WE(0) and how it was chosen (module docstring, 1–3);
    ``point`` (described by ``here``) replaces the workspace point W."""
    if given is not None:
        return _finite3(given, "start position"), "given"
    if point is None:
        point = default_start_position(kin, reach_fraction)
        here = f"{reach_fraction:g} of the reach in front of the base"
    if TaskFrame(config.task_frame) is TaskFrame.HAND:  # the path hangs on the hand: start there
        return point, here
    if config.circle.centre is not None:
        centre, how = config.circle.centre, "circle.centre"
    elif config.arm in ARMS:
        centre, how = ARMS[config.arm].circle_centre, f"the registered circle centre of {config.arm}"
    else:
        centre, how = point, f"a circle centred {here}"
    # With a given centre the path does not depend on the hand: place the task at any pose.
    task = place_task(RigidTransform(), replace(config, circle=replace(config.circle, centre=list(centre))))
    return task.circle(0.0)[0] + task.position_offset_W, f"the circle's start point ({how})"


def _finite3(v, name):
    v = np.asarray(v, float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 3-vector; got {np.asarray(v).tolist()}")
    return v


@dataclass
class StartPose:
    """The result of :func:`find_start_pose` / :func:`check_start_pose`."""

    config: object  # the qfb_drake.run.config.SimulationConfig the task came from
    joint_names: tuple[str, ...]  # the controlled joints, in plant position order
    q0: np.ndarray  # controlled joints
    q0_plant: np.ndarray  # the plant's whole position vector
    X_WE0: RigidTransform
    check: TaskCheck  # on the fine samples
    cond_bound: float
    source: str  # "search", "registered", "given"
    start: str = ""  # how the start position was chosen
    lower: np.ndarray = field(default_factory=lambda: np.zeros(0))
    upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    candidates: list = field(default_factory=list)  # screened TaskChecks (search only)

    @property
    def feasible(self) -> bool:
        return self.check.feasible

    def q0_by_name(self) -> dict:
        return {name: float(q) for name, q in zip(self.joint_names, self.q0)}

    def table(self) -> str:
        """What :func:`run` prints."""
        c, lines = self.check, []
        p, R = self.X_WE0.translation(), self.X_WE0.rotation().matrix()
        lines.append(f"arm {self.config.arm}, frame {self.config.ee_frame or '(registered)'}: "
                     f"q0 {self.source}; start {self.start}")
        lines.append(f"  hand at q0: p_WE = {np.round(p, 4).tolist()} m, tool axis z_E in W = "
                     f"{np.round(R[:, 2], 4).tolist()}")
        if self.candidates:
            rows = _outcomes(self.candidates)
            lines.append(f"  {len(self.candidates)} start solutions (distinct q0) screened, "
                         f"{len(rows)} distinct outcome(s):")
            lines.append("    #  count  max cond(J)  min margin (deg)  result")
            for k, (text, count) in enumerate(rows.items()):
                lines.append(f"   {k:2d}  {count:5d}  {text}")
        status = "FEASIBLE" if c.feasible else f"NOT FEASIBLE: {c.reason}"
        lines.append(f"  along the task ({c.samples} poses, task_frame {self.config.task_frame}, "
                     f"{self.config.duration:g} s): {status}")
        lines.append(f"  cond(J): at q0 {c.cond_at_q0:.3f}, max {c.max_cond:.3f} (bound "
                     f"{self.cond_bound:g}), min {c.min_cond:.3f}; largest joint step between "
                     f"samples {c.max_joint_step:.3g} rad")
        lines.append("    joint              q0 (deg)   lower   upper   min margin (deg)  visited (deg)")
        for k, name in enumerate(self.joint_names):
            lo, hi = (f"{np.degrees(x):7.1f}" if np.isfinite(x) else "      -" for x in (self.lower[k], self.upper[k]))
            margin = "" if c.min_margin is None else (
                f"{np.degrees(c.min_margin[k]):17.1f}" if np.isfinite(c.min_margin[k]) else "       continuous")
            visited = "" if c.q_min is None else (
                f"{np.degrees(c.q_min[k]):7.1f} .. {np.degrees(c.q_max[k]):.1f}")
            lines.append(f"    {name:<16} {np.degrees(self.q0[k]):9.3f} {lo} {hi} {margin:>18}  {visited}")
        return "\n".join(lines)


def _outcomes(candidates) -> dict[str, int]:
    """Screened starts that read the same (the same conditioning, margin and result, e.g.
    joints 2π apart), counted: row text → count, in first-seen order."""
    rows: dict[str, int] = {}
    for s in candidates:
        margin = "" if s.min_margin is None else f"{np.degrees(_finite_min(s.min_margin)):16.1f}"
        text = f"{s.max_cond:11.3f}  {margin:>16}  {'feasible' if s.feasible else s.reason}"
        rows[text] = rows.get(text, 0) + 1
    return rows


def _finite_min(x: np.ndarray) -> float:
    finite = x[np.isfinite(x)]
    return float(finite.min()) if finite.size else math.inf


def plant_for(config):
    """``(plant, frame E, LoadedArm)``: the configuration's arm loaded as the run loads it (the
    same packages, base pose, TCP and locked joints; :mod:`qfb_drake.robot.loading`)."""
    from qfb_drake.robot.loading import LoadOptions

    arm = resolve_arm(config.arm)
    if arm is FREE_HAND:
        raise ValueError("config field 'arm': the free hand has no joints; a start pose needs an arm model")
    plant = MultibodyPlant(0.0)
    loaded = load_arm(plant, arm.url, LoadOptions.from_config(config, arm.ee_frame))
    plant.Finalize()
    loaded.check_finalized(plant)
    return plant, plant.GetFrameByName(loaded.ee_frame, loaded.model), loaded


def _samples(config, X_WE0: RigidTransform, steps, fractions) -> TaskSamples:
    task: PlacedTask = place_task(X_WE0, config)
    return sample_task(task, config.duration, fractions, *steps)


def _result(config, kin, q0, check, cond_bound, source, start, candidates=(), q0_plant=None
            ) -> StartPose:
    return StartPose(config=config, joint_names=kin.names, q0=q0,
                     q0_plant=kin.full(q0) if q0_plant is None else q0_plant,
                     X_WE0=kin.pose(q0), check=check, cond_bound=cond_bound, source=source,
                     start=start, lower=kin.lower, upper=kin.upper, candidates=list(candidates))


def check_start_pose(config, q0=None, plant=None, frame_E=None, *,
                     cond_bound: float = DEFAULT_COND_BOUND, fractions=DEFAULT_FRACTIONS,
                     max_joint_step: float = DEFAULT_MAX_JOINT_STEP) -> StartPose:
    """Check a start pose along the task: ``q0`` (plant positions), else the configuration's
    ``q0``, else the arm's registered one."""
    validate_search(cond_bound, 1)
    loaded = None
    if plant is None:
        plant, frame_E, loaded = plant_for(config)
    kin = ArmKinematics(plant, frame_E, config.locked_joints)
    arm = resolve_arm(config.arm)
    if q0 is None and loaded is None and (len(config.q0) or arm.q0):
        _, _, loaded = plant_for(config)  # the joint order the configuration's q0 refers to
    if q0 is not None:
        source = "given"
    elif len(config.q0):
        q0, source = configured_q0(plant, config.q0, arm, loaded), "given"
    elif arm.q0:
        q0, source = configured_q0(plant, config.q0, arm, loaded), "registered"
    else:
        raise ValueError(f"arm {config.arm}: no q0 given and none registered; search for one "
                         "(qfb pose without --q0)")
    q0 = np.asarray(q0, float)
    if q0.shape != (plant.num_positions(),):
        raise ValueError(f"q0 has {q0.size} entries; the plant has {plant.num_positions()} positions")
    q = q0[kin.q_index]
    samples = _samples(config, kin.pose(q), FINE_STEPS, fractions)
    check = follow_task(kin, q, samples, cond_bound, max_joint_step)
    return _result(config, kin, q, check, cond_bound, source, "at the hand's pose at q0",
                   q0_plant=q0)


def validate_search(cond_bound: float, seeds: int) -> None:
    if not (math.isfinite(cond_bound) and cond_bound > 1.0):
        raise ValueError(f"cond(J) bound must be a finite number > 1; got {cond_bound}")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS:
        raise ValueError(f"seeds must be an integer in 1..{MAX_SEEDS}; got {seeds!r}")


def find_start_pose(config, plant=None, frame_E=None, *,
                    tool_axis=DEFAULT_TOOL_AXIS, tool_direction=DEFAULT_TOOL_DIRECTION,
                    start_position_W=None, reach_fraction: float = DEFAULT_REACH_FRACTION,
                    cond_bound: float = DEFAULT_COND_BOUND, seeds: int = DEFAULT_SEEDS,
                    rng_seed: int = DEFAULT_RNG_SEED, fractions=DEFAULT_FRACTIONS,
                    max_joint_step: float = DEFAULT_MAX_JOINT_STEP, joint_margin: float = 0.0,
                    kin: ArmKinematics | None = None, start=None) -> StartPose:
    """Search q0 (module docstring). Returns the best start found; ``.feasible`` says whether
    it passes; raises ValueError when no seed reaches the start at all. ``kin``: the arm's
    :class:`ArmKinematics` (made from ``plant`` if None); ``start``: ``(p_WE0, how)`` in place
    of :func:`start_position`'s."""
    validate_search(cond_bound, seeds)
    axis_E, direction_W = _unit3(tool_axis, "tool axis"), _unit3(tool_direction, "tool direction")
    if kin is None:
        if plant is None:
            plant, frame_E, _ = plant_for(config)
        kin = ArmKinematics(plant, frame_E, config.locked_joints)
    p_WE0, how = start if start is not None else start_position(config, kin, start_position_W,
                                                                 reach_fraction)

    rng = np.random.default_rng(rng_seed)
    lo = np.where(np.isfinite(kin.lower), kin.lower, -math.pi)
    hi = np.where(np.isfinite(kin.upper), kin.upper, math.pi)
    guesses = [np.clip(kin.q_default[kin.q_index], lo, hi)]
    guesses += [rng.uniform(lo, hi) for _ in range(seeds - 1)]
    starts: list[np.ndarray] = []
    for guess in guesses:
        q = kin.solve(guess, p_WT=p_WE0, tool=(axis_E, direction_W))
        if q is None:
            continue
        q = kin.wrap(q)
        if kin.margins(q).min() >= 0.0 and all(np.linalg.norm(kin.wrap(q - s)) > 1e-3 for s in starts):
            starts.append(q)
    if not starts:
        raise NoStartPose(
            f"no start pose: none of {seeds} seeds reaches p_WE = {np.round(p_WE0, 4).tolist()} m "
            f"({how}) with the tool axis {axis_E.tolist()} (in E) along {direction_W.tolist()} (in W) "
            "within the joint limits; give another start position, circle.centre or tool direction")
    limits = (cond_bound, max_joint_step, joint_margin)
    screened = [follow_task(kin, q, _samples(config, kin.pose(q), SCREEN_STEPS, fractions), *limits)
                for q in starts]
    ranked = sorted(screened, key=lambda c: (not c.feasible, -c.samples if not c.feasible else 0,
                                              round(c.max_cond / _TIE) if math.isfinite(c.max_cond)
                                              else math.inf, float(np.linalg.norm(c.q0))))
    best = ranked[0]
    check = follow_task(kin, best.q0, _samples(config, kin.pose(best.q0), FINE_STEPS, fractions),
                        *limits)
    if not check.feasible:  # the fine samples can fail where the coarse ones passed
        for other in ranked[1:]:
            if not other.feasible:
                break
            retry = follow_task(kin, other.q0, _samples(config, kin.pose(other.q0), FINE_STEPS,
                                                          fractions), *limits)
            if retry.feasible:
                check = retry
                break
    return _result(config, kin, check.q0, check, cond_bound, "search", how, screened)
