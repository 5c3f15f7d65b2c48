r"""The hand pose, J, V = J v and J̇v of N states of one arm from one vectorised evaluation.

The zero-reference-position description (:mod:`qfb_drake.robot.zero_reference`; Gupta 1986,
the seed's second paper) is a product of exponentials: with every joint's axis ``u_i`` and a
point ``r_i`` on it at q = 0, link k's pose is ``T_1(q_1) ⋯ T_k(q_k)``, T_i the rotation by
q_i about the line (u_i, r_i). That walk is the same for every state, so it is written once on
*components*, each component a numpy array over the N states (as :mod:`qfb_drake.core.formulas`
does): a 3 × 3 rotation is 9 arrays, a vector 3. Every entry of ``Rot(u, θ)`` is
``α + β cos θ + γ sin θ`` with constants α = u_i u_j, β = δ_ij − u_i u_j, γ = −ε_ijk u_k
fixed by the axis, and terms with a zero constant are never formed: a joint about a coordinate
axis costs a quarter of a general one. The walk is written out once per arm as straight-line
Python (no per-tick bookkeeping of which terms vanish). Then, as in :func:`qfb_drake.robot.zero_reference.evaluate`:

* current axes ``u'_i = R_1⋯R_{i−1} u_i``, points ``r'_{i+1} = r'_i + R_1⋯R_i (r_{i+1} − r_i)``;
* ``R_WE = R_1⋯R_n [n, a × n, a]``, ``p_WE = r'_n + R_1⋯R_n (p − r_n)``;
* J column i ``[u'_i; u'_i × (p − r'_i)]`` (Yuan's eq. 18, Drake's [rotation; translation]);
* ``J̇ v`` (eq. 33, Drake's ``AsBias_WE_W``) by :func:`qfb_drake.robot.zero_reference.chain_bias`
  itself, on the runs axis.

:func:`from_arm` reads the description off the arm's MultibodyPlant;
tests/test_batch_kinematics.py checks every output against the plant on random states of
every shipped arm and of vendor-style arms to 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qfb_drake.core.inverse import stack_matvec
from qfb_drake.robot.zero_reference import ZeroReferenceDescription, chain_bias, cross, from_plant

class _Program:
    """Straight-line Python for one arm's product of exponentials, written once (a compiled
    function per arm): each value is a float constant or the name of a temporary, and a
    product with the constant 0 or 1, or a sum with 0, emits nothing."""

    def __init__(self):
        self.lines: list[str] = []

    def _emit(self, expression: str) -> str:
        name = f"t{len(self.lines)}"
        self.lines.append(f"    {name} = {expression}")
        return name

    def mul(self, a, b):
        if isinstance(a, float) and isinstance(b, float):
            return a * b
        if isinstance(b, float):
            a, b = b, a
        if isinstance(a, float):
            if a == 0.0:
                return 0.0
            return b if a == 1.0 else self._emit(f"{a!r} * {b}")
        return self._emit(f"{a} * {b}")

    def add(self, *terms):
        constant = sum(t for t in terms if isinstance(t, float))
        names = [t for t in terms if not isinstance(t, float)]
        if not names:
            return constant
        if constant == 0.0 and len(names) == 1:
            return names[0]
        return self._emit(" + ".join(names + ([repr(constant)] if constant != 0.0 else [])))

    def matmul(self, A, B):
        """3 × 3 product of 9-tuples of values."""
        return tuple(self.add(*(self.mul(A[3 * i + j], B[3 * j + k]) for j in range(3)))
                     for i in range(3) for k in range(3))

    def matvec(self, A, v):
        return tuple(self.add(*(self.mul(A[3 * i + j], v[j]) for j in range(3))) for i in range(3))

    def assign(self, target: str, value) -> None:
        self.lines.append(f"    {target} = {value!r}" if isinstance(value, float) else f"    {target} = {value}")


def _rodrigues_constants(u) -> tuple:
    """``(α, β, γ)`` of each entry of Rot(u, θ) = α + β cos θ + γ sin θ (row-major)."""
    x = [float(c) for c in u]
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    out = []
    for i in range(3):
        for j in range(3):
            alpha = x[i] * x[j]
            out.append((alpha, (1.0 if i == j else 0.0) - alpha, -float(eps[i, j] @ x)))
    return tuple(out)


def _chain_function(description: ZeroReferenceDescription):
    """``chain(c, s, U, P) -> (R_WE, p_WE)``: the walk of the module docstring for one arm,
    written out (``c``, ``s``: cos and sin of q, (n, N); fills the axes U and points P)."""
    program = _Program()
    const = lambda v: tuple(float(x) for x in v)  # noqa: E731
    R, point = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), const(description.points[0])
    steps = np.diff(np.vstack((description.points, description.hand_point)), axis=0)
    for i, u in enumerate(description.axes):
        for a, x in enumerate(program.matvec(R, const(u))):
            program.assign(f"U[{a}, {i}]", x)
        for a in range(3):
            program.assign(f"P[{a}, {i}]", point[a])
        rotation = tuple(program.add(alpha, program.mul(beta, f"c[{i}]"), program.mul(gamma, f"s[{i}]"))
                         for alpha, beta, gamma in _rodrigues_constants(u))
        R = program.matmul(R, rotation)
        point = tuple(program.add(p, d) for p, d in zip(point, program.matvec(R, const(steps[i]))))
    R_WE = program.matmul(R, const(description.R_WE0.ravel()))
    show = lambda v: repr(v) if isinstance(v, float) else v  # noqa: E731
    source = "\n".join(["def chain(c, s, U, P):", *program.lines,
                         f"    return ({', '.join(map(show, R_WE))}), ({', '.join(map(show, point))})"])
    namespace: dict = {}
    exec(compile(source, f"<chain of {description.name or 'arm'}>", "exec"), namespace)  # our own text
    return namespace["chain"], len(program.lines)


@dataclass
class BatchSample:
    """N kinematics samples: ``R_WE`` (9 components), ``p_WE_W`` (3), ``J`` (N, 6, n),
    ``V_WE_W`` and ``AsBias_WE_W`` ((6, N), with velocities); each component an (N,) array."""

    R_WE: tuple
    p_WE_W: tuple
    J: np.ndarray
    V_WE_W: np.ndarray | None = None
    AsBias_WE_W: np.ndarray | None = None


class BatchKinematics:
    """Vectorised kinematics of a :class:`ZeroReferenceDescription` (module docstring)."""

    def __init__(self, description: ZeroReferenceDescription):
        self.description = description
        self.num_joints = description.num_joints
        self._chain, self.operations = _chain_function(description)

    def evaluate(self, q: np.ndarray, v: np.ndarray | None = None) -> BatchSample:
        """The samples at joint positions ``q`` (N, n) (and velocities ``v`` (N, n))."""
        N, n = q.shape
        U, P = np.empty((3, n, N)), np.empty((3, n, N))
        R, point = self._chain(np.cos(q.T), np.sin(q.T), U, P)
        full = lambda x: np.broadcast_to(x, (N,)) if isinstance(x, float) else x  # noqa: E731
        R_WE = tuple(full(x) for x in R)
        p = np.array([full(x) for x in point])  # (3, N)
        arm = p[:, None, :] - P  # p − r'_i, (3, n, N)
        J = np.empty((N, 6, n))
        J[:, :3, :] = U.transpose(2, 0, 1)
        J[:, 3:, :] = cross(U, arm).transpose(2, 0, 1)
        sample = BatchSample(R_WE, tuple(p), J)
        if v is not None:
            vt = np.ascontiguousarray(v.T)  # (n, N)
            sample.V_WE_W = stack_matvec(J, v).T
            sample.AsBias_WE_W = chain_bias(U, P, p, vt)
        return sample


def from_arm(plant, frame_E, name: str = "") -> BatchKinematics:
    """The batch kinematics of ``frame_E`` of a finalized plant (a serial revolute chain;
    :func:`qfb_drake.robot.zero_reference.from_plant`, whose ValueError names what is not)."""
    return BatchKinematics(from_plant(plant, frame_E, name))


__all__ = ["BatchKinematics", "BatchSample", "from_arm"]
