"""SimulationConfig: one typed configuration for every run, loaded and saved with Drake's YAML.

The dataclasses below are the schema of Drake's ``yaml_load_typed`` / ``yaml_dump_typed``
(``pydrake.common.yaml``); the integration is a nested Drake ``SimulatorConfig``, applied with
``ApplySimulatorConfig``. A configuration is checked once, when it is made (``__post_init__``)
or loaded (:func:`load_yaml`, :func:`from_dict`, :func:`merge`): every error is a ValueError
naming the field. Fields that need the arm model (the end-effector frame, joint names in
``q0``) are checked when the diagram is built, still before any simulation step.
:func:`validate` only reads the configuration.

Friendly forms, converted in one place (the "friendly forms" section below: :func:`_schema_form`
on the YAML side, the :class:`_Converted` fields on assignment):

* gains (``Kp``, ``K0``, ``Kv``, ``Kw``): a scalar, 3 diagonal entries, 9 numbers (row-major)
  or a nested 3×3, symmetric positive definite, acting on vectors in W; held as the numpy
  array of that shape (Drake's ``np.ndarray`` schema keeps the shape both ways);
* ``q0``: a list in plant order or ``{joint name: angle}``;
* enums (``law``, ``feedback``, ...): the value strings; held as the enum members, so
  ``config.law is Law.RATE`` holds however the value was given.

A field whose assignment needs converting is a :class:`_Converted` descriptor: the constructor,
Drake's loader and user code all go through the same conversion. Gains read back as numpy
arrays (``config.Kp.tolist()``), in the shape they were given.

A run's ``run.yaml`` (:func:`save_run_yaml`) holds ``config:`` (this schema), ``run:`` (how it
ended) and ``versions:``; :func:`load_yaml` reads a bare configuration file or the ``config:``
child of a run.yaml.
"""

import copy
import dataclasses
import importlib.metadata
import inspect
import math
import re
from dataclasses import dataclass, field
from enum import StrEnum  # noqa: F401 (annotations)
from pathlib import Path
from typing import Optional, Union

import numpy as np
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load, yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from qfb_drake.core.choices import (
    FeedbackForm, HeldSignal, Implementation, InverseKind, JointLevel, KinematicsBackend, Law,
    SignPolicy, TaskFrame,
)
from qfb_drake.core.gains import gain_matrix
from qfb_drake.robot.arms import resolve_arm


# ----------------------------------------------------------------------------- friendly forms


class _Converted:
    """A dataclass field whose every assignment passes through ``convert(value, name)``.

    The dataclass reads the default from ``__get__(None, cls)``; the constructor, Drake's
    ``yaml_load_typed`` (which sets attributes) and user code all call ``__set__``. The value
    is kept in the instance ``__dict__`` under the field's own name.
    """

    def __init__(self, convert, default, choices=None):
        self.convert, self.default, self.choices = convert, default, choices

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self.default
        return obj.__dict__[self.name]

    def __set__(self, obj, value):
        obj.__dict__[self.name] = self.convert(value, self.name)


def _enum_field(enum: type[StrEnum], default) -> _Converted:
    def convert(value, name):
        try:
            return enum(value)
        except ValueError:
            allowed = ", ".join(m.value for m in enum)
            raise ValueError(f"config field '{name}' must be one of {allowed}; got {value!r}") from None

    return _Converted(convert, enum(default), choices=enum)


def _gain(value, name):
    """A gain as the float array of the shape it was given in (checked by :func:`validate`)."""
    try:
        K = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"gain '{name}' must be a scalar, 3 diagonal entries or a 3x3 matrix; got {value!r}"
        ) from None
    if K.shape == (1,):  # how _schema_form hands a scalar K0 to Drake's loader
        K = K.reshape(())
    return K


def _optional_gain(value, name):
    return None if value is None else _gain(value, name)


def _joint_positions(value, name):
    """``q0``: None, a list of angles (rad) in plant order, or ``{joint name: angle}``."""
    if value is None or isinstance(value, dict):
        return None if value is None else dict(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return [v.item() if isinstance(v, np.generic) else v for v in value]
    raise ValueError(f"config field '{name}' must be a list of angles or {{joint: angle}}; got {value!r}")


def _simulator(value, name):
    if not isinstance(value, SimulatorConfig):
        raise ValueError(f"config field '{name}' must be a pydrake SimulatorConfig; got {value!r}")
    return SimulatorConfig(**{f.name: getattr(value, f.name) for f in SimulatorConfig.__fields__})


def default_simulator() -> SimulatorConfig:
    """Drake's Simulator defaults (RK3, error control, max step 0.1 s, real time off) with the
    accuracy of the plant integration at 1e-8."""
    return SimulatorConfig(accuracy=1e-8)


def _schema_form(data: dict) -> dict:
    """The YAML mapping of a SimulationConfig with the friendly forms Drake's loader cannot read
    rewritten to ones it can (a copy; everything else is left to the loader):

    * a scalar ``K0``: the loader sizes a new ``Optional[np.ndarray]`` by ``len(value)``, so
      the scalar goes in as one entry (``_gain`` reads it back as a scalar);
    * a ``q0`` mapping: a ``Union[list, dict]`` takes its first option unless tagged, so an
      untagged mapping gets the ``!dict`` tag.
    """
    data = dict(data)
    K0 = data.get("K0")
    if K0 is not None and not isinstance(K0, (list, dict)):
        data["K0"] = [K0]
    q0 = data.get("q0")
    if isinstance(q0, dict) and "_tag" not in q0:
        data["q0"] = {**q0, "_tag": "!dict"}
    return data


# ----------------------------------------------------------------------------- the schema


@dataclass
class HealthRules:
    """Thresholds of the run-health rules (qfb_drake.run.health); a breach is a warning."""

    max_position_error: float = 0.01  # m, peak ‖e_p‖ after the start
    max_orientation_gap: float = 0.01  # rad, |φ − φ_closed form| (where a closed form exists)
    final_angle_tolerance_deg: float = 5.0  # φ(T) without a closed form, if converging is asked
    velocity_limit_fraction: float = 1.0  # peak |θ̇_i| ≤ this × the URDF velocity limit
    min_sigma_ratio: float = 1e-3  # worst σ_min/σ_max of J before a warning
    joint_limit_margin: float = 0.0  # rad, allowed past a position limit


@dataclass
class VisualConfig:
    """What the meshcat view and replay draw besides the arm (qfb_drake.systems.task_overlay)."""

    show_path: bool = True  # the desired path as a line
    show_frames: bool = True  # desired and actual hand frames as triads
    show_error_axis: bool = True  # δq_W as an arrow
    show_trail: bool = True  # the hand's trail


@dataclass
class CircleConfig:
    """The section-V path: a circle of ``radius`` at ``speed`` in the plane with ``normal``."""

    radius: float = 0.2  # m
    speed: float = 0.1  # m/s
    normal: list[float] = field(default_factory=lambda: [0.0, 1.0, 0.0])
    first_direction: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])
    start_phase_deg: float = 0.0
    # None: the circle is placed so that p_d(0) = hand start position − position_offset.
    centre: Optional[list[float]] = None


@dataclass(eq=False)
class SimulationConfig:
    """A closed-loop run. Defaults are the paper's section V experiment (Fig. 4)."""

    arm: str = "t3_776"  # a name from qfb_drake.robot.arms.ARMS, or a package:// URL or file path
    ee_frame: Optional[str] = None  # None: the arm's registered hand frame
    # A tool-centre point not in the file: frame ``ee_frame`` (default "tcp") is added on the
    # body or frame ``ee_parent`` at this offset (m) and roll-pitch-yaw (deg).
    ee_parent: Optional[str] = None  # body or frame the TCP frame is added on
    ee_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m, TCP in ee_parent
    ee_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # TCP orientation
    # package:// name -> folder, besides package.xml files beside/above the model, ROS_PACKAGE_PATH
    # and AMENT_PREFIX_PATH
    packages: dict[str, str] = field(default_factory=dict)  # package:// name -> folder
    base_frame: Optional[str] = None  # None: the model's root body (no joint's child)
    base_position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m, in W
    base_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # base orientation
    locked_joints: list[str] = field(default_factory=list)  # besides those off the root→EE chain
    q0: Optional[Union[list[float], dict[str, float]]] = _Converted(_joint_positions, None)  # rad; plant order or {joint: angle}; none: the arm's start pose
    law: str = _enum_field(Law, Law.RATE)  # rate: eq. 20; acceleration: eq. 34
    feedback: str = _enum_field(FeedbackForm, FeedbackForm.QUATERNION)  # e0 = δq or 2 δη δq
    sign_policy: str = _enum_field(SignPolicy, SignPolicy.SHORTEST)  # the q ≡ −q choice
    hysteresis: float = 0.2  # δ of the hybrid sign policy, 0 < δ < 1
    flip_desired_quaternion: bool = False  # start q_WD in the other hemisphere (same rotation)
    orientation_noise_deg: float = 0.0  # rms measurement noise on the hand orientation
    noise_seed: int = 0  # seed of the orientation noise
    joint_level: str = _enum_field(JointLevel, JointLevel.KINEMATIC)  # ideal servos or dynamics
    # plant: the MultibodyPlant's kinematics; zero_reference: the same from the joint axes at
    # q = 0, read off the plant (qfb_drake.robot.zero_reference)
    kinematics: str = _enum_field(KinematicsBackend, KinematicsBackend.PLANT)  # hand kinematics
    # fused: kinematics + error + law in one system per tick (the default, bench/README.md);
    # modular: one system per equation (the readable parts), the same numbers
    implementation: str = _enum_field(Implementation, Implementation.FUSED)  # controller build
    Kp: np.ndarray = _Converted(_gain, 1.0)  # position gain (eqs. 20/34)
    K0: Optional[np.ndarray] = _Converted(_optional_gain, None)  # orientation gain; none: 0.2 for the rate law (section V), 1 for eqs. 40/44
    Kv: np.ndarray = _Converted(_gain, 2.0)  # velocity gain, acceleration law, eq. 34
    Kw: np.ndarray = _Converted(_gain, 2.0)  # angular velocity gain, acceleration law, eq. 34
    Kv_joint: float = 100.0  # 1/s, joint velocity servo (rate law under computed torque)
    deta_min: float = 1e-3  # bound on |δη| in eq. 44
    control_period: float = 1e-3  # s; 0 = continuous-time control
    offset_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])  # in W
    offset_angle_deg: float = 90.0  # hand starts rotated by this about offset_axis from desired
    position_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # p(0) − p_d(0), W
    desired_angular_velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # w_WD_W
    circle: CircleConfig = field(default_factory=CircleConfig)
    start_at_rest: bool = False  # False: v(0) = θ̇_C(0) (rate) or J⁺ V_d(0) (acceleration)
    duration: float = 40.0  # s
    log_period: float = 0.01  # s
    # Drake's integrator settings (ApplySimulatorConfig); the accuracy is that of the plant's
    # error-controlled integration; target_realtime_rate 0 runs as fast as possible
    simulator: SimulatorConfig = _Converted(_simulator, default_simulator())
    singular_tolerance: float = 1e-6  # stop when σ_min/σ_max of J falls below this
    inverse: str = _enum_field(InverseKind, InverseKind.EXACT)  # how J⁺ is formed
    damping_threshold: float = 0.05  # ε: damping starts when σ_min of J falls below this
    damping_max: float = 0.05  # λ_max: the damping at σ_min = 0
    nullspace_gain: float = 0.0  # k of Liégeois's joint-centring term (rate law, n > 6)
    nullspace_damping: float = 0.0  # K_n of the self-motion damping (acceleration law, n > 6)
    task_frame: str = _enum_field(TaskFrame, TaskFrame.WORLD)  # frame of the task vectors
    computed_torque_hold: str = _enum_field(HeldSignal, HeldSignal.TORQUE)  # held signal
    health: HealthRules = field(default_factory=HealthRules)
    visual: VisualConfig = field(default_factory=VisualConfig)

    def __post_init__(self):
        validate(self)

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return to_yaml(self) == to_yaml(other)

    def __reduce__(self):  # SimulatorConfig does not pickle: travel as the (exact) YAML text
        return (_from_yaml_text, (to_yaml(self),))

    def __deepcopy__(self, memo):
        new = object.__new__(type(self))
        new.__dict__.update(copy.deepcopy(self.__dict__, memo))
        return new

    def resolved_K0(self):
        """The K0 field, or its default: 0.2 for the rate law (section V), 1 for eqs. 40/44."""
        if self.K0 is not None:
            return self.K0
        return 0.2 if self.law is Law.RATE else 1.0


@dataclass
class RunStatus:
    """How a run ended (the ``run:`` block of a run.yaml)."""

    completed: bool = False
    message: str = ""
    wall_time_s: float = 0.0
    simulated_time_s: float = 0.0


@dataclass
class Versions:
    """The software a run was made with (the ``versions:`` block of a run.yaml)."""

    qfb_drake: str = ""
    drake: str = ""
    python: str = ""


@dataclass
class RunRecord:
    """A run.yaml: the configuration, how the run ended, and the versions."""

    config: SimulationConfig = field(default_factory=SimulationConfig)
    run: RunStatus = field(default_factory=RunStatus)
    versions: Versions = field(default_factory=lambda: current_versions())


def distribution_version(name: str) -> str:
    """The installed version of distribution ``name``; for qfb_drake run from a source tree,
    the version in the tree's pyproject.toml; "unknown" otherwise."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        pass
    if name == "qfb_drake":
        pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
        if pyproject.is_file():
            import tomllib

            return tomllib.loads(pyproject.read_text())["project"]["version"]
    return "unknown"


def current_versions() -> Versions:
    import platform

    return Versions(distribution_version("qfb_drake"), distribution_version("drake"),
                    platform.python_version())


# ----------------------------------------------------------------------------- loading, saving


def _from_yaml_text(text: str) -> SimulationConfig:
    return _load(yaml_load(data=text), None, "configuration")


def _schema_fields(schema) -> dict:
    """Field name → type of a dataclass or a Drake-bound struct (``__fields__``), else {}."""
    if dataclasses.is_dataclass(schema):
        return {f.name: f.type for f in dataclasses.fields(schema)}
    return {f.name: f.type for f in getattr(schema, "__fields__", ())}


def _first_rejected(schema, data: dict, prefix: str = "") -> str:
    """The dotted name of a field of ``data`` that Drake's loader rejects (for the message)."""
    types = _schema_fields(schema)
    for key, value in data.items():
        if key not in types:
            return prefix + key
        try:
            yaml_load_typed(schema=schema, data=yaml_dump(_schema_form({key: value})))
        except Exception:  # noqa: BLE001 - any rejection: look inside a nested mapping
            if _schema_fields(types[key]) and isinstance(value, dict):
                return _first_rejected(types[key], value, f"{prefix}{key}.")
            return prefix + key
    return ""


def _load(data, defaults: Optional[SimulationConfig], source: str = "",
          child_name=None) -> SimulationConfig:
    """``data`` (a raw YAML mapping, or one whose ``child_name`` is the config) merged into
    ``defaults`` by Drake's yaml_load_typed, then validated. ``source`` prefixes the errors."""
    where = f"{source}: " if source else ""
    node = data.get(child_name) if child_name and isinstance(data, dict) else data
    if node is None:
        node = {}
    if not isinstance(node, dict):
        raise ValueError(f"{where}a configuration must be a mapping of fields; got {type(node).__name__}")
    document = {**data, child_name: _schema_form(node)} if child_name else _schema_form(node)
    try:
        config = yaml_load_typed(schema=SimulationConfig, data=yaml_dump(document),
                                 child_name=child_name, defaults=defaults)
    except (RuntimeError, TypeError, ValueError) as e:
        if isinstance(e, ValueError) and ("config field" in str(e) or "gain '" in str(e)):
            raise ValueError(f"{where}{e}") from None  # a _Converted field: the message names it
        # Drake's loader: name the field it stopped at
        name = _first_rejected(SimulationConfig, node)
        if name and ("were unknown to the schema" in str(e) or "." not in name and name not in {
                f.name for f in dataclasses.fields(SimulationConfig)}):
            known = ", ".join(sorted(f.name for f in dataclasses.fields(SimulationConfig)))
            raise ValueError(f"{where}unknown config field(s) {name}"
                             + ("" if "." in name else f"; known: {known}")) from None
        raise ValueError(f"{where}config field '{name}': {e}") from None
    validate(config)
    return config


def from_dict(data: Optional[dict], defaults: Optional[SimulationConfig] = None) -> SimulationConfig:
    """A validated SimulationConfig from a mapping (parsed YAML; nested mappings for the
    nested dataclasses), merged into ``defaults`` (a fresh SimulationConfig if None)."""
    return _load({} if data is None else data, defaults or SimulationConfig())


merge = from_dict


def load_yaml(path, defaults: Optional[SimulationConfig] = None) -> SimulationConfig:
    """A validated SimulationConfig from a YAML file: a bare configuration, or a run.yaml
    (its ``config:`` child)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"configuration file {path} does not exist")
    try:
        data = yaml_load(filename=str(path))
    except Exception as e:  # noqa: BLE001 - any parser error is the file's
        raise ValueError(f"configuration file {path} is not valid YAML: {e}") from None
    names = {f.name for f in dataclasses.fields(SimulationConfig)}
    child = "config" if isinstance(data, dict) and "config" in data and "config" not in names else None
    return _load(data, defaults or SimulationConfig(), f"configuration file {path}", child)


def to_yaml(config: SimulationConfig) -> str:
    """The configuration as YAML (Drake's yaml_dump_typed): :func:`load_yaml` reads it back equal."""
    return yaml_dump_typed(config, schema=SimulationConfig)


def to_dict(config: SimulationConfig) -> dict:
    """Plain data (enums as strings, gains as numbers or lists) of :func:`to_yaml`."""
    return yaml_load(data=to_yaml(config), private=True)


def save_run_yaml(path, config: SimulationConfig, status: RunStatus) -> Path:
    """Write a run.yaml: ``config:`` (loads back with :func:`load_yaml`), ``run:``, ``versions:``."""
    path = Path(path)
    yaml_dump_typed(RunRecord(config, status, current_versions()), filename=str(path))
    return path


# ----------------------------------------------------------------------------- checks


def _finite_vector(value, size: int, name: str, nonzero: bool = False) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"config field '{name}' must be {size} numbers; got {value!r}") from None
    if v.shape != (size,):
        raise ValueError(f"config field '{name}' must have {size} entries; got {np.shape(value)}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"config field '{name}' has a non-finite entry: {v.tolist()}")
    if nonzero and np.linalg.norm(v) == 0.0:
        raise ValueError(f"config field '{name}' must not be the zero vector")
    return v


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"config field '{name}' must be a number; got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"config field '{name}' must be finite; got {value}")
    return float(value)


def _positive(value, name: str, allow_zero: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value) or not (value >= 0.0 if allow_zero else value > 0.0):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"config field '{name}' must be a finite number {bound}; got {value!r}")


def _check_types(obj, prefix: str = "") -> None:
    """bool/int/str fields hold what they say (the Python API takes anything)."""
    for f in dataclasses.fields(obj):
        value, name = getattr(obj, f.name), prefix + f.name
        if f.type is bool and not isinstance(value, bool):
            raise ValueError(f"config field '{name}' must be true or false; got {value!r}")
        if f.type is int and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
            raise ValueError(f"config field '{name}' must be an integer; got {value!r}")
        if f.type in (str, Optional[str]) and not isinstance(value, (str, type(None))):
            raise ValueError(f"config field '{name}' must be a string; got {value!r}")
        if f.type is float:
            _number(value, name)


def validate(config: SimulationConfig) -> None:
    """Check every field that can be checked without the arm model; raise ValueError.

    Reads only: the conversions happen on assignment (:class:`_Converted`).
    """
    for obj, prefix in ((config, ""), (config.circle, "circle."), (config.health, "health."),
                        (config.visual, "visual.")):
        _check_types(obj, prefix)
    for name in ("Kp", "K0", "Kv", "Kw"):
        if getattr(config, name) is not None:
            gain_matrix(getattr(config, name), f"'{name}'")
    if config.K0 is not None and config.law is Law.ACCELERATION and np.size(config.K0) != 1:
        raise ValueError(
            "config field 'K0': the acceleration law takes a scalar k0 (K0 = k0 I, eq. 40, "
            f"or k0 (2 δη)^-1 I, eq. 44); got {config.K0.tolist()!r}"
        )
    if not 0.0 < config.hysteresis < 1.0:
        raise ValueError(f"config field 'hysteresis' must be in (0, 1); got {config.hysteresis}")
    _positive(config.orientation_noise_deg, "orientation_noise_deg", allow_zero=True)
    _positive(config.Kv_joint, "Kv_joint")
    _positive(config.deta_min, "deta_min")
    if config.deta_min >= 1.0:
        raise ValueError(f"config field 'deta_min' must be < 1; got {config.deta_min}")
    _positive(config.control_period, "control_period", allow_zero=True)
    _positive(config.duration, "duration")
    _positive(config.log_period, "log_period")
    s = config.simulator
    if s.integration_scheme not in GetIntegrationSchemes():
        raise ValueError(f"config field 'simulator.integration_scheme' must be one of "
                         f"{', '.join(GetIntegrationSchemes())}; got {s.integration_scheme!r}")
    _positive(s.accuracy, "simulator.accuracy")
    _positive(s.max_step_size, "simulator.max_step_size")
    _positive(s.target_realtime_rate, "simulator.target_realtime_rate", allow_zero=True)
    if s.start_time != 0.0:
        raise ValueError(f"config field 'simulator.start_time' must be 0 (runs start at t = 0); "
                         f"got {s.start_time}")
    if not 0.0 <= config.singular_tolerance < 1.0:
        raise ValueError(
            f"config field 'singular_tolerance' must be in [0, 1); got {config.singular_tolerance}"
        )
    _positive(config.damping_threshold, "damping_threshold")
    _positive(config.damping_max, "damping_max")
    _positive(config.nullspace_gain, "nullspace_gain", allow_zero=True)
    _positive(config.nullspace_damping, "nullspace_damping", allow_zero=True)
    for name in ("ee_offset", "ee_rpy_deg", "base_position", "base_rpy_deg"):
        _finite_vector(getattr(config, name), 3, name)
    if not isinstance(config.packages, dict) or not all(
            isinstance(k, str) and isinstance(v, (str, Path)) for k, v in config.packages.items()):
        raise ValueError(f"config field 'packages' must map package names to folders; got {config.packages!r}")
    if not isinstance(config.locked_joints, (list, tuple)) or not all(
            isinstance(j, str) for j in config.locked_joints):
        raise ValueError(f"config field 'locked_joints' must be a list of joint names; got {config.locked_joints!r}")
    _finite_vector(config.offset_axis, 3, "offset_axis", nonzero=True)
    _finite_vector(config.position_offset, 3, "position_offset")
    _finite_vector(config.desired_angular_velocity, 3, "desired_angular_velocity")
    c = config.circle
    _positive(c.radius, "circle.radius")
    _finite_vector(c.normal, 3, "circle.normal", nonzero=True)
    _finite_vector(c.first_direction, 3, "circle.first_direction", nonzero=True)
    if c.centre is not None:
        _finite_vector(c.centre, 3, "circle.centre")
    if config.q0 is not None:
        values = config.q0.values() if isinstance(config.q0, dict) else config.q0
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"config field 'q0' must hold finite numbers (rad); got {v!r}")
    try:
        resolve_arm(config.arm)
    except ValueError as e:
        raise ValueError(f"config field 'arm': {e}") from None


# ----------------------------------------------------------------------------- introspection


def field_help(cls) -> dict[str, str]:
    """Each field's trailing ``# comment`` in this file (the help text of its CLI flag)."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    pattern = re.compile(r"^    (\w+): [^=]+=.*?  # (.*)$")
    return {m.group(1): m.group(2) for m in map(pattern.match, source.splitlines()) if m}


def field_choices(cls, name: str):
    """The StrEnum of an enum field, else None."""
    attribute = cls.__dict__.get(name)
    return attribute.choices if isinstance(attribute, _Converted) else None
