"""Compiled linear algebra on stacks of small matrices, one matrix per run of a batch.

numpy's ``linalg`` loops over a stack in C, but pays LAPACK's general-purpose set-up for every
6 × 6 matrix (``eigvalsh`` of a 6 × 6 costs ~18 000 instructions, ``solve`` ~6 000; callgrind,
2026-12-18), which made them two thirds of a batch tick. These kernels do the same
factorisations with loops compiled by numba, for the cheap route of
:class:`qfb_drake.core.batch_inverse.BatchInverse`:

* :func:`gram_extremes`: ``M = J Jᵀ`` and its smallest and largest eigenvalues (σ_min², σ_max²),
  by cyclic Jacobi sweeps (Golub & Van Loan, *Matrix Computations*, 4th ed., §8.5) run on all
  matrices of the stack at once, runs innermost, so the compiled loops vectorise; on M scaled
  by a power of two (exact) so no square overflows;
* :func:`lu_factor` / :func:`lu_solve`: Gaussian elimination with partial pivoting (LAPACK's
  ``dgetf2`` pivoting: the largest magnitude in the column, the first of equals), its
  ``sign det J`` read off the pivots and the row swaps;
* :func:`cholesky_factor`, :func:`gram_solve`, :func:`lower_solve`, :func:`upper_solve`:
  ``M = L Lᵀ``, J⁺ b = Jᵀ M⁻¹ b of a 6 × n J (n > 6) from it, and the two triangular solves
  for J⁺ itself and the row space L⁻¹ J;
* :func:`stack_matvec`, :func:`row_norms`: ``A[r] x[r]`` and ‖x[r]‖ of every run.

All are backward stable as LAPACK's are; tests/test_stack_linalg.py checks them against numpy.
Each matrix is done in a fixed order of its own operations (the Jacobi sweeps run the runs side
by side, each until it is reduced), so a run's numbers do not depend on the other runs of the
stack nor on N. A non-finite matrix, or one not reduced within
:data:`JACOBI_SWEEPS` sweeps, gets NaN eigenvalues (so :class:`BatchInverse` sends it to the
SVD); nothing raises, a division by zero gives inf or NaN (numba's numpy error model).
Compiled on first use (~4 s) and cached beside this file (numba ``cache=True``; ~0.25 s to
load in a later process).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Jacobi sweeps allowed (:func:`gram_extremes`); a run not reduced by then gets NaN.
JACOBI_SWEEPS = 12
#: ‖off-diagonal‖_F at which a Jacobi-reduced matrix (scaled to entries ≤ 1) counts as diagonal:
#: its eigenvalues are then its diagonal to within this (Weyl), ~ε of its largest.
JACOBI_OFF = 2.0 ** -53

_compiled = njit(cache=True, nogil=True, error_model="numpy")


@_compiled
def _rotate(A, p, q, c, s):
    """One Jacobi rotation in the (p, q) plane (p < q) of every run: A (k, k, N) symmetric, of
    which only the lower triangle is read and written, runs innermost (so the loops over runs
    vectorise); A_qp ← 0 and A keeps its eigenvalues."""
    k, _, N = A.shape
    for r in range(N):
        apq = A[q, p, r]
        diff = A[q, q, r] - A[p, p, r]
        den = abs(diff) + math.sqrt(diff * diff + 4.0 * apq * apq)
        num = 2.0 * apq if diff >= 0.0 else -2.0 * apq
        t = num / den if den > 0.0 else 0.0  # tan of the rotation, |t| ≤ 1
        cos = 1.0 / math.sqrt(1.0 + t * t)
        c[r] = cos
        s[r] = t * cos
        A[p, p, r] -= t * apq
        A[q, q, r] += t * apq
        A[q, p, r] = 0.0
    for m in range(k):  # only the lower triangle is kept up to date
        if m == p or m == q:
            continue
        Amp, Amq = A[max(m, p), min(m, p)], A[max(m, q), min(m, q)]
        for r in range(N):
            x = c[r] * Amp[r] - s[r] * Amq[r]
            y = s[r] * Amp[r] + c[r] * Amq[r]
            Amp[r] = x
            Amq[r] = y


@_compiled
def _extremes(A, low, high):
    """Cyclic Jacobi sweeps on every symmetric A (k, k, N): a run's smallest and largest diagonal
    entries go into low, high at the first check where its ‖off-diagonal‖_F ≤ :data:`JACOBI_OFF`
    (they are then its extreme eigenvalues to within that: Weyl), so its numbers do not depend
    on how many sweeps the other runs of the stack need. NaN for a run not reduced within
    :data:`JACOBI_SWEEPS` sweeps, or with a NaN entry. The runs already reduced leave the
    sweeps (A is overwritten only until then)."""
    k, _, N = A.shape
    c, s = np.empty(N), np.empty(N)
    low[:] = math.nan
    high[:] = math.nan
    runs = np.arange(N)  # the runs still being swept, as columns of A
    for sweep in range(JACOBI_SWEEPS):
        for p in range(k - 1):
            for q in range(p + 1, k):
                _rotate(A, p, q, c, s)
        if sweep < 3:  # quadratic convergence: a 6 × 6 needs 5 to 8 sweeps
            continue
        still = 0
        reduced = np.zeros(runs.shape[0], dtype=np.bool_)
        for col in range(runs.shape[0]):
            off = 0.0
            for i in range(k):
                for j in range(i):
                    off += A[i, j, col] * A[i, j, col]
            if 2.0 * off <= JACOBI_OFF * JACOBI_OFF:
                lo = hi = A[0, 0, col]
                for i in range(1, k):
                    lo = min(lo, A[i, i, col])
                    hi = max(hi, A[i, i, col])
                low[runs[col]], high[runs[col]] = lo, hi
                reduced[col] = True
            else:
                still += 1
        if still == 0:
            break
        if still < runs.shape[0]:  # sweep on only the open runs from now on
            B = np.empty((k, k, still))
            open_runs = np.empty(still, dtype=np.int64)
            kept = 0
            for col in range(runs.shape[0]):
                if not reduced[col]:
                    for i in range(k):
                        for j in range(i + 1):
                            B[i, j, kept] = A[i, j, col]
                    open_runs[kept] = runs[col]
                    kept += 1
            A, runs = B, open_runs


@_compiled
def gram_extremes(J):
    """``M = J Jᵀ`` (N, m, m) of a stack J (N, m, n), and M's smallest and largest eigenvalues
    (two (N,) arrays; NaN for a non-finite M or one the sweeps did not reduce)."""
    N, m, n = J.shape
    M = np.empty((N, m, m))
    A = np.empty((m, m, N))  # M scaled by 2⁻ᵉ (exact), runs innermost
    scale = np.ones(N)  # 2⁻ᵉ, a power of two: the products below are exact
    for r in range(N):
        biggest = 0.0
        for i in range(m):
            for j in range(i + 1):
                total = 0.0
                for col in range(n):
                    total += J[r, i, col] * J[r, j, col]
                M[r, i, j] = total
                M[r, j, i] = total
                biggest = max(biggest, abs(total))
        if not math.isfinite(biggest):
            scale[r] = math.nan  # NaN in A: never counts as reduced
        elif biggest > 0.0:  # entries of A in [−1, 1], the largest ≥ 1/2
            scale[r] = math.ldexp(1.0, -math.frexp(biggest)[1])
        for i in range(m):  # the lower triangle: all the sweeps read
            for j in range(i + 1):
                A[i, j, r] = M[r, i, j] * scale[r]
    low, high = np.empty(N), np.empty(N)
    _extremes(A, low, high)
    for r in range(N):
        low[r] /= scale[r]
        high[r] /= scale[r]
    return M, low, high


@_compiled
def lu_factor(J):
    """P J = L U of every square J (N, k, k) by partial pivoting: (LU packed (N, k, k), row
    order (N, k) of int, sign det J (N,): 0.0 where a pivot is exactly zero or NaN)."""
    N, k, _ = J.shape
    LU = J.copy()
    order = np.empty((N, k), dtype=np.int64)
    sign = np.empty(N)
    for r in range(N):
        for i in range(k):
            order[r, i] = i
        s = 1.0
        for c in range(k):
            p = c
            big = abs(LU[r, c, c])
            for i in range(c + 1, k):
                if abs(LU[r, i, c]) > big:
                    big = abs(LU[r, i, c])
                    p = i
            if p != c:
                for j in range(k):
                    LU[r, c, j], LU[r, p, j] = LU[r, p, j], LU[r, c, j]
                order[r, c], order[r, p] = order[r, p], order[r, c]
                s = -s
            pivot = LU[r, c, c]
            if pivot == 0.0 or pivot != pivot:  # J singular, or NaN: nothing to eliminate
                s = 0.0 if pivot == 0.0 else math.nan
                continue
            if pivot < 0.0:
                s = -s
            for i in range(c + 1, k):
                f = LU[r, i, c] / pivot
                LU[r, i, c] = f
                for j in range(c + 1, k):
                    LU[r, i, j] -= f * LU[r, c, j]
        sign[r] = 0.0 if s == 0.0 else (1.0 if s > 0.0 else (-1.0 if s < 0.0 else math.nan))
    return LU, order, sign


@_compiled
def lu_solve(LU, order, b):
    """x with J x = b for every run, from :func:`lu_factor`'s (LU, order); b (N, k). The runs
    innermost, so the runs' chains of dependent operations overlap."""
    N, k, _ = LU.shape
    x = np.empty((k, N))
    inverse = _reciprocal_diagonal(LU)  # 1/pivot
    for i in range(k):
        for r in range(N):
            s = b[r, order[r, i]]
            for j in range(i):
                s -= LU[r, i, j] * x[j, r]
            x[i, r] = s
    for i in range(k - 1, -1, -1):
        for r in range(N):
            s = x[i, r]
            for j in range(i + 1, k):
                s -= LU[r, i, j] * x[j, r]
            x[i, r] = s * inverse[i, r]
    return x.T.copy()


@_compiled
def cholesky_factor(M):
    """Lower L with M = L Lᵀ of every symmetric positive definite M (N, k, k); NaN entries
    where M is not positive definite."""
    N, k, _ = M.shape
    L = np.zeros((N, k, k))
    for r in range(N):
        for j in range(k):
            s = M[r, j, j]
            for c in range(j):
                s -= L[r, j, c] * L[r, j, c]
            diag = math.sqrt(s) if s > 0.0 else math.nan
            L[r, j, j] = diag
            for i in range(j + 1, k):
                s = M[r, i, j]
                for c in range(j):
                    s -= L[r, i, c] * L[r, j, c]
                L[r, i, j] = s / diag
    return L


@_compiled
def _reciprocal_diagonal(L):
    """1/L_ii (k, N) of every run (L triangular, or LU's packed factors: U's pivots):
    independent divisions, formed before the substitutions so they stay off the substitutions'
    chains of dependent operations."""
    N, k, _ = L.shape
    out = np.empty((k, N))
    for i in range(k):
        for r in range(N):
            out[i, r] = 1.0 / L[r, i, i]
    return out


@_compiled
def lower_solve(L, B):
    """``L⁻¹ B`` for every run: L (N, k, k) lower triangular, B (N, k, p). The runs innermost,
    so the runs' chains of dependent operations overlap."""
    N, k, p = B.shape
    inverse = _reciprocal_diagonal(L)
    X = np.empty((N, k, p))
    for c in range(p):
        for i in range(k):
            for r in range(N):
                s = B[r, i, c]
                for j in range(i):
                    s -= L[r, i, j] * X[r, j, c]
                X[r, i, c] = s * inverse[i, r]
    return X


@_compiled
def upper_solve(L, B):
    """``L⁻ᵀ B`` for every run: L (N, k, k) lower triangular, B (N, k, p); as :func:`lower_solve`."""
    N, k, p = B.shape
    inverse = _reciprocal_diagonal(L)
    X = np.empty((N, k, p))
    for c in range(p):
        for i in range(k - 1, -1, -1):
            for r in range(N):
                s = B[r, i, c]
                for j in range(i + 1, k):
                    s -= L[r, j, i] * X[r, j, c]
                X[r, i, c] = s * inverse[i, r]
    return X


@_compiled
def gram_solve(J, L, b):
    """``Jᵀ (L Lᵀ)⁻¹ b`` for every run — J⁺ b for J (N, k, n) with ``J Jᵀ = L Lᵀ`` — from the
    Cholesky factor L (N, k, k) and b (N, k): (N, n), by the two triangular solves and Jᵀ."""
    N, k, _ = J.shape
    y = upper_solve(L, lower_solve(L, b.reshape((N, k, 1))))
    return stack_matvec(J.transpose(0, 2, 1), y[:, :, 0])


@_compiled
def stack_matvec(A, x):
    """``A[r] @ x[r]`` for every run r: A (N, m, k), x (N, k) → (N, m), summed over k in order
    0, 1, …, so each run's numbers do not depend on the other runs of the stack nor on N (a
    reduction of einsum or matmul may group the terms differently)."""
    N, m, k = A.shape
    out = np.empty((N, m))
    for r in range(N):
        for i in range(m):
            total = A[r, i, 0] * x[r, 0]
            for j in range(1, k):
                total += A[r, i, j] * x[r, j]
            out[r, i] = total
    return out


@_compiled
def row_norms(x):
    """‖x[r]‖ of every row of x (N, k), summed in order (as :func:`stack_matvec`)."""
    N, k = x.shape
    out = np.empty(N)
    for r in range(N):
        total = x[r, 0] * x[r, 0]
        for j in range(1, k):
            total += x[r, j] * x[r, j]
        out[r] = math.sqrt(total)
    return out
