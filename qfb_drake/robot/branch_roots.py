r"""Every root of a few periodic functions, each defined on arcs of the circle.

The offset wrist's inverse kinematics (:mod:`qfb_drake.robot.inverse_kinematics`) reduces to
one equation ``g_b(θ) = 0`` in one wrist angle θ ∈ [0, 2π) on each of a few branches b. Branch
b exists where its ``margin_b(θ) ≥ 0``; where an arc of it ends, it meets a partner branch b'
(``g_b = g_b'`` there) and the curve turns back as b': a fold. Near a fold g_b behaves like
``A ± B √(θ_e − θ)``, so two roots close to a fold show no sign change in θ; in
``t = ±√(θ_e − θ)`` (− on b, + on b') the joined curve is smooth again. So:

1. sample every branch on a grid of ``grid`` angles (a curve in θ per branch, periodic);
2. where an arc ends between two samples, locate the end θ_e (regula falsi on the margin) and
   sample the fold's curve in t from one grid step inside b, through θ_e, to the same place on
   b' (:data:`FOLD_SAMPLES` samples);
3. an arc shorter than a grid step shows as a local maximum of a negative margin: maximise it
   (golden section); if it reaches 0 it has two ends, each handled as in 2;
4. on every sampled curve, every sign change is refined by regula falsi with the Illinois step
   (superlinear, bracketed), and every local minimum of |g| small enough to reach 0 between
   samples (≤ twice the second difference; a parabola dips at most 1/8 of it below its lowest
   sample) is minimised by golden section: two roots if it crosses zero, a double root if it
   touches (|g| < ``touch``).

Vectorized over branches and brackets: one numpy call per step. A sign change across a jump of
g (where a branch is itself undefined) is returned like a root, and a root near a fold or in
an overlap can be found twice: the caller checks and deduplicates its roots (the inverse
kinematics checks them by forward kinematics).
"""

from __future__ import annotations

import math

import numpy as np

#: Regula-falsi and golden-section iterations (regula falsi stops early when converged).
ROOT_ITERATIONS, GOLDEN_ITERATIONS = 60, 40
#: Samples of each fold's curve in t.
FOLD_SAMPLES = 17
#: On a fold's curve a margin down to −this counts as ≥ 0 (at θ_e it is 0 up to rounding).
FOLD_SLACK = 1e-12


def illinois(f, a, b, fa, fb):
    """Roots of f in the brackets [a, b] (fa fb ≤ 0) by regula falsi with the Illinois step."""
    for _ in range(ROOT_ITERATIONS):
        step = fb - fa
        c = np.where(step != 0.0, b - fb * (b - a) / np.where(step != 0.0, step, 1.0), 0.5 * (a + b))
        inside = ((c - a) * (c - b) <= 0.0) & np.isfinite(c)
        c = np.where(inside, c, 0.5 * (a + b))
        fc = f(c)
        opposite = fc * fb < 0.0
        a, fa = np.where(opposite, b, a), np.where(opposite, fb, 0.5 * fa)
        b, fb = c, fc
        if np.all((fb == 0.0) | (np.abs(b - a) <= 4e-16 * (1.0 + np.abs(b)))):
            break
    return b


def golden_minimum(f, a, b):
    """The minimiser of f on each [a, b] (f unimodal there) by golden-section search."""
    ratio = 0.5 * (math.sqrt(5.0) - 1.0)
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(GOLDEN_ITERATIONS):
        left = fc < fd  # the minimum is in [a, d]: d becomes c; else c becomes d
        a, b = np.where(left, a, c), np.where(left, d, b)
        new = np.where(left, b - ratio * (b - a), a + ratio * (b - a))
        f_new = f(new)
        c, d, fc, fd = (np.where(left, new, d), np.where(left, c, new),
                        np.where(left, f_new, fd), np.where(left, fc, f_new))
    return 0.5 * (a + b)


def roots_along(F, x, G, touch):
    """Roots of sampled smooth curves: ``(x_root, curve, double)`` (module docstring, step 4).

    Row i of ``x`` holds increasing parameters of curve i and ``G`` its values there (NaN:
    absent); ``F(x, curve) -> g`` evaluates curves ``curve`` (int array) at ``x``.
    """
    curve = np.broadcast_to(np.arange(x.shape[0])[:, None], x.shape)
    pair = np.isfinite(G[:, :-1]) & np.isfinite(G[:, 1:]) & (G[:, :-1] * G[:, 1:] <= 0.0)
    a, b, ga, gb, c = (v[pair] for v in (x[:, :-1], x[:, 1:], G[:, :-1], G[:, 1:], curve[:, :-1]))
    g0, g1, g2 = G[:, :-2], G[:, 1:-1], G[:, 2:]
    with np.errstate(invalid="ignore"):
        dip = ((np.sign(g0) == np.sign(g1)) & (np.sign(g2) == np.sign(g1)) & (g1 != 0.0)
               & (np.abs(g1) <= np.minimum(np.abs(g0), np.abs(g2)))
               & (np.abs(g1) <= 2.0 * (np.abs(g0) + np.abs(g2) - 2.0 * np.abs(g1))))
    doubles, double_curve = np.zeros(0), np.zeros(0, int)
    if np.any(dip):
        lo, hi, c_dip, sign = x[:, :-2][dip], x[:, 2:][dip], curve[:, 1:-1][dip], np.sign(g1[dip])
        bottom = golden_minimum(lambda t: sign * F(t, c_dip), lo, hi)
        g_bottom = F(bottom, c_dip)
        cross, touching = sign * g_bottom < 0.0, (sign * g_bottom >= 0.0) & (np.abs(g_bottom) < touch)
        a = np.concatenate((a, lo[cross], bottom[cross]))
        b = np.concatenate((b, bottom[cross], hi[cross]))
        ga = np.concatenate((ga, g0[dip][cross], g_bottom[cross]))
        gb = np.concatenate((gb, g_bottom[cross], g2[dip][cross]))
        c = np.concatenate((c, c_dip[cross], c_dip[cross]))
        doubles, double_curve = bottom[touching], c_dip[touching]
    roots = illinois(lambda t: F(t, c), a, b, ga, gb) if a.size else a
    return (np.concatenate((roots, doubles)), np.concatenate((c, double_curve)),
            np.concatenate((np.zeros(roots.size, bool), np.ones(doubles.size, bool))))


def _arc_ends(f, theta, margin, branch, h):
    """``(θ_e, b, side, reach)`` of every arc end between two samples: the arc is on the
    ``side`` (±1) of θ_e, and the fold's curve reaches ``reach`` (in θ) into it."""
    nxt = np.roll(np.arange(theta.shape[1]), -1)
    valid, valid_next = margin >= 0.0, margin[:, nxt] >= 0.0
    ends = []
    for side, idx in ((-1.0, valid & ~valid_next), (1.0, ~valid & valid_next)):
        if np.any(idx):
            b = branch[idx]
            good, bad = (theta[idx], theta[idx] + h) if side < 0 else (theta[idx] + h, theta[idx])
            edge = illinois(lambda t, b=b: f(t, b)[1], good, bad, f(good, b)[1], f(bad, b)[1])
            ends.append((edge, b, np.full(b.size, side), np.abs(edge - good) + h))
    return ends


def _islands(f, theta, margin, branch, h):
    """The two ends of each arc shorter than a grid step (module docstring, step 3)."""
    idx = (margin < 0.0) & (margin >= np.roll(margin, 1, axis=1)) & (margin >= np.roll(margin, -1, axis=1))
    if not np.any(idx):
        return []
    b, centre = branch[idx], theta[idx]
    top = golden_minimum(lambda t: -f(t, b)[1], centre - h, centre + h)
    m_top = f(top, b)[1]
    real = m_top >= 0.0
    b, top, m_top, centre = b[real], top[real], m_top[real], centre[real]
    ends = []
    for side in (-1.0, 1.0):  # the end below the top has the arc on its + side
        out = centre + side * h
        edge = illinois(lambda t, b=b: f(t, b)[1], top, out, m_top, f(out, b)[1])
        ends.append((edge, b, np.full(b.size, -side), np.abs(edge - top)))
    return ends


def _fold_roots(f, ends, touch):
    """Roots on the folds' curves θ = θ_e + side t², branch b for t < 0, its partner for t > 0."""
    edge, b, side, reach = (np.concatenate(x) for x in zip(*ends))
    partner = f(edge, b)[2]
    t = np.linspace(-1.0, 1.0, FOLD_SAMPLES) * np.sqrt(reach)[:, None]

    def G(t, k):
        on = np.where(t < 0.0, b[k], partner[k])
        g, margin, _ = f(edge[k] + side[k] * t * t, on)
        return np.where(margin >= -FOLD_SLACK, g, np.nan)

    t_root, k, double = roots_along(G, t, G(t, np.arange(edge.size)[:, None]), touch)
    return edge[k] + side[k] * t_root * t_root, np.where(t_root < 0.0, b[k], partner[k]), double


def every_root(f, branches: int, grid: int, touch: float):
    """Every root of ``f(θ, b)[0]`` on [0, 2π) for b = 0 … branches − 1 (module docstring).

    ``f(theta, b) -> (g, margin, partner)``, arrays of theta's shape (``b`` an int array of that
    shape; ``partner``: the branch b meets where its margin reaches 0 near θ). Returns
    ``(theta, b, double)``: roots, their branches and whether each is a double root.
    """
    h = 2.0 * np.pi / grid
    theta = np.broadcast_to(np.arange(grid) * h, (branches, grid))
    branch = np.broadcast_to(np.arange(branches)[:, None], (branches, grid))
    g, margin, _ = f(theta, branch)
    wrap = np.concatenate((theta, theta[:, :2] + 2.0 * np.pi), axis=1)  # periodic: 0, h after 2π
    values = np.where(margin >= 0.0, g, np.nan)
    found = [roots_along(lambda t, b: f(t, b)[0], wrap, np.concatenate((values, values[:, :2]), axis=1), touch)]
    ends = _arc_ends(f, theta, margin, branch, h) + _islands(f, theta, margin, branch, h)
    if ends:
        found.append(_fold_roots(f, ends, touch))
    return tuple(np.concatenate(x) for x in zip(*found))
