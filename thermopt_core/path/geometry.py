"""Geometric paths Q: [0, 1] → R^n of class C², vectorised over the path parameter λ.

A path gives ``Q(λ)``, ``dQ/dλ`` and ``d²Q/dλ²`` for an array of λ of shape (N,), each as
an (N, n) array in joint space (rad, rad, rad). The time law λ(t) is chosen separately by a
profile generator (report eqs. 30–32).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import InvalidInput
from ..robot.model import JointLimitError, RobotModel

__all__ = ["JointPath", "LinearPath", "ViaPointPath", "PathSample", "check_path_limits"]


@dataclass(frozen=True)
class PathSample:
    """Q, dQ/dλ, d²Q/dλ² at the λ of ``lam``; arrays (N, n)."""

    lam: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray


@runtime_checkable
class JointPath(Protocol):
    """A C² path in joint space parameterised by λ ∈ [0, 1]."""

    @property
    def start(self) -> np.ndarray: ...

    @property
    def end(self) -> np.ndarray: ...

    def sample(self, lam: np.ndarray) -> PathSample: ...

    def joint_extrema(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact minimum and maximum of each joint over λ ∈ [0, 1], shapes (n,)."""
        ...

    def derivative_maxima(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact max over λ ∈ [0, 1] of |dQ_j/dλ| and of |d²Q_j/dλ²|, shapes (n,)."""
        ...


def _as_lam(lam: np.ndarray | float) -> np.ndarray:
    lam = np.atleast_1d(np.asarray(lam, dtype=float))
    if lam.ndim != 1:
        raise InvalidInput(f"λ must be a scalar or a 1-D array, got shape {lam.shape}")
    return lam


class LinearPath:
    """Straight joint-space segment Q(λ) = q0 + λ (q1 − q0): a point-to-point move."""

    def __init__(self, q0: np.ndarray, q1: np.ndarray) -> None:
        self._q0 = np.asarray(q0, dtype=float).copy()
        self._q1 = np.asarray(q1, dtype=float).copy()
        if self._q0.shape != self._q1.shape or self._q0.ndim != 1:
            raise InvalidInput(f"q0 and q1 must be 1-D of equal size, got {self._q0.shape}, {self._q1.shape}")
        if not (np.all(np.isfinite(self._q0)) and np.all(np.isfinite(self._q1))):
            raise InvalidInput("path end points must be finite")

    @property
    def start(self) -> np.ndarray:
        return self._q0.copy()

    @property
    def end(self) -> np.ndarray:
        return self._q1.copy()

    def sample(self, lam: np.ndarray | float) -> PathSample:
        lam = _as_lam(lam)
        delta = self._q1 - self._q0
        q = self._q0 + lam[:, None] * delta
        dq = np.broadcast_to(delta, q.shape).copy()
        return PathSample(lam, q, dq, np.zeros_like(q))

    def joint_extrema(self) -> tuple[np.ndarray, np.ndarray]:
        return np.minimum(self._q0, self._q1), np.maximum(self._q0, self._q1)

    def derivative_maxima(self) -> tuple[np.ndarray, np.ndarray]:
        return np.abs(self._q1 - self._q0), np.zeros_like(self._q0)


class ViaPointPath:
    """C² cubic spline through via points, λ spaced by chord length in joint space.

    ``points`` is (K, n) with K ≥ 2 distinct consecutive rows. The end derivatives are
    clamped to the direction of the first and last chords, so a path through two points is
    exactly the straight segment.
    """

    def __init__(self, points: np.ndarray) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[0] < 2:
            raise InvalidInput(f"via points must be (K, n) with K >= 2, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise InvalidInput("via points must be finite")
        chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(chords < 1e-9):
            k = int(np.argmin(chords))
            raise InvalidInput(f"via points {k} and {k + 1} coincide; remove the duplicate")
        knots = np.concatenate([[0.0], np.cumsum(chords)]) / chords.sum()
        d0 = (pts[1] - pts[0]) / (knots[1] - knots[0])
        d1 = (pts[-1] - pts[-2]) / (knots[-1] - knots[-2])
        self._points = pts
        self.knots = knots
        self._spline = CubicSpline(knots, pts, axis=0, bc_type=((1, d0), (1, d1)))
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)

    @property
    def start(self) -> np.ndarray:
        return self._points[0].copy()

    @property
    def end(self) -> np.ndarray:
        return self._points[-1].copy()

    def sample(self, lam: np.ndarray | float) -> PathSample:
        lam = _as_lam(lam)
        return PathSample(lam, self._spline(lam), self._d1(lam), self._d2(lam))

    def joint_extrema(self) -> tuple[np.ndarray, np.ndarray]:
        n = self._points.shape[1]
        lo, hi = np.empty(n), np.empty(n)
        for j in range(n):
            # Extrema lie at the ends or where dQ_j/dλ vanishes inside a piece.
            c = self._d1.c[:, :, j]  # quadratic pieces, (3, K-1)
            cand = [0.0, 1.0]
            for k in range(c.shape[1]):
                h = self.knots[k + 1] - self.knots[k]
                for r in np.roots(c[:, k]):
                    if abs(r.imag) < 1e-12 and 0.0 <= r.real <= h:
                        cand.append(self.knots[k] + r.real)
            vals = self._spline(np.array(cand))[:, j]
            lo[j], hi[j] = vals.min(), vals.max()
        return lo, hi

    def derivative_maxima(self) -> tuple[np.ndarray, np.ndarray]:
        # Q'' is linear on each piece, so |Q''| peaks at a knot, and the quadratic Q' at a knot
        # or where Q'' crosses zero inside a piece (sampling missed narrow peaks: +1.8 % on a
        # 30-via path).
        c2 = self._d2.c  # (2, K-1, n): Q''(λ) = c2[0]·(λ − knot) + c2[1] on each piece
        h = np.diff(self.knots)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = -c2[1] / c2[0]
        inside = np.isfinite(x) & (x > 0) & (x < h)
        roots = (self.knots[:-1, None] + np.where(inside, x, 0.0))[inside]
        lam = np.concatenate([self.knots, roots])
        return np.abs(self._d1(lam)).max(axis=0), np.abs(self._d2(self.knots)).max(axis=0)


def check_path_limits(robot: RobotModel, path: JointPath, what: str = "path") -> None:
    """Raise :class:`JointLimitError` naming the joint if ``path`` leaves the robot's range."""
    lo, hi = path.joint_extrema()
    robot.check_configuration(np.vstack([lo, hi]), what)


__all__ += ["JointLimitError"]
