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

from .problem import SplineProblem, _State

__all__ = ["SCAN_POINTS", "LimitScan", "scan_limits", "adapted_points"]

SCAN_POINTS = 24  # evenly spaced probe points per piece


class LimitScan:
    """The slack of the tightest limit row at each probe point of each piece, (n − 1, S)."""

    def __init__(self, problem: SplineProblem, state: _State) -> None:
        blocks, n_j = problem._blocks, problem.robot.n_joints
        n, nl = problem.knots.size, problem._n_limit
        con = state.con
        worst = np.full(nl, np.inf)
        if blocks["velocity"].stop > blocks["velocity"].start:
            worst = np.minimum(worst, con[blocks["velocity"]])
        for name in ("torque_upper", "torque_lower"):
            if blocks[name].stop > blocks[name].start:
                worst = np.minimum(worst, con[blocks[name]].reshape(nl, n_j).min(axis=1))
        self.knots_slack = worst[:n]
        self.slack = worst[n:].reshape(n - 1, -1)
        self.tau = problem.inner_tau

    @property
    def min_slack(self) -> float:
        """The smallest slack over every probe point and knot (normalised: 1 − |Γ|/Γ_lim, …)."""
        return float(min(self.slack.min(), self.knots_slack.min()))


def probe(problem: SplineProblem) -> SplineProblem:
    """``problem`` with :data:`SCAN_POINTS` evenly spaced limit points per piece."""
    n = problem.knots.size
    tau = np.tile(np.arange(1, SCAN_POINTS + 1) / (SCAN_POINTS + 1), (n - 1, 1))
    return problem.with_inner_points(tau)


def scan_limits(probe_problem: SplineProblem, h: np.ndarray) -> LimitScan:
    """:class:`LimitScan` of the intervals h on a probe problem (see :func:`probe`)."""
    return LimitScan(probe_problem, probe_problem._state(h))


def _refine(tau: np.ndarray, val: np.ndarray, k: int) -> float:
    """τ of the parabola's vertex through the scan points k − 1, k, k + 1 (k itself at an end)."""
    if k == 0 or k == tau.size - 1:
        return float(tau[k])
    y0, y1, y2 = val[k - 1], val[k], val[k + 1]
    den = y0 - 2 * y1 + y2
    if den <= 0:
        return float(tau[k])
    step = tau[1] - tau[0]
    return float(np.clip(tau[k] + 0.5 * step * (y0 - y2) / den, tau[k - 1], tau[k + 1]))


def adapted_points(scan: LimitScan, current: np.ndarray, adaptive: int, accept: float) -> np.ndarray:
    """The current inner points (n − 1, k) and ``adaptive`` more per piece, (n − 1, k + adaptive):
    on a piece whose scan slack falls below −``accept``, its deepest local minima (refined); on
    the others (and as fillers) the middles of the widest gaps between its points. Points are
    added, never moved, so a limit that bound at an earlier point stays checked there."""
    n_p = scan.slack.shape[0]
    val = scan.slack
    left = np.concatenate([np.full((n_p, 1), np.inf), val[:, :-1]], axis=1)
    right = np.concatenate([val[:, 1:], np.full((n_p, 1), np.inf)], axis=1)
    is_min = (val <= left) & (val <= right) & (val < -accept)
    out = np.empty((n_p, current.shape[1] + adaptive))
    for i in range(n_p):
        cand = np.flatnonzero(is_min[i])
        cand = cand[np.argsort(val[i, cand])][:adaptive]
        taus = list(current[i]) + [_refine(scan.tau[i], val[i], int(k)) for k in cand]
        while len(taus) < out.shape[1]:
            pts = np.concatenate([[0.0], np.sort(taus), [1.0]])
            g = int(np.argmax(np.diff(pts)))
            taus.append(0.5 * (pts[g] + pts[g + 1]))
        out[i] = np.sort(taus)
    return out


def map_rows(old: SplineProblem, new: SplineProblem, rows: np.ndarray) -> np.ndarray:
    """A row mask of ``old`` as a mask of ``new``, whose inner points include ``old``'s
    (:func:`adapted_points` adds points, never moves them)."""
    n, n_j = old.knots.size, old.robot.n_joints
    point = np.arange(n)  # old limit point → new limit point; the knots stay in place
    k_new = new.inner_tau.shape[1]
    inner = []
    for i in range(n - 1):
        pos = np.searchsorted(new.inner_tau[i], old.inner_tau[i])
        inner.append(n + i * k_new + pos)
    point = np.concatenate([point, *inner])
    ob, nb = old._blocks, new._blocks
    out = np.zeros(new._n_con, dtype=bool)
    out[nb["thermal"]] = rows[ob["thermal"]]
    if ob["velocity"].stop > ob["velocity"].start:
        out[nb["velocity"].start + point[rows[ob["velocity"]]]] = True
    for name in ("torque_upper", "torque_lower"):
        if ob[name].stop > ob[name].start:
            p, j = np.divmod(np.flatnonzero(rows[ob[name]]), n_j)
            out[nb[name].start + point[p] * n_j + j] = True
    # monotone rows: one per limit point but the two ends, in point order
    mono_old = np.flatnonzero(old._inner)[rows[ob["monotone"]]]
    new_inner_pos = np.cumsum(new._inner) - 1
    out[nb["monotone"].start + new_inner_pos[point[mono_old]]] = True
    return out
