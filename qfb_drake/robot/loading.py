"""Load an arm description as vendors and ROS description packages publish it.

:func:`load_model` parses one model into a MultibodyPlant (before ``Finalize``) so that the
plant holds exactly the joints the controller drives, and returns a :class:`LoadedArm` record
with their names, limits and a :class:`LoadSummary` of everything that was changed or skipped:

* ``package://NAME/...`` URIs resolve from, in this order, the ``packages`` option
  (``{name: folder}``), ``package.xml`` files beside or above the model file, ``ROS_PACKAGE_PATH``
  and ROS 2's ``AMENT_PREFIX_PATH`` (``share/<pkg>/package.xml``). If ``NAME`` is none of those
  but a folder beside or above the model holds the referenced file (a package whose
  ``package.xml`` says another ``<name>``), ``NAME`` is mapped to that folder and the summary
  says so. ``*.xacro`` files are expanded with the ``xacro`` package (``$(find pkg)`` uses the
  same package map).
* A URDF (or SDF) is loaded from a processed copy: ``<collision>`` elements are dropped (the control
  loop uses no contact, and Drake 1.51 rejects STL/DAE collision meshes); visual mesh files are
  rewritten to absolute ``file://`` URIs (a copy parsed from a string cannot resolve relative
  paths), and meshes meshcat cannot draw are converted to OBJ (:mod:`qfb_drake.robot.meshes`); a
  ``<material>`` name defined again with a different colour is renamed in the copy. Drake's
  parser warnings (``safety_controller``, ``mechanicalReduction``, joint ``friction``, ...) go to
  the summary instead of the terminal. SDF ``model://`` mesh URIs resolve like ``package://``;
  an SDF copy cannot hold ``<include>`` of other files. Other formats (MJCF, .dmd.yaml) are
  parsed as they are.
* The root body (the one body that is no joint's child) is welded to the world, whatever its
  name, at ``base_position`` / ``base_rpy_deg``, or the frame ``base_frame`` is. A ``floating``
  or ``planar`` joint in the file is refused.
* ``ee_parent`` + ``ee_offset`` + ``ee_rpy_deg`` add a FixedOffsetFrame ``ee_frame`` (default
  ``tcp``): a tool-centre point the file does not have.
* Joints off the chain from the root to the EE frame (gripper fingers, mimic joints), and those
  in ``locked_joints``, are removed and welded at their lock value: ``q0[name]`` if given, the
  mimic relation for a follower of a locked joint, else 0 clamped to the limits. The coupler
  constraints of ``<mimic>`` elements are removed first (a continuous plant cannot simulate
  them).
* Every controlled joint gets a JointActuator, in chain order (actuation matrix = identity),
  with the URDF ``<limit effort>`` as its effort limit, also without ``<transmission>``.

A model that cannot be used raises ValueError naming the element and what to do.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional
from urllib.parse import unquote, urlparse

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import PackageMap, Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, ModelInstanceIndex

from qfb_drake.robot import meshes

#: Joint types refused anywhere in a model: qfb_drake welds the root to the world itself.
_FREE_JOINT_TYPES = {"quaternion_floating": "floating", "rpy_floating": "floating",
                     "planar": "planar"}
MIN_CONTROLLED_JOINTS = 6  # the laws resolve a 6-D hand twist


@dataclass
class LoadOptions:
    """How to place and cut a model (the ``SimulationConfig`` fields of the same names)."""

    ee_frame: Optional[str] = None  # None: no chain check (every movable joint is controlled)
    ee_parent: Optional[str] = None
    ee_offset: tuple = (0.0, 0.0, 0.0)
    ee_rpy_deg: tuple = (0.0, 0.0, 0.0)
    packages: dict = field(default_factory=dict)
    base_frame: Optional[str] = None
    base_position: tuple = (0.0, 0.0, 0.0)
    base_rpy_deg: tuple = (0.0, 0.0, 0.0)
    locked_joints: tuple = ()
    q0: Optional[dict] = None  # {joint: value}; only the locked joints' entries are used here

    @classmethod
    def from_config(cls, config, default_ee_frame: Optional[str] = "hand") -> "LoadOptions":
        """The options of a ``SimulationConfig``; ``default_ee_frame`` if it names none."""
        ee_frame = config.ee_frame or ("tcp" if config.ee_parent else default_ee_frame)
        return cls(
            ee_frame=ee_frame, ee_parent=config.ee_parent, ee_offset=tuple(config.ee_offset),
            ee_rpy_deg=tuple(config.ee_rpy_deg), packages=dict(config.packages or {}),
            base_frame=config.base_frame, base_position=tuple(config.base_position),
            base_rpy_deg=tuple(config.base_rpy_deg), locked_joints=tuple(config.locked_joints),
            q0=dict(config.q0) if isinstance(config.q0, dict) else None,
        )

    def base_pose(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(np.radians(np.asarray(self.base_rpy_deg, float))),
                              np.asarray(self.base_position, float))


@dataclass(frozen=True)
class LoadSummary:
    """What loading changed or skipped, and the parser's warnings."""

    source: str
    notes: tuple[str, ...] = ()  # one sentence each: what was changed or skipped, and why
    parser_warnings: tuple[str, ...] = ()  # Drake's parser warnings, verbatim

    @property
    def warnings(self) -> tuple[str, ...]:
        """Everything a run's health record lists as model warnings."""
        return self.notes + self.parser_warnings

    def line(self) -> str:
        """One line: the notes, and the parser warnings counted by kind."""
        parts = list(self.notes)
        if self.parser_warnings:
            kinds: dict[str, int] = {}
            for text in self.parser_warnings:
                kind = _warning_kind(text)
                kinds[kind] = kinds.get(kind, 0) + 1
            listed = ", ".join(k if n == 1 else f"{k} x{n}" for k, n in kinds.items())
            parts.append(f"{len(self.parser_warnings)} parser warning(s) ignored ({listed})")
        body = "; ".join(parts) if parts else "loaded as published, nothing skipped"
        return f"{self.source}: {body}"


def _warning_kind(text: str) -> str:
    for pattern in (r"tag '([^']+)'", r"'([^']+)' attribute", r"element '([^']+)'"):
        match = re.search(pattern, text)
        if match:
            return match.group(1)
    return re.sub(r"^.*?warning: ", "", text)[:60]


@dataclass(frozen=True)
class LoadedArm:
    """The arm as the controller sees it (arrays are per controlled joint, in ``joint_names``
    order, which is the plant's position order after ``Finalize``)."""

    model: ModelInstanceIndex
    url: str
    root: str  # the body welded to the world
    ee_frame: Optional[str]
    joint_names: tuple[str, ...]  # controlled joints, root to EE
    locked: dict  # {joint: value it is welded at}
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_limit: np.ndarray  # rad/s or m/s (inf if the file gives none)
    effort_limit: np.ndarray  # N·m or N, the actuators' limits (inf if none)
    damping: np.ndarray  # the joints' viscous damping (part of the plant's dynamics)
    continuous: tuple[bool, ...]  # unlimited revolute joints (URDF ``continuous``)
    summary: LoadSummary

    def check_finalized(self, plant: MultibodyPlant) -> None:
        """After ``Finalize``: the plant's positions are exactly ``joint_names``, in order."""
        starts = [plant.GetJointByName(n, self.model).position_start() for n in self.joint_names]
        if starts != list(range(len(starts))) or plant.num_positions() != len(starts):
            order = sorted(self.joint_names, key=lambda n: plant.GetJointByName(n, self.model).position_start())
            raise ValueError(
                f"arm model {self.url}: the plant orders its joints {order}, not root to EE "
                f"{list(self.joint_names)}; qfb_drake supports serial chains")


# ----------------------------------------------------------------------------- packages


def _ancestors(folder: Path):
    folder = folder.resolve()
    yield folder
    yield from folder.parents


def _package_name(package_xml: Path) -> Optional[str]:
    try:
        name = ET.parse(package_xml).getroot().findtext("name")
    except (ET.ParseError, OSError):
        return None
    return name.strip() if name else None


def _add_explicit_packages(package_map: PackageMap, explicit: dict) -> None:
    for name, folder in explicit.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"config field 'packages': package names must be strings; got {name!r}")
        path = Path(str(folder)).expanduser()
        if not path.is_dir():
            raise ValueError(f"config field 'packages': folder {path} for package '{name}' does not exist")
        _add_package(package_map, name, path.resolve())


def _add_packages_above(package_map: PackageMap, model_dir: Path) -> None:
    """package.xml files beside or above the model file (the nearest wins)."""
    for folder in _ancestors(model_dir):
        xml = folder / "package.xml"
        name = _package_name(xml) if xml.is_file() else None
        if name:
            _add_package(package_map, name, folder)


def _add_environment_packages(package_map: PackageMap) -> None:
    """ROS_PACKAGE_PATH (searched downward) and AMENT_PREFIX_PATH (share/<pkg>/package.xml)."""
    found = _environment_packages(os.environ.get("ROS_PACKAGE_PATH", ""),
                                  os.environ.get("AMENT_PREFIX_PATH", ""))
    for name, folder in found:
        _add_package(package_map, name, folder)


@functools.lru_cache(maxsize=8)
def _environment_packages(ros_package_path: str, ament_prefix_path: str) -> tuple:
    """(name, folder) pairs, first first; cached, as a sweep loads the arm once per run."""
    xmls = []
    for root in filter(None, ros_package_path.split(os.pathsep)):
        if Path(root).is_dir():
            xmls += sorted(Path(root).rglob("package.xml"))
    for prefix in filter(None, ament_prefix_path.split(os.pathsep)):
        share = Path(prefix) / "share"
        if share.is_dir():
            xmls += sorted(share.glob("*/package.xml"))
    return tuple((name, xml.parent) for xml in xmls if (name := _package_name(xml)))


def _add_package(package_map: PackageMap, name: str, folder: Path) -> None:
    if not package_map.Contains(name):  # the first source wins
        package_map.Add(name, str(folder))


class _Resolver:
    """package:// (with the name-mismatch fallback), file:// and relative paths to files."""

    def __init__(self, package_map: PackageMap, model_dir: Optional[Path]):
        self.package_map = package_map
        self.model_dir = model_dir
        self.notes: list[str] = []

    def __call__(self, uri: str) -> Path:
        parsed = urlparse(uri)
        if parsed.scheme == "package":
            return self._package(parsed.netloc, unquote(parsed.path).lstrip("/"), uri)
        if parsed.scheme == "file":
            return Path(unquote(parsed.path))
        if parsed.scheme:
            raise ValueError(f"URI scheme '{parsed.scheme}://' is not supported ({uri})")
        path = Path(uri).expanduser()
        if not path.is_absolute():
            path = (self.model_dir or Path.cwd()) / path
        return path

    def _package(self, name: str, rest: str, uri: str) -> Path:
        if self.package_map.Contains(name):
            return Path(self.package_map.GetPath(name)) / rest
        for folder in _ancestors(self.model_dir) if self.model_dir else ():
            for candidate in (folder, folder / name):
                if (candidate / rest).exists():
                    self.package_map.Add(name, str(candidate))
                    xml = candidate / "package.xml"
                    said = _package_name(xml) if xml.is_file() else None
                    why = f"its package.xml says '{said}'" if said else "no package.xml names it"
                    self.notes.append(f"package '{name}' mapped to {candidate} ({why})")
                    return candidate / rest
        known = ", ".join(self.package_map.GetPackageNames()) or "none"
        raise ValueError(
            f"unknown package '{name}' in {uri}: no package.xml beside or above the model, in "
            f"ROS_PACKAGE_PATH or AMENT_PREFIX_PATH names it, and no folder there holds '{rest}'; "
            f"give its folder with the 'packages' field (--package {name}=PATH); known: {known}")


# ----------------------------------------------------------------------------- the URDF copy


def _expand_xacro(path: Path, package_map: PackageMap) -> str:
    import xacro
    from xacro import substitution_args

    missing = []  # xacro wraps what find raises in its own error: remember it here

    def find(package: str) -> str:
        if package_map.Contains(package):
            return package_map.GetPath(package)
        missing.append(package)
        raise ValueError(package)

    original = substitution_args._eval_find
    substitution_args._eval_find = find
    try:
        return xacro.process_file(str(path)).toxml()
    except Exception as error:  # xacro raises its own exception types
        if missing:
            raise ValueError(
                f"could not expand xacro file {path}: $(find {missing[0]}): unknown package; give "
                f"its folder with --package {missing[0]}=PATH (config field 'packages')") from None
        raise ValueError(f"could not expand xacro file {path}: {error}") from None
    finally:
        substitution_args._eval_find = original


def _material_signature(element: ET.Element) -> tuple:
    return tuple(sorted((child.tag, tuple(sorted(child.attrib.items()))) for child in element))


@dataclass
class _UrdfCopy:
    text: str  # the processed URDF or SDF
    notes: list  # what was changed or skipped
    efforts: dict  # {joint: <limit effort>}
    mimics: dict  # {follower: (leader, multiplier, offset)} from <mimic> elements


def _link_of(joint: ET.Element, tag: str) -> str:
    element = joint.find(tag)
    return element.get("link", "?") if element is not None else "?"


def _mesh_uri(mesh: ET.Element, kind: str):
    """(get, set) of a visual mesh's file reference: URDF ``filename=``, SDF ``<uri>``."""
    if kind == "urdf":
        return mesh.get("filename"), lambda value: mesh.set("filename", value)
    uri = mesh.find("uri")
    if uri is None:
        return None, None
    return (uri.text or "").strip(), lambda value: setattr(uri, "text", value)


def _process_description(text: str, source: str, resolve: _Resolver, kind: str) -> _UrdfCopy:
    """The processed copy of a URDF or SDF file (see the module docstring)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as error:
        raise ValueError(f"could not load arm model {source}: not valid XML: {error}") from None
    expected = "robot" if kind == "urdf" else "sdf"
    if root.tag != expected:
        raise ValueError(f"could not load arm model {source}: the root element is <{root.tag}>, not <{expected}>")
    notes: list[str] = []
    for joint in root.iter("joint") if kind == "urdf" else ():  # Drake frees a 'floating' child silently
        if joint.get("type") in ("floating", "planar"):
            raise _free_joint_error(source, joint.get("name"), joint.get("type"),
                                    _link_of(joint, "parent"), _link_of(joint, "child"))
    parents = {child: parent for parent in root.iter() for child in parent}

    collisions = [c for c in root.iter("collision")]
    for element in collisions:
        parents[element].remove(element)
    if collisions:
        notes.append(f"dropped {len(collisions)} <collision> element(s) (the control loop uses no contact)")

    converted, failed = {}, []
    for visual in list(root.iter("visual")):
        mesh = visual.find("geometry/mesh")
        uri, set_uri = _mesh_uri(mesh, kind) if mesh is not None else (None, None)
        if not uri:
            continue
        if uri.startswith("model://"):  # SDF's form of package://
            uri = "package://" + uri[len("model://"):]
        try:
            path = resolve(uri)
            drawable = meshes.for_meshcat(path)
        except (ValueError, meshes.MeshConversionError) as error:
            failed.append(f"{uri} ({error})")
            parents[visual].remove(visual)
            continue
        if drawable != path:
            converted.setdefault(path.suffix.lower().lstrip(".").upper(), set()).add(path)
        set_uri(drawable.resolve().as_uri())
    for suffix, paths in converted.items():
        notes.append(f"converted {len(paths)} {suffix} visual mesh(es) to OBJ for meshcat")
    if failed:
        notes.append(f"{len(failed)} visual mesh(es) not shown: " + "; ".join(failed))
    if kind == "sdf":
        efforts = {}
        for joint in root.iter("joint"):
            effort = joint.findtext("axis/limit/effort")
            with contextlib.suppress(TypeError, ValueError):
                efforts[joint.get("name")] = float(effort)
        return _UrdfCopy(ET.tostring(root, encoding="unicode"), notes, efforts, {})

    definitions: dict[str, tuple] = {}
    renamed = []
    for material in root.iter("material"):
        name = material.get("name")
        if not name or len(material) == 0:  # a reference, not a definition
            continue
        signature = _material_signature(material)
        if name not in definitions:
            definitions[name] = signature
        elif definitions[name] != signature:
            k = 2
            while f"{name}_{k}" in definitions:
                k += 1
            material.set("name", f"{name}_{k}")
            definitions[f"{name}_{k}"] = signature
            renamed.append(f"'{name}' -> '{name}_{k}'")
    if renamed:
        notes.append("material(s) defined twice with different colours renamed: " + ", ".join(renamed))

    efforts, mimics = {}, {}
    for joint in root.iter("joint"):
        name, limit, mimic = joint.get("name"), joint.find("limit"), joint.find("mimic")
        try:
            if limit is not None and limit.get("effort") is not None:
                efforts[name] = float(limit.get("effort"))
            if mimic is not None and mimic.get("joint"):
                mimics[name] = (mimic.get("joint"), float(mimic.get("multiplier", 1.0)),
                                float(mimic.get("offset", 0.0)))
        except ValueError:
            raise ValueError(f"could not load arm model {source}: joint '{name}' has a <limit> or "
                             "<mimic> attribute that is not a number") from None
    return _UrdfCopy(ET.tostring(root, encoding="unicode"), notes, efforts, mimics)


class _CollectDrakeWarnings(logging.Handler):
    """Keeps Drake's log records (parser warnings) off the terminal while active."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())

    def __enter__(self):
        self._logger = logging.getLogger("drake")
        self._propagate = self._logger.propagate
        self._logger.addHandler(self)
        self._logger.propagate = False
        return self

    def __exit__(self, *exc):
        self._logger.removeHandler(self)
        self._logger.propagate = self._propagate


# ----------------------------------------------------------------------------- the plant


def load_model(plant: MultibodyPlant, url: str, options: LoadOptions | None = None,
               parser: Parser | None = None) -> LoadedArm:
    """Parse ``url`` (a ``package://``/``file://`` URL or a path) into ``plant``; see the module
    docstring. ``parser``: one whose package map already holds packages to use (e.g. the
    shipped ``qfb_drake`` package, :func:`qfb_drake.robot.arms.load_arm`). Call before
    ``plant.Finalize()``, then :meth:`LoadedArm.check_finalized`."""
    options = options or LoadOptions()
    parser = parser or Parser(plant)
    package_map = parser.package_map()
    _add_explicit_packages(package_map, options.packages or {})
    if url.startswith(("package://", "file://")):
        _add_environment_packages(package_map)
        path = _Resolver(package_map, None)(url).resolve()
        _add_packages_above(package_map, path.parent)
    elif "://" in url:
        raise ValueError(f"could not load arm model {url!r}: only package:// and file:// URLs "
                         "and file paths are supported")
    else:  # the model's own package (beside or above it) before the environment's
        path = Path(url).expanduser().resolve()
        _add_packages_above(package_map, path.parent)
        _add_environment_packages(package_map)
    if not path.is_file():
        raise ValueError(f"could not load arm model {url!r}: file {path} does not exist")
    resolve = _Resolver(package_map, path.parent)
    notes: list[str] = []
    efforts: dict = {}
    mimics: dict = {}
    name = path.name.lower()
    constraints_before = set(_constraint_ids(plant))
    with _CollectDrakeWarnings() as captured:
        try:
            if name.endswith((".xacro", ".urdf", ".sdf")):
                kind = "sdf" if name.endswith(".sdf") else "urdf"
                text = _expand_xacro(path, package_map) if name.endswith(".xacro") else path.read_text()
                copy = _process_description(text, url, resolve, kind)
                notes, efforts, mimics = copy.notes, copy.efforts, copy.mimics
                models = parser.AddModelsFromString(copy.text, kind)
            else:
                models = parser.AddModels(str(path))
        except (RuntimeError, OSError) as error:  # Drake reports parse errors as RuntimeError
            message = _name_the_file(str(error), path)
            raise ValueError(f"could not load arm model {url!r}: {message}") from error
    notes = resolve.notes + notes
    if len(models) != 1:
        raise ValueError(f"arm model {url!r} defines {len(models)} models; expected one")
    model = models[0]
    try:
        root, ee, locked, controlled, surgery_notes = _cut(
            plant, model, url, options, mimics,
            [c for c in _constraint_ids(plant) if c not in constraints_before], efforts)
    except RuntimeError as error:  # a Drake refusal the checks above did not foresee
        raise ValueError(f"arm model {url}: {error}") from error
    notes += surgery_notes
    joints = [plant.GetJointByName(j, model) for j in controlled]
    actuators = {a.joint().name(): a for a in _actuators(plant, model)}
    damping = np.array([float(j.default_damping_vector()[0]) for j in joints])
    if np.any(damping > 0.0):
        notes.append("joint damping in the model (part of the plant and of inverse dynamics): "
                     + ", ".join(f"{j} {d:g}" for j, d in zip(controlled, damping) if d > 0))
    lower = np.array([j.position_lower_limits()[0] for j in joints])
    upper = np.array([j.position_upper_limits()[0] for j in joints])
    return LoadedArm(
        model=model, url=url, root=root, ee_frame=ee, joint_names=tuple(controlled),
        locked=locked, position_lower=lower, position_upper=upper,
        velocity_limit=np.array([j.velocity_upper_limits()[0] for j in joints]),
        effort_limit=np.array([actuators[j].effort_limit() for j in controlled]),
        damping=damping,
        continuous=tuple(bool(j.type_name() == "revolute" and np.isinf(lo) and np.isinf(up))
                         for j, lo, up in zip(joints, lower, upper)),
        summary=LoadSummary(source=str(path.name), notes=tuple(notes),
                            parser_warnings=tuple(_name_the_file(m, path.name)
                                                  for m in captured.messages)),
    )


def _name_the_file(message: str, path) -> str:
    """Drake names a model parsed from a string '<literal-string>.urdf': say which file it is."""
    return re.sub(r"<literal-string>\.\w+", str(path), message)


def _cut(plant, model, url, options, mimics, constraints, efforts):
    """Weld the root, add the TCP, lock the joints off the chain, add the actuators."""
    surgery = _Surgery(plant, model, url, options)
    surgery.refuse_free_joints()
    ee = surgery.add_ee_frame()
    root = surgery.weld_root()
    chain = surgery.chain_to(ee, root)
    locked, lock_notes = surgery.lock(chain, mimics, constraints)
    controlled = [j for j in chain if j not in locked and plant.GetJointByName(j, model).num_velocities() > 0]
    if ee is not None and len(controlled) < MIN_CONTROLLED_JOINTS:
        raise ValueError(
            f"arm model {url}: the chain from '{root}' to the EE frame '{ee}' has "
            f"{len(controlled)} controlled joint(s) {controlled}; the laws need at least "
            f"{MIN_CONTROLLED_JOINTS}: choose an EE frame further out (config field 'ee_frame' "
            "or 'ee_parent') or take joints out of 'locked_joints'")
    notes = surgery.notes + lock_notes + surgery.add_actuators(controlled, efforts)
    return root, ee, locked, controlled, notes


def _actuators(plant: MultibodyPlant, model: ModelInstanceIndex) -> list:
    """The model's actuators in index order (GetJointActuatorIndices(model) is empty before
    Finalize in Drake 1.51)."""
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices()]
    return [a for a in actuators if a.model_instance() == model]


def _constraint_ids(plant: MultibodyPlant) -> list:
    return list(plant.GetConstraintIds())


class _Surgery:
    """The plant edits after parsing, before Finalize (one model instance)."""

    def __init__(self, plant: MultibodyPlant, model: ModelInstanceIndex, url: str, options: LoadOptions):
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
            if joint.type_name() in _FREE_JOINT_TYPES:
                raise _free_joint_error(self.url, joint.name(), _FREE_JOINT_TYPES[joint.type_name()],
                                        joint.parent_body().name(), joint.child_body().name())

    def add_ee_frame(self) -> Optional[str]:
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

    def weld_root(self) -> str:
        """Weld the root body (or ``base_frame``) at the base pose; the welded body's name."""
        plant, o = self.plant, self.options
        X_WB = o.base_pose()
        moved = not X_WB.IsExactlyIdentity()
        children = {j.child_body().index(): j for j in self.joints()}
        bodies = [plant.get_body(b) for b in plant.GetBodyIndices(self.model)]
        roots = [b for b in bodies if b.index() not in children]
        if o.base_frame is not None:
            if not plant.HasFrameNamed(o.base_frame, self.model):
                raise ValueError(f"config field 'base_frame': no frame named '{o.base_frame}' in "
                                 f"{self.url}; frames: {self.frame_names()}")
            frame = plant.GetFrameByName(o.base_frame, self.model)
            if frame.body().index() in children:
                raise ValueError(
                    f"config field 'base_frame': frame '{o.base_frame}' is on body "
                    f"'{frame.body().name()}', which joint '{children[frame.body().index()].name()}' "
                    f"attaches to its parent; choose a frame on a root body: {[b.name() for b in roots]}")
            plant.WeldFrames(plant.world_frame(), frame, X_WB)
            for other in roots:
                if other.index() != frame.body().index():
                    plant.WeldFrames(plant.world_frame(), other.body_frame(), RigidTransform())
                    self.notes.append(f"extra root body '{other.name()}' welded at the world origin")
            return frame.body().name()
        if len(roots) > 1:
            raise ValueError(
                f"arm model {self.url}: {len(roots)} bodies are no joint's child "
                f"({[b.name() for b in roots]}); say which one is the arm's base with the "
                "'base_frame' field")
        if roots:
            plant.WeldFrames(plant.world_frame(), roots[0].body_frame(), X_WB)
            return roots[0].name()
        # The file attaches the root to the world itself (a URDF 'world' link).
        world = plant.world_body().index()
        to_world = [j for j in self.joints() if j.parent_body().index() == world]
        if moved:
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
        return to_world[0].child_body().name() if to_world else "world"

    def chain_to(self, ee: Optional[str], root: str) -> list[str]:
        """Joint names from the world to the EE frame's body (all joints if ``ee`` is None);
        the chain must start at the welded ``root``."""
        plant = self.plant
        if ee is None:
            return [j.name() for j in self.joints()]
        by_child = {}
        for j in plant.GetJointIndices():
            joint = plant.get_joint(j)
            by_child[joint.child_body().index()] = joint
        body = plant.GetFrameByName(ee, self.model).body()
        chain, top = [], body
        while body.index() != plant.world_body().index():
            joint = by_child[body.index()]  # every body has a parent joint after weld_root
            chain.append(joint.name())
            top, body = body, joint.parent_body()
        if top.name() != root and root != "world":
            raise ValueError(
                f"arm model {self.url}: no chain of joints from the base '{root}' to the EE frame "
                f"'{ee}' (its chain starts at body '{top.name()}'); set 'base_frame' to a frame on "
                f"'{top.name()}' or choose an EE frame on the arm")
        return [name for name in reversed(chain) if plant.HasJointNamed(name, self.model)]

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
        plant, model = self.plant, self.model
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
            plant.RemoveConstraint(constraint)
        if constraints:
            notes.append(f"removed {len(constraints)} coupler constraint(s) of <mimic> elements")
        values = self.lock_values(to_lock, mimics)
        actuated = {a.joint().name(): a for a in _actuators(plant, model)}
        for name in to_lock:
            joint = plant.GetJointByName(name, model)
            if name in actuated:
                plant.RemoveJointActuator(actuated[name])
            X_FM = _lock_pose(joint, values[name], self.url)
            frame_F, frame_M = joint.frame_on_parent(), joint.frame_on_child()
            plant.RemoveJoint(joint)
            plant.WeldFrames(frame_F, frame_M, X_FM)
        if off_chain:
            notes.append("locked joint(s) off the chain to the EE frame: "
                         + ", ".join(f"{n} = {values[n]:.4g}" for n in off_chain))
        if listed:
            notes.append("locked joint(s) listed in locked_joints: "
                         + ", ".join(f"{n} = {values[n]:.4g}" for n in listed))
        return values, notes

    def add_actuators(self, controlled: list[str], efforts: dict) -> list[str]:
        """One actuator per controlled joint, in chain order; notes on what was added."""
        plant, model = self.plant, self.model
        existing = _actuators(plant, model)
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


def _free_joint_error(url: str, name: str, kind: str, parent: str, child: str) -> ValueError:
    return ValueError(
        f"arm model {url}: joint '{name}' is a {kind} joint (between '{parent}' and '{child}'); "
        "qfb_drake welds the arm's root to the world itself: delete the joint (and its parent "
        "link if it is only a 'world' placeholder) or make it type 'fixed', and place the base "
        "with base_position / base_rpy_deg")


def _lock_pose(joint, value: float, url: str) -> RigidTransform:
    kind = joint.type_name()
    if kind == "revolute":
        return RigidTransform(AngleAxis(value, joint.revolute_axis()), np.zeros(3))
    if kind == "prismatic":
        return RigidTransform(value * joint.translation_axis())
    raise ValueError(f"arm model {url}: joint '{joint.name()}' ({kind}) is off the chain to the EE "
                     "frame and cannot be locked; only revolute, continuous and prismatic joints can")
