"""Limit check points where the limits bind: each piece's worst points on a fine scan.

The velocity and torque limits are constraints at a few points per spline piece. Between them a
solution can exceed a limit (a torque peak between two check points). After a solve, a probe —
the same problem with :data:`SCAN_POINTS` evenly spaced points per piece, sharing its path
coefficients — evaluates every limit row; the adaptive check points of each piece move to its
deepest local minima of the normalised slack, refined by a parabola through the scan's
neighbours, and the problem is solved again from where it stopped. The limit then holds at its
extremum up to the (second-order) error of the refined position.
"""

from __future__ import annotations

import numpy as np

from ..spline import lambda_dot_minima
from .problem import SplineProblem

__all__ = [
    "SCAN_POINTS",
    "END_SHARE",
    "END_SHARE_ZERO_END",
    "LimitScan",
    "scan_limits",
    "adapted_points",
    "map_rows",
    "row_map",
]

SCAN_POINTS = 24  # evenly spaced probe points per piece
# Of an end piece: where its λ̇ ≥ 0 row goes when the law runs back at that end. A row at τ meets
# λ̇(τ)·t_f ≥ MONOTONE_FLOOR, about h·t_f·(a_end·τ + (a_next − a_end)·τ²/2): at 1e-6 it asks the
# end acceleration a_end ≥ 0 for any a_next below ~1e4 / (h·t_f), so the piece leaves (reaches)
# rest forward, exactly; a larger share leaves a dip between the end and the row. With zero end
# accelerations (an equality) λ̇ leaves rest as a_next·τ² and a row that close could not be met:
# there the share is 0.02 (a dip left by the equality's tolerance is second order in it).
END_SHARE = 1e-6
END_SHARE_ZERO_END = 0.02
# A piece whose exact least λ̇·t_f is below −this gets a check point there, where its λ̇ ≥ 0 row
# (λ̇·t_f ≥ MONOTONE_FLOOR) then holds the whole piece (λ̇ ≥ 0 is a row at the check points only;
# between them a crawl's cubic dips below 0 and a long end piece's can overshoot λ = 1 and come
# back). Any dip beyond rounding (an end piece's least λ̇ is its rest end's 0, ±1e-16): a negative
# λ̇ flips the sign of q̇, so of the Coulomb torque.
MONOTONE_DIP = 1e-13


class LimitScan:
    """The slack of the tightest limit row at each probe point of each piece, (n − 1, S), and each
    piece's exact least λ̇ (:func:`lambda_dot_minima`) as λ̇·t_f + :data:`MONOTONE_DIP` (n − 1,),
    negative where the piece needs a λ̇ ≥ 0 row at its minimum (the knots' λ̇ are rows of their own)."""

    def __init__(self, problem: SplineProblem, worst: np.ndarray, h: np.ndarray | None = None) -> None:
        """``worst``: :meth:`SplineProblem._limit_slack` of ``problem`` at the intervals scanned
        ``h`` (None: no exact λ̇ minima)."""
        n = problem.knots.size
        self.knots_slack = worst[:n]
        self.slack = worst[n:].reshape(n - 1, -1)
        self.tau = problem.inner_tau
        self.mono_tau = np.full(n - 1, 0.5)
        self.mono_slack = np.full(n - 1, np.inf)
        if h is not None:
            self.mono_tau, ld = lambda_dot_minima(problem.knots, np.asarray(h, dtype=float))
            self.mono_slack = max(float(np.sum(h)), 1e-3) * ld + MONOTONE_DIP

    @property
    def min_slack(self) -> float:
        """The smallest limit slack over every probe point and knot (normalised: 1 − |Γ|/Γ_lim, …)."""
        return float(min(self.slack.min(), self.knots_slack.min()))

    @property
    def runs_back(self) -> bool:
        """Whether some piece's λ̇ dips below 0 (beyond rounding) between its check points."""
        return bool(np.any(self.mono_slack < 0))


def probe(problem: SplineProblem) -> SplineProblem:
    """``problem`` with :data:`SCAN_POINTS` evenly spaced limit points per piece (and no Gauss
    nodes: a probe evaluates the limit rows only)."""
    n = problem.knots.size
    tau = np.tile(np.arange(1, SCAN_POINTS + 1) / (SCAN_POINTS + 1), (n - 1, 1))
    return problem.with_inner_points(tau, heat_nodes=False)


def scan_limits(probe_problem: SplineProblem, h: np.ndarray) -> LimitScan:
    """:class:`LimitScan` of the intervals h on a probe problem (see :func:`probe`)."""
    return LimitScan(probe_problem, probe_problem._limit_slack(h), h)


def _refined(tau: np.ndarray, val: np.ndarray, k: np.ndarray) -> np.ndarray:
    """τ of the parabola's vertex through the scan points k − 1, k, k + 1 of each piece (k itself
    at an end or where the parabola is not convex); ``tau``, ``val`` (n − 1, S), k (n − 1, a)."""
    s = tau.shape[1]
    rows = np.arange(tau.shape[0])[:, None]
    km, kp = np.maximum(k - 1, 0), np.minimum(k + 1, s - 1)
    y0, y1, y2 = val[rows, km], val[rows, k], val[rows, kp]
    den = y0 - 2 * y1 + y2
    step = (tau[:, 1] - tau[:, 0])[:, None] if s > 1 else np.zeros((tau.shape[0], 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = tau[rows, k] + 0.5 * step * (y0 - y2) / den
    vertex = np.clip(vertex, tau[rows, km], tau[rows, kp])
    inner = (k > 0) & (k < s - 1) & (den > 0)
    return np.where(inner, vertex, tau[rows, k])


def adapted_points(
    scan: LimitScan, current: np.ndarray, adaptive: int, accept: float, end_share: float = END_SHARE
) -> np.ndarray:
    """The current inner points (n − 1, k) and ``adaptive`` more per piece, (n − 1, k + adaptive):
    on a piece whose scan slack falls below −``accept``, its deepest local minima (refined); on
    the others (and as fillers) the middles of the widest gaps between its points; on a piece
    whose λ̇ dips, a point at its exact minimum (on an end piece within ``end_share`` of its
    end). Points are added, never moved, so a limit that bound at an earlier point stays checked
    there."""
    n_p = scan.slack.shape[0]
    val = scan.slack
    k_cur = current.shape[1]
    out = np.empty((n_p, k_cur + adaptive))
    out[:, :k_cur] = current
    if adaptive == 0:
        return np.sort(out, axis=1)
    left = np.concatenate([np.full((n_p, 1), np.inf), val[:, :-1]], axis=1)
    right = np.concatenate([val[:, 1:], np.full((n_p, 1), np.inf)], axis=1)
    is_min = (val <= left) & (val <= right) & (val < -accept)
    score = np.where(is_min, val, np.inf)
    # The deepest minima first (a stable sort keeps the scan order among equal slacks).
    order = np.argsort(score, axis=1, kind="stable")[:, :adaptive]
    if order.shape[1] < adaptive:  # fewer scan points than adaptive ones: the rest are fillers
        order = np.pad(order, ((0, 0), (0, adaptive - order.shape[1])), mode="edge")
    n_cand = np.minimum(is_min.sum(axis=1), adaptive)
    out[:, k_cur:] = _refined(scan.tau, val, order)
    # A piece's exact least λ̇, where below zero, takes the last slot (a row there holds λ̇ ≥ 0 on
    # the whole piece: λ̇ is quadratic in τ with its minimum at that point).
    backs = scan.mono_slack < 0
    # (on the end pieces the law leaves or reaches rest: λ̇ is 0 at that end, and a dip there is
    # a wrong-signed end acceleration, which a row within END_SHARE of that end rules out)
    tau = scan.mono_tau.copy()
    tau[0], tau[-1] = min(tau[0], end_share), max(tau[-1], 1.0 - end_share)
    out[backs, -1] = tau[backs]
    n_cand = np.where(backs, np.minimum(n_cand, adaptive - 1), n_cand)
    rows = np.arange(n_p)
    for slot in range(adaptive):  # fillers, one slot at a time: the middle of the widest gap
        fill = (n_cand <= slot) & ~(backs & (slot == adaptive - 1))
        if not fill.any():
            continue
        taus = np.where(np.arange(k_cur + adaptive) < k_cur + slot, out, 1.0)[fill]
        r = np.arange(taus.shape[0])
        pts = np.concatenate([np.zeros((r.size, 1)), np.sort(taus, axis=1), np.ones((r.size, 1))], axis=1)
        g = np.argmax(np.diff(pts, axis=1), axis=1)
        out[rows[fill], k_cur + slot] = 0.5 * (pts[r, g] + pts[r, g + 1])
    return np.sort(out, axis=1)


def row_map(old: SplineProblem, new: SplineProblem) -> np.ndarray:
    """The index in ``new``'s c of every row of ``old``'s, (old rows,): ``new``'s inner points
    include ``old``'s (:func:`adapted_points` adds points, never moves them)."""
    n, n_j = old.knots.size, old.robot.n_joints
    k_new = new.inner_tau.shape[1]
    pos = np.stack([np.searchsorted(new.inner_tau[i], old.inner_tau[i]) for i in range(n - 1)])
    # old limit point → new limit point; the knots stay in place
    point = np.concatenate([np.arange(n), (n + np.arange(n - 1)[:, None] * k_new + pos).ravel()])
    ob, nb = old._blocks, new._blocks
    out = np.empty(old._n_con, dtype=np.intp)
    out[ob["thermal"]] = np.arange(nb["thermal"].start, nb["thermal"].stop)
    if ob["velocity"].stop > ob["velocity"].start:
        out[ob["velocity"]] = nb["velocity"].start + point
    for name in ("torque_upper", "torque_lower"):
        if ob[name].stop > ob[name].start:
            out[ob[name]] = nb[name].start + (point[:, None] * n_j + np.arange(n_j)).ravel()
    # monotone rows: one per limit point but the two ends, in point order
    new_inner_pos = np.cumsum(new._inner) - 1
    out[ob["monotone"]] = nb["monotone"].start + new_inner_pos[point[old._inner_idx]]
    out[ob["monotone_hull"]] = np.arange(nb["monotone_hull"].start, nb["monotone_hull"].stop)  # per piece
    return out


def map_rows(old: SplineProblem, new: SplineProblem, rows: np.ndarray) -> np.ndarray:
    """A row mask of ``old`` as a mask of ``new`` (see :func:`row_map`)."""
    out = np.zeros(new._n_con, dtype=bool)
    out[row_map(old, new)[rows]] = True
    return out
