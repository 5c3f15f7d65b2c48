"""qfb_drake.core.inverse alone: J⁺ exact and damped against their closed forms, the damping law,
the singularity checks (at a tick and between ticks), and the null-space terms."""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake.core.errors import NonFiniteSignalError, SingularJacobianError
from qfb_drake.run.health import JacobianTick, singularity_between_ticks
from qfb_drake.core.inverse import NONFINITE_JACOBIAN, TELEMETRY, InverseSettings, JointRanges, ResolvedInverse, crossed_singularity, damping, joint_centring_gradient, solve_resolved

EXACT = InverseSettings()


def with_singular_values(rng, values, n=6):
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    S = np.zeros((6, n))
    S[:, :6] = np.diag(values)
    return U @ S @ V.T


@pytest.mark.parametrize("n", [6, 7, 12])
def test_exact_inverse_is_the_inverse_or_the_moore_penrose_inverse(n):
    rng = np.random.default_rng(n)
    for _ in range(30):
        J = rng.normal(size=(6, n))
        inverse = ResolvedInverse(J, EXACT)
        reference = np.linalg.inv(J) if n == 6 else J.T @ np.linalg.inv(J @ J.T)
        np.testing.assert_allclose(inverse.J_plus, reference, rtol=0, atol=1e-10 * np.abs(reference).max())
        V = rng.normal(size=6)
        np.testing.assert_allclose(J @ inverse.solve(V), V, rtol=0, atol=1e-10)
        s = np.linalg.svd(J, compute_uv=False)
        assert inverse.sigma_min == pytest.approx(s[-1], rel=1e-12)
        assert inverse.sigma_max == pytest.approx(s[0], rel=1e-12)
        assert inverse.damping == 0.0
        assert inverse.det_sign == (np.sign(np.linalg.det(J)) if n == 6 else 0.0)


def test_damping_is_maciejewski_klein():
    eps, lam = 0.05, 0.1
    assert damping(0.05, eps, lam) == 0.0 and damping(0.3, eps, lam) == 0.0
    assert damping(0.0, eps, lam) == pytest.approx(lam ** 2)
    assert damping(0.025, eps, lam) == pytest.approx((1 - 0.25) * lam ** 2)
    # continuous at σ_min = ε, monotone below
    values = [damping(s, eps, lam) for s in np.linspace(0.0, eps, 50)]
    assert all(a >= b for a, b in zip(values, values[1:]))


@pytest.mark.parametrize("n", [6, 7])
def test_damped_inverse_is_the_damped_least_squares_closed_form(n):
    rng = np.random.default_rng(40 + n)
    settings = InverseSettings(damped=True, damping_threshold=0.05, damping_max=0.1)
    for sigma_min in (1e-9, 0.01, 0.04, 0.2):
        J = with_singular_values(rng, [2.0, 1.5, 1.0, 0.7, 0.3, sigma_min], n)
        inverse = ResolvedInverse(J, settings)  # never raises, even at σ_min = 1e-9
        lam2 = damping(sigma_min, 0.05, 0.1)
        assert inverse.damping == pytest.approx(lam2, rel=1e-9, abs=1e-15)
        reference = J.T @ np.linalg.inv(J @ J.T + lam2 * np.eye(6))
        np.testing.assert_allclose(inverse.J_plus, reference, rtol=0, atol=1e-8 * np.abs(reference).max())
        # Each singular direction scaled by σ²/(σ² + λ²): the task error the damping costs.
        V = rng.normal(size=6)
        U, s, _ = np.linalg.svd(J, full_matrices=False)
        achieved = U.T @ (J @ inverse.solve(V))
        np.testing.assert_allclose(achieved, (s * s / (s * s + lam2)) * (U.T @ V), rtol=0, atol=1e-8)
    # Away from singularities the damped inverse is the exact one.
    J = with_singular_values(rng, [2.0, 1.5, 1.0, 0.7, 0.3, 0.2], n)
    np.testing.assert_array_equal(ResolvedInverse(J, settings).J_plus, ResolvedInverse(J, EXACT).J_plus)


def test_exact_inverse_stops_at_a_singularity_and_on_non_finite_input():
    rng = np.random.default_rng(3)
    J = with_singular_values(rng, [1.0, 0.8, 0.5, 0.3, 0.1, 5e-7])
    with pytest.raises(SingularJacobianError, match="sigma_min/sigma_max"):
        ResolvedInverse(J, EXACT)
    ResolvedInverse(with_singular_values(rng, [1.0, 0.8, 0.5, 0.3, 0.1, 2e-6]), EXACT)  # above 1e-6
    with pytest.raises(SingularJacobianError):
        ResolvedInverse(np.zeros((6, 6)), EXACT)
    J_nan = np.eye(6)
    J_nan[2, 3] = np.nan
    with pytest.raises(NonFiniteSignalError):
        ResolvedInverse(J_nan, EXACT)
    with pytest.raises(NonFiniteSignalError):
        solve_resolved(np.eye(6), [np.nan, 0, 0, 0, 0, 0], EXACT)


def test_a_singularity_between_two_ticks_flips_the_sign_of_det_j():
    """A wrist-like singularity passed between ticks: σ_min is large at both ticks, det J has
    changed sign. (J(s) = diag(1, 1, 1, 1, 1, s) passes s = 0 between s = ±0.3.)"""
    before = ResolvedInverse(np.diag([1, 1, 1, 1, 1, 0.3]), EXACT)
    after = ResolvedInverse(np.diag([1, 1, 1, 1, 1, -0.3]), EXACT)
    assert before.sigma_ratio == after.sigma_ratio == pytest.approx(0.3)
    assert crossed_singularity(before.det_sign, after.det_sign)
    assert not crossed_singularity(before.det_sign, before.det_sign)
    assert not crossed_singularity(0.0, after.det_sign)  # no previous tick


def test_crossing_test_is_element_wise_and_the_health_record_uses_it():
    """One det-sign formula: on arrays element by element (a batch of ticks), and the health
    record's det test is it, masked by the conditioning at both ticks."""
    before = np.array([1.0, -1.0, 1.0, 0.0, np.nan, 2.5])
    now = np.array([-1.0, -1.0, 1.0, 1.0, -1.0, -1e-3])
    expected = [True, False, False, False, False, True]
    assert crossed_singularity(before, now).tolist() == expected
    assert [bool(crossed_singularity(a, b)) for a, b in zip(before, now)] == expected
    tick = lambda det, s_min: JacobianTick(det, s_min, np.ones_like(det), np.ones_like(det))  # noqa: E731
    well = np.full(6, 0.5)
    flagged = singularity_between_ticks(tick(before, well), tick(now, well), 0.1).det_sign_change
    assert flagged.tolist() == expected
    poor = well.copy()
    poor[0] = 0.05  # σ ratio below the threshold at one tick: not a step over
    flagged = singularity_between_ticks(tick(before, poor), tick(now, well), 0.1).det_sign_change
    assert flagged.tolist() == [False] + expected[1:]


@pytest.mark.parametrize("n", [6, 7])
def test_telemetry_against_a_jacobian_built_from_its_svd(n):
    """σ, sign det J, ‖J θ̇‖ and the row-space speed ‖Wᵀ θ̇‖ for J = U Σ Wᵀ built with known
    factors: the row-space speed is ‖θ̇‖ for n = 6 and leaves out the null direction (W's last
    column) for n = 7; the damped inverse reports the same J numbers and its λ²."""
    rng = np.random.default_rng(10 + n)
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    W, _ = np.linalg.qr(rng.normal(size=(n, n)))
    values = np.array([2.0, 1.5, 1.0, 0.5, 0.2, 0.01])
    S = np.zeros((6, n))
    S[:, :6] = np.diag(values)
    J = U @ S @ W.T
    v = rng.normal(size=n)
    null = W[:, 6:] @ (W[:, 6:].T @ v)  # the self-motion part of v (0 for n = 6)
    for settings in (EXACT, InverseSettings(damped=True)):
        tel = dict(zip(TELEMETRY, ResolvedInverse(J, settings).telemetry(v)))
        assert tel["sigma_min"] == pytest.approx(0.01, rel=1e-9)
        assert tel["sigma_max"] == pytest.approx(2.0, rel=1e-12)
        # λ² = (1 − (σ_min/ε)²) λ_max² with ε = λ_max = 0.05 (the defaults), σ_min = 0.01
        assert tel["damping"] == (pytest.approx(0.96 * 0.05**2, rel=1e-9) if settings.damped else 0.0)
        assert tel["det_sign"] == (np.sign(np.linalg.det(U) * np.linalg.det(W)) if n == 6 else 0.0)
        assert tel["twist_norm"] == pytest.approx(np.linalg.norm(J @ v), rel=1e-12)
        # κ = 200: the row-space speed through Σ⁻¹ carries ~κ ε relative rounding
        assert tel["row_space_speed"] == pytest.approx(np.linalg.norm(v - null), rel=1e-12)


def test_null_space_projector_and_joint_centring_gradient():
    rng = np.random.default_rng(77)
    J = rng.normal(size=(6, 7))
    inverse = ResolvedInverse(J, EXACT)
    z = rng.normal(size=7)
    np.testing.assert_allclose(J @ inverse.project(z), np.zeros(6), atol=1e-12)  # hand unmoved
    np.testing.assert_allclose(inverse.project(inverse.project(z)), inverse.project(z), atol=1e-12)
    lower = np.array([-2.0, -1.0, -3.0, -np.inf, -1.5, -2.0, -0.5])
    upper = np.array([2.0, 2.0, 1.0, np.inf, 1.5, 2.5, 0.5])
    ranges = JointRanges(lower, upper)
    q = rng.uniform(-1, 1, size=7)

    def H(q):
        b = ranges.bounded
        return -np.sum(((q[b] - 0.5 * (lower[b] + upper[b])) / (upper[b] - lower[b])) ** 2) / (2 * 7)

    h = 1e-6
    numeric = np.array([(H(q + h * e) - H(q - h * e)) / (2 * h) for e in np.eye(7)])
    np.testing.assert_allclose(joint_centring_gradient(q, ranges), numeric, rtol=0, atol=1e-9)
    assert joint_centring_gradient(q, ranges)[3] == 0.0  # a continuous joint has no range


def test_settings_are_checked():
    with pytest.raises(ValueError, match="singular_tolerance"):
        InverseSettings(singular_tolerance=1.5)
    with pytest.raises(ValueError, match="damping_max"):
        InverseSettings(damping_max=-1.0)


def _stack_of_conditionings(rng, n, ratios, scale=1.0):
    """J's whose σ_min/σ_max are ``ratios`` (σ_max = ``scale``), singular values spread between."""
    return np.array([with_singular_values(rng, scale * np.geomspace(1.0, r, 6), n) for r in ratios])


def _compare_with_one_run_inverses(J, settings, rng, exact_ratios=()):
    """Every run of a BatchInverse of the stack J against a ResolvedInverse of its J alone: σ's,
    σ ratio, λ², sign det J, J⁺, J⁺V (before and after J⁺ is formed), N z, the telemetry, the
    row space's projector and the failures. Tolerances: the SVD route is the same LAPACK SVD
    (σ's to 1e-14, products of its factors to ~κ ε); the cheap route loses ≲ κ² ε (κ =
    σ_max/σ_min ≤ 100 there). Returns the batch inverse."""
    from qfb_drake.core.batch_inverse import BatchInverse

    batch = BatchInverse(J, settings, exact_ratios)
    n = J.shape[2]
    V = rng.normal(size=(6, len(J)))
    z = rng.normal(size=(len(J), n))
    rates = rng.normal(size=(len(J), n))
    x = batch.solve(V)
    projected, telemetry, R = batch.project(z), batch.telemetry(rates), batch.row_space
    x_again = batch.solve(V)  # J⁺ formed by now: the other branch of solve
    eps = np.finfo(float).eps
    svd_runs = set(batch._svd_runs.tolist())
    for j in range(len(J)):
        try:
            one = ResolvedInverse(J[j], settings)
        except (SingularJacobianError, NonFiniteSignalError) as e:
            assert batch.failures.get(j) == str(e), j
            continue
        kappa = min(one.sigma_max / one.sigma_min if one.sigma_min > 0 else np.inf, 1e8)
        cheap = j not in svd_runs
        tol = 50 * (kappa ** 2 if cheap else kappa) * eps
        sigma_tol = tol if cheap else 1e-14
        for name, got, want in (("sigma_min", batch.sigma_min[j], one.sigma_min),
                                ("sigma_max", batch.sigma_max[j], one.sigma_max),
                                ("sigma_ratio", batch.sigma_ratio[j], one.sigma_ratio),
                                ("damping", batch.damping[j], one.damping), ("det", batch.det_sign[j], one.det_sign)):
            assert got == pytest.approx(want, rel=sigma_tol, abs=1e-300), (j, name)
        if j in batch.failures:  # a non-finite command: ResolvedInverse.solve raises the same
            with pytest.raises(NonFiniteSignalError) as e:
                one.solve(V[:, j])
            assert batch.failures[j] == str(e.value), j
            continue
        scale = lambda a: tol * max(np.abs(a).max(), 1e-300)  # noqa: E731
        want = one.solve(V[:, j])
        np.testing.assert_allclose(x[j], want, rtol=0, atol=scale(want), err_msg=str(j))
        np.testing.assert_allclose(x_again[j], want, rtol=0, atol=scale(want), err_msg=str(j))
        np.testing.assert_allclose(batch.J_plus[j], one.J_plus, rtol=0, atol=scale(one.J_plus), err_msg=str(j))
        np.testing.assert_allclose(projected[j], one.project(z[j]), rtol=0, atol=scale(z[j]), err_msg=str(j))
        np.testing.assert_allclose([t[j] for t in telemetry], one.telemetry(rates[j]), rtol=tol, atol=1e-300,
                                   err_msg=str(j))
        # the row space: orthonormal rows whose projector is the SVD's
        np.testing.assert_allclose(R[j] @ R[j].T, np.eye(6), rtol=0, atol=tol + 1e-14)
        np.testing.assert_allclose(R[j].T @ R[j], one.row_space.T @ one.row_space, rtol=0, atol=tol + 1e-14)
    return batch


@pytest.mark.filterwarnings("ignore:overflow encountered")  # the 1e155 and 1e-155 J's, on purpose
@pytest.mark.parametrize("damped", [False, True])
@pytest.mark.parametrize("n", [6, 7, 12])
def test_batch_inverse_equals_one_run_inverses_on_both_routes(n, damped):
    """BatchInverse takes J Jᵀ for well-conditioned J's and the SVD for the others (near
    FACTOR_GUARD, the damping threshold ε, the exact inverse's tolerance or a health threshold
    in ``exact_ratios``; a zero, non-finite or overflowing J): every run's numbers and failure
    must be those of a ResolvedInverse of that J alone (:func:`_compare_with_one_run_inverses`)."""
    from qfb_drake.core.batch_inverse import FACTOR_GUARD

    rng = np.random.default_rng(10 * n + damped)
    settings = InverseSettings(damped=damped, singular_tolerance=2e-3, damping_threshold=0.05, damping_max=0.05)
    ratios = [0.9, 0.3, 0.05, 1.0001 * FACTOR_GUARD, 0.9999 * FACTOR_GUARD, 3e-3, 2.0001e-3, 1.9999e-3, 1e-5]
    health = 0.6  # a health record's σ-ratio threshold: within 1e-6 of it the SVD decides
    J = np.concatenate((
        _stack_of_conditionings(rng, n, ratios),
        # damping threshold ε straddled: σ_min just above and just below 0.05 above the guard
        _stack_of_conditionings(rng, n, [0.05 * 1.0000001, 0.05 * 0.9999999, 0.2]),
        _stack_of_conditionings(rng, n, [health * (1 + 1e-7), health * (1 - 1e-7), health * (1 + 1e-4)]),
        np.zeros((1, 6, n)), np.full((1, 6, n), np.nan),
        _stack_of_conditionings(rng, n, [0.5], scale=1e155),   # J Jᵀ overflows: the SVD
        _stack_of_conditionings(rng, n, [0.5], scale=1e-155)))  # ‖J⁺V‖² overflows: a failure
    batch = _compare_with_one_run_inverses(J, settings, rng, exact_ratios=(health,))
    # the routes really differ: the cheap one for the well-conditioned undamped runs only
    svd_runs = set(batch._svd_runs.tolist())
    cheap = set(range(len(J))) - svd_runs
    assert {0, 1, 11, 14} <= cheap and {4, 5, 6, 7, 8, 12, 13, 15, 16, 17} <= svd_runs
    assert all((j in cheap) != damped for j in (2, 3, 9, 10))  # σ_min at or below ε: the SVD when damped
    assert (len(J) - 1 in batch.failures) != damped  # exact: ‖J⁺V‖² overflows; damped: λ keeps it small
    # a stack of well-conditioned runs alone: the cheap route with no SVD at all
    alone = _compare_with_one_run_inverses(J[[0, 1, 11]], settings, rng)
    assert alone._svd is None


def test_sign_of_det_j_is_lapacks_on_every_route():
    """BatchInverse reads sign det J off its LU of J: it must be LAPACK's (``slogdet``'s) for
    every run, through a singular pose (a σ passing through 0: det changes sign with it), at
    σ_min/σ_max from 1 down to 1e-12, for an exactly singular J (0) and a NaN one (flagged, 0)."""
    from qfb_drake.core.batch_inverse import BatchInverse

    rng = np.random.default_rng(7)
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    W, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    J = [U @ np.diag([1.0, 0.8, 0.6, 0.5, 0.4, s]) @ W.T for s in (0.3, -0.3, 1e-9, -1e-9, 1e-12, -1e-12)]
    J += [with_singular_values(rng, np.geomspace(1.0, 10 ** rng.uniform(-8, 0), 6)) for _ in range(40)]
    J += [np.diag([1.0, 1.0, 0.0, 1.0, 1.0, 1.0]), np.full((6, 6), np.nan)]
    J = np.array(J)
    batch = BatchInverse(J, InverseSettings(damped=True))  # no run stops
    want = np.linalg.slogdet(np.nan_to_num(J))[0]  # the NaN J: replaced by 0, det 0
    np.testing.assert_array_equal(batch.det_sign, want)
    assert batch.det_sign[1] == -batch.det_sign[0] and batch.det_sign[3] == -batch.det_sign[2]
    assert batch.det_sign[-2] == 0.0 and batch.failures == {len(J) - 1: NONFINITE_JACOBIAN}
