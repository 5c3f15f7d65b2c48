"""The arm models shipped with qfb_drake and one helper to load them into a MultibodyPlant.

Three models live in ``models/`` (installed as ``qfb_drake.models``), loaded through the ROS
package ``qfb_drake`` (``models/package.xml``):

* ``t3_776`` -- Cincinnati Milacron T3-776-like 6R arm with the 61/61 deg three-roll wrist
  (Yuan 1988 section V robot), base frame at the shoulder: a nonorthogonal spherical
  continuous-roll wrist;
* ``t3_776_offset`` -- the same arm with a nonspherical orthogonal continuous-roll wrist (axes
  4 and 5 meet at W, axes 5 and 6 at W + (0, 0.10, 0); the offset is an estimate);
* ``srs7`` -- 7-DOF spherical-roll-spherical arm with KUKA LBR iiwa 14-like proportions.

All have a massless ``hand`` frame whose z axis is the approach vector a (y = slide s,
x = normal n, i.e. R_WH = [n s a] in Yuan's notation).

Start poses (``ArmSpec.q0``) are for the section-V task: the hand follows a circle of radius
0.2 m in the vertical plane y = circle_centre[1], at 0.1 m/s, starting at phase 0, i.e. at
``p0 = circle_centre + (0.2, 0, 0)`` and then through ``circle_centre + (0, 0, 0.2)``.  The
desired hand orientation is constant, tool pointing down::

    R_WH_desired = [n s a] = [[-1, 0, 0], [0, 1, 0], [0, 0, -1]]   (= RotY(pi))

and at q0 the hand is at p0 with ``R_WH(q0) = RotZ(+90 deg) @ R_WH_desired`` (n = -y, s = -x,
a = -z): a 90 deg orientation error about the world vertical.  ``qfb pose --arm NAME``
(qfb_drake.task.start_pose) reports cond(J) along the task from q0; models/README.md lists the numbers.

Example::

    plant = MultibodyPlant(0.0)
    arm = resolve_arm("t3_776")
    loaded = load_arm(plant, arm.url)
    plant.Finalize()
    hand = plant.GetFrameByName(arm.ee_frame, loaded.model)
    loaded.summary.line()  # 't3_776.urdf: loaded as published, nothing skipped'

Any other model (a vendor URDF, ``.urdf.xacro`` or SDF, as published) loads through the same
``load_arm``: :mod:`qfb_drake.robot.loading` resolves its ``package://`` URIs, drops collision
geometry, converts visual meshes for meshcat, welds its root, locks the joints off the chain
to the EE frame and adds actuators, and says what it did in ``loaded.summary``.
"""

from __future__ import annotations

import importlib.resources
import pathlib
from dataclasses import dataclass

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from qfb_drake.robot.loading import LoadedArm, LoadOptions, load_model

PACKAGE_NAME = "qfb_drake"
_MODEL_SUFFIXES = (".urdf", ".xacro", ".sdf", ".xml", ".mjcf", ".dmd.yaml")


@dataclass(frozen=True)
class ArmSpec:
    """A loadable arm and its recommended section-V task setup."""

    name: str  # "t3_776", "srs7"
    url: str  # "package://qfb_drake/t3_776.urdf"
    ee_frame: str  # "hand"
    q0: tuple[float, ...]  # recommended start pose for the section-V task, rad (() if unknown)
    circle_centre: tuple[float, float, float]  # suggested circle centre, m, world
    description: str


ARMS: dict[str, ArmSpec] = {
    "t3_776": ArmSpec(
        name="t3_776",
        url="package://qfb_drake/t3_776.urdf",
        ee_frame="hand",
        # found by the former models/find_start_pose.py; max cond(J) 5.541 over the yaw path and the circle.
        q0=(
            0.1651486774146261,
            0.4649646073697106,
            -0.13960326194891784,
            -1.9801371591693133,
            1.4599613185159868,
            -0.2441921549600532,
        ),
        circle_centre=(1.6, 0.3, 0.4),
        description=(
            "Cincinnati Milacron T3-776-like 6R arm, 61/61 deg three-roll wrist, base at the "
            "shoulder (Yuan 1988 section V); section-V start: max cond(J) 5.54."
        ),
    ),
    "t3_776_offset": ArmSpec(
        name="t3_776_offset",
        url="package://qfb_drake/t3_776_offset.urdf",
        ee_frame="hand",
        # found by the former models/find_start_pose.py; max cond(J) 4.552 over the yaw path and the circle.
        q0=(
            0.11032155059018524,
            0.4626178610015335,
            -0.13637004285497384,
            1.283861905676531e-12,
            1.244548508645175,
            -1.4604747762059782,
        ),
        circle_centre=(1.6, 0.3, 0.4),
        description=(
            "T3-776-like 6R arm with a nonspherical orthogonal continuous-roll wrist (offset "
            "s = 0.10 m along axis 5, an estimate); section-V start: max cond(J) 4.55."
        ),
    ),
    "srs7": ArmSpec(
        name="srs7",
        url="package://qfb_drake/srs7.urdf",
        ee_frame="hand",
        # found by the former models/find_start_pose.py; max cond(J) (6x7) 7.89 over the yaw path and the circle.
        q0=(
            1.1080581747084515,
            0.6310789064576038,
            0.11169131084302533,
            1.6962561466549753,
            -0.09012880233584296,
            0.8192614945677259,
            -0.31080352590909704,
        ),
        circle_centre=(0.0, 0.5, 0.3),
        description=(
            "7-DOF spherical-roll-spherical arm (KUKA LBR iiwa 14-like lengths and limits), "
            "base on the floor, zero pose straight up; section-V start: max cond(J) 7.89."
        ),
    ),
}


def models_dir() -> pathlib.Path:
    """The folder holding ``package.xml`` and the URDFs.

    Installed: the package ``qfb_drake.models`` (pyproject maps the top-level ``models/`` to
    it).  Source checkout: ``<repo>/models`` next to the ``qfb_drake`` source folder.
    """
    candidates: list[pathlib.Path] = []
    try:
        resource = importlib.resources.files(f"{PACKAGE_NAME}.models")
    except ModuleNotFoundError:
        resource = None
    if isinstance(resource, pathlib.Path):
        candidates.append(resource)
    candidates.append(pathlib.Path(__file__).resolve().parents[2] / "models")
    for folder in candidates:
        if (folder / "package.xml").is_file():
            return folder
    raise FileNotFoundError(
        "qfb_drake models not found: no package.xml in the installed package "
        f"'{PACKAGE_NAME}.models' ({resource if resource is not None else 'not installed'}) "
        f"nor in the source checkout ({candidates[-1]})"
    )


def add_qfb_package(parser: Parser) -> None:
    """Add the ``qfb_drake`` package (models/package.xml) to the parser's package map."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(models_dir() / "package.xml"))


def _looks_like_model(name_or_url: str) -> bool:
    return (
        "://" in name_or_url
        or name_or_url.endswith(_MODEL_SUFFIXES)
        or "/" in name_or_url
        or pathlib.Path(name_or_url).is_file()
    )


#: Not a model: an ideal hand with J = I (``qfb_drake.systems.FreeHand``), for studies of the
#: orientation error dynamics alone (the diagram builds no plant for it).
FREE_HAND = ArmSpec(
    name="free_hand", url="", ee_frame="hand", q0=(), circle_centre=(0.0, 0.0, 0.0),
    description="ideal hand moving exactly as commanded (eqs. 21-24), no arm",
)


def resolve_arm(name_or_url: str) -> ArmSpec:
    """A registered arm by name or URL, or a bare ``ArmSpec`` for any other model URL/path.

    An unregistered URL or file path gives ``ArmSpec(name=url, url=url, ee_frame="hand",
    q0=(), circle_centre=(0, 0, 0), description="user model")``.  ``"free_hand"`` gives
    :data:`FREE_HAND`. An unknown plain name raises ValueError listing the known arms.
    """
    if name_or_url == FREE_HAND.name:
        return FREE_HAND
    if name_or_url in ARMS:
        return ARMS[name_or_url]
    for spec in ARMS.values():
        if name_or_url == spec.url:
            return spec
    if _looks_like_model(name_or_url):
        return ArmSpec(
            name=name_or_url,
            url=name_or_url,
            ee_frame="hand",
            q0=(),
            circle_centre=(0.0, 0.0, 0.0),
            description="user model",
        )
    raise ValueError(
        f"unknown arm {name_or_url!r}; known arms: {', '.join(sorted(ARMS))}, free_hand "
        "(or give a package:// URL or a model file path)"
    )


def load_arm(plant: MultibodyPlant, name_or_url: str, options=None) -> LoadedArm:
    """Parse an arm into ``plant`` as published and weld its root body to the world.

    ``name_or_url`` is a registered arm name, a URL (``package://``, ``file://``) or a model
    file path (``.urdf``, ``.urdf.xacro``, ``.sdf``, ...). ``options`` is a
    :class:`~qfb_drake.robot.loading.LoadOptions`, or a ``SimulationConfig`` whose fields
    ``ee_frame``, ``ee_parent``/``ee_offset``/``ee_rpy_deg``, ``packages``, ``base_frame``,
    ``base_position``/``base_rpy_deg``, ``locked_joints`` and ``q0`` are used; None: the
    registered arm's hand frame (no chain cut for an unregistered model). The shipped models
    load unchanged: their ``base`` body welded at identity, their joints and actuators as in
    the file. Returns the :class:`~qfb_drake.robot.loading.LoadedArm` (``.model`` is the
    model instance, ``.summary.line()`` says what was skipped). Raises ValueError naming the
    element if the model cannot be used. Call before ``plant.Finalize()``.
    """
    spec = resolve_arm(name_or_url)
    if options is None:
        registered = spec.url in {a.url for a in ARMS.values()}
        options = LoadOptions(ee_frame=spec.ee_frame if registered else None)
    elif not isinstance(options, LoadOptions):
        options = LoadOptions.from_config(options, spec.ee_frame)
    parser = Parser(plant)
    add_qfb_package(parser)
    return load_model(plant, spec.url, options, parser)
