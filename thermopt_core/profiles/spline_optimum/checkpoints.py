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


def adapted_points(scan: LimitScan, fixed: int, adaptive: int) -> np.ndarray:
    """Inner points (n − 1, fixed + adaptive): ``fixed`` evenly spaced, then per piece the
    ``adaptive`` deepest local minima of the scan's slack (distinct; evenly spaced fillers when a
    piece has fewer)."""
    n_p, s = scan.slack.shape
    out = np.empty((n_p, fixed + adaptive))
    out[:, :fixed] = np.arange(1, fixed + 1) / (fixed + 1)
    if adaptive == 0:
        return out
    filler = 0.013 + (np.arange(adaptive) + 0.5) / adaptive * 0.97  # off the fixed points
    val = scan.slack
    # Local minima along each piece (the ends count against one neighbour).
    left = np.concatenate([np.full((n_p, 1), np.inf), val[:, :-1]], axis=1)
    right = np.concatenate([val[:, 1:], np.full((n_p, 1), np.inf)], axis=1)
    is_min = (val <= left) & (val <= right)
    for i in range(n_p):
        cand = np.flatnonzero(is_min[i])
        cand = cand[np.argsort(val[i, cand])][:adaptive]
        taus = [_refine(scan.tau[i], val[i], int(k)) for k in cand]
        taus += list(filler[len(taus) :])
        out[i, fixed:] = np.sort(taus)
    return out
