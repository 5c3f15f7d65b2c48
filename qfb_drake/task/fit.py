"""A task that fits the arm: when the requested placement is not feasible, search the placement.

:func:`fit_task` first searches a start pose for the task as asked
(:func:`qfb_drake.task.start_pose.find_start_pose`, with a margin to the joint limits). If that
fails it tries other placements of the same task, in the order of how much they change, and
takes the first one that is feasible along the whole path with that margin and with
cond(J) ≤ the bound (and, given ``verify``, whose run is healthy). What may change is only what
the configuration leaves free (``fixed`` names what the user gave):

* ``start_position``: where the task starts: the workspace point's distance in front of the
  base (:data:`REACH_FRACTIONS` of the reach from the shoulder) and its height
  (:data:`HEIGHTS` × the reach); fixed by a given start position, ``circle.centre`` (with
  ``task_frame: world``) or ``reach_fraction``;
* ``tool_direction``: where the tool axis points at the start, tilted from down towards the
  front (:data:`TILTS_DEG`);
* ``circle.normal``: the circle's plane (:data:`PLANES`: vertical across the front, horizontal,
  vertical along the front; ``circle.first_direction`` with it), with ``task_frame: world``
  only (in the hand frame the plane turns with the tool). A changed plane is a changed
  configuration: the result's ``config`` holds it, and :attr:`Fit.changes` says so.

The tool axis in E and the rotation about it are not placement choices here (the rotation is
left to the IK). Every placement tried is listed in :attr:`Fit.tried` with why it failed.
"""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import dataclass, field, replace

import numpy as np

from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.core.choices import TaskFrame
from qfb_drake.task.start_pose import (
    DEFAULT_COND_BOUND, DEFAULT_REACH_FRACTION, DEFAULT_SEEDS, DEFAULT_TOOL_DIRECTION, NoStartPose,
    ArmKinematics, StartPose, find_start_pose, plant_for, shoulder_reach, start_position,
    validate_search,
)

REACH_FRACTIONS = (0.5, 0.4, 0.6, 0.3, 0.7)
HEIGHTS = (0.0, 0.2, -0.2)  # × the reach, above the workspace point
TILTS_DEG = (0.0, 45.0, 90.0)  # the tool axis from pointing down towards the front
#: plane name → (normal, first direction) in the base's horizontal frame (x forward, z up)
PLANES = {"vertical across the front (x–z)": ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
          "horizontal (x–y)": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
          "vertical along the front (y–z)": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))}
DEFAULT_JOINT_MARGIN = 0.1  # rad (m for a prismatic joint) kept from every limit
FREE = ("start_position", "tool_direction", "circle.normal")


@dataclass(frozen=True)
class Placement:
    """One placement of the task: None keeps what the configuration asks."""

    reach_fraction: float | None = None
    height: float = 0.0
    tilt_deg: float | None = None
    plane: str | None = None

    def changes(self) -> list[str]:
        """What this placement changes, in words."""
        out = []
        if self.reach_fraction is not None:
            up = f", {self.height:+g} of the reach up" if self.height else ""
            out.append(f"start {self.reach_fraction:g} of the reach in front of the base{up}")
        if self.tilt_deg is not None:
            out.append(f"tool axis tilted {self.tilt_deg:g}° from down towards the front")
        if self.plane is not None:
            out.append(f"circle plane {self.plane}")
        return out

    def label(self) -> str:
        return "; ".join(self.changes()) or "as asked"


@dataclass
class Fit:
    """The result of :func:`fit_task`: the start (None when nothing fits), its placement, and
    every placement tried with the reason it failed."""

    found: StartPose | None
    placement: Placement | None
    tried: list[tuple[str, str]] = field(default_factory=list)
    verified: str = ""  # the verifying run's status, if one was asked

    @property
    def changes(self) -> list[str]:
        return self.placement.changes() if self.placement is not None else []

    def summary(self, listed: int = 12) -> str:
        """What was changed, or what was tried (the first ``listed`` tries), in a few lines."""
        if self.found is not None:
            head = ("the task as asked fits" if not self.changes else
                    f"the task as asked does not fit ({self.tried[0][1]}); {len(self.tried)} "
                    f"placement(s) failed before this one; changed: " + "; ".join(self.changes))
            return head + (f" (run checked: {self.verified})" if self.verified else "")
        lines = [f"no placement fits ({len(self.tried)} tried):"]
        lines += [f"    {label}: {why}" for label, why in self.tried[:listed]]
        if len(self.tried) > listed:
            lines.append(f"    ... and {len(self.tried) - listed} more")
        return "\n".join(lines)


def placements(config, fixed=()) -> list[Placement]:
    """The placements to try, the requested one first, then by how much they change (fewer
    changed choices first, then smaller changes), within what ``fixed`` leaves free."""
    fixed = set(fixed)
    world = TaskFrame(config.task_frame) == TaskFrame.WORLD
    if world and config.circle.centre is not None:
        fixed.add("start_position")
    if not world:
        fixed.add("circle.normal")
    positions = [None] if "start_position" in fixed else [
        (f, h) for h in HEIGHTS for f in REACH_FRACTIONS]
    tilts = [None] if "tool_direction" in fixed else [None, *TILTS_DEG[1:]]
    planes = [None] if "circle.normal" in fixed else [None, *PLANES]
    out = []
    for position, tilt, plane in itertools.product(positions, tilts, planes):
        if position is not None and position == (DEFAULT_REACH_FRACTION, 0.0):
            position = None  # the requested start
        if plane is not None and np.allclose(PLANES[plane][0], config.circle.normal):
            continue  # the plane as asked
        f, h = position if position is not None else (None, 0.0)
        out.append(Placement(f, h, tilt, plane))
    unique = list(dict.fromkeys(out))
    return sorted(unique, key=_cost)


def _cost(p: Placement) -> tuple:
    changed = (p.reach_fraction is not None) + (p.tilt_deg is not None) + (p.plane is not None)
    # moving the task keeps its shape: a start or a tilt before a new plane
    size = (abs((p.reach_fraction or DEFAULT_REACH_FRACTION) - DEFAULT_REACH_FRACTION)
            + abs(p.height) + (p.tilt_deg or 0.0) / 180.0 + (0.5 if p.plane is not None else 0.0))
    return changed, round(size, 9)


def placed_config(config, p: Placement, forward: np.ndarray):
    """The configuration with placement ``p``'s plane (the base's forward axis ``forward``)."""
    if p.plane is None:
        return config
    side = np.cross([0.0, 0.0, 1.0], forward)
    frame = np.column_stack((forward, side, [0.0, 0.0, 1.0]))  # base-horizontal → W
    normal, first = (frame @ np.asarray(v) for v in PLANES[p.plane])
    return replace(config, circle=replace(config.circle, normal=[float(x) for x in normal],
                                          first_direction=[float(x) for x in first]))


def _start_and_direction(config, kin, p: Placement, options: dict, shoulder, reach, forward):
    """``(start, tool_direction)`` for :func:`find_start_pose` under placement ``p`` (the arm's
    :func:`shoulder_reach` given)."""
    start = None
    if p.reach_fraction is not None:
        point = shoulder + p.reach_fraction * reach * forward + p.height * reach * np.array([0.0, 0.0, 1.0])
        start = start_position(config, kin, None, point=point, here=Placement(
            p.reach_fraction, p.height).changes()[0].removeprefix("start "))
    direction = options.get("tool_direction", DEFAULT_TOOL_DIRECTION)
    if p.tilt_deg is not None:
        t = math.radians(p.tilt_deg)
        direction = math.cos(t) * np.array([0.0, 0.0, -1.0]) + math.sin(t) * forward
    return start, direction


def fit_task(config, plant=None, frame_E=None, *, fixed=(), verify=None,
             joint_margin: float = DEFAULT_JOINT_MARGIN, **options) -> Fit:
    """A start pose for ``config``'s task, searching the placement when the task as asked does
    not fit (module docstring). ``options`` go to :func:`find_start_pose` (``tool_axis``,
    ``tool_direction``, ``start_position_W``, ``cond_bound``, ``seeds``, ...); a given
    ``start_position_W`` or ``tool_direction`` counts as fixed only when ``fixed`` names it.
    ``verify(config, found) -> (ok, text)``: a check of a feasible candidate (its run), None
    for none."""
    validate_search(options.get("cond_bound", DEFAULT_COND_BOUND), options.get("seeds", DEFAULT_SEEDS))
    if not (math.isfinite(joint_margin) and joint_margin >= 0.0):
        raise ValueError(f"joint margin must be a finite number >= 0; got {joint_margin}")
    if plant is None:
        plant, frame_E, _ = plant_for(config)
    kin = ArmKinematics(plant, frame_E, config.locked_joints)
    if options.get("start_position_W") is not None:
        fixed = {*fixed, "start_position"}
    fit = Fit(None, None)
    arm_reach = shoulder_reach(kin)  # of the arm, not of a placement
    for p in placements(config, fixed):
        placed = placed_config(config, p, arm_reach[2])
        start, direction = _start_and_direction(placed, kin, p, options, *arm_reach)
        try:
            found = find_start_pose(placed, kin=kin, start=start, joint_margin=joint_margin,
                                    **{**options, "tool_direction": direction})
        except NoStartPose as e:  # this placement does not fit; any other error is bad input
            fit.tried.append((p.label(), str(e).split(";")[0]))
            continue
        if not found.feasible:
            fit.tried.append((p.label(), found.check.reason))
            continue
        ok, text = verify(found.config, found) if verify is not None else (True, "")
        if not ok:
            fit.tried.append((p.label(), f"feasible by IK, but the run: {text}"))
            continue
        fit.found, fit.placement, fit.verified = found, p, text
        return fit
    return fit


def start_pose_for(config, plant: MultibodyPlant, frame_E, **options) -> np.ndarray:
    """q0 (the plant's whole position vector) for a run whose model has no registered q0.

    :func:`fit_task` with the defaults (or ``options``): the task as asked,
    else another start position or tool direction (not another plane: that would change the
    run's task); a changed placement is said on stderr; raises ValueError, with what was
    tried, if nothing fits.
    """
    fit = fit_task(config, plant, frame_E, fixed={"circle.normal"}, **options)
    if fit.found is None:
        raise ValueError(
            f"config field 'q0' not given and no start pose fits the task on {config.arm}: "
            f"{fit.summary()}\n  run 'qfb pose' (it may also turn the circle's plane), then give "
            "q0, circle.centre or a smaller task")
    if fit.changes:  # a notice, as the loader's: the run's start is not where the task asked
        print(f"qfb: no q0 given for {config.arm}: {fit.summary()}", file=sys.stderr, flush=True)
    return fit.found.q0_plant
