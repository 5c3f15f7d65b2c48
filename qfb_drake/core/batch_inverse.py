"""J⁺ of N runs at once (:class:`BatchInverse`): the inverse of :mod:`qfb_drake.core.inverse` on
arrays over runs, for the batch stepper (:mod:`qfb_drake.sweep.batch_arm`).

Its cheap route factorises with the compiled kernels of :mod:`qfb_drake.core.stack_linalg`
(numba); the SVD route and everything a single run does stay in numpy.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from numba import njit

from qfb_drake.core.inverse import (NONFINITE_JACOBIAN, InverseSettings, damping, inverse_weights,
                                    nonfinite_command_message, singular_message)
from qfb_drake.core.stack_linalg import (cholesky_factor, gram_extremes, gram_solve, lower_solve, lu_factor, lu_solve,
                                        row_norms, stack_matvec, upper_solve)

#: σ_min/σ_max below which :class:`BatchInverse` takes the SVD route (its docstring).
FACTOR_GUARD = 1e-2


@njit(cache=True, nogil=True, error_model="numpy")
def _routes(low, high, guard, floor, thresholds):  # pragma: no cover (compiled)
    """σ_min, σ_max, σ_min/σ_max from the extreme eigenvalues of J Jᵀ, and which runs may take
    the cheap route (:class:`BatchInverse`): σ_min/σ_max ≥ ``guard`` (False for NaN and 0/0),
    σ_max ≥ 1e-140 (J Jᵀ not near underflow), σ_min ≥ ``floor`` (the damping threshold with its
    band; −inf undamped), and the ratio not within 1e-6 (relative) of any of ``thresholds``."""
    N = low.shape[0]
    sigma_min, sigma_max, ratio = np.empty(N), np.empty(N), np.empty(N)
    cheap = np.empty(N, dtype=np.bool_)
    for r in range(N):
        sigma_max[r] = math.sqrt(high[r])
        sigma_min[r] = math.sqrt(max(low[r], 0.0)) if low[r] == low[r] else math.nan
        ratio[r] = sigma_min[r] / sigma_max[r]
        ok = ratio[r] >= guard and sigma_max[r] >= 1e-140 and sigma_min[r] >= floor
        for t in thresholds:
            ok = ok and abs(ratio[r] - t) > 1e-6 * t
        cheap[r] = ok
    return sigma_min, sigma_max, ratio, cheap


class BatchInverse:
    """:class:`~qfb_drake.core.inverse.ResolvedInverse` of N runs at once, J (N, 6, n): the same
    J⁺ and telemetry on arrays over runs (σ's, λ² by :func:`~qfb_drake.core.inverse.damping`,
    ``J⁺ = Σ σᵢ/(σᵢ² + λ²) vᵢ uᵢᵀ``, sign det J, ``N z``), so that :mod:`qfb_drake.core.laws`
    takes it in place of one run's inverse: :meth:`solve` maps twists (6, N) to joint vectors
    (N, n), :meth:`project` (N, n) to (N, n).

    Two factorisations, chosen per run, one result. A full SVD per 6 × n matrix is the costliest
    step of a batch tick (numpy's LAPACK loop, ~8 µs a matrix), so a run whose J is well
    conditioned and whose damping is off takes the cheap route: σ_min², σ_max² are the extreme
    eigenvalues of ``M = J Jᵀ`` (:func:`~qfb_drake.core.stack_linalg.gram_extremes`) and, λ being
    0, ``J⁺ = Jᵀ M⁻¹`` (for n = 6 ``J⁻¹``, applied by an LU of J; for n > 6 through the Cholesky
    factor of M). Rounding: an eigenvalue of M is off by ~ε σ_max², so σ_min by
    ~ε σ_max² / σ_min, and ``M⁻¹`` loses cond(J)² ε; with σ_min/σ_max ≥ :data:`FACTOR_GUARD`
    (1e-2) both stay below κ² ε ≈ 3e-12 relative (the LU of J for n = 6 loses only κ ε). Every
    other run — σ_min/σ_max under the guard, within 1e-6 of the exact inverse's
    ``singular_tolerance``, of the damping threshold ε or of a ratio in ``exact_ratios`` (the
    health record's thresholds), a zero or non-finite J, one whose J Jᵀ overflows or nears
    underflow (σ_max < 1e-140) — takes the SVD of ``ResolvedInverse``, so every decision at a
    threshold (stop, damping on or off, a health rule) is made on the SVD's σ's as one run's
    inverse makes it. tests/test_inverse.py checks both routes against ``ResolvedInverse``
    matrix by matrix.

    sign det J (n = 6) is read off the LU of J, which every run gets (P J = L U: the sign of
    the pivots' product and of the row permutation; LAPACK's ``det`` does the same).

    Nothing raises: the runs the exact law would stop are flagged instead, with the message of
    the error one run would raise, in :attr:`failures` (run → message; the first failure of
    each run: a non-finite J, then a singular J, then a non-finite command).
    """

    def __init__(self, J: np.ndarray, settings: InverseSettings, exact_ratios=()):
        N, _, n = J.shape
        J = np.ascontiguousarray(J, dtype=float)
        M, low, high = gram_extremes(J)
        self.failures: dict[int, str] = {}
        if not np.isfinite(M.sum()):  # a non-finite J (flagged), or one whose squares overflow
            finite = np.isfinite(J).all(axis=(1, 2))
            self.failures.update((int(j), NONFINITE_JACOBIAN) for j in np.flatnonzero(~finite))
            J = np.where(finite[:, None, None], J, 0.0)
            M = np.where(np.isfinite(M).all(axis=(1, 2))[:, None, None], M, 0.0)  # the SVD decides
        self.J = J
        guard = max(FACTOR_GUARD, (1.0 + 1e-6) * settings.singular_tolerance)
        floor = (1.0 + 1e-6) * settings.damping_threshold if settings.damped else -np.inf
        self.sigma_min, self.sigma_max, self.sigma_ratio, self._cheap = _routes(
            low, high, guard, floor, np.asarray(exact_ratios, dtype=float))
        self._svd_runs = svd_runs = np.flatnonzero(~self._cheap)
        self.damping = np.zeros(N)
        self._M, self._J_plus, self._svd, self._row_space, self._cholesky = M, None, None, None, None
        if len(svd_runs):
            self._svd = self._by_svd(J[svd_runs], settings, svd_runs)
        self._lu = None
        self.det_sign = np.zeros(N)
        if n == 6:
            self._lu = lu_factor(J)
            self.det_sign = self._lu[2]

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

    def _gram_factor(self) -> np.ndarray:
        """The Cholesky factor L of ``M = J Jᵀ = L Lᵀ`` of the cheap runs (the identity's for
        the SVD's runs, whose results are overwritten)."""
        if self._cholesky is None:
            M = self._M if self._svd is None else np.where(self._cheap[:, None, None], self._M, np.eye(6))
            self._cholesky = cholesky_factor(M)
        return self._cholesky

    def _apply(self, b: np.ndarray) -> np.ndarray:
        """``J⁺ b`` (N, n) of the cheap route for vectors b (N, 6), J⁺ not formed: ``J x = b`` by
        the LU of J (n = 6), ``Jᵀ M⁻¹ b`` by the Cholesky factor of M (n > 6). The SVD's runs
        get numbers to be overwritten."""
        b = np.ascontiguousarray(b, dtype=float)
        if self._lu is not None:
            return lu_solve(self._lu[0], self._lu[1], b)
        return gram_solve(self.J, self._gram_factor(), b)

    @property
    def J_plus(self) -> np.ndarray:
        """(N, n, 6): each run's J⁺ (``J⁻¹``, ``Jᵀ M⁻¹`` or the SVD's ``Σ wᵢ vᵢ uᵢᵀ``), formed
        once on request: for n = 6 :meth:`solve` needs only the LU of J, not the inverse."""
        if self._J_plus is None:
            J = self.J
            if self._svd is not None:  # the SVD's runs: any invertible stand-in, overwritten
                J = np.where(self._cheap[:, None, None], J, np.eye(*J.shape[1:]))
            if J.shape[2] == 6:
                J_plus = np.linalg.inv(J)
            else:  # Jᵀ M⁻¹ = (M⁻¹ J)ᵀ, M⁻¹ = L⁻ᵀ L⁻¹
                L = self._gram_factor()
                J_plus = upper_solve(L, lower_solve(L, J)).transpose(0, 2, 1)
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
            J = self.J if self._svd is None else np.where(self._cheap[:, None, None], self.J, 0.0)
            R = lower_solve(self._gram_factor(), J)
            if self._svd is not None:
                R[self._svd_runs] = self._svd.Vt
            self._row_space = R
        return self._row_space

    def telemetry(self, rates: np.ndarray) -> tuple:
        """``ResolvedInverse.telemetry`` of every run for its joint rates ``rates`` (N, n):
        six (N,) arrays in the order of :data:`~qfb_drake.core.inverse.TELEMETRY`. ``‖Wᵀ θ̇‖``
        is ``‖θ̇‖`` on the cheap route for n = 6 (W is orthogonal), ``‖J⁺ J θ̇‖`` with the
        undamped J⁺ for n > 6 (the SVD's runs: overwritten), and ``‖Vᵀ θ̇‖`` (a zero σ's
        direction left out) from the SVD's factors."""
        rates = np.asarray(rates, dtype=float)
        moved = stack_matvec(self.J, rates)
        twist = row_norms(moved)
        row = row_norms(rates) if self.J.shape[2] == 6 else row_norms(self._apply(moved))
        if self._svd is not None:
            runs, svd = self._svd_runs, self._svd
            along = stack_matvec(svd.Vt, rates[runs])
            row[runs] = row_norms(np.where(svd.s > 0.0, along, 0.0))
        return (self.sigma_min, self.sigma_max, self.damping, self.det_sign, twist, row)

    def solve(self, V: np.ndarray) -> np.ndarray:
        """``J⁺ V`` (N, n) for twists ``V`` (6, N); a run with a non-finite result is flagged
        in :attr:`failures`. On the cheap route from the factors (:meth:`_apply`), unless J⁺
        has been formed."""
        V = np.asarray(V, dtype=float)
        if self._J_plus is None:
            x = self._apply(V.T)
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
        (``ResolvedInverse.project``): ``Jᵀ M⁻¹ J z`` on the cheap route, ``V_r V_rᵀ z`` from the
        SVD's factors."""
        moved = stack_matvec(self.J, z)
        out = z - (self._apply(moved) if self._J_plus is None else stack_matvec(self.J_plus, moved))
        if self._svd is not None:
            runs, Vr = self._svd_runs, self._svd.Vt
            zr = z[runs]
            out[runs] = zr - stack_matvec(Vr.transpose(0, 2, 1), stack_matvec(Vr, zr))
        return out
