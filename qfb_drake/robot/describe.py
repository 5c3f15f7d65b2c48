"""What ``qfb arms NAME|PATH`` prints: any model's joints, limits, frames and a hand frame.

:func:`describe` parses the model as the loader does (:func:`qfb_drake.robot.loading.parse_model`,
so a broken or hostile file is the same ValueError), lists its movable joints with type and
limits and its frames, and names the hand (EE) frame: a registered arm's own, else
:func:`suggest_ee_frame`. With a frame it then loads the model as a run would and prints what
the loader changed, or why the model cannot be used.

The suggestion follows the serial part of the tree: from the root, down the one branch that
still holds movable joints, until none (a wrist flange) or several (a gripper's fingers)
remain. The frames welded to the child of the last movable joint on that way, or below it,
are the candidates; a single leaf among them (``tool0``, ``hand_tcp``) is the suggestion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.robot.arms import ARMS, FREE_HAND, add_qfb_package, load_arm, resolve_arm
from qfb_drake.robot.loading import LoadOptions, parse_model
from qfb_drake.robot.surgery import MIN_CONTROLLED_JOINTS, Surgery


@dataclass(frozen=True)
class EeSuggestion:
    frame: str | None  # the suggested frame, None if there is no single one
    candidates: tuple[str, ...]  # frames at the end of the serial chain
    chain: tuple[str, ...]  # movable joints from the root to the end of the chain


def suggest_ee_frame(plant, model) -> EeSuggestion:
    """The hand frame of a parsed model (module docstring); before or after ``Finalize``."""
    joints = [plant.get_joint(j) for j in plant.GetJointIndices(model)]
    below: dict = {}
    children = {j.child_body().index() for j in joints}
    for joint in joints:
        below.setdefault(joint.parent_body().index(), []).append(joint)

    def movable_under(joint) -> bool:
        todo = [joint]
        while todo:
            j = todo.pop()
            if j.num_velocities() > 0:
                return True
            todo += below.get(j.child_body().index(), [])
        return False

    bodies = [plant.get_body(b) for b in plant.GetBodyIndices(model)]
    roots = [b for b in bodies if b.index() not in children]
    body, chain = (roots[0] if len(roots) == 1 else plant.world_body()), []
    end = body  # the child of the last movable joint of the serial part
    for _ in range(len(joints) + 1):  # a tree: at most one step per joint
        branches = [j for j in below.get(body.index(), []) if movable_under(j)]
        if len(branches) != 1:
            break
        body = branches[0].child_body()
        if branches[0].num_velocities() > 0:
            chain.append(branches[0].name())
            end = body
    welded, todo = [], [end]
    while todo:
        b = todo.pop()
        welded.append(b)
        todo += [j.child_body() for j in below.get(b.index(), []) if j.num_velocities() == 0]
    joint_frames = {f.index() for j in joints for f in (j.frame_on_parent(), j.frame_on_child())
                    if f.name() != f.body().name()}
    on = {b.index(): [plant.get_frame(i) for i in plant.GetFrameIndices(model)
                      if plant.get_frame(i).body().index() == b.index() and i not in joint_frames]
          for b in welded}
    candidates = tuple(sorted(f.name() for b in welded for f in on[b.index()]))
    leaves = [b for b in welded if not below.get(b.index())]
    frame = None
    if len(leaves) == 1:  # its one added frame (an SDF <frame>, a TCP), else the body's own
        extra = [f.name() for f in on[leaves[0].index()] if f.name() != leaves[0].name()]
        frame = extra[0] if len(extra) == 1 else leaves[0].name()
    return EeSuggestion(frame, candidates, tuple(chain))


def _joint_line(joint) -> str:
    low, high = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
    speed = joint.velocity_upper_limits()[0]
    if joint.type_name() == "prismatic":
        return (f"  {joint.name():12s} {joint.type_name():10s} [{low:8.3f}, {high:8.3f}] m"
                f"    |v| ≤ {speed:.3g} m/s")
    if np.isinf(low) and np.isinf(high):
        return f"  {joint.name():12s} {joint.type_name():10s} continuous           |v| ≤ {np.degrees(speed):.1f} deg/s"
    return (f"  {joint.name():12s} {joint.type_name():10s} [{np.degrees(low):8.1f}, {np.degrees(high):8.1f}] deg"
            f"  |v| ≤ {np.degrees(speed):.1f} deg/s")


def describe(name_or_url: str, packages: dict | None = None, trust_xacro: bool = False) -> str:
    """The text ``qfb arms`` prints for a registered arm or any model file (module docstring)."""
    arm = resolve_arm(name_or_url)
    registered = arm.name in ARMS
    lines = [f"{arm.name}: {arm.description}"]
    if arm is FREE_HAND:
        return "\n".join(lines + ["  no model: the hand moves as commanded (J = I)"])
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_qfb_package(parser)
    parsed = parse_model(plant, arm.url, LoadOptions(packages=dict(packages or {}), trust_xacro=trust_xacro), parser)
    surgery = Surgery(plant, parsed.model, arm.url, LoadOptions())
    suggestion = suggest_ee_frame(plant, parsed.model)
    ee = arm.ee_frame if registered else suggestion.frame
    movable = [j for j in surgery.joints() if j.num_velocities() > 0]
    lines.append(f"  model: {arm.url}; {len(movable)} movable joint(s), {len(plant.GetBodyIndices(parsed.model))} bodies")
    lines += [_joint_line(j) for j in movable if j.num_positions() == 1]
    lines.append(f"  frames: {surgery.frame_names()}")
    if ee is not None:
        lines.append(f"  hand frame: {ee} (on body {plant.GetFrameByName(ee, parsed.model).body().name()})"
                     + ("" if registered else " — the end of the serial chain; give it with --ee-frame"))
    else:
        lines.append(f"  hand frame: none suggested; candidates at the end of the serial chain "
                     f"{list(suggestion.candidates)} (give one with --ee-frame)")
    if len(suggestion.chain) < MIN_CONTROLLED_JOINTS:
        lines.append(f"  the serial chain has {len(suggestion.chain)} movable joint(s) "
                     f"{list(suggestion.chain)}; the laws need at least {MIN_CONTROLLED_JOINTS}")
    if ee is not None:
        lines.append("  " + _load_line(arm.url, ee, packages))
    if arm.q0:
        lines.append(f"  start pose q0 (rad): {', '.join(f'{q:.4f}' for q in arm.q0)}")
    return "\n".join(lines)


def _load_line(url: str, ee: str, packages) -> str:
    """What loading with hand frame ``ee`` gives: the controlled joints and the summary, or why
    it cannot be used."""
    plant = MultibodyPlant(0.0)
    try:
        loaded = load_arm(plant, url, LoadOptions(ee_frame=ee, packages=dict(packages or {})))
    except ValueError as error:
        return f"cannot be used with hand frame {ee}: {error}"
    return (f"loaded with hand frame {ee}: controls {list(loaded.joint_names)}; "
            f"{loaded.summary.line()}")
