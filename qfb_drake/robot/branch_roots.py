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
   (zooming in); if it reaches 0 it has two ends, each handled as in 2;
4. a branch function may also swing by O(1) over a width much narrower than the grid step
   where the caller's ``near`` (≥ 0) has a small local minimum (the inverse kinematics: the
   wrist point passing close to axis 1, where q1 turns by π); there it behaves like
   √(near_min² + (slope Δθ)²), so the swing's half width is near_min/slope, and the branch is
   sampled again at θ_min + width · tan φ, φ uniform: as densely in the swing as the grid is
   elsewhere. (A swing narrower than 1e-14 rad — the wrist point through the axis itself — is a
   jump; the roots inside it are not found.)
5. on every sampled curve (the grid's, the folds' and the swings', in one batch), every sign
   change is refined by regula falsi with the Illinois step (superlinear, bracketed), and every local
   minimum of |g| small enough to reach 0 between samples (≤ twice the second difference; a
   parabola dips at most 1/8 of it below its lowest sample) is minimised by zooming in on a
   grid: two roots if it crosses zero, a double root if it touches (|g| < ``touch``).

Vectorized over branches, curves and brackets: one numpy call per step. A sign change across a
jump of g is returned like a root, and a root near a fold or in an overlap can be found twice:
the caller checks and deduplicates its roots (the inverse kinematics checks them by forward
kinematics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Regula-falsi iterations (it stops early when converged).
ROOT_ITERATIONS = 60
#: Zooming in on a minimum: levels × points per level (resolution (interval)/(points−1)^levels).
ZOOM_LEVELS, ZOOM_POINTS = 7, 17
#: Samples of each fold's curve in t.
FOLD_SAMPLES = 17
#: A margin down to −this counts as ≥ 0 (at an arc's end it is 0 up to rounding).
SLACK = 1e-12
#: A sampled local minimum of ``near`` below this may hide a swing of g; samples across one.
SWING_NEAR, SWING_SAMPLES = 0.05, 33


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


def zoom_minimum(f, a, b):
    """The minimiser of f(x) (x: (m, k) arrays) on each [a, b], by sampling and zooming in."""
    fractions = np.linspace(0.0, 1.0, ZOOM_POINTS)
    for _ in range(ZOOM_LEVELS):
        x = a[:, None] + (b - a)[:, None] * fractions
        values = f(x)
        best = np.argmin(np.where(np.isfinite(values), values, np.inf), axis=1)
        step = (b - a) / (ZOOM_POINTS - 1)
        centre = a + best * step
        a, b = centre - step, centre + step
    return centre


@dataclass(frozen=True)
class _Curves:
    """Sampled curves: θ = base + side·x (grid) or base + side·x² (fold), on branch ``low`` for
    x < 0 and ``high`` for x ≥ 0."""

    base: np.ndarray
    side: np.ndarray
    fold: np.ndarray
    low: np.ndarray
    high: np.ndarray

    def at(self, x, c):
        """(θ, branch) of curves c at parameters x."""
        theta = self.base[c] + self.side[c] * np.where(self.fold[c], x * x, x)
        return theta, np.where(x < 0.0, self.low[c], self.high[c])

    def g(self, f, x, c):
        """g on curves c at parameters x (NaN where the branch does not exist)."""
        g, margin = f(*self.at(x, c))[:2]
        return np.where(margin >= -SLACK, g, np.nan)


def roots_along(F, x, G, touch):
    """Roots of sampled smooth curves: ``(x_root, curve, double)`` (module docstring, step 5).

    Row i of ``x`` holds increasing parameters of curve i and ``G`` its values there (NaN:
    absent); ``F(x, curve) -> g`` evaluates curves ``curve`` (int array) at ``x``.
    """
    curve = np.broadcast_to(np.arange(x.shape[0])[:, None], x.shape)
    with np.errstate(invalid="ignore"):
        pair = np.isfinite(G[:, :-1]) & np.isfinite(G[:, 1:]) & (G[:, :-1] * G[:, 1:] <= 0.0)
        g0, g1, g2 = G[:, :-2], G[:, 1:-1], G[:, 2:]
        dip = ((np.sign(g0) == np.sign(g1)) & (np.sign(g2) == np.sign(g1)) & (g1 != 0.0)
               & (np.abs(g1) <= np.minimum(np.abs(g0), np.abs(g2)))
               & (np.abs(g1) <= 2.0 * (np.abs(g0) + np.abs(g2) - 2.0 * np.abs(g1))))
    a, b, ga, gb, c = (v[pair] for v in (x[:, :-1], x[:, 1:], G[:, :-1], G[:, 1:], curve[:, :-1]))
    doubles, double_curve = np.zeros(0), np.zeros(0, int)
    if np.any(dip):
        lo, hi, c_dip, sign = x[:, :-2][dip], x[:, 2:][dip], curve[:, 1:-1][dip], np.sign(g1[dip])
        bottom = zoom_minimum(lambda t: sign[:, None] * F(t, c_dip[:, None]), lo, hi)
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
    valid = margin >= 0.0
    valid_next = np.roll(valid, -1, axis=1)
    leaving, entering = valid & ~valid_next, ~valid & valid_next
    idx = leaving | entering
    if not np.any(idx):
        return []
    b, side = branch[idx], np.where(leaving[idx], -1.0, 1.0)
    good = theta[idx] + np.where(side < 0.0, 0.0, h)
    bad = theta[idx] + np.where(side < 0.0, h, 0.0)
    edge = illinois(lambda t: f(t, b)[1], good, bad, f(good, b)[1], f(bad, b)[1])
    return [(edge, b, side, np.abs(edge - good) + h)]


def _islands(f, theta, margin, branch, h):
    """The two ends of each arc shorter than a grid step (module docstring, step 3)."""
    idx = (margin < 0.0) & (margin >= np.roll(margin, 1, axis=1)) & (margin >= np.roll(margin, -1, axis=1))
    if not np.any(idx):
        return []
    b, centre = branch[idx], theta[idx]
    top = zoom_minimum(lambda t: -f(t, b[:, None])[1], centre - h, centre + h)
    m_top = f(top, b)[1]
    real = m_top >= 0.0
    if not np.any(real):
        return []
    b, top, m_top = np.tile(b[real], 2), np.tile(top[real], 2), np.tile(m_top[real], 2)
    out = np.concatenate((centre[real] - h, centre[real] + h))  # the end below the top, above it
    edge = illinois(lambda t: f(t, b)[1], top, out, m_top, f(out, b)[1])
    return [(edge, b, np.where(out < top, 1.0, -1.0), np.abs(edge - top))]


def _swings(f, theta, near, branch, h) -> list:
    """Dense curves ``(x, b)`` where g swings faster than the grid resolves (module docstring, 4)."""
    idx = ((near < SWING_NEAR) & (near <= np.roll(near, 1, axis=1)) & (near <= np.roll(near, -1, axis=1)))
    if not np.any(idx):
        return []
    b, centre = branch[idx], theta[idx]
    bottom = zoom_minimum(lambda t: f(t, b[:, None])[3], centre - h, centre + h)
    lowest = f(bottom, b)[3]
    slope = np.maximum(f(bottom - h, b)[3], f(bottom + h, b)[3]) / h  # near ≈ √(lowest² + (slope Δθ)²)
    width = lowest / slope  # the swing's half width in θ
    keep = (width < 0.25 * h) & (width > 1e-14)
    if not np.any(keep):
        return []
    width, bottom, b = width[keep], bottom[keep], b[keep]
    phi = np.linspace(-1.0, 1.0, SWING_SAMPLES) * np.arctan(h / width)[:, None]
    return [(bottom[:, None] + width[:, None] * np.tan(phi), b)]


def every_root(f, branches: int, grid: int, touch: float):
    """Every root of ``f(θ, b)[0]`` on [0, 2π) for b = 0 … branches − 1 (module docstring).

    ``f(theta, b) -> (g, margin, partner, near)``, arrays of theta's shape (``b`` an int array
    of that shape): ``partner`` is the branch b meets where its margin reaches 0 near θ;
    ``near`` ≥ 0 is small near a point where g_b jumps. Returns ``(theta, b, double)``: roots,
    their branches and whether each is a double root.
    """
    h = 2.0 * np.pi / grid
    theta = np.broadcast_to(np.arange(grid) * h, (branches, grid))
    branch = np.broadcast_to(np.arange(branches)[:, None], (branches, grid))
    g, margin, _, near = f(theta, branch)
    ids = np.arange(branches)
    x_grid = np.broadcast_to(np.arange(grid + 2) * h, (branches, grid + 2))  # on to 2π + h: periodic
    groups = [(x_grid, np.zeros(branches), np.ones(branches), np.zeros(branches, bool), ids, ids)]
    ends = _arc_ends(f, theta, margin, branch, h) + _islands(f, theta, margin, branch, h)
    if ends:
        edge, b, side, reach = (np.concatenate(x) for x in zip(*ends))
        t = np.linspace(-1.0, 1.0, FOLD_SAMPLES) * np.sqrt(reach)[:, None]
        groups.append((t, edge, side, np.ones(edge.size, bool), b, f(edge, b)[2]))
    for x, b in _swings(f, theta, near, branch, h):
        zeros = np.zeros(b.size)
        groups.append((x, zeros, zeros + 1.0, zeros.astype(bool), b, b))
    curves = _Curves(*(np.concatenate([grp[k] for grp in groups]) for k in range(1, 6)))
    x = np.full((curves.base.size, max(grp[0].shape[1] for grp in groups)), np.nan)
    row = 0
    for grp in groups:
        x[row:row + grp[0].shape[0], :grp[0].shape[1]] = grp[0]
        row += grp[0].shape[0]
    G = np.full(x.shape, np.nan)
    values = np.where(margin >= -SLACK, g, np.nan)  # the grid's rows: sampled already
    G[:branches, :grid + 2] = np.concatenate((values, values[:, :2]), axis=1)
    finite = np.isfinite(x)
    finite[:branches] = False
    rows = np.broadcast_to(np.arange(x.shape[0])[:, None], x.shape)
    G[finite] = curves.g(f, x[finite], rows[finite])
    roots, curve, double = roots_along(lambda t, c: curves.g(f, t, c), x, G, touch)
    theta_root, branch_root = curves.at(roots, curve)
    return theta_root, branch_root, double
