"""The plant edits after parsing one model, before ``Finalize``: refuse free joints, add the
TCP frame, weld the root, find the chain to the EE frame (:func:`qfb_drake.robot.chain.chain_to_world`),
lock the joints off it and add one actuator per controlled joint (see
:mod:`qfb_drake.robot.loading`)."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.tree import FixedOffsetFrame

from qfb_drake.robot.chain import chain_to_world, inboard_joints
from qfb_drake.robot.description_copy import free_joint_error

#: Joint types refused anywhere in a model: qfb_drake welds the root to the world itself.
FREE_JOINT_TYPES = {"quaternion_floating": "floating", "rpy_floating": "floating", "planar": "planar"}
MIN_CONTROLLED_JOINTS = 6  # the laws resolve a 6-D hand twist


def actuators(plant, model) -> list:
    """The model's actuators in index order (GetJointActuatorIndices(model) is empty before
    Finalize in Drake 1.51)."""
    found = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices()]
    return [a for a in found if a.model_instance() == model]


def cut(plant, model, url, options, mimics, constraints, efforts):
    """Weld the root, add the TCP, lock the joints off the chain, add the actuators:
    ``(root, ee, locked, controlled, notes)``."""
    surgery = Surgery(plant, model, url, options)
    surgery.refuse_free_joints()
    ee = surgery.add_ee_frame()
    root = surgery.weld_root()
    chain = surgery.chain_to(ee, root)
    controlled = [j for j in chain if j not in options.locked_joints
                  and plant.GetJointByName(j, model).num_velocities() > 0]
    if ee is not None and len(controlled) < MIN_CONTROLLED_JOINTS:
        raise ValueError(surgery.too_few_joints(root, ee, controlled))
    locked, lock_notes = surgery.lock(chain, mimics, constraints)
    notes = surgery.notes + lock_notes + surgery.add_actuators(controlled, efforts)
    return root, ee, locked, controlled, notes


class Surgery:
    """The plant edits of one model instance."""

    def __init__(self, plant, model, url: str, options):
        self.plant, self.model, self.url, self.options = plant, model, url, options
        self.notes: list[str] = []

    def joints(self):
        return [self.plant.get_joint(j) for j in self.plant.GetJointIndices(self.model)]

    def joint_names(self):
        return [j.name() for j in self.joints() if j.num_velocities() > 0]

    def frame_names(self):
        """The model's frames, without the joints' own frames (``joint1_parent``, ...)."""
        joint_frames = {f.index() for j in self.joints() for f in (j.frame_on_parent(), j.frame_on_child())
                        if f.name() != f.body().name()}
        return sorted({self.plant.get_frame(f).name() for f in self.plant.GetFrameIndices(self.model)
                       if f not in joint_frames})

    def refuse_free_joints(self) -> None:
        for joint in self.joints():
            if joint.type_name() in FREE_JOINT_TYPES:
                raise free_joint_error(self.url, joint.name(), FREE_JOINT_TYPES[joint.type_name()],
                                       joint.parent_body().name(), joint.child_body().name())

    def add_ee_frame(self) -> str | None:
        o, plant = self.options, self.plant
        if o.ee_parent is None:
            if o.ee_frame is not None and not plant.HasFrameNamed(o.ee_frame, self.model):
                raise ValueError(
                    f"config field 'ee_frame': no frame named '{o.ee_frame}' in {self.url}; frames: "
                    f"{self.frame_names()} (or add one with ee_parent + ee_offset + ee_rpy_deg)")
            return o.ee_frame
        name = o.ee_frame or "tcp"
        if not plant.HasFrameNamed(o.ee_parent, self.model):
            raise ValueError(
                f"config field 'ee_parent': no body or frame named '{o.ee_parent}' in {self.url}; "
                f"frames: {self.frame_names()}")
        if plant.HasFrameNamed(name, self.model):
            raise ValueError(
                f"config field 'ee_frame': the model already has a frame '{name}'; give the "
                "TCP added with ee_parent another name, or drop ee_parent to use that frame")
        X_PE = RigidTransform(RollPitchYaw(np.radians(np.asarray(o.ee_rpy_deg, float))),
                              np.asarray(o.ee_offset, float))
        plant.AddFrame(FixedOffsetFrame(name, plant.GetFrameByName(o.ee_parent, self.model), X_PE))
        return name

    def roots(self) -> tuple[dict, list]:
        """``({child body index: joint}, [bodies that are no joint's child])`` of the model."""
        children = {j.child_body().index(): j for j in self.joints()}
        bodies = [self.plant.get_body(b) for b in self.plant.GetBodyIndices(self.model)]
        return children, [b for b in bodies if b.index() not in children]

    def weld_root(self) -> str:
        """Weld the root body (or ``base_frame``) at the base pose; the welded body's name."""
        plant, o = self.plant, self.options
        children, roots = self.roots()
        if o.base_frame is not None:
            return self._weld_base_frame(children, roots)
        if len(roots) > 1:
            raise ValueError(
                f"arm model {self.url}: {len(roots)} bodies are no joint's child "
                f"({[b.name() for b in roots]}); say which one is the arm's base with the "
                "'base_frame' field")
        if roots:
            plant.WeldFrames(plant.world_frame(), roots[0].body_frame(), o.base_pose())
            return roots[0].name()
        return self._move_world_weld()

    def _weld_base_frame(self, children: dict, roots: list) -> str:
        plant, o = self.plant, self.options
        if not plant.HasFrameNamed(o.base_frame, self.model):
            raise ValueError(f"config field 'base_frame': no frame named '{o.base_frame}' in "
                             f"{self.url}; frames: {self.frame_names()}")
        frame = plant.GetFrameByName(o.base_frame, self.model)
        if frame.body().index() in children:
            raise ValueError(
                f"config field 'base_frame': frame '{o.base_frame}' is on body "
                f"'{frame.body().name()}', which joint '{children[frame.body().index()].name()}' "
                f"attaches to its parent; choose a frame on a root body: {[b.name() for b in roots]}")
        plant.WeldFrames(plant.world_frame(), frame, o.base_pose())
        for other in roots:
            if other.index() != frame.body().index():
                plant.WeldFrames(plant.world_frame(), other.body_frame(), RigidTransform())
                self.notes.append(f"extra root body '{other.name()}' welded at the world origin")
        return frame.body().name()

    def _move_world_weld(self) -> str:
        """The file attaches the root to the world itself (a URDF 'world' link)."""
        plant, X_WB = self.plant, self.options.base_pose()
        world = plant.world_body().index()
        to_world = [j for j in self.joints() if j.parent_body().index() == world]
        if not to_world:
            raise ValueError(f"arm model {self.url}: no root body (every body is a joint's child) "
                             "and no joint to the world")
        if not X_WB.IsExactlyIdentity():
            if len(to_world) != 1 or to_world[0].type_name() != "weld":
                raise ValueError(
                    f"arm model {self.url}: the file joins the arm to the world with joint(s) "
                    f"{[j.name() for j in to_world]}, so base_position / base_rpy_deg cannot move "
                    "it; remove the 'world' link from the file or leave the base pose at zero")
            weld = to_world[0]
            X_WM = weld.frame_on_parent().GetFixedPoseInBodyFrame() @ weld.X_FM()
            frame_M = weld.frame_on_child()
            plant.RemoveJoint(weld)
            plant.WeldFrames(plant.world_frame(), frame_M, X_WB @ X_WM)
            self.notes.append(f"the file's weld '{weld.name()}' to the world moved by the base pose")
        return to_world[0].child_body().name()

    def chain_to(self, ee: str | None, root: str) -> list[str]:
        """Joint names from the world to the EE frame's body (all joints if ``ee`` is None);
        the chain must start at the welded ``root``."""
        if ee is None:
            return [j.name() for j in self.joints()]
        try:
            chain = chain_to_world(self.plant, self.plant.GetFrameByName(ee, self.model).body())
        except ValueError as error:
            raise ValueError(f"arm model {self.url}: {error}") from None
        top = chain[0].child_body().name() if chain else ee
        if top != root:
            raise ValueError(
                f"arm model {self.url}: no chain of joints from the base '{root}' to the EE frame "
                f"'{ee}' (its chain starts at body '{top}'); set 'base_frame' to a frame on "
                f"'{top}' or choose an EE frame on the arm")
        return [j.name() for j in chain if self.plant.HasJointNamed(j.name(), self.model)]

    def too_few_joints(self, root: str, ee: str, controlled: list) -> str:
        """The refusal of a chain with fewer than 6 controlled joints, naming frames that have
        enough, or saying that none does."""
        locked = set(self.options.locked_joints)
        inboard = inboard_joints(self.plant)
        reach = {}
        for name in self.frame_names():
            frame = self.plant.GetFrameByName(name, self.model)
            chain = chain_to_world(self.plant, frame.body(), inboard)
            reach[name] = sum(1 for j in chain if j.num_velocities() > 0 and j.name() not in locked)
        further = sorted(n for n, k in reach.items() if k >= MIN_CONTROLLED_JOINTS)
        head = (f"arm model {self.url}: the chain from '{root}' to the EE frame '{ee}' has "
                f"{len(controlled)} controlled joint(s) {controlled}; the laws need at least "
                f"{MIN_CONTROLLED_JOINTS}")
        if further:
            return (f"{head}: choose an EE frame further out, e.g. {further[:6]} (config field "
                    "'ee_frame' or 'ee_parent')" + (", or take joints out of 'locked_joints'" if locked else ""))
        most = max(reach.values(), default=0)
        return (f"{head}, and no frame of the model has that many ({most} at most"
                + (" with 'locked_joints' locked" if locked else "") + "): the model cannot do a 6-D hand task")

    def lock_values(self, to_lock: list[str], mimics: dict) -> dict:
        q0 = self.options.q0 or {}
        values = {}
        followers = [n for n in to_lock if n not in q0 and n in mimics and mimics[n][0] in to_lock]
        for name in [n for n in to_lock if n not in followers] + followers:
            joint = self.plant.GetJointByName(name, self.model)
            if name in q0:
                values[name] = float(q0[name])
            elif name in followers:
                leader, multiplier, offset = mimics[name]
                values[name] = multiplier * values[leader] + offset
            else:
                lo, up = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
                values[name] = float(min(max(0.0, lo), up))
        return values

    def lock(self, chain: list[str], mimics: dict, constraints: list) -> tuple[dict, list[str]]:
        movable = self.joint_names()
        unknown = [n for n in self.options.locked_joints if n not in movable]
        if unknown:
            raise ValueError(f"config field 'locked_joints': no movable joint named {unknown} in "
                             f"{self.url}; joints: {movable}")
        off_chain = [n for n in movable if n not in chain]
        listed = [n for n in self.options.locked_joints if n not in off_chain]
        to_lock = off_chain + listed
        for follower, (leader, _, _) in mimics.items():
            if follower in movable and leader in movable and follower not in to_lock and leader not in to_lock:
                raise ValueError(
                    f"arm model {self.url}: joint '{follower}' mimics '{leader}' (a <mimic> element) "
                    "and both are on the chain to the EE frame; qfb_drake controls independent "
                    f"joints only: list one of them in 'locked_joints'")
        notes = []
        for constraint in constraints:
            self.plant.RemoveConstraint(constraint)
        if constraints:
            notes.append(f"removed {len(constraints)} coupler constraint(s) of <mimic> elements")
        values = self.lock_values(to_lock, mimics)
        self._weld_joints(to_lock, values)
        if off_chain:
            notes.append("locked joint(s) off the chain to the EE frame: "
                         + ", ".join(f"{n} = {values[n]:.4g}" for n in off_chain))
        if listed:
            notes.append("locked joint(s) listed in locked_joints: "
                         + ", ".join(f"{n} = {values[n]:.4g}" for n in listed))
        return values, notes

    def _weld_joints(self, names: list[str], values: dict) -> None:
        plant, model = self.plant, self.model
        actuated = {a.joint().name(): a for a in actuators(plant, model)}
        for name in names:
            joint = plant.GetJointByName(name, model)
            if name in actuated:
                plant.RemoveJointActuator(actuated[name])
            X_FM = _lock_pose(joint, values[name], self.url)
            frame_F, frame_M = joint.frame_on_parent(), joint.frame_on_child()
            plant.RemoveJoint(joint)
            plant.WeldFrames(frame_F, frame_M, X_FM)

    def add_actuators(self, controlled: list[str], efforts: dict) -> list[str]:
        """One actuator per controlled joint, in chain order; notes on what was added."""
        plant, model = self.plant, self.model
        existing = actuators(plant, model)
        if [a.joint().name() for a in existing] == controlled:
            return []
        limits = {a.joint().name(): (a.name(), a.effort_limit()) for a in existing}
        for actuator in existing:
            plant.RemoveJointActuator(actuator)
        added, unlimited = [], []
        for name in controlled:
            if name in limits:
                actuator_name, effort = limits[name]
            else:
                actuator_name, effort = f"{name}_actuator", efforts.get(name, math.inf)
                added.append(name)
            if not effort > 0.0:  # URDF effort 0 or missing: no limit
                effort = math.inf
            if math.isinf(effort):
                unlimited.append(name)
            plant.AddJointActuator(actuator_name, plant.GetJointByName(name, model), effort)
        notes = []
        if added:
            notes.append(f"added actuator(s) for {', '.join(added)} (no <transmission>)")
        if existing and len(added) < len(controlled):
            notes.append("actuators re-declared in joint order")
        if unlimited:
            notes.append(f"no effort limit for {', '.join(unlimited)}")
        return notes


def _lock_pose(joint, value: float, url: str) -> RigidTransform:
    kind = joint.type_name()
    if kind == "revolute":
        return RigidTransform(AngleAxis(value, joint.revolute_axis()), np.zeros(3))
    if kind == "prismatic":
        return RigidTransform(value * joint.translation_axis())
    raise ValueError(f"arm model {url}: joint '{joint.name()}' ({kind}) is off the chain to the EE "
                     "frame and cannot be locked; only revolute, continuous and prismatic joints can")
