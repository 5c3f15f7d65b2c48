"""SimulationConfig: one typed configuration for every run, loadable from YAML.

Every field is checked by :func:`validate` before anything is built or simulated, and every
error names the field. Fields that need the arm model (the end-effector frame, joint names in
``q0``) are checked when the diagram is built, still before any simulation step.

Gains (``Kp``, ``K0``, ``Kv``, ``Kw``) are a scalar, 3 diagonal entries, or a 3×3 matrix
(nested lists or 9 numbers, row-major), symmetric positive definite, acting on vectors in W.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Optional, Union

import numpy as np
import yaml

from qfb_drake.control_terms import FeedbackForm, gain_matrix
from qfb_drake.systems.quaternion_error import SignPolicy

Gain = Union[float, list]


class Law(str, Enum):
    RATE = "rate"  # eq. 20
    ACCELERATION = "acceleration"  # eq. 34


class JointLevel(str, Enum):
    KINEMATIC = "kinematic"  # ideal servos: θ̇ = θ̇_C (rate) or θ̈ = θ̈_C (acceleration)
    COMPUTED_TORQUE = "computed_torque"  # MultibodyPlant dynamics + Drake's InverseDynamics


class KinematicsBackend(str, Enum):
    """Where the laws' X_WE, J, V_WE and J̇θ̇ come from (both give the same numbers to ~1e-15)."""

    PLANT = "plant"  # HandKinematics: the MultibodyPlant's kinematics
    ZERO_REFERENCE = "zero_reference"  # ZeroReferenceKinematics: axes at q = 0 (Gupta 1986)


class Implementation(str, Enum):
    """How the controller is built (both give the same logs to 1e-9, tests/test_fused_equivalence.py)."""

    MODULAR = "modular"  # HandKinematics → QuaternionError → law: one system per equation
    FUSED = "fused"  # FusedResolvedRate / FusedResolvedAcceleration: one evaluation per tick


class InverseKind(str, Enum):
    """How J⁺ of eqs. 20/34 is formed."""

    EXACT = "exact"  # the paper's inverse / Moore–Penrose inverse; stops at a singularity
    DAMPED = "damped"  # damped least squares, damping grows as σ_min falls (qfb_drake.inverse)


class TaskFrame(str, Enum):
    """The frame the task vectors (offset axis, ω_d, circle normal and direction, position
    offset) are written in: the world W, or the hand frame E at t = 0."""

    WORLD = "world"
    HAND = "hand"


class HeldSignal(str, Enum):
    """What a digital computed-torque loop samples and holds over each control period."""

    TORQUE = "torque"  # the torque (realistic digital torque loop): O(h) error under gravity
    ACCELERATION = "acceleration"  # θ̈_C held, inverse dynamics on the current state (idealised)


@dataclass
class HealthRules:
    """Thresholds of the run-health rules (qfb_drake.health); a breach is a warning."""

    max_position_error: float = 0.01  # m, peak ‖e_p‖ after the start
    max_orientation_gap: float = 0.01  # rad, |φ − φ_closed form| (where a closed form exists)
    final_angle_tolerance_deg: float = 5.0  # φ(T) without a closed form, if converging is asked
    velocity_limit_fraction: float = 1.0  # peak |θ̇_i| ≤ this × the URDF velocity limit
    min_sigma_ratio: float = 1e-3  # worst σ_min/σ_max of J before a warning
    joint_limit_margin: float = 0.0  # rad, allowed past a position limit


@dataclass
class VisualConfig:
    """What the meshcat view and replay draw besides the arm (qfb_drake.overlays)."""

    show_path: bool = True  # the desired path as a line
    show_frames: bool = True  # desired and actual hand frames as triads
    show_error_axis: bool = True  # δq_W as an arrow
    show_trail: bool = True  # the hand's trail


@dataclass
class CircleConfig:
    """The section-V path: a circle of ``radius`` at ``speed`` in the plane with ``normal``."""

    radius: float = 0.2
    speed: float = 0.1
    normal: list = field(default_factory=lambda: [0.0, 1.0, 0.0])
    first_direction: list = field(default_factory=lambda: [1.0, 0.0, 0.0])
    start_phase_deg: float = 0.0
    # None: the circle is placed so that p_d(0) = hand start position − position_offset.
    centre: Optional[list] = None


@dataclass
class SimulationConfig:
    """A closed-loop run. Defaults are the paper's section V experiment (Fig. 4)."""

    arm: str = "t3_776"  # a name from qfb_drake.arms.ARMS, or a package:// URL or file path
    ee_frame: Optional[str] = None  # None: the arm's registered hand frame
    # A tool-centre point not in the file: frame ``ee_frame`` (default "tcp") is added on the
    # body or frame ``ee_parent`` at this offset (m) and roll-pitch-yaw (deg).
    ee_parent: Optional[str] = None
    ee_offset: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    ee_rpy_deg: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # package:// name -> folder, besides package.xml files beside/above the model, ROS_PACKAGE_PATH
    # and AMENT_PREFIX_PATH
    packages: dict = field(default_factory=dict)
    base_frame: Optional[str] = None  # None: the model's root body (no joint's child)
    base_position: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m, in W
    base_rpy_deg: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    locked_joints: list = field(default_factory=list)  # besides those off the root→EE chain
    q0: Optional[Union[list, dict]] = None  # rad; list in plant order or {joint name: angle}
    law: Law = Law.RATE
    feedback: FeedbackForm = FeedbackForm.QUATERNION
    sign_policy: SignPolicy = SignPolicy.SHORTEST
    hysteresis: float = 0.2  # δ of the hybrid sign policy, 0 < δ < 1
    flip_desired_quaternion: bool = False  # start q_WD in the other hemisphere (same rotation)
    orientation_noise_deg: float = 0.0  # rms measurement noise on the hand orientation
    noise_seed: int = 0
    joint_level: JointLevel = JointLevel.KINEMATIC
    # plant: the MultibodyPlant's kinematics; zero_reference: the same from the joint axes at
    # q = 0, read off the plant (qfb_drake.zero_reference)
    kinematics: KinematicsBackend = KinematicsBackend.PLANT
    # fused: kinematics + error + law in one system per tick (the default, bench/README.md);
    # modular: one system per equation (the readable parts), the same numbers
    implementation: Implementation = Implementation.FUSED
    Kp: Gain = 1.0
    K0: Optional[Gain] = None  # None: 0.2 for the rate law (section V), 1 for eq. 40/44
    Kv: Gain = 2.0  # acceleration law, eq. 34
    Kw: Gain = 2.0  # acceleration law, eq. 34
    Kv_joint: float = 100.0  # 1/s, joint velocity servo (rate law under computed torque)
    deta_min: float = 1e-3  # bound on |δη| in eq. 44
    control_period: float = 1e-3  # s; 0 = continuous-time control
    offset_axis: list = field(default_factory=lambda: [0.0, 0.0, 1.0])  # in W
    offset_angle_deg: float = 90.0  # hand starts rotated by this about offset_axis from desired
    position_offset: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # p(0) − p_d(0), W
    desired_angular_velocity: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # w_WD_W
    circle: CircleConfig = field(default_factory=CircleConfig)
    start_at_rest: bool = False  # False: v(0) = θ̇_C(0) (rate) or J⁺ V_d(0) (acceleration)
    duration: float = 40.0  # s
    log_period: float = 0.01  # s
    integrator_accuracy: float = 1e-8  # error-controlled integration of the plant
    singular_tolerance: float = 1e-6  # stop when σ_min/σ_max of J falls below this
    inverse: InverseKind = InverseKind.EXACT
    damping_threshold: float = 0.05  # ε: damping starts when σ_min of J falls below this
    damping_max: float = 0.05  # λ_max: the damping at σ_min = 0
    nullspace_gain: float = 0.0  # k of Liégeois's joint-centring term (rate law, n > 6)
    nullspace_damping: float = 0.0  # K_n of the self-motion damping (acceleration law, n > 6)
    task_frame: TaskFrame = TaskFrame.WORLD
    computed_torque_hold: HeldSignal = HeldSignal.TORQUE
    health: HealthRules = field(default_factory=HealthRules)
    visual: VisualConfig = field(default_factory=VisualConfig)

    def resolved_K0(self):
        """The K0 field, or its default: 0.2 for the rate law (section V), 1 for eqs. 40/44."""
        if self.K0 is not None:
            return self.K0
        return 0.2 if self.law is Law.RATE else 1.0


def _coerce(value, annotation, name: str):
    """Convert YAML data to the annotated type, or raise ValueError naming the field."""
    origin = typing.get_origin(annotation)
    if origin is Union:
        options = typing.get_args(annotation)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(value, option, name)
            except (ValueError, TypeError) as e:
                errors.append(str(e))
        raise ValueError(
            f"config field '{name}': {value!r} fits none of the allowed forms ({'; '.join(errors)})")
    if isinstance(annotation, type) and issubclass(annotation, Enum):
        try:
            return annotation(value)
        except ValueError:
            allowed = ", ".join(m.value for m in annotation)
            raise ValueError(f"config field '{name}' must be one of {allowed}; got {value!r}") from None
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            raise ValueError(f"config field '{name}' must be a mapping; got {value!r}")
        return _from_dict(annotation, value, prefix=f"{name}.")
    if annotation is bool:
        if not isinstance(value, bool):
            raise ValueError(f"config field '{name}' must be true or false; got {value!r}")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"config field '{name}' must be an integer; got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"config field '{name}' must be a number; got {value!r}")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ValueError(f"config field '{name}' must be a string; got {value!r}")
        return value
    if annotation is list:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"config field '{name}' must be a list; got {value!r}")
        return list(value)
    if annotation is dict:
        if not isinstance(value, dict):
            raise ValueError(f"config field '{name}' must be a mapping; got {value!r}")
        return dict(value)
    raise TypeError(f"unsupported annotation {annotation} for '{name}'")


def _from_dict(cls, data: dict, prefix: str = ""):
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(
            f"unknown config field(s) {', '.join(prefix + u for u in unknown)}; "
            f"known: {', '.join(sorted(known))}"
        )
    kwargs = {k: _coerce(v, hints[k], prefix + k) for k, v in data.items()}
    return cls(**kwargs)


def from_dict(data: dict) -> SimulationConfig:
    """A validated SimulationConfig from a mapping (e.g. parsed YAML)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"a configuration must be a mapping of fields; got {type(data).__name__}")
    config = _from_dict(SimulationConfig, data)
    validate(config)
    return config


def load_yaml(path) -> SimulationConfig:
    """A validated SimulationConfig from a YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"configuration file {path} does not exist") from None
    except yaml.YAMLError as e:
        raise ValueError(f"configuration file {path} is not valid YAML: {e}") from None
    return from_dict(data)


def to_dict(config: SimulationConfig) -> dict:
    """Plain data (enums as strings) for YAML/JSON; ``from_dict(to_dict(c)) == c``."""

    def plain(x):
        if isinstance(x, Enum):
            return x.value
        if dataclasses.is_dataclass(x):
            return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        if isinstance(x, np.ndarray):
            return x.tolist()
        return x

    return plain(config)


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


def _positive(value: float, name: str, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"config field '{name}' must be a finite number {bound}; got {value}")


def validate(config: SimulationConfig) -> None:
    """Check every field that can be checked without the arm model; raise ValueError."""
    for name in ("law", "feedback", "sign_policy", "joint_level", "kinematics", "implementation",
                 "inverse", "task_frame", "computed_torque_hold"):
        annotation = typing.get_type_hints(SimulationConfig)[name]
        setattr(config, name, _coerce(getattr(config, name), annotation, name))
    for name in ("Kp", "Kv", "Kw"):
        gain_matrix(getattr(config, name), f"'{name}'")
    if config.K0 is not None:
        if config.law is Law.ACCELERATION and np.size(config.K0) != 1:
            raise ValueError(
                "config field 'K0': the acceleration law takes a scalar k0 (K0 = k0 I, eq. 40, "
                f"or k0 (2 δη)^-1 I, eq. 44); got {config.K0!r}"
            )
        gain_matrix(config.K0, "'K0'")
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
    _positive(config.integrator_accuracy, "integrator_accuracy")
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
    _finite_vector(config.offset_axis, 3, "offset_axis", nonzero=True)
    if not math.isfinite(config.offset_angle_deg):
        raise ValueError(f"config field 'offset_angle_deg' must be finite; got {config.offset_angle_deg}")
    _finite_vector(config.position_offset, 3, "position_offset")
    _finite_vector(config.desired_angular_velocity, 3, "desired_angular_velocity")
    c = config.circle
    _positive(c.radius, "circle.radius")
    if not math.isfinite(c.speed):
        raise ValueError(f"config field 'circle.speed' must be finite; got {c.speed}")
    _finite_vector(c.normal, 3, "circle.normal", nonzero=True)
    _finite_vector(c.first_direction, 3, "circle.first_direction", nonzero=True)
    if not math.isfinite(c.start_phase_deg):
        raise ValueError(f"config field 'circle.start_phase_deg' must be finite; got {c.start_phase_deg}")
    if c.centre is not None:
        _finite_vector(c.centre, 3, "circle.centre")
    if config.q0 is not None:
        values = config.q0.values() if isinstance(config.q0, dict) else config.q0
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"config field 'q0' must hold finite numbers (rad); got {v!r}")
    from qfb_drake.arms import resolve_arm  # the registry; parsing happens at build time

    try:
        resolve_arm(config.arm)
    except ValueError as e:
        raise ValueError(f"config field 'arm': {e}") from None
