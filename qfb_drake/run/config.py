"""SimulationConfig: one typed configuration for every run, loaded and saved with Drake's YAML.

The dataclasses below are a plain schema of Drake's ``yaml_load_typed`` / ``yaml_dump_typed``
(``pydrake.common.yaml``), as manipulation's ``Scenario`` is; the integration is a nested
Drake ``SimulatorConfig``, applied with ``ApplySimulatorConfig``. Each field's help text, and
its allowed values or bounds, are in its ``metadata`` (the ``qfb`` flags are generated from
them). The types are what the fields hold:

* a choice (``law``, ``feedback``, ...) is the value string of its StrEnum in
  :mod:`qfb_drake.core.choices` (``config.law == Law.RATE``; compare with ``==``);
* a gain (``Kp``, ``K0``, ``Kv``, ``Kw``) is a float array: a scalar, 3 diagonal entries, 9
  numbers (row-major) or a nested 3×3, symmetric positive definite, acting on vectors in W;
  ``K0`` None is the law's default (:meth:`SimulationConfig.resolved_K0`);
* ``q0`` is a list of angles in plant order or ``{joint name: angle}`` (Drake's tag ``!dict``;
  an untagged mapping is read as that option too); empty: the arm's registered start, and
  joints a mapping does not name start there.

Reading (:func:`from_dict`, :func:`load_yaml`, :func:`from_layers`) runs Drake's loader once
per field given, so a value it rejects is named by its field; the YAML text is read with the
limits of :mod:`qfb_drake.run.yaml_input`; the gains become float arrays (the one typed step,
also run by the constructor) and the result is checked once
(:func:`qfb_drake.run.config_checks.validate`). A configuration made in Python is checked when
a diagram is built from it (or by calling :func:`validate`).

A run's ``run.yaml`` (:func:`save_run_yaml`) holds ``config:`` (:func:`explicit`: every field,
K0 included), ``run:`` (how it ended) and ``versions:``; :func:`load_yaml` reads a bare
configuration file or the ``config:`` child of a run.yaml.
"""

import copy
import dataclasses
import importlib.metadata
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np
from yaml import YAMLError
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from qfb_drake.core.choices import (
    FeedbackForm, HeldSignal, Implementation, InverseKind, JointLevel, KinematicsBackend, Law,
    SignPolicy, TaskFrame,
)
from qfb_drake.run.config_checks import GAINS, is_union, validate
from qfb_drake.run.yaml_input import read_yaml_file

__all__ = [
    "CircleConfig", "HealthRules", "JointLimitsConfig", "Law", "RunRecord", "RunStatus", "SimulationConfig", "Versions",
    "VisualConfig", "current_versions", "default_simulator", "distribution_version", "explicit",
    "from_dict", "from_layers", "load_yaml", "merge", "read_config_file", "save_run_yaml",
    "to_dict", "to_yaml", "typed", "validate",
]


def same_value(a, b) -> bool:
    """Equality of two values of a configuration field: numpy arrays (gains, vectors) by shape
    and entries, Drake's structs (SimulatorConfig, which has no ``==``) by their fields."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    if type(a).__module__.startswith("pydrake"):
        return repr(a) == repr(b)
    return a == b


def setting(default=dataclasses.MISSING, help: str = "", *, factory=None, **rules):
    """A schema field with its help text and rules (``choices``, ``above``, ``at_least``,
    ``below``, ``vector``, ``nonzero``, ``positive_entries``; :mod:`qfb_drake.run.config_checks`)
    in its metadata."""
    metadata = {"help": help, **rules}
    if factory is not None:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def _vector(*values, help: str, **rules):
    return setting(help=help, factory=lambda: list(values), vector=len(values), **rules)


def _choice(default, help: str):
    return setting(default.value, help, choices=type(default))


def default_simulator() -> SimulatorConfig:
    """Drake's Simulator defaults (RK3, error control, max step 0.1 s, real time off) with the
    accuracy of the plant integration at 1e-8."""
    return SimulatorConfig(accuracy=1e-8)


# ----------------------------------------------------------------------------- the schema


@dataclass
class HealthRules:
    """Thresholds of the run-health rules (qfb_drake.run.health); a breach is a warning."""

    max_position_error: float = setting(0.01, "m, peak ‖e_p‖ after the start", at_least=0.0)
    max_orientation_gap: float = setting(0.01, "rad, |φ − φ_closed form| (where a closed form exists)",
                                         at_least=0.0)
    final_angle_tolerance_deg: float = setting(5.0, "largest φ at the last control tick of a "
                                               "converged run (180: convergence not asked)", at_least=0.0)
    velocity_limit_fraction: float = setting(1.0, "peak |θ̇_i| ≤ this × the URDF velocity limit", above=0.0)
    min_sigma_ratio: float = setting(1e-3, "worst σ_min/σ_max of J before a warning", at_least=0.0)
    joint_limit_margin: float = setting(0.0, "rad, allowed past a position limit", at_least=0.0)


@dataclass
class JointLimitsConfig:
    """The joint limits the laws respect (qfb_drake.core.limits), with ``enabled``.

    The limit values are the arm's in every run (the health rules judge the joint speeds and
    torques against them); ``enabled`` makes the laws keep inside them. A list holds one value
    for every joint or one per controlled joint (plant order), as magnitudes (±); empty: the
    model's."""

    enabled: bool = setting(False, "the laws keep the joints inside their limits (needs an arm "
                                   "and control_period > 0)")
    velocity: list[float] = setting(help="rad/s; empty: the model's velocity limits",
                                    factory=list, positive_entries=True)
    acceleration: list[float] = setting(
        help="rad/s², acceleration law only; empty: the model's (a URDF has none: unbounded)",
        factory=list, positive_entries=True)
    position_margin: float = setting(0.0, "rad kept clear inside each position limit", at_least=0.0)
    torque: list[float] = setting(help="N·m, computed torque only: the torque is saturated here; "
                                       "empty: the model's effort limits",
                                  factory=list, positive_entries=True)
    steering_distance: float = setting(0.2, "rad: in this zone next to a position limit the null "
                                            "space steers the joint back (n > 6); 0: no steering",
                                       at_least=0.0)
    steering_gain: float = setting(5.0, "1/s, of the null-space steering", at_least=0.0)


@dataclass
class VisualConfig:
    """What the meshcat view and replay draw besides the arm (qfb_drake.systems.task_overlay)."""

    show_path: bool = setting(True, "the desired path as a line")
    show_frames: bool = setting(True, "desired and actual hand frames as triads")
    show_error_axis: bool = setting(True, "δq_W as an arrow")
    show_trail: bool = setting(True, "the hand's trail")


@dataclass
class CircleConfig:
    """The section-V path: a circle of ``radius`` at ``speed`` in the plane with ``normal``."""

    radius: float = setting(0.2, "m", above=0.0)
    speed: float = setting(0.1, "m/s")
    normal: list[float] = _vector(0.0, 1.0, 0.0, help="normal of the circle's plane", nonzero=True)
    first_direction: list[float] = _vector(1.0, 0.0, 0.0, help="from the centre to phase 0",
                                           nonzero=True)
    start_phase_deg: float = setting(0.0, "phase of p_d(0)")
    centre: Optional[list[float]] = setting(
        None, "m; none: placed so that p_d(0) = hand start position − position_offset", vector=3)


@dataclass(eq=False)
class SimulationConfig:
    """A closed-loop run. Defaults are the paper's section V experiment (Fig. 4)."""

    arm: str = setting("t3_776", "a name from qfb_drake.robot.arms.ARMS, or a package:// URL or file path")
    ee_frame: Optional[str] = setting(None, "hand frame; none: the arm's registered one (with "
                                            "ee_parent: the name of the added TCP frame, default tcp)")
    ee_parent: Optional[str] = setting(None, "body or frame a TCP frame is added on, at ee_offset "
                                             "and ee_rpy_deg")
    ee_offset: list[float] = _vector(0.0, 0.0, 0.0, help="m, TCP in ee_parent")
    ee_rpy_deg: list[float] = _vector(0.0, 0.0, 0.0, help="TCP orientation in ee_parent")
    packages: dict[str, str] = setting(
        help="package:// name -> folder, besides package.xml files beside/above the model, "
             "ROS_PACKAGE_PATH and AMENT_PREFIX_PATH", factory=dict)
    trust_xacro: bool = setting(
        False, "expand a xacro model (.xacro, or a .urdf using xacro): xacro runs the Python in "
               "its ${...} expressions with your rights; without it a xacro model is refused")
    base_frame: Optional[str] = setting(None, "welded to the world; none: the model's root body")
    base_position: list[float] = _vector(0.0, 0.0, 0.0, help="m, base in W")
    base_rpy_deg: list[float] = _vector(0.0, 0.0, 0.0, help="base orientation in W")
    locked_joints: list[str] = setting(help="locked besides those off the root→EE chain", factory=list)
    q0: Union[list[float], dict[str, float]] = setting(
        help="rad; plant order, or joint=angle (the other joints at the arm's start pose); "
             "none: the arm's start pose", factory=list)
    law: str = _choice(Law.RATE, "rate: eq. 20; acceleration: eq. 34")
    feedback: str = _choice(FeedbackForm.QUATERNION, "e0 = δq (quaternion), 2 δη δq (euler) or φ r (log)")
    sign_policy: str = _choice(SignPolicy.SHORTEST, "the q ≡ −q choice")
    hysteresis: float = setting(0.2, "δ of the hybrid sign policy", above=0.0, below=1.0)
    flip_desired_quaternion: bool = setting(False, "start q_WD in the other hemisphere (same rotation)")
    orientation_noise_deg: float = setting(0.0, "rms measurement noise on the hand orientation",
                                           at_least=0.0)
    noise_seed: int = setting(0, "seed of the orientation noise", at_least=0)
    joint_level: str = _choice(JointLevel.KINEMATIC, "ideal servos or MultibodyPlant dynamics")
    kinematics: str = _choice(KinematicsBackend.PLANT, "hand kinematics: the plant's, or the "
                              "same from the joint axes at q = 0 (qfb_drake.robot.zero_reference)")
    implementation: str = _choice(Implementation.FUSED, "controller build: one system per tick "
                                  "(fused) or one per equation (modular), the same numbers")
    Kp: np.ndarray = setting(help="position gain (eqs. 20/34)", factory=lambda: np.array(1.0))
    K0: Optional[np.ndarray] = setting(
        None, "orientation gain; none: 0.2 for the rate law (section V), 1 for eqs. 40/44")
    Kv: np.ndarray = setting(help="velocity gain, acceleration law, eq. 34", factory=lambda: np.array(2.0))
    Kw: np.ndarray = setting(help="angular velocity gain, acceleration law, eq. 34",
                             factory=lambda: np.array(2.0))
    allow_unstable_gains: bool = setting(
        False, "run even when a gain's held error dynamics diverge at the control period "
               "(spectral radius of I − h K ≥ 1; refused otherwise)")
    Kv_joint: float = setting(100.0, "1/s, joint velocity servo (rate law under computed torque)",
                              above=0.0)
    deta_min: float = setting(1e-3, "bound on |δη| in eq. 44", above=0.0, below=1.0)
    control_period: float = setting(1e-3, "s; 0 = continuous-time control", at_least=0.0)
    offset_axis: list[float] = _vector(0.0, 0.0, 1.0, help="in the task frame", nonzero=True)
    offset_angle_deg: float = setting(90.0, "hand starts rotated by this about offset_axis from desired")
    position_offset: list[float] = _vector(0.0, 0.0, 0.0, help="m, p(0) − p_d(0)")
    desired_angular_velocity: list[float] = _vector(0.0, 0.0, 0.0, help="rad/s, w_WD")
    circle: CircleConfig = setting(help="the desired path", factory=CircleConfig)
    start_at_rest: bool = setting(False, "False: v(0) = θ̇_C(0) (rate) or J⁺ V_d(0) (acceleration)")
    duration: float = setting(40.0, "s", above=0.0)
    log_period: float = setting(0.01, "s", above=0.0)
    simulator: SimulatorConfig = setting(
        help="Drake's integrator settings (ApplySimulatorConfig); accuracy of the plant's "
             "error-controlled integration; target_realtime_rate 0: as fast as possible",
        factory=default_simulator)
    singular_tolerance: float = setting(1e-6, "stop when σ_min/σ_max of J falls below this",
                                        at_least=0.0, below=1.0)
    inverse: str = _choice(InverseKind.EXACT, "how J⁺ is formed")
    damping_threshold: float = setting(0.05, "ε: damping starts when σ_min of J falls below this",
                                       above=0.0)
    damping_max: float = setting(0.05, "λ_max: the damping at σ_min = 0", above=0.0)
    nullspace_gain: float = setting(0.0, "k of Liégeois's joint-centring term (rate law, n > 6)",
                                    at_least=0.0)
    nullspace_damping: float = setting(0.0, "K_n of the self-motion damping (acceleration law, "
                                            "n > 6)", at_least=0.0)
    task_frame: str = _choice(TaskFrame.WORLD, "frame of the task vectors (offset axis, ω_d, "
                              "circle normal and direction, position offset)")
    computed_torque_hold: str = _choice(HeldSignal.TORQUE, "signal a digital computed-torque loop "
                                        "holds over a control period")
    health: HealthRules = setting(help="run-health thresholds", factory=HealthRules)
    limits: JointLimitsConfig = setting(help="joint limits the laws respect", factory=JointLimitsConfig)
    visual: VisualConfig = setting(help="what the meshcat view draws", factory=VisualConfig)

    def __post_init__(self):
        typed(self)

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return to_yaml(self) == to_yaml(other)

    def __reduce__(self):  # SimulatorConfig does not pickle: travel as the (exact) YAML text
        return (_from_yaml_text, (to_yaml(self),))

    def __copy__(self):  # copy and deepcopy not through __reduce__
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        return new

    def __deepcopy__(self, memo):
        new = object.__new__(type(self))
        new.__dict__.update(copy.deepcopy(self.__dict__, memo))
        return new

    def resolved_K0(self):
        """The K0 field, or its default: 0.2 for the rate law (section V), 1 for eqs. 40/44."""
        if self.K0 is not None:
            return self.K0
        return 0.2 if self.law == Law.RATE else 1.0


def typed(config: SimulationConfig) -> SimulationConfig:
    """The one typed step: every gain a float array (from a number or nested lists); ValueError
    names a gain that is not numeric. In place; returns ``config``."""
    for name in GAINS:
        value = getattr(config, name)
        if value is None and name == "K0" or isinstance(value, np.ndarray) and value.dtype == float:
            continue
        try:
            setattr(config, name, np.array(value, dtype=float))
        except (TypeError, ValueError):
            raise ValueError(f"gain '{name}' must be a scalar, 3 diagonal entries or a 3x3 matrix; "
                             f"got {value!r}") from None
    return config


def explicit(config: SimulationConfig) -> SimulationConfig:
    """A copy with the defaults that depend on another field written out (K0 by the law): what
    a run.yaml and ``qfb --print-config`` hold; it runs the same numbers."""
    out = copy.deepcopy(config)
    out.K0 = np.asarray(config.resolved_K0(), dtype=float)
    return out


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


# ----------------------------------------------------------------------------- reading


def _field_types(schema) -> dict:
    """Field name → type of a dataclass or a Drake-bound struct (``__fields__``), else {}."""
    if dataclasses.is_dataclass(schema):
        return {f.name: f.type for f in dataclasses.fields(schema)}
    return {f.name: f.type for f in getattr(schema, "__fields__", ())}


def _plain(value):
    """numpy values and paths as the plain numbers, lists and strings YAML holds (Python
    callers pass them)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return str(value) if isinstance(value, Path) else value


def _as_variant(kind, value):
    """An untagged mapping for a Union field whose first option is a list (``q0``): Drake's
    loader reads an untagged value as the first option, so it gets the mapping option's tag."""
    if not isinstance(value, dict) or "_tag" in value or not is_union(kind):
        return value
    options = [typing.get_origin(option) for option in typing.get_args(kind)]
    return {**value, "_tag": "!dict"} if dict in options[1:] and options[0] is not dict else value


def _loader_target(target, name: str, kind, value):
    """What Drake's loader reads field ``name`` over: ``target``, except that an
    ``Optional[np.ndarray]`` that is None is given an empty array for a value to replace (the
    loader sizes a new array with ``len(value)``, which a scalar does not have)."""
    if value is None or getattr(target, name) is not None or not is_union(kind) \
            or set(typing.get_args(kind)) != {np.ndarray, type(None)}:
        return target
    primed = copy.copy(target)
    setattr(primed, name, np.zeros(0))
    return primed


def _read_field(target, name: str, kind, value, label: str) -> None:
    """Field ``name`` of ``target`` from its YAML ``value``, by Drake's ``yaml_load_typed``."""
    defaults = _loader_target(target, name, kind, value)
    try:
        document = yaml_dump({name: _as_variant(kind, _plain(value))})
        loaded = yaml_load_typed(schema=type(target), data=document, defaults=defaults)
    except (RuntimeError, TypeError, ValueError, AttributeError, AssertionError, YAMLError) as e:
        raise ValueError(f"{label}: {e}") from None
    setattr(target, name, getattr(loaded, name))


def _read_fields(target, data: dict, where: str, prefix: str = "") -> None:
    """``data`` read into ``target`` (a schema dataclass or Drake struct) one field at a time:
    a nested mapping into the nested struct, every other value by :func:`_read_field`."""
    types = _field_types(type(target))
    unknown = [prefix + str(k) for k in data if k not in types]
    if unknown:
        known = ", ".join(prefix + name for name in types)
        raise ValueError(f"{where}unknown config field(s) {', '.join(unknown)}; known: {known}")
    for name, value in data.items():
        label = f"{where}config field '{prefix}{name}'"
        if not _field_types(types[name]):
            _read_field(target, name, types[name], value, label)
            continue
        if not isinstance(value, dict):
            raise ValueError(f"{label} must be a mapping of its fields; got {value!r}")
        child = copy.deepcopy(getattr(target, name))
        _read_fields(child, value, where, f"{prefix}{name}.")
        setattr(target, name, child)


def from_layers(layers, defaults: Optional[SimulationConfig] = None) -> SimulationConfig:
    """``defaults`` (SimulationConfig's if None) with the mappings of ``layers`` — ``(source,
    data)`` pairs, ``source`` naming ``data`` in the errors — read over it in turn, then the
    typed step and one validation. A mapping updates a nested struct or a dict field key by
    key (Drake's ``retain_map_defaults``); any other value replaces the field."""
    config = copy.deepcopy(defaults) if defaults is not None else SimulationConfig()
    for source, data in layers:
        where = f"{source}: " if source else ""
        if data is None:
            continue
        if not isinstance(data, dict):
            raise ValueError(f"{where}a configuration must be a mapping of fields; got "
                             f"{type(data).__name__}")
        _read_fields(config, data, where)
    validate(typed(config))
    return config


def from_dict(data: Optional[dict], defaults: Optional[SimulationConfig] = None) -> SimulationConfig:
    """A validated SimulationConfig from a mapping (parsed YAML; nested mappings for the
    nested dataclasses), read over ``defaults`` (SimulationConfig's if None)."""
    return from_layers([("", data)], defaults)


merge = from_dict


def read_config_file(path) -> dict:
    """The configuration mapping of a YAML file: a bare configuration, or the ``config:`` child
    of a run.yaml (:func:`save_run_yaml`); read with :mod:`qfb_drake.run.yaml_input`'s limits."""
    source = f"configuration file {path}"
    data = read_yaml_file(path, source)
    if isinstance(data, dict) and "config" in data:  # a run record (no field is named config)
        data = data["config"]
    if data is not None and not isinstance(data, dict):
        raise ValueError(f"{source}: a configuration must be a mapping of fields; got "
                         f"{type(data).__name__}")
    return data or {}


def load_yaml(path, defaults: Optional[SimulationConfig] = None) -> SimulationConfig:
    """A validated SimulationConfig from a YAML file (:func:`read_config_file`)."""
    return from_layers([(f"configuration file {path}", read_config_file(path))], defaults)


def _from_yaml_text(text: str) -> SimulationConfig:
    """The configuration of :func:`to_yaml` (unpickling; our own text): read, not validated."""
    config = SimulationConfig()
    _read_fields(config, yaml_load(data=text), "")
    return typed(config)


# ----------------------------------------------------------------------------- writing


def to_yaml(config: SimulationConfig) -> str:
    """The configuration as YAML (Drake's yaml_dump_typed): :func:`load_yaml` reads it back equal."""
    return yaml_dump_typed(config, schema=SimulationConfig)


def _untagged(data):
    if isinstance(data, dict):
        return {k: _untagged(v) for k, v in data.items() if k != "_tag"}
    if isinstance(data, list):
        return [_untagged(v) for v in data]
    return data


def to_dict(config: SimulationConfig) -> dict:
    """Plain data of :func:`to_yaml` (no YAML tags): :func:`from_dict` reads it back equal."""
    return _untagged(yaml_load(data=to_yaml(config)))


def save_run_yaml(path, config: SimulationConfig, status: RunStatus) -> Path:
    """Write a run.yaml: ``config:`` (:func:`explicit`; loads back with :func:`load_yaml` and
    reruns the same numbers), ``run:``, ``versions:``."""
    path = Path(path)
    yaml_dump_typed(RunRecord(explicit(config), status, current_versions()), filename=str(path))
    return path
