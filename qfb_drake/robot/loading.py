"""Load an arm description as vendors and ROS description packages publish it.

:func:`load_model` parses one model into a MultibodyPlant (before ``Finalize``) so that the
plant holds exactly the joints the controller drives, and returns a :class:`LoadedArm` record
with their names, limits and a :class:`LoadSummary` of everything that was changed or skipped:

* ``package://NAME/...`` URIs resolve through Drake's ``PackageMap``, filled from the
  ``packages`` option, ``package.xml`` files beside or above the model, ``ROS_PACKAGE_PATH`` and
  ``AMENT_PREFIX_PATH`` (:mod:`qfb_drake.robot.packages`, which also maps a ``NAME`` that differs
  from the model's own ``package.xml``, and says so).
* Every file the model pulls in (meshes, their glTF buffers and images, OBJ materials and
  textures, xacro and MJCF includes) must lie inside the model's folder or a package's folder
  (:mod:`qfb_drake.robot.file_access`); anything else is refused with the path named.
* ``*.xacro`` files (and a ``.urdf`` that is really xacro) are expanded by xacro, which runs the
  Python in them: a notice names the file (:mod:`qfb_drake.robot.xacro_files`). No other format
  executes anything. Model directives (``.dmd.yaml``) are refused: what they pull in cannot be
  checked before Drake parses it.
* A URDF or SDF is checked before Drake sees it (:mod:`qfb_drake.robot.structure`: loops, two
  parents, no root, lower > upper; masses and inertias when ``dynamics``) and loaded from a
  processed copy (:mod:`qfb_drake.robot.description_copy`: no ``<collision>``, meshes for
  meshcat, absolute mesh URIs, ...). Drake's parser warnings go to the summary, not the
  terminal. MJCF is parsed as it is, after its file references are checked.
* The plant edits (:mod:`qfb_drake.robot.surgery`): the root body welded to the world at
  ``base_position`` / ``base_rpy_deg`` (or ``base_frame``); ``floating`` / ``planar`` joints
  refused; ``ee_parent`` + ``ee_offset`` + ``ee_rpy_deg`` add a FixedOffsetFrame ``ee_frame``;
  joints off the chain to the EE frame (fingers, mimic joints) and ``locked_joints`` welded at
  their lock value, their coupler constraints removed; one JointActuator per controlled joint,
  in chain order, with the URDF ``<limit effort>``.

A model that cannot be used raises ValueError naming the element and what to do; whatever
Drake raises while parsing or editing (also ``SystemExit`` from a failed C++ assertion) becomes
a ValueError naming the model.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from qfb_drake.core.choices import JointLevel
from qfb_drake.robot import description_copy, packages, structure, xacro_files
from qfb_drake.robot.drake_log import collected_drake_warnings
from qfb_drake.robot.packages import ModelFiles
from qfb_drake.robot.surgery import actuators, cut


#: The largest model file (URDF, SDF, xacro, MJCF) loading reads: 64 MiB, far above any
#: published arm's description (they are kilobytes to a few megabytes).
MAX_MODEL_BYTES = 64 * 2 ** 20


@dataclass
class LoadOptions:
    """How to place and cut a model (the ``SimulationConfig`` fields of the same names)."""

    ee_frame: str | None = None  # None: no chain check (every movable joint is controlled)
    ee_parent: str | None = None
    ee_offset: tuple = (0.0, 0.0, 0.0)
    ee_rpy_deg: tuple = (0.0, 0.0, 0.0)
    packages: dict = field(default_factory=dict)
    trust_xacro: bool = False  # expand xacro (runs the Python in it); else a xacro model is refused
    base_frame: str | None = None
    base_position: tuple = (0.0, 0.0, 0.0)
    base_rpy_deg: tuple = (0.0, 0.0, 0.0)
    locked_joints: tuple = ()
    q0: dict | None = None  # {joint: value}; only the locked joints' entries are used here
    dynamics: bool = False  # the run needs masses and inertias (computed torque)

    @classmethod
    def from_config(cls, config, default_ee_frame: str | None = "hand") -> "LoadOptions":
        """The options of a ``SimulationConfig``; ``default_ee_frame`` if it names none."""
        ee_frame = config.ee_frame or ("tcp" if config.ee_parent else default_ee_frame)
        return cls(
            ee_frame=ee_frame, ee_parent=config.ee_parent, ee_offset=tuple(config.ee_offset),
            ee_rpy_deg=tuple(config.ee_rpy_deg), packages=dict(config.packages or {}),
            trust_xacro=bool(config.trust_xacro),
            base_frame=config.base_frame, base_position=tuple(config.base_position),
            base_rpy_deg=tuple(config.base_rpy_deg), locked_joints=tuple(config.locked_joints),
            q0=dict(config.q0) if isinstance(config.q0, dict) else None,
            dynamics=str(config.joint_level) == JointLevel.COMPUTED_TORQUE,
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
    ee_frame: str | None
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


# ----------------------------------------------------------------------------- the plant


def model_path(url: str, package_map, explicit: dict) -> Path:
    """The model file of ``url`` (a ``package://``/``file://`` URL or a path), with the package
    map filled for it (:func:`qfb_drake.robot.packages.populate`)."""
    if url.startswith(("package://", "file://")):
        packages.populate(package_map, None, explicit)
        try:
            path = Path(package_map.ResolveUrl(url)).resolve()
        except RuntimeError as error:
            message = str(error)
            if url.startswith("package://") and not package_map.Contains(url[10:].split("/")[0]):
                name = url[10:].split("/")[0]
                message = (f"unknown package '{name}': no package.xml in ROS_PACKAGE_PATH or "
                           f"AMENT_PREFIX_PATH names it; give its folder with the 'packages' field "
                           f"(--package {name}=PATH)")
            raise ValueError(f"could not load arm model {url!r}: {message}") from None
        packages.populate(package_map, path.parent, {})
    elif "://" in url:
        raise ValueError(f"could not load arm model {url!r}: only package:// and file:// URLs "
                         "and file paths are supported")
    else:  # the model's own package (beside or above it) before the environment's
        path = Path(url).expanduser().resolve()
        packages.populate(package_map, path.parent, explicit)
    if not path.is_file():
        raise ValueError(f"could not load arm model {url!r}: file {path} does not exist")
    size = path.stat().st_size
    if size > MAX_MODEL_BYTES:
        raise ValueError(f"could not load arm model {url!r}: file {path} is {size / 2 ** 20:.0f} MiB, "
                         f"more than the {MAX_MODEL_BYTES // 2 ** 20} MiB a model file may be "
                         "(qfb_drake.robot.loading.MAX_MODEL_BYTES)")
    if path.name.lower().endswith(".dmd.yaml"):
        raise ValueError(f"could not load arm model {url!r}: model directives (.dmd.yaml) are not "
                         "supported, as the files they pull in cannot be checked before Drake "
                         "parses them; give the URDF, SDF or MJCF file of the arm")
    return path


@dataclass
class _Parsed:
    models: list
    notes: list
    efforts: dict
    mimics: dict
    structure: structure.Structure | None


def _parse(parser: Parser, path: Path, url: str, files: ModelFiles, trust_xacro: bool) -> _Parsed:
    """Add the model to the plant: the processed copy of a URDF/SDF (xacro expanded, if
    trusted; refused otherwise), else the file itself after its file references are checked."""
    name = path.name.lower()
    if xacro_files.is_xacro(path) or name.endswith((".urdf", ".sdf")):
        kind = "sdf" if name.endswith(".sdf") else "urdf"
        notes = []
        if xacro_files.is_xacro(path):
            if not trust_xacro:
                raise ValueError(xacro_files.untrusted_message(path))
            text = xacro_files.expand(path, files)
            notes.append(f"expanded xacro file {path.name} (xacro runs the code in it)")
        else:
            text = path.read_text()
        copy = description_copy.process(text, url, files, kind)
        models = parser.AddModelsFromString(copy.text, kind)
        return _Parsed(models, notes + copy.notes, copy.efforts, copy.mimics, copy.structure)
    if name.endswith((".xml", ".mjcf")):
        description_copy.check_mjcf(path, files)
    return _Parsed(parser.AddModels(str(path)), [], {}, {}, None)


def _drake_error(url: str, path: Path, error: BaseException) -> ValueError:
    message = _name_the_file(str(error) or type(error).__name__, path.name)
    return ValueError(f"could not load arm model {url!r}: {message}")


@dataclass
class ParsedModel:
    """One model added to a plant as the file gives it (no surgery yet)."""

    model: ModelInstanceIndex
    path: Path
    files: ModelFiles
    parsed: _Parsed
    constraints: list  # the coupler constraints its <mimic> elements added
    warnings: list  # Drake's parser warnings


def parse_model(plant: MultibodyPlant, url: str, options: LoadOptions, parser: Parser) -> ParsedModel:
    """Resolve, check and parse ``url`` into ``plant`` (one model instance); ValueError names
    what is wrong, whatever Drake raised."""
    with collected_drake_warnings() as captured:
        path = model_path(url, parser.package_map(), options.packages or {})
        files = ModelFiles(parser.package_map(), path)
        constraints_before = set(plant.GetConstraintIds())
        try:
            parsed = _parse(parser, path, url, files, options.trust_xacro)
        except ValueError:
            raise
        except (Exception, SystemExit) as error:  # Drake: RuntimeError, or SystemExit from C++
            raise _drake_error(url, path, error) from None
    if len(parsed.models) != 1:
        raise ValueError(f"arm model {url!r} defines {len(parsed.models)} models; expected one")
    constraints = [c for c in plant.GetConstraintIds() if c not in constraints_before]
    return ParsedModel(parsed.models[0], path, files, parsed, constraints, captured)


def load_model(plant: MultibodyPlant, url: str, options: LoadOptions | None = None,
               parser: Parser | None = None) -> LoadedArm:
    """Parse ``url`` (a ``package://``/``file://`` URL or a path) into ``plant``; see the module
    docstring. ``parser``: one whose package map already holds packages to use (e.g. the
    shipped ``qfb_drake`` package, :func:`qfb_drake.robot.arms.load_arm`). Call before
    ``plant.Finalize()``, then :meth:`LoadedArm.check_finalized`."""
    options = options or LoadOptions()
    p = parse_model(plant, url, options, parser or Parser(plant))
    try:
        root, ee, locked, controlled, surgery_notes = cut(
            plant, p.model, url, options, p.parsed.mimics, p.constraints, p.parsed.efforts)
    except ValueError:
        raise
    except (Exception, SystemExit) as error:  # a Drake refusal the checks did not foresee
        raise _drake_error(url, p.path, error) from None
    notes = (p.files.notes + p.parsed.notes + surgery_notes
             + _dynamics_notes(p.parsed.structure, controlled, options, url))
    return _record(plant, p.model, url, p.path, root, ee, locked, controlled, notes, p.warnings)


def _dynamics_notes(checked, controlled, options: LoadOptions, url: str) -> list[str]:
    """Masses and inertias: an error where the dynamics need them, else notes."""
    problems = structure.dynamics_problems(checked, controlled) if checked is not None else []
    if problems and options.dynamics:
        raise ValueError(f"arm model {url}: computed torque needs the model's masses and inertias: "
                         + "; ".join(problems))
    return [f"{p} (unused: kinematic joints)" for p in problems]


def _record(plant, model, url, path, root, ee, locked, controlled, notes, messages) -> LoadedArm:
    joints = [plant.GetJointByName(j, model) for j in controlled]
    by_joint = {a.joint().name(): a for a in actuators(plant, model)}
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
        effort_limit=np.array([by_joint[j].effort_limit() for j in controlled]),
        damping=damping,
        continuous=tuple(bool(j.type_name() == "revolute" and np.isinf(lo) and np.isinf(up))
                         for j, lo, up in zip(joints, lower, upper)),
        summary=LoadSummary(source=str(path.name), notes=tuple(notes),
                            parser_warnings=tuple(_name_the_file(m, path.name) for m in messages)),
    )


def _name_the_file(message: str, path) -> str:
    """Drake names a model parsed from a string '<literal-string>.urdf': say which file it is."""
    return re.sub(r"<literal-string>\.\w+", str(path), message)
