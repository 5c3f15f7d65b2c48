"""qfb_drake.core.stack_linalg alone: the compiled kernels against numpy's LAPACK on stacks of
matrices of every conditioning and scale, with tolerances of backward-stable methods (an
eigenvalue of M off by a few ε‖M‖, a solve by a few κ ε), and each run's numbers independent of
the stack around it."""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake.core import stack_linalg as sl
from test_inverse import with_singular_values

EPS = np.finfo(float).eps


def _stack(rng, n, count=200):
    """J's with σ_min/σ_max from 1 to 1e-10, scales 1e-100 to 1e100, repeated σ's (all equal:
    J Jᵀ a multiple of I already diagonal; two equal at the bottom) and sparse J's."""
    J = [with_singular_values(rng, 10 ** rng.uniform(-100, 100) * np.geomspace(1.0, 10 ** rng.uniform(-10, 0), 6), n)
         for _ in range(count)]
    J += [with_singular_values(rng, np.ones(6), n), with_singular_values(rng, [1, 0.7, 0.5, 0.3, 0.1, 0.1], n),
          np.eye(6, n), 3.0 * np.eye(6, n)[::-1], np.diag(np.arange(1.0, 7.0)) @ np.eye(6, n)]
    return np.array(J)


@pytest.mark.parametrize("n", [6, 7, 12])
def test_gram_extremes_are_the_extreme_eigenvalues_of_j_jt(n):
    """M = J Jᵀ to rounding, and its smallest and largest eigenvalues within 20 ε λ_max of
    ``eigvalsh``'s (both backward stable: each is off by a few ε‖M‖ from the exact ones)."""
    rng = np.random.default_rng(n)
    J = _stack(rng, n)
    M, low, high = sl.gram_extremes(J)
    want_M = J @ J.transpose(0, 2, 1)
    eig = np.linalg.eigvalsh(want_M)
    scale = eig[:, -1]
    np.testing.assert_array_less(np.abs(M - want_M).max(axis=(1, 2)), 4 * n * EPS * scale)
    np.testing.assert_array_less(np.abs(low - eig[:, 0]), 20 * EPS * scale)
    np.testing.assert_array_less(np.abs(high - eig[:, -1]), 20 * EPS * scale)
    assert np.isfinite(low).all()  # every one reduced within JACOBI_SWEEPS
    # each run's numbers are those of the run alone, bit for bit, whatever the stack
    for j in (0, 17, len(J) - 1):
        alone = sl.gram_extremes(J[j:j + 1])
        assert (alone[1][0], alone[2][0]) == (low[j], high[j])
        np.testing.assert_array_equal(alone[0][0], M[j])


def test_gram_extremes_of_zero_non_finite_and_overflowing_stacks():
    """A zero J: 0 and 0; a NaN or inf entry, or a J whose J Jᵀ overflows: NaN eigenvalues
    (BatchInverse then sends the run to the SVD); the finite runs beside them unchanged."""
    rng = np.random.default_rng(3)
    good = with_singular_values(rng, np.geomspace(1.0, 0.1, 6), 6)
    nan, inf = good.copy(), good.copy()
    nan[2, 3], inf[0, 0] = np.nan, np.inf
    J = np.array([good, np.zeros((6, 6)), nan, inf, 1e160 * good, good])
    M, low, high = sl.gram_extremes(J)
    assert (low[1], high[1]) == (0.0, 0.0)
    assert np.isnan(low[2:5]).all() and np.isnan(high[2:5]).all()
    assert (low[0], high[0]) == (low[5], high[5])
    eig = np.linalg.eigvalsh(good @ good.T)
    assert abs(low[0] - eig[0]) < 20 * EPS * eig[-1] and abs(high[0] - eig[-1]) < 20 * EPS * eig[-1]


def test_lu_solves_and_signs_det_as_lapack():
    """x of J x = b within 20 κ ε ‖x‖ of ``np.linalg.solve``'s (both partial pivoting, backward
    stable), sign det J equal to ``slogdet``'s; a J needing row swaps (zero leading pivots);
    an exactly singular J has sign 0, a NaN one NaN."""
    rng = np.random.default_rng(4)
    J = _stack(rng, 6)
    swaps = np.eye(6)[[3, 0, 5, 1, 4, 2]] * np.arange(1.0, 7.0)  # every leading pivot 0
    J = np.concatenate((J, swaps[None], -swaps[None]))
    b = rng.normal(size=(len(J), 6))
    LU, order, sign = sl.lu_factor(J)
    x = sl.lu_solve(LU, order, b)
    want = np.linalg.solve(J, b[:, :, None])[:, :, 0]
    kappa = np.linalg.cond(J)
    np.testing.assert_array_less(np.abs(x - want).max(axis=1), 20 * kappa * EPS * np.abs(want).max(axis=1))
    np.testing.assert_array_equal(sign, np.linalg.slogdet(J)[0])
    singular, nan = np.diag([1.0, 1.0, 0.0, 1.0, 1.0, 1.0]), np.full((6, 6), np.nan)
    s = sl.lu_factor(np.array([singular, nan]))[2]
    assert s[0] == 0.0 and np.isnan(s[1])


def test_cholesky_and_triangular_solves_as_numpy():
    """L with M = L Lᵀ as ``np.linalg.cholesky``, J⁺ b from it as ``np.linalg.pinv``, and
    L⁻¹ B, L⁻ᵀ B as ``np.linalg.solve``
    (forward and back substitution are backward stable: within 20 κ(L) ε ‖X‖, κ(L) = √κ(M)); a matrix that is
    not positive definite gets NaN."""
    rng = np.random.default_rng(5)
    J = np.array([with_singular_values(rng, np.geomspace(1.0, 10 ** rng.uniform(-4, 0), 6), 7) for _ in range(100)])
    M = J @ J.transpose(0, 2, 1)
    L = sl.cholesky_factor(M)  # Cholesky is backward stable: L within ~κ(M) ε
    want_L = np.linalg.cholesky(M)
    kappa = np.linalg.cond(M)
    np.testing.assert_array_less(np.abs(L - want_L).max(axis=(1, 2)), 20 * kappa * EPS * np.abs(want_L).max(axis=(1, 2)))
    B = rng.normal(size=(100, 6, 7))
    k_L = np.sqrt(kappa)
    for got, want in ((sl.lower_solve(L, B), np.linalg.solve(L, B)),  # the same L: only the solve differs
                      (sl.upper_solve(L, B), np.linalg.solve(L.transpose(0, 2, 1), B))):
        np.testing.assert_array_less(np.abs(got - want).max(axis=(1, 2)), 20 * k_L * EPS * np.abs(want).max(axis=(1, 2)))
    assert np.isnan(sl.cholesky_factor(-np.eye(6)[None])).any()
    # J⁺ b = Jᵀ (L Lᵀ)⁻¹ b: the Moore–Penrose solution (pinv's SVD), within 50 κ(M) ε ‖x‖
    b = rng.normal(size=(100, 6))
    x = sl.gram_solve(J, L, b)
    want = (np.linalg.pinv(J) @ b[:, :, None])[:, :, 0]
    np.testing.assert_array_less(np.abs(x - want).max(axis=1), 50 * kappa * EPS * np.abs(want).max(axis=1))


def test_stack_matvec_and_row_norms_as_numpy_and_independent_of_the_stack():
    """A[r] x[r] and ‖x[r]‖ within k ε of numpy's (matmul, norm), on C-ordered and transposed
    (strided) inputs; each run's numbers the same bit for bit when it is alone."""
    rng = np.random.default_rng(6)
    A, x = rng.normal(size=(50, 6, 7)), rng.normal(size=(50, 7))
    for a in (A, A.transpose(0, 2, 1)[:, :, :6].copy().transpose(0, 2, 1), np.swapaxes(A.transpose(0, 2, 1), 1, 2)):
        got = sl.stack_matvec(a, x[:, :a.shape[2]])
        want = (a @ x[:, :a.shape[2], None])[:, :, 0]
        bound = 8 * EPS * (np.abs(a) @ np.abs(x[:, :a.shape[2], None]))[:, :, 0]
        assert (np.abs(got - want) <= bound).all()
        assert sl.stack_matvec(a[7:8], x[7:8, :a.shape[2]]).tolist() == got[7:8].tolist()
    norms = sl.row_norms(x)
    np.testing.assert_allclose(norms, np.linalg.norm(x, axis=1), rtol=8 * EPS, atol=0)
    assert sl.row_norms(x[3:4]).tolist() == norms[3:4].tolist()
