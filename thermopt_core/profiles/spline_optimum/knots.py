"""Where the spline's knots Λ go (report §4.2.1): at every path breakpoint and joint reversal,
the rest nested in time of the nominal bang-zero-bang motion.

A knot at each λ where some Q'_j changes sign (a joint reversal: q̇_j = Q'_j λ̇ with λ̇ ≥ 0) and
at each breakpoint of a via-point path (Q''' jumps there) makes every spline piece smooth: the
Coulomb torque F_s sign(q̇_j) is constant on it and m, c, g are analytic, so the per-piece
Gauss–Legendre rule integrates the heat to rounding, and the sign on each piece is known.

The other knots are nested: for every knot count n the set is a subset of the one for n + 1
(dyadic times of the nominal motion in a fixed order), so a solution with n knots is also a
spline with n + 1 knots (the interpolating C² spline through a superset of its own knots is
itself) and more knots never make the best duration longer.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.optimize import brentq

from ...path import JointPath, ViaPointPath
from ...robot import RobotModel
from ..bang_zero_bang import MotionDescriptor, bang_zero_bang

__all__ = ["path_breaks", "joint_reversals", "knot_placement"]

# A free knot of dyadic level l is left out if it is closer than this fraction of its level's
# spacing T/2^l to a breakpoint or a reversal knot (no sliver pieces; independent of n).
_MIN_GAP = 0.3
# Reversal / breakpoint knots closer than this in λ are merged (one knot).
_MERGE = 1e-9


def path_breaks(path: JointPath) -> np.ndarray:
    """λ of the path's inner breakpoints (where it is only C²), sorted, (k,)."""
    if isinstance(path, ViaPointPath):
        return np.asarray(path.knots, dtype=float)[1:-1].copy()
    return np.zeros(0)


def _segment_roots(path: JointPath, a: float, b: float) -> list[float]:
    """λ in (a, b) where some Q'_j changes sign: exact for a quadratic Q' (cubic or straight
    segments), else by sign changes on a fine grid refined with Brent's method."""
    x = np.array([a, (a + b) / 2, b, a + 0.3 * (b - a)])
    d = path.sample(x).dq  # (4, n)
    v = np.vander(x[:3] - a, 3)  # quadratic through the first three, checked at the fourth
    coef = np.linalg.solve(v, d[:3])  # (3, n): c2, c1, c0 in (λ − a)
    pred = np.vander(x[3:] - a, 3) @ coef
    scale = np.abs(d).max() + 1e-300
    out: list[float] = []
    if np.all(np.abs(pred - d[3:]) <= 1e-9 * scale):
        for j in range(d.shape[1]):
            c2, c1, c0 = coef[:, j]
            if abs(c2) <= 1e-14 * scale:
                roots = [-c0 / c1] if abs(c1) > 1e-14 * scale else []
            else:
                disc = c1 * c1 - 4 * c2 * c0
                if disc <= 0:  # no root, or a double one (no sign change)
                    continue
                sq = np.sqrt(disc)
                q = -0.5 * (c1 + np.copysign(sq, c1))
                roots = [q / c2, c0 / q] if q != 0 else [0.0]
            out += [a + r for r in roots if 0 < r < b - a]
        return out
    grid = np.linspace(a, b, 257)
    dq = path.sample(grid).dq
    for j in range(dq.shape[1]):
        s = np.sign(dq[:, j])
        for i in np.flatnonzero(s[:-1] * s[1:] < 0):
            out.append(
                brentq(lambda lam, j=j: float(path.sample(np.array([lam])).dq[0, j]), grid[i], grid[i + 1])
            )
    return out


def joint_reversals(path: JointPath) -> np.ndarray:
    """λ in (0, 1) where some joint reverses (Q'_j changes sign), sorted, (k,)."""
    edges = np.concatenate([[0.0], path_breaks(path), [1.0]])
    roots: list[float] = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        roots += _segment_roots(path, float(a), float(b))
    return _merged(np.array(roots, dtype=float))


def _merged(lam: np.ndarray) -> np.ndarray:
    """Sorted, one of each group closer than _MERGE (two joints reversing at the same λ)."""
    lam = np.sort(lam)
    if lam.size:
        lam = lam[np.concatenate([[True], np.diff(lam) > _MERGE])]
    return lam


def _mandatory(path: JointPath) -> np.ndarray:
    lam = _merged(np.concatenate([path_breaks(path), joint_reversals(path)]))
    return lam[(lam > _MERGE) & (lam < 1 - _MERGE)]


@functools.cache
def _dyadic_order(count: int) -> np.ndarray:
    """The first ``count`` dyadic fractions of (0, 1) by level, bit-reversed within a level, with
    their levels: 1/2; 1/4, 3/4; 1/8, 5/8, 3/8, 7/8; … as (count, 2) of (fraction, level);
    cached, read-only."""
    out: list[tuple[float, int]] = []
    level = 1
    while len(out) < count:
        m = 2 ** (level - 1)
        bits = level - 1
        for k in range(m):
            rev = int(format(k, f"0{bits}b")[::-1], 2) if bits else 0
            out.append(((2 * rev + 1) / 2**level, level))
            if len(out) == count:
                break
        level += 1
    table = np.array(out, dtype=float).reshape(-1, 2)
    table.setflags(write=False)
    return table


def _times_of(law, lam: np.ndarray) -> np.ndarray:
    """t with λ(t) = lam on a strictly increasing time law, by vectorised bisection."""
    lo, hi = np.zeros(lam.size), np.full(lam.size, law.duration)
    for _ in range(64):
        mid = (lo + hi) / 2
        below = law.evaluate(mid)[0] < lam
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return (lo + hi) / 2


def knot_placement(robot: RobotModel, path: JointPath, n_knots: int) -> tuple[np.ndarray, np.ndarray]:
    """Knots Λ (n,) and the intervals h0 (n−1,) of the nominal bang-zero-bang motion between them.

    n = n_knots + breakpoints + reversals: the ends and n_knots − 2 free knots, the path's own
    knots on top. Nested in ``n_knots`` (see the module).
    """
    law = bang_zero_bang(robot, path, MotionDescriptor()).time_law
    t_f = law.duration
    lam_m = _mandatory(path)
    t_m = _times_of(law, lam_m) if lam_m.size else np.zeros(0)
    n_free = n_knots - 2
    free_t: list[float] = []
    pool = 2 * n_free + 8
    while len(free_t) < n_free:
        order = _dyadic_order(pool)
        free_t = []
        for frac, level in order:
            t = frac * t_f
            if t_m.size and np.min(np.abs(t_m - t)) < _MIN_GAP * t_f / 2**level:
                continue
            free_t.append(t)
            if len(free_t) == n_free:
                break
        pool *= 2
    free = np.array(free_t)
    lam_free = law.evaluate(free)[0] if free.size else np.zeros(0)
    times = np.concatenate([[0.0, t_f], t_m, free])
    lam = np.concatenate([[0.0, 1.0], lam_m, lam_free])
    order = np.argsort(times)
    times, lam = times[order], lam[order]
    lam[0], lam[-1] = 0.0, 1.0
    if np.any(np.diff(lam) <= 0):  # pragma: no cover - a trapezoid is strictly increasing
        raise RuntimeError("knots: the nominal time law is not strictly increasing")
    return lam, np.diff(times)
