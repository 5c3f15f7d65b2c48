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
batch of runs (:class:`BatchInverse`) takes ``J Jᵀ`` only where it is safe: for a J with
σ_min/σ_max ≥ 1e-2 and no damping, J⁺ = Jᵀ (J Jᵀ)⁻¹ and the σ's from the eigenvalues of
J Jᵀ agree with the SVD's to ≲ 3e-12 relative (κ² ε at κ = 100); every other run gets the SVD.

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
from types import SimpleNamespace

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
    ``sigma_min`` a float, or an array over runs (:class:`BatchInverse`)."""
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
        self.det_sign = float(np.sign(np.linalg.det(J))) if J.shape[1] == 6 else 0.0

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


#: σ_min/σ_max below which :class:`BatchInverse` takes the SVD route (its docstring).
FACTOR_GUARD = 1e-2


def stack_matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A[r] @ x[r]`` for every run r: A (N, m, k), x (N, k) → (N, m), summed over k in order
    0, 1, … element by element, so each run's numbers do not depend on the other runs of the
    stack nor on N (a reduction of einsum or matmul may group the terms differently)."""
    out = A[:, :, 0] * x[:, 0:1]
    for j in range(1, A.shape[2]):
        out = out + A[:, :, j] * x[:, j:j + 1]
    return out


def row_norms(x: np.ndarray) -> np.ndarray:
    """‖x[r]‖ of every row of x (N, k), summed in order (as :func:`stack_matvec`)."""
    total = x[:, 0] * x[:, 0]
    for j in range(1, x.shape[1]):
        total = total + x[:, j] * x[:, j]
    return np.sqrt(total)


class BatchInverse:
    """:class:`ResolvedInverse` of N runs at once, J (N, 6, n): the same J⁺ and telemetry on
    arrays over runs (σ's, λ² by :func:`damping`, ``J⁺ = Σ σᵢ/(σᵢ² + λ²) vᵢ uᵢᵀ``, sign det J,
    ``N z``), so that :mod:`qfb_drake.core.laws` takes it in place of one run's inverse:
    :meth:`solve` maps twists (6, N) to joint vectors (N, n), :meth:`project` (N, n) to (N, n).

    Two factorisations, chosen per run, one result. A full SVD per 6 × n matrix is the costliest
    step of a batch tick (numpy's LAPACK loop, ~8 µs a matrix), so a run whose J is well
    conditioned and whose damping is off takes the cheap route: σ_min², σ_max² are the extreme
    eigenvalues of ``M = J Jᵀ`` (``eigvalsh``, a third of the SVD's cost) and, λ being 0,
    ``J⁺ = Jᵀ M⁻¹`` (for n = 6 ``J⁻¹``, applied by an LU of J). Rounding: an eigenvalue of M is off by
    ~ε σ_max², so σ_min by ~ε σ_max² / σ_min, and ``M⁻¹`` loses cond(J)² ε; with σ_min/σ_max ≥
    :data:`FACTOR_GUARD` (1e-2) both stay below κ² ε ≈ 3e-12 relative (measured: 2.7e-12 at the
    guard; the LU of J for n = 6 loses only κ ε). Every other run — σ_min/σ_max under the
    guard, within 1e-6 of the exact inverse's ``singular_tolerance``, of the damping threshold
    ε or of a ratio in ``exact_ratios`` (the health record's thresholds), a zero or non-finite
    J, one whose J Jᵀ overflows or nears underflow (σ_max < 1e-140) — takes the SVD of
    :class:`ResolvedInverse`, so every decision at a threshold (stop, damping on or off, a
    health rule) is made on the SVD's σ's as one run's inverse makes it. tests/test_inverse.py
    checks both routes against :class:`ResolvedInverse` matrix by matrix.

    Nothing raises: the runs the exact law would stop are flagged instead, with the message of
    the error one run would raise, in :attr:`failures` (run → message; the first failure of
    each run: a non-finite J, then a singular J, then a non-finite command).

    ``previous``, the last tick's inverse of the same runs, lets sign det J be carried over
    instead of computed (:func:`carried_det_sign`).
    """

    def __init__(self, J: np.ndarray, settings: InverseSettings, exact_ratios=(), previous=None):
        N, _, n = J.shape
        with np.errstate(over="ignore", invalid="ignore"):
            M = J @ J.transpose(0, 2, 1)
        self.failures: dict[int, str] = {}
        if not np.isfinite(M.sum()):  # a non-finite J (flagged), or one whose squares overflow
            finite = np.isfinite(J).all(axis=(1, 2))
            self.failures.update((int(j), NONFINITE_JACOBIAN) for j in np.flatnonzero(~finite))
            J = np.where(finite[:, None, None], J, 0.0)
            M = np.where(np.isfinite(M).all(axis=(1, 2))[:, None, None], M, 0.0)  # the SVD decides
        self.J = J
        with np.errstate(invalid="ignore", divide="ignore"):
            eig = np.linalg.eigvalsh(M)  # ascending: σ_min², …, σ_max²
            sigma_max, sigma_min = np.sqrt(eig[:, -1]), np.sqrt(np.maximum(eig[:, 0], 0.0))
            ratio = sigma_min / sigma_max
        guard = max(FACTOR_GUARD, (1.0 + 1e-6) * settings.singular_tolerance)
        by_svd = ~(ratio >= guard) | ~(sigma_max >= 1e-140)  # NaN, 0/0, and a J Jᵀ near underflow
        if settings.damped:
            by_svd |= ~(sigma_min >= (1.0 + 1e-6) * settings.damping_threshold)
        for threshold in exact_ratios:
            by_svd |= ~(np.abs(ratio - threshold) > 1e-6 * threshold)
        self._svd_runs = svd_runs = np.flatnonzero(by_svd)
        self._cheap = ~by_svd
        self.sigma_min, self.sigma_max, self.sigma_ratio = sigma_min, sigma_max, ratio
        self.damping = np.zeros(N)
        self._M, self._J_plus, self._svd, self._row_space = M, None, None, None
        if len(svd_runs):
            self._svd = self._by_svd(J[svd_runs], settings, svd_runs)
        self.det_sign = carried_det_sign(J, previous) if n == 6 else np.zeros(N)

    def _by_svd(self, J, settings, runs):
        """The SVD route for the runs ``runs`` (J their matrices): σ's, λ², J⁺ and the
        singular failures, written into this inverse's arrays; returns the factors."""
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
        sigma_max, sigma_min = s[:, 0], s[:, -1]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(sigma_max > 0.0, sigma_min / sigma_max, 0.0)
            if settings.damped:
                lam2 = damping(sigma_min, settings.damping_threshold, settings.damping_max)
            else:
                lam2 = np.zeros_like(sigma_min)
                for i in np.flatnonzero(~(ratio >= settings.singular_tolerance)):
                    self.failures.setdefault(int(runs[i]), singular_message(ratio[i], settings.singular_tolerance, s[i]))
            J_plus = (Vt.transpose(0, 2, 1) * inverse_weights(s, lam2[:, None])[:, None, :]) @ U.transpose(0, 2, 1)
        self.sigma_min[runs], self.sigma_max[runs], self.sigma_ratio[runs] = sigma_min, sigma_max, ratio
        self.damping[runs] = lam2
        return SimpleNamespace(U=U, s=s, Vt=Vt, J_plus=J_plus)

    @property
    def J_plus(self) -> np.ndarray:
        """(N, n, 6): each run's J⁺ (``J⁻¹``, ``Jᵀ M⁻¹`` or the SVD's ``Σ wᵢ vᵢ uᵢᵀ``), formed
        once on request: for n = 6 :meth:`solve` needs only an LU of J, not the inverse."""
        if self._J_plus is None:
            J, M = self.J, self._M
            if self._svd is not None:  # the SVD's runs: any invertible stand-in, overwritten
                J, M = (np.where(self._cheap[:, None, None], x, np.eye(*x.shape[1:])) for x in (J, M))
            # n = 6: J⁻¹; n > 6: Jᵀ M⁻¹ = (M⁻¹ J)ᵀ, M symmetric
            J_plus = np.linalg.inv(J) if J.shape[2] == 6 else np.linalg.solve(M, J).transpose(0, 2, 1)
            if self._svd is not None:
                J_plus[self._svd_runs] = self._svd.J_plus
            self._J_plus = J_plus
        return self._J_plus

    @property
    def row_space(self) -> np.ndarray:
        """(N, 6, n): orthonormal rows spanning each J's row space (the SVD's ``Vᵀ``; on the
        cheap route ``L⁻¹ J`` with ``M = L Lᵀ``, rows orthonormal as ``L⁻¹ M L⁻ᵀ = I``). Formed on
        request (null-space steering); :meth:`project` does not need it."""
        if self._row_space is None:
            M = self._M if self._svd is None else np.where(self._cheap[:, None, None], self._M, np.eye(6))
            R = np.linalg.solve(np.linalg.cholesky(M), self.J)
            if self._svd is not None:
                R[self._svd_runs] = self._svd.Vt
            self._row_space = R
        return self._row_space

    def telemetry(self, rates: np.ndarray) -> tuple:
        """:meth:`ResolvedInverse.telemetry` of every run for its joint rates ``rates`` (N, n):
        six (N,) arrays in the order of :data:`TELEMETRY`. ``‖Wᵀ θ̇‖`` is ``‖θ̇‖`` on the cheap
        route for n = 6 (W is orthogonal), ``‖J⁺ J θ̇‖`` with the undamped J⁺ for n > 6, and
        ``‖Vᵀ θ̇‖`` (a zero σ's direction left out) from the SVD's factors."""
        rates = np.asarray(rates, dtype=float)
        twist = row_norms(stack_matvec(self.J, rates))
        if self.J.shape[2] == 6:
            row = row_norms(rates)
        else:
            row = row_norms(stack_matvec(self.J_plus, stack_matvec(self.J, rates)))
        if self._svd is not None:
            runs, svd = self._svd_runs, self._svd
            along = stack_matvec(svd.Vt, rates[runs])
            row[runs] = row_norms(np.where(svd.s > 0.0, along, 0.0))
        return (self.sigma_min, self.sigma_max, self.damping, self.det_sign, twist, row)

    def solve(self, V: np.ndarray) -> np.ndarray:
        """``J⁺ V`` (N, n) for twists ``V`` (6, N); a run with a non-finite result is flagged
        in :attr:`failures`. For n = 6 on the cheap route, by one LU of J (``J x = V``)."""
        V = np.asarray(V, dtype=float)
        with np.errstate(invalid="ignore", over="ignore"):
            if self.J.shape[2] == 6 and self._J_plus is None:
                A = self.J if self._svd is None else np.where(self._cheap[:, None, None], self.J, np.eye(6))
                x = np.linalg.solve(A, V.T[:, :, None])[:, :, 0]
                if self._svd is not None:
                    x[self._svd_runs] = stack_matvec(self._svd.J_plus, V.T[self._svd_runs])
            else:
                x = stack_matvec(self.J_plus, V.T)
        with np.errstate(over="ignore", invalid="ignore"):
            bad = ~np.isfinite((x * x).sum(axis=1))  # ResolvedInverse.solve's test, x·x
        for j in np.flatnonzero(bad):
            self.failures.setdefault(int(j), nonfinite_command_message(V[:, j]))
        return x

    def project(self, z: np.ndarray) -> np.ndarray:
        """``N z = z − J⁺J z`` for joint vectors ``z`` (N, n) with the undamped J⁺
        (:meth:`ResolvedInverse.project`): ``Jᵀ M⁻¹ J z`` on the cheap route, ``V_r V_rᵀ z`` from
        the SVD's factors."""
        out = z - stack_matvec(self.J_plus, stack_matvec(self.J, z))
        if self._svd is not None:
            runs, Vr = self._svd_runs, self._svd.Vt
            zr = z[runs]
            out[runs] = zr - stack_matvec(Vr.transpose(0, 2, 1), stack_matvec(Vr, zr))
        return out


def carried_det_sign(J: np.ndarray, previous: BatchInverse | None) -> np.ndarray:
    """sign det J of a stack of 6 × 6 J's (N, 6, 6), LAPACK's sign (``np.linalg.det``) for each
    run, taken from ``previous`` (the same runs' inverse one tick before) where it is certain to
    be the same, computed for the others.

    Certain: along the segment from the previous J₀ to J, σ_min ≥ σ_min(J₀) − ‖J − J₀‖₂ (Weyl's
    inequality for singular values), so ‖J − J₀‖_F < σ_min(J₀)/2 keeps every matrix between them
    invertible and det J of the sign of det J₀, with σ_min(J) ≥ σ_min(J₀)/2. σ_min(J₀) is known
    to ≪ 1e-6 relative (both routes of :class:`BatchInverse`); σ_min/σ_max ≥ 1e-8 at J₀ keeps
    LAPACK's sign, whose LU is backward stable to ~6 ε ‖J‖, the exact sign at J₀ and at J."""
    sign = None
    if previous is not None and previous.J.shape == J.shape:
        with np.errstate(over="ignore", invalid="ignore"):
            d = J - previous.J
            drift = np.sqrt((d * d).sum(axis=(1, 2)))  # ‖ΔJ‖_F ≥ ‖ΔJ‖₂
            kept = ((drift < 0.5 * previous.sigma_min) & (previous.sigma_ratio >= 1e-8)
                    & (previous.det_sign != 0.0))
        if kept.all():
            return previous.det_sign
        sign = previous.det_sign.copy()
        fresh = np.flatnonzero(~kept)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):  # only its sign is kept
        if sign is None:
            return np.sign(np.linalg.det(J))
        sign[fresh] = np.sign(np.linalg.det(J[fresh]))
    return sign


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
    runs (:class:`BatchInverse`)."""
    q = np.asarray(q, dtype=float)
    n = q.shape[-1]
    grad = np.zeros_like(q)
    b = ranges.bounded
    lo, hi = ranges.lower[b], ranges.upper[b]
    span = hi - lo
    grad[..., b] = -(q[..., b] - 0.5 * (lo + hi)) / (n * span * span)
    return grad
