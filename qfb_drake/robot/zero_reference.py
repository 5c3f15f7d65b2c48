r"""Zero-reference-position kinematics: a serial revolute arm from its axes at q = 0 only.

The zero reference position method (K. C. Gupta, "Kinematic analysis of manipulators using the
zero reference position description", Int. J. Robotics Research 5(2), 1986; used in the seed's
second paper, "Kinematics of a robot with continuous roll wrist", to analyse a nonspherical
continuous-roll wrist) describes a robot by what one can measure on it with every joint at
zero, in base coordinates:

* joint i: the unit axis direction ``u_i`` and a point ``r_i`` on the axis (``axes``, ``points``);
* the hand: a point ``p`` and two orthogonal unit vectors, the normal ``n`` and the approach
  ``a`` (``hand_point``, ``hand_normal``, ``hand_approach``).

No link frames, no Denavit–Hartenberg parameters. The hand frame E of the models
(models/README.md) is ``R_WE(0) = [n, s, a]`` with x = n, y = s = a × n, z = a.

Forward kinematics (successive rotations about the zero-position axes, a product of
exponentials): with ``T_i`` the rotation by ``q_i`` about the line (``u_i``, ``r_i``),
``x ↦ Rot(u_i, q_i)(x − r_i) + r_i``, link k's pose is ``T_1 T_2 ⋯ T_k`` and

* the current axis and point of joint i are ``u'_i = R_1⋯R_{i−1} u_i`` and
  ``r'_i = T_1⋯T_{i−1} r_i`` (T_i leaves its own axis fixed);
* ``R_WE = R_1⋯R_n [n, a × n, a]``, ``p_WE = T_1⋯T_n p``.

Jacobian (Yuan's eq. 18, Drake's order [rotation; translation]): column i is
``[u'_i; u'_i × (p_WE − r'_i)]``, so ``V_WE_W = [w_WE_W; v_WE_W] = J v``.

Bias acceleration ``J̇ v`` (Yuan's eq. 33, Drake's ``AsBias_WE_W``), with ``w_i = u'_i v_i``,
``ω_{<i} = Σ_{j<i} w_j`` (the angular velocity of link i − 1) and ``ṙ'_i`` the velocity of the
point r'_i, which is fixed in link i − 1:

* ``d/dt u'_i = ω_{<i} × u'_i``;
* angular part ``Σ_i v_i ω_{<i} × u'_i``;
* translational part ``Σ_i v_i [(ω_{<i} × u'_i) × (p − r'_i) + u'_i × (ṗ − ṙ'_i)]``.

Pure numpy (pydrake only in :func:`from_plant`'s argument and, imported on use, in
:func:`describe_arm`).
Data files ``models/<arm>.zrp.yaml`` hold the description of each shipped arm; write or check
them with ``python tools/write_zero_reference.py [--check]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from qfb_drake.robot.chain import chain_to_world

#: Tolerance on ‖u_i‖ = 1, ‖n‖ = ‖a‖ = 1 and n · a = 0.
UNIT_TOLERANCE = 1e-9
#: Entries below this magnitude are written to data files as 0 (they are the 14-digit rounding
#: of the URDF text, e.g. cos(1.5707963267949) = 3.5e-15).
WRITE_ZERO_BELOW = 1e-14


def _field_array(value, shape: tuple, name: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"zero-reference field '{name}' must be numbers; got {value!r}") from None
    if array.shape != shape:
        raise ValueError(f"zero-reference field '{name}' must have shape {shape}; got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"zero-reference field '{name}' has a non-finite entry: {array.tolist()}")
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class ZeroReferenceDescription:
    """A serial revolute arm at its zero position (see the module docstring); validated."""

    axes: np.ndarray  # (n, 3) unit u_i, base coordinates
    points: np.ndarray  # (n, 3) r_i, a point on axis i, m
    hand_point: np.ndarray  # (3,) p, m
    hand_normal: np.ndarray  # (3,) unit n (hand x)
    hand_approach: np.ndarray  # (3,) unit a (hand z), a ⟂ n
    joint_names: tuple[str, ...] = ()  # () or one name per joint, for data files and messages
    name: str = ""

    def __post_init__(self):
        axes = np.array(self.axes, dtype=float) if np.size(self.axes) else np.zeros((0, 3))
        n = axes.shape[0] if axes.ndim == 2 else -1
        if n < 1:
            raise ValueError(f"zero-reference field 'axes' must be an (n, 3) array, n ≥ 1; got shape {axes.shape}")
        set_ = lambda field, value: object.__setattr__(self, field, value)  # noqa: E731
        set_("axes", _field_array(self.axes, (n, 3), "axes"))
        set_("points", _field_array(self.points, (n, 3), "points"))
        set_("hand_point", _field_array(self.hand_point, (3,), "hand_point"))
        set_("hand_normal", _field_array(self.hand_normal, (3,), "hand_normal"))
        set_("hand_approach", _field_array(self.hand_approach, (3,), "hand_approach"))
        for i, u in enumerate(self.axes):
            if abs(np.linalg.norm(u) - 1.0) > UNIT_TOLERANCE:
                raise ValueError(
                    f"zero-reference field 'axes': axis {i + 1} must be a unit vector; got "
                    f"{u.tolist()} with norm {np.linalg.norm(u)!r}")
        for field in ("hand_normal", "hand_approach"):
            value = getattr(self, field)
            if abs(np.linalg.norm(value) - 1.0) > UNIT_TOLERANCE:
                raise ValueError(f"zero-reference field '{field}' must be a unit vector; got "
                                 f"{value.tolist()} with norm {np.linalg.norm(value)!r}")
        dot = float(self.hand_normal @ self.hand_approach)
        if abs(dot) > UNIT_TOLERANCE:
            raise ValueError(f"zero-reference fields 'hand_normal' and 'hand_approach' must be "
                             f"orthogonal; their dot product is {dot!r}")
        names = tuple(str(x) for x in self.joint_names)
        if names and len(names) != n:
            raise ValueError(f"zero-reference field 'joint_names' has {len(names)} names for {n} joints")
        set_("joint_names", names)
        set_("name", str(self.name))
        # Precomputed for the kinematics below: the hand orientation at q = 0, the axes as
        # float tuples (Rodrigues), the steps between successive axis points and to the hand.
        n_vec, a_vec = self.hand_normal, self.hand_approach
        R_WE0 = np.column_stack((n_vec, np.cross(a_vec, n_vec), a_vec))
        R_WE0.flags.writeable = False
        set_("_R_WE0", R_WE0)
        set_("_axis_tuples", tuple(tuple(float(c) for c in u) for u in self.axes))
        set_("_axis_rows", tuple(np.array(u) for u in self.axes))
        steps = np.diff(np.vstack((self.points, self.hand_point)), axis=0)  # r_{i+1} − r_i, p − r_n
        set_("_steps", tuple(steps))

    @property
    def num_joints(self) -> int:
        return self.axes.shape[0]

    @property
    def R_WE0(self) -> np.ndarray:
        """The hand orientation at q = 0: columns n, s = a × n, a (hand x, y, z)."""
        return self._R_WE0


# --------------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------------


def _rotation(u: tuple[float, float, float], angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` about the unit vector ``u``."""
    c, s = math.cos(angle), math.sin(angle)
    x, y, z = u
    C = 1.0 - c
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` along axis 0 of (3, ...) arrays, column by column (np.cross is slow on small
    arrays)."""
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


def _joint_vector(desc: ZeroReferenceDescription, value, name: str) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if value.shape != (desc.num_joints,):
        raise ValueError(f"{name} must have {desc.num_joints} entries; got shape {value.shape}")
    return value


def _chain(desc: ZeroReferenceDescription, q: np.ndarray):
    """``(R_WE, p_WE, U, P)`` with the current axes u'_i and points r'_i as columns of U, P (3 × n).

    ``r'_{i+1} = r'_i + R_1⋯R_i (r_{i+1} − r_i)`` since T_1⋯T_i fixes r'_i; likewise for p.
    """
    n = desc.num_joints
    U, P = np.empty((3, n)), np.empty((3, n))
    R, point = np.eye(3), desc.points[0]  # R_1⋯R_{i−1}, r'_i
    for i in range(n):
        U[:, i] = R @ desc._axis_rows[i]
        P[:, i] = point
        R = R @ _rotation(desc._axis_tuples[i], q[i])
        point = point + R @ desc._steps[i]
    return R @ desc._R_WE0, point, U, P


def forward_kinematics(desc: ZeroReferenceDescription, q):
    """``(R_WE, p_WE, current_axes, current_points)`` at joint angles ``q`` (rad).

    ``current_axes[i]`` = u'_i and ``current_points[i]`` = r'_i, in W (n × 3; module docstring).
    """
    R, p, U, P = _chain(desc, _joint_vector(desc, q, "q"))
    return R, p, U.T.copy(), P.T.copy()


def _jacobian(U: np.ndarray, P: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.vstack((U, cross(U, p[:, None] - P)))


def jacobian(desc: ZeroReferenceDescription, q) -> np.ndarray:
    """The 6 × n geometric Jacobian ``Jv_V_WE_W``: column i = [u'_i; u'_i × (p − r'_i)]."""
    _, p, U, P = _chain(desc, _joint_vector(desc, q, "q"))
    return _jacobian(U, P, p)


def chain_bias(U: np.ndarray, P: np.ndarray, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``J̇ v`` (6, …) from the current axes U and points P (3 × n), the hand point p (3,) and the
    joint rates v (n,) of one state; or of N states along a trailing axis (U, P (3, n, N), p
    (3, N), v (n, N): :mod:`qfb_drake.robot.batch_kinematics`), the same formula.

    With w_i = u'_i v_i: ω of link i is Σ_{j≤i} w_j; the velocity at W's origin of a point of link
    i − 1 is v_O = −Σ_{j<i} w_j × r'_j, so ṙ'_i = v_O + ω_{<i} × r'_i and ṗ likewise; u̇'_i =
    ω_{<i} × u'_i; then J̇ v = Σ_i [u̇'_i; u̇'_i × (p − r'_i) + u'_i × (ṗ − ṙ'_i)] v_i.
    """
    w = U * v
    omega = np.cumsum(w, axis=1)
    v_origin = -np.cumsum(cross(w, P), axis=1)
    omega_before, v_origin_before = _before(omega), _before(v_origin)
    points_dot = v_origin_before + cross(omega_before, P)
    p_dot = v_origin[:, -1] + cross(omega[:, -1], p)
    axes_dot = cross(omega_before, U)
    translational = cross(axes_dot, p[:, None] - P) + cross(U, p_dot[:, None] - points_dot)
    return np.concatenate((_joint_sum(axes_dot, v), _joint_sum(translational, v)))


def _before(x: np.ndarray) -> np.ndarray:
    """The running sums before each joint: zeros, then x[:, :-1] (along axis 1)."""
    out = np.zeros_like(x)
    out[:, 1:] = x[:, :-1]
    return out


def _joint_sum(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``Σ_i x[:, i] v_i``: a product for one state; for N states element by element in joint
    order, so that a state's numbers do not depend on the others in its batch."""
    if v.ndim == 1:
        return x @ v
    out = x[:, 0] * v[0]
    for i in range(1, x.shape[1]):
        out = out + x[:, i] * v[i]
    return out


def bias_acceleration(desc: ZeroReferenceDescription, q, v) -> np.ndarray:
    """``J̇ v`` (6, Drake's ``AsBias_WE_W``: [angular; translational] of E's origin, in W)."""
    v = _joint_vector(desc, v, "v")
    _, p, U, P = _chain(desc, _joint_vector(desc, q, "q"))
    return chain_bias(U, P, p, v)


@dataclass
class Evaluation:
    """Everything :class:`~qfb_drake.systems.ZeroReferenceKinematics` outputs, from one pass."""

    R_WE: np.ndarray
    p_WE_W: np.ndarray
    Jv_V_WE_W: np.ndarray
    V_WE_W: np.ndarray | None = None
    AsBias_WE_W: np.ndarray | None = None


def evaluate(desc: ZeroReferenceDescription, q, v=None) -> Evaluation:
    """Pose, Jacobian and (given ``v``) twist and ``J̇ v`` in one forward pass."""
    R, p, U, P = _chain(desc, _joint_vector(desc, q, "q"))
    J = _jacobian(U, P, p)
    if v is None:
        return Evaluation(R, p, J)
    v = _joint_vector(desc, v, "v")
    return Evaluation(R, p, J, J @ v, chain_bias(U, P, p, v))


# --------------------------------------------------------------------------------------------
# From a MultibodyPlant; data files
# --------------------------------------------------------------------------------------------


def from_plant(plant, frame_E, name: str = "") -> ZeroReferenceDescription:
    """Read the description off a finalized MultibodyPlant at q = 0, hand frame ``frame_E``.

    Joint i (plant order) must be a revolute joint on the path from the world to ``frame_E``,
    with ``position_start() == velocity_start() == i`` and every plant DOF on that path (a serial
    revolute chain; welds are fine). Its axis in W is ``R_WF · axis_F`` and its point ``p_WF``,
    F its frame on the parent (at q = 0 the child frame M coincides with F).
    Raises ValueError otherwise.
    """
    if not plant.is_finalized():
        raise ValueError("from_plant needs a finalized MultibodyPlant")
    chain = [j for j in chain_to_world(plant, frame_E.body()) if j.num_positions() > 0]
    for joint in chain:
        if joint.type_name() != "revolute":
            raise ValueError(
                f"joint '{joint.name()}' is a {joint.type_name()} joint; the zero-reference "
                "description takes revolute joints only")
    nq, nv = plant.num_positions(), plant.num_velocities()
    order_ok = all(j.position_start() == i and j.velocity_start() == i for i, j in enumerate(chain))
    if len(chain) != nq or nq != nv or not order_ok:
        raise ValueError(
            f"frame '{frame_E.name()}': the plant's {nq} positions must be exactly the revolute "
            f"joints from the world to the frame, in order; the path has "
            f"{[j.name() for j in chain]}")
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(nq))
    axes, points = [], []
    for joint in chain:
        X_WF = joint.frame_on_parent().CalcPoseInWorld(context)
        axes.append(X_WF.rotation().matrix() @ np.asarray(joint.revolute_axis(), float))
        points.append(X_WF.translation())
    X_WE = frame_E.CalcPoseInWorld(context)
    R = X_WE.rotation().matrix()
    return ZeroReferenceDescription(
        np.array(axes), np.array(points), X_WE.translation(), R[:, 0], R[:, 2],
        tuple(j.name() for j in chain), name)


def _numbers(v) -> str:
    return "[" + ", ".join(repr(0.0 if abs(x) < WRITE_ZERO_BELOW else float(x)) for x in v) + "]"


def dumps(desc: ZeroReferenceDescription, comment: str = "") -> str:
    """The YAML text of a data file (shortest round-trip floats; tiny entries written as 0)."""
    lines = [f"# {line}" if line else "#" for line in comment.splitlines()]
    lines += [
        "# Zero-reference-position description (Gupta 1986; qfb_drake.robot.zero_reference): every",
        "# joint at zero, base coordinates, metres. axis = unit u_i, point = r_i on the axis;",
        "# hand frame x = normal n, y = a x n, z = approach a.",
        f"name: {desc.name or 'unnamed'}",
        "joints:",
    ]
    names = desc.joint_names or tuple(f"joint{i + 1}" for i in range(desc.num_joints))
    for joint, u, r in zip(names, desc.axes, desc.points):
        lines += [f"- name: {joint}", f"  axis: {_numbers(u)}", f"  point: {_numbers(r)}"]
    lines += [
        "hand:",
        f"  point: {_numbers(desc.hand_point)}",
        f"  normal: {_numbers(desc.hand_normal)}",
        f"  approach: {_numbers(desc.hand_approach)}",
    ]
    return "\n".join(lines) + "\n"


def dump(desc: ZeroReferenceDescription, path, comment: str = "") -> Path:
    path = Path(path)
    path.write_text(dumps(desc, comment))
    return path


def loads(text: str, source: str = "<string>") -> ZeroReferenceDescription:
    """A validated description from the YAML text of a data file; ValueError names the field."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ValueError(f"{source}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{source}: a zero-reference file must be a mapping with 'joints' and 'hand'")
    unknown = sorted(set(data) - {"name", "joints", "hand"})
    if unknown:
        raise ValueError(f"{source}: unknown field(s) {unknown}; known: name, joints, hand")
    joints, hand = data.get("joints"), data.get("hand")
    if not isinstance(joints, list) or not joints:
        raise ValueError(f"{source}: field 'joints' must be a non-empty list of {{name, axis, point}}")
    for i, joint in enumerate(joints):
        if not isinstance(joint, dict) or not {"axis", "point"} <= set(joint) or set(joint) - {"name", "axis", "point"}:
            raise ValueError(f"{source}: field 'joints[{i}]' must be a mapping with axis, point "
                             f"(and optionally name); got {joint!r}")
    if not isinstance(hand, dict) or set(hand) != {"point", "normal", "approach"}:
        raise ValueError(f"{source}: field 'hand' must be a mapping with point, normal, approach; got {hand!r}")
    try:
        return ZeroReferenceDescription(
            [j["axis"] for j in joints], [j["point"] for j in joints], hand["point"],
            hand["normal"], hand["approach"],
            tuple(str(j.get("name", f"joint{i + 1}")) for i, j in enumerate(joints)),
            str(data.get("name", "")))
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None


def load(path) -> ZeroReferenceDescription:
    """A validated description from a data file (e.g. ``models/t3_776_offset.zrp.yaml``)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"zero-reference file {path} does not exist") from None
    return loads(text, str(path))


# --------------------------------------------------------------------------------------------
# The shipped data files (python tools/write_zero_reference.py [--check])
# --------------------------------------------------------------------------------------------


def data_file(arm: str) -> Path:
    """``models/<arm>.zrp.yaml`` of a registered arm."""
    from qfb_drake.robot.arms import models_dir

    return models_dir() / f"{arm}.zrp.yaml"


def describe_arm(arm: str) -> ZeroReferenceDescription:
    """:func:`from_plant` on the registered arm ``arm`` (its hand frame), loaded fresh."""
    from pydrake.multibody.plant import MultibodyPlant

    from qfb_drake.robot.arms import load_arm, resolve_arm

    spec = resolve_arm(arm)
    plant = MultibodyPlant(0.0)
    model = load_arm(plant, spec.url).model
    plant.Finalize()
    return from_plant(plant, plant.GetFrameByName(spec.ee_frame, model), spec.name)


def data_file_text(arm: str) -> str:
    spec_comment = (f"{arm}: read off {arm}.urdf at q = 0 (hand frame 'hand') by\n"
                    "`python tools/write_zero_reference.py`; do not edit by hand.")
    return dumps(describe_arm(arm), spec_comment)


def stale_data_files() -> list[str]:
    """Names of shipped data files that differ from what the models give now."""
    from qfb_drake.robot.arms import ARMS

    return [data_file(a).name for a in ARMS
            if not data_file(a).is_file() or data_file(a).read_text() != data_file_text(a)]
