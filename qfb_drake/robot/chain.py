"""The one walk from a frame's body to the world through a MultibodyPlant's joints.

:func:`chain_to_world` is what the loader (which joints the controller drives), the start-pose
search (:class:`qfb_drake.task.start_pose.ArmKinematics`) and the zero-reference description
(:func:`qfb_drake.robot.zero_reference.from_plant`) use. It works before and after
``Finalize`` and never loops: a body with two joints to parents, a loop of joints or a body
with no joint to the world is a ValueError naming them (the structural checks of
:mod:`qfb_drake.robot.structure` refuse such files before Drake parses them; this walk is the
guard for plants built any other way).
"""

from __future__ import annotations


def inboard_joints(plant) -> dict:
    """``{child body index: joint}`` over every joint of the plant; ValueError if a body is the
    child of two joints."""
    inboard: dict = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        child = joint.child_body().index()
        if child in inboard:
            raise ValueError(
                f"body '{joint.child_body().name()}' is the child of two joints "
                f"('{inboard[child].name()}' and '{joint.name()}'); a serial arm has one joint "
                "to each link's parent")
        inboard[child] = joint
    return inboard


def chain_to_world(plant, body, inboard: dict | None = None) -> list:
    """The joints from the world to ``body``, root first (welds included).

    ``inboard`` is :func:`inboard_joints` (computed if None). ValueError names the body with no
    joint to its parent (a free body) or the joints that form a loop.
    """
    inboard = inboard_joints(plant) if inboard is None else inboard
    world = plant.world_body().index()
    chain, seen, start = [], set(), body
    while body.index() != world:
        if body.index() in seen:
            loop = [j.name() for j in chain]
            raise ValueError(f"joints {loop} form a loop through body '{body.name()}'; a serial "
                             "arm's joints form a tree rooted at its base")
        seen.add(body.index())
        joint = inboard.get(body.index())
        if joint is None:
            raise ValueError(f"body '{body.name()}' has no joint to its parent, so '{start.name()}' "
                             "is not connected to the world (a free body)")
        chain.append(joint)
        body = joint.parent_body()
    return chain[::-1]
