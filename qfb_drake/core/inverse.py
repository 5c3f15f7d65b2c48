"""J⁺ of eqs. 20 and 34: exact or damped, from one SVD per tick; and the null-space terms.

Both inverses come from the singular-value decomposition ``J = Σ σᵢ uᵢ vᵢᵀ`` (6 × n, n ≥ 6):

* ``exact`` (the paper): ``J⁺ = Σ σᵢ⁻¹ vᵢ uᵢᵀ`` — the inverse for n = 6 and the Moore–Penrose
  inverse ``Jᵀ (J Jᵀ)⁻¹`` for n > 6 (eq. 19's remark). A run stops with
  :class:`~qfb_drake.core.errors.SingularJacobianError` when σ_min/σ_max falls below
  ``singular_tolerance``, or when ``sign det J`` changed since the last control tick with σ_min
  above the tolerance at both (n = 6): J passed through a singular configuration between two ticks
  (:func:`crossed_singularity`), which a check at the ticks alone cannot see. For n > 6 det J
  is not defined and a 6 × n J need not change any sign through a singularity: there only the
  run-health record's joint-rate jump test (:func:`qfb_drake.run.health.singularity_between_ticks`)
  reports one stepped over; it does not stop the run.
* ``damped`` (damped least squares; Nakamura & Hanafusa, ASME J. DSMC 108, 1986; Wampler, IEEE
  SMC 16, 1986): ``J⁺_λ = Jᵀ (J Jᵀ + λ² I)⁻¹ = Σ σᵢ/(σᵢ² + λ²) vᵢ uᵢᵀ``, with the damping of
  Maciejewski & Klein (J. Robotic Systems 5, 1988) as in Chiaverini (IEEE T-RA 13, 1997)::

      λ² = (1 − (σ_min/ε)²) λ_max²   if σ_min < ε,   else 0

  zero away from singularities (J⁺_λ = J⁺ exactly) and growing smoothly to λ_max² as σ_min → 0.
  Each direction is scaled by σᵢ²/(σᵢ² + λ²) against the exact inverse: that is the task error
  the damping costs, logged through ``damping`` (λ²). Never raises for a singular J.

The SVD is formed once per tick (never ``(J Jᵀ)⁻¹`` explicitly near a singularity, whose
condition number is the square of J's) and applied to every right-hand side of the tick. The
batch of runs (:class:`qfb_drake.core.batch_inverse.BatchInverse`) takes ``J Jᵀ`` only where
it is safe: for a J with σ_min/σ_max ≥ 1e-2 and no damping, J⁺ = Jᵀ (J Jᵀ)⁻¹ and the σ's from
the eigenvalues of J Jᵀ agree with the SVD's to ≲ 3e-12 relative (κ² ε at κ = 100); every
other run gets the SVD.

Redundancy (n > 6), with ``N = I − J⁺J`` the null-space projector:

* rate law, Liégeois (IEEE SMC 7, 1977): ``θ̇ = J⁺ V + N k ∇H``, with the joint-range criterion
  ``H(θ) = −(1/2n) Σᵢ ((θᵢ − θ̄ᵢ)/(θᵢ,max − θᵢ,min))²`` (θ̄ the mid-range; joints without a
  finite range are left out): :func:`joint_centring_gradient`; k > 0 moves the joints toward
  mid-range without disturbing the hand;
* acceleration law: ``θ̈ = J⁺ (a − J̇θ̇) − N K_n θ̇`` damps the self-motion, which eq. 34 alone
  leaves uncontrolled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qfb_drake.core.errors import NonFiniteSignalError, SingularJacobianError
from qfb_drake.core.formulas import select


@dataclass(frozen=True)
class InverseSettings:
    """How J⁺ is formed (config fields ``inverse``, ``singular_tolerance``, ``damping_*``)."""

    damped: bool = False
    singular_tolerance: float = 1e-6  # exact: stop below this σ_min/σ_max
    damping_threshold: float = 0.05  # ε: damping starts below this σ_min
    damping_max: float = 0.05  # λ_max

    def __post_init__(self):
        if not 0.0 <= self.singular_tolerance < 1.0:
            raise ValueError(f"singular_tolerance must be in [0, 1); got {self.singular_tolerance}")
        for name in ("damping_threshold", "damping_max"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0; got {value}")


def damping(sigma_min, threshold: float, damping_max: float):
    """λ² of Maciejewski & Klein (module docstring): 0 for σ_min ≥ ε, → λ_max² as σ_min → 0.
    ``sigma_min`` a float, or an array over runs (the batch inverse)."""
    r = sigma_min / threshold
    return select(sigma_min >= threshold, 0.0 * r, (1.0 - r * r) * damping_max * damping_max)


def inverse_weights(s, lam2):
    """``wᵢ = σᵢ/(σᵢ² + λ²)`` of ``J⁺ = Σ wᵢ vᵢ uᵢᵀ``, and ``1/σᵢ`` where λ = 0 (not through
    σ², which may overflow): ``s`` one run's σ's with a float λ², or (N, 6) with λ² (N, 1)."""
    with np.errstate(over="ignore", divide="ignore"):
        return np.where(lam2 > 0.0, s / (s * s + lam2), 1.0 / s)


def singular_message(ratio: float, tolerance: float, singular_values) -> str:
    """Why the exact inverse stops at a singular J (the text of its SingularJacobianError)."""
    return (f"hand Jacobian is singular: sigma_min/sigma_max = {ratio:.3g} < {tolerance:.3g} "
            f"(singular values {np.array2string(np.asarray(singular_values), precision=4)}); the "
            "damped inverse (inverse: damped) passes through singularities")


def crossing_message(time: float, sigma_ratio: float) -> str:
    """Why the exact inverse stops when det J changed sign between two ticks
    (:func:`crossed_singularity`; the text of its SingularJacobianError)."""
    return (f"det J changed sign between the last control update and t = {time:.6g} s: the arm "
            f"passed through a singular configuration between two ticks (sigma_min/sigma_max now "
            f"{sigma_ratio:.3g}); the damped inverse (inverse: damped) passes through singularities")


def nonfinite_command_message(twist) -> str:
    """The text of the NonFiniteSignalError of a non-finite J⁺ V."""
    return ("non-finite value in the resolved-motion inputs: commanded twist/acceleration = "
            f"{np.array2string(np.asarray(twist, dtype=float), precision=4)}")


#: The text of the NonFiniteSignalError of a non-finite J.
NONFINITE_JACOBIAN = "non-finite value in the hand Jacobian J"


#: The entries of :meth:`ResolvedInverse.telemetry` (the laws' ``inverse_telemetry`` port and
#: its logged columns), in order.
TELEMETRY = ("sigma_min", "sigma_max", "damping", "det_sign", "twist_norm", "row_space_speed")


class ResolvedInverse:
    """J⁺ of one tick from one SVD (module docstring); ``solve(V)`` = J⁺ V.

    ``sigma_min``, ``sigma_max``, ``damping`` (λ²) and ``det_sign`` (n = 6, else 0) are kept
    for the logs and the run-health record (:meth:`telemetry`). Raises at construction, as the
    exact law must. J⁺ is applied from the factors (``Vᵀ (w ⊙ (Uᵀ V))`` with
    ``wᵢ = σᵢ/(σᵢ² + λ²)``), never formed, unless asked for (:attr:`J_plus`).
    """

    __slots__ = ("J", "row_space", "sigma_min", "sigma_max", "damping", "det_sign", "_U", "_s",
                 "_w")

    def __init__(self, J: np.ndarray, settings: InverseSettings):
        if not np.isfinite(J).all():
            raise NonFiniteSignalError(NONFINITE_JACOBIAN)
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
        self.J, self._U, self._s = J, U, s
        self.sigma_max, self.sigma_min = float(s[0]), float(s[-1])
        ratio = self.sigma_min / self.sigma_max if self.sigma_max > 0.0 else 0.0
        if settings.damped:
            lam2 = damping(self.sigma_min, settings.damping_threshold, settings.damping_max)
        else:
            if not ratio >= settings.singular_tolerance:
                raise SingularJacobianError(singular_message(ratio, settings.singular_tolerance, s))
            lam2 = 0.0
        self.damping = lam2
        self._w = inverse_weights(s, lam2)
        self.row_space = Vt  # orthonormal rows spanning J's row space (rank 6)
        # the sign of LAPACK's LU (slogdet's: det itself can under- or overflow), 0 if singular
        self.det_sign = float(np.linalg.slogdet(J)[0]) if J.shape[1] == 6 else 0.0

    @property
    def sigma_ratio(self) -> float:
        return self.sigma_min / self.sigma_max if self.sigma_max > 0.0 else 0.0

    @property
    def J_plus(self) -> np.ndarray:
        """J⁺ itself, ``Σ wᵢ vᵢ uᵢᵀ`` (formed on request; :meth:`solve` does not need it)."""
        return (self.row_space.T * self._w).dot(self._U.T)

    def telemetry(self, rates) -> tuple[float, ...]:
        """The ``inverse_telemetry`` port (:data:`TELEMETRY`): ``(σ_min, σ_max, λ², sign det J
        (n = 6, else 0), ‖J θ̇‖, ‖Wᵀ θ̇‖)`` for the tick's joint rates θ̇ (the rate law's command,
        the acceleration law's measured rate); the run-health record's singularity checks read
        these, not J.

        With J = U Σ Wᵀ: ``Wᵀ θ̇`` are θ̇'s components in the row space of J, so ``‖Wᵀ θ̇‖`` is
        the speed of θ̇ without its self-motion in the null space (‖θ̇‖ itself for n = 6), and
        ``‖J θ̇‖ = ‖Σ Wᵀ θ̇‖`` is the norm of the hand twist V = J θ̇. A zero singular value's
        direction contributes 0 to the row-space speed.
        """
        s = self._s
        row = self.row_space.dot(np.asarray(rates, dtype=float))
        twist = s * row
        if not self.sigma_min > 0.0:
            row = np.where(s > 0.0, row, 0.0)
        return (self.sigma_min, self.sigma_max, self.damping, self.det_sign,
                math.sqrt(twist.dot(twist)), math.sqrt(row.dot(row)))

    def row_rates(self, V) -> np.ndarray:
        """The joint rates in J's row space that make the twist ``V`` (undamped: ``W Σ⁻¹ Uᵀ V``,
        a zero singular value's direction left out), for the telemetry of a law that knows the
        hand twist V = J θ̇ but not θ̇ (:meth:`telemetry` of them equals that of θ̇)."""
        s = self._s
        scaled = np.divide(self._U.T.dot(V), s, out=np.zeros_like(s), where=s > 0.0)
        return self.row_space.T.dot(scaled)

    def solve(self, V) -> np.ndarray:
        """``J⁺ V``; raises :class:`NonFiniteSignalError` for a non-finite result."""
        x = self.row_space.T.dot(self._w * self._U.T.dot(V))
        if not np.isfinite(x.dot(x)):
            raise NonFiniteSignalError(nonfinite_command_message(V))
        return x

    def project(self, z: np.ndarray) -> np.ndarray:
        """``N z = (I − V_r V_rᵀ) z`` (V_r: J's right singular vectors): the part of a joint
        vector that does not move the hand, J N z = 0. For the exact inverse V_r V_rᵀ = J⁺J;
        for the damped one J⁺_λ J is not a projector (J (I − J⁺_λ J) ≠ 0 when λ > 0), so the
        undamped row space of the same SVD is used."""
        return z - self.row_space.T.dot(self.row_space.dot(z))


def solve_resolved(J: np.ndarray, V, settings: InverseSettings) -> np.ndarray:
    """``J⁺ V`` for one right-hand side (:class:`ResolvedInverse`)."""
    return ResolvedInverse(np.asarray(J, dtype=float), settings).solve(np.asarray(V, dtype=float))


def crossed_singularity(det_before, det_now):
    """True when ``sign det J`` changed between two ticks (n = 6): J passed through a singular
    configuration in between (e.g. a wrist flip, q5 through 0), although σ_min at both ticks was
    above the tolerance. A zero or NaN (no previous tick, or n > 6) never counts. det J or its
    sign; floats (the laws) or numpy arrays element-wise (the health record, over a batch of
    ticks)."""
    return det_before * det_now < 0.0


@dataclass(frozen=True)
class JointRanges:
    """Position limits of the controlled joints, for :func:`joint_centring_gradient`."""

    lower: np.ndarray
    upper: np.ndarray

    @property
    def bounded(self) -> np.ndarray:
        """Joints with a finite range (continuous joints have none and are left out of H)."""
        return np.isfinite(self.lower) & np.isfinite(self.upper) & (self.upper > self.lower)


def joint_centring_gradient(q: np.ndarray, ranges: JointRanges) -> np.ndarray:
    """``∇H`` of Liégeois's criterion (module docstring): ``−(θᵢ − θ̄ᵢ) / (n Δᵢ²)`` on joints
    with a finite range Δᵢ = θᵢ,max − θᵢ,min, 0 on the others. ``q``: (n,), or (N, n) for N
    runs (the batch inverse)."""
    q = np.asarray(q, dtype=float)
    n = q.shape[-1]
    grad = np.zeros_like(q)
    b = ranges.bounded
    lo, hi = ranges.lower[b], ranges.upper[b]
    span = hi - lo
    grad[..., b] = -(q[..., b] - 0.5 * (lo + hi)) / (n * span * span)
    return grad
