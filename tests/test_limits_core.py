"""The limit formulas of qfb_drake.core.limits, checked against the held step itself.

Every check steps the joints exactly as the diagram does over one control period (rate:
q⁺ = q + h θ̇; acceleration: v⁺ = v + h θ̈, q⁺ = q + h v + h² θ̈/2, the parabola between) and
compares with the limits, over random states, commands and limits; the scale α is checked to
be the largest (α + ε breaks a bound), and the batch form (arrays over runs) against a loop
over the runs.
"""

from __future__ import annotations

import numpy as np
import pytest

from qfb_drake.core import limits as L

N_JOINTS = 7
H = 1e-3
TOL = 1e-12


def random_bounds(rng, acceleration=True, period=H) -> L.JointBounds:
    lo = -rng.uniform(0.5, 3.0, N_JOINTS)
    hi = rng.uniform(0.5, 3.0, N_JOINTS)
    lo[-1], hi[-1] = -np.inf, np.inf  # a continuous joint
    v = rng.uniform(0.2, 2.0, N_JOINTS)
    a = rng.uniform(1.0, 20.0, N_JOINTS) if acceleration else np.full(N_JOINTS, np.inf)
    return L.JointBounds(lo, hi, -v, v, -a, a, np.where(np.isfinite(hi), 0.2, 0.0), 5.0, period)


def viable_state(rng, b: L.JointBounds):
    """A random (q, v) from which the arm can stop inside its range (L.velocity_bounds)."""
    lo = np.where(np.isfinite(b.position_lower), b.position_lower, -5.0)
    hi = np.where(np.isfinite(b.position_upper), b.position_upper, 5.0)
    q = lo + (hi - lo) * rng.uniform(0.0, 1.0, N_JOINTS) ** rng.choice([0.2, 1.0, 5.0])
    v_lo, v_hi = L.velocity_bounds(q, b)
    return q, v_lo + (v_hi - v_lo) * rng.uniform(0.0, 1.0, N_JOINTS)


def step(q, v, a, h):
    return q + h * v + 0.5 * h * h * a, v + h * a


def in_range(q, b, tol=TOL):
    return np.all(q >= b.position_lower - tol) and np.all(q <= b.position_upper + tol)


def parabola_in_range(q, v, a, h, b):
    """The joint positions over the whole held step (ends and an interior extremum)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(a != 0.0, -v / a, -1.0)
    inside = (t_star > 0.0) & (t_star < h)
    peak = np.where(inside, q + v * t_star + 0.5 * a * t_star ** 2, q)
    return in_range(q, b) and in_range(step(q, v, a, h)[0], b) and in_range(peak, b)


def can_stop(q, v, b, h=H, max_steps=200_000):
    """Brake each joint as hard as allowed, tick by tick, until at rest: stays in range."""
    for _ in range(max_steps):
        if not np.any(v):
            return True
        a = L.acceleration_stop(v, b)
        if not parabola_in_range(q, v, a, h, b):
            return False
        q, v = step(q, v, a, h)
        v = np.where(np.abs(v) < 1e-15, 0.0, v)
    return False


def test_rate_command_keeps_velocity_and_next_position_and_alpha_is_largest():
    rng = np.random.default_rng(1)
    for trial in range(300):
        b = random_bounds(rng, acceleration=False)
        q, _ = viable_state(rng, b)
        task = rng.normal(0.0, 10.0 ** rng.uniform(-2, 2), N_JOINTS)
        base = rng.normal(0.0, 0.1, N_JOINTS) * rng.integers(0, 2)
        r = L.limit_command(task + base, task, np.zeros(N_JOINTS), L.rate_bounds(q, b))
        assert 0.0 <= r.alpha <= 1.0 and 0.0 <= r.beta <= 1.0
        assert np.all(r.command <= b.velocity_upper + TOL) and np.all(r.command >= b.velocity_lower - TOL)
        assert in_range(q + H * r.command, b)
        # the command is stop + β base + α task: the hand part keeps its direction
        assert np.allclose(r.command, r.beta * base + r.alpha * task, rtol=0, atol=1e-12 * (1 + np.abs(task).max()))
        if r.alpha < 1.0:  # a little more would break a bound
            more = r.beta * base + min(1.0, r.alpha * (1 + 1e-9) + 1e-12) * task
            lower, upper, *_ = L.rate_bounds(q, b)
            assert np.any(more > upper + 1e-15) or np.any(more < lower - 1e-15)
            assert r.joint >= 0 and abs(r.kind) in (L.VELOCITY, L.POSITION)
        elif r.beta == 1.0:
            assert r.joint == -1.0 and r.kind == 0.0


def test_no_limit_active_returns_the_command_itself():
    rng = np.random.default_rng(2)
    b = random_bounds(rng)
    q = np.zeros(N_JOINTS)
    full = rng.normal(0.0, 1e-3, N_JOINTS)
    task = full - rng.normal(0.0, 1e-4, N_JOINTS)
    for bounds in (L.rate_bounds(q, b), L.acceleration_bounds(q, np.zeros(N_JOINTS), b)):
        r = L.limit_command(full, task, np.zeros(N_JOINTS), bounds)
        assert r.alpha == 1.0 and r.beta == 1.0 and r.joint == -1.0
        assert np.array_equal(r.command, full)  # bit for bit


@pytest.mark.parametrize("acceleration", [True, False])
def test_acceleration_command_keeps_every_limit_and_a_state_it_can_stop_from(acceleration):
    rng = np.random.default_rng(3 + acceleration)
    for trial in range(150):
        b = random_bounds(rng, acceleration)
        q, v = viable_state(rng, b)
        task = rng.normal(0.0, 10.0 ** rng.uniform(-1, 3), N_JOINTS)
        base = rng.normal(0.0, 10.0 ** rng.uniform(-2, 2), N_JOINTS)
        r = L.limit_command(task + base, task, L.acceleration_stop(v, b), L.acceleration_bounds(q, v, b))
        a = r.command
        assert np.all(a <= b.acceleration_upper + TOL) and np.all(a >= b.acceleration_lower - TOL)
        q1, v1 = step(q, v, a, H)
        assert np.all(v1 <= b.velocity_upper + TOL) and np.all(v1 >= b.velocity_lower - TOL)
        assert parabola_in_range(q, v, a, H, b)
        if acceleration:  # the brake from the next state stays in range (independent simulation)
            assert can_stop(q1, v1, b)
        if r.beta == 1.0:  # coasting was feasible: the hand part is α task
            assert np.allclose(a - base, r.alpha * task, rtol=0, atol=1e-9 * (1 + np.abs(task).max()))


def test_many_steps_from_a_viable_start_never_leave_the_limits():
    """The invariant: held steps of random commands, limited, from a viable start."""
    rng = np.random.default_rng(5)
    b = random_bounds(rng)
    q, v = viable_state(rng, b)
    for k in range(3000):
        full = 50.0 * np.sin(0.01 * k + np.arange(N_JOINTS)) + rng.normal(0, 20, N_JOINTS)
        r = L.limit_command(full, 0.7 * full, L.acceleration_stop(v, b), L.acceleration_bounds(q, v, b))
        assert parabola_in_range(q, v, r.command, H, b)
        q, v = step(q, v, r.command, H)
        assert np.all(np.abs(v) <= b.velocity_upper + TOL)


def test_viable_next_velocity_is_the_boundary_of_the_stopping_condition():
    """v⁺ = viable_next_velocity solves q⁺ + s(v⁺) = q_max (bisection on the condition)."""
    rng = np.random.default_rng(6)
    for _ in range(200):
        room, v, D = rng.uniform(0, 0.5), rng.uniform(-2, 2), rng.choice([rng.uniform(0.5, 50), np.inf])

        def slack(w):
            q1 = 0.5 * H * (v + w)
            s = w * w / (2 * D) + 0.5 * w * H if w > 0 else 0.0
            return room - q1 - s

        lo, hi = -1e3, 1e3
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if slack(mid) >= 0 else (lo, mid)
        assert L.viable_next_velocity(room, v, D, H) == pytest.approx(lo, abs=1e-9)


def test_batch_over_runs_equals_a_loop_over_runs():
    rng = np.random.default_rng(7)
    b = random_bounds(rng)
    runs = [viable_state(rng, b) for _ in range(16)]
    Q, V = np.array([r[0] for r in runs]), np.array([r[1] for r in runs])
    T = rng.normal(0, 30, Q.shape)
    F = T + rng.normal(0, 1, Q.shape)
    batch = L.limit_command(F, T, L.acceleration_stop(V, b), L.acceleration_bounds(Q, V, b))
    rate = L.limit_command(F, T, np.zeros_like(F), L.rate_bounds(Q, b))
    for i in range(len(runs)):
        one = L.limit_command(F[i], T[i], L.acceleration_stop(V[i], b), L.acceleration_bounds(Q[i], V[i], b))
        assert np.array_equal(batch.command[i], one.command)
        assert (batch.alpha[i], batch.beta[i], batch.joint[i], batch.kind[i]) == (one.alpha, one.beta, one.joint, one.kind)
        one = L.limit_command(F[i], T[i], np.zeros(N_JOINTS), L.rate_bounds(Q[i], b))
        assert np.array_equal(rate.command[i], one.command) and rate.alpha[i] == one.alpha


def test_steering_acts_only_inside_its_zones_and_points_inward():
    rng = np.random.default_rng(8)
    b = random_bounds(rng)
    bounded = np.isfinite(b.position_upper)
    q = 0.5 * (np.nan_to_num(b.position_lower, neginf=-1) + np.nan_to_num(b.position_upper, posinf=1))
    assert not np.any(L.steering_depth(q, b)) and not np.any(L.steering_weight(L.steering_depth(q, b), b))
    near_upper = np.where(bounded, b.position_upper - 0.05, 0.0)
    depth = L.steering_depth(near_upper, b)
    assert np.allclose(depth[bounded], -0.15) and not np.any(depth[~bounded])
    assert np.allclose(L.steering_weight(depth, b)[bounded], 0.75)
    assert np.all(L.rate_goal(L.steering_depth(np.where(bounded, b.position_lower + 0.01, 0.0), b), b)[bounded] > 0)


def null_space(J):
    _, _, Vt = np.linalg.svd(J, full_matrices=False)
    return np.eye(J.shape[1]) - Vt.T @ Vt


def test_steering_push_moves_the_zone_joints_to_the_blend_and_not_the_hand():
    """One joint in a zone of a 6 × 7 J: its rate becomes (1 − w) θ̇ + w goal exactly, J push = 0;
    a joint the null space cannot move (its column independent of the others) is left alone."""
    rng = np.random.default_rng(10)
    for _ in range(50):
        J = rng.normal(size=(6, 7))
        N = null_space(J)
        command, goal = rng.normal(size=7), rng.normal(size=7)
        weight = np.zeros(7)
        i = rng.integers(7)
        weight[i] = rng.uniform(0.1, 1.0)
        push = L.steering_push(N, command, goal, weight)
        assert np.allclose(J @ push, 0.0, atol=1e-12)
        if N[i, i] >= L.NULL_SPACE_FLOOR:
            assert (command + push)[i] == pytest.approx((1 - weight[i]) * command[i] + weight[i] * goal[i], abs=1e-12)
    Js = rng.normal(size=(6, 7))
    Js[:, 3] = Js[:, 0]  # joints 1 and 4 parallel: the null space is (e1 − e4)/√2; joint 2 not in it
    N = null_space(Js)
    weight = np.zeros(7)
    weight[1] = 1.0
    assert N[1, 1] < 1e-12
    assert np.all(L.steering_push(N, np.zeros(7), np.ones(7), weight) == 0.0)


def test_steering_push_over_runs_equals_a_loop():
    rng = np.random.default_rng(11)
    Ns = np.array([null_space(rng.normal(size=(6, 7))) for _ in range(8)])
    C, G = rng.normal(size=(8, 7)), rng.normal(size=(8, 7))
    W = np.where(rng.uniform(size=(8, 7)) < 0.3, rng.uniform(size=(8, 7)), 0.0)
    batch = L.steering_push(Ns, C, G, W)
    for k in range(8):
        np.testing.assert_allclose(batch[k], L.steering_push(Ns[k], C[k], G[k], W[k]), rtol=0, atol=1e-13)


def test_a_state_past_its_bounds_still_gets_the_stop():
    """Bounds that exclude the stop (rounding past a limit) are widened to it: θ̇ = 0."""
    b = random_bounds(np.random.default_rng(9), acceleration=False)
    q = np.where(np.isfinite(b.position_upper), b.position_upper + 1e-9, 0.0)
    r = L.limit_command(np.ones(N_JOINTS), np.ones(N_JOINTS), np.zeros(N_JOINTS), L.rate_bounds(q, b))
    assert r.alpha == 0.0 and np.all(r.command[np.isfinite(b.position_upper)] == 0.0)


def test_bounds_refuse_limits_that_do_not_hold_rest():
    with pytest.raises(ValueError, match="velocity limits"):
        L.JointBounds(*(np.array([x]) for x in (-1, 1, 0.5, 1, -1, 1, 0)), 1.0, H)
    with pytest.raises(ValueError, match="control period"):
        L.JointBounds(*(np.array([x]) for x in (-1, 1, -1, 1, -1, 1, 0)), 1.0, 0.0)


def test_the_rate_laws_feedforward_is_scaled_with_its_command():
    """Under computed torque the rate law's θ̈_ff goes with its command θ̇_C: when the limits
    scale θ̇_C by α, θ̈_ff is α θ̈_ff (the rate of α omitted), untouched at α = 1."""
    from qfb_drake.core.laws import limited_feedforward
    from qfb_drake.core.limits import LimitedCommand

    ff = np.array([0.3, -1.2, 0.7, 0.0, 2.0, -0.4])
    assert limited_feedforward(ff, LimitedCommand(ff, 1.0, 1.0, -1, 0.0)) is ff
    np.testing.assert_array_equal(limited_feedforward(ff, LimitedCommand(ff, 0.25, 1.0, 2, 1.0)), 0.25 * ff)
