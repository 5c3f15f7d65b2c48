"""Structural checks of a URDF or SDF description before Drake parses it.

Drake 1.51 aborts (``SystemExit`` from ``joint.h``) on joint limits with lower > upper, and
replaces a negative or zero mass or an invalid inertia by another value with only a parser
warning; a loop of joints or a link with two parents made the chain walk hang. :func:`read`
reads the link/joint graph of the XML and refuses, each with a ValueError naming the element:

* a joint whose ``parent`` or ``child`` link is not in the file;
* a link that is the child of two joints; a loop of joints; no root link (every link some
  joint's child);
* a revolute or prismatic joint whose limits are not numbers or have lower > upper.

Masses are checked where the dynamics need them (computed torque, :func:`dynamics_problems`):
a negative or non-finite mass, an inertia that is not physically valid (a negative principal
moment, or one larger than the sum of the other two), and a controlled joint that moves
nothing with mass (:meth:`Structure.outboard_mass`). Without dynamics they are notes.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

_LIMITED = ("revolute", "prismatic")
_WORLD = "world"
#: The most links (or joints) a model may have: arms with hands and tools have tens to a few
#: hundred; the checks walk the tree once per controlled joint.
MAX_LINKS = 1000
#: Relative tolerance of the triangle inequality of principal moments (URDF text rounding).
_TRIANGLE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str
    parent: str
    child: str


@dataclass
class Structure:
    """The link/joint graph of one description and its links' inertial values."""

    source: str
    links: tuple[str, ...]
    joints: dict[str, Joint]  # by name
    masses: dict[str, float] = field(default_factory=dict)  # link -> <mass> (links that give one)
    inertial_problems: list[str] = field(default_factory=list)  # one sentence each

    def children(self) -> dict[str, list[Joint]]:
        out: dict[str, list[Joint]] = {}
        for joint in self.joints.values():
            out.setdefault(joint.parent, []).append(joint)
        return out

    def outboard_links(self, joint_name: str) -> list[str]:
        """The links a joint moves: its child and everything below it."""
        children, todo, found = self.children(), [self.joints[joint_name].child], []
        while todo:
            link = todo.pop()
            found.append(link)
            todo += [j.child for j in children.get(link, ())]
        return found

    def outboard_mass(self, joint_name: str) -> float:
        return sum(self.masses.get(link, 0.0) for link in self.outboard_links(joint_name))


def read(root: ET.Element, kind: str, source: str) -> Structure:
    """The checked structure of a parsed URDF (``kind="urdf"``) or SDF document."""
    structure = _read_urdf(root, source) if kind == "urdf" else _read_sdf(root, source)
    size = max(len(structure.links), len(structure.joints))
    if size > MAX_LINKS:
        raise ValueError(f"arm model {source}: {len(structure.links)} links and {len(structure.joints)} "
                         f"joints; the limit is {MAX_LINKS} (qfb_drake.robot.structure.MAX_LINKS)")
    _check_graph(structure)
    return structure


def dynamics_problems(structure: Structure, controlled) -> list[str]:
    """What makes the model unusable for dynamics: invalid inertial values, and controlled
    joints that move no mass (one sentence each, naming the element)."""
    problems = list(structure.inertial_problems)
    for name in controlled:
        if name in structure.joints and not structure.outboard_mass(name) > 0.0:
            links = structure.outboard_links(name)
            problems.append(f"joint '{name}' moves no mass (links {links} have zero or no <mass>): "
                            "its row of the mass matrix is zero")
    return problems


# ----------------------------------------------------------------------------- reading


def _number(text, what: str, source: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        raise ValueError(f"arm model {source}: {what} must be a number; got {text!r}") from None


def _check_limits(name: str, kind: str, lower, upper, source: str) -> None:
    if kind not in _LIMITED or lower is None or upper is None:
        return
    lo = _number(lower, f"joint '{name}' lower limit", source)
    up = _number(upper, f"joint '{name}' upper limit", source)
    if math.isnan(lo) or math.isnan(up):
        raise ValueError(f"arm model {source}: joint '{name}' has a NaN limit (lower={lower}, upper={upper})")
    if lo > up:
        raise ValueError(f"arm model {source}: joint '{name}' has lower limit {lower} above its upper "
                         f"limit {upper}; swap them (or make the joint 'continuous')")


def _inertial(link: str, mass_text, moments: dict, structure: Structure) -> None:
    if mass_text is None:
        return
    source = structure.source
    mass = _number(mass_text, f"link '{link}' <mass>", source)
    if not math.isfinite(mass) or mass < 0.0:
        structure.inertial_problems.append(f"link '{link}' has mass {mass_text}")
        return
    structure.masses[link] = mass
    values = {k: _number(v, f"link '{link}' inertia {k}", source) for k, v in moments.items() if v is not None}
    get = lambda k: values.get(k, 0.0)  # noqa: E731
    I = np.array([[get("ixx"), get("ixy"), get("ixz")], [get("ixy"), get("iyy"), get("iyz")],
                  [get("ixz"), get("iyz"), get("izz")]])
    if not np.all(np.isfinite(I)):
        structure.inertial_problems.append(f"link '{link}' has a non-finite inertia entry")
        return
    principal = np.linalg.eigvalsh(I)
    scale = max(abs(principal).max(), 1e-300)
    if principal[0] < -_TRIANGLE_TOLERANCE * scale or \
            principal[2] > principal[0] + principal[1] + _TRIANGLE_TOLERANCE * scale:
        structure.inertial_problems.append(
            f"link '{link}' has an inertia that is not physically valid (principal moments "
            f"{np.round(principal, 9).tolist()}: each must be ≥ 0 and at most the sum of the other two)")


_MOMENTS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def _read_urdf(root: ET.Element, source: str) -> Structure:
    links = tuple(link.get("name", "") for link in root.findall("link"))
    structure = Structure(source, links, {})
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass, inertia = inertial.find("mass"), inertial.find("inertia")
        moments = {k: inertia.get(k) for k in _MOMENTS} if inertia is not None else {}
        _inertial(link.get("name", ""), mass.get("value") if mass is not None else None, moments, structure)
    for joint in root.findall("joint"):
        name, kind = joint.get("name", ""), joint.get("type", "")
        parent, child = joint.find("parent"), joint.find("child")
        structure.joints[name] = Joint(name, kind, parent.get("link", "") if parent is not None else "",
                                       child.get("link", "") if child is not None else "")
        limit = joint.find("limit")
        if limit is not None:
            _check_limits(name, kind, limit.get("lower"), limit.get("upper"), source)
    return structure


def _read_sdf(root: ET.Element, source: str) -> Structure:
    model = root.find("model")
    if model is None:
        return Structure(source, (), {})
    links = tuple(link.get("name", "") for link in model.findall("link"))
    structure = Structure(source, links, {})
    for link in model.findall("link"):
        inertial = link.find("inertial")
        mass = inertial.findtext("mass") if inertial is not None else None
        if mass is None:  # SDF's default inertial: mass 1, unit inertia
            structure.masses[link.get("name", "")] = 1.0
            continue
        moments = {k: inertial.findtext(f"inertia/{k}") for k in _MOMENTS}
        _inertial(link.get("name", ""), mass, moments, structure)
    for joint in model.findall("joint"):
        name, kind = joint.get("name", ""), joint.get("type", "")
        structure.joints[name] = Joint(name, kind, (joint.findtext("parent") or "").strip(),
                                       (joint.findtext("child") or "").strip())
        _check_limits(name, kind, joint.findtext("axis/limit/lower"), joint.findtext("axis/limit/upper"), source)
    return structure


# ----------------------------------------------------------------------------- the graph


def _check_graph(s: Structure) -> None:
    known = set(s.links) | {_WORLD}
    parent_of: dict[str, Joint] = {}
    for joint in s.joints.values():
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in known:
                raise ValueError(f"arm model {s.source}: joint '{joint.name}' has {role} link "
                                 f"'{link}', which is not a link of the file")
        if joint.child in parent_of:
            raise ValueError(
                f"arm model {s.source}: link '{joint.child}' has two parents (joints "
                f"'{parent_of[joint.child].name}' and '{joint.name}'); each link of an arm hangs "
                "from one joint")
        parent_of[joint.child] = joint
    roots = [link for link in s.links if link not in parent_of]
    if s.links and not roots and _WORLD not in s.links:
        loop = _loop_from(s.links[0], parent_of)
        raise ValueError(f"arm model {s.source}: no root link (every link is a joint's child): "
                         f"joints {loop} form a loop")
    for link in s.links:
        loop = _loop_from(link, parent_of)
        if loop:
            raise ValueError(f"arm model {s.source}: joints {loop} form a kinematic loop (link "
                             f"'{s.joints[loop[0]].child}' is its own ancestor); a serial arm is a tree")


def _loop_from(link: str, parent_of: dict) -> list[str]:
    """The joint names of the loop reached walking up from ``link`` ([] if it reaches a root)."""
    path: list[str] = []
    seen: dict[str, int] = {}
    while link in parent_of:
        if link in seen:
            return path[seen[link]:]
        seen[link] = len(path)
        joint = parent_of[link]
        path.append(joint.name)
        link = joint.parent
    return []
